//! The Madgwick 2010 gradient-descent orientation filter, IMU and MARG forms (digest 004 §7.2).
//!
//! `q̇ = ½ q ⊗ (0, ω − b) − β ∇f/‖∇f‖`, `q ← (q + q̇ Δt)/‖·‖`, with `f, J` of eqs 16e/17e
//! (gravity) and 23e (magnetic field, `b = [√(hx²+hy²), 0, hz]` from `h = q ⊗ m ⊗ q*`), and the
//! gyro-bias drift compensation of eqs 37e–40e with gain ζ (0 disables it). Exact square roots.
//! The quaternion maps sensor to earth coordinates (earth z up), as in [`crate::attitude`].
//! A zero or non-finite accelerometer (or magnetometer) skips that correction and says so.

use nalgebra::{Quaternion, SMatrix, SVector, UnitQuaternion, Vector3};

/// What one update did.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Update {
    /// Gyro integration corrected by the gradient.
    Corrected,
    /// The accelerometer was zero or non-finite: gyro only.
    AccelSkipped,
    /// MARG: the magnetometer was zero or non-finite: the IMU form was used.
    MagSkipped,
    /// `dt` was non-positive, non-finite or longer than `max_dt`, or the gyro non-finite:
    /// nothing changed.
    Rejected,
}

/// The filter.
#[derive(Clone, Debug)]
pub struct Madgwick {
    q: UnitQuaternion<f64>,
    beta: f64,
    zeta: f64,
    bias: Vector3<f64>,
    max_dt: f64,
    skipped: u64,
}

fn finite_nonzero(v: &Vector3<f64>) -> Option<Vector3<f64>> {
    let n = v.norm();
    (n.is_finite() && n > 0.0).then(|| v / n)
}

impl Madgwick {
    /// A filter with gain `beta` (rad/s), bias gain `zeta` (rad/s², 0 = off), starting at the
    /// identity orientation; updates with `dt > max_dt` are rejected.
    pub fn new(beta: f64, zeta: f64, max_dt: f64) -> Self {
        Self {
            q: UnitQuaternion::identity(),
            beta,
            zeta,
            bias: Vector3::zeros(),
            max_dt,
            skipped: 0,
        }
    }

    /// Starts from a known orientation.
    pub fn with_orientation(mut self, q: UnitQuaternion<f64>) -> Self {
        self.q = q;
        self
    }

    /// The orientation estimate (sensor → earth).
    pub fn orientation(&self) -> &UnitQuaternion<f64> {
        &self.q
    }

    /// The estimated gyro bias, rad/s.
    pub fn bias(&self) -> &Vector3<f64> {
        &self.bias
    }

    /// Corrections skipped so far (zero or non-finite accelerometer or magnetometer).
    pub fn skipped(&self) -> u64 {
        self.skipped
    }

    /// Initialises the tilt from one accelerometer sample (heading 0); false if it is unusable.
    pub fn init_from_accel(&mut self, accel: &Vector3<f64>) -> bool {
        let Some(a) = finite_nonzero(accel) else {
            return false;
        };
        // The rotation taking the sensor's measured "up" to earth z: q maps sensor → earth.
        self.q = UnitQuaternion::rotation_between(&a, &Vector3::z()).unwrap_or_else(|| {
            // a points exactly down: turn half a revolution about x.
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), core::f64::consts::PI)
        });
        true
    }

    /// Initialises the full orientation from one accelerometer and one magnetometer sample
    /// (earth z up, x along the horizontal magnetic field: x magnetic north, y west); false if
    /// either is unusable or they are parallel.
    pub fn init_from_accel_mag(&mut self, accel: &Vector3<f64>, mag: &Vector3<f64>) -> bool {
        let (Some(up), Some(m)) = (finite_nonzero(accel), finite_nonzero(mag)) else {
            return false;
        };
        let horizontal = m - up * m.dot(&up);
        if horizontal.norm() < 1e-6 {
            return false;
        }
        let north = horizontal.normalize();
        let west = up.cross(&north);
        // Rows: the earth axes in sensor coordinates, so the matrix maps sensor → earth.
        let r =
            nalgebra::Matrix3::from_rows(&[north.transpose(), west.transpose(), up.transpose()]);
        self.q =
            UnitQuaternion::from_rotation_matrix(&nalgebra::Rotation3::from_matrix_unchecked(r));
        true
    }

    fn gradient_gravity(
        q: &Quaternion<f64>,
        a: &Vector3<f64>,
    ) -> (SVector<f64, 3>, SMatrix<f64, 3, 4>) {
        let (w, x, y, z) = (q.w, q.i, q.j, q.k);
        let f = SVector::<f64, 3>::new(
            2.0 * (x * z - w * y) - a.x,
            2.0 * (w * x + y * z) - a.y,
            2.0 * (0.5 - x * x - y * y) - a.z,
        );
        let j = SMatrix::<f64, 3, 4>::new(
            -2.0 * y,
            2.0 * z,
            -2.0 * w,
            2.0 * x,
            2.0 * x,
            2.0 * w,
            2.0 * z,
            2.0 * y,
            0.0,
            -4.0 * x,
            -4.0 * y,
            0.0,
        );
        (f, j)
    }

    fn gradient_field(
        q: &Quaternion<f64>,
        m: &Vector3<f64>,
    ) -> (SVector<f64, 3>, SMatrix<f64, 3, 4>) {
        let h = q * Quaternion::new(0.0, m.x, m.y, m.z) * q.conjugate();
        let bx = (h.i * h.i + h.j * h.j).sqrt();
        let bz = h.k;
        let (w, x, y, z) = (q.w, q.i, q.j, q.k);
        let f = SVector::<f64, 3>::new(
            2.0 * bx * (0.5 - y * y - z * z) + 2.0 * bz * (x * z - w * y) - m.x,
            2.0 * bx * (x * y - w * z) + 2.0 * bz * (w * x + y * z) - m.y,
            2.0 * bx * (w * y + x * z) + 2.0 * bz * (0.5 - x * x - y * y) - m.z,
        );
        // Eq. 23e with q1..q4 = w, x, y, z.
        let j = SMatrix::<f64, 3, 4>::new(
            -2.0 * bz * y,
            2.0 * bz * z,
            -4.0 * bx * y - 2.0 * bz * w,
            -4.0 * bx * z + 2.0 * bz * x,
            -2.0 * bx * z + 2.0 * bz * x,
            2.0 * bx * y + 2.0 * bz * w,
            2.0 * bx * x + 2.0 * bz * z,
            -2.0 * bx * w + 2.0 * bz * y,
            2.0 * bx * y,
            2.0 * bx * z - 4.0 * bz * x,
            2.0 * bx * w - 4.0 * bz * y,
            2.0 * bx * x,
        );
        (f, j)
    }

    fn step(&mut self, gyro: &Vector3<f64>, grad: Option<SVector<f64, 4>>, dt: f64) {
        let q = *self.q.quaternion();
        let mut step_dir = Quaternion::new(0.0, 0.0, 0.0, 0.0);
        if let Some(g) = grad {
            let n = g.norm();
            if n > 0.0 && n.is_finite() {
                step_dir = Quaternion::new(g[0] / n, g[1] / n, g[2] / n, g[3] / n);
            }
        }
        if self.zeta > 0.0 {
            // Eqs 37e–38e: angular error per axis, integrated into the bias.
            let w_err = q.conjugate() * step_dir * 2.0;
            self.bias += Vector3::new(w_err.i, w_err.j, w_err.k) * (self.zeta * dt);
        }
        let w = gyro - self.bias;
        let q_dot = q * Quaternion::new(0.0, w.x, w.y, w.z) * 0.5 - step_dir * self.beta;
        self.q = UnitQuaternion::new_normalize(q + q_dot * dt);
    }

    fn dt_ok(&self, gyro: &Vector3<f64>, dt: f64) -> bool {
        dt > 0.0 && dt <= self.max_dt && gyro.iter().all(|v| v.is_finite())
    }

    /// IMU update: gyro (rad/s) and accelerometer (any unit), sensor frame.
    pub fn update_imu(&mut self, gyro: &Vector3<f64>, accel: &Vector3<f64>, dt: f64) -> Update {
        if !self.dt_ok(gyro, dt) {
            return Update::Rejected;
        }
        let q = *self.q.quaternion();
        match finite_nonzero(accel) {
            Some(a) => {
                let (f, j) = Self::gradient_gravity(&q, &a);
                self.step(gyro, Some(j.transpose() * f), dt);
                Update::Corrected
            }
            None => {
                self.skipped += 1;
                self.step(gyro, None, dt);
                Update::AccelSkipped
            }
        }
    }

    /// MARG update: gyro (rad/s), accelerometer and magnetometer (any units), sensor frame.
    pub fn update_marg(
        &mut self,
        gyro: &Vector3<f64>,
        accel: &Vector3<f64>,
        mag: &Vector3<f64>,
        dt: f64,
    ) -> Update {
        if !self.dt_ok(gyro, dt) {
            return Update::Rejected;
        }
        let Some(m) = finite_nonzero(mag) else {
            self.skipped += 1;
            return match self.update_imu(gyro, accel, dt) {
                Update::Corrected => Update::MagSkipped,
                other => other,
            };
        };
        let q = *self.q.quaternion();
        match finite_nonzero(accel) {
            Some(a) => {
                let (fg, jg) = Self::gradient_gravity(&q, &a);
                let (fb, jb) = Self::gradient_field(&q, &m);
                self.step(gyro, Some(jg.transpose() * fg + jb.transpose() * fb), dt);
                Update::Corrected
            }
            None => {
                self.skipped += 1;
                self.step(gyro, None, dt);
                Update::AccelSkipped
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::attitude::{euler_zyx_to_quat, quat_to_euler_zyx};

    #[test]
    fn static_tilt_converges_to_the_digest_oracle() {
        // Digest 004 §7.2 oracle: a = (−0.019, 9.369, 2.532), ω = 0, β = 0.5, Δt = 0.01, from
        // identity: φ reaches about 74.5° after 150 steps, then chatters near 74.9°.
        let mut f = Madgwick::new(0.5, 0.0, 0.1);
        let a = Vector3::new(-0.019, 9.369, 2.532);
        for _ in 0..150 {
            f.update_imu(&Vector3::zeros(), &a, 0.01);
        }
        let e = quat_to_euler_zyx(f.orientation());
        assert!(
            (e.phi.to_degrees() - 74.48).abs() < 0.3,
            "{}",
            e.phi.to_degrees()
        );
        for _ in 0..500 {
            f.update_imu(&Vector3::zeros(), &a, 0.01);
        }
        let e = quat_to_euler_zyx(f.orientation());
        assert!(
            (e.phi.to_degrees() - 74.88).abs() < 0.6,
            "{}",
            e.phi.to_degrees()
        );
        assert!(e.theta.to_degrees().abs() < 0.6);
    }

    #[test]
    fn accelerometer_initialisation_recovers_the_tilt() {
        let truth = euler_zyx_to_quat(0.4, -0.3, 0.0);
        let g_sensor = truth.inverse() * Vector3::new(0.0, 0.0, 9.81);
        let mut f = Madgwick::new(0.1, 0.0, 0.1);
        assert!(f.init_from_accel(&g_sensor));
        let e = quat_to_euler_zyx(f.orientation());
        assert!(
            (e.phi - 0.4).abs() < 1e-9 && (e.theta + 0.3).abs() < 1e-9,
            "{e:?}"
        );
        assert!(!f.init_from_accel(&Vector3::zeros()));
    }

    #[test]
    fn accelerometer_and_magnetometer_initialisation_recovers_the_full_orientation() {
        // Earth: field 20 along x (north), 45 down.
        let truth = euler_zyx_to_quat(0.3, -0.2, 1.1);
        let inv = truth.inverse();
        let (g, b) = (
            inv * Vector3::new(0.0, 0.0, 9.81),
            inv * Vector3::new(20.0, 0.0, -45.0),
        );
        let mut f = Madgwick::new(0.1, 0.0, 0.1);
        assert!(f.init_from_accel_mag(&g, &b));
        assert!(f.orientation().angle_to(&truth) < 1e-9);
        assert!(!f.init_from_accel_mag(&g, &(g * 2.0)));
    }

    #[test]
    fn bad_samples_are_skipped_or_rejected_and_counted() {
        let mut f = Madgwick::new(0.1, 0.0, 0.1);
        let g = Vector3::new(0.1, 0.0, 0.0);
        assert_eq!(
            f.update_imu(&g, &Vector3::zeros(), 0.01),
            Update::AccelSkipped
        );
        assert_eq!(
            f.update_imu(&g, &Vector3::new(f64::NAN, 0.0, 1.0), 0.01),
            Update::AccelSkipped
        );
        assert_eq!(
            f.update_marg(&g, &Vector3::z(), &Vector3::zeros(), 0.01),
            Update::MagSkipped
        );
        assert_eq!(f.update_imu(&g, &Vector3::z(), 0.0), Update::Rejected);
        assert_eq!(f.update_imu(&g, &Vector3::z(), 1.0), Update::Rejected);
        assert_eq!(
            f.update_imu(&Vector3::new(f64::INFINITY, 0.0, 0.0), &Vector3::z(), 0.01),
            Update::Rejected
        );
        assert_eq!(f.skipped(), 3);
        assert!((f.orientation().norm() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn bias_compensation_removes_a_gyro_bias_larger_than_beta_that_plain_madgwick_cannot_follow() {
        // IMU, static, bias 0.02 rad/s about x (a tilt axis, observable through gravity), β
        // smaller than the bias: the normalised step corrects at most 2β rad/s, so plain Madgwick
        // drifts; ζ > 0 learns the bias (eqs 37e–40e).
        let bias = Vector3::new(0.02, 0.0, 0.0);
        let a = Vector3::new(0.0, 0.0, 9.81);
        let mut plain = Madgwick::new(0.005, 0.0, 0.1);
        let mut comp = Madgwick::new(0.005, 0.01, 0.1);
        for _ in 0..30_000 {
            plain.update_imu(&bias, &a, 0.01);
            comp.update_imu(&bias, &a, 0.01);
        }
        let tilt = |f: &Madgwick| (f.orientation() * Vector3::z()).angle(&Vector3::z());
        assert!(tilt(&plain) > 0.3, "plain {}", tilt(&plain));
        assert!(tilt(&comp) < 0.01, "compensated {}", tilt(&comp));
        assert!((comp.bias().x - 0.02).abs() < 0.002, "{}", comp.bias());
    }
}
