//! Sufficient statistics of lagged regressions: every cross-product `Σ_k s_a(k−i) s_b(k−j)` of
//! a set of signals over a set of lags, computed in `O(N)` per signal pair and distinct lag
//! difference rather than per regressor pair.
//!
//! Moving both lags by one moves the summation window by one sample, so
//! `G(i, j) = G(i−1, j−1) + s_a(k0−i) s_b(k0−j) − s_a(k1−i) s_b(k1−j)` over rows `k0..k1`:
//! only the first row and column of each signal-pair block need full dot products.

use super::dense::dot;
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
        // The full dot products: the first row and column of each block, `(a, i, b, j, slot)`.
        let mut products: Vec<(usize, usize, usize, usize, usize)> = Vec::new();
        let mut blocks = vec![Vec::new(); n * n];
        for a in 0..n {
            for b in a..n {
                let (la, lb) = (lags[a].clone(), lags[b].clone());
                if la.is_empty() || lb.is_empty() {
                    continue;
                }
                let nb = lb.len();
                blocks[a * n + b] = vec![0.0; la.len() * nb];
                for (jj, j) in lb.clone().enumerate() {
                    products.push((a, la.start, b, j, jj));
                }
                // A signal with itself over the same lags: the first column is the first row.
                if a != b {
                    for (ii, i) in la.clone().enumerate().skip(1) {
                        products.push((a, i, b, lb.start, ii * nb));
                    }
                }
            }
        }
        // Summed over blocks of rows, every product of a block before the next: the lagged
        // windows of a signal overlap, so one block of it serves all its lags from cache.
        const BLOCK: usize = ROW_BLOCK;
        let mut sums = vec![0.0; products.len()];
        let mut c0 = k0;
        while c0 < k1 {
            let c1 = (c0 + BLOCK).min(k1);
            for (sum, &(a, i, b, j, _)) in sums.iter_mut().zip(&products) {
                *sum += dot(&series[a][c0 - i..c1 - i], &series[b][c0 - j..c1 - j]);
            }
            c0 = c1;
        }
        for (sum, &(a, _, b, _, slot)) in sums.iter().zip(&products) {
            blocks[a * n + b][slot] = *sum;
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shifted_recursion_matches_direct_sums() {
        let x: Vec<f64> = (0..40).map(|k| ((k * 7 % 11) as f64 - 5.0) * 0.3).collect();
        let z: Vec<f64> = (0..40).map(|k| (k as f64 * 0.9).sin()).collect();
        let series = [&x[..], &z[..]];
        let lags = vec![0..5, 2..6];
        let rows = 6..40;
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
}
