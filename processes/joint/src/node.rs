//! The joint stage on the chain (`exo_types::topology`): what it takes and publishes by topic,
//! for its process, the lock-step simulator and the benchmark's transports alike.
//!
//! - Lower limb: [`JointStage`] takes the newest joint state (its trigger), the newest joint
//!   reference and the supervisor's commands addressed to it; publishes a torque command.
//! - Upper limb: [`ArmJoint`], the 7-DoF arm's PD under the same mode machine, on the same
//!   three inputs.

use crate::JointStage;
use crate::arm::ArmJoint;
use exo_types::topology::{Io, Node, Topic};
use exo_types::{ControlCommand, JointReference, JointState, MonoTime, Stage};

/// One cycle of either profile's loop: the newest joint state and reference, the newest
/// control command addressed to the joint stage (or to every stage), the command out.
fn tick_with(
    io: &mut dyn Io,
    now: MonoTime,
    step: impl FnOnce(&crate::Inputs<'_>, MonoTime) -> crate::Outputs,
) {
    let state = io.take_as::<JointState>(Topic::JointState);
    let reference = io.take_as::<JointReference>(Topic::JointReference);
    let mut control = None;
    while let Some(c) = io.take_as::<ControlCommand>(Topic::Control) {
        if c.target == 0 || c.target == Stage::Joint as u16 {
            control = Some(c);
        }
    }
    let out = step(
        &crate::Inputs {
            state: state.as_ref(),
            reference: reference.as_ref(),
            control: control.as_ref(),
        },
        now,
    );
    if let Some(c) = out.command {
        io.send(Topic::JointCommand, c);
    }
}

impl Node for JointStage {
    fn tick(&mut self, io: &mut dyn Io, now: MonoTime) {
        tick_with(io, now, |i, now| self.step(i, now));
    }
}

impl Node for ArmJoint {
    fn tick(&mut self, io: &mut dyn Io, now: MonoTime) {
        tick_with(io, now, |i, now| self.step(i, now));
    }
}
