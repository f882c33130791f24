//! The per-step feasibility test of the unconstrained plan: one mat-vec and a bounds check,
//! written for the size it runs at (≈100 rows × 20 columns, every sample).

use super::settings::Bounds;
use nalgebra::DMatrix;

/// Rows are processed in blocks whose partial sums stay in registers; the plain column-by-column
/// form reloads and stores every output once per column, which dominated a step.
const BLOCK: usize = 8;

/// `w = M z` with `lo ≤ w ≤ hi` checked row by row.
#[derive(Debug, Clone)]
pub(crate) struct PlanCheck {
    /// `M` column-major, rows padded with zeros to a multiple of [`BLOCK`].
    matrix: Vec<f64>,
    padded_rows: usize,
    n_cols: usize,
    /// Padding rows are unbounded, so they never fail the check.
    lo: Vec<f64>,
    hi: Vec<f64>,
    w: Vec<f64>,
}

impl PlanCheck {
    /// `bounds` has one entry per row of `matrix`.
    pub fn new(matrix: &DMatrix<f64>, bounds: &[Bounds]) -> Self {
        let rows = matrix.nrows();
        let padded_rows = rows.div_ceil(BLOCK) * BLOCK;
        let n_cols = matrix.ncols();
        let mut padded = vec![0.0; padded_rows * n_cols];
        for (col, column) in matrix.column_iter().enumerate() {
            padded[col * padded_rows..col * padded_rows + rows].copy_from_slice(column.as_slice());
        }
        let pad = |value: f64, f: fn(&Bounds) -> f64| {
            bounds
                .iter()
                .map(f)
                .chain(std::iter::repeat_n(value, padded_rows - rows))
                .collect()
        };
        Self {
            matrix: padded,
            padded_rows,
            n_cols,
            lo: pad(f64::NEG_INFINITY, |b| b.lo),
            hi: pad(f64::INFINITY, |b| b.hi),
            w: vec![0.0; padded_rows],
        }
    }

    /// Computes `w = M z` and tells whether every row is within its bounds.
    pub fn evaluate(&mut self, z: &[f64]) -> bool {
        debug_assert_eq!(z.len(), self.n_cols);
        let mut violated = false;
        for start in (0..self.padded_rows).step_by(BLOCK) {
            let mut acc = [0.0; BLOCK];
            for (col, &zc) in z.iter().enumerate() {
                let at = col * self.padded_rows + start;
                for (sum, value) in acc.iter_mut().zip(&self.matrix[at..at + BLOCK]) {
                    *sum += value * zc;
                }
            }
            let (lo, hi) = (
                &self.lo[start..start + BLOCK],
                &self.hi[start..start + BLOCK],
            );
            for ((v, l), h) in acc.iter().zip(lo).zip(hi) {
                violated |= (v < l) | (v > h);
            }
            self.w[start..start + BLOCK].copy_from_slice(&acc);
        }
        !violated
    }

    /// The `w` of the last [`Self::evaluate`] (padding rows excluded from meaning, not length).
    pub fn w(&self) -> &[f64] {
        &self.w
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DVector;

    #[test]
    fn evaluate_equals_the_dense_product_and_checks_every_bound() {
        let rows = 21; // not a multiple of the block
        let m = DMatrix::from_fn(rows, 5, |i, j| ((i * 7 + j * 3) % 11) as f64 - 5.0);
        let z = [0.5, -1.0, 2.0, 0.25, -0.75];
        let expected = &m * DVector::from_column_slice(&z);
        let loose = vec![Bounds::symmetric(1e6); rows];
        let mut check = PlanCheck::new(&m, &loose);
        assert!(check.evaluate(&z));
        for (got, want) in check.w().iter().zip(expected.iter()) {
            assert!((got - want).abs() < 1e-12);
        }
        for row in [0, 8, rows - 1] {
            let mut tight = loose.clone();
            tight[row] = Bounds::new(expected[row] + 1e-9, f64::INFINITY);
            assert!(!PlanCheck::new(&m, &tight).evaluate(&z), "row {row}");
            tight[row] = Bounds::new(f64::NEG_INFINITY, expected[row]);
            assert!(
                PlanCheck::new(&m, &tight).evaluate(&z),
                "row {row} on its bound"
            );
        }
    }
}
