//! The plant process: a 1 kHz periodic loop on absolute deadlines around [`Plant`].

use crate::{Config, Inputs, Plant};
use exo_runtime::args::StageArgs;
use exo_runtime::clock::{self, Periodic};
use exo_runtime::topic::Qos;
use exo_runtime::{StageError, run_stage, signals};
use exo_types::{JointCommand, JointState, MonoTime, RawEmg, RawFootLoad, RawImu, Stage, topics};
use std::process::ExitCode;

/// The stand-alone binary's entry point.
pub fn main() -> ExitCode {
    run(exo_runtime::args::parse())
}

/// Runs the plant process.
pub fn run(args: StageArgs) -> ExitCode {
    run_stage(Stage::Plant, args, |ctx| {
        let cfg: Config = ctx.section(|c: &Config| c.validate().map_err(|e| e.to_string()))?;
        let mut plant = Plant::new(&cfg).map_err(|e| StageError::Invalid(e.to_string()))?;
        let command = ctx.subscriber::<JointCommand>(topics::JOINT_COMMAND, Qos::Latest)?;
        let mut joint_state = ctx.publisher::<JointState>(topics::JOINT_STATE)?;
        let mut imu = ctx.publisher::<RawImu>(topics::RAW_IMU)?;
        let mut foot = ctx.publisher::<RawFootLoad>(topics::RAW_FOOT)?;
        let mut emg = ctx.publisher::<RawEmg>(topics::RAW_EMG)?;
        let mut status = ctx.status()?;
        let period_ns = (1e9 / cfg.rate_hz).round() as u64;
        let start = clock::now();
        let mut periodic = Periodic::new(MonoTime(start.0 + period_ns), period_ns, period_ns / 4);
        while !signals::requested() {
            if !clock::sleep_until(periodic.next_deadline()) {
                continue; // interrupted by a signal: the loop condition decides
            }
            let now = clock::now();
            periodic.woke(now);
            let cmd = command.latest();
            let out = plant.step(
                &Inputs {
                    command: cmd.as_ref(),
                },
                now,
            );
            // The IMU first (the 120 Hz chain has four hops to go), then the joint state (the
            // joint loop has a millisecond of slack), then foot and EMG. On two cores, `exo
            // bench` measured sensor -> reference p50 about 145 µs with the joint state first
            // and about 120 µs in this order, the joint hop's p99 going from 54 to about 90 µs.
            let t = clock::now();
            if let Some(m) = out.imu {
                imu.publish(m, t);
            }
            if let Some(s) = out.joint_state {
                joint_state.publish(s, clock::now());
            }
            if let Some(m) = out.foot {
                foot.publish(m, clock::now());
            }
            if let Some(m) = out.emg {
                emg.publish(m, clock::now());
            }
            let done = clock::now();
            status.cycle(now, done.0.saturating_sub(now.0));
            periodic.done(done, 50);
            status.set_periodic(periodic.late_wakeups, periodic.overruns);
            status.tick(done, &plant);
        }
        status.finish(clock::now(), &plant);
        Ok(())
    })
}
