//! Fusion on the chain (`exo_types::topology`): what it takes and publishes by topic, for its
//! process, the lock-step simulator and the benchmark's transports alike.
//!
//! - Lower limb: [`Fusion`] takes the newest joint state (the drive side's copy, off the
//!   1 kHz loop) and foot load, then every IMU sample
//!   that arrived (its trigger; the joint state and loads go with the first), and publishes a
//!   body state per accepted sample. With no IMU sample it still takes the joint state and
//!   loads, so it knows their freshness.
//! - Upper limb: [`ArmTracker`] turns every tracker frame that arrived into the five arm joint
//!   angles.

use crate::Fusion;
use crate::arm::ArmTracker;
use exo_types::topology::{Io, Node, Topic};
use exo_types::{
    FootLoad, ImuSample, JointState, MonoTime, StageCounters, Telemetry, TrackerFrame,
};

impl Node for Fusion {
    fn tick(&mut self, io: &mut dyn Io, now: MonoTime) {
        let mut joint = io.take_as::<JointState>(Topic::JointStateCopy);
        let mut foot = io.take_as::<FootLoad>(Topic::Foot);
        let mut stepped = false;
        while let Some(imu) = io.take_as::<ImuSample>(Topic::Imu) {
            let out = self.step(
                &crate::Inputs {
                    imu: Some(&imu),
                    joint_state: joint.take().as_ref(),
                    foot: foot.take().as_ref(),
                },
                now,
            );
            stepped = true;
            if let Some(b) = out.body {
                io.send(Topic::BodyState, b);
            }
        }
        if !stepped {
            self.step(
                &crate::Inputs {
                    imu: None,
                    joint_state: joint.as_ref(),
                    foot: foot.as_ref(),
                },
                now,
            );
        }
    }
}

impl Telemetry for ArmTracker {
    fn counters(&self) -> &StageCounters {
        ArmTracker::counters(self)
    }
}

impl Node for ArmTracker {
    fn tick(&mut self, io: &mut dyn Io, now: MonoTime) {
        while let Some(f) = io.take_as::<TrackerFrame>(Topic::Tracker) {
            if let Some(a) = self.step(&f, now) {
                io.send(Topic::Arm, a);
            }
        }
    }
}
