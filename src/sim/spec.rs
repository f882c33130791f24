//! What a closed-loop run is made of, with the paper's experiment as the default, and its
//! validation.

use super::cost::{Named, check_model_states};
use super::error::SimError;
use crate::mpc::MpcSettings;
use crate::plant::{Perturbation, TfMatrix, presets};
use crate::signal::{
    NoiseSpec, SetpointSpec, SignalError, Signals, check_levels, clock_period, derive_seed, prbs, random_walk,
};

/// The paper's number of samples (the first half identifies, the second validates).
pub const PAPER_N_SAMPLES: usize = 2000;
/// The paper's white output noise σ for XD and XB.
pub const PAPER_NOISE_SIGMA: [f64; 2] = [0.001, 0.0001];
/// Output noise σ for plants other than the paper's 2×2: the paper's larger one.
pub const DEFAULT_NOISE_SIGMA: f64 = 0.001;

/// The plant's `Gij` is the model's `Gij` with `perturbation` applied (0-based indices):
/// `gain_factor = 0.7692` means the plant's gain is 0.7692 × the model's, i.e. the model
/// overestimates it by 30 %.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mismatch {
    /// The output (row), 0-based.
    pub output: usize,
    /// The input (column), 0-based.
    pub input: usize,
    /// How the plant's submodel differs from the model's.
    pub perturbation: Perturbation,
}

/// The time course of one unmeasured disturbance input.
#[derive(Debug, Clone, PartialEq)]
pub enum DisturbanceSignal {
    /// Steps that add up: from sample `at` on, each step's `size` is added to the level.
    Steps(Vec<DisturbanceStep>),
    /// A seeded random walk: increments `N(0, σ²)` summed from 0 (see [`random_walk`]).
    RandomWalk {
        /// σ of each increment.
        sigma: f64,
    },
    /// A seeded PRBS, MATLAB `idinput` semantics like the setpoints.
    Prbs {
        /// The band `B` of `[0 B]`.
        band: f64,
        /// `(low, high)`.
        levels: (f64, f64),
    },
    /// Given sample by sample; must have `n_samples` finite values.
    Series(Vec<f64>),
}

/// One step of [`DisturbanceSignal::Steps`]: `size` added from sample `at` (0-based) on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DisturbanceStep {
    /// The sample it starts at, 0-based.
    pub at: usize,
    /// What it adds to the level.
    pub size: f64,
}

/// An unmeasured disturbance entering the outputs through `path` (n_outputs × n_disturbances,
/// the model's `ts`), one signal per column; the controller never sees it except through the
/// residual.
#[derive(Debug, Clone, PartialEq)]
pub struct FeedDisturbance {
    /// Each disturbance's path into each output.
    pub path: TfMatrix,
    /// One signal per column of `path`.
    pub signals: Vec<DisturbanceSignal>,
}

impl FeedDisturbance {
    /// The Wood-Berry feed flow `F` acting on `XD` and `XB`.
    pub fn wood_berry(signal: DisturbanceSignal) -> Self {
        Self { path: presets::wood_berry_feed(), signals: vec![signal] }
    }

    /// The path a disturbance takes into `model`'s outputs when none is given: the Wood-Berry
    /// feed paths, sampled at the model's `ts`, for a plant of Wood-Berry's shape (2×2). Other
    /// plants have no path one could presume, so `None`.
    pub fn default_path_for(model: &TfMatrix) -> Option<TfMatrix> {
        let shape = |m: &TfMatrix| (m.n_outputs(), m.n_inputs());
        let feed = presets::wood_berry_feed();
        (shape(model) == shape(&presets::wood_berry())).then(|| {
            TfMatrix::new(model.ts(), feed.submodels().to_vec(), feed.inputs().to_vec(), feed.outputs().to_vec())
                .expect("the model's ts is valid and the feed paths are the preset's, which are")
        })
    }

    /// The disturbance inputs of a run with seed `seed` (n_disturbances × `n_samples`), each
    /// from its own stream, independent of the setpoint and noise streams.
    pub fn generate(&self, n_samples: usize, seed: u64) -> Result<Signals, SimError> {
        let signals = self
            .signals
            .iter()
            .enumerate()
            .map(|(index, s)| {
                s.generate(n_samples, disturbance_seed(seed, index)).map_err(|e| disturbance_error(index, e))
            })
            .collect::<Result<Vec<_>, _>>()?;
        // Every signal was generated with n_samples samples.
        Ok(Signals::from_channels(signals).expect("disturbance signals have n_samples samples"))
    }
}

/// Everything a closed-loop run depends on. Same spec → bit-identical run.
#[derive(Debug, Clone, PartialEq)]
pub struct ClosedLoopSpec {
    /// The true process. Mismatched submodels are replaced by the perturbed model submodels.
    pub plant: TfMatrix,
    /// The controller's model.
    pub model: TfMatrix,
    /// What differs between the plant and the model.
    pub mismatches: Vec<Mismatch>,
    /// How the setpoints are made.
    pub setpoints: SetpointSpec,
    /// Measurement noise added to each plant output.
    pub noise: NoiseSpec,
    /// An unmeasured load disturbance, if any.
    pub feed_disturbance: Option<FeedDisturbance>,
    /// The controller's tuning.
    pub mpc: MpcSettings,
    /// Samples to simulate.
    pub n_samples: usize,
    /// The seed of every random signal of the run.
    pub seed: u64,
}

impl Default for ClosedLoopSpec {
    /// The paper's experiment: Wood-Berry as plant and model, 2000 samples, PRBS setpoints band
    /// 0.004 with levels ±3 and ±0.3, white noise σ = 0.001 and 0.0001, the paper's MPC, seed 1.
    fn default() -> Self {
        Self::for_model(presets::wood_berry())
    }
}

impl ClosedLoopSpec {
    /// A run with `model` as both plant and controller model and defaults sized to it: the
    /// paper's for a 2×2, otherwise PRBS levels ±1, σ = 0.001 and unit output weights.
    pub fn for_model(model: TfMatrix) -> Self {
        let (m, p) = (model.n_inputs(), model.n_outputs());
        let sigma =
            if p == PAPER_NOISE_SIGMA.len() { PAPER_NOISE_SIGMA.to_vec() } else { vec![DEFAULT_NOISE_SIGMA; p] };
        Self {
            plant: model.clone(),
            model,
            mismatches: Vec::new(),
            setpoints: SetpointSpec::default_for(p),
            noise: NoiseSpec::white(sigma),
            feed_disturbance: None,
            mpc: MpcSettings::for_size(m, p),
            n_samples: PAPER_N_SAMPLES,
            seed: 1,
        }
    }

    /// Checks every part against the model without simulating anything.
    pub fn validate(&self) -> Result<(), SimError> {
        if self.n_samples == 0 {
            return Err(SimError::NoSamples);
        }
        let (m, p) = (self.model.n_inputs(), self.model.n_outputs());
        check_size("plant", "outputs", self.plant.n_outputs(), p)?;
        check_size("plant", "inputs", self.plant.n_inputs(), m)?;
        check_ts("plant.ts", self.plant.ts(), self.model.ts())?;
        for (index, mismatch) in self.mismatches.iter().enumerate() {
            if mismatch.output >= p {
                return Err(SimError::MismatchIndex { index, field: "output", value: mismatch.output, limit: p });
            }
            if mismatch.input >= m {
                return Err(SimError::MismatchIndex { index, field: "input", value: mismatch.input, limit: m });
            }
            if let Some(first) =
                self.mismatches[..index].iter().position(|o| (o.output, o.input) == (mismatch.output, mismatch.input))
            {
                return Err(SimError::DuplicateMismatch {
                    index,
                    first,
                    output: mismatch.output,
                    input: mismatch.input,
                });
            }
            mismatch.perturbation.validate().map_err(|source| SimError::Plant {
                field: format!("mismatches[{index}].{}", source.field()),
                source,
            })?;
        }
        // What the run will sample, before anything is sampled: the delay line and the
        // controller's realisation grow with the dead times.
        let plant = self.effective_plant()?;
        let mismatched = self.mismatches.iter().enumerate().map(|(k, x)| (x.output, x.input, k)).collect();
        Named { matrix: &plant, prefix: "plant", mismatched }.check_sampling(self.n_samples)?;
        Named { matrix: &self.model, prefix: "model", mismatched: Vec::new() }.check_sampling(self.n_samples)?;
        if let Some(feed) = &self.feed_disturbance {
            Named { matrix: &feed.path, prefix: "feed_disturbance.path", mismatched: Vec::new() }
                .check_sampling(self.n_samples)?;
        }
        check_model_states(&self.model)?;
        self.setpoints.validate(p, self.n_samples).map_err(|e| SimError::signal("setpoints", e))?;
        check_size("noise.sigma", "channels", self.noise.n_channels(), p)?;
        self.noise.validate().map_err(|e| SimError::signal("noise", e))?;
        if let Some(feed) = &self.feed_disturbance {
            check_size("feed_disturbance.path", "outputs", feed.path.n_outputs(), p)?;
            check_size("feed_disturbance.signals", "signals", feed.signals.len(), feed.path.n_inputs())?;
            check_ts("feed_disturbance.path.ts", feed.path.ts(), self.model.ts())?;
            for (index, signal) in feed.signals.iter().enumerate() {
                signal.validate(self.n_samples).map_err(|e| disturbance_error(index, e))?;
            }
        }
        self.mpc.validate_for(m, p).map_err(SimError::Mpc)
    }

    /// The plant with every mismatch applied.
    pub fn effective_plant(&self) -> Result<TfMatrix, SimError> {
        let mut plant = self.plant.clone();
        for (index, mismatch) in self.mismatches.iter().enumerate() {
            let at = |source: crate::plant::PlantError| SimError::Plant {
                field: format!("mismatches[{index}].{}", source.field()),
                source,
            };
            let perturbed =
                self.model.submodel(mismatch.output, mismatch.input).perturbed(&mismatch.perturbation).map_err(at)?;
            plant = plant.with_submodel(mismatch.output, mismatch.input, perturbed).map_err(at)?;
        }
        Ok(plant)
    }
}

impl DisturbanceSignal {
    /// Checks the signal against a run of `n_samples` samples without generating it.
    pub fn validate(&self, n_samples: usize) -> Result<(), SignalError> {
        match self {
            DisturbanceSignal::Steps(steps) => {
                for (index, step) in steps.iter().enumerate() {
                    if step.at >= n_samples {
                        return Err(SignalError::StepTime { index, at: step.at, last: n_samples.saturating_sub(1) });
                    }
                    if !step.size.is_finite() {
                        return Err(SignalError::StepSize { index, value: step.size });
                    }
                }
                Ok(())
            }
            // Drawing nothing still checks σ.
            DisturbanceSignal::RandomWalk { sigma } => random_walk(0, *sigma, 0).map(drop),
            DisturbanceSignal::Prbs { band, levels } => {
                clock_period(*band)?;
                check_levels(&[*levels])
            }
            DisturbanceSignal::Series(values) => {
                if values.len() != n_samples {
                    return Err(SignalError::Samples { field: "values", expected: n_samples, found: values.len() });
                }
                match values.iter().position(|v| !v.is_finite()) {
                    Some(sample) => {
                        Err(SignalError::NotFinite { field: "values", channel: 1, sample, value: values[sample] })
                    }
                    None => Ok(()),
                }
            }
        }
    }

    /// `n_samples` values; a random walk or a PRBS draws from the `seed` stream.
    pub fn generate(&self, n_samples: usize, seed: u64) -> Result<Vec<f64>, SignalError> {
        self.validate(n_samples)?;
        Ok(match self {
            DisturbanceSignal::Steps(steps) => {
                let mut level = vec![0.0; n_samples];
                for step in steps {
                    for value in &mut level[step.at..] {
                        *value += step.size;
                    }
                }
                level
            }
            DisturbanceSignal::RandomWalk { sigma } => random_walk(n_samples, *sigma, seed)?,
            DisturbanceSignal::Prbs { band, levels } => prbs(n_samples, *band, *levels, seed)?,
            DisturbanceSignal::Series(values) => values.clone(),
        })
    }
}

/// Seed streams of one run, so that e.g. changing the noise leaves the setpoints alone.
pub(crate) mod streams {
    pub const SETPOINTS: u64 = 1;
    pub const NOISE: u64 = 2;
    pub const DISTURBANCE: u64 = 3;
}

fn disturbance_seed(seed: u64, index: usize) -> u64 {
    derive_seed(derive_seed(seed, streams::DISTURBANCE), index as u64)
}

fn disturbance_error(index: usize, source: SignalError) -> SimError {
    SimError::signal(&format!("feed_disturbance.signals[{index}]"), source)
}

fn check_size(field: &'static str, what: &'static str, found: usize, expected: usize) -> Result<(), SimError> {
    if found == expected { Ok(()) } else { Err(SimError::Size { field, what, expected, found }) }
}

fn check_ts(field: &'static str, found: f64, expected: f64) -> Result<(), SimError> {
    if found == expected { Ok(()) } else { Err(SimError::SampleTime { field, expected, found }) }
}
