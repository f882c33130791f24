//! The closed loop of the paper's experiment end to end: plant, controller model, MPC,
//! setpoints, noise, mismatches.

use mpmscope::data::Dataset;
use mpmscope::mpc::{Bounds, MpcSettings, SolveStatus};
use mpmscope::plant::{Perturbation, Submodel, presets};
use mpmscope::signal::NoiseSpec;
use mpmscope::sim::{
    ClosedLoopRun, ClosedLoopSpec, DisturbanceSignal, FeedDisturbance, Mismatch, run_closed_loop, tracking_performance,
};

fn run(spec: &ClosedLoopSpec) -> ClosedLoopRun {
    run_closed_loop(spec).expect("a valid spec runs")
}

fn noise_free(spec: ClosedLoopSpec) -> ClosedLoopSpec {
    let p = spec.model.n_outputs();
    ClosedLoopSpec { noise: NoiseSpec::none(p), ..spec }
}

fn residual(data: &Dataset, output: usize) -> Vec<f64> {
    let ym = data.ym.as_ref().expect("closed-loop runs record ym");
    data.y.channel(output).iter().zip(ym.channel(output)).map(|(y, ym)| y - ym).collect()
}

fn std_dev(v: &[f64]) -> f64 {
    let mean = v.iter().sum::<f64>() / v.len() as f64;
    (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / v.len() as f64).sqrt()
}

/// Sample ranges over which every setpoint is constant.
fn held_segments(data: &Dataset) -> Vec<std::ops::Range<usize>> {
    let mut segments = Vec::new();
    let mut start = 0;
    for k in 1..=data.n_samples() {
        if k == data.n_samples() || data.r.sample(k) != data.r.sample(start) {
            segments.push(start..k);
            start = k;
        }
    }
    segments
}

/// The largest |y − r| over the last `tail` samples of every held setpoint level.
fn worst_settled_error(data: &Dataset, tail: usize) -> f64 {
    let mut worst: f64 = 0.0;
    for segment in held_segments(data) {
        for k in segment.end - tail..segment.end {
            for i in 0..data.n_outputs() {
                worst = worst.max((data.y.channel(i)[k] - data.r.channel(i)[k]).abs());
            }
        }
    }
    worst
}

fn g11_overestimated_by_thirty_percent() -> Mismatch {
    Mismatch { output: 0, input: 0, perturbation: Perturbation { gain_factor: 1.0 / 1.3, ..Perturbation::default() } }
}

#[test]
fn noise_free_matched_loop_has_zero_residual_and_reaches_every_setpoint_level() {
    let spec = noise_free(ClosedLoopSpec::default());
    let out = run(&spec);
    let data = &out.dataset;
    assert_eq!(data.n_samples(), 2000);
    for i in 0..2 {
        let worst = residual(data, i).iter().fold(0.0_f64, |w, e| w.max(e.abs()));
        assert!(worst <= 1e-9, "e{} reaches {worst}", i + 1);
    }
    // Eight levels of 250 samples (repeated levels merge into longer segments).
    assert!(held_segments(data).len() >= 2);
    let worst = worst_settled_error(data, 10);
    assert!(worst < 1e-6, "settled tracking error {worst}");
}

#[test]
fn tight_rate_bounds_hold_at_every_step_and_the_qp_is_used() {
    let bound = 0.05;
    let mut spec = noise_free(ClosedLoopSpec::default());
    spec.mpc.input_rate_bounds = vec![Bounds::symmetric(bound); 2];
    let out = run(&spec);
    let u = &out.dataset.u;
    for j in 0..2 {
        let mut previous = 0.0;
        for (k, &value) in u.channel(j).iter().enumerate() {
            // u(k) = u(k−1) + Δu with |Δu| ≤ bound; re-differencing may round by an ulp.
            assert!((value - previous).abs() <= bound * (1.0 + 1e-12), "u{} at k={k}", j + 1);
            previous = value;
        }
    }
    assert!(out.counts.constrained > 0);
    assert_eq!(out.counts.fallback, 0, "{:?}", out.counts);
    assert_eq!(out.counts.total(), 2000);

    let paper = run(&ClosedLoopSpec::default());
    eprintln!(
        "QP needed at {:.2} % of steps with the paper's bounds, {:.2} % with ±{bound}",
        100.0 * paper.counts.qp_fraction(),
        100.0 * out.counts.qp_fraction()
    );
    assert!(paper.counts.qp_fraction() < 0.05);
    assert!(out.counts.qp_fraction() > paper.counts.qp_fraction());
}

#[test]
fn a_thirty_percent_g11_gain_mismatch_shows_in_e1_while_e2_stays_at_noise_level() {
    let spec = ClosedLoopSpec { mismatches: vec![g11_overestimated_by_thirty_percent()], ..ClosedLoopSpec::default() };
    let out = run(&spec);
    let (s1, s2) = (spec.noise.sigma[0], spec.noise.sigma[1]);
    let e1 = std_dev(&residual(&out.dataset, 0));
    let e2 = std_dev(&residual(&out.dataset, 1));
    assert!(e1 > 100.0 * s1, "std e1 = {e1}");
    // G21 and G22 are exact, so e2 is the measurement noise itself (2000 draws: ±1.6 % s.e.).
    assert!((e2 / s2 - 1.0).abs() < 0.1, "std e2 = {e2}");
    let plant_g11 = out.plant.submodel(0, 0).steady_state_gain();
    assert!((plant_g11 - 12.8 / 1.3).abs() < 1e-12);

    let matched = tracking_performance(&run(&ClosedLoopSpec::default()).dataset);
    let mismatched = tracking_performance(&out.dataset);
    assert!(mismatched.outputs[0].ise > matched.outputs[0].ise);
}

#[test]
fn an_explicit_plant_differs_from_the_model_only_where_it_was_changed() {
    let model = presets::wood_berry();
    let slower_g22 = Submodel::fopdt(-19.4, 14.4 * 1.5, 3.0);
    let plant = model.with_submodel(1, 1, slower_g22).expect("a valid submodel");
    let spec = noise_free(ClosedLoopSpec { plant, ..ClosedLoopSpec::default() });
    let out = run(&spec);
    assert!(residual(&out.dataset, 0).iter().all(|e| e.abs() <= 1e-9));
    assert!(residual(&out.dataset, 1).iter().any(|e| e.abs() > 1e-3));
}

#[test]
fn an_unmeasured_feed_step_shows_in_both_residuals_and_is_rejected_without_offset() {
    let at = 600;
    let spec = noise_free(ClosedLoopSpec {
        feed_disturbance: Some(FeedDisturbance::wood_berry(DisturbanceSignal::Step { at, magnitude: 0.5 })),
        ..ClosedLoopSpec::default()
    });
    let out = run(&spec);
    for i in 0..2 {
        let e = residual(&out.dataset, i);
        assert!(e[..at].iter().all(|v| *v == 0.0));
        // F → XD has 8.1 min of dead time, F → XB 3.4: both answer within 20 samples.
        assert!(e[at + 20..].iter().all(|v| v.abs() > 1e-3), "e{}", i + 1);
    }
    // Against the step's open-loop effect on XD (gain 3.8), the loop leaves under 0.1 %.
    let open_loop_effect = 3.8 * 0.5;
    let worst = worst_settled_error(&out.dataset, 10);
    assert!(worst < 1e-3 * open_loop_effect, "settled tracking error {worst}");
}

#[test]
fn the_three_by_three_preset_runs_closed_loop_and_tracks_its_setpoints() {
    let model = presets::preset("ogunnaike-ray").expect("a listed preset");
    let spec = noise_free(ClosedLoopSpec::for_model(model));
    let out = run(&spec);
    assert_eq!((out.dataset.n_outputs(), out.dataset.n_inputs()), (3, 3));
    assert_eq!(out.counts.fallback, 0, "{:?}", out.counts);
    let worst = worst_settled_error(&out.dataset, 10);
    assert!(worst < 1e-3, "settled tracking error {worst}");
}

#[test]
fn same_seed_gives_identical_data_and_another_seed_different_noise() {
    let spec = ClosedLoopSpec::default();
    let a = run(&spec);
    let b = run(&spec);
    let bits = |data: &Dataset| -> Vec<u64> {
        [&data.r, &data.u, &data.y, data.ym.as_ref().expect("recorded")]
            .iter()
            .flat_map(|s| s.channels().iter().flatten().map(|v| v.to_bits()))
            .collect()
    };
    assert_eq!(bits(&a.dataset), bits(&b.dataset));
    assert_eq!(a.statuses, b.statuses);

    let other = run(&ClosedLoopSpec { seed: 2, ..spec });
    // Without mismatch e2 is exactly the noise on y2.
    assert_ne!(residual(&a.dataset, 1), residual(&other.dataset, 1));
}

#[test]
fn invalid_specs_are_rejected_naming_the_field() {
    let field = |spec: ClosedLoopSpec| run_closed_loop(&spec).expect_err("invalid spec").field();
    let base = ClosedLoopSpec::default;
    assert_eq!(field(ClosedLoopSpec { n_samples: 0, ..base() }), "n_samples");
    let mut bad_output = g11_overestimated_by_thirty_percent();
    bad_output.output = 2;
    assert_eq!(field(ClosedLoopSpec { mismatches: vec![bad_output], ..base() }), "mismatches[0].output");
    let twice = vec![g11_overestimated_by_thirty_percent(); 2];
    assert_eq!(field(ClosedLoopSpec { mismatches: twice, ..base() }), "mismatches[1]");
    let mut bad_gain = g11_overestimated_by_thirty_percent();
    bad_gain.perturbation.tau_factor = -1.0;
    assert_eq!(field(ClosedLoopSpec { mismatches: vec![bad_gain], ..base() }), "mismatches[0].tau");
    assert_eq!(field(ClosedLoopSpec { noise: NoiseSpec::white(vec![0.1, -1.0]), ..base() }), "noise.sigma");
    assert_eq!(field(ClosedLoopSpec { noise: NoiseSpec::white(vec![0.1]), ..base() }), "noise.sigma");
    assert_eq!(field(ClosedLoopSpec { plant: presets::ogunnaike_ray(), ..base() }), "plant");
    let mpc = MpcSettings { output_weights: vec![1.0; 3], ..MpcSettings::default() };
    assert_eq!(field(ClosedLoopSpec { mpc, ..base() }), "mpc.output_weights");
    let short_series = DisturbanceSignal::Series(vec![0.0; 10]);
    let feed = Some(FeedDisturbance::wood_berry(short_series));
    assert_eq!(field(ClosedLoopSpec { feed_disturbance: feed, ..base() }), "feed_disturbance.signals[0].series");
}

#[test]
fn every_step_records_how_its_move_was_found() {
    let out = run(&ClosedLoopSpec { n_samples: 300, ..ClosedLoopSpec::default() });
    assert_eq!(out.statuses.len(), 300);
    let unconstrained = out.statuses.iter().filter(|s| **s == SolveStatus::Unconstrained).count();
    assert_eq!(unconstrained, out.counts.unconstrained);
    assert_eq!(out.dataset.time[299], 299.0);
}
