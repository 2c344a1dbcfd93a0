//! Sit-to-stand analysis of recordings (`exo imu sts`): orientation by Madgwick, then
//! [`exo_models::analysis::sts::analyse`]; scoring against labelled events.

use crate::imu::{FilterKind, Recording, fuse};
use exo_models::analysis::sts::{
    AccelBias, Analysis, FlexionAxis, MovementKind, StsParams, accel_bias, analyse,
};
use nalgebra::Vector3;
use std::path::Path;

/// Standard gravity, m/s² (for recordings in g).
pub const STANDARD_G: f64 = 9.80665;

/// The accelerometer scale to m/s² from the recording's median norm: near 1 → g, near 9.8 →
/// m/s²; anything else is an error (say `--acc-unit`).
pub fn auto_acc_scale(rec: &Recording) -> anyhow::Result<f64> {
    let mut n: Vec<f64> = rec.acc.iter().map(|a| a.norm()).collect();
    n.sort_by(f64::total_cmp);
    let m = n[n.len() / 2];
    if (0.5..=2.0).contains(&m) {
        Ok(STANDARD_G)
    } else if (5.0..=20.0).contains(&m) {
        Ok(1.0)
    } else {
        anyhow::bail!(
            "the accelerometer's median norm is {m:.3}: neither g nor m/s² (give --acc-unit)"
        )
    }
}

/// Orientation (Madgwick IMU form, β) and the sit-to-stand analysis of a recording, with the
/// accelerometer bias removed first where the still windows determine it ([`accel_bias`]).
pub fn analyse_recording(
    rec: &Recording,
    acc_scale: f64,
    axis: FlexionAxis,
    beta: f64,
    params: &StsParams,
    progress: impl FnMut(usize),
) -> anyhow::Result<(Analysis, Option<AccelBias>)> {
    let no_mag = Recording {
        mag: None,
        ..rec.clone()
    };
    let (q, _) = fuse(&no_mag, FilterKind::Madgwick, beta, 0.0, progress);
    let bias = accel_bias(&rec.t, &rec.gyr, &rec.acc);
    let b = bias.map_or(Vector3::zeros(), |b| Vector3::from(b.bias));
    let acc: Vec<_> = rec.acc.iter().map(|a| (a - b) * acc_scale).collect();
    Ok((analyse(&rec.t, &rec.gyr, &acc, &q, axis, params)?, bias))
}

/// A labelled transition.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Label {
    /// Which.
    pub kind: MovementKind,
    /// Start, s.
    pub start_s: f64,
    /// End, s.
    pub end_s: f64,
}

/// Reads labels: a CSV with header columns `activity`, `start_s`, `end_s` (others ignored);
/// rows whose activity is not STAND_TO_SIT or SIT_TO_STAND (any case) are skipped.
pub fn read_labels(path: &Path) -> anyhow::Result<Vec<Label>> {
    let name = path.display().to_string();
    let mut csv = csv::Reader::from_path(path).map_err(|e| anyhow::anyhow!("{name}: {e}"))?;
    let h = csv.headers()?.clone();
    let col = |c: &str| {
        h.iter()
            .position(|x| x.trim() == c)
            .ok_or_else(|| anyhow::anyhow!("{name}: no column {c:?}"))
    };
    let (ia, is, ie) = (col("activity")?, col("start_s")?, col("end_s")?);
    let mut out = Vec::new();
    for (k, row) in csv.records().enumerate() {
        let line = k + 2;
        let row = row.map_err(|e| anyhow::anyhow!("{name}:{line}: {e}"))?;
        let kind = match row
            .get(ia)
            .map(|s| s.trim().to_ascii_uppercase())
            .as_deref()
        {
            Some("STAND_TO_SIT") => MovementKind::StandToSit,
            Some("SIT_TO_STAND") => MovementKind::SitToStand,
            _ => continue,
        };
        let num = |i: usize, what: &str| -> anyhow::Result<f64> {
            let c = row.get(i).unwrap_or("");
            c.trim()
                .parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| anyhow::anyhow!("{name}:{line}: {what} = {c:?} is not a number"))
        };
        let (start_s, end_s) = (num(is, "start_s")?, num(ie, "end_s")?);
        if end_s <= start_s {
            anyhow::bail!("{name}:{line}: end_s {end_s} is not after start_s {start_s}");
        }
        out.push(Label {
            kind,
            start_s,
            end_s,
        });
    }
    Ok(out)
}

/// A label and the detection matched to it.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct LabelMatch {
    /// The label.
    pub label: Label,
    /// Index of the matched movement in the analysis, if one was found.
    pub movement: Option<usize>,
    /// Detected start − labelled start, s.
    pub start_error_s: Option<f64>,
    /// Detected end − labelled end, s.
    pub end_error_s: Option<f64>,
}

/// Matches each label to the detected transition of the same kind that overlaps it most
/// (within 1 s of slack on each side); each detection is used once.
pub fn match_labels(a: &Analysis, labels: &[Label]) -> (Vec<LabelMatch>, usize) {
    let mut used = vec![false; a.movements.len()];
    let mut out = Vec::with_capacity(labels.len());
    for l in labels {
        let best = a
            .movements
            .iter()
            .enumerate()
            .filter(|(i, m)| !used[*i] && m.kind == l.kind)
            .map(|(i, m)| {
                let ov = m.end_s.min(l.end_s + 1.0) - m.start_s.max(l.start_s - 1.0);
                (i, ov)
            })
            .filter(|(_, ov)| *ov > 0.0)
            .max_by(|a, b| a.1.total_cmp(&b.1));
        let movement = best.map(|(i, _)| i);
        if let Some(i) = movement {
            used[i] = true;
        }
        out.push(LabelMatch {
            label: *l,
            movement,
            start_error_s: movement.map(|i| a.movements[i].start_s - l.start_s),
            end_error_s: movement.map(|i| a.movements[i].end_s - l.end_s),
        });
    }
    let unmatched = a
        .movements
        .iter()
        .enumerate()
        .filter(|(i, m)| !used[*i] && m.kind != MovementKind::Other)
        .count();
    (out, unmatched)
}
