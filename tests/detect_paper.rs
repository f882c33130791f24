//! The paper's partial-correlation method on the reference closed-loop data sets (computed by
//! the Python reference, not by mpmscope), on simulated loops of other sizes, and its
//! properties.

mod common;

use common::hidden::{RateChecks, master_seed};
use mpmscope::data::{CsvLimits, Dataset, read_csv};
use mpmscope::detect::{
    CorrelationStatus, DecorrelationFamily, DetectError, PaperLimits, PaperReport, PaperSettings, baseline_limits,
    model_predictions, model_residuals, paper_method, paper_method_on_residuals, paper_method_predicted,
};
use mpmscope::ident::SelectionStatus;
use mpmscope::plant::{Perturbation, Submodel, TfMatrix, ogunnaike_ray, wood_berry};
use mpmscope::signal::{NoiseSpec, Signals};
use mpmscope::sim::{ClosedLoopSpec, Mismatch, run_closed_loop};
use proptest::prelude::*;
use serde_json::Value;

const PAPER_CASE: &str = "paper_case_g11_gain";
const BASELINE: &str = "baseline_no_mismatch";

fn fixture(name: &str) -> Dataset {
    let path = format!("{}/tests/fixtures/{name}.csv", env!("CARGO_MANIFEST_DIR"));
    let bytes = std::fs::read(&path).expect("fixture is committed");
    read_csv(&bytes, None, &CsvLimits::default()).expect("fixture is valid CSV")
}

/// The reference analysis of `name` with `structure` ("arx" or "fir").
fn reference(name: &str, structure: &str) -> Value {
    let path = format!("{}/tests/fixtures/{name}.reference.json", env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(&path).expect("reference is committed");
    let json: Value = serde_json::from_str(&text).expect("reference is valid JSON");
    json["analysis"][structure].clone()
}

fn analyse(name: &str, settings: &PaperSettings) -> PaperReport {
    paper_method(&fixture(name), &wood_berry(), settings).expect("the fixture analyses")
}

fn submodel_names(flagged: &[(usize, usize)]) -> Vec<String> {
    flagged.iter().map(|(i, j)| format!("G{}{}", i + 1, j + 1)).collect()
}

fn matrix<T>(value: &Value, f: impl Fn(&Value) -> T) -> Vec<Vec<T>> {
    value
        .as_array()
        .expect("a matrix")
        .iter()
        .map(|row| row.as_array().expect("a row").iter().map(&f).collect())
        .collect()
}

/// Checks the report against the reference: max |corr| (rounded to 6 decimals there), its
/// lags, the flagged set and every chosen `[na nb nk]`.
fn assert_reproduces_reference(report: &PaperReport, reference: &Value) {
    let want_max = matrix(&reference["max_abs_corr"], |v| v.as_f64().expect("a number"));
    let want_lag = matrix(&reference["lag_of_max"], |v| v.as_i64().expect("a lag"));
    for (i, row) in report.max_abs_corr().iter().enumerate() {
        for (j, got) in row.iter().enumerate() {
            let want = want_max[i][j];
            assert!((got - want).abs() < 2e-6, "G{}{}: {got} vs {want}", i + 1, j + 1);
            assert_eq!(i64::from(report.lag_of_max()[i][j]), want_lag[i][j]);
        }
    }
    let want_flagged: Vec<String> = reference["flagged_submodels"]
        .as_array()
        .expect("a list")
        .iter()
        .map(|v| v.as_str().expect("a name").to_string())
        .collect();
    assert_eq!(submodel_names(&report.flagged), want_flagged);
    let limit = reference["limit"].as_f64().expect("a number");
    assert!(report.limits().iter().flatten().all(|l| (l - limit).abs() < 1e-15));
    let chosen = reference["chosen_orders"].as_object().expect("a map");
    assert_eq!(report.models.len(), chosen.len());
    for (name, orders) in chosen {
        let model = report.model(name).unwrap_or_else(|| panic!("no model {name}"));
        let got = model.chosen_orders();
        let want: Vec<usize> =
            orders.as_array().expect("[na nb nk]").iter().map(|v| v.as_u64().expect("an order") as usize).collect();
        assert_eq!(got.na, want[0], "{name}");
        assert!(got.nb.iter().all(|&nb| nb == want[1]), "{name}: {got}");
        assert!(got.nk.iter().all(|&nk| nk == want[2]), "{name}: {got}");
    }
}

#[test]
fn arx_analysis_of_the_paper_case_reproduces_the_reference_correlations_lags_and_orders() {
    let report = analyse(PAPER_CASE, &PaperSettings::arx());
    assert_reproduces_reference(&report, &reference(PAPER_CASE, "arx"));
}

#[test]
fn arx_analysis_of_the_baseline_reproduces_the_reference_and_flags_nothing() {
    let report = analyse(BASELINE, &PaperSettings::arx());
    assert!(report.flagged.is_empty(), "{:?}", report.max_abs_corr());
    assert_reproduces_reference(&report, &reference(BASELINE, "arx"));
}

#[test]
fn fir_analyses_of_both_data_sets_reproduce_the_reference_correlations_lags_and_orders() {
    // Step (a) is exactly rank deficient on these data (r1 is constant on the identification
    // half): this holds only with the minimum-norm split the reference (numpy) takes.
    for name in [PAPER_CASE, BASELINE] {
        let report = analyse(name, &PaperSettings::fir());
        assert_reproduces_reference(&report, &reference(name, "fir"));
    }
}

#[test]
fn the_method_given_the_models_prediction_reports_what_it_reports_on_its_own_and_refuses_a_wrong_one() {
    let (data, model) = (fixture(PAPER_CASE), wood_berry());
    let ym = model_predictions(&data, &model);
    for settings in [PaperSettings::arx(), PaperSettings::fir()] {
        let given = paper_method_predicted(&data, &model, &ym, &settings).expect("the fixture analyses");
        assert_eq!(given, analyse(PAPER_CASE, &settings));
    }
    let short = model_predictions(&data.slice(0..data.n_samples() - 1), &model);
    let refused = paper_method_predicted(&data, &model, &short, &PaperSettings::arx()).expect_err("one sample short");
    assert!(matches!(refused, DetectError::Setting { field: "ym", .. }), "{refused:?}");
}

#[test]
fn the_method_given_the_residuals_reports_what_it_reports_on_its_own_and_refuses_short_ones() {
    let (data, model) = (fixture(PAPER_CASE), wood_berry());
    let residuals = model_residuals(&data, &model_predictions(&data, &model));
    for settings in [PaperSettings::arx(), PaperSettings::fir()] {
        let given = paper_method_on_residuals(&data, &model, &residuals, &settings).expect("the fixture analyses");
        assert_eq!(given, analyse(PAPER_CASE, &settings));
    }
    let mut short = residuals.clone();
    short[1].pop();
    let refused =
        paper_method_on_residuals(&data, &model, &short, &PaperSettings::arx()).expect_err("one sample short");
    assert!(matches!(refused, DetectError::Setting { field: "residuals", .. }), "{refused:?}");
    let refused =
        paper_method_on_residuals(&data, &model, &residuals[..1], &PaperSettings::arx()).expect_err("one output short");
    assert!(matches!(refused, DetectError::Setting { field: "residuals", .. }), "{refused:?}");
}

#[test]
fn arx_and_fir_both_flag_g11_on_the_paper_case_far_above_the_limit() {
    for settings in [PaperSettings::arx(), PaperSettings::fir()] {
        let report = analyse(PAPER_CASE, &settings);
        let g11 = &report.submodels[0][0];
        assert!(g11.flagged, "{:?}: {:?}", settings.family, report.flagged);
        // The paper's limit, 3/√2000.
        assert!((g11.limit - 0.0671).abs() < 1e-4);
        assert!(g11.max_abs > 5.0 * g11.limit, "{:?}: {}", settings.family, g11.max_abs);
        // The mismatch is in row 1: row 2 carries no more than the disturbance.
        assert!(!report.flagged.iter().any(|&(i, _)| i == 1), "{:?}", report.flagged);
        let largest = report.max_abs_corr().into_iter().flatten().fold(0.0, f64::max);
        assert_eq!(g11.max_abs, largest);
    }
}

#[test]
fn fir_analysis_of_the_baseline_flags_nothing() {
    let report = analyse(BASELINE, &PaperSettings::fir());
    assert!(report.flagged.is_empty(), "{:?}", report.max_abs_corr());
}

#[test]
fn every_decorrelation_model_keeps_its_full_sweep_table_and_a_stable_chosen_model() {
    let names = ["u1_r", "u2_r", "eps_u1", "eps_u2", "eps_e1|u1", "eps_e1|u2", "eps_e2|u1", "eps_e2|u2"];
    for name in [PAPER_CASE, BASELINE] {
        for settings in [PaperSettings::arx(), PaperSettings::fir()] {
            let report = analyse(name, &settings);
            let range = match settings.family {
                DecorrelationFamily::Arx => settings.arx_orders.clone(),
                DecorrelationFamily::Fir => settings.fir_orders.clone(),
            };
            let got: Vec<&str> = report.models.iter().map(|m| m.name.as_str()).collect();
            assert_eq!(got, names);
            for model in &report.models {
                let tried: Vec<usize> = model.sweep.rows.iter().map(|r| r.orders.nb[0]).collect();
                assert_eq!(tried, range.clone().collect::<Vec<_>>(), "{}", model.name);
                for row in &model.sweep.rows {
                    let na = if settings.family == DecorrelationFamily::Arx { row.orders.nb[0] } else { 0 };
                    assert_eq!(row.orders.na, na, "{}", model.name);
                    assert!(row.ppe_one_step.is_finite() && row.ppe_simulation.is_finite());
                }
                assert_eq!(model.sweep.selection, SelectionStatus::BestValid);
                assert!(model.chosen_row().stable && model.chosen_model().is_stable());
                let best = model
                    .sweep
                    .rows
                    .iter()
                    .filter(|r| r.stable)
                    .map(|r| r.ppe_simulation)
                    .fold(f64::INFINITY, f64::min);
                assert_eq!(model.chosen_row().ppe_simulation, best, "{}", model.name);
                assert_eq!(model.chosen_model().orders(), model.chosen_orders());
            }
        }
    }
}

#[test]
fn the_correlation_matrix_and_the_flags_follow_the_correlation_functions() {
    for settings in [PaperSettings::arx(), PaperSettings::fir()] {
        let report = analyse(PAPER_CASE, &settings);
        for s in report.submodels.iter().flatten() {
            let lags: Vec<i32> = (-20..=20).collect();
            assert_eq!(s.correlation.lags, lags);
            let (at, peak) = s
                .correlation
                .lags
                .iter()
                .zip(&s.correlation.values)
                .max_by(|a, b| a.1.abs().total_cmp(&b.1.abs()))
                .expect("41 lags");
            assert_eq!((s.max_abs, s.lag_of_max), (peak.abs(), *at));
            assert_eq!(s.flagged, s.max_abs > s.limit);
            assert_eq!(s.status, CorrelationStatus::Computed);
        }
        let flagged: Vec<(usize, usize)> =
            report.submodels.iter().flatten().filter(|s| s.flagged).map(|s| (s.output, s.input)).collect();
        assert_eq!(report.flagged, flagged);
    }
}

#[test]
fn limits_from_the_no_mismatch_baseline_keep_g11_flagged_and_the_baseline_clean() {
    for settings in [PaperSettings::arx(), PaperSettings::fir()] {
        let baseline = analyse(BASELINE, &settings);
        let limits = baseline_limits(&baseline, 2000);
        for l in limits.iter().flatten() {
            // A baseline of white-like correlations gives about the white band.
            assert!(*l > 0.02 && *l < 0.2, "{limits:?}");
        }
        let with_baseline = PaperSettings { limits: PaperLimits::Baseline(limits.clone()), ..settings.clone() };
        let report = analyse(PAPER_CASE, &with_baseline);
        assert_eq!(report.limits(), limits);
        assert!(report.flagged.contains(&(0, 0)), "{:?}", report.flagged);
        assert!(analyse(BASELINE, &with_baseline).flagged.is_empty());
    }
}

#[test]
fn a_dataset_without_ym_is_analysed_with_the_models_own_predictions() {
    let mut data = fixture(PAPER_CASE);
    let given = paper_method(&data, &wood_berry(), &PaperSettings::arx()).expect("analyses");
    data.ym = None;
    let computed = paper_method(&data, &wood_berry(), &PaperSettings::arx()).expect("analyses");
    assert_eq!(computed.flagged, given.flagged);
    for (a, b) in computed.max_abs_corr().iter().flatten().zip(given.max_abs_corr().iter().flatten()) {
        assert!((a - b).abs() < 1e-6, "{a} vs {b}");
    }
}

#[test]
fn two_identical_inputs_cannot_be_told_apart_and_are_reported_untested() {
    let mut data = fixture(PAPER_CASE);
    let u1 = data.u.channel(0).to_vec();
    data.u = Signals::from_channels(vec![u1.clone(), u1]).expect("equal lengths");
    for settings in [PaperSettings::arx(), PaperSettings::fir()] {
        let report = paper_method(&data, &wood_berry(), &settings).expect("analyses");
        // Each input's setpoint-driven part is explained exactly by the other's: nothing is
        // left to correlate, so the method can neither clear nor flag either column.
        for s in report.submodels.iter().flatten() {
            assert_eq!(s.status, CorrelationStatus::InputNotExcited, "{:?}", settings.family);
            assert!(!s.flagged);
        }
        assert!(report.model("eps_e1|u1").is_none());
    }
}

fn simulate(model: &TfMatrix, mismatch: Option<Mismatch>, noise: bool, seed: u64) -> Dataset {
    let mut spec = ClosedLoopSpec::for_model(model.clone());
    spec.mismatches = mismatch.into_iter().collect();
    if !noise {
        spec.noise = NoiseSpec::none(model.n_outputs());
    }
    spec.seed = seed;
    run_closed_loop(&spec).expect("the experiment runs").dataset
}

fn gain_mismatch(output: usize, input: usize, gain_factor: f64) -> Mismatch {
    Mismatch { output, input, perturbation: Perturbation { gain_factor, ..Perturbation::default() } }
}

// The paper's method on the 3×3 with G22's gain 40 % below the model's, measured over 200 seeds:
// G22 went unflagged in 7 (in 6 of them one input's setpoint-driven part was explained by the
// others': three setpoints with four PRBS holds per half can come out nearly dependent), a row
// without mismatch was flagged in 29. The limits take the upper ends of the 95 % intervals of
// those rates, 7 % and 20 %.
const THREE_BY_THREE_MISS_RATE: f64 = 0.07;
const THREE_BY_THREE_OTHER_ROW_RATE: f64 = 0.20;

#[test]
fn a_three_by_three_loop_gets_every_decorrelation_model_and_its_mismatched_row_flagged() {
    let model = ogunnaike_ray();
    let master = master_seed(1);
    println!("master seed {master} (MPMSCOPE_STUDY_SEED)");
    let runs = 100;
    let (mut missed, mut other_row_flagged) = (0, 0);
    for seed in (0..runs).map(|k| master.wrapping_add(k as u64)) {
        let data = simulate(&model, Some(gain_mismatch(1, 1, 0.6)), true, seed);
        let report = paper_method(&data, &model, &PaperSettings::arx()).expect("analyses");
        // On every seed: 3 setpoint models and 3 input decorrelations, and 3 residual
        // decorrelations for each input the setpoints excite apart from the others.
        let excited: Vec<usize> =
            (0..3).filter(|&j| report.submodels[1][j].status == CorrelationStatus::Computed).collect();
        assert_eq!(report.models.len(), 6 + 3 * excited.len(), "seed {seed}");
        for j in 1..=3 {
            assert_eq!(report.model(&format!("u{j}_r")).expect("present").regressors, ["r1", "r2", "r3"]);
            assert!(report.model(&format!("eps_u{j}")).is_some());
            let others: Vec<String> = (1..=3).filter(|&k| k != j).map(|k| format!("u{k}_r")).collect();
            for i in 1..=3 {
                let residual = report.model(&format!("eps_e{i}|u{j}"));
                if excited.contains(&(j - 1)) {
                    assert_eq!(residual.expect("an excited input's residual model").regressors, others);
                } else {
                    assert!(residual.is_none(), "seed {seed}: G{i}{j} has no input to correlate with");
                    assert_eq!(report.submodels[i - 1][j - 1].status, CorrelationStatus::InputNotExcited);
                }
            }
        }
        assert_eq!(report.max_abs_corr().len(), 3);
        assert!(report.max_abs_corr().iter().all(|row| row.len() == 3));
        missed += usize::from(!report.flagged.contains(&(1, 1)));
        other_row_flagged += usize::from(report.flagged.iter().any(|&(i, _)| i != 1));
    }
    // Each limit fails by chance on one master seed in a thousand at the rate given.
    let mut checks = RateChecks::default();
    checks.at_most("G22 flagged", missed, runs, THREE_BY_THREE_MISS_RATE);
    checks.at_most("rows 1 and 3 clear", other_row_flagged, runs, THREE_BY_THREE_OTHER_ROW_RATE);
    checks.assert_all();
}

#[test]
fn a_single_input_loop_needs_only_its_setpoint_model() {
    let model = TfMatrix::new(1.0, vec![vec![Submodel::fopdt(2.0, 10.0, 2.0)]], vec![], vec![]).expect("a valid model");
    let data = simulate(&model, Some(gain_mismatch(0, 0, 0.7)), true, 1);
    for settings in [PaperSettings::arx(), PaperSettings::fir()] {
        let report = paper_method(&data, &model, &settings).expect("analyses");
        let names: Vec<&str> = report.models.iter().map(|m| m.name.as_str()).collect();
        assert_eq!(names, ["u1_r"]);
        assert_eq!(report.flagged, vec![(0, 0)]);
    }
}

#[test]
fn invalid_settings_and_shapes_are_refused_naming_the_field() {
    let data = fixture(BASELINE);
    let field = |settings: PaperSettings| paper_method(&data, &wood_berry(), &settings).expect_err("invalid").field();
    let arx = PaperSettings::arx;
    assert_eq!(field(PaperSettings { id_fraction: 1.0, ..arx() }), "id_fraction");
    assert_eq!(field(PaperSettings { id_fraction: f64::NAN, ..arx() }), "id_fraction");
    assert_eq!(field(PaperSettings { max_lag: 2000, ..arx() }), "max_lag");
    assert_eq!(field(PaperSettings { arx_orders: 0..=3, ..arx() }), "arx_orders");
    assert_eq!(field(PaperSettings { fir_orders: 1..=900, ..PaperSettings::fir() }), "fir_orders");
    assert_eq!(field(PaperSettings { limits: PaperLimits::Baseline(vec![vec![0.1; 2]]), ..arx() }), "limits");
    assert_eq!(field(PaperSettings { limits: PaperLimits::Baseline(vec![vec![0.1, -1.0]; 2]), ..arx() }), "limits");
    let wrong_model = paper_method(&data, &ogunnaike_ray(), &arx()).expect_err("3×3 model, 2×2 data");
    assert_eq!(wrong_model.field(), "inputs");
    let mut flat = data.clone();
    flat.u = Signals::from_channels(vec![data.u.channel(0).to_vec(), vec![0.5; 2000]]).expect("equal lengths");
    assert_eq!(paper_method(&flat, &wood_berry(), &arx()).expect_err("constant u2").field(), "u");
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(8))]

    /// Without noise the residual of an output is exactly the effect of its mismatched
    /// submodels, so a row without mismatch has nothing to correlate and is never flagged.
    #[test]
    fn noise_free_rows_without_mismatch_have_a_zero_residual_and_are_never_flagged(
        seed in 1u64..1_000_000,
        at in proptest::option::of((0usize..2, 0usize..2)),
        factor in prop_oneof![0.4..0.8, 1.2..1.6],
    ) {
        let mismatch = at.map(|(i, j)| gain_mismatch(i, j, factor));
        let data = simulate(&wood_berry(), mismatch, false, seed);
        for settings in [PaperSettings::arx(), PaperSettings::fir()] {
            let report = paper_method(&data, &wood_berry(), &settings).expect("analyses");
            for s in report.submodels.iter().flatten() {
                if at.is_some_and(|(i, _)| i == s.output) {
                    continue;
                }
                prop_assert_eq!(s.status, CorrelationStatus::ZeroResidual);
                prop_assert!(!s.flagged && s.max_abs == 0.0);
                let name = format!("eps_e{}|u{}", s.output + 1, s.input + 1);
                prop_assert!(report.model(&name).is_none());
            }
        }
    }

    /// A change of units of every signal (by a power of two, so exactly representable) leaves
    /// the analysis unchanged: nothing in it depends on the signals' absolute size.
    #[test]
    fn a_change_of_units_leaves_the_analysis_unchanged(exponent in -40i32..40) {
        let data = fixture(PAPER_CASE);
        let c = 2f64.powi(exponent);
        let scale = |s: &Signals| {
            Signals::from_channels(
                s.channels().iter().map(|ch| ch.iter().map(|v| v * c).collect()).collect(),
            )
            .expect("same shape")
        };
        let scaled = Dataset {
            r: scale(&data.r),
            u: scale(&data.u),
            y: scale(&data.y),
            ym: data.ym.as_ref().map(scale),
            ..data.clone()
        };
        let settings = PaperSettings::arx();
        let base = paper_method(&data, &wood_berry(), &settings).expect("analyses");
        let other = paper_method(&scaled, &wood_berry(), &settings).expect("analyses");
        prop_assert_eq!(&other.flagged, &base.flagged);
        for (a, b) in other.max_abs_corr().iter().flatten().zip(base.max_abs_corr().iter().flatten()) {
            prop_assert!((a - b).abs() < 1e-12, "{} vs {}", a, b);
        }
        for (a, b) in other.models.iter().zip(&base.models) {
            prop_assert_eq!(a.chosen_orders(), b.chosen_orders());
        }
    }
}
