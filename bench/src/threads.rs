//! The chain as threads of one process over crossbeam channels: the stage loops of
//! [`crate::transport`] on [`crate::transport::ChannelPort`]s, each stage a thread blocking on
//! its mailbox (parked on a futex, like a WaitSet), the plant on absolute 1 kHz deadlines. For
//! `exo bench --transport threads`; the monitor's copies arrive on the returned port.

use crate::BenchError;
use crate::transport::{self, ChannelPort, Counts, Dest};
use crossbeam::channel::bounded;
use exo_chain::config::ExoConfig;
use exo_runtime::clock;
use exo_types::MonoTime;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

/// Messages a mailbox holds.
const DEPTH: usize = 64;

/// The running chain; dropping it stops and joins every thread.
pub struct ThreadChain {
    stop: Arc<AtomicBool>,
    threads: Vec<std::thread::JoinHandle<()>>,
    /// What the stage loops counted (drops on full mailboxes).
    pub counts: Arc<Counts>,
}

impl Drop for ThreadChain {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

/// Starts the six stages as threads; returns the chain and the monitor's port.
pub fn start(cfg: &ExoConfig) -> Result<(ThreadChain, ChannelPort), BenchError> {
    // Build every stage before any thread starts, so a bad configuration is an error here.
    transport::check(cfg)?;
    let stop = Arc::new(AtomicBool::new(false));
    let counts = Arc::new(Counts::default());
    let mut ports = ChannelPort::mesh(DEPTH);
    // The monitor's port is the last.
    let Some(monitor) = ports.pop() else {
        return Err(BenchError::Setup("no monitor port".into()));
    };
    let mut chain = ThreadChain {
        stop: stop.clone(),
        threads: Vec::new(),
        counts: counts.clone(),
    };
    for (i, mut port) in ports.into_iter().enumerate() {
        let Dest::Stage(which) = Dest::all()[i] else {
            continue;
        };
        let (stop, counts, cfg) = (stop.clone(), counts.clone(), cfg.clone());
        let t = std::thread::Builder::new()
            .name(which.lower().to_string())
            .spawn(move || {
                let running = || !stop.load(Ordering::Relaxed);
                if let Err(e) = transport::run_stage(which, &cfg, &mut port, &counts, &running) {
                    eprintln!("error: the {} thread: {e}", which.lower());
                }
            })
            .map_err(|e| BenchError::Io {
                what: format!("cannot start the {} thread", which.lower()),
                source: e,
            })?;
        chain.threads.push(t);
    }
    Ok((chain, monitor))
}

/// The raw hop between two threads over a crossbeam channel, the threads transport's
/// counterpart of the iceoryx2 raw hop: `rate_hz` stamped pings for `seconds`, one-way ns.
pub fn raw_hop(rate_hz: f64, seconds: f64) -> hdrhistogram::Histogram<u64> {
    let (tx, rx) = bounded::<u64>(DEPTH);
    let receiver = std::thread::spawn(move || {
        let mut h = exo_supervisor::summary::new_histogram();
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
        .unwrap_or_else(|_| exo_supervisor::summary::new_histogram())
}
