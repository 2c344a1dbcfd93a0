//! The acquisition process: woken by any device stream, converts and forwards every sample.

use crate::{Acquisition, Config, Inputs};
use exo_runtime::args::StageArgs;
use exo_runtime::event_loop::{self, Flow};
use exo_runtime::topic::Qos;
use exo_runtime::{StageError, clock, run_stage};
use exo_types::{EmgFrame, FootLoad, ImuSample, RawEmg, RawFootLoad, RawImu, Stage, topics};
use std::process::ExitCode;

/// The stand-alone binary's entry point.
pub fn main() -> ExitCode {
    run(exo_runtime::args::parse())
}

/// Runs the acquisition process.
pub fn run(args: StageArgs) -> ExitCode {
    run_stage(Stage::Acquisition, args, |ctx| {
        let cfg: Config = ctx.section(|c: &Config| c.validate().map_err(|e| e.to_string()))?;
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
            let done = clock::now();
            // A cycle is one IMU sample forwarded: the 120 Hz sensor rate.
            if produced {
                status.cycle(now, done.0.saturating_sub(now.0));
            }
            status.tick(done, &stage);
            Flow::Continue
        })
        .map_err(|e| StageError::Runtime(e.to_string()))?;
        status.finish(clock::now(), &stage);
        Ok(())
    })
}
