//! What a least-squares solve gives back, whichever path it took: the parameters, a
//! [`FitStatus`], the condition estimate, and the factor the covariance is computed from; with
//! the condition thresholds that choose the path and the status.

use super::kept::KeptBasis;
use crate::linalg::cholesky::COLLINEAR_PIVOT;
use crate::linalg::triangular::{solve_upper, solve_upper_transposed};
use nalgebra::DMatrix;

/// The normal equations are used only when the condition number of the equilibrated Gram
/// matrix is at most this (1e5 for the regressors themselves). Their error, relative to the
/// statistical standard error of the parameters, is then about `ε · κ(Φ) · SNR`: below 1e-4 of a
/// standard error for any signal-to-noise ratio under 1e6. Worse blocks are refactored by QR.
/// It is the reciprocal of the Cholesky's collinearity cut-off: a kept column's pivot is at
/// least that.
pub(crate) const GRAM_CONDITION_LIMIT: f64 = 1.0 / COLLINEAR_PIVOT;

/// Above this condition number of the equilibrated regressors a fit is reported as
/// [`FitStatus::IllConditioned`]: a relative change of 1e-6 in the data may then move the
/// parameters by 100 %.
pub const ILL_CONDITIONED: f64 = 1e6;

/// Beyond this condition estimate the triangular solve is replaced by an SVD that can drop the
/// directions the data do not determine.
pub(crate) const SVD_CONDITION: f64 = 1e10;

/// How a least-squares fit came out. The parameters are usable in every case; the status says
/// how far to trust them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum FitStatus {
    /// Condition number of the equilibrated regressors at most [`ILL_CONDITIONED`].
    Solved,
    /// The regressors are nearly collinear: predictions are fine, individual parameters (and
    /// their standard errors) are poorly determined.
    IllConditioned,
    /// Some parameter combinations are not determined by the data at all; `rank` of them are.
    /// The minimum-norm solution (truncated SVD, numpy's `lstsq` cut-off) is returned.
    RankDeficient {
        /// The parameter combinations the data determine.
        rank: usize,
    },
}

impl FitStatus {
    /// The status of a solve that kept `rank` of `p` directions, with the condition estimate of
    /// the kept ones.
    pub(crate) fn of(rank: usize, p: usize, condition: f64) -> Self {
        if rank < p {
            FitStatus::RankDeficient { rank }
        } else if condition > ILL_CONDITIONED {
            FitStatus::IllConditioned
        } else {
            FitStatus::Solved
        }
    }
}

/// The outcome of one solve, parameters in the order of the columns it was given.
#[derive(Debug, Clone)]
pub(crate) struct LsSolution {
    pub theta: Vec<f64>,
    pub status: FitStatus,
    /// Condition estimate of the column-equilibrated regressor matrix (infinite when exactly
    /// singular).
    pub condition: f64,
    pub factor: Factor,
}

/// What the parameter covariance of a solve is computed from, on demand.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Factor {
    /// `ΦᵀΦ = RᵀR`.
    Triangular { r: Vec<f64> },
    /// `R = U Σ Vᵀ`; `sigma_inv` is zero for dropped directions.
    Svd { v: DMatrix<f64>, sigma_inv: Vec<f64> },
    /// Kept columns and the exact dependence of the others on them (from the Gram).
    Kept(KeptBasis),
}

impl LsSolution {
    pub fn new(theta: Vec<f64>, status: FitStatus, condition: f64, factor: Factor) -> Self {
        Self { theta, status, condition, factor }
    }

    /// `(ΦᵀΦ)⁻¹` (a pseudo-inverse when rank deficient), in column order: times σ² it is the
    /// covariance of the parameters.
    #[cfg(test)]
    pub fn inverse_gram(&self) -> DMatrix<f64> {
        self.factor.inverse_gram(self.theta.len())
    }
}

impl Factor {
    /// `(ΦᵀΦ)⁻¹` (a pseudo-inverse when rank deficient) of `p` parameters, in column order.
    pub fn inverse_gram(&self, p: usize) -> DMatrix<f64> {
        let mut out = DMatrix::zeros(p, p);
        match self {
            Factor::Kept(basis) => {
                let flat = basis.inverse_gram();
                for i in 0..p {
                    for j in 0..p {
                        out[(i, j)] = flat[i * p + j];
                    }
                }
            }
            Factor::Triangular { r } => {
                for j in 0..p {
                    let mut e = vec![0.0; p];
                    e[j] = 1.0;
                    solve_upper_transposed(r, p, p, &mut e);
                    solve_upper(r, p, p, &mut e);
                    for (i, v) in e.into_iter().enumerate() {
                        out[(i, j)] = v;
                    }
                }
            }
            Factor::Svd { v, sigma_inv } => {
                for i in 0..p {
                    for j in 0..p {
                        out[(i, j)] = (0..p).map(|k| v[(i, k)] * sigma_inv[k] * sigma_inv[k] * v[(j, k)]).sum();
                    }
                }
            }
        }
        out
    }
}
