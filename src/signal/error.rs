//! Errors of signal generation, each naming the field at fault.

use thiserror::Error;

/// Why a setpoint, noise or disturbance signal could not be made.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum SignalError {
    /// A PRBS band outside (0, 1].
    #[error("band must be a finite number in (0, 1] (B of [0 B], a fraction of the Nyquist frequency), got {0}")]
    Band(f64),
    /// PRBS levels that are not finite.
    #[error("levels of channel {channel} must be finite, got ({lo}, {hi})")]
    Levels {
        /// The channel.
        channel: usize,
        /// The low level.
        lo: f64,
        /// The high level.
        hi: f64,
    },
    /// A noise σ that is negative or not finite.
    #[error("sigma of channel {channel} must be finite and non-negative, got {value}")]
    Sigma {
        /// The channel.
        channel: usize,
        /// The σ given.
        value: f64,
    },
    /// A noise colour pole outside (−1, 1).
    #[error("the colour pole must be finite and strictly inside (-1, 1), got {0}")]
    ColourPole(f64),
    /// A signal with another number of channels than asked for.
    #[error("{field} has {found} channels, expected {expected}")]
    Channels {
        /// The signal.
        field: &'static str,
        /// Channels asked for.
        expected: usize,
        /// Channels given.
        found: usize,
    },
    /// A signal with another number of samples than the run.
    #[error("{field} has {found} samples, expected {expected}")]
    Samples {
        /// The signal.
        field: &'static str,
        /// Samples of the run.
        expected: usize,
        /// Samples given.
        found: usize,
    },
    /// A disturbance step after the run's last sample.
    #[error("steps[{index}].at is {at}, but the run has samples 0 to {last}")]
    StepTime {
        /// The step, 0-based.
        index: usize,
        /// Its sample.
        at: usize,
        /// The run's last sample.
        last: usize,
    },
    /// A disturbance step of a size that is not finite.
    #[error("steps[{index}].size must be finite, got {value}")]
    StepSize {
        /// The step, 0-based.
        index: usize,
        /// Its size.
        value: f64,
    },
    /// A given series with a NaN or infinite value.
    #[error("{field} must be finite, got {value} at channel {channel}, sample {sample}")]
    NotFinite {
        /// The series.
        field: &'static str,
        /// The channel.
        channel: usize,
        /// The sample.
        sample: usize,
        /// The value.
        value: f64,
    },
}

impl SignalError {
    /// The name of the field at fault, for error bodies.
    pub fn field(&self) -> &'static str {
        match self {
            SignalError::Band(_) => "band",
            SignalError::Levels { .. } => "levels",
            SignalError::Sigma { .. } => "sigma",
            SignalError::ColourPole(_) => "colour",
            SignalError::StepTime { .. } | SignalError::StepSize { .. } => "steps",
            SignalError::Channels { field, .. }
            | SignalError::Samples { field, .. }
            | SignalError::NotFinite { field, .. } => field,
        }
    }
}
