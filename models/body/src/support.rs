//! Centre of pressure from foot load cells and the support polygon (digest 003 §3.2, §3.5).

/// A load cell's position on the platform, m, world frame (x, y).
pub type CellPosition = [f64; 2];

/// Default load-cell layout, m, world frame (x, y): four per foot at the corners of the
/// thesis's support polygon in x (heel −0.05, toe +0.15), feet centred at y = ±0.10 m; order
/// right foot heel-out, heel-in, toe-out, toe-in, then the left foot likewise.
pub const LOAD_CELL_POSITIONS: [CellPosition; 8] = [
    [-0.05, -0.13],
    [-0.05, -0.07],
    [0.15, -0.13],
    [0.15, -0.07],
    [-0.05, 0.13],
    [-0.05, 0.07],
    [0.15, 0.13],
    [0.15, 0.07],
];

/// Centre of pressure `Σ p_i F_i / Σ F_i` (eq. 1.39), m, and the total vertical force, N.
/// `None` when the total load is below `min_load_n` (a foot lifted, a sensor lost): the CoP is
/// undefined there and the caller must hold its last value and say so.
///
/// ```
/// use exo_body::support::centre_of_pressure;
/// let cells = [[0.0, 0.0], [0.2, 0.0]];
/// let (cop, fz) = centre_of_pressure(&cells, &[100.0, 300.0], 10.0).unwrap();
/// assert!((cop[0] - 0.15).abs() < 1e-12 && fz == 400.0);
/// ```
pub fn centre_of_pressure(
    cells: &[CellPosition],
    force_n: &[f64],
    min_load_n: f64,
) -> Option<([f64; 2], f64)> {
    let mut total = 0.0;
    let mut mx = 0.0;
    let mut my = 0.0;
    for (p, f) in cells.iter().zip(force_n) {
        total += f;
        mx += p[0] * f;
        my += p[1] * f;
    }
    if !(total > min_load_n) || !mx.is_finite() || !my.is_finite() {
        return None;
    }
    Some(([mx / total, my / total], total))
}

/// The sagittal support polygon of double support: an axis-aligned box, m, world frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SupportBox {
    /// Heel edge, m (thesis: −0.05).
    pub x_min: f64,
    /// Toe edge, m (thesis: +0.15).
    pub x_max: f64,
    /// Right edge, m (thesis: −0.03).
    pub y_min: f64,
    /// Left edge, m (thesis: +0.03).
    pub y_max: f64,
}

impl SupportBox {
    /// The thesis's double-support polygon: x ∈ [−0.05, 0.15] m, y ∈ [−0.03, 0.03] m.
    pub const THESIS: SupportBox = SupportBox {
        x_min: -0.05,
        x_max: 0.15,
        y_min: -0.03,
        y_max: 0.03,
    };

    /// Signed distance of `x` to the nearest sagittal edge, m: positive inside, negative outside.
    pub fn margin_x(&self, x: f64) -> f64 {
        (x - self.x_min).min(self.x_max - x)
    }

    /// Whether `x` lies inside the sagittal extent (NaN is outside).
    pub fn contains_x(&self, x: f64) -> bool {
        (self.x_min..=self.x_max).contains(&x)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unloaded_cells_give_no_centre_of_pressure() {
        let cells = [[0.0, 0.0], [0.1, 0.0]];
        assert!(centre_of_pressure(&cells, &[1.0, 1.0], 10.0).is_none());
        assert!(centre_of_pressure(&cells, &[f64::NAN, 100.0], 10.0).is_none());
    }

    #[test]
    fn margin_is_signed_and_nan_is_outside() {
        let b = SupportBox::THESIS;
        assert!((b.margin_x(0.05) - 0.1).abs() < 1e-12);
        assert!((b.margin_x(0.17) + 0.02).abs() < 1e-12);
        assert!(!b.contains_x(f64::NAN));
        assert!(b.contains_x(0.0));
    }
}
