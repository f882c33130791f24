//! The controller's predictions in the file (`ym`) against the model's own, in the report.

use super::{finite, significant};
use crate::data::PredictionCheck;
use crate::plant::TfMatrix;
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

/// The file's `ym` against the model's own prediction from `u`, on the prepared data. A
/// disagreement means the controller that recorded the file runs another model than the one
/// analysed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ControllerPredictionsDto {
    /// Every output agrees; `false` when one does not; `null` when no sample could be compared.
    pub agree: Option<bool>,
    /// What the comparison found, for people.
    pub message: String,
    /// The RMS difference, as a share of the larger RMS of the two predictions (each less its
    /// mean), above which an output's predictions are not the model's: beyond round-off.
    pub tolerance: f64,
    /// Samples compared: neither excluded nor within `memory` samples after an excluded
    /// sample or the record's start.
    pub n_compared: usize,
    /// Samples the model needs to forget a filled-in input or an initial state.
    pub memory: usize,
    /// One comparison per output.
    pub outputs: Vec<OutputPredictionsDto>,
}

/// One output's `ym` against the model's prediction.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct OutputPredictionsDto {
    /// 1-based output.
    pub output: usize,
    /// The model's name of the output.
    pub name: String,
    /// `share ≤ tolerance`; `null` when no sample could be compared.
    pub agrees: Option<bool>,
    /// RMS of `ym − prediction` less its mean.
    pub rms_difference: Option<f64>,
    /// RMS of the model's prediction less its mean.
    pub rms_prediction: Option<f64>,
    /// RMS of the file's `ym` less its mean.
    pub rms_recorded: Option<f64>,
    /// `rms_difference` over the larger of `rms_prediction` and `rms_recorded`.
    pub share: Option<f64>,
    /// Mean of `ym − prediction`: a difference of operating points, not of models.
    pub offset: Option<f64>,
    /// What the comparison means, for people.
    pub message: String,
}

/// What every disagreeing output's message opens with.
pub const PREDICTIONS_DISAGREE: &str = "the controller's predictions in the file do not come from this model";

impl ControllerPredictionsDto {
    /// `model` is the model the analysis used (its output names).
    pub fn new(check: &PredictionCheck, model: &TfMatrix) -> Self {
        let outputs: Vec<OutputPredictionsDto> = check
            .outputs
            .iter()
            .map(|o| {
                let name = model.outputs()[o.output].clone();
                let column = format!("ym{} ({name})", o.output + 1);
                let (rms, percent) = (significant(o.rms_difference), significant(100.0 * o.share));
                let message = match o.agrees {
                    Some(true) => format!(
                        "{column} is this model's prediction to round-off: an RMS difference of {rms}, {percent} % of \
                         the prediction's RMS"
                    ),
                    Some(false) => format!(
                        "{PREDICTIONS_DISAGREE}: {column} differs from the model's prediction by an RMS of {rms}, \
                         {percent} % of the prediction's RMS"
                    ),
                    None => format!("{column} could not be compared: no sample is left once the record's start and its gaps are set aside"),
                };
                OutputPredictionsDto {
                    output: o.output + 1,
                    name,
                    agrees: o.agrees,
                    rms_difference: finite(o.rms_difference),
                    rms_prediction: finite(o.rms_prediction),
                    rms_recorded: finite(o.rms_recorded),
                    share: finite(o.share),
                    offset: finite(o.offset),
                    message,
                }
            })
            .collect();
        let disagreeing: Vec<String> = check
            .disagreeing()
            .map(|o| format!("{} ({} % of the prediction's RMS)", outputs[o.output].name, significant(100.0 * o.share)))
            .collect();
        let (agree, message) = if !disagreeing.is_empty() {
            (
                Some(false),
                format!(
                    "{PREDICTIONS_DISAGREE}: {}; the controller runs another model than the one analysed",
                    disagreeing.join(", ")
                ),
            )
        } else if check.n_compared == 0 {
            (
                None,
                format!(
                    "the controller's predictions in the file could not be compared with this model's: no sample is \
                     left once the {} samples after the record's start and after each gap are set aside",
                    check.memory
                ),
            )
        } else {
            (Some(true), "the controller's predictions in the file are this model's own, to round-off".to_string())
        };
        Self { agree, message, tolerance: check.tolerance, n_compared: check.n_compared, memory: check.memory, outputs }
    }
}
