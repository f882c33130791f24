//! Least squares with a recorded outcome: the normal equations when they are safe, Givens QR
//! when they are not, a truncated SVD when the regressors are (numerically) rank deficient.
//!
//! Every path works on column-equilibrated regressors (each column scaled to unit norm), so
//! the condition numbers reported and compared below do not depend on the units of the
//! signals: an input in lb/min next to an output in wt% is not "ill-conditioned" for that.

use super::dense::{self, GivensQr};
use super::orders::{Column, fill_row};
use nalgebra::DMatrix;
use std::ops::Range;

/// The normal equations are used only when the condition number of the equilibrated Gram
/// matrix is at most this (about 1e5 for the regressors themselves): their solution then
/// loses at most ~6 of 16 digits, well inside what a fit of noisy data can resolve.
pub(crate) const GRAM_CONDITION_LIMIT: f64 = 1e10;

/// Above this condition number of the equilibrated regressors a fit is reported as
/// [`FitStatus::IllConditioned`]: a relative change of 1e-6 in the data may then move the
/// parameters by 100 %.
pub const ILL_CONDITIONED: f64 = 1e6;

/// Beyond this condition estimate QR's triangular solve is replaced by an SVD that can drop the
/// directions the data do not determine.
const SVD_CONDITION: f64 = 1e10;

/// How a least-squares fit came out. The parameters are usable in every case; the status says
/// how far to trust them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum FitStatus {
    /// Condition number of the equilibrated regressors at most [`ILL_CONDITIONED`].
    Solved,
    /// Solved by QR, but the regressors are nearly collinear: predictions are fine, individual
    /// parameters (and their standard errors) are poorly determined.
    IllConditioned,
    /// Some parameter combinations are not determined by the data at all; `rank` of them are.
    /// The minimum-norm solution (truncated SVD) is returned.
    RankDeficient { rank: usize },
}

/// The outcome of one solve, parameters in the order of the columns it was given.
#[derive(Debug, Clone)]
pub(crate) struct LsSolution {
    pub theta: Vec<f64>,
    pub status: FitStatus,
    /// Condition estimate of the column-equilibrated regressor matrix, when already known.
    condition: Option<f64>,
    factor: Factor,
}

#[derive(Debug, Clone)]
enum Factor {
    /// `Gs = L Lᵀ` with `Gs = D G D`.
    Cholesky {
        l: Vec<f64>,
        gs: Vec<f64>,
        scale: Vec<f64>,
    },
    /// `Φ = Q R` (R unscaled).
    Qr { r: Vec<f64> },
    /// `R D = U Σ Vᵀ`; `sigma_inv` is zero for dropped directions.
    Svd {
        v: DMatrix<f64>,
        sigma_inv: Vec<f64>,
        scale: Vec<f64>,
    },
}

impl LsSolution {
    pub fn n_params(&self) -> usize {
        self.theta.len()
    }

    /// Condition estimate of the column-equilibrated regressors (the square root of that of
    /// their Gram matrix on the normal-equation path).
    pub fn condition(&self) -> f64 {
        match (&self.condition, &self.factor) {
            (Some(c), _) => *c,
            (None, Factor::Cholesky { l, gs, .. }) => {
                gram_condition(l, gs, self.n_params(), self.n_params()).sqrt()
            }
            // The QR and SVD paths always compute their condition.
            (None, _) => f64::NAN,
        }
    }

    /// `(ΦᵀΦ)⁻¹` (a pseudo-inverse when rank deficient), in column order: times σ² it is the
    /// covariance of the parameters.
    pub fn inverse_gram(&self) -> DMatrix<f64> {
        let p = self.n_params();
        match &self.factor {
            Factor::Cholesky { l, scale, .. } => {
                let mut out = DMatrix::zeros(p, p);
                for j in 0..p {
                    let mut e = vec![0.0; p];
                    e[j] = 1.0;
                    dense::solve_lower(l, p, p, &mut e);
                    dense::solve_lower_transposed(l, p, p, &mut e);
                    for i in 0..p {
                        out[(i, j)] = scale[i] * e[i] * scale[j];
                    }
                }
                out
            }
            Factor::Qr { r } => {
                let mut out = DMatrix::zeros(p, p);
                for j in 0..p {
                    let mut e = vec![0.0; p];
                    e[j] = 1.0;
                    dense::solve_upper_transposed(r, p, p, &mut e);
                    dense::solve_upper(r, p, p, &mut e);
                    for i in 0..p {
                        out[(i, j)] = e[i];
                    }
                }
                out
            }
            Factor::Svd {
                v,
                sigma_inv,
                scale,
            } => {
                let mut out = DMatrix::zeros(p, p);
                for i in 0..p {
                    for j in 0..p {
                        let s: f64 = (0..p)
                            .map(|k| v[(i, k)] * sigma_inv[k] * sigma_inv[k] * v[(j, k)])
                            .sum();
                        out[(i, j)] = scale[i] * s * scale[j];
                    }
                }
                out
            }
        }
    }
}

/// A Cholesky factor of an equilibrated Gram matrix whose leading blocks solve nested models.
///
/// For regressors ordered so that each smaller model is a leading subset of the columns, the
/// factor of a leading block of `G` is the leading block of the factor of `G`: one
/// factorisation serves a whole order sweep.
pub(crate) struct GramFactor {
    p: usize,
    l: Vec<f64>,
    gs: Vec<f64>,
    scale: Vec<f64>,
    factored: usize,
    /// Set when the whole factor is well conditioned; every leading block then is too (the
    /// eigenvalues of a principal block interlace those of the matrix).
    all_blocks_fine: bool,
}

impl GramFactor {
    /// Equilibrates and factors the `p × p` Gram matrix (row-major).
    pub fn new(gram: &[f64], p: usize) -> Self {
        let scale: Vec<f64> = (0..p)
            .map(|i| {
                let d = gram[i * p + i];
                if d > 0.0 { 1.0 / d.sqrt() } else { 1.0 }
            })
            .collect();
        let mut gs = vec![0.0; p * p];
        for i in 0..p {
            for j in 0..p {
                gs[i * p + j] = scale[i] * gram[i * p + j] * scale[j];
            }
        }
        let mut l = gs.clone();
        let factored = dense::cholesky_in_place(&mut l, p, 1.0 / GRAM_CONDITION_LIMIT);
        let mut factor = Self {
            p,
            l,
            gs,
            scale,
            factored,
            all_blocks_fine: false,
        };
        if factored == p {
            factor.all_blocks_fine = factor.gram_condition(p) <= GRAM_CONDITION_LIMIT;
        }
        factor
    }

    fn gram_condition(&self, n: usize) -> f64 {
        gram_condition(&self.l, &self.gs, self.p, n)
    }

    /// Solves the model made of the first `n` columns, given `Φᵀy` for those columns; `None` when
    /// the block is too ill-conditioned for the normal equations (the caller then uses QR).
    pub fn solve_leading(&self, n: usize, rhs: &[f64]) -> Option<LsSolution> {
        if n == 0 || n > self.factored {
            return None;
        }
        let cond = if self.all_blocks_fine {
            None
        } else {
            Some(self.gram_condition(n))
        };
        if let Some(c) = cond
            && !(c <= GRAM_CONDITION_LIMIT)
        {
            return None;
        }
        let p = self.p;
        let mut theta: Vec<f64> = rhs[..n]
            .iter()
            .zip(&self.scale)
            .map(|(b, s)| b * s)
            .collect();
        dense::solve_lower(&self.l, p, n, &mut theta);
        dense::solve_lower_transposed(&self.l, p, n, &mut theta);
        theta.iter_mut().zip(&self.scale).for_each(|(t, s)| *t *= s);
        let leading = |m: &[f64]| {
            let mut block = vec![0.0; n * n];
            for i in 0..n {
                block[i * n..(i + 1) * n].copy_from_slice(&m[i * p..i * p + n]);
            }
            block
        };
        Some(LsSolution {
            theta,
            status: FitStatus::Solved,
            condition: cond.map(f64::sqrt),
            factor: Factor::Cholesky {
                l: leading(&self.l),
                gs: leading(&self.gs),
                scale: self.scale[..n].to_vec(),
            },
        })
    }
}

/// Least squares of `y(k)` on the `columns` for every `k` in `rows`, by Givens QR: memory
/// `O(p²)` whatever the number of rows. Every lag must be `≤ rows.start`.
pub(crate) fn solve_qr(columns: &[Column], series: &[&[f64]], rows: Range<usize>) -> LsSolution {
    let p = columns.len();
    let mut qr = GivensQr::new(p);
    let mut row = vec![0.0; p + 1];
    let y = series[0];
    for k in rows.clone() {
        fill_row(columns, series, k, &mut row[..p]);
        row[p] = y[k];
        qr.add_row(&mut row);
    }
    let w = qr.width();
    let full = qr.factor();
    let mut r = vec![0.0; p * p];
    for i in 0..p {
        r[i * p..(i + 1) * p].copy_from_slice(&full[i * w..i * w + p]);
    }
    let z: Vec<f64> = (0..p).map(|i| full[i * w + p]).collect();
    solve_triangular_or_svd(r, z, rows.len())
}

fn solve_triangular_or_svd(r: Vec<f64>, z: Vec<f64>, n_rows: usize) -> LsSolution {
    let p = z.len();
    // The column norms of R are those of Φ (Q is orthogonal).
    let scale: Vec<f64> = (0..p)
        .map(|j| {
            let norm = (0..=j).map(|i| r[i * p + j].powi(2)).sum::<f64>().sqrt();
            if norm > 0.0 { 1.0 / norm } else { 1.0 }
        })
        .collect();
    let mut rs = r.clone();
    for i in 0..p {
        for j in i..p {
            rs[i * p + j] *= scale[j];
        }
    }
    let norm1 = (0..p)
        .map(|j| (0..=j).map(|i| rs[i * p + j].abs()).sum::<f64>())
        .fold(0.0, f64::max);
    let condition = norm1
        * dense::inverse_norm1_estimate(
            p,
            |x| dense::solve_upper(&rs, p, p, x),
            |x| dense::solve_upper_transposed(&rs, p, p, x),
        );
    let triangular = |condition: f64| {
        let mut theta = z.clone();
        dense::solve_upper(&r, p, p, &mut theta);
        let status = if condition > ILL_CONDITIONED {
            FitStatus::IllConditioned
        } else {
            FitStatus::Solved
        };
        LsSolution {
            theta,
            status,
            condition: Some(condition),
            factor: Factor::Qr { r: r.clone() },
        }
    };
    if condition.is_finite() && condition <= SVD_CONDITION {
        return triangular(condition);
    }
    let matrix = DMatrix::from_row_slice(p, p, &rs);
    // nalgebra's own default tolerance (5ε): with ε itself its implicit-shift SVD of a 2 × 2
    // block with one tiny entry returned wrong factors (nalgebra 0.34.2).
    let svd = matrix
        .clone()
        .try_svd(true, true, 5.0 * f64::EPSILON, 1000 * p.max(1));
    let Some((u, sigma, v_t)) = svd.and_then(|svd| Some((svd.u?, svd.singular_values, svd.v_t?)))
    else {
        // The SVD did not converge (never seen on finite data): keep the QR solution, flagged.
        return triangular(f64::INFINITY);
    };
    let reconstruction = &u * DMatrix::from_diagonal(&sigma) * &v_t - &matrix;
    if !(reconstruction.amax() <= 1e-10 * matrix.amax().max(f64::MIN_POSITIVE)) {
        // A wrong decomposition would give a wrong minimum-norm solution; QR's is at least exact
        // on the directions the data determine.
        return triangular(f64::INFINITY);
    }
    let sigma_max = sigma.iter().copied().fold(0.0, f64::max);
    // numpy's lstsq cut-off: singular values below max(n, p)·ε·σ_max carry no information.
    let cutoff = sigma_max * n_rows.max(p) as f64 * f64::EPSILON;
    let sigma_inv: Vec<f64> = sigma
        .iter()
        .map(|&s| if s > cutoff { 1.0 / s } else { 0.0 })
        .collect();
    let rank = sigma_inv.iter().filter(|s| **s > 0.0).count();
    let sigma_min_kept = sigma
        .iter()
        .copied()
        .filter(|s| *s > cutoff)
        .fold(f64::INFINITY, f64::min);
    let v = v_t.transpose();
    let mut theta = vec![0.0; p];
    for k in 0..p {
        let coeff = sigma_inv[k] * (0..p).map(|i| u[(i, k)] * z[i]).sum::<f64>();
        for (j, t) in theta.iter_mut().enumerate() {
            *t += v[(j, k)] * coeff;
        }
    }
    theta.iter_mut().zip(&scale).for_each(|(t, s)| *t *= s);
    let (status, condition) = if rank < p {
        (
            FitStatus::RankDeficient { rank },
            sigma_max / sigma_min_kept,
        )
    } else {
        let c = sigma_max / sigma_min_kept;
        (
            if c > ILL_CONDITIONED {
                FitStatus::IllConditioned
            } else {
                FitStatus::Solved
            },
            c,
        )
    };
    LsSolution {
        theta,
        status,
        condition: Some(condition),
        factor: Factor::Svd {
            v,
            sigma_inv,
            scale,
        },
    }
}

/// 1-norm condition estimate of the leading `n × n` block of an equilibrated Gram `gs` whose
/// lower factor is `l` (both with `stride`).
fn gram_condition(l: &[f64], gs: &[f64], stride: usize, n: usize) -> f64 {
    let norm = (0..n)
        .map(|j| (0..n).map(|i| gs[i * stride + j].abs()).sum::<f64>())
        .fold(0.0, f64::max);
    let solve = |x: &mut [f64]| {
        dense::solve_lower(l, stride, n, x);
        dense::solve_lower_transposed(l, stride, n, x);
    };
    norm * dense::inverse_norm1_estimate(n, solve, solve)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn columns(n: usize) -> Vec<Column> {
        (1..=n)
            .map(|signal| Column {
                signal,
                lag: 0,
                sign: 1.0,
            })
            .collect()
    }

    #[test]
    fn qr_and_normal_equations_agree_on_a_well_posed_problem() {
        let x1: Vec<f64> = (0..50).map(|k| (k as f64 * 0.37).sin()).collect();
        let x2: Vec<f64> = (0..50).map(|k| (k as f64 * 0.11).cos() * 3.0).collect();
        let y: Vec<f64> = x1
            .iter()
            .zip(&x2)
            .enumerate()
            .map(|(k, (a, b))| 2.0 * a - 0.5 * b + 1e-3 * (k as f64).sin())
            .collect();
        let series = [&y[..], &x1[..], &x2[..]];
        let qr = solve_qr(&columns(2), &series, 0..50);
        assert_eq!(qr.status, FitStatus::Solved);
        let gram = [
            dense::dot(&x1, &x1),
            dense::dot(&x1, &x2),
            dense::dot(&x2, &x1),
            dense::dot(&x2, &x2),
        ];
        let rhs = [dense::dot(&x1, &y), dense::dot(&x2, &y)];
        let chol = GramFactor::new(&gram, 2)
            .solve_leading(2, &rhs)
            .expect("well conditioned");
        for (a, b) in qr.theta.iter().zip(&chol.theta) {
            assert!((a - b).abs() < 1e-12, "{a} vs {b}");
        }
        let (ga, gb) = (qr.inverse_gram(), chol.inverse_gram());
        assert!((ga - gb).abs().max() < 1e-12);
    }

    #[test]
    fn collinear_regressors_give_a_rank_deficient_minimum_norm_solution() {
        let x1: Vec<f64> = (0..30).map(|k| (k as f64 * 0.5).sin()).collect();
        let x2 = x1.clone();
        let y: Vec<f64> = x1.iter().map(|v| 2.0 * v).collect();
        let series = [&y[..], &x1[..], &x2[..]];
        let fit = solve_qr(&columns(2), &series, 0..30);
        assert_eq!(fit.status, FitStatus::RankDeficient { rank: 1 });
        // The minimum-norm split of the coefficient 2 between two equal columns is 1 and 1.
        assert!(
            (fit.theta[0] - 1.0).abs() < 1e-10 && (fit.theta[1] - 1.0).abs() < 1e-10,
            "{:?}",
            fit.theta
        );
        let gram = [dense::dot(&x1, &x1); 4];
        assert!(
            GramFactor::new(&gram, 2)
                .solve_leading(2, &[0.0, 0.0])
                .is_none()
        );
    }

    #[test]
    fn a_zero_regressor_is_reported_not_divided_by() {
        let x1: Vec<f64> = (0..20).map(|k| k as f64).collect();
        let x2 = vec![0.0; 20];
        let y: Vec<f64> = x1.iter().map(|v| 3.0 * v).collect();
        let series = [&y[..], &x1[..], &x2[..]];
        let fit = solve_qr(&columns(2), &series, 0..20);
        assert_eq!(fit.status, FitStatus::RankDeficient { rank: 1 });
        assert!(
            (fit.theta[0] - 3.0).abs() < 1e-12 && fit.theta[1] == 0.0,
            "{:?}",
            fit.theta
        );
        assert!(fit.inverse_gram().iter().all(|v| v.is_finite()));
    }
}
