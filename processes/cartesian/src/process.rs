//! The cartesian process: woken by each body state, with the newest patient intent.

use crate::{Cartesian, Config, Inputs};
use exo_runtime::args::StageArgs;
use exo_runtime::event_loop::{self, Flow};
use exo_runtime::topic::Qos;
use exo_runtime::{StageError, clock, run_stage};
use exo_types::{
    BodyState, JointReference, PatientIntent, Stage, TaskState, TherapistSetting, topics,
};
use std::process::ExitCode;

/// The stand-alone binary's entry point.
pub fn main() -> ExitCode {
    run(exo_runtime::args::parse())
}

/// Runs the cartesian process.
pub fn run(args: StageArgs) -> ExitCode {
    run_stage(Stage::Cartesian, args, |ctx| {
        let cfg: Config = ctx.section(|c: &Config| c.validate().map_err(|e| e.to_string()))?;
        let mut stage = Cartesian::new(&cfg).map_err(|e| StageError::Invalid(e.to_string()))?;
        if !stage.feasibility().feasible() {
            tracing::warn!("exercise: {}", stage.feasibility());
        }
        let settings = ctx.subscriber::<TherapistSetting>(topics::SETTINGS, Qos::Queue(8))?;
        let body = ctx.subscriber::<BodyState>(topics::BODY_STATE, Qos::Latest)?;
        let intent = ctx.subscriber::<PatientIntent>(topics::INTENT, Qos::Latest)?;
        let mut reference = ctx.publisher::<JointReference>(topics::JOINT_REFERENCE)?;
        let mut task = ctx.publisher::<TaskState>(topics::TASK_STATE)?;
        let mut status = ctx.status()?;
        event_loop::run(&[body.listener()], ctx.poll(), ctx.poll(), |now, _| {
            settings.drain(|s| match stage.apply_setting(s) {
                Ok(()) => {
                    tracing::info!("therapist setting {} applied", s.header.seq);
                    if !stage.feasibility().feasible() {
                        tracing::warn!("exercise: {}", stage.feasibility());
                    }
                }
                Err(e) => tracing::warn!("therapist setting {} refused: {e}", s.header.seq),
            });
            let b = body.latest();
            let i = intent.latest();
            let out = stage.step(
                &Inputs {
                    body: b.as_ref(),
                    intent: i.as_ref(),
                },
                now,
            );
            if let Some(r) = out.reference {
                reference.publish(r, clock::now());
                let done = clock::now();
                status.cycle(now, done.0.saturating_sub(now.0));
            }
            if let Some(t) = out.task {
                task.publish(t, clock::now());
            }
            status.tick(clock::now(), &stage);
            Flow::Continue
        })
        .map_err(|e| StageError::Runtime(e.to_string()))?;
        status.finish(clock::now(), &stage);
        Ok(())
    })
}
