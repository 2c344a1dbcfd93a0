//! Muscle-synergy extraction by non-negative matrix factorisation (digest 003 §9 \[X\]):
//! `A (n × m) ≈ H (n × k) · W (k × m)`, with `A ≥ 0` the normalised EMG envelopes (n samples,
//! m channels), the rows of `W` the synergies (unit norm after the fit) and the columns of `H`
//! their activations.
//!
//! - Solvers: Lee & Seung multiplicative updates for the Frobenius loss (the updates
//!   scikit-learn's `solver='mu'` applies, including its ε guard on zero denominators), and
//!   HALS (Cichocki & Phan 2009), column by column with an ε floor.
//! - Several restarts from seeded random starts; the lowest residual wins.
//! - Variance accounted for, uncentred: `VAF = 1 − ‖A − HW‖²_F / ‖A‖²_F`; the number of
//!   synergies is the smallest k with VAF ≥ 90 % unless one is set.
//!
//! Source: digest 003 §9; reference-implementations §5.2. Offline only: this module allocates.

use crate::rng::SplitMix64;
use nalgebra::DMatrix;

/// Why a factorisation could not run.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum NmfError {
    /// No samples or no channels.
    #[error("the data matrix is empty ({rows} × {cols})")]
    Empty {
        /// Samples.
        rows: usize,
        /// Channels.
        cols: usize,
    },
    /// A negative or non-finite entry.
    #[error("entry ({row}, {col}) = {value} is negative or not finite: NMF needs A ≥ 0")]
    BadEntry {
        /// Sample.
        row: usize,
        /// Channel.
        col: usize,
        /// The value.
        value: f64,
    },
    /// Every entry is zero.
    #[error("the data matrix is all zeros")]
    Zero,
    /// k outside 1..=min(n, m).
    #[error("k = {k} synergies is outside 1..={max}")]
    BadK {
        /// Asked.
        k: usize,
        /// Largest possible.
        max: usize,
    },
}

/// The update rule.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Solver {
    /// Lee & Seung multiplicative updates.
    Mu,
    /// Hierarchical alternating least squares.
    Hals,
}

/// Options of a fit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Options {
    /// Number of synergies.
    pub k: usize,
    /// Update rule.
    pub solver: Solver,
    /// Iteration cap per restart.
    pub max_iter: usize,
    /// Stop when the relative drop of the residual over 10 iterations is below this.
    pub tol: f64,
    /// Random restarts (≥ 1).
    pub restarts: usize,
    /// Seed of the random starts.
    pub seed: u64,
}

impl Options {
    /// Defaults for `k` synergies: HALS, 1000 iterations, tol 1e-6, 5 restarts, seed 1.
    pub fn new(k: usize) -> Self {
        Self {
            k,
            solver: Solver::Hals,
            max_iter: 1000,
            tol: 1e-6,
            restarts: 5,
            seed: 1,
        }
    }
}

/// A factorisation.
#[derive(Clone, Debug, PartialEq)]
pub struct Factorisation {
    /// Synergies, k × m, each row of unit Euclidean norm.
    pub w: DMatrix<f64>,
    /// Activations, n × k.
    pub h: DMatrix<f64>,
    /// Variance accounted for, 0..1.
    pub vaf: f64,
    /// Iterations of the winning restart.
    pub iterations: usize,
    /// Whether the winning restart met the tolerance before the cap.
    pub converged: bool,
    /// Which restart won (0-based).
    pub restart: usize,
}

/// The ε scikit-learn puts in zero denominators (`np.finfo(np.float32).eps`).
const MU_EPS: f64 = f32::EPSILON as f64;
/// Floor of HALS entries, so that no entry locks at zero.
const HALS_FLOOR: f64 = 1e-12;

/// Checks `a` for NMF.
pub fn check(a: &DMatrix<f64>) -> Result<(), NmfError> {
    if a.nrows() == 0 || a.ncols() == 0 {
        return Err(NmfError::Empty {
            rows: a.nrows(),
            cols: a.ncols(),
        });
    }
    for c in 0..a.ncols() {
        for r in 0..a.nrows() {
            let v = a[(r, c)];
            if !(v.is_finite() && v >= 0.0) {
                return Err(NmfError::BadEntry {
                    row: r,
                    col: c,
                    value: v,
                });
            }
        }
    }
    if a.iter().all(|v| *v == 0.0) {
        return Err(NmfError::Zero);
    }
    Ok(())
}

/// Squared Frobenius residual `‖A − HW‖²`.
pub fn residual2(a: &DMatrix<f64>, h: &DMatrix<f64>, w: &DMatrix<f64>) -> f64 {
    (a - h * w).norm_squared()
}

/// Variance accounted for, uncentred.
pub fn vaf(a: &DMatrix<f64>, h: &DMatrix<f64>, w: &DMatrix<f64>) -> f64 {
    1.0 - residual2(a, h, w) / a.norm_squared()
}

/// One multiplicative update of `H` then `W`, exactly as scikit-learn's `_fit_multiplicative_update`
/// with β = 2 (its `W` is our `H`, its `H` our `W`).
pub fn mu_step(a: &DMatrix<f64>, h: &mut DMatrix<f64>, w: &mut DMatrix<f64>) {
    let num = a * w.transpose();
    let den = &*h * (&*w * w.transpose());
    h.zip_zip_apply(&num, &den, |x, n, d| {
        *x *= n / if d == 0.0 { MU_EPS } else { d };
    });
    let num = h.transpose() * a;
    let den = (h.transpose() * &*h) * &*w;
    w.zip_zip_apply(&num, &den, |x, n, d| {
        *x *= n / if d == 0.0 { MU_EPS } else { d };
    });
}

/// One HALS sweep over the columns of `H`, then the rows of `W`.
pub fn hals_step(a: &DMatrix<f64>, h: &mut DMatrix<f64>, w: &mut DMatrix<f64>) {
    let k = w.nrows();
    let awt = a * w.transpose();
    let wwt = &*w * w.transpose();
    for r in 0..k {
        let d = wwt[(r, r)];
        if d <= 0.0 {
            continue;
        }
        let hw = &*h * wwt.column(r);
        for i in 0..h.nrows() {
            h[(i, r)] = (h[(i, r)] + (awt[(i, r)] - hw[i]) / d).max(HALS_FLOOR);
        }
    }
    let hta = h.transpose() * a;
    let hth = h.transpose() * &*h;
    for r in 0..k {
        let d = hth[(r, r)];
        if d <= 0.0 {
            continue;
        }
        let hw = hth.row(r) * &*w;
        for j in 0..w.ncols() {
            w[(r, j)] = (w[(r, j)] + (hta[(r, j)] - hw[j]) / d).max(HALS_FLOOR);
        }
    }
}

/// Factorises `a` with `opts`; `progress(restart, iteration)` is called every 10 iterations.
pub fn factorise(
    a: &DMatrix<f64>,
    opts: &Options,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<Factorisation, NmfError> {
    check(a)?;
    let (n, m) = a.shape();
    let max_k = n.min(m);
    if opts.k == 0 || opts.k > max_k {
        return Err(NmfError::BadK {
            k: opts.k,
            max: max_k,
        });
    }
    let k = opts.k;
    let scale = (a.mean() / k as f64).sqrt();
    let mut rng = SplitMix64::new(opts.seed);
    let mut best: Option<(f64, Factorisation)> = None;
    for restart in 0..opts.restarts.max(1) {
        let mut h = DMatrix::from_fn(n, k, |_, _| scale * (0.1 + rng.uniform()));
        let mut w = DMatrix::from_fn(k, m, |_, _| scale * (0.1 + rng.uniform()));
        let mut previous = residual2(a, &h, &w);
        let mut iterations = 0;
        let mut converged = false;
        while iterations < opts.max_iter {
            match opts.solver {
                Solver::Mu => mu_step(a, &mut h, &mut w),
                Solver::Hals => hals_step(a, &mut h, &mut w),
            }
            iterations += 1;
            if iterations % 10 == 0 {
                progress(restart, iterations);
                let e = residual2(a, &h, &w);
                if (previous - e) <= opts.tol * previous.max(f64::MIN_POSITIVE) {
                    converged = true;
                    break;
                }
                previous = e;
            }
        }
        let e = residual2(a, &h, &w);
        if best.as_ref().is_none_or(|(be, _)| e < *be) {
            normalise(&mut h, &mut w);
            let f = Factorisation {
                vaf: 1.0 - e / a.norm_squared(),
                w,
                h,
                iterations,
                converged,
                restart,
            };
            best = Some((e, f));
        }
    }
    best.map(|(_, f)| f).ok_or(NmfError::Zero)
}

/// Scales each synergy (row of `w`) to unit norm and its activation column by the inverse.
pub fn normalise(h: &mut DMatrix<f64>, w: &mut DMatrix<f64>) {
    for r in 0..w.nrows() {
        let norm = w.row(r).norm();
        if norm > 0.0 {
            w.row_mut(r).scale_mut(1.0 / norm);
            h.column_mut(r).scale_mut(norm);
        }
    }
}

/// One point of a VAF curve.
#[derive(Clone, Debug)]
pub struct CurvePoint {
    /// Synergies.
    pub k: usize,
    /// The fit.
    pub fit: Factorisation,
}

/// Fits k = 1..=k_max (each with `base`'s other options).
pub fn vaf_curve(
    a: &DMatrix<f64>,
    k_max: usize,
    base: &Options,
    progress: &mut dyn FnMut(usize, usize, usize),
) -> Result<Vec<CurvePoint>, NmfError> {
    let mut out = Vec::with_capacity(k_max);
    for k in 1..=k_max {
        let fit = factorise(a, &Options { k, ..*base }, &mut |r, i| progress(k, r, i))?;
        out.push(CurvePoint { k, fit });
    }
    Ok(out)
}

/// The smallest k whose VAF reaches `threshold`, else the largest k tried.
pub fn choose_k(curve: &[CurvePoint], threshold: f64) -> Option<usize> {
    curve
        .iter()
        .find(|p| p.fit.vaf >= threshold)
        .or(curve.last())
        .map(|p| p.k)
}

/// Matches the synergies of `b` to those of `a` (rows, same shape) by the permutation that
/// maximises the summed cosine similarity; returns, for each row of `a`, the matched row of
/// `b` and the cosine. Exhaustive over permutations (k ≤ 8).
pub fn match_synergies(a: &DMatrix<f64>, b: &DMatrix<f64>) -> Vec<(usize, f64)> {
    let k = a.nrows().min(b.nrows()).min(8);
    let cos = |i: usize, j: usize| {
        let (x, y) = (a.row(i), b.row(j));
        let d = x.norm() * y.norm();
        if d > 0.0 { x.dot(&y) / d } else { 0.0 }
    };
    let score = |p: &[usize]| p.iter().enumerate().map(|(i, j)| cos(i, *j)).sum::<f64>();
    let mut perm: Vec<usize> = (0..k).collect();
    let mut best = (score(&perm), perm.clone());
    // Heap's algorithm, iterative.
    let mut c = vec![0usize; k];
    let mut i = 0;
    while i < k {
        if c[i] < i {
            if i % 2 == 0 {
                perm.swap(0, i);
            } else {
                perm.swap(c[i], i);
            }
            let s = score(&perm);
            if s > best.0 {
                best = (s, perm.clone());
            }
            c[i] += 1;
            i = 0;
        } else {
            c[i] = 0;
            i += 1;
        }
    }
    best.1
        .iter()
        .enumerate()
        .map(|(i, j)| (*j, cos(i, *j)))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Known synergies and sparse, non-negative activations; `A = H W` plus noise.
    fn synthetic(noise: f64, seed: u64) -> (DMatrix<f64>, DMatrix<f64>) {
        let w = DMatrix::from_row_slice(
            3,
            6,
            &[
                0.9, 0.3, 0.0, 0.1, 0.0, 0.2, //
                0.0, 0.1, 0.8, 0.5, 0.0, 0.0, //
                0.1, 0.0, 0.0, 0.2, 0.9, 0.6,
            ],
        );
        let mut rng = SplitMix64::new(seed);
        let n = 600;
        let h = DMatrix::from_fn(n, 3, |i, r| {
            let t = i as f64 / 100.0;
            let phase = r as f64 * 2.1;
            ((t * (1.0 + 0.4 * r as f64) + phase).sin().max(0.0)).powi(2) + 0.05 * rng.uniform()
        });
        let mut a = &h * &w;
        a.apply(|x| *x = (*x + noise * rng.normal()).max(0.0));
        (a, w)
    }

    #[test]
    fn known_synergies_are_recovered_by_both_solvers() {
        let (a, w) = synthetic(0.01, 3);
        for solver in [Solver::Mu, Solver::Hals] {
            let f = factorise(
                &a,
                &Options {
                    solver,
                    max_iter: 3000,
                    ..Options::new(3)
                },
                &mut |_, _| {},
            )
            .unwrap();
            let m = match_synergies(&w, &f.w);
            for (j, c) in &m {
                assert!(*c >= 0.99, "{solver:?}: synergy → {j} cosine {c}");
            }
            assert!(f.vaf > 0.99, "{solver:?} VAF {}", f.vaf);
            for r in 0..3 {
                assert!((f.w.row(r).norm() - 1.0).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn vaf_rises_with_k_and_the_true_k_is_chosen() {
        let (a, _) = synthetic(0.005, 5);
        let curve = vaf_curve(&a, 5, &Options::new(1), &mut |_, _, _| {}).unwrap();
        for p in curve.windows(2) {
            assert!(p[1].fit.vaf >= p[0].fit.vaf - 1e-9);
        }
        assert!(curve[2].fit.vaf > 0.99);
        assert_eq!(choose_k(&curve, 0.995), Some(3));
    }

    #[test]
    fn the_residual_never_rises_under_multiplicative_updates() {
        let (a, _) = synthetic(0.02, 9);
        let mut rng = SplitMix64::new(1);
        let mut h = DMatrix::from_fn(a.nrows(), 3, |_, _| rng.uniform());
        let mut w = DMatrix::from_fn(3, a.ncols(), |_, _| rng.uniform());
        let mut e = residual2(&a, &h, &w);
        for _ in 0..200 {
            mu_step(&a, &mut h, &mut w);
            let e2 = residual2(&a, &h, &w);
            assert!(e2 <= e * (1.0 + 1e-12), "{e2} > {e}");
            e = e2;
        }
    }

    #[test]
    fn bad_input_is_refused_with_the_reason() {
        let a = DMatrix::from_row_slice(2, 2, &[1.0, -0.1, 0.0, 1.0]);
        assert!(matches!(
            factorise(&a, &Options::new(1), &mut |_, _| {}),
            Err(NmfError::BadEntry { row: 0, col: 1, .. })
        ));
        let z = DMatrix::<f64>::zeros(3, 2);
        assert_eq!(check(&z), Err(NmfError::Zero));
        let a = DMatrix::from_element(3, 2, 1.0);
        assert_eq!(
            factorise(&a, &Options::new(3), &mut |_, _| {}).unwrap_err(),
            NmfError::BadK { k: 3, max: 2 }
        );
    }

    #[test]
    fn matching_finds_a_permutation() {
        let a = DMatrix::from_row_slice(3, 3, &[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]);
        let b = DMatrix::from_row_slice(3, 3, &[0.0, 0.0, 2.0, 1.0, 0.1, 0.0, 0.0, 3.0, 0.0]);
        let m = match_synergies(&a, &b);
        assert_eq!(m.iter().map(|x| x.0).collect::<Vec<_>>(), vec![1, 2, 0]);
        assert!(m[1].1 == 1.0 && m[2].1 == 1.0 && m[0].1 > 0.99);
    }
}
