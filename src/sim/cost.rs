//! What a closed-loop run may cost, checked before it runs: bounds on how each path is sampled,
//! on the controller model's state dimension, and an estimate of the memory the run needs.
//!
//! The bounds, and why:
//! - Dead time: at most [`MAX_DELAY_SAMPLES`] samples per path, and no more than `n_samples`
//!   (a path whose dead time outlasts the run never shows in its data). The plant's delay line
//!   keeps one value per sample of dead time, so this bounds it at a few hundred kilobytes.
//! - Time constants: every non-zero one within [`MIN_TAU_SAMPLES`]`·ts` ..
//!   [`MAX_TAU_SAMPLES`]`·ts`. A lag a million times faster than the sampling is a pure gain at
//!   every sampled instant (`e^{−ts/τ}` is `e^{−10⁶}`, zero in `f64`): write `tau` 0. One a
//!   million times slower moves by less than a millionth of its gain per sample, which a run of
//!   at most a million samples cannot tell from a ramp, and whose sampled pole `1 − 10⁻⁶`
//!   leaves only ten significant digits of `1 − a` for the MPC's prediction.
//! - The controller model: at most [`MAX_MODEL_STATES`] states. The MPC's prediction matrices
//!   are built from the model's dense realisation, whose `A` holds `n²` numbers and whose
//!   powers cost `Hp·p·n²` operations; dead time enters it as one state per sample.
//! - Memory: [`JobCost::bytes`] against a limit the service sets.

use super::error::SimError;
use super::spec::ClosedLoopSpec;
use crate::plant::{Submodel, TfMatrix};

/// Longest dead time of any path, in samples.
pub const MAX_DELAY_SAMPLES: usize = 10_000;
/// Shortest non-zero time constant, in samples.
pub const MIN_TAU_SAMPLES: f64 = 1e-6;
/// Longest time constant, in samples.
pub const MAX_TAU_SAMPLES: f64 = 1e6;
/// Largest state dimension of the controller model's realisation.
pub const MAX_MODEL_STATES: usize = 2_000;

/// How the sampling bounds name a matrix's submodels in errors: `plant.submodels[0][1]`, or the
/// mismatch that made the plant's submodel what it is.
pub(super) struct Named<'a> {
    pub matrix: &'a TfMatrix,
    pub prefix: &'static str,
    /// `(output, input, mismatch index)`: submodels a mismatch set are named by it.
    pub mismatched: Vec<(usize, usize, usize)>,
}

impl Named<'_> {
    fn field(&self, output: usize, input: usize, what: &str) -> String {
        match self.mismatched.iter().find(|(i, j, _)| (*i, *j) == (output, input)) {
            Some((_, _, index)) => format!("mismatches[{index}].{what}"),
            None => format!("{}.submodels[{output}][{input}].{what}", self.prefix),
        }
    }

    /// Every submodel's dead time within `min(MAX_DELAY_SAMPLES, n_samples)` samples and every
    /// time constant within the bounds of the module documentation.
    pub fn check_sampling(&self, n_samples: usize) -> Result<(), SimError> {
        let ts = self.matrix.ts();
        let limit = MAX_DELAY_SAMPLES.min(n_samples);
        for (i, row) in self.matrix.submodels().iter().enumerate() {
            for (j, submodel) in row.iter().enumerate() {
                let samples = submodel.delay() / ts;
                // Dead times written in decimal may land a rounding error above a whole sample.
                if samples - limit as f64 > 1e-9 * limit as f64 {
                    return Err(SimError::DeadTime { field: self.field(i, j, "delay"), samples, ts, limit });
                }
                let tau_field = if matches!(submodel, Submodel::Rational(_)) { "den" } else { "tau" };
                if let Some(&tau) = submodel
                    .time_constants()
                    .iter()
                    .find(|&&tau| !(tau / ts >= MIN_TAU_SAMPLES && tau / ts <= MAX_TAU_SAMPLES))
                {
                    return Err(SimError::TimeConstant { field: self.field(i, j, tau_field), tau, ts });
                }
            }
        }
        Ok(())
    }
}

/// What a run will hold at its largest, counted in `f64`s so that no size can overflow.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JobCost {
    /// The controller model's state dimension.
    pub model_states: usize,
    /// Values of the plant's and the disturbance path's delay lines.
    pub plant_values: f64,
    /// Values of the generated signals, the dataset and its stored copy.
    pub signal_values: f64,
    /// Values of the MPC's matrices ([`crate::mpc::MpcSettings::controller_values`]).
    pub controller_values: f64,
}

impl JobCost {
    /// The estimate in bytes.
    pub fn bytes(&self) -> f64 {
        8.0 * (self.plant_values + self.signal_values + self.controller_values)
    }

    /// The request field that contributes most, for an error that says what to shrink.
    fn largest_field(&self) -> &'static str {
        if self.controller_values >= self.signal_values.max(self.plant_values) {
            "mpc.prediction_horizon"
        } else if self.signal_values >= self.plant_values {
            "n_samples"
        } else {
            "plant"
        }
    }
}

impl ClosedLoopSpec {
    /// The memory the run will need ([`ClosedLoopSpec::validate`]s first).
    pub fn cost(&self) -> Result<JobCost, SimError> {
        self.validate()?;
        let (m, p) = (self.model.n_inputs() as f64, self.model.n_outputs() as f64);
        let model_states = self.model.discretise().n_states();
        let feed = self.feed_disturbance.as_ref();
        let path_states = feed.map_or(0, |f| f.path.discretise().n_states());
        let plant_values = (self.effective_plant()?.discretise().n_states() + path_states) as f64;
        let n = self.n_samples as f64;
        let n_disturbances = feed.map_or(0.0, |f| f.signals.len() as f64);
        // Per sample: r, u, y, ym and the time in the dataset, the disturbance inputs and their
        // effect, two values of solve status, then the dataset once more as stored.
        let per_sample = (3.0 * p + m + 1.0) + n_disturbances + p + 2.0 + (3.0 * p + m + 1.0);
        let signal_values = n * per_sample;
        let controller_values = self.mpc.controller_values(model_states, self.model.n_inputs(), self.model.n_outputs());
        Ok(JobCost { model_states, plant_values, signal_values, controller_values })
    }

    /// [`ClosedLoopSpec::cost`], refused when it needs more than `max_bytes`.
    pub fn check_cost(&self, max_bytes: usize) -> Result<JobCost, SimError> {
        let cost = self.cost()?;
        if cost.bytes() > max_bytes as f64 {
            return Err(SimError::TooLarge { field: cost.largest_field(), bytes: cost.bytes(), limit: max_bytes });
        }
        Ok(cost)
    }
}

/// The controller model's state dimension within [`MAX_MODEL_STATES`]; the error names the
/// submodel with the longest dead time, which most often is what makes the state large.
pub(super) fn check_model_states(model: &TfMatrix) -> Result<(), SimError> {
    let states = model.discretise().n_states();
    if states <= MAX_MODEL_STATES {
        return Ok(());
    }
    let longest = model
        .submodels()
        .iter()
        .enumerate()
        .flat_map(|(i, row)| row.iter().enumerate().map(move |(j, s)| (i, j, s.delay())))
        .max_by(|a, b| a.2.total_cmp(&b.2))
        .filter(|(_, _, delay)| *delay > 0.0);
    let field = match longest {
        Some((i, j, _)) => format!("model.submodels[{i}][{j}].delay"),
        None => "model.submodels".into(),
    };
    Err(SimError::ModelStates { field, states, limit: MAX_MODEL_STATES })
}
