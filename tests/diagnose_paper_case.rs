//! Diagnosis on the reference data of the paper's case (the model's G11 gain 30 % too high).

mod common;

use common::fixture;
use mpmscope::analysis::{AnalysisSettings, analyze};
use mpmscope::diagnose::Cause;
use mpmscope::plant::{Submodel, wood_berry};

#[test]
fn paper_case_names_g11_gain_and_the_extended_model_explains_held_out_data() {
    let analysis = analyze(&fixture("paper_case_g11_gain.csv"), &wood_berry(), &AnalysisSettings::default()).unwrap();
    assert_eq!(analysis.findings.len(), 1, "{:#?}", analysis.findings);
    let finding = &analysis.findings[0];
    assert_eq!((finding.output, finding.input), (0, 0));
    assert_eq!(finding.causes.first(), Some(&Cause::Gain), "{finding:#?}");
    let Submodel::Fopdt(estimate) = finding.estimate else { panic!("first-order estimate expected: {finding:#?}") };
    let truth = 12.8 / 1.3;
    assert!((estimate.gain / truth - 1.0).abs() < 0.05, "gain {} vs {truth}", estimate.gain);
    let out1 = &analysis.improvement.outputs[0];
    assert!(out1.reduction_pct > 80.0, "{out1:?}");
    let out2 = &analysis.improvement.outputs[1];
    assert_eq!(out2.residual_variance_before, out2.residual_variance_after, "row 2 is untouched");
}

#[test]
fn baseline_has_no_findings_and_leaves_the_model_as_it_was() {
    let analysis = analyze(&fixture("baseline_no_mismatch.csv"), &wood_berry(), &AnalysisSettings::default()).unwrap();
    assert!(analysis.findings.is_empty());
    assert_eq!(analysis.extended_model, wood_berry());
}

#[test]
fn a_path_the_model_lacks_is_flagged_as_dynamics_and_fitted_into_the_extended_model() {
    let mut data = fixture("paper_case_g11_gain.csv");
    // The model below lacks G12, so its predictions are recomputed from it.
    data.ym = None;
    let model = wood_berry().with_submodel(0, 1, Submodel::Zero).unwrap();
    let analysis = analyze(&data, &model, &AnalysisSettings::default()).unwrap();
    assert_eq!(analysis.flagged, vec![(0, 0), (0, 1)], "{:#?}", analysis.localisation.tests);
    let g12 = analysis.findings.iter().find(|f| (f.output, f.input) == (0, 1)).unwrap();
    assert_eq!(g12.causes, vec![Cause::Dynamics]);
    let Submodel::Fopdt(path) = g12.estimate else { panic!("a first-order path expected: {g12:#?}") };
    assert!((path.gain / -18.9 - 1.0).abs() < 0.01 && (path.tau / 21.0 - 1.0).abs() < 0.02, "{path:?}");
    assert!((path.delay - 3.0).abs() < 0.1, "{path:?}");
    assert!(analysis.improvement.outputs[0].reduction_pct > 99.0);
}

#[test]
fn the_methods_run_side_by_side_give_what_each_gives_alone() {
    use mpmscope::analysis::run_methods;
    use mpmscope::detect::{LocaliseSettings, PaperSettings, localise, paper_method};
    let (data, model, settings) = (fixture("paper_case_g11_gain.csv"), wood_berry(), LocaliseSettings::default());
    let (structured, arx, fir) = run_methods(&data, &model, &settings);
    assert_eq!(structured, localise(&data, &model, &settings));
    assert_eq!(arx, paper_method(&data, &model, &PaperSettings::arx()));
    assert_eq!(fir, paper_method(&data, &model, &PaperSettings::fir()));
    // A failure is each method's own: too few samples for the paper's orders, enough for the
    // structured fit.
    let head = 0..60;
    let short = mpmscope::data::Dataset::new(
        None,
        data.r.slice(head.clone()),
        data.u.slice(head.clone()),
        data.y.slice(head.clone()),
        data.ym.as_ref().map(|ym| ym.slice(head.clone())),
    )
    .expect("a slice of a valid dataset");
    let (structured, arx, fir) = run_methods(&short, &model, &settings);
    assert!(structured.is_ok(), "{structured:?}");
    assert_eq!(arx.expect_err("12 ARX orders need more than 30 identification samples").field(), "arx_orders");
    assert_eq!(fir.expect_err("30 FIR taps need more").field(), "fir_orders");
}
