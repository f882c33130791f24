//! Hidden-effect study of diagnosis: random mismatches (gain, time constant, dead time, and
//! second-order plants behind the first-order model; one or two at once) hidden in simulated
//! closed loops. Given only the data and the nominal model, the analysis must flag exactly the
//! hidden set, name each hidden cause, estimate its size, and extend the model so that it
//! explains held-out data.
//!
//! The master seed comes from `MPMSCOPE_STUDY_SEED` (printed, so that a failure can be
//! replayed). Localisation is scored over every draw, cause and size over every hidden effect
//! (one the analysis did not locate counts as wrong), and every rate printed is asserted.

mod common;

use common::hidden::{Draw, Kinds, RateChecks, draw_set_seed, draws, master_seed, pct, size_is_right};
use mpmscope::analysis::{AnalysisSettings, analyze};
use mpmscope::plant::wood_berry;
use rayon::prelude::*;

const DEFAULT_MASTER_SEED: u64 = 4_2026;

// The localisation's design fails a draw at about the family-wise α of 1 % (see
// tests/hidden_detection.rs); a second-order plant behind the first-order model sometimes also
// flags the other submodel of its row. The limits take the rates measured over thirty master
// seeds (42026, 1–5, 7, 11, 31, 99, 100–119), each at the upper end of its 95 % interval:
// exact localisation 20 of 2400 singles and 6 of 960 doubles wrong; none of 4320 effects with
// the wrong cause, size or frequency-domain reading; none of 3991 affected outputs reduced by
// less than 80 % on held-out data; none of 2729 unaffected outputs made worse.
const SINGLE_FAILURE_RATE: f64 = 0.013;
const DOUBLE_FAILURE_RATE: f64 = 0.014;
const CAUSE_FAILURE_RATE: f64 = 0.00086;
const SIZE_FAILURE_RATE: f64 = 0.00086;
const PMR_FAILURE_RATE: f64 = 0.00086;
const SMALL_REDUCTION_RATE: f64 = 0.00093;
const UNAFFECTED_WORSE_RATE: f64 = 0.0014;

/// What the analysis of one draw got right.
#[derive(Default)]
struct Score {
    n_hidden: usize,
    exact: bool,
    cause_right: usize,
    size_right: usize,
    /// The plant-model ratio in frequency names the hidden cause first.
    pmr_agrees: usize,
    /// Outputs a hidden effect reaches, and those of them whose held-out residual variance the
    /// extended model reduces by less than 80 %.
    affected: usize,
    affected_small_reduction: usize,
    unaffected: usize,
    unaffected_worse: usize,
    /// Each hidden effect's cause, and whether it was located, its cause named first and its
    /// size right: the rates by kind are printed.
    effects: Vec<(&'static str, [bool; 3])>,
}

fn score(draw: &Draw) -> Score {
    let (model, data) = draw.simulate();
    let analysis = analyze(&data, &model, &AnalysisSettings::default()).expect("simulated data analyse");
    let mut flagged = analysis.flagged.clone();
    flagged.sort();
    let mut s = Score { n_hidden: draw.hidden.len(), exact: flagged == draw.locations(), ..Score::default() };
    if !s.exact {
        println!("localisation: hidden {:?} flagged {flagged:?} (seed {})", draw.hidden, draw.seed);
    }
    for ((i, j), hidden) in &draw.hidden {
        let Some(finding) = analysis.findings.iter().find(|f| (f.output, f.input) == (*i, *j)) else {
            println!("not located: {hidden:?} at G{}{} (seed {})", i + 1, j + 1, draw.seed);
            s.effects.push((hidden.cause(), [false; 3]));
            continue;
        };
        let (cause_before, size_before) = (s.cause_right, s.size_right);
        let pmr = finding.pmr.as_ref().expect("every finding has its frequency-domain reading");
        s.pmr_agrees += usize::from(pmr.causes.first().map(|c| c.as_str()) == Some(hidden.cause()));
        if finding.causes.first().map(|c| c.as_str()) == Some(hidden.cause()) {
            s.cause_right += 1;
        } else {
            println!(
                "cause: hidden {hidden:?} at G{}{}, named {:?} (seed {})",
                i + 1,
                j + 1,
                finding.causes,
                draw.seed
            );
        }
        if size_is_right(hidden, model.submodel(*i, *j), &finding.estimate) {
            s.size_right += 1;
        } else {
            println!("size: hidden {hidden:?}, estimate {:?} (seed {})", finding.estimate, draw.seed);
        }
        s.effects.push((hidden.cause(), [true, s.cause_right > cause_before, s.size_right > size_before]));
    }
    let affected: Vec<usize> = draw.hidden.iter().map(|((i, _), _)| *i).collect();
    for out in &analysis.improvement.outputs {
        let i = out.output - 1;
        if affected.contains(&i) {
            s.affected += 1;
            if out.reduction_pct < 80.0 {
                s.affected_small_reduction += 1;
                println!(
                    "small reduction on output {}: {out:?}; hidden {:?} (seed {})",
                    out.output, draw.hidden, draw.seed
                );
            }
        } else {
            s.unaffected += 1;
            // "Worse by more than noise": the held-out mean square may not grow by more than
            // a tenth of the noise variance that the paper's σ (× scale) puts there.
            let sigma = mpmscope::sim::PAPER_NOISE_SIGMA[i] * draw.noise_scale;
            if out.residual_variance_after > out.residual_variance_before + 0.1 * sigma * sigma {
                s.unaffected_worse += 1;
                println!("unaffected output {} worse: {out:?} (seed {})", out.output, draw.seed);
            }
        }
    }
    s
}

#[test]
fn diagnosis_names_the_hidden_cause_estimates_its_size_and_the_extension_explains_held_out_data() {
    let master = master_seed(DEFAULT_MASTER_SEED);
    println!("diagnosis study, master seed {master} (MPMSCOPE_STUDY_SEED)");
    let mut all = Vec::new();
    for noise_scale in [1.0, 10.0] {
        for (n_hidden, count) in [(1, 40), (2, 16)] {
            let seed = draw_set_seed(master, 100 * n_hidden as u64 + noise_scale as u64);
            all.extend(draws(seed, count, n_hidden, noise_scale, Kinds::WithDynamics));
        }
    }
    let scores: Vec<Score> = all.par_iter().map(score).collect();
    let count = |f: &dyn Fn(&Score) -> usize| scores.iter().map(f).sum::<usize>();
    let singles = count(&|s| usize::from(s.n_hidden == 1));
    let doubles = count(&|s| usize::from(s.n_hidden == 2));
    let effects = count(&|s| s.n_hidden);
    let affected = count(&|s| s.affected);
    let unaffected = count(&|s| s.unaffected);

    // Every limit fails by chance on at most one master seed in a thousand when the analysis
    // fails at the rate given; the seven together on at most one in 140.
    let mut checks = RateChecks::default();
    let inexact = |n_hidden| count(&|s| usize::from(s.n_hidden == n_hidden && !s.exact));
    checks.at_most("exact single", inexact(1), singles, SINGLE_FAILURE_RATE);
    checks.at_most("exact double", inexact(2), doubles, DOUBLE_FAILURE_RATE);
    checks.at_most("cause named first", effects - count(&|s| s.cause_right), effects, CAUSE_FAILURE_RATE);
    checks.at_most("size right", effects - count(&|s| s.size_right), effects, SIZE_FAILURE_RATE);
    checks.at_most(
        "plant-model ratio names the cause first",
        effects - count(&|s| s.pmr_agrees),
        effects,
        PMR_FAILURE_RATE,
    );
    checks.at_most(
        "affected outputs reduced by 80 % or more",
        count(&|s| s.affected_small_reduction),
        affected,
        SMALL_REDUCTION_RATE,
    );
    checks.at_most(
        "unaffected outputs not made worse",
        count(&|s| s.unaffected_worse),
        unaffected,
        UNAFFECTED_WORSE_RATE,
    );
    for kind in ["gain", "time_constant", "delay", "dynamics"] {
        let of_kind: Vec<[bool; 3]> =
            scores.iter().flat_map(|s| &s.effects).filter(|(cause, _)| *cause == kind).map(|(_, r)| *r).collect();
        let rate = |k: usize| pct(of_kind.iter().filter(|r| r[k]).count(), of_kind.len());
        println!(
            "  {kind:<14} {:>3} effects: located {:5.1} %, cause named first {:5.1} %, size right {:5.1} %",
            of_kind.len(),
            rate(0),
            rate(1),
            rate(2)
        );
    }
    checks.assert_all();
}

#[test]
fn simulated_paper_case_names_g11_gain_within_five_percent() {
    let spec = mpmscope::sim::ClosedLoopSpec {
        mismatches: vec![mpmscope::sim::Mismatch {
            output: 0,
            input: 0,
            perturbation: mpmscope::plant::Perturbation { gain_factor: 1.0 / 1.3, ..Default::default() },
        }],
        ..mpmscope::sim::ClosedLoopSpec::default()
    };
    let data = mpmscope::sim::run_closed_loop(&spec).unwrap().dataset;
    let analysis = analyze(&data, &wood_berry(), &AnalysisSettings::default()).unwrap();
    assert_eq!(analysis.findings.len(), 1);
    let finding = &analysis.findings[0];
    assert_eq!((finding.output, finding.input), (0, 0));
    assert_eq!(finding.causes[0].as_str(), "gain");
    let gain = finding.estimate.steady_state_gain();
    assert!((gain / (12.8 / 1.3) - 1.0).abs() < 0.05, "gain {gain}");
}

/// A draw of the detection study (master seed 8128) whose loop diverges: G22's gain is 0.41 of
/// the model's, G21's time constant 1.76 times, and output 2 runs to −1.7·10⁴. The load-step
/// search took most of the record's first half for transients, which left the held-out check
/// too few samples there to estimate row 2 on, and the whole analysis failed ("14 samples are
/// needed to fit output 2, got 0"). It stands now, names G22's gain, and claims for output 2
/// only what the held-out samples measured.
#[test]
fn a_diverging_loop_whose_leading_samples_cannot_estimate_a_row_is_still_analysed() {
    use common::hidden::Hidden;
    let draw = Draw {
        hidden: vec![((1, 0), Hidden::TimeConstant(1.7639791783296466)), ((1, 1), Hidden::Gain(0.40910582193855105))],
        noise_scale: 1.0,
        seed: 657683,
    };
    let (model, data) = draw.simulate();
    let analysis = analyze(&data, &model, &AnalysisSettings::default()).expect("the diverging record analyses");
    let g22 = analysis.findings.iter().find(|f| (f.output, f.input) == (1, 1)).expect("G22 is flagged");
    assert_eq!(g22.causes[0].as_str(), "gain");
    let gain = g22.estimate.steady_state_gain() / model.submodel(1, 1).steady_state_gain();
    assert!((gain / 0.40910582193855105 - 1.0).abs() < 0.05, "gain factor {gain}");
    let output = &analysis.improvement.outputs[1];
    if analysis.improvement.unestimated.contains(&1) {
        let after =
            [output.residual_variance_after, output.reduction_pct, output.ppe_after, output.model_error_variance];
        assert!(after.iter().all(|v| v.is_nan()), "{output:?}");
        assert!(output.residual_variance_before.is_finite(), "{output:?}");
    } else {
        assert!(output.reduction_pct >= 80.0, "{output:?}");
    }
}
