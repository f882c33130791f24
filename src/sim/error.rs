//! Why a closed-loop run could not be specified or carried out, each naming the field at fault.

use crate::data::DatasetError;
use crate::mpc::MpcError;
use crate::plant::PlantError;
use crate::signal::SignalError;
use thiserror::Error;

#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum SimError {
    #[error("n_samples must be at least 1")]
    NoSamples,
    #[error("{field} has {found} {what}, expected {expected} like the model")]
    Size { field: &'static str, what: &'static str, expected: usize, found: usize },
    #[error("{field} must equal the model's ts {expected}, got {found}")]
    SampleTime { field: &'static str, expected: f64, found: f64 },
    #[error("mismatches[{index}].{field} is {value} (0-based), but the model has {limit} {field}s")]
    MismatchIndex { index: usize, field: &'static str, value: usize, limit: usize },
    #[error("mismatches[{index}] targets G{}{} again, already set by mismatches[{first}]", .output + 1, .input + 1)]
    DuplicateMismatch { index: usize, first: usize, output: usize, input: usize },
    #[error("{field}: {source}")]
    Plant { field: String, source: PlantError },
    #[error("{field}: {source}")]
    Signal { field: String, source: SignalError },
    #[error("mpc: {0}")]
    Mpc(MpcError),
    #[error(
        "{field}: G{}{} passes its input straight through within the sample (biproper with a dead time below one sample); the closed loop measures y(k) before computing u(k) and needs at least one sample of lag",
        .output + 1, .input + 1
    )]
    DirectFeedthrough { field: &'static str, output: usize, input: usize },
    #[error("the closed loop diverged at sample {sample}: {field} is no longer finite")]
    Diverged { sample: usize, field: &'static str },
    #[error("dataset: {0}")]
    Dataset(DatasetError),
    #[error(
        "{field}: the dead time is {samples} samples at ts {ts}; the limit is {limit} samples (at most {} per path, and no more than n_samples)",
        super::MAX_DELAY_SAMPLES
    )]
    DeadTime { field: String, samples: f64, ts: f64, limit: usize },
    #[error(
        // Exponent form: the values refused are tiny or huge, and written out in full they
        // run to hundreds of digits.
        "{field}: a time constant of {tau:e} is {:e} samples at ts {ts}; it must lie within {}·ts and {}·ts (write tau 0 for a pure gain)",
        .tau / .ts, super::MIN_TAU_SAMPLES, super::MAX_TAU_SAMPLES
    )]
    TimeConstant { field: String, tau: f64, ts: f64 },
    #[error(
        "{field}: the controller model needs {states} states (one per sample of dead time read from each input, plus its lags); the MPC's matrices grow with their square and the limit is {limit}"
    )]
    ModelStates { field: String, states: usize, limit: usize },
    #[error("the run needs about {bytes:.0} bytes, above the limit of {limit} bytes per job")]
    TooLarge { field: &'static str, bytes: f64, limit: usize },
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
        }
    }

    pub(crate) fn signal(prefix: &str, source: SignalError) -> Self {
        let inner = source.field();
        let field = if inner == prefix { inner.to_string() } else { format!("{prefix}.{inner}") };
        SimError::Signal { field, source }
    }
}
