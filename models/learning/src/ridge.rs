//! Ridge regression: the linear baseline a network is compared with.
//!
//! `y = W·x + b`, fitted by minimising `Σ‖y − W·x − b‖² + λ‖W‖²` (the intercept not
//! penalised): the inputs and outputs are centred, `W = Yᶜᵀ·Xᶜ·(Xᶜᵀ·Xᶜ + λI)⁻¹` by a Cholesky
//! solve, `b = ȳ − W·x̄`.

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

/// A fitted linear map.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Linear {
    /// Weights, one row of `inputs` per output.
    pub weights: Vec<Vec<f64>>,
    /// Intercept per output.
    pub bias: Vec<f64>,
    /// The ridge penalty it was fitted with.
    pub lambda: f64,
}

/// Why a fit failed.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum RidgeError {
    /// Shapes that do not make a regression.
    #[error("ridge: {0}")]
    Shape(String),
    /// The normal equations are not positive definite (λ = 0 and collinear inputs).
    #[error("ridge: singular normal equations (collinear inputs; use λ > 0)")]
    Singular,
}

impl Linear {
    /// Inputs.
    pub fn inputs(&self) -> usize {
        self.weights.first().map_or(0, |r| r.len())
    }

    /// Outputs.
    pub fn outputs(&self) -> usize {
        self.bias.len()
    }

    /// Output `o` for input `x` (missing inputs count as 0).
    pub fn predict_one(&self, x: &[f64], o: usize) -> f64 {
        let Some(row) = self.weights.get(o) else {
            return f64::NAN;
        };
        row.iter().zip(x).map(|(w, v)| w * v).sum::<f64>() + self.bias[o]
    }
}

/// Fits rows of `x` (n × `inputs`, flat) to rows of `y` (n × `outputs`, flat) with penalty
/// `lambda` ≥ 0.
pub fn fit(
    x: &[f64],
    y: &[f64],
    inputs: usize,
    outputs: usize,
    lambda: f64,
) -> Result<Linear, RidgeError> {
    if inputs == 0 || outputs == 0 {
        return Err(RidgeError::Shape("no inputs or no outputs".into()));
    }
    let n = x.len() / inputs;
    if n < 2 || x.len() != n * inputs || y.len() != n * outputs {
        return Err(RidgeError::Shape(format!(
            "{} inputs and {} outputs do not make rows of {inputs} and {outputs} (need ≥ 2 rows)",
            x.len(),
            y.len()
        )));
    }
    if !(lambda >= 0.0 && lambda.is_finite() && x.iter().chain(y).all(|v| v.is_finite())) {
        return Err(RidgeError::Shape(
            "λ must be finite and ≥ 0, the data finite".into(),
        ));
    }
    let xm = DMatrix::from_row_slice(n, inputs, x);
    let ym = DMatrix::from_row_slice(n, outputs, y);
    let xbar: DVector<f64> = xm.row_mean().transpose();
    let ybar: DVector<f64> = ym.row_mean().transpose();
    let mut xc = xm;
    for mut r in xc.row_iter_mut() {
        r -= xbar.transpose();
    }
    let mut yc = ym;
    for mut r in yc.row_iter_mut() {
        r -= ybar.transpose();
    }
    let mut gram = xc.transpose() * &xc;
    for i in 0..inputs {
        gram[(i, i)] += lambda;
    }
    let scale = (0..inputs).fold(0.0f64, |m, i| m.max(gram[(i, i)]));
    let chol = gram.cholesky().ok_or(RidgeError::Singular)?;
    // A pivot lost in rounding: the factorisation of a singular matrix can still "succeed".
    if (0..inputs).any(|i| chol.l_dirty()[(i, i)].powi(2) <= 1e-12 * scale) {
        return Err(RidgeError::Singular);
    }
    // inputs × outputs
    let w = chol.solve(&(xc.transpose() * yc));
    let bias = (0..outputs)
        .map(|o| ybar[o] - (0..inputs).map(|i| w[(i, o)] * xbar[i]).sum::<f64>())
        .collect();
    Ok(Linear {
        weights: (0..outputs)
            .map(|o| (0..inputs).map(|i| w[(i, o)]).collect())
            .collect(),
        bias,
        lambda,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_exact_line_is_recovered_without_penalty() {
        // y0 = 2 x0 − 3 x1 + 1, y1 = −x0 + 0.5
        let xs: Vec<[f64; 2]> = (0..20)
            .map(|i| [i as f64 * 0.3, ((i * 7) % 5) as f64])
            .collect();
        let x: Vec<f64> = xs.iter().flatten().copied().collect();
        let y: Vec<f64> = xs
            .iter()
            .flat_map(|v| [2.0 * v[0] - 3.0 * v[1] + 1.0, -v[0] + 0.5])
            .collect();
        let l = fit(&x, &y, 2, 2, 0.0).unwrap();
        assert!((l.weights[0][0] - 2.0).abs() < 1e-10 && (l.weights[0][1] + 3.0).abs() < 1e-10);
        assert!((l.bias[0] - 1.0).abs() < 1e-10 && (l.bias[1] - 0.5).abs() < 1e-10);
        assert!((l.predict_one(&[1.0, 1.0], 0) - 0.0).abs() < 1e-10);
    }

    #[test]
    fn the_penalty_shrinks_a_one_input_slope_by_the_closed_form() {
        // One centred input: w = Σxy / (Σx² + λ).
        let x = [-2.0, -1.0, 0.0, 1.0, 2.0];
        let y: Vec<f64> = x.iter().map(|v| 3.0 * v + 4.0).collect();
        let sxx: f64 = x.iter().map(|v| v * v).sum();
        let l = fit(&x, &y, 1, 1, 5.0).unwrap();
        assert!((l.weights[0][0] - 3.0 * sxx / (sxx + 5.0)).abs() < 1e-12);
        assert!(
            (l.bias[0] - 4.0).abs() < 1e-12,
            "the intercept is not penalised"
        );
    }

    #[test]
    fn bad_shapes_and_collinear_inputs_are_refused() {
        assert!(matches!(
            fit(&[1.0, 2.0, 3.0], &[1.0], 2, 1, 0.0),
            Err(RidgeError::Shape(_))
        ));
        let x = [1.0, 2.0, 2.0, 4.0, 3.0, 6.0];
        assert_eq!(
            fit(&x, &[1.0, 2.0, 3.0], 2, 1, 0.0),
            Err(RidgeError::Singular)
        );
        assert!(fit(&x, &[1.0, 2.0, 3.0], 2, 1, 1e-3).is_ok());
        assert!(matches!(
            fit(&[1.0, f64::NAN], &[1.0, 2.0], 1, 1, 0.0),
            Err(RidgeError::Shape(_))
        ));
    }
}
