//! The acquisition process: the stage's node woken by any raw device stream (lower limb), or
//! the FASTRAK on its serial port, read by the driver's own thread (upper limb).

use crate::serial::{self, TrackerStats};
use crate::{Acquisition, Config};
use exo_runtime::args::StageArgs;
use exo_runtime::node::{Triggered, run_triggered};
use exo_runtime::{StageContext, StageError, clock, run_stage, signals};
use exo_types::topology::{Pace, Profile};
use exo_types::{MonoTime, Stage, StageCounters, Telemetry};
use std::process::ExitCode;
use std::sync::{Arc, Mutex};

/// The heartbeat's view of the tracker: the parser's rejections.
struct Tracker(StageCounters);

impl Telemetry for Tracker {
    fn counters(&self) -> &StageCounters {
        &self.0
    }
}

/// The stand-alone binary's entry point.
pub fn main() -> ExitCode {
    ExitCode::from(run(exo_runtime::args::parse()))
}

/// Runs the acquisition process.
pub fn run(args: StageArgs) -> u8 {
    run_stage(Stage::Acquisition, args, |ctx| {
        let cfg: Config = ctx.section(Config::validate)?;
        match ctx.profile() {
            Profile::LowerLimb => {
                let mut stage = Acquisition::new(&cfg).map_err(StageError::invalid)?;
                let how = Triggered {
                    deadline: ctx.poll(),
                    budget_ns: None,
                };
                run_triggered(ctx, &mut stage, how, |_| {})
            }
            Profile::UpperLimb => run_tracker(ctx, &cfg),
        }
    })
}

/// The upper limb: the driver's thread reads the FASTRAK and publishes a tracker frame per
/// record; this thread reports its counts in the heartbeat (a cycle per frame) until a stop.
fn run_tracker(ctx: &StageContext, cfg: &Config) -> Result<(), StageError> {
    if ctx.spec()?.pace != Pace::Device {
        return Err(StageError::Wiring(
            "acquisition reads a device only where the table says so".into(),
        ));
    }
    // The simulated plant's emulator links its pseudo-terminal in the domain folder.
    let port = if cfg.fastrak.port.is_empty() {
        "@domain/fastrak"
    } else {
        cfg.fastrak.port.as_str()
    };
    let port = serial::resolve_port(port, ctx.domain.root());
    tracing::info!("fastrak on {}", port.display());
    let stats = Arc::new(Mutex::new(TrackerStats::default()));
    let reader = serial::spawn(cfg.fastrak.clone(), port, ctx.helper(), Arc::clone(&stats))
        .map_err(|e| StageError::runtime("cannot start the FASTRAK reader", e))?;
    let mut status = ctx.status()?;
    let mut seen = 0u64;
    let mut counts = Tracker(StageCounters::default());
    let period = (ctx.runtime.shutdown_poll_ms * 1e6) as u64;
    while !signals::requested() {
        clock::sleep_until(MonoTime(clock::now().0 + period));
        let now = clock::now();
        if let Ok(t) = stats.lock() {
            for _ in seen..t.frames {
                status.cycle(now, 0);
            }
            seen = t.frames;
            counts.0 = StageCounters::default();
            counts.0.outputs = t.frames;
            crate::fastrak_driver::rejections(&t.counters, t.jumps, &mut counts.0);
        }
        status.tick(now, &counts);
    }
    status.finish(clock::now(), &counts);
    let _ = reader.join();
    if let Ok(t) = stats.lock() {
        let c = t.counters;
        tracing::info!(
            "fastrak: {} records, {} frames, {} skipped bytes, {} malformed, {} implausible, {} inactive station, {} device errors, {} continuity jumps, {} link losses, {} opens",
            c.records,
            t.frames,
            c.skipped_bytes,
            c.malformed,
            c.implausible,
            c.inactive_station,
            c.device_errors,
            t.jumps,
            t.link_losses,
            t.opens
        );
    }
    Ok(())
}
