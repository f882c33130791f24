//! Speed of an analysis: `cargo bench --bench analysis`.
//!
//! Prints median wall times, on the reference data of the paper's case (2000 samples, 2×2,
//! one mismatch), of the default localisation, of the paper's method with ARX and with FIR
//! decorrelation, and of the whole analysis (all three, diagnosis, extension, improvement).
//! Then the same on long records simulated like the paper's case (G11's gain 30 % high in the
//! model), 2·10^5 and 10^6 samples, with the process's peak resident memory after each: memory
//! should grow linearly with the samples. `-- paper-case` or `-- long` runs one part.

use mpmscope::analysis::{AnalysisSettings, analyze, run_methods};
use mpmscope::data::{CsvLimits, Dataset, read_csv};
use mpmscope::detect::{LocaliseSettings, PaperSettings, localise, paper_method};
use mpmscope::plant::{Perturbation, TfMatrix, wood_berry};
use mpmscope::sim::{ClosedLoopSpec, Mismatch, run_closed_loop};
mod support;

use std::hint::black_box;
use support::median;

fn fixture(name: &str) -> Dataset {
    let path = format!("{}/tests/fixtures/{name}", env!("CARGO_MANIFEST_DIR"));
    read_csv(&std::fs::read(path).expect("fixture is committed"), None, &CsvLimits::default()).expect("valid CSV")
}

fn main() {
    let part = std::env::args().nth(1).filter(|a| a != "--bench");
    let runs = |name: &str| part.as_deref().is_none_or(|p| p == name);
    let model = wood_berry();
    if runs("paper-case") {
        let data = fixture("paper_case_g11_gain.csv");
        println!("paper case, 2000 samples, 2×2 (median of 21):");
        time_methods(&data, &model, 21);
    }
    if runs("long") {
        for n_samples in [200_000, 1_000_000] {
            let data = paper_like(&model, n_samples);
            println!("paper-like loop, {n_samples} samples, 2×2 (median of 3):");
            time_methods(&data, &model, 3);
            println!("  peak resident memory so far  {:>8.0} MB", peak_resident_mb());
        }
    }
}

/// Median times of each method alone on one thread, of the three side by side (on the
/// work-stealing pool, one thread per core), and of the whole analysis.
fn time_methods(data: &Dataset, model: &TfMatrix, reps: usize) {
    let one_thread = rayon::ThreadPoolBuilder::new().num_threads(1).build().expect("a pool of one thread");
    let alone = |run: &(dyn Fn() + Sync)| one_thread.install(|| median(reps, run));
    let localisation = alone(&|| {
        black_box(localise(data, model, &LocaliseSettings::default()).expect("analyses"));
    });
    let arx = alone(&|| {
        black_box(paper_method(data, model, &PaperSettings::arx()).expect("analyses"));
    });
    let fir = alone(&|| {
        black_box(paper_method(data, model, &PaperSettings::fir()).expect("analyses"));
    });
    // As `analyze` runs them.
    let side_by_side = median(reps, || {
        let (structured, arx, fir) = run_methods(data, model, &LocaliseSettings::default());
        black_box((structured.expect("analyses"), arx.expect("analyses"), fir.expect("analyses")));
    });
    let whole = median(reps, || {
        black_box(analyze(data, model, &AnalysisSettings::default()).expect("analyses"));
    });
    let ms = |d: std::time::Duration| d.as_secs_f64() * 1e3;
    println!("  structured localisation      {:>8.2} ms", ms(localisation));
    println!("  paper's method, ARX          {:>8.2} ms", ms(arx));
    println!("  paper's method, FIR          {:>8.2} ms", ms(fir));
    println!("  the three together, one core {:>8.2} ms", ms(localisation + arx + fir));
    println!("  the three side by side       {:>8.2} ms", ms(side_by_side));
    println!("  whole analysis               {:>8.2} ms", ms(whole));
}

/// The paper's experiment (G11's model gain 30 % high) run for `n_samples`.
fn paper_like(model: &TfMatrix, n_samples: usize) -> Dataset {
    let mismatch = Mismatch {
        output: 0,
        input: 0,
        perturbation: Perturbation { gain_factor: 1.0 / 1.3, ..Perturbation::default() },
    };
    let spec = ClosedLoopSpec { n_samples, mismatches: vec![mismatch], ..ClosedLoopSpec::for_model(model.clone()) };
    run_closed_loop(&spec).expect("the paper's loop runs").dataset
}

/// The process's peak resident set (`VmHWM`), in MB.
fn peak_resident_mb() -> f64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    let kb = status
        .lines()
        .find_map(|line| line.strip_prefix("VmHWM:"))
        .and_then(|rest| rest.trim().trim_end_matches("kB").trim().parse::<f64>().ok())
        .unwrap_or(f64::NAN);
    kb / 1024.0
}
