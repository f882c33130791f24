//! The per-step feasibility test of the unconstrained plan: one mat-vec and a bounds check,
//! written for the size it runs at (≈100 rows × 20 columns, every sample).

use super::settings::Bounds;
use nalgebra::DMatrix;

/// Rows are processed in blocks whose partial sums stay in registers; the plain column-by-column
/// form reloads and stores every output once per column, which dominated a step.
const BLOCK: usize = 16;

/// A dense matrix stored for a fast product at this size: column-major, rows padded with zeros
/// to a multiple of [`BLOCK`].
#[derive(Debug, Clone)]
pub(crate) struct BlockedMatrix {
    values: Vec<f64>,
    n_rows: usize,
    padded_rows: usize,
    n_cols: usize,
}

impl BlockedMatrix {
    pub fn new(matrix: &DMatrix<f64>) -> Self {
        let n_rows = matrix.nrows();
        let padded_rows = n_rows.div_ceil(BLOCK) * BLOCK;
        let n_cols = matrix.ncols();
        let mut values = vec![0.0; padded_rows * n_cols];
        for (col, column) in matrix.column_iter().enumerate() {
            values[col * padded_rows..col * padded_rows + n_rows].copy_from_slice(column.as_slice());
        }
        Self { values, n_rows, padded_rows, n_cols }
    }

    /// Rows of `out` past [`Self::n_rows`] (the padding) receive zeros.
    pub fn padded_rows(&self) -> usize {
        self.padded_rows
    }

    /// `out = M z`, with `out` of length [`Self::padded_rows`]. Each row is summed over the
    /// columns in order, whatever the instruction set, so the result is the same bits.
    pub fn product_into(&self, z: &[f64], out: &mut [f64]) {
        debug_assert_eq!(z.len(), self.n_cols);
        debug_assert_eq!(out.len(), self.padded_rows);
        blocked_product(&self.values, self.padded_rows, z, out);
    }

    pub fn n_rows(&self) -> usize {
        self.n_rows
    }
}

with_avx2! {
    /// [`BlockedMatrix::product_into`]'s loop, compiled for AVX2 as well: a step's products
    /// are bound by the number of instructions, which 256-bit lanes halve.
    fn blocked_product(values: &[f64], padded_rows: usize, z: &[f64], out: &mut [f64]) {
        for start in (0..padded_rows).step_by(BLOCK) {
            let mut acc = [0.0; BLOCK];
            for (col, &zc) in z.iter().enumerate() {
                let at = col * padded_rows + start;
                for (sum, value) in acc.iter_mut().zip(&values[at..at + BLOCK]) {
                    *sum += value * zc;
                }
            }
            out[start..start + BLOCK].copy_from_slice(&acc);
        }
    }
}

/// `w = M z` with `lo ≤ w ≤ hi` checked row by row.
#[derive(Debug, Clone)]
pub(crate) struct PlanCheck {
    matrix: BlockedMatrix,
    /// Padding rows are unbounded, so they never fail the check.
    lo: Vec<f64>,
    hi: Vec<f64>,
    w: Vec<f64>,
}

impl PlanCheck {
    /// `bounds` has one entry per row of `matrix`.
    pub fn new(matrix: &DMatrix<f64>, bounds: &[Bounds]) -> Self {
        let matrix = BlockedMatrix::new(matrix);
        let padding = matrix.padded_rows() - matrix.n_rows();
        let pad = |value: f64, f: fn(&Bounds) -> f64| {
            bounds.iter().map(f).chain(std::iter::repeat_n(value, padding)).collect()
        };
        Self {
            lo: pad(f64::NEG_INFINITY, |b| b.lo),
            hi: pad(f64::INFINITY, |b| b.hi),
            w: vec![0.0; matrix.padded_rows()],
            matrix,
        }
    }

    /// Computes `w = M z` and tells whether every row is within its bounds.
    pub fn evaluate(&mut self, z: &[f64]) -> bool {
        self.matrix.product_into(z, &mut self.w);
        let mut violated = false;
        for ((v, l), h) in self.w.iter().zip(&self.lo).zip(&self.hi) {
            violated |= (v < l) | (v > h);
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
            assert!(PlanCheck::new(&m, &tight).evaluate(&z), "row {row} on its bound");
        }
    }
}
