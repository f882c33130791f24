//! Sufficient statistics of lagged regressions: every cross-product `Σ_k s_a(k−i) s_b(k−j)` of
//! a set of signals over a set of lags, computed in `O(N)` per signal pair and distinct lag
//! difference rather than per regressor pair.
//!
//! Moving both lags by one moves the summation window by one sample, so
//! `G(i, j) = G(i−1, j−1) + s_a(k0−i) s_b(k0−j) − s_a(k1−i) s_b(k1−j)` over rows `k0..k1`:
//! only the first row and column of each signal-pair block need full dot products.
//!
//! The round-off model of a Gram summed this way ([`gram_round_off`], [`quadratic_scale`]) is
//! here too, next to the summation layout it describes: a change to the blocks, the tiles or
//! the lanes of [`dot`] must be matched there.

use crate::linalg::{DOT_LANES, dot};
use std::ops::Range;

/// The rows a cross-product is summed over at a time (see [`LaggedGram::new`]).
pub(crate) const ROW_BLOCK: usize = 2048;

pub(crate) struct LaggedGram {
    lags: Vec<Range<usize>>,
    /// Block `(a, b)` for `a ≤ b`, row-major `lags[a].len() × lags[b].len()`.
    blocks: Vec<Vec<f64>>,
}

impl LaggedGram {
    /// Cross-products over rows `rows` of the `series` at the lags `lags[s]` of each series;
    /// `rows.start` must be at least every lag used.
    pub fn new(series: &[&[f64]], lags: Vec<Range<usize>>, rows: Range<usize>) -> Self {
        let n = series.len();
        let (k0, k1) = (rows.start, rows.end);
        // The full sums: the first row of each block (`s_a` at its first lag against every lag
        // of `s_b`) and, for two different signals, its first column; one pass over the rows
        // for all the lags of each.
        let mut blocks = vec![Vec::new(); n * n];
        for a in 0..n {
            for b in a..n {
                let (la, lb) = (lags[a].clone(), lags[b].clone());
                if la.is_empty() || lb.is_empty() {
                    continue;
                }
                let nb = lb.len();
                let mut block = vec![0.0; la.len() * nb];
                let first_row = lagged_dots(series[a], la.start, series[b], lb.clone(), rows.clone());
                block[..nb].copy_from_slice(&first_row);
                if a != b && la.len() > 1 {
                    let first_column = lagged_dots(series[b], lb.start, series[a], la.start + 1..la.end, rows.clone());
                    for (ii, v) in first_column.into_iter().enumerate() {
                        block[(ii + 1) * nb] = v;
                    }
                }
                blocks[a * n + b] = block;
            }
        }
        for a in 0..n {
            for b in a..n {
                let (la, lb) = (lags[a].clone(), lags[b].clone());
                let (na, nb) = (la.len(), lb.len());
                if na == 0 || nb == 0 {
                    continue;
                }
                let (sa, sb) = (series[a], series[b]);
                let block = &mut blocks[a * n + b];
                if a == b {
                    for ii in 1..na {
                        block[ii * nb] = block[ii];
                    }
                }
                for ii in 1..na {
                    let i = la.start + ii;
                    for jj in 1..nb {
                        let j = lb.start + jj;
                        block[ii * nb + jj] =
                            block[(ii - 1) * nb + jj - 1] + sa[k0 - i] * sb[k0 - j] - sa[k1 - i] * sb[k1 - j];
                    }
                }
            }
        }
        Self { lags, blocks }
    }

    /// `Σ_k s_a(k−i) s_b(k−j)`; `i` and `j` must lie in the lag ranges given at construction.
    pub fn get(&self, a: usize, i: usize, b: usize, j: usize) -> f64 {
        let n = self.lags.len();
        let (a, i, b, j) = if a <= b { (a, i, b, j) } else { (b, j, a, i) };
        let nb = self.lags[b].len();
        self.blocks[a * n + b][(i - self.lags[a].start) * nb + (j - self.lags[b].start)]
    }
}

with_avx2! {
    /// `Σ_{k ∈ rows} x(k − x_lag) · z(k − l)` for every `l` in `z_lags`: one pass over the rows for
    /// a tile of lags at a time, each sample of `x` loaded once per tile and the tile's sums held in
    /// registers. Lags left over from whole tiles are plain dot products.
    ///
    /// Round-off: a tile's sum runs in two chains of [`SUB_BLOCK`]` / 2` terms, whose sums are
    /// added per block of [`ROW_BLOCK`] rows, the blocks then added; the chains and the block sum
    /// together are no longer than the partial sums of [`dot`] over a block, which is what
    /// [`gram_round_off`] assumes.
    pub(crate) fn lagged_dots(
        x: &[f64],
        x_lag: usize,
        z: &[f64],
        z_lags: Range<usize>,
        rows: Range<usize>,
    ) -> Vec<f64> => lagged_dots_tiled
}

/// Rows summed in registers before they join a lag's total.
pub(crate) const SUB_BLOCK: usize = 32;

#[inline(always)]
fn lagged_dots_tiled(x: &[f64], x_lag: usize, z: &[f64], z_lags: Range<usize>, rows: Range<usize>) -> Vec<f64> {
    let mut out = vec![0.0; z_lags.len()];
    let mut c0 = rows.start;
    while c0 < rows.end {
        let c1 = (c0 + ROW_BLOCK).min(rows.end);
        let mut at = 0;
        while out.len() - at >= 16 {
            add(&mut out[at..at + 16], &lag_tile::<16>(x, x_lag, z, z_lags.start + at, c0..c1));
            at += 16;
        }
        if out.len() - at >= 8 {
            add(&mut out[at..at + 8], &lag_tile::<8>(x, x_lag, z, z_lags.start + at, c0..c1));
            at += 8;
        }
        for (t, sum) in out.iter_mut().enumerate().skip(at) {
            let l = z_lags.start + t;
            *sum += dot(&x[c0 - x_lag..c1 - x_lag], &z[c0 - l..c1 - l]);
        }
        c0 = c1;
    }
    out
}

fn add(total: &mut [f64], block: &[f64]) {
    for (t, b) in total.iter_mut().zip(block) {
        *t += b;
    }
}

/// [`lagged_dots`] for the `T` lags `first..first + T`, in that order.
#[inline(always)]
fn lag_tile<const T: usize>(x: &[f64], x_lag: usize, z: &[f64], first: usize, rows: Range<usize>) -> [f64; T] {
    // The window of z a sample k needs, oldest first: z(k − first − T + 1 ..= k − first), so
    // position p holds lag first + T − 1 − p.
    let deepest = first + T - 1;
    let window = |k: usize| -> &[f64; T] { z[k - deepest..k - deepest + T].try_into().expect("T samples") };
    let mut total = [0.0; T];
    let mut k0 = rows.start;
    while k0 < rows.end {
        let k1 = (k0 + SUB_BLOCK).min(rows.end);
        let (mut even, mut odd) = ([0.0; T], [0.0; T]);
        let mut k = k0;
        while k + 1 < k1 {
            let (x0, w0) = (x[k - x_lag], window(k));
            let (x1, w1) = (x[k + 1 - x_lag], window(k + 1));
            for p in 0..T {
                even[p] += x0 * w0[p];
                odd[p] += x1 * w1[p];
            }
            k += 2;
        }
        if k < k1 {
            let (x0, w0) = (x[k - x_lag], window(k));
            for p in 0..T {
                even[p] += x0 * w0[p];
            }
        }
        for p in 0..T {
            total[p] += even[p] + odd[p];
        }
        k0 = k1;
    }
    total.reverse();
    total
}

/// The margin of [`gram_round_off`] over its model of independent rounding errors, which
/// leaves out the constants of each step.
const ROUND_OFF_UNITS: f64 = 16.0;

/// The relative round-off `γ` of a quadratic form in a Gram of `p` columns over `n_rows`:
/// `yᵀy − 2θᵀΦᵀy + θᵀΦᵀΦθ` is known to `γ s²` with [`quadratic_scale`] `s`.
///
/// A Gram entry is summed over blocks of [`ROW_BLOCK`] rows, the blocks then added, and within
/// a block in running sums no longer than [`DOT_LANES`] partial sums of the block's
/// rows would be (a dot product's lanes, or [`lagged_dots`]'s chains and sub-block
/// totals): its rounding errors grow like the square root of the terms per partial sum plus
/// that of the number of blocks, not like `√N`; the lag recursion, the factorisation and the
/// form itself add sums of about `p` terms, `√p` more.
pub(crate) fn gram_round_off(n_rows: usize, p: usize) -> f64 {
    let n = n_rows as f64;
    let per_lane = (n.min(ROW_BLOCK as f64) / DOT_LANES as f64).sqrt();
    let blocks = (n / ROW_BLOCK as f64).sqrt();
    ROUND_OFF_UNITS * f64::EPSILON * (per_lane + blocks + (p as f64 + 1.0).sqrt())
}

/// `s = ‖y‖ + (Σ θ_j² ‖φ_j‖²)^½`, the scale of `‖y − Φθ‖²`'s round-off in the Gram form.
///
/// Each Gram entry's error is about `γ ‖φ_i‖ ‖φ_j‖`; were all of them aligned, the form's
/// error would reach `γ (‖y‖ + Σ |θ_j| ‖φ_j‖)²`, but rounding errors are independent and add
/// in quadrature (Higham's rule of thumb), which the ℓ2 sum states. Measured errors lie one to
/// four orders of magnitude below `γ s²`.
pub(crate) fn quadratic_scale(yy: f64, theta: &[f64], norm2: impl Iterator<Item = f64>) -> f64 {
    yy.sqrt() + theta.iter().zip(norm2).map(|(t, n)| t * t * n).sum::<f64>().sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shifted_recursion_matches_direct_sums() {
        let x: Vec<f64> = (0..90).map(|k| ((k * 7 % 11) as f64 - 5.0) * 0.3).collect();
        let z: Vec<f64> = (0..90).map(|k| (k as f64 * 0.9).sin()).collect();
        let series = [&x[..], &z[..]];
        // Enough lags for whole tiles of lagged_dots in the first row and column.
        let lags = vec![0..19, 2..29];
        let rows = 29..90;
        let gram = LaggedGram::new(&series, lags.clone(), rows.clone());
        for a in 0..2 {
            for b in 0..2 {
                for i in lags[a].clone() {
                    for j in lags[b].clone() {
                        let direct: f64 = rows.clone().map(|k| series[a][k - i] * series[b][k - j]).sum();
                        let got = gram.get(a, i, b, j);
                        assert!((got - direct).abs() < 1e-12, "({a},{i})x({b},{j}): {got} vs {direct}");
                    }
                }
            }
        }
    }

    #[test]
    fn lagged_dots_equal_direct_sums_for_tiles_leftovers_and_several_row_blocks() {
        let n = ROW_BLOCK + 300;
        let x: Vec<f64> = (0..n).map(|k| ((k * 13 % 17) as f64 - 8.0) * 0.25).collect();
        let z: Vec<f64> = (0..n).map(|k| (k as f64 * 0.37).cos() + 0.1).collect();
        for n_lags in [1, 7, 8, 15, 16, 27, 40] {
            let z_lags = 3..3 + n_lags;
            let rows = 45..n;
            let got = lagged_dots(&x, 2, &z, z_lags.clone(), rows.clone());
            assert_eq!(got.len(), n_lags);
            for (l, sum) in z_lags.zip(&got) {
                let direct: f64 = rows.clone().map(|k| x[k - 2] * z[k - l]).sum();
                assert!(
                    (sum - direct).abs() < 1e-11 * direct.abs().max(1.0),
                    "{n_lags} lags, lag {l}: {sum} vs {direct}"
                );
            }
            #[cfg(target_arch = "x86_64")]
            assert_eq!(
                lagged_dots_tiled(&x, 2, &z, 3..3 + n_lags, rows.clone()),
                got,
                "the AVX2 build gives the same bits"
            );
        }
    }
}
