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
        if cfg.profile == crate::Profile::UpperLimb {
            return run_arm(ctx, &cfg);
        }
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

/// The upper-limb profile: the arm follows its exercise and the emulated FASTRAK writes its
/// records to a pseudo-terminal, one per measurement cycle, when their last byte would have
/// crossed the line; the true joint angles of every record go to `sim/arm_truth`.
fn run_arm(ctx: &exo_runtime::StageContext, cfg: &Config) -> Result<(), StageError> {
    use crate::arm::{Emulator, silent_at};
    use exo_runtime::pty::PtyMaster;
    use exo_types::{ArmState, Header, StageCounters, Telemetry};

    struct Counts(StageCounters);
    impl Telemetry for Counts {
        fn counters(&self) -> &StageCounters {
            &self.0
        }
    }

    let a = &cfg.arm;
    let f = &a.fastrak;
    let master = PtyMaster::open()
        .map_err(|e| StageError::Runtime(format!("cannot open a pseudo-terminal: {e}")))?;
    let link = match f.link.strip_prefix("@domain/") {
        Some(rest) => ctx.domain.root().join(rest),
        None => std::path::PathBuf::from(&f.link),
    };
    master
        .link(&link)
        .map_err(|e| StageError::Runtime(format!("cannot link {}: {e}", link.display())))?;
    tracing::info!(
        "FASTRAK emulator on {} (linked at {})",
        master.slave_path().display(),
        link.display()
    );
    let mut truth_pub = ctx.publisher::<ArmState>(topics::ARM_TRUTH)?;
    let mut status = ctx.status()?;
    let mut emu = Emulator::new([true, true, false, false], f.seed);
    let mut noise = crate::Noise::new(f.seed ^ 0x5eed);
    let truth = a.truth();
    let t_sw = truth.t_sw();
    let period_ns = (1e9 / f.rate_hz).round() as u64;
    let ns_per_byte = 1e10 / f64::from(f.baud);
    let start = clock::now();
    let mut periodic = Periodic::new(MonoTime(start.0 + period_ns), period_ns, period_ns / 2);
    let mut counts = Counts(StageCounters::default());
    let mut input = [0u8; 256];
    let mut bytes = Vec::with_capacity(128);
    let mut seq = 0u64;
    let mut unsent = 0u64;
    // Records wait for the line: written when their last byte would have arrived.
    let mut pending: std::collections::VecDeque<(u64, Vec<u8>)> = std::collections::VecDeque::new();
    let mut sample = |station: u8, t_ns: u64, emu: &mut Emulator, out: &mut Vec<u8>| -> ArmState {
        let t_s = MonoTime(t_ns).secs_since(start);
        let q = a.motion.at(t_s);
        let poses = exo_models::arm::sensors(&q, &truth.params, &t_sw);
        let pose = a.noise.apply(&poses[usize::from(station - 1)], &mut noise);
        emu.record(station, &pose, out);
        let mut m = ArmState::zeroed();
        m.header = Header::new(Stage::Plant, 0, t_ns);
        m.header.flags |= exo_types::flags::SIMULATED;
        m.angle_rad[..5].copy_from_slice(&q);
        m.count = 5;
        m.status = station;
        m
    };
    while !signals::requested() {
        // Sleep to the earlier of the next measurement and the next record's line time.
        let next = pending.front().map_or(periodic.next_deadline(), |(t, _)| {
            MonoTime((*t).min(periodic.next_deadline().0))
        });
        if !clock::sleep_until(next) {
            continue;
        }
        let now = clock::now();
        while let Some((t, _)) = pending.front() {
            if *t > now.0 {
                break;
            }
            if let Some((_, rec)) = pending.pop_front() {
                let mut off = 0;
                while off < rec.len() {
                    match master.write(&rec[off..]) {
                        Ok(0) => {
                            unsent += 1; // nobody reads the line: the record is lost, as on a wire
                            break;
                        }
                        Ok(n) => off += n,
                        Err(e) => return Err(StageError::Runtime(format!("pseudo-terminal: {e}"))),
                    }
                }
            }
        }
        if now < periodic.next_deadline() {
            continue;
        }
        let tick = periodic.woke(now);
        // Commands from the driver.
        let polls = match master.read(&mut input, std::time::Duration::ZERO) {
            Ok(n) => emu.input(&input[..n]),
            Err(_) => 0,
        };
        let t_s = tick.secs_since(start);
        let mut stations: Vec<u8> = Vec::with_capacity(4);
        if emu.continuous() {
            stations.extend(emu.next_station());
        }
        for _ in 0..polls {
            stations.extend(emu.active_stations());
        }
        for st in stations {
            bytes.clear();
            let mut m = sample(st, tick.0, &mut emu, &mut bytes);
            emu.corrupt(&mut bytes, &f.corruption, silent_at(&f.corruption, t_s));
            seq += 1;
            m.header.seq = seq;
            truth_pub.publish(m, clock::now());
            if !bytes.is_empty() {
                let line = (f.latency_s * 1e9 + bytes.len() as f64 * ns_per_byte) as u64;
                pending.push_back((tick.0 + line, bytes.clone()));
            }
        }
        let done = clock::now();
        status.cycle(now, done.0.saturating_sub(now.0));
        periodic.done(done, 5);
        status.set_periodic(periodic.late_wakeups, periodic.overruns);
        counts.0.outputs = emu.counters().records;
        counts.0.stale_inputs = unsent;
        status.tick(done, &counts);
    }
    let k = emu.counters();
    tracing::info!(
        "FASTRAK emulator: {} records, {} commands ({} unknown), {} flipped, {} dropped bytes, {} cut, {} silenced, {} unread",
        k.records,
        k.commands,
        k.unknown_commands,
        k.flipped,
        k.dropped,
        k.cut,
        k.silenced,
        unsent
    );
    status.finish(clock::now(), &counts);
    let _ = std::fs::remove_file(&link);
    Ok(())
}
