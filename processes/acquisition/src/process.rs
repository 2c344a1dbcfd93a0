//! The acquisition process: the stage's node woken by any raw device stream (lower limb), or
//! the FASTRAK on its serial port, read by the driver's own thread (upper limb).

use crate::mti::MtiStats;
use crate::node::Raw;
use crate::serial::{self, TrackerStats};
use crate::trigno::TrignoStats;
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
                let raw = Raw {
                    imu: spec.input(Topic::RawImu).is_some(),
                    emg: spec.input(Topic::RawEmg).is_some(),
                    foot: spec.input(Topic::RawFoot).is_some(),
                };
                if raw != Raw::ALL {
                    return run_with_devices(ctx, &cfg, stage, how, raw);
                }
                run_triggered(ctx, &mut stage, how, |_| {})
            }
            Profile::UpperLimb => run_tracker(ctx, &cfg),
        }
    })
}

/// The stage with some of its streams on devices: the MTi's reader publishes the IMU samples
/// (where the table has no raw IMU topic), the Trigno's the EMG frames (no raw EMG topic); the
/// node takes the raw streams still on a topic, and its heartbeat carries the readers' counts
/// beside its own.
struct WithDevices {
    stage: Acquisition,
    raw: Raw,
    mti: Option<Arc<Mutex<MtiStats>>>,
    trigno: Option<Arc<Mutex<TrignoStats>>>,
    counters: StageCounters,
}

impl exo_types::topology::Node for WithDevices {
    fn tick(&mut self, io: &mut dyn exo_types::topology::Io, now: MonoTime) {
        self.stage.tick_raw(io, now, self.raw);
        self.counters = *self.stage.counters();
        if let Some(Ok(s)) = self.mti.as_ref().map(|m| m.lock()) {
            self.counters.outputs += s.counters.samples;
            crate::mti_driver::rejections(&s.counters, &mut self.counters);
        }
        if let Some(Ok(s)) = self.trigno.as_ref().map(|m| m.lock()) {
            self.counters.outputs += s.counters.frames;
            crate::trigno_driver::rejections(&s.counters, &mut self.counters);
        }
    }
}

impl Telemetry for WithDevices {
    fn counters(&self) -> &StageCounters {
        &self.counters
    }
}

fn run_with_devices(
    ctx: &StageContext,
    cfg: &Config,
    stage: Acquisition,
    how: Triggered,
    raw: Raw,
) -> Result<(), StageError> {
    let spec = ctx.spec()?;
    let mut helpers = Vec::new();
    let mut readers = Vec::new();
    let mut node = WithDevices {
        stage,
        raw,
        mti: None,
        trigno: None,
        counters: StageCounters::default(),
    };
    if !raw.imu && spec.publishes(Topic::Imu) {
        let port = serial::resolve_port(&cfg.mti.port, ctx.domain.root());
        tracing::info!("mti on {}", port.display());
        let stats = Arc::new(Mutex::new(MtiStats::default()));
        readers.push(
            crate::mti::spawn(
                cfg.mti.clone(),
                (cfg.max_accel_mps2, cfg.max_gyro_radps),
                port,
                ctx.helper(),
                Arc::clone(&stats),
            )
            .map_err(|e| StageError::runtime("cannot start the MTi reader", e))?,
        );
        node.mti = Some(stats);
        helpers.push(Topic::Imu);
    }
    if !raw.emg && spec.publishes(Topic::Emg) {
        tracing::info!("trigno at {}", cfg.trigno.server);
        let stats = Arc::new(Mutex::new(TrignoStats::default()));
        readers.push(
            crate::trigno::spawn(
                cfg.trigno.clone(),
                ctx.domain.root().to_path_buf(),
                ctx.helper(),
                Arc::clone(&stats),
            )
            .map_err(|e| StageError::runtime("cannot start the Trigno reader", e))?,
        );
        node.trigno = Some(stats);
        helpers.push(Topic::Emg);
    }
    let result = run_triggered_with(ctx, &mut node, how, &helpers, |_| {});
    for r in readers {
        let _ = r.join();
    }
    if let Some(Ok(s)) = node.mti.as_ref().map(|m| m.lock()) {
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
    if let Some(Ok(s)) = node.trigno.as_ref().map(|m| m.lock()) {
        let c = s.counters;
        tracing::info!(
            "trigno: {:.3} Hz, {} samples in, {} out, {} frames, {} saturated, {} non-finite, {} misaligned, {} sensors missing, {} bad replies, {} connections, {} losses",
            s.rate_hz,
            c.samples_in,
            c.samples_out,
            c.frames,
            c.saturated,
            c.non_finite,
            c.misaligned,
            c.sensors_missing,
            c.bad_replies,
            c.connections,
            c.losses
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
