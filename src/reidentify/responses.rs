//! The responses a row fit simulates: each free submodel's unit-gain-factor response at given
//! dynamics and its derivatives with respect to `ln f` and the added delay, in closed form for
//! a first-order lag (from its own recursion, a block at a time) and through [`discretise`]
//! and forward differences for other shapes.

use super::{Freedom, RowProblem};
use crate::plant::{Fopdt, Perturbation, SampledLag, Submodel, discretise};

/// Parameters of one free submodel: the gain factor enters linearly; `ln f` and the added
/// delay nonlinearly. `ln f` keeps the factor positive without a constraint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Dynamics {
    pub(super) ln_tau: f64,
    pub(super) delay: f64,
}

/// Unit-gain-factor responses of the free submodels over the rows' horizon (`0..rows.end`;
/// empty for held inputs), with what their derivatives with respect to `ln f` and the added
/// delay are made from: a first-order lag's are computed a block at a time from its sampled
/// lag and its response ([`crate::plant::LagSensitivities`]), never stored whole; other
/// shapes' are stored, by forward differences.
pub(super) struct Columns {
    pub(super) x: Vec<Vec<f64>>,
    /// The sampled lag of each first-order submodel at these dynamics.
    pub(super) lags: Vec<Option<SampledLag>>,
    /// Of the other shapes (and of a lag that cannot be sampled, as zeros); empty for lags.
    pub(super) d_ln_tau: Vec<Vec<f64>>,
    /// From above (a longer dead time), as `d_ln_tau`.
    pub(super) d_delay: Vec<Vec<f64>>,
    /// Where the dead time of each first-order lag lies; `None` for other shapes.
    pub(super) segment: Vec<Option<Segment>>,
}

/// The whole samples of a first-order lag's total dead time, and whether it is exactly that
/// (a kink: the response is smooth in the dead time only between whole samples).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) struct Segment {
    pub(super) whole: usize,
    pub(super) at_kink: bool,
}

impl Columns {
    /// Room for the free submodels' responses.
    pub(super) fn new(freedom: &[Freedom], horizon: usize) -> Self {
        let n = freedom.len();
        Self {
            x: (0..n).map(|j| if freedom[j] == Freedom::Fixed { Vec::new() } else { vec![0.0; horizon] }).collect(),
            lags: vec![None; n],
            d_ln_tau: vec![Vec::new(); n],
            d_delay: vec![Vec::new(); n],
            segment: vec![None; n],
        }
    }

    /// The columns with the step column of each `active` level after the inputs' (at
    /// `inputs + break`; empty for the others), over `horizon` samples.
    pub(super) fn with_levels(mut self, levels: &[Vec<f64>], active: &[usize], horizon: usize) -> Self {
        for (k, level) in levels.iter().enumerate() {
            self.x.push(if active.contains(&k) { level[..horizon].to_vec() } else { Vec::new() });
        }
        self
    }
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
pub(super) fn simulate_response(problem: &RowProblem<'_>, j: usize, d: Dynamics, x: &mut [f64]) {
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

/// The response (as [`simulate_response`]) into `columns`, with what its derivatives are made
/// from ([`derivative_sources`]).
pub(super) fn simulate_columns(problem: &RowProblem<'_>, j: usize, d: Dynamics, columns: &mut Columns) {
    simulate_response(problem, j, d, &mut columns.x[j]);
    derivative_sources(problem, j, d, columns);
}

/// What the derivatives of submodel `j`'s response in `columns` (at dynamics `d`) with respect
/// to `ln f` and to the added delay are made from: the sampled lag of a first-order submodel
/// (whose derivative from below is wanted too where the dead time is a whole number of
/// samples), forward differences (which never cross the non-negative delay bound) otherwise.
pub(super) fn derivative_sources(problem: &RowProblem<'_>, j: usize, d: Dynamics, columns: &mut Columns) {
    let ts = problem.model.ts();
    let Columns { x, lags, d_ln_tau, d_delay, segment } = columns;
    let (x, d_ln_tau, d_delay) = (&x[j][..], &mut d_ln_tau[j], &mut d_delay[j]);
    (lags[j], segment[j]) = (None, None);
    let nominal = problem.structure_submodel(j);
    if let Submodel::Fopdt(f) = nominal
        && let Some(lag) = perturbed_lag(f, d).and_then(|lag| lag.sampled(ts))
    {
        lags[j] = Some(lag);
        // A pure gain only jumps with its dead time: no side to choose.
        if lag.a > 0.0 {
            segment[j] = Some(Segment { whole: lag.lag - 1, at_kink: lag.fraction == 0.0 });
        }
        return;
    }
    d_ln_tau.resize(x.len(), 0.0);
    d_delay.resize(x.len(), 0.0);
    let Submodel::Fopdt(_) = nominal else {
        let u = &problem.u.channel(j)[..x.len()];
        let h = 1e-5;
        let tau_step = generic_response(nominal, Dynamics { ln_tau: d.ln_tau + h, ..d }, ts, u);
        for ((s, a), b) in d_ln_tau.iter_mut().zip(&tau_step).zip(x) {
            *s = (a - b) / h;
        }
        let h = 1e-5 * ts;
        let delay_step = generic_response(nominal, Dynamics { delay: d.delay + h, ..d }, ts, u);
        for ((s, a), b) in d_delay.iter_mut().zip(&delay_step).zip(x) {
            *s = (a - b) / h;
        }
        return;
    };
    // A lag that cannot be sampled has a zero response, and zero derivatives.
    d_ln_tau.fill(0.0);
    d_delay.fill(0.0);
}

/// The first-order submodel `f` with the fit's time-constant factor and added delay (unit gain
/// factor); `None` where [`Submodel::perturbed`] would refuse them (a factor that is not a
/// positive finite number, a dead time below zero).
fn perturbed_lag(f: &Fopdt, d: Dynamics) -> Option<Fopdt> {
    let factor = d.ln_tau.exp();
    let lag = Fopdt { gain: f.gain, tau: f.tau * factor, delay: f.delay + d.delay };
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
