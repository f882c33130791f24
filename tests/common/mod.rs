// Each test binary uses a different part of the shared helpers.
#![allow(dead_code)]

pub mod hidden;

use mpmscope::data::{CsvLimits, Dataset, read_csv};

/// A committed reference data set from `tests/fixtures/`.
pub fn fixture(name: &str) -> Dataset {
    let path = format!("{}/tests/fixtures/{name}", env!("CARGO_MANIFEST_DIR"));
    let bytes = std::fs::read(&path).expect("fixture is committed");
    read_csv(&bytes, None, &CsvLimits::default()).expect("fixture is valid CSV")
}
