//! The chain as threads of one process over crossbeam channels: the same stage code as the
//! processes and the lock-step simulation, each stage a thread blocking on its input channel
//! (parked on a futex, like a WaitSet), the plant on absolute 1 kHz deadlines. For `exo bench
//! --transport threads`: every message is stamped as a publisher would and a copy goes to the
//! caller's monitor, so [`crate::bench::HopRecorder`] measures the same hops.

use crate::config::ExoConfig;
use crossbeam::channel::{Receiver, RecvTimeoutError, Sender, bounded};
use exo_runtime::clock;
use exo_types::{
    BodyState, EmgFrame, FootLoad, ImuSample, JointCommand, JointReference, JointState, Message,
    MonoTime, PatientIntent, RawEmg, RawFootLoad, RawImu, TaskState,
};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

/// What the monitor receives.
#[derive(Clone, Copy, Debug)]
pub enum Seen {
    /// A joint reference.
    Reference(JointReference),
    /// A torque command.
    Command(JointCommand),
    /// A joint state.
    State(JointState),
    /// A patient intent.
    Intent(PatientIntent),
    /// A task state.
    Task(TaskState),
}

const DEPTH: usize = 64;
const POLL: Duration = Duration::from_millis(50);

/// Stamps `m` as a publisher would and sends it to every consumer without blocking (a full
/// channel counts a drop); returns the stamped message.
fn publish<T: Message>(to: &[&Sender<T>], mut m: T, dropped: &AtomicU64) -> T {
    m.header_mut().stamp_publish(clock::now().0);
    for tx in to {
        if tx.try_send(m).is_err() {
            dropped.fetch_add(1, Ordering::Relaxed);
        }
    }
    m
}

/// The monitor's copy; a full monitor only thins the measurement.
fn show(mon: &Sender<Seen>, s: Seen) {
    let _ = mon.try_send(s);
}

fn latest<T>(rx: &Receiver<T>) -> Option<T> {
    let mut last = None;
    while let Ok(m) = rx.try_recv() {
        last = Some(m);
    }
    last
}

/// The running chain; dropping it stops and joins every thread.
pub struct ThreadChain {
    stop: Arc<AtomicBool>,
    threads: Vec<std::thread::JoinHandle<()>>,
    /// Messages dropped on full channels.
    pub dropped: Arc<AtomicU64>,
}

impl Drop for ThreadChain {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

/// Starts the six stages as threads; the monitor copies arrive on the returned receiver.
pub fn start(cfg: &ExoConfig) -> anyhow::Result<(ThreadChain, Receiver<Seen>)> {
    let stop = Arc::new(AtomicBool::new(false));
    let dropped = Arc::new(AtomicU64::new(0));
    let (mon_tx, mon_rx) = bounded::<Seen>(4096);
    let (cmd_tx, cmd_rx) = bounded::<JointCommand>(DEPTH);
    let (js_joint_tx, js_joint_rx) = bounded::<JointState>(DEPTH);
    let (js_fusion_tx, js_fusion_rx) = bounded::<JointState>(DEPTH);
    let (imu_tx, imu_rx) = bounded::<RawImu>(DEPTH);
    let (foot_tx, foot_rx) = bounded::<RawFootLoad>(DEPTH);
    let (emg_tx, emg_rx) = bounded::<RawEmg>(DEPTH);
    let (aimu_tx, aimu_rx) = bounded::<ImuSample>(DEPTH);
    let (afoot_tx, afoot_rx) = bounded::<FootLoad>(DEPTH);
    let (aemg_tx, aemg_rx) = bounded::<EmgFrame>(DEPTH);
    let (body_tx, body_rx) = bounded::<BodyState>(DEPTH);
    let (intent_tx, intent_rx) = bounded::<PatientIntent>(DEPTH);
    let (ref_tx, ref_rx) = bounded::<JointReference>(DEPTH);

    let mut plant = exo_plant::Plant::new(&cfg.plant)?;
    let mut acq = exo_acquisition::Acquisition::new(&cfg.acquisition)?;
    let mut fusion = exo_fusion::Fusion::new(&cfg.fusion)?;
    let mut synergy = exo_synergy::Synergy::new(&cfg.synergy)?;
    let mut cart = exo_cartesian::Cartesian::new(&cfg.cartesian)?;
    let mut joint = exo_joint::JointStage::new(&cfg.joint)?;
    let period_ns = (1e9 / cfg.plant.rate_hz).round() as u64;
    let mut threads = Vec::new();
    let spawn = |name: &str, f: Box<dyn FnOnce() + Send>| {
        std::thread::Builder::new()
            .name(name.to_string())
            .spawn(f)
            .map_err(|e| anyhow::anyhow!("cannot start the {name} thread: {e}"))
    };

    {
        let (stop, d, mon) = (stop.clone(), dropped.clone(), mon_tx.clone());
        threads.push(spawn(
            "plant",
            Box::new(move || {
                let mut next = MonoTime(clock::now().0 + period_ns);
                while !stop.load(Ordering::Relaxed) {
                    clock::sleep_until(next);
                    next = MonoTime(next.0 + period_ns);
                    let cmd = latest(&cmd_rx);
                    let now = clock::now();
                    let out = plant.step(
                        &exo_plant::Inputs {
                            command: cmd.as_ref(),
                        },
                        now,
                    );
                    if let Some(m) = out.imu {
                        publish(&[&imu_tx], m, &d);
                    }
                    if let Some(s) = out.joint_state {
                        show(
                            &mon,
                            Seen::State(publish(&[&js_joint_tx, &js_fusion_tx], s, &d)),
                        );
                    }
                    if let Some(m) = out.foot {
                        publish(&[&foot_tx], m, &d);
                    }
                    if let Some(m) = out.emg {
                        publish(&[&emg_tx], m, &d);
                    }
                }
            }),
        )?);
    }
    {
        let (stop, d) = (stop.clone(), dropped.clone());
        threads.push(spawn(
            "acquisition",
            Box::new(move || {
                while !stop.load(Ordering::Relaxed) {
                    let mut sel = crossbeam::channel::Select::new();
                    let (a, b, c) = (sel.recv(&imu_rx), sel.recv(&foot_rx), sel.recv(&emg_rx));
                    let Ok(op) = sel.select_timeout(POLL) else {
                        continue;
                    };
                    let now = clock::now();
                    let i = op.index();
                    let inputs = if i == a {
                        op.recv(&imu_rx).ok().map(|m| (Some(m), None, None))
                    } else if i == b {
                        op.recv(&foot_rx).ok().map(|m| (None, Some(m), None))
                    } else if i == c {
                        op.recv(&emg_rx).ok().map(|m| (None, None, Some(m)))
                    } else {
                        None
                    };
                    let Some((imu, foot, emg)) = inputs else {
                        continue;
                    };
                    let out = acq.step(
                        &exo_acquisition::Inputs {
                            imu: imu.as_ref(),
                            foot: foot.as_ref(),
                            emg: emg.as_ref(),
                        },
                        now,
                    );
                    if let Some(m) = out.imu {
                        publish(&[&aimu_tx], m, &d);
                    }
                    if let Some(m) = out.foot {
                        publish(&[&afoot_tx], m, &d);
                    }
                    if let Some(m) = out.emg {
                        publish(&[&aemg_tx], m, &d);
                    }
                }
            }),
        )?);
    }
    {
        let (stop, d) = (stop.clone(), dropped.clone());
        threads.push(spawn(
            "fusion",
            Box::new(move || {
                while !stop.load(Ordering::Relaxed) {
                    let imu = match aimu_rx.recv_timeout(POLL) {
                        Ok(m) => m,
                        Err(RecvTimeoutError::Timeout) => continue,
                        Err(RecvTimeoutError::Disconnected) => break,
                    };
                    let (js, foot) = (latest(&js_fusion_rx), latest(&afoot_rx));
                    let out = fusion.step(
                        &exo_fusion::Inputs {
                            imu: Some(&imu),
                            joint_state: js.as_ref(),
                            foot: foot.as_ref(),
                        },
                        clock::now(),
                    );
                    if let Some(b) = out.body {
                        publish(&[&body_tx], b, &d);
                    }
                }
            }),
        )?);
    }
    {
        let (stop, d, mon) = (stop.clone(), dropped.clone(), mon_tx.clone());
        threads.push(spawn(
            "synergy",
            Box::new(move || {
                while !stop.load(Ordering::Relaxed) {
                    let Ok(e) = aemg_rx.recv_timeout(POLL) else {
                        continue;
                    };
                    let out = synergy.step(&exo_synergy::Inputs { emg: Some(&e) }, clock::now());
                    if let Some(i) = out.intent {
                        show(&mon, Seen::Intent(publish(&[&intent_tx], i, &d)));
                    }
                }
            }),
        )?);
    }
    {
        let (stop, d, mon) = (stop.clone(), dropped.clone(), mon_tx.clone());
        threads.push(spawn(
            "cartesian",
            Box::new(move || {
                let mut intent = None;
                while !stop.load(Ordering::Relaxed) {
                    let Ok(b) = body_rx.recv_timeout(POLL) else {
                        continue;
                    };
                    if let Some(i) = latest(&intent_rx) {
                        intent = Some(i);
                    }
                    let out = cart.step(
                        &exo_cartesian::Inputs {
                            body: Some(&b),
                            intent: intent.as_ref(),
                        },
                        clock::now(),
                    );
                    if let Some(r) = out.reference {
                        show(&mon, Seen::Reference(publish(&[&ref_tx], r, &d)));
                    }
                    if let Some(t) = out.task {
                        show(&mon, Seen::Task(publish(&[], t, &d)));
                    }
                }
            }),
        )?);
    }
    {
        let (stop, d, mon) = (stop.clone(), dropped.clone(), mon_tx);
        threads.push(spawn(
            "joint",
            Box::new(move || {
                while !stop.load(Ordering::Relaxed) {
                    let Ok(s) = js_joint_rx.recv_timeout(POLL) else {
                        continue;
                    };
                    let r = latest(&ref_rx);
                    let out = joint.step(
                        &exo_joint::Inputs {
                            state: Some(&s),
                            reference: r.as_ref(),
                            control: None,
                        },
                        clock::now(),
                    );
                    if let Some(c) = out.command {
                        show(&mon, Seen::Command(publish(&[&cmd_tx], c, &d)));
                    }
                }
            }),
        )?);
    }
    Ok((
        ThreadChain {
            stop,
            threads,
            dropped,
        },
        mon_rx,
    ))
}

/// The raw hop between two threads over a crossbeam channel, the threads transport's
/// counterpart of the iceoryx2 raw hop: `rate_hz` stamped pings for `seconds`, one-way ns.
pub fn raw_hop(rate_hz: f64, seconds: f64) -> hdrhistogram::Histogram<u64> {
    let (tx, rx) = bounded::<u64>(DEPTH);
    let receiver = std::thread::spawn(move || {
        let mut h = crate::bench::new_histogram();
        while let Ok(t) = rx.recv() {
            let _ = h.record(clock::now().0.saturating_sub(t).max(1));
        }
        h
    });
    let period = (1e9 / rate_hz) as u64;
    let until = clock::now().plus_secs(seconds);
    let mut next = clock::now();
    while next < until {
        next = MonoTime(next.0 + period);
        clock::sleep_until(next);
        let _ = tx.try_send(clock::now().0);
    }
    drop(tx);
    receiver
        .join()
        .unwrap_or_else(|_| crate::bench::new_histogram())
}
