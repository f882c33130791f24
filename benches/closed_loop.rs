//! Speed of the paper's closed loop: `cargo bench --bench closed_loop`.
//!
//! Prints the median wall time of the paper's 2000-sample run (construction included: plant
//! discretisation, controller set-up, signals) over repetitions, and of a 100 000-sample run,
//! with the ratio between the two, and of the shortest run the paper's plant accepts (as long as
//! its longest dead time: the set-up, nearly alone). Then the same
//! 2000-sample run with strongly mismatched plants of the kind the hidden-mismatch studies draw
//! (G22's time constant × 0.52; G11's gain × 1.6 with G12's dead time + 4), under which the
//! constrained QP is active at nearly every step.

use mpmscope::plant::{Perturbation, TfMatrix, wood_berry};
use mpmscope::sim::{ClosedLoopSpec, run_closed_loop};
use std::hint::black_box;
use std::time::Duration;

mod support;

/// The median wall time of `repetitions` runs, and the share of steps that needed the QP.
fn median_run(spec: &ClosedLoopSpec, repetitions: usize) -> (Duration, f64) {
    let mut qp_fraction = 0.0;
    let time = support::median(repetitions, || {
        let run = run_closed_loop(black_box(spec)).expect("the benched specs are valid");
        qp_fraction = run.counts.qp_fraction();
        black_box(run);
    });
    (time, qp_fraction)
}

fn main() {
    // `cargo test --benches` runs this binary with `--bench` absent: keep that quick.
    let quick = !std::env::args().any(|a| a == "--bench");
    let (reps_short, reps_long, long_samples) = if quick { (3, 1, 10_000) } else { (101, 5, 100_000) };

    let paper = ClosedLoopSpec::default();
    let (short, qp_short) = median_run(&paper, reps_short);
    let long_spec = ClosedLoopSpec { n_samples: long_samples, ..paper.clone() };
    let (long, qp_long) = median_run(&long_spec, reps_long);

    // What a run costs before its loop (discretisation, controller, signals): a run is refused
    // when it is shorter than a dead time, so the shortest one lasts the longest dead time.
    let longest_delay = paper.plant.submodels().iter().flatten().map(|g| g.delay()).fold(0.0, f64::max);
    let setup_samples = (longest_delay / paper.plant.ts()).ceil().max(1.0) as usize;
    let (setup, _) = median_run(&ClosedLoopSpec { n_samples: setup_samples, ..paper.clone() }, reps_short);

    let reps_qp = if quick { 1 } else { 11 };
    let mismatched: Vec<(&str, Duration, f64)> = mismatched_plants()
        .into_iter()
        .map(|(name, plant)| {
            let spec = ClosedLoopSpec { plant, seed: 5, ..paper.clone() };
            let (time, qp_share) = median_run(&spec, reps_qp);
            (name, time, qp_share)
        })
        .collect();

    let per_sample = |d: Duration, n: usize| d.as_secs_f64() * 1e9 / n as f64;
    println!(
        "closed_loop set-up ({setup_samples} samples): median {:.3} ms over {reps_short} runs",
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
    for (name, time, qp_share) in mismatched {
        println!(
            "closed_loop {name}, 2000 samples: median {:.3} ms over {reps_qp} runs ({:.0} ns/sample, QP at {:.2} % of steps)",
            time.as_secs_f64() * 1e3,
            per_sample(time, paper.n_samples),
            100.0 * qp_share
        );
    }
    println!(
        "ratio long/short: {:.1} (samples ratio {:.0})",
        long.as_secs_f64() / short.as_secs_f64(),
        long_samples as f64 / paper.n_samples as f64
    );
}

/// Wood-Berry plants so far from the model that the loop rings against the output bounds and
/// needs the QP at nearly every step.
fn mismatched_plants() -> Vec<(&'static str, TfMatrix)> {
    let model = wood_berry();
    let perturbed = |plant: TfMatrix, (i, j): (usize, usize), p: Perturbation| {
        let sub = model.submodel(i, j).perturbed(&p).expect("the perturbations here are valid");
        plant.with_submodel(i, j, sub).expect("a perturbed first-order submodel is valid")
    };
    let fast_g22 = Perturbation { tau_factor: 0.52, ..Perturbation::default() };
    let strong_g11 = Perturbation { gain_factor: 1.6, ..Perturbation::default() };
    let slow_g12 = Perturbation { added_delay: 4.0, ..Perturbation::default() };
    vec![
        ("G22 tau x0.52", perturbed(model.clone(), (1, 1), fast_g22)),
        ("G11 gain x1.6, G12 delay +4", perturbed(perturbed(model.clone(), (0, 0), strong_g11), (0, 1), slow_g12)),
    ]
}
