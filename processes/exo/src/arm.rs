//! FASTRAK recordings for the upper-limb tools (`exo phantom`, `exo calibrate`, `exo track`).
//!
//! A recording is a CSV with one row per tracker record, SI units, transmitter frame:
//!
//! | column | unit | meaning |
//! |---|---|---|
//! | `time_s` | s | arrival (or sample) time of the record |
//! | `movement` | – | calibration movement (`shoulder_sphere`, …, see `exo calibrate --help`); empty for tracking |
//! | `station` | – | FASTRAK station 1..4 (1: upper-arm sensor, 2: forearm sensor by default) |
//! | `x_m`, `y_m`, `z_m` | m | receiver position in the transmitter frame |
//! | `qw`, `qx`, `qy`, `qz` | – | receiver orientation, unit quaternion, receiver to transmitter |
//!
//! Angle files (`exo track --output`, `exo phantom --truth`): `time_s`, `theta1_rad` …
//! `theta5_rad` (digest 000 §3.3 signs), then for `exo track` `stale` (1: held, a sensor was
//! stale), `singular` (1: θ2 below the threshold, θ1 carries θ1 − θ3), and the online length
//! estimates `g_b_m`, `l_av_m`, `l_b_m` (empty where undefined).

use anyhow::{Context, bail};
use exo_fusion::arm::{ArmConfig as TrackConfig, ArmTracker};
use exo_models::kinematics::arm::{self, JOINTS, transform};
use exo_models::kinematics::arm_calibration::{Calibration, CalibrationRecording, Movement};
use exo_plant::arm::SimRecord;
use exo_types::{ArmState, MonoTime, TrackerFrame, arm_status};
use nalgebra::{Matrix4, Vector3};
use std::io::Write;
use std::path::Path;

/// One row of a recording.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Row {
    /// Time, s.
    pub time_s: f64,
    /// Calibration movement, if any.
    pub movement: Option<Movement>,
    /// Station 1..=4.
    pub station: u8,
    /// Position, m.
    pub position_m: [f64; 3],
    /// Orientation (w, x, y, z).
    pub quat_wxyz: [f64; 4],
}

impl Row {
    /// `T_{s,W}`; `None` for a non-unit quaternion.
    pub fn pose(&self) -> Option<Matrix4<f64>> {
        Some(transform(
            &arm::quat_to_matrix(self.quat_wxyz)?,
            &Vector3::from(self.position_m),
        ))
    }
}

/// The columns of a recording, in order.
pub const RECORDING_COLUMNS: [&str; 10] = [
    "time_s", "movement", "station", "x_m", "y_m", "z_m", "qw", "qx", "qy", "qz",
];

/// Writes simulated records as a recording.
pub fn write_recording(path: &Path, records: &[SimRecord]) -> anyhow::Result<()> {
    let mut w = std::io::BufWriter::new(
        std::fs::File::create(path)
            .with_context(|| format!("{}: cannot create", path.display()))?,
    );
    writeln!(w, "{}", RECORDING_COLUMNS.join(","))?;
    for r in records {
        let p = arm::translation(&r.pose);
        let q = arm::matrix_to_quat(&arm::rotation(&r.pose));
        writeln!(
            w,
            "{:.6},{},{},{:.7},{:.7},{:.7},{:.9},{:.9},{:.9},{:.9}",
            r.t_s,
            r.movement.map_or("", Movement::name),
            r.station,
            p.x,
            p.y,
            p.z,
            q[0],
            q[1],
            q[2],
            q[3]
        )?;
    }
    w.flush()?;
    Ok(())
}

/// Writes the true angles of simulated records (one row per record).
pub fn write_truth(path: &Path, records: &[SimRecord]) -> anyhow::Result<()> {
    let mut w = std::io::BufWriter::new(
        std::fs::File::create(path)
            .with_context(|| format!("{}: cannot create", path.display()))?,
    );
    writeln!(
        w,
        "time_s,theta1_rad,theta2_rad,theta3_rad,theta4_rad,theta5_rad"
    )?;
    for r in records {
        let q = r.truth_rad;
        writeln!(
            w,
            "{:.6},{:.9},{:.9},{:.9},{:.9},{:.9}",
            r.t_s, q[0], q[1], q[2], q[3], q[4]
        )?;
    }
    w.flush()?;
    Ok(())
}

/// Reads a recording, refusing bad rows with their line number. Rows must be in time order.
pub fn read_recording(path: &Path) -> anyhow::Result<Vec<Row>> {
    let file =
        std::fs::File::open(path).with_context(|| format!("{}: cannot open", path.display()))?;
    let mut csv = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .from_reader(file);
    let headers = csv
        .headers()
        .with_context(|| format!("{}: no header row", path.display()))?
        .clone();
    let col = |name: &str| -> anyhow::Result<usize> {
        headers.iter().position(|h| h == name).with_context(|| {
            format!(
                "{}: no {name} column (a recording has {}; found {})",
                path.display(),
                RECORDING_COLUMNS.join(","),
                headers.iter().collect::<Vec<_>>().join(",")
            )
        })
    };
    let idx: Vec<usize> = RECORDING_COLUMNS
        .iter()
        .map(|c| col(c))
        .collect::<anyhow::Result<_>>()?;
    let mut rows = Vec::new();
    let mut last_t = f64::NEG_INFINITY;
    for (k, rec) in csv.records().enumerate() {
        let line = k + 2;
        let rec = rec.with_context(|| format!("{}: line {line}", path.display()))?;
        let num = |i: usize| -> anyhow::Result<f64> {
            let s = rec.get(idx[i]).unwrap_or("");
            let v: f64 = s.parse().with_context(|| {
                format!(
                    "{}: line {line}: {} = {s:?} is not a number",
                    path.display(),
                    RECORDING_COLUMNS[i]
                )
            })?;
            if !v.is_finite() {
                bail!(
                    "{}: line {line}: {} is not finite",
                    path.display(),
                    RECORDING_COLUMNS[i]
                );
            }
            Ok(v)
        };
        let time_s = num(0)?;
        if time_s < last_t {
            bail!(
                "{}: line {line}: time_s {time_s} goes back from {last_t}",
                path.display()
            );
        }
        last_t = time_s;
        let m = rec.get(idx[1]).unwrap_or("");
        let movement = if m.is_empty() {
            None
        } else {
            Some(Movement::from_name(m).with_context(|| {
                format!(
                    "{}: line {line}: unknown movement {m:?} (known: {})",
                    path.display(),
                    Movement::ALL.map(Movement::name).join(", ")
                )
            })?)
        };
        let st = rec.get(idx[2]).unwrap_or("");
        let station: u8 = st
            .parse()
            .ok()
            .filter(|s| (1..=4).contains(s))
            .with_context(|| {
                format!(
                    "{}: line {line}: station {st:?} is not 1..4",
                    path.display()
                )
            })?;
        let row = Row {
            time_s,
            movement,
            station,
            position_m: [num(3)?, num(4)?, num(5)?],
            quat_wxyz: [num(6)?, num(7)?, num(8)?, num(9)?],
        };
        if row.pose().is_none() {
            bail!(
                "{}: line {line}: the quaternion is not of unit norm",
                path.display()
            );
        }
        rows.push(row);
    }
    if rows.is_empty() {
        bail!("{}: no records", path.display());
    }
    Ok(rows)
}

/// The recording's records as calibration samples ([`CalibrationRecording::pair`]).
pub fn pair(rows: &[Row], s1: u8, s2: u8, max_gap_s: f64) -> (CalibrationRecording, usize) {
    CalibrationRecording::pair(
        rows.iter()
            .filter_map(|r| Some((r.time_s, r.movement, r.station, r.pose()?))),
        s1,
        s2,
        max_gap_s,
    )
}

/// One tracked sample.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tracked {
    /// Time, s.
    pub time_s: f64,
    /// The tracker's output.
    pub state: ArmState,
}

/// Runs the online tracker over a recording, exactly as fusion does live: one frame per record.
pub fn track(rows: &[Row], cal: &Calibration, cfg: &TrackConfig) -> anyhow::Result<Vec<Tracked>> {
    let mut tracker = ArmTracker::new(cfg, *cal).map_err(|e| anyhow::anyhow!("{e}"))?;
    let t0 = rows.first().map_or(0.0, |r| r.time_s);
    // Times as nanoseconds from 1 s, so none is 0 ("no record yet").
    let ns = |t: f64| (1e9 + (t - t0) * 1e9).round() as u64;
    let stations = [cfg.sensor1_station, cfg.sensor2_station];
    let mut frame = TrackerFrame::zeroed();
    frame.count = 2;
    frame.station_id[..2].copy_from_slice(&stations);
    let mut out = Vec::new();
    for r in rows {
        let Some(slot) = stations.iter().position(|s| *s == r.station) else {
            continue;
        };
        frame.position_m[slot] = r.position_m;
        frame.orientation_wxyz[slot] = r.quat_wxyz;
        frame.arrival_ns[slot] = ns(r.time_s);
        frame.newest = slot as u8;
        frame.header.origin_ns = ns(r.time_s);
        if let Some(state) = tracker.step(&frame, MonoTime(ns(r.time_s))) {
            out.push(Tracked {
                time_s: r.time_s,
                state,
            });
        }
    }
    Ok(out)
}

/// Writes tracked angles (columns in the module documentation).
pub fn write_angles(path: &Path, tracked: &[Tracked]) -> anyhow::Result<()> {
    let mut w = std::io::BufWriter::new(
        std::fs::File::create(path)
            .with_context(|| format!("{}: cannot create", path.display()))?,
    );
    writeln!(
        w,
        "time_s,theta1_rad,theta2_rad,theta3_rad,theta4_rad,theta5_rad,stale,singular,g_b_m,l_av_m,l_b_m"
    )?;
    for t in tracked {
        let s = &t.state;
        let q = &s.angle_rad;
        let l = if s.status & arm_status::LENGTHS_VALID != 0 {
            format!(
                "{:.5},{:.5},{:.5}",
                s.lengths_m[0], s.lengths_m[1], s.lengths_m[2]
            )
        } else {
            ",,".into()
        };
        writeln!(
            w,
            "{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{},{},{l}",
            t.time_s,
            q[0],
            q[1],
            q[2],
            q[3],
            q[4],
            u8::from(s.status & arm_status::STALE != 0),
            u8::from(s.status & arm_status::SHOULDER_SINGULAR != 0),
        )?;
    }
    w.flush()?;
    Ok(())
}

/// Reads an angle file's first six columns (time and θ1..θ5).
pub fn read_angles(path: &Path) -> anyhow::Result<Vec<(f64, [f64; JOINTS])>> {
    let file =
        std::fs::File::open(path).with_context(|| format!("{}: cannot open", path.display()))?;
    let mut csv = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .from_reader(file);
    let mut out = Vec::new();
    for (k, rec) in csv.records().enumerate() {
        let rec = rec.with_context(|| format!("{}: line {}", path.display(), k + 2))?;
        let mut v = [0.0; 6];
        for (i, x) in v.iter_mut().enumerate() {
            let s = rec.get(i).unwrap_or("");
            *x = s
                .parse()
                .ok()
                .filter(|x: &f64| x.is_finite())
                .with_context(|| {
                    format!(
                        "{}: line {}: column {} = {s:?}",
                        path.display(),
                        k + 2,
                        i + 1
                    )
                })?;
        }
        out.push((v[0], [v[1], v[2], v[3], v[4], v[5]]));
    }
    Ok(out)
}

/// Per-joint RMS and maximum error of tracked angles against the truth (the truth sample at or
/// just before each estimate; stale estimates excluded), rad, and how many were compared.
pub fn errors(
    tracked: &[Tracked],
    truth: &[(f64, [f64; JOINTS])],
) -> ([f64; JOINTS], [f64; JOINTS], usize) {
    let mut sq = [0.0; JOINTS];
    let mut max = [0.0f64; JOINTS];
    let mut n = 0;
    let mut j = 0;
    for t in tracked {
        if t.state.status & arm_status::STALE != 0 {
            continue;
        }
        while j + 1 < truth.len() && truth[j + 1].0 <= t.time_s + 1e-9 {
            j += 1;
        }
        let Some((tt, q)) = truth.get(j) else { break };
        if (tt - t.time_s).abs() > 0.05 {
            continue;
        }
        for k in 0..JOINTS {
            let e = arm::wrap(t.state.angle_rad[k] - q[k]);
            sq[k] += e * e;
            max[k] = max[k].max(e.abs());
        }
        n += 1;
    }
    let rms = sq.map(|s| {
        if n > 0 {
            (s / n as f64).sqrt()
        } else {
            f64::NAN
        }
    });
    (rms, max, n)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recordings_round_trip_and_bad_rows_are_named() {
        let cfg = exo_plant::arm::ArmConfig::default();
        let recs = exo_plant::arm::simulate_protocol(&cfg.truth(), &cfg.noise, 120.0, 1);
        let dir = std::env::temp_dir().join(format!("exo-arm-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("rec.csv");
        write_recording(&p, &recs[..50]).unwrap();
        let rows = read_recording(&p).unwrap();
        assert_eq!(rows.len(), 50);
        assert_eq!(rows[0].movement, Some(Movement::ShoulderSphere));
        let a = arm::translation(&recs[7].pose);
        assert!((Vector3::from(rows[7].position_m) - a).norm() < 1e-6);
        let text = std::fs::read_to_string(&p).unwrap();
        for (bad, want) in [
            (
                text.replacen(",shoulder_sphere,", ",shoulder,", 1),
                "unknown movement",
            ),
            (text.replacen(",1,", ",7,", 1), "station"),
            (text.replace("qz", "q_z"), "no qz column"),
            (
                {
                    let mut l: Vec<&str> = text.lines().collect();
                    l.swap(3, 4);
                    l.join("\n")
                },
                "goes back",
            ),
        ] {
            std::fs::write(&p, bad).unwrap();
            let e = format!("{:#}", read_recording(&p).unwrap_err());
            assert!(e.contains(want), "{e}");
        }
        let _ = std::fs::remove_dir_all(dir);
    }
}
