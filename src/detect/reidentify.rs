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

use std::cell::OnceCell;
use std::ops::Range;

use nalgebra::{DMatrix, DVector};

use crate::plant::{Perturbation, Submodel, TfMatrix, discretise};
use crate::signal::Signals;

/// Knobs of the nonlinear fit; the defaults suit sampled FOPDT-like process data.
#[derive(Debug, Clone, PartialEq)]
pub struct RowFitSettings {
    /// Added dead times tried (in samples) when looking for a start point.
    pub delay_grid_samples: Range<i32>,
    /// Time-constant factors tried when looking for a start point.
    pub tau_grid: Vec<f64>,
    pub max_iterations: usize,
}

impl Default for RowFitSettings {
    fn default() -> Self {
        Self { delay_grid_samples: -2..8, tau_grid: vec![0.5, 1.0, 2.0], max_iterations: 60 }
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
    pub rows: Range<usize>,
    /// The structure free submodels are fitted in: the model itself, or the model with richer
    /// submodels where the data showed dynamics the model's cannot express. Held submodels are
    /// always the model's own.
    structure: &'a TfMatrix,
    /// Responses of every submodel at every start-grid point, computed on first use and shared
    /// by every fit of this problem (the free fit and each restricted one): they depend only on
    /// the submodel and the grid point. One problem is fitted with one `RowFitSettings`.
    start_grid: OnceCell<StartGrid>,
}

/// Per input, every start-grid point with the submodel's response at it.
type StartGrid = Vec<Vec<(Dynamics, Vec<f64>)>>;

impl<'a> RowProblem<'a> {
    pub fn new(model: &'a TfMatrix, output: usize, target: &'a [f64], u: &'a Signals, rows: Range<usize>) -> Self {
        Self { model, output, target, u, rows, structure: model, start_grid: OnceCell::new() }
    }

    /// The same problem with free submodels fitted in `structure`'s submodels (same size).
    pub fn with_structure<'b>(&self, structure: &'b TfMatrix) -> RowProblem<'b>
    where
        'a: 'b,
    {
        RowProblem { structure, ..RowProblem::new(self.model, self.output, self.target, self.u, self.rows.clone()) }
    }

    /// The submodel free fits of input `j` perturb.
    pub fn structure_submodel(&self, j: usize) -> &Submodel {
        self.structure.submodel(self.output, j)
    }

    fn start_grid(&self, settings: &RowFitSettings) -> &[Vec<(Dynamics, Vec<f64>)>] {
        self.start_grid.get_or_init(|| {
            let ts = self.model.ts();
            (0..self.model.n_inputs())
                .map(|j| {
                    let sub = self.structure_submodel(j);
                    if matches!(sub, Submodel::Zero) {
                        return Vec::new();
                    }
                    let lowest = -sub.delay();
                    let taus: &[f64] = if has_dynamics(sub) { &settings.tau_grid } else { &[1.0] };
                    let mut grid = Vec::new();
                    for added in settings.delay_grid_samples.clone() {
                        let delay = f64::from(added) * ts;
                        if delay < lowest {
                            continue;
                        }
                        for &tau in taus {
                            let d = Dynamics { ln_tau: tau.ln(), delay };
                            grid.push((d, response(self, j, d)));
                        }
                    }
                    grid
                })
                .collect()
        })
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
        let freedom: Vec<Freedom> = (0..self.model.n_inputs())
            .map(|j| {
                // A path the model lacks is free once the structure gives it a shape.
                let sub = self.structure_submodel(j);
                if held.contains(&j) || matches!(sub, Submodel::Zero) || sub.steady_state_gain() == 0.0 {
                    Freedom::Fixed
                } else {
                    Freedom::Free { with_tau: has_dynamics(self.structure_submodel(j)) }
                }
            })
            .collect();
        let n_params = 1 + freedom
            .iter()
            .map(|f| match f {
                Freedom::Fixed => 0,
                Freedom::Free { with_tau } => 2 + usize::from(*with_tau),
            })
            .sum::<usize>();
        let found = self.rows.len();
        if found < n_params + 10 {
            return Err(ReidentifyError::TooFewSamples { output: self.output + 1, needed: n_params + 10, found });
        }
        let mut state = FitState::new(self, freedom.clone(), start);
        if start.is_some() {
            state.levenberg_marquardt(settings.max_iterations);
            return Ok(state.finish(n_params));
        }
        // Two starts: the grid (robust to a dead time far from the model's) and the model
        // itself (robust when two submodels of the row are wrong at once and the grid, which
        // moves one submodel at a time, pairs them wrongly). The better optimum wins. With one
        // free submodel the grid is exhaustive and there is nothing to pair.
        let n_free = freedom.iter().filter(|f| **f != Freedom::Fixed).count();
        state.search_start(settings);
        state.levenberg_marquardt(settings.max_iterations);
        if n_free < 2 {
            return Ok(state.finish(n_params));
        }
        let mut from_model = FitState::new(self, freedom, None);
        from_model.levenberg_marquardt(settings.max_iterations);
        let best = if from_model.rss < state.rss { from_model } else { state };
        Ok(best.finish(n_params))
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
#[derive(Debug, Clone, Copy)]
struct Dynamics {
    ln_tau: f64,
    delay: f64,
}

struct FitState<'p, 'a> {
    problem: &'p RowProblem<'a>,
    freedom: Vec<Freedom>,
    free: Vec<usize>,
    gains: Vec<f64>,
    dynamics: Vec<Dynamics>,
    offset: f64,
    /// Unit-gain-factor response of each submodel at its current dynamics.
    responses: Vec<Vec<f64>>,
    /// `target − Σ fixed responses`: what the free part must explain.
    free_target: Vec<f64>,
    rss: f64,
    jacobian: Option<DMatrix<f64>>,
}

impl<'p, 'a> FitState<'p, 'a> {
    fn new(problem: &'p RowProblem<'a>, freedom: Vec<Freedom>, start: Option<&[Perturbation]>) -> Self {
        let n = freedom.len();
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
        let responses: Vec<Vec<f64>> = (0..n)
            .map(|j| match freedom[j] {
                Freedom::Fixed => held_response(problem, j),
                Freedom::Free { .. } => response(problem, j, dynamics[j]),
            })
            .collect();
        let mut free_target = problem.target.to_vec();
        for j in (0..n).filter(|&j| freedom[j] == Freedom::Fixed) {
            for (t, x) in free_target.iter_mut().zip(&responses[j]) {
                *t -= x;
            }
        }
        let free = (0..n).filter(|&j| freedom[j] != Freedom::Fixed).collect();
        let mut state = Self {
            problem,
            freedom,
            free,
            gains,
            dynamics,
            offset: 0.0,
            responses,
            free_target,
            rss: f64::INFINITY,
            jacobian: None,
        };
        state.offset = state.mean_offset();
        state.rss = state.residual_sum_of_squares(&state.gains, state.offset, &state.responses);
        state
    }

    /// Inputs whose submodel the fit moves, fixed at construction (per-sample sums use it).
    fn free_indices(&self) -> Vec<usize> {
        self.free.clone()
    }

    fn mean_offset(&self) -> f64 {
        let rows = self.problem.rows.clone();
        let n = rows.len() as f64;
        rows.map(|k| self.free_target[k] - self.free_part(k, &self.gains, &self.responses)).sum::<f64>() / n
    }

    fn free_part(&self, k: usize, gains: &[f64], responses: &[Vec<f64>]) -> f64 {
        self.free.iter().map(|&j| gains[j] * responses[j][k]).sum()
    }

    fn residual_sum_of_squares(&self, gains: &[f64], offset: f64, responses: &[Vec<f64>]) -> f64 {
        let free = self.free_indices();
        self.problem
            .rows
            .clone()
            .map(|k| {
                let fit: f64 = free.iter().map(|&j| gains[j] * responses[j][k]).sum::<f64>() + offset;
                (self.free_target[k] - fit).powi(2)
            })
            .sum()
    }

    /// The normal equations of the gains and the offset for `responses`: columns are the free
    /// submodels' responses (in `free` order) and a constant.
    fn normal_equations(&self, responses: &[Vec<f64>]) -> NormalEquations {
        let rows = self.problem.rows.clone();
        let target = &self.free_target[rows.clone()];
        let columns: Vec<&[f64]> = self.free.iter().map(|&j| &responses[j][rows.clone()]).collect();
        let p = columns.len() + 1;
        let mut gram = DMatrix::<f64>::zeros(p, p);
        let mut rhs = DVector::<f64>::zeros(p);
        for (a, x) in columns.iter().enumerate() {
            for (b, z) in columns.iter().enumerate().take(a + 1) {
                gram[(a, b)] = dot(x, z);
            }
            gram[(p - 1, a)] = x.iter().sum();
            rhs[a] = dot(x, target);
        }
        gram[(p - 1, p - 1)] = target.len() as f64;
        rhs[p - 1] = target.iter().sum();
        symmetrise(&mut gram);
        NormalEquations { gram, rhs, target_square: dot(target, target) }
    }

    /// Gains, offset and RSS when free submodel `j`'s response is `candidate` and the others
    /// are as in `base` (built for the current responses): only `j`'s row and column change,
    /// so a grid point costs a few dot products instead of a new regression.
    fn solve_with(&self, base: &NormalEquations, j: usize, candidate: &[f64]) -> Option<(Vec<f64>, f64, f64)> {
        let rows = self.problem.rows.clone();
        let c = self.free.iter().position(|&f| f == j)?;
        let x = &candidate[rows.clone()];
        let mut gram = base.gram.clone();
        let mut rhs = base.rhs.clone();
        for (b, &k) in self.free.iter().enumerate() {
            let value = if b == c { dot(x, x) } else { dot(x, &self.responses[k][rows.clone()]) };
            gram[(c, b)] = value;
            gram[(b, c)] = value;
        }
        let p = self.free.len() + 1;
        let sum: f64 = x.iter().sum();
        gram[(c, p - 1)] = sum;
        gram[(p - 1, c)] = sum;
        rhs[c] = dot(x, &self.free_target[rows]);
        let theta = solve_scaled(&gram, &rhs)?;
        // At the least-squares solution RSS = t't − θ'(X't): exact up to rounding, which at
        // the grid's purpose (ranking start points) is far below any difference that matters.
        let rss = (base.target_square - theta.dot(&rhs)).max(0.0);
        let mut gains = self.gains.clone();
        for (index, &free) in self.free.iter().enumerate() {
            gains[free] = theta[index];
        }
        Some((gains, theta[p - 1], rss))
    }

    /// Gains and offset that fit best for the current responses (linear least squares).
    fn solve_linear(&self, responses: &[Vec<f64>]) -> Option<(Vec<f64>, f64, f64)> {
        let equations = self.normal_equations(responses);
        let theta = solve_scaled(&equations.gram, &equations.rhs)?;
        let p = self.free.len() + 1;
        let mut gains = self.gains.clone();
        for (c, &j) in self.free.iter().enumerate() {
            gains[j] = theta[c];
        }
        let offset = theta[p - 1];
        let rss = self.residual_sum_of_squares(&gains, offset, responses);
        Some((gains, offset, rss))
    }

    /// A start point: for each free submodel in turn, the best (dead time, time constant) on a
    /// grid with the gains solved exactly, the others held where they are. The nominal model is
    /// on the grid, so the start is never worse than "no mismatch".
    fn search_start(&mut self, settings: &RowFitSettings) {
        if let Some((gains, offset, rss)) = self.solve_linear(&self.responses) {
            (self.gains, self.offset, self.rss) = (gains, offset, rss);
        }
        let grid = self.problem.start_grid(settings);
        let free = self.free_indices();
        // The best grid point of submodel `j` with the others where they are.
        let best_point = |state: &Self, j: usize| {
            let base = state.normal_equations(&state.responses);
            grid[j]
                .iter()
                .enumerate()
                .filter_map(|(index, (_, candidate))| state.solve_with(&base, j, candidate).map(|fit| (index, fit)))
                .min_by(|a, b| a.1.2.total_cmp(&b.1.2))
        };
        // Greedy first: the one submodel whose best grid point alone explains the most goes
        // first, so that the usual single mismatch is placed before any other submodel can
        // move to compensate for it. Then two sweeps: the second revisits each submodel once
        // the others have moved, which matters when two submodels of a row are wrong at once.
        let explained = |j: usize| best_point(self, j).map_or(f64::INFINITY, |(_, fit)| fit.2);
        let first = free.iter().copied().min_by(|&a, &b| explained(a).total_cmp(&explained(b)));
        let sweep: Vec<usize> = first.into_iter().chain(free.iter().copied()).chain(free.iter().copied()).collect();
        for j in sweep {
            let Some((index, _)) = best_point(self, j) else { continue };
            let (dynamics, candidate) = &grid[j][index];
            let mut responses = self.responses.clone();
            responses[j] = candidate.clone();
            if let Some((gains, offset, rss)) = self.solve_linear(&responses)
                && rss < self.rss
            {
                (self.gains, self.offset, self.rss) = (gains, offset, rss);
                self.responses = responses;
                self.dynamics[j] = *dynamics;
            }
        }
    }

    /// Parameter vector layout: `[gain_j…, (ln_tau_j, delay_j)…, offset]` over free submodels.
    fn jacobian(&self) -> DMatrix<f64> {
        let free = self.free_indices();
        let rows = self.problem.rows.clone();
        let n_nonlinear: usize = free.iter().map(|&j| self.nonlinear_count(j)).sum();
        let p = free.len() + n_nonlinear + 1;
        let mut jac = DMatrix::<f64>::zeros(rows.len(), p);
        for (c, &j) in free.iter().enumerate() {
            for (r, k) in rows.clone().enumerate() {
                jac[(r, c)] = self.responses[j][k];
            }
        }
        let mut column = free.len();
        for &j in &free {
            for which in self.nonlinear_parameters(j) {
                let (stepped, h) = self.stepped(j, which);
                let shifted = response(self.problem, j, stepped);
                for (r, k) in rows.clone().enumerate() {
                    jac[(r, column)] = self.gains[j] * (shifted[k] - self.responses[j][k]) / h;
                }
                column += 1;
            }
        }
        jac.column_mut(p - 1).fill(1.0);
        jac
    }

    fn nonlinear_count(&self, j: usize) -> usize {
        self.nonlinear_parameters(j).len()
    }

    fn nonlinear_parameters(&self, j: usize) -> Vec<NonlinearParameter> {
        match self.freedom[j] {
            Freedom::Fixed => vec![],
            Freedom::Free { with_tau: true } => vec![NonlinearParameter::LnTau, NonlinearParameter::Delay],
            Freedom::Free { with_tau: false } => vec![NonlinearParameter::Delay],
        }
    }

    /// The dynamics of submodel `j` moved a small step in one parameter, and the step. The
    /// delay steps forward so that it never crosses the non-negative bound.
    fn stepped(&self, j: usize, which: NonlinearParameter) -> (Dynamics, f64) {
        let mut d = self.dynamics[j];
        match which {
            NonlinearParameter::LnTau => {
                let h = 1e-5;
                d.ln_tau += h;
                (d, h)
            }
            NonlinearParameter::Delay => {
                let h = 1e-5 * self.problem.model.ts();
                d.delay += h;
                (d, h)
            }
        }
    }

    fn levenberg_marquardt(&mut self, max_iterations: usize) {
        let free = self.free_indices();
        if free.is_empty() {
            self.offset = self.mean_offset();
            self.rss = self.residual_sum_of_squares(&self.gains, self.offset, &self.responses);
            return;
        }
        let mut lambda = 1e-3;
        for _ in 0..max_iterations {
            let jac = self.jacobian();
            let residual = DVector::from_iterator(
                self.problem.rows.len(),
                self.problem
                    .rows
                    .clone()
                    .map(|k| self.free_target[k] - self.free_part(k, &self.gains, &self.responses) - self.offset),
            );
            let gram = jac.transpose() * &jac;
            let gradient = jac.transpose() * &residual;
            let mut improved = false;
            for _ in 0..12 {
                let mut damped = gram.clone();
                for d in 0..damped.nrows() {
                    damped[(d, d)] += lambda * gram[(d, d)].max(1e-300);
                }
                let Some(step) = solve_scaled(&damped, &gradient) else {
                    lambda *= 10.0;
                    continue;
                };
                let candidate = self.apply(&free, &step);
                if candidate.rss < self.rss {
                    let relative_gain = (self.rss - candidate.rss) / self.rss.max(f64::MIN_POSITIVE);
                    self.accept(candidate);
                    lambda = (lambda / 3.0).max(1e-12);
                    improved = relative_gain > 1e-9;
                    break;
                }
                lambda *= 4.0;
            }
            if !improved {
                break;
            }
        }
        self.jacobian = Some(self.jacobian());
    }

    fn apply(&self, free: &[usize], step: &DVector<f64>) -> Candidate {
        let mut gains = self.gains.clone();
        let mut dynamics = self.dynamics.clone();
        let mut responses = self.responses.clone();
        for (c, &j) in free.iter().enumerate() {
            gains[j] += step[c];
        }
        let mut column = free.len();
        for &j in free {
            let lowest = -self.problem.model.submodel(self.problem.output, j).delay();
            for which in self.nonlinear_parameters(j) {
                match which {
                    NonlinearParameter::LnTau => dynamics[j].ln_tau += step[column].clamp(-1.0, 1.0),
                    NonlinearParameter::Delay => {
                        let ts = self.problem.model.ts();
                        dynamics[j].delay = (dynamics[j].delay + step[column].clamp(-2.0 * ts, 2.0 * ts)).max(lowest);
                    }
                }
                column += 1;
            }
            responses[j] = response(self.problem, j, dynamics[j]);
        }
        let offset = self.offset + step[column];
        let rss = self.residual_sum_of_squares(&gains, offset, &responses);
        Candidate { gains, dynamics, responses, offset, rss }
    }

    fn accept(&mut self, c: Candidate) {
        self.gains = c.gains;
        self.dynamics = c.dynamics;
        self.responses = c.responses;
        self.offset = c.offset;
        self.rss = c.rss;
    }

    fn finish(self, n_params: usize) -> FittedRow {
        let n = self.freedom.len();
        let free = self.free_indices();
        let n_rows = self.problem.rows.len();
        let sigma2 = self.rss / (n_rows.saturating_sub(n_params)).max(1) as f64;
        let covariance = self.jacobian.as_ref().and_then(|jac| {
            let gram = jac.transpose() * jac;
            invert_scaled(&gram).map(|inv| inv * sigma2)
        });
        let mut perturbations = vec![Perturbation::default(); n];
        let mut std_errors = vec![None; n];
        let mut column = free.len();
        for (c, &j) in free.iter().enumerate() {
            let tau_factor = self.dynamics[j].ln_tau.exp();
            perturbations[j] =
                Perturbation { gain_factor: self.gains[j], tau_factor, added_delay: self.dynamics[j].delay };
            let se = |col: usize| covariance.as_ref().map_or(f64::NAN, |cov| cov[(col, col)].max(0.0).sqrt());
            let mut error = Perturbation { gain_factor: se(c), tau_factor: 0.0, added_delay: 0.0 };
            for which in self.nonlinear_parameters(j) {
                match which {
                    // Delta method: d f = f d(ln f).
                    NonlinearParameter::LnTau => error.tau_factor = tau_factor * se(column),
                    NonlinearParameter::Delay => error.added_delay = se(column),
                }
                column += 1;
            }
            std_errors[j] = Some(error);
        }
        let prediction: Vec<f64> = (0..self.problem.target.len())
            .map(|k| {
                self.problem.target[k] - self.free_target[k]
                    + self.free_part(k, &self.gains, &self.responses)
                    + self.offset
            })
            .collect();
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
}

struct NormalEquations {
    gram: DMatrix<f64>,
    rhs: DVector<f64>,
    target_square: f64,
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

struct Candidate {
    gains: Vec<f64>,
    dynamics: Vec<Dynamics>,
    responses: Vec<Vec<f64>>,
    offset: f64,
    rss: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum NonlinearParameter {
    LnTau,
    Delay,
}

/// The model's own submodel `j` driven by the whole input `u_j`.
fn held_response(problem: &RowProblem<'_>, j: usize) -> Vec<f64> {
    discretise(problem.model.submodel(problem.output, j), problem.model.ts()).simulate(problem.u.channel(j))
}

/// Unit-gain-factor response of submodel `j` (in the fit's structure) with the given dynamics
/// to the whole input `u_j`.
fn response(problem: &RowProblem<'_>, j: usize, d: Dynamics) -> Vec<f64> {
    let nominal = problem.structure_submodel(j);
    let p = Perturbation { gain_factor: 1.0, tau_factor: d.ln_tau.exp(), added_delay: d.delay };
    // A perturbation the fit proposes can only fail by a dead time below zero (clamped before
    // we get here) or an overflow of an absurd time constant: such a candidate explains
    // nothing, which a zero response says and the line search then rejects.
    match nominal.perturbed(&p) {
        Ok(sub) => discretise(&sub, problem.model.ts()).simulate(problem.u.channel(j)),
        Err(_) => vec![0.0; problem.u.n_samples()],
    }
}

fn symmetrise(m: &mut DMatrix<f64>) {
    for a in 0..m.nrows() {
        for b in 0..a {
            m[(b, a)] = m[(a, b)];
        }
    }
}

/// Solves `G x = r` for a symmetric positive semi-definite `G` after scaling it to unit
/// diagonal, so regressors of very different sizes (a gain factor and a dead time) do not ruin
/// the conditioning; `None` when the scaled matrix is numerically singular.
fn solve_scaled(gram: &DMatrix<f64>, rhs: &DVector<f64>) -> Option<DVector<f64>> {
    let scale = DVector::from_iterator(
        gram.nrows(),
        (0..gram.nrows()).map(|d| {
            let g = gram[(d, d)];
            if g > 0.0 { 1.0 / g.sqrt() } else { 1.0 }
        }),
    );
    let scaled = DMatrix::from_fn(gram.nrows(), gram.ncols(), |a, b| gram[(a, b)] * scale[a] * scale[b]);
    let chol = scaled.cholesky()?;
    let y = chol.solve(&rhs.component_mul(&scale));
    let x = y.component_mul(&scale);
    x.iter().all(|v| v.is_finite()).then_some(x)
}

fn invert_scaled(gram: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    let n = gram.nrows();
    let mut inverse = DMatrix::zeros(n, n);
    for c in 0..n {
        let mut unit = DVector::zeros(n);
        unit[c] = 1.0;
        inverse.set_column(c, &solve_scaled(gram, &unit)?);
    }
    Some(inverse)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plant::wood_berry;

    /// Wood-Berry under a rich open-loop excitation, with the plant's row 1 perturbed.
    fn row_one_data(p11: Perturbation, p12: Perturbation, noise: f64) -> (TfMatrix, Vec<f64>, Signals) {
        use rand::{Rng, SeedableRng};
        let model = wood_berry();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let n = 1500;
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
}
