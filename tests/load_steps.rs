//! An unmeasured load that steps, on Wood-Berry closed-loop data with coloured noise: the
//! analysis finds each step where it was made, sizes the level change it leaves in each
//! output, and reports both, while the right model stays unflagged.

use mpmscope::analysis::{AnalysisSettings, analyze};
use mpmscope::document::report::AnalysisReport;
use mpmscope::plant::{Rational, Submodel, wood_berry};
use mpmscope::signal::NoiseSpec;
use mpmscope::sim::{
    ClosedLoopSpec, DisturbanceSignal, DisturbanceStep, FeedDisturbance, PAPER_NOISE_SIGMA, run_closed_loop,
};

/// The steady-state gains of the Wood-Berry feed paths (DESIGN.md): F → XD and F → XB.
const FEED_GAINS: [f64; 2] = [3.8, 4.9];

#[test]
fn feed_steps_are_found_sized_and_reported_and_the_right_model_stays_unflagged() {
    let steps = [DisturbanceStep { at: 700, size: 0.03 }, DisturbanceStep { at: 1400, size: -0.02 }];
    let defaults = ClosedLoopSpec::default();
    for seed in [3, 11, 29] {
        let spec = ClosedLoopSpec {
            noise: NoiseSpec { sigma: defaults.noise.sigma.clone(), colour: Some(0.9) },
            feed_disturbance: Some(FeedDisturbance::wood_berry(DisturbanceSignal::Steps(steps.to_vec()))),
            seed,
            ..defaults.clone()
        };
        let data = run_closed_loop(&spec).expect("a valid run").dataset;
        let analysis = analyze(&data, &wood_berry(), &AnalysisSettings::default()).expect("the analysis runs");
        assert!(analysis.flagged.is_empty(), "seed {seed}: {:?}", analysis.flagged);
        let found = &analysis.localisation.load_steps;
        assert_eq!(found.transients.len(), steps.len(), "seed {seed}: {found:?}");
        for (s, (transient, step)) in found.transients.iter().zip(&steps).enumerate() {
            // The feed reaches XB after 3.4 samples of dead time and XD after 8.1: the first
            // large innovation comes within a few samples of that, and the transient starts up
            // to the model's longest dead time (7 samples) before it.
            assert!((step.at - 7..step.at + 15).contains(&transient.start), "seed {seed}, step {s}: {transient:?}");
            for (i, gain) in FEED_GAINS.iter().enumerate() {
                let (change, truth) = (found.level_changes[s][i], gain * step.size);
                assert!(
                    (change - truth).abs() < 0.05 * truth.abs(),
                    "seed {seed}, step {s}, y{}: {change} vs {truth}",
                    i + 1
                );
            }
        }
        let report = AnalysisReport::new(&analysis, data.n_samples(), None);
        let json = serde_json::to_value(&report).expect("a report serialises");
        let listed = json["load_steps"].as_array().expect("load_steps is a list");
        assert_eq!(listed.len(), steps.len());
        for (dto, transient) in listed.iter().zip(&found.transients) {
            assert_eq!(dto["samples"], serde_json::json!([transient.start, transient.end]));
            assert_eq!(dto["level_change"].as_array().map(Vec::len), Some(2));
        }
    }
}

#[test]
fn a_record_without_load_steps_reports_none() {
    let data = run_closed_loop(&ClosedLoopSpec::default()).expect("a valid run").dataset;
    let analysis = analyze(&data, &wood_berry(), &AnalysisSettings::default()).expect("the analysis runs");
    let report = serde_json::to_value(AnalysisReport::new(&analysis, data.n_samples(), None)).expect("serialises");
    assert_eq!(report["load_steps"], serde_json::json!([]));
}

/// Two draws of the diagnosis study (no load at all) whose plant has a second-order lag behind
/// a first-order submodel. Fitted in the model's structure, the rows missed every setpoint
/// change by bursts that settled, which were taken for load steps: seven of them in the first,
/// and in the second three, whose left-out transients and levels flagged the right row 1 at
/// p 3e-5 and made its extended model worse on held-out data.
#[test]
fn a_second_order_plants_misfit_to_the_setpoint_changes_is_no_load_step() {
    for ((i, j), ratio, noise_scale, seed) in
        [((1, 0), 0.6409311677832371, 1.0, 851196), ((1, 1), 0.34226385792914793, 10.0, 371548)]
    {
        let model = wood_berry();
        let Submodel::Fopdt(f) = model.submodel(i, j).clone() else { panic!("Wood-Berry's submodels are first order") };
        let (t1, t2) = (f.tau / (1.0 + ratio), f.tau * ratio / (1.0 + ratio));
        let second_order =
            Submodel::Rational(Rational { num: vec![f.gain], den: vec![t1 * t2, t1 + t2, 1.0], delay: f.delay });
        let spec = ClosedLoopSpec {
            plant: model.with_submodel(i, j, second_order).expect("a valid plant"),
            noise: NoiseSpec::white(PAPER_NOISE_SIGMA.iter().map(|s| s * noise_scale).collect()),
            seed,
            ..ClosedLoopSpec::default()
        };
        let data = run_closed_loop(&spec).expect("a valid run").dataset;
        let analysis = analyze(&data, &model, &AnalysisSettings::default()).expect("the analysis runs");
        assert!(analysis.localisation.load_steps.is_empty(), "seed {seed}: {:?}", analysis.localisation.load_steps);
        assert_eq!(analysis.flagged, [(i, j)], "seed {seed}");
        let unaffected = &analysis.improvement.outputs[1 - i];
        assert!(unaffected.reduction_pct > -5.0, "seed {seed}: {unaffected:?}");
    }
}
