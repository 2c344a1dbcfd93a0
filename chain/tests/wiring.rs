//! The lock-step simulator against the topology table: every stage of every profile takes
//! exactly the inputs and publishes exactly the outputs the table gives it, and a stage whose
//! code disagrees with the table is caught.

use exo_chain::bus::{Bus, Violation};
use exo_chain::config::ExoConfig;
use exo_chain::sim::Chain;
use exo_types::topology::{self, Io, Node, Profile, Topic};
use exo_types::{ArmState, MonoTime, Stage, StageCounters, Telemetry, TrackerFrame};

#[test]
fn the_lower_limb_chain_uses_every_port_of_its_table_and_no_other() {
    let mut chain = Chain::new(&ExoConfig::default()).unwrap();
    for _ in 0..3000 {
        chain.tick();
    }
    let (v, n) = chain.bus().violations();
    assert_eq!(n, 0, "{v:?}");
    assert_eq!(chain.bus().unused(), vec![], "table entries no stage used");
    assert_eq!(
        chain.bus().overwritten(),
        0,
        "a queue overflowed in lock-step"
    );
}

/// A fusion that reads the tracker and publishes arm angles: not what the lower-limb table
/// says fusion does.
struct WrongFusion(StageCounters);

impl Telemetry for WrongFusion {
    fn counters(&self) -> &StageCounters {
        &self.0
    }
}

impl Node for WrongFusion {
    fn tick(&mut self, io: &mut dyn Io, _now: MonoTime) {
        let _ = io.take_as::<TrackerFrame>(Topic::Tracker);
        io.send(Topic::Arm, ArmState::zeroed());
        // Right topic, wrong type.
        io.send(Topic::BodyState, ArmState::zeroed());
    }
}

#[test]
fn a_stage_that_takes_or_publishes_outside_its_table_is_caught() {
    let mut bus = Bus::new(topology::chain(Profile::LowerLimb));
    let mut wrong = WrongFusion(StageCounters::default());
    bus.begin_tick();
    bus.step(Stage::Fusion, &mut wrong, MonoTime(1_000_000_000));
    let (v, n) = bus.violations();
    assert_eq!(n, 3);
    assert_eq!(
        v,
        [
            Violation::Take(Stage::Fusion, Topic::Tracker),
            Violation::Publish(Stage::Fusion, Topic::Arm),
            Violation::Kind(Stage::Fusion, Topic::BodyState),
        ]
    );
    // Nothing was delivered.
    assert!(bus.published(Topic::Arm).is_none());
    assert!(bus.published(Topic::BodyState).is_none());
    assert!(v[0].to_string().contains("acq/tracker"), "{}", v[0]);
    // And the stage never touched the inputs the table gives it.
    let unused = bus.unused();
    assert!(
        unused.contains(&(Stage::Fusion, Topic::Imu, "input")),
        "{unused:?}"
    );
    assert!(unused.contains(&(Stage::Fusion, Topic::BodyState, "output")));
}
