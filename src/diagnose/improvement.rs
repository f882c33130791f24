//! How much better the extended model explains samples the estimation did not use.

use std::ops::Range;

use crate::data::Dataset;
use crate::detect::{LoadSteps, demeaned_difference};
use crate::ident::NoiseModel;
use crate::plant::{TfMatrix, discretise};
use crate::signal::{Samples, Signals};

/// What the extension changes in one output's prediction on the held-out samples.
#[derive(Debug, Clone, PartialEq)]
pub struct OutputImprovement {
    /// 1-based output.
    pub output: usize,
    /// Mean square of `y − ym` over the held-out samples under the given model.
    pub residual_variance_before: f64,
    /// The same under the extended model.
    pub residual_variance_after: f64,
    /// `100 · (before − after) / before`; negative when the extended model is worse.
    pub reduction_pct: f64,
    /// Percentage prediction error (the paper's Eq. 19) of the simulated output.
    pub ppe_before: f64,
    /// The same under the extended model.
    pub ppe_after: f64,
    /// The part of `residual_variance_before` the extension attributes to model error: the
    /// mean square of `(G_ext − G) u`. Zero when nothing was extended.
    pub model_error_variance: f64,
    /// What is left, `y − ym_ext`: unmeasured disturbances and noise, which no model of the
    /// inputs' paths can explain.
    pub disturbance_noise_variance: f64,
    /// Mean square one-step prediction error with the localisation's noise model, under the
    /// model and under the extension. A load disturbance inflates both alike, so their ratio
    /// credits only what the extension explains of the inputs' effect.
    pub prediction_error_variance_before: f64,
    /// The same under the extension.
    pub prediction_error_variance_after: f64,
}

/// The extension judged on samples it was not estimated on.
#[derive(Debug, Clone, PartialEq)]
pub struct Improvement {
    /// The held-out samples, `[start, end)`.
    pub held_out: Range<usize>,
    /// One per output.
    pub outputs: Vec<OutputImprovement>,
    /// 0-based outputs whose flagged submodels the samples before `held_out` were too few to
    /// estimate: their figures after the extension are NaN, none being measured.
    pub unestimated: Vec<usize>,
}

impl Improvement {
    /// The improvement with nothing claimed for the `unestimated` outputs: the held-out
    /// extension keeps their model's submodels, so their figures "after" would be the model's
    /// and read as an extension that changes nothing.
    pub fn unestimated(mut self, unestimated: &[usize]) -> Self {
        for output in self.outputs.iter_mut().filter(|o| unestimated.contains(&(o.output - 1))) {
            for figure in [
                &mut output.residual_variance_after,
                &mut output.reduction_pct,
                &mut output.ppe_after,
                &mut output.model_error_variance,
                &mut output.disturbance_noise_variance,
                &mut output.prediction_error_variance_after,
            ] {
                *figure = f64::NAN;
            }
        }
        self.unestimated = unestimated.to_vec();
        self
    }
}

/// Residuals of `model`'s own prediction `before` ([`crate::detect::model_predictions`]) and of `extended`'s
/// compared on the recorded samples of `held_out`. The extended prediction is the model's
/// corrected by what the extension changes, `ym + (G_ext − G) u`, so an output whose
/// submodels were left alone keeps exactly its residual.
pub fn improvement(
    dataset: &Dataset,
    model: &TfMatrix,
    before: &Signals,
    extended: &TfMatrix,
    noise_models: &[NoiseModel],
    load_steps: &LoadSteps,
    held_out: Range<usize>,
) -> Improvement {
    let after = extension_change(dataset, model, extended).plus(before);
    // A load step's transient is no more a measurement of the model than a filled-in sample.
    let recorded = load_steps.judged(&dataset.recorded());
    let breaks = load_steps.level_breaks();
    let innovation_rows: Vec<Samples> =
        noise_models.iter().map(|noise| noise.innovation_rows(&recorded).within(held_out.clone())).collect();
    // Each output's mean square innovation on its held-out rows; the innovations themselves,
    // a column as long as the record per output, are dropped as each is summed.
    let prediction_errors = |prediction: &Signals| {
        let residuals = residuals(dataset, prediction, &recorded, &breaks);
        noise_models
            .iter()
            .zip(&innovation_rows)
            .map(|(noise, rows)| {
                let innovations = noise.innovations(&residuals);
                mean_square(rows, |k| innovations[k])
            })
            .collect::<Vec<_>>()
    };
    let (prediction_errors_before, prediction_errors_after) = (prediction_errors(before), prediction_errors(&after));
    // Filled-in samples are no measurement to judge a prediction on, and a prediction error
    // whose filter reaches into a gap is no innovation.
    let judged = recorded.within(held_out.clone());
    let outputs = (0..dataset.n_outputs())
        .map(|i| {
            let y = dataset.y.channel(i);
            let (before, after) = (before.channel(i), after.channel(i));
            let mean = judged.iter().map(|k| y[k]).sum::<f64>() / judged.len().max(1) as f64;
            let spread = judged.iter().map(|k| (y[k] - mean).powi(2)).sum::<f64>() / judged.len().max(1) as f64;
            let (residual_variance_before, residual_variance_after) =
                (mean_square(&judged, |k| y[k] - before[k]), mean_square(&judged, |k| y[k] - after[k]));
            let reduction_pct = if residual_variance_before > 0.0 {
                100.0 * (residual_variance_before - residual_variance_after) / residual_variance_before
            } else {
                0.0
            };
            let ppe = |v: f64| if spread > 0.0 { 100.0 * v / spread } else { f64::NAN };
            let prediction_error = |errors: &[f64]| errors.get(i).copied().unwrap_or(f64::NAN);
            OutputImprovement {
                output: i + 1,
                residual_variance_before,
                residual_variance_after,
                reduction_pct,
                ppe_before: ppe(residual_variance_before),
                ppe_after: ppe(residual_variance_after),
                model_error_variance: mean_square(&judged, |k| after[k] - before[k]),
                disturbance_noise_variance: residual_variance_after,
                prediction_error_variance_before: prediction_error(&prediction_errors_before),
                prediction_error_variance_after: prediction_error(&prediction_errors_after),
            }
        })
        .collect();
    Improvement { held_out, outputs, unestimated: Vec::new() }
}

/// The mean of `x(k)²` over `rows` (zero when there are none).
fn mean_square(rows: &Samples, x: impl Fn(usize) -> f64) -> f64 {
    rows.iter().map(|k| x(k) * x(k)).sum::<f64>() / rows.len().max(1) as f64
}

/// Every output's residual `y − prediction` less its level on the `recorded` samples between
/// two of `level_breaks`, over every sample: what the noise models were estimated on.
fn residuals(dataset: &Dataset, prediction: &Signals, recorded: &Samples, level_breaks: &[usize]) -> Vec<Vec<f64>> {
    (0..dataset.n_outputs())
        .map(|i| demeaned_difference(dataset.y.channel(i), prediction.channel(i), recorded, level_breaks))
        .collect()
}

/// `(G_ext − G) u`, path by path: only the submodels the extension replaced are simulated
/// (usually one or two), each as its own transfer function; the state-space realisation of the
/// whole matrix, twice, cost more than the rest of the diagnosis.
pub(super) fn extension_change(dataset: &Dataset, model: &TfMatrix, extended: &TfMatrix) -> Signals {
    let mut change = Signals::zeros(dataset.n_outputs(), dataset.n_samples());
    for i in 0..model.n_outputs() {
        for j in 0..model.n_inputs() {
            let (old, new) = (model.submodel(i, j), extended.submodel(i, j));
            if old == new {
                continue;
            }
            let u = dataset.u.channel(j);
            let replaced = discretise(new, model.ts()).simulate(u);
            let nominal = discretise(old, model.ts()).simulate(u);
            for ((c, a), b) in change.channel_mut(i).iter_mut().zip(&replaced).zip(&nominal) {
                *c += a - b;
            }
        }
    }
    change
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plant::{Submodel, wood_berry};

    #[test]
    fn the_change_path_by_path_equals_the_difference_of_the_whole_models() {
        let model = wood_berry();
        let extended = model
            .with_submodel(0, 0, Submodel::fopdt(9.8, 16.7, 1.0))
            .and_then(|m| m.with_submodel(1, 1, Submodel::fopdt(-19.4, 20.0, 4.5)))
            .expect("valid submodels");
        let n = 300;
        let u = Signals::from_channels(vec![
            (0..n).map(|k| if (k / 37) % 2 == 0 { 1.0 } else { -1.0 }).collect(),
            (0..n).map(|k| ((k as f64) * 0.13).sin()).collect(),
        ])
        .expect("equal lengths");
        let y = model.discretise().simulate(&u);
        let dataset = Dataset::new(None, u.clone(), u.clone(), y, None).expect("consistent shapes");
        let expected = extended.discretise().simulate(&u).minus(&model.discretise().simulate(&u));
        let change = extension_change(&dataset, &model, &extended);
        for i in 0..2 {
            for (a, b) in change.channel(i).iter().zip(expected.channel(i)) {
                assert!((a - b).abs() < 1e-10, "output {i}: {a} vs {b}");
            }
        }
    }
}
