//! The analysis report on the wire: what `GET /api/v1/analyses/{id}` holds once the job has
//! succeeded and what `mpmscope analyze` prints. DESIGN.md's contract fixes `flagged`,
//! `findings`, `extended_model` and `improvement`; the rest says how they were reached and what
//! a clean report is worth. JSON has no NaN: an undefined number is `null`.

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use super::comparison::{ComparisonDto, StepResponseDto};
use super::{ModelDto, PreparationDto, SubmodelDto};
use crate::data::PredictionCheck;
use crate::detect::{
    CorrelationStatus, DecorrelationModel, DecorrelationStructure, DetectError, PaperReport, SubmodelCorrelation,
    SubmodelTest, Verdict,
};
use crate::diagnose::{Analysis, CauseEvidence, ClosedLoopComparison, Finding, Method, OutputImprovement};
use crate::ident::SweepRow;
use crate::plant::{Perturbation, TfMatrix};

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
    /// The paper's partial-correlation method with ARX and with FIR decorrelation models,
    /// side by side with the structured method, whichever produced `flagged`.
    pub paper: PaperSectionDto,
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

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct MethodDto {
    pub name: String,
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
    pub gain: Option<f64>,
    pub tau: Option<f64>,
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
    pub flagged: bool,
    /// `mismatch` (flagged), `consistent` (not contradicted, and a gain change of the
    /// method's `max_detectable_gain_change` would have been seen), `cannot_tell` (not
    /// contradicted, but the data could not have shown a change that size) or `no_path`.
    pub verdict: String,
    pub statistic: Option<f64>,
    /// Numerator and denominator degrees of freedom.
    pub dof: [usize; 2],
    pub p_value: Option<f64>,
    /// The submodel re-identified from all samples, relative to the model.
    pub estimate: PerturbationDto,
    pub std_error: Option<PerturbationDto>,
    /// The smallest gain change (fraction of the model's gain) this test would flag here.
    pub detectable_gain_change: Option<f64>,
}

/// The statistical evidence for one cause.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct CauseEvidenceDto {
    /// `gain`, `time_constant`, `delay` or `dynamics`.
    pub cause: String,
    pub statistic: Option<f64>,
    pub p_value: Option<f64>,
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
    pub std_error: Option<PerturbationDto>,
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
    pub ppe_after: Option<f64>,
    /// The held-out residual variance split: the part the extension explains as model error,
    /// `mean((G_ext − G) u)²`, …
    pub model_error_variance: Option<f64>,
    /// … and the rest, unmeasured disturbances and noise (`residual_variance_after`).
    pub disturbance_noise_variance: Option<f64>,
    /// Mean square one-step prediction error with the analysis's noise model of this output,
    /// before and after the extension: a load disturbance cannot inflate their difference.
    pub prediction_error_variance_before: Option<f64>,
    pub prediction_error_variance_after: Option<f64>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ImprovementDto {
    /// The held-out samples `[start, end)` the improvement is measured on.
    pub held_out: [usize; 2],
    pub outputs: Vec<OutputImprovementDto>,
    /// For data simulated here (the plant is known): the same closed loop re-run with the
    /// extended model in the controller, and each finding's distance from the true submodel.
    pub closed_loop: Option<ClosedLoopDto>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ClosedLoopDto {
    pub outputs: Vec<TrackingDto>,
    pub submodels: Vec<DistanceDto>,
}

/// Tracking error sums over the run, `Σ (r − y)²` and `Σ |r − y|`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct TrackingDto {
    pub output: usize,
    pub ise_before: Option<f64>,
    pub ise_after: Option<f64>,
    pub iae_before: Option<f64>,
    pub iae_after: Option<f64>,
    /// `100 · (before − after) / before` of the ISE.
    pub ise_reduction_pct: Option<f64>,
}

/// Relative 2-norm distance of unit-step responses from the true plant's submodel.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct DistanceDto {
    pub submodel: String,
    pub model: Option<f64>,
    pub estimate: Option<f64>,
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

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ConsistencyDto {
    /// Nothing was flagged.
    pub consistent: bool,
    pub message: String,
    /// The largest of the submodels' smallest detectable gain changes (fraction): a mismatch
    /// at least this large would have been flagged anywhere.
    pub detectable_gain_change: Option<f64>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct PaperSectionDto {
    pub arx: PaperOutcomeDto,
    pub fir: PaperOutcomeDto,
}

/// One run of the paper's method, or why it could not run on these data.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct PaperOutcomeDto {
    /// `arx` or `fir`.
    pub structure: String,
    pub result: Option<PaperDto>,
    pub error: Option<String>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct PaperDto {
    /// Submodels whose correlation leaves the limit band at some lag.
    pub flagged: Vec<String>,
    /// `max |corr|` of every submodel (the paper's Eq. 11), rows = outputs.
    pub max_abs_corr: Vec<Vec<Option<f64>>>,
    /// The lag where it occurs.
    pub lag_of_max: Vec<Vec<i32>>,
    /// One correlation function per submodel, row by row.
    pub correlations: Vec<CorrelationDto>,
    /// Every decorrelation model: its order sweep (the paper's Tables 1 and 3) and the chosen
    /// model's parameters (Tables 2 and 4).
    pub models: Vec<DecorrelationDto>,
    /// Identification samples `[start, end)`; the rest validate.
    pub id_rows: [usize; 2],
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct CorrelationDto {
    pub submodel: String,
    pub lags: Vec<i32>,
    pub values: Vec<Option<f64>>,
    /// The limit band is `±limit` at every lag.
    pub limit: f64,
    pub max_abs: Option<f64>,
    pub lag_of_max: i32,
    pub flagged: bool,
    /// `computed`, `zero_residual` (the model explains the output exactly) or
    /// `input_not_excited`.
    pub status: String,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct DecorrelationDto {
    /// `u1_r`, `eps_u1`, `eps_e1|u2`, … (the names of the reference analysis).
    pub name: String,
    /// The signal explained and what explains it.
    pub target: String,
    pub regressors: Vec<String>,
    /// Index of the chosen row in `table`.
    pub chosen: usize,
    /// The chosen model: `A(q)` (monic) and one `B(q)` per regressor, with `nk` leading zeros.
    pub a: Vec<f64>,
    pub b: Vec<Vec<f64>>,
    pub table: Vec<SweepRowDto>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct SweepRowDto {
    pub na: usize,
    pub nb: Vec<usize>,
    pub nk: Vec<usize>,
    pub n_params: usize,
    /// PPE (Eq. 19) on the validation samples, one-step-ahead and simulated prediction.
    pub ppe_one_step: Option<f64>,
    pub ppe_simulation: Option<f64>,
    pub aic: Option<f64>,
    pub bic: Option<f64>,
    pub fpe: Option<f64>,
    pub stable: bool,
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

/// JSON has no NaN or infinity: those become `null`.
fn finite(value: f64) -> Option<f64> {
    value.is_finite().then_some(value)
}

impl AnalysisReport {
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
                 whitened row; Bonferroni limit over all submodels",
            ),
            Method::Paper(DecorrelationStructure::Arx) => (
                "paper_arx",
                "partial correlation (Badwe et al. 2009) with ARX decorrelation models chosen by validation PPE; \
                 flagged where the cross-correlation leaves ±3/√N at any lag",
            ),
            Method::Paper(DecorrelationStructure::Fir) => (
                "paper_fir",
                "partial correlation (Badwe et al. 2009) with FIR decorrelation models chosen by validation PPE; \
                 flagged where the cross-correlation leaves ±3/√N at any lag",
            ),
        };
        AnalysisReport {
            method: MethodDto {
                name: name.into(),
                description: description.into(),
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
            flagged,
            findings: analysis.findings.iter().map(finding_dto).collect(),
            extended_model: ModelDto::from(&analysis.extended_model),
            improvement: ImprovementDto {
                held_out: [improvement.held_out.start, improvement.held_out.end],
                outputs: improvement.outputs.iter().map(improvement_dto).collect(),
                closed_loop: closed_loop.map(closed_loop_dto),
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

fn closed_loop_dto(c: &ClosedLoopComparison) -> ClosedLoopDto {
    ClosedLoopDto {
        outputs: c
            .tracking
            .iter()
            .map(|t| TrackingDto {
                output: t.output,
                ise_before: finite(t.before.ise),
                ise_after: finite(t.after.ise),
                iae_before: finite(t.before.iae),
                iae_after: finite(t.after.iae),
                ise_reduction_pct: finite(100.0 * (t.before.ise - t.after.ise) / t.before.ise),
            })
            .collect(),
        submodels: c
            .distances
            .iter()
            .map(|d| DistanceDto {
                submodel: submodel_name(d.output, d.input),
                model: finite(d.model),
                estimate: finite(d.estimate),
            })
            .collect(),
    }
}

fn paper_outcome(structure: &str, outcome: &Result<PaperReport, DetectError>) -> PaperOutcomeDto {
    match outcome {
        Ok(report) => PaperOutcomeDto { structure: structure.into(), result: Some(paper_dto(report)), error: None },
        Err(e) => PaperOutcomeDto { structure: structure.into(), result: None, error: Some(e.to_string()) },
    }
}

fn paper_dto(report: &PaperReport) -> PaperDto {
    PaperDto {
        flagged: report.flagged.iter().map(|&(i, j)| submodel_name(i, j)).collect(),
        max_abs_corr: report.max_abs_corr().iter().map(|row| row.iter().map(|&v| finite(v)).collect()).collect(),
        lag_of_max: report.lag_of_max(),
        correlations: report.submodels.iter().flatten().map(correlation_dto).collect(),
        models: report.models.iter().map(decorrelation_dto).collect(),
        id_rows: [report.id_rows.start, report.id_rows.end],
    }
}

fn correlation_dto(c: &SubmodelCorrelation) -> CorrelationDto {
    CorrelationDto {
        submodel: submodel_name(c.output, c.input),
        lags: c.correlation.lags.clone(),
        values: c.correlation.values.iter().map(|&v| finite(v)).collect(),
        limit: c.limit,
        max_abs: finite(c.max_abs),
        lag_of_max: c.lag_of_max,
        flagged: c.flagged,
        status: match c.status {
            CorrelationStatus::Computed => "computed",
            CorrelationStatus::ZeroResidual => "zero_residual",
            CorrelationStatus::InputNotExcited => "input_not_excited",
        }
        .into(),
    }
}

fn decorrelation_dto(m: &DecorrelationModel) -> DecorrelationDto {
    let chosen = m.chosen_model();
    DecorrelationDto {
        name: m.name.clone(),
        target: m.target.clone(),
        regressors: m.regressors.clone(),
        chosen: m.sweep.chosen,
        a: chosen.a().to_vec(),
        b: chosen.b().to_vec(),
        table: m.sweep.rows.iter().map(sweep_row_dto).collect(),
    }
}

fn sweep_row_dto(row: &SweepRow) -> SweepRowDto {
    SweepRowDto {
        na: row.orders.na,
        nb: row.orders.nb.clone(),
        nk: row.orders.nk.clone(),
        n_params: row.n_params,
        ppe_one_step: finite(row.ppe_one_step),
        ppe_simulation: finite(row.ppe_simulation),
        aic: finite(row.aic),
        bic: finite(row.bic),
        fpe: finite(row.fpe),
        stable: row.stable,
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
