//! The row fit on noise-free closed-loop data, where the plant's own parameters are the one
//! answer: with both submodels of a row wrong at once, the MPC's inputs move together and the
//! loop may swing, which is where a start search that moves one submodel at a time fails.

mod common;

use common::hidden::{Hidden, Kinds, draw_hidden};
use mpmscope::plant::{Perturbation, wood_berry};
use mpmscope::reidentify::{RowFitSettings, RowProblem};
use mpmscope::signal::{NoiseSpec, SetpointSpec};
use mpmscope::sim::{ClosedLoopSpec, run_closed_loop};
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
