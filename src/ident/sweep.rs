//! Order search: fit a range of ARX or FIR orders, score each on held-out samples, keep the
//! best valid one (the paper's Tables 1 and 3, done exhaustively).
//!
//! All orders share one set of sufficient statistics: the Gram matrix of the largest model,
//! built once from lagged cross-products ([`LaggedGram`]), with the regressors interleaved by
//! lag (`−y(k−1), u_1(k−nk_1), u_2(k−nk_2), −y(k−2), …`) so that every smaller model is a leading
//! block. It is reduced once ([`NestedReduction`]: equilibrated Cholesky that marks exactly
//! dependent columns, as the paper's constant setpoint makes every lag of it); the sweep then
//! walks down the orders, each dropping the trailing columns of the one above and, with
//! [`RowStart::PerOrder`], adding by Givens rotations its few early equations. Each order's
//! solution is numpy's minimum-norm one. A dependence the Gram declares is confirmed on the
//! data (one pass with a combination of the null vectors). When the Gram cannot decide a
//! column, or is too ill-conditioned, a QR of the largest model's rows is reduced the same way
//! (its triangle resolves dependences at the precision of the data), with an SVD of that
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
use super::gram::{LaggedGram, gram_round_off, quadratic_scale};
use super::kept::KeptBasis;
use super::lsq::{Triangular, augmented_qr, solve_qr};
use super::nested::NestedReduction;
use super::orders::{ArxOrders, Column, check_data, fill_row, series};
use super::predict;
use super::solution::{FitStatus, LsSolution};
use crate::linalg::dot;
use crate::signal::Signals;
use rayon::prelude::*;
use std::ops::{Range, RangeInclusive};

/// Which family of models a sweep walks through.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum SweepStructure {
    /// ARX with `na = nb = n` (every input) for each `n` in `orders`.
    Arx { orders: RangeInclusive<usize> },
    /// FIR with `m` taps per input for each `m` in `orders`.
    Fir { orders: RangeInclusive<usize> },
}

impl SweepStructure {
    /// The default ARX search, `na = nb = 1..=12`.
    pub const DEFAULT_ARX_ORDERS: RangeInclusive<usize> = 1..=12;
    /// The default FIR search, `m = 1..=30`.
    pub const DEFAULT_FIR_ORDERS: RangeInclusive<usize> = 1..=30;

    pub fn arx() -> Self {
        Self::Arx { orders: Self::DEFAULT_ARX_ORDERS }
    }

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
    Aic,
    Bic,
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
    pub structure: SweepStructure,
    /// Input delay per input (the same for every order).
    pub nk: Vec<usize>,
    /// Samples whose equations identify each model.
    pub id_rows: Range<usize>,
    /// Samples the PPE is measured on; simulation still starts at k = 0.
    pub val_rows: Range<usize>,
    pub criterion: Criterion,
    pub row_start: RowStart,
}

impl OrderSweep {
    /// ARX `na = nb = 1..=12`, chosen by the PPE of simulation on `val_rows` (as the paper's
    /// reference analysis does), each order from its own first row.
    pub fn arx(nk: Vec<usize>, id_rows: Range<usize>, val_rows: Range<usize>) -> Self {
        Self::new(SweepStructure::arx(), nk, id_rows, val_rows)
    }

    /// FIR `m = 1..=30`, otherwise as [`OrderSweep::arx`].
    pub fn fir(nk: Vec<usize>, id_rows: Range<usize>, val_rows: Range<usize>) -> Self {
        Self::new(SweepStructure::fir(), nk, id_rows, val_rows)
    }

    fn new(structure: SweepStructure, nk: Vec<usize>, id_rows: Range<usize>, val_rows: Range<usize>) -> Self {
        Self {
            structure,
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
    pub orders: ArxOrders,
    pub n_params: usize,
    /// Number of identification equations used.
    pub n_rows: usize,
    pub ppe_one_step: f64,
    pub ppe_simulation: f64,
    pub aic: f64,
    pub bic: f64,
    pub fpe: f64,
    /// All roots of A inside the unit circle (always true for FIR).
    pub stable: bool,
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

#[derive(Debug, Clone, PartialEq)]
pub struct SweepResult {
    pub rows: Vec<SweepRow>,
    pub criterion: Criterion,
    /// Index into `rows` of the chosen order.
    pub chosen: usize,
    pub chosen_model: FittedArx,
    pub selection: SelectionStatus,
}

/// Runs an order sweep: every order of `sweep.structure`, scored, and the best kept.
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
    if sweep.structure.is_arx() && targets.len() > 1 {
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
    let range = sweep.structure.orders().clone();
    if *range.start() == 0 || range.start() > range.end() {
        return Err(IdentError::OrderRange { field: "structure.orders", start: *range.start(), end: *range.end() });
    }
    check_rows("id_rows", &sweep.id_rows, n_samples)?;
    check_rows("val_rows", &sweep.val_rows, n_samples)?;
    let largest_order = *range.end();
    let largest = sweep.structure.model(largest_order, &sweep.nk);
    largest.check(m)?;
    let common = equation_rows(&largest, "id_rows", &sweep.id_rows)?;
    let orders: Vec<ArxOrders> = range.clone().map(|n| sweep.structure.model(n, &sweep.nk)).collect();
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
    let range = sweep.structure.orders().clone();
    let val = sweep.val_rows.clone();

    let is_arx = sweep.structure.is_arx();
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

/// The lagged cross-products of every target and every input at once (targets first): each
/// target's view of them is what its own sweep would have computed.
struct SharedStatistics<'a> {
    series: Vec<&'a [f64]>,
    lags: Vec<Range<usize>>,
    n_targets: usize,
}

/// A Gram over some rows, shared by the targets, and each target's `Φᵀy` and `yᵀy`.
struct Statistics {
    gram: Vec<f64>,
    targets: Vec<(Vec<f64>, f64)>,
}

impl Statistics {
    fn target(&self, t: usize) -> (&[f64], &[f64], f64) {
        let (rhs, yy) = &self.targets[t];
        (&self.gram, rhs, *yy)
    }
}

impl<'a> SharedStatistics<'a> {
    /// `lags` as for one sweep: the target's first, then each input's.
    fn new(targets: &[&'a [f64]], u: &'a Signals, lags: &[Range<usize>]) -> Self {
        let series = targets.iter().copied().chain(u.channels().iter().map(Vec::as_slice)).collect();
        let lags = targets.iter().map(|_| lags[0].clone()).chain(lags[1..].iter().cloned()).collect();
        Self { series, lags, n_targets: targets.len() }
    }

    /// The Gram of `columns` (numbered as in one sweep: 0 the target, `j + 1` input `j`) over
    /// `rows`, which every target shares, and each target's right-hand side.
    fn over(&self, columns: &[Column], rows: Range<usize>) -> Statistics {
        let lagged = LaggedGram::new(&self.series, self.lags.clone(), rows);
        let view = |t: usize| {
            let index = move |s: usize| if s == 0 { t } else { self.n_targets + s - 1 };
            let lagged = &lagged;
            move |a: usize, i: usize, b: usize, j: usize| lagged.get(index(a), i, index(b), j)
        };
        let gram = gram_matrix(view(0), columns);
        let targets = (0..self.n_targets)
            .map(|t| {
                let get = view(t);
                (columns.iter().map(|x| x.sign * get(x.signal, x.lag, 0, 0)).collect(), get(0, 0, 0, 0))
            })
            .collect();
        Statistics { gram, targets }
    }
}

/// One order's solve, and its residual sum of squares when the reduction knows it accurately.
struct OrderFit {
    solution: LsSolution,
    rss: Option<f64>,
}

/// The relative round-off up to which the reduction's residual sum of squares is taken for the
/// criteria (AIC, BIC, FPE: `N · 1e-6` at most on AIC and BIC, far below any difference they
/// can resolve); a fit better than that is summed from the samples.
const RSS_ROUND_OFF: f64 = 1e-6;

/// Solves every order (sizes in columns, ascending) of every target from the Gram of the
/// largest model over `common` rows: by the nested reduction when it applies, walking down the
/// orders and adding each one's early equations; otherwise, and for an order the reduction
/// cannot decide, by QR. The targets (one per entry of `series`, each `[y, inputs…]`) share
/// the regressors: the first target's reduction is factored, the others' take only their own
/// row of it and each order's kept basis (so its condition estimate) from the first.
fn fit_orders(
    stats: &Statistics,
    columns: &[Column],
    series: &[Vec<&[f64]>],
    sizes: &[usize],
    equations: &[Range<usize>],
    common_start: usize,
) -> Vec<Vec<OrderFit>> {
    let rows = common_start..equations.last().map_or(0, |e| e.end);
    let (g, rhs, yy) = stats.target(0);
    // The dependences the Gram declares concern the regressors alone: checked once.
    let first = NestedReduction::from_gram(g, rhs, yy, rows.len()).filter(|r| {
        r.null_combination().is_none_or(|(v, bound)| null_norm(&v, columns, &series[0], rows.clone()) <= bound)
    });
    let mut shared_bases: Option<Vec<Option<KeptBasis>>> = None;
    (0..series.len())
        .map(|t| {
            let (_, rhs, yy) = stats.target(t);
            let reduction = match &first {
                Some(first) if t == 0 => Some(first.clone()),
                Some(first) => first.retarget(rhs, yy),
                None => None,
            };
            // The first target's bases serve a reduction retargeted from its own.
            let shared = if t == 0 || reduction.is_none() { None } else { shared_bases.as_deref() };
            let (fits, bases) = fit_target(reduction, shared, columns, &series[t], sizes, equations, common_start);
            if t == 0 {
                shared_bases = bases;
            }
            fits
        })
        .collect()
}

/// [`fit_orders`] for one target, from its reduction of the Gram (`None`: the Gram could not
/// decide, so QR). With `shared`, each order is solved in the basis given for it, as the
/// target whose reduction this one was retargeted from found it; without, the bases found are
/// returned for the others (when the reduction came from the Gram).
fn fit_target(
    from_gram: Option<NestedReduction>,
    shared: Option<&[Option<KeptBasis>]>,
    columns: &[Column],
    series: &[&[f64]],
    sizes: &[usize],
    equations: &[Range<usize>],
    common_start: usize,
) -> (Vec<OrderFit>, Option<Vec<Option<KeptBasis>>>) {
    let p = columns.len();
    let rows = common_start..equations.last().map_or(0, |e| e.end);
    let n_common = rows.len();
    let qr = |t: usize| {
        let solution = solve_qr(&columns[..sizes[t]], series, equations[t].clone());
        OrderFit { solution, rss: None }
    };
    let mut fits: Vec<Option<OrderFit>> = (0..sizes.len()).map(|_| None).collect();
    let mut bases: Vec<Option<KeptBasis>> = vec![None; sizes.len()];
    let found_by_gram = from_gram.is_some();
    // The QR of the rows, made only when the Gram cannot decide, and once.
    let mut qr_triangle: Option<Vec<f64>> = None;
    let reduction = from_gram.map(|r| (r, false)).or_else(|| {
        let triangle = qr_triangle.insert(augmented_qr(columns, series, rows.clone())).clone();
        NestedReduction::from_triangle(triangle, p, n_common).map(|r| (r, true))
    });
    if let Some((mut reduction, from_qr)) = reduction {
        let mut row = vec![0.0; p + 1];
        for t in (0..sizes.len()).rev() {
            reduction.truncate(sizes[t]);
            let next_start = equations.get(t + 1).map_or(common_start, |e| e.start);
            let mut intact = true;
            for k in equations[t].start..next_start {
                fill_row(&columns[..sizes[t]], series, k, &mut row[..sizes[t]]);
                row[p] = series[0][k];
                intact &= reduction.add_row(&mut row);
            }
            if !intact {
                // A row left a dependence undecided: this order and the smaller ones go by QR.
                break;
            }
            let basis = match shared {
                Some(bases) => bases[t].clone(),
                None => reduction.kept_basis(),
            };
            bases[t] = basis.clone();
            fits[t] = Some(match basis.map(|b| reduction.solve_in(b)) {
                Some(s) => {
                    let rss = (s.rss_round_off <= RSS_ROUND_OFF * s.rss).then_some(s.rss);
                    OrderFit { solution: s.solution, rss }
                }
                // A reduction from QR holds an accurate triangle for the SVD; a Gram's does not.
                None if from_qr => {
                    let solution = reduction.triangle().solve(reduction.n_rows());
                    OrderFit { solution, rss: None }
                }
                None => qr(t),
            });
        }
    }
    if fits.iter().any(Option::is_none) {
        // The Gram did not serve: one QR of the largest model over the common rows, each order
        // a leading block of it plus its early rows (as the reduction would).
        let triangle = qr_triangle.unwrap_or_else(|| augmented_qr(columns, series, rows));
        let full = Triangular::from_augmented(&triangle, p);
        for (t, fit) in fits.iter_mut().enumerate().filter(|(_, f)| f.is_none()) {
            let cols = &columns[..sizes[t]];
            let solution = full
                .leading(cols.len())
                .add_rows(cols, series, equations[t].start..common_start)
                .solve(equations[t].len());
            *fit = Some(OrderFit { solution, rss: None });
        }
    }
    let fits = fits.into_iter().map(|f| f.expect("every order was solved above")).collect();
    (fits, found_by_gram.then_some(bases))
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

/// Regressors of the largest model, interleaved by lag so that order `n` is the first
/// `n · width` of them.
fn nested_columns(is_arx: bool, largest: usize, nk: &[usize]) -> Vec<Column> {
    let mut columns = Vec::new();
    for level in 1..=largest {
        if is_arx {
            columns.push(Column { signal: 0, lag: level, sign: -1.0 });
        }
        for (j, &d) in nk.iter().enumerate() {
            columns.push(Column { signal: j + 1, lag: d + level - 1, sign: 1.0 });
        }
    }
    columns
}

/// `‖Φ v‖` over `rows`, straight from the samples, a block of rows at a time with one
/// contiguous `axpy` per column. Every lag must be `≤ rows.start`.
fn null_norm(v: &[f64], columns: &[Column], series: &[&[f64]], rows: Range<usize>) -> f64 {
    predict::blocked_sum_of_squares(rows, |k0, k1, e| {
        e.fill(0.0);
        for (c, &vj) in columns.iter().zip(v).filter(|(_, vj)| **vj != 0.0) {
            let coefficient = vj * c.sign;
            for (ek, x) in e.iter_mut().zip(&series[c.signal][k0 - c.lag..k1 - c.lag]) {
                *ek += coefficient * x;
            }
        }
    })
    .sqrt()
}

/// The lags of each series the regressors of the largest model use (y at lag 0 as the output).
fn lag_ranges(is_arx: bool, largest: usize, nk: &[usize]) -> Vec<Range<usize>> {
    let y_lags = if is_arx { 0..largest + 1 } else { 0..1 };
    std::iter::once(y_lags).chain(nk.iter().map(|&d| d..d + largest)).collect()
}

/// The Gram matrix `ΦᵀΦ` (row-major) of `columns` from lagged cross-products `get(a, i, b, j)`.
fn gram_matrix(get: impl Fn(usize, usize, usize, usize) -> f64, columns: &[Column]) -> Vec<f64> {
    let p = columns.len();
    let mut gram = vec![0.0; p * p];
    for (c, x) in columns.iter().enumerate() {
        for (d, z) in columns.iter().enumerate().skip(c) {
            let v = x.sign * z.sign * get(x.signal, x.lag, z.signal, z.lag);
            gram[c * p + d] = v;
            gram[d * p + c] = v;
        }
    }
    gram
}

/// The validation error of a FIR model from the validation rows' Gram is taken when its
/// round-off estimate is below this fraction of `max(error, spread / 100)`: the PPE to
/// `1e-9 · max(PPE, 1 %)` by the estimate, a millionth of the PPE's own sampling error at any
/// length; the errors measured on the paper case (2000 and 10⁶ samples) and the test data stay
/// below `5e-12` of it. Otherwise it is summed from the samples.
const PPE_ROUND_OFF: f64 = 1e-9;

/// What the sufficient statistics give each order without touching the samples: its
/// validation one-step error from a Gram of the validation rows and its identification
/// residual from the reduction, each when its round-off estimate allows (`None` otherwise).
fn errors_from_statistics(
    val_stats: Option<(&[f64], &[f64], f64)>,
    fits: &[OrderFit],
    val: &Range<usize>,
    spread: f64,
) -> Vec<(Option<f64>, Option<f64>)> {
    fits.iter()
        .map(|fit| {
            let one_step = val_stats.and_then(|(g, rhs, yy)| {
                let (error, bound) = gram_error(&fit.solution.theta, g, rhs.len(), rhs, yy, val.len());
                (bound <= PPE_ROUND_OFF * error.max(spread / 100.0)).then_some(error.max(0.0))
            });
            (one_step, fit.rss)
        })
        .collect()
}

/// The error sums of every order. What the sufficient statistics cannot give is summed from
/// the samples: for ARX in the one pass that simulates every order (it must touch the samples
/// for the simulation anyway), for FIR, whose one-step prediction is its simulation, order by
/// order.
#[allow(clippy::too_many_arguments)]
fn order_errors(
    is_arx: bool,
    series: &[&[f64]],
    val_stats: Option<(&[f64], &[f64], f64)>,
    fits: &[OrderFit],
    polynomials: &[predict::Polynomials],
    u: &Signals,
    val: &Range<usize>,
    equations: &[Range<usize>],
    spread: f64,
) -> Vec<predict::ModelErrors> {
    let y = series[0];
    let known = errors_from_statistics(val_stats, fits, val, spread);
    if is_arx {
        let needs: Vec<(bool, bool)> = known.iter().map(|(v, f)| (v.is_none(), f.is_none())).collect();
        let mut errors = predict::nested_arx_errors(polynomials, y, u, val.clone(), equations, &needs);
        for (e, (one_step, fit)) in errors.iter_mut().zip(&known) {
            e.one_step = one_step.unwrap_or(e.one_step);
            e.fit = fit.unwrap_or(e.fit);
        }
        return errors;
    }
    known
        .into_iter()
        .zip(polynomials)
        .zip(equations)
        .map(|(((one_step, fit), (a, b)), eq)| {
            let one_step = one_step.unwrap_or_else(|| predict::one_step_sse(a, b, y, u, val.clone()));
            let fit = fit.unwrap_or_else(|| predict::one_step_sse(a, b, y, u, eq.clone()));
            predict::ModelErrors { simulation: one_step, one_step, fit }
        })
        .collect()
}

/// `‖y − Φθ‖² = yᵀy − 2θᵀΦᵀy + θᵀΦᵀΦθ` for the leading `θ.len()` columns of a Gram `g`
/// (row-major, stride `p`) over `n_rows`, and an estimate of its round-off.
fn gram_error(theta: &[f64], g: &[f64], p: usize, rhs: &[f64], yy: f64, n_rows: usize) -> (f64, f64) {
    let q = theta.len();
    let cross = dot(theta, &rhs[..q]);
    let quadratic: f64 = (0..q).map(|i| theta[i] * dot(&g[i * p..i * p + q], theta)).sum();
    let s = quadratic_scale(yy, theta, (0..q).map(|i| g[i * p + i]));
    (yy - 2.0 * cross + quadratic, gram_round_off(n_rows, q) * s * s)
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
mod tests {
    use super::*;

    /// A first-order response with a small deterministic disturbance to a persistently exciting
    /// input.
    fn data(n: usize) -> (Vec<f64>, Signals) {
        let u: Vec<f64> = (0..n).map(|k| ((k * 37 % 23) as f64 - 11.0) / 11.0).collect();
        let mut y = vec![0.0; n];
        for k in 1..n {
            y[k] = 0.8 * y[k - 1] + 0.5 * u[k - 1] + 0.01 * ((k * 17 % 13) as f64 - 6.0);
        }
        (y, Signals::from_channels(vec![u]).expect("one channel is never ragged"))
    }

    fn row(stable: bool, ppe: f64) -> SweepRow {
        SweepRow {
            orders: ArxOrders::arx(1, 1, 1, 1),
            n_params: 2,
            n_rows: 10,
            ppe_one_step: ppe,
            ppe_simulation: ppe,
            aic: 0.0,
            bic: 0.0,
            fpe: 0.0,
            stable,
            status: FitStatus::Solved,
        }
    }

    #[test]
    fn selection_skips_unstable_rows_and_falls_back_only_when_none_is_valid() {
        let c = Criterion::Ppe(Prediction::Simulation);
        let rows = [row(true, 5.0), row(false, 1.0), row(true, 3.0), row(true, 3.0)];
        assert_eq!(choose(&rows, c), (2, SelectionStatus::BestValid));
        let unstable = [row(false, 5.0), row(false, f64::NAN), row(false, 2.0)];
        assert_eq!(choose(&unstable, c), (2, SelectionStatus::NoValidOrder));
        let hopeless = [row(true, f64::NAN), row(false, f64::INFINITY)];
        assert_eq!(choose(&hopeless, c), (0, SelectionStatus::NoValidOrder));
    }

    #[test]
    fn the_sweep_says_how_many_samples_its_largest_order_needs() {
        let (y, u) = data(40);
        let sweep = OrderSweep::arx(vec![1], 0..20, 20..40);
        match sweep_orders(&y, &u, &sweep) {
            // n0 = 12, then 24 parameters plus one.
            Err(IdentError::TooFewSamples { needed, available, field, .. }) => {
                assert_eq!((needed, available, field), (37, 20, "id_rows"))
            }
            other => panic!("expected TooFewSamples, got {other:?}"),
        }
    }

    #[test]
    fn the_sweep_checks_its_settings_before_fitting() {
        let (y, u) = data(200);
        let base = OrderSweep::arx(vec![1], 0..100, 100..200);
        let field = |sweep: OrderSweep| sweep_orders(&y, &u, &sweep).expect_err("invalid").field();
        assert_eq!(field(OrderSweep { nk: vec![1, 1], ..base.clone() }), "nk");
        assert_eq!(
            field(OrderSweep { structure: SweepStructure::Arx { orders: 0..=3 }, ..base.clone() }),
            "structure.orders"
        );
        #[allow(clippy::reversed_empty_ranges)]
        let backwards = SweepStructure::Fir { orders: 5..=3 };
        assert_eq!(field(OrderSweep { structure: backwards, ..base.clone() }), "structure.orders");
        assert_eq!(field(OrderSweep { val_rows: 150..250, ..base.clone() }), "val_rows");
        let flat: Vec<f64> = y.iter().enumerate().map(|(k, v)| if k >= 100 { 1.0 } else { *v }).collect();
        let err = sweep_orders(&flat, &u, &base).expect_err("constant validation output");
        assert_eq!(err, IdentError::ConstantOutput { field: "val_rows" });
        let mut bad = y.clone();
        bad[7] = f64::NAN;
        assert_eq!(sweep_orders(&bad, &u, &base).expect_err("non-finite").field(), "y");
    }

    #[test]
    fn every_criterion_chooses_the_row_with_its_lowest_score() {
        let (y, u) = data(400);
        for criterion in [Criterion::Ppe(Prediction::OneStep), Criterion::Aic, Criterion::Bic, Criterion::Fpe] {
            let sweep = OrderSweep { criterion, ..OrderSweep::arx(vec![1], 0..200, 200..400) };
            let result = sweep_orders(&y, &u, &sweep).expect("valid sweep");
            assert_eq!(result.rows.len(), 12);
            let best =
                result.rows.iter().filter(|r| r.stable).map(|r| r.score(criterion)).fold(f64::INFINITY, f64::min);
            assert_eq!(result.rows[result.chosen].score(criterion), best, "{criterion:?}");
            assert_eq!(result.chosen_model.orders(), &result.rows[result.chosen].orders);
        }
    }

    #[test]
    fn a_validation_error_from_the_gram_is_the_direct_sum_within_its_round_off_estimate() {
        let (y, u) = data(300);
        let (lags, columns) = (lag_ranges(false, 6, &[1]), nested_columns(false, 6, &[1]));
        let stats = SharedStatistics::new(&[&y], &u, &lags).over(&columns, 100..300);
        let (g, rhs, _) = stats.target(0);
        let yy: f64 = y[100..300].iter().map(|v| v * v).sum();
        for theta in [vec![0.5], vec![0.5, 0.4, 0.3, 0.25], vec![0.1, -2.0, 3.0, 0.5, -0.7, 0.2]] {
            let orders = ArxOrders::fir(theta.len(), 1, 1);
            let (a, b) = polynomials(&orders, &theta);
            let direct = predict::one_step_sse(&a, &b, &y, &u, 100..300);
            let (error, bound) = gram_error(&theta, g, columns.len(), rhs, yy, 200);
            assert!((error - direct).abs() <= bound, "{error} vs {direct} (bound {bound})");
            assert!(bound < 1e-10 * direct, "{bound} vs {direct}");
        }
    }

    #[test]
    fn fir_sweep_rows_from_sufficient_statistics_equal_separate_fits() {
        let (y, u) = data(400);
        for row_start in [RowStart::PerOrder, RowStart::Common] {
            let sweep = OrderSweep { row_start, ..OrderSweep::fir(vec![1], 0..200, 200..400) };
            let result = sweep_orders(&y, &u, &sweep).expect("valid sweep");
            for row in &result.rows {
                let start = if row_start == RowStart::Common { 200 - row.n_rows } else { 0 };
                let model = super::super::arx::fit_arx(&y, &u, &row.orders, start..200).expect("valid orders");
                let ppe = model.ppe(&y, &u, 200..400, Prediction::OneStep).expect("valid rows");
                assert!((row.ppe_one_step - ppe).abs() <= 1e-10 * ppe, "{}: {} vs {ppe}", row.orders, row.ppe_one_step);
                assert_eq!(row.ppe_simulation, row.ppe_one_step);
                assert!((row.aic - model.criteria().aic).abs() < 1e-8, "{}", row.orders);
            }
        }
    }

    /// Two inputs and two targets of them, the second input's first half constant (exactly
    /// dependent lags there, as the paper's setpoints).
    fn shared_data(n: usize) -> (Vec<Vec<f64>>, Signals) {
        let u1: Vec<f64> = (0..n).map(|k| ((k * 37 % 23) as f64 - 11.0) / 11.0).collect();
        let u2: Vec<f64> = (0..n).map(|k| if k < n / 2 { 0.5 } else { (k as f64 * 0.3).sin() }).collect();
        let targets = (0..2)
            .map(|t| {
                let mut y = vec![0.0; n];
                for k in 2..n {
                    let g = 0.3 + 0.2 * t as f64;
                    y[k] = 0.6 * y[k - 1] + g * u1[k - 1] - 0.4 * u2[k - 2] + 0.01 * ((k * (13 + t) % 7) as f64 - 3.0);
                }
                y
            })
            .collect();
        (targets, Signals::from_channels(vec![u1, u2]).expect("equal lengths"))
    }

    #[test]
    fn sweeps_run_together_equal_separate_sweeps_bit_for_bit() {
        let (targets, u) = shared_data(400);
        let ys: Vec<&[f64]> = targets.iter().map(Vec::as_slice).collect();
        for row_start in [RowStart::PerOrder, RowStart::Common] {
            for structure in [SweepStructure::Fir { orders: 1..=12 }, SweepStructure::Arx { orders: 1..=6 }] {
                let sweep = OrderSweep { row_start, structure, ..OrderSweep::fir(vec![1, 0], 0..200, 200..400) };
                let together = sweep_orders_together(&ys, &u, &sweep).expect("valid sweeps");
                for (y, shared) in ys.iter().zip(&together) {
                    assert_eq!(shared, &sweep_orders(y, &u, &sweep).expect("valid sweep"), "{:?}", sweep.structure);
                }
            }
        }
    }

    #[test]
    fn sweeps_run_together_name_the_target_that_fails() {
        let (mut targets, u) = shared_data(400);
        targets[1][300..].fill(1.0);
        targets[1][200..300].fill(1.0);
        let ys: Vec<&[f64]> = targets.iter().map(Vec::as_slice).collect();
        let sweep = OrderSweep::fir(vec![1, 0], 0..200, 200..400);
        let failure = sweep_orders_together(&ys, &u, &sweep).expect_err("a constant validation output");
        assert_eq!(failure, (1, IdentError::ConstantOutput { field: "val_rows" }));
        let short = [ys[0], &ys[1][..399]];
        assert_eq!(sweep_orders_together(&short, &u, &sweep).expect_err("ragged").0, 1);
    }

    #[test]
    fn nested_columns_make_each_order_a_leading_block() {
        let cols = nested_columns(true, 3, &[1, 0]);
        let lags: Vec<(usize, usize)> = cols.iter().map(|c| (c.signal, c.lag)).collect();
        assert_eq!(lags, vec![(0, 1), (1, 1), (2, 0), (0, 2), (1, 2), (2, 1), (0, 3), (1, 3), (2, 2)]);
        let fir = nested_columns(false, 2, &[2]);
        assert_eq!(fir.iter().map(|c| c.lag).collect::<Vec<_>>(), vec![2, 3]);
    }
}
