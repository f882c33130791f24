//! The closed loop of the paper's experiment end to end: plant, controller model, MPC,
//! setpoints, noise, mismatches, unmeasured disturbances.

use mpmscope::data::Dataset;
use mpmscope::mpc::{Bounds, MpcSettings, SolveStatus};
use mpmscope::plant::{Perturbation, Submodel, presets};
use mpmscope::signal::{NoiseSpec, Signals};
use mpmscope::sim::{
    ClosedLoopRun, ClosedLoopSpec, DisturbanceSignal, DisturbanceStep, FeedDisturbance, Mismatch, PAPER_N_SAMPLES,
    run_closed_loop, tracking_performance,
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
        feed_disturbance: Some(FeedDisturbance::wood_berry(DisturbanceSignal::Steps(vec![DisturbanceStep {
            at,
            size: 0.5,
        }]))),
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

/// Asserts that two signals agree to rounding, sample by sample.
fn assert_close(found: &[f64], expected: &[f64], what: &str) {
    assert_eq!(found.len(), expected.len(), "{what}");
    for (k, (f, e)) in found.iter().zip(expected).enumerate() {
        assert!((f - e).abs() <= 1e-12 * (1.0 + e.abs()), "{what} at k={k}: {f} vs {e}");
    }
}

/// What the disturbance of `spec` adds to each output on its own, computed outside the loop.
fn disturbance_response(spec: &ClosedLoopSpec) -> Signals {
    let feed = spec.feed_disturbance.as_ref().expect("the spec has a disturbance");
    let d = feed.generate(spec.n_samples, spec.seed).expect("a valid disturbance");
    feed.path.discretise().simulate(&d)
}

#[test]
fn a_disturbance_reaches_y_through_its_path_while_ym_stays_the_models_prediction_from_u() {
    let walk = FeedDisturbance::wood_berry(DisturbanceSignal::RandomWalk { sigma: 0.01 });
    let spec = noise_free(ClosedLoopSpec { n_samples: 600, feed_disturbance: Some(walk), ..ClosedLoopSpec::default() });
    let out = run(&spec);
    let data = &out.dataset;
    // Plant == model and no noise: y − ym is the disturbance's response and nothing else.
    let response = disturbance_response(&spec);
    for i in 0..2 {
        assert_close(&residual(data, i), response.channel(i), &format!("e{}", i + 1));
        assert!(response.channel(i).iter().any(|v| v.abs() > 1e-2), "the walk moves y{}", i + 1);
    }
    // ym is the model driven by the inputs the controller chose, with no trace of the disturbance.
    let ym = data.ym.as_ref().expect("recorded");
    let predicted = spec.model.discretise().simulate(&data.u);
    for i in 0..2 {
        assert_close(ym.channel(i), predicted.channel(i), &format!("ym{}", i + 1));
    }
    // The controller saw the disturbance only through the residual, and answered it.
    let calm = run(&noise_free(ClosedLoopSpec { n_samples: 600, ..ClosedLoopSpec::default() }));
    assert_ne!(data.u, calm.dataset.u);
}

#[test]
fn a_seeded_disturbance_repeats_and_leaves_the_setpoints_and_the_noise_draws_alone() {
    let walk = FeedDisturbance::wood_berry(DisturbanceSignal::RandomWalk { sigma: 0.01 });
    let spec = ClosedLoopSpec { n_samples: 500, feed_disturbance: Some(walk.clone()), ..ClosedLoopSpec::default() };
    let disturbed = run(&spec);
    assert_eq!(disturbed, run(&spec));
    assert_ne!(walk.generate(500, 1).unwrap(), walk.generate(500, 2).unwrap());

    let undisturbed = run(&ClosedLoopSpec { feed_disturbance: None, ..spec.clone() });
    assert_eq!(disturbed.dataset.r, undisturbed.dataset.r);
    // Plant == model: each residual is noise + disturbance response, so if the noise draws are
    // the same with and without the disturbance, the residuals differ by the response alone.
    let response = disturbance_response(&spec);
    for i in 0..2 {
        let difference: Vec<f64> = residual(&disturbed.dataset, i)
            .iter()
            .zip(residual(&undisturbed.dataset, i))
            .map(|(with, without)| with - without)
            .collect();
        for (k, (found, expected)) in difference.iter().zip(response.channel(i)).enumerate() {
            // y sums noise, disturbance and the plant's output, so it rounds at the output's scale.
            assert!((found - expected).abs() <= 1e-9, "e{} at k={k}: {found} vs {expected}", i + 1);
        }
    }
}

#[test]
fn a_run_s_random_walk_has_independent_increments_of_the_stated_sigma() {
    let sigma = 0.003;
    let walk = FeedDisturbance::wood_berry(DisturbanceSignal::RandomWalk { sigma });
    let d = walk.generate(PAPER_N_SAMPLES, 1).unwrap();
    let d = d.channel(0);
    assert_eq!(d[0], 0.0, "the walk starts at rest");
    let increments: Vec<f64> = d.windows(2).map(|w| w[1] - w[0]).collect();
    // 1999 increments estimate σ within ±1.6 % (one standard error); 10 % is six of them.
    assert!((std_dev(&increments) / sigma - 1.0).abs() < 0.1, "σ of the increments {}", std_dev(&increments));
    let lag_one: f64 =
        increments.windows(2).map(|w| w[0] * w[1]).sum::<f64>() / increments.iter().map(|x| x * x).sum::<f64>();
    // 1/√1999 ≈ 0.022 is one standard error of a zero correlation.
    assert!(lag_one.abs() < 0.1, "lag-one correlation {lag_one}");
}

#[test]
fn several_steps_add_up_each_from_its_own_sample() {
    let steps =
        DisturbanceSignal::Steps(vec![DisturbanceStep { at: 100, size: 0.5 }, DisturbanceStep { at: 300, size: -0.2 }]);
    let d = steps.generate(400, 0).unwrap();
    assert!(d[..100].iter().all(|v| *v == 0.0));
    assert!(d[100..300].iter().all(|v| *v == 0.5));
    assert!(d[300..].iter().all(|v| *v == 0.5 + -0.2));
}

#[test]
fn the_default_disturbance_path_is_the_wood_berry_feed_for_two_by_two_plants_only() {
    assert_eq!(FeedDisturbance::default_path_for(&presets::wood_berry()), Some(presets::wood_berry_feed()));
    assert_eq!(FeedDisturbance::default_path_for(&presets::ogunnaike_ray()), None);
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
    assert_eq!(field(ClosedLoopSpec { feed_disturbance: feed, ..base() }), "feed_disturbance.signals[0].values");
    let late_step = DisturbanceSignal::Steps(vec![DisturbanceStep { at: 2000, size: 1.0 }]);
    let feed = Some(FeedDisturbance::wood_berry(late_step));
    assert_eq!(field(ClosedLoopSpec { feed_disturbance: feed, ..base() }), "feed_disturbance.signals[0].steps");
    let nan_step = DisturbanceSignal::Steps(vec![DisturbanceStep { at: 5, size: f64::NAN }]);
    let feed = Some(FeedDisturbance::wood_berry(nan_step));
    assert_eq!(field(ClosedLoopSpec { feed_disturbance: feed, ..base() }), "feed_disturbance.signals[0].steps");
    let feed = Some(FeedDisturbance::wood_berry(DisturbanceSignal::RandomWalk { sigma: -0.1 }));
    assert_eq!(field(ClosedLoopSpec { feed_disturbance: feed, ..base() }), "feed_disturbance.signals[0].sigma");
}

#[test]
fn every_step_records_how_its_move_was_found() {
    let out = run(&ClosedLoopSpec { n_samples: 300, ..ClosedLoopSpec::default() });
    assert_eq!(out.statuses.len(), 300);
    let unconstrained = out.statuses.iter().filter(|s| **s == SolveStatus::Unconstrained).count();
    assert_eq!(unconstrained, out.counts.unconstrained);
    assert_eq!(out.dataset.time[299], 299.0);
}
