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

#[test]
fn a_frozen_joint_stage_trips_the_drives_which_come_back_only_holding_at_the_measured_pose() {
    use exo_chain::sim::Chain;
    use exo_types::topology::{Msg, Topic};
    use exo_types::{Command, ControlCommand, Header, Stage, drive};
    let mut chain = Chain::new(&ExoConfig::default()).unwrap();
    // Tracking by 2 s.
    for _ in 0..2000 {
        chain.tick();
    }
    assert_eq!(chain.joint.mode(), JointMode::Track);
    // The joint stage freezes for 20 ms: the drives trip within the timeout and stay off.
    let mut off_after = None;
    for k in 0..20 {
        chain.tick_stalled(Some(Stage::Joint));
        if off_after.is_none() && !chain.plant.truth().drive_enabled {
            off_after = Some(k);
        }
    }
    let k = off_after.expect("the drives never tripped");
    assert!((2..=3).contains(&k), "off after {k} ticks");
    // It wakes up still tracking: its first state says the drives tripped; its first command
    // holds at the pose measured now, and that hold turns the drives back on.
    let mut first = None;
    let mut back_on = None;
    for k in 0..10 {
        let out = chain.tick();
        let c = out.command.unwrap();
        first.get_or_insert((c, chain.plant.truth()));
        if back_on.is_none() && chain.plant.truth().drive_enabled {
            back_on = Some((k, c));
        }
        // While tripped, no torque reached the joints.
        if !chain.plant.truth().drive_enabled {
            assert_eq!(chain.plant.truth().motor_torque, nalgebra::Vector3::zeros());
        }
    }
    let (c, truth) = first.unwrap();
    assert_eq!(c.mode, JointMode::SafeHold as u8);
    assert!(
        !truth.drive_enabled,
        "a Track command re-enabled tripped drives"
    );
    let (k, c) = back_on.expect("the hold never re-enabled the drives");
    assert!(k <= 2, "back on after {k} ticks");
    assert_eq!(c.mode, JointMode::SafeHold as u8);
    // The joint state no longer says tripped once they are on.
    let s = chain.tick().joint_state.unwrap();
    assert_eq!(s.drive_flags & drive::TRIPPED, 0);
    assert_ne!(s.drive_flags & drive::ENABLED, 0);
    // Fresh references do not resume tracking; the supervisor's re-enable does.
    for _ in 0..200 {
        chain.tick();
    }
    assert_eq!(chain.joint.mode(), JointMode::SafeHold);
    let mut c = ControlCommand::zeroed();
    c.header = Header::new(Stage::Supervisor, 1, chain.now().0);
    c.command = Command::Reenable as u16;
    c.target = Stage::Joint as u16;
    chain
        .bus_mut()
        .inject(Topic::Control, Msg::ControlCommand(c));
    for _ in 0..20 {
        chain.tick();
    }
    assert_eq!(chain.joint.mode(), JointMode::Track);
    assert!(chain.plant.truth().drive_enabled);
}

#[test]
fn an_emergency_stop_mid_exercise_holds_the_patient_where_they_are_until_released() {
    use exo_chain::sim::Chain;
    use exo_types::topology::{Msg, Topic};
    use exo_types::{Command, ControlCommand, Header, Stage, flags};
    let cfg = ExoConfig::default();
    let [heel, toe] = cfg.cartesian.support_x_m;
    let mut chain = Chain::new(&cfg).unwrap();
    let command = |chain: &Chain, topic: Topic, code: Command, seq: u64| {
        let mut c = ControlCommand::zeroed();
        c.header = Header::new(Stage::Supervisor, seq, chain.now().0);
        c.command = code as u16;
        c.target = Stage::Joint as u16;
        (topic, Msg::ControlCommand(c))
    };
    // Halfway down the stand-to-sit (its COG descends over 13 s, fastest halfway), moving.
    for _ in 0..7000 {
        chain.tick();
    }
    assert_eq!(chain.joint.mode(), JointMode::Track);
    let moving = chain.plant.truth().velocity.norm();
    assert!(moving > 0.03, "not moving at the stop: {moving} rad/s");
    let (t, m) = command(&chain, Topic::Stop, Command::EmergencyStop, 1);
    chain.bus_mut().inject(t, m);
    let c = chain.tick().command.unwrap();
    assert_eq!(
        c.mode,
        JointMode::SafeHold as u8,
        "not held in the same tick"
    );
    assert!(c.header.has(flags::STOPPED));
    let at_stop = chain.plant.truth().angle;
    // Four seconds while the exercise's references go on descending, and the supervisor
    // re-arming every 0.5 s as it does when the chain is whole: the joints come to rest near
    // where they were, the ZMP inside the feet.
    let mut drift: f64 = 0.0;
    for k in 0..4000u64 {
        if k % 500 == 0 {
            let (t, m) = command(&chain, Topic::Control, Command::Reenable, 10 + k);
            chain.bus_mut().inject(t, m);
        }
        let c = chain.tick().command.unwrap();
        assert_eq!(
            c.mode,
            JointMode::SafeHold as u8,
            "tracked again at tick {k}"
        );
        assert!(c.header.has(flags::STOPPED));
        drift = drift.max((chain.plant.truth().angle - at_stop).amax());
        let zmp = chain.plant.truth().zmp_x;
        assert!((heel..=toe).contains(&zmp), "ZMP {zmp} m left the feet");
    }
    // The hold is eq. 2.2's position PD with the model's gravity torque (without it the knee
    // sinks ~0.2 rad here and the ZMP leaves the heel: `safe_hold_gravity_compensation`):
    // it absorbs the motion it met and comes to rest within a few hundredths of a radian.
    let speed = chain.plant.truth().velocity.norm();
    assert!(drift < 0.04, "the joints moved {drift} rad while stopped");
    assert!(speed < 0.01, "still moving {speed} rad/s after 4 s stopped");
    assert_eq!(chain.joint.safety_counts().stops, 1);
    // Released, then re-armed: tracking resumes, and the flag is gone.
    let (t, m) = command(&chain, Topic::Stop, Command::Release, 2);
    chain.bus_mut().inject(t, m);
    chain.tick();
    assert_eq!(chain.joint.mode(), JointMode::SafeHold);
    let (t, m) = command(&chain, Topic::Control, Command::Reenable, 99);
    chain.bus_mut().inject(t, m);
    let mut c = chain.tick().command.unwrap();
    for _ in 0..20 {
        c = chain.tick().command.unwrap();
    }
    assert_eq!(c.mode, JointMode::Track as u8);
    assert!(!c.header.has(flags::STOPPED));
}
