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
    ExitCode::from(run(exo_runtime::args::parse()))
}

/// Runs the plant process.
pub fn run(args: StageArgs) -> u8 {
    run_stage(Stage::Plant, args, |ctx| {
        let cfg: Config = ctx.section(Config::validate)?;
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
        let offset_ns = (cfg.sensor_offset_ms * 1e6).round() as u64;
        let start = clock::now();
        let mut periodic = Periodic::new(MonoTime(start.0 + period_ns), period_ns, period_ns / 4);
        while !signals::requested() {
            if !clock::sleep_until(periodic.next_deadline()) {
                continue; // interrupted by a signal: the loop condition decides
            }
            let now = clock::now();
            let deadline = periodic.woke(now);
            let cmd = command.latest();
            let out = plant.step_deferred(
                &Inputs {
                    command: cmd.as_ref(),
                },
                now,
            );
            if let Some(s) = out.joint_state {
                joint_state.publish(s, clock::now());
            }
            // The sensors `sensor_offset_ms` into the period (an absolute deadline), so the
            // 120 Hz chain and the 1 kHz joint cycle do not wake at the same instant; the IMU
            // first (the sensor chain has four hops to go), then EMG (synergy's trigger), then
            // the load cells (fusion reads them as a latest value).
            let mut idle_ns = 0;
            if plant.sensors_due() {
                if offset_ns > 0 {
                    let t = clock::now();
                    clock::sleep_until(MonoTime(deadline.0 + offset_ns));
                    idle_ns = clock::now().0.saturating_sub(t.0);
                }
                let s = plant.sensors(clock::now());
                if let Some(m) = s.imu {
                    imu.publish(m, clock::now());
                }
                if let Some(m) = s.emg {
                    emg.publish(m, clock::now());
                }
                if let Some(m) = s.foot {
                    foot.publish(m, clock::now());
                }
            }
            let done = clock::now();
            // The work, not the wait for the sensor phase.
            status.cycle(now, done.0.saturating_sub(now.0).saturating_sub(idle_ns));
            periodic.done(done, 50);
            status.set_periodic(periodic.late_wakeups, periodic.overruns);
            status.tick(done, &plant);
        }
        status.finish(clock::now(), &plant);
        Ok(())
    })
}

/// The upper-limb profile: the arm follows its exercise and the emulated FASTRAK writes its
/// records to a pseudo-terminal; the true joint angles of every record go to `sim/arm_truth`.
fn run_arm(ctx: &exo_runtime::StageContext, cfg: &Config) -> Result<(), StageError> {
    use exo_runtime::pty::PtyMaster;
    use exo_types::{ArmState, StageCounters, Telemetry};

    struct Counts(StageCounters);
    impl Telemetry for Counts {
        fn counters(&self) -> &StageCounters {
            &self.0
        }
    }

    let f = &cfg.arm.fastrak;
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
    // The 7-DoF arm under the joint stage's torques, in its own 1 kHz thread and node.
    let exo7 = if cfg.arm.exo7.enabled {
        let (e, domain) = (cfg.arm.exo7.clone(), ctx.domain.name().to_string());
        Some(
            std::thread::Builder::new()
                .name("exo7".into())
                .spawn(move || {
                    if let Err(e) = serve_exo7(&e, &domain) {
                        tracing::error!("7-DoF arm stopped: {e}");
                    }
                })
                .map_err(|e| StageError::Runtime(format!("cannot start the 7-DoF arm: {e}")))?,
        )
    } else {
        None
    };
    let mut truth_pub = ctx.publisher::<ArmState>(topics::ARM_TRUTH)?;
    let mut status = ctx.status()?;
    let mut counts = Counts(StageCounters::default());
    let k = serve_fastrak(
        &master,
        &cfg.arm,
        &signals::requested,
        &mut |m| {
            truth_pub.publish(m, clock::now());
        },
        &mut |cycle| {
            status.cycle(cycle.woke, cycle.done.0.saturating_sub(cycle.woke.0));
            status.set_periodic(cycle.late_wakeups, cycle.overruns);
            counts.0.outputs = cycle.counters.records;
            counts.0.stale_inputs = cycle.unread;
            status.tick(cycle.done, &counts);
        },
    )
    .map_err(|e| StageError::Runtime(format!("pseudo-terminal: {e}")))?;
    tracing::info!(
        "FASTRAK emulator: {} records, {} commands ({} unknown), {} flipped, {} dropped bytes, {} cut, {} silenced",
        k.records,
        k.commands,
        k.unknown_commands,
        k.flipped,
        k.dropped,
        k.cut,
        k.silenced
    );
    status.finish(clock::now(), &counts);
    let _ = std::fs::remove_file(&link);
    if let Some(t) = exo7 {
        let _ = t.join();
    }
    Ok(())
}

/// The simulated 7-DoF arm: each millisecond, the newest torque command if the drives accept it
/// (fresh, `Track` or `SafeHold`, seven finite torques), else zero torque and the brake; one
/// dynamics step; the joint state published.
fn serve_exo7(e: &crate::arm::Exo7Config, domain: &str) -> anyhow::Result<()> {
    use exo_models::kinematics::arm7::{ArmDynamics, JOINTS};
    use exo_types::{Header, JointCommand, JointMode, JointState, drive};

    let d = exo_runtime::domain::Domain::new(domain)?;
    let node = d.node("exo-plant-exo7")?;
    let command = exo_runtime::topic::SubscriberPort::<JointCommand>::new(
        &node,
        topics::JOINT_COMMAND,
        Qos::Latest,
    )?;
    let mut state =
        exo_runtime::topic::PublisherPort::<JointState>::new(&node, topics::JOINT_STATE)?;
    let model = ArmDynamics::default();
    let mut q = e.initial_rad;
    let mut qd = [0.0; JOINTS];
    let period_ns = (1e9 / e.rate_hz).round() as u64;
    let dt = period_ns as f64 * 1e-9;
    let start = clock::now();
    let mut periodic = Periodic::new(MonoTime(start.0 + period_ns), period_ns, period_ns / 4);
    let mut newest: Option<(JointCommand, MonoTime)> = None;
    let timeout_ns = (e.drive_timeout_ms * 1e6) as u64;
    let mut seq = 0u64;
    while !signals::requested() {
        if !clock::sleep_until(periodic.next_deadline()) {
            continue;
        }
        let now = clock::now();
        let tick = periodic.woke(now);
        if let Some(c) = command.latest()
            && newest.is_none_or(|(n, _)| n.header.seq != c.header.seq)
        {
            newest = Some((c, now));
        }
        let mut flags = 0u32;
        let mut applied = [0.0; JOINTS];
        let accepted = newest.filter(|(c, rx)| {
            now.0.saturating_sub(rx.0) <= timeout_ns
                && usize::from(c.count) == JOINTS
                && matches!(
                    JointMode::try_from(c.mode),
                    Ok(JointMode::Track | JointMode::SafeHold)
                )
                && c.torque_nm[..JOINTS].iter().all(|t| t.is_finite())
        });
        match accepted {
            Some((c, _)) => {
                applied.copy_from_slice(&c.torque_nm[..JOINTS]);
                flags |= drive::ENABLED;
            }
            None => {
                flags |= drive::BRAKE;
                if newest.is_some() {
                    flags |= drive::COMMAND_TIMEOUT;
                }
                for i in 0..JOINTS {
                    applied[i] = -e.brake_nms * qd[i];
                }
            }
        }
        model.step(&mut q, &mut qd, &applied, dt);
        seq += 1;
        let mut s = JointState::zeroed();
        s.header = Header::new(Stage::Plant, seq, tick.0);
        s.header.flags |= exo_types::flags::SIMULATED;
        s.angle_rad[..JOINTS].copy_from_slice(&q);
        s.velocity_radps[..JOINTS].copy_from_slice(&qd);
        s.torque_nm[..JOINTS].copy_from_slice(&applied);
        if let Some((c, rx)) = newest {
            s.command_seq = c.header.seq;
            s.command_rx_ns = rx.0;
        }
        s.drive_flags = flags;
        s.count = JOINTS as u8;
        state.publish(s, clock::now());
        periodic.done(clock::now(), 50);
    }
    Ok(())
}

/// One measurement cycle of [`serve_fastrak`], for the caller's heartbeat.
#[derive(Clone, Copy, Debug)]
pub struct EmulatorCycle {
    /// When the cycle woke.
    pub woke: MonoTime,
    /// When it finished.
    pub done: MonoTime,
    /// Late wake-ups so far.
    pub late_wakeups: u64,
    /// Overruns so far.
    pub overruns: u64,
    /// The emulator's counters.
    pub counters: crate::arm::EmulatorCounters,
    /// Records nobody read (the line's buffer was full).
    pub unread: u64,
}

/// Runs the emulated FASTRAK on `master` until `stop()`: each measurement cycle (absolute
/// deadlines at `rate_hz`) samples the next active station at the arm's pose and queues its
/// record, written when its last byte would have crossed the line (`latency_s` plus the bytes
/// at `baud`); commands from the host are read every cycle. `truth` gets the true angles of
/// every record (`status` = station, origin = sample time); `cycle` is called once per cycle.
pub fn serve_fastrak(
    master: &exo_runtime::pty::PtyMaster,
    a: &crate::arm::ArmConfig,
    stop: &dyn Fn() -> bool,
    truth: &mut dyn FnMut(exo_types::ArmState),
    cycle: &mut dyn FnMut(EmulatorCycle),
) -> std::io::Result<crate::arm::EmulatorCounters> {
    use crate::arm::{Emulator, silent_at};
    use exo_types::{ArmState, Header};

    let f = &a.fastrak;
    let mut emu = Emulator::new([true, true, false, false], f.seed);
    let mut noise = crate::Noise::new(f.seed ^ 0x5eed);
    let cal = a.truth();
    let t_sw = cal.t_sw();
    let period_ns = (1e9 / f.rate_hz).round() as u64;
    let ns_per_byte = 1e10 / f64::from(f.baud);
    let start = clock::now();
    let mut periodic = Periodic::new(MonoTime(start.0 + period_ns), period_ns, period_ns / 2);
    let mut input = [0u8; 256];
    let mut bytes = Vec::with_capacity(128);
    let mut seq = 0u64;
    let mut unread = 0u64;
    let mut pending: std::collections::VecDeque<(u64, Vec<u8>)> = std::collections::VecDeque::new();
    while !stop() {
        let next = pending.front().map_or(periodic.next_deadline(), |(t, _)| {
            MonoTime((*t).min(periodic.next_deadline().0))
        });
        if !clock::sleep_until(next) {
            continue;
        }
        let now = clock::now();
        while pending.front().is_some_and(|(t, _)| *t <= now.0) {
            let Some((_, rec)) = pending.pop_front() else {
                break;
            };
            let mut off = 0;
            while off < rec.len() {
                match master.write(&rec[off..])? {
                    0 => {
                        unread += 1; // nobody reads the line: lost, as on a wire
                        break;
                    }
                    n => off += n,
                }
            }
        }
        if now < periodic.next_deadline() {
            continue;
        }
        let tick = periodic.woke(now);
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
            let q = a.motion.at(t_s);
            let pose = crate::arm::sensor_pose(&cal, &t_sw, &q, st, &a.noise, &mut noise);
            emu.record(st, &pose, &mut bytes);
            emu.corrupt(&mut bytes, &f.corruption, silent_at(&f.corruption, t_s));
            seq += 1;
            let mut m = ArmState::zeroed();
            m.header = Header::new(Stage::Plant, seq, tick.0);
            m.header.flags |= exo_types::flags::SIMULATED;
            m.angle_rad[..5].copy_from_slice(&q);
            m.count = 5;
            m.status = st;
            truth(m);
            if !bytes.is_empty() {
                let line = (f.latency_s * 1e9 + bytes.len() as f64 * ns_per_byte) as u64;
                pending.push_back((tick.0 + line, bytes.clone()));
            }
        }
        let done = clock::now();
        periodic.done(done, 5);
        cycle(EmulatorCycle {
            woke: now,
            done,
            late_wakeups: periodic.late_wakeups,
            overruns: periodic.overruns,
            counters: emu.counters(),
            unread,
        });
    }
    Ok(emu.counters())
}
