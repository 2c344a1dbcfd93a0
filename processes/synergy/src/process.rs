//! The synergy process: the stage's node woken by each EMG frame.

use crate::{Config, Synergy};
use exo_runtime::args::StageArgs;
use exo_runtime::node::{Triggered, run_triggered};
use exo_runtime::{StageError, run_stage};
use exo_types::Stage;
use std::process::ExitCode;

/// The stand-alone binary's entry point.
pub fn main() -> ExitCode {
    ExitCode::from(run(exo_runtime::args::parse()))
}

/// Runs the synergy process.
pub fn run(args: StageArgs) -> u8 {
    run_stage(Stage::Synergy, args, |ctx| {
        let cfg: Config = ctx.section(Config::validate)?;
        let mut stage = Synergy::from_config(&cfg).map_err(StageError::invalid)?;
        if let Some(m) = stage.model() {
            tracing::info!(
                synergies = m.k(),
                history = m.history,
                joints = ?m.joints,
                "synergy network loaded from {}",
                cfg.model
            );
        }
        let how = Triggered {
            deadline: ctx.poll(),
            budget_ns: None,
        };
        run_triggered(ctx, &mut stage, how, |_| {})
    })
}
