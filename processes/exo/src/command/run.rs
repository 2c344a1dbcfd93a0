//! `exo run`: launch the six stage processes, supervise them, stop them in order, summarise.
//!
//! - Children are `exo stage NAME --domain D [--config F]`, each in its own process group so a
//!   Ctrl-C reaches only the supervisor, which then stops the chain in order (outer loop first,
//!   the joint loop and the plant last).
//! - A crashed or frozen stage is reported and restarted (up to `runtime.max_restarts`); the
//!   joint stage is never restarted: its drives have already disabled torque, and the run ends
//!   with exit status 1.
//! - After a restart, once every stage's heartbeat is fresh, the supervisor sends the joint
//!   stage the explicit `Reenable` it needs to leave its safe hold.

use crate::cli::{Cli, Format, RunArgs};
use crate::summary::{Fault, ProcessSummary, RunSummary, SafetyEvent, rejection_names};
use anyhow::Context;
use exo_cartesian::ExerciseScore;
use exo_chain::config::ExoConfig;
use exo_chain::report::{SignalRow, write_csv};
use exo_models::body::support::SupportBox;
use exo_runtime::clock;
use exo_runtime::domain::Domain;
use exo_runtime::process::exit;
use exo_runtime::signals;
use exo_runtime::topic::{PublisherPort, Qos, SubscriberPort};
use exo_types::{
    BodyState, Command, ControlCommand, Header, JointCommand, JointMode, JointReference, MonoTime,
    PatientIntent, ProcessStatus, Stage, TaskState, rt, topics,
};
use std::collections::{BTreeMap, VecDeque};
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::PathBuf;
use std::process::{Child, Stdio};

const TICK_NS: u64 = 20_000_000;

pub(crate) struct Running {
    pub(crate) child: Child,
    pub(crate) pid: u32,
    started: MonoTime,
}

pub(crate) struct StageSlot {
    pub(crate) stage: Stage,
    pub(crate) running: Option<Running>,
    restarts: u32,
    pub(crate) pids: Vec<u32>,
    /// Newest status per pid.
    pub(crate) status: BTreeMap<u32, ProcessStatus>,
    pub(crate) status_seen_at: Option<MonoTime>,
    /// Index in `faults` of the freeze being handled (the process was killed for it).
    frozen: Option<usize>,
}

pub(crate) struct Supervisor {
    pub(crate) exe: PathBuf,
    pub(crate) domain: String,
    pub(crate) config: Option<PathBuf>,
    pub(crate) verbose: u8,
    pub(crate) slots: Vec<StageSlot>,
    pub(crate) faults: Vec<Fault>,
    pub(crate) t0: MonoTime,
}

impl StageSlot {
    /// A slot for `stage`, nothing started yet.
    pub(crate) fn new(stage: Stage) -> Self {
        Self {
            stage,
            running: None,
            restarts: 0,
            pids: Vec::new(),
            status: BTreeMap::new(),
            status_seen_at: None,
            frozen: None,
        }
    }
}

impl Supervisor {
    pub(crate) fn spawn(&mut self, i: usize, now: MonoTime) -> anyhow::Result<()> {
        let stage = self.slots[i].stage;
        let mut cmd = std::process::Command::new(&self.exe);
        cmd.arg("stage")
            .arg(stage.lower())
            .arg("--domain")
            .arg(&self.domain);
        if let Some(c) = &self.config {
            cmd.arg("--config").arg(c);
        }
        if self.verbose > 0 {
            cmd.arg(format!("-{}", "v".repeat(usize::from(self.verbose))));
        } else if std::env::var_os("RUST_LOG").is_none() {
            cmd.env("RUST_LOG", "warn");
        }
        cmd.stdin(Stdio::null()).process_group(0);
        let child = cmd
            .spawn()
            .with_context(|| format!("cannot start {} {}", self.exe.display(), stage.lower()))?;
        let pid = child.id();
        let slot = &mut self.slots[i];
        slot.pids.push(pid);
        slot.running = Some(Running {
            child,
            pid,
            started: now,
        });
        slot.status_seen_at = None;
        slot.frozen = None;
        Ok(())
    }

    /// Stops the running stages in `order` and takes each one's last heartbeat from
    /// `status_subs` (one per slot, in slot order).
    pub(crate) fn stop_and_collect(
        &mut self,
        order: &[Stage],
        status_subs: &[SubscriberPort<ProcessStatus>],
    ) {
        self.stop_in_order(order);
        for (i, sub) in status_subs.iter().enumerate() {
            sub.drain(|s| {
                self.slots[i].status.insert(s.pid, *s);
            });
        }
    }

    /// Stops the running stages in `order`: SIGTERM, then SIGKILL after 1 s.
    fn stop_in_order(&mut self, order: &[Stage]) {
        for st in order {
            if let Some(slot) = self.slots.iter_mut().find(|s| s.stage == *st)
                && let Some(mut r) = slot.running.take()
            {
                signal(r.pid, libc::SIGTERM);
                let until = clock::now().plus_secs(1.0);
                loop {
                    if let Ok(Some(_)) = r.child.try_wait() {
                        break;
                    }
                    if clock::now() > until {
                        signal(r.pid, libc::SIGKILL);
                        let _ = r.child.wait();
                        break;
                    }
                    clock::sleep_until(clock::now().plus_secs(0.005));
                }
            }
        }
    }

    fn pids(&self) -> Vec<(Stage, u32)> {
        self.slots
            .iter()
            .filter_map(|s| s.running.as_ref().map(|r| (s.stage, r.pid)))
            .collect()
    }

    fn at_s(&self, t: MonoTime) -> f64 {
        t.secs_since(self.t0)
    }
}

pub(crate) fn signal(pid: u32, sig: i32) {
    // SAFETY: plain syscall; a stale pid only yields ESRCH.
    unsafe {
        libc::kill(pid as i32, sig);
    }
}

pub(crate) fn describe(status: std::process::ExitStatus) -> String {
    match (status.code(), status.signal()) {
        (Some(c), _) => format!("exited with status {c}"),
        (None, Some(s)) => format!("killed by signal {s}"),
        _ => "ended".to_string(),
    }
}

fn nominal_hz(cfg: &ExoConfig, stage: Stage) -> f64 {
    if cfg.runtime.profile == exo_types::topology::Profile::UpperLimb {
        // The tracker's stages at its record rate, the arm's loops at theirs.
        return match stage {
            Stage::Joint => cfg.plant.arm.exo7.rate_hz,
            Stage::Cartesian => cfg.cartesian.arm_rate_hz,
            _ => cfg.plant.arm.fastrak.rate_hz,
        };
    }
    match stage {
        Stage::Plant => cfg.plant.rate_hz,
        Stage::Joint => cfg.joint.rate_hz,
        _ => cfg.plant.sensor_rate_hz,
    }
}

pub(crate) fn process_summary(cfg: &ExoConfig, slot: &StageSlot) -> ProcessSummary {
    let mut p = ProcessSummary {
        stage: slot.stage.lower().to_string(),
        pids: slot.pids.clone(),
        nominal_hz: nominal_hz(cfg, slot.stage),
        restarts: slot.restarts,
        ..ProcessSummary::default()
    };
    let mut span = 0.0;
    let mut counted = 0u64;
    let mut rej = [0u64; exo_types::REJECT_REASONS];
    let mut rt_bits = 0u16;
    for s in slot.status.values() {
        p.cycles += s.cycles;
        if s.cycles > 1 {
            span += MonoTime(s.last_cycle_ns).secs_since(MonoTime(s.first_cycle_ns));
            counted += s.cycles - 1;
        }
        p.late_wakeups += s.late_wakeups;
        p.deadline_misses += s.overruns;
        p.stale_inputs += s.stale_inputs;
        p.limited += s.limited;
        p.max_work_us = p.max_work_us.max(s.max_work_ns as f64 / 1e3);
        for (a, b) in rej.iter_mut().zip(s.rejections) {
            *a += b;
        }
        rt_bits |= s.rt_applied;
    }
    p.rejections = rejection_names(&rej);
    p.rate_hz = if span > 0.0 {
        counted as f64 / span
    } else {
        0.0
    };
    p.rate_within_2_percent = (p.rate_hz - p.nominal_hz).abs() <= 0.02 * p.nominal_hz;
    for (bit, name) in [
        (rt::SCHED_FIFO, "SCHED_FIFO"),
        (rt::MLOCKALL, "mlockall"),
        (rt::AFFINITY, "affinity"),
    ] {
        if rt_bits & bit != 0 {
            p.realtime.push(name.to_string());
        }
    }
    p
}

/// Runs the subcommand; returns the process exit status.
pub fn execute(cli: &Cli, args: &RunArgs) -> anyhow::Result<super::Outcome> {
    run(cli, args)
}

/// What a caller of [`run_observed`] sees of a run besides its summary: every message the
/// supervisor drains, and the stage processes' pids when the chain is up and when it stops.
pub trait RunObserver {
    /// A joint reference.
    fn reference(&mut self, _r: &JointReference) {}
    /// A torque command.
    fn command(&mut self, _c: &JointCommand) {}
    /// A joint state (the drive side's view).
    fn state(&mut self, _s: &exo_types::JointState) {}
    /// A patient intent.
    fn intent(&mut self, _i: &PatientIntent) {}
    /// A task state.
    fn task(&mut self, _t: &TaskState) {}
    /// Every stage is up: their pids.
    fn chain_up(&mut self, _pids: &[(Stage, u32)]) {}
    /// The run is about to stop the stages: their pids.
    fn stopping(&mut self, _pids: &[(Stage, u32)]) {}
}

struct Quiet;
impl RunObserver for Quiet {}

fn run(cli: &Cli, args: &RunArgs) -> anyhow::Result<u8> {
    if args.profile == crate::cli::RunProfile::UpperLimb {
        return super::run_arm::run(cli, args);
    }
    let (code, summary) = run_observed(cli, args, &mut Quiet)?;
    if let Some(summary) = summary {
        match args.format {
            Format::Json => println!("{}", serde_json::to_string_pretty(&summary)?),
            Format::Table => summary.print(),
        }
    }
    Ok(code)
}

/// Runs the chain as `exo run` does, telling `obs` what it sees; returns the exit status and
/// the summary (none when the configuration was refused). Writes `--report` files.
pub fn run_observed(
    cli: &Cli,
    args: &RunArgs,
    obs: &mut dyn RunObserver,
) -> anyhow::Result<(u8, Option<RunSummary>)> {
    if args.scenario.is_some() && cli.config.is_some() {
        eprintln!("error: give either --scenario or --config, not both");
        return Ok((exit::CONFIG, None));
    }
    let loaded = match &args.scenario {
        Some(name) => exo_chain::scenario::text(name)
            .and_then(|(origin, t)| ExoConfig::parse(&t, &origin).map(|c| (c, Some(t)))),
        None => ExoConfig::load(cli.config.as_deref()).map(|c| (c, None)),
    };
    let (mut cfg, mut scenario_text) = match loaded {
        Ok(c) => c,
        Err(e) => {
            eprintln!("error: {e:#}");
            return Ok((exit::CONFIG, None));
        }
    };
    if let Some(m) = &args.model {
        // The children get the effective configuration, with the model's absolute path.
        let abs = std::fs::canonicalize(m).unwrap_or_else(|_| m.clone());
        cfg.synergy.model = abs.display().to_string();
        if let Err(e) = exo_synergy::Synergy::from_config(&cfg.synergy) {
            eprintln!("error: --model {}: {e}", m.display());
            return Ok((exit::CONFIG, None));
        }
        scenario_text = Some(cfg.to_toml()?);
    }
    if let Some(d) = args.duration
        && !(d.is_finite() && d > 0.0)
    {
        eprintln!("error: --duration {d} (must be > 0 seconds)");
        return Ok((exit::CONFIG, None));
    }
    signals::install();
    let domain_name = cli
        .domain
        .clone()
        .unwrap_or_else(|| format!("run{}", std::process::id()));
    let domain = Domain::new(&domain_name)?;
    domain.remove_leftovers();
    eprintln!(
        "exo run: domain {domain_name} (`exo --domain {domain_name} set ...` changes its therapist settings)"
    );
    let exe = std::env::current_exe().context("cannot locate the exo executable")?;
    // A scenario reaches the children as a config file in the domain's folder.
    let config_path = match scenario_text {
        Some(t) => {
            std::fs::create_dir_all(domain.root()).context("cannot create the domain folder")?;
            let p = domain.root().join("scenario.toml");
            std::fs::write(&p, t).with_context(|| format!("{}: cannot write", p.display()))?;
            Some(p)
        }
        None => cli.config.clone(),
    };

    let node = domain.node("exo-supervisor")?;
    let mut status_subs = Vec::new();
    for st in Stage::PROCESSES {
        status_subs.push(SubscriberPort::<ProcessStatus>::new(
            &node,
            &topics::status(st),
            Qos::Queue(32),
        )?);
    }
    let tasks = SubscriberPort::<TaskState>::new(&node, topics::TASK_STATE, Qos::Queue(64))?;
    let bodies = SubscriberPort::<BodyState>::new(&node, topics::BODY_STATE, Qos::Queue(64))?;
    let references =
        SubscriberPort::<JointReference>::new(&node, topics::JOINT_REFERENCE, Qos::Queue(64))?;
    let commands =
        SubscriberPort::<JointCommand>::new(&node, topics::JOINT_COMMAND, Qos::Queue(128))?;
    // The drive side's view (safety layer 2): when did the drives stop applying torque?
    let drive_states =
        SubscriberPort::<exo_types::JointState>::new(&node, topics::JOINT_STATE, Qos::Queue(128))?;
    let mut control = PublisherPort::<ControlCommand>::new(&node, topics::CONTROL)?;
    let intents = SubscriberPort::<PatientIntent>::new(&node, topics::INTENT, Qos::Queue(64))?;

    let mut sup = Supervisor {
        exe,
        domain: domain_name.clone(),
        config: config_path,
        verbose: cli.verbose,
        slots: Stage::PROCESSES
            .iter()
            .map(|&s| StageSlot::new(s))
            .collect(),
        faults: Vec::new(),
        t0: clock::now(),
    };
    // Every stage but the plant first, and the plant (the 1 kHz drive side) once they have
    // reported in (or after 3 s): five processes initialising at once stalled the young joint
    // loop by more than the drives' 2.5 ms command timeout in about one start in five.
    let plant = sup.slots.iter().position(|s| s.stage == Stage::Plant);
    for i in (0..sup.slots.len()).filter(|i| Some(*i) != plant) {
        sup.spawn(i, clock::now())?;
    }
    let wait_until = clock::now().plus_secs(3.0);
    while clock::now() < wait_until && !signals::requested() {
        for (i, sub) in status_subs.iter().enumerate() {
            sub.drain(|s| {
                if sup.slots[i]
                    .running
                    .as_ref()
                    .is_some_and(|r| r.pid == s.pid)
                {
                    sup.slots[i].status_seen_at = Some(clock::now());
                }
            });
        }
        let others_up = sup
            .slots
            .iter()
            .enumerate()
            .all(|(i, s)| Some(i) == plant || s.status_seen_at.is_some());
        if others_up {
            break;
        }
        clock::sleep_until(clock::now().plus_secs(0.01));
    }
    if let Some(i) = plant {
        sup.spawn(i, clock::now())?;
    }
    eprintln!(
        "exo run: domain {domain_name}: started {}",
        sup.slots
            .iter()
            .map(|s| format!(
                "{} (pid {})",
                s.stage.lower(),
                s.pids.last().copied().unwrap_or(0)
            ))
            .collect::<Vec<_>>()
            .join(", ")
    );

    let mut score = ExerciseScore::new(
        SupportBox {
            x_min: cfg.cartesian.support_x_m[0],
            x_max: cfg.cartesian.support_x_m[1],
            ..SupportBox::THESIS
        },
        cfg.joint.hold_duration_s,
        cfg.cartesian.exercise.duration_s,
    );
    let mut rows: Vec<SignalRow> = Vec::new();
    let mut recent_bodies: VecDeque<BodyState> = VecDeque::with_capacity(256);
    let mut last_reference: Option<JointReference> = None;
    // Publish times of recent references, to age each joint-mode change exactly.
    let mut reference_times: VecDeque<u64> = VecDeque::with_capacity(64);
    let mut last_command: Option<JointCommand> = None;
    let mut mode = JointMode::Inactive;
    let mut drive_enabled = false;
    let mut last_command_pub_ns = 0u64;
    let mut safety: Vec<SafetyEvent> = Vec::new();
    let mut peak_torque: f64 = 0.0;
    // Sensor sample (IMU origin) → joint reference publish, and joint state → command publish.
    let mut sensor_to_reference = crate::bench::new_histogram();
    let mut state_to_command = crate::bench::new_histogram();
    let mut reenables = 0u32;
    let mut last_reenable = MonoTime(0);
    let mut last_restart = MonoTime(0);
    let heartbeat_timeout_s = cfg.runtime.heartbeat_timeout_ms * 1e-3;
    let stall_s = 2.5 / cfg.runtime.heartbeat_hz;
    let startup_deadline = clock::now().plus_secs(10.0);
    let mut chain_up: Option<MonoTime> = None;
    let run_for = args.duration.unwrap_or(cfg.cartesian.exercise.duration_s);
    let mut stop_reason = String::new();
    let mut failure_recorded = false;
    let mut failed = false;
    let mut next = clock::now();

    loop {
        next = MonoTime(next.0 + TICK_NS);
        clock::sleep_until(next);
        let now = clock::now();
        if signals::count() >= 2 {
            for s in &sup.slots {
                if let Some(r) = &s.running {
                    signal(r.pid, libc::SIGKILL);
                }
            }
            eprintln!("exo run: aborted (second interrupt)");
            domain.remove_leftovers();
            return Ok((exit::ABORTED, None));
        }
        if signals::requested() {
            stop_reason = "interrupted (Ctrl-C or SIGTERM)".into();
            break;
        }

        // Heartbeats. A gap of more than 2.5 heartbeat periods from a process that then goes
        // on (a stall shorter than the freeze timeout: SIGSTOP/SIGCONT, a long page fault) is a
        // fault too: reported, not acted on.
        let t0 = sup.t0;
        for (i, sub) in status_subs.iter().enumerate() {
            let mut stalls = Vec::new();
            sub.drain(|s| {
                let slot = &mut sup.slots[i];
                let previous = slot.status.insert(s.pid, *s);
                if slot.running.as_ref().is_some_and(|r| r.pid == s.pid) {
                    slot.status_seen_at = Some(now);
                    if let Some(p) = previous {
                        let gap_s =
                            MonoTime(s.header.publish_ns).secs_since(MonoTime(p.header.publish_ns));
                        if gap_s > stall_s && slot.frozen.is_none() {
                            stalls.push(Fault {
                                stage: slot.stage.lower().to_string(),
                                pid: s.pid,
                                what: format!(
                                    "stalled (no heartbeat for {:.0} ms), then resumed",
                                    gap_s * 1e3
                                ),
                                at_s: MonoTime(s.header.publish_ns).secs_since(t0),
                                restarted: false,
                                recovered: false,
                            });
                        }
                    }
                }
            });
            for f in stalls {
                eprintln!(
                    "exo run: {} (pid {}) {} at {:.3} s",
                    f.stage, f.pid, f.what, f.at_s
                );
                sup.faults.push(f);
            }
        }
        if chain_up.is_none() {
            if sup.slots.iter().all(|s| s.status_seen_at.is_some()) {
                chain_up = Some(now);
                sup.t0 = now;
                obs.chain_up(&sup.pids());
            } else if now > startup_deadline {
                stop_reason = "the chain did not come up within 10 s".into();
                failed = true;
                break;
            }
        }

        // Recorder.
        bodies.drain(|b| {
            if recent_bodies.len() == recent_bodies.capacity() {
                recent_bodies.pop_front();
            }
            recent_bodies.push_back(*b);
        });
        references.drain(|r| {
            obs.reference(r);
            last_reference = Some(*r);
            let _ = sensor_to_reference.record(
                r.header
                    .publish_ns
                    .saturating_sub(r.header.origin_ns)
                    .max(1),
            );
            if reference_times.len() == reference_times.capacity() {
                reference_times.pop_front();
            }
            reference_times.push_back(r.header.publish_ns);
        });
        commands.drain(|c| {
            obs.command(c);
            if c.header.origin_ns > 0 {
                let _ = state_to_command.record(
                    c.header
                        .publish_ns
                        .saturating_sub(c.header.origin_ns)
                        .max(1),
                );
            }
            for t in &c.torque_nm[..usize::from(c.count).min(3)] {
                peak_torque = peak_torque.max(t.abs());
            }
            if let Ok(m) = JointMode::try_from(c.mode) {
                let after_start =
                    mode != JointMode::Inactive && mode != JointMode::Hold || m != JointMode::Track;
                if m != mode
                    && matches!(m, JointMode::SafeHold | JointMode::Fault | JointMode::Track)
                    && after_start
                {
                    let at = c.header.publish_ns;
                    let last_ref = reference_times
                        .iter()
                        .rev()
                        .find(|t| **t <= at)
                        .copied()
                        .unwrap_or(0);
                    safety.push(SafetyEvent {
                        mode: m.name().to_string(),
                        at_s: MonoTime(at).secs_since(sup.t0),
                        after_last_reference_ms: MonoTime(at).secs_since(MonoTime(last_ref)) * 1e3,
                    });
                }
                mode = m;
            }
            last_command = Some(*c);
            last_command_pub_ns = c.header.publish_ns;
        });
        drive_states.drain(|s| {
            obs.state(s);
            let enabled = s.drive_flags & exo_types::drive::ENABLED != 0;
            if drive_enabled && !enabled {
                let at = s.header.origin_ns;
                safety.push(SafetyEvent {
                    mode: if s.drive_flags & exo_types::drive::COMMAND_TIMEOUT != 0 {
                        "DrivesDisabled (command timeout)".to_string()
                    } else {
                        "DrivesDisabled".to_string()
                    },
                    at_s: MonoTime(at).secs_since(sup.t0),
                    after_last_reference_ms: MonoTime(at).secs_since(MonoTime(last_command_pub_ns))
                        * 1e3,
                });
            }
            drive_enabled = enabled;
        });
        intents.drain(|i| obs.intent(i));
        tasks.drain(|t| {
            obs.task(t);
            score.add(t);
            let (angle, velocity) = recent_bodies
                .iter()
                .rev()
                .find(|b| b.header.origin_ns == t.header.origin_ns)
                .map(|b| {
                    (
                        [b.angle_rad[0], b.angle_rad[1], b.angle_rad[2]],
                        [
                            b.velocity_radps[0],
                            b.velocity_radps[1],
                            b.velocity_radps[2],
                        ],
                    )
                })
                .unwrap_or_default();
            rows.push(SignalRow::new(
                t,
                last_reference.as_ref(),
                last_command.as_ref(),
                angle,
                velocity,
            ));
        });

        // Children: crashes, freezes, restarts.
        for i in 0..sup.slots.len() {
            let stage = sup.slots[i].stage;
            let exited = match sup.slots[i].running.as_mut() {
                Some(r) => r.child.try_wait().ok().flatten().map(|st| (r.pid, st)),
                None => None,
            };
            if let Some((pid, st)) = exited {
                sup.slots[i].running = None;
                let can_restart =
                    stage != Stage::Joint && sup.slots[i].restarts < cfg.runtime.max_restarts;
                let at_s = sup.at_s(now);
                match sup.slots[i]
                    .frozen
                    .take()
                    .and_then(|k| sup.faults.get_mut(k))
                {
                    // The supervisor killed it for a freeze: one fault, not two.
                    Some(f) => f.restarted = can_restart,
                    None => {
                        sup.faults.push(Fault {
                            stage: stage.lower().to_string(),
                            pid,
                            what: describe(st),
                            at_s,
                            restarted: can_restart,
                            recovered: false,
                        });
                        eprintln!(
                            "exo run: {} (pid {pid}) {} at {at_s:.3} s",
                            stage.lower(),
                            describe(st)
                        );
                    }
                }
                if can_restart {
                    sup.slots[i].restarts += 1;
                    sup.spawn(i, now)?;
                    last_restart = now;
                    eprintln!(
                        "exo run: restarted {} (pid {})",
                        stage.lower(),
                        sup.slots[i].pids.last().copied().unwrap_or(0)
                    );
                } else {
                    stop_reason = if stage == Stage::Joint {
                        "the joint stage failed; it is never restarted (the drives disabled torque)"
                            .into()
                    } else {
                        format!("{} failed and its restart budget is spent", stage.lower())
                    };
                    failed = true;
                }
                continue;
            }
            let slot = &mut sup.slots[i];
            if let (Some(r), Some(seen)) = (&slot.running, slot.status_seen_at) {
                let age = now.secs_since(seen);
                if age > heartbeat_timeout_s && slot.frozen.is_none() {
                    slot.frozen = Some(sup.faults.len());
                    let at_s = now.secs_since(sup.t0);
                    eprintln!(
                        "exo run: {} (pid {}) frozen: no heartbeat for {:.0} ms; killing it",
                        stage.lower(),
                        r.pid,
                        age * 1e3
                    );
                    sup.faults.push(Fault {
                        stage: stage.lower().to_string(),
                        pid: r.pid,
                        what: format!("frozen (no heartbeat for {:.0} ms), killed", age * 1e3),
                        at_s,
                        restarted: false,
                        recovered: false,
                    });
                    signal(r.pid, libc::SIGKILL);
                }
            } else if let Some(r) = &slot.running {
                // Never seen: a process that does not come up within the timeout is frozen too.
                if now.secs_since(r.started) > 5.0 && slot.frozen.is_none() {
                    slot.frozen = Some(sup.faults.len());
                    sup.faults.push(Fault {
                        stage: stage.lower().to_string(),
                        pid: r.pid,
                        what: "never came up (no heartbeat within 5 s), killed".into(),
                        at_s: now.secs_since(sup.t0),
                        restarted: false,
                        recovered: false,
                    });
                    signal(r.pid, libc::SIGKILL);
                }
            }
        }
        // One more tick after a failure, so that what the drive side did about it (the plant
        // disables within 4 ms of the joint stage's last command) reaches the recorder.
        if failed {
            if failure_recorded {
                break;
            }
            failure_recorded = true;
        }

        // Re-arm the joint loop once the whole chain is alive again.
        if mode == JointMode::SafeHold {
            let all_fresh = sup.slots.iter().all(|s| {
                s.running.is_some() && s.status_seen_at.is_some_and(|t| now.secs_since(t) < 0.3)
            });
            if all_fresh
                && now.secs_since(last_restart) > 0.2
                && now.secs_since(last_reenable) > 0.5
            {
                let mut c = ControlCommand::zeroed();
                reenables += 1;
                c.header = Header::new(Stage::Supervisor, u64::from(reenables), now.0);
                c.command = Command::Reenable as u16;
                c.target = Stage::Joint as u16;
                control.publish(c, now);
                last_reenable = now;
            }
        }
        if mode == JointMode::Track {
            for f in sup
                .faults
                .iter_mut()
                .filter(|f| f.restarted || f.what.starts_with("stalled"))
            {
                f.recovered = true;
            }
        }

        if let Some(up) = chain_up
            && now.secs_since(up) >= run_for
        {
            stop_reason = if args.duration.is_some() {
                format!("--duration {run_for} s reached")
            } else {
                "exercise finished".into()
            };
            break;
        }
    }
    obs.stopping(&sup.pids());
    let run_s = chain_up
        .map(|up| clock::now().secs_since(up))
        .unwrap_or(0.0);

    // Orderly stop: the outer loop first (the joint loop holds), then the joint loop (the
    // drives disable), the plant last.
    let order = [
        Stage::Cartesian,
        Stage::Synergy,
        Stage::Fusion,
        Stage::Acquisition,
        Stage::Joint,
        Stage::Plant,
    ];
    // With the final heartbeats (each process publishes one as it exits).
    sup.stop_and_collect(&order, &status_subs);
    let processes: Vec<ProcessSummary> =
        sup.slots.iter().map(|s| process_summary(&cfg, s)).collect();
    drop((
        status_subs,
        tasks,
        bodies,
        references,
        commands,
        drive_states,
        control,
        intents,
    ));
    drop(node);
    let removed = domain.remove_leftovers();
    let left = domain.leftover_shm_files().len();

    let exit_code = if failed { exit::STAGE_FAILED } else { exit::OK };
    let summary = RunSummary {
        domain: domain_name,
        run_s,
        stop_reason,
        exit_code,
        processes,
        faults: sup.faults,
        latency: vec![
            crate::summary::Latency::from_histogram(
                "sensor sample -> joint reference",
                &sensor_to_reference,
                1e6 / cfg.plant.sensor_rate_hz,
            ),
            crate::summary::Latency::from_histogram(
                "joint state -> torque command",
                &state_to_command,
                1e6 / cfg.joint.rate_hz,
            ),
        ],
        safety_events: safety,
        reenables,
        peak_torque_nm: peak_torque,
        torque_limit_nm: cfg.joint.torque_limit_nm,
        exercise: score.summary(),
        exercise_duration_s: cfg.cartesian.exercise.duration_s,
        shm_files_removed: removed,
        shm_files_left: left,
    };
    if let Some(dir) = &args.report {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("{}: cannot create", dir.display()))?;
        std::fs::write(
            dir.join("summary.json"),
            serde_json::to_string_pretty(&summary)?,
        )?;
        let f = std::fs::File::create(dir.join("signals.csv")).context("signals.csv")?;
        write_csv(std::io::BufWriter::new(f), &rows)?;
        std::fs::write(dir.join("config.toml"), cfg.to_toml()?)?;
        exo_chain::report::write_plots(dir, &rows, cfg.cartesian.support_x_m).context("plots")?;
    }
    Ok((exit_code, Some(summary)))
}
