//! Draws of hidden mismatches for the tests that hide an effect in closed-loop data and require
//! the analysis, given only the data and the nominal model, to find it.

use mpmscope::data::Dataset;
use mpmscope::plant::{Perturbation, Rational, Submodel, TfMatrix, wood_berry};
use mpmscope::signal::NoiseSpec;
use mpmscope::sim::{ClosedLoopSpec, Mismatch, PAPER_NOISE_SIGMA, run_closed_loop};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// What was hidden in one submodel.
#[derive(Debug, Clone, PartialEq)]
pub enum Hidden {
    Gain(f64),
    TimeConstant(f64),
    /// Added dead time in samples (`ts` = 1 for Wood-Berry).
    Delay(f64),
    /// The plant's submodel is second order, `(tau1 s + 1)(tau2 s + 1)` with the model's gain,
    /// the model's dead time and `tau1 + tau2` the model's time constant.
    SecondOrder {
        ratio: f64,
    },
}

impl Hidden {
    pub fn cause(&self) -> &'static str {
        match self {
            Hidden::Gain(_) => "gain",
            Hidden::TimeConstant(_) => "time_constant",
            Hidden::Delay(_) => "delay",
            Hidden::SecondOrder { .. } => "dynamics",
        }
    }

    /// The plant's submodel given the model's.
    pub fn apply(&self, model: &Submodel) -> Submodel {
        let perturbed = |p: Perturbation| model.perturbed(&p).expect("drawn perturbations are valid");
        match *self {
            Hidden::Gain(f) => perturbed(Perturbation { gain_factor: f, ..Perturbation::default() }),
            Hidden::TimeConstant(f) => perturbed(Perturbation { tau_factor: f, ..Perturbation::default() }),
            Hidden::Delay(d) => perturbed(Perturbation { added_delay: d, ..Perturbation::default() }),
            Hidden::SecondOrder { ratio } => {
                let Submodel::Fopdt(f) = model else { panic!("second-order draws need a first-order model") };
                let (t1, t2) = (f.tau / (1.0 + ratio), f.tau * ratio / (1.0 + ratio));
                Submodel::Rational(Rational { num: vec![f.gain], den: vec![t1 * t2, t1 + t2, 1.0], delay: f.delay })
            }
        }
    }
}

/// One draw: where the mismatches are (0-based output, input) and what they are.
#[derive(Debug, Clone)]
pub struct Draw {
    pub hidden: Vec<((usize, usize), Hidden)>,
    pub noise_scale: f64,
    pub seed: u64,
}

impl Draw {
    pub fn locations(&self) -> Vec<(usize, usize)> {
        let mut l: Vec<_> = self.hidden.iter().map(|(at, _)| *at).collect();
        l.sort();
        l
    }

    /// The closed-loop data of this draw: the plant is the nominal Wood-Berry model with the
    /// hidden changes, under the paper's MPC and setpoints, noise σ × `noise_scale`.
    pub fn simulate(&self) -> (TfMatrix, Dataset) {
        let model = wood_berry();
        let mut plant = model.clone();
        for ((i, j), hidden) in &self.hidden {
            plant = plant.with_submodel(*i, *j, hidden.apply(model.submodel(*i, *j))).expect("valid plant");
        }
        let spec = ClosedLoopSpec {
            plant,
            mismatches: Vec::<Mismatch>::new(),
            noise: NoiseSpec::white(PAPER_NOISE_SIGMA.iter().map(|s| s * self.noise_scale).collect()),
            seed: self.seed,
            ..ClosedLoopSpec::default()
        };
        let run = run_closed_loop(&spec).expect("the paper's experiment runs");
        (model, run.dataset)
    }
}

/// Kinds of hidden change a draw may contain.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Kinds {
    /// Gain, time constant, dead time (the detection study).
    Structural,
    /// Those and second-order plants behind the first-order model (the diagnosis study).
    WithDynamics,
}

pub fn draw_hidden(rng: &mut ChaCha8Rng, kinds: Kinds) -> Hidden {
    let sign = if rng.random::<bool>() { 1.0 } else { -1.0 };
    let n_kinds = if kinds == Kinds::WithDynamics { 4 } else { 3 };
    match rng.random_range(0..n_kinds) {
        0 => Hidden::Gain(1.0 + sign * rng.random_range(0.2..=0.6)),
        // ×0.5–×0.77 or ×1.3–×2: a change an engineer would call a mismatch.
        1 => Hidden::TimeConstant(if sign > 0.0 { rng.random_range(1.3..=2.0) } else { rng.random_range(0.5..=0.77) }),
        2 => Hidden::Delay(f64::from(rng.random_range(1..=4))),
        _ => Hidden::SecondOrder { ratio: rng.random_range(0.3..=1.0) },
    }
}

/// `count` draws with `n_hidden` mismatches each (0, 1 or 2) at distinct random submodels.
pub fn draws(master_seed: u64, count: usize, n_hidden: usize, noise_scale: f64, kinds: Kinds) -> Vec<Draw> {
    let mut rng = ChaCha8Rng::seed_from_u64(master_seed);
    (0..count)
        .map(|_| {
            let mut cells: Vec<(usize, usize)> = vec![(0, 0), (0, 1), (1, 0), (1, 1)];
            let mut hidden = Vec::new();
            for _ in 0..n_hidden {
                let at = cells.remove(rng.random_range(0..cells.len()));
                hidden.push((at, draw_hidden(&mut rng, kinds)));
            }
            Draw { hidden, noise_scale, seed: rng.random_range(1..1_000_000) }
        })
        .collect()
}

/// Rate as a percentage, for printing.
pub fn pct(hits: usize, total: usize) -> f64 {
    if total == 0 { 0.0 } else { 100.0 * hits as f64 / total as f64 }
}

/// Within 10 % for gain and time constant, one sample for dead time. For a second-order truth
/// only the steady-state gain and the dead time have a first-order counterpart.
pub fn size_is_right(hidden: &Hidden, model: &Submodel, estimate: &Submodel) -> bool {
    let close = |a: f64, b: f64| (a / b - 1.0).abs() <= 0.10;
    let (gain, delay) = (model.steady_state_gain(), model.delay());
    let (true_gain, true_time, true_delay) = match *hidden {
        Hidden::Gain(f) => (gain * f, time_scale(model), delay),
        Hidden::TimeConstant(f) => (gain, time_scale(model).map(|t| t * f), delay),
        Hidden::Delay(d) => (gain, time_scale(model), delay + d),
        Hidden::SecondOrder { .. } => (gain, None, delay),
    };
    let time_ok = match (true_time, time_scale(estimate)) {
        (Some(t), Some(e)) => close(e, t),
        (None, _) => true,
        (Some(_), None) => false,
    };
    close(estimate.steady_state_gain(), true_gain) && time_ok && (estimate.delay() - true_delay).abs() <= 1.0
}

/// The coefficient of `s` over the constant in the denominator: the time constant of a first-order
/// lag, and what a time-constant factor scales in a rational submodel.
fn time_scale(sub: &Submodel) -> Option<f64> {
    match sub {
        Submodel::Fopdt(f) => Some(f.tau),
        Submodel::Rational(r) if r.den.len() >= 2 => Some(r.den[r.den.len() - 2] / r.den[r.den.len() - 1]),
        _ => None,
    }
}

/// The master seed of a study: `MPMSCOPE_STUDY_SEED` when set (to replay a failure or to try
/// another set of draws), the study's own default otherwise.
pub fn master_seed(default: u64) -> u64 {
    match std::env::var("MPMSCOPE_STUDY_SEED") {
        Ok(text) => {
            text.parse().unwrap_or_else(|_| panic!("MPMSCOPE_STUDY_SEED must be an unsigned integer, got {text:?}"))
        }
        Err(_) => default,
    }
}

/// The seed of one set of draws of a study (one kind at one noise level, `set`): a stream of
/// the master seed of its own, so that no two sets share draws, whether of one master seed or
/// of two.
pub fn draw_set_seed(master: u64, set: u64) -> u64 {
    let mut rng = ChaCha8Rng::seed_from_u64(master);
    rng.set_stream(set);
    rng.random()
}

/// Chance that one limit of [`RateChecks`] fails on a master seed when the method fails at
/// exactly its design rate: one seed in a thousand.
pub const LIMIT_CHANCE: f64 = 1e-3;

/// `P(X > k)` for `X ~ Binomial(n, p)`.
pub fn binomial_above(n: usize, p: f64, k: usize) -> f64 {
    if k >= n {
        return 0.0;
    }
    // The terms P(X = x) by their ratio to the previous one, from P(X = 0) = (1 − p)^n.
    let mut term = (1.0 - p).powi(n as i32);
    let mut at_most = term;
    for x in 0..k {
        term *= (n - x) as f64 / (x + 1) as f64 * p / (1.0 - p);
        at_most += term;
    }
    (1.0 - at_most).max(0.0)
}

/// The most failures among `n` trials that a study may allow: the least `k` that a failure
/// rate `p` exceeds with a chance of at most `chance`.
pub fn most_failures_allowed(n: usize, p: f64, chance: f64) -> usize {
    (0..=n).find(|&k| binomial_above(n, p, k) <= chance).unwrap_or(n)
}

/// The rates a study prints, each checked against a binomial limit, and asserted together once
/// every one has printed (so that a failure shows them all).
#[derive(Default)]
pub struct RateChecks {
    failures: Vec<String>,
}

impl RateChecks {
    /// `wrong` of `trials` failed, where the method fails at a rate of at most `rate`: more
    /// failures than that rate reaches with a chance of [`LIMIT_CHANCE`] fail the study.
    pub fn at_most(&mut self, what: &str, wrong: usize, trials: usize, rate: f64) {
        let limit = most_failures_allowed(trials, rate, LIMIT_CHANCE);
        println!(
            "  {what:<40} right {:>5.1} % ({}/{trials}); wrong {wrong}, at most {limit} at a rate of {:.1} %",
            pct(trials - wrong, trials),
            trials - wrong,
            100.0 * rate
        );
        if wrong > limit {
            self.failures.push(format!("{what}: {wrong} of {trials} wrong, at most {limit} allowed"));
        }
    }

    /// `hits` of `trials`, where the rate is a measured property rather than a design target
    /// (the paper's method): outside the binomial band that holds it with a chance of
    /// [`LIMIT_CHANCE`] (half on each side) fails the study.
    pub fn near(&mut self, what: &str, hits: usize, trials: usize, rate: f64) {
        let high = most_failures_allowed(trials, rate, LIMIT_CHANCE / 2.0);
        let low = trials - most_failures_allowed(trials, 1.0 - rate, LIMIT_CHANCE / 2.0);
        println!(
            "  {what:<40} {:>5.1} % ({hits}/{trials}); between {low} and {high} at a rate of {:.1} %",
            pct(hits, trials),
            100.0 * rate
        );
        if hits < low || hits > high {
            self.failures.push(format!("{what}: {hits} of {trials}, outside {low}..={high}"));
        }
    }

    pub fn assert_all(self) {
        assert!(self.failures.is_empty(), "{:#?}", self.failures);
    }
}
