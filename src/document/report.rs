//! The analysis report on the wire: what `GET /api/v1/analyses/{id}` holds once the job has
//! succeeded and what `mpmscope analyze` prints. DESIGN.md's contract fixes `flagged`,
//! `findings`, `extended_model` and `improvement`; the rest says how they were reached and what
//! a clean report is worth. JSON has no NaN: an undefined number is `null`.

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use super::comparison::{ComparisonDto, StepResponseDto};
use super::{ModelDto, PreparationDto, SubmodelDto};
use crate::analysis::{Analysis, Method};
use crate::detect::{DecorrelationFamily, LoadSteps, SubmodelTest, Verdict};
use crate::diagnose::{CauseEvidence, ClosedLoopComparison, Finding, OutputImprovement};
use crate::plant::Perturbation;
pub use closed_loop::{ClosedLoopDto, ClosedLoopPlant, DistanceDto, StabilityDto, TrackingDto};
pub use paper::{CorrelationDto, DecorrelationDto, PaperDto, PaperOutcomeDto, PaperSectionDto, SweepRowDto};
use paper::{paper_description, paper_outcome};
pub use predictions::{ControllerPredictionsDto, OutputPredictionsDto, PREDICTIONS_DISAGREE};

mod closed_loop;
mod paper;
mod predictions;

/// Name of the default method in reports and requests.
pub const DEFAULT_METHOD: &str = "structured";

/// The report of an analysis.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct AnalysisReport {
    /// Which method and limits produced `flagged`.
    pub method: MethodDto,
    /// The submodels the chosen method calls mismatched, `Gij` (output i, input j, 1-based).
    pub flagged: Vec<String>,
    /// One per flagged submodel: the causes and the re-identified submodel.
    pub findings: Vec<FindingDto>,
    /// The model with the findings applied, in the same JSON form as any model.
    pub extended_model: ModelDto,
    /// Held-out residuals before and after the extension.
    pub improvement: ImprovementDto,
    /// Every submodel's test, row by row.
    pub tests: Vec<SubmodelTestDto>,
    /// What the report is worth when nothing is flagged.
    pub consistency: ConsistencyDto,
    /// The noise model of each output that the structured fits and tests whiten with.
    pub noise_models: Vec<NoiseModelDto>,
    /// The steps of an unmeasured load that the structured method found and left out, in order.
    #[serde(default)]
    pub load_steps: Vec<LoadStepDto>,
    /// The paper's partial-correlation method with ARX and with FIR decorrelation models,
    /// side by side with the structured method, whichever produced `flagged`.
    pub paper: PaperSectionDto,
    /// Samples the analysis read.
    pub n_samples: usize,
    /// The improvement was measured with an extension estimated on samples
    /// `[0, n_identification)` and judged on the rest; `findings` and `extended_model` use every
    /// sample.
    pub n_identification: usize,
    /// How the data were made ready: units and operating point, sample time, gaps, and the
    /// offset each output needed. Absent only in reports of data analysed as they were.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub preparation: Option<PreparationDto>,
    /// Whether the controller's own predictions that the file carries (`ym` columns) come from
    /// the model under test: a finding of its own. Absent when the file has none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub controller_predictions: Option<ControllerPredictionsDto>,
    /// The measured outputs against the given and the extended model's predictions, with the
    /// fit of each on the held-out samples.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub comparison: Option<ComparisonDto>,
    /// The unit-step response of every submodel with a path, under the given model and under
    /// `extended_model`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub step_responses: Option<Vec<StepResponseDto>>,
}

/// Which method produced `flagged`, and at what significance.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct MethodDto {
    /// The method's name: `structured`, `paper_arx` or `paper_fir`.
    pub name: String,
    /// What it does, in a sentence.
    pub description: String,
    /// Probability of flagging anything when the model is right (all submodels together).
    pub family_alpha: f64,
    /// Level of each submodel's test: `family_alpha` / number of submodels (Bonferroni).
    pub per_test_alpha: f64,
}

/// A change of a submodel relative to the model: gain and time constant as factors, dead time
/// as an addition (in time units).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct PerturbationDto {
    /// The gain as a factor of the model's.
    pub gain: Option<f64>,
    /// The time constant as a factor of the model's.
    pub tau: Option<f64>,
    /// The dead time added to the model's, in time units.
    pub delay: Option<f64>,
}

impl From<&Perturbation> for PerturbationDto {
    fn from(p: &Perturbation) -> Self {
        Self { gain: finite(p.gain_factor), tau: finite(p.tau_factor), delay: finite(p.added_delay) }
    }
}

/// The test of one submodel: the F statistic of holding it at the model's value while every
/// other submodel of its row stays free.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct SubmodelTestDto {
    /// `Gij`.
    pub submodel: String,
    /// False for a submodel without a path in the model: nothing to test.
    pub tested: bool,
    /// The test contradicts the model's submodel.
    pub flagged: bool,
    /// `mismatch` (flagged), `consistent` (not contradicted, and a gain change of the
    /// method's `max_detectable_gain_change` would have been seen), `cannot_tell` (not
    /// contradicted, but the data could not have shown a change that size) or `no_path`.
    pub verdict: String,
    /// The F statistic.
    pub statistic: Option<f64>,
    /// Numerator and denominator degrees of freedom.
    pub dof: [usize; 2],
    /// Its p-value.
    pub p_value: Option<f64>,
    /// The submodel re-identified from all samples, relative to the model.
    pub estimate: PerturbationDto,
    /// Standard errors of `estimate`.
    pub std_error: Option<PerturbationDto>,
    /// The smallest gain change (fraction of the model's gain) this test would flag here.
    pub detectable_gain_change: Option<f64>,
}

/// The statistical evidence for one cause.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct CauseEvidenceDto {
    /// `gain`, `time_constant`, `delay` or `dynamics`.
    pub cause: String,
    /// The test's statistic.
    pub statistic: Option<f64>,
    /// Its p-value.
    pub p_value: Option<f64>,
    /// Below the per-test level.
    pub significant: bool,
}

/// A mismatched submodel, why, and what the data say it is.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct FindingDto {
    /// `Gij`.
    pub submodel: String,
    /// Significant causes, strongest first: `gain`, `time_constant`, `delay`, `dynamics`.
    pub causes: Vec<String>,
    /// The submodel as the model gives it.
    pub model: SubmodelDto,
    /// The submodel re-identified from the identification samples.
    pub estimate: SubmodelDto,
    /// The estimate relative to the model.
    pub perturbation: PerturbationDto,
    /// Standard errors of `perturbation`.
    pub std_error: Option<PerturbationDto>,
    /// The test of each cause.
    pub evidence: Vec<CauseEvidenceDto>,
    /// The plant-model ratio cross-check of the same estimate.
    pub pmr: Option<PmrDto>,
}

/// `PMR(ω) = G_estimate(jω) / G_model(jω)` read as an engineer reads it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct PmrDto {
    /// `|PMR(0)|`: the gain ratio.
    pub low_frequency_magnitude: Option<f64>,
    /// `|PMR|` near Nyquist over `|PMR(0)|`: away from 1 when a time constant changed.
    pub high_to_low_magnitude: Option<f64>,
    /// Dead-time change from the phase slope, in samples.
    pub delay_samples: Option<f64>,
    /// What the ratio shows, most pronounced first.
    pub causes: Vec<String>,
    /// Whether its first cause is the parameter tests' first cause.
    pub agrees: bool,
}

/// How much better the extended model explains one output's held-out samples.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct OutputImprovementDto {
    /// 1-based output.
    pub output: usize,
    /// Mean square of `y − ym` over the held-out samples under the given model.
    pub residual_variance_before: Option<f64>,
    /// The same under the extended model.
    pub residual_variance_after: Option<f64>,
    /// `100 · (before − after) / before`; negative when the extended model is worse.
    pub reduction_pct: Option<f64>,
    /// Percentage prediction error (the paper's Eq. 19) of the simulated output.
    pub ppe_before: Option<f64>,
    /// The same under the extended model.
    pub ppe_after: Option<f64>,
    /// The held-out residual variance split: the part the extension explains as model error,
    /// `mean((G_ext − G) u)²`, …
    pub model_error_variance: Option<f64>,
    /// … and the rest, unmeasured disturbances and noise (`residual_variance_after`).
    pub disturbance_noise_variance: Option<f64>,
    /// Mean square one-step prediction error with the analysis's noise model of this output,
    /// before and after the extension: a load disturbance cannot inflate their difference.
    pub prediction_error_variance_before: Option<f64>,
    /// The same under the extended model.
    pub prediction_error_variance_after: Option<f64>,
}

/// The extended model against the given one, on samples neither was fitted to.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ImprovementDto {
    /// The held-out samples `[start, end)` the improvement is measured on.
    pub held_out: [usize; 2],
    /// One entry per output.
    pub outputs: Vec<OutputImprovementDto>,
    /// 1-based outputs with flagged submodels that the samples before `held_out` were too few
    /// to estimate (most of them in load steps' transients): nothing is measured for them after
    /// the extension, so their `*_after`, `reduction_pct`, `model_error_variance` and
    /// `disturbance_noise_variance` are null.
    #[serde(default)]
    pub unestimated_outputs: Vec<usize>,
    /// When something was flagged: a closed loop run with the given and with the extended model
    /// in the controller, its tracking and its stability margin, on the true plant for data
    /// simulated here (with each finding's distance from the true submodel) and on the extended
    /// model as the plant's estimate otherwise.
    pub closed_loop: Option<ClosedLoopDto>,
}

/// How one output's residual was modelled: `D w_i(k) = Σ_l a_l D w_i(k − l) + (1 + c q⁻¹) ε_i(k)`
/// with `D = 1 − q⁻¹` when differenced, chosen by BIC.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct NoiseModelDto {
    /// 1-based output.
    pub output: usize,
    /// Whether the residual was differenced (steps, drifts, random-walk loads).
    pub differenced: bool,
    /// The moving-average coefficient `c`.
    pub moving_average: f64,
    /// The autoregressive order; 0 and not differenced is white.
    pub order: usize,
    /// Variance of the one-step prediction errors.
    pub innovation_variance: Option<f64>,
}

/// A step of an unmeasured load (a feed change, say): its transient is left out of every fit
/// and test like a gap, and each output's level after it is estimated with the row's submodels.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct LoadStepDto {
    /// The transient left out, samples `[start, end)` of the analysed record (0-based).
    pub samples: [usize; 2],
    /// Per output, in order: how far its level moves across the step, in the output's units.
    pub level_change: Vec<Option<f64>>,
}

/// Whether a report without findings can be trusted: what the data could have shown.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ConsistencyDto {
    /// Nothing was flagged.
    pub consistent: bool,
    /// What that means, for people.
    pub message: String,
    /// The largest of the submodels' smallest detectable gain changes (fraction): a mismatch
    /// at least this large would have been flagged anywhere.
    pub detectable_gain_change: Option<f64>,
}

/// `Gij` for 0-based indices; `G1_12` once an index passes 9, so that names stay unambiguous.
pub fn submodel_name(output: usize, input: usize) -> String {
    let (i, j) = (output + 1, input + 1);
    if i < 10 && j < 10 { format!("G{i}{j}") } else { format!("G{i}_{j}") }
}

/// Four significant digits, in plain decimals where they read well.
fn significant(value: f64) -> String {
    let magnitude = value.abs();
    if value == 0.0 || !value.is_finite() {
        format!("{value}")
    } else if (1e-3..1e4).contains(&magnitude) {
        let decimals = (3 - magnitude.log10().floor() as i32).max(0) as usize;
        format!("{value:.decimals$}")
    } else {
        format!("{value:.3e}")
    }
}

fn load_steps_dto(steps: &LoadSteps) -> Vec<LoadStepDto> {
    steps
        .transients
        .iter()
        .enumerate()
        .map(|(s, transient)| LoadStepDto {
            samples: [transient.start, transient.end],
            level_change: steps.level_changes.get(s).map_or_else(Vec::new, |c| c.iter().copied().map(finite).collect()),
        })
        .collect()
}

/// JSON has no NaN or infinity: those become `null`.
fn finite(value: f64) -> Option<f64> {
    value.is_finite().then_some(value)
}

impl AnalysisReport {
    /// The report of `analysis` on `n_samples` samples, with its closed-loop comparison when one was made.
    pub fn new(analysis: &Analysis, n_samples: usize, closed_loop: Option<&ClosedLoopComparison>) -> Self {
        let localisation = &analysis.localisation;
        let tests: Vec<SubmodelTestDto> = localisation.tests.iter().flatten().map(test_dto).collect();
        let flagged: Vec<String> = analysis.flagged.iter().map(|&(i, j)| submodel_name(i, j)).collect();
        let improvement = &analysis.improvement;
        let (name, description) = match analysis.method {
            Method::Structured => (
                DEFAULT_METHOD,
                "structured re-identification of each output row (per submodel: gain factor, time-constant factor, \
                 added dead time; a second-order lag where the structure test calls for it) by prediction error \
                 with a noise model per row (autoregression, differenced with a moving average where BIC \
                 prefers it); one F test per submodel of holding it at the model's value on the \
                 whitened row; Bonferroni limit over all submodels"
                    .to_string(),
            ),
            Method::Paper(family) => {
                let (name, outcome) = match family {
                    DecorrelationFamily::Arx => ("paper_arx", &analysis.paper_arx),
                    DecorrelationFamily::Fir => ("paper_fir", &analysis.paper_fir),
                };
                (name, paper_description(family, outcome))
            }
        };
        AnalysisReport {
            method: MethodDto {
                name: name.into(),
                description,
                family_alpha: localisation.family_alpha,
                per_test_alpha: localisation.per_test_alpha,
            },
            paper: PaperSectionDto {
                arx: paper_outcome("arx", &analysis.paper_arx),
                fir: paper_outcome("fir", &analysis.paper_fir),
            },
            consistency: consistency(&flagged, &tests),
            noise_models: localisation
                .noise_models
                .iter()
                .map(|m| NoiseModelDto {
                    output: m.output + 1,
                    differenced: m.differenced,
                    moving_average: m.moving_average,
                    order: m.order,
                    innovation_variance: finite(m.innovation_variance),
                })
                .collect(),
            load_steps: load_steps_dto(&localisation.load_steps),
            flagged,
            findings: analysis.findings.iter().map(finding_dto).collect(),
            extended_model: ModelDto::from(&analysis.extended_model),
            improvement: ImprovementDto {
                held_out: [improvement.held_out.start, improvement.held_out.end],
                outputs: improvement.outputs.iter().map(improvement_dto).collect(),
                unestimated_outputs: improvement.unestimated.iter().map(|i| i + 1).collect(),
                closed_loop: closed_loop.map(ClosedLoopDto::from),
            },
            tests,
            n_samples,
            n_identification: analysis.n_identification,
            preparation: None,
            controller_predictions: None,
            comparison: None,
            step_responses: None,
        }
    }

    /// The report with its `preparation` section.
    pub fn with_preparation(self, preparation: PreparationDto) -> Self {
        Self { preparation: Some(preparation), ..self }
    }

    /// The report with its `controller_predictions` section.
    pub fn with_controller_predictions(self, predictions: ControllerPredictionsDto) -> Self {
        Self { controller_predictions: Some(predictions), ..self }
    }

    /// The report with its `comparison` and `step_responses` sections.
    pub fn with_comparison(self, comparison: ComparisonDto, step_responses: Vec<StepResponseDto>) -> Self {
        Self { comparison: Some(comparison), step_responses: Some(step_responses), ..self }
    }
}

fn consistency(flagged: &[String], tests: &[SubmodelTestDto]) -> ConsistencyDto {
    let detectable = tests.iter().filter_map(|t| t.detectable_gain_change).reduce(f64::max);
    let undecided: Vec<&str> =
        tests.iter().filter(|t| t.verdict == "cannot_tell").map(|t| t.submodel.as_str()).collect();
    let message = match (flagged.is_empty(), detectable) {
        (true, _) if !undecided.is_empty() => format!(
            "nothing was flagged, but the data cannot tell whether {} are right: too little excitation or too \
             much noise to see a gain change of the size the method requires",
            undecided.join(", ")
        ),
        (true, Some(d)) => format!(
            "the model is consistent with the data at the excitation present: a gain mismatch of {:.2} % or more \
             in any submodel would have been flagged",
            100.0 * d
        ),
        (true, None) => "nothing was flagged, but no submodel could be tested with these data".into(),
        (false, _) => format!("{} submodel(s) contradict the data: {}", flagged.len(), flagged.join(", ")),
    };
    ConsistencyDto {
        consistent: flagged.is_empty() && undecided.is_empty(),
        message,
        detectable_gain_change: detectable,
    }
}

fn test_dto(t: &SubmodelTest) -> SubmodelTestDto {
    SubmodelTestDto {
        submodel: submodel_name(t.output, t.input),
        tested: t.tested,
        flagged: t.flagged,
        verdict: verdict_name(t.verdict).into(),
        statistic: finite(t.statistic),
        dof: [t.dof.0, t.dof.1],
        p_value: finite(t.p_value),
        estimate: PerturbationDto::from(&t.estimate),
        std_error: t.std_error.as_ref().map(PerturbationDto::from),
        detectable_gain_change: finite(t.detectable_gain_change),
    }
}

fn verdict_name(verdict: Verdict) -> &'static str {
    match verdict {
        Verdict::Mismatch => "mismatch",
        Verdict::Consistent => "consistent",
        Verdict::CannotTell => "cannot_tell",
        Verdict::NoPath => "no_path",
    }
}

fn evidence_dto(e: &CauseEvidence) -> CauseEvidenceDto {
    CauseEvidenceDto {
        cause: e.cause.as_str().to_string(),
        statistic: finite(e.statistic),
        p_value: finite(e.p_value),
        significant: e.significant,
    }
}

fn finding_dto(f: &Finding) -> FindingDto {
    FindingDto {
        submodel: submodel_name(f.output, f.input),
        causes: f.causes.iter().map(|c| c.as_str().to_string()).collect(),
        model: SubmodelDto::from(&f.model),
        estimate: SubmodelDto::from(&f.estimate),
        perturbation: PerturbationDto::from(&f.perturbation),
        std_error: f.std_error.as_ref().map(PerturbationDto::from),
        evidence: f.evidence.iter().map(evidence_dto).collect(),
        pmr: f.pmr.as_ref().map(|p| PmrDto {
            low_frequency_magnitude: finite(p.low_frequency_magnitude),
            high_to_low_magnitude: finite(p.high_to_low_magnitude),
            delay_samples: finite(p.delay_samples),
            causes: p.causes.iter().map(|c| c.as_str().to_string()).collect(),
            agrees: p.causes.first() == f.causes.first(),
        }),
    }
}

fn improvement_dto(o: &OutputImprovement) -> OutputImprovementDto {
    OutputImprovementDto {
        output: o.output,
        residual_variance_before: finite(o.residual_variance_before),
        residual_variance_after: finite(o.residual_variance_after),
        reduction_pct: finite(o.reduction_pct),
        ppe_before: finite(o.ppe_before),
        ppe_after: finite(o.ppe_after),
        model_error_variance: finite(o.model_error_variance),
        disturbance_noise_variance: finite(o.disturbance_noise_variance),
        prediction_error_variance_before: finite(o.prediction_error_variance_before),
        prediction_error_variance_after: finite(o.prediction_error_variance_after),
    }
}

#[cfg(test)]
mod tests {
    use super::significant;

    #[test]
    fn numbers_in_messages_keep_four_significant_digits() {
        let shown: Vec<String> = [2.273187, 45.2392, 1234.56, 0.0012345, 4.3e-5, 0.0].map(significant).to_vec();
        assert_eq!(shown, ["2.273", "45.24", "1235", "0.001234", "4.300e-5", "0"]);
    }
}
