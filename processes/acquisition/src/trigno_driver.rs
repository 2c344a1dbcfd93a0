//! The Delsys Trigno driver's logic (no I/O): its settings, the replies it reads at start-up
//! (the EMG rate from the frame interval and the samples per frame, the byte order, each
//! sensor's pairing), and the EMG data port's stream turned into the chain's [`EmgFrame`]s:
//! the montage's channels picked from the base's 16, resampled from the base's rate (1925.93 Hz
//! native, 2000 Hz upsampled) to the chain's 1 kHz by linear interpolation, cut into batches
//! at the sensor rate, each sample checked. A stream that turns implausible (values far beyond
//! the sensors' ±11 mV: the float stream lost its alignment) asks for a reconnection.
//!
//! The sockets are the process's (`process::trigno`), which feeds [`TrignoStream::push`] what
//! it reads with the time it read it.

use exo_devices::trigno::{self, CHANNELS, EMG_RANGE_V, Endian, SampleSplitter};
use exo_types::{ConfigError, EmgFrame, Header, MAX_EMG_BATCH, MonoTime, Reject, Stage};
use exo_types::{MAX_EMG_CHANNELS, StageCounters};
use serde::{Deserialize, Serialize};

const SECTION: &str = "acquisition.trigno";

/// `[acquisition.trigno]`: the EMG system, a Delsys Trigno base behind its SDK server (read
/// where the chain's table has acquisition publish the EMG frames itself).
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct TrignoConfig {
    /// The server: a host name or address (its ports below), or `@domain/NAME`, a file in the
    /// run's domain folder holding `HOST COMMAND_PORT EMG_PORT` (where the plant's emulated
    /// server says where it listens).
    pub server: String,
    /// The command port.
    pub command_port: u16,
    /// The EMG data port.
    pub emg_port: u16,
    /// The sensor slot (1–16) of each montage channel, in the montage's order.
    pub sensors: Vec<u8>,
    /// Ask the base to upsample to 2000 Hz (`UPSAMPLE ON`); else its native rate.
    pub upsample: bool,
    /// The chain's EMG rate the stream is resampled to, Hz.
    pub output_rate_hz: f64,
    /// Frames published per second (the sensor rate the synergy stage runs at), Hz.
    pub batch_rate_hz: f64,
    /// How long a command may wait for its reply, ms.
    pub reply_timeout_ms: f64,
    /// How long after `START` the first data may take, ms (a real base takes about 2 s).
    pub start_timeout_ms: f64,
    /// Silence on the data port, once streaming, after which the server is taken as gone, ms.
    pub silence_timeout_ms: f64,
    /// Between attempts to reach a server that is gone, ms.
    pub reconnect_ms: f64,
    /// A value beyond this many times the sensors' range is the stream misaligned.
    pub misaligned_over_range: f64,
    /// How often each configured sensor is asked whether it is active while streaming, ms (one
    /// sensor at a time, in turn).
    pub sensor_check_ms: f64,
}

impl Default for TrignoConfig {
    fn default() -> Self {
        Self {
            server: "@domain/trigno".into(),
            command_port: trigno::COMMAND_PORT,
            emg_port: trigno::EMG_PORT,
            sensors: (1..=6).collect(),
            upsample: false,
            output_rate_hz: 1000.0,
            batch_rate_hz: 120.0,
            reply_timeout_ms: 1000.0,
            start_timeout_ms: 3000.0,
            silence_timeout_ms: 200.0,
            reconnect_ms: 200.0,
            misaligned_over_range: 100.0,
            sensor_check_ms: 1000.0,
        }
    }
}

impl TrignoConfig {
    /// Checks every field; NaN fails every check.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if self.server.trim().is_empty() {
            return Err(ConfigError::new(
                SECTION,
                "server",
                "\"\"",
                "must name a server",
            ));
        }
        if self.sensors.is_empty()
            || self.sensors.len() > MAX_EMG_CHANNELS
            || self
                .sensors
                .iter()
                .any(|s| !(1..=CHANNELS as u8).contains(s))
        {
            return Err(ConfigError::new(
                SECTION,
                "sensors",
                format!("{:?}", self.sensors),
                "must be 1 to 16 sensor slots, each in 1..=16",
            ));
        }
        let mut seen = self.sensors.clone();
        seen.sort_unstable();
        seen.dedup();
        if seen.len() != self.sensors.len() {
            return Err(ConfigError::new(
                SECTION,
                "sensors",
                format!("{:?}", self.sensors),
                "must name each slot once",
            ));
        }
        for (v, field) in [
            (self.output_rate_hz, "output_rate_hz"),
            (self.batch_rate_hz, "batch_rate_hz"),
            (self.reply_timeout_ms, "reply_timeout_ms"),
            (self.start_timeout_ms, "start_timeout_ms"),
            (self.silence_timeout_ms, "silence_timeout_ms"),
            (self.reconnect_ms, "reconnect_ms"),
            (self.misaligned_over_range, "misaligned_over_range"),
            (self.sensor_check_ms, "sensor_check_ms"),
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
        if self.output_rate_hz / self.batch_rate_hz > (MAX_EMG_BATCH - 1) as f64 {
            return Err(ConfigError::new(
                SECTION,
                "batch_rate_hz",
                self.batch_rate_hz,
                "output_rate_hz / batch_rate_hz must leave a batch within 15 samples",
            ));
        }
        Ok(())
    }
}

/// The EMG rate a base reports: samples per frame over the frame interval (the replies to
/// `MAX SAMPLES EMG?` and `FRAME INTERVAL?`), Hz; `None` when either is not a positive number.
pub fn rate_from_replies(samples: &str, interval_s: &str) -> Option<f64> {
    let n: f64 = samples.trim().parse().ok()?;
    let t: f64 = interval_s.trim().parse().ok()?;
    (n.is_finite() && t.is_finite() && n > 0.0 && t > 0.0 && n / t < 100_000.0).then(|| n / t)
}

/// The byte order a base reports (`ENDIANNESS?`).
pub fn endian_from_reply(r: &str) -> Option<Endian> {
    match r.trim().to_ascii_uppercase().as_str() {
        "LITTLE" => Some(Endian::Little),
        "BIG" => Some(Endian::Big),
        _ => None,
    }
}

/// What the stream counted.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct TrignoCounters {
    /// Samples of the base's rate taken.
    pub samples_in: u64,
    /// Samples of the output rate made.
    pub samples_out: u64,
    /// Frames published.
    pub frames: u64,
    /// Frames with a saturated channel (published, the mask set).
    pub saturated: u64,
    /// Base samples with a NaN or an infinity (dropped; the interpolation holds the last).
    pub non_finite: u64,
    /// Times the stream turned implausible (a reconnection asked for).
    pub misaligned: u64,
    /// Connections made (command and data).
    pub connections: u64,
    /// Times the server was lost.
    pub losses: u64,
    /// Times a configured sensor was found not paired or not active (at start-up, or turned
    /// off while streaming: its channel reads zeros).
    pub sensors_missing: u64,
    /// Replies that were not what the command asks for.
    pub bad_replies: u64,
}

/// What one connection's stream hands the next: the frames' numbering and origins, the counts.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Carry {
    /// The last frame's sequence number.
    pub seq: u64,
    /// The last frame's origin, ns.
    pub last_origin: u64,
    /// The counts so far.
    pub counters: TrignoCounters,
}

/// The data port's stream for one connection.
#[derive(Clone, Debug)]
pub struct TrignoStream {
    sensors: Vec<usize>,
    rate_in_hz: f64,
    rate_out_hz: f64,
    batch_rate_hz: f64,
    limit_v: f64,
    splitter: SampleSplitter,
    /// The previous base sample (the montage's channels) and its index.
    prev: Option<(u64, [f64; MAX_EMG_CHANNELS])>,
    index_in: u64,
    index_out: u64,
    batch: Vec<[f64; MAX_EMG_CHANNELS]>,
    batches: u64,
    seq: u64,
    last_origin: u64,
    counters: TrignoCounters,
    misaligned: bool,
    /// Channels a base sample saturated since the last frame (resampling may not land on it).
    clipped: u16,
}

impl TrignoStream {
    /// A stream at the base's `rate_in_hz` in `endian`, for `cfg`.
    pub fn new(cfg: &TrignoConfig, rate_in_hz: f64, endian: Endian) -> Self {
        Self {
            sensors: cfg.sensors.iter().map(|s| usize::from(*s) - 1).collect(),
            rate_in_hz,
            rate_out_hz: cfg.output_rate_hz,
            batch_rate_hz: cfg.batch_rate_hz,
            limit_v: cfg.misaligned_over_range * EMG_RANGE_V,
            splitter: SampleSplitter::new(endian),
            prev: None,
            index_in: 0,
            index_out: 0,
            batch: Vec::with_capacity(MAX_EMG_BATCH),
            batches: 0,
            seq: 0,
            last_origin: 0,
            counters: TrignoCounters::default(),
            misaligned: false,
            clipped: 0,
        }
    }

    /// Continues the numbering, the origins and the counts of `old` (a reconnection).
    pub fn continuing(self, old: &TrignoStream) -> Self {
        self.resuming(old.carry())
    }

    /// Continues from `carry` (a reconnection: the frames' numbers and origins go on).
    pub fn resuming(mut self, carry: Carry) -> Self {
        self.seq = carry.seq;
        self.last_origin = carry.last_origin;
        self.counters = carry.counters;
        self
    }

    /// What a later stream continues from.
    pub fn carry(&self) -> Carry {
        Carry {
            seq: self.seq,
            last_origin: self.last_origin,
            counters: self.counters,
        }
    }

    /// What it counted.
    pub fn counters(&self) -> TrignoCounters {
        self.counters
    }

    /// The stream with its counts replaced (what the command port found added).
    pub fn with_counters(mut self, c: TrignoCounters) -> Self {
        self.counters = c;
        self
    }

    /// Whether the stream turned implausible (reconnect the data port).
    pub fn misaligned(&self) -> bool {
        self.misaligned
    }

    /// The output samples due once base sample `i` is in: those whose instant is at or
    /// before it.
    fn due(&self, i: u64) -> u64 {
        // Output sample k is at k / rate_out; base sample i at i / rate_in.
        ((i as f64) * self.rate_out_hz / self.rate_in_hz).floor() as u64 + 1
    }

    /// Takes bytes read at `now`; every frame made goes to `out`.
    pub fn push(&mut self, bytes: &[u8], now: MonoTime, out: &mut dyn FnMut(EmgFrame)) {
        let mut samples: Vec<[f32; CHANNELS]> = Vec::new();
        self.splitter.push(bytes, &mut |s| samples.push(*s));
        let period_ns = (1e9 / self.rate_out_hz).round() as u64;
        let mut made: Vec<[f64; MAX_EMG_CHANNELS]> = Vec::new();
        for s in samples {
            if self.misaligned {
                break;
            }
            let mut v = [0f64; MAX_EMG_CHANNELS];
            let mut finite = true;
            let mut clipped = 0u16;
            for (c, (slot, &ch)) in v.iter_mut().zip(&self.sensors).enumerate() {
                let x = f64::from(s[ch]);
                finite &= x.is_finite();
                if x.abs() > self.limit_v {
                    self.misaligned = true;
                }
                if x.abs() >= EMG_RANGE_V * 0.999 {
                    clipped |= 1 << c;
                }
                *slot = x;
            }
            self.clipped |= clipped;
            if self.misaligned {
                self.counters.misaligned += 1;
                break;
            }
            let i = self.index_in;
            self.index_in += 1;
            self.counters.samples_in += 1;
            if !finite {
                self.counters.non_finite += 1;
                continue;
            }
            let Some((pi, pv)) = self.prev else {
                // The first sample: output sample 0 (and any before it) is this one.
                while self.index_out < self.due(i) {
                    made.push(v);
                    self.index_out += 1;
                }
                self.prev = Some((i, v));
                continue;
            };
            while self.index_out < self.due(i) {
                let t = self.index_out as f64 * self.rate_in_hz / self.rate_out_hz;
                let span = (i - pi) as f64;
                let w = ((t - pi as f64) / span).clamp(0.0, 1.0);
                let mut o = [0f64; MAX_EMG_CHANNELS];
                for c in 0..self.sensors.len() {
                    o[c] = pv[c] + w * (v[c] - pv[c]);
                }
                made.push(o);
                self.index_out += 1;
            }
            self.prev = Some((i, v));
        }
        // The newest sample made arrived now; each before it one output period earlier.
        let n = made.len() as u64;
        for (k, o) in made.into_iter().enumerate() {
            self.counters.samples_out += 1;
            self.batch.push(o);
            let boundary = (((self.batches + 1) as f64) * self.rate_out_hz / self.batch_rate_hz)
                .round() as u64;
            // This connection's samples (the counters go on across reconnections).
            if self.index_out - (n - 1 - k as u64) >= boundary || self.batch.len() == MAX_EMG_BATCH
            {
                let after = n - 1 - k as u64;
                let first = now
                    .0
                    .saturating_sub((after + self.batch.len() as u64 - 1) * period_ns);
                self.emit(first.max(self.last_origin), period_ns, out);
                self.batches += 1;
            }
        }
    }

    fn emit(&mut self, origin_ns: u64, period_ns: u64, out: &mut dyn FnMut(EmgFrame)) {
        let mut f = EmgFrame::zeroed();
        f.saturated_mask = std::mem::take(&mut self.clipped);
        self.seq += 1;
        f.header = Header::new(Stage::Acquisition, self.seq, origin_ns);
        f.sample_period_ns = period_ns;
        f.channels = self.sensors.len() as u8;
        f.samples = self.batch.len() as u8;
        for (row, s) in f.volts.iter_mut().zip(&self.batch) {
            *row = *s;
            for (c, v) in s.iter().take(self.sensors.len()).enumerate() {
                if v.abs() >= EMG_RANGE_V * 0.999 {
                    f.saturated_mask |= 1 << c;
                }
            }
        }
        if f.saturated_mask != 0 {
            self.counters.saturated += 1;
        }
        self.batch.clear();
        self.last_origin = origin_ns;
        self.counters.frames += 1;
        out(f);
    }
}

/// Adds the driver's refusals to a stage's rejection counters.
pub fn rejections(c: &TrignoCounters, into: &mut StageCounters) {
    let mut set = |r: Reject, v: u64| {
        if let Some(x) = into.rejections.get_mut(r as usize) {
            *x += v;
        }
    };
    set(Reject::NonFinite, c.non_finite);
    set(Reject::Saturated, c.saturated);
    set(Reject::BadCode, c.misaligned + c.bad_replies);
    set(Reject::BadCount, c.sensors_missing);
}

#[cfg(test)]
mod tests {
    use super::*;
    use exo_devices::trigno::encode_sample;

    const MS: u64 = 1_000_000;

    /// `n` base samples of a 37 Hz sine (amplitude 1 mV, phase per channel) at `rate_hz`.
    fn sine(n: u64, rate_hz: f64, endian: Endian) -> Vec<u8> {
        let mut v = Vec::new();
        for i in 0..n {
            let t = i as f64 / rate_hz;
            let mut s = [0f32; CHANNELS];
            for (c, x) in s.iter_mut().enumerate() {
                *x = (1e-3 * (2.0 * std::f64::consts::PI * 37.0 * t + c as f64).sin()) as f32;
            }
            encode_sample(&s, endian, &mut v);
        }
        v
    }

    fn frames(cfg: &TrignoConfig, rate: f64, bytes: &[u8], chunk: usize) -> Vec<EmgFrame> {
        let mut s = TrignoStream::new(cfg, rate, Endian::Little);
        let mut got = Vec::new();
        for (k, c) in bytes.chunks(chunk).enumerate() {
            s.push(c, MonoTime(1_000 * MS + k as u64 * 13 * MS), &mut |f| {
                got.push(f)
            });
        }
        got
    }

    #[test]
    fn the_native_rate_is_resampled_to_1khz_within_the_interpolations_error() {
        let cfg = TrignoConfig {
            sensors: vec![3, 1],
            ..TrignoConfig::default()
        };
        let rate = rate_from_replies("26", "0.0135").unwrap();
        assert!((rate - 1925.926).abs() < 1e-3);
        // Two seconds, in the base's 13.5 ms frames of 26 samples.
        let bytes = sine(2 * 1926, rate, Endian::Little);
        let got = frames(&cfg, rate, &bytes, 26 * trigno::SAMPLE_BYTES);
        let out: Vec<[f64; MAX_EMG_CHANNELS]> = got
            .iter()
            .flat_map(|f| f.volts[..usize::from(f.samples)].to_vec())
            .collect();
        // About 2000 output samples, each the sine at k ms; linear interpolation of a 37 Hz
        // sine at 1.93 kHz errs by at most (ωh)²/8 of its amplitude: 0.18 %.
        assert!((1995..=2001).contains(&out.len()), "{}", out.len());
        for (k, o) in out.iter().enumerate() {
            let t = k as f64 * 1e-3;
            for (c, slot) in [(0usize, 2usize), (1, 0)] {
                let want = 1e-3 * (2.0 * std::f64::consts::PI * 37.0 * t + slot as f64).sin();
                assert!(
                    (o[c] - want).abs() < 1e-5,
                    "k {k} ch {c}: {} vs {want}",
                    o[c]
                );
            }
        }
        // Batches at the sensor rate: 8 or 9 samples, 1 ms apart, channels as the montage.
        assert!(got.iter().all(|f| (8..=9).contains(&f.samples)));
        assert!(
            got.iter()
                .all(|f| f.channels == 2 && f.sample_period_ns == MS)
        );
        assert!(
            got.windows(2)
                .all(|w| w[1].header.seq == w[0].header.seq + 1
                    && w[1].header.origin_ns >= w[0].header.origin_ns)
        );
    }

    #[test]
    fn a_reconnected_stream_goes_on_numbering_at_the_sensor_rate() {
        let cfg = TrignoConfig::default();
        let rate = 2000.0;
        let mut s = TrignoStream::new(&cfg, rate, Endian::Little);
        let mut got = Vec::new();
        s.push(&sine(1000, rate, Endian::Little), MonoTime(MS), &mut |f| {
            got.push(f)
        });
        let carry = s.carry();
        let mut s = TrignoStream::new(&cfg, rate, Endian::Little).resuming(carry);
        s.push(
            &sine(1000, rate, Endian::Little),
            MonoTime(900 * MS),
            &mut |f| got.push(f),
        );
        assert!(
            got.iter().all(|f| (8..=9).contains(&f.samples)),
            "{:?}",
            got.iter().map(|f| f.samples).collect::<Vec<_>>()
        );
        assert!(
            got.windows(2)
                .all(|w| w[1].header.seq == w[0].header.seq + 1)
        );
        assert_eq!(s.counters().frames, got.len() as u64);
    }

    #[test]
    fn upsampled_2khz_and_a_big_endian_stream_arrive_alike() {
        let cfg = TrignoConfig::default();
        let rate = rate_from_replies("27", "0.0135").unwrap();
        assert!((rate - 2000.0).abs() < 1e-9);
        let mut s = TrignoStream::new(&cfg, rate, Endian::Big);
        let mut got = Vec::new();
        s.push(&sine(400, rate, Endian::Big), MonoTime(MS), &mut |f| {
            got.push(f)
        });
        let n: usize = got.iter().map(|f| usize::from(f.samples)).sum();
        // 400 samples at 2 kHz are 200 ms: 200 output samples (the last one waits for more).
        assert!((199..=200).contains(&n), "{n}");
        // Every other base sample falls on an output instant: exact.
        let want = 1e-3 * (2.0 * std::f64::consts::PI * 37.0 * 0.05f64).sin();
        let all: Vec<_> = got
            .iter()
            .flat_map(|f| f.volts[..usize::from(f.samples)].to_vec())
            .collect();
        assert!((all[50][0] - want).abs() < 1e-9);
    }

    #[test]
    fn saturation_nan_and_a_misaligned_stream_are_counted() {
        let cfg = TrignoConfig::default();
        let mut s = TrignoStream::new(&cfg, 2000.0, Endian::Little);
        let mut bytes = Vec::new();
        let mut x = [0f32; CHANNELS];
        for i in 0..40 {
            x[1] = if i == 5 { 0.011 } else { 1e-4 };
            x[2] = if i == 7 { f32::NAN } else { 0.0 };
            encode_sample(&x, Endian::Little, &mut bytes);
        }
        let mut got = Vec::new();
        s.push(&bytes, MonoTime(MS), &mut |f| got.push(f));
        let c = s.counters();
        assert_eq!(c.non_finite, 1);
        assert_eq!(c.saturated, 1);
        assert_eq!(got.iter().filter(|f| f.saturated_mask == 0b10).count(), 1);
        assert!(!s.misaligned());
        // Three stray bytes: every later float is read across two values.
        let mut shifted = vec![0x41, 0x42, 0x43];
        for _ in 0..10 {
            encode_sample(&[1e-3; CHANNELS], Endian::Little, &mut shifted);
        }
        s.push(&shifted, MonoTime(2 * MS), &mut |_| {});
        assert!(s.misaligned());
        assert_eq!(s.counters().misaligned, 1);
        let mut sc = StageCounters::default();
        rejections(&s.counters(), &mut sc);
        assert_eq!(sc.rejections[Reject::BadCode as usize], 1);
    }

    #[test]
    fn replies_and_settings_that_cannot_work_are_refused() {
        assert_eq!(rate_from_replies("26", "0"), None);
        assert_eq!(rate_from_replies("INVALID COMMAND", "0.0135"), None);
        assert_eq!(endian_from_reply(" little "), Some(Endian::Little));
        assert_eq!(endian_from_reply("?"), None);
        for (cfg, field) in [
            (
                TrignoConfig {
                    sensors: vec![1, 1],
                    ..TrignoConfig::default()
                },
                "sensors",
            ),
            (
                TrignoConfig {
                    sensors: vec![17],
                    ..TrignoConfig::default()
                },
                "sensors",
            ),
            (
                TrignoConfig {
                    batch_rate_hz: 50.0,
                    ..TrignoConfig::default()
                },
                "batch_rate_hz",
            ),
        ] {
            assert!(cfg.validate().unwrap_err().to_string().contains(field));
        }
    }

    #[test]
    fn arbitrary_bytes_never_panic() {
        let cfg = TrignoConfig::default();
        let mut s = TrignoStream::new(&cfg, 1925.926, Endian::Little);
        let mut x = 0xDEAD_BEEF_0BAD_F00Du64;
        for round in 0..500u64 {
            let mut bytes = Vec::new();
            for _ in 0..(round % 200) {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                bytes.push(x as u8);
            }
            s.push(&bytes, MonoTime(round * MS), &mut |_| {});
            if s.misaligned() {
                s = TrignoStream::new(&cfg, 1925.926, Endian::Little).continuing(&s);
            }
        }
    }
}
