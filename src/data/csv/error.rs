//! Why a CSV could not be read, with the line and column at fault.

use super::ChannelKind;
use crate::data::DatasetError;
use thiserror::Error;

/// Why a CSV could not be read as a dataset; [`CsvError::field`] names the column or line at fault.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum CsvError {
    /// No header row.
    #[error("the CSV is empty: expected a header row naming the columns (k, r1.., u1.., y1.., ym1..)")]
    Empty,
    /// A header name that no channel, time or index column takes.
    #[error(
        "column {column:?} is not one of r1.., u1.., y1.., ym1.., k or t; give a column mapping to read other names"
    )]
    UnknownColumn {
        /// The header's name.
        column: String,
    },
    /// A header name given twice.
    #[error("column {column:?} appears more than once in the header")]
    DuplicateColumn {
        /// The header's name.
        column: String,
    },
    /// A column the mapping names is not in the header.
    #[error("the mapping names column {column:?} for {kind}, but the header has no such column")]
    MappedColumnMissing {
        /// What the mapping names it for (`r`, `u`, `y`, `ym` or `time`).
        kind: &'static str,
        /// The column named.
        column: String,
    },
    /// A numbered channel column is missing between others.
    #[error("column {column} is missing: {kind} columns are numbered 1, 2, … without gaps")]
    ChannelGap {
        /// The channel group.
        kind: ChannelKind,
        /// The column that should be there.
        column: String,
    },
    /// A group the dataset needs has no column at all.
    #[error("no {} columns: expected {kind}1, {kind}2, …", .kind.describe())]
    NoChannels {
        /// The channel group.
        kind: ChannelKind,
    },
    /// `kind` (setpoints or model predictions) has `found` columns where the outputs ask for
    /// `expected`: one of either side is missing.
    #[error("column {} is missing: {}", missing_channel(*kind, *expected, *found), count_mismatch(*kind, *expected, *found))]
    ChannelCount {
        /// The group whose count is off.
        kind: ChannelKind,
        /// Columns the outputs ask for.
        expected: usize,
        /// Columns found.
        found: usize,
    },
    /// More columns in a group than the service takes.
    #[error("{kind} has {found} columns, the limit is {limit}")]
    TooManyChannels {
        /// The channel group.
        kind: ChannelKind,
        /// Columns found.
        found: usize,
        /// The most taken.
        limit: usize,
    },
    /// A row with another number of fields than the header.
    #[error("line {line} has {found} fields, expected {expected} like the header")]
    Ragged {
        /// The line of the file (1-based, the header is line 1).
        line: u64,
        /// Fields in the header.
        expected: usize,
        /// Fields on this line.
        found: usize,
    },
    /// A cell that is neither a number nor a marker of a missing sample.
    #[error(
        "line {line}, column {column}: {value:?} is not a number nor a marker of a missing sample (empty, NaN or one of: {markers})"
    )]
    NotNumeric {
        /// The line of the file.
        line: u64,
        /// The column's header name.
        column: String,
        /// The cell's text.
        value: String,
        /// The markers of a missing sample in force, for the message.
        markers: String,
    },
    /// A time cell of another kind than the first row's (a number among timestamps, …).
    #[error("line {line}, column {column}: {value:?} is not {expected}, as the first row's time is")]
    NotTime {
        /// The line of the file.
        line: u64,
        /// The time column's header name.
        column: String,
        /// The cell's text.
        value: String,
        /// What the first row's time is (`a number`, `an ISO 8601 timestamp`).
        expected: &'static str,
    },
    /// A time or index that does not increase from the row above.
    #[error(
        "line {line}, column {column}: {value:?} does not come after the row above; the sample index or time must increase from row to row"
    )]
    TimeNotIncreasing {
        /// The line of the file.
        line: u64,
        /// The time column's header name.
        column: String,
        /// The cell's text.
        value: String,
    },
    /// An infinite number (`inf`, or one too large for an `f64`).
    #[error("line {line}, column {column}: {value} is not a finite number")]
    NotFinite {
        /// The line of the file.
        line: u64,
        /// The column's header name.
        column: String,
        /// The cell's text.
        value: String,
    },
    /// Fewer data rows than any analysis needs.
    #[error("the CSV has {found} data rows, at least {min} are needed")]
    TooFewRows {
        /// Data rows in the file.
        found: usize,
        /// The fewest taken.
        min: usize,
    },
    /// More data rows than the service takes.
    #[error("the CSV has more than {limit} data rows")]
    TooManyRows {
        /// The most taken.
        limit: usize,
    },
    /// The CSV itself is broken (an unclosed quote, bytes that are not UTF-8, …).
    #[error("line {line}: {reason}")]
    Malformed {
        /// The line of the file.
        line: u64,
        /// What the CSV reader found.
        reason: String,
    },
    /// The columns read do not make a consistent dataset.
    #[error(transparent)]
    Dataset(#[from] DatasetError),
}

impl CsvError {
    /// The column (or the part of the request) at fault, for error bodies.
    pub fn field(&self) -> String {
        match self {
            CsvError::UnknownColumn { column }
            | CsvError::DuplicateColumn { column }
            | CsvError::ChannelGap { column, .. }
            | CsvError::NotNumeric { column, .. }
            | CsvError::NotTime { column, .. }
            | CsvError::TimeNotIncreasing { column, .. }
            | CsvError::NotFinite { column, .. } => column.clone(),
            CsvError::MappedColumnMissing { kind, .. } => format!("columns.{kind}"),
            CsvError::ChannelCount { kind, expected, found } => missing_channel(*kind, *expected, *found),
            CsvError::NoChannels { kind } | CsvError::TooManyChannels { kind, .. } => kind.prefix().to_string(),
            CsvError::Dataset(e) => e.field().to_string(),
            CsvError::Empty
            | CsvError::Ragged { .. }
            | CsvError::TooFewRows { .. }
            | CsvError::TooManyRows { .. }
            | CsvError::Malformed { .. } => "csv".to_string(),
        }
    }

    /// The 1-based line of the file at fault, when there is one.
    pub fn line(&self) -> Option<u64> {
        match self {
            CsvError::Ragged { line, .. }
            | CsvError::NotNumeric { line, .. }
            | CsvError::NotTime { line, .. }
            | CsvError::TimeNotIncreasing { line, .. }
            | CsvError::NotFinite { line, .. }
            | CsvError::Malformed { line, .. } => Some(*line),
            _ => None,
        }
    }
}

/// The first column that would pair `kind`'s columns with the outputs: `r2` when there are
/// fewer setpoints than outputs, `y2` when there are more.
fn missing_channel(kind: ChannelKind, outputs: usize, found: usize) -> String {
    if found < outputs { format!("{kind}{}", found + 1) } else { format!("{}{}", ChannelKind::Y, outputs + 1) }
}

fn count_mismatch(kind: ChannelKind, outputs: usize, found: usize) -> String {
    let columns = |n: usize, what: &str| format!("{n} {what} column{}", if n == 1 { "" } else { "s" });
    format!(
        "{} ({kind}) for {} (y); each output needs one {} column{}",
        columns(found, kind.describe()),
        columns(outputs, "output"),
        kind.describe(),
        if kind == ChannelKind::Ym { ", or none has one" } else { "" },
    )
}
