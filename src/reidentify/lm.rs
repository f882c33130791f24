//! The Levenberg–Marquardt iteration of one row fit: the fit's state (gains, dynamics, offset,
//! the responses at the current point, where a trial point's are evaluated too), the linear
//! solve of the gains, the damped iteration with its stopping rules, and the fitted row with
//! its standard errors.

use std::borrow::Cow;

use nalgebra::{DMatrix, DVector};

use super::grid::InputGrid;
use super::kernels::{dot_on, fill_residual, sum_on};
use super::linearise::{Linearisation, invert_scaled, solve_scaled};
use super::responses::{Columns, Dynamics, derivative_sources, simulate_columns, simulate_response};
use super::{FittedRow, Freedom, RELATIVE_RESOLUTION, RowFitSettings, RowProblem, residual_variance};
use crate::plant::Perturbation;
use crate::signal::Samples;

/// One fit of a row in progress: the parameters of the free submodels, their responses and
/// derivatives at the current point, and the residual there.
pub(super) struct FitState<'p, 'a> {
    pub(super) problem: &'p RowProblem<'a>,
    pub(super) rows: Samples,
    pub(super) n_params: usize,
    pub(super) freedom: Vec<Freedom>,
    pub(super) free: Vec<usize>,
    /// Every column whose coefficient enters linearly: the free submodels' responses (`free`,
    /// in order), then the levels the rows can estimate (at `freedom.len() + break`).
    pub(super) gain_columns: Vec<usize>,
    pub(super) gains: Vec<f64>,
    pub(super) dynamics: Vec<Dynamics>,
    pub(super) offset: f64,
    /// The columns at the current dynamics; the derivatives are stale after a grid move.
    /// A candidate step's responses are simulated into the same columns, since the RSS alone
    /// decides and an accepted step's become the current ones: a second set of responses as
    /// long as the record would double a long record's largest columns.
    pub(super) current: Columns,
    pub(super) derivatives_current: bool,
    /// Whether the free responses in `current` are the current point's, not those of a
    /// rejected candidate; [`Self::levenberg_marquardt`] makes them so again before it returns.
    pub(super) responses_current: bool,
    /// `target − Σ fixed responses` over the horizon: what the free part must explain (the
    /// target itself when nothing is held).
    pub(super) free_target: Cow<'a, [f64]>,
    pub(super) residual: Vec<f64>,
    /// Whether `residual` is the current point's (the linearisation reuses it).
    pub(super) residual_current: bool,
    pub(super) rss: f64,
    /// At the current point, once computed.
    pub(super) linear: Option<Linearisation>,
    /// At the point before, when the step from it ended the fit because the RSS fell as the
    /// linear model said it would: the fit's standard errors come from it.
    pub(super) converged_from: Option<Linearisation>,
}

impl<'p, 'a> FitState<'p, 'a> {
    pub(super) fn new(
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
        let mut free_target = Cow::Borrowed(&problem.target[..horizon]);
        for j in (0..n).filter(|&j| freedom[j] == Freedom::Fixed) {
            for (t, x) in free_target.to_mut().iter_mut().zip(&problem.held_response(j, horizon)) {
                *t -= x;
            }
        }
        let free: Vec<usize> = (0..n).filter(|&j| freedom[j] != Freedom::Fixed).collect();
        let levels = problem.active_levels(&rows);
        let gain_columns: Vec<usize> = free.iter().copied().chain(levels.iter().map(|&k| n + k)).collect();
        gains.resize(n + problem.level_breaks.len(), 0.0);
        let mut current = Columns::new(&freedom, horizon).with_levels(problem.level_columns(), &levels, horizon);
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
        let mut state = Self {
            problem,
            rows,
            n_params,
            freedom,
            free,
            gain_columns,
            gains,
            dynamics,
            offset: 0.0,
            current,
            derivatives_current,
            responses_current: true,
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

    /// `residual = free_target − Σ gains_j x_j − offset` on the fit's rows, from the responses
    /// in `current` (a candidate's while one is evaluated); the current gains where `gains` is
    /// `None`.
    pub(super) fn fill_residual_of(&mut self, gains: Option<&[f64]>, offset: f64) {
        let gains = gains.unwrap_or(&self.gains);
        fill_residual(
            &mut self.residual,
            &self.free_target,
            &self.gain_columns,
            gains,
            offset,
            &self.current.x,
            &self.rows,
        );
    }

    fn mean_offset(&mut self) -> f64 {
        self.fill_residual_of(None, 0.0);
        self.residual_current = false;
        sum_on(&self.residual, &self.rows) / self.rows.len() as f64
    }

    fn residual_sum_of_squares(&mut self) -> f64 {
        self.fill_residual_of(None, self.offset);
        self.residual_current = true;
        dot_on(&self.residual, &self.residual, &self.rows)
    }

    /// The normal equations of the gains and the offset for the current responses, columns in
    /// `gain_columns` order and the constant last.
    fn normal_equations(&self) -> NormalEquations {
        let rows = &self.rows;
        let target = &self.free_target;
        let columns: Vec<&[f64]> = self.gain_columns.iter().map(|&j| &self.current.x[j][..]).collect();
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
        gram.fill_upper_triangle_with_lower_triangle();
        NormalEquations { gram, rhs }
    }

    /// Gains and offset that fit best for the current responses (linear least squares), with
    /// the RSS computed from the residuals.
    pub(super) fn solve_linear(&mut self) -> Option<(Vec<f64>, f64, f64)> {
        let equations = self.normal_equations();
        let theta = solve_scaled(&equations.gram, &equations.rhs)?;
        let p = self.gain_columns.len() + 1;
        let mut gains = self.gains.clone();
        for (c, &j) in self.gain_columns.iter().enumerate() {
            gains[j] = theta[c];
        }
        let offset = theta[p - 1];
        self.fill_residual_of(Some(&gains), offset);
        self.residual_current = false;
        Some((gains, offset, dot_on(&self.residual, &self.residual, &self.rows)))
    }

    pub(super) fn levenberg_marquardt(&mut self, settings: &RowFitSettings) {
        if self.free.is_empty() {
            // Only the levels and the offset are left, and they enter linearly.
            if self.gain_columns.is_empty() {
                self.offset = self.mean_offset();
            } else if let Some((gains, offset, _)) = self.solve_linear() {
                (self.gains, self.offset) = (gains, offset);
            }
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
                    simulate_response(self.problem, j, dynamics[j], &mut self.current.x[j]);
                }
                self.responses_current = false;
                // The RSS alone decides; the products are taken only at a point that is kept.
                self.fill_residual_of(Some(&gains), offset);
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
                    self.responses_current = true;
                    for &j in &self.free {
                        derivative_sources(self.problem, j, dynamics[j], &mut self.current);
                    }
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
        self.restore_responses();
    }

    /// The current point's free responses simulated again where a rejected candidate's took
    /// their place: once per fit at most, where keeping them beside the candidate's cost a
    /// column as long as the record per free submodel. The simulation is the one that made
    /// them, so they are the same numbers.
    fn restore_responses(&mut self) {
        if self.responses_current {
            return;
        }
        for &j in &self.free {
            simulate_response(self.problem, j, self.dynamics[j], &mut self.current.x[j]);
        }
        self.responses_current = true;
    }

    /// The parameters moved by `step`: a time-constant factor by at most `e` per step, a dead
    /// time by at most two samples, never past the next whole sample and never below zero; and
    /// whether the step was taken whole.
    fn stepped(&self, step: &DVector<f64>) -> (Vec<f64>, Vec<Dynamics>, f64, bool) {
        let mut gains = self.gains.clone();
        let mut dynamics = self.dynamics.clone();
        for (c, &j) in self.gain_columns.iter().enumerate() {
            gains[j] += step[c];
        }
        let ts = self.problem.model.ts();
        let mut column = self.gain_columns.len();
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

    pub(super) fn perturbations(&self) -> Vec<Perturbation> {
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

    /// The fit's estimates, standard errors and sums; its prediction over every sample too
    /// `with_prediction`.
    pub(super) fn finish(mut self, n_params: usize, with_prediction: bool) -> FittedRow {
        let n = self.freedom.len();
        let n_rows = self.rows.len();
        let target = self.problem.target;
        let mean_square = dot_on(target, target, &self.rows) / n_rows.max(1) as f64;
        let variance_floor = RELATIVE_RESOLUTION * RELATIVE_RESOLUTION * mean_square;
        let sigma2 = residual_variance(self.rss, n_rows, n_params, variance_floor);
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
        let mut column = self.gain_columns.len();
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
        // The prediction covers every sample, a column as long as the record per row; the
        // iteration's own columns of that length are let go first.
        (self.residual, self.free_target) = (Vec::new(), Cow::Borrowed(&[][..]));
        let prediction = if with_prediction { self.prediction() } else { Vec::new() };
        FittedRow {
            perturbations,
            std_errors,
            free: self.freedom.iter().map(|f| *f != Freedom::Fixed).collect(),
            offset: self.offset,
            rss: self.rss,
            n_rows,
            n_params,
            prediction,
            variance_floor,
        }
    }

    /// The fitted output over every sample: held responses, free responses, the levels and
    /// the offset.
    fn prediction(&self) -> Vec<f64> {
        let n_all = self.problem.target.len();
        let mut prediction = vec![self.offset; n_all];
        let n = self.freedom.len();
        for &j in self.gain_columns.iter().filter(|&&j| j >= n) {
            let g = self.gains[j];
            for (p, x) in prediction.iter_mut().zip(&self.problem.level_columns()[j - n]) {
                *p += g * x;
            }
        }
        for j in 0..self.freedom.len() {
            if self.freedom[j] == Freedom::Fixed {
                for (p, x) in prediction.iter_mut().zip(&self.problem.held_response(j, n_all)) {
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
