//! The joint step allocates nothing: warm up, then 10 000 steps under a counting allocator.
use exo_joint::{Config, Inputs, JointStage};
use exo_types::alloc_count::{CountingAlloc, count_allocations};
use exo_types::{Header, JointReference, JointState, MonoTime, Stage};

#[global_allocator]
static ALLOC: CountingAlloc = CountingAlloc;

#[test]
fn joint_step_allocates_nothing_over_ten_thousand_steps() {
    let mut st = JointStage::new(&Config::default()).unwrap();
    let mut s = JointState::zeroed();
    s.count = 3;
    let mut r = JointReference::zeroed();
    r.count = 3;
    let mut run = |from: u64, to: u64| {
        for k in from..to {
            s.header = Header::new(Stage::Plant, k + 1, k * 1_000_000);
            r.header = Header::new(Stage::Cartesian, k / 8 + 1, k * 1_000_000);
            let reference = (k % 8 == 0).then_some(&r);
            st.step(
                &Inputs {
                    state: Some(&s),
                    reference,
                    control: None,
                },
                MonoTime(k * 1_000_000),
            );
        }
    };
    run(0, 2000);
    assert_eq!(count_allocations(|| run(2000, 12_000)), 0);
}
