//! Speed of an analysis: `cargo bench --bench analysis`.
//!
//! Prints median wall times, on the reference data of the paper's case (2000 samples, 2×2,
//! one mismatch), of the default localisation, of the paper's method with ARX and with FIR
//! decorrelation, and of the whole analysis (all three, diagnosis, extension, improvement).

use mpmscope::data::{CsvLimits, Dataset, read_csv};
use mpmscope::detect::{LocaliseSettings, PaperSettings, localise, paper_method};
use mpmscope::diagnose::{AnalysisSettings, analyze};
use mpmscope::plant::wood_berry;
mod support;

use std::hint::black_box;
use support::median;

fn fixture(name: &str) -> Dataset {
    let path = format!("{}/tests/fixtures/{name}", env!("CARGO_MANIFEST_DIR"));
    read_csv(&std::fs::read(path).expect("fixture is committed"), None, &CsvLimits::default()).expect("valid CSV")
}

fn main() {
    let data = fixture("paper_case_g11_gain.csv");
    let model = wood_berry();
    let reps = 21;
    let localisation = median(reps, || {
        black_box(localise(&data, &model, &LocaliseSettings::default()).expect("analyses"));
    });
    let arx = median(reps, || {
        black_box(paper_method(&data, &model, &PaperSettings::arx()).expect("analyses"));
    });
    let fir = median(reps, || {
        black_box(paper_method(&data, &model, &PaperSettings::fir()).expect("analyses"));
    });
    let whole = median(reps, || {
        black_box(analyze(&data, &model, &AnalysisSettings::default()).expect("analyses"));
    });
    println!("paper case, 2000 samples, 2×2 (median of {reps}):");
    println!("  structured localisation      {:>8.2} ms", localisation.as_secs_f64() * 1e3);
    println!("  paper's method, ARX          {:>8.2} ms", arx.as_secs_f64() * 1e3);
    println!("  paper's method, FIR          {:>8.2} ms", fir.as_secs_f64() * 1e3);
    println!("  whole analysis               {:>8.2} ms", whole.as_secs_f64() * 1e3);
    let diagnosis = whole.saturating_sub(localisation + arx + fir);
    println!("  of which diagnosis (rest)    {:>8.2} ms", diagnosis.as_secs_f64() * 1e3);
}
