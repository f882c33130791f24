//! Identification: ARX and FIR least squares with several inputs, prediction, PPE, criteria
//! and order search.
//!
//! An [`ArxOrders`] spec (per-input `nb`, `nk`; `na = 0` is FIR) and data go into [`fit_arx`],
//! which returns a [`FittedArx`]: monic `A`, per-input `B` with `nk` leading zeros, `theta`,
//! residual variance, parameter covariance, and the [`FitStatus`] of the solve. The regression
//! uses the samples `k ≥ n0 = max(na, nk + nb − 1)` of the rows it is given, without padding.
//!
//! Least squares is done by Householder QR over blocks of rows in [`fit_arx`] (memory
//! independent of the number of samples, backward stable), with a minimum-norm truncated SVD
//! (numpy's `lstsq` cut-off) when the regressors are rank deficient. An order sweep
//! ([`sweep_orders`]) instead builds the Gram matrix of the largest model once, from lagged
//! cross-products of the signals (`O(N)` per signal pair and lag, not per regressor pair), with
//! the regressors interleaved by lag so that every smaller model is a leading block. The Gram
//! is reduced by an equilibrated Cholesky that marks the columns lying exactly (to round-off)
//! in the span of earlier ones; each order's minimum-norm solution follows from its kept
//! columns without an SVD, and the sweep walks down the orders adding by Givens rotations the
//! few early equations each is entitled to ([`RowStart::PerOrder`], the `fit_arx` convention);
//! a dependence the Gram declares is confirmed on the data. A Gram that cannot tell a column
//! from round-off, or is too ill-conditioned for the normal equations, sends the sweep to a QR
//! of the rows, reduced the same way, with an SVD only for an order whose kept columns stay too
//! ill-conditioned. One-step errors come from a Gram of the validation rows and from the
//! reduction, each with a round-off estimate, and are summed from the samples when it is not
//! small; ARX orders are simulated together in one pass over the samples, which also takes
//! those sums. Conditioning and rank are reported as a [`FitStatus`], never a panic.
//!
//! Model quality follows the paper: [`ppe`] (Eq. 19) on a validation range for one-step or
//! simulated prediction ([`Prediction`]), and [`InformationCriteria`] (AIC, BIC, FPE) from the
//! identification residuals.

mod arx;
mod criteria;
mod error;
mod gram;
mod kept;
mod lsq;
mod nested;
mod noise_model;
mod orders;
mod predict;
mod solution;
mod sweep;

pub use arx::{FittedArx, fit_arx, is_monic_stable, poles};
pub use criteria::{InformationCriteria, Prediction, ppe};
pub use error::IdentError;
pub(crate) use gram::lagged_dots;
pub use noise_model::{NoiseModel, NoiseModelSettings, fit_noise_model};
pub use orders::ArxOrders;
pub use solution::{FitStatus, ILL_CONDITIONED};
pub use sweep::{
    Criterion, OrderSweep, RowStart, SelectionStatus, SweepFamily, SweepResult, SweepRow, sweep_orders,
    sweep_orders_together,
};
