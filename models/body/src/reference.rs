//! Reference trajectories of the outer loop (digest 003 §5.2).

use core::f64::consts::PI;
use serde::{Deserialize, Serialize};

/// `tan(0.49π)`, printed as 31.82052 in eqs 2.40 and 3.17.
pub const ARCTAN_SLOPE: f64 = 31.82052;

/// The thesis's transition primitive (eq. 2.40):
/// `ref(T) = ½x_i + ½x_f − (1/π)(x_i − x_f)·atan(a (t_i + t_f − 2T)/(t_i − t_f))`.
///
/// An unclamped arctan sigmoid centred at `(t_i + t_f)/2`: 1 % of the step is done at `t_i`,
/// 99 % at `t_f`. Value, first and second derivative are analytic.
///
/// ```
/// use exo_body::reference::Arctan;
/// let r = Arctan::new(0.907, 0.8, 0.0, 13.0).unwrap();
/// assert!((r.value(0.0) - (0.99 * 0.907 + 0.01 * 0.8)).abs() < 1e-5);
/// assert!((r.rate(6.5) + 0.1667).abs() < 1e-3); // digest 003 §6.4
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Arctan {
    x_i: f64,
    x_f: f64,
    t_i: f64,
    t_f: f64,
}

/// Why a reference primitive could not be built.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ReferenceError {
    /// A value or time is NaN or infinite.
    NonFinite,
    /// The transition ends before it starts (`t_f ≤ t_i`).
    EmptyWindow,
    /// A return leg starts before the first leg's window ends.
    ReturnOverlaps,
}

impl Arctan {
    /// A transition from `x_i` to `x_f` between `t_i` and `t_f` (s); `t_f > t_i`.
    pub fn new(x_i: f64, x_f: f64, t_i: f64, t_f: f64) -> Result<Self, ReferenceError> {
        if ![x_i, x_f, t_i, t_f].iter().all(|v| v.is_finite()) {
            return Err(ReferenceError::NonFinite);
        }
        if t_f <= t_i {
            return Err(ReferenceError::EmptyWindow);
        }
        Ok(Self { x_i, x_f, t_i, t_f })
    }

    /// A constant: the value `x` at all times.
    pub fn constant(x: f64) -> Self {
        Self {
            x_i: x,
            x_f: x,
            t_i: 0.0,
            t_f: 1.0,
        }
    }

    fn s(&self, t: f64) -> f64 {
        (self.t_i + self.t_f - 2.0 * t) / (self.t_i - self.t_f)
    }

    /// The reference at time `t` (s).
    pub fn value(&self, t: f64) -> f64 {
        0.5 * self.x_i + 0.5 * self.x_f
            - (self.x_i - self.x_f) / PI * (ARCTAN_SLOPE * self.s(t)).atan()
    }

    /// First derivative at `t`, unit/s.
    pub fn rate(&self, t: f64) -> f64 {
        let a = ARCTAN_SLOPE;
        let s = self.s(t);
        let d = self.t_i - self.t_f;
        2.0 * a / PI * (self.x_i - self.x_f) / (d * (1.0 + a * a * s * s))
    }

    /// Second derivative at `t`, unit/s².
    pub fn accel(&self, t: f64) -> f64 {
        let a = ARCTAN_SLOPE;
        let s = self.s(t);
        let d = self.t_i - self.t_f;
        let q = 1.0 + a * a * s * s;
        8.0 * a * a * a * (self.x_i - self.x_f) * s / (PI * d * d * q * q)
    }
}

/// Shape of a reference transition (digest 003 §5.2: "impulse, bell, step, etc."), named in
/// scenario files in snake case (`shape = "smooth"`); its discriminant is the wire code
/// (`TherapistSetting::shapes`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
#[repr(u8)]
pub enum Shape {
    /// The thesis's arctan sigmoid, eq. 2.40 (unclamped, long tails).
    #[default]
    Arctan = 0,
    /// A jump from `x_i` to `x_f` at `t_i` (rate and acceleration impulsive at the jump, reported
    /// as 0 elsewhere).
    Step = 1,
    /// A straight line from `x_i` at `t_i` to `x_f` at `t_f` (acceleration impulsive at both ends).
    Ramp = 2,
    /// A minimum-jerk quintic from `x_i` at `t_i` to `x_f` at `t_f`, at rest at both ends.
    Smooth = 3,
    /// A Gaussian bell from `x_i` out to `x_f` at `(t_i + t_f)/2` and back; 1 % of the excursion
    /// is left at `t_i` and `t_f`.
    Bell = 4,
}

impl Shape {
    /// The wire code.
    pub fn code(self) -> u8 {
        self as u8
    }

    /// The shape of a wire code, if it is one.
    pub fn from_code(c: u8) -> Option<Self> {
        [
            Self::Arctan,
            Self::Step,
            Self::Ramp,
            Self::Smooth,
            Self::Bell,
        ]
        .into_iter()
        .find(|s| s.code() == c)
    }
}

/// A reference transition of any [`Shape`], with analytic first and second derivatives.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Profile {
    shape: Shape,
    x_i: f64,
    x_f: f64,
    t_i: f64,
    t_f: f64,
    arctan: Arctan,
}

/// `√(ln 100)`: a Gaussian of width σ is at 1 % of its peak `√(ln 100)·σ` away from it.
const BELL_EDGE: f64 = 2.145_966_026_289_347;

impl Profile {
    /// A transition of `shape` from `x_i` to `x_f` between `t_i` and `t_f` (s); `t_f > t_i`.
    pub fn new(
        shape: Shape,
        x_i: f64,
        x_f: f64,
        t_i: f64,
        t_f: f64,
    ) -> Result<Self, ReferenceError> {
        let arctan = Arctan::new(x_i, x_f, t_i, t_f)?;
        Ok(Self {
            shape,
            x_i,
            x_f,
            t_i,
            t_f,
            arctan,
        })
    }

    /// The shape.
    pub fn shape(&self) -> Shape {
        self.shape
    }

    /// Whether the second derivative has impulses the analytic values leave out (a step or
    /// the corners of a ramp with a non-zero change): the reference ZMP is then unbounded.
    pub fn is_impulsive(&self) -> bool {
        matches!(self.shape, Shape::Step | Shape::Ramp) && self.x_i != self.x_f
    }

    fn tau(&self, t: f64) -> f64 {
        ((t - self.t_i) / (self.t_f - self.t_i)).clamp(0.0, 1.0)
    }

    fn bell_sigma(&self) -> f64 {
        (self.t_f - self.t_i) / (2.0 * BELL_EDGE)
    }

    /// Value at `t`.
    pub fn value(&self, t: f64) -> f64 {
        let d = self.x_f - self.x_i;
        match self.shape {
            Shape::Arctan => self.arctan.value(t),
            Shape::Step => {
                if t < self.t_i {
                    self.x_i
                } else {
                    self.x_f
                }
            }
            Shape::Ramp => self.x_i + d * self.tau(t),
            Shape::Smooth => {
                let u = self.tau(t);
                self.x_i + d * u * u * u * (10.0 - 15.0 * u + 6.0 * u * u)
            }
            Shape::Bell => {
                let z = (t - 0.5 * (self.t_i + self.t_f)) / self.bell_sigma();
                self.x_i + d * (-z * z).exp()
            }
        }
    }

    /// First derivative at `t`, unit/s.
    pub fn rate(&self, t: f64) -> f64 {
        let d = self.x_f - self.x_i;
        let span = self.t_f - self.t_i;
        let inside = t > self.t_i && t < self.t_f;
        match self.shape {
            Shape::Arctan => self.arctan.rate(t),
            Shape::Step => 0.0,
            Shape::Ramp => {
                if inside {
                    d / span
                } else {
                    0.0
                }
            }
            Shape::Smooth => {
                let u = self.tau(t);
                d / span * 30.0 * u * u * (1.0 - u) * (1.0 - u)
            }
            Shape::Bell => {
                let sg = self.bell_sigma();
                let z = (t - 0.5 * (self.t_i + self.t_f)) / sg;
                d * (-2.0 * z / sg) * (-z * z).exp()
            }
        }
    }

    /// Second derivative at `t`, unit/s² (impulses of steps and ramp corners left out).
    pub fn accel(&self, t: f64) -> f64 {
        let d = self.x_f - self.x_i;
        let span = self.t_f - self.t_i;
        match self.shape {
            Shape::Arctan => self.arctan.accel(t),
            Shape::Step | Shape::Ramp => 0.0,
            Shape::Smooth => {
                let u = self.tau(t);
                d / (span * span) * 60.0 * u * (1.0 - u) * (1.0 - 2.0 * u)
            }
            Shape::Bell => {
                let sg = self.bell_sigma();
                let z = (t - 0.5 * (self.t_i + self.t_f)) / sg;
                d * (4.0 * z * z - 2.0) / (sg * sg) * (-z * z).exp()
            }
        }
    }
}

/// A transition and an optional return leg: out from `x_i` to `x_f` as the first [`Profile`],
/// then back to `x_i` in a second window with the same shape (a second excursion for a bell).
/// The legs add: `value(t) = go(t) + back(t) − back(−∞)`, so derivatives add too. This is how
/// a stand-to-sit-to-stand cycle is written: COG_z down and back up, the trunk's flexion bell
/// in each transition.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Trajectory {
    go: Profile,
    back: Option<Profile>,
}

impl Trajectory {
    /// One leg only.
    pub fn one_way(go: Profile) -> Self {
        Self { go, back: None }
    }

    /// `go` then back between `t_i` and `t_f` (s). The return must start after `go`'s window
    /// ends (`t_i ≥ go.t_f`) and have `t_f > t_i`.
    pub fn round_trip(go: Profile, t_i: f64, t_f: f64) -> Result<Self, ReferenceError> {
        if !(t_i.is_finite() && t_f.is_finite()) {
            return Err(ReferenceError::NonFinite);
        }
        if t_i < go.t_f {
            return Err(ReferenceError::ReturnOverlaps);
        }
        let (a, b) = match go.shape {
            Shape::Bell => (go.x_i, go.x_f),
            _ => (go.x_f, go.x_i),
        };
        let back = Profile::new(go.shape, a, b, t_i, t_f)?;
        Ok(Self {
            go,
            back: Some(back),
        })
    }

    /// The first leg.
    pub fn go(&self) -> &Profile {
        &self.go
    }

    /// Whether either leg is impulsive ([`Profile::is_impulsive`]).
    pub fn is_impulsive(&self) -> bool {
        self.go.is_impulsive() || self.back.is_some_and(|b| b.is_impulsive())
    }

    /// Value at `t`.
    pub fn value(&self, t: f64) -> f64 {
        self.go.value(t) + self.back.map_or(0.0, |b| b.value(t) - b.x_i)
    }

    /// First derivative at `t`.
    pub fn rate(&self, t: f64) -> f64 {
        self.go.rate(t) + self.back.map_or(0.0, |b| b.rate(t))
    }

    /// Second derivative at `t`.
    pub fn accel(&self, t: f64) -> f64 {
        self.go.accel(t) + self.back.map_or(0.0, |b| b.accel(t))
    }
}

/// One reference transition from `from` to `to` between `start_s` and `end_s`, by default the
/// arctan primitive of eq. 2.40. `from == to` is a constant.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Transition {
    /// Start value (m for COG, rad for angles).
    pub from: f64,
    /// End value.
    pub to: f64,
    /// Nominal start of the transition, s of exercise time.
    pub start_s: f64,
    /// Nominal end of the transition, s of exercise time.
    pub end_s: f64,
    /// Shape (default arctan).
    #[serde(default, skip_serializing_if = "is_arctan")]
    pub shape: Shape,
    /// Start of the return leg back to `from` (same shape; for a bell, a second excursion),
    /// s of exercise time; with `back_end_s`, or neither.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub back_start_s: Option<f64>,
    /// End of the return leg, s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub back_end_s: Option<f64>,
}

fn is_arctan(s: &Shape) -> bool {
    *s == Shape::Arctan
}

impl Transition {
    /// A constant reference.
    pub const fn constant(x: f64) -> Self {
        Self {
            from: x,
            to: x,
            start_s: 0.0,
            end_s: 1.0,
            shape: Shape::Arctan,
            back_start_s: None,
            back_end_s: None,
        }
    }

    /// An arctan transition (eq. 2.40).
    pub const fn arctan(from: f64, to: f64, start_s: f64, end_s: f64) -> Self {
        Self {
            from,
            to,
            start_s,
            end_s,
            shape: Shape::Arctan,
            back_start_s: None,
            back_end_s: None,
        }
    }

    /// The trajectory, or `None` when the window or the return leg is invalid.
    pub fn trajectory(&self) -> Option<Trajectory> {
        let go = Profile::new(self.shape, self.from, self.to, self.start_s, self.end_s).ok()?;
        match (self.back_start_s, self.back_end_s) {
            (None, None) => Some(Trajectory::one_way(go)),
            (Some(a), Some(b)) => Trajectory::round_trip(go, a, b).ok(),
            _ => None,
        }
    }
}

/// A motion per joint of the lower limb (ankle, knee, hip; angles in rad, times in s): what the
/// simulated patient intends (plant) and what the cartesian stage imposes as `θ̇_p`.
#[derive(Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct PatientMotion {
    /// Ankle.
    pub ankle: Option<Transition>,
    /// Knee.
    pub knee: Option<Transition>,
    /// Hip.
    pub hip: Option<Transition>,
}

impl PatientMotion {
    /// Per joint (ankle, knee, hip), the motion if any.
    pub fn joints(&self) -> [Option<Transition>; 3] {
        [self.ankle, self.knee, self.hip]
    }
}

/// ZMP reference from the linear inverted pendulum (eqs 2.5, 2.6):
/// `ref_ZMP = ref_COG − (COG_z/g)·ref_COG_ddot`.
pub fn lipm_zmp(cog: f64, cog_accel: f64, cog_height: f64) -> f64 {
    cog - cog_height / exo_types::G * cog_accel
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn a_round_trip_comes_back_and_its_derivatives_add() {
        let h = 1e-5;
        for shape in [Shape::Arctan, Shape::Smooth, Shape::Bell] {
            let go = Profile::new(shape, 0.9, 0.7, 1.0, 4.0).unwrap();
            let tr = Trajectory::round_trip(go, 7.0, 10.0).unwrap();
            // Out, held, back: exact for the quintic, 1 % tails for the arctan and bell.
            let tol = if shape == Shape::Smooth {
                1e-12
            } else {
                0.011 * 0.2
            };
            assert_relative_eq!(tr.value(0.0), 0.9, epsilon = tol);
            let held = if shape == Shape::Bell { 0.9 } else { 0.7 };
            assert_relative_eq!(tr.value(5.5), held, epsilon = tol);
            assert_relative_eq!(tr.value(11.0), 0.9, epsilon = tol);
            if shape == Shape::Bell {
                // A second excursion, as deep as the first.
                assert_relative_eq!(tr.value(8.5), 0.7, epsilon = 1e-3);
            }
            for &t in &[0.5, 2.5, 3.9, 6.0, 7.2, 8.5, 9.9] {
                let fd = (tr.value(t + h) - tr.value(t - h)) / (2.0 * h);
                assert_relative_eq!(tr.rate(t), fd, epsilon = 1e-6, max_relative = 1e-6);
                let fd2 = (tr.rate(t + h) - tr.rate(t - h)) / (2.0 * h);
                assert_relative_eq!(tr.accel(t), fd2, epsilon = 1e-5, max_relative = 1e-5);
            }
        }
        let go = Profile::new(Shape::Smooth, 0.9, 0.7, 1.0, 4.0).unwrap();
        assert_eq!(
            Trajectory::round_trip(go, 3.0, 6.0),
            Err(ReferenceError::ReturnOverlaps)
        );
        assert_eq!(
            Trajectory::round_trip(go, 6.0, 6.0),
            Err(ReferenceError::EmptyWindow)
        );
        assert_eq!(
            Trajectory::round_trip(go, f64::NAN, 6.0),
            Err(ReferenceError::NonFinite)
        );
        assert_eq!(Trajectory::one_way(go).value(9.0), 0.7);
    }

    #[test]
    fn wire_codes_round_trip_and_unknown_codes_are_refused() {
        for (c, sh) in [
            (0, Shape::Arctan),
            (1, Shape::Step),
            (2, Shape::Ramp),
            (3, Shape::Smooth),
            (4, Shape::Bell),
        ] {
            assert_eq!(sh.code(), c);
            assert_eq!(Shape::from_code(c), Some(sh));
        }
        assert_eq!(Shape::from_code(5), None);
    }

    #[test]
    fn derivatives_match_finite_differences() {
        let r = Arctan::new(0.0, 0.15, 3.0, 12.0).unwrap();
        let h = 1e-5;
        for &t in &[0.0, 3.0, 7.0, 7.4, 7.5, 7.6, 9.0, 14.0] {
            let fd = (r.value(t + h) - r.value(t - h)) / (2.0 * h);
            assert_relative_eq!(r.rate(t), fd, epsilon = 1e-6, max_relative = 1e-6);
            let fd2 = (r.rate(t + h) - r.rate(t - h)) / (2.0 * h);
            assert_relative_eq!(r.accel(t), fd2, epsilon = 1e-5, max_relative = 1e-5);
        }
    }

    #[test]
    fn peaks_match_the_digest_table() {
        // Digest 003 §6.4: stand-to-sit COG_z 0.907→0.8 over 0–13 s.
        let r = Arctan::new(0.907, 0.8, 0.0, 13.0).unwrap();
        assert_relative_eq!(r.rate(6.5), -0.1667, epsilon = 2e-4);
        let a = ARCTAN_SLOPE;
        let s_peak = 1.0 / (3f64.sqrt() * a);
        let t_peak = 6.5 + s_peak * 13.0 / 2.0;
        assert_relative_eq!(r.accel(t_peak).abs(), 0.530, epsilon = 2e-3);
        // A2 COG_x 0→0.15 over 3–12 s: ZMP deviation 0.143 m at COG_z 0.907.
        let r = Arctan::new(0.0, 0.15, 3.0, 12.0).unwrap();
        let t_peak = 7.5 - s_peak * 9.0 / 2.0;
        let dev = (lipm_zmp(0.0, r.accel(t_peak), 0.907)).abs();
        assert_relative_eq!(dev, 0.143, epsilon = 2e-3);
    }

    #[test]
    fn endpoints_are_one_percent_short_and_the_midpoint_is_halfway() {
        let r = Arctan::new(1.0, 3.0, 2.0, 6.0).unwrap();
        assert_relative_eq!(r.value(2.0), 0.99 * 1.0 + 0.01 * 3.0, epsilon = 1e-5);
        assert_relative_eq!(r.value(6.0), 0.01 * 1.0 + 0.99 * 3.0, epsilon = 1e-5);
        assert_relative_eq!(r.value(4.0), 2.0, epsilon = 1e-12);
    }

    #[test]
    fn every_shape_has_consistent_derivatives_and_endpoints() {
        let h = 1e-5;
        for shape in [
            Shape::Arctan,
            Shape::Ramp,
            Shape::Smooth,
            Shape::Bell,
            Shape::Step,
        ] {
            let p = Profile::new(shape, 0.2, 0.5, 2.0, 6.0).unwrap();
            for &t in &[0.5, 2.7, 3.9, 4.0, 4.3, 5.5, 8.0] {
                let fd = (p.value(t + h) - p.value(t - h)) / (2.0 * h);
                assert_relative_eq!(p.rate(t), fd, epsilon = 1e-6, max_relative = 1e-6);
                let fd2 = (p.rate(t + h) - p.rate(t - h)) / (2.0 * h);
                assert_relative_eq!(p.accel(t), fd2, epsilon = 1e-5, max_relative = 1e-5);
            }
        }
        let at = |shape, t| Profile::new(shape, 0.2, 0.5, 2.0, 6.0).unwrap().value(t);
        // Ramp and minimum-jerk: exactly at the ends and halfway at the midpoint.
        for shape in [Shape::Ramp, Shape::Smooth] {
            assert_relative_eq!(at(shape, 2.0), 0.2, epsilon = 1e-15);
            assert_relative_eq!(at(shape, 6.0), 0.5, epsilon = 1e-15);
            assert_relative_eq!(at(shape, 4.0), 0.35, epsilon = 1e-15);
        }
        // Minimum-jerk peak rate 15/8 · Δ/T (closed form) at the midpoint.
        let p = Profile::new(Shape::Smooth, 0.2, 0.5, 2.0, 6.0).unwrap();
        assert_relative_eq!(p.rate(4.0), 15.0 / 8.0 * 0.3 / 4.0, epsilon = 1e-12);
        // Bell: out to x_f at the middle, 1 % of the excursion left at the window's edges.
        assert_relative_eq!(at(Shape::Bell, 4.0), 0.5, epsilon = 1e-15);
        assert_relative_eq!(at(Shape::Bell, 2.0), 0.2 + 0.01 * 0.3, epsilon = 1e-12);
        assert_relative_eq!(at(Shape::Bell, 6.0), 0.2 + 0.01 * 0.3, epsilon = 1e-12);
        // Step: the jump at t_i.
        assert_eq!((at(Shape::Step, 1.999), at(Shape::Step, 2.0)), (0.2, 0.5));
        assert!(
            Profile::new(Shape::Step, 0.2, 0.5, 2.0, 6.0)
                .unwrap()
                .is_impulsive()
        );
        assert!(
            !Profile::new(Shape::Smooth, 0.2, 0.5, 2.0, 6.0)
                .unwrap()
                .is_impulsive()
        );
        assert!(
            !Profile::new(Shape::Ramp, 0.2, 0.2, 2.0, 6.0)
                .unwrap()
                .is_impulsive()
        );
    }

    #[test]
    fn bad_windows_are_refused() {
        assert_eq!(
            Arctan::new(0.0, 1.0, 2.0, 2.0),
            Err(ReferenceError::EmptyWindow)
        );
        assert_eq!(
            Arctan::new(f64::NAN, 1.0, 0.0, 2.0),
            Err(ReferenceError::NonFinite)
        );
        let c = Arctan::constant(0.3);
        assert_eq!((c.value(5.0), c.rate(5.0), c.accel(5.0)), (0.3, 0.0, 0.0));
    }
}
