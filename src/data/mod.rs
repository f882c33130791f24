//! Data: the `Dataset` every stage consumes, CSV reading and writing, validation with precise
//! errors.

mod dataset;

pub use dataset::{Dataset, DatasetError};
