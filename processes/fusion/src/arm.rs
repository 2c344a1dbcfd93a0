//! Arm tracking (upper-limb profile, digest 000 §3.7): tracker frames in, the five arm joint
//! angles out, through a calibration file.
//!
//! - **Input**: [`TrackerFrame`] (each record of the FASTRAK, 120 Hz shared by the stations).
//! - **Output**: [`ArmState`] per frame once both sensors have a record: the model frames by
//!   eqs 2.3–2.4, then the orientation IK (eqs 2.9–2.17) or the position IK (§3.7 A).
//! - **Stale**: a sensor record older than `max_record_age_ms`, two records further apart than
//!   `max_pair_gap_ms`, or a link reported down give an [`ArmState`] flagged
//!   [`arm_status::STALE`] that holds the last good angles; never old data passed off as new.
//! - **Singularity**: θ2 below `singular_theta2_deg` puts the shoulder rotation on θ1 and flags
//!   it; it leaves the singular branch only above the threshold plus `singular_hysteresis_deg`.
//! - **Bad input**: a non-unit quaternion, a non-finite position, a missing station: counted
//!   (rejections), no output.

use exo_kinematics::arm::{self, IkOptions, transform};
use exo_kinematics::arm_calibration::Calibration;
use exo_types::{
    ArmState, ConfigError, Header, LinkState, MonoTime, Reject, Stage, StageCounters, TrackerFrame,
    arm_status, flags,
};
use nalgebra::{Matrix4, Vector3};
use serde::{Deserialize, Serialize};
use std::path::Path;

const SECTION: &str = "fusion.arm";

/// Which inverse kinematics to run.
#[derive(Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum IkMethod {
    /// Orientations (§3.7 B): all five joints and the online length estimates.
    #[default]
    Orientation,
    /// Positions (§3.7 A): θ1..θ4 from the calibrated lengths, θ5 = 0.
    Position,
}

/// `[fusion.arm]`.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct ArmConfig {
    /// Calibration file (`exo calibrate`); empty: no arm tracking.
    pub calibration: String,
    /// Inverse kinematics.
    pub method: IkMethod,
    /// FASTRAK station of sensor 1 (upper arm).
    pub sensor1_station: u8,
    /// FASTRAK station of sensor 2 (forearm).
    pub sensor2_station: u8,
    /// Records older than this are stale, ms.
    pub max_record_age_ms: f64,
    /// The two sensors' records may be at most this far apart, ms (60 Hz each: 8.3 ms apart).
    pub max_pair_gap_ms: f64,
    /// θ2 singular threshold, degrees (digest 000 §3.8: about 10°).
    pub singular_theta2_deg: f64,
    /// Hysteresis above the threshold to leave the singular branch, degrees.
    pub singular_hysteresis_deg: f64,
}

impl Default for ArmConfig {
    fn default() -> Self {
        Self {
            calibration: String::new(),
            method: IkMethod::Orientation,
            sensor1_station: 1,
            sensor2_station: 2,
            max_record_age_ms: 50.0,
            max_pair_gap_ms: 25.0,
            singular_theta2_deg: 10.0,
            singular_hysteresis_deg: 2.0,
        }
    }
}

impl ArmConfig {
    /// Whether arm tracking is configured.
    pub fn enabled(&self) -> bool {
        !self.calibration.is_empty()
    }

    /// Checks every field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        for (v, f) in [
            (self.sensor1_station, "sensor1_station"),
            (self.sensor2_station, "sensor2_station"),
        ] {
            if !(1..=4).contains(&v) {
                return Err(ConfigError::new(SECTION, f, v, "must be 1..=4"));
            }
        }
        if self.sensor1_station == self.sensor2_station {
            return Err(ConfigError::new(
                SECTION,
                "sensor2_station",
                self.sensor2_station,
                "must differ from sensor1_station",
            ));
        }
        for (v, f) in [
            (self.max_record_age_ms, "max_record_age_ms"),
            (self.max_pair_gap_ms, "max_pair_gap_ms"),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(ConfigError::new(SECTION, f, v, "must be finite and > 0"));
            }
        }
        for (v, f) in [
            (self.singular_theta2_deg, "singular_theta2_deg"),
            (self.singular_hysteresis_deg, "singular_hysteresis_deg"),
        ] {
            if !(v.is_finite() && (0.0..45.0).contains(&v)) {
                return Err(ConfigError::new(
                    SECTION,
                    f,
                    v,
                    "must be in [0, 45) degrees",
                ));
            }
        }
        Ok(())
    }
}

/// The calibration file's first line.
pub const CALIBRATION_HEADER: &str = "exo-arm-calibration 1";

/// A calibration file: [`CALIBRATION_HEADER`], then JSON.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CalibrationFile {
    /// `analytic` or `fit`.
    pub method: String,
    /// The recording it came from.
    pub source: String,
    /// The calibration.
    pub calibration: Calibration,
    /// RMS residual per step, m (name, value), as reported by the fit.
    pub residuals_m: Vec<(String, f64)>,
}

/// Why a calibration file was refused.
#[derive(Debug, thiserror::Error)]
pub enum CalibrationFileError {
    /// It could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// Why.
        source: std::io::Error,
    },
    /// The header line is not [`CALIBRATION_HEADER`].
    #[error("{0}: not an exo arm calibration (first line must be `{CALIBRATION_HEADER}`)")]
    Header(String),
    /// The JSON does not parse or lacks a field.
    #[error("{path}: {why}")]
    Format {
        /// The file.
        path: String,
        /// Why.
        why: String,
    },
    /// A value is not finite or a length not positive.
    #[error("{0}: a parameter is not finite or a length is not positive")]
    Invalid(String),
}

impl CalibrationFile {
    /// Serialises with the header.
    pub fn to_text(&self) -> String {
        let json = serde_json::to_string_pretty(self).unwrap_or_default();
        format!("{CALIBRATION_HEADER}\n{json}\n")
    }

    /// Parses and checks a file's text; `path` names it in errors.
    pub fn parse(text: &str, path: &str) -> Result<Self, CalibrationFileError> {
        let (first, rest) = text.split_once('\n').unwrap_or((text, ""));
        if first.trim_end() != CALIBRATION_HEADER {
            return Err(CalibrationFileError::Header(path.to_string()));
        }
        let f: Self = serde_json::from_str(rest).map_err(|e| CalibrationFileError::Format {
            path: path.to_string(),
            why: e.to_string(),
        })?;
        if !f.calibration.is_valid() {
            return Err(CalibrationFileError::Invalid(path.to_string()));
        }
        Ok(f)
    }

    /// Reads and checks a file.
    pub fn load(path: &Path) -> Result<Self, CalibrationFileError> {
        let p = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| CalibrationFileError::Io {
            path: p.clone(),
            source,
        })?;
        Self::parse(&text, &p)
    }
}

/// The tracker: calibration, IK settings, the last good estimate.
#[derive(Clone, Debug)]
pub struct ArmTracker {
    cfg: ArmConfig,
    cal: Calibration,
    mounting: arm::Mounting,
    singular: bool,
    last: Option<[f64; 5]>,
    seq: u64,
    counters: StageCounters,
}

fn pose(p: [f64; 3], q: [f64; 4]) -> Option<Matrix4<f64>> {
    if !p.iter().all(|v| v.is_finite()) {
        return None;
    }
    Some(transform(&arm::quat_to_matrix(q)?, &Vector3::from(p)))
}

impl ArmTracker {
    /// A tracker with `cal`.
    pub fn new(cfg: &ArmConfig, cal: Calibration) -> Result<Self, ConfigError> {
        cfg.validate()?;
        if !cal.is_valid() {
            return Err(ConfigError::new(
                SECTION,
                "calibration",
                "invalid",
                "a valid calibration",
            ));
        }
        Ok(Self {
            cfg: cfg.clone(),
            mounting: arm::Mounting::new(&cal.params, &cal.t_sw()),
            cal,
            singular: false,
            last: None,
            seq: 0,
            counters: StageCounters::default(),
        })
    }

    /// The counters (rejections, stale outputs, outputs).
    pub fn counters(&self) -> &StageCounters {
        &self.counters
    }

    /// One frame: an [`ArmState`], or `None` when the frame is rejected or no sensor pair has
    /// been seen yet.
    pub fn step(&mut self, f: &TrackerFrame, now: MonoTime) -> Option<ArmState> {
        let n = usize::from(f.count);
        if n > exo_types::MAX_STATIONS {
            self.counters.reject(Reject::BadCount);
            return None;
        }
        let slot = |st: u8| f.station_id[..n].iter().position(|s| *s == st);
        let (Some(a), Some(b)) = (
            slot(self.cfg.sensor1_station),
            slot(self.cfg.sensor2_station),
        ) else {
            self.counters.reject(Reject::BadCount);
            return None;
        };
        let link = LinkState::try_from(f.link);
        if link.is_err() {
            self.counters.reject(Reject::BadCode);
            return None;
        }
        let (ta, tb) = (f.arrival_ns[a], f.arrival_ns[b]);
        if ta == 0 || tb == 0 {
            return None; // not both sensors yet
        }
        let newest = ta.max(tb);
        let mut out = ArmState::zeroed();
        self.seq += 1;
        out.header = Header::derived(&f.header, Stage::Fusion, self.seq);
        out.header.origin_ns = newest;
        out.count = 5;
        out.record_age_ns = [now.0.saturating_sub(ta), now.0.saturating_sub(tb)];
        let max_age = (self.cfg.max_record_age_ms * 1e6) as u64;
        let gap = ta.abs_diff(tb);
        let stale = link != Ok(LinkState::Up)
            || out.record_age_ns.iter().any(|a| *a > max_age)
            || gap > (self.cfg.max_pair_gap_ms * 1e6) as u64;
        if stale {
            self.counters.stale_inputs += 1;
            let last = self.last?;
            out.angle_rad[..5].copy_from_slice(&last);
            out.status = arm_status::STALE;
            out.header.flags |= flags::STALE_INPUT;
            return Some(out);
        }
        let (Some(s1), Some(s2)) = (
            pose(f.position_m[a], f.orientation_wxyz[a]),
            pose(f.position_m[b], f.orientation_wxyz[b]),
        ) else {
            self.counters.reject(Reject::NonFinite);
            return None;
        };
        let frames = self.mounting.frames(&s1, &s2);
        let mut threshold = self.cfg.singular_theta2_deg;
        if self.singular {
            threshold += self.cfg.singular_hysteresis_deg;
        }
        let opts = IkOptions {
            singular_theta2_rad: threshold.to_radians(),
        };
        let sol = match self.cfg.method {
            IkMethod::Orientation => arm::ik_orientation(&frames, &opts),
            IkMethod::Position => arm::ik_position(&frames, &self.cal.params, &opts),
        };
        if !sol.q.iter().all(|v| v.is_finite()) {
            self.counters.reject(Reject::NonFinite);
            return None;
        }
        self.singular = sol.shoulder_singular;
        out.angle_rad[..5].copy_from_slice(&sol.q);
        if sol.shoulder_singular {
            out.status |= arm_status::SHOULDER_SINGULAR;
            out.header.flags |= flags::DEGRADED;
        }
        if let Some(l) = sol.lengths_m {
            out.lengths_m = l;
            out.status |= arm_status::LENGTHS_VALID;
        }
        self.last = Some(sol.q);
        self.counters.outputs += 1;
        Some(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use exo_kinematics::arm::ArmParams;

    fn cal() -> Calibration {
        Calibration {
            params: ArmParams::phantom(),
            shoulder_in_transmitter_m: [0.4, 0.1, -0.05],
            shoulder_orientation_zyz_rad: [1.2, 0.0, 0.0],
        }
    }

    fn frame(q: &[f64; 5], t1: u64, t2: u64) -> TrackerFrame {
        let c = cal();
        let [s1, s2] = arm::sensors(q, &c.params, &c.t_sw());
        let mut f = TrackerFrame::zeroed();
        f.count = 2;
        f.station_id[..2].copy_from_slice(&[1, 2]);
        for (i, (s, t)) in [(s1, t1), (s2, t2)].into_iter().enumerate() {
            let p = arm::translation(&s);
            f.position_m[i] = [p.x, p.y, p.z];
            f.orientation_wxyz[i] = arm::matrix_to_quat(&arm::rotation(&s));
            f.arrival_ns[i] = t;
        }
        f.header.origin_ns = t1.max(t2);
        f
    }

    #[test]
    fn tracks_exactly_and_goes_stale_honestly() {
        let mut t = ArmTracker::new(&ArmConfig::default(), cal()).unwrap();
        let q = [0.3, 0.9, -0.2, 0.4, 0.6];
        let now = MonoTime(1_010_000_000);
        let out = t
            .step(&frame(&q, 1_000_000_000, 1_008_000_000), now)
            .unwrap();
        for (a, b) in out.angle_rad.iter().zip(&q) {
            assert!((a - b).abs() < 1e-9);
        }
        assert_eq!(out.status & arm_status::STALE, 0);
        assert_ne!(out.status & arm_status::LENGTHS_VALID, 0);
        assert!((out.lengths_m[2] - 0.290).abs() < 1e-9);
        // 80 ms later with no new records: stale, the last angles held, not restamped.
        let later = MonoTime(1_090_000_000);
        let q2 = [0.0, 0.5, 0.0, 0.0, 0.0];
        let mut f = frame(&q2, 1_000_000_000, 1_008_000_000);
        let s = t.step(&f, later).unwrap();
        assert_ne!(s.status & arm_status::STALE, 0);
        assert!(s.header.has(flags::STALE_INPUT));
        assert_eq!(&s.angle_rad[..5], &out.angle_rad[..5]);
        assert_eq!(s.header.origin_ns, 1_008_000_000);
        // Link down: stale even when fresh.
        f.link = LinkState::Down as u8;
        let s = t.step(&f, MonoTime(1_009_000_000)).unwrap();
        assert_ne!(s.status & arm_status::STALE, 0);
        // Records too far apart.
        let s = t
            .step(
                &frame(&q2, 1_000_000_000, 1_040_000_000),
                MonoTime(1_041_000_000),
            )
            .unwrap();
        assert_ne!(s.status & arm_status::STALE, 0);
    }

    #[test]
    fn bad_frames_are_counted_not_used() {
        let mut t = ArmTracker::new(&ArmConfig::default(), cal()).unwrap();
        let q = [0.3, 0.9, -0.2, 0.4, 0.6];
        let now = MonoTime(1_010_000_000);
        let mut f = frame(&q, 1_000_000_000, 1_008_000_000);
        f.orientation_wxyz[0] = [0.3, 0.0, 0.0, 0.0];
        assert!(t.step(&f, now).is_none());
        let mut f = frame(&q, 1_000_000_000, 1_008_000_000);
        f.position_m[1][2] = f64::NAN;
        assert!(t.step(&f, now).is_none());
        let mut f = frame(&q, 1_000_000_000, 1_008_000_000);
        f.station_id[1] = 3;
        assert!(t.step(&f, now).is_none());
        let mut f = frame(&q, 1_000_000_000, 1_008_000_000);
        f.count = 9;
        assert!(t.step(&f, now).is_none());
        let mut f = frame(&q, 1_000_000_000, 1_008_000_000);
        f.link = 7;
        assert!(t.step(&f, now).is_none());
        let c = t.counters();
        assert_eq!(c.total_rejections(), 5);
        assert_eq!(c.outputs, 0);
        // Only one sensor seen so far: nothing, silently (not an error).
        let f = frame(&q, 0, 1_008_000_000);
        assert!(t.step(&f, now).is_none());
    }

    #[test]
    fn shoulder_singularity_has_hysteresis() {
        let mut t = ArmTracker::new(&ArmConfig::default(), cal()).unwrap();
        let d = f64::to_radians;
        let step = |t: &mut ArmTracker, th2: f64| {
            let out = t
                .step(
                    &frame(&[0.2, d(th2), 0.1, 0.3, 0.0], 1_000_000_000, 1_008_000_000),
                    MonoTime(1_010_000_000),
                )
                .unwrap();
            out.status & arm_status::SHOULDER_SINGULAR != 0
        };
        assert!(!step(&mut t, 11.0));
        assert!(step(&mut t, 9.0));
        assert!(step(&mut t, 11.0)); // inside the 2° band
        assert!(!step(&mut t, 12.5));
    }

    #[test]
    fn calibration_files_are_checked() {
        let f = CalibrationFile {
            method: "fit".into(),
            source: "rec.csv".into(),
            calibration: cal(),
            residuals_m: vec![("1 shoulder sphere".into(), 0.0008)],
        };
        let text = f.to_text();
        assert_eq!(CalibrationFile::parse(&text, "x").unwrap(), f);
        assert!(matches!(
            CalibrationFile::parse("hello\n{}", "x"),
            Err(CalibrationFileError::Header(_))
        ));
        assert!(matches!(
            CalibrationFile::parse(&text[..text.len() / 2], "x"),
            Err(CalibrationFileError::Format { .. })
        ));
        let bad = text.replace("\"upper_arm_m\": 0.29", "\"upper_arm_m\": -0.29");
        assert!(matches!(
            CalibrationFile::parse(&bad, "x"),
            Err(CalibrationFileError::Invalid(_))
        ));
        assert!(matches!(
            CalibrationFile::load(Path::new("/nonexistent/cal")),
            Err(CalibrationFileError::Io { .. })
        ));
    }
}
