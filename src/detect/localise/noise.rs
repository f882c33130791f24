//! The noise model of every output row, alternating with fits of the rows it whitens.

use std::borrow::Cow;

use rayon::prelude::*;

use super::robust::RobustRow;
use super::rows::{WhitenedRow, level_changes, row_residuals};
use super::steps::{LoadSteps, SetpointMoves, find_load_steps, longest_dead_time};
use super::{DetectError, LocaliseSettings, NOISE_MODEL_ROUNDS};
use crate::ident::{NoiseModel, fit_noise_model};
use crate::plant::{Perturbation, TfMatrix};
use crate::signal::{Samples, Signals};

/// What the alternation of noise models and fits leaves for the tests.
pub(super) struct NoiseRounds {
    /// The noise model of each row that the tests whiten with.
    pub(super) noise: Vec<NoiseModel>,
    /// Every output's residual at the last fits (empty without a noise-model search).
    pub(super) residuals: Vec<Vec<f64>>,
    /// Each row's last free fit: where the tests' own free fit starts.
    pub(super) perturbations: Vec<Vec<Perturbation>>,
    /// The load steps found, whose transients the fits and tests leave out.
    pub(super) steps: LoadSteps,
}

/// How many times the load steps are searched for, each on the record with the steps found
/// before left out and given their levels.
const LOAD_STEP_SEARCHES: usize = 4;

/// The noise model of every row, starting from output-error fits and alternating with fits of
/// the whitened rows ([`NOISE_MODEL_ROUNDS`]), Huber's M-estimate where a whitened row is
/// heavy-tailed ([`RobustRow`]): least squares bent by a load step not yet found misses the
/// setpoint moves by bursts that hide the step from [`find_load_steps`]. With the residuals
/// of the last fits. When the last noise models show load steps, the alternation starts again
/// with their transients left out and a level after each.
pub(super) fn noise_models(
    model: &TfMatrix,
    targets: &[Cow<'_, [f64]>],
    u: &Signals,
    recorded: &Samples,
    setpoints: &SetpointMoves,
    settings: &LocaliseSettings,
) -> Result<NoiseRounds, DetectError> {
    let white = || (0..targets.len()).map(|i| NoiseModel::white(i, targets.len())).collect::<Vec<_>>();
    let Some(noise_settings) = &settings.noise_model else {
        return Ok(NoiseRounds {
            noise: white(),
            residuals: Vec::new(),
            perturbations: Vec::new(),
            steps: LoadSteps::default(),
        });
    };
    let mut steps = LoadSteps::default();
    let mut judged = recorded.clone();
    let mut noise = white();
    // The noise model each row's last fit whitened with: a row whose new model is the same
    // needs no new fit, and once no row needs one the residuals, and so the models, are final.
    let mut fitted_with = white();
    let mut perturbations: Vec<Vec<Perturbation>> = Vec::new();
    let mut round = 0;
    let mut searches = 0;
    let onset_margin = longest_dead_time(model);
    loop {
        let breaks = steps.level_breaks();
        let residuals =
            if round == 0 { Vec::new() } else { row_residuals(model, targets, u, &perturbations, &judged, &breaks) };
        if round > 0 {
            noise = (0..targets.len()).map(|i| fit_noise_model(&residuals, i, &judged, noise_settings)).collect();
        }
        if round == NOISE_MODEL_ROUNDS || (round > 0 && noise == fitted_with) {
            // Steps are looked for once the fits are prediction-error fits: an output-error
            // fit takes part of the load for plant dynamics, and its misfit at every setpoint
            // change would look like a step that lasts until the next one.
            // Steps too small to stand out under a differenced model may stand out once the
            // larger ones have their levels, so the search is repeated on what is left.
            let found = if searches < LOAD_STEP_SEARCHES {
                find_load_steps(&residuals, &noise, recorded, &steps, setpoints, onset_margin)
            } else {
                steps.clone()
            };
            if found.transients == steps.transients {
                if !steps.is_empty() {
                    steps.level_changes = level_changes(model, targets, u, &perturbations, &judged, &breaks);
                }
                return Ok(NoiseRounds { noise, residuals, perturbations, steps });
            }
            judged = found.judged(recorded);
            steps = found;
            searches += 1;
            (noise, fitted_with, round) = (white(), white(), 0);
            perturbations.clear();
            continue;
        }
        let previous = std::mem::take(&mut perturbations);
        perturbations = targets
            .par_iter()
            .enumerate()
            .map(|(i, target)| {
                if let Some(p) = previous.get(i).filter(|_| noise[i] == fitted_with[i]) {
                    return Ok(p.clone());
                }
                let row = WhitenedRow::new(&noise[i], target, u, &residuals, &judged, &breaks);
                let problem = row.problem(model, i, None);
                let starts: Vec<Option<&[Perturbation]>> = match previous.get(i) {
                    Some(p) => vec![Some(p.as_slice()), None],
                    None => vec![None],
                };
                let fit = problem.fit_best_of(&[], &starts, &settings.fit)?;
                Ok(match RobustRow::huber(&row, model, model, i, &[], &fit, &settings.fit)? {
                    Some(robust) => robust.fit.perturbations,
                    None => fit.perturbations,
                })
            })
            .collect::<Result<_, DetectError>>()?;
        fitted_with.clone_from(&noise);
        round += 1;
    }
}
