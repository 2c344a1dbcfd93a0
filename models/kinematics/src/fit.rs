//! Geometric fits for the arm calibration (digest 000 §4.2, appendices A–B): a bounded
//! Levenberg–Marquardt with analytic Jacobians, spheres (the thesis's algebraic residual, or the
//! geometric one), total-least-squares planes and circles in space.
//!
//! Offline code: it allocates. Every fit says whether it converged, its residuals and which
//! parameters ended on a bound; a fit that did not converge is an error, never a result.

use nalgebra::{DMatrix, DVector, Matrix3, Vector3};

/// Why a fit failed.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum FitError {
    /// Fewer points than the model needs.
    #[error("{got} points; the fit needs at least {need}")]
    TooFewPoints {
        /// Points given.
        got: usize,
        /// Points needed.
        need: usize,
    },
    /// A point or a start value is NaN or infinite.
    #[error("a point or a start value is not finite")]
    NonFinite,
    /// The points do not determine the model (collinear, coplanar for a sphere, coincident).
    #[error("the points do not determine the {0}: {1}")]
    Degenerate(&'static str, String),
    /// The iteration stopped without meeting its tolerances.
    #[error("did not converge after {} iterations (RSS {:.3e})", .0.iterations, .0.rss)]
    NotConverged(LmReport),
}

/// Levenberg–Marquardt settings (the thesis used `lsqcurvefit` with TolX = TolFun = 1e-10).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LmOptions {
    /// Relative step tolerance.
    pub tol_x: f64,
    /// Relative cost-change tolerance.
    pub tol_fun: f64,
    /// Iteration cap.
    pub max_iterations: usize,
}

impl Default for LmOptions {
    fn default() -> Self {
        Self {
            tol_x: 1e-10,
            tol_fun: 1e-10,
            max_iterations: 200,
        }
    }
}

/// What a Levenberg–Marquardt run did.
#[derive(Clone, Debug, PartialEq)]
pub struct LmReport {
    /// Whether a tolerance was met.
    pub converged: bool,
    /// Iterations taken.
    pub iterations: usize,
    /// Residual sum of squares at the start.
    pub initial_rss: f64,
    /// Residual sum of squares at the end.
    pub rss: f64,
    /// Root-mean-square residual at the end.
    pub rms: f64,
    /// Per parameter: −1 on its lower bound, +1 on its upper bound, 0 inside.
    pub at_bound: Vec<i8>,
}

/// A least-squares problem: residuals `r(p)` and their Jacobian `∂r/∂p`.
pub trait Residuals {
    /// Number of residuals.
    fn len(&self) -> usize;
    /// Whether there are no residuals.
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Fills `r` (len) and `j` (len × parameters) at `p`.
    fn eval(&self, p: &DVector<f64>, r: &mut DVector<f64>, j: &mut DMatrix<f64>);
}

/// Bounds on the parameters (either may be infinite).
#[derive(Clone, Debug, PartialEq)]
pub struct Bounds {
    /// Lower bounds.
    pub lower: DVector<f64>,
    /// Upper bounds.
    pub upper: DVector<f64>,
}

impl Bounds {
    /// No bounds for `n` parameters.
    pub fn none(n: usize) -> Self {
        Self {
            lower: DVector::from_element(n, f64::NEG_INFINITY),
            upper: DVector::from_element(n, f64::INFINITY),
        }
    }

    fn project(&self, p: &mut DVector<f64>) {
        for i in 0..p.len() {
            p[i] = p[i].clamp(self.lower[i], self.upper[i]);
        }
    }
}

/// Minimises `|r(p)|²` from `p0` by Levenberg–Marquardt (Marquardt's diagonal scaling), with
/// steps projected onto the bounds. Returns the parameters and the report (check `converged`).
pub fn levenberg_marquardt(
    problem: &dyn Residuals,
    p0: &DVector<f64>,
    bounds: &Bounds,
    opts: &LmOptions,
) -> (DVector<f64>, LmReport) {
    let n = p0.len();
    let m = problem.len();
    let mut p = p0.clone();
    bounds.project(&mut p);
    let mut r = DVector::zeros(m);
    let mut j = DMatrix::zeros(m, n);
    problem.eval(&p, &mut r, &mut j);
    let mut rss = r.norm_squared();
    let initial_rss = rss;
    let mut lambda = 1e-3;
    let mut converged = false;
    let mut it = 0;
    let (mut r_new, mut j_new) = (DVector::zeros(m), DMatrix::zeros(m, n));
    while it < opts.max_iterations && rss.is_finite() {
        it += 1;
        let jtj = j.transpose() * &j;
        let g = j.transpose() * &r;
        // Parameters on a bound that the gradient pushes outward are held (active set).
        let held: Vec<bool> = (0..n)
            .map(|k| {
                (p[k] <= bounds.lower[k] && g[k] > 0.0) || (p[k] >= bounds.upper[k] && g[k] < 0.0)
            })
            .collect();
        let mut accepted = false;
        for _ in 0..30 {
            let mut a = jtj.clone();
            let mut rhs = -&g;
            for k in 0..n {
                a[(k, k)] += lambda * jtj[(k, k)].max(1e-12);
                if held[k] {
                    a.row_mut(k).fill(0.0);
                    a.column_mut(k).fill(0.0);
                    a[(k, k)] = 1.0;
                    rhs[k] = 0.0;
                }
            }
            let Some(step) = a.cholesky().map(|c| c.solve(&rhs)) else {
                lambda *= 10.0;
                continue;
            };
            let mut p_new = &p + &step;
            bounds.project(&mut p_new);
            problem.eval(&p_new, &mut r_new, &mut j_new);
            let rss_new = r_new.norm_squared();
            if rss_new.is_finite() && rss_new <= rss {
                let dx = (&p_new - &p).norm();
                let small_step = dx <= opts.tol_x * (opts.tol_x + p.norm());
                let small_change = rss - rss_new <= opts.tol_fun * rss.max(1e-300);
                std::mem::swap(&mut p, &mut p_new);
                std::mem::swap(&mut r, &mut r_new);
                std::mem::swap(&mut j, &mut j_new);
                rss = rss_new;
                lambda = (lambda / 3.0).max(1e-12);
                accepted = true;
                if small_step || small_change || rss == 0.0 {
                    converged = true;
                }
                break;
            }
            lambda *= 4.0;
            if lambda > 1e16 {
                break;
            }
        }
        if converged {
            break;
        }
        if !accepted {
            // No descent in any damping: a minimum to machine precision (first-order check).
            let free_grad: f64 = (0..n)
                .filter(|&k| !held[k])
                .map(|k| g[k] * g[k])
                .sum::<f64>()
                .sqrt();
            converged = free_grad <= 1e-8 * (1.0 + rss.sqrt()) || lambda > 1e16;
            break;
        }
    }
    let at_bound = (0..n)
        .map(|i| {
            let span = (bounds.upper[i] - bounds.lower[i]).abs();
            let tol = 1e-9 * span.clamp(1e-12, 1.0);
            if (p[i] - bounds.lower[i]).abs() <= tol {
                -1
            } else if (bounds.upper[i] - p[i]).abs() <= tol {
                1
            } else {
                0
            }
        })
        .collect();
    let report = LmReport {
        converged,
        iterations: it,
        initial_rss,
        rss,
        rms: (rss / m.max(1) as f64).sqrt(),
        at_bound,
    };
    (p, report)
}

fn check_points(points: &[Vector3<f64>], need: usize) -> Result<(), FitError> {
    if points.len() < need {
        return Err(FitError::TooFewPoints {
            got: points.len(),
            need,
        });
    }
    if !points.iter().all(|p| p.iter().all(|v| v.is_finite())) {
        return Err(FitError::NonFinite);
    }
    Ok(())
}

/// A sphere.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sphere {
    /// Centre, the points' frame and unit.
    pub centre: Vector3<f64>,
    /// Radius.
    pub radius: f64,
}

/// Which sphere residual to minimise.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SphereResidual {
    /// `|x − c|² − r²`, the thesis's `sfera_fun` (eq. 5.1).
    Algebraic,
    /// `|x − c| − r`, the distance to the surface (unbiased with partial coverage).
    Geometric,
}

/// The linear algebraic sphere fit `|x|² = 2c·x + (r² − |c|²)` (digest 000 §4.4, \[DERIVED\]): a
/// start value needing no hand measurement.
pub fn sphere_linear(points: &[Vector3<f64>]) -> Result<Sphere, FitError> {
    check_points(points, 4)?;
    let mean = points.iter().sum::<Vector3<f64>>() / points.len() as f64;
    let mut a = DMatrix::zeros(points.len(), 4);
    let mut b = DVector::zeros(points.len());
    for (i, p) in points.iter().enumerate() {
        let q = p - mean;
        a[(i, 0)] = 2.0 * q.x;
        a[(i, 1)] = 2.0 * q.y;
        a[(i, 2)] = 2.0 * q.z;
        a[(i, 3)] = 1.0;
        b[i] = q.norm_squared();
    }
    let svd = a.svd(true, true);
    let sv = &svd.singular_values;
    if sv.min() <= 1e-9 * sv.max() {
        return Err(FitError::Degenerate(
            "sphere",
            "the points are coplanar or coincident".into(),
        ));
    }
    let x = svd
        .solve(&b, 1e-12)
        .map_err(|e| FitError::Degenerate("sphere", e.to_string()))?;
    let c = Vector3::new(x[0], x[1], x[2]);
    let r2 = x[3] + c.norm_squared();
    if !(r2 > 0.0) {
        return Err(FitError::Degenerate(
            "sphere",
            "negative squared radius".into(),
        ));
    }
    Ok(Sphere {
        centre: c + mean,
        radius: r2.sqrt(),
    })
}

struct SphereProblem<'a> {
    points: &'a [Vector3<f64>],
    kind: SphereResidual,
}

impl Residuals for SphereProblem<'_> {
    fn len(&self) -> usize {
        self.points.len()
    }
    fn eval(&self, p: &DVector<f64>, r: &mut DVector<f64>, j: &mut DMatrix<f64>) {
        let c = Vector3::new(p[0], p[1], p[2]);
        for (i, x) in self.points.iter().enumerate() {
            let d = x - c;
            match self.kind {
                SphereResidual::Algebraic => {
                    // Jacobian row [−2(x−X), −2(y−Y), −2(z−Z), −2r] (digest 000 §4.4).
                    r[i] = d.norm_squared() - p[3] * p[3];
                    for k in 0..3 {
                        j[(i, k)] = -2.0 * d[k];
                    }
                    j[(i, 3)] = -2.0 * p[3];
                }
                SphereResidual::Geometric => {
                    let n = d.norm().max(1e-15);
                    r[i] = n - p[3];
                    for k in 0..3 {
                        j[(i, k)] = -d[k] / n;
                    }
                    j[(i, 3)] = -1.0;
                }
            }
        }
    }
}

/// A fitted sphere with its report and geometric residual RMS.
#[derive(Clone, Debug, PartialEq)]
pub struct SphereFit {
    /// The sphere.
    pub sphere: Sphere,
    /// The LM report (`at_bound` order: centre x, y, z, radius).
    pub report: LmReport,
    /// RMS distance of the points from the surface.
    pub rms_distance: f64,
}

/// Fits a sphere by LM from `start` (or the linear fit), within `bounds` if given
/// (`[cx, cy, cz, r]`).
pub fn sphere_fit(
    points: &[Vector3<f64>],
    start: Option<Sphere>,
    bounds: Option<&Bounds>,
    kind: SphereResidual,
    opts: &LmOptions,
) -> Result<SphereFit, FitError> {
    check_points(points, 4)?;
    let s0 = match start {
        Some(s) => s,
        None => sphere_linear(points)?,
    };
    if !(s0.centre.iter().all(|v| v.is_finite()) && s0.radius.is_finite()) {
        return Err(FitError::NonFinite);
    }
    let p0 = DVector::from_vec(vec![s0.centre.x, s0.centre.y, s0.centre.z, s0.radius]);
    let none = Bounds::none(4);
    let (p, report) = levenberg_marquardt(
        &SphereProblem { points, kind },
        &p0,
        bounds.unwrap_or(&none),
        opts,
    );
    if !report.converged {
        return Err(FitError::NotConverged(report));
    }
    let sphere = Sphere {
        centre: Vector3::new(p[0], p[1], p[2]),
        radius: p[3].abs(),
    };
    let rms_distance = (points
        .iter()
        .map(|x| ((x - sphere.centre).norm() - sphere.radius).powi(2))
        .sum::<f64>()
        / points.len() as f64)
        .sqrt();
    Ok(SphereFit {
        sphere,
        report,
        rms_distance,
    })
}

/// A plane `n·x = offset` with unit normal `n`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Plane {
    /// Unit normal.
    pub normal: Vector3<f64>,
    /// `n·x` for points on the plane.
    pub offset: f64,
    /// A point of the plane (the centroid of the fitted points).
    pub centroid: Vector3<f64>,
    /// RMS distance of the fitted points from the plane.
    pub rms: f64,
    /// Spread of the points in the plane: the smaller of the two in-plane standard deviations.
    pub spread: f64,
}

impl Plane {
    /// Signed distance of `x` from the plane (eq. A.3).
    pub fn distance(&self, x: &Vector3<f64>) -> f64 {
        self.normal.dot(x) - self.offset
    }

    /// The plane with its normal flipped if needed so that `normal·towards ≥ 0`.
    pub fn oriented(mut self, towards: &Vector3<f64>) -> Self {
        if self.normal.dot(towards) < 0.0 {
            self.normal = -self.normal;
            self.offset = -self.offset;
        }
        self
    }
}

/// Total-least-squares plane: the normal is the direction of least variance of the centred
/// points (the robust alternative the digest recommends to the thesis's averaged triplets).
pub fn plane_fit(points: &[Vector3<f64>]) -> Result<Plane, FitError> {
    check_points(points, 3)?;
    let c = points.iter().sum::<Vector3<f64>>() / points.len() as f64;
    let mut cov = Matrix3::zeros();
    for p in points {
        let d = p - c;
        cov += d * d.transpose();
    }
    cov /= points.len() as f64;
    let eig = cov.symmetric_eigen();
    let mut idx = [0usize, 1, 2];
    idx.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
    let (l0, l1) = (
        eig.eigenvalues[idx[0]].max(0.0),
        eig.eigenvalues[idx[1]].max(0.0),
    );
    if l1.sqrt() <= 1e-9 * (1.0 + c.norm()) || l1 <= 1e-12 * eig.eigenvalues[idx[2]] {
        return Err(FitError::Degenerate(
            "plane",
            "the points are collinear or coincident".into(),
        ));
    }
    let n: Vector3<f64> = eig.eigenvectors.column(idx[0]).into_owned().normalize();
    Ok(Plane {
        normal: n,
        offset: n.dot(&c),
        centroid: c,
        rms: l0.sqrt(),
        spread: l1.sqrt(),
    })
}

/// A circle in space.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Circle {
    /// Centre.
    pub centre: Vector3<f64>,
    /// Radius.
    pub radius: f64,
    /// Unit normal of its plane (sign as the plane fit gave it).
    pub normal: Vector3<f64>,
}

/// A fitted circle.
#[derive(Clone, Debug, PartialEq)]
pub struct CircleFit {
    /// The circle.
    pub circle: Circle,
    /// The plane fit it lies in.
    pub plane: Plane,
    /// The maximum-distance start value of `par_iniziali` (digest 000 §5.3.1): chord midpoint
    /// and half chord.
    pub start: Circle,
    /// Angle the points span around the centre, rad (≥ π needed for an unbiased start).
    pub arc_rad: f64,
    /// LM report (`at_bound` order: in-plane centre u, v, radius).
    pub report: LmReport,
    /// RMS in-plane distance from the circle.
    pub rms_distance: f64,
}

struct CircleProblem {
    uv: Vec<[f64; 2]>,
}

impl Residuals for CircleProblem {
    fn len(&self) -> usize {
        self.uv.len()
    }
    fn eval(&self, p: &DVector<f64>, r: &mut DVector<f64>, j: &mut DMatrix<f64>) {
        for (i, [u, v]) in self.uv.iter().enumerate() {
            let (du, dv) = (u - p[0], v - p[1]);
            let n = du.hypot(dv).max(1e-15);
            r[i] = n - p[2];
            j[(i, 0)] = -du / n;
            j[(i, 1)] = -dv / n;
            j[(i, 2)] = -1.0;
        }
    }
}

/// Fits a circle in space: TLS plane, the points projected on it, the maximum-distance start
/// (digest 000 §5.3.1, the intended O(n²) pair, not the printed loop), then LM on the in-plane
/// geometric distance. This is the \[DERIVED\] well-conditioned equivalent of the thesis's
/// sphere fit corrected by the plane distance (eqs 5.16–5.17), which it replaces.
pub fn circle_fit(points: &[Vector3<f64>], opts: &LmOptions) -> Result<CircleFit, FitError> {
    check_points(points, 3)?;
    let plane = plane_fit(points)?;
    let n = plane.normal;
    let e1 = {
        let a = if n.x.abs() < 0.9 {
            Vector3::x()
        } else {
            Vector3::y()
        };
        (a - n * n.dot(&a)).normalize()
    };
    let e2 = n.cross(&e1);
    let uv: Vec<[f64; 2]> = points
        .iter()
        .map(|p| {
            let d = p - plane.centroid;
            [d.dot(&e1), d.dot(&e2)]
        })
        .collect();
    let (mut best, mut ia, mut ib) = (-1.0, 0, 0);
    for a in 0..uv.len() {
        for b in a + 1..uv.len() {
            let d = (uv[a][0] - uv[b][0]).hypot(uv[a][1] - uv[b][1]);
            if d > best {
                (best, ia, ib) = (d, a, b);
            }
        }
    }
    if best <= 0.0 {
        return Err(FitError::Degenerate("circle", "the points coincide".into()));
    }
    let mid = [(uv[ia][0] + uv[ib][0]) / 2.0, (uv[ia][1] + uv[ib][1]) / 2.0];
    let to3 = |u: f64, v: f64| plane.centroid + e1 * u + e2 * v;
    let start = Circle {
        centre: to3(mid[0], mid[1]),
        radius: best / 2.0,
        normal: n,
    };
    let problem = CircleProblem { uv };
    let p0 = DVector::from_vec(vec![mid[0], mid[1], best / 2.0]);
    let (p, report) = levenberg_marquardt(&problem, &p0, &Bounds::none(3), opts);
    if !report.converged {
        return Err(FitError::NotConverged(report));
    }
    let (cu, cv, radius) = (p[0], p[1], p[2].abs());
    let mut angles: Vec<f64> = problem
        .uv
        .iter()
        .map(|[u, v]| (v - cv).atan2(u - cu))
        .collect();
    angles.sort_by(f64::total_cmp);
    let mut gap = angles[0] + std::f64::consts::TAU - angles[angles.len() - 1];
    for w in angles.windows(2) {
        gap = gap.max(w[1] - w[0]);
    }
    let rms_distance = (report.rss / problem.uv.len() as f64).sqrt();
    Ok(CircleFit {
        circle: Circle {
            centre: to3(cu, cv),
            radius,
            normal: n,
        },
        plane,
        start,
        arc_rad: std::f64::consts::TAU - gap,
        report,
        rms_distance,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_abs_diff_eq;
    use exo_learning::rng::SplitMix64;

    fn sphere_points(c: Vector3<f64>, r: f64, n: usize, noise: f64, cap: f64) -> Vec<Vector3<f64>> {
        let mut g = SplitMix64::new(3);
        (0..n)
            .map(|_| {
                // Directions within `cap` rad of −z (a shoulder sphere is a cap, not a ball).
                let th = cap * g.uniform().sqrt();
                let ph = std::f64::consts::TAU * g.uniform();
                let d = Vector3::new(th.sin() * ph.cos(), th.sin() * ph.sin(), -th.cos());
                c + d * r + Vector3::new(g.normal(), g.normal(), g.normal()) * noise
            })
            .collect()
    }

    #[test]
    fn sphere_fits_recover_a_cap_with_noise() {
        let c = Vector3::new(0.3, -0.2, 0.1);
        let pts = sphere_points(c, 0.186, 400, 0.0008, 1.6);
        for kind in [SphereResidual::Algebraic, SphereResidual::Geometric] {
            let f = sphere_fit(&pts, None, None, kind, &LmOptions::default()).unwrap();
            assert!(f.report.converged);
            assert!(
                (f.sphere.centre - c).norm() < 2e-3,
                "{kind:?}: {:?}",
                f.sphere
            );
            assert_abs_diff_eq!(f.sphere.radius, 0.186, epsilon = 2e-3);
            assert!(f.rms_distance < 1.2 * 0.0008 * 3f64.sqrt());
        }
        // Exact points: exact answer from a poor start.
        let pts = sphere_points(c, 0.2, 50, 0.0, 2.5);
        let start = Sphere {
            centre: c + Vector3::new(0.05, 0.05, -0.05),
            radius: 0.1,
        };
        let f = sphere_fit(
            &pts,
            Some(start),
            None,
            SphereResidual::Geometric,
            &LmOptions::default(),
        )
        .unwrap();
        assert!((f.sphere.centre - c).norm() < 1e-9);
        assert_abs_diff_eq!(f.sphere.radius, 0.2, epsilon = 1e-9);
    }

    #[test]
    fn bounds_are_respected_and_reported() {
        let c = Vector3::new(0.0, 0.0, 0.0);
        let pts = sphere_points(c, 0.2, 100, 0.0, 2.0);
        let b = Bounds {
            lower: DVector::from_vec(vec![-1.0, -1.0, -1.0, 0.0]),
            upper: DVector::from_vec(vec![1.0, 1.0, 1.0, 0.15]),
        };
        let f = sphere_fit(
            &pts,
            None,
            Some(&b),
            SphereResidual::Geometric,
            &LmOptions::default(),
        )
        .unwrap();
        assert_eq!(f.report.at_bound, vec![0, 0, 0, 1]);
        assert!(f.sphere.radius <= 0.15 + 1e-12);
    }

    #[test]
    fn degenerate_inputs_are_errors() {
        let flat: Vec<_> = (0..20)
            .map(|i| Vector3::new((i as f64).cos(), (i as f64).sin(), 0.0))
            .collect();
        assert!(matches!(
            sphere_linear(&flat),
            Err(FitError::Degenerate(..))
        ));
        assert!(matches!(
            sphere_fit(
                &flat[..3],
                None,
                None,
                SphereResidual::Geometric,
                &LmOptions::default()
            ),
            Err(FitError::TooFewPoints { got: 3, need: 4 })
        ));
        let line: Vec<_> = (0..10)
            .map(|i| Vector3::new(i as f64, 2.0 * i as f64, 0.0))
            .collect();
        assert!(matches!(plane_fit(&line), Err(FitError::Degenerate(..))));
        assert!(matches!(
            circle_fit(&line, &LmOptions::default()),
            Err(FitError::Degenerate(..))
        ));
        let mut bad = flat.clone();
        bad[3].y = f64::NAN;
        assert_eq!(plane_fit(&bad), Err(FitError::NonFinite));
    }

    #[test]
    fn plane_fit_recovers_the_normal() {
        let mut g = SplitMix64::new(9);
        let n = Vector3::new(0.2, 0.9, -0.1).normalize();
        let e1 = n.cross(&Vector3::z()).normalize();
        let e2 = n.cross(&e1);
        let pts: Vec<_> = (0..300)
            .map(|_| {
                Vector3::new(1.0, 2.0, 3.0)
                    + e1 * (0.3 * g.normal())
                    + e2 * (0.2 * g.normal())
                    + n * (0.0005 * g.normal())
            })
            .collect();
        let p = plane_fit(&pts).unwrap().oriented(&Vector3::y());
        assert!((p.normal - n).norm() < 5e-3);
        assert_abs_diff_eq!(p.rms, 0.0005, epsilon = 1e-4);
        assert!(p.distance(&Vector3::new(1.0, 2.0, 3.0)).abs() < 1e-3);
    }

    #[test]
    fn circle_fit_on_short_arcs() {
        // A 100° arc: the chord start is biased (digest 000 §5.3.1), LM is not.
        let mut g = SplitMix64::new(5);
        let n = Vector3::new(0.3, -0.2, 0.93).normalize();
        let e1 = n.cross(&Vector3::x()).normalize();
        let e2 = n.cross(&e1);
        let c = Vector3::new(0.1, 0.4, -0.2);
        for (arc, tol) in [(100f64, 1.5e-3), (200.0, 1e-3), (360.0, 1e-3)] {
            let pts: Vec<_> = (0..200)
                .map(|i| {
                    let a = (arc.to_radians()) * i as f64 / 199.0;
                    c + (e1 * a.cos() + e2 * a.sin()) * 0.048
                        + Vector3::new(g.normal(), g.normal(), g.normal()) * 0.0008
                })
                .collect();
            let f = circle_fit(&pts, &LmOptions::default()).unwrap();
            assert!(
                (f.circle.centre - c).norm() < 3.0 * tol,
                "{arc}°: {:?}",
                f.circle
            );
            assert_abs_diff_eq!(f.circle.radius, 0.048, epsilon = tol);
            assert!(
                (f.arc_rad.to_degrees() - arc.min(360.0)).abs() < 6.0,
                "{}",
                f.arc_rad.to_degrees()
            );
            if arc < 180.0 {
                assert!(f.start.radius < 0.048 * 0.8, "chord start is biased low");
            }
        }
    }

    #[test]
    fn lm_reports_non_convergence() {
        let c = Vector3::zeros();
        let pts = sphere_points(c, 0.2, 100, 0.01, 2.0);
        let opts = LmOptions {
            max_iterations: 1,
            tol_x: 0.0,
            tol_fun: 0.0,
        };
        let start = Sphere {
            centre: Vector3::new(0.3, 0.3, 0.3),
            radius: 0.05,
        };
        assert!(matches!(
            sphere_fit(&pts, Some(start), None, SphereResidual::Geometric, &opts),
            Err(FitError::NotConverged(_))
        ));
    }
}
