//! The chain's processes: launched, watched and stopped by the topology table.
//!
//! - Each stage of the profile's table runs as `EXE stage NAME --domain D --config F`, in its
//!   own process group (a Ctrl-C reaches only the supervisor, which then stops the chain in
//!   order). The stages the table starts last (the drive side) start once the others have
//!   reported in, or after 3 s.
//! - A stage that ends is a fault; the supervisor restarts it (up to `runtime.max_restarts`
//!   times per stage) unless the table says never (the joint stage: its drives have disabled
//!   torque and only it may re-enable them at the measured pose).
//! - A stage whose heartbeat stops for `runtime.heartbeat_timeout_ms` is frozen: killed, then
//!   handled as one that ended. A heartbeat gap longer than 2.5 periods from a process that
//!   then goes on is a stall: reported, not acted on.
//! - The stop follows the table's order: SIGTERM, SIGKILL after 1 s.

use crate::summary::{Fault, ProcessSummary, rejection_names};
use exo_chain::config::ExoConfig;
use exo_runtime::children::{ProcessError, describe_exit, signal, spawn_in_own_group};
use exo_runtime::clock;
use exo_runtime::topic::{Qos, SubscriberPort, TopicError};
use exo_types::topology::ChainSpec;
use exo_types::{MonoTime, ProcessStatus, Stage, rt, topics};
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::Child;

/// A running instance of a stage.
pub struct Running {
    child: Child,
    /// Its process id.
    pub pid: u32,
    started: MonoTime,
}

/// A stage of the chain over the run: its instances, heartbeats and restarts.
pub struct StageSlot {
    /// The stage.
    pub stage: Stage,
    /// Whether the table lets the supervisor restart it.
    pub restart: bool,
    /// The instance running now.
    pub running: Option<Running>,
    /// Restarts so far.
    pub restarts: u32,
    /// Every instance's pid.
    pub pids: Vec<u32>,
    /// Newest heartbeat per pid.
    pub status: BTreeMap<u32, ProcessStatus>,
    /// When the running instance's heartbeat was last seen.
    pub status_seen_at: Option<MonoTime>,
    /// Index in the faults of the freeze being handled (the process was killed for it).
    frozen: Option<usize>,
}

/// What the children did in one supervision tick.
#[derive(Debug, Default)]
pub struct Events {
    /// Stages restarted in this tick.
    pub restarted: Vec<Stage>,
    /// Why the run must stop (a stage failed and may not or can no longer be restarted).
    pub failed: Option<String>,
}

/// The chain's processes.
pub struct Supervisor {
    exe: PathBuf,
    domain: String,
    config: PathBuf,
    verbose: u8,
    /// Every stage, in the table's order.
    pub slots: Vec<StageSlot>,
    /// Every fault.
    pub faults: Vec<Fault>,
    /// Run time zero (the chain being up, once it is).
    pub t0: MonoTime,
    /// The newest restart.
    pub last_restart: MonoTime,
    status_subs: Vec<SubscriberPort<ProcessStatus>>,
    spec: &'static ChainSpec,
    max_restarts: u32,
    heartbeat_timeout_s: f64,
    stall_s: f64,
}

impl Supervisor {
    /// Subscribes to every stage's heartbeat; starts nothing yet.
    pub fn new(
        spec: &'static ChainSpec,
        node: &iceoryx2::node::Node<iceoryx2::prelude::ipc::Service>,
        exe: PathBuf,
        domain: &str,
        config: PathBuf,
        cfg: &ExoConfig,
        verbose: u8,
    ) -> Result<Self, TopicError> {
        let status_subs = spec
            .stages
            .iter()
            .map(|s| SubscriberPort::new(node, &topics::status(s.stage), Qos::Queue(32)))
            .collect::<Result<_, _>>()?;
        Ok(Self {
            exe,
            domain: domain.to_string(),
            config,
            verbose,
            slots: spec
                .stages
                .iter()
                .map(|s| StageSlot {
                    stage: s.stage,
                    restart: s.restart,
                    running: None,
                    restarts: 0,
                    pids: Vec::new(),
                    status: BTreeMap::new(),
                    status_seen_at: None,
                    frozen: None,
                })
                .collect(),
            faults: Vec::new(),
            t0: clock::now(),
            last_restart: MonoTime(0),
            status_subs,
            spec,
            max_restarts: cfg.runtime.max_restarts,
            heartbeat_timeout_s: cfg.runtime.heartbeat_timeout_ms * 1e-3,
            stall_s: 2.5 / cfg.runtime.heartbeat_hz,
        })
    }

    fn spawn(&mut self, i: usize, now: MonoTime) -> Result<(), ProcessError> {
        let stage = self.slots[i].stage;
        let mut args = vec![
            "stage".to_string(),
            stage.lower().to_string(),
            "--domain".to_string(),
            self.domain.clone(),
            "--config".to_string(),
            self.config.display().to_string(),
        ];
        if self.verbose > 0 {
            args.push(format!("-{}", "v".repeat(usize::from(self.verbose))));
        }
        let quiet = self.verbose == 0 && std::env::var_os("RUST_LOG").is_none();
        let child = spawn_in_own_group(&self.exe, &args, quiet.then_some(("RUST_LOG", "warn")))?;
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

    /// Starts every stage: those the table starts last once the others have reported in (or
    /// after 3 s); stops early on a stop request.
    pub fn start(&mut self, stop: &dyn Fn() -> bool) -> Result<(), ProcessError> {
        let last: Vec<usize> = (0..self.slots.len())
            .filter(|i| self.spec.start_last.contains(&self.slots[*i].stage))
            .collect();
        for i in (0..self.slots.len()).filter(|i| !last.contains(i)) {
            self.spawn(i, clock::now())?;
        }
        if !last.is_empty() {
            let wait_until = clock::now().plus_secs(3.0);
            while clock::now() < wait_until && !stop() {
                self.drain_heartbeats(clock::now());
                let others_up = self
                    .slots
                    .iter()
                    .enumerate()
                    .all(|(i, s)| last.contains(&i) || s.status_seen_at.is_some());
                if others_up {
                    break;
                }
                clock::sleep_until(clock::now().plus_secs(0.01));
            }
            for i in last {
                self.spawn(i, clock::now())?;
            }
        }
        Ok(())
    }

    /// Takes the heartbeats that arrived; returns the stalls seen (gaps of more than 2.5
    /// heartbeat periods from a process that then went on), which are also recorded as
    /// faults.
    pub fn drain_heartbeats(&mut self, now: MonoTime) -> Vec<Fault> {
        let mut stalls = Vec::new();
        let (t0, stall_s) = (self.t0, self.stall_s);
        for (i, sub) in self.status_subs.iter().enumerate() {
            sub.drain(|s| {
                let slot = &mut self.slots[i];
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
        }
        self.faults.extend(stalls.iter().cloned());
        stalls
    }

    /// Whether every stage has reported since it last started.
    pub fn all_seen(&self) -> bool {
        self.slots.iter().all(|s| s.status_seen_at.is_some())
    }

    /// Whether every stage runs and reported within `within_s`.
    pub fn all_fresh(&self, now: MonoTime, within_s: f64) -> bool {
        self.slots.iter().all(|s| {
            s.running.is_some()
                && s.status_seen_at
                    .is_some_and(|t| now.secs_since(t) < within_s)
        })
    }

    /// The running stages' pids.
    pub fn pids(&self) -> Vec<(Stage, u32)> {
        self.slots
            .iter()
            .filter_map(|s| s.running.as_ref().map(|r| (s.stage, r.pid)))
            .collect()
    }

    /// Children that ended (a fault each; restarted where the table and the budget allow)
    /// and heartbeats that stopped (the process killed; it is handled as ended next tick).
    pub fn watch(&mut self, now: MonoTime) -> Result<Events, ProcessError> {
        let mut ev = Events::default();
        for i in 0..self.slots.len() {
            let stage = self.slots[i].stage;
            let exited = match self.slots[i].running.as_mut() {
                Some(r) => r.child.try_wait().ok().flatten().map(|st| (r.pid, st)),
                None => None,
            };
            if let Some((pid, st)) = exited {
                self.slots[i].running = None;
                let can_restart =
                    self.slots[i].restart && self.slots[i].restarts < self.max_restarts;
                let at_s = now.secs_since(self.t0);
                match self.slots[i]
                    .frozen
                    .take()
                    .and_then(|k| self.faults.get_mut(k))
                {
                    // The supervisor killed it for a freeze: one fault, not two.
                    Some(f) => f.restarted = can_restart,
                    None => {
                        self.faults.push(Fault {
                            stage: stage.lower().to_string(),
                            pid,
                            what: describe_exit(st),
                            at_s,
                            restarted: can_restart,
                            recovered: false,
                        });
                        eprintln!(
                            "exo run: {} (pid {pid}) {} at {at_s:.3} s",
                            stage.lower(),
                            describe_exit(st)
                        );
                    }
                }
                if can_restart {
                    self.slots[i].restarts += 1;
                    self.spawn(i, now)?;
                    self.last_restart = now;
                    ev.restarted.push(stage);
                    eprintln!(
                        "exo run: restarted {} (pid {})",
                        stage.lower(),
                        self.slots[i].pids.last().copied().unwrap_or(0)
                    );
                } else {
                    ev.failed = Some(if !self.slots[i].restart {
                        format!(
                            "the {} stage failed; it is never restarted (the drives disabled torque)",
                            stage.lower()
                        )
                    } else {
                        format!("{} failed and its restart budget is spent", stage.lower())
                    });
                }
                continue;
            }
            let t0 = self.t0;
            let slot = &mut self.slots[i];
            if let (Some(r), Some(seen)) = (&slot.running, slot.status_seen_at) {
                let age = now.secs_since(seen);
                if age > self.heartbeat_timeout_s && slot.frozen.is_none() {
                    slot.frozen = Some(self.faults.len());
                    eprintln!(
                        "exo run: {} (pid {}) frozen: no heartbeat for {:.0} ms; killing it",
                        stage.lower(),
                        r.pid,
                        age * 1e3
                    );
                    self.faults.push(Fault {
                        stage: stage.lower().to_string(),
                        pid: r.pid,
                        what: format!("frozen (no heartbeat for {:.0} ms), killed", age * 1e3),
                        at_s: now.secs_since(t0),
                        restarted: false,
                        recovered: false,
                    });
                    signal(r.pid, libc::SIGKILL);
                }
            } else if let Some(r) = &slot.running {
                // Never seen: a process that does not come up within 5 s is frozen too.
                if now.secs_since(r.started) > 5.0 && slot.frozen.is_none() {
                    slot.frozen = Some(self.faults.len());
                    self.faults.push(Fault {
                        stage: stage.lower().to_string(),
                        pid: r.pid,
                        what: "never came up (no heartbeat within 5 s), killed".into(),
                        at_s: now.secs_since(t0),
                        restarted: false,
                        recovered: false,
                    });
                    signal(r.pid, libc::SIGKILL);
                }
            }
        }
        Ok(ev)
    }

    /// Marks the restarted stages' and the stalls' faults recovered (the chain is back).
    pub fn recovered(&mut self) {
        for f in self
            .faults
            .iter_mut()
            .filter(|f| f.restarted || f.what.starts_with("stalled"))
        {
            f.recovered = true;
        }
    }

    /// Kills every running stage at once (a second Ctrl-C).
    pub fn kill_all(&mut self) {
        for s in &self.slots {
            if let Some(r) = &s.running {
                signal(r.pid, libc::SIGKILL);
            }
        }
    }

    /// Stops the running stages in the table's order (SIGTERM, then SIGKILL after 1 s) and
    /// takes each one's last heartbeat.
    pub fn stop(&mut self) {
        for st in self.spec.stop_order {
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
        for (i, sub) in self.status_subs.iter().enumerate() {
            sub.drain(|s| {
                self.slots[i].status.insert(s.pid, *s);
            });
        }
    }

    /// Each stage over the run, its nominal rate from the table's setting in `cfg`.
    pub fn summaries(&self, cfg: &ExoConfig) -> Vec<ProcessSummary> {
        self.slots
            .iter()
            .map(|slot| {
                let nominal = self
                    .spec
                    .stage(slot.stage)
                    .and_then(|s| cfg.number(s.rate))
                    .unwrap_or(0.0);
                process_summary(slot, nominal)
            })
            .collect()
    }
}

fn process_summary(slot: &StageSlot, nominal_hz: f64) -> ProcessSummary {
    let mut p = ProcessSummary {
        stage: slot.stage.lower().to_string(),
        pids: slot.pids.clone(),
        nominal_hz,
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
