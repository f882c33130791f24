//! The linearisation of a row fit at one point (`JᵀJ`, `Jᵀr`, the RSS) and its damped
//! Gauss–Newton step, with each delay at a kink differentiated on the side it moves to; and
//! the small definite solves of the fit, through the crate's one Cholesky.

use nalgebra::{DMatrix, DVector};

use super::Freedom;
use super::kernels::{BLOCK, ColumnBlocks, products};
use super::lm::FitState;
use super::responses::simulate_columns;
use crate::linalg::cholesky::{Cholesky, definite};
use crate::plant::LagSensitivities;

/// Which one-sided derivative a delay at a kink is stepped with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Side {
    Above,
    Below,
    /// Both sides rise: the kink is the minimum in this delay for now.
    Held,
}

/// `JᵀJ`, `Jᵀr` and the RSS at one point; the parameter vector is
/// `[gain_j…, level…, (ln_tau_j, delay_j)…, offset]` over the free submodels and the levels. The products are over
/// the raw columns: the parameters' (delays differentiated from above), then the derivative
/// from below of each delay at a kink, then the constant.
pub(super) struct Linearisation {
    gram: DMatrix<f64>,
    gradient: DVector<f64>,
    pub(super) rss: f64,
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
    pub(super) fn normal_equations(&self) -> (DMatrix<f64>, DVector<f64>) {
        let columns: Vec<usize> = self.columns(&vec![Side::Above; self.kinks.len()]).into_iter().flatten().collect();
        let p = columns.len();
        let gram = DMatrix::from_fn(p, p, |a, b| self.gram[(columns[a], columns[b])]);
        let gradient = DVector::from_fn(p, |a, _| self.gradient[columns[a]]);
        (gram, gradient)
    }

    /// The damped Gauss–Newton step (parameter layout) and the decrease of the RSS the linear
    /// model predicts for it (`2 gᵀδ − δᵀ JᵀJ δ`; `gᵀδ` for the undamped step). A delay at a kink is differentiated on the side it moves to: from
    /// above unless that step lowers it, then from below unless that step raises it, else held.
    pub(super) fn step(&self, lambda: f64) -> Option<(DVector<f64>, f64)> {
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

impl FitState<'_, '_> {
    /// `JᵀJ`, `Jᵀr` and the RSS at the current point.
    fn linearise(&mut self) -> Linearisation {
        if !self.residual_current {
            self.fill_residual_of(None, self.offset);
            self.residual_current = true;
        }
        let (columns, gains) = (&self.current, &self.gains);
        let mut raw = RawColumns {
            sources: self.gain_columns.iter().map(|&j| Source::Stored(&columns.x[j][..])).collect(),
            lags: Vec::new(),
            wants_below: Vec::new(),
            blocks: Vec::new(),
        };
        let mut scale: Vec<f64> = vec![1.0; self.gain_columns.len()];
        let mut kinked = Vec::new();
        for &j in &self.free {
            let at_kink = columns.segment[j].is_some_and(|s| s.at_kink);
            // Only a first-order lag has a kink, and its derivative from below.
            let (ln_tau, delay, below) = match columns.lags[j] {
                Some(lag) => {
                    let lag_index = raw.lags.len();
                    raw.lags.push(lag.sensitivities(self.problem.u.channel(j), &columns.x[j]));
                    raw.wants_below.push(at_kink);
                    raw.blocks.push([0; 3].map(|_| vec![0.0; BLOCK]));
                    let derivative = |derivative| Source::Lag { lag: lag_index, derivative };
                    (derivative(LN_TAU), derivative(DELAY), at_kink.then(|| derivative(DELAY_BELOW)))
                }
                None => (Source::Stored(&columns.d_ln_tau[j][..]), Source::Stored(&columns.d_delay[j][..]), None),
            };
            if let Freedom::Free { with_tau: true } = self.freedom[j] {
                raw.sources.push(ln_tau);
                scale.push(gains[j]);
            }
            if let Some(below) = below {
                kinked.push((raw.sources.len(), j, below));
            }
            raw.sources.push(delay);
            scale.push(gains[j]);
        }
        let n_params = raw.sources.len() + 1;
        let mut kinks = Vec::with_capacity(kinked.len());
        for (param, j, below) in kinked {
            kinks.push((param, raw.sources.len()));
            raw.sources.push(below);
            scale.push(gains[j]);
        }
        scale.push(1.0);
        let (mut gram, mut gradient, rss) = products(&mut raw, &self.residual, &self.rows);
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
    pub(super) fn ensure_linearised(&mut self) {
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
}

/// A fit's raw columns for its products: the stored ones, and the derivatives of each
/// first-order lag, computed a block at a time.
struct RawColumns<'c> {
    sources: Vec<Source<'c>>,
    lags: Vec<LagSensitivities<'c>>,
    /// Whether each lag's derivative from below is a column.
    wants_below: Vec<bool>,
    /// Each lag's block of derivatives by `ln τ`, by the dead time from above and from below.
    blocks: Vec<[Vec<f64>; 3]>,
}

/// Where a raw column comes from.
#[derive(Debug, Clone, Copy)]
enum Source<'c> {
    Stored(&'c [f64]),
    /// One of a lag's derivatives: [`LN_TAU`], [`DELAY`] or [`DELAY_BELOW`].
    Lag {
        lag: usize,
        derivative: usize,
    },
}

const LN_TAU: usize = 0;
const DELAY: usize = 1;
const DELAY_BELOW: usize = 2;

impl ColumnBlocks for RawColumns<'_> {
    fn width(&self) -> usize {
        self.sources.len()
    }

    fn block(&mut self, start: usize, end: usize) -> Vec<&[f64]> {
        for ((lag, [ln_tau, above, below]), &wants_below) in
            self.lags.iter_mut().zip(&mut self.blocks).zip(&self.wants_below)
        {
            lag.fill(start, end, ln_tau, above, wants_below.then_some(&mut below[..]));
        }
        self.sources
            .iter()
            .map(|source| match *source {
                Source::Stored(column) => &column[start..end],
                Source::Lag { lag, derivative } => &self.blocks[lag][derivative][..end - start],
            })
            .collect()
    }
}

/// The Cholesky factor of a small symmetric positive definite matrix equilibrated to unit
/// diagonal, so regressors of very different sizes (a gain factor and a dead time) do not ruin
/// the conditioning; `None` when it is numerically singular.
pub(super) fn equilibrated_factor(gram: &DMatrix<f64>) -> Option<Cholesky> {
    Cholesky::equilibrated_by(gram.nrows(), |i, j| gram[(i, j)], definite)
}

/// `G⁻¹ r` into `x`; `false` when it is not finite.
pub(super) fn solve_into(factor: &Cholesky, rhs: &[f64], x: &mut [f64]) -> bool {
    x.copy_from_slice(rhs);
    factor.solve(x);
    x.iter().all(|v| v.is_finite())
}

/// Solves `G x = r` for a symmetric positive definite `G` ([`equilibrated_factor`]); `None`
/// when `G` is numerically singular or the solution is not finite.
pub(super) fn solve_scaled(gram: &DMatrix<f64>, rhs: &DVector<f64>) -> Option<DVector<f64>> {
    let mut x = DVector::zeros(gram.nrows());
    solve_into(&equilibrated_factor(gram)?, rhs.as_slice(), x.as_mut_slice()).then_some(x)
}

/// The inverse of a symmetric positive definite `G` ([`equilibrated_factor`]); `None` when `G`
/// is numerically singular or the inverse is not finite.
pub(super) fn invert_scaled(gram: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    let n = gram.nrows();
    let inverse = equilibrated_factor(gram)?.inverse();
    inverse.iter().all(|v| v.is_finite()).then(|| DMatrix::from_row_slice(n, n, &inverse))
}
