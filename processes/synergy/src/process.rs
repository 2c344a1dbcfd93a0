//! The synergy process: woken by each EMG frame.

use crate::{Config, Inputs, Synergy};
use exo_runtime::args::StageArgs;
use exo_runtime::event_loop::{self, Flow};
use exo_runtime::topic::Qos;
use exo_runtime::{StageError, clock, run_stage};
use exo_types::{EmgFrame, PatientIntent, Stage, topics};
use std::process::ExitCode;

/// The stand-alone binary's entry point.
pub fn main() -> ExitCode {
    ExitCode::from(run(exo_runtime::args::parse()))
}

/// Runs the synergy process.
pub fn run(args: StageArgs) -> u8 {
    run_stage(Stage::Synergy, args, |ctx| {
        let cfg: Config = ctx.section(Config::validate)?;
        let mut stage =
            Synergy::from_config(&cfg).map_err(|e| StageError::Invalid(e.to_string()))?;
        if let Some(m) = stage.model() {
            tracing::info!(
                synergies = m.k(),
                history = m.history,
                joints = ?m.joints,
                "synergy network loaded from {}",
                cfg.model
            );
        }
        let mut source = stage.source();
        // Every frame carries samples the filters need: queue them.
        let emg = ctx.subscriber::<EmgFrame>(topics::EMG, Qos::Queue(16))?;
        let mut intent = ctx.publisher::<PatientIntent>(topics::INTENT)?;
        let mut status = ctx.status()?;
        event_loop::run(&[emg.listener()], ctx.poll(), ctx.poll(), |now, _| {
            emg.drain(|f| {
                if let Some(i) = stage.step(&Inputs { emg: Some(f) }, now).intent {
                    if stage.source() != source {
                        tracing::warn!(
                            from = source.name(),
                            to = stage.source().name(),
                            "patient intent source changed"
                        );
                        source = stage.source();
                    }
                    intent.publish(i, clock::now());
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
