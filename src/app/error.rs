//! The use cases' one failure type, and how the failures of the rooms below turn into it.

use super::jobs::SubmitError;
use super::store::StoreError;
use crate::data::{CsvError, PrepareError};
use crate::document::FieldError;

/// A failure of a use case, in terms the HTTP layer maps to a status.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum AppError {
    /// The input cannot be read at all (malformed CSV, …): 400.
    #[error("{message}")]
    Malformed {
        /// The stable snake_case code.
        code: &'static str,
        /// The request field or CSV column at fault.
        field: Option<String>,
        /// What is wrong, for people.
        message: String,
    },
    /// The input is readable but not acceptable: 422.
    #[error("{message}")]
    Invalid {
        /// The stable snake_case code.
        code: &'static str,
        /// The request field or CSV column at fault.
        field: Option<String>,
        /// What is wrong, for people.
        message: String,
    },
    /// 404.
    #[error("{what} {id:?} does not exist")]
    NotFound {
        /// What kind of thing was looked for (`dataset`, `plant`, …).
        what: &'static str,
        /// Its id or name.
        id: String,
        /// The request field or path parameter that named it.
        field: Option<String>,
    },
    /// The request contradicts the stored state: 409.
    #[error("{message}")]
    Conflict {
        /// The stable snake_case code.
        code: &'static str,
        /// The request field at fault, if one is.
        field: Option<String>,
        /// What conflicts, for people.
        message: String,
    },
    /// The job queue is full or the server is stopping: 503.
    #[error("{message}")]
    Busy {
        /// Why the job was refused.
        message: String,
        /// Seconds to wait before trying again.
        retry_after_secs: u64,
    },
    /// The store cannot grow (disk or size limit full, disk read-only): 507.
    #[error("{message}")]
    InsufficientStorage {
        /// Why nothing more can be stored, and what frees space.
        message: String,
    },
    /// A fault of the server itself: 500, logged, opaque to clients.
    #[error("internal: {0}")]
    Internal(String),
    /// The data directory cannot be used (missing and not creatable, read-only, owned by
    /// another process): the server does not start.
    #[error("{0}")]
    DataDir(String),
}

impl AppError {
    /// A readable input that cannot be accepted (422), naming `field`.
    pub fn invalid(code: &'static str, field: impl Into<String>, message: impl Into<String>) -> Self {
        AppError::Invalid { code, field: Some(field.into()), message: message.into() }
    }
}

impl From<StoreError> for AppError {
    fn from(error: StoreError) -> Self {
        match error {
            StoreError::NoSpace(reason) => AppError::InsufficientStorage {
                message: format!("{reason}: nothing more can be stored; deleting datasets or jobs frees space"),
            },
            other => AppError::Internal(other.to_string()),
        }
    }
}

impl From<FieldError> for AppError {
    fn from(error: FieldError) -> Self {
        AppError::invalid(error.code, error.field, error.message)
    }
}

impl From<CsvError> for AppError {
    fn from(error: CsvError) -> Self {
        let field = Some(error.field());
        let message = error.to_string();
        let code = match &error {
            CsvError::Empty => "empty_csv",
            CsvError::Malformed { .. } => "malformed_csv",
            CsvError::Ragged { .. } => "ragged_row",
            CsvError::NotNumeric { .. } => "not_numeric",
            CsvError::NotTime { .. } => "invalid_time",
            CsvError::TimeNotIncreasing { .. } => "time_not_increasing",
            CsvError::NotFinite { .. } => "not_finite",
            CsvError::UnknownColumn { .. } => "unknown_column",
            CsvError::DuplicateColumn { .. } => "duplicate_column",
            CsvError::MappedColumnMissing { .. } | CsvError::ChannelGap { .. } | CsvError::NoChannels { .. } => {
                "missing_column"
            }
            CsvError::ChannelCount { .. } | CsvError::Dataset(_) => "channel_mismatch",
            CsvError::TooFewRows { .. } => "too_few_samples",
            CsvError::TooManyChannels { .. } | CsvError::TooManyRows { .. } => "limit_exceeded",
        };
        match error {
            CsvError::Empty | CsvError::Malformed { .. } => AppError::Malformed { code, field, message },
            _ => AppError::Invalid { code, field, message },
        }
    }
}

impl From<PrepareError> for AppError {
    fn from(error: PrepareError) -> Self {
        AppError::invalid(error.code(), error.field(), error.to_string())
    }
}

impl From<SubmitError> for AppError {
    fn from(error: SubmitError) -> Self {
        match error {
            SubmitError::QueueFull { .. } => AppError::Busy { message: error.to_string(), retry_after_secs: 1 },
            SubmitError::ShuttingDown => AppError::Busy { message: error.to_string(), retry_after_secs: 5 },
            SubmitError::Store(e) => AppError::from(e),
        }
    }
}
