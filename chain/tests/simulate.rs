//! The lock-step chain against the thesis's stand-to-sit (digest 003 §6.1) and determinism.
use exo_chain::config::ExoConfig;
use exo_chain::report::write_csv;
use exo_chain::sim::simulate;
use exo_types::JointMode;

#[test]
fn stand_to_sit_matches_the_thesis_reported_behaviour() {
    let r = simulate(&ExoConfig::default(), None).unwrap();
    let s = r.score;
    assert!(s.completed, "{s:?}");
    // Thesis: COG_z follows its reference with a max error of about 1 cm.
    assert!(
        s.cog_z_max_error_m < 0.015,
        "COG_z error {}",
        s.cog_z_max_error_m
    );
    // Thesis: the ZMP stays inside [−0.05, 0.15] m.
    assert!(s.zmp_inside_polygon, "{s:?}");
    // Thesis: ankle positive, knee negative, hip positive.
    let last = r.rows.last().unwrap();
    let (a, k, h) = (
        last.get("ankle_rad").unwrap(),
        last.get("knee_rad").unwrap(),
        last.get("hip_rad").unwrap(),
    );
    assert!(a > 0.1 && k < -0.5 && h > 0.3, "{a} {k} {h}");
    // The COG reached the seated height.
    assert!((last.get("cog_z_m").unwrap() - 0.8).abs() < 0.01);
    assert_eq!(r.final_mode, JointMode::Track);
    assert!(
        r.peak_torque_nm < 500.0,
        "torque saturated: {}",
        r.peak_torque_nm
    );
    assert!(
        r.stages
            .iter()
            .all(|st| st.counters.total_rejections() == 0),
        "{:?}",
        r.stages
    );
}

#[test]
fn two_runs_with_the_same_seed_give_identical_csv_bytes() {
    let run = || {
        let r = simulate(&ExoConfig::default(), Some(4.0)).unwrap();
        let mut buf = Vec::new();
        write_csv(&mut buf, &r.rows).unwrap();
        buf
    };
    let (a, b) = (run(), run());
    assert!(a.len() > 10_000);
    assert_eq!(a, b);
    let mut cfg = ExoConfig::default();
    cfg.plant.noise.seed = 99;
    let r = simulate(&cfg, Some(4.0)).unwrap();
    let mut c = Vec::new();
    write_csv(&mut c, &r.rows).unwrap();
    assert_ne!(a, c, "the seed must matter");
}

#[test]
fn the_online_madgwick_trunk_pitch_follows_the_kinematic_trunk_pitch_in_stand_to_sit() {
    let mut chain = exo_chain::sim::Chain::new(&ExoConfig::default()).unwrap();
    let (mut sq, mut n, mut worst) = (0.0, 0usize, 0.0f64);
    for k in 0..15_000 {
        let out = chain.tick();
        // After the filter's start-up second.
        if let (Some(b), true) = (out.body, k > 1000) {
            let e = b.trunk_pitch_imu_rad - chain.plant.truth().angle.sum();
            sq += e * e;
            n += 1;
            worst = worst.max(e.abs());
        }
    }
    let rms = (sq / n as f64).sqrt();
    eprintln!(
        "trunk pitch, Madgwick vs kinematics: RMS {:.3}°, max {:.3}°",
        rms.to_degrees(),
        worst.to_degrees()
    );
    assert!(n > 1500);
    assert!(
        rms.to_degrees() < 1.0 && worst.to_degrees() < 3.0,
        "RMS {:.3}°, max {:.3}°",
        rms.to_degrees(),
        worst.to_degrees()
    );
}
