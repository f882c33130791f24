//! Why a closed-loop run could not be specified or carried out, each naming the field at fault.

use crate::data::DatasetError;
use crate::mpc::MpcError;
use crate::plant::PlantError;
use crate::signal::SignalError;
use thiserror::Error;

/// Why a closed-loop run could not be specified or carried out; [`SimError::field`] names the field at fault.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum SimError {
    /// A run of no samples.
    #[error("n_samples must be at least 1")]
    NoSamples,
    /// A plant, noise or disturbance of another size than the model.
    #[error("{field} has {found} {what}, expected {expected} like the model")]
    Size {
        /// What is of the wrong size.
        field: &'static str,
        /// What it counts (`outputs`, `inputs`, `channels`, `signals`).
        what: &'static str,
        /// How many the model asks for.
        expected: usize,
        /// How many it has.
        found: usize,
    },
    /// A sample time other than the model's.
    #[error("{field} must equal the model's ts {expected}, got {found}")]
    SampleTime {
        /// Whose sample time.
        field: &'static str,
        /// The model's `ts`.
        expected: f64,
        /// The one given.
        found: f64,
    },
    /// A mismatch naming an output or input the model does not have.
    #[error("mismatches[{index}].{field} is {value} (0-based), but the model has {limit} {field}s")]
    MismatchIndex {
        /// The mismatch, 0-based.
        index: usize,
        /// `output` or `input`.
        field: &'static str,
        /// The index given, 0-based.
        value: usize,
        /// How many the model has.
        limit: usize,
    },
    /// Two mismatches on one submodel.
    #[error("mismatches[{index}] targets G{}{} again, already set by mismatches[{first}]", .output + 1, .input + 1)]
    DuplicateMismatch {
        /// The later mismatch, 0-based.
        index: usize,
        /// The earlier one.
        first: usize,
        /// The submodel's output, 0-based.
        output: usize,
        /// The submodel's input, 0-based.
        input: usize,
    },
    /// A plant, model or disturbance path that is not valid.
    #[error("{field}: {source}")]
    Plant {
        /// Where it is in the request.
        field: String,
        /// What is wrong.
        source: PlantError,
    },
    /// Setpoints, noise or a disturbance signal that could not be made.
    #[error("{field}: {source}")]
    Signal {
        /// Where it is in the request.
        field: String,
        /// What is wrong.
        source: SignalError,
    },
    /// The controller could not be built or could not step.
    #[error("mpc: {0}")]
    Mpc(MpcError),
    /// A plant submodel without a sample of lag, which a sampled loop cannot close.
    #[error(
        "{field}: G{}{} passes its input straight through within the sample (biproper with a dead time below one sample); the closed loop measures y(k) before computing u(k) and needs at least one sample of lag",
        .output + 1, .input + 1
    )]
    DirectFeedthrough {
        /// The plant or model.
        field: &'static str,
        /// The submodel's output, 0-based.
        output: usize,
        /// The submodel's input, 0-based.
        input: usize,
    },
    /// A signal of the loop became infinite or NaN.
    #[error("the closed loop diverged at sample {sample}: {field} is no longer finite")]
    Diverged {
        /// The sample.
        sample: usize,
        /// The signal.
        field: &'static str,
    },
    /// The signals did not make a dataset.
    #[error("dataset: {0}")]
    Dataset(DatasetError),
    /// A dead time longer than the run or the state limit allows.
    #[error(
        "{field}: the dead time is {samples} samples at ts {ts}; the limit is {limit} samples (at most {} per path, and no more than n_samples)",
        super::MAX_DELAY_SAMPLES
    )]
    DeadTime {
        /// The submodel.
        field: String,
        /// The dead time, in samples.
        samples: f64,
        /// The sample time.
        ts: f64,
        /// The most samples allowed.
        limit: usize,
    },
    /// A time constant too small or too large against the sample time.
    #[error(
        // Exponent form: the values refused are tiny or huge, and written out in full they
        // run to hundreds of digits.
        "{field}: a time constant of {tau:e} is {:e} samples at ts {ts}; it must lie within {}·ts and {}·ts (write tau 0 for a pure gain)",
        .tau / .ts, super::MIN_TAU_SAMPLES, super::MAX_TAU_SAMPLES
    )]
    TimeConstant {
        /// The submodel.
        field: String,
        /// The time constant.
        tau: f64,
        /// The sample time.
        ts: f64,
    },
    /// A controller model with more states than the MPC's matrices may hold.
    #[error(
        "{field}: the controller model needs {states} states (one per sample of dead time read from each input, plus its lags); the MPC's matrices grow with their square and the limit is {limit}"
    )]
    ModelStates {
        /// The model.
        field: String,
        /// States it needs.
        states: usize,
        /// The most allowed.
        limit: usize,
    },
    /// A run needing more memory than a job may take.
    #[error("the run needs about {bytes:.0} bytes, above the limit of {limit} bytes per job")]
    TooLarge {
        /// The field that makes it large.
        field: &'static str,
        /// The estimated bytes.
        bytes: f64,
        /// The most allowed.
        limit: usize,
    },
    /// A loop too large to compute the eigenvalues of.
    #[error(
        "the closed loop has {states} states (the plant's, the controller model's and the previous input); its eigenvalues are computed up to {limit}"
    )]
    LoopStates {
        /// States of the loop.
        states: usize,
        /// The most allowed.
        limit: usize,
    },
    /// The eigenvalues of a loop's state matrix did not converge.
    #[error("the eigenvalues of the closed loop's {states}-state matrix did not converge")]
    NoSpectrum {
        /// States of the loop.
        states: usize,
    },
}

impl SimError {
    /// The path of the field at fault, for error bodies (`mismatches[0].output`, `noise.sigma`).
    pub fn field(&self) -> String {
        match self {
            SimError::NoSamples => "n_samples".into(),
            SimError::Size { field, .. } | SimError::SampleTime { field, .. } => (*field).into(),
            SimError::MismatchIndex { index, field, .. } => format!("mismatches[{index}].{field}"),
            SimError::DuplicateMismatch { index, .. } => format!("mismatches[{index}]"),
            SimError::Plant { field, .. } | SimError::Signal { field, .. } => field.clone(),
            SimError::Mpc(e) => format!("mpc.{}", e.field()),
            SimError::DirectFeedthrough { field, output, input } => {
                format!("{field}.submodels[{output}][{input}]")
            }
            SimError::Diverged { field, .. } | SimError::TooLarge { field, .. } => (*field).into(),
            SimError::DeadTime { field, .. }
            | SimError::TimeConstant { field, .. }
            | SimError::ModelStates { field, .. } => field.clone(),
            SimError::Dataset(e) => e.field().into(),
            SimError::LoopStates { .. } | SimError::NoSpectrum { .. } => "plant".into(),
        }
    }

    pub(crate) fn signal(prefix: &str, source: SignalError) -> Self {
        let inner = source.field();
        let field = if inner == prefix { inner.to_string() } else { format!("{prefix}.{inner}") };
        SimError::Signal { field, source }
    }
}
