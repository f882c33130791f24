//! Data: the `Dataset` every stage consumes, CSV reading and writing, validation with precise
//! errors, the preparation of measured data (operating point, sample time, gaps) for the
//! analysis, the check of a file's own predictions `ym` against the model under test, and each
//! column's summary for a first look before any analysis, and a record thinned for a chart.

pub mod csv;
mod dataset;
mod envelope;
mod predictions;
mod prepare;
mod summary;

pub use self::csv::{
    ChannelKind, ColumnMapping, CsvError, CsvLimits, CsvRows, MissingMarkers, csv_header, read_csv, read_csv_from,
    read_csv_marked, to_csv_string, write_csv,
};
pub use dataset::{Dataset, DatasetError, TimeBase};
pub use envelope::{Envelope, envelope, window};
pub use predictions::{OutputPredictionCheck, PREDICTION_TOLERANCE, PredictionCheck, check_predictions};
pub use prepare::{
    DataUnits, Gaps, LARGEST_VALUE, Levels, OperatingPointSource, Preparation, PrepareError, PrepareSettings, Prepared,
    Resampling, Sampling, prepare,
};
pub use summary::ColumnSummary;
