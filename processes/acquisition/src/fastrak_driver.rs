//! The FASTRAK driver's logic (no I/O): its settings, the start-up command sequence, and the
//! conversion of parsed records into [`TrackerFrame`]s in SI units with arrival times.
//!
//! The serial port itself is opened by the process (`process::fastrak`), which feeds the bytes
//! it reads to [`Driver::push`] with the time they were read, and calls [`Driver::link_down`]
//! when the device goes silent or away.

use exo_devices::fastrak::{Command, Counters, Item, Layout, Parser, Record};
use exo_kinematics::arm;
use exo_types::{
    ConfigError, Header, LinkState, MAX_STATIONS, MonoTime, Reject, Stage, StageCounters,
    TrackerFrame,
};
use serde::{Deserialize, Serialize};

const SECTION: &str = "acquisition.fastrak";

/// Position unit the tracker is told to use.
#[derive(Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum Unit {
    /// Centimetres (`u`).
    #[default]
    Centimetre,
    /// Inches (`U`, the factory default).
    Inch,
}

impl Unit {
    /// Metres per unit.
    pub fn metres(self) -> f64 {
        match self {
            Unit::Centimetre => 0.01,
            Unit::Inch => 0.0254,
        }
    }
}

/// Which orientation item the output list carries.
#[derive(Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum Orientation {
    /// Item 11, quaternion w, x, y, z.
    #[default]
    Quaternion,
    /// Item 4, azimuth, elevation, roll in degrees (`Rz(az)·Ry(el)·Rx(roll)`).
    Euler,
}

/// How the tracker sends records.
#[derive(Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum Mode {
    /// Continuous output (`C`): the device's 120 Hz shared by the stations.
    #[default]
    Continuous,
    /// Polled (`c`, then `P` per request): one record per active station per poll, at
    /// `poll_hz` on absolute deadlines.
    Polled,
}

/// `[acquisition.fastrak]`: the tracker on a serial port. An empty `port` disables it.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct FastrakConfig {
    /// Serial device path (`/dev/ttyUSB0`, a pseudo-terminal); `@domain/NAME` is a file in the
    /// run's domain folder (where the simulated plant links its emulator). Empty: no tracker.
    pub port: String,
    /// Baud rate (the FASTRAK's rear switches or `o` command must agree).
    pub baud: u32,
    /// Binary (`f`) rather than ASCII (`F`) records.
    pub binary: bool,
    /// Position unit requested.
    pub unit: Unit,
    /// Orientation item requested.
    pub orientation: Orientation,
    /// Continuous or polled output.
    pub mode: Mode,
    /// Polled mode: polls per second (each returns every active station).
    pub poll_hz: f64,
    /// Stations (receivers) to activate, 1..=4; the others are switched off.
    pub stations: Vec<u8>,
    /// Plausibility limit on each position component, m (the FASTRAK's range is ≤ 4.6 m).
    pub max_position_m: f64,
    /// No record for this long: the link is reported down and consumers see stale data, ms.
    pub silence_timeout_ms: f64,
    /// Wait between attempts to reopen a port that is gone, ms.
    pub reopen_ms: f64,
    /// Pause after stopping continuous output, before configuring, ms.
    pub settle_ms: f64,
    /// Continuity gate, speed: with one earlier record, a station's record that moved faster
    /// than this is rejected, m/s. Records carry no checksum: a flipped sign or exponent byte
    /// of a binary float is still a plausible number, and only continuity can catch it.
    pub max_speed_mps: f64,
    /// Continuity gate, acceleration: with two earlier records, a record further than
    /// `max_accel·dt² + 10 mm` from the constant-velocity prediction is rejected, m/s². A
    /// rejected record that the station's next record confirms (within the speed gate of it)
    /// was real (a moved sensor, or a stalled reader's records too close in time): the driver
    /// takes the confirming record. Damage, random, does not confirm itself.
    pub max_accel_mps2: f64,
}

impl Default for FastrakConfig {
    fn default() -> Self {
        Self {
            port: String::new(),
            baud: 115_200,
            binary: true,
            unit: Unit::Centimetre,
            orientation: Orientation::Quaternion,
            mode: Mode::Continuous,
            poll_hz: 60.0,
            stations: vec![1, 2],
            max_position_m: 4.6,
            silence_timeout_ms: 100.0,
            reopen_ms: 250.0,
            settle_ms: 30.0,
            max_speed_mps: 10.0,
            max_accel_mps2: 100.0,
        }
    }
}

impl FastrakConfig {
    /// Whether a tracker is configured.
    pub fn enabled(&self) -> bool {
        !self.port.is_empty()
    }

    /// Checks every field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if self.stations.is_empty()
            || self.stations.len() > MAX_STATIONS
            || self.stations.iter().any(|s| !(1..=4).contains(s))
        {
            return Err(ConfigError::new(
                SECTION,
                "stations",
                format!("{:?}", self.stations),
                "must list 1 to 4 stations, each 1..=4",
            ));
        }
        for (i, s) in self.stations.iter().enumerate() {
            if self.stations[..i].contains(s) {
                return Err(ConfigError::new(SECTION, "stations", *s, "listed twice"));
            }
        }
        if !(300..=1_000_000).contains(&self.baud) {
            return Err(ConfigError::new(
                SECTION,
                "baud",
                self.baud,
                "must be 300..=1000000",
            ));
        }
        for (v, f) in [
            (self.max_position_m, "max_position_m"),
            (self.silence_timeout_ms, "silence_timeout_ms"),
            (self.reopen_ms, "reopen_ms"),
            (self.max_speed_mps, "max_speed_mps"),
            (self.max_accel_mps2, "max_accel_mps2"),
            (self.poll_hz, "poll_hz"),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(ConfigError::new(SECTION, f, v, "must be finite and > 0"));
            }
        }
        if !(self.settle_ms.is_finite() && self.settle_ms >= 0.0) {
            return Err(ConfigError::new(
                SECTION,
                "settle_ms",
                self.settle_ms,
                "must be ≥ 0",
            ));
        }
        // The ASCII fields print at most ±999.99 units.
        if !self.binary && self.max_position_m / self.unit.metres() > 999.99 {
            return Err(ConfigError::new(
                SECTION,
                "max_position_m",
                self.max_position_m,
                "exceeds what an ASCII position field can print in this unit",
            ));
        }
        Ok(())
    }

    /// The record layout requested of every station.
    pub fn layout(&self) -> Layout {
        let o = match self.orientation {
            Orientation::Quaternion => Item::Quaternion,
            Orientation::Euler => Item::Euler,
        };
        Layout::new(self.binary, &[Item::Position, o, Item::CrLf])
            .unwrap_or_else(|_| Layout::factory_ascii())
    }

    /// Active stations as a mask (station 1 → index 0).
    pub fn active(&self) -> [bool; 4] {
        let mut a = [false; 4];
        for s in &self.stations {
            if let Some(x) = a.get_mut(usize::from(s.saturating_sub(1))) {
                *x = true;
            }
        }
        a
    }

    /// The start-up sequence, in order: stop continuous output (`c`), units, every station on
    /// or off (`l`), the output list of each active station (`O`), ASCII or binary, then
    /// continuous output (`C`; none in polled mode, where the reader sends `P`). The process pauses `settle_ms` after the first command and
    /// discards what arrived before configuring.
    pub fn startup_commands(&self) -> Vec<Vec<u8>> {
        let mut v = vec![Command::StopContinuous];
        v.push(match self.unit {
            Unit::Centimetre => Command::Centimetres,
            Unit::Inch => Command::Inches,
        });
        let active = self.active();
        for station in 1..=4u8 {
            v.push(Command::Station {
                station,
                on: active[usize::from(station - 1)],
            });
        }
        let list = self.layout();
        for &station in &self.stations {
            v.push(Command::OutputList { station, list });
        }
        v.push(if self.binary {
            Command::Binary
        } else {
            Command::Ascii
        });
        if self.mode == Mode::Continuous {
            v.push(Command::Continuous);
        }
        v.iter().map(Command::to_bytes).collect()
    }
}

/// A record in SI units, transmitter frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    /// Position, m.
    pub position_m: [f64; 3],
    /// Orientation, unit quaternion (w, x, y, z), receiver to transmitter.
    pub orientation_wxyz: [f64; 4],
}

/// Converts a parsed record to SI (the only place tracker units are converted). `None` if it
/// lacks a position or an orientation.
pub fn to_si(r: &Record, unit: Unit) -> Option<Pose> {
    let p = r.position?;
    let q = match (r.quaternion, r.euler_deg) {
        (Some(q), _) => {
            let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
            if !(n > 0.5) {
                return None;
            }
            let s = if q[0] < 0.0 { -1.0 / n } else { 1.0 / n };
            q.map(|x| x * s)
        }
        (None, Some([az, el, roll])) => arm::matrix_to_quat(&arm::aer_to_matrix(
            az.to_radians(),
            el.to_radians(),
            roll.to_radians(),
        )),
        (None, None) => return None,
    };
    let m = unit.metres();
    Some(Pose {
        position_m: p.map(|x| x * m),
        orientation_wxyz: q,
    })
}

/// The FASTRAK's update rate in continuous output, shared by the active stations, Hz.
pub const CONTINUOUS_RATE_HZ: f64 = 120.0;

/// The distance between two positions, m.
fn distance(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(a, b)| (a - b) * (a - b))
        .sum::<f64>()
        .sqrt()
}

/// The driver: parser, newest pose per station, frames.
#[derive(Clone, Debug)]
pub struct Driver {
    cfg: FastrakConfig,
    parser: Parser,
    slots: [Option<(Pose, MonoTime)>; MAX_STATIONS],
    /// Per station, the gate's time of its newest accepted record, s ([`Driver::gate_s`]).
    gate_at: [f64; MAX_STATIONS],
    /// Per station, the accepted record before the newest (position, gate time s).
    before: [Option<([f64; 3], f64)>; MAX_STATIONS],
    /// Per station, the newest record the gate rejected (position, gate time s), until a record
    /// is accepted: what a record must agree with to re-lock the gate.
    rejected: [Option<([f64; 3], f64)>; MAX_STATIONS],
    /// Bytes fed so far: the line's own clock in continuous mode.
    bytes_in: u64,
    /// Bytes of one record in the configured layout.
    record_len: usize,
    seq: u64,
    link: LinkState,
    /// Link-down events.
    pub link_losses: u64,
    /// Records rejected by the continuity gate.
    pub jumps: u64,
}

impl Driver {
    /// A driver for `cfg`.
    pub fn new(cfg: &FastrakConfig) -> Result<Self, ConfigError> {
        cfg.validate()?;
        let max = cfg.max_position_m / cfg.unit.metres();
        Ok(Self {
            parser: Parser::new(cfg.layout(), cfg.active(), max),
            cfg: cfg.clone(),
            slots: [None; MAX_STATIONS],
            gate_at: [0.0; MAX_STATIONS],
            before: [None; MAX_STATIONS],
            rejected: [None; MAX_STATIONS],
            bytes_in: 0,
            record_len: cfg.layout().record_len().max(1),
            seq: 0,
            link: LinkState::Down,
            link_losses: 0,
            jumps: 0,
        })
    }

    /// The parser's counters.
    pub fn counters(&self) -> Counters {
        *self.parser.counters()
    }

    /// The link state.
    pub fn link(&self) -> LinkState {
        self.link
    }

    /// Feeds bytes read at `read_at`. Each completed record's arrival is `read_at` less the line
    /// time of the bytes that followed it in the read. Calls `out` once per accepted record.
    pub fn push(&mut self, bytes: &[u8], read_at: MonoTime, out: &mut dyn FnMut(TrackerFrame)) {
        let ns_per_byte = 10.0e9 / f64::from(self.cfg.baud);
        let n = bytes.len();
        let mut done: [Option<(Record, usize)>; 8] = [None; 8];
        for (i, b) in bytes.iter().enumerate() {
            let mut k = 0;
            self.parser.push(std::slice::from_ref(b), &mut |r| {
                if k < done.len() {
                    done[k] = Some((r, i + 1));
                }
                k += 1;
            });
            for (r, end) in done.iter_mut().take(k.min(8)).filter_map(Option::take) {
                let behind = ((n - end) as f64 * ns_per_byte) as u64;
                let at = MonoTime(read_at.0.saturating_sub(behind));
                let gate_s = self.gate_s(self.bytes_in + end as u64, at);
                if let Some(f) = self.accept(&r, at, gate_s) {
                    out(f);
                }
            }
        }
        self.bytes_in += n as u64;
    }

    /// The time the continuity gate judges a record by, s. In continuous mode the device's:
    /// its records leave at the FASTRAK's fixed 120 Hz, so the record slots on the line
    /// before this one's end count the time (a reader that takes records late, a loaded
    /// machine's, would otherwise see a long gap, and a wide gate, where there was none). Polled,
    /// the host's: a record answers the poll it arrived after.
    fn gate_s(&self, byte_end: u64, at: MonoTime) -> f64 {
        match self.cfg.mode {
            Mode::Continuous => byte_end as f64 / self.record_len as f64 / CONTINUOUS_RATE_HZ,
            Mode::Polled => at.0 as f64 * 1e-9,
        }
    }

    fn accept(&mut self, r: &Record, at: MonoTime, gate_s: f64) -> Option<TrackerFrame> {
        // A record with a system error code (counted by the parser) is not used.
        if r.error != b' ' {
            return None;
        }
        let pose = to_si(r, self.cfg.unit)?;
        let slot = self.cfg.stations.iter().position(|s| *s == r.station)?;
        if let Some((prev, _)) = self.slots[slot]
            && self.link == LinkState::Up
        {
            let t = self.gate_at[slot];
            let dt = (gate_s - t).max(0.0);
            let (predicted, allowed) = match self.before[slot] {
                Some((p0, t0)) if t > t0 => {
                    let r = dt / (t - t0);
                    let v: [f64; 3] = std::array::from_fn(|k| {
                        prev.position_m[k] + (prev.position_m[k] - p0[k]) * r
                    });
                    (v, self.cfg.max_accel_mps2 * dt * dt + 0.010)
                }
                _ => (prev.position_m, self.cfg.max_speed_mps * dt + 0.010),
            };
            let d = distance(&predicted, &pose.position_m);
            if d <= allowed {
                self.before[slot] = Some((prev.position_m, t));
            } else if self.rejected[slot].is_some_and(|(p, t)| {
                let dt = (gate_s - t).max(0.0);
                distance(&p, &pose.position_m) <= self.cfg.max_speed_mps * dt + 0.010
            }) {
                // Confirmed: the station is where the rejected record said; its velocity is
                // not known yet.
                self.before[slot] = None;
            } else {
                self.rejected[slot] = Some((pose.position_m, gate_s));
                self.jumps += 1;
                return None;
            }
        } else {
            self.before[slot] = None;
        }
        self.rejected[slot] = None;
        self.slots[slot] = Some((pose, at));
        self.gate_at[slot] = gate_s;
        self.link = LinkState::Up;
        Some(self.frame(slot, at))
    }

    fn frame(&mut self, newest: usize, at: MonoTime) -> TrackerFrame {
        self.seq += 1;
        let mut f = TrackerFrame::zeroed();
        f.header = Header::new(Stage::Acquisition, self.seq, at.0);
        f.count = self.cfg.stations.len() as u8;
        f.newest = newest as u8;
        f.link = self.link as u8;
        for (i, st) in self.cfg.stations.iter().enumerate() {
            f.station_id[i] = *st;
            if let Some((p, t)) = self.slots[i] {
                f.position_m[i] = p.position_m;
                f.orientation_wxyz[i] = p.orientation_wxyz;
                f.arrival_ns[i] = t.0;
            }
        }
        if self.link == LinkState::Down {
            f.header.flags |= exo_types::flags::STALE_INPUT;
        }
        f
    }

    /// The device went silent or away at `now`: a frame saying so, holding the last poses with
    /// their old arrival times (never restamped), or `None` if the link was already down.
    pub fn link_down(&mut self, now: MonoTime) -> Option<TrackerFrame> {
        if self.link == LinkState::Down {
            return None;
        }
        self.link = LinkState::Down;
        self.link_losses += 1;
        Some(self.frame(0, now))
    }

    /// After reopening the port: forget partial bytes (the counters stay).
    pub fn reset_line(&mut self) {
        let c = *self.parser.counters();
        let max = self.cfg.max_position_m / self.cfg.unit.metres();
        self.parser = Parser::new(self.cfg.layout(), self.cfg.active(), max);
        self.parser.restore_counters(c);
    }
}

/// The parser's counters as heartbeat rejections: malformed records and device error codes as
/// bad codes, implausible values and continuity-gate jumps as out of range, inactive stations as
/// bad counts.
pub fn rejections(c: &Counters, jumps: u64, into: &mut StageCounters) {
    let mut set = |r: Reject, v: u64| {
        if let Some(x) = into.rejections.get_mut(r as usize) {
            *x += v;
        }
    };
    set(Reject::BadCode, c.malformed + c.device_errors);
    set(Reject::OutOfRange, c.implausible + jumps);
    set(Reject::BadCount, c.inactive_station);
}

#[cfg(test)]
mod tests {
    use super::*;
    use exo_devices::fastrak::encode;

    #[test]
    fn startup_sequence_configures_what_the_parser_expects() {
        let cfg = FastrakConfig {
            port: "/dev/null".into(),
            ..FastrakConfig::default()
        };
        let cmds: Vec<String> = cfg
            .startup_commands()
            .iter()
            .map(|c| String::from_utf8_lossy(c).into_owned())
            .collect();
        assert_eq!(
            cmds,
            vec![
                "c",
                "u",
                "l1,1\r",
                "l2,1\r",
                "l3,0\r",
                "l4,0\r",
                "O1,2,11,1\r",
                "O2,2,11,1\r",
                "f",
                "C"
            ]
        );
        assert_eq!(cfg.layout().record_len(), 33);
        let polled = FastrakConfig {
            mode: Mode::Polled,
            ..cfg
        };
        assert_eq!(
            polled.startup_commands().last().map(Vec::as_slice),
            Some(&b"f"[..])
        );
    }

    #[test]
    fn bad_settings_are_refused() {
        let ok = FastrakConfig::default();
        for bad in [
            FastrakConfig {
                stations: vec![],
                ..ok.clone()
            },
            FastrakConfig {
                stations: vec![1, 5],
                ..ok.clone()
            },
            FastrakConfig {
                stations: vec![2, 2],
                ..ok.clone()
            },
            FastrakConfig {
                baud: 0,
                ..ok.clone()
            },
            FastrakConfig {
                silence_timeout_ms: f64::NAN,
                ..ok.clone()
            },
            FastrakConfig {
                binary: false,
                unit: Unit::Inch,
                max_position_m: 30.0,
                ..ok.clone()
            },
        ] {
            assert!(bad.validate().is_err(), "{bad:?}");
        }
    }

    #[test]
    fn records_become_si_frames_with_arrival_times() {
        let cfg = FastrakConfig {
            port: "x".into(),
            ..FastrakConfig::default()
        };
        let mut d = Driver::new(&cfg).unwrap();
        let mut bytes = Vec::new();
        let rec = |station, x: f64| Record {
            station,
            error: b' ',
            position: Some([x, -20.0, 5.0]),
            euler_deg: None,
            quaternion: Some([0.0, 1.0, 0.0, 0.0]),
        };
        encode(&cfg.layout(), &rec(1, 30.0), &mut bytes);
        encode(&cfg.layout(), &rec(2, 40.0), &mut bytes);
        let mut frames = Vec::new();
        d.push(&bytes, MonoTime(1_000_000_000), &mut |f| frames.push(f));
        assert_eq!(frames.len(), 2);
        let f = frames[1];
        assert_eq!(f.count, 2);
        assert_eq!(f.newest, 1);
        assert_eq!(f.link, LinkState::Up as u8);
        assert!((f.position_m[0][0] - 0.30).abs() < 1e-6);
        assert!((f.position_m[1][0] - 0.40).abs() < 1e-6);
        assert_eq!(f.orientation_wxyz[0], [0.0, 1.0, 0.0, 0.0]);
        // The first record ended 33 bytes (2.86 ms at 115 200 baud) before the read.
        assert_eq!(f.arrival_ns[1], 1_000_000_000);
        let behind = 1_000_000_000 - f.arrival_ns[0];
        assert!((2_860_000..2_870_000).contains(&behind), "{behind}");
        // Link down: old arrivals kept, stale flag set, once.
        let down = d.link_down(MonoTime(2_000_000_000)).unwrap();
        assert_eq!(down.link, LinkState::Down as u8);
        assert!(down.header.has(exo_types::flags::STALE_INPUT));
        assert_eq!(down.arrival_ns, f.arrival_ns);
        assert!(d.link_down(MonoTime(2_100_000_000)).is_none());
        assert_eq!(d.link_losses, 1);
    }

    /// Station 1 at `x` along the x axis (in the record's unit), level.
    fn rec(x: f64) -> Record {
        Record {
            station: 1,
            error: b' ',
            position: Some([x, 0.0, 0.0]),
            euler_deg: None,
            quaternion: Some([1.0, 0.0, 0.0, 0.0]),
        }
    }

    #[test]
    fn the_continuity_gate_drops_jumps_and_yields_to_a_real_move() {
        let cfg = FastrakConfig {
            port: "x".into(),
            ..FastrakConfig::default()
        };
        let mut d = Driver::new(&cfg).unwrap();
        // Feeds one record at `ms`; returns how many frames it gave (0 or 1).
        let feed = |d: &mut Driver, x: f64, ms: u64| {
            let mut b = Vec::new();
            encode(&cfg.layout(), &rec(x), &mut b);
            let mut k = 0;
            d.push(&b, MonoTime(ms * 1_000_000), &mut |_| k += 1);
            k
        };
        // Continuous output: each record one slot of the device's 120 Hz after the one before
        // (8.3 ms), whenever it is read.
        let mut n = 0;
        n += feed(&mut d, 30.0, 1000);
        n += feed(&mut d, 30.5, 1017); // 5 mm in 8.3 ms: fine (speed gate)
        n += feed(&mut d, -30.5, 1034); // a flipped sign: 0.61 m in 8.3 ms
        assert_eq!(d.jumps, 1);
        n += feed(&mut d, 31.0, 1034); // on the constant-velocity line: fine
        n += feed(&mut d, 37.0, 1051); // 5.5 cm off the prediction (the acceleration gate: 1.7 cm)
        assert_eq!(d.jumps, 2);
        // At a new place, confirmed by the next record there: taken as real (a moved
        // sensor, not a glitch), from the confirming record on.
        for k in 0..4 {
            n += feed(&mut d, 90.0, 1068 + 17 * k);
        }
        assert_eq!(d.jumps, 3);
        assert_eq!(n, 6);
        // A burst of damage, no two records alike (however many in a row), never re-locks
        // the gate: the next true record is the next one taken.
        let before = n;
        for (k, x) in [-90.0, 140.0, 12.0, -60.0, 200.0].into_iter().enumerate() {
            n += feed(&mut d, x, 1136 + 17 * k as u64);
        }
        assert_eq!((d.jumps, n), (8, before));
        assert_eq!(feed(&mut d, 90.0, 1221), 1);
    }

    #[test]
    fn the_gate_counts_the_devices_time_not_the_readers() {
        // Still at 30 cm, then a record 4 cm away read 50 ms after the one before (a stalled
        // reader): 4 cm off the prediction is within the acceleration gate of 50 ms (26 cm) but
        // not of the one slot (8.3 ms: 1.7 cm) that the device took.
        let run = |mode: Mode| {
            let cfg = FastrakConfig {
                port: "x".into(),
                mode,
                ..FastrakConfig::default()
            };
            let mut d = Driver::new(&cfg).unwrap();
            let mut n = 0;
            for (x, ms) in [(30.0, 1000), (30.0, 1008), (30.0, 1017), (34.0, 1067)] {
                let mut b = Vec::new();
                encode(&cfg.layout(), &rec(x), &mut b);
                d.push(&b, MonoTime(ms * 1_000_000), &mut |_| n += 1);
            }
            (n, d.jumps)
        };
        assert_eq!(run(Mode::Continuous), (3, 1));
        // Polled, a record answers the poll it arrived after: the host's time is the gate's.
        assert_eq!(run(Mode::Polled), (4, 0));
    }

    #[test]
    fn euler_records_convert_by_the_zyx_convention() {
        let r = Record {
            station: 1,
            error: b' ',
            position: Some([1.0, 2.0, 3.0]),
            euler_deg: Some([90.0, 0.0, 0.0]),
            quaternion: None,
        };
        let p = to_si(&r, Unit::Inch).unwrap();
        assert!((p.position_m[2] - 3.0 * 0.0254).abs() < 1e-12);
        let h = std::f64::consts::FRAC_1_SQRT_2;
        for (a, b) in p.orientation_wxyz.iter().zip([h, 0.0, 0.0, h]) {
            assert!((a - b).abs() < 1e-12);
        }
        assert!(
            to_si(
                &Record {
                    position: None,
                    ..r
                },
                Unit::Inch
            )
            .is_none()
        );
    }
}
