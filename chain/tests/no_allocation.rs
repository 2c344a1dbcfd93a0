//! No stage allocates in `step`: the whole lock-step chain (plant, acquisition, fusion,
//! synergy, cartesian, joint) runs 10 000 ticks under a counting allocator after a warm-up
//! that takes the joint loop past its start-up into tracking.
use exo_chain::config::ExoConfig;
use exo_chain::sim::Chain;
use exo_types::JointMode;
use exo_types::alloc_count::{CountingAlloc, count_allocations};

#[global_allocator]
static ALLOC: CountingAlloc = CountingAlloc;

#[test]
fn every_stage_step_allocates_nothing_over_ten_thousand_ticks() {
    // The counter counts: one allocation is seen as one.
    assert_eq!(
        count_allocations(|| drop(std::hint::black_box(Vec::<u8>::with_capacity(8)))),
        1
    );
    let mut chain = Chain::new(&ExoConfig::default()).unwrap();
    for _ in 0..2000 {
        chain.tick();
    }
    assert_eq!(chain.joint.mode(), JointMode::Track);
    let n = count_allocations(|| {
        for _ in 0..10_000 {
            std::hint::black_box(chain.tick());
        }
    });
    assert_eq!(n, 0, "{n} allocations in 10 000 ticks");
}

/// The synergy stage with a network loaded, its patient moving: NNLS, history and the forward
/// pass allocate nothing either.
#[test]
fn the_synergy_network_path_allocates_nothing() {
    use exo_synergy::model::SynergyModel;
    let mut cfg = ExoConfig::default();
    cfg.plant.patient.motion.knee = Some(exo_cartesian::Transition::arctan(0.0, -0.5, 2.0, 8.0));
    let synergies = vec![
        vec![0.8, 0.6, 0.0, 0.0, 0.0, 0.0],
        vec![0.0, 0.0, 0.6, 0.8, 0.0, 0.0],
        vec![0.0, 0.0, 0.0, 0.0, 0.6, 0.8],
    ];
    let mut model = SynergyModel::untrained(synergies, 4, &[16, 16], vec![0, 1, 2], 5).unwrap();
    // Stay on the network path (never out of range) and keep its velocities small.
    model.feature_max = vec![100.0; model.features()];
    model.target_scale = vec![0.01; 3];
    let mut chain = Chain::new(&cfg).unwrap();
    chain.synergy = exo_synergy::Synergy::with_model(&cfg.synergy, Some(model)).unwrap();
    for _ in 0..2000 {
        chain.tick();
    }
    assert_eq!(chain.synergy.source(), exo_types::IntentSource::Network);
    let n = count_allocations(|| {
        for _ in 0..5_000 {
            std::hint::black_box(chain.tick());
        }
    });
    assert_eq!(n, 0, "{n} allocations in 5 000 ticks");
    assert_eq!(chain.synergy.source(), exo_types::IntentSource::Network);
}

/// The upper-limb loops: the reaching chain in lock-step (the reaching task's cycle — IK, the
/// refined admissible set, eq. 6.3 —, the arm's joint stage with its mode machine, the arm's
/// drives and dynamics) and the arm tracker's frame allocate nothing.
#[test]
fn the_upper_limb_paths_allocate_nothing() {
    let cfg = exo_chain::config::ExoConfig::default();
    let mut chain = exo_chain::reach::ReachChain::new(&cfg).unwrap();
    // Past the start-up (the task starts from the first measured state, the joint stage
    // holds, then tracks).
    for _ in 0..500 {
        chain.tick();
    }
    let cal = exo_plant::arm::ArmConfig::default().truth();
    let mut tracker =
        exo_fusion::arm::ArmTracker::new(&exo_fusion::arm::ArmConfig::default(), cal).unwrap();
    let [s1, s2] =
        exo_kinematics::arm::sensors(&[0.3, 0.9, -0.2, 0.4, 0.6], &cal.params, &cal.t_sw());
    let mut frame = exo_types::TrackerFrame::zeroed();
    frame.count = 2;
    frame.station_id[..2].copy_from_slice(&[1, 2]);
    for (i, s) in [s1, s2].iter().enumerate() {
        let p = exo_kinematics::arm::translation(s);
        frame.position_m[i] = [p.x, p.y, p.z];
        frame.orientation_wxyz[i] =
            exo_kinematics::arm::matrix_to_quat(&exo_kinematics::arm::rotation(s));
        frame.arrival_ns[i] = 1_000_000_000;
    }
    let n = count_allocations(|| {
        for k in 0..5_000 {
            chain.tick();
            if k % 8 == 0 {
                std::hint::black_box(tracker.step(&frame, exo_types::MonoTime(1_001_000_000)));
            }
        }
    });
    assert_eq!(n, 0, "{n} allocations in 5 000 ticks");
    assert_eq!(chain.joint.mode(), exo_types::JointMode::Track);
}
