//! Non-negative least squares for small fixed problems: `min ‖Aᵀh − m‖₂` subject to `h ≥ 0`,
//! with the k × m matrix `A` fixed (the synergy matrix, one synergy per row) and a new `m`
//! (one frame of envelopes) each call.
//!
//! The active-set method of Lawson & Hanson (1974) in the normal-equation form of Bro & de Jong
//! (1997, "FNNLS"): the Gram matrix `A Aᵀ` is formed once at construction, so a frame costs
//! `k·m` multiply-adds for `A m` plus a few k × k Cholesky solves. Nothing allocates after
//! [`Nnls::new`]; `k ≤ MAX_K`, `m ≤ MAX_M`. Matches `scipy.optimize.nnls` (tests against
//! vectors from `tests/data/synergy_reference.py`).

/// Largest number of unknowns (synergies).
pub const MAX_K: usize = 8;
/// Largest number of equations (channels).
pub const MAX_M: usize = 16;

/// Why a problem could not be set up.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum NnlsError {
    /// `k` or `m` is zero or above the fixed maximum.
    #[error("NNLS size {k} × {m} outside 1..={MAX_K} × 1..={MAX_M}")]
    Size {
        /// Unknowns.
        k: usize,
        /// Equations.
        m: usize,
    },
    /// An entry of `A` is not finite.
    #[error("NNLS matrix has a non-finite entry")]
    NonFinite,
    /// A row of `A` is all zeros (that unknown would be undetermined).
    #[error("NNLS matrix row {0} is zero")]
    ZeroRow(usize),
}

/// A solver for one fixed `A`.
#[derive(Clone, Debug)]
pub struct Nnls {
    k: usize,
    m: usize,
    a: [[f64; MAX_M]; MAX_K],
    gram: [[f64; MAX_K]; MAX_K],
    tol: f64,
}

/// What one solve did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NnlsResult {
    /// Residual norm `‖Aᵀh − m‖₂`.
    pub residual: f64,
    /// Outer iterations (variables freed).
    pub iterations: u32,
    /// False when the iteration cap (3k) was reached; `h` is then the last feasible point.
    pub converged: bool,
}

impl Nnls {
    /// Sets up the solver for `a`, given as k rows of m values.
    pub fn new(a: &[&[f64]]) -> Result<Self, NnlsError> {
        let k = a.len();
        let m = a.first().map_or(0, |r| r.len());
        if k == 0 || k > MAX_K || m == 0 || m > MAX_M || a.iter().any(|r| r.len() != m) {
            return Err(NnlsError::Size { k, m });
        }
        let mut s = Self {
            k,
            m,
            a: [[0.0; MAX_M]; MAX_K],
            gram: [[0.0; MAX_K]; MAX_K],
            tol: 0.0,
        };
        for (i, row) in a.iter().enumerate() {
            if row.iter().any(|v| !v.is_finite()) {
                return Err(NnlsError::NonFinite);
            }
            if row.iter().all(|v| *v == 0.0) {
                return Err(NnlsError::ZeroRow(i));
            }
            s.a[i][..m].copy_from_slice(row);
        }
        let mut max_diag: f64 = 0.0;
        for i in 0..k {
            for j in 0..k {
                s.gram[i][j] = (0..m).map(|c| s.a[i][c] * s.a[j][c]).sum();
            }
            max_diag = max_diag.max(s.gram[i][i]);
        }
        s.tol = 10.0 * f64::EPSILON * max_diag * k as f64;
        Ok(s)
    }

    /// Unknowns.
    pub fn k(&self) -> usize {
        self.k
    }

    /// Equations.
    pub fn m(&self) -> usize {
        self.m
    }

    /// Solves for `m` (length `self.m()`), writing `h` (length `self.k()`). A non-finite `m`
    /// gives `h = 0` and a non-finite residual.
    pub fn solve(&self, m: &[f64], h: &mut [f64]) -> NnlsResult {
        let k = self.k;
        let mut rhs = [0.0; MAX_K];
        for (i, r) in rhs.iter_mut().enumerate().take(k) {
            *r = (0..self.m)
                .map(|c| self.a[i][c] * m.get(c).copied().unwrap_or(0.0))
                .sum();
        }
        let mut x = [0.0; MAX_K];
        let mut passive = [false; MAX_K];
        let mut iterations = 0;
        let mut converged = true;
        if rhs[..k].iter().all(|v| v.is_finite()) {
            loop {
                // Gradient of −½‖·‖²: w = A m − G x.
                let mut best = None;
                for j in 0..k {
                    if passive[j] {
                        continue;
                    }
                    let w = rhs[j] - (0..k).map(|i| self.gram[j][i] * x[i]).sum::<f64>();
                    if w > self.tol && best.is_none_or(|(_, bw)| w > bw) {
                        best = Some((j, w));
                    }
                }
                let Some((j, _)) = best else { break };
                if iterations >= 3 * k as u32 {
                    converged = false;
                    break;
                }
                iterations += 1;
                passive[j] = true;
                loop {
                    let s = self.solve_passive(&passive, &rhs);
                    if (0..k).all(|i| !passive[i] || s[i] > 0.0) {
                        x = s;
                        break;
                    }
                    // Step from x towards s until the first passive variable reaches zero.
                    let mut alpha = f64::INFINITY;
                    for i in 0..k {
                        if passive[i] && s[i] <= 0.0 {
                            alpha = alpha.min(x[i] / (x[i] - s[i]));
                        }
                    }
                    for i in 0..k {
                        x[i] += alpha * (s[i] - x[i]);
                        if passive[i] && x[i] <= self.tol {
                            passive[i] = false;
                            x[i] = 0.0;
                        }
                    }
                }
            }
        }
        let mut residual = 0.0;
        for c in 0..self.m {
            let fit: f64 = (0..k).map(|i| self.a[i][c] * x[i]).sum();
            residual += (fit - m.get(c).copied().unwrap_or(0.0)).powi(2);
        }
        for (o, v) in h.iter_mut().zip(&x[..k]) {
            *o = *v;
        }
        NnlsResult {
            residual: residual.sqrt(),
            iterations,
            converged,
        }
    }

    /// Unconstrained least squares on the passive set: `G_PP s_P = rhs_P`, `s` zero elsewhere
    /// (Cholesky; a pivot that vanishes drops its variable).
    // A textbook Cholesky: the index loops are the algorithm.
    #[allow(clippy::needless_range_loop)]
    fn solve_passive(&self, passive: &[bool; MAX_K], rhs: &[f64; MAX_K]) -> [f64; MAX_K] {
        let mut idx = [0usize; MAX_K];
        let mut n = 0;
        for (i, p) in passive.iter().enumerate().take(self.k) {
            if *p {
                idx[n] = i;
                n += 1;
            }
        }
        let mut l = [[0.0; MAX_K]; MAX_K];
        for r in 0..n {
            for c in 0..=r {
                let mut v = self.gram[idx[r]][idx[c]];
                for t in 0..c {
                    v -= l[r][t] * l[c][t];
                }
                if r == c {
                    l[r][r] = if v > self.tol { v.sqrt() } else { 0.0 };
                } else {
                    l[r][c] = if l[c][c] > 0.0 { v / l[c][c] } else { 0.0 };
                }
            }
        }
        let mut y = [0.0; MAX_K];
        for r in 0..n {
            let mut v = rhs[idx[r]];
            for t in 0..r {
                v -= l[r][t] * y[t];
            }
            y[r] = if l[r][r] > 0.0 { v / l[r][r] } else { 0.0 };
        }
        let mut z = [0.0; MAX_K];
        for r in (0..n).rev() {
            let mut v = y[r];
            for t in r + 1..n {
                v -= l[t][r] * z[t];
            }
            z[r] = if l[r][r] > 0.0 { v / l[r][r] } else { 0.0 };
        }
        let mut s = [0.0; MAX_K];
        for r in 0..n {
            s[idx[r]] = z[r];
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exact_non_negative_combination_is_recovered() {
        let a: [&[f64]; 3] = [
            &[1.0, 0.2, 0.0, 0.1],
            &[0.0, 1.0, 0.3, 0.0],
            &[0.1, 0.0, 1.0, 0.5],
        ];
        let s = Nnls::new(&a).unwrap();
        let h0 = [0.3, 0.0, 1.2];
        let m: Vec<f64> = (0..4)
            .map(|c| (0..3).map(|i| a[i][c] * h0[i]).sum())
            .collect();
        let mut h = [0.0; 3];
        let r = s.solve(&m, &mut h);
        assert!(r.converged && r.residual < 1e-12, "{r:?}");
        for (x, y) in h.iter().zip(h0) {
            assert!((x - y).abs() < 1e-12, "{h:?}");
        }
    }

    #[test]
    fn a_negative_direction_is_clamped_to_zero_with_the_kkt_conditions_met() {
        // m points against the second row: the optimum has h₁ = 0 and a non-negative gradient.
        let a: [&[f64]; 2] = [&[1.0, 0.0, 0.0], &[0.0, 1.0, 0.0]];
        let s = Nnls::new(&a).unwrap();
        let mut h = [9.0; 2];
        let r = s.solve(&[2.0, -1.0, 0.5], &mut h);
        assert_eq!(h, [2.0, 0.0]);
        assert!((r.residual - (1.0f64 + 0.25).sqrt()).abs() < 1e-12);
    }

    #[test]
    fn bad_problems_are_refused_and_bad_frames_give_zero() {
        assert!(matches!(Nnls::new(&[]), Err(NnlsError::Size { .. })));
        assert_eq!(
            Nnls::new(&[&[1.0, 0.0], &[0.0, 0.0]]).unwrap_err(),
            NnlsError::ZeroRow(1)
        );
        assert_eq!(
            Nnls::new(&[&[f64::NAN, 1.0]]).unwrap_err(),
            NnlsError::NonFinite
        );
        let s = Nnls::new(&[&[1.0, 1.0]]).unwrap();
        let mut h = [5.0];
        let r = s.solve(&[f64::NAN, 1.0], &mut h);
        assert_eq!(h, [0.0]);
        assert!(!r.residual.is_finite());
    }
}
