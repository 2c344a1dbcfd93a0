//! The Xsens MTi on its serial port: a reader thread that opens the port, runs the
//! [`MtiDriver`]'s handshake, feeds it what it reads and publishes an [`ImuSample`] per
//! accepted packet.
//!
//! Reads block in poll(2) with a timeout (no spinning). A port that ends (EOF, EIO: unplugged,
//! emulator gone) or fails is closed, reported and reopened every `reopen_ms` until it returns
//! or the process stops; while it is away nothing is published, and fusion, which wakes on
//! the IMU's samples, degrades on its freshness deadline exactly as for a silent simulated IMU.

use crate::mti_driver::{MtiConfig, MtiCounters, MtiDriver};
use exo_runtime::clock;
use exo_runtime::process::Helper;
use exo_runtime::signals;
use exo_types::topology::Topic;
use exo_types::{ImuSample, MonoTime};
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// What the reader thread shares with the process's heartbeat.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct MtiStats {
    /// The driver's counters.
    pub counters: MtiCounters,
    /// Times the port was lost (ended, failed, or the device fell silent).
    pub link_losses: u64,
    /// Times the port was (re)opened.
    pub opens: u64,
    /// Whether samples are flowing.
    pub up: bool,
    /// The device id it reported.
    pub device_id: Option<u32>,
}

/// Starts the reader thread, publishing on the IMU topic (the stage's table output) through
/// `helper`. It runs until a stop signal.
pub fn spawn(
    cfg: MtiConfig,
    limits: (f64, f64),
    port: PathBuf,
    helper: Helper,
    stats: Arc<Mutex<MtiStats>>,
) -> std::io::Result<std::thread::JoinHandle<()>> {
    helper.spawn_publishing::<ImuSample, _>("mti", Topic::Imu, move |out| {
        read_loop(&cfg, limits, &port, &signals::requested, &stats, out)
    })
}

/// The reader: open, configure, read, reopen, until `stop()`. Every sample goes to `out`, and
/// `stats` follows the driver's counters.
pub fn read_loop(
    cfg: &MtiConfig,
    (max_accel_mps2, max_gyro_radps): (f64, f64),
    port: &Path,
    stop: &dyn Fn() -> bool,
    stats: &Mutex<MtiStats>,
    out: &mut dyn FnMut(ImuSample),
) -> anyhow::Result<()> {
    let mut driver = MtiDriver::new(cfg, max_accel_mps2, max_gyro_radps)?;
    let reopen = Duration::from_secs_f64(cfg.reopen_ms * 1e-3);
    let wait = Duration::from_secs_f64(
        (cfg.reply_timeout_ms.min(cfg.silence_timeout_ms) * 0.25e-3).max(1e-3),
    )
    .min(Duration::from_millis(50));
    let mut warned = false;
    let update = |driver: &MtiDriver, lost: bool, opened: bool| {
        if let Ok(mut s) = stats.lock() {
            s.counters = driver.counters();
            s.link_losses += u64::from(lost);
            s.opens += u64::from(opened);
            s.up = driver.measuring();
            s.device_id = driver.device_id();
        }
    };
    let mut tx = Vec::with_capacity(64);
    while !stop() {
        let opened = serialport::new(port.to_string_lossy(), cfg.baud)
            .timeout(wait)
            .open_native();
        let mut tty = match opened {
            Ok(t) => t,
            Err(e) => {
                if !warned {
                    tracing::warn!(
                        "mti: cannot open {}: {e}; retrying every {:?}",
                        port.display(),
                        reopen
                    );
                    warned = true;
                }
                update(&driver, false, false);
                clock::sleep_until(MonoTime(clock::now().0 + reopen.as_nanos() as u64));
                continue;
            }
        };
        warned = false;
        tracing::info!("mti: {} open at {} baud", port.display(), cfg.baud);
        let _ = serialport::SerialPort::clear(&tty, serialport::ClearBuffer::Input);
        tx.clear();
        driver.start(clock::now(), &mut tx);
        update(&driver, false, true);
        let mut buf = [0u8; 512];
        let mut was_up = false;
        let mut lost = false;
        while !stop() {
            if !tx.is_empty() {
                if let Err(e) = tty.write_all(&tx) {
                    tracing::warn!("mti: cannot write to {}: {e}", port.display());
                    lost = true;
                    break;
                }
                tx.clear();
            }
            let now = match tty.read(&mut buf) {
                Ok(0) => {
                    tracing::warn!("mti: {} ended (EOF)", port.display());
                    lost = true;
                    break;
                }
                Ok(n) => {
                    let now = clock::now();
                    driver.push(&buf[..n], now, &mut tx, out);
                    now
                }
                Err(e)
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::TimedOut | std::io::ErrorKind::Interrupted
                    ) =>
                {
                    clock::now()
                }
                Err(e) => {
                    tracing::warn!("mti: {} failed: {e}", port.display());
                    lost = true;
                    break;
                }
            };
            if driver.poll(now, &mut tx) {
                tracing::warn!(
                    "mti: silent for {} ms in measurement: configuring it again",
                    cfg.silence_timeout_ms
                );
                update(&driver, true, false);
            }
            let up = driver.measuring();
            if up != was_up {
                if up {
                    tracing::info!(
                        "mti: device {:08X} measuring at {} Hz",
                        driver.device_id().unwrap_or(0),
                        cfg.rate_hz
                    );
                }
                was_up = up;
            }
            update(&driver, false, false);
        }
        update(&driver, lost, false);
        if lost {
            clock::sleep_until(MonoTime(clock::now().0 + reopen.as_nanos() as u64));
        }
    }
    Ok(())
}

/// What [`probe_port`] read from an MTi.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct MtiProbe {
    /// Its device id.
    pub device_id: Option<u32>,
    /// Its product code (ASCII).
    pub product_code: Option<String>,
    /// Its firmware revision (major, minor, revision).
    pub firmware: Option<[u8; 3]>,
    /// Its output configuration: (data id, frequency Hz) per item.
    pub outputs: Vec<(u16, u16)>,
    /// MTData2 packets heard in measurement during the listening time.
    pub packets: u64,
    /// Their rate, from the first to the last arrival, Hz.
    pub rate_hz: f64,
    /// The last packet's values.
    pub last: Option<exo_devices::xsens::MtData>,
    /// Error messages the device sent (their codes).
    pub errors: Vec<u8>,
}

/// Reads what an MTi on `port` says about itself: into configuration, device id, product code,
/// firmware revision and output configuration (an empty set-output-configuration, which
/// changes nothing), back to measurement; then counts its packets for `listen`. The device is
/// left measuring with the configuration it had.
pub fn probe_port(cfg: &MtiConfig, port: &Path, listen: Duration) -> anyhow::Result<MtiProbe> {
    use exo_devices::xsens::{self, mid};
    let mut tty = serialport::new(port.to_string_lossy(), cfg.baud)
        .timeout(Duration::from_millis(10))
        .open_native()?;
    let mut split = xsens::Splitter::default();
    let mut p = MtiProbe::default();
    let reply_timeout = Duration::from_secs_f64(cfg.reply_timeout_ms * 1e-3);
    let mut buf = [0u8; 512];
    // Sends `m` and waits for `want`'s payload (data in the meantime is skipped).
    let mut ask = |tty: &mut serialport::TTYPort,
                   m: u8,
                   payload: &[u8],
                   want: u8,
                   p: &mut MtiProbe|
     -> anyhow::Result<Vec<u8>> {
        for _ in 0..=cfg.retries {
            let mut frame = Vec::new();
            xsens::encode(m, payload, &mut frame)?;
            tty.write_all(&frame)?;
            let until = clock::now().0 + reply_timeout.as_nanos() as u64;
            let mut got: Option<Result<Vec<u8>, u8>> = None;
            while got.is_none() && clock::now().0 < until {
                let n = match tty.read(&mut buf) {
                    Ok(n) => n,
                    Err(e) if e.kind() == std::io::ErrorKind::TimedOut => 0,
                    Err(e) => return Err(e.into()),
                };
                split.push(&buf[..n], &mut |msg| {
                    if got.is_some() {
                        return;
                    }
                    if msg.mid == want {
                        got = Some(Ok(msg.payload.to_vec()));
                    } else if msg.mid == mid::ERROR {
                        got = Some(Err(msg.payload.first().copied().unwrap_or(0)));
                    }
                });
            }
            match got {
                Some(Ok(v)) => return Ok(v),
                Some(Err(code)) => {
                    p.errors.push(code);
                    anyhow::bail!("the device refused message {m:#04x} with error {code}");
                }
                None => {}
            }
        }
        anyhow::bail!(
            "no answer to message {m:#04x} within {} ms ({} tries)",
            cfg.reply_timeout_ms,
            cfg.retries + 1
        )
    };
    ask(
        &mut tty,
        mid::GOTO_CONFIG,
        &[],
        mid::ack(mid::GOTO_CONFIG),
        &mut p,
    )?;
    if let [a, b, c, d] = *ask(&mut tty, mid::REQ_DID, &[], mid::DEVICE_ID, &mut p)? {
        p.device_id = Some(u32::from_be_bytes([a, b, c, d]));
    }
    // Optional answers: a device that refuses them is still probed.
    if let Ok(v) = ask(
        &mut tty,
        mid::REQ_PRODUCT_CODE,
        &[],
        mid::ack(mid::REQ_PRODUCT_CODE),
        &mut p,
    ) {
        p.product_code = Some(String::from_utf8_lossy(&v).trim().to_string());
    }
    if let Ok(v) = ask(
        &mut tty,
        mid::REQ_FW_REV,
        &[],
        mid::ack(mid::REQ_FW_REV),
        &mut p,
    ) && let [a, b, c, ..] = *v
    {
        p.firmware = Some([a, b, c]);
    }
    let outputs = ask(
        &mut tty,
        mid::SET_OUTPUT_CONFIGURATION,
        &[],
        mid::ack(mid::SET_OUTPUT_CONFIGURATION),
        &mut p,
    )?;
    p.outputs = xsens::parse_output_configuration(&outputs).unwrap_or_default();
    ask(
        &mut tty,
        mid::GOTO_MEASUREMENT,
        &[],
        mid::ack(mid::GOTO_MEASUREMENT),
        &mut p,
    )?;
    let (start, until) = (clock::now(), clock::now().0 + listen.as_nanos() as u64);
    let (mut first, mut last) = (None, start);
    while clock::now().0 < until {
        let n = match tty.read(&mut buf) {
            Ok(n) => n,
            Err(e) if e.kind() == std::io::ErrorKind::TimedOut => 0,
            Err(e) => return Err(e.into()),
        };
        let now = clock::now();
        split.push(&buf[..n], &mut |msg| {
            if msg.mid == mid::MTDATA2
                && let Ok(d) = xsens::parse_mtdata2(msg.payload)
            {
                p.packets += 1;
                first.get_or_insert(now);
                last = now;
                p.last = Some(d);
            }
        });
    }
    if let Some(f) = first
        && p.packets > 1
    {
        p.rate_hz = (p.packets - 1) as f64 / last.secs_since(f).max(1e-9);
    }
    Ok(p)
}
