//! Damped least squares for the outer loop's Jacobian solve (digest 003 §5.5, eqs 2.37–2.38).
//!
//! `x = (JᵀJ + μ²I)⁻¹ Jᵀ b`. With `μ = 0` this is the thesis's pseudo-inverse
//! `(J_extᵀJ_ext)⁻¹J_extᵀ`; near a singularity (the upright, fully extended pose) the damping
//! rises smoothly as the smallest singular value falls below a floor (variable damping, as in
//! Nakamura & Hanafusa), so joint velocities stay bounded. The solver reports what it did.

use nalgebra::{Matrix3, SMatrix, SVector, Vector3};

/// What a damped solve did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DlsReport {
    /// Smallest singular value of `J`.
    pub min_singular: f64,
    /// Largest singular value of `J`.
    pub max_singular: f64,
    /// Condition number `σ_max/σ_min` (∞ when `σ_min` = 0).
    pub condition: f64,
    /// Damping `μ` used (0 when the floor was not reached).
    pub damping: f64,
}

impl DlsReport {
    /// Whether damping acted.
    pub fn damped(&self) -> bool {
        self.damping > 0.0
    }
}

/// Solver settings: damping starts below `sigma_floor` and reaches `max_damping` at σ = 0.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Dls {
    /// Singular-value floor below which damping acts.
    pub sigma_floor: f64,
    /// Damping `μ` at σ_min = 0.
    pub max_damping: f64,
}

impl Dls {
    /// Solves `J x ≈ b` for three unknowns in the damped least-squares sense.
    /// Returns `None` if `J` or `b` holds a non-finite value.
    ///
    /// ```
    /// use exo_body::lsq::Dls;
    /// use nalgebra::{Matrix3, Vector3};
    /// let dls = Dls { sigma_floor: 1e-3, max_damping: 0.05 };
    /// let j = Matrix3::new(2.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 4.0);
    /// let (x, rep) = dls.solve(&j, &Vector3::new(2.0, 1.0, 4.0)).unwrap();
    /// assert!((x - Vector3::new(1.0, 1.0, 1.0)).norm() < 1e-12);
    /// assert!(!rep.damped() && (rep.condition - 4.0).abs() < 1e-12);
    /// ```
    pub fn solve<const M: usize>(
        &self,
        j: &SMatrix<f64, M, 3>,
        b: &SVector<f64, M>,
    ) -> Option<(Vector3<f64>, DlsReport)> {
        if !(j.iter().all(|v| v.is_finite()) && b.iter().all(|v| v.is_finite())) {
            return None;
        }
        let jtj: Matrix3<f64> = j.transpose() * j;
        let eig = jtj.symmetric_eigen();
        let mut lo = f64::INFINITY;
        let mut hi: f64 = 0.0;
        for &l in eig.eigenvalues.iter() {
            let s = l.max(0.0).sqrt();
            lo = lo.min(s);
            hi = hi.max(s);
        }
        let damping = if lo < self.sigma_floor && self.sigma_floor > 0.0 {
            let r = lo / self.sigma_floor;
            self.max_damping * (1.0 - r * r).max(0.0).sqrt()
        } else {
            0.0
        };
        let a = jtj + Matrix3::identity() * (damping * damping);
        let rhs = j.transpose() * b;
        let x = match a.cholesky() {
            Some(c) => c.solve(&rhs),
            None => {
                // Singular and undamped (max_damping = 0): fall back to the eigen-decomposition,
                // dropping the null space.
                let mut x = Vector3::zeros();
                for k in 0..3 {
                    let l = eig.eigenvalues[k];
                    if l > 1e-12 * hi.max(1.0) {
                        let v = eig.eigenvectors.column(k);
                        x += v * (v.dot(&rhs) / l);
                    }
                }
                x
            }
        };
        let condition = if lo > 0.0 { hi / lo } else { f64::INFINITY };
        Some((
            x,
            DlsReport {
                min_singular: lo,
                max_singular: hi,
                condition,
                damping,
            },
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use nalgebra::{Matrix4x3, Vector4};

    #[test]
    fn undamped_solve_equals_the_normal_equation_pseudo_inverse() {
        let j = Matrix4x3::new(
            0.8, 0.5, 0.25, -0.1, -0.2, -0.05, 1.0, 1.0, 1.0, 0.0, 0.2, 0.0,
        );
        let b = Vector4::new(0.1, -0.2, 0.05, 0.01);
        let dls = Dls {
            sigma_floor: 1e-6,
            max_damping: 0.1,
        };
        let (x, rep) = dls.solve(&j, &b).unwrap();
        let pinv = (j.transpose() * j).try_inverse().unwrap() * j.transpose();
        assert_relative_eq!(x, pinv * b, epsilon = 1e-12);
        assert!(!rep.damped());
        // Singular values from nalgebra's SVD, an independent algorithm.
        let svd = j.svd(false, false);
        let smin = svd.singular_values.min();
        assert_relative_eq!(rep.min_singular, smin, epsilon = 1e-10);
    }

    #[test]
    fn singular_jacobian_is_damped_and_stays_bounded() {
        // Upright pose: COG_z row is zero (digest 003 §2.5).
        let j = Matrix3::new(0.833, 0.483, 0.255, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0);
        let dls = Dls {
            sigma_floor: 0.05,
            max_damping: 0.05,
        };
        let (x, rep) = dls.solve(&j, &Vector3::new(0.0, 0.1, 0.0)).unwrap();
        assert!(rep.damped());
        assert!(rep.condition.is_infinite() || rep.condition > 1e6);
        assert!(x.norm() < 1.0 && x.iter().all(|v| v.is_finite()));
    }

    #[test]
    fn non_finite_input_is_refused() {
        let dls = Dls {
            sigma_floor: 0.01,
            max_damping: 0.01,
        };
        let j = Matrix3::new(f64::NAN, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0);
        assert!(dls.solve(&j, &Vector3::zeros()).is_none());
    }
}
