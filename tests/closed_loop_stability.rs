//! The stability margin of the unconstrained MPC loop (its spectral radius) against the loop
//! itself: the simulator, stepped sample by sample with the bounds taken away, must grow or
//! die out at the rate the eigenvalues say; and the study of Wood-Berry's dead-time mismatches
//! that `docs/closed-loop-comparison.md` reports is the one computed here.

use mpmscope::mpc::{Bounds, MpcSettings};
use mpmscope::plant::{Perturbation, TfMatrix, wood_berry};
use mpmscope::signal::{NoiseSpec, SetpointSpec, Signals};
use mpmscope::sim::{ClosedLoopSpec, LoopStability, Mismatch, loop_stability, run_closed_loop};

const DOC: &str = include_str!("../docs/closed-loop-comparison.md");

/// Samples of the free response: enough for the slowest divergence of the study to grow by
/// orders of magnitude, few enough that the fastest stays finite.
const RUN: usize = 600;
/// Samples over which the envelope of the response is taken: longer than the oscillations of
/// the loops' dominant modes.
const WINDOW: usize = 60;

fn unconstrained() -> MpcSettings {
    MpcSettings {
        input_rate_bounds: vec![Bounds::UNBOUNDED; 2],
        input_bounds: None,
        output_bounds: vec![Bounds::UNBOUNDED; 2],
        ..MpcSettings::default()
    }
}

fn delay_mismatch(output: usize, input: usize, added_delay: f64) -> Mismatch {
    Mismatch { output, input, perturbation: Perturbation { added_delay, ..Perturbation::default() } }
}

/// The nominal controller's loop on Wood-Berry with `mismatch` in the plant.
fn plant_with(mismatch: Mismatch) -> TfMatrix {
    let spec = ClosedLoopSpec { mismatches: vec![mismatch], ..ClosedLoopSpec::default() };
    spec.effective_plant().expect("the study's dead times stay non-negative")
}

/// The growth rate per sample of the loop's free response, from the simulator: the loop is
/// started away from rest by a unit setpoint step on XD and left alone, and the envelope of
/// the input moves `Δu` is compared between two windows late in the run, where the dominant
/// mode alone is left.
fn simulated_growth_rate(plant: &TfMatrix) -> f64 {
    let mut step = vec![1.0; RUN];
    step[0] = 0.0;
    let setpoints = Signals::from_channels(vec![step, vec![0.0; RUN]]).unwrap();
    let spec = ClosedLoopSpec {
        plant: plant.clone(),
        setpoints: SetpointSpec::Series(setpoints),
        noise: NoiseSpec::none(2),
        mpc: unconstrained(),
        n_samples: RUN,
        ..ClosedLoopSpec::default()
    };
    let run = run_closed_loop(&spec).expect("the free response stays finite over the run");
    let u = &run.dataset.u;
    let moves: Vec<f64> =
        (1..RUN).map(|k| (0..2).map(|j| (u.channel(j)[k] - u.channel(j)[k - 1]).abs()).fold(0.0, f64::max)).collect();
    let envelope = |end: usize| moves[end - WINDOW..end].iter().copied().fold(0.0, f64::max);
    let (from, to) = (RUN / 2, moves.len());
    (envelope(to) / envelope(from)).powf(1.0 / (to - from) as f64)
}

fn radius(plant: &TfMatrix, settings: &MpcSettings) -> LoopStability {
    loop_stability(plant, &wood_berry(), settings).expect("a Wood-Berry loop is small enough")
}

#[test]
fn the_nominal_wood_berry_loop_has_a_spectral_radius_below_one() {
    let nominal = radius(&wood_berry(), &MpcSettings::default());
    assert!(nominal.is_stable(), "{nominal:?}");
}

#[test]
fn the_simulated_free_response_grows_at_the_rate_of_the_spectral_radius_under_a_delay_mismatch() {
    let (mut unstable, mut stable) = (0, 0);
    for (output, input) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
        for added in 1..=4 {
            let plant = plant_with(delay_mismatch(output, input, added as f64));
            let predicted = radius(&plant, &unconstrained()).spectral_radius;
            let measured = simulated_growth_rate(&plant);
            let case = format!("G{}{} +{added}: radius {predicted}, free response {measured}", output + 1, input + 1);
            assert_eq!(measured > 1.0, predicted > 1.0, "{case}");
            if predicted > 1.0 {
                unstable += 1;
            } else {
                stable += 1;
            }
            if predicted > 1.0 {
                assert!((measured - predicted).abs() < 1e-3, "{case}");
            } else {
                // Modes of nearly the modulus of the dominant one die out with it, so the
                // envelope of a decaying response falls at a rate between theirs.
                assert!(measured < predicted + 1e-3, "{case}");
            }
        }
    }
    assert!(unstable > 0 && stable > 0, "the check saw both kinds: {unstable} unstable, {stable} stable");
}

/// The table of the study as the documentation shows it: each submodel's row, the radius of
/// the nominal controller's loop with the plant's dead time lengthened by 1 to 4 samples.
fn delay_study_table() -> (String, usize) {
    let mut table = String::from("| plant | +1 | +2 | +3 | +4 |\n|---|---|---|---|---|\n");
    let mut above_one = 0;
    for (output, input) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
        table.push_str(&format!("| G{}{} |", output + 1, input + 1));
        for added in 1..=4 {
            let plant = plant_with(delay_mismatch(output, input, added as f64));
            let r = radius(&plant, &MpcSettings::default()).spectral_radius;
            above_one += usize::from(r > 1.0);
            table.push_str(&format!(" {r:.4} |"));
        }
        table.push('\n');
    }
    (table, above_one)
}

#[test]
fn the_documented_delay_mismatch_study_is_the_one_computed() {
    let (table, above_one) = delay_study_table();
    assert!(DOC.contains(&table), "docs/closed-loop-comparison.md should show:\n{table}");
    let count = format!("{above_one} of the 16");
    assert!(DOC.contains(&count), "docs/closed-loop-comparison.md should say \"{count}\"");
}
