//! Structured re-identification of one output row: every submodel `Gij` of row `i` is fitted
//! in the model's own structure, as the model's submodel with a gain factor, a time-constant
//! factor and an added dead time ([`Perturbation`]), by separable nonlinear least squares on
//! closed-loop data.
//!
//! Why this structure: the residual `e_i = y_i − ym_i = Σ_j (G'_ij − G_ij) u_j + v_i` is, for a
//! mismatch of gain, time constant or dead time, *exactly* representable in it, so a submodel
//! that is right has a true null hypothesis (factor 1, factor 1, delay 0) and a test of it is
//! not polluted by what the other submodels of the row could not fit. Generic decorrelation
//! models (the paper's ARX/FIR) always leave some misfit, and at a high signal-to-noise ratio
//! that misfit leaks into the neighbouring submodel of the same row. With white output noise
//! the output-error fit is consistent in closed loop because every response `G u_j` reads the
//! inputs one sample back or more, and `u(k−1)` cannot depend on the noise at `k`.
//!
//! How it is computed, because an analysis runs many fits: a start point from a grid of dead
//! times and time constants with the gains solved exactly, then Levenberg–Marquardt. A
//! first-order submodel is sampled in closed form ([`crate::plant::Fopdt::sampled`]) and its
//! Jacobian columns (derivatives with respect to `ln` of the time-constant factor and to the
//! dead time) come from the same filter pass; other shapes go through [`discretise`] and
//! forward differences. The response is smooth in the dead time only between whole samples,
//! and true dead times are usually whole samples, so the optimum often sits on a kink: a step
//! stops at the next whole sample, and there the dead time is differentiated on the side it
//! moves to (or held, when both sides rise). Grid points that differ only in whole samples of
//! dead time are one response shifted, and a grid point is ranked by a one-column update of
//! the others' solved regression. A candidate is judged by its RSS alone; `JᵀJ` and `Jᵀr` are
//! accumulated in one blocked pass over the rows at the points that are kept. The iteration
//! stops once a Gauss–Newton step would gain, or a step did gain, less than a small fraction
//! of the noise variance: below what any F statistic built on the RSS can resolve. On long
//! records the iteration runs on a leading subset of the rows and finishes on all of them.

use std::cell::OnceCell;
use std::ops::Range;

use nalgebra::{DMatrix, DVector};

use crate::linalg::cholesky::{Cholesky, definite};
use crate::plant::{Perturbation, Submodel, TfMatrix, discretise};
use crate::signal::{Samples, Signals};

mod kernels;
pub(crate) use kernels::dot;
use kernels::{fill_residual, products, sum};

/// Knobs of the nonlinear fit; the defaults suit sampled FOPDT-like process data.
#[derive(Debug, Clone, PartialEq)]
pub struct RowFitSettings {
    /// Added dead times tried (in samples) when looking for a start point.
    pub delay_grid_samples: Range<i32>,
    /// Time-constant factors tried when looking for a start point.
    pub tau_grid: Vec<f64>,
    pub max_iterations: usize,
    /// The fit has converged when a Gauss–Newton step would lower the RSS by less than this
    /// many noise variances: an F statistic `ΔRSS/(q σ²)` then moves by less than
    /// `rss_tolerance / q`, and every estimate lies within `√rss_tolerance` standard errors of
    /// the optimum. A step that lowered it by less than ten times this also ends the fit (at a
    /// kink the linear model's prediction is the weaker sign).
    pub rss_tolerance: f64,
    /// Fits of more rows than this iterate on the leading `subset_rows` rows (plenty to place
    /// the optimum within a fraction of its basin) and then finish on all rows, so that a long
    /// record costs a few passes over it per fit.
    pub subset_rows: usize,
}

impl Default for RowFitSettings {
    fn default() -> Self {
        Self {
            delay_grid_samples: -2..8,
            tau_grid: vec![0.5, 1.0, 2.0],
            max_iterations: 60,
            rss_tolerance: 1e-3,
            subset_rows: 20_000,
        }
    }
}

/// What of a submodel the fit may move.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Freedom {
    /// Held at the model's submodel (a restricted fit, or a submodel with no path).
    Fixed,
    /// Gain, dead time and, when the submodel has dynamics, time constant.
    Free { with_tau: bool },
}

/// The fitted row.
#[derive(Debug, Clone, PartialEq)]
pub struct FittedRow {
    /// One per input: the plant's submodel is the model's perturbed by this.
    pub perturbations: Vec<Perturbation>,
    /// Standard errors of `(gain_factor, tau_factor, added_delay)`, `None` where held fixed.
    pub std_errors: Vec<Option<Perturbation>>,
    /// Which submodels were free.
    pub free: Vec<bool>,
    /// Constant offset of the output.
    pub offset: f64,
    pub rss: f64,
    pub n_rows: usize,
    pub n_params: usize,
    /// The fitted output over every sample (not only the fitted rows).
    pub prediction: Vec<f64>,
}

impl FittedRow {
    pub fn noise_variance(&self) -> f64 {
        self.rss / (self.n_rows.saturating_sub(self.n_params)).max(1) as f64
    }
}

/// Fitting problem for output `output` (0-based) of `model`.
pub struct RowProblem<'a> {
    pub model: &'a TfMatrix,
    pub output: usize,
    /// What the row's submodels together must explain: `y_i`, or `e_i + Σ_j G_ij u_j`.
    pub target: &'a [f64],
    pub u: &'a Signals,
    /// Samples whose error counts (responses are always simulated from sample 0).
    pub rows: Samples,
    /// The structure free submodels are fitted in: the model itself, or the model with richer
    /// submodels where the data showed dynamics the model's cannot express. Held submodels are
    /// always the model's own.
    structure: &'a TfMatrix,
    /// Responses of every submodel on the start grid, computed on first use and shared by every
    /// fit of this problem (the free fit and each restricted one): they depend only on the
    /// submodel and the grid point. One problem is fitted with one `RowFitSettings`.
    start_grid: OnceCell<Vec<InputGrid>>,
    /// The model's own response of each input over every sample, computed on first use: what
    /// a held submodel contributes.
    held: Vec<OnceCell<Vec<f64>>>,
}

/// The start grid of one input: one response per time-constant factor, at the smallest added
/// dead time on the grid; every other dead time on the grid is that response shifted by whole
/// samples (sampling commutes with a whole-sample delay).
struct InputGrid {
    bases: Vec<Vec<f64>>,
    points: Vec<GridPoint>,
}

struct GridPoint {
    dynamics: Dynamics,
    base: usize,
    shift: usize,
    /// `Σ x²` and `Σ x` of the point's response over the fit's rows: they do not depend on the
    /// rest of the row, so each grid search reuses them.
    square: f64,
    sum: f64,
}

impl InputGrid {
    fn shifted(&self, point: &GridPoint) -> Shifted<'_> {
        Shifted { base: &self.bases[point.base], shift: point.shift }
    }
}

/// `x[k] = base[k − shift]`, zero before `shift`.
#[derive(Clone, Copy)]
struct Shifted<'s> {
    base: &'s [f64],
    shift: usize,
}

impl Shifted<'_> {
    /// The part of `base` under the run `rows` (empty where the shift passes them), and those rows.
    fn window(&self, rows: &Range<usize>) -> (&[f64], Range<usize>) {
        let start = rows.start.max(self.shift);
        if start >= rows.end {
            return (&[], rows.end..rows.end);
        }
        (&self.base[start - self.shift..rows.end - self.shift], start..rows.end)
    }

    /// `Σ_{k ∈ rows} x[k] z[k]`.
    fn dot(&self, z: &[f64], rows: &Samples) -> f64 {
        rows.runs()
            .iter()
            .map(|run| {
                let (x, under) = self.window(run);
                dot(x, &z[under])
            })
            .sum()
    }

    /// `Σ_{k ∈ rows} x[k]²`.
    fn dot_self(&self, rows: &Samples) -> f64 {
        rows.runs()
            .iter()
            .map(|run| {
                let (x, _) = self.window(run);
                dot(x, x)
            })
            .sum()
    }

    /// `Σ_{k ∈ rows} x[k]`.
    fn sum(&self, rows: &Samples) -> f64 {
        rows.runs().iter().map(|run| sum(self.window(run).0)).sum()
    }

    /// `x` over `x.len()` samples.
    fn write_into(&self, x: &mut [f64]) {
        let n = x.len();
        let shift = self.shift.min(n);
        x[..shift].fill(0.0);
        x[shift..].copy_from_slice(&self.base[..n - shift]);
    }
}

impl<'a> RowProblem<'a> {
    pub fn new(
        model: &'a TfMatrix,
        output: usize,
        target: &'a [f64],
        u: &'a Signals,
        rows: impl Into<Samples>,
    ) -> Self {
        let held = (0..model.n_inputs()).map(|_| OnceCell::new()).collect();
        Self { model, output, target, u, rows: rows.into(), structure: model, start_grid: OnceCell::new(), held }
    }

    /// The same problem with free submodels fitted in `structure`'s submodels (same size).
    pub fn with_structure<'b>(&self, structure: &'b TfMatrix) -> RowProblem<'b>
    where
        'a: 'b,
    {
        RowProblem { structure, ..RowProblem::new(self.model, self.output, self.target, self.u, self.rows.clone()) }
    }

    /// The model with the submodels free fits perturb.
    pub fn structure(&self) -> &TfMatrix {
        self.structure
    }

    /// The submodel free fits of input `j` perturb.
    pub fn structure_submodel(&self, j: usize) -> &Submodel {
        self.structure.submodel(self.output, j)
    }

    /// The rows the iteration runs on: all of them, or the leading `subset_rows` of a long
    /// record.
    fn iteration_rows(&self, settings: &RowFitSettings) -> Samples {
        self.rows.leading(settings.subset_rows.max(1))
    }

    fn start_grid(&self, settings: &RowFitSettings) -> &[InputGrid] {
        self.start_grid.get_or_init(|| {
            let ts = self.model.ts();
            let rows = self.iteration_rows(settings);
            (0..self.model.n_inputs())
                .map(|j| {
                    let sub = self.structure_submodel(j);
                    let mut grid = InputGrid { bases: Vec::new(), points: Vec::new() };
                    if matches!(sub, Submodel::Zero) {
                        return grid;
                    }
                    let lowest = -sub.delay();
                    let taus: &[f64] = if has_dynamics(sub) { &settings.tau_grid } else { &[1.0] };
                    let added: Vec<i32> =
                        settings.delay_grid_samples.clone().filter(|&a| f64::from(a) * ts >= lowest).collect();
                    let Some(&first) = added.first() else { return grid };
                    for &tau in taus {
                        let d = Dynamics { ln_tau: tau.ln(), delay: f64::from(first) * ts };
                        let mut base = vec![0.0; rows.end()];
                        simulate_response(self, j, d, &mut base);
                        grid.bases.push(base);
                    }
                    for &a in &added {
                        for (index, &tau) in taus.iter().enumerate() {
                            let dynamics = Dynamics { ln_tau: tau.ln(), delay: f64::from(a) * ts };
                            // `a ≥ first` because `added` keeps the grid's increasing order.
                            let shift = (a - first) as usize;
                            let x = Shifted { base: &grid.bases[index], shift };
                            let square = x.dot_self(&rows);
                            let sum = x.sum(&rows);
                            grid.points.push(GridPoint { dynamics, base: index, shift, square, sum });
                        }
                    }
                    grid
                })
                .collect()
        })
    }

    /// `Σ_j G'_ij u_j` over every sample, each submodel of the fit's structure perturbed by
    /// `perturbations[j]` (no offset): the row's output at a fit's estimate, on this problem's
    /// inputs.
    pub fn response(&self, perturbations: &[Perturbation]) -> Vec<f64> {
        let mut total = vec![0.0; self.target.len()];
        for (j, p) in perturbations.iter().enumerate() {
            let base = self.structure_submodel(j);
            // A perturbation a fit returned is valid for the submodel it perturbed; the
            // submodel itself is the answer if one ever were not.
            let sub = base.perturbed(p).unwrap_or_else(|_| base.clone());
            let x = submodel_response(&sub, self.model.ts(), self.u.channel(j));
            for (t, x) in total.iter_mut().zip(&x) {
                *t += x;
            }
        }
        total
    }

    /// The model's own submodel `j` driven by the whole input `u_j`.
    fn held_response(&self, j: usize) -> &[f64] {
        self.held[j]
            .get_or_init(|| submodel_response(self.model.submodel(self.output, j), self.model.ts(), self.u.channel(j)))
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ReidentifyError {
    #[error("{needed} samples are needed to fit output {output}, got {found}")]
    TooFewSamples { output: usize, needed: usize, found: usize },
}

impl RowProblem<'_> {
    /// Fits every submodel of the row that has a path, except those in `held` (input indices),
    /// which stay at the model's. `start` seeds the perturbations (e.g. a previous fit).
    pub fn fit(
        &self,
        held: &[usize],
        start: Option<&[Perturbation]>,
        settings: &RowFitSettings,
    ) -> Result<FittedRow, ReidentifyError> {
        self.fit_best_of(held, &[start], settings)
    }

    /// The best of the fits of [`RowProblem::fit`] from each of `starts` (the first on a
    /// tie; no start at all is one start of `None`). On a long record the starts are compared on the rows they iterate on and only
    /// the best is finished on all rows.
    pub fn fit_best_of(
        &self,
        held: &[usize],
        starts: &[Option<&[Perturbation]>],
        settings: &RowFitSettings,
    ) -> Result<FittedRow, ReidentifyError> {
        let freedom: Vec<Freedom> = (0..self.model.n_inputs())
            .map(|j| {
                // A path the model lacks is free once the structure gives it a shape.
                let sub = self.structure_submodel(j);
                if held.contains(&j) || matches!(sub, Submodel::Zero) || sub.steady_state_gain() == 0.0 {
                    Freedom::Fixed
                } else {
                    Freedom::Free { with_tau: has_dynamics(sub) }
                }
            })
            .collect();
        // A shape the structure search chose in place of the model's (the time constants'
        // ratio of a second-order lag) was estimated from these data too, so it counts as a
        // parameter: the F test of that submodel frees it with the rest. A path the model
        // lacks starts from a guess the fit rescales, and adds none.
        let shape_chosen = |j: usize| {
            let own = self.model.submodel(self.output, j);
            !matches!(own, Submodel::Zero) && self.structure_submodel(j) != own
        };
        let n_params = 1 + freedom
            .iter()
            .enumerate()
            .map(|(j, f)| match f {
                Freedom::Fixed => 0,
                Freedom::Free { with_tau } => 2 + usize::from(*with_tau) + usize::from(shape_chosen(j)),
            })
            .sum::<usize>();
        let found = self.rows.len();
        if found < n_params + 10 {
            return Err(ReidentifyError::TooFewSamples { output: self.output + 1, needed: n_params + 10, found });
        }
        let rows = self.iteration_rows(settings);
        let mut best: Option<FitState<'_, '_>> = None;
        for &start in starts {
            let fitted = self.iterate(&freedom, rows.clone(), start, n_params, settings);
            if best.as_ref().is_none_or(|b| fitted.rss < b.rss) {
                best = Some(fitted);
            }
        }
        let Some(best) = best else {
            // No start given: as a fit without one.
            return self.fit_best_of(held, &[None], settings);
        };
        if best.rows == self.rows {
            return Ok(best.finish(n_params));
        }
        // The subset's optimum is within a fraction of a standard error of the full one, where
        // the problem is nearly linear: a Gauss–Newton step or two on all rows finishes it, and
        // the RSS every test uses is the full data's at the full data's optimum.
        let start = best.perturbations();
        let mut polished = FitState::new(self, freedom, Some(&start), self.rows.clone(), n_params, None);
        polished.levenberg_marquardt(settings);
        Ok(polished.finish(n_params))
    }

    fn iterate<'p>(
        &'p self,
        freedom: &[Freedom],
        rows: Samples,
        start: Option<&[Perturbation]>,
        n_params: usize,
        settings: &RowFitSettings,
    ) -> FitState<'p, 'p> {
        if start.is_some() {
            let mut state = FitState::new(self, freedom.to_vec(), start, rows, n_params, None);
            state.levenberg_marquardt(settings);
            return state;
        }
        let grid = self.start_grid(settings);
        let mut state = FitState::new(self, freedom.to_vec(), None, rows.clone(), n_params, Some(grid));
        // Two starts: the grid (robust to a dead time far from the model's) and the model
        // itself (robust when two submodels of the row are wrong at once and the grid, which
        // moves one submodel at a time, pairs them wrongly). The better optimum wins. With one
        // free submodel the grid is exhaustive and there is nothing to pair; and where the grid
        // kept every submodel at the model's dynamics the two starts are one.
        let n_free = freedom.iter().filter(|f| **f != Freedom::Fixed).count();
        state.search_start(settings);
        let at_model = state.free.iter().all(|&j| state.dynamics[j] == Dynamics { ln_tau: 0.0, delay: 0.0 });
        state.levenberg_marquardt(settings);
        if n_free < 2 || at_model {
            return state;
        }
        let mut from_model = FitState::new(self, freedom.to_vec(), None, rows, n_params, None);
        from_model.levenberg_marquardt(settings);
        if from_model.rss < state.rss { from_model } else { state }
    }
}

fn has_dynamics(sub: &Submodel) -> bool {
    match sub {
        Submodel::Zero => false,
        Submodel::Fopdt(f) => f.tau > 0.0,
        Submodel::Rational(r) => r.den.iter().skip_while(|&&c| c == 0.0).count() > 1,
    }
}

/// Parameters of one free submodel: the gain factor enters linearly; `ln f` and the added
/// delay nonlinearly. `ln f` keeps the factor positive without a constraint.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Dynamics {
    ln_tau: f64,
    delay: f64,
}

/// Unit-gain-factor responses of the free submodels and their derivatives with respect to
/// `ln f` and the added delay, over the rows' horizon (`0..rows.end`); empty for held inputs.
struct Columns {
    x: Vec<Vec<f64>>,
    d_ln_tau: Vec<Vec<f64>>,
    /// From above (a longer dead time).
    d_delay: Vec<Vec<f64>>,
    /// From below, filled only where `segment` says the dead time is at a whole sample.
    d_delay_below: Vec<Vec<f64>>,
    /// Where the dead time of each first-order lag lies; `None` for other shapes.
    segment: Vec<Option<Segment>>,
}

/// The whole samples of a first-order lag's total dead time, and whether it is exactly that
/// (a kink: the response is smooth in the dead time only between whole samples).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Segment {
    whole: usize,
    at_kink: bool,
}

impl Columns {
    fn new(freedom: &[Freedom], horizon: usize) -> Self {
        let buffer = |j: usize| if freedom[j] == Freedom::Fixed { Vec::new() } else { vec![0.0; horizon] };
        let n = freedom.len();
        Self {
            x: (0..n).map(buffer).collect(),
            d_ln_tau: (0..n).map(buffer).collect(),
            d_delay: (0..n).map(buffer).collect(),
            // Allocated at the first kink: most fits never need one on most inputs.
            d_delay_below: vec![Vec::new(); n],
            segment: vec![None; n],
        }
    }
}

/// Which one-sided derivative a delay at a kink is stepped with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Side {
    Above,
    Below,
    /// Both sides rise: the kink is the minimum in this delay for now.
    Held,
}

/// `JᵀJ`, `Jᵀr` and the RSS at one point; the parameter vector is
/// `[gain_j…, (ln_tau_j, delay_j)…, offset]` over the free submodels. The products are over
/// the raw columns: the parameters' (delays differentiated from above), then the derivative
/// from below of each delay at a kink, then the constant.
struct Linearisation {
    gram: DMatrix<f64>,
    gradient: DVector<f64>,
    rss: f64,
    n_params: usize,
    /// `(parameter, raw column of its derivative from below)` of each delay at a kink.
    kinks: Vec<(usize, usize)>,
}

impl Linearisation {
    /// The raw column of each parameter for the given sides of the kinks; `None` for a held one.
    fn columns(&self, sides: &[Side]) -> Vec<Option<usize>> {
        let last = self.gram.nrows() - 1;
        let mut columns: Vec<Option<usize>> = (0..self.n_params - 1).map(Some).collect();
        columns.push(Some(last));
        for (&(param, below), side) in self.kinks.iter().zip(sides) {
            columns[param] = match side {
                Side::Above => Some(param),
                Side::Below => Some(below),
                Side::Held => None,
            };
        }
        columns
    }

    /// `JᵀJ` and `Jᵀr` of the parameters, delays at kinks differentiated from above.
    fn normal_equations(&self) -> (DMatrix<f64>, DVector<f64>) {
        let columns: Vec<usize> = self.columns(&vec![Side::Above; self.kinks.len()]).into_iter().flatten().collect();
        let p = columns.len();
        let gram = DMatrix::from_fn(p, p, |a, b| self.gram[(columns[a], columns[b])]);
        let gradient = DVector::from_fn(p, |a, _| self.gradient[columns[a]]);
        (gram, gradient)
    }

    /// The damped Gauss–Newton step (parameter layout) and the decrease of the RSS the linear
    /// model predicts for it (`2 gᵀδ − δᵀ JᵀJ δ`; `gᵀδ` for the undamped step). A delay at a kink is differentiated on the side it moves to: from
    /// above unless that step lowers it, then from below unless that step raises it, else held.
    fn step(&self, lambda: f64) -> Option<(DVector<f64>, f64)> {
        let mut sides = vec![Side::Above; self.kinks.len()];
        loop {
            let columns = self.columns(&sides);
            let active: Vec<(usize, usize)> =
                columns.iter().enumerate().filter_map(|(param, raw)| raw.map(|raw| (param, raw))).collect();
            let p = active.len();
            let gram = DMatrix::from_fn(p, p, |a, b| self.gram[(active[a].1, active[b].1)]);
            let gradient = DVector::from_fn(p, |a, _| self.gradient[active[a].1]);
            let mut damped = gram.clone();
            for d in 0..p {
                damped[(d, d)] += lambda * gram[(d, d)].max(1e-300);
            }
            let reduced = solve_scaled(&damped, &gradient)?;
            let mut step = DVector::zeros(self.n_params);
            for (a, &(param, _)) in active.iter().enumerate() {
                step[param] = reduced[a];
            }
            let mut changed = false;
            for (side, &(param, _)) in sides.iter_mut().zip(&self.kinks) {
                let next = match *side {
                    Side::Above if step[param] < 0.0 => Side::Below,
                    Side::Below if step[param] > 0.0 => Side::Held,
                    other => other,
                };
                changed |= next != *side;
                *side = next;
            }
            // Each kink only moves on (above, below, held), so this ends.
            if !changed {
                let predicted = 2.0 * reduced.dot(&gradient) - reduced.dot(&(&gram * &reduced));
                return Some((step, predicted));
            }
        }
    }
}

struct FitState<'p, 'a> {
    problem: &'p RowProblem<'a>,
    rows: Samples,
    n_params: usize,
    freedom: Vec<Freedom>,
    free: Vec<usize>,
    gains: Vec<f64>,
    dynamics: Vec<Dynamics>,
    offset: f64,
    /// The columns at the current dynamics; the derivatives are stale after a grid move.
    current: Columns,
    derivatives_current: bool,
    /// Where a candidate is evaluated; swapped with `current` when it is accepted.
    trial: Columns,
    /// `target − Σ fixed responses` over the horizon: what the free part must explain.
    free_target: Vec<f64>,
    residual: Vec<f64>,
    /// Whether `residual` is the current point's (the linearisation reuses it).
    residual_current: bool,
    rss: f64,
    /// At the current point, once computed.
    linear: Option<Linearisation>,
    /// At the point before, when the step from it ended the fit because the RSS fell as the
    /// linear model said it would: the fit's standard errors come from it.
    converged_from: Option<Linearisation>,
}

impl<'p, 'a> FitState<'p, 'a> {
    fn new(
        problem: &'p RowProblem<'a>,
        freedom: Vec<Freedom>,
        start: Option<&[Perturbation]>,
        rows: Samples,
        n_params: usize,
        grid: Option<&[InputGrid]>,
    ) -> Self {
        let n = freedom.len();
        let horizon = rows.end();
        let nominal = Perturbation::default();
        let start_of = |j: usize| start.map_or(nominal, |s| s[j]);
        let mut gains = vec![1.0; n];
        let mut dynamics = vec![Dynamics { ln_tau: 0.0, delay: 0.0 }; n];
        for j in 0..n {
            if freedom[j] != Freedom::Fixed {
                let p = start_of(j);
                gains[j] = p.gain_factor;
                dynamics[j] = Dynamics { ln_tau: p.tau_factor.ln(), delay: p.added_delay };
            }
        }
        let mut free_target = problem.target[..horizon].to_vec();
        for j in (0..n).filter(|&j| freedom[j] == Freedom::Fixed) {
            for (t, x) in free_target.iter_mut().zip(problem.held_response(j)) {
                *t -= x;
            }
        }
        let free: Vec<usize> = (0..n).filter(|&j| freedom[j] != Freedom::Fixed).collect();
        let mut current = Columns::new(&freedom, horizon);
        // A start a grid search will move from needs only its responses, which the grid has;
        // the derivatives follow once the search has settled.
        let mut derivatives_current = true;
        for &j in &free {
            let input = grid.map(|grid| &grid[j]);
            let on_grid = input.and_then(|input: &InputGrid| {
                input.points.iter().find(|p| p.dynamics == dynamics[j]).map(|p| (input, p))
            });
            match on_grid {
                Some((input, point)) => {
                    input.shifted(point).write_into(&mut current.x[j][..]);
                    derivatives_current = false;
                }
                None => simulate_columns(problem, j, dynamics[j], &mut current),
            }
        }
        let trial = Columns::new(&freedom, horizon);
        let mut state = Self {
            problem,
            rows,
            n_params,
            freedom,
            free,
            gains,
            dynamics,
            offset: 0.0,
            current,
            derivatives_current,
            trial,
            free_target,
            residual: vec![0.0; horizon],
            residual_current: false,
            rss: f64::INFINITY,
            linear: None,
            converged_from: None,
        };
        state.offset = state.mean_offset();
        state.rss = state.residual_sum_of_squares();
        state
    }

    fn mean_offset(&mut self) -> f64 {
        let (gains, offset) = (self.gains.clone(), 0.0);
        fill_residual(&mut self.residual, &self.free_target, &self.free, &gains, offset, &self.current.x, &self.rows);
        self.residual_current = false;
        sum_on(&self.residual, &self.rows) / self.rows.len() as f64
    }

    fn residual_sum_of_squares(&mut self) -> f64 {
        let gains = self.gains.clone();
        fill_residual(
            &mut self.residual,
            &self.free_target,
            &self.free,
            &gains,
            self.offset,
            &self.current.x,
            &self.rows,
        );
        self.residual_current = true;
        dot_on(&self.residual, &self.residual, &self.rows)
    }

    /// The normal equations of the gains and the offset for the current responses, free
    /// submodels in `free` order and the constant last.
    fn normal_equations(&self) -> NormalEquations {
        let rows = &self.rows;
        let target = &self.free_target;
        let columns: Vec<&[f64]> = self.free.iter().map(|&j| &self.current.x[j][..]).collect();
        let p = columns.len() + 1;
        let mut gram = DMatrix::<f64>::zeros(p, p);
        let mut rhs = DVector::<f64>::zeros(p);
        for (a, x) in columns.iter().enumerate() {
            for (b, z) in columns.iter().enumerate().take(a + 1) {
                gram[(a, b)] = dot_on(x, z, rows);
            }
            gram[(p - 1, a)] = sum_on(x, rows);
            rhs[a] = dot_on(x, target, rows);
        }
        gram[(p - 1, p - 1)] = rows.len() as f64;
        rhs[p - 1] = sum_on(target, rows);
        symmetrise(&mut gram);
        NormalEquations { gram, rhs }
    }

    /// The least-squares fit of the target by the other free submodels' current responses and a
    /// constant, ready to rank candidate responses for submodel `j`.
    fn others_fit(&self, j: usize) -> Option<OthersFit> {
        let rows = &self.rows;
        let target = &self.free_target;
        let others: Vec<usize> = self.free.iter().copied().filter(|&k| k != j).collect();
        let columns: Vec<&[f64]> = others.iter().map(|&k| &self.current.x[k][..]).collect();
        let p = columns.len() + 1;
        let mut gram = DMatrix::<f64>::zeros(p, p);
        let mut rhs = vec![0.0; p];
        for (a, x) in columns.iter().enumerate() {
            for (b, z) in columns.iter().enumerate().take(a + 1) {
                gram[(a, b)] = dot_on(x, z, rows);
                gram[(b, a)] = gram[(a, b)];
            }
            gram[(p - 1, a)] = sum_on(x, rows);
            gram[(a, p - 1)] = gram[(p - 1, a)];
            rhs[a] = dot_on(x, target, rows);
        }
        gram[(p - 1, p - 1)] = rows.len() as f64;
        rhs[p - 1] = sum_on(target, rows);
        let factor = equilibrated_factor(&gram)?;
        let mut theta = vec![0.0; p];
        if !solve_into(&factor, &rhs, &mut theta) {
            return None;
        }
        let rss = dot_on(target, target, rows) - theta.iter().zip(&rhs).map(|(t, r)| t * r).sum::<f64>();
        Some(OthersFit { others, factor, theta, rss })
    }

    /// The RSS when submodel `j`'s response is `candidate` and the others' are as in `base`:
    /// adding one column to a solved regression lowers its RSS by `(β − cᵀθ)² / (xᵀx − cᵀG⁻¹c)`
    /// (`c` the column's products with the others, `β` with the target), so a grid point costs
    /// a dot product per other free submodel and two small triangular solves.
    fn rss_with(&self, base: &OthersFit, candidate: Shifted<'_>, point: &GridPoint, target_dot: f64) -> Option<f64> {
        let p = base.theta.len();
        let mut c: Vec<f64> = base.others.iter().map(|&k| candidate.dot(&self.current.x[k], &self.rows)).collect();
        c.push(point.sum);
        let mut w = vec![0.0; p];
        if !solve_into(&base.factor, &c, &mut w) {
            return None;
        }
        let projected: f64 = c.iter().zip(&w).map(|(c, w)| c * w).sum();
        let residual_square = point.square - projected;
        // A response the others already span adds nothing (and would make the full system
        // singular, as before).
        if residual_square.is_nan() || residual_square <= 1e-12 * point.square {
            return None;
        }
        let numerator = target_dot - c.iter().zip(&base.theta).map(|(c, t)| c * t).sum::<f64>();
        // Exact up to rounding, which at the grid's purpose (ranking start points) is far below
        // any difference that matters.
        Some((base.rss - numerator * numerator / residual_square).max(0.0))
    }

    /// Gains and offset that fit best for the current responses (linear least squares), with
    /// the RSS computed from the residuals.
    fn solve_linear(&mut self) -> Option<(Vec<f64>, f64, f64)> {
        let equations = self.normal_equations();
        let theta = solve_scaled(&equations.gram, &equations.rhs)?;
        let p = self.free.len() + 1;
        let mut gains = self.gains.clone();
        for (c, &j) in self.free.iter().enumerate() {
            gains[j] = theta[c];
        }
        let offset = theta[p - 1];
        fill_residual(&mut self.residual, &self.free_target, &self.free, &gains, offset, &self.current.x, &self.rows);
        self.residual_current = false;
        Some((gains, offset, dot_on(&self.residual, &self.residual, &self.rows)))
    }

    /// A start point: for each free submodel in turn, the best (dead time, time constant) on a
    /// grid with the gains solved exactly, the others held where they are. The nominal model is
    /// on the grid, so the start is never worse than "no mismatch".
    fn search_start(&mut self, settings: &RowFitSettings) {
        if let Some((gains, offset, rss)) = self.solve_linear() {
            (self.gains, self.offset, self.rss) = (gains, offset, rss);
        }
        let grid = self.problem.start_grid(settings);
        let free = self.free.clone();
        // `x·(target − fixed responses)` of every grid point: fixed for the whole search.
        let target_dots: Vec<Vec<f64>> = (0..self.freedom.len())
            .map(|j| {
                if self.freedom[j] == Freedom::Fixed {
                    return Vec::new();
                }
                grid[j].points.iter().map(|point| grid[j].shifted(point).dot(&self.free_target, &self.rows)).collect()
            })
            .collect();
        // The best grid point of submodel `j` with the others where they are. It does not
        // depend on `j`'s own response, so it stays valid until another submodel moves.
        let best_point = |state: &Self, j: usize| {
            let base = state.others_fit(j)?;
            grid[j]
                .points
                .iter()
                .enumerate()
                .filter_map(|(index, point)| {
                    state.rss_with(&base, grid[j].shifted(point), point, target_dots[j][index]).map(|rss| (index, rss))
                })
                .min_by(|a, b| a.1.total_cmp(&b.1))
        };
        // Greedy first: the one submodel whose best grid point alone explains the most goes
        // first, so that the usual single mismatch is placed before any other submodel can
        // move to compensate for it. Then two sweeps: the second revisits each submodel once
        // the others have moved, which matters when two submodels of a row are wrong at once.
        let mut known: Vec<Option<Option<(usize, f64)>>> = vec![None; self.freedom.len()];
        for &j in &free {
            known[j] = Some(best_point(self, j));
        }
        let explained = |j: usize| known[j].flatten().map_or(f64::INFINITY, |(_, rss)| rss);
        let first = free.iter().copied().min_by(|&a, &b| explained(a).total_cmp(&explained(b)));
        let sweep: Vec<usize> = first.into_iter().chain(free.iter().copied()).chain(free.iter().copied()).collect();
        for j in sweep {
            let found = match known[j] {
                Some(found) => found,
                None => best_point(self, j),
            };
            known[j] = Some(found);
            let Some((index, _)) = found else { continue };
            let point = &grid[j].points[index];
            let previous = std::mem::take(&mut self.current.x[j]);
            let mut moved = vec![0.0; previous.len()];
            grid[j].shifted(point).write_into(&mut moved);
            self.current.x[j] = moved;
            match self.solve_linear() {
                Some((gains, offset, rss)) if rss < self.rss => {
                    (self.gains, self.offset, self.rss) = (gains, offset, rss);
                    if self.dynamics[j] != point.dynamics {
                        self.dynamics[j] = point.dynamics;
                        self.derivatives_current = false;
                        self.linear = None;
                        // Every other submodel's best point assumed `j` where it was.
                        for &k in free.iter().filter(|&&k| k != j) {
                            known[k] = None;
                        }
                    }
                }
                _ => self.current.x[j] = previous,
            }
        }
        self.linear = None;
    }

    /// `JᵀJ`, `Jᵀr` and the RSS at the current point.
    fn linearise(&mut self) -> Linearisation {
        let (columns, gains) = (&self.current, &self.gains);
        if !self.residual_current {
            fill_residual(
                &mut self.residual,
                &self.free_target,
                &self.free,
                gains,
                self.offset,
                &columns.x,
                &self.rows,
            );
            self.residual_current = true;
        }
        let mut raw: Vec<&[f64]> = self.free.iter().map(|&j| &columns.x[j][..]).collect();
        let mut scale: Vec<f64> = vec![1.0; self.free.len()];
        let mut kinked = Vec::new();
        for &j in &self.free {
            if let Freedom::Free { with_tau: true } = self.freedom[j] {
                raw.push(&columns.d_ln_tau[j][..]);
                scale.push(gains[j]);
            }
            if columns.segment[j].is_some_and(|s| s.at_kink) {
                kinked.push((raw.len(), j));
            }
            raw.push(&columns.d_delay[j][..]);
            scale.push(gains[j]);
        }
        let n_params = raw.len() + 1;
        let mut kinks = Vec::with_capacity(kinked.len());
        for &(param, j) in &kinked {
            kinks.push((param, raw.len()));
            raw.push(&columns.d_delay_below[j][..]);
            scale.push(gains[j]);
        }
        scale.push(1.0);
        let (mut gram, mut gradient, rss) = products(&raw, &self.residual, &self.rows);
        for a in 0..scale.len() {
            gradient[a] *= scale[a];
            for b in 0..scale.len() {
                gram[(a, b)] *= scale[a] * scale[b];
            }
        }
        Linearisation { gram, gradient, rss, n_params, kinks }
    }

    /// The linearisation at the current point, simulating the derivatives first if a grid
    /// move left them stale.
    fn ensure_linearised(&mut self) {
        if self.linear.is_some() {
            return;
        }
        if !self.derivatives_current {
            for &j in &self.free {
                simulate_columns(self.problem, j, self.dynamics[j], &mut self.current);
            }
            self.derivatives_current = true;
            self.residual_current = false;
        }
        let linear = self.linearise();
        self.rss = linear.rss;
        self.linear = Some(linear);
    }

    fn levenberg_marquardt(&mut self, settings: &RowFitSettings) {
        if self.free.is_empty() {
            self.offset = self.mean_offset();
            self.rss = self.residual_sum_of_squares();
            return;
        }
        let dof = self.rows.len().saturating_sub(self.n_params).max(1) as f64;
        let mut lambda = 1e-3;
        for _ in 0..settings.max_iterations {
            self.ensure_linearised();
            // Converged when the full Gauss–Newton step would gain less than the tolerance.
            let tolerance = settings.rss_tolerance * self.rss / dof;
            let Some(linear) = self.linear.as_ref() else { break };
            let full_step = linear.step(0.0).map(|(_, predicted)| predicted);
            if full_step.is_some_and(|predicted| predicted <= tolerance) {
                break;
            }
            let mut gain = None;
            let mut converged = false;
            for _ in 0..12 {
                let Some(linear) = self.linear.as_ref() else { break };
                let Some((step, predicted)) = linear.step(lambda) else {
                    lambda *= 10.0;
                    continue;
                };
                let (gains, dynamics, offset, whole) = self.stepped(&step);
                for &j in &self.free {
                    simulate_columns(self.problem, j, dynamics[j], &mut self.trial);
                }
                // The RSS alone decides; the products are taken only at a point that is kept.
                fill_residual(
                    &mut self.residual,
                    &self.free_target,
                    &self.free,
                    &gains,
                    offset,
                    &self.trial.x,
                    &self.rows,
                );
                let rss = dot_on(&self.residual, &self.residual, &self.rows);
                self.residual_current = rss < self.rss;
                if rss < self.rss {
                    let gained = self.rss - rss;
                    gain = Some(gained);
                    // Where the RSS fell as the linear model said, by all it could, the step
                    // reached the model's minimum and the model holds: what is left to gain is
                    // below the tolerance, and the new point needs no products of its own.
                    let short_of_full = full_step.map_or(f64::INFINITY, |full| (full - predicted).max(0.0));
                    converged = whole && short_of_full + (gained - predicted).abs() <= tolerance;
                    std::mem::swap(&mut self.current, &mut self.trial);
                    (self.gains, self.dynamics, self.offset, self.rss) = (gains, dynamics, offset, rss);
                    self.converged_from = if converged { self.linear.take() } else { None };
                    self.linear = None;
                    lambda = (lambda / 3.0).max(1e-12);
                    break;
                }
                lambda *= 4.0;
            }
            // A step that gained next to nothing says the same as a small predicted gain (where
            // the linear model is poor, as next to a kink, it is the only sign).
            if converged || gain.is_none_or(|gain| gain <= 10.0 * tolerance) {
                break;
            }
        }
    }

    /// The parameters moved by `step`: a time-constant factor by at most `e` per step, a dead
    /// time by at most two samples, never past the next whole sample and never below zero; and
    /// whether the step was taken whole.
    fn stepped(&self, step: &DVector<f64>) -> (Vec<f64>, Vec<Dynamics>, f64, bool) {
        let mut gains = self.gains.clone();
        let mut dynamics = self.dynamics.clone();
        for (c, &j) in self.free.iter().enumerate() {
            gains[j] += step[c];
        }
        let ts = self.problem.model.ts();
        let mut column = self.free.len();
        let mut whole = true;
        for &j in &self.free {
            let lowest = -self.problem.model.submodel(self.problem.output, j).delay();
            if let Freedom::Free { with_tau: true } = self.freedom[j] {
                dynamics[j].ln_tau += step[column].clamp(-1.0, 1.0);
                whole &= step[column].abs() <= 1.0;
                column += 1;
            }
            let wanted = dynamics[j].delay + step[column];
            let mut delay = dynamics[j].delay + step[column].clamp(-2.0 * ts, 2.0 * ts);
            // A first-order lag's response is smooth in its dead time only between whole
            // samples: a step stops at the next one, where the other side's derivative takes
            // over.
            if let Some(segment) = self.current.segment[j] {
                let nominal = self.problem.structure_submodel(j).delay();
                let whole = segment.whole as f64;
                let low = if segment.at_kink { whole - 1.0 } else { whole };
                delay = (nominal + delay).clamp(low * ts, (whole + 1.0) * ts) - nominal;
            }
            dynamics[j].delay = delay.max(lowest);
            whole &= dynamics[j].delay == wanted;
            column += 1;
        }
        (gains, dynamics, self.offset + step[column], whole)
    }

    fn perturbations(&self) -> Vec<Perturbation> {
        (0..self.freedom.len())
            .map(|j| match self.freedom[j] {
                Freedom::Fixed => Perturbation::default(),
                Freedom::Free { .. } => Perturbation {
                    gain_factor: self.gains[j],
                    tau_factor: self.dynamics[j].ln_tau.exp(),
                    added_delay: self.dynamics[j].delay,
                },
            })
            .collect()
    }

    fn finish(mut self, n_params: usize) -> FittedRow {
        let n = self.freedom.len();
        let n_rows = self.rows.len();
        let sigma2 = self.rss / (n_rows.saturating_sub(n_params)).max(1) as f64;
        let covariance = if self.free.is_empty() {
            None
        } else {
            // One step back, where the model that the last step confirmed was built: the
            // Jacobian there is the one at the optimum to within that step.
            if self.linear.is_none() && self.converged_from.is_none() {
                self.ensure_linearised();
            }
            let linear = self.linear.as_ref().or(self.converged_from.as_ref());
            linear.and_then(|linear| invert_scaled(&linear.normal_equations().0)).map(|inv| inv * sigma2)
        };
        let perturbations = self.perturbations();
        let mut std_errors = vec![None; n];
        let mut column = self.free.len();
        for (c, &j) in self.free.iter().enumerate() {
            let se = |col: usize| covariance.as_ref().map_or(f64::NAN, |cov| cov[(col, col)].max(0.0).sqrt());
            let mut error = Perturbation { gain_factor: se(c), tau_factor: 0.0, added_delay: 0.0 };
            if let Freedom::Free { with_tau: true } = self.freedom[j] {
                // Delta method: d f = f d(ln f).
                error.tau_factor = perturbations[j].tau_factor * se(column);
                column += 1;
            }
            error.added_delay = se(column);
            column += 1;
            std_errors[j] = Some(error);
        }
        let prediction = self.prediction();
        FittedRow {
            perturbations,
            std_errors,
            free: self.freedom.iter().map(|f| *f != Freedom::Fixed).collect(),
            offset: self.offset,
            rss: self.rss,
            n_rows,
            n_params,
            prediction,
        }
    }

    /// The fitted output over every sample: held responses, free responses and the offset.
    fn prediction(&self) -> Vec<f64> {
        let n_all = self.problem.target.len();
        let mut prediction = vec![self.offset; n_all];
        for j in 0..self.freedom.len() {
            if self.freedom[j] == Freedom::Fixed {
                for (p, x) in prediction.iter_mut().zip(self.problem.held_response(j)) {
                    *p += x;
                }
                continue;
            }
            let longer;
            let x = if self.current.x[j].len() >= n_all {
                &self.current.x[j]
            } else {
                let mut full = vec![0.0; n_all];
                simulate_response(self.problem, j, self.dynamics[j], &mut full);
                longer = full;
                &longer
            };
            let g = self.gains[j];
            for (p, x) in prediction.iter_mut().zip(x) {
                *p += g * x;
            }
        }
        prediction
    }
}

struct NormalEquations {
    gram: DMatrix<f64>,
    rhs: DVector<f64>,
}

/// The target fitted by every free submodel but one and a constant.
struct OthersFit {
    others: Vec<usize>,
    factor: Cholesky,
    theta: Vec<f64>,
    rss: f64,
}

/// `sub` sampled every `ts` and driven by `u` from rest: the closed form for a first-order lag,
/// [`discretise`] for other shapes.
pub(super) fn submodel_response(sub: &Submodel, ts: f64, u: &[f64]) -> Vec<f64> {
    match sub {
        Submodel::Fopdt(f) => {
            let mut y = vec![0.0; u.len()];
            // What `discretise` cannot realise it samples to no path, as here.
            if let Some(lag) = f.sampled(ts) {
                lag.simulate_into(u, &mut y);
            }
            y
        }
        other => discretise(other, ts).simulate(u),
    }
}

/// Unit-gain-factor response of submodel `j` (in the fit's structure) with dynamics `d` to
/// `u_j`, over `x.len()` samples.
fn simulate_response(problem: &RowProblem<'_>, j: usize, d: Dynamics, x: &mut [f64]) {
    let ts = problem.model.ts();
    let u = problem.u.channel(j);
    match problem.structure_submodel(j) {
        Submodel::Fopdt(f) => match perturbed_lag(f, d).and_then(|lag| lag.sampled(ts)) {
            Some(lag) => lag.simulate_into(u, x),
            None => x.fill(0.0),
        },
        nominal => {
            let y = generic_response(nominal, d, ts, &u[..x.len()]);
            x.copy_from_slice(&y);
        }
    }
}

/// The response (as [`simulate_response`]) and its derivatives with respect to `ln f` and to
/// the added delay into `columns`: from the closed form's own recursion for a first-order
/// submodel (with the derivative from below too where the dead time is a whole number of
/// samples), by forward differences (which never cross the non-negative delay bound) otherwise.
fn simulate_columns(problem: &RowProblem<'_>, j: usize, d: Dynamics, columns: &mut Columns) {
    let ts = problem.model.ts();
    let u = problem.u.channel(j);
    let Columns { x, d_ln_tau, d_delay, d_delay_below, segment } = columns;
    let (x, d_ln_tau, d_delay) = (&mut x[j][..], &mut d_ln_tau[j][..], &mut d_delay[j][..]);
    segment[j] = None;
    match problem.structure_submodel(j) {
        Submodel::Fopdt(f) => match perturbed_lag(f, d).and_then(|lag| lag.sampled(ts)) {
            Some(lag) => {
                lag.simulate_with_sensitivities(u, x, d_ln_tau, d_delay);
                // A pure gain only jumps with its dead time: no side to choose.
                if lag.a > 0.0 {
                    let at_kink = lag.fraction == 0.0;
                    if at_kink {
                        d_delay_below[j].resize(d_delay.len(), 0.0);
                        lag.delay_derivative_from_below(u, d_delay, &mut d_delay_below[j]);
                    }
                    segment[j] = Some(Segment { whole: lag.lag - 1, at_kink });
                }
            }
            None => {
                x.fill(0.0);
                d_ln_tau.fill(0.0);
                d_delay.fill(0.0);
            }
        },
        nominal => {
            let u = &u[..x.len()];
            x.copy_from_slice(&generic_response(nominal, d, ts, u));
            let h = 1e-5;
            let tau_step = generic_response(nominal, Dynamics { ln_tau: d.ln_tau + h, ..d }, ts, u);
            for ((s, a), b) in d_ln_tau.iter_mut().zip(&tau_step).zip(&*x) {
                *s = (a - b) / h;
            }
            let h = 1e-5 * ts;
            let delay_step = generic_response(nominal, Dynamics { delay: d.delay + h, ..d }, ts, u);
            for ((s, a), b) in d_delay.iter_mut().zip(&delay_step).zip(&*x) {
                *s = (a - b) / h;
            }
        }
    }
}

/// The first-order submodel `f` with the fit's time-constant factor and added delay (unit gain
/// factor); `None` where [`Submodel::perturbed`] would refuse them (a factor that is not a
/// positive finite number, a dead time below zero).
fn perturbed_lag(f: &crate::plant::Fopdt, d: Dynamics) -> Option<crate::plant::Fopdt> {
    let factor = d.ln_tau.exp();
    let lag = crate::plant::Fopdt { gain: f.gain, tau: f.tau * factor, delay: f.delay + d.delay };
    (factor.is_finite() && factor > 0.0 && lag.delay >= 0.0 && lag.tau.is_finite()).then_some(lag)
}

fn generic_response(nominal: &Submodel, d: Dynamics, ts: f64, u: &[f64]) -> Vec<f64> {
    let p = Perturbation { gain_factor: 1.0, tau_factor: d.ln_tau.exp(), added_delay: d.delay };
    // A perturbation the fit proposes can only fail by a dead time below zero (clamped before
    // we get here) or an overflow of an absurd time constant: such a candidate explains
    // nothing, which a zero response says and the line search then rejects.
    match nominal.perturbed(&p) {
        Ok(sub) => discretise(&sub, ts).simulate(u),
        Err(_) => vec![0.0; u.len()],
    }
}

/// `Σ_{k ∈ rows} a[k] b[k]`, one vectorised product per run.
fn dot_on(a: &[f64], b: &[f64], rows: &Samples) -> f64 {
    rows.runs().iter().map(|run| dot(&a[run.clone()], &b[run.clone()])).sum()
}

/// `Σ_{k ∈ rows} a[k]`.
fn sum_on(a: &[f64], rows: &Samples) -> f64 {
    rows.runs().iter().map(|run| sum(&a[run.clone()])).sum()
}

fn symmetrise(m: &mut DMatrix<f64>) {
    for a in 0..m.nrows() {
        for b in 0..a {
            m[(b, a)] = m[(a, b)];
        }
    }
}

/// The Cholesky factor of a small symmetric positive definite matrix equilibrated to unit
/// diagonal, so regressors of very different sizes (a gain factor and a dead time) do not ruin
/// the conditioning; `None` when it is numerically singular.
fn equilibrated_factor(gram: &DMatrix<f64>) -> Option<Cholesky> {
    Cholesky::equilibrated_by(gram.nrows(), |i, j| gram[(i, j)], definite)
}

/// `G⁻¹ r` into `x`; `false` when it is not finite.
fn solve_into(factor: &Cholesky, rhs: &[f64], x: &mut [f64]) -> bool {
    x.copy_from_slice(rhs);
    factor.solve(x);
    x.iter().all(|v| v.is_finite())
}

/// Solves `G x = r` for a symmetric positive definite `G` ([`equilibrated_factor`]); `None`
/// when `G` is numerically singular or the solution is not finite.
fn solve_scaled(gram: &DMatrix<f64>, rhs: &DVector<f64>) -> Option<DVector<f64>> {
    let mut x = DVector::zeros(gram.nrows());
    solve_into(&equilibrated_factor(gram)?, rhs.as_slice(), x.as_mut_slice()).then_some(x)
}

fn invert_scaled(gram: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    let n = gram.nrows();
    let inverse = equilibrated_factor(gram)?.inverse();
    inverse.iter().all(|v| v.is_finite()).then(|| DMatrix::from_row_slice(n, n, &inverse))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plant::wood_berry;

    /// Wood-Berry under a rich open-loop excitation, with the plant's row 1 perturbed.
    fn row_one_data(p11: Perturbation, p12: Perturbation, noise: f64) -> (TfMatrix, Vec<f64>, Signals) {
        row_data(1500, p11, p12, noise)
    }

    /// As [`row_one_data`], `n` samples long.
    fn row_data(n: usize, p11: Perturbation, p12: Perturbation, noise: f64) -> (TfMatrix, Vec<f64>, Signals) {
        use rand::{Rng, SeedableRng};
        let model = wood_berry();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let level = |rng: &mut rand_chacha::ChaCha8Rng| if rng.random::<bool>() { 0.2 } else { -0.2 };
        let mut u = vec![vec![0.0; n], vec![0.0; n]];
        for ch in &mut u {
            let mut value = 0.0;
            for (k, x) in ch.iter_mut().enumerate() {
                if k % 40 == 0 {
                    value = level(&mut rng);
                }
                *x = value;
            }
        }
        let u = Signals::from_channels(u).expect("equal lengths by construction");
        let plant = model
            .with_submodel(0, 0, model.submodel(0, 0).perturbed(&p11).unwrap())
            .and_then(|m| m.with_submodel(0, 1, m.submodel(0, 1).perturbed(&p12).unwrap()))
            .unwrap();
        let mut y = plant.discretise().simulate(&u).channel(0).to_vec();
        for v in &mut y {
            *v += noise * (rng.random::<f64>() - 0.5);
        }
        (model, y, u)
    }

    #[test]
    fn noise_free_row_recovers_gain_tau_and_fractional_delay() {
        let p11 = Perturbation { gain_factor: 0.7692, tau_factor: 1.6, added_delay: 2.5 };
        let p12 = Perturbation::default();
        let (model, y, u) = row_one_data(p11, p12, 0.0);
        let problem = RowProblem::new(&model, 0, &y, &u, 0..y.len());
        let fit = problem.fit(&[], None, &RowFitSettings::default()).unwrap();
        let got = fit.perturbations[0];
        assert!((got.gain_factor - 0.7692).abs() < 1e-6, "{got:?}");
        assert!((got.tau_factor - 1.6).abs() < 1e-6, "{got:?}");
        assert!((got.added_delay - 2.5).abs() < 1e-5, "{got:?}");
        let other = fit.perturbations[1];
        assert!((other.gain_factor - 1.0).abs() < 1e-6 && other.added_delay.abs() < 1e-5, "{other:?}");
        assert!(fit.rss < 1e-12, "rss {}", fit.rss);
    }

    #[test]
    fn holding_a_wrong_submodel_costs_far_more_than_holding_a_right_one() {
        let p11 = Perturbation { gain_factor: 1.3, ..Perturbation::default() };
        let (model, y, u) = row_one_data(p11, Perturbation::default(), 0.01);
        let problem = RowProblem::new(&model, 0, &y, &u, 0..y.len());
        let settings = RowFitSettings::default();
        let full = problem.fit(&[], None, &settings).unwrap();
        let hold_wrong = problem.fit(&[0], Some(&full.perturbations), &settings).unwrap();
        let hold_right = problem.fit(&[1], Some(&full.perturbations), &settings).unwrap();
        assert!(hold_wrong.rss > 100.0 * full.rss);
        assert!(hold_right.rss < 1.05 * full.rss);
        let se = full.std_errors[0].unwrap();
        assert!(se.gain_factor > 0.0 && se.gain_factor < 0.01, "{se:?}");
    }

    fn max_abs(v: &[f64]) -> f64 {
        v.iter().fold(0.0, |m, x| f64::max(m, x.abs()))
    }

    /// Free submodel `j`'s response at `d` over the problem's samples.
    fn response_at(problem: &RowProblem<'_>, j: usize, d: Dynamics) -> Vec<f64> {
        let mut x = vec![0.0; problem.target.len()];
        simulate_response(problem, j, d, &mut x);
        x
    }

    #[test]
    fn analytic_jacobian_columns_match_finite_differences_of_the_response() {
        let (model, y, u) = row_one_data(Perturbation::default(), Perturbation::default(), 0.0);
        let problem = RowProblem::new(&model, 0, &y, &u, 0..y.len());
        let freedom = vec![Freedom::Free { with_tau: true }; 2];
        // G11 with a fractional dead time (smooth), G12 at a whole sample (a kink).
        let start = [
            Perturbation { gain_factor: 1.1, tau_factor: 1.3, added_delay: 0.4 },
            Perturbation { gain_factor: 0.9, tau_factor: 0.8, added_delay: 1.0 },
        ];
        let state = FitState::new(&problem, freedom, Some(&start), problem.rows.clone(), 7, None);
        assert_eq!(state.current.segment[0].map(|s| s.at_kink), Some(false));
        assert_eq!(state.current.segment[1].map(|s| s.at_kink), Some(true));
        let h = 1e-6;
        for j in 0..2 {
            let d = state.dynamics[j];
            let up = response_at(&problem, j, Dynamics { ln_tau: d.ln_tau + h, ..d });
            let down = response_at(&problem, j, Dynamics { ln_tau: d.ln_tau - h, ..d });
            let later = response_at(&problem, j, Dynamics { delay: d.delay + h, ..d });
            let earlier = response_at(&problem, j, Dynamics { delay: d.delay - h, ..d });
            let base = response_at(&problem, j, d);
            assert_eq!(base, state.current.x[j], "the response of the columns is the response");
            let columns = &state.current;
            let (scale_tau, scale_delay) = (max_abs(&columns.d_ln_tau[j]), max_abs(&columns.d_delay[j]));
            for k in 0..base.len() {
                let central = (up[k] - down[k]) / (2.0 * h);
                assert!((columns.d_ln_tau[j][k] - central).abs() <= 1e-6 * scale_tau, "d/d ln f, input {j}, k {k}");
                let forward = (later[k] - base[k]) / h;
                assert!((columns.d_delay[j][k] - forward).abs() <= 1e-5 * scale_delay, "d/d delay, input {j}, k {k}");
                if j == 1 {
                    let backward = (base[k] - earlier[k]) / h;
                    let below = columns.d_delay_below[j][k];
                    assert!((below - backward).abs() <= 1e-5 * scale_delay, "from below, k {k}");
                }
            }
        }
    }

    #[test]
    fn shifted_grid_points_equal_directly_simulated_responses() {
        let (model, y, u) = row_one_data(Perturbation::default(), Perturbation::default(), 0.0);
        let problem = RowProblem::new(&model, 0, &y, &u, 0..y.len());
        let settings = RowFitSettings::default();
        let grid = problem.start_grid(&settings);
        for (j, input) in grid.iter().enumerate() {
            // Every added dead time on the grid that keeps the total non-negative, at every
            // time-constant factor.
            let lowest = -model.submodel(0, j).delay();
            let delays = settings.delay_grid_samples.clone().filter(|&a| f64::from(a) >= lowest).count();
            assert_eq!(input.points.len(), delays * settings.tau_grid.len());
            for point in &input.points {
                let direct = response_at(&problem, j, point.dynamics);
                let mut shifted = vec![0.0; direct.len()];
                input.shifted(point).write_into(&mut shifted);
                let scale = max_abs(&direct);
                for (k, (a, b)) in shifted.iter().zip(&direct).enumerate() {
                    assert!((a - b).abs() <= 1e-12 * scale, "input {j}, {:?}, k {k}", point.dynamics);
                }
                assert!((point.square - dot(&direct, &direct)).abs() <= 1e-9 * point.square);
            }
        }
    }

    #[test]
    fn a_long_record_fitted_on_a_leading_subset_reaches_the_full_data_optimum() {
        let p11 = Perturbation { gain_factor: 0.8, tau_factor: 1.2, added_delay: 1.0 };
        let (model, y, u) = row_data(8000, p11, Perturbation::default(), 0.05);
        let problem = RowProblem::new(&model, 0, &y, &u, 0..y.len());
        let whole = RowFitSettings { subset_rows: usize::MAX, ..RowFitSettings::default() };
        let subset = RowFitSettings { subset_rows: 2000, ..RowFitSettings::default() };
        let exact = problem.fit(&[], None, &whole).expect("enough samples");
        let fast = RowProblem::new(&model, 0, &y, &u, 0..y.len()).fit(&[], None, &subset).expect("enough samples");
        // Both are the full data's optimum: the same RSS to well within the F tests'
        // resolution, estimates within a small fraction of their standard errors.
        let sigma2 = exact.noise_variance();
        assert_eq!(fast.n_rows, y.len());
        assert!((fast.rss - exact.rss).abs() <= 0.01 * sigma2, "{} vs {}", fast.rss, exact.rss);
        for j in 0..2 {
            let (a, b, se) = (fast.perturbations[j], exact.perturbations[j], exact.std_errors[j].expect("free"));
            assert!((a.gain_factor - b.gain_factor).abs() <= 0.2 * se.gain_factor, "{a:?} vs {b:?}");
            assert!((a.tau_factor - b.tau_factor).abs() <= 0.2 * se.tau_factor, "{a:?} vs {b:?}");
        }
        let held = problem.fit_best_of(&[1], &[Some(&exact.perturbations), None], &whole).expect("enough samples");
        let held_fast = RowProblem::new(&model, 0, &y, &u, 0..y.len())
            .fit_best_of(&[1], &[Some(&exact.perturbations), None], &subset)
            .expect("enough samples");
        assert!((held_fast.rss - held.rss).abs() <= 0.01 * sigma2, "{} vs {}", held_fast.rss, held.rss);
    }

    #[test]
    fn the_best_of_several_starts_is_the_lowest_of_their_fits() {
        let p11 = Perturbation { gain_factor: 1.2, added_delay: 3.0, ..Perturbation::default() };
        let (model, y, u) = row_one_data(p11, Perturbation::default(), 0.01);
        let problem = RowProblem::new(&model, 0, &y, &u, 0..y.len());
        let settings = RowFitSettings::default();
        // A start far off and the grid: the two fits end a rounding apart, and the best of
        // them is the lower one exactly.
        let wrong = [Perturbation { gain_factor: -0.5, tau_factor: 0.2, added_delay: 7.0 }; 2];
        let warm = problem.fit(&[1], Some(&wrong), &settings).expect("enough samples");
        let cold = problem.fit(&[1], None, &settings).expect("enough samples");
        let best = problem.fit_best_of(&[1], &[Some(&wrong), None], &settings).expect("enough samples");
        assert_eq!(best.rss, warm.rss.min(cold.rss));
        assert!((best.perturbations[0].added_delay - 3.0).abs() < 0.05, "{:?}", best.perturbations[0]);
    }

    #[test]
    fn a_second_order_structure_is_fitted_through_the_general_sampling() {
        let model = wood_berry();
        let Submodel::Fopdt(f) = *model.submodel(0, 0) else { panic!("Wood-Berry is first order") };
        let shape = Submodel::Rational(crate::plant::Rational {
            num: vec![f.gain],
            den: vec![4.0 * 12.7, 16.7, 1.0],
            delay: f.delay,
        });
        let structure = model.with_submodel(0, 0, shape.clone()).expect("a stable second-order lag");
        let p11 = Perturbation { gain_factor: 0.9, tau_factor: 1.25, added_delay: 1.5 };
        let (_, _, u) = row_one_data(Perturbation::default(), Perturbation::default(), 0.0);
        let plant = structure.with_submodel(0, 0, shape.perturbed(&p11).expect("valid")).expect("stable");
        let y = plant.discretise().simulate(&u).channel(0).to_vec();
        let base = RowProblem::new(&model, 0, &y, &u, 0..y.len());
        let fit = base.with_structure(&structure).fit(&[], None, &RowFitSettings::default()).expect("enough samples");
        let got = fit.perturbations[0];
        assert!((got.gain_factor - 0.9).abs() < 1e-4, "{got:?}");
        assert!((got.tau_factor - 1.25).abs() < 1e-4, "{got:?}");
        assert!((got.added_delay - 1.5).abs() < 1e-3, "{got:?}");
    }
}
