//! Hidden-effect study of diagnosis: random mismatches (gain, time constant, dead time, and
//! second-order plants behind the first-order model; one or two at once) hidden in simulated
//! closed loops. Given only the data and the nominal model, the analysis must name the hidden
//! cause, estimate its size, and extend the model so that it explains held-out data.

mod common;

use common::hidden::{Kinds, draws, pct, size_is_right};
use mpmscope::diagnose::{AnalysisSettings, analyze};
use mpmscope::plant::wood_berry;

const MASTER_SEED: u64 = 4_2026;

#[derive(Default)]
struct Tally {
    located: usize,
    cause_first: usize,
    pmr_agrees: usize,
    size_right: usize,
    reductions: Vec<f64>,
    unaffected_worse: usize,
    unaffected: usize,
}

fn study(n_hidden: usize, count: usize, noise_scale: f64, tally: &mut Tally) {
    let seed = MASTER_SEED + 100 * n_hidden as u64 + noise_scale as u64;
    for draw in draws(seed, count, n_hidden, noise_scale, Kinds::WithDynamics) {
        let (model, data) = draw.simulate();
        let analysis = analyze(&data, &model, &AnalysisSettings::default()).expect("simulated data analyse");
        let affected: Vec<usize> = draw.hidden.iter().map(|((i, _), _)| *i).collect();
        for ((i, j), hidden) in &draw.hidden {
            let Some(finding) = analysis.findings.iter().find(|f| (f.output, f.input) == (*i, *j)) else {
                println!("not located: {hidden:?} at G{}{} (seed {})", i + 1, j + 1, draw.seed);
                continue;
            };
            tally.located += 1;
            let pmr = finding.pmr.as_ref().expect("every finding has its frequency-domain reading");
            if pmr.causes.first().map(|c| c.as_str()) == Some(hidden.cause()) {
                tally.pmr_agrees += 1;
            }
            if finding.causes.first().map(|c| c.as_str()) == Some(hidden.cause()) {
                tally.cause_first += 1;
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
                tally.size_right += 1;
            } else {
                println!("size: hidden {hidden:?}, estimate {:?} (seed {})", finding.estimate, draw.seed);
            }
        }
        for out in &analysis.improvement.outputs {
            let i = out.output - 1;
            if affected.contains(&i) {
                if out.reduction_pct < 80.0 {
                    println!(
                        "small reduction on output {}: {out:?}; hidden {:?} (seed {})",
                        out.output, draw.hidden, draw.seed
                    );
                }
                tally.reductions.push(out.reduction_pct);
            } else {
                tally.unaffected += 1;
                // "Worse by more than noise": the held-out mean square may not grow by more than
                // a few percent of the noise variance that the paper's σ (× scale) puts there.
                let sigma = mpmscope::sim::PAPER_NOISE_SIGMA[i] * noise_scale;
                if out.residual_variance_after > out.residual_variance_before + 0.1 * sigma * sigma {
                    tally.unaffected_worse += 1;
                    println!("unaffected output {} worse: {out:?} (seed {})", out.output, draw.seed);
                }
            }
        }
    }
}

#[test]
fn diagnosis_names_the_hidden_cause_estimates_its_size_and_the_extension_explains_held_out_data() {
    let mut tally = Tally::default();
    for noise_scale in [1.0, 10.0] {
        study(1, 40, noise_scale, &mut tally);
        study(2, 16, noise_scale, &mut tally);
    }
    let mean_reduction = tally.reductions.iter().sum::<f64>() / tally.reductions.len() as f64;
    println!(
        "diagnosis study (master seed {MASTER_SEED}): located {}, cause first {:.0} %, size right {:.0} %, \
         plant-model ratio names it first {:.0} %, mean held-out reduction of affected outputs \
         {mean_reduction:.1} %, unaffected outputs made worse {}/{}",
        tally.located,
        pct(tally.cause_first, tally.located),
        pct(tally.size_right, tally.located),
        pct(tally.pmr_agrees, tally.located),
        tally.unaffected_worse,
        tally.unaffected,
    );
    assert!(tally.located > 0);
    assert!(pct(tally.cause_first, tally.located) >= 90.0);
    assert!(pct(tally.size_right, tally.located) >= 90.0);
    assert!(mean_reduction >= 80.0);
    assert_eq!(tally.unaffected_worse, 0);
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
