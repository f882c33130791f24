//! Order search: fit a range of ARX or FIR orders, score each on held-out samples, keep the
//! best valid one (the paper's Tables 1 and 3, done exhaustively).
//!
//! All orders share one set of sufficient statistics: the Gram matrix of the largest model, built
//! once from lagged cross-products ([`LaggedGram`](super::gram::LaggedGram)), with the regressors
//! interleaved by lag (`−y(k−1), u_1(k−nk_1), u_2(k−nk_2), −y(k−2), …`) so that every smaller model
//! is a leading block. It is reduced once ([`NestedReduction`](super::nested::NestedReduction):
//! equilibrated Cholesky that marks exactly dependent columns, as the paper's constant setpoint
//! makes every lag of it); the sweep then walks down the orders, each dropping the trailing columns
//! of the one above and, with [`RowStart::PerOrder`], adding by Givens rotations its few early
//! equations. Each order's solution is numpy's minimum-norm one. A dependence the Gram declares is
//! confirmed on the data (one pass with a combination of the null vectors). When the Gram cannot
//! decide a column, or is too ill-conditioned, a QR of the largest model's rows is reduced the same
//! way (its triangle resolves dependences at the precision of the data), with an SVD of that
//! triangle for an order whose kept columns stay too ill-conditioned.
//!
//! Scoring touches the samples once per sweep, not once per order. Each order's validation
//! one-step error comes from a second Gram, over the validation rows (`O(p²)` per order), and
//! its identification residual from the reduction, each only when its round-off estimate is
//! small (a very good fit loses the residual to cancellation in `yᵀy − 2θᵀΦᵀy + θᵀΦᵀΦθ`). ARX
//! orders are simulated side by side in one pass (`predict::nested_arx_errors`), which also sums
//! whatever one-step errors the statistics could not give; the simulated PPE is always an
//! exact sum. A FIR model's simulation is its one-step prediction, and what the statistics
//! cannot give is summed order by order. The chosen model's residual sum of squares is always
//! summed from the samples.

use super::arx::{FittedArx, equation_rows, is_monic_stable, polynomials};
use super::criteria::{InformationCriteria, Prediction, ppe};
use super::error::{IdentError, check_rows};
use super::orders::{ArxOrders, Column, check_data, series};
use super::solution::FitStatus;
use crate::signal::Signals;
use rayon::prelude::*;
use std::ops::{Range, RangeInclusive};

mod fit;
use fit::{SharedStatistics, fit_orders, lag_ranges, nested_columns, order_errors};

/// Which family of models a sweep walks through.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum SweepFamily {
    /// ARX with `na = nb = n` (every input) for each `n` in `orders`.
    Arx {
        /// The orders `n` tried.
        orders: RangeInclusive<usize>,
    },
    /// FIR with `m` taps per input for each `m` in `orders`.
    Fir {
        /// The tap counts `m` tried.
        orders: RangeInclusive<usize>,
    },
}

impl SweepFamily {
    /// The default ARX search, `na = nb = 1..=12`.
    pub const DEFAULT_ARX_ORDERS: RangeInclusive<usize> = 1..=12;
    /// The default FIR search, `m = 1..=30`.
    pub const DEFAULT_FIR_ORDERS: RangeInclusive<usize> = 1..=30;

    /// ARX over [`Self::DEFAULT_ARX_ORDERS`].
    pub fn arx() -> Self {
        Self::Arx { orders: Self::DEFAULT_ARX_ORDERS }
    }

    /// FIR over [`Self::DEFAULT_FIR_ORDERS`].
    pub fn fir() -> Self {
        Self::Fir { orders: Self::DEFAULT_FIR_ORDERS }
    }

    fn orders(&self) -> &RangeInclusive<usize> {
        match self {
            Self::Arx { orders } | Self::Fir { orders } => orders,
        }
    }

    fn is_arx(&self) -> bool {
        matches!(self, Self::Arx { .. })
    }

    fn model(&self, n: usize, nk: &[usize]) -> ArxOrders {
        let na = if self.is_arx() { n } else { 0 };
        ArxOrders { na, nb: vec![n; nk.len()], nk: nk.to_vec() }
    }
}

/// What a sweep minimises to choose its model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Criterion {
    /// The paper's PPE (Eq. 19) on the validation rows.
    Ppe(Prediction),
    /// Akaike's information criterion on the identification rows ([`InformationCriteria::aic`]).
    Aic,
    /// The Bayesian information criterion on the identification rows.
    Bic,
    /// Akaike's final prediction error on the identification rows.
    Fpe,
}

/// Where each order's identification equations begin.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum RowStart {
    /// At each order's own `n0 = max(na, nk + nb − 1)`: what [`crate::ident::fit_arx`] and
    /// MATLAB's `arx` do, so each row equals a separate fit.
    PerOrder,
    /// At the `n0` of the largest order, for every order: all fits see the same equations
    /// (criteria compare like with like) and one factorisation serves the whole sweep.
    Common,
}

/// An order search: the models to try, the samples to fit and to validate on, and the rule
/// that picks one.
#[derive(Debug, Clone, PartialEq)]
pub struct OrderSweep {
    /// The models tried.
    pub family: SweepFamily,
    /// Input delay per input (the same for every order).
    pub nk: Vec<usize>,
    /// Samples whose equations identify each model.
    pub id_rows: Range<usize>,
    /// Samples the PPE is measured on; simulation still starts at k = 0.
    pub val_rows: Range<usize>,
    /// What picks the model.
    pub criterion: Criterion,
    /// Where each order's identification equations begin.
    pub row_start: RowStart,
}

impl OrderSweep {
    /// ARX `na = nb = 1..=12`, chosen by the PPE of simulation on `val_rows` (as the paper's
    /// reference analysis does), each order from its own first row.
    pub fn arx(nk: Vec<usize>, id_rows: Range<usize>, val_rows: Range<usize>) -> Self {
        Self::new(SweepFamily::arx(), nk, id_rows, val_rows)
    }

    /// FIR `m = 1..=30`, otherwise as [`OrderSweep::arx`].
    pub fn fir(nk: Vec<usize>, id_rows: Range<usize>, val_rows: Range<usize>) -> Self {
        Self::new(SweepFamily::fir(), nk, id_rows, val_rows)
    }

    fn new(family: SweepFamily, nk: Vec<usize>, id_rows: Range<usize>, val_rows: Range<usize>) -> Self {
        Self {
            family,
            nk,
            id_rows,
            val_rows,
            criterion: Criterion::Ppe(Prediction::Simulation),
            row_start: RowStart::PerOrder,
        }
    }
}

/// One tried order. The simulated PPE of an unstable model may be infinite or NaN (its
/// simulation diverges); such a row is never chosen while a valid one exists.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepRow {
    /// The order tried.
    pub orders: ArxOrders,
    /// Its parameters.
    pub n_params: usize,
    /// Number of identification equations used.
    pub n_rows: usize,
    /// PPE (Eq. 19) of the one-step-ahead prediction on the validation rows.
    pub ppe_one_step: f64,
    /// PPE of the simulation from `k = 0`, read on the validation rows.
    pub ppe_simulation: f64,
    /// The information criteria of the fit on the identification rows
    /// ([`InformationCriteria`]).
    pub aic: f64,
    /// See `aic`.
    pub bic: f64,
    /// See `aic`.
    pub fpe: f64,
    /// All roots of A inside the unit circle (always true for FIR).
    pub stable: bool,
    /// How the least-squares fit of this order went.
    pub status: FitStatus,
}

impl SweepRow {
    /// The value `criterion` ranks this row by (lower is better).
    pub fn score(&self, criterion: Criterion) -> f64 {
        match criterion {
            Criterion::Ppe(Prediction::OneStep) => self.ppe_one_step,
            Criterion::Ppe(Prediction::Simulation) => self.ppe_simulation,
            Criterion::Aic => self.aic,
            Criterion::Bic => self.bic,
            Criterion::Fpe => self.fpe,
        }
    }

    /// Eligible for selection: stable, with a finite score.
    pub fn is_valid(&self, criterion: Criterion) -> bool {
        self.stable && self.score(criterion).is_finite()
    }
}

/// How the chosen row was found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum SelectionStatus {
    /// The best score among the valid (stable, finite) rows.
    BestValid,
    /// No row was valid: the best finite score regardless of stability was taken (or the
    /// smallest order when no score was finite). Treat the model with suspicion.
    NoValidOrder,
}

/// A finished sweep: every order tried, and the one chosen.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepResult {
    /// Every order tried, lowest first.
    pub rows: Vec<SweepRow>,
    /// What chose the model.
    pub criterion: Criterion,
    /// Index into `rows` of the chosen order.
    pub chosen: usize,
    /// The chosen order's model, fitted on the identification rows.
    pub chosen_model: FittedArx,
    /// How the chosen row was found.
    pub selection: SelectionStatus,
}

/// Runs an order sweep: every order of `sweep.family`, scored, and the best kept.
///
/// Checks everything first (shapes, finiteness, ranges, that the largest order has enough
/// identification samples, that the validation output varies); after that it always returns a
/// result, with conditioning and selection outcomes as statuses.
pub fn sweep_orders(y: &[f64], u: &Signals, sweep: &OrderSweep) -> Result<SweepResult, IdentError> {
    let mut results = sweep_orders_together(&[y], u, sweep).map_err(|(_, err)| err)?;
    Ok(results.pop().expect("one result per target"))
}

/// The same sweep for several targets explained by the same inputs, each result equal bit for
/// bit to its own [`sweep_orders`]. FIR regressors are the inputs' lags alone, so the targets
/// share their statistics, the factorisation of their Gram and each order's condition estimate
/// (computed once); an ARX model's regressors include its target's own lags, so its sweeps
/// share nothing and run side by side on the work-stealing pool. Fails with the index of the
/// first target that fails and its error (an error of the common settings names target 0);
/// no targets, no sweeps.
pub fn sweep_orders_together(
    targets: &[&[f64]],
    u: &Signals,
    sweep: &OrderSweep,
) -> Result<Vec<SweepResult>, (usize, IdentError)> {
    if targets.is_empty() {
        return Ok(Vec::new());
    }
    if sweep.family.is_arx() && targets.len() > 1 {
        let results: Vec<Result<SweepResult, IdentError>> =
            targets.par_iter().map(|y| sweep_orders(y, u, sweep)).collect();
        return results.into_iter().enumerate().map(|(t, r)| r.map_err(|err| (t, err))).collect();
    }
    let n_samples = targets.first().map_or(u.n_samples(), |y| y.len());
    for (t, y) in targets.iter().enumerate() {
        check_data(y, u).map_err(|err| (t, err))?;
        if y.len() != n_samples {
            return Err((t, IdentError::Ragged { field: "y", expected: n_samples, found: y.len() }));
        }
    }
    let ready = prepare(sweep, u.n_channels(), n_samples).map_err(|err| (0, err))?;
    let val = sweep.val_rows.clone();
    for (t, y) in targets.iter().enumerate() {
        let y_val = &y[val.clone()];
        // The same check ppe makes, up front, so that no order can fail on it later.
        ppe(y_val, y_val).map_err(|_| (t, IdentError::ConstantOutput { field: "val_rows" }))?;
    }
    Ok(sweep_prepared(targets, u, sweep, ready))
}

/// The orders of a sweep and their identification equations, once its settings are checked.
struct Prepared {
    orders: Vec<ArxOrders>,
    equations: Vec<Range<usize>>,
    common: Range<usize>,
    largest_order: usize,
}

fn prepare(sweep: &OrderSweep, m: usize, n_samples: usize) -> Result<Prepared, IdentError> {
    if sweep.nk.len() != m {
        return Err(IdentError::OrdersPerInput { field: "nk", expected: m, found: sweep.nk.len() });
    }
    let range = sweep.family.orders().clone();
    if *range.start() == 0 || range.start() > range.end() {
        return Err(IdentError::OrderRange { field: "family.orders", start: *range.start(), end: *range.end() });
    }
    check_rows("id_rows", &sweep.id_rows, n_samples)?;
    check_rows("val_rows", &sweep.val_rows, n_samples)?;
    let largest_order = *range.end();
    let largest = sweep.family.model(largest_order, &sweep.nk);
    largest.check(m)?;
    let common = equation_rows(&largest, "id_rows", &sweep.id_rows)?;
    let orders: Vec<ArxOrders> = range.clone().map(|n| sweep.family.model(n, &sweep.nk)).collect();
    let equations = orders
        .iter()
        .map(|o| match sweep.row_start {
            RowStart::Common => Ok(common.clone()),
            RowStart::PerOrder => equation_rows(o, "id_rows", &sweep.id_rows),
        })
        .collect::<Result<Vec<_>, _>>()?;
    Ok(Prepared { orders, equations, common, largest_order })
}

/// [`sweep_orders_together`] once everything is checked.
fn sweep_prepared(targets: &[&[f64]], u: &Signals, sweep: &OrderSweep, ready: Prepared) -> Vec<SweepResult> {
    let Prepared { orders, equations, common, largest_order } = ready;
    let range = sweep.family.orders().clone();
    let val = sweep.val_rows.clone();

    let is_arx = sweep.family.is_arx();
    let columns = nested_columns(is_arx, largest_order, &sweep.nk);
    let width = columns.len() / largest_order;
    let sizes: Vec<usize> = range.clone().map(|n| n * width).collect();
    let lags = lag_ranges(is_arx, largest_order, &sweep.nk);
    let shared = SharedStatistics::new(targets, u, &lags);
    let id_stats = shared.over(&columns, common.clone());
    let series: Vec<Vec<&[f64]>> = targets.iter().map(|y| series(y, u)).collect();
    let fits = fit_orders(&id_stats, &columns, &series, &sizes, &equations, common.start);
    let deepest = lags.iter().map(|l| l.end.saturating_sub(1)).max().unwrap_or(0);
    // The recursion needs every lag inside the data; a validation range that starts earlier
    // (zero prehistory) is summed directly.
    let val_stats = (val.start >= deepest).then(|| shared.over(&columns, val.clone()));

    let results = targets.iter().zip(series.iter().zip(fits)).enumerate().map(|(t, (y, (series, fits)))| {
        let y_val = &y[val.clone()];
        let polynomials: Vec<_> = orders
            .iter()
            .zip(&fits)
            .map(|(o, fit)| polynomials(o, &canonical_theta(o, &columns, &fit.solution.theta)))
            .collect();
        let spread = {
            let mean = y_val.iter().sum::<f64>() / y_val.len() as f64;
            y_val.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>()
        };
        let val_target = val_stats.as_ref().map(|stats| stats.target(t));
        let errors = order_errors(is_arx, series, val_target, &fits, &polynomials, u, &val, &equations, spread);
        let rows: Vec<SweepRow> = orders
            .iter()
            .zip(&fits)
            .zip(&errors)
            .zip(&equations)
            .zip(&polynomials)
            .map(|((((orders, fit), e), eq), (a, _))| {
                let n_params = fit.solution.theta.len();
                let criteria = InformationCriteria::new(e.fit, eq.len(), n_params);
                SweepRow {
                    orders: orders.clone(),
                    n_params,
                    n_rows: eq.len(),
                    ppe_one_step: 100.0 * e.one_step / spread,
                    ppe_simulation: 100.0 * e.simulation / spread,
                    aic: criteria.aic,
                    bic: criteria.bic,
                    fpe: criteria.fpe,
                    stable: is_monic_stable(a),
                    status: fit.solution.status,
                }
            })
            .collect();
        let (chosen, selection) = choose(&rows, sweep.criterion);
        let fit = fits.into_iter().nth(chosen).expect("one fit per row");
        let model = FittedArx::from_solution(
            orders[chosen].clone(),
            &columns[..sizes[chosen]],
            &fit.solution,
            series,
            u,
            equations[chosen].clone(),
        );
        SweepResult { rows, criterion: sweep.criterion, chosen, chosen_model: model, selection }
    });
    results.collect()
}

/// The best valid row; failing that the best finite score; failing that the first row.
fn choose(rows: &[SweepRow], criterion: Criterion) -> (usize, SelectionStatus) {
    let best = |keep: &dyn Fn(&SweepRow) -> bool| {
        rows.iter()
            .enumerate()
            .filter(|(_, r)| keep(r))
            // min_by keeps the first of equal scores: the smaller model wins a tie.
            .min_by(|(_, x), (_, z)| x.score(criterion).total_cmp(&z.score(criterion)))
            .map(|(i, _)| i)
    };
    if let Some(i) = best(&|r| r.is_valid(criterion)) {
        return (i, SelectionStatus::BestValid);
    }
    (best(&|r| r.score(criterion).is_finite()).unwrap_or(0), SelectionStatus::NoValidOrder)
}

/// `theta` in canonical order from parameters that follow `cols`.
fn canonical_theta(orders: &ArxOrders, cols: &[Column], by_column: &[f64]) -> Vec<f64> {
    let mut theta = vec![0.0; cols.len()];
    for (c, value) in cols.iter().zip(by_column) {
        theta[orders.canonical_index(c.signal, c.lag)] = *value;
    }
    theta
}

#[cfg(test)]
mod tests;
