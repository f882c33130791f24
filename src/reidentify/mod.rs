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
//! dead time) come from the same filter pass; other shapes go through
//! [`crate::plant::discretise`] and forward differences. The response is smooth in the dead
//! time only between whole samples, and true dead times are usually whole samples, so the
//! optimum often sits on a kink: a step stops at the next whole sample, and there the dead time
//! is differentiated on the side it moves to (or held, when both sides rise). Grid points that
//! differ only in whole samples of dead time are one response shifted, and a grid point is
//! ranked by a one-column update of the others' solved regression. A candidate is judged by its
//! RSS alone; `JᵀJ` and `Jᵀr` are accumulated in one blocked pass over the rows at the points
//! that are kept. The iteration stops once a Gauss–Newton step would gain, or a step did gain,
//! less than a small fraction of the noise variance: below what any F statistic built on the
//! RSS can resolve. On long records the iteration runs on a leading subset of the rows and
//! finishes on all of them.
//!
//! The room's files follow those steps: [`RowFitSettings`] in `settings`, the start grid in
//! `grid`, the Levenberg–Marquardt iteration in `lm`, the linearisation and its damped step in
//! `linearise`, the simulated responses and their derivatives in `responses`, and the
//! per-sample kernels in `kernels`. Detection ([`crate::detect`]) fits and tests rows through
//! it; diagnosis re-identifies flagged submodels through detection's row fit.

use std::cell::OnceCell;

use crate::plant::{Perturbation, Submodel, TfMatrix};
use crate::signal::{Samples, Signals};

mod grid;
mod kernels;
mod linearise;
mod lm;
mod responses;
mod settings;
#[cfg(test)]
mod tests;

use grid::InputGrid;
use lm::FitState;
use responses::{Dynamics, submodel_response};
pub use settings::RowFitSettings;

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
    /// Residual sum of squares over the fitted rows.
    pub rss: f64,
    /// Samples the fit's error counts.
    pub n_rows: usize,
    /// Parameters estimated, the offset and the levels included (what the F tests' degrees of
    /// freedom count).
    pub n_params: usize,
    /// The fitted output over every sample (not only the fitted rows); empty where a caller
    /// that needs only the fit's sums has let it go.
    pub prediction: Vec<f64>,
    /// The least noise variance the row's data can show: [`RELATIVE_RESOLUTION`] of the
    /// target's root mean square, squared.
    pub variance_floor: f64,
}

/// Relative size below which a residual is taken for the round-off of the arithmetic that made
/// the data, not for noise. On noise-free data (a simulation with no noise) a right model
/// leaves residuals near 10^-15 of the signal, and the differences between two fits at that
/// level are no evidence of anything; measured data carry noise many orders of magnitude
/// above it.
pub const RELATIVE_RESOLUTION: f64 = 1e-10;

impl FittedRow {
    /// The residual variance `RSS / (N − p)`, the fit's estimate of the noise variance, and
    /// never below what the data can resolve ([`FittedRow::variance_floor`]).
    pub fn noise_variance(&self) -> f64 {
        residual_variance(self.rss, self.n_rows, self.n_params, self.variance_floor)
    }
}

/// `RSS / (N − p)`, never below `floor`.
fn residual_variance(rss: f64, n_rows: usize, n_params: usize, floor: f64) -> f64 {
    (rss / (n_rows.saturating_sub(n_params)).max(1) as f64).max(floor)
}

/// Fitting problem for output `output` (0-based) of `model`.
pub struct RowProblem<'a> {
    /// The model under test; held submodels are its own.
    pub model: &'a TfMatrix,
    /// The row, 0-based.
    pub output: usize,
    /// What the row's submodels together must explain: `y_i`, or `e_i + Σ_j G_ij u_j`.
    pub target: &'a [f64],
    /// The inputs, over the same samples as `target`.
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
    /// Samples at which the row's level may jump (a load that steps), in increasing order:
    /// each adds a level, estimated with the gains.
    level_breaks: Vec<usize>,
    /// `1` from each break on and `0` before it, over every sample, built on first use.
    level_columns: OnceCell<Vec<Vec<f64>>>,
}

impl<'a> RowProblem<'a> {
    /// The problem of fitting row `output` of `model` to `target` from `u` on `rows`, free
    /// submodels in the model's own structure.
    pub fn new(
        model: &'a TfMatrix,
        output: usize,
        target: &'a [f64],
        u: &'a Signals,
        rows: impl Into<Samples>,
    ) -> Self {
        Self {
            model,
            output,
            target,
            u,
            rows: rows.into(),
            structure: model,
            start_grid: OnceCell::new(),
            level_breaks: Vec::new(),
            level_columns: OnceCell::new(),
        }
    }

    /// The same problem with a level of its own after each of `breaks` (sample indices): where
    /// a load stepped, its transient left out of the rows, and the row's level after it is
    /// unknown. The breaks must lie outside the rows.
    pub fn with_level_breaks(mut self, breaks: &[usize]) -> Self {
        self.level_breaks = breaks.to_vec();
        self.level_columns = OnceCell::new();
        self
    }

    /// The same problem with free submodels fitted in `structure`'s submodels (same size).
    pub fn with_structure<'b>(&self, structure: &'b TfMatrix) -> RowProblem<'b>
    where
        'a: 'b,
    {
        let problem = RowProblem::new(self.model, self.output, self.target, self.u, self.rows.clone());
        RowProblem { structure, ..problem.with_level_breaks(&self.level_breaks) }
    }

    /// The levels a fit on `rows` can estimate: each break whose stretch (up to the next break)
    /// holds rows, less the first of them when no row lies before it (the offset is that level).
    fn active_levels(&self, rows: &Samples) -> Vec<usize> {
        let n = self.target.len();
        let stretch_has_rows = |from: usize, to: usize| !rows.within(from..to).is_empty();
        let first = self.level_breaks.first().copied().unwrap_or(n);
        let mut active: Vec<usize> = (0..self.level_breaks.len())
            .filter(|&k| stretch_has_rows(self.level_breaks[k], self.level_breaks.get(k + 1).copied().unwrap_or(n)))
            .collect();
        if !stretch_has_rows(0, first) && !active.is_empty() {
            active.remove(0);
        }
        active
    }

    /// The step column of each level break over every sample.
    fn level_columns(&self) -> &[Vec<f64>] {
        self.level_columns.get_or_init(|| {
            let n = self.target.len();
            self.level_breaks.iter().map(|&b| (0..n).map(|k| if k >= b { 1.0 } else { 0.0 }).collect()).collect()
        })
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

    /// The model's own submodel `j` driven by the input `u_j` over its first `horizon` samples.
    /// It is simulated again for each fit rather than kept: on a long record each kept
    /// response is a column as long as the record, per held input and row.
    fn held_response(&self, j: usize, horizon: usize) -> Vec<f64> {
        submodel_response(self.model.submodel(self.output, j), self.model.ts(), &self.u.channel(j)[..horizon])
    }
}

/// Why a row could not be fitted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ReidentifyError {
    /// Fewer samples than the parameters and ten more.
    #[error("{needed} samples are needed to fit output {output}, got {found}")]
    TooFewSamples {
        /// The row, 1-based.
        output: usize,
        /// Samples the fit needs.
        needed: usize,
        /// Samples it was given.
        found: usize,
    },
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
        self.fit_best_of_keeping(held, starts, settings, true)
    }

    /// [`RowProblem::fit_best_of`] for a caller that reads only the fit's estimates and sums
    /// (a restricted fit of a test): its `prediction` is left empty. A held submodel's part of
    /// it would be simulated again over the whole record, and the column it fills is as long
    /// as the record, in the tests' busiest moment.
    pub fn fit_best_of_sums(
        &self,
        held: &[usize],
        starts: &[Option<&[Perturbation]>],
        settings: &RowFitSettings,
    ) -> Result<FittedRow, ReidentifyError> {
        self.fit_best_of_keeping(held, starts, settings, false)
    }

    fn fit_best_of_keeping(
        &self,
        held: &[usize],
        starts: &[Option<&[Perturbation]>],
        settings: &RowFitSettings,
        with_prediction: bool,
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
        let n_params = 1
            + self.active_levels(&self.rows).len()
            + freedom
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
            return self.fit_best_of_keeping(held, &[None], settings, with_prediction);
        };
        if best.rows == self.rows {
            return Ok(best.finish(n_params, with_prediction));
        }
        // The subset's optimum is within a fraction of a standard error of the full one, where
        // the problem is nearly linear: a Gauss–Newton step or two on all rows finishes it, and
        // the RSS every test uses is the full data's at the full data's optimum.
        let start = best.perturbations();
        // Its columns go before the polish allocates its own, as long as the record.
        drop(best);
        let mut polished = FitState::new(self, freedom, Some(&start), self.rows.clone(), n_params, None);
        polished.levenberg_marquardt(settings);
        Ok(polished.finish(n_params, with_prediction))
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
        // moves one submodel or one pair at a time, pairs them wrongly). The better optimum wins. With one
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
