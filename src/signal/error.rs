//! Errors of signal generation, each naming the field at fault.

use thiserror::Error;

#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum SignalError {
    #[error("band must be a finite number in (0, 1] (B of [0 B], a fraction of the Nyquist frequency), got {0}")]
    Band(f64),
    #[error("levels of channel {channel} must be finite, got ({lo}, {hi})")]
    Levels { channel: usize, lo: f64, hi: f64 },
    #[error("sigma of channel {channel} must be finite and non-negative, got {value}")]
    Sigma { channel: usize, value: f64 },
    #[error("the colour pole must be finite and strictly inside (-1, 1), got {0}")]
    ColourPole(f64),
    #[error("{field} has {found} channels, expected {expected}")]
    Channels { field: &'static str, expected: usize, found: usize },
    #[error("{field} has {found} samples, expected {expected}")]
    Samples { field: &'static str, expected: usize, found: usize },
    #[error("steps[{index}].at is {at}, but the run has samples 0 to {last}")]
    StepTime { index: usize, at: usize, last: usize },
    #[error("steps[{index}].size must be finite, got {value}")]
    StepSize { index: usize, value: f64 },
    #[error("{field} must be finite, got {value} at channel {channel}, sample {sample}")]
    NotFinite { field: &'static str, channel: usize, sample: usize, value: f64 },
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
