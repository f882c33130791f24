//! Least squares with a recorded outcome. Every solve goes through one triangular system
//! `R θ = z` equivalent to `min ‖Φθ − y‖`, obtained by QR of the regressors (Householder
//! reflections over blocks of rows, Givens rotations for a few added rows) or, in a sweep
//! whose Gram matrix allows it, by the nested Cholesky of [`super::nested`]; the triangular
//! system is then solved directly, or by a truncated SVD of `R` when the regressors are
//! (numerically) rank deficient.
//!
//! Conditioning is judged on column-equilibrated regressors (each column scaled to unit norm),
//! so the numbers do not depend on the units of the signals: an input in lb/min next to an
//! output in wt% is not "ill-conditioned" for that.

use super::orders::{Column, fill_row};
use super::solution::{Factor, FitStatus, LsSolution, SVD_CONDITION};
use crate::linalg::condition::equilibrated_condition;
use crate::linalg::qr::{BlockQr, GivensQr, pivoted_qr, split_augmented};
use crate::linalg::svd::jacobi_svd;
use crate::linalg::{dot, triangular};
use nalgebra::DMatrix;
use std::ops::Range;

/// `R θ = z`: a least-squares problem reduced to `p × p` (`r` row-major upper triangular).
#[derive(Debug, Clone)]
pub(crate) struct Triangular {
    pub r: Vec<f64>,
    pub z: Vec<f64>,
}

impl Triangular {
    pub fn n_params(&self) -> usize {
        self.z.len()
    }

    /// Householder QR (by blocks of rows) of the regressors `columns` against `y = series[0]`
    /// over `rows`; memory `O(p²)` whatever the number of rows. Every lag must be
    /// `≤ rows.start`.
    pub fn from_rows(columns: &[Column], series: &[&[f64]], rows: Range<usize>) -> Self {
        Self::from_augmented(&augmented_qr(columns, series, rows), columns.len())
    }

    /// `R` and `z` of an augmented triangle `[R z; 0 ρ]` (row-major, `(p + 1)²`).
    pub fn from_augmented(augmented: &[f64], p: usize) -> Self {
        let (r, z) = split_augmented(augmented, p + 1);
        Self { r, z }
    }

    /// The system of the first `n` columns: for regressors ordered so that a smaller model is
    /// a leading subset, the leading block of `R` is that model's `R`.
    pub fn leading(&self, n: usize) -> Self {
        let p = self.n_params();
        let mut r = vec![0.0; n * n];
        for i in 0..n {
            r[i * n + i..(i + 1) * n].copy_from_slice(&self.r[i * p + i..i * p + n]);
        }
        Self { r, z: self.z[..n].to_vec() }
    }

    /// Adds the equations of `rows` by Givens rotations.
    pub fn add_rows(self, columns: &[Column], series: &[&[f64]], rows: Range<usize>) -> Self {
        if rows.is_empty() {
            return self;
        }
        let mut qr = GivensQr::from_upper(&self.r, &self.z);
        add_rows(&mut qr, columns, series, rows);
        let (r, z) = qr.split();
        Self { r, z }
    }

    /// Solves `R θ = z`, by SVD when `R` is nearly singular; `n_rows` is the number of
    /// equations behind `R` (it sets the SVD cut-off).
    pub fn solve(self, n_rows: usize) -> LsSolution {
        let Self { r, z } = self;
        let p = z.len();
        // The column norms of R are those of Φ (Q is orthogonal).
        let norm2 = (0..p).map(|j| (0..=j).map(|i| r[i * p + j].powi(2)).sum::<f64>());
        let (condition, _) = equilibrated_condition(&r, p, norm2, None);
        let triangular = |condition: f64| {
            let mut theta = z.clone();
            triangular::solve_upper(&r, p, p, &mut theta);
            let status = FitStatus::of(p, p, condition);
            LsSolution { theta, status, condition, factor: Factor::Triangular { r: r.clone() } }
        };
        if condition.is_finite() && condition <= SVD_CONDITION {
            return triangular(condition);
        }
        // The minimum-norm solution of the unscaled problem, with numpy's `lstsq` cut-off, so
        // that undetermined splits (say between two proportional inputs) come out as numpy and
        // MATLAB give them: the trigger above is unit-free, the split follows the data's units.
        // Our Jacobi SVD, not nalgebra's, which gets exactly rank-deficient R wrong (see
        // `linalg::svd`).
        let cutoff_of = |sigma_max: f64| sigma_max * n_rows.max(p) as f64 * f64::EPSILON;
        let mut graded = r.clone();
        let mut qz = z.clone();
        let perm = pivoted_qr(&mut graded, p, &mut qz);
        let Some((w, q)) = jacobi_svd(&graded, p, &qz) else {
            // No convergence (never seen on finite data): a basic solution that drops the
            // columns with negligible pivots.
            let tol = cutoff_of((0..p).map(|i| r[i * p + i].abs()).fold(0.0, f64::max));
            let (theta, rank) = solve_upper_dropping(&r, &z, tol);
            let status = if rank < p { FitStatus::RankDeficient { rank } } else { FitStatus::IllConditioned };
            return LsSolution { theta, status, condition, factor: Factor::Triangular { r } };
        };
        let sigma: Vec<f64> = (0..p).map(|j| dot(&w[j * p..(j + 1) * p], &w[j * p..(j + 1) * p]).sqrt()).collect();
        let sigma_max = sigma.iter().copied().fold(0.0, f64::max);
        // numpy's lstsq cut-off: singular values below max(n, p)·ε·σ_max carry no information.
        let cutoff = cutoff_of(sigma_max);
        let sigma_inv: Vec<f64> = sigma.iter().map(|&s| if s > cutoff { 1.0 / s } else { 0.0 }).collect();
        let rank = sigma_inv.iter().filter(|s| **s > 0.0).count();
        // Right singular vectors u_j = w_j / σ_j of R P (rows permuted back to R's columns);
        // θ = Σ_j u_j q_j / σ_j.
        let mut v = DMatrix::zeros(p, p);
        let mut theta = vec![0.0; p];
        for j in (0..p).filter(|&j| sigma_inv[j] > 0.0) {
            for (k, wkj) in w[j * p..(j + 1) * p].iter().enumerate() {
                let i = perm[k];
                v[(i, j)] = wkj * sigma_inv[j];
                theta[i] += v[(i, j)] * q[j] * sigma_inv[j];
            }
        }
        let status = if rank < p { FitStatus::RankDeficient { rank } } else { FitStatus::IllConditioned };
        LsSolution { theta, status, condition, factor: Factor::Svd { v, sigma_inv } }
    }
}

/// Back substitution that sets the parameter of every pivot at most `tol` to zero; returns the
/// solution and the number of pivots kept.
fn solve_upper_dropping(r: &[f64], z: &[f64], tol: f64) -> (Vec<f64>, usize) {
    let p = z.len();
    let mut theta = vec![0.0; p];
    let mut kept = 0;
    for i in (0..p).rev() {
        let pivot = r[i * p + i];
        if pivot.abs() <= tol {
            continue;
        }
        kept += 1;
        let tail: f64 = (i + 1..p).map(|j| r[i * p + j] * theta[j]).sum();
        theta[i] = (z[i] - tail) / pivot;
    }
    (theta, kept)
}

/// Householder QR (by blocks of rows) of the regressors `columns` against `y = series[0]` over
/// `rows`: the augmented triangle `[R z; 0 ρ]`, row-major `(p + 1)²`. Every lag must be
/// `≤ rows.start`.
pub(crate) fn augmented_qr(columns: &[Column], series: &[&[f64]], rows: Range<usize>) -> Vec<f64> {
    let p = columns.len();
    let mut qr = BlockQr::new(p);
    let mut row = vec![0.0; p + 1];
    for k in rows {
        fill_row(columns, series, k, &mut row[..p]);
        row[p] = series[0][k];
        qr.push_row(&row);
    }
    qr.into_augmented()
}

fn add_rows(qr: &mut GivensQr, columns: &[Column], series: &[&[f64]], rows: Range<usize>) {
    let p = columns.len();
    let mut row = vec![0.0; p + 1];
    let y = series[0];
    for k in rows {
        fill_row(columns, series, k, &mut row[..p]);
        row[p] = y[k];
        qr.add_row(&mut row);
    }
}

/// Least squares of `y(k)` on `columns` for every `k` in `rows`, by QR.
pub(crate) fn solve_qr(columns: &[Column], series: &[&[f64]], rows: Range<usize>) -> LsSolution {
    let n_rows = rows.len();
    Triangular::from_rows(columns, series, rows).solve(n_rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn columns(n: usize) -> Vec<Column> {
        (1..=n).map(|signal| Column { signal, lag: 0, sign: 1.0 }).collect()
    }

    #[test]
    fn a_leading_block_plus_extra_rows_equals_a_direct_fit() {
        let x1: Vec<f64> = (0..40).map(|k| (k as f64 * 0.7).sin()).collect();
        let x2: Vec<f64> = (0..40).map(|k| (k as f64 * 0.3).cos()).collect();
        let y: Vec<f64> = x1.iter().zip(&x2).map(|(a, b)| a + b * b).collect();
        let series = [&y[..], &x1[..], &x2[..]];
        let cols = columns(2);
        let nested = Triangular::from_rows(&cols, &series, 10..40).leading(1).add_rows(&cols[..1], &series, 0..10);
        let direct = solve_qr(&cols[..1], &series, 0..40);
        assert!((nested.solve(40).theta[0] - direct.theta[0]).abs() < 1e-13);
    }

    #[test]
    fn proportional_regressors_split_their_effect_as_numpy_does() {
        // x2 = x1 / 10 (the paper's setpoints r2 = r1 / 10): the unscaled minimum-norm solution
        // gives θ2 = θ1 / 10, the pattern of the paper's Table 2.
        let x1: Vec<f64> = (0..60).map(|k| if (k / 15) % 2 == 0 { 3.0 } else { -3.0 }).collect();
        let x2: Vec<f64> = x1.iter().map(|v| v / 10.0).collect();
        let y: Vec<f64> = x1.iter().map(|v| 0.5 * v).collect();
        let series = [&y[..], &x1[..], &x2[..]];
        let fit = solve_qr(&columns(2), &series, 0..60);
        assert_eq!(fit.status, FitStatus::RankDeficient { rank: 1 });
        assert!((fit.theta[1] - fit.theta[0] / 10.0).abs() < 1e-12, "{:?}", fit.theta);
        assert!((fit.theta[0] + fit.theta[1] / 10.0 - 0.5).abs() < 1e-12, "{:?}", fit.theta);
    }

    #[test]
    fn the_basic_solution_drops_negligible_pivots() {
        let r = [2.0, 1.0, 0.0, 0.0];
        let (theta, kept) = solve_upper_dropping(&r, &[4.0, 0.0], 1e-12);
        assert_eq!((theta, kept), (vec![2.0, 0.0], 1));
    }

    #[test]
    fn a_zero_regressor_is_reported_not_divided_by() {
        let x1: Vec<f64> = (0..20).map(|k| k as f64).collect();
        let x2 = [0.0; 20];
        let y: Vec<f64> = x1.iter().map(|v| 3.0 * v).collect();
        let series = [&y[..], &x1[..], &x2[..]];
        let fit = solve_qr(&columns(2), &series, 0..20);
        assert_eq!(fit.status, FitStatus::RankDeficient { rank: 1 });
        assert!((fit.theta[0] - 3.0).abs() < 1e-12 && fit.theta[1] == 0.0, "{:?}", fit.theta);
        assert!(fit.inverse_gram().iter().all(|v| v.is_finite()));
    }
}
