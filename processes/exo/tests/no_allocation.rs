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
