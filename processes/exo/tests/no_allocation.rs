//! No stage allocates in `step`: the whole lock-step chain (plant, acquisition, fusion,
//! synergy, cartesian, joint) runs 10 000 ticks under a counting allocator after a warm-up
//! that takes the joint loop past its start-up into tracking.
use exo::config::ExoConfig;
use exo::sim::Chain;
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
    model.target_scale_radps = vec![0.01; 3];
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
