//! The fusion process: woken by each IMU sample, with the newest joint state and foot load.

use crate::{Config, Fusion, Inputs};
use exo_runtime::args::StageArgs;
use exo_runtime::event_loop::{self, Flow};
use exo_runtime::topic::Qos;
use exo_runtime::{StageError, clock, run_stage};
use exo_types::{BodyState, FootLoad, ImuSample, JointState, Stage, topics};
use std::process::ExitCode;

/// The stand-alone binary's entry point.
pub fn main() -> ExitCode {
    run(exo_runtime::args::parse())
}

/// Runs the fusion process.
pub fn run(args: StageArgs) -> ExitCode {
    run_stage(Stage::Fusion, args, |ctx| {
        let cfg: Config = ctx.section(|c: &Config| c.validate().map_err(|e| e.to_string()))?;
        let mut stage = Fusion::new(&cfg).map_err(|e| StageError::Invalid(e.to_string()))?;
        let imu = ctx.subscriber::<ImuSample>(topics::IMU, Qos::Queue(8))?;
        let joint = ctx.subscriber::<JointState>(topics::JOINT_STATE, Qos::Latest)?;
        let foot = ctx.subscriber::<FootLoad>(topics::FOOT, Qos::Latest)?;
        let mut body = ctx.publisher::<BodyState>(topics::BODY_STATE)?;
        let mut status = ctx.status()?;
        event_loop::run(&[imu.listener()], ctx.poll(), ctx.poll(), |now, _| {
            let j = joint.latest();
            let f = foot.latest();
            let mut first = true;
            imu.drain(|m| {
                let inputs = Inputs {
                    imu: Some(m),
                    joint_state: if first { j.as_ref() } else { None },
                    foot: if first { f.as_ref() } else { None },
                };
                first = false;
                if let Some(b) = stage.step(&inputs, now).body {
                    body.publish(b, clock::now());
                    let done = clock::now();
                    status.cycle(now, done.0.saturating_sub(now.0));
                }
            });
            status.tick(clock::now(), &stage);
            Flow::Continue
        })
        .map_err(|e| StageError::Runtime(e.to_string()))?;
        status.finish(clock::now(), &stage);
        Ok(())
    })
}
