//! How much better the extended model explains samples the estimation did not use.

use std::ops::Range;

use crate::data::Dataset;
use crate::detect::model_predictions;
use crate::plant::TfMatrix;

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
    pub ppe_after: f64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Improvement {
    pub held_out: Range<usize>,
    pub outputs: Vec<OutputImprovement>,
}

/// Residuals of `model` (the dataset's `ym`, or the model's simulation) and of `extended`
/// compared over `held_out`. The extended prediction is the given one corrected by what the
/// extension changes, `ym + (G_ext − G) u`, so an output whose submodels were left alone keeps
/// exactly its residual even when the dataset's `ym` came from another simulator.
pub fn improvement(dataset: &Dataset, model: &TfMatrix, extended: &TfMatrix, held_out: Range<usize>) -> Improvement {
    let before = model_predictions(dataset, model);
    let change = extended.discretise().simulate(&dataset.u).minus(&model.discretise().simulate(&dataset.u));
    let after = before.plus(&change);
    let outputs = (0..dataset.n_outputs())
        .map(|i| {
            let y = &dataset.y.channel(i)[held_out.clone()];
            let ym_before = &before.channel(i)[held_out.clone()];
            let ym_after = &after.channel(i)[held_out.clone()];
            let mean_square =
                |ym: &[f64]| y.iter().zip(ym).map(|(a, b)| (a - b).powi(2)).sum::<f64>() / y.len().max(1) as f64;
            let mean = y.iter().sum::<f64>() / y.len().max(1) as f64;
            let spread = y.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / y.len().max(1) as f64;
            let (residual_variance_before, residual_variance_after) = (mean_square(ym_before), mean_square(ym_after));
            let reduction_pct = if residual_variance_before > 0.0 {
                100.0 * (residual_variance_before - residual_variance_after) / residual_variance_before
            } else {
                0.0
            };
            let ppe = |v: f64| if spread > 0.0 { 100.0 * v / spread } else { f64::NAN };
            OutputImprovement {
                output: i + 1,
                residual_variance_before,
                residual_variance_after,
                reduction_pct,
                ppe_before: ppe(residual_variance_before),
                ppe_after: ppe(residual_variance_after),
            }
        })
        .collect();
    Improvement { held_out, outputs }
}
