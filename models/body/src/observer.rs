//! COG–ZMP state observer (digest 003 §5.3): the kinematic COG fused with the load-cell centre
//! of pressure, with a bias state, one plane at a time.
//!
//! The thesis cites the extended system of Menga & Ghirardi (its ref. \[13\]) but prints neither
//! its equations nor its gains, so this is our design (\[X\] in the digest), written down here.
//!
//! **State** `x = [c, ċ, c̈, δ]` in one horizontal direction of the world frame (m, m/s, m/s², m):
//! the COG's ground projection, its velocity and acceleration, and the bias δ between the ZMP
//! the kinematic model predicts and the one the feet measure (mass-distribution error, the
//! segments' rotational inertia and vertical acceleration the pendulum leaves out).
//!
//! **Process**: COG jerk as white noise of spectral density `q_jerk` (m²/s⁵), bias a random walk
//! of density `q_bias` (m²/s). Discretised exactly for the step `dt`.
//!
//! **Measurements**, each taken when it is there (sequential scalar updates, so a stale CoP
//! simply skips its row):
//! - `c_kin = c` (forward kinematics, noise `sigma_cog_m`);
//! - `ċ_kin = ċ` (Jacobian × joint rates, noise `sigma_cog_vel_mps`);
//! - `p_CoP = c − c̈/ω_n² + δ` (the cart-table ZMP, eq. 2.7, plus the bias; noise `sigma_cop_m`),
//!   with `ω_n² = g/c_z` (eq. 2.8) evaluated at the current COG height.
//!
//! **Outputs** as eqs 2.13–2.15 use them: `ĉ`, `ĉ̇`, `p̂ = ĉ − ĉ̈/ω_n²` and `δ̂`; the controller
//! forms `e_c = c_d − ĉ − δ̂` and `e_p = p_d − p̂ − δ̂`.
//!
//! **Why the defaults**: the CoP contains the COG acceleration, which the outer loop itself
//! commands one sample earlier; fed back raw with the thesis's ZMP gains (0.1–0.7) the loop
//! chatters at the sample rate. With `sigma_cop_m` = 5 mm and `q_jerk` = 0.5 m²/s⁵ the
//! acceleration estimate has a bandwidth of a few hertz, under the 8 Hz where the loop
//! misbehaved, while the bias (time constant of seconds) absorbs slow model error. The filter is
//! a Kalman filter on an observable model (with `c` and `ċ` measured, `c̈` and `δ` are
//! distinguished through the dynamics), so it is stable for every COG height; a test checks the
//! spectral radius of the error dynamics over the heights the exercises use.

use exo_types::G;
use nalgebra::{Matrix4, RowVector4, Vector4};

/// Observer tuning (noise densities and standard deviations, SI).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ObserverTuning {
    /// COG jerk spectral density, m²/s⁵.
    pub q_jerk: f64,
    /// Bias random-walk density, m²/s.
    pub q_bias: f64,
    /// Kinematic COG noise, m.
    pub sigma_cog_m: f64,
    /// Kinematic COG velocity noise, m/s.
    pub sigma_cog_vel_mps: f64,
    /// Centre-of-pressure noise, m.
    pub sigma_cop_m: f64,
}

impl Default for ObserverTuning {
    fn default() -> Self {
        Self {
            q_jerk: 0.005,
            q_bias: 1e-7,
            sigma_cog_m: 5e-4,
            sigma_cog_vel_mps: 1e-3,
            sigma_cop_m: 5e-3,
        }
    }
}

impl ObserverTuning {
    /// Whether every value is finite and positive.
    pub fn is_valid(&self) -> bool {
        [
            self.q_jerk,
            self.q_bias,
            self.sigma_cog_m,
            self.sigma_cog_vel_mps,
            self.sigma_cop_m,
        ]
        .iter()
        .all(|v| v.is_finite() && *v > 0.0)
    }
}

/// The observer's estimate in one plane.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Estimate {
    /// COG ground projection ĉ, m.
    pub cog: f64,
    /// COG velocity ĉ̇, m/s.
    pub cog_vel: f64,
    /// COG acceleration ĉ̈, m/s².
    pub cog_acc: f64,
    /// Model ZMP `p̂ = ĉ − ĉ̈/ω_n²`, m.
    pub zmp: f64,
    /// Bias δ̂, m.
    pub bias: f64,
}

impl Estimate {
    /// The ZMP the feet should measure, `p̂ + δ̂`, m.
    pub fn zmp_corrected(&self) -> f64 {
        self.zmp + self.bias
    }

    /// The COG corrected by the bias, `ĉ + δ̂`, m (what eq. 2.13 compares with the reference).
    pub fn cog_corrected(&self) -> f64 {
        self.cog + self.bias
    }
}

/// One plane's COG–ZMP Kalman observer.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CogZmpObserver {
    tuning: ObserverTuning,
    x: Vector4<f64>,
    p: Matrix4<f64>,
    initialised: bool,
}

fn transition(dt: f64) -> Matrix4<f64> {
    Matrix4::new(
        1.0,
        dt,
        0.5 * dt * dt,
        0.0,
        0.0,
        1.0,
        dt,
        0.0,
        0.0,
        0.0,
        1.0,
        0.0,
        0.0,
        0.0,
        0.0,
        1.0,
    )
}

fn process_noise(t: &ObserverTuning, dt: f64) -> Matrix4<f64> {
    let (d2, d3) = (dt * dt, dt * dt * dt);
    let (d4, d5) = (d3 * dt, d3 * d2);
    let q = t.q_jerk;
    Matrix4::new(
        q * d5 / 20.0,
        q * d4 / 8.0,
        q * d3 / 6.0,
        0.0,
        q * d4 / 8.0,
        q * d3 / 3.0,
        q * d2 / 2.0,
        0.0,
        q * d3 / 6.0,
        q * d2 / 2.0,
        q * dt,
        0.0,
        0.0,
        0.0,
        0.0,
        t.q_bias * dt,
    )
}

/// `ω_n² = g/c_z`, eq. 2.8.
pub fn omega_n_sq(cog_height_m: f64) -> f64 {
    G / cog_height_m
}

impl CogZmpObserver {
    /// A fresh observer; the first measurement initialises it.
    pub fn new(tuning: ObserverTuning) -> Self {
        Self {
            tuning,
            x: Vector4::zeros(),
            p: Matrix4::identity(),
            initialised: false,
        }
    }

    /// Whether a measurement has initialised the state.
    pub fn is_initialised(&self) -> bool {
        self.initialised
    }

    /// The current estimate at COG height `cog_height_m`.
    pub fn estimate(&self, cog_height_m: f64) -> Estimate {
        let w2 = omega_n_sq(cog_height_m);
        Estimate {
            cog: self.x[0],
            cog_vel: self.x[1],
            cog_acc: self.x[2],
            zmp: self.x[0] - self.x[2] / w2,
            bias: self.x[3],
        }
    }

    fn update(&mut self, h: RowVector4<f64>, y: f64, r: f64) {
        let ph = self.p * h.transpose();
        let s = (h * ph)[0] + r;
        if !(s.is_finite() && s > 0.0) {
            return;
        }
        let k = ph / s;
        let innovation = y - (h * self.x)[0];
        self.x += k * innovation;
        // Joseph form keeps P symmetric and positive definite.
        let ikh = Matrix4::identity() - k * h;
        self.p = ikh * self.p * ikh.transpose() + k * k.transpose() * r;
    }

    /// One step of `dt` seconds: predict, then fuse the kinematic COG and velocity and, when
    /// fresh, the centre of pressure. Returns the estimate, or `None` (state unchanged) when an
    /// input is non-finite or the height or step is not positive.
    pub fn step(
        &mut self,
        dt: f64,
        cog_height_m: f64,
        cog_kin_m: f64,
        cog_vel_kin_mps: f64,
        cop_m: Option<f64>,
    ) -> Option<Estimate> {
        let finite = dt.is_finite()
            && cog_height_m.is_finite()
            && cog_kin_m.is_finite()
            && cog_vel_kin_mps.is_finite()
            && cop_m.is_none_or(f64::is_finite);
        if !(finite && cog_height_m > 0.0 && dt >= 0.0) {
            return None;
        }
        let w2 = omega_n_sq(cog_height_m);
        if !self.initialised {
            // Start at rest on the kinematics, the bias taken from the first CoP.
            let bias = cop_m.map_or(0.0, |p| p - cog_kin_m);
            self.x = Vector4::new(cog_kin_m, cog_vel_kin_mps, 0.0, bias);
            let t = &self.tuning;
            self.p = Matrix4::from_diagonal(&Vector4::new(
                t.sigma_cog_m.powi(2),
                t.sigma_cog_vel_mps.powi(2),
                1.0,
                t.sigma_cop_m.powi(2) + 1e-4,
            ));
            self.initialised = true;
            return Some(self.estimate(cog_height_m));
        }
        if dt > 0.0 {
            let f = transition(dt);
            self.x = f * self.x;
            self.p = f * self.p * f.transpose() + process_noise(&self.tuning, dt);
        }
        let t = self.tuning;
        self.update(
            RowVector4::new(1.0, 0.0, 0.0, 0.0),
            cog_kin_m,
            t.sigma_cog_m.powi(2),
        );
        self.update(
            RowVector4::new(0.0, 1.0, 0.0, 0.0),
            cog_vel_kin_mps,
            t.sigma_cog_vel_mps.powi(2),
        );
        if let Some(p) = cop_m {
            self.update(
                RowVector4::new(1.0, 0.0, -1.0 / w2, 1.0),
                p,
                t.sigma_cop_m.powi(2),
            );
        }
        Some(self.estimate(cog_height_m))
    }

    /// The error dynamics `(I − K H) F` of the converged filter at a fixed height and step,
    /// found by iterating the Riccati recursion (for tests and the design note).
    pub fn steady_state_error_matrix(
        tuning: ObserverTuning,
        dt: f64,
        cog_height_m: f64,
    ) -> Matrix4<f64> {
        let w2 = omega_n_sq(cog_height_m);
        let f = transition(dt);
        let q = process_noise(&tuning, dt);
        let rows = [
            (
                RowVector4::new(1.0, 0.0, 0.0, 0.0),
                tuning.sigma_cog_m.powi(2),
            ),
            (
                RowVector4::new(0.0, 1.0, 0.0, 0.0),
                tuning.sigma_cog_vel_mps.powi(2),
            ),
            (
                RowVector4::new(1.0, 0.0, -1.0 / w2, 1.0),
                tuning.sigma_cop_m.powi(2),
            ),
        ];
        let mut p = Matrix4::identity();
        let mut m = Matrix4::identity();
        for _ in 0..20_000 {
            p = f * p * f.transpose() + q;
            m = Matrix4::identity();
            for (h, r) in rows {
                let ph = p * h.transpose();
                let k = ph / ((h * ph)[0] + r);
                let ikh = Matrix4::identity() - k * h;
                p = ikh * p * ikh.transpose() + k * k.transpose() * r;
                m = ikh * m;
            }
        }
        m * f
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 1.0 / 120.0;

    /// A deterministic pseudo-random sequence in [−1, 1] (for test noise).
    fn noise(i: u64, salt: u64) -> f64 {
        let mut z = i.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ salt;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    }

    #[test]
    fn at_rest_the_bias_is_the_cop_minus_the_cog() {
        let mut o = CogZmpObserver::new(ObserverTuning::default());
        let mut e = Estimate::default();
        for _ in 0..1200 {
            e = o.step(DT, 0.9, 0.02, 0.0, Some(0.05)).unwrap();
        }
        assert!((e.cog - 0.02).abs() < 1e-4, "{e:?}");
        assert!((e.bias - 0.03).abs() < 1e-3, "{e:?}");
        assert!(e.cog_acc.abs() < 1e-2, "{e:?}");
        assert!((e.zmp_corrected() - 0.05).abs() < 1e-3, "{e:?}");
    }

    #[test]
    fn a_swaying_cog_gives_the_cart_table_zmp_and_the_constant_bias() {
        // c = A sin ωt: the true ZMP is c + (A ω²/ω_n²) sin ωt (eq. 2.7) plus the bias; the CoP
        // carries 5 mm of noise. After convergence the estimate follows the closed form.
        let (a, w, cz, bias) = (0.03, 2.0 * std::f64::consts::PI * 0.5, 0.85, -0.012);
        let w2 = omega_n_sq(cz);
        let mut o = CogZmpObserver::new(ObserverTuning::default());
        let (mut worst_zmp, mut worst_acc, mut worst_bias) = (0.0f64, 0.0f64, 0.0f64);
        for i in 0..2400u64 {
            let t = i as f64 * DT;
            let c = a * (w * t).sin();
            let v = a * w * (w * t).cos();
            let acc = -a * w * w * (w * t).sin();
            let zmp = c - acc / w2;
            let cop = zmp + bias + 0.005 * 3f64.sqrt() * noise(i, 7);
            let e = o.step(DT, cz, c, v, Some(cop)).unwrap();
            if t > 10.0 {
                worst_zmp = worst_zmp.max((e.zmp_corrected() - (zmp + bias)).abs());
                worst_acc = worst_acc.max((e.cog_acc - acc).abs());
                worst_bias = worst_bias.max((e.bias - bias).abs());
            }
        }
        // Amplitudes: ZMP swing 0.044 m, acceleration 0.30 m/s².
        assert!(worst_zmp < 0.006, "ZMP error {worst_zmp}");
        assert!(worst_acc < 0.06, "acceleration error {worst_acc}");
        assert!(worst_bias < 0.004, "bias error {worst_bias}");
    }

    #[test]
    fn the_estimate_is_smoother_than_the_cop() {
        // A still COG and a CoP of pure noise: the ZMP estimate's spread is a fraction of it.
        let mut o = CogZmpObserver::new(ObserverTuning::default());
        let (mut ss_in, mut ss_out, mut n) = (0.0, 0.0, 0.0);
        for i in 0..6000u64 {
            let cop = 0.01 * noise(i, 3);
            let e = o.step(DT, 0.9, 0.0, 0.0, Some(cop)).unwrap();
            if i > 1200 {
                ss_in += cop * cop;
                ss_out += (e.zmp_corrected() - 0.0).powi(2);
                n += 1.0;
            }
        }
        let (rin, rout) = ((ss_in / n).sqrt(), (ss_out / n).sqrt());
        assert!(rout < 0.5 * rin, "in {rin} out {rout}");
    }

    #[test]
    fn error_dynamics_are_stable_at_every_exercise_height() {
        for cz in [0.45, 0.6, 0.8, 0.907, 1.1] {
            let m = CogZmpObserver::steady_state_error_matrix(ObserverTuning::default(), DT, cz);
            let eig = m.complex_eigenvalues();
            let rho = eig.iter().map(|z| z.norm()).fold(0.0, f64::max);
            assert!(rho < 1.0, "height {cz}: spectral radius {rho}");
        }
    }

    #[test]
    fn a_missing_cop_holds_the_bias_and_bad_inputs_are_refused() {
        let mut o = CogZmpObserver::new(ObserverTuning::default());
        for _ in 0..600 {
            o.step(DT, 0.9, 0.0, 0.0, Some(0.02)).unwrap();
        }
        let before = o.estimate(0.9).bias;
        for _ in 0..120 {
            o.step(DT, 0.9, 0.0, 0.0, None).unwrap();
        }
        assert!((o.estimate(0.9).bias - before).abs() < 1e-9);
        let snapshot = o;
        assert!(o.step(DT, 0.9, f64::NAN, 0.0, None).is_none());
        assert!(o.step(DT, 0.0, 0.0, 0.0, None).is_none());
        assert!(o.step(DT, 0.9, 0.0, 0.0, Some(f64::INFINITY)).is_none());
        assert_eq!(o, snapshot);
    }
}
