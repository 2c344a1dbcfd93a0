//! The acquisition process: the stage's node woken by any raw device stream (lower limb), or
//! the FASTRAK on its serial port, read by the driver's own thread (upper limb).

use crate::mti::MtiStats;
use crate::serial::{self, TrackerStats};
use crate::{Acquisition, Config};
use exo_runtime::args::StageArgs;
use exo_runtime::node::{Triggered, run_triggered, run_triggered_with};
use exo_runtime::{StageContext, StageError, clock, run_stage, signals};
use exo_types::topology::{Pace, Profile, Topic};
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
                let spec = ctx.spec()?;
                if spec.publishes(Topic::Imu) && spec.input(Topic::RawImu).is_none() {
                    return run_with_mti(ctx, &cfg, stage, how);
                }
                run_triggered(ctx, &mut stage, how, |_| {})
            }
            Profile::UpperLimb => run_tracker(ctx, &cfg),
        }
    })
}

/// The stage with its IMU on a serial port: the MTi's reader thread publishes the IMU
/// samples; the node takes the other raw streams, and its heartbeat carries the reader's
/// counts beside its own.
struct WithMti {
    stage: Acquisition,
    stats: Arc<Mutex<MtiStats>>,
    counters: StageCounters,
}

impl exo_types::topology::Node for WithMti {
    fn tick(&mut self, io: &mut dyn exo_types::topology::Io, now: MonoTime) {
        self.stage.tick_without_imu(io, now);
        self.counters = *self.stage.counters();
        if let Ok(s) = self.stats.lock() {
            self.counters.outputs += s.counters.samples;
            crate::mti_driver::rejections(&s.counters, &mut self.counters);
        }
    }
}

impl Telemetry for WithMti {
    fn counters(&self) -> &StageCounters {
        &self.counters
    }
}

fn run_with_mti(
    ctx: &StageContext,
    cfg: &Config,
    stage: Acquisition,
    how: Triggered,
) -> Result<(), StageError> {
    let port = serial::resolve_port(&cfg.mti.port, ctx.domain.root());
    tracing::info!("mti on {}", port.display());
    let stats = Arc::new(Mutex::new(MtiStats::default()));
    let reader = crate::mti::spawn(
        cfg.mti.clone(),
        (cfg.max_accel_mps2, cfg.max_gyro_radps),
        port,
        ctx.helper(),
        Arc::clone(&stats),
    )
    .map_err(|e| StageError::runtime("cannot start the MTi reader", e))?;
    let mut node = WithMti {
        stage,
        stats: Arc::clone(&stats),
        counters: StageCounters::default(),
    };
    let result = run_triggered_with(ctx, &mut node, how, &[Topic::Imu], |_| {});
    let _ = reader.join();
    if let Ok(s) = stats.lock() {
        let c = s.counters;
        tracing::info!(
            "mti: device {:08X}, {} packets, {} samples, {} lost, {} clipped, {} implausible, {} malformed, {} missing items, {} device errors, {} bad checksums, {} skipped bytes, {} handshakes, {} reply timeouts, {} silences, {} link losses, {} opens",
            s.device_id.unwrap_or(0),
            c.packets,
            c.samples,
            c.lost_packets,
            c.clipped,
            c.implausible,
            c.malformed,
            c.missing_items,
            c.device_errors,
            c.bad_checksum,
            c.skipped_bytes,
            c.configured,
            c.timeouts,
            c.silences,
            s.link_losses,
            s.opens
        );
    }
    result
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
