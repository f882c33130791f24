//! The one error type of identification: everything a caller can get wrong, named by field.

use std::ops::Range;
use thiserror::Error;

/// What is wrong with the data, the orders or the settings handed to identification.
///
/// Numerical outcomes (an ill-conditioned regression, a sweep without a stable model) are not
/// errors: they are statuses on the fitted types ([`crate::ident::FitStatus`],
/// [`crate::ident::SelectionStatus`]).
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum IdentError {
    /// A series has no samples.
    #[error("{field} has no samples")]
    Empty {
        /// The series.
        field: &'static str,
    },
    /// A sample is NaN or infinite.
    #[error("{field}[{index}] must be finite, got {value}")]
    NotFinite {
        /// The series.
        field: String,
        /// The first sample at fault.
        index: usize,
        /// Its value.
        value: f64,
    },
    /// A series is not as long as `y`.
    #[error("{field} has {found} samples, expected {expected} like y")]
    Ragged {
        /// The series.
        field: &'static str,
        /// The length of `y`.
        expected: usize,
        /// Its length.
        found: usize,
    },
    /// Orders given per input, for another number of inputs.
    #[error("{field} has {found} entries, expected one per input ({expected})")]
    OrdersPerInput {
        /// The orders at fault.
        field: &'static str,
        /// The inputs.
        expected: usize,
        /// The entries given.
        found: usize,
    },
    /// Input signals for another number of inputs than the model's.
    #[error("{field} has {found} channels, the model has {expected} inputs")]
    Channels {
        /// The signals.
        field: &'static str,
        /// The model's inputs.
        expected: usize,
        /// The channels given.
        found: usize,
    },
    /// Orders that leave nothing to estimate.
    #[error("the orders {orders} have no parameter to estimate")]
    NoParameters {
        /// The orders, as written in the message.
        orders: String,
    },
    /// A range of samples that is empty or reaches past the data.
    #[error("{field} {start}..{end} must be a non-empty range within the {n_samples} samples")]
    RowsOutOfRange {
        /// The range.
        field: &'static str,
        /// Its first sample.
        start: usize,
        /// Its end (exclusive).
        end: usize,
        /// The samples there are.
        n_samples: usize,
    },
    /// Fewer usable samples than the orders' parameters and one more.
    #[error(
        "the orders {orders} need at least {needed} samples in {field} {start}..{end} \
         (the first usable row is {first_row}, then {n_params} parameters plus one), got {available}"
    )]
    TooFewSamples {
        /// The range of samples.
        field: &'static str,
        /// The orders, as written in the message.
        orders: String,
        /// The range's first sample.
        start: usize,
        /// Its end (exclusive).
        end: usize,
        /// The first sample whose regressors are all inside the data.
        first_row: usize,
        /// The orders' parameters.
        n_params: usize,
        /// Samples the fit needs in the range.
        needed: usize,
        /// Samples the range holds.
        available: usize,
    },
    /// `y` does not vary, so no prediction error can be normalised by its variance.
    #[error("{field}: y is constant over these samples, so the prediction error cannot be normalised")]
    ConstantOutput {
        /// The range of samples.
        field: &'static str,
    },
    /// A range of orders that is empty or starts at 0.
    #[error("{field} must be a non-empty range of orders starting at 1 or more, got {start}..={end}")]
    OrderRange {
        /// The range of orders.
        field: &'static str,
        /// Its lowest order.
        start: usize,
        /// Its highest order.
        end: usize,
    },
    /// A prediction asked for over another number of samples than the data's.
    #[error("{field} has {found} samples, expected {expected}")]
    PredictionLength {
        /// The series.
        field: &'static str,
        /// The samples expected.
        expected: usize,
        /// The samples given.
        found: usize,
    },
}

impl IdentError {
    /// The name of the argument or field at fault, for error bodies.
    pub fn field(&self) -> String {
        match self {
            IdentError::Empty { field }
            | IdentError::Ragged { field, .. }
            | IdentError::OrdersPerInput { field, .. }
            | IdentError::Channels { field, .. }
            | IdentError::RowsOutOfRange { field, .. }
            | IdentError::TooFewSamples { field, .. }
            | IdentError::ConstantOutput { field }
            | IdentError::OrderRange { field, .. }
            | IdentError::PredictionLength { field, .. } => (*field).into(),
            IdentError::NotFinite { field, .. } => field.clone(),
            IdentError::NoParameters { .. } => "orders".into(),
        }
    }
}

/// Checks that `rows` is a non-empty range inside `0..n_samples`.
pub(crate) fn check_rows(field: &'static str, rows: &Range<usize>, n_samples: usize) -> Result<(), IdentError> {
    if rows.start >= rows.end || rows.end > n_samples {
        return Err(IdentError::RowsOutOfRange { field, start: rows.start, end: rows.end, n_samples });
    }
    Ok(())
}

/// Checks that every value is finite; `field` names the series in the error.
pub(crate) fn check_finite(field: impl FnOnce() -> String, values: &[f64]) -> Result<(), IdentError> {
    match values.iter().position(|v| !v.is_finite()) {
        Some(index) => Err(IdentError::NotFinite { field: field(), index, value: values[index] }),
        None => Ok(()),
    }
}
