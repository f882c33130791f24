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

    /// The first `out.len()` rows of `M z`, the same bits as [`Self::product_into`] gives them.
    pub fn leading_product_into(&self, z: &[f64], out: &mut [f64]) {
        debug_assert_eq!(z.len(), self.n_cols);
        // Each sum stays in a register: the moves are few, and adding into `out` column by
        // column would wait on a store and a load at every column.
        for (row, sum) in out.iter_mut().enumerate() {
            let column_entries = self.values[row..].iter().step_by(self.padded_rows);
            *sum = column_entries.zip(z).fold(0.0, |acc, (value, zc)| acc + value * zc);
        }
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

/// `w = M z` with `lo ≤ w ≤ hi` checked row by row, of which only the first `leading` rows
/// (the moves) are needed when the check passes.
///
/// Most steps of a loop move `z` a little from where the last full product found every row
/// well inside its bounds. Since `|M_r z − M_r z₀| ≤ ‖M_r‖₁ ‖z − z₀‖∞`, such a step is
/// feasible without the other rows' products: one distance against `reach`, the largest move
/// of `z` no row's slack can be used up by. The decision and the moves are those the full
/// product gives, bit for bit.
#[derive(Debug, Clone)]
pub(crate) struct PlanCheck {
    matrix: BlockedMatrix,
    /// Padding rows are unbounded, so they never fail the check.
    lo: Vec<f64>,
    hi: Vec<f64>,
    w: Vec<f64>,
    leading: usize,
    /// `‖M_r‖₁` of each row.
    row_norms: Vec<f64>,
    /// The `z` of the last full product.
    reference: Vec<f64>,
    /// How far (∞-norm) `z` may be from `reference` with every row still within its bounds; 0
    /// until a full product passes.
    reach: f64,
}

impl PlanCheck {
    /// `bounds` has one entry per row of `matrix`; the first `leading` rows are the ones
    /// [`Self::leading`] returns.
    pub fn new(matrix: &DMatrix<f64>, bounds: &[Bounds], leading: usize) -> Self {
        let row_norms = matrix.row_iter().map(|row| row.iter().map(|v| v.abs()).sum()).collect();
        let matrix = BlockedMatrix::new(matrix);
        let padding = matrix.padded_rows() - matrix.n_rows();
        let pad = |value: f64, f: fn(&Bounds) -> f64| {
            bounds.iter().map(f).chain(std::iter::repeat_n(value, padding)).collect()
        };
        Self {
            lo: pad(f64::NEG_INFINITY, |b| b.lo),
            hi: pad(f64::INFINITY, |b| b.hi),
            w: vec![0.0; matrix.padded_rows()],
            leading: leading.min(matrix.n_rows()),
            row_norms,
            reference: vec![0.0; matrix.n_cols],
            reach: 0.0,
            matrix,
        }
    }

    /// Tells whether every row of `M z` is within its bounds, and leaves the moves for
    /// [`Self::leading`].
    pub fn evaluate(&mut self, z: &[f64]) -> bool {
        let distance = z.iter().zip(&self.reference).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        if distance < self.reach {
            self.matrix.leading_product_into(z, &mut self.w[..self.leading]);
            return true;
        }
        self.matrix.product_into(z, &mut self.w);
        let mut violated = false;
        for ((v, l), h) in self.w.iter().zip(&self.lo).zip(&self.hi) {
            violated |= (v < l) | (v > h);
        }
        self.reach = if violated { 0.0 } else { self.reach_from(z) };
        self.reference.copy_from_slice(z);
        !violated
    }

    /// The reach around `z`, whose full product just passed. Each row's slack is shrunk by
    /// more than the rounding of the two products it compares (each within `n ε ‖M_r‖₁ ‖z‖∞`
    /// for `n` columns; the reach is at most `‖z‖∞`, so `‖z‖∞` at most doubles within it), so
    /// that what the bound calls feasible the full product would have too.
    fn reach_from(&self, z: &[f64]) -> f64 {
        let scale = z.iter().fold(0.0, |m: f64, v| m.max(v.abs()));
        let rounding = 4.0 * z.len() as f64 * f64::EPSILON;
        let rows = self.w.iter().zip(&self.lo).zip(&self.hi).zip(&self.row_norms);
        let reach = rows
            .map(|(((&w, &lo), &hi), &norm)| {
                let slack = (hi - w).min(w - lo) * (1.0 - 1e-9) - rounding * norm * scale;
                if norm == 0.0 { f64::INFINITY } else { slack / norm }
            })
            .fold(scale, f64::min);
        reach.max(0.0)
    }

    /// The first `leading` rows of the last [`Self::evaluate`]'s `M z`.
    pub fn leading(&self) -> &[f64] {
        &self.w[..self.leading]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DVector;
    use proptest::prelude::*;

    #[test]
    fn evaluate_equals_the_dense_product_and_checks_every_bound() {
        let rows = 21; // not a multiple of the block
        let m = DMatrix::from_fn(rows, 5, |i, j| ((i * 7 + j * 3) % 11) as f64 - 5.0);
        let z = [0.5, -1.0, 2.0, 0.25, -0.75];
        let expected = &m * DVector::from_column_slice(&z);
        let loose = vec![Bounds::symmetric(1e6); rows];
        let mut check = PlanCheck::new(&m, &loose, rows);
        assert!(check.evaluate(&z));
        for (got, want) in check.leading().iter().zip(expected.iter()) {
            assert!((got - want).abs() < 1e-12);
        }
        for row in [0, 8, rows - 1] {
            let mut tight = loose.clone();
            tight[row] = Bounds::new(expected[row] + 1e-9, f64::INFINITY);
            assert!(!PlanCheck::new(&m, &tight, 2).evaluate(&z), "row {row}");
            tight[row] = Bounds::new(f64::NEG_INFINITY, expected[row]);
            assert!(PlanCheck::new(&m, &tight, 2).evaluate(&z), "row {row} on its bound");
        }
    }

    /// Whether every row of the full product is within bounds, and its leading rows.
    fn full_check(matrix: &BlockedMatrix, bounds: &[Bounds], z: &[f64], leading: usize) -> (bool, Vec<f64>) {
        let mut w = vec![0.0; matrix.padded_rows()];
        matrix.product_into(z, &mut w);
        let feasible = bounds.iter().zip(&w).all(|(b, v)| b.lo <= *v && *v <= b.hi);
        (feasible, w[..leading].to_vec())
    }

    proptest! {
        /// Along a walk of `z` that wanders in and out of the feasible set, in small and large
        /// steps, the screened check decides as the full product does and gives its moves bit
        /// for bit.
        #[test]
        fn the_screen_decides_and_moves_as_the_full_product(
            entries in prop::collection::vec(-3.0..3.0f64, 19 * 6),
            start in prop::collection::vec(-1.0..1.0f64, 6),
            steps in prop::collection::vec((prop::collection::vec(-1.0..1.0f64, 6), 0u8..4), 1..60),
            width in 0.5..20.0f64,
        ) {
            let m = DMatrix::from_row_slice(19, 6, &entries);
            let bounds: Vec<Bounds> = (0..19).map(|r| Bounds::new(-width - r as f64 * 0.1, width)).collect();
            let blocked = BlockedMatrix::new(&m);
            let mut check = PlanCheck::new(&m, &bounds, 3);
            let mut z = start;
            for (direction, size) in steps {
                let step = [1e-4, 1e-2, 0.3, 3.0][size as usize];
                for (v, d) in z.iter_mut().zip(&direction) {
                    *v += step * d;
                }
                let (feasible, moves) = full_check(&blocked, &bounds, &z, 3);
                prop_assert_eq!(check.evaluate(&z), feasible);
                if feasible {
                    prop_assert_eq!(check.leading().iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                        moves.iter().map(|v| v.to_bits()).collect::<Vec<_>>());
                }
            }
        }
    }
}
