//! The fusion process: woken by each IMU sample, with the newest joint state and foot load.

use crate::arm::{ArmTracker, CalibrationFile};
use crate::{Config, Fusion, Inputs};
use exo_runtime::args::StageArgs;
use exo_runtime::event_loop::{self, Flow};
use exo_runtime::topic::Qos;
use exo_runtime::{StageError, clock, run_stage};
use exo_types::{
    ArmState, BodyState, FootLoad, ImuSample, JointState, Stage, StageCounters, Telemetry,
    TrackerFrame, topics,
};
use std::process::ExitCode;

/// The heartbeat's view: the body-state counters plus the arm tracker's.
struct Combined(StageCounters);

impl Telemetry for Combined {
    fn counters(&self) -> &StageCounters {
        &self.0
    }
}

fn add(into: &mut StageCounters, c: &StageCounters) {
    for (a, b) in into.rejections.iter_mut().zip(c.rejections) {
        *a += b;
    }
    into.stale_inputs += c.stale_inputs;
    into.outputs += c.outputs;
}

/// The stand-alone binary's entry point.
pub fn main() -> ExitCode {
    ExitCode::from(run(exo_runtime::args::parse()))
}

/// Runs the fusion process.
pub fn run(args: StageArgs) -> u8 {
    run_stage(Stage::Fusion, args, |ctx| {
        let cfg: Config = ctx.section(Config::validate)?;
        let mut stage = Fusion::new(&cfg).map_err(|e| StageError::Invalid(e.to_string()))?;
        let imu = ctx.subscriber::<ImuSample>(topics::IMU, Qos::Queue(8))?;
        let joint = ctx.subscriber::<JointState>(topics::JOINT_STATE, Qos::Latest)?;
        let foot = ctx.subscriber::<FootLoad>(topics::FOOT, Qos::Latest)?;
        let mut body = ctx.publisher::<BodyState>(topics::BODY_STATE)?;
        let mut status = ctx.status()?;
        let mut tracker = if cfg.arm.enabled() {
            let file = CalibrationFile::load(std::path::Path::new(&cfg.arm.calibration))
                .map_err(|e| StageError::Invalid(e.to_string()))?;
            tracing::info!(
                "arm tracking with {} ({} calibration)",
                cfg.arm.calibration,
                file.method
            );
            Some(
                ArmTracker::new(&cfg.arm, file.calibration)
                    .map_err(|e| StageError::Invalid(e.to_string()))?,
            )
        } else {
            None
        };
        let frames = ctx.subscriber::<TrackerFrame>(topics::TRACKER, Qos::Queue(16))?;
        let mut arm_pub = ctx.publisher::<ArmState>(topics::ARM)?;
        let mut rejected = StageCounters::default();
        let listeners: Vec<_> = if tracker.is_some() {
            vec![imu.listener(), frames.listener()]
        } else {
            vec![imu.listener()]
        };
        event_loop::run(&listeners, ctx.poll(), ctx.poll(), |now, _| {
            if let Some(t) = tracker.as_mut() {
                frames.drain(|f| {
                    let t0 = clock::now();
                    if let Some(a) = t.step(f, t0) {
                        arm_pub.publish(a, clock::now());
                        let done = clock::now();
                        status.cycle(t0, done.0.saturating_sub(t0.0));
                    }
                });
                rejected = *t.counters();
            }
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
            let mut both = Combined(*stage.counters());
            add(&mut both.0, &rejected);
            status.tick(clock::now(), &both);
            Flow::Continue
        })
        .map_err(|e| StageError::Runtime(e.to_string()))?;
        let mut both = Combined(*stage.counters());
        add(&mut both.0, &rejected);
        status.finish(clock::now(), &both);
        Ok(())
    })
}
