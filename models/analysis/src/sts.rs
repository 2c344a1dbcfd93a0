//! Sit-to-stand analysis from one lumbar (or waist) IMU: digest 004 §9.3 and §10.
//!
//! **Signals.** From the orientation estimate `q` (sensor → earth, z up) the gyroscope is rotated
//! into the earth frame; its horizontal part `ω_h` is the rate at which the trunk tilts, whatever
//! the heading and however the sensor is mounted (yaw about the vertical, e.g. turning while
//! walking, does not count). The accelerometer rotated the same way, minus the local gravity
//! (the median specific-force norm of the recording), is the earth-frame acceleration.
//!
//! **Segmentation** (the thesis picks zero crossings of the filtered flexion rate by eye and gives
//! no rule; this adds the hysteresis and minimum durations its digest asks for, §11 item 8):
//! `|ω_h|` after a zero-phase Butterworth low-pass (order 2, [`StsParams::lowpass_hz`]) must
//! exceed [`StsParams::onset_radps`] to start a movement; the movement's edges are where it
//! falls below [`StsParams::edge_radps`] on either side (the filtered rate's "zero crossing"
//! with a noise floor). Movements closer than [`StsParams::merge_gap_s`] merge; those shorter
//! than [`StsParams::min_duration_s`] or longer than [`StsParams::max_duration_s`] are kept
//! as [`MovementKind::Other`] with the reason, never dropped silently.
//!
//! **Classification** by what a transition does, not by a posture threshold (a waist IMU tilts
//! differently for every subject): the vertical displacement over the movement, by double
//! integration with zero velocity at both static edges and the velocity drift removed linearly
//! (the \[X\] procedure of §9.3), is negative for a stand-to-sit and positive for a sit-to-stand.
//! A movement whose tilt changes by more than [`StsParams::max_posture_change_rad`] between its
//! edges (lying down, getting up from lying) is `Other`.
//!
//! **Flexion.** The flexion axis is the principal direction of `ω_h` over the movement (the
//! medio-lateral axis, in the earth frame), signed so that the larger excursion from the start
//! posture is positive (flexion; the thesis's Tabella 14 prints flexion rates negative, Tabella
//! 15 flexion angles positive: here flexion is positive in both). A known sensor axis can be
//! given instead ([`FlexionAxis::Sensor`]). Angles are relative to the posture at the start of
//! the movement. Flexion range: from the start of flexion to the start of extension (the peak);
//! extension range: from the peak to the end (§9.3).

use exo_signal::butterworth::{BandType, ButterError, butter};
use nalgebra::{UnitQuaternion, Vector3};

/// Segmentation and classification parameters (defaults for a slow, healthy-adult STS).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StsParams {
    /// Low-pass cut-off of the tilt rate, Hz.
    pub lowpass_hz: f64,
    /// Filtered tilt rate that starts a movement, rad/s.
    pub onset_radps: f64,
    /// Filtered tilt rate below which a movement has ended (its edges), rad/s.
    pub edge_radps: f64,
    /// Movements closer than this merge, s.
    pub merge_gap_s: f64,
    /// Shortest transition, s.
    pub min_duration_s: f64,
    /// Longest transition, s.
    pub max_duration_s: f64,
    /// Smallest trunk excursion of a transition, rad.
    pub min_excursion_rad: f64,
    /// Smallest vertical displacement of a transition, m.
    pub min_vertical_m: f64,
    /// Largest vertical displacement of a transition (more: walking, stairs, integration
    /// drift), m.
    pub max_vertical_m: f64,
    /// Largest tilt change between a transition's edges (more: lying), rad.
    pub max_posture_change_rad: f64,
    /// Displacements integrate over the movement widened by this much on each side (not
    /// into a neighbouring movement): the body translates a little before and after the trunk
    /// rotates, and the zero-velocity assumption holds in the still time around it, s.
    pub integration_pad_s: f64,
    /// The sensor axis that points up when the subject stands, if known: a movement with that
    /// axis more than [`StsParams::max_lean_rad`] from vertical at either edge is lying down
    /// or getting up from lying, not a sit-to-stand transition.
    pub upright_axis: Option<[f64; 3]>,
    /// See [`StsParams::upright_axis`], rad.
    pub max_lean_rad: f64,
}

impl Default for StsParams {
    fn default() -> Self {
        Self {
            lowpass_hz: 1.5,
            onset_radps: 0.35,
            edge_radps: 0.06,
            merge_gap_s: 0.3,
            min_duration_s: 0.8,
            max_duration_s: 8.0,
            min_excursion_rad: 15f64.to_radians(),
            min_vertical_m: 0.05,
            max_vertical_m: 0.6,
            max_posture_change_rad: 65f64.to_radians(),
            integration_pad_s: 1.0,
            upright_axis: None,
            max_lean_rad: 60f64.to_radians(),
        }
    }
}

/// Which axis is flexion–extension.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum FlexionAxis {
    /// The principal axis of the horizontal rotation, per movement (see the module docs).
    Auto,
    /// A sensor-frame unit axis; flexion is a positive rotation about it.
    Sensor(Vector3<f64>),
}

/// What a movement was.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum MovementKind {
    /// Standing down onto the seat.
    StandToSit,
    /// Rising from the seat.
    SitToStand,
    /// Anything else (the reason says why).
    Other,
}

/// One movement and its metrics (digest 004 §9.3). Angles in rad, rates in rad/s, times in s.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Movement {
    /// What it was.
    pub kind: MovementKind,
    /// Why it is `Other` (`None` for transitions).
    pub reason: Option<&'static str>,
    /// Start (the filtered tilt rate leaves the noise floor), s.
    pub start_s: f64,
    /// End of flexion, start of extension (the flexion peak), s.
    pub peak_s: f64,
    /// End, s.
    pub end_s: f64,
    /// `end_s − start_s`, s.
    pub duration_s: f64,
    /// Largest flexion from the start posture, rad.
    pub max_flexion_rad: f64,
    /// Largest extension (most negative angle after the peak) from the start posture, rad.
    pub max_extension_rad: f64,
    /// Flexion range: start of flexion to start of extension, rad.
    pub flexion_range_rad: f64,
    /// Extension range: start of extension to the end, rad.
    pub extension_range_rad: f64,
    /// Peak flexion rate (positive), rad/s.
    pub peak_flexion_rate_radps: f64,
    /// Peak extension rate (negative), rad/s.
    pub peak_extension_rate_radps: f64,
    /// Vertical displacement (up positive), m.
    pub vertical_m: f64,
    /// Antero-posterior displacement magnitude (horizontal, across the flexion axis), m.
    pub antero_posterior_m: f64,
    /// Medio-lateral displacement magnitude (along the flexion axis), m.
    pub medio_lateral_m: f64,
    /// Tilt change between the edges, rad.
    pub posture_change_rad: f64,
}

/// A stand-to-sit followed by a sit-to-stand.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Cycle {
    /// Index of the stand-to-sit in [`Analysis::movements`].
    pub stand_to_sit: usize,
    /// Index of the sit-to-stand.
    pub sit_to_stand: usize,
    /// Seated time between them, s.
    pub sitting_s: f64,
    /// Start of the stand-to-sit to the end of the sit-to-stand, s.
    pub whole_s: f64,
}

/// The result of [`analyse`].
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Analysis {
    /// Sample rate (from the median interval), Hz.
    pub sample_rate_hz: f64,
    /// Local gravity (median specific-force norm), m/s².
    pub gravity_mps2: f64,
    /// Every movement found, in time order.
    pub movements: Vec<Movement>,
    /// Stand–sit–stand cycles.
    pub cycles: Vec<Cycle>,
    /// The low-passed tilt rate `|ω_h|` per sample, rad/s (what the thresholds apply to).
    #[serde(skip)]
    pub tilt_rate_radps: Vec<f64>,
}

impl Analysis {
    /// The movements of one kind.
    pub fn of(&self, kind: MovementKind) -> impl Iterator<Item = &Movement> {
        self.movements.iter().filter(move |m| m.kind == kind)
    }

    /// The 30-second chair stand count (digest 004 §10): sit-to-stands more than halfway done
    /// (their midpoint) within `window_s` of the first transition's start ("Go").
    pub fn chair_stands(&self, window_s: f64) -> u32 {
        let first = self
            .movements
            .iter()
            .find(|m| m.kind != MovementKind::Other);
        let Some(go) = first.map(|m| m.start_s) else {
            return 0;
        };
        self.of(MovementKind::SitToStand)
            .filter(|m| 0.5 * (m.start_s + m.end_s) <= go + window_s)
            .count() as u32
    }
}

/// Why a recording could not be analysed.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum StsError {
    /// Inputs of different lengths.
    #[error("time, gyroscope, accelerometer and orientation have different lengths")]
    Lengths,
    /// A non-finite sample.
    #[error("sample {index} is not finite")]
    NonFinite {
        /// Its index.
        index: usize,
    },
    /// Time does not increase.
    #[error("time does not increase at sample {index}")]
    Time {
        /// Its index.
        index: usize,
    },
    /// A gap in the sampling (the filters need uniform samples: resample first).
    #[error("a gap of {gap_s:.3} s at t = {t_s:.3} s (sampling is {dt_s:.4} s): resample first")]
    Gap {
        /// Where.
        t_s: f64,
        /// How long.
        gap_s: f64,
        /// The median interval.
        dt_s: f64,
    },
    /// Parameters out of range.
    #[error("parameter {0} is out of range")]
    Params(&'static str),
    /// The filter could not be built or applied (too short a recording, too high a cut-off).
    #[error("low-pass filter: {0:?}")]
    Filter(ButterError),
}

impl StsParams {
    /// Checks the parameters.
    pub fn validate(&self) -> Result<(), StsError> {
        let pos = |x: f64| x.is_finite() && x > 0.0;
        let checks = [
            (pos(self.lowpass_hz), "lowpass_hz"),
            (pos(self.onset_radps), "onset_radps"),
            (
                pos(self.edge_radps) && self.edge_radps < self.onset_radps,
                "edge_radps (0 < edge < onset)",
            ),
            (
                self.merge_gap_s.is_finite() && self.merge_gap_s >= 0.0,
                "merge_gap_s",
            ),
            (pos(self.min_duration_s), "min_duration_s"),
            (
                pos(self.max_duration_s) && self.max_duration_s > self.min_duration_s,
                "max_duration_s",
            ),
            (
                self.min_excursion_rad.is_finite() && self.min_excursion_rad >= 0.0,
                "min_excursion_rad",
            ),
            (
                self.min_vertical_m.is_finite() && self.min_vertical_m >= 0.0,
                "min_vertical_m",
            ),
            (
                self.max_vertical_m.is_finite() && self.max_vertical_m > self.min_vertical_m,
                "max_vertical_m",
            ),
            (pos(self.max_posture_change_rad), "max_posture_change_rad"),
            (
                self.integration_pad_s.is_finite() && self.integration_pad_s >= 0.0,
                "integration_pad_s",
            ),
            (
                self.upright_axis.is_none_or(|a| {
                    a.iter().all(|x| x.is_finite()) && Vector3::from(a).norm() > 0.5
                }),
                "upright_axis",
            ),
            (pos(self.max_lean_rad), "max_lean_rad"),
        ];
        match checks.iter().find(|(ok, _)| !ok) {
            Some((_, name)) => Err(StsError::Params(name)),
            None => Ok(()),
        }
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Cumulative trapezoid integral of `y` over `t`, starting at 0.
fn cumtrapz(t: &[f64], y: &[f64]) -> Vec<f64> {
    let mut out = Vec::with_capacity(y.len());
    let mut acc = 0.0;
    out.push(0.0);
    for k in 1..y.len() {
        acc += 0.5 * (y[k] + y[k - 1]) * (t[k] - t[k - 1]);
        out.push(acc);
    }
    out
}

/// Displacement over a movement from an acceleration: integrate to velocity from rest, remove
/// the velocity's linear drift so that it ends at rest, integrate again.
fn displacement(t: &[f64], a: &[f64]) -> f64 {
    let v = cumtrapz(t, a);
    let (t0, span) = (t[0], t[t.len() - 1] - t[0]);
    let end = v[v.len() - 1];
    let vc: Vec<f64> = v
        .iter()
        .zip(t)
        .map(|(v, t)| v - end * (t - t0) / span)
        .collect();
    let z = cumtrapz(t, &vc);
    z[z.len() - 1]
}

/// Segments a recording into stand-to-sit and sit-to-stand transitions with their metrics.
///
/// `t` in s (increasing, uniform within a factor 2.5), `gyro_radps` and `accel_mps2` in the
/// sensor frame, `orientation` sensor → earth (z up), one per sample.
pub fn analyse(
    t: &[f64],
    gyro_radps: &[Vector3<f64>],
    accel_mps2: &[Vector3<f64>],
    orientation: &[UnitQuaternion<f64>],
    axis: FlexionAxis,
    p: &StsParams,
) -> Result<Analysis, StsError> {
    p.validate()?;
    let n = t.len();
    if gyro_radps.len() != n || accel_mps2.len() != n || orientation.len() != n {
        return Err(StsError::Lengths);
    }
    if let FlexionAxis::Sensor(a) = axis
        && !(a.iter().all(|x| x.is_finite()) && a.norm() > 0.5)
    {
        return Err(StsError::Params("flexion axis"));
    }
    for k in 0..n {
        let finite = t[k].is_finite()
            && gyro_radps[k].iter().all(|x| x.is_finite())
            && accel_mps2[k].iter().all(|x| x.is_finite())
            && orientation[k].coords.iter().all(|x| x.is_finite());
        if !finite {
            return Err(StsError::NonFinite { index: k });
        }
        if k > 0 && t[k] <= t[k - 1] {
            return Err(StsError::Time { index: k });
        }
    }
    if n < 16 {
        return Err(StsError::Filter(ButterError::TooShort {
            len: n,
            padlen: 8,
        }));
    }
    let dt = median(t.windows(2).map(|w| w[1] - w[0]).collect());
    if let Some(k) = (1..n).find(|&k| t[k] - t[k - 1] > 2.5 * dt) {
        return Err(StsError::Gap {
            t_s: t[k - 1],
            gap_s: t[k] - t[k - 1],
            dt_s: dt,
        });
    }
    let fs = 1.0 / dt;
    let sos = butter(2, BandType::Lowpass, &[p.lowpass_hz], fs).map_err(StsError::Filter)?;
    let lp = |x: &[f64]| sos.filtfilt(x).map_err(StsError::Filter);
    let gravity = median(accel_mps2.iter().map(|a| a.norm()).collect());

    let w_e: Vec<Vector3<f64>> = orientation
        .iter()
        .zip(gyro_radps)
        .map(|(q, w)| q * w)
        .collect();
    let a_e: Vec<Vector3<f64>> = orientation
        .iter()
        .zip(accel_mps2)
        .map(|(q, a)| q * a - Vector3::z() * gravity)
        .collect();
    let hx = lp(&w_e.iter().map(|w| w.x).collect::<Vec<_>>())?;
    let hy = lp(&w_e.iter().map(|w| w.y).collect::<Vec<_>>())?;
    let sensor_rate = match axis {
        FlexionAxis::Sensor(a) => {
            let a = a.normalize();
            Some(lp(&gyro_radps
                .iter()
                .map(|w| w.dot(&a))
                .collect::<Vec<_>>())?)
        }
        FlexionAxis::Auto => None,
    };
    let s: Vec<f64> = hx.iter().zip(&hy).map(|(x, y)| x.hypot(*y)).collect();

    // Bouts: onset above the high threshold, edges below the low one.
    let mut bouts: Vec<(usize, usize)> = Vec::new();
    let mut k = 0;
    while k < n {
        if s[k] <= p.onset_radps {
            k += 1;
            continue;
        }
        let floor = bouts.last().map_or(0, |b| b.1);
        let mut i0 = k;
        while i0 > floor && s[i0] >= p.edge_radps {
            i0 -= 1;
        }
        let mut i1 = k;
        while i1 + 1 < n && s[i1] >= p.edge_radps {
            i1 += 1;
        }
        match bouts.last_mut() {
            Some(last) if t[i0] - t[last.1] <= p.merge_gap_s => last.1 = i1,
            _ => bouts.push((i0, i1)),
        }
        k = i1 + 1;
    }

    let mut movements = Vec::with_capacity(bouts.len());
    let pad = (p.integration_pad_s * fs).round() as usize;
    for (b, &(i0, i1)) in bouts.iter().enumerate() {
        // The integration window: padded, stopping halfway to a neighbour.
        let lo = match b.checked_sub(1).map(|j| bouts[j].1) {
            Some(prev) => i0.saturating_sub(pad).max((prev + i0).div_ceil(2)),
            None => i0.saturating_sub(pad),
        };
        let hi = match bouts.get(b + 1) {
            Some(next) => (i1 + pad).min((i1 + next.0) / 2),
            None => (i1 + pad).min(n - 1),
        };
        if i1 <= i0 + 2 {
            continue;
        }
        let ts = &t[i0..=i1];
        // Flexion rate along the axis.
        let (rate, ml_axis): (Vec<f64>, Vector3<f64>) = match &sensor_rate {
            Some(r) => {
                let a = match axis {
                    FlexionAxis::Sensor(a) => a.normalize(),
                    FlexionAxis::Auto => Vector3::x(),
                };
                let m = orientation[(i0 + i1) / 2] * a;
                let mh = Vector3::new(m.x, m.y, 0.0);
                let mh = if mh.norm() > 1e-6 {
                    mh.normalize()
                } else {
                    Vector3::x()
                };
                (r[i0..=i1].to_vec(), mh)
            }
            None => {
                let (mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0);
                for j in i0..=i1 {
                    sxx += hx[j] * hx[j];
                    syy += hy[j] * hy[j];
                    sxy += hx[j] * hy[j];
                }
                let th = 0.5 * (2.0 * sxy).atan2(sxx - syy);
                let (sn, cs) = th.sin_cos();
                let r: Vec<f64> = (i0..=i1).map(|j| cs * hx[j] + sn * hy[j]).collect();
                (r, Vector3::new(cs, sn, 0.0))
            }
        };
        // The angle integrates the unfiltered rate (the low-pass would shave the peak); the
        // rates are the filtered ones, as the thesis reads them.
        let raw: Vec<f64> = (i0..=i1)
            .map(|j| match axis {
                FlexionAxis::Sensor(a) => gyro_radps[j].dot(&a.normalize()),
                FlexionAxis::Auto => w_e[j].dot(&ml_axis),
            })
            .collect();
        let mut phi = cumtrapz(ts, &raw);
        let mut rate = rate;
        if sensor_rate.is_none() {
            let (mx, mn) = phi
                .iter()
                .fold((f64::MIN, f64::MAX), |(a, b), &x| (a.max(x), b.min(x)));
            if mx < -mn {
                phi.iter_mut().for_each(|x| *x = -*x);
                rate.iter_mut().for_each(|x| *x = -*x);
            }
        }
        let kp = (0..phi.len())
            .max_by(|&a, &b| phi[a].total_cmp(&phi[b]))
            .unwrap_or(0);
        let last = phi.len() - 1;
        let max_flex = phi[kp];
        let max_ext = phi[kp..].iter().copied().fold(f64::MAX, f64::min);
        let peak_flex_rate = rate[..=kp].iter().copied().fold(f64::MIN, f64::max);
        let peak_ext_rate = rate[kp..].iter().copied().fold(f64::MAX, f64::min);
        let ap_axis = Vector3::z().cross(&ml_axis);
        let tw = &t[lo..=hi];
        let av: Vec<f64> = a_e[lo..=hi].iter().map(|a| a.z).collect();
        let aap: Vec<f64> = a_e[lo..=hi].iter().map(|a| a.dot(&ap_axis)).collect();
        let aml: Vec<f64> = a_e[lo..=hi].iter().map(|a| a.dot(&ml_axis)).collect();
        let up0 = orientation[i0].inverse() * Vector3::z();
        let up1 = orientation[i1].inverse() * Vector3::z();
        let posture_change = up0.angle(&up1);
        let lean = p.upright_axis.map_or(0.0, |a| {
            let a = Vector3::from(a).normalize();
            a.angle(&up0).max(a.angle(&up1))
        });
        let vertical = displacement(tw, &av);
        let duration = t[i1] - t[i0];
        let (kind, reason) = if duration < p.min_duration_s {
            (MovementKind::Other, Some("shorter than min_duration_s"))
        } else if duration > p.max_duration_s {
            (MovementKind::Other, Some("longer than max_duration_s"))
        } else if lean > p.max_lean_rad {
            (
                MovementKind::Other,
                Some("the upright axis leans more than max_lean_rad at an edge (lying)"),
            )
        } else if posture_change > p.max_posture_change_rad {
            (
                MovementKind::Other,
                Some("tilt changes more than max_posture_change_rad (lying?)"),
            )
        } else if max_flex < p.min_excursion_rad {
            (MovementKind::Other, Some("flexion below min_excursion_rad"))
        } else if vertical.abs() > p.max_vertical_m {
            (
                MovementKind::Other,
                Some("vertical displacement above max_vertical_m"),
            )
        } else if vertical <= -p.min_vertical_m {
            (MovementKind::StandToSit, None)
        } else if vertical >= p.min_vertical_m {
            (MovementKind::SitToStand, None)
        } else {
            (
                MovementKind::Other,
                Some("vertical displacement below min_vertical_m"),
            )
        };
        movements.push(Movement {
            kind,
            reason,
            start_s: t[i0],
            peak_s: t[i0 + kp],
            end_s: t[i1],
            duration_s: duration,
            max_flexion_rad: max_flex,
            max_extension_rad: max_ext,
            flexion_range_rad: max_flex - phi[0],
            extension_range_rad: max_flex - phi[last],
            peak_flexion_rate_radps: peak_flex_rate,
            peak_extension_rate_radps: peak_ext_rate,
            vertical_m: vertical,
            antero_posterior_m: displacement(tw, &aap).abs(),
            medio_lateral_m: displacement(tw, &aml).abs(),
            posture_change_rad: posture_change,
        });
    }
    let mut cycles = Vec::new();
    let transitions: Vec<usize> = (0..movements.len())
        .filter(|&i| movements[i].kind != MovementKind::Other)
        .collect();
    for w in transitions.windows(2) {
        let (a, b) = (&movements[w[0]], &movements[w[1]]);
        if a.kind == MovementKind::StandToSit && b.kind == MovementKind::SitToStand {
            cycles.push(Cycle {
                stand_to_sit: w[0],
                sit_to_stand: w[1],
                sitting_s: b.start_s - a.end_s,
                whole_s: b.end_s - a.start_s,
            });
        }
    }
    Ok(Analysis {
        sample_rate_hz: fs,
        gravity_mps2: gravity,
        movements,
        cycles,
        tilt_rate_radps: s,
    })
}

/// An accelerometer bias found from the still windows of a recording.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct AccelBias {
    /// Bias to subtract, the recording's unit, sensor frame.
    pub bias: [f64; 3],
    /// Norm of the bias-free reading at rest (gravity in the recording's unit).
    pub radius: f64,
    /// Still windows used.
    pub windows: usize,
    /// RMS of `|a − b| − radius` over the windows, the recording's unit.
    pub residual: f64,
}

/// Still windows (gyro norm under 0.1 rad/s for at least 1 s), each averaged: the bias `b` and
/// radius `r` that make every window's mean satisfy `|a − b| = r`, by linear least squares on
/// `|a|² = 2a·b + (r² − |b|²)`. A phone's accelerometer bias of a few hundredths of g is a
/// few tenths of m/s², enough to reverse the sign of a double-integrated 0.2 m displacement
/// once the sensor tilts between postures. `None` when fewer than four windows or their
/// orientations do not span the sphere well enough (smallest singular value under 2 % of the
/// largest), or when the fit is implausible (bias over 15 % of gravity).
pub fn accel_bias(t: &[f64], gyro: &[Vector3<f64>], acc: &[Vector3<f64>]) -> Option<AccelBias> {
    let n = t.len().min(gyro.len()).min(acc.len());
    let mut means: Vec<Vector3<f64>> = Vec::new();
    let mut k = 0;
    while k < n {
        if gyro[k].norm() >= 0.1 {
            k += 1;
            continue;
        }
        let start = k;
        while k < n && gyro[k].norm() < 0.1 {
            k += 1;
        }
        if t[k - 1] - t[start] >= 1.0 {
            // Split long windows into 5 s pieces so that long postures are not one equation.
            let mut s = start;
            while s < k {
                let mut e = s;
                while e < k && t[e] - t[s] < 5.0 {
                    e += 1;
                }
                if t[e - 1] - t[s] >= 1.0 {
                    let sum: Vector3<f64> = acc[s..e].iter().sum();
                    means.push(sum / (e - s) as f64);
                }
                s = e;
            }
        }
    }
    if means.len() < 4 {
        return None;
    }
    let rows = means.len();
    let mut a = nalgebra::DMatrix::<f64>::zeros(rows, 4);
    let mut y = nalgebra::DVector::<f64>::zeros(rows);
    for (i, m) in means.iter().enumerate() {
        a[(i, 0)] = 2.0 * m.x;
        a[(i, 1)] = 2.0 * m.y;
        a[(i, 2)] = 2.0 * m.z;
        a[(i, 3)] = 1.0;
        y[i] = m.norm_squared();
    }
    let svd = a.svd(true, true);
    let (smax, smin) = (svd.singular_values.max(), svd.singular_values.min());
    if !(smin > 0.02 * smax) {
        return None;
    }
    let x = svd.solve(&y, 1e-12).ok()?;
    let b = Vector3::new(x[0], x[1], x[2]);
    let r2 = x[3] + b.norm_squared();
    if !(r2 > 0.0) {
        return None;
    }
    let r = r2.sqrt();
    if !(b.norm() < 0.15 * r) {
        return None;
    }
    let residual = (means
        .iter()
        .map(|m| ((m - b).norm() - r).powi(2))
        .sum::<f64>()
        / rows as f64)
        .sqrt();
    Some(AccelBias {
        bias: [b.x, b.y, b.z],
        radius: r,
        windows: rows,
        residual,
    })
}

/// Sex, for the CDC table.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Sex {
    /// Men's column.
    Male,
    /// Women's column.
    Female,
}

/// The CDC STEADI 30-second chair stand "below average" thresholds (digest 004 §10): a score
/// below the threshold for the age band and sex indicates a risk of falls. `None` outside the
/// table's ages (60–94).
pub fn chair_stand_threshold(age_years: u32, sex: Sex) -> Option<u32> {
    // (first age of the band, men, women): "< 14" etc.
    const TABLE: [(u32, u32, u32); 7] = [
        (60, 14, 12),
        (65, 12, 11),
        (70, 12, 10),
        (75, 11, 10),
        (80, 10, 9),
        (85, 8, 8),
        (90, 7, 4),
    ];
    if !(60..=94).contains(&age_years) {
        return None;
    }
    let row = TABLE.iter().rev().find(|r| age_years >= r.0)?;
    Some(match sex {
        Sex::Male => row.1,
        Sex::Female => row.2,
    })
}

/// Whether `stands` is below average for the age and sex (`None` outside the table).
pub fn chair_stand_below_average(stands: u32, age_years: u32, sex: Sex) -> Option<bool> {
    chair_stand_threshold(age_years, sex).map(|th| stands < th)
}

/// Online sit-to-stand phase, as fusion publishes it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Phase {
    /// Not known yet (no transition seen).
    Unknown,
    /// Standing.
    Standing,
    /// A stand-to-sit in progress.
    StandToSit,
    /// Seated.
    Seated,
    /// A sit-to-stand in progress.
    SitToStand,
}

/// The causal counterpart of [`analyse`] for the 120 Hz fusion path: two cascaded first-order
/// low-passes (time constant `1/(2π·lowpass_hz)` each, exact for any interval) on the earth-frame
/// horizontal rate, the same hysteresis, and a leaky vertical velocity (gravity estimated while
/// still). During a movement the phase follows from the posture before it (or, with none known,
/// from the direction of the vertical velocity once past 0.08 m/s); at its end that direction
/// sets the new posture, if it agrees. No allocation after construction.
#[derive(Clone, Debug)]
pub struct StsTracker {
    p: StsParams,
    lp: [[f64; 2]; 2],
    posture: Phase,
    active: bool,
    quiet_s: f64,
    elapsed_s: f64,
    vel: f64,
    latched: Option<Phase>,
    gravity: Option<f64>,
    phase: Phase,
}

/// Time constant of the online vertical-velocity leak, s.
const VEL_LEAK_S: f64 = 3.0;
/// Vertical speed that decides a movement's direction online, m/s.
const LATCH_VEL_MPS: f64 = 0.08;
/// Time constant of the online gravity estimate (tracked while still), s.
const GRAVITY_TAU_S: f64 = 2.0;

impl StsTracker {
    /// A tracker with no posture known.
    pub fn new(p: StsParams) -> Result<Self, StsError> {
        p.validate()?;
        Ok(Self {
            p,
            lp: [[0.0; 2]; 2],
            posture: Phase::Unknown,
            active: false,
            quiet_s: 0.0,
            elapsed_s: 0.0,
            vel: 0.0,
            latched: None,
            gravity: None,
            phase: Phase::Unknown,
        })
    }

    /// The current phase.
    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// One sample: earth-frame angular velocity (rad/s) and the vertical specific force (the
    /// accelerometer rotated to earth, z component, m/s²; gravity is estimated while still),
    /// `dt` s since the previous sample. Non-finite input or `dt` is ignored.
    pub fn update(&mut self, w_earth: &Vector3<f64>, vertical_force_mps2: f64, dt: f64) -> Phase {
        let ok = dt.is_finite()
            && dt > 0.0
            && dt < 1.0
            && w_earth.iter().all(|x| x.is_finite())
            && vertical_force_mps2.is_finite();
        if !ok {
            return self.phase;
        }
        let g = *self.gravity.get_or_insert(vertical_force_mps2);
        if !self.active {
            let k = dt / (GRAVITY_TAU_S + dt);
            self.gravity = Some(g + k * (vertical_force_mps2 - g));
        }
        // The vertical velocity runs all the time with a slow leak, so a movement that started
        // before the tilt-rate onset still has its velocity.
        let a = vertical_force_mps2 - g;
        self.vel += (a - self.vel / VEL_LEAK_S) * dt;
        let tau = 1.0 / (2.0 * core::f64::consts::PI * self.p.lowpass_hz);
        let alpha = dt / (tau + dt);
        for (axis, x) in [w_earth.x, w_earth.y].into_iter().enumerate() {
            let st = &mut self.lp[axis];
            st[0] += alpha * (x - st[0]);
            st[1] += alpha * (st[0] - st[1]);
        }
        let s = self.lp[0][1].hypot(self.lp[1][1]);
        if !self.active {
            if s > self.p.onset_radps {
                self.active = true;
                self.quiet_s = 0.0;
                self.elapsed_s = 0.0;
                self.latched = None;
            } else {
                self.phase = self.posture;
                return self.phase;
            }
        }
        self.elapsed_s += dt;
        if self.latched.is_none() && self.vel.abs() > LATCH_VEL_MPS {
            self.latched = Some(if self.vel < 0.0 {
                Phase::StandToSit
            } else {
                Phase::SitToStand
            });
        }
        self.phase = match self.posture {
            Phase::Standing => Phase::StandToSit,
            Phase::Seated => Phase::SitToStand,
            _ => self.latched.unwrap_or(Phase::Unknown),
        };
        if s < self.p.edge_radps {
            self.quiet_s += dt;
            if self.quiet_s > self.p.merge_gap_s {
                self.active = false;
                // A movement that did not move the body the way its phase said (a bend while
                // standing, say) leaves the posture as it was.
                if self.elapsed_s <= self.p.max_duration_s + self.p.merge_gap_s {
                    match (self.latched, self.posture) {
                        (Some(Phase::StandToSit), Phase::Standing | Phase::Unknown) => {
                            self.posture = Phase::Seated
                        }
                        (Some(Phase::SitToStand), Phase::Seated | Phase::Unknown) => {
                            self.posture = Phase::Standing
                        }
                        _ => {}
                    }
                }
                self.phase = self.posture;
            }
        } else {
            self.quiet_s = 0.0;
        }
        self.phase
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::f64::consts::PI;

    /// A synthetic lumbar IMU on a stand-to-sit-to-stand with closed-form motion: the trunk
    /// pitches about the sensor's y axis by a bell `A·exp(−((t−c)/σ)²)` in each transition, and
    /// the sensor moves vertically by a minimum-jerk drop of `h` and back. Returns
    /// (t, gyro, accel, orientation, truth events (start, end) per transition).
    #[allow(clippy::type_complexity)]
    fn synthetic(
        fs: f64,
        noise: f64,
    ) -> (
        Vec<f64>,
        Vec<Vector3<f64>>,
        Vec<Vector3<f64>>,
        Vec<UnitQuaternion<f64>>,
    ) {
        let (amp, sigma, h, g) = (0.7, 0.45, 0.25, 9.81);
        let windows = [(2.0, 5.0), (8.0, 11.0)];
        let n = (14.0 * fs) as usize;
        let mut state = 12345u64;
        let mut rnd = move || {
            // xorshift, then Box–Muller.
            let mut u = || {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                (state >> 11) as f64 / (1u64 << 53) as f64
            };
            let (a, b) = (u().max(1e-12), u());
            (-2.0 * a.ln()).sqrt() * (2.0 * PI * b).cos()
        };
        let (mut t, mut gy, mut ac, mut q) = (vec![], vec![], vec![], vec![]);
        for k in 0..n {
            let tk = k as f64 / fs;
            let (mut pitch, mut rate, mut zacc) = (0.0, 0.0, 0.0);
            for (i, (a, b)) in windows.iter().enumerate() {
                let c = 0.5 * (a + b);
                let z = (tk - c) / sigma;
                pitch += amp * (-z * z).exp();
                rate += amp * (-2.0 * z / sigma) * (-z * z).exp();
                let u = ((tk - a) / (b - a)).clamp(0.0, 1.0);
                let sign = if i == 0 { -1.0 } else { 1.0 };
                zacc += sign * h / ((b - a) * (b - a)) * 60.0 * u * (1.0 - u) * (1.0 - 2.0 * u);
            }
            let qk = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), pitch);
            let f_e = Vector3::new(0.0, 0.0, g + zacc);
            t.push(tk);
            gy.push(Vector3::new(
                rnd() * noise,
                rate + rnd() * noise,
                rnd() * noise,
            ));
            ac.push(qk.inverse() * f_e + Vector3::new(rnd(), rnd(), rnd()) * (noise * 2.0));
            q.push(qk);
        }
        (t, gy, ac, q)
    }

    /// Where the noise-free filtered rate crosses the edge threshold, by the same definition,
    /// computed in closed form from the bell: |ω| = (2A|z|/σ)e^{−z²} after the filter's
    /// near-unity low-frequency gain. The test compares detected edges with the noise-free run.
    #[test]
    fn finds_both_transitions_with_their_metrics() {
        let p = StsParams::default();
        let (t, g, a, q) = synthetic(100.0, 0.0);
        let clean = analyse(&t, &g, &a, &q, FlexionAxis::Auto, &p).unwrap();
        let kinds: Vec<_> = clean.movements.iter().map(|m| m.kind).collect();
        assert_eq!(
            kinds,
            vec![MovementKind::StandToSit, MovementKind::SitToStand],
            "{clean:#?}"
        );
        for m in &clean.movements {
            // Closed form: peak flexion 0.7 rad at the window's centre, rate 2A/σ·e^{−1/2}/√2.
            assert!((m.max_flexion_rad - 0.7).abs() < 0.01, "{m:?}");
            let peak_rate = 2.0 * 0.7 / 0.45 * (-0.5f64).exp() / 2f64.sqrt();
            // The low-passed rate: a little under the true peak.
            assert!((m.peak_flexion_rate_radps - peak_rate).abs() < 0.1 * peak_rate);
            assert!((m.peak_extension_rate_radps + peak_rate).abs() < 0.1 * peak_rate);
            assert!((m.vertical_m.abs() - 0.25).abs() < 0.02, "{m:?}");
            assert!(m.medio_lateral_m < 1e-6 && m.antero_posterior_m < 0.02);
            // The bell's edges: 1 % of the rate's peak is far below the edge threshold, so the
            // movement spans most of the 3 s window, centred on it.
            let centre = 0.5 * (m.start_s + m.end_s);
            assert!((centre - (m.peak_s)).abs() < 0.02, "{m:?}");
        }
        assert!((clean.movements[0].peak_s - 3.5).abs() < 0.02);
        assert!((clean.movements[1].peak_s - 9.5).abs() < 0.02);
        assert_eq!(clean.cycles.len(), 1);
        let c = clean.cycles[0];
        assert!(
            (c.whole_s - (clean.movements[1].end_s - clean.movements[0].start_s)).abs() < 1e-12
        );
        // With noise: the same events within 50 ms.
        let (t, g, a, q) = synthetic(100.0, 0.02);
        let noisy = analyse(&t, &g, &a, &q, FlexionAxis::Auto, &p).unwrap();
        assert_eq!(noisy.movements.len(), 2, "{noisy:#?}");
        for (m, c) in noisy.movements.iter().zip(&clean.movements) {
            assert_eq!(m.kind, c.kind);
            assert!((m.start_s - c.start_s).abs() < 0.05, "{m:?} vs {c:?}");
            assert!((m.end_s - c.end_s).abs() < 0.05, "{m:?} vs {c:?}");
        }
        // The sensor axis given: the same answer.
        let y = analyse(&t, &g, &a, &q, FlexionAxis::Sensor(Vector3::y()), &p).unwrap();
        assert_eq!(y.movements.len(), 2);
        assert!((y.movements[0].max_flexion_rad - noisy.movements[0].max_flexion_rad).abs() < 0.01);
        assert_eq!(noisy.chair_stands(30.0), 1);
        assert_eq!(noisy.chair_stands(6.0), 0);
    }

    #[test]
    fn turning_about_the_vertical_is_not_a_transition() {
        let n = 1000;
        let t: Vec<f64> = (0..n).map(|k| k as f64 * 0.01).collect();
        let g: Vec<_> = (0..n)
            .map(|k| Vector3::new(0.0, 0.0, if (300..600).contains(&k) { 1.5 } else { 0.0 }))
            .collect();
        let a = vec![Vector3::new(0.0, 0.0, 9.81); n];
        let q = vec![UnitQuaternion::identity(); n];
        let r = analyse(&t, &g, &a, &q, FlexionAxis::Auto, &StsParams::default()).unwrap();
        assert!(r.movements.is_empty(), "{r:?}");
    }

    #[test]
    fn bad_input_is_named() {
        let p = StsParams::default();
        let t = vec![0.0, 0.01, 0.02];
        let v = vec![Vector3::zeros(); 3];
        let q = vec![UnitQuaternion::identity(); 3];
        assert_eq!(
            analyse(&t, &v[..2], &v, &q, FlexionAxis::Auto, &p),
            Err(StsError::Lengths)
        );
        let mut tb = (0..100).map(|k| k as f64 * 0.01).collect::<Vec<_>>();
        let vb = vec![Vector3::new(0.0, 0.0, 9.8); 100];
        let qb = vec![UnitQuaternion::identity(); 100];
        tb[50] = tb[49];
        assert_eq!(
            analyse(&tb, &vb, &vb, &qb, FlexionAxis::Auto, &p),
            Err(StsError::Time { index: 50 })
        );
        for (k, x) in tb.iter_mut().enumerate().skip(50) {
            *x = k as f64 * 0.01 + 1.0;
        }
        assert!(matches!(
            analyse(&tb, &vb, &vb, &qb, FlexionAxis::Auto, &p),
            Err(StsError::Gap { .. })
        ));
        let mut vn = vb.clone();
        vn[7].x = f64::NAN;
        let tu: Vec<f64> = (0..100).map(|k| k as f64 * 0.01).collect();
        assert_eq!(
            analyse(&tu, &vn, &vb, &qb, FlexionAxis::Auto, &p),
            Err(StsError::NonFinite { index: 7 })
        );
        let bad = StsParams {
            edge_radps: 1.0,
            ..p
        };
        assert!(matches!(bad.validate(), Err(StsError::Params(_))));
        assert!(StsTracker::new(bad).is_err());
    }

    #[test]
    fn cdc_table_matches_the_printed_thresholds() {
        // Digest 004 §10, every cell.
        let men = [14, 12, 12, 11, 10, 8, 7];
        let women = [12, 11, 10, 10, 9, 8, 4];
        for (i, age) in [60, 65, 70, 75, 80, 85, 90].into_iter().enumerate() {
            for a in age..age + 5 {
                assert_eq!(chair_stand_threshold(a, Sex::Male), Some(men[i]));
                assert_eq!(chair_stand_threshold(a, Sex::Female), Some(women[i]));
            }
        }
        assert_eq!(chair_stand_threshold(59, Sex::Male), None);
        assert_eq!(chair_stand_threshold(95, Sex::Female), None);
        assert_eq!(chair_stand_below_average(13, 62, Sex::Male), Some(true));
        assert_eq!(chair_stand_below_average(14, 62, Sex::Male), Some(false));
        assert_eq!(chair_stand_below_average(3, 92, Sex::Female), Some(true));
        assert_eq!(chair_stand_below_average(4, 92, Sex::Female), Some(false));
    }

    #[test]
    fn the_online_tracker_follows_the_cycle() {
        let (t, g, a, q) = synthetic(120.0, 0.01);
        let mut tr = StsTracker::new(StsParams::default()).unwrap();
        let mut seen = vec![Phase::Unknown];
        for k in 1..t.len() {
            let w = q[k] * g[k];
            let fz = (q[k] * a[k]).z;
            let ph = tr.update(&w, fz, t[k] - t[k - 1]);
            if *seen.last().unwrap() != ph {
                seen.push(ph);
            }
        }
        // No posture is known before the first transition: the vertical velocity decides it.
        assert_eq!(
            seen,
            vec![
                Phase::Unknown,
                Phase::StandToSit,
                Phase::Seated,
                Phase::SitToStand,
                Phase::Standing
            ]
        );
        // Bad samples change nothing.
        assert_eq!(
            tr.update(&Vector3::new(f64::NAN, 0.0, 0.0), 0.0, 0.01),
            Phase::Standing
        );
        assert_eq!(tr.update(&Vector3::zeros(), 0.0, -1.0), Phase::Standing);
    }
}
