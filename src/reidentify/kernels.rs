//! The per-sample kernels of the row fit: residuals, the Gram matrix with its products and
//! the residual's sum of squares in one blocked pass, dot products and sums over a fit's rows.
//! Each is written once for independent lanes (so the loop vectorises and no long chain of
//! dependent additions bounds it; the dot product is the crate's one, `linalg::dot`) and
//! compiled twice by `with_avx2!`, plain and for AVX2, the variant chosen at run time: the
//! results are the same bit for bit.

use nalgebra::{DMatrix, DVector};

use crate::linalg::{dispatched_dot, dot};
use crate::signal::Samples;

with_avx2! {
    /// `r = target − Σ gains_j x_j − offset` on `rows` (other entries are left as they are);
    /// in two variants like every kernel here.
    pub(super) fn fill_residual(
        residual: &mut [f64],
        target: &[f64],
        free: &[usize],
        gains: &[f64],
        offset: f64,
        x: &[Vec<f64>],
        rows: &Samples,
    ) => fill_residual_lanes
}

#[inline(always)]
fn fill_residual_lanes(
    residual: &mut [f64],
    target: &[f64],
    free: &[usize],
    gains: &[f64],
    offset: f64,
    x: &[Vec<f64>],
    rows: &Samples,
) {
    for run in rows.runs() {
        let r = &mut residual[run.clone()];
        for (r, t) in r.iter_mut().zip(&target[run.clone()]) {
            *r = t - offset;
        }
        for &j in free {
            let g = gains[j];
            for (r, x) in r.iter_mut().zip(&x[j][run.clone()]) {
                *r -= g * x;
            }
        }
    }
}

/// Rows per block of [`products`]: every column's block stays in the first-level cache while
/// all of its products are taken.
pub(super) const BLOCK: usize = 512;

/// The columns whose products [`products`] takes, handed over a block of at most [`BLOCK`]
/// rows at a time, so that some can be computed for the block alone instead of stored whole.
pub(super) trait ColumnBlocks {
    /// How many columns there are.
    fn width(&self) -> usize;
    /// Every column's values at samples `start..end`; blocks come in increasing order.
    fn block(&mut self, start: usize, end: usize) -> Vec<&[f64]>;
}

with_avx2! {
    /// The Gram matrix of `columns` and a constant (last), their products with `residual`, and
    /// `Σ r²`, on `rows`, in one blocked pass.
    pub(super) fn products(
        columns: &mut dyn ColumnBlocks,
        residual: &[f64],
        rows: &Samples,
    ) -> (DMatrix<f64>, DVector<f64>, f64) => products_portable
}

#[inline(always)]
fn products_portable(
    columns: &mut dyn ColumnBlocks,
    residual: &[f64],
    rows: &Samples,
) -> (DMatrix<f64>, DVector<f64>, f64) {
    let m = columns.width();
    let mut gram = DMatrix::<f64>::zeros(m + 1, m + 1);
    let mut gradient = DVector::<f64>::zeros(m + 1);
    let mut rss = 0.0;
    let blocks = rows.runs().iter().flat_map(|run| run.clone().step_by(BLOCK).map(move |start| (start, run.end)));
    for (start, run_end) in blocks {
        let end = (start + BLOCK).min(run_end);
        let block = columns.block(start, end);
        let r = &residual[start..end];
        rss += dot(r, r);
        gradient[m] += sum_lanes(r);
        for a in 0..m {
            let xa = block[a];
            gradient[a] += dot(xa, r);
            gram[(m, a)] += sum_lanes(xa);
            for b in a..m {
                gram[(b, a)] += dot(xa, block[b]);
            }
        }
    }
    gram[(m, m)] = rows.len() as f64;
    gram.fill_upper_triangle_with_lower_triangle();
    (gram, gradient, rss)
}

with_avx2! {
    /// `Σ a_k`, vectorised like [`dispatched_dot`].
    pub(super) fn sum(a: &[f64]) -> f64 => sum_lanes
}

#[inline(always)]
fn sum_lanes(a: &[f64]) -> f64 {
    let mut partial = [0.0; 8];
    let chunks = a.chunks_exact(8);
    let tail: f64 = chunks.remainder().iter().sum();
    for x in chunks {
        for i in 0..8 {
            partial[i] += x[i];
        }
    }
    partial.iter().sum::<f64>() + tail
}

/// `Σ_{k ∈ rows} a[k] b[k]`, one vectorised product per run.
pub(super) fn dot_on(a: &[f64], b: &[f64], rows: &Samples) -> f64 {
    rows.runs().iter().map(|run| dispatched_dot(&a[run.clone()], &b[run.clone()])).sum()
}

/// `Σ_{k ∈ rows} a[k]`.
pub(super) fn sum_on(a: &[f64], rows: &Samples) -> f64 {
    rows.runs().iter().map(|run| sum(&a[run.clone()])).sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Columns stored over every sample.
    struct Stored<'c>(Vec<&'c [f64]>);

    impl ColumnBlocks for Stored<'_> {
        fn width(&self) -> usize {
            self.0.len()
        }

        fn block(&mut self, start: usize, end: usize) -> Vec<&[f64]> {
            self.0.iter().map(|column| &column[start..end]).collect()
        }
    }

    #[test]
    fn the_products_chosen_at_run_time_equal_the_portable_ones_bit_for_bit() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        // Lengths that leave every remainder of the eight lanes, and more than one block.
        let n = 2 * BLOCK + 13;
        let mut series = || (0..n).map(|_| rng.random::<f64>() - 0.5).collect::<Vec<f64>>();
        let (a, b, r) = (series(), series(), series());
        let mut columns = Stored(vec![&a[..], &b[..]]);
        let runs = [0..n, 5..n - 3, 7..7 + 5].map(Samples::range);
        let holed =
            Samples::clean(&(0..n).map(|k| (BLOCK - 3..BLOCK + 40).contains(&k) || k % 97 == 0).collect::<Vec<_>>());
        for rows in runs.into_iter().chain([holed]) {
            let whole = rows.runs()[0].clone();
            let x = &a[whole];
            assert_eq!(sum(x).to_bits(), sum_lanes(x).to_bits());
            assert_eq!(products(&mut columns, &r, &rows), products_portable(&mut columns, &r, &rows));
            let (mut wide, mut portable) = (vec![0.0; n], vec![0.0; n]);
            let x = vec![a.clone(), b.clone()];
            fill_residual(&mut wide, &r, &[0, 1], &[0.3, -1.7], 0.25, &x, &rows);
            fill_residual_lanes(&mut portable, &r, &[0, 1], &[0.3, -1.7], 0.25, &x, &rows);
            assert_eq!(wide, portable);
            // Every product reads the set's samples alone.
            let (gram, gradient, rss) = products(&mut columns, &r, &rows);
            let (ga, gb, gr) = (rows.gather(&a), rows.gather(&b), rows.gather(&r));
            let close = |x: f64, want: f64| (x - want).abs() <= 1e-9 * want.abs().max(1.0);
            assert!(close(rss, gr.iter().map(|v| v * v).sum()));
            assert!(close(gradient[0], ga.iter().zip(&gr).map(|(x, r)| x * r).sum()));
            assert!(close(gram[(1, 0)], ga.iter().zip(&gb).map(|(x, z)| x * z).sum()));
            assert!(close(gram[(2, 1)], gb.iter().sum()) && gram[(2, 2)] == rows.len() as f64);
        }
    }
}
