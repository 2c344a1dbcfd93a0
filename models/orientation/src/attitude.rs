//! Attitude: quaternions (Hamilton convention, scalar first), the thesis's Z-Y-X Euler angles,
//! and integrators of the quaternion kinematic equation (digest 004 §2–§4).
//!
//! Frames: a quaternion `q` here maps sensor (body) coordinates to earth coordinates,
//! `v_E = q ⊗ (0, v_S) ⊗ q*` — the operator `T_EB` of digest 004 (28b), and Madgwick's `^S_E q`.
//! nalgebra's `Quaternion::new(w, i, j, k)` is scalar first and multiplies by Hamilton's rule.

use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3};

/// Z-Y-X (3-2-1) Euler angles, rad: heading ψ about z_E, elevation θ about y_1, bank φ about x_2
/// (digest 004 §2.2). Earth→body is `T_BE = R(1,φ) R(2,θ) R(3,ψ)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EulerZyx {
    /// Bank φ, rad, in (−π, π].
    pub phi: f64,
    /// Elevation θ, rad, in [−π/2, π/2].
    pub theta: f64,
    /// Heading ψ, rad, in (−π, π].
    pub psi: f64,
    /// sin θ is within 1e-12 of ±1 (θ within about 1.4e-6 rad of ±π/2): φ and ψ are not
    /// separable; ψ is set to 0 and φ carries the whole rotation about the (then aligned) x and
    /// z axes (φ ∓ ψ = 2·atan2(qx, q0) at θ = ±π/2).
    pub gimbal_lock: bool,
}

/// A sensor → earth orientation in the filters' native earth frame (x north, y west, z up:
/// Madgwick's NWU) re-expressed sensor → ENU (x east, y north, z up): `q_ENU = (cos45°, 0, 0,
/// sin45°) ⊗ q`.
///
/// ```
/// use exo_orientation::attitude::nwu_to_enu;
/// use nalgebra::{UnitQuaternion, Vector3};
/// // A sensor aligned with NWU has its x axis pointing north: +y in ENU.
/// let q = nwu_to_enu(&UnitQuaternion::identity());
/// assert!((q * Vector3::x() - Vector3::y()).norm() < 1e-12);
/// ```
pub fn nwu_to_enu(q: &UnitQuaternion<f64>) -> UnitQuaternion<f64> {
    UnitQuaternion::from_axis_angle(&Vector3::z_axis(), core::f64::consts::FRAC_PI_2) * q
}

/// Quaternion from Z-Y-X Euler angles (digest 004 eq. 46b, with the qz row corrected).
///
/// ```
/// use exo_orientation::attitude::{euler_zyx_to_quat, quat_to_euler_zyx};
/// let q = euler_zyx_to_quat(74.7f64.to_radians(), 0.3f64.to_radians(), (-111.1f64).to_radians());
/// // Digest 004 §3 oracle: q = [0.448378, 0.344907, −0.499103, −0.656423].
/// assert!((q.w - 0.448378).abs() < 1e-6 && (q.k + 0.656423).abs() < 1e-6);
/// let e = quat_to_euler_zyx(&q);
/// assert!((e.phi.to_degrees() - 74.7).abs() < 1e-9);
/// ```
pub fn euler_zyx_to_quat(phi: f64, theta: f64, psi: f64) -> UnitQuaternion<f64> {
    let (sf, cf) = (phi / 2.0).sin_cos();
    let (st, ct) = (theta / 2.0).sin_cos();
    let (sp, cp) = (psi / 2.0).sin_cos();
    // Eq. 46b; the printed qz row repeats the qy row's first term (digest 004 §3 [U]).
    UnitQuaternion::new_normalize(Quaternion::new(
        cf * ct * cp + sf * st * sp,
        sf * ct * cp - cf * st * sp,
        cf * st * cp + sf * ct * sp,
        cf * ct * sp - sf * st * cp,
    ))
}

/// Z-Y-X Euler angles of a unit quaternion (digest 004 eq. 47b), with the gimbal-lock case
/// (θ = ±π/2, where 47b is invalid) handled explicitly.
pub fn quat_to_euler_zyx(q: &UnitQuaternion<f64>) -> EulerZyx {
    let (w, x, y, z) = (q.w, q.i, q.j, q.k);
    let s = 2.0 * (w * y - x * z);
    if s.abs() >= 1.0 - 1e-12 {
        // θ = ±π/2: only φ ∓ ψ is defined; choose ψ = 0.
        let theta = core::f64::consts::FRAC_PI_2.copysign(s);
        let phi = wrap_pi(2.0 * x.atan2(w));
        return EulerZyx {
            phi,
            theta,
            psi: 0.0,
            gimbal_lock: true,
        };
    }
    EulerZyx {
        phi: (2.0 * (w * x + y * z)).atan2(w * w - x * x - y * y + z * z),
        theta: s.asin(),
        psi: (2.0 * (w * z + x * y)).atan2(w * w + x * x - y * y - z * z),
        gimbal_lock: false,
    }
}

fn wrap_pi(a: f64) -> f64 {
    let t = (a + core::f64::consts::PI).rem_euclid(core::f64::consts::TAU) - core::f64::consts::PI;
    if t <= -core::f64::consts::PI {
        t + core::f64::consts::TAU
    } else {
        t
    }
}

/// The body→earth direction-cosine matrix `T_EB(q)` (digest 004 §3).
pub fn dcm_earth_from_body(q: &UnitQuaternion<f64>) -> Matrix3<f64> {
    q.to_rotation_matrix().into_inner()
}

/// The quaternion kinematic equation with body rates: `q̇ = ½ q ⊗ (0, ω)` (eq. 45b).
pub fn kinematics(q: &Quaternion<f64>, omega: &Vector3<f64>) -> Quaternion<f64> {
    q * Quaternion::new(0.0, omega.x, omega.y, omega.z) * 0.5
}

/// One closed-form step for a body rate constant over `dt`: `q ⊗ exp(½ ω dt)` (the online
/// integrator; exact for constant ω).
pub fn exp_step(q: &UnitQuaternion<f64>, omega: &Vector3<f64>, dt: f64) -> UnitQuaternion<f64> {
    let rot = UnitQuaternion::from_scaled_axis(omega * dt);
    let mut out = q * rot;
    out.renormalize();
    out
}

/// One classical RK4 step of eq. 45b over `dt` for a body rate `omega(t)` given as a function
/// of the time offset in [0, dt]; renormalised after the step.
pub fn rk4_step(
    q: &UnitQuaternion<f64>,
    dt: f64,
    omega: impl Fn(f64) -> Vector3<f64>,
) -> UnitQuaternion<f64> {
    let q0 = *q.quaternion();
    let k1 = kinematics(&q0, &omega(0.0));
    let k2 = kinematics(&(q0 + k1 * (dt / 2.0)), &omega(dt / 2.0));
    let k3 = kinematics(&(q0 + k2 * (dt / 2.0)), &omega(dt / 2.0));
    let k4 = kinematics(&(q0 + k3 * dt), &omega(dt));
    UnitQuaternion::new_normalize(q0 + (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (dt / 6.0))
}

/// What an adaptive integration did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdaptiveReport {
    /// Accepted steps.
    pub accepted: usize,
    /// Rejected steps.
    pub rejected: usize,
    /// Whether the step size fell below its floor (the result is then less accurate than asked).
    pub hit_min_step: bool,
}

/// Adaptive Dormand–Prince 5(4) integration of eq. 45b from `t0` to `t1` (offline), with error
/// tolerance `tol` per step on the quaternion components; renormalised after each step.
pub fn dopri45(
    q: &UnitQuaternion<f64>,
    t0: f64,
    t1: f64,
    tol: f64,
    omega: impl Fn(f64) -> Vector3<f64>,
) -> (UnitQuaternion<f64>, AdaptiveReport) {
    // Dormand–Prince coefficients.
    const C: [f64; 7] = [0.0, 0.2, 0.3, 0.8, 8.0 / 9.0, 1.0, 1.0];
    const A: [[f64; 6]; 7] = [
        [0.0; 6],
        [0.2, 0.0, 0.0, 0.0, 0.0, 0.0],
        [3.0 / 40.0, 9.0 / 40.0, 0.0, 0.0, 0.0, 0.0],
        [44.0 / 45.0, -56.0 / 15.0, 32.0 / 9.0, 0.0, 0.0, 0.0],
        [
            19372.0 / 6561.0,
            -25360.0 / 2187.0,
            64448.0 / 6561.0,
            -212.0 / 729.0,
            0.0,
            0.0,
        ],
        [
            9017.0 / 3168.0,
            -355.0 / 33.0,
            46732.0 / 5247.0,
            49.0 / 176.0,
            -5103.0 / 18656.0,
            0.0,
        ],
        [
            35.0 / 384.0,
            0.0,
            500.0 / 1113.0,
            125.0 / 192.0,
            -2187.0 / 6784.0,
            11.0 / 84.0,
        ],
    ];
    const B5: [f64; 7] = [
        35.0 / 384.0,
        0.0,
        500.0 / 1113.0,
        125.0 / 192.0,
        -2187.0 / 6784.0,
        11.0 / 84.0,
        0.0,
    ];
    const B4: [f64; 7] = [
        5179.0 / 57600.0,
        0.0,
        7571.0 / 16695.0,
        393.0 / 640.0,
        -92097.0 / 339200.0,
        187.0 / 2100.0,
        1.0 / 40.0,
    ];
    let mut rep = AdaptiveReport {
        accepted: 0,
        rejected: 0,
        hit_min_step: false,
    };
    let span = t1 - t0;
    if span <= 0.0 || !span.is_finite() {
        return (*q, rep);
    }
    let min_h = span * 1e-12;
    let mut t = t0;
    let mut h = (span / 100.0).max(min_h);
    let mut y = *q.quaternion();
    while t < t1 && rep.accepted + rep.rejected < 1_000_000 {
        h = h.min(t1 - t);
        let mut k = [Quaternion::new(0.0, 0.0, 0.0, 0.0); 7];
        for i in 0..7 {
            let mut yi = y;
            for j in 0..i {
                yi += k[j] * (A[i][j] * h);
            }
            k[i] = kinematics(&yi, &omega(t + C[i] * h));
        }
        let mut y5 = y;
        let mut y4 = y;
        for i in 0..7 {
            y5 += k[i] * (B5[i] * h);
            y4 += k[i] * (B4[i] * h);
        }
        let err = (y5 - y4).norm();
        if err <= tol || h <= min_h {
            if h <= min_h && err > tol {
                rep.hit_min_step = true;
            }
            t += h;
            y = y5 / y5.norm();
            rep.accepted += 1;
        } else {
            rep.rejected += 1;
        }
        let factor = if err > 0.0 {
            0.9 * (tol / err).powf(0.2)
        } else {
            5.0
        };
        h = (h * factor.clamp(0.2, 5.0)).max(min_h);
    }
    (UnitQuaternion::new_normalize(y), rep)
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::f64::consts::FRAC_PI_2;

    #[test]
    fn euler_round_trips_and_matches_the_dcm_of_eq_9a() {
        for &(phi, theta, psi) in &[(0.3, -0.4, 1.2), (-2.9, 1.2, -3.0), (1.3, 0.005, -1.94)] {
            let q = euler_zyx_to_quat(phi, theta, psi);
            let e = quat_to_euler_zyx(&q);
            assert!(
                (e.phi - phi).abs() < 1e-12
                    && (e.theta - theta).abs() < 1e-12
                    && (e.psi - psi).abs() < 1e-12
            );
            assert!(!e.gimbal_lock);
            let (sf, cf) = phi.sin_cos();
            let (st, ct) = theta.sin_cos();
            let (sp, cp) = psi.sin_cos();
            // Eq. 9a, written out in the thesis.
            let t_eb = Matrix3::new(
                ct * cp,
                sf * st * cp - cf * sp,
                cf * st * cp + sf * sp,
                ct * sp,
                sf * st * sp + cf * cp,
                cf * st * sp - sf * cp,
                -st,
                sf * ct,
                cf * ct,
            );
            assert!((dcm_earth_from_body(&q) - t_eb).norm() < 1e-12);
        }
    }

    #[test]
    fn gimbal_lock_is_flagged_and_still_represents_the_rotation() {
        for &(phi, psi) in &[(0.4, 0.0), (0.3, 0.2)] {
            let q = euler_zyx_to_quat(phi, FRAC_PI_2, psi);
            let e = quat_to_euler_zyx(&q);
            assert!(e.gimbal_lock);
            assert!((e.theta - FRAC_PI_2).abs() < 1e-6);
            // The returned angles rebuild the same rotation.
            let back = euler_zyx_to_quat(e.phi, e.theta, e.psi);
            assert!(back.angle_to(&q) < 1e-6, "{}", back.angle_to(&q));
        }
    }

    fn omega(t: f64) -> Vector3<f64> {
        Vector3::new((2.0 * t).sin(), 0.7 * (3.0 * t).cos(), 0.5 + 0.2 * t)
    }

    fn integrate_rk4(n: usize) -> UnitQuaternion<f64> {
        let h = 2.0 / n as f64;
        let mut q = UnitQuaternion::identity();
        for k in 0..n {
            let t = k as f64 * h;
            q = rk4_step(&q, h, |s| omega(t + s));
        }
        q
    }

    #[test]
    fn rk4_converges_at_fourth_order_and_dopri45_meets_its_tolerance() {
        let (reference, rep) = dopri45(&UnitQuaternion::identity(), 0.0, 2.0, 1e-14, omega);
        assert!(!rep.hit_min_step && rep.accepted > 10);
        let e1 = integrate_rk4(50).angle_to(&reference);
        let e2 = integrate_rk4(100).angle_to(&reference);
        let order = (e1 / e2).log2();
        assert!(
            (order - 4.0).abs() < 0.3,
            "observed order {order} ({e1:e}, {e2:e})"
        );
        let (loose, _) = dopri45(&UnitQuaternion::identity(), 0.0, 2.0, 1e-8, omega);
        assert!(loose.angle_to(&reference) < 1e-6);
    }

    #[test]
    fn the_exponential_step_is_exact_for_a_constant_rate() {
        let w = Vector3::new(0.3, -1.1, 0.4);
        let mut q = UnitQuaternion::identity();
        for _ in 0..1000 {
            q = exp_step(&q, &w, 0.001);
        }
        let exact = UnitQuaternion::from_scaled_axis(w * 1.0);
        assert!(q.angle_to(&exact) < 1e-12);
    }
}
