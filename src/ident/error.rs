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
    #[error("{field} has no samples")]
    Empty { field: &'static str },
    #[error("{field}[{index}] must be finite, got {value}")]
    NotFinite { field: String, index: usize, value: f64 },
    #[error("{field} has {found} samples, expected {expected} like y")]
    Ragged { field: &'static str, expected: usize, found: usize },
    #[error("{field} has {found} entries, expected one per input ({expected})")]
    OrdersPerInput { field: &'static str, expected: usize, found: usize },
    #[error("{field} has {found} channels, the model has {expected} inputs")]
    Channels { field: &'static str, expected: usize, found: usize },
    #[error("the orders {orders} have no parameter to estimate")]
    NoParameters { orders: String },
    #[error("{field} {start}..{end} must be a non-empty range within the {n_samples} samples")]
    RowsOutOfRange { field: &'static str, start: usize, end: usize, n_samples: usize },
    #[error(
        "the orders {orders} need at least {needed} samples in {field} {start}..{end} \
         (the first usable row is {first_row}, then {n_params} parameters plus one), got {available}"
    )]
    TooFewSamples {
        field: &'static str,
        orders: String,
        start: usize,
        end: usize,
        first_row: usize,
        n_params: usize,
        needed: usize,
        available: usize,
    },
    #[error("{field}: y is constant over these samples, so the prediction error cannot be normalised")]
    ConstantOutput { field: &'static str },
    #[error("{field} must be a non-empty range of orders starting at 1 or more, got {start}..={end}")]
    OrderRange { field: &'static str, start: usize, end: usize },
    #[error("{field} has {found} samples, expected {expected}")]
    PredictionLength { field: &'static str, expected: usize, found: usize },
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
