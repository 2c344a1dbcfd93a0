//! The acquisition process: woken by any device stream, converts and forwards every sample.

use crate::serial::{self, TrackerStats};
use crate::{Acquisition, Config, Inputs};
use exo_runtime::args::StageArgs;
use exo_runtime::event_loop::{self, Flow};
use exo_runtime::topic::Qos;
use exo_runtime::{StageError, clock, run_stage};
use exo_types::{
    EmgFrame, FootLoad, ImuSample, RawEmg, RawFootLoad, RawImu, Stage, StageCounters, Telemetry,
    topics,
};
use std::process::ExitCode;
use std::sync::{Arc, Mutex};

/// The heartbeat's view: the stage's counters plus the tracker parser's rejections.
struct Combined(StageCounters);

impl Telemetry for Combined {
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
        let mut stage = Acquisition::new(&cfg).map_err(|e| StageError::Invalid(e.to_string()))?;
        // Streams: every sample matters, so each input queues.
        let raw_imu = ctx.subscriber::<RawImu>(topics::RAW_IMU, Qos::Queue(16))?;
        let raw_foot = ctx.subscriber::<RawFootLoad>(topics::RAW_FOOT, Qos::Queue(16))?;
        let raw_emg = ctx.subscriber::<RawEmg>(topics::RAW_EMG, Qos::Queue(16))?;
        let mut imu = ctx.publisher::<ImuSample>(topics::IMU)?;
        let mut foot = ctx.publisher::<FootLoad>(topics::FOOT)?;
        let mut emg = ctx.publisher::<EmgFrame>(topics::EMG)?;
        let mut status = ctx.status()?;
        let listeners = [raw_imu.listener(), raw_foot.listener(), raw_emg.listener()];
        let tracker = Arc::new(Mutex::new(TrackerStats::default()));
        let reader = if cfg.fastrak.enabled() {
            let port = serial::resolve_port(&cfg.fastrak.port, ctx.domain.root());
            tracing::info!("fastrak on {}", port.display());
            Some(
                serial::spawn(
                    cfg.fastrak.clone(),
                    port,
                    ctx.domain.name().to_string(),
                    Arc::clone(&tracker),
                )
                .map_err(|e| {
                    StageError::Runtime(format!("cannot start the FASTRAK reader: {e}"))
                })?,
            )
        } else {
            None
        };
        let mut frames_seen = 0u64;
        let mut combined = Combined(StageCounters::default());
        event_loop::run(&listeners, ctx.poll(), ctx.poll(), |now, _| {
            let mut produced = false;
            raw_imu.drain(|m| {
                let out = stage.step(
                    &Inputs {
                        imu: Some(m),
                        ..Inputs::default()
                    },
                    now,
                );
                if let Some(s) = out.imu {
                    imu.publish(s, clock::now());
                    produced = true;
                }
            });
            // What wakes a stage first (IMU: fusion, EMG: synergy), the load cells last: fusion
            // reads them as a latest value.
            raw_emg.drain(|m| {
                if let Some(s) = stage
                    .step(
                        &Inputs {
                            emg: Some(m),
                            ..Inputs::default()
                        },
                        now,
                    )
                    .emg
                {
                    emg.publish(s, clock::now());
                }
            });
            raw_foot.drain(|m| {
                if let Some(s) = stage
                    .step(
                        &Inputs {
                            foot: Some(m),
                            ..Inputs::default()
                        },
                        now,
                    )
                    .foot
                {
                    foot.publish(s, clock::now());
                }
            });
            let done = clock::now();
            // A cycle is one IMU sample forwarded (the 120 Hz sensor rate), or, with a tracker,
            // one tracker record published (the 120 Hz shared among the stations).
            if produced {
                status.cycle(now, done.0.saturating_sub(now.0));
            }
            combined.0 = *stage.counters();
            if let Ok(t) = tracker.lock() {
                for _ in frames_seen..t.frames {
                    status.cycle(now, 0);
                }
                frames_seen = t.frames;
                crate::fastrak_driver::rejections(&t.counters, t.jumps, &mut combined.0);
            }
            status.tick(done, &combined);
            Flow::Continue
        })
        .map_err(|e| StageError::Runtime(e.to_string()))?;
        status.finish(clock::now(), &combined);
        if let Some(r) = reader {
            let _ = r.join();
            if let Ok(t) = tracker.lock() {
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
        }
        Ok(())
    })
}
