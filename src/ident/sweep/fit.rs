//! Every order of a sweep solved and scored from the shared sufficient statistics: the Gram
//! of the largest model over the identification rows and the nested reduction walking down the
//! orders, and the validation errors from a second Gram where its round-off allows.

use crate::ident::gram::{LaggedGram, gram_round_off, quadratic_scale};
use crate::ident::kept::KeptBasis;
use crate::ident::lsq::{Triangular, augmented_qr, solve_qr};
use crate::ident::nested::NestedReduction;
use crate::ident::orders::{Column, fill_row};
use crate::ident::predict;
use crate::ident::solution::LsSolution;
use crate::linalg::dot;
use crate::signal::Signals;
use std::ops::Range;

/// The lagged cross-products of every target and every input at once (targets first): each
/// target's view of them is what its own sweep would have computed.
pub(super) struct SharedStatistics<'a> {
    series: Vec<&'a [f64]>,
    lags: Vec<Range<usize>>,
    n_targets: usize,
}

/// A Gram over some rows, shared by the targets, and each target's `Φᵀy` and `yᵀy`.
pub(super) struct Statistics {
    gram: Vec<f64>,
    targets: Vec<(Vec<f64>, f64)>,
}

impl Statistics {
    pub(super) fn target(&self, t: usize) -> (&[f64], &[f64], f64) {
        let (rhs, yy) = &self.targets[t];
        (&self.gram, rhs, *yy)
    }
}

impl<'a> SharedStatistics<'a> {
    /// `lags` as for one sweep: the target's first, then each input's.
    pub(super) fn new(targets: &[&'a [f64]], u: &'a Signals, lags: &[Range<usize>]) -> Self {
        let series = targets.iter().copied().chain(u.channels().iter().map(Vec::as_slice)).collect();
        let lags = targets.iter().map(|_| lags[0].clone()).chain(lags[1..].iter().cloned()).collect();
        Self { series, lags, n_targets: targets.len() }
    }

    /// The Gram of `columns` (numbered as in one sweep: 0 the target, `j + 1` input `j`) over
    /// `rows`, which every target shares, and each target's right-hand side.
    pub(super) fn over(&self, columns: &[Column], rows: Range<usize>) -> Statistics {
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
pub(super) struct OrderFit {
    pub(super) solution: LsSolution,
    pub(super) rss: Option<f64>,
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
pub(super) fn fit_orders(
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

/// Regressors of the largest model, interleaved by lag so that order `n` is the first
/// `n · width` of them.
pub(super) fn nested_columns(is_arx: bool, largest: usize, nk: &[usize]) -> Vec<Column> {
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
pub(super) fn lag_ranges(is_arx: bool, largest: usize, nk: &[usize]) -> Vec<Range<usize>> {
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
pub(super) fn order_errors(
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
pub(super) fn gram_error(theta: &[f64], g: &[f64], p: usize, rhs: &[f64], yy: f64, n_rows: usize) -> (f64, f64) {
    let q = theta.len();
    let cross = dot(theta, &rhs[..q]);
    let quadratic: f64 = (0..q).map(|i| theta[i] * dot(&g[i * p..i * p + q], theta)).sum();
    let s = quadratic_scale(yy, theta, (0..q).map(|i| g[i * p + i]));
    (yy - 2.0 * cross + quadratic, gram_round_off(n_rows, q) * s * s)
}
