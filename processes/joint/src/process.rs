//! The joint process: the 1 kHz loop around [`JointStage`], woken by each joint state.

use crate::{Config, Inputs, JointStage};
use core::time::Duration;
use exo_runtime::args::StageArgs;
use exo_runtime::event_loop::{self, Flow};
use exo_runtime::topic::Qos;
use exo_runtime::{StageError, clock, run_stage};
use exo_types::{ControlCommand, JointCommand, JointReference, JointState, Stage, topics};
use std::process::ExitCode;

/// The stand-alone binary's entry point.
pub fn main() -> ExitCode {
    run(exo_runtime::args::parse())
}

/// Runs the joint process.
pub fn run(args: StageArgs) -> ExitCode {
    run_stage(Stage::Joint, args, |ctx| {
        let cfg: Config = ctx.section(|c: &Config| c.validate().map_err(|e| e.to_string()))?;
        let mut stage = JointStage::new(&cfg).map_err(|e| StageError::Invalid(e.to_string()))?;
        let state = ctx.subscriber::<JointState>(topics::JOINT_STATE, Qos::Latest)?;
        let reference = ctx.subscriber::<JointReference>(topics::JOINT_REFERENCE, Qos::Latest)?;
        let control = ctx.subscriber::<ControlCommand>(topics::CONTROL, Qos::Queue(8))?;
        let mut command = ctx.publisher::<JointCommand>(topics::JOINT_COMMAND)?;
        let mut status = ctx.status()?;
        let budget_ns = (1e9 / cfg.rate_hz) as u64;
        // Without a joint state for state_timeout_ms the stage steps anyway and faults to zero
        // torque (the drives disable on their own too).
        let deadline = Duration::from_secs_f64(cfg.state_timeout_ms * 1e-3);
        event_loop::run(&[state.listener()], deadline, ctx.poll(), |now, _| {
            let s = state.latest();
            let r = reference.latest();
            let mut c = None;
            control.drain(|m| {
                if m.target == 0 || m.target == Stage::Joint as u16 {
                    c = Some(*m);
                }
            });
            let out = stage.step(
                &Inputs {
                    state: s.as_ref(),
                    reference: r.as_ref(),
                    control: c.as_ref(),
                },
                now,
            );
            if let Some(cmd) = out.command {
                command.publish(cmd, clock::now());
            }
            let done = clock::now();
            let work = done.0.saturating_sub(now.0);
            status.cycle(now, work);
            if work > budget_ns {
                status.overrun();
            }
            status.tick(done, &stage);
            Flow::Continue
        })
        .map_err(|e| StageError::Runtime(e.to_string()))?;
        status.finish(clock::now(), &stage);
        Ok(())
    })
}
