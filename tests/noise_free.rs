//! Noise-free closed-loop data, where the plant's own parameters are the one answer: the
//! analysis names exactly the submodel that is wrong and gives its parameters back, and the row
//! fit recovers both submodels of a row that are wrong at once (the MPC's inputs move together
//! and the loop may swing, which is where a start search that moves one submodel at a time
//! fails).

mod common;

use common::hidden::{Hidden, Kinds, draw_hidden};
use mpmscope::analysis::{AnalysisSettings, analyze};
use mpmscope::plant::{Perturbation, Submodel, wood_berry};
use mpmscope::reidentify::{RowFitSettings, RowProblem};
use mpmscope::signal::{NoiseSpec, SetpointSpec};
use mpmscope::sim::{ClosedLoopSpec, Mismatch, run_closed_loop};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

/// Two hidden changes in one row of Wood-Berry, the MPC running on the nominal model.
struct Draw {
    row: usize,
    hidden: [Hidden; 2],
    hold: usize,
    n_samples: usize,
    seed: u64,
}

impl Draw {
    fn random(rng: &mut ChaCha8Rng) -> Self {
        Self {
            row: rng.random_range(0..2),
            hidden: [draw_hidden(rng, Kinds::Structural), draw_hidden(rng, Kinds::Structural)],
            hold: rng.random_range(50..=250),
            n_samples: rng.random_range(2000..=8000),
            seed: rng.random_range(1..1_000_000),
        }
    }

    /// The fitted row's error, relative to the output's sum of squares, and its estimates.
    fn fit(&self) -> (f64, Vec<Perturbation>) {
        let model = wood_berry();
        let mut plant = model.clone();
        for (j, hidden) in self.hidden.iter().enumerate() {
            plant = plant.with_submodel(self.row, j, hidden.apply(model.submodel(self.row, j))).expect("valid plant");
        }
        let defaults = ClosedLoopSpec::for_model(model.clone());
        let SetpointSpec::Prbs { levels, .. } = defaults.setpoints.clone() else {
            unreachable!("the default setpoints are a PRBS")
        };
        let spec = ClosedLoopSpec {
            plant,
            noise: NoiseSpec::white(vec![0.0, 0.0]),
            setpoints: SetpointSpec::Prbs { band: 1.0 / self.hold as f64, levels },
            n_samples: self.n_samples,
            seed: self.seed,
            ..defaults
        };
        let run = run_closed_loop(&spec).expect("the draw's loop runs");
        let y = run.dataset.y.channel(self.row);
        let problem = RowProblem::new(&model, self.row, y, &run.dataset.u, 0..y.len());
        let fit = problem.fit(&[], None, &RowFitSettings::default()).expect("the row fits");
        (fit.rss / y.iter().map(|v| v * v).sum::<f64>(), fit.perturbations)
    }
}

#[test]
fn two_wrong_submodels_of_a_row_are_both_recovered_from_noise_free_closed_loop_data() {
    let mut rng = ChaCha8Rng::seed_from_u64(99);
    let draws: Vec<Draw> = (0..80).map(|_| Draw::random(&mut rng)).collect();
    let missed: Vec<String> = draws
        .par_iter()
        .filter_map(|draw| {
            let (relative_rss, estimates) = draw.fit();
            (relative_rss > 1e-8).then(|| {
                format!(
                    "row {} hidden {:?} (hold {}, N {}, seed {}): relative RSS {relative_rss:.1e} at {estimates:?}",
                    draw.row + 1,
                    draw.hidden,
                    draw.hold,
                    draw.n_samples,
                    draw.seed
                )
            })
        })
        .collect();
    assert!(missed.is_empty(), "{} of {} draws missed the plant:\n{}", missed.len(), draws.len(), missed.join("\n"));
}

/// The paper's experiment with no noise, the plant's `Gij` changed by `change`.
fn noise_free_paper_case(output: usize, input: usize, change: Perturbation) -> mpmscope::data::Dataset {
    let model = wood_berry();
    let plant = model
        .with_submodel(output, input, model.submodel(output, input).perturbed(&change).expect("valid change"))
        .expect("valid plant");
    let spec = ClosedLoopSpec {
        plant,
        mismatches: Vec::<Mismatch>::new(),
        noise: NoiseSpec::white(vec![0.0, 0.0]),
        seed: 3,
        ..ClosedLoopSpec::default()
    };
    run_closed_loop(&spec).expect("the paper's experiment runs").dataset
}

#[test]
fn the_analysis_of_noise_free_data_flags_the_changed_submodel_alone_with_its_exact_parameters() {
    // Every right submodel fits these data to round-off, so the tests must not read the
    // differences between two such fits as evidence.
    let model = wood_berry();
    let changes = [
        (0, 0, Perturbation { gain_factor: 0.7692, ..Perturbation::default() }),
        (0, 1, Perturbation { added_delay: 2.0, ..Perturbation::default() }),
        (1, 0, Perturbation { gain_factor: 1.3, ..Perturbation::default() }),
        (1, 1, Perturbation { tau_factor: 1.5, ..Perturbation::default() }),
        (0, 1, Perturbation { tau_factor: 0.6, ..Perturbation::default() }),
    ];
    for (i, j, change) in changes {
        let data = noise_free_paper_case(i, j, change);
        let analysis = analyze(&data, &model, &AnalysisSettings::default()).expect("the data analyse");
        assert_eq!(analysis.flagged, vec![(i, j)], "G{}{} changed by {change:?}", i + 1, j + 1);
        let truth = model.submodel(i, j).perturbed(&change).expect("valid change");
        let (Submodel::Fopdt(found), Submodel::Fopdt(truth)) = (&analysis.findings[0].estimate, &truth) else {
            panic!("a first-order change is estimated first order: {:?}", analysis.findings[0].estimate)
        };
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-6 * b.abs().max(1.0);
        assert!(
            close(found.gain, truth.gain) && close(found.tau, truth.tau) && close(found.delay, truth.delay),
            "G{}{}: estimate {found:?}, plant {truth:?}",
            i + 1,
            j + 1
        );
    }
    let clean = noise_free_paper_case(0, 0, Perturbation::default());
    let analysis = analyze(&clean, &model, &AnalysisSettings::default()).expect("the data analyse");
    assert!(analysis.flagged.is_empty(), "the plant is the model, yet {:?} flagged", analysis.flagged);
}
