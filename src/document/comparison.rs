//! The report's side-by-side views of the model under test and its extension: predictions
//! against the measured outputs with their fit, and unit-step responses per submodel. The
//! series are thinned for plotting (at most [`PREDICTION_POINTS`] and [`STEP_POINTS`] points),
//! so that a report stays small whatever the length of the data.

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use super::report::submodel_name;
use crate::diagnose::{OutputComparison, PredictionComparison, StepComparison};

/// Points kept of each prediction series.
pub const PREDICTION_POINTS: usize = 1000;
/// Points kept of each step response.
pub const STEP_POINTS: usize = 200;

/// The measured outputs against the given model's and the extended model's predictions.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ComparisonDto {
    /// The samples `[start, end)` the fit is computed on. The samples before them estimated the
    /// extension compared here (`improvement`'s, not `extended_model`, which uses every sample).
    pub held_out: [usize; 2],
    /// The sample index of each point of the series: every few samples of the whole run, the
    /// last included.
    pub samples: Vec<usize>,
    /// One per output.
    pub outputs: Vec<OutputComparisonDto>,
}

/// One output's fit and series, in the analysis's deviation variables.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct OutputComparisonDto {
    /// 1-based output.
    pub output: usize,
    /// `100 · (1 − ‖y − ŷ‖ / ‖y − mean(y)‖)` over the recorded held-out samples, `ŷ` the given
    /// model's prediction from the inputs: 100 is exact, 0 no better than the mean.
    pub fit_model_pct: Option<f64>,
    /// The same for the extended model's prediction.
    pub fit_extended_pct: Option<f64>,
    /// The measured output at each of `samples`; `null` where the sample was filled in.
    pub measured: Vec<Option<f64>>,
    /// The given model's prediction at each of `samples`.
    pub model: Vec<Option<f64>>,
    /// The extended model's prediction at each of `samples`.
    pub extended: Vec<Option<f64>>,
}

/// One submodel's unit-step response under the given model and under `extended_model`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct StepResponseDto {
    /// `Gij`.
    pub submodel: String,
    /// Time since the step, in the time unit of the model's `ts`.
    pub time: Vec<f64>,
    /// The given model's response at each time (`null` where it is not finite).
    pub model: Vec<Option<f64>>,
    /// The extended model's response at each time (`null` where it is not finite).
    pub extended: Vec<Option<f64>>,
}

fn finite(values: &[f64]) -> Vec<Option<f64>> {
    values.iter().map(|v| v.is_finite().then_some(*v)).collect()
}

impl From<&PredictionComparison> for ComparisonDto {
    fn from(comparison: &PredictionComparison) -> Self {
        let output = |o: &OutputComparison| OutputComparisonDto {
            output: o.output,
            fit_model_pct: o.fit_model_pct.is_finite().then_some(o.fit_model_pct),
            fit_extended_pct: o.fit_extended_pct.is_finite().then_some(o.fit_extended_pct),
            measured: o.measured.iter().map(|v| v.filter(|v| v.is_finite())).collect(),
            model: finite(&o.model),
            extended: finite(&o.extended),
        };
        Self {
            held_out: [comparison.held_out.start, comparison.held_out.end],
            samples: comparison.samples.clone(),
            outputs: comparison.outputs.iter().map(output).collect(),
        }
    }
}

impl From<&StepComparison> for StepResponseDto {
    fn from(step: &StepComparison) -> Self {
        Self {
            submodel: submodel_name(step.output, step.input),
            time: step.time.clone(),
            model: finite(&step.model),
            extended: finite(&step.extended),
        }
    }
}
