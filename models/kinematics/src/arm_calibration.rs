//! Calibration of the 5-DoF arm model from FASTRAK recordings (digest 000 §4): the analytic
//! method of chapter 4 and the curve-fitting method of chapter 5 (steps 1–6).
//!
//! A recording is split into the movements the protocol asks for ([`Movement`]); each sample
//! holds both sensors' poses in the transmitter frame `W`. The result is a [`Calibration`]:
//! the 14 subject and sensor parameters ([`ArmParams`]) and the shoulder's pose in `W`.
//!
//! Choices where the thesis is silent (digest 000 §4.2 "gaps" and §9 #17), each documented:
//! - planes are total-least-squares fits (not averaged point triplets);
//! - the radii r1, r2 come from an in-plane circle fit (not the sphere-plus-plane correction,
//!   which it is equivalent to and better conditioned than);
//! - spheres minimise the geometric distance by default; the thesis's algebraic residual is
//!   available ([`FitOptions::sphere_residual`]);
//! - `y_S` is oriented forward by the first elbow-sphere sample (forearm flexed at 90°, pointing
//!   forward), and made horizontal before `x_S = y_S × z_S` (eq. 5.5);
//! - `L_av = √(ρ² − r2²)` with ρ the **fitted** elbow-sphere radius (erratum 8);
//! - `θ2 = arccos(−z3(3))` in step 6 (erratum 9).

use crate::arm::{
    self, ArmParams, GB_RATIO, JOINTS, SensorMount, forearm_in_upper_arm, inverse, rotation,
    transform, translation, upper_arm,
};
use crate::fit::{
    self, Bounds, CircleFit, FitError, LmOptions, LmReport, Plane, Sphere, SphereFit,
    SphereResidual,
};
use nalgebra::{DVector, Matrix3, Matrix4, Vector3};
use serde::{Deserialize, Serialize};

/// The movements of the calibration protocols.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Movement {
    /// Step 1: circumductions and ab-/adductions of the whole arm (sensor-1 sphere about S).
    ShoulderSphere,
    /// Step 2: ab-/adduction with the arm straight, in the frontal plane.
    FrontalPlane,
    /// Step 3: the arm hanging straight along the body (θ4 = −90°, the other joints 0).
    Straight,
    /// Step 4: upper-arm prono-supination θ3 (sensor-1 circle).
    UpperArmCircle,
    /// Step 4: forearm prono-supination θ5 (sensor-2 circle).
    ForearmCircle,
    /// Step 5: elbow flexion/extension at several θ3, elbow on the flank (sensor-2 sphere
    /// about the elbow); the first sample with the forearm flexed at 90°.
    ElbowSphere,
    /// Step 6, first press: θ3 prono-supination with the arm abducted (θ2 clearly above 0).
    EulerUpperArm,
    /// Step 6: back to θ3 = 0 in that pose (static).
    EulerUpperArmZero,
    /// Step 6, second press: θ5 prono-supination in the same pose.
    EulerForearm,
    /// Step 6: back to θ5 = 0 (static).
    EulerForearmZero,
    /// Analytic method: all joints 0 (upper arm along the trunk, forearm forward), static.
    Rest,
    /// Analytic method: the arm fully extended along the body (θ4 = −90°), static.
    Extended,
}

impl Movement {
    /// Every movement, in protocol order.
    pub const ALL: [Movement; 12] = [
        Movement::ShoulderSphere,
        Movement::FrontalPlane,
        Movement::Straight,
        Movement::UpperArmCircle,
        Movement::ForearmCircle,
        Movement::ElbowSphere,
        Movement::EulerUpperArm,
        Movement::EulerUpperArmZero,
        Movement::EulerForearm,
        Movement::EulerForearmZero,
        Movement::Rest,
        Movement::Extended,
    ];

    /// The name used in recordings.
    pub fn name(self) -> &'static str {
        match self {
            Movement::ShoulderSphere => "shoulder_sphere",
            Movement::FrontalPlane => "frontal_plane",
            Movement::Straight => "straight",
            Movement::UpperArmCircle => "upper_arm_circle",
            Movement::ForearmCircle => "forearm_circle",
            Movement::ElbowSphere => "elbow_sphere",
            Movement::EulerUpperArm => "euler_upper_arm",
            Movement::EulerUpperArmZero => "euler_upper_arm_zero",
            Movement::EulerForearm => "euler_forearm",
            Movement::EulerForearmZero => "euler_forearm_zero",
            Movement::Rest => "rest",
            Movement::Extended => "extended",
        }
    }

    /// The movement with this recording name.
    pub fn from_name(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|m| m.name() == s)
    }
}

/// Both sensors' poses at one instant, in the transmitter frame (m).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PosePair {
    /// `T_{s1,W}`.
    pub s1: Matrix4<f64>,
    /// `T_{s2,W}`.
    pub s2: Matrix4<f64>,
}

/// A calibration recording: the samples of each movement.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CalibrationRecording {
    samples: std::collections::BTreeMap<Movement, Vec<PosePair>>,
}

impl CalibrationRecording {
    /// Adds a sample to a movement.
    pub fn push(&mut self, m: Movement, p: PosePair) {
        self.samples.entry(m).or_default().push(p);
    }

    /// The samples of a movement (empty if none).
    pub fn get(&self, m: Movement) -> &[PosePair] {
        self.samples.get(&m).map(Vec::as_slice).unwrap_or(&[])
    }

    /// Movements with samples, and how many.
    pub fn counts(&self) -> Vec<(Movement, usize)> {
        self.samples.iter().map(|(m, v)| (*m, v.len())).collect()
    }

    /// Pairs a stream of tracker records `(time s, movement, station, T_{s,W})`, in time order,
    /// into samples: at each record of station `s2`, with the newest record of station `s1`
    /// of the same movement at most `max_gap_s` older (records of different movements or far
    /// apart in time are never mixed; FASTRAK stations are sampled in turn). Returns the
    /// recording and how many `s2` records of a movement found no partner.
    pub fn pair(
        records: impl IntoIterator<Item = (f64, Option<Movement>, u8, Matrix4<f64>)>,
        s1: u8,
        s2: u8,
        max_gap_s: f64,
    ) -> (Self, usize) {
        let mut rec = Self::default();
        let mut last1: Option<(f64, Matrix4<f64>, Option<Movement>)> = None;
        let mut unpaired = 0;
        for (t, movement, station, pose) in records {
            if station == s1 {
                last1 = Some((t, pose, movement));
            } else if station == s2 {
                match (last1, movement) {
                    (Some((t1, p1, m1)), Some(m)) if m1 == Some(m) && t - t1 <= max_gap_s => {
                        rec.push(m, PosePair { s1: p1, s2: pose });
                    }
                    (_, Some(_)) => unpaired += 1,
                    _ => {}
                }
            }
        }
        (rec, unpaired)
    }
}

/// A calibration: the model parameters and the shoulder's pose in the transmitter frame.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    /// Subject and sensor parameters.
    pub params: ArmParams,
    /// Shoulder centre in the transmitter frame, m (`T_{S,W}(1:3,4)`).
    pub shoulder_in_transmitter_m: [f64; 3],
    /// Orientation of S in W as ZYZ angles, rad (`R_{S,W}`).
    pub shoulder_orientation_zyz_rad: [f64; 3],
}

impl Calibration {
    /// `T_{S,W}`.
    pub fn t_sw(&self) -> Matrix4<f64> {
        let [a, b, c] = self.shoulder_orientation_zyz_rad;
        transform(
            &arm::zyz(a, b, c),
            &Vector3::from(self.shoulder_in_transmitter_m),
        )
    }

    /// From parameters and `T_{S,W}`.
    pub fn new(params: ArmParams, t_sw: &Matrix4<f64>) -> Self {
        let (e, _) = arm::zyz_angles(&rotation(t_sw));
        let p = translation(t_sw);
        Self {
            params,
            shoulder_in_transmitter_m: [p.x, p.y, p.z],
            shoulder_orientation_zyz_rad: e,
        }
    }

    /// Whether every value is finite and the lengths positive.
    pub fn is_valid(&self) -> bool {
        self.params.is_valid()
            && self.shoulder_in_transmitter_m.iter().all(|v| v.is_finite())
            && self
                .shoulder_orientation_zyz_rad
                .iter()
                .all(|v| v.is_finite())
    }
}

/// Why a calibration failed.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum CalibrationError {
    /// A movement the method needs has too few samples.
    #[error("movement `{movement}` has {got} samples; at least {need} are needed")]
    Missing {
        /// The movement's name.
        movement: &'static str,
        /// Samples present.
        got: usize,
        /// Samples needed.
        need: usize,
    },
    /// A fit failed.
    #[error("{step}: {source}")]
    Fit {
        /// The step.
        step: &'static str,
        /// Why.
        source: FitError,
    },
    /// A step's geometry is impossible (square root of a negative, zero-length normal,
    /// a singular pose).
    #[error("{step}: {why}")]
    Geometry {
        /// The step.
        step: &'static str,
        /// Why.
        why: String,
    },
    /// A sample holds a non-finite value.
    #[error("movement `{0}` has a non-finite sample")]
    NonFinite(&'static str),
}

/// Curve-fitting options.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FitOptions {
    /// Sphere residual of steps 1 and 5.
    pub sphere_residual: SphereResidual,
    /// Optional hand-measured start for step 1 (centre in W and radius, m); the linear fit
    /// otherwise.
    pub shoulder_start: Option<Sphere>,
    /// Optional hand-measured upper-arm length `L̂_b` for the start of step 5, m.
    pub upper_arm_start_m: Option<f64>,
    /// Half-width of the bounds around the start centres, m (the thesis does not give its own).
    pub centre_bound_m: f64,
    /// LM tolerances.
    pub lm: LmOptions,
}

impl Default for FitOptions {
    fn default() -> Self {
        Self {
            sphere_residual: SphereResidual::Geometric,
            shoulder_start: None,
            upper_arm_start_m: None,
            centre_bound_m: 0.15,
            lm: LmOptions::default(),
        }
    }
}

/// What one step did.
#[derive(Clone, Debug, PartialEq)]
pub struct StepReport {
    /// Step name.
    pub step: &'static str,
    /// Points used.
    pub points: usize,
    /// RMS residual of the fit, m (0 for static steps).
    pub rms_m: f64,
    /// The LM report, for the nonlinear fits.
    pub lm: Option<LmReport>,
    /// Notes: parameters on a bound, short arcs, consistency checks.
    pub notes: Vec<String>,
}

impl StepReport {
    /// The report of a nonlinear fit step.
    fn fitted(
        step: &'static str,
        points: usize,
        rms_m: f64,
        lm: &LmReport,
        notes: Vec<String>,
    ) -> Self {
        Self {
            step,
            points,
            rms_m,
            lm: Some(lm.clone()),
            notes,
        }
    }
}

/// A curve-fitting calibration with its step reports.
#[derive(Clone, Debug, PartialEq)]
pub struct FitResult {
    /// The calibration.
    pub calibration: Calibration,
    /// One report per step, in order.
    pub steps: Vec<StepReport>,
}

fn need(
    rec: &CalibrationRecording,
    m: Movement,
    n: usize,
) -> Result<&[PosePair], CalibrationError> {
    let s = rec.get(m);
    if s.len() < n {
        return Err(CalibrationError::Missing {
            movement: m.name(),
            got: s.len(),
            need: n,
        });
    }
    if !s
        .iter()
        .all(|p| p.s1.iter().chain(p.s2.iter()).all(|v| v.is_finite()))
    {
        return Err(CalibrationError::NonFinite(m.name()));
    }
    Ok(s)
}

fn positions(s: &[PosePair], sensor: usize) -> Vec<Vector3<f64>> {
    s.iter()
        .map(|p| translation(if sensor == 1 { &p.s1 } else { &p.s2 }))
        .collect()
}

/// The mean pose of a static movement (positions averaged, rotation the projection of the mean
/// matrix).
fn mean_pose(
    s: &[PosePair],
    sensor: usize,
    step: &'static str,
) -> Result<Matrix4<f64>, CalibrationError> {
    let mut m = Matrix4::zeros();
    for p in s {
        m += if sensor == 1 { p.s1 } else { p.s2 };
    }
    m /= s.len() as f64;
    let r = arm::orthonormalize(&rotation(&m)).ok_or_else(|| CalibrationError::Geometry {
        step,
        why: "the mean orientation is degenerate".into(),
    })?;
    Ok(transform(&r, &translation(&m)))
}

fn bound_notes(names: &[&str], r: &LmReport) -> Vec<String> {
    r.at_bound
        .iter()
        .zip(names)
        .filter(|(b, _)| **b != 0)
        .map(|(b, n)| {
            format!(
                "{n} stopped on its {} bound",
                if *b < 0 { "lower" } else { "upper" }
            )
        })
        .collect()
}

fn sphere_step(
    step: &'static str,
    points: &[Vector3<f64>],
    start: Option<Sphere>,
    opts: &FitOptions,
) -> Result<(SphereFit, StepReport), CalibrationError> {
    let wrap = |source| CalibrationError::Fit { step, source };
    let s0 = match start {
        Some(s) => s,
        None => fit::sphere_linear(points).map_err(wrap)?,
    };
    let b = opts.centre_bound_m;
    let bounds = Bounds {
        lower: DVector::from_vec(vec![s0.centre.x - b, s0.centre.y - b, s0.centre.z - b, 0.0]),
        upper: DVector::from_vec(vec![
            s0.centre.x + b,
            s0.centre.y + b,
            s0.centre.z + b,
            s0.radius + 2.0 * b,
        ]),
    };
    let f = fit::sphere_fit(
        points,
        Some(s0),
        Some(&bounds),
        opts.sphere_residual,
        &opts.lm,
    )
    .map_err(wrap)?;
    let notes = bound_notes(&["centre x", "centre y", "centre z", "radius"], &f.report);
    let rep = StepReport::fitted(step, points.len(), f.rms_distance, &f.report, notes);
    Ok((f, rep))
}

fn circle_step(
    step: &'static str,
    points: &[Vector3<f64>],
    opts: &FitOptions,
) -> Result<(CircleFit, StepReport), CalibrationError> {
    let f = fit::circle_fit(points, &opts.lm)
        .map_err(|source| CalibrationError::Fit { step, source })?;
    let mut notes = bound_notes(&["centre u", "centre v", "radius"], &f.report);
    if f.arc_rad < std::f64::consts::PI {
        notes.push(format!(
            "arc {:.0}° (< 180°: the chord start {:.1} mm was biased; the fit is not)",
            f.arc_rad.to_degrees(),
            f.start.radius * 1e3
        ));
    }
    let rep = StepReport::fitted(step, points.len(), f.rms_distance, &f.report, notes);
    Ok((f, rep))
}

fn plane_step(step: &'static str, points: &[Vector3<f64>]) -> Result<Plane, CalibrationError> {
    fit::plane_fit(points).map_err(|source| CalibrationError::Fit { step, source })
}

/// The curve-fitting calibration (digest 000 §4.2, steps 1–6).
pub fn calibrate_fit(
    rec: &CalibrationRecording,
    opts: &FitOptions,
) -> Result<FitResult, CalibrationError> {
    let mut steps = Vec::new();
    let z = Vector3::z();

    // Step 1: shoulder centre.
    let s = need(rec, Movement::ShoulderSphere, 20)?;
    let (shoulder, rep) = sphere_step(
        "1 shoulder sphere",
        &positions(s, 1),
        opts.shoulder_start,
        opts,
    )?;
    steps.push(rep);
    let p_s = shoulder.sphere.centre;
    let r_s = shoulder.sphere.radius;

    // Step 2: orientation of S, z_S = z_W (eq. 5.2), y_S the frontal plane's normal (5.4).
    // Each sensor sweeps its own plane, parallel to the frontal plane at its own offset (r cos α
    // forward of the arm's axis): one plane per sensor, their oriented normals averaged.
    let s = need(rec, Movement::FrontalPlane, 10)?;
    let elbow = need(rec, Movement::ElbowSphere, 20)?;
    let forward = translation(&elbow[0].s2) - p_s;
    let p1 = plane_step("2 frontal plane", &positions(s, 1))?.oriented(&forward);
    let p2 = plane_step("2 frontal plane", &positions(s, 2))?.oriented(&forward);
    let n = (p1.normal + p2.normal).normalize();
    let plane = Plane {
        rms: (0.5 * (p1.rms * p1.rms + p2.rms * p2.rms)).sqrt(),
        ..p1
    };
    let pts_len = 2 * s.len();
    let y_h = n - z * n.dot(&z);
    if y_h.norm() < 0.5 {
        return Err(CalibrationError::Geometry {
            step: "2 frontal plane",
            why: format!(
                "the plane's normal is {:.0}° from horizontal: the ab-/adduction was not in a vertical plane",
                n.dot(&z).abs().asin().to_degrees()
            ),
        });
    }
    let y_s = y_h.normalize();
    let x_s = y_s.cross(&z);
    let r_sw = Matrix3::from_columns(&[x_s, y_s, z]);
    let t_sw = transform(&r_sw, &p_s);
    let t_ws = inverse(&t_sw);
    steps.push(StepReport {
        step: "2 frontal plane",
        points: pts_len,
        rms_m: plane.rms,
        lm: None,
        notes: vec![format!(
            "normal {:.1}° from horizontal (projected); the two sensors' planes {:.2}° apart",
            n.dot(&z).abs().asin().to_degrees(),
            p1.normal.angle(&p2.normal).to_degrees()
        )],
    });

    // Step 3: placement angles from the straight arm.
    let s = need(rec, Movement::Straight, 1)?;
    let d1 = r_sw.transpose() * (translation(&mean_pose(s, 1, "3 placement angles")?) - p_s);
    let d2 = r_sw.transpose() * (translation(&mean_pose(s, 2, "3 placement angles")?) - p_s);
    let alpha1 = d1.x.atan2(d1.y);
    let alpha2 = (-d2.x).atan2(-d2.y);
    steps.push(StepReport {
        step: "3 placement angles",
        points: s.len(),
        rms_m: 0.0,
        lm: None,
        notes: Vec::new(),
    });

    // Step 4: radii.
    let s = need(rec, Movement::UpperArmCircle, 10)?;
    let (c1, rep) = circle_step("4 upper-arm radius", &positions(s, 1), opts)?;
    steps.push(rep);
    let s = need(rec, Movement::ForearmCircle, 10)?;
    let (c2, rep) = circle_step("4 forearm radius", &positions(s, 2), opts)?;
    steps.push(rep);
    let (r1, r2) = (c1.circle.radius, c2.circle.radius);

    // Step 5: elbow centre and lengths.
    let start = opts.upper_arm_start_m.map(|lb| {
        let e0 = p_s + r_sw * Vector3::new(0.0, 0.0, -lb);
        let p0 = translation(&elbow[0].s2);
        // Eq. 5.19: the horizontal distance of the first sensor-2 reading from S.
        Sphere {
            centre: e0,
            radius: (p0.x - p_s.x).hypot(p0.y - p_s.y),
        }
    });
    let (es, mut rep) = sphere_step("5 elbow sphere", &positions(elbow, 2), start, opts)?;
    let e = es.sphere.centre;
    let rho = es.sphere.radius;
    let l_b = (e - p_s).norm();
    let g_b = GB_RATIO * l_b;
    let geo = |why: String| CalibrationError::Geometry {
        step: "5 elbow sphere",
        why,
    };
    if rho <= r2 {
        return Err(geo(format!(
            "elbow-sphere radius {:.1} mm ≤ r2 {:.1} mm (eq. 5.22)",
            rho * 1e3,
            r2 * 1e3
        )));
    }
    let l_av = (rho * rho - r2 * r2).sqrt();
    if r_s <= r1 {
        return Err(geo(format!(
            "shoulder-sphere radius {:.1} mm ≤ r1 {:.1} mm",
            r_s * 1e3,
            r1 * 1e3
        )));
    }
    let d_1 = (r_s * r_s - r1 * r1).sqrt() - g_b;
    rep.notes.push(format!(
        "L_b = |E − S| = {:.1} mm, L_av = √(ρ² − r2²) = {:.1} mm, d1 = √(r_S² − r1²) − G_b = {:.1} mm",
        l_b * 1e3,
        l_av * 1e3,
        d_1 * 1e3
    ));
    steps.push(rep);

    // Step 6: Euler angles of sensor 1.
    let step = "6 sensor-1 Euler angles";
    let s = need(rec, Movement::EulerUpperArm, 10)?;
    let pts = positions(s, 1);
    let pl = plane_step(step, &pts)?.oriented(&(pts[0] - p_s));
    let z3 = r_sw.transpose() * pl.normal;
    let theta1 = z3.y.atan2(z3.x);
    let theta2 = (-z3.z).clamp(-1.0, 1.0).acos();
    if theta2 < 15f64.to_radians() {
        return Err(CalibrationError::Geometry {
            step,
            why: format!(
                "the arm's abduction was {:.0}°; θ1 is undefined below about 15°",
                theta2.to_degrees()
            ),
        });
    }
    let s = need(rec, Movement::EulerUpperArmZero, 1)?;
    let ts1w = mean_pose(s, 1, step)?;
    let mut q = [0.0; JOINTS];
    q[0] = theta1;
    q[1] = theta2;
    let t3s = upper_arm(&q, g_b);
    let t_s13 = inverse(&t3s) * t_ws * ts1w;
    let m1 = SensorMount::from_transform(&t_s13).ok_or_else(|| CalibrationError::Geometry {
        step,
        why: "T_{s1,3} is degenerate".into(),
    })?;
    let sensor1 = SensorMount {
        r_m: r1,
        alpha_rad: alpha1,
        d_m: d_1,
        euler_zyz_rad: m1.euler_zyz_rad,
    };
    let check = (translation(&t_s13) - translation(&sensor1.transform())).norm();
    steps.push(StepReport {
        step,
        points: pts.len(),
        rms_m: pl.rms,
        lm: None,
        notes: vec![format!(
            "pose θ1 {:.1}°, θ2 {:.1}°; T_{{s1,3}} translation differs from (r1 cos α1, r1 sin α1, d1) by {:.1} mm",
            theta1.to_degrees(),
            theta2.to_degrees(),
            check * 1e3
        )],
    });

    // Step 6: Euler angles of sensor 2.
    let step = "6 sensor-2 Euler angles";
    let s = need(rec, Movement::EulerForearm, 10)?;
    let pts = positions(s, 2);
    let pl = plane_step(step, &pts)?.oriented(&(pts[0] - e));
    let z63 = t3s.fixed_view::<3, 3>(0, 0).transpose() * (r_sw.transpose() * pl.normal);
    q[3] = (-z63.z).atan2(z63.x);
    let s = need(rec, Movement::EulerForearmZero, 1)?;
    let ts2w = mean_pose(s, 2, step)?;
    let partial = ArmParams {
        upper_arm_m: l_b,
        forearm_m: l_av,
        sensor1,
        sensor2: SensorMount {
            r_m: r2,
            alpha_rad: alpha2,
            d_m: 0.0,
            euler_zyz_rad: [0.0; 3],
        },
    };
    let t6s = t3s * forearm_in_upper_arm(&q, &partial);
    let t_s26 = inverse(&t6s) * t_ws * ts2w;
    let m2 = SensorMount::from_transform(&t_s26).ok_or_else(|| CalibrationError::Geometry {
        step,
        why: "T_{s2,6} is degenerate".into(),
    })?;
    let params = ArmParams {
        sensor2: SensorMount {
            euler_zyz_rad: m2.euler_zyz_rad,
            ..partial.sensor2
        },
        ..partial
    };
    let check = (translation(&t_s26) - translation(&params.sensor2.transform())).norm();
    steps.push(StepReport {
        step,
        points: pts.len(),
        rms_m: pl.rms,
        lm: None,
        notes: vec![format!(
            "pose θ4 {:.1}°; T_{{s2,6}} translation differs from (r2 cos α2, r2 sin α2, 0) by {:.1} mm",
            q[3].to_degrees(),
            check * 1e3
        )],
    });
    let calibration = Calibration::new(params, &t_sw);
    if !calibration.is_valid() {
        return Err(CalibrationError::Geometry {
            step: "result",
            why: "a parameter is not finite".into(),
        });
    }
    Ok(FitResult { calibration, steps })
}

/// The analytic calibration (digest 000 §4.1). It assumes the transmitter is aligned with S and
/// offset only along x by `antenna_x_m` (`T_{S,W} = [I (X,0,0)]`, measured by hand), and static
/// readings with every joint at 0 ([`Movement::Rest`]) and with the arm extended
/// ([`Movement::Extended`]). Lengths by eqs 4.21–4.23 with the consistency band `K` of eq. 4.24
/// (the code's 10 mm); the sensor transforms are `T_{s,model} = T_{model,S}(0)⁻¹ T_{W,S}
/// T_{s,W}`, of which eqs 4.4–4.20 are the expansion (errata 4 and 5 do not arise). Returns the
/// calibration and the eq. 4.24 mismatch, m.
pub fn calibrate_analytic(
    rec: &CalibrationRecording,
    antenna_x_m: f64,
    tolerance_m: f64,
) -> Result<(Calibration, f64), CalibrationError> {
    let step = "analytic";
    if !antenna_x_m.is_finite() {
        return Err(CalibrationError::Geometry {
            step,
            why: "the antenna offset is not finite".into(),
        });
    }
    let rest = need(rec, Movement::Rest, 1)?;
    let ext = need(rec, Movement::Extended, 1)?;
    let s2_rest = mean_pose(rest, 2, step)?;
    let s2_ext = mean_pose(ext, 2, step)?;
    let z_ext = s2_ext[(2, 3)].abs();
    let (z0, y0) = (s2_rest[(2, 3)].abs(), s2_rest[(1, 3)].abs());
    let mismatch = z0 + y0 - z_ext;
    if mismatch.abs() > tolerance_m {
        return Err(CalibrationError::Geometry {
            step,
            why: format!(
                "|z(0)| + |y(0)| = {:.1} mm but |z(−90°)| = {:.1} mm (eq. 4.24, K = {:.0} mm): the poses were not held, or the transmitter is not aligned with the shoulder as the method assumes",
                (z0 + y0) * 1e3,
                z_ext * 1e3,
                tolerance_m * 1e3
            ),
        });
    }
    let (l_b, l_av) = (z0, y0);
    let t_sw = transform(&Matrix3::identity(), &Vector3::new(antenna_x_m, 0.0, 0.0));
    let t_ws = inverse(&t_sw);
    let dummy = SensorMount {
        r_m: 0.0,
        alpha_rad: 0.0,
        d_m: 0.0,
        euler_zyz_rad: [0.0; 3],
    };
    let mut params = ArmParams {
        upper_arm_m: l_b,
        forearm_m: l_av,
        sensor1: dummy,
        sensor2: dummy,
    };
    let f = arm::forward(&[0.0; JOINTS], &params);
    let geo = |why: &str| CalibrationError::Geometry {
        step,
        why: why.into(),
    };
    params.sensor1 =
        SensorMount::from_transform(&(inverse(&f.t3s) * t_ws * mean_pose(rest, 1, step)?))
            .ok_or_else(|| geo("T_{s1,3} is degenerate"))?;
    params.sensor2 = SensorMount::from_transform(&(inverse(&f.t6s) * t_ws * s2_rest))
        .ok_or_else(|| geo("T_{s2,6} is degenerate"))?;
    Ok((Calibration::new(params, &t_sw), mismatch))
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_abs_diff_eq;

    #[test]
    fn analytic_matches_the_printed_closed_forms() {
        // Digest 000 §4.1.1: with the antenna aligned, d1 = −(T34 + Gb), r1 sin a1 = T14 − X,
        // r1 cos a1 = T24, psi1 = arccos(−T33), xi1 = atan2(−T32, T31), phi1 = atan2(T13, T23).
        let p = ArmParams::phantom();
        let x = -0.455;
        let t_sw = transform(&Matrix3::identity(), &Vector3::new(x, 0.0, 0.0));
        let mut rec = CalibrationRecording::default();
        let [s1, s2] = arm::sensors(&[0.0; 5], &p, &t_sw);
        rec.push(Movement::Rest, PosePair { s1, s2 });
        let [e1, e2] = arm::sensors(
            &[0.0, 0.0, 0.0, -std::f64::consts::FRAC_PI_2, 0.0],
            &p,
            &t_sw,
        );
        rec.push(Movement::Extended, PosePair { s1: e1, s2: e2 });
        let (cal, mismatch) = calibrate_analytic(&rec, x, 0.010).unwrap();
        // With r2 = 25 mm lateral and d2 = 0 the lengths come out exact here.
        assert_abs_diff_eq!(cal.params.upper_arm_m, 0.290, epsilon = 1e-12);
        assert_abs_diff_eq!(cal.params.forearm_m, 0.260, epsilon = 1e-12);
        assert!(mismatch.abs() < 1e-12);
        let t = s1;
        let m = cal.params.sensor1;
        assert_abs_diff_eq!(m.d_m, -(t[(2, 3)] + GB_RATIO * 0.290), epsilon = 1e-12);
        assert_abs_diff_eq!(m.r_m * m.alpha_rad.sin(), t[(0, 3)] - x, epsilon = 1e-12);
        assert_abs_diff_eq!(m.r_m * m.alpha_rad.cos(), t[(1, 3)], epsilon = 1e-12);
        assert_abs_diff_eq!(m.euler_zyz_rad[1], (-t[(2, 2)]).acos(), epsilon = 1e-12);
        assert_abs_diff_eq!(
            m.euler_zyz_rad[2],
            (-t[(2, 1)]).atan2(t[(2, 0)]),
            epsilon = 1e-12
        );
        assert_abs_diff_eq!(
            m.euler_zyz_rad[0],
            t[(0, 2)].atan2(t[(1, 2)]),
            epsilon = 1e-12
        );
        // §4.1.2 with erratum 4: d2 = T_{s2,W}(2,4) − Lav; r2 = hypot(T14 − X, T34 + Lb).
        let m = cal.params.sensor2;
        assert_abs_diff_eq!(m.d_m, s2[(1, 3)] - 0.260, epsilon = 1e-12);
        assert_abs_diff_eq!(
            m.r_m,
            (s2[(0, 3)] - x).hypot(s2[(2, 3)] + 0.290),
            epsilon = 1e-12
        );
        assert_abs_diff_eq!(m.euler_zyz_rad[1], s2[(1, 2)].acos(), epsilon = 1e-12);
        // A pose not held (eq. 4.24) is refused.
        let mut bad = rec.clone();
        let [_, mut b2] = arm::sensors(&[0.0, 0.0, 0.0, -1.2, 0.0], &p, &t_sw);
        b2[(2, 3)] += 0.0;
        bad.samples
            .insert(Movement::Extended, vec![PosePair { s1: e1, s2: b2 }]);
        assert!(matches!(
            calibrate_analytic(&bad, x, 0.010),
            Err(CalibrationError::Geometry { .. })
        ));
    }

    #[test]
    fn missing_movements_are_named() {
        let rec = CalibrationRecording::default();
        let e = calibrate_fit(&rec, &FitOptions::default()).unwrap_err();
        assert_eq!(
            e,
            CalibrationError::Missing {
                movement: "shoulder_sphere",
                got: 0,
                need: 20
            }
        );
        assert!(e.to_string().contains("shoulder_sphere"));
        for m in Movement::ALL {
            assert_eq!(Movement::from_name(m.name()), Some(m));
        }
        assert_eq!(Movement::from_name("nope"), None);
    }
}
