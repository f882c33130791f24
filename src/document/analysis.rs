//! The analysis request: which stored dataset to analyse against which model, and how.

use super::{FieldError, ModelRef, PreparationRequest};
use crate::detect::{PaperLimits, PaperSettings};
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
    /// A name to remember the run by (at most 200 characters).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// The stored analysis whose extended model this one tests, for a re-run with that model:
    /// the runs it starts are its children. It must name an analysis when submitted (404
    /// otherwise); deleting the parent later leaves the child as it is.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub parent_id: Option<String>,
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
    /// How the paper's method runs, for its ARX and FIR variants alike; each setting left out
    /// keeps the paper's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub paper: Option<PaperOptionsDto>,
}

/// Settings of the paper's partial-correlation method. The bounds keep an analysis's cost
/// bounded: every order of a range is identified for every decorrelation model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
#[schema(example = json!({"arx_orders": [1, 20], "max_lag": 30, "limit_sigmas": 3.0}))]
pub struct PaperOptionsDto {
    /// ARX orders `na = nb` swept, `[from, to]` (default 1, 12); from 1 up to 30.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(min_items = 2, max_items = 2)]
    pub arx_orders: Option<[usize; 2]>,
    /// FIR orders swept, `[from, to]` (default 1, 30); from 1 up to 60.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(min_items = 2, max_items = 2)]
    pub fir_orders: Option<[usize; 2]>,
    /// The correlation covers lags −max_lag to max_lag (default 20); 1 to 200.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(minimum = 1, maximum = 200)]
    pub max_lag: Option<usize>,
    /// The limit band ±k/√N in standard deviations of the correlation of two white series
    /// (default 3, the paper's); 1 to 10.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(minimum = 1, maximum = 10)]
    pub limit_sigmas: Option<f64>,
}

impl PaperOptionsDto {
    /// The highest ARX order a request may sweep.
    pub const MAX_ARX_ORDER: usize = 30;
    /// The highest FIR order a request may sweep.
    pub const MAX_FIR_ORDER: usize = 60;
    /// The largest lag a request may ask for.
    pub const MAX_LAG: usize = 200;
    /// The widest limit band, in sigmas.
    pub const MAX_SIGMAS: f64 = 10.0;

    /// The paper's settings with these applied, or the first one out of its bounds, named as
    /// `paper.<setting>`.
    pub fn settings(&self) -> Result<PaperSettings, FieldError> {
        let defaults = PaperSettings::arx();
        let orders = |given: Option<[usize; 2]>, name: &str, most: usize, default| match given {
            None => Ok(default),
            Some([from, to]) if from >= 1 && from <= to && to <= most => Ok(from..=to),
            Some([from, to]) => Err(FieldError::new(
                "invalid_value",
                format!("paper.{name}"),
                format!("must be a range [from, to] with 1 ≤ from ≤ to ≤ {most}, got [{from}, {to}]"),
            )),
        };
        let arx_orders = orders(self.arx_orders, "arx_orders", Self::MAX_ARX_ORDER, defaults.arx_orders.clone())?;
        let fir_orders = orders(self.fir_orders, "fir_orders", Self::MAX_FIR_ORDER, defaults.fir_orders.clone())?;
        let max_lag = match self.max_lag {
            None => defaults.max_lag,
            Some(lag) if (1..=Self::MAX_LAG).contains(&lag) => lag,
            Some(lag) => {
                return Err(FieldError::new(
                    "invalid_value",
                    "paper.max_lag",
                    format!("must lie between 1 and {}, got {lag}", Self::MAX_LAG),
                ));
            }
        };
        let limits = match self.limit_sigmas {
            None => defaults.limits.clone(),
            Some(k) if (1.0..=Self::MAX_SIGMAS).contains(&k) => PaperLimits::Sigmas(k),
            Some(k) => {
                return Err(FieldError::new(
                    "invalid_value",
                    "paper.limit_sigmas",
                    format!("must lie between 1 and {}, got {k}", Self::MAX_SIGMAS),
                ));
            }
        };
        Ok(PaperSettings { arx_orders, fir_orders, max_lag, limits, ..defaults })
    }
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

impl From<AnalysisMethod> for crate::analysis::Method {
    fn from(method: AnalysisMethod) -> Self {
        use crate::detect::DecorrelationFamily;
        match method {
            AnalysisMethod::Structured => Self::Structured,
            AnalysisMethod::PaperArx => Self::Paper(DecorrelationFamily::Arx),
            AnalysisMethod::PaperFir => Self::Paper(DecorrelationFamily::Fir),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_paper_options_replace_only_the_settings_they_name() {
        let options =
            PaperOptionsDto { arx_orders: Some([2, 5]), fir_orders: None, max_lag: Some(40), limit_sigmas: Some(2.5) };
        let settings = options.settings().expect("options within their bounds");
        let paper = PaperSettings::arx();
        assert_eq!(settings.arx_orders, 2..=5);
        assert_eq!(settings.fir_orders, paper.fir_orders);
        assert_eq!(settings.max_lag, 40);
        assert_eq!(settings.limits, PaperLimits::Sigmas(2.5));
        assert_eq!(
            PaperSettings {
                arx_orders: paper.arx_orders.clone(),
                max_lag: 20,
                limits: PaperLimits::Sigma3,
                ..settings
            },
            paper
        );
    }

    #[test]
    fn a_paper_option_out_of_its_bounds_names_its_field() {
        let field = |options: PaperOptionsDto| options.settings().expect_err("out of bounds").field;
        let none = PaperOptionsDto { arx_orders: None, fir_orders: None, max_lag: None, limit_sigmas: None };
        assert_eq!(field(PaperOptionsDto { fir_orders: Some([1, 61]), ..none.clone() }), "paper.fir_orders");
        assert_eq!(field(PaperOptionsDto { arx_orders: Some([3, 2]), ..none.clone() }), "paper.arx_orders");
        assert_eq!(field(PaperOptionsDto { max_lag: Some(201), ..none.clone() }), "paper.max_lag");
        assert_eq!(field(PaperOptionsDto { limit_sigmas: Some(f64::NAN), ..none }), "paper.limit_sigmas");
    }
}
