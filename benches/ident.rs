//! Speed of identification: `cargo bench --bench ident`.
//!
//! Prints median wall times of the default order sweeps (ARX na = nb = 1..12, FIR m = 1..30,
//! first half identifies, second half validates) on a two-input system, for the paper's 2000
//! samples and for 10^6 samples; for each row start; and for two proportional inputs (the
//! paper's setpoints r2 = r1/10), whose rank-deficient Gram matrix sends the sweep down its QR
//! path. First, the paper's method itself (ARX and FIR decorrelation, eight sweeps each, each
//! step's sweeps side by side on the cores as an analysis runs them) on the reference data of
//! the paper's case, whose setpoint sweeps are exactly rank deficient.

use mpmscope::data::{CsvLimits, Dataset, read_csv};
use mpmscope::detect::{PaperSettings, paper_method};
use mpmscope::ident::{ArxOrders, OrderSweep, RowStart, SweepFamily, fit_arx, sweep_orders};
use mpmscope::plant::wood_berry;
use mpmscope::signal::Signals;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
mod support;

use std::hint::black_box;
use support::median;

/// `y = B/A u + w` with `A = 1 − 1.5 q⁻¹ + 0.7 q⁻²`, two inputs held for random spells (a
/// PRBS-like excitation) and white noise of σ = 0.01.
fn two_input_system(n: usize, proportional: bool, seed: u64) -> (Vec<f64>, Signals) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let noise = Normal::new(0.0, 0.01).expect("a positive standard deviation");
    let mut level = [1.0, -1.0];
    let mut u = vec![Vec::with_capacity(n), Vec::with_capacity(n)];
    for _ in 0..n {
        for (j, l) in level.iter_mut().enumerate() {
            if rng.random::<f64>() < 0.1 {
                *l = -*l;
            }
            u[j].push(*l);
        }
        if proportional {
            let last = *u[0].last().expect("just pushed");
            *u[1].last_mut().expect("just pushed") = last / 10.0;
        }
    }
    let (a, b) = ([1.0, -1.5, 0.7], [[0.0, 1.0, 0.5], [0.0, -0.8, 0.3]]);
    let mut y = vec![0.0; n];
    for k in 0..n {
        let mut acc = noise.sample(&mut rng);
        for (bj, uj) in b.iter().zip(&u) {
            for (l, c) in bj.iter().enumerate().filter(|(l, _)| k >= *l) {
                acc += c * uj[k - l];
            }
        }
        for (i, ai) in a.iter().enumerate().skip(1).filter(|(i, _)| k >= *i) {
            acc -= ai * y[k - i];
        }
        y[k] = acc;
    }
    (y, Signals::from_channels(u).expect("two channels of n samples"))
}

/// `data` repeated end to end to `n` samples.
fn tiled(data: &Dataset, n: usize) -> Dataset {
    let tile = |s: &Signals| {
        let channels = s.channels().iter().map(|c| c.iter().copied().cycle().take(n).collect()).collect();
        Signals::from_channels(channels).expect("every channel is tiled to n")
    };
    Dataset::new(None, tile(&data.r), tile(&data.u), tile(&data.y), data.ym.as_ref().map(tile))
        .expect("tiling keeps the shape")
}

fn report(label: &str, n: usize, repetitions: usize, run: impl FnMut()) {
    let t = median(repetitions, run);
    println!("{label:<44} n = {n:>8}  median {:>10.3} ms  ({repetitions} runs)", t.as_secs_f64() * 1e3);
}

fn main() {
    // `cargo test --benches` runs this binary without `--bench`: keep that quick.
    let quick = !std::env::args().any(|a| a == "--bench");
    let sizes: &[(usize, usize)] = if quick { &[(2000, 3), (20_000, 1)] } else { &[(2000, 51), (1_000_000, 3)] };
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/paper_case_g11_gain.csv");
    let bytes = std::fs::read(path).expect("the fixture is committed");
    let data = read_csv(&bytes, None, &CsvLimits::default()).expect("the fixture is valid CSV");
    let only = |word: &str| std::env::args().any(|a| a == word);
    for (label, settings, word) in
        [("paper's method, ARX", PaperSettings::arx(), "fir"), ("paper's method, FIR", PaperSettings::fir(), "arx")]
    {
        // `-- paper arx` (or `fir`) times one of the two.
        if only(word) {
            continue;
        }
        report(&format!("{label} (paper case)"), data.n_samples(), sizes[0].1, || {
            black_box(paper_method(black_box(&data), &wood_berry(), &settings).expect("the fixture analyses"));
        });
    }
    // The same analysis on the paper case repeated end to end up to the largest size: how the
    // method scales (the statistics are those of the reference data, the length is not).
    let (long_n, long_reps) = sizes[sizes.len() - 1];
    let long = tiled(&data, long_n);
    for (label, settings, word) in
        [("paper's method, ARX", PaperSettings::arx(), "fir"), ("paper's method, FIR", PaperSettings::fir(), "arx")]
    {
        if only(word) {
            continue;
        }
        report(&format!("{label} (paper case tiled)"), long_n, long_reps, || {
            black_box(paper_method(black_box(&long), &wood_berry(), &settings).expect("the tiled data analyse"));
        });
    }
    // `cargo bench --bench ident -- paper` stops here (for profiling the method alone).
    if only("paper") {
        return;
    }
    for &(n, repetitions) in sizes {
        let half = n / 2;
        for (name, proportional) in [("independent inputs", false), ("proportional inputs", true)] {
            let (y, u) = two_input_system(n, proportional, 7);
            for (family, label) in [(SweepFamily::arx(), "ARX 1..12"), (SweepFamily::fir(), "FIR 1..30")] {
                for row_start in [RowStart::PerOrder, RowStart::Common] {
                    let sweep = OrderSweep {
                        family: family.clone(),
                        row_start,
                        ..OrderSweep::arx(vec![1, 1], 0..half, half..n)
                    };
                    let result = sweep_orders(&y, &u, &sweep).expect("the bench data suit the sweep");
                    let chosen = &result.rows[result.chosen];
                    report(
                        &format!("{label} {row_start:?}, {name} (chose {}, {:?})", chosen.orders.nb[0], chosen.status),
                        n,
                        repetitions,
                        || {
                            black_box(sweep_orders(black_box(&y), &u, &sweep).expect("checked above"));
                        },
                    );
                }
            }
            if !proportional {
                let orders = ArxOrders::arx(12, 12, 1, 2);
                report("fit_arx [12 12 1] by Householder QR", n, repetitions.min(5), || {
                    black_box(fit_arx(black_box(&y), &u, &orders, 0..half).expect("enough samples"));
                });
            }
        }
    }
}
