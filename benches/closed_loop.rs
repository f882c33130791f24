//! Speed of the paper's closed loop: `cargo bench --bench closed_loop`.
//!
//! Prints the median wall time of the paper's 2000-sample run (construction included: plant
//! discretisation, controller set-up, signals) over repetitions, and of a 100 000-sample run,
//! with the ratio between the two, and of a one-sample run (the set-up alone). Then the same
//! 2000-sample run with a strongly mismatched plant (G22's time constant × 0.52, as the
//! hidden-mismatch studies draw), under which the constrained QP is active at most steps.

use mpmscope::plant::{Perturbation, wood_berry};
use mpmscope::sim::{ClosedLoopSpec, run_closed_loop};
use std::hint::black_box;
use std::time::{Duration, Instant};

fn median_run(spec: &ClosedLoopSpec, repetitions: usize) -> (Duration, f64) {
    let mut times = Vec::with_capacity(repetitions);
    let mut qp_fraction = 0.0;
    for _ in 0..repetitions {
        let start = Instant::now();
        let run = run_closed_loop(black_box(spec)).expect("the paper's spec is valid");
        times.push(start.elapsed());
        qp_fraction = run.counts.qp_fraction();
        black_box(run);
    }
    times.sort();
    (times[times.len() / 2], qp_fraction)
}

fn main() {
    // `cargo test --benches` runs this binary with `--bench` absent: keep that quick.
    let quick = !std::env::args().any(|a| a == "--bench");
    let (reps_short, reps_long, long_samples) = if quick {
        (3, 1, 10_000)
    } else {
        (101, 5, 100_000)
    };

    let paper = ClosedLoopSpec::default();
    let (short, qp_short) = median_run(&paper, reps_short);
    let long_spec = ClosedLoopSpec {
        n_samples: long_samples,
        ..paper.clone()
    };
    let (long, qp_long) = median_run(&long_spec, reps_long);

    // One sample: what a run costs before its loop (discretisation, controller, signals).
    let (setup, _) = median_run(
        &ClosedLoopSpec {
            n_samples: 1,
            ..paper.clone()
        },
        reps_short,
    );

    let mismatched = ClosedLoopSpec {
        plant: fast_g22_plant(),
        seed: 5,
        ..paper.clone()
    };
    let reps_qp = if quick { 1 } else { 11 };
    let (qp_run, qp_share) = median_run(&mismatched, reps_qp);

    let per_sample = |d: Duration, n: usize| d.as_secs_f64() * 1e9 / n as f64;
    println!(
        "closed_loop set-up (1 sample): median {:.3} ms over {reps_short} runs",
        setup.as_secs_f64() * 1e3
    );
    println!(
        "closed_loop paper 2000 samples: median {:.3} ms over {reps_short} runs ({:.0} ns/sample, QP at {:.2} % of steps)",
        short.as_secs_f64() * 1e3,
        per_sample(short, paper.n_samples),
        100.0 * qp_short
    );
    println!(
        "closed_loop {long_samples} samples: median {:.2} ms over {reps_long} runs ({:.0} ns/sample, QP at {:.2} % of steps)",
        long.as_secs_f64() * 1e3,
        per_sample(long, long_samples),
        100.0 * qp_long
    );
    println!(
        "closed_loop G22 tau x0.52, 2000 samples: median {:.3} ms over {reps_qp} runs ({:.0} ns/sample, QP at {:.2} % of steps)",
        qp_run.as_secs_f64() * 1e3,
        per_sample(qp_run, mismatched.n_samples),
        100.0 * qp_share
    );
    println!(
        "ratio long/short: {:.1} (samples ratio {:.0})",
        long.as_secs_f64() / short.as_secs_f64(),
        long_samples as f64 / paper.n_samples as f64
    );
}

/// Wood-Berry with the plant's G22 time constant × 0.52 of the model's: the loop rings
/// against the output bounds and needs the QP at most steps.
fn fast_g22_plant() -> mpmscope::plant::TfMatrix {
    let model = wood_berry();
    let g22 = model
        .submodel(1, 1)
        .perturbed(&Perturbation {
            tau_factor: 0.52,
            ..Perturbation::default()
        })
        .expect("a positive time-constant factor is valid");
    model
        .with_submodel(1, 1, g22)
        .expect("a perturbed first-order submodel is valid")
}
