//! The analysis request: which stored dataset to analyse against which model, and how.

use super::{ModelRef, PreparationRequest};
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

/// An analysis of a stored dataset against the controller's model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
#[schema(example = json!({"dataset_id": "ds_0123456789abcdef", "model": "wood-berry"}))]
pub struct AnalysisRequest {
    /// The stored dataset to analyse.
    pub dataset_id: String,
    /// The controller's model: a preset or stored plant name, or a model.
    pub model: ModelRef,
    /// Whose verdict becomes `flagged` and is diagnosed (default `structured`); the report
    /// shows every method side by side.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub method: Option<AnalysisMethod>,
    /// Share of the samples, from the start, that estimation uses; the rest judge the extended
    /// model (default 0.5, the paper's halves).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub identification_fraction: Option<f64>,
    /// Probability of flagging any submodel when the model is right, all submodels together
    /// (default 0.01).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub family_alpha: Option<f64>,
    /// How to read the data: units and operating point, resampling. The report's
    /// `preparation` says what was done.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub preparation: Option<PreparationRequest>,
}

/// Detection methods.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum AnalysisMethod {
    /// Structured re-identification, one F test per submodel, Bonferroni over all (default).
    Structured,
    /// The paper's partial correlation with ARX decorrelation models.
    PaperArx,
    /// The paper's partial correlation with FIR decorrelation models.
    PaperFir,
}

impl From<AnalysisMethod> for crate::diagnose::Method {
    fn from(method: AnalysisMethod) -> Self {
        use crate::detect::DecorrelationStructure;
        match method {
            AnalysisMethod::Structured => Self::Structured,
            AnalysisMethod::PaperArx => Self::Paper(DecorrelationStructure::Arx),
            AnalysisMethod::PaperFir => Self::Paper(DecorrelationStructure::Fir),
        }
    }
}
