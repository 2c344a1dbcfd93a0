//! The FASTRAK on its serial port: a reader thread that opens the port, sends the start-up
//! sequence, feeds what it reads to the [`Driver`] and publishes a [`TrackerFrame`] per record.
//!
//! Reads block in poll(2) with a timeout (no spinning). A silence longer than
//! `silence_timeout_ms` publishes one link-down frame (stale data, never restamped); a port
//! that ends (EOF, EIO: unplugged, emulator gone) is closed, reported and reopened every
//! `reopen_ms` until it returns or the process stops.

use crate::fastrak_driver::{Driver, FastrakConfig};
use exo_devices::fastrak::Counters;
use exo_runtime::clock;
use exo_runtime::process::Helper;
use exo_runtime::signals;
use exo_types::topology::Topic;
use exo_types::{LinkState, MonoTime, TrackerFrame};
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// What the reader thread shares with the process's heartbeat.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct TrackerStats {
    /// The parser's counters.
    pub counters: Counters,
    /// Frames published.
    pub frames: u64,
    /// Times the link went down.
    pub link_losses: u64,
    /// Records rejected by the continuity gate.
    pub jumps: u64,
    /// Times the port was (re)opened.
    pub opens: u64,
    /// Whether records are arriving.
    pub up: bool,
}

/// `@domain/NAME` → the file in the domain folder; anything else as given.
pub fn resolve_port(port: &str, domain_root: &Path) -> PathBuf {
    exo_runtime::domain::resolve_in(port, domain_root)
}

/// Starts the reader thread, publishing on the tracker topic (the stage's table output) through
/// `helper`. It runs until a stop signal.
pub fn spawn(
    cfg: FastrakConfig,
    port: PathBuf,
    helper: Helper,
    stats: Arc<Mutex<TrackerStats>>,
) -> std::io::Result<std::thread::JoinHandle<()>> {
    helper.spawn_publishing::<TrackerFrame, _>("fastrak", Topic::Tracker, move |out| {
        read_loop(&cfg, &port, &signals::requested, &stats, out)
    })
}

/// The reader: open, configure, read, reopen, until `stop()`. Every frame goes to `out`, and
/// `stats` follows the driver's counters.
pub fn read_loop(
    cfg: &FastrakConfig,
    port: &Path,
    stop: &dyn Fn() -> bool,
    stats: &Mutex<TrackerStats>,
    out: &mut dyn FnMut(TrackerFrame),
) -> anyhow::Result<()> {
    let mut driver = Driver::new(cfg)?;
    let silence = Duration::from_secs_f64(cfg.silence_timeout_ms * 1e-3);
    let reopen = Duration::from_secs_f64(cfg.reopen_ms * 1e-3);
    let mut warned = false;
    let update = |driver: &Driver, frames: u64, opened: bool| {
        if let Ok(mut s) = stats.lock() {
            s.counters = driver.counters();
            s.frames += frames;
            s.link_losses = driver.link_losses;
            s.jumps = driver.jumps;
            s.opens += u64::from(opened);
            s.up = driver.link() == LinkState::Up;
        }
    };
    while !stop() {
        let opened = serialport::new(port.to_string_lossy(), cfg.baud)
            .timeout(silence.min(Duration::from_millis(50)))
            .open_native();
        let mut tty = match opened {
            Ok(t) => t,
            Err(e) => {
                if !warned {
                    tracing::warn!(
                        "fastrak: cannot open {}: {e}; retrying every {:?}",
                        port.display(),
                        reopen
                    );
                    warned = true;
                }
                if let Some(f) = driver.link_down(clock::now()) {
                    out(f);
                }
                update(&driver, 0, false);
                clock::sleep_until(MonoTime(clock::now().0 + reopen.as_nanos() as u64));
                continue;
            }
        };
        warned = false;
        tracing::info!("fastrak: {} open at {} baud", port.display(), cfg.baud);
        update(&driver, 0, true);
        if let Err(e) = configure(&mut tty, cfg) {
            tracing::warn!("fastrak: start-up sequence failed: {e}");
            clock::sleep_until(MonoTime(clock::now().0 + reopen.as_nanos() as u64));
            continue;
        }
        driver.reset_line();
        let mut buf = [0u8; 512];
        let mut last_data = clock::now();
        let poll_ns = (1e9 / cfg.poll_hz) as u64;
        let mut next_poll = clock::now();
        let polled = cfg.mode == crate::fastrak_driver::Mode::Polled;
        while !stop() {
            if polled {
                let now = clock::now();
                if now >= next_poll {
                    if let Err(e) = tty.write_all(&exo_devices::fastrak::Command::Poll.to_bytes()) {
                        tracing::warn!("fastrak: poll failed: {e}");
                        break;
                    }
                    next_poll = MonoTime(next_poll.0 + poll_ns);
                    if next_poll < now {
                        next_poll = MonoTime(now.0 + poll_ns); // fell behind: no burst
                    }
                }
                let wait =
                    Duration::from_nanos(next_poll.0.saturating_sub(clock::now().0).max(100_000));
                let _ = serialport::SerialPort::set_timeout(
                    &mut tty,
                    wait.min(Duration::from_millis(50)),
                );
            }
            match tty.read(&mut buf) {
                Ok(0) => {
                    tracing::warn!("fastrak: {} ended (EOF)", port.display());
                    break;
                }
                Ok(n) => {
                    let now = clock::now();
                    last_data = now;
                    let mut frames = 0;
                    driver.push(&buf[..n], now, &mut |f| {
                        out(f);
                        frames += 1;
                    });
                    update(&driver, frames, false);
                }
                Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {
                    let now = clock::now();
                    if now.0.saturating_sub(last_data.0) > silence.as_nanos() as u64
                        && let Some(f) = driver.link_down(now)
                    {
                        tracing::warn!("fastrak: silent for {:?}: link down", silence);
                        out(f);
                        update(&driver, 0, false);
                    }
                }
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => {
                    tracing::warn!("fastrak: {} failed: {e}", port.display());
                    break;
                }
            }
        }
        if let Some(f) = driver.link_down(clock::now()) {
            out(f);
        }
        update(&driver, 0, false);
    }
    Ok(())
}

fn configure(tty: &mut serialport::TTYPort, cfg: &FastrakConfig) -> std::io::Result<()> {
    let cmds = cfg.startup_commands();
    let (first, rest) = cmds
        .split_first()
        .ok_or_else(|| std::io::Error::other("no commands"))?;
    tty.write_all(first)?;
    tty.flush()?;
    // Let records in flight arrive, then drop them and everything before.
    clock::sleep_until(MonoTime(clock::now().0 + (cfg.settle_ms * 1e6) as u64));
    serialport::SerialPort::clear(tty, serialport::ClearBuffer::Input)
        .map_err(|e| std::io::Error::other(e.to_string()))?;
    for c in rest {
        tty.write_all(c)?;
    }
    tty.flush()
}
