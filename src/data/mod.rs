//! Data: the `Dataset` every stage consumes, CSV reading and writing, validation with precise
//! errors.

pub mod csv;
mod dataset;

pub use self::csv::{ColumnMapping, CsvError, CsvLimits, read_csv, to_csv_string, write_csv};
pub use dataset::{Dataset, DatasetError};
