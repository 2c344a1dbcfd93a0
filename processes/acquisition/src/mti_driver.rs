//! The Xsens MTi driver's logic (no I/O): its settings, the configuration handshake (go to
//! configuration, device id, output configuration, go to measurement, each answered before the
//! next is sent, resent on a timeout), and the conversion of MTData2 packets into
//! [`ImuSample`]s in SI units with arrival times, every refusal counted by reason.
//!
//! The serial port is opened by the process (`process::mti`), which feeds the bytes it reads
//! to [`MtiDriver::push`] with the time they were read, writes what the driver asks it to
//! send, and calls [`MtiDriver::poll`] when the line is quiet (reply timeouts, a device that
//! stopped streaming: the handshake starts over).

use exo_devices::xsens::{self, Message, Precision, Splitter, mid, status, xdi};
use exo_types::{ConfigError, Header, ImuSample, MonoTime, Reject, Stage, StageCounters};
use serde::{Deserialize, Serialize};

const SECTION: &str = "acquisition.mti";

/// How the MTi writes real values (the precision bits of every requested data id).
#[derive(Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum RealFormat {
    /// IEEE float32 (the factory default).
    #[default]
    Float32,
    /// Fixed point 12.20.
    Fixed1220,
    /// Fixed point 16.32.
    Fixed1632,
    /// IEEE float64.
    Float64,
}

impl RealFormat {
    /// The protocol's precision.
    pub fn precision(self) -> Precision {
        match self {
            RealFormat::Float32 => Precision::Float32,
            RealFormat::Fixed1220 => Precision::Fixed1220,
            RealFormat::Fixed1632 => Precision::Fixed1632,
            RealFormat::Float64 => Precision::Float64,
        }
    }
}

/// `[acquisition.mti]`: the lumbar IMU, an Xsens MTi on a serial port (read where the chain's
/// table has acquisition publish the IMU samples itself: `runtime.devices = "emulated"`).
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct MtiConfig {
    /// Serial device path (`/dev/ttyUSB0`, a pseudo-terminal); `@domain/NAME` is a file in the
    /// run's domain folder (where the plant links its emulated MTi).
    pub port: String,
    /// Baud rate (the device's; 115200 is the factory default).
    pub baud: u32,
    /// Output frequency of every item, Hz (one the device's base rate divides into).
    pub rate_hz: u16,
    /// How real values are sent.
    pub format: RealFormat,
    /// What one a.u. of the magnetometer is, T (the field where it was mapped).
    pub field_t_per_au: f64,
    /// How long a configuration message may wait for its answer, ms.
    pub reply_timeout_ms: f64,
    /// Times a configuration message is resent before the handshake starts over.
    pub retries: u32,
    /// Silence in measurement after which the device is taken as gone (the handshake starts
    /// over), ms.
    pub silence_timeout_ms: f64,
    /// Between attempts to reopen a port that failed or to configure a device that refused, ms.
    pub reopen_ms: f64,
    /// The sensor's identifier in the samples (0: lumbar).
    pub sensor_id: u32,
}

impl Default for MtiConfig {
    fn default() -> Self {
        Self {
            port: "@domain/mti".into(),
            baud: 115_200,
            rate_hz: 120,
            format: RealFormat::Float32,
            field_t_per_au: exo_types::device::MTI_TESLA_PER_AU,
            reply_timeout_ms: 100.0,
            retries: 3,
            silence_timeout_ms: 100.0,
            reopen_ms: 100.0,
            sensor_id: 0,
        }
    }
}

impl MtiConfig {
    /// Checks every field; NaN fails every check.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if self.port.trim().is_empty() {
            return Err(ConfigError::new(
                SECTION,
                "port",
                "\"\"",
                "must name a port",
            ));
        }
        if self.baud == 0 {
            return Err(ConfigError::new(SECTION, "baud", 0, "must be > 0"));
        }
        if self.rate_hz == 0 {
            return Err(ConfigError::new(SECTION, "rate_hz", 0, "must be > 0"));
        }
        // What the line carries at this rate must fit the baud rate (10 bits a byte).
        let bits = f64::from(self.rate_hz) * self.packet_bytes() as f64 * 10.0;
        if bits > f64::from(self.baud) * 0.9 {
            return Err(ConfigError::new(
                SECTION,
                "rate_hz",
                self.rate_hz,
                format!(
                    "{} bytes at {} Hz need {bits:.0} bit/s: more than 90 % of {} baud",
                    self.packet_bytes(),
                    self.rate_hz,
                    self.baud
                ),
            ));
        }
        for (v, field) in [
            (self.field_t_per_au, "field_t_per_au"),
            (self.reply_timeout_ms, "reply_timeout_ms"),
            (self.silence_timeout_ms, "silence_timeout_ms"),
            (self.reopen_ms, "reopen_ms"),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(ConfigError::new(
                    SECTION,
                    field,
                    v,
                    "must be finite and > 0",
                ));
            }
        }
        Ok(())
    }

    /// The output configuration requested: counter, sample time, acceleration, rate of turn,
    /// magnetic field and status word, each at `rate_hz`.
    pub fn outputs(&self) -> Vec<(u16, u16)> {
        let p = self.format.precision().bits();
        [
            xdi::PACKET_COUNTER,
            xdi::SAMPLE_TIME_FINE,
            xdi::ACCELERATION | p,
            xdi::RATE_OF_TURN | p,
            xdi::MAGNETIC_FIELD | p,
            xdi::STATUS_WORD,
        ]
        .iter()
        .map(|id| (*id, self.rate_hz))
        .collect()
    }

    /// Bytes of one MTData2 frame of [`Self::outputs`].
    pub fn packet_bytes(&self) -> usize {
        let real = self.format.precision().size();
        let payload = (3 + 2) + (3 + 4) + 3 * (3 + 3 * real) + (3 + 4);
        4 + payload + 1
    }
}

/// What the driver counted.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct MtiCounters {
    /// MTData2 packets in measurement.
    pub packets: u64,
    /// Samples published.
    pub samples: u64,
    /// Packets whose items do not parse.
    pub malformed: u64,
    /// Packets without an acceleration, a rate of turn or a field.
    pub missing_items: u64,
    /// Packets whose accelerometer or gyroscope clipped (refused).
    pub clipped: u64,
    /// Packets whose magnetometer clipped (used: the field is the filter's weakest input).
    pub mag_clipped: u64,
    /// Samples beyond the plausible ranges.
    pub implausible: u64,
    /// Samples with a NaN or an infinity.
    pub non_finite: u64,
    /// Packets lost, from the packet counter's jumps.
    pub lost_packets: u64,
    /// Packet-counter jumps (each a rejection reason count; the sample after it is used).
    pub counter_jumps: u64,
    /// Error messages from the device.
    pub device_errors: u64,
    /// Messages that fit no step (data before measurement, an answer to nothing asked).
    pub stray: u64,
    /// Configuration messages that timed out.
    pub timeouts: u64,
    /// Handshakes completed.
    pub configured: u64,
    /// Wake-ups (the device reset itself).
    pub wakeups: u64,
    /// Silences in measurement that restarted the handshake.
    pub silences: u64,
    /// Frames with a bad checksum.
    pub bad_checksum: u64,
    /// Bytes that were no frame.
    pub skipped_bytes: u64,
}

/// Where the handshake is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Step {
    /// Not started.
    Idle,
    /// Go to configuration sent.
    Config,
    /// Device id requested.
    DeviceId,
    /// Output configuration sent.
    Outputs,
    /// Go to measurement sent.
    Measurement,
    /// Streaming.
    Measuring,
    /// The device refused a message (its error code); retried after `reopen_ms`.
    Refused(u8),
}

/// The MTi driver.
#[derive(Clone, Debug)]
pub struct MtiDriver {
    cfg: MtiConfig,
    max_accel_mps2: f64,
    max_gyro_radps: f64,
    step: Step,
    sent_at: MonoTime,
    tries: u32,
    last_rx: MonoTime,
    splitter: Splitter,
    counters: MtiCounters,
    last_counter: Option<u16>,
    seq: u64,
    device_id: Option<u32>,
    outputs: Vec<u8>,
}

impl MtiDriver {
    /// A driver for `cfg`, refusing samples beyond `max_accel_mps2` and `max_gyro_radps`.
    pub fn new(
        cfg: &MtiConfig,
        max_accel_mps2: f64,
        max_gyro_radps: f64,
    ) -> Result<Self, ConfigError> {
        cfg.validate()?;
        Ok(Self {
            outputs: xsens::output_configuration(&cfg.outputs()),
            cfg: cfg.clone(),
            max_accel_mps2,
            max_gyro_radps,
            step: Step::Idle,
            sent_at: MonoTime(0),
            tries: 0,
            last_rx: MonoTime(0),
            splitter: Splitter::default(),
            counters: MtiCounters::default(),
            last_counter: None,
            seq: 0,
            device_id: None,
        })
    }

    /// What it counted (the line's counts included).
    pub fn counters(&self) -> MtiCounters {
        let line = self.splitter.counters();
        MtiCounters {
            bad_checksum: line.bad_checksum + line.too_long,
            skipped_bytes: line.skipped_bytes,
            ..self.counters
        }
    }

    /// Where the handshake is.
    pub fn step(&self) -> Step {
        self.step
    }

    /// The device id it reported.
    pub fn device_id(&self) -> Option<u32> {
        self.device_id
    }

    /// Whether samples are flowing.
    pub fn measuring(&self) -> bool {
        self.step == Step::Measuring
    }

    /// Starts (or restarts) the handshake: what to send goes to `tx`. A fresh port: bytes of
    /// the last one are dropped.
    pub fn start(&mut self, now: MonoTime, tx: &mut Vec<u8>) {
        self.splitter = Splitter::default();
        self.restart(now, tx);
    }

    fn restart(&mut self, now: MonoTime, tx: &mut Vec<u8>) {
        self.tries = 0;
        self.last_counter = None;
        self.send(Step::Config, now, tx);
    }

    fn send(&mut self, step: Step, now: MonoTime, tx: &mut Vec<u8>) {
        self.step = step;
        self.sent_at = now;
        let (m, payload): (u8, &[u8]) = match step {
            Step::Config => (mid::GOTO_CONFIG, &[]),
            Step::DeviceId => (mid::REQ_DID, &[]),
            Step::Outputs => (mid::SET_OUTPUT_CONFIGURATION, &self.outputs),
            Step::Measurement => (mid::GOTO_MEASUREMENT, &[]),
            Step::Idle | Step::Measuring | Step::Refused(_) => return,
        };
        // Every payload here is far below the extended length's limit.
        let _ = xsens::encode(m, payload, tx);
    }

    /// The next step after the answer to `step`.
    fn next(&mut self, now: MonoTime, tx: &mut Vec<u8>) {
        self.tries = 0;
        let next = match self.step {
            Step::Config => Step::DeviceId,
            Step::DeviceId => Step::Outputs,
            Step::Outputs => Step::Measurement,
            _ => {
                self.counters.configured += 1;
                self.last_rx = now;
                Step::Measuring
            }
        };
        self.send(next, now, tx);
    }

    /// Takes bytes read at `now`: answers move the handshake on (what to send goes to `tx`),
    /// every accepted sample goes to `out`.
    pub fn push(
        &mut self,
        bytes: &[u8],
        now: MonoTime,
        tx: &mut Vec<u8>,
        out: &mut dyn FnMut(ImuSample),
    ) {
        let mut splitter = std::mem::take(&mut self.splitter);
        splitter.push(bytes, &mut |m| self.message(m, now, tx, out));
        self.splitter = splitter;
    }

    fn message(
        &mut self,
        m: Message<'_>,
        now: MonoTime,
        tx: &mut Vec<u8>,
        out: &mut dyn FnMut(ImuSample),
    ) {
        self.last_rx = now;
        let answers = |s: Step| match s {
            Step::Config => Some(mid::ack(mid::GOTO_CONFIG)),
            Step::DeviceId => Some(mid::DEVICE_ID),
            Step::Outputs => Some(mid::ack(mid::SET_OUTPUT_CONFIGURATION)),
            Step::Measurement => Some(mid::ack(mid::GOTO_MEASUREMENT)),
            _ => None,
        };
        match m.mid {
            mid::MTDATA2 if self.step == Step::Measuring => {
                if let Some(s) = self.sample(m.payload, now) {
                    self.counters.samples += 1;
                    out(s);
                }
            }
            mid::ERROR => {
                self.counters.device_errors += 1;
                if !matches!(self.step, Step::Measuring | Step::Idle) {
                    self.step = Step::Refused(m.payload.first().copied().unwrap_or(0));
                    self.sent_at = now;
                }
            }
            mid::WAKEUP => {
                // The device reset: acknowledged, it stays in configuration for the handshake.
                self.counters.wakeups += 1;
                let _ = xsens::encode(mid::WAKEUP_ACK, &[], tx);
                self.restart(now, tx);
            }
            x if Some(x) == answers(self.step) => {
                match self.step {
                    Step::DeviceId => {
                        if let [a, b, c, d] = *m.payload {
                            self.device_id = Some(u32::from_be_bytes([a, b, c, d]));
                        }
                    }
                    // The device answers with the configuration it took: anything else is a
                    // refusal by other means.
                    Step::Outputs if m.payload != self.outputs.as_slice() => {
                        self.counters.device_errors += 1;
                        self.step = Step::Refused(xsens::error_code::INVALID_PARAMETER);
                        self.sent_at = now;
                        return;
                    }
                    _ => {}
                }
                self.next(now, tx);
            }
            _ => self.counters.stray += 1,
        }
    }

    /// The line is quiet at `now`: a configuration message unanswered for the reply timeout
    /// is resent (the handshake starts over after `retries`); a refusal is retried after
    /// `reopen_ms`; in measurement, a silence of `silence_timeout_ms` starts the handshake
    /// over. Returns whether the device is taken as gone (the silence).
    pub fn poll(&mut self, now: MonoTime, tx: &mut Vec<u8>) -> bool {
        let since = |t: MonoTime| now.0.saturating_sub(t.0) as f64 * 1e-6;
        match self.step {
            Step::Idle => false,
            Step::Measuring => {
                if since(self.last_rx) > self.cfg.silence_timeout_ms {
                    self.counters.silences += 1;
                    self.restart(now, tx);
                    return true;
                }
                false
            }
            Step::Refused(_) => {
                if since(self.sent_at) > self.cfg.reopen_ms {
                    self.restart(now, tx);
                }
                false
            }
            step => {
                if since(self.sent_at) > self.cfg.reply_timeout_ms {
                    self.counters.timeouts += 1;
                    self.tries += 1;
                    if self.tries > self.cfg.retries {
                        self.restart(now, tx);
                    } else {
                        self.send(step, now, tx);
                    }
                }
                false
            }
        }
    }

    fn sample(&mut self, payload: &[u8], now: MonoTime) -> Option<ImuSample> {
        self.counters.packets += 1;
        let Ok(d) = xsens::parse_mtdata2(payload) else {
            self.counters.malformed += 1;
            return None;
        };
        if let Some(c) = d.packet_counter {
            if let Some(last) = self.last_counter {
                let gap = c.wrapping_sub(last).wrapping_sub(1);
                // A counter that went back (or repeated) is a device that restarted counting:
                // nothing lost that can be told, nothing counted.
                if gap != 0 && gap < 0x8000 {
                    self.counters.lost_packets += u64::from(gap);
                    self.counters.counter_jumps += 1;
                }
            }
            self.last_counter = Some(c);
        }
        let (Some(acc), Some(gyro), Some(mag)) =
            (d.acceleration_mps2, d.rate_of_turn_radps, d.magnetic_field)
        else {
            self.counters.missing_items += 1;
            return None;
        };
        let sw = d.status.unwrap_or(0);
        if sw & (status::ACC_CLIP | status::GYR_CLIP) != 0 {
            self.counters.clipped += 1;
            return None;
        }
        if sw & status::MAG_CLIP != 0 {
            self.counters.mag_clipped += 1;
        }
        let all = acc.iter().chain(&gyro).chain(&mag);
        if !all.clone().all(|v| v.is_finite()) {
            self.counters.non_finite += 1;
            return None;
        }
        if acc.iter().any(|a| a.abs() > self.max_accel_mps2)
            || gyro.iter().any(|g| g.abs() > self.max_gyro_radps)
        {
            self.counters.implausible += 1;
            return None;
        }
        self.seq += 1;
        let mut s = ImuSample::zeroed();
        s.header = Header::new(Stage::Acquisition, self.seq, now.0);
        s.accel_mps2 = acc;
        s.gyro_radps = gyro;
        s.mag_t = mag.map(|m| m * self.cfg.field_t_per_au);
        s.sensor_id = self.cfg.sensor_id;
        Some(s)
    }
}

/// Adds the driver's refusals to a stage's rejection counters.
pub fn rejections(c: &MtiCounters, into: &mut StageCounters) {
    let mut set = |r: Reject, v: u64| {
        if let Some(x) = into.rejections.get_mut(r as usize) {
            *x += v;
        }
    };
    set(
        Reject::BadCode,
        c.malformed + c.device_errors + c.bad_checksum,
    );
    set(Reject::BadCount, c.missing_items);
    set(Reject::Saturated, c.clipped + c.mag_clipped);
    set(Reject::OutOfRange, c.implausible);
    set(Reject::NonFinite, c.non_finite);
    set(Reject::SeqGap, c.counter_jumps);
}

#[cfg(test)]
mod tests {
    use super::*;
    use exo_emulators::mti_device::{Measurement, MtiDevice, Ranges, State};

    const MS: u64 = 1_000_000;

    fn driver() -> MtiDriver {
        MtiDriver::new(&MtiConfig::default(), 16.0 * 9.81, 35.0).unwrap()
    }

    const STILL: Measurement = Measurement {
        accel_mps2: [0.1, -0.2, 9.81],
        gyro_radps: [0.01, -0.02, 0.03],
        mag_au: [0.4, 0.0, -0.9],
        temperature_c: 30.0,
    };

    /// Driver and device on one line: every reply and every sample of `ticks` ticks (1 ms
    /// apart, the device sampling each) crosses it; `on_line` may change what the host gets.
    fn run(
        drv: &mut MtiDriver,
        dev: &mut MtiDevice,
        ticks: u64,
        t0: u64,
        m: &mut dyn FnMut(u64) -> Measurement,
        on_line: &mut dyn FnMut(u64, &mut Vec<u8>),
    ) -> Vec<ImuSample> {
        let mut got = Vec::new();
        let mut tx = Vec::new();
        let mut rx = Vec::new();
        if drv.step() == Step::Idle {
            drv.start(MonoTime(t0 * MS), &mut tx);
        }
        for t in t0..t0 + ticks {
            let now = MonoTime(t * MS);
            dev.input(&tx, &mut rx);
            tx.clear();
            dev.sample(&m(t), &mut rx);
            on_line(t, &mut rx);
            drv.push(&rx, now, &mut tx, &mut |s| got.push(s));
            rx.clear();
            drv.poll(now, &mut tx);
        }
        got
    }

    #[test]
    fn the_handshake_configures_the_device_and_its_packets_become_si_samples() {
        let (mut drv, mut dev) = (
            driver(),
            MtiDevice::new(0x0360_1234, 120, Ranges::default()),
        );
        // A powered device streams before it is configured: not samples.
        let mut early = Vec::new();
        dev.sample(&STILL, &mut early);
        drv.push(&early, MonoTime(0), &mut Vec::new(), &mut |_| {
            unreachable!("a sample before the handshake")
        });
        let got = run(&mut drv, &mut dev, 20, 1, &mut |_| STILL, &mut |_, _| {});
        assert_eq!(drv.step(), Step::Measuring);
        assert_eq!(drv.device_id(), Some(0x0360_1234));
        assert_eq!(dev.state(), State::Measurement);
        assert_eq!(dev.outputs(), MtiConfig::default().outputs().as_slice());
        let c = drv.counters();
        assert_eq!(c.stray, 1, "{c:?}");
        assert_eq!(c.configured, 1);
        // Four exchanges, then a sample per tick.
        assert!(got.len() >= 14, "{}", got.len());
        let s = got[0];
        assert!((s.accel_mps2[2] - 9.81).abs() < 1e-5);
        assert!((s.gyro_radps[1] + 0.02).abs() < 1e-7);
        let t = exo_types::device::MTI_TESLA_PER_AU;
        assert!((s.mag_t[2] + 0.9 * t).abs() < 1e-7 * t); // float32
        assert_eq!(s.header.source, Stage::Acquisition as u16);
        assert!(
            got.windows(2)
                .all(|w| w[1].header.seq == w[0].header.seq + 1)
        );
        assert_eq!(c.lost_packets, 0);
    }

    #[test]
    fn every_precision_arrives_within_its_resolution() {
        for (format, tol) in [
            (RealFormat::Float32, 1e-6),
            (RealFormat::Fixed1220, 2e-6),
            (RealFormat::Fixed1632, 1e-9),
            (RealFormat::Float64, 0.0),
        ] {
            let cfg = MtiConfig {
                format,
                baud: 921_600,
                ..MtiConfig::default()
            };
            let mut drv = MtiDriver::new(&cfg, 160.0, 35.0).unwrap();
            let mut dev = MtiDevice::new(1, 120, Ranges::default());
            let got = run(&mut drv, &mut dev, 10, 1, &mut |_| STILL, &mut |_, _| {});
            let s = got.last().unwrap();
            for (a, b) in s.accel_mps2.iter().zip(STILL.accel_mps2) {
                assert!(
                    (a - b).abs() <= tol * b.abs().max(1.0),
                    "{format:?}: {a} vs {b}"
                );
            }
        }
    }

    #[test]
    fn clipping_lost_packets_and_garbage_are_counted_and_the_stream_goes_on() {
        let (mut drv, mut dev) = (driver(), MtiDevice::new(1, 120, Ranges::default()));
        run(&mut drv, &mut dev, 10, 1, &mut |_| STILL, &mut |_, _| {});
        let before = drv.counters().samples;
        let mut hard = |t: u64| Measurement {
            gyro_radps: if t == 20 {
                [50.0, 0.0, 0.0]
            } else {
                STILL.gyro_radps
            },
            ..STILL
        };
        let got = run(
            &mut drv,
            &mut dev,
            30,
            11,
            &mut hard,
            &mut |t, line| match t {
                // Two packets lost on the line.
                25 | 26 => line.clear(),
                // Garbage, then a corrupted packet, then a clean one.
                30 => {
                    line.splice(0..0, [0xFA, 0xFF, 0x36, 0x09, 1, 2, 3, 0x13]);
                }
                31 => {
                    let n = line.len();
                    line[n / 2] ^= 0x40;
                }
                _ => {}
            },
        );
        let c = drv.counters();
        assert_eq!(c.clipped, 1, "{c:?}");
        assert_eq!(c.lost_packets, 3, "two on the line, one corrupted: {c:?}");
        assert_eq!(c.counter_jumps, 2);
        assert!(c.bad_checksum >= 1 && c.skipped_bytes > 0, "{c:?}");
        // 30 ticks: one clipped, two lost, one corrupted.
        assert_eq!(got.len(), 26);
        assert_eq!(c.samples, before + 26);
        let mut sc = StageCounters::default();
        rejections(&c, &mut sc);
        assert_eq!(sc.rejections[Reject::Saturated as usize], 1);
        assert_eq!(sc.rejections[Reject::SeqGap as usize], 2);
    }

    #[test]
    fn a_device_that_resets_or_falls_silent_is_configured_again() {
        let (mut drv, mut dev) = (driver(), MtiDevice::new(1, 120, Ranges::default()));
        run(&mut drv, &mut dev, 10, 1, &mut |_| STILL, &mut |_, _| {});
        // A reset from elsewhere (its own watchdog): it wakes up, the driver acknowledges
        // and configures it again.
        let mut reset = Vec::new();
        xsens::encode(mid::RESET, &[], &mut reset).unwrap();
        dev.input(&reset, &mut Vec::new());
        let mut wake = Vec::new();
        xsens::encode(mid::WAKEUP, &[], &mut wake).unwrap();
        let mut tx = Vec::new();
        drv.push(&wake, MonoTime(11 * MS), &mut tx, &mut |_| {});
        // The wake-up acknowledged, its answer to go-to-configuration lost on the line.
        dev.input(&tx, &mut Vec::new());
        assert_eq!(dev.state(), State::Config);
        assert_eq!(drv.step(), Step::Config);
        let got = run(&mut drv, &mut dev, 150, 12, &mut |_| STILL, &mut |_, _| {});
        let c = drv.counters();
        assert_eq!((c.wakeups, c.timeouts, c.configured), (1, 1, 2), "{c:?}");
        assert!(!got.is_empty());
        // Silence: nothing from the device for 150 ms.
        let got = run(
            &mut drv,
            &mut dev,
            400,
            200,
            &mut |_| STILL,
            &mut |t, line| {
                if t < 350 {
                    line.clear();
                }
            },
        );
        let c = drv.counters();
        assert_eq!(c.silences, 1, "{c:?}");
        // The driver restarted the handshake; the line back, the samples flow again.
        assert!(c.timeouts >= 2);
        assert_eq!(drv.step(), Step::Measuring);
        assert_eq!(c.configured, 3);
        assert!(got.len() > 100, "{}", got.len());
    }

    #[test]
    fn a_rate_the_device_cannot_make_is_refused_and_retried_later() {
        let cfg = MtiConfig {
            rate_hz: 50,
            ..MtiConfig::default()
        };
        let mut drv = MtiDriver::new(&cfg, 160.0, 35.0).unwrap();
        let mut dev = MtiDevice::new(1, 120, Ranges::default());
        let got = run(&mut drv, &mut dev, 20, 1, &mut |_| STILL, &mut |_, _| {});
        assert!(got.is_empty());
        assert_eq!(
            drv.step(),
            Step::Refused(xsens::error_code::INVALID_PARAMETER)
        );
        assert_eq!(dev.state(), State::Config);
        // After reopen_ms it tries again (and is refused again).
        run(&mut drv, &mut dev, 600, 21, &mut |_| STILL, &mut |_, _| {});
        assert!(drv.counters().device_errors >= 2);
    }

    #[test]
    fn a_configuration_that_cannot_work_is_refused_by_name() {
        for (cfg, field) in [
            (
                MtiConfig {
                    rate_hz: 400,
                    ..MtiConfig::default()
                },
                "rate_hz",
            ),
            (
                MtiConfig {
                    field_t_per_au: f64::NAN,
                    ..MtiConfig::default()
                },
                "field_t_per_au",
            ),
            (
                MtiConfig {
                    port: " ".into(),
                    ..MtiConfig::default()
                },
                "port",
            ),
        ] {
            let e = cfg.validate().unwrap_err().to_string();
            assert!(e.contains(field), "{e}");
        }
    }

    #[test]
    fn arbitrary_bytes_never_panic() {
        let mut drv = driver();
        let mut tx = Vec::new();
        drv.start(MonoTime(0), &mut tx);
        let mut x = 0x9E37_79B9_7F4A_7C15u64;
        let mut data = Vec::new();
        xsens::encode(
            mid::MTDATA2,
            &[0x40, 0x20, 0x0C, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12],
            &mut data,
        )
        .unwrap();
        for round in 0..3000u64 {
            let mut bytes = Vec::new();
            for _ in 0..(round % 41) {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                match x % 11 {
                    0 => bytes.push(xsens::PREAMBLE),
                    1 => bytes.extend_from_slice(&data),
                    _ => bytes.push(x as u8),
                }
            }
            drv.push(&bytes, MonoTime(round * MS), &mut tx, &mut |_| {});
            drv.poll(MonoTime(round * MS), &mut tx);
            tx.clear();
        }
    }
}
