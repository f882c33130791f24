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

/// `y − ym` of output `output` (0-based) of a simulated dataset's CSV.
pub fn csv_residual(csv: &[u8], output: usize) -> Vec<f64> {
    let data = read_csv(csv, None, &CsvLimits::default()).expect("a simulated dataset is valid CSV");
    let ym = data.ym.as_ref().expect("simulated datasets carry ym");
    data.y.channel(output).iter().zip(ym.channel(output)).map(|(y, ym)| y - ym).collect()
}
