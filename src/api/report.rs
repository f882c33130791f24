//! The analysis report on the wire: what `POST /api/v1/analyses` finally holds and what
//! `mpmscope analyze` prints. DESIGN.md's contract fixes `flagged`, `findings`,
//! `extended_model` and `improvement`; the rest explains how they were reached.

use serde::Serialize;
use utoipa::ToSchema;

use super::wire::{ModelDto, SubmodelDto};
use crate::detect::SubmodelTest;
use crate::diagnose::{Analysis, CauseEvidence, Finding, OutputImprovement};
use crate::plant::Perturbation;

/// Name of the default method in reports and requests.
pub const DEFAULT_METHOD: &str = "structured";

#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct AnalysisReport {
    /// Which method and limits produced `flagged`.
    pub method: MethodDto,
    /// Submodels the default method calls mismatched, `Gij` (output i, input j, 1-based).
    pub flagged: Vec<String>,
    /// One per flagged submodel: the causes and the re-identified submodel.
    pub findings: Vec<FindingDto>,
    /// The model with the findings applied, in the same JSON form as any model.
    pub extended_model: ModelDto,
    /// Held-out residuals before and after the extension.
    pub improvement: ImprovementDto,
    /// The test of every submodel, row by row.
    pub submodels: Vec<SubmodelTestDto>,
    /// What a report with nothing flagged is worth: the smallest gain change the data could
    /// have revealed, per submodel.
    pub consistency: ConsistencyDto,
    pub data: DataDto,
}

#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct MethodDto {
    pub name: String,
    pub description: String,
    /// Probability of any false alarm over all submodels when the model is right.
    pub family_alpha: f64,
    /// Level of each submodel's test (Bonferroni: family_alpha / number of submodels).
    pub per_test_alpha: f64,
}

/// A submodel's structural perturbation: the plant's `Gij` is the model's with its gain ×
/// `gain_factor`, its time constants × `tau_factor` and `added_delay` more dead time.
#[derive(Debug, Clone, Copy, Serialize, ToSchema)]
pub struct PerturbationDto {
    pub gain_factor: f64,
    pub tau_factor: f64,
    pub added_delay: f64,
}

impl From<&Perturbation> for PerturbationDto {
    fn from(p: &Perturbation) -> Self {
        Self { gain_factor: p.gain_factor, tau_factor: p.tau_factor, added_delay: p.added_delay }
    }
}

#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct SubmodelTestDto {
    pub submodel: String,
    pub output: usize,
    pub input: usize,
    /// `false` when the model has no path here (nothing to test).
    pub tested: bool,
    /// F statistic of holding the submodel at the model's value.
    pub statistic: f64,
    pub dof: [usize; 2],
    pub p_value: f64,
    pub flagged: bool,
    /// Re-identified from all samples, relative to the model.
    pub estimate: PerturbationDto,
    pub std_error: Option<PerturbationDto>,
    /// Smallest relative gain change (percent) this test would have flagged.
    pub detectable_gain_change_pct: Option<f64>,
}

#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct EvidenceDto {
    pub cause: String,
    pub statistic: f64,
    pub p_value: f64,
    pub significant: bool,
}

#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct FindingDto {
    pub submodel: String,
    pub output: usize,
    pub input: usize,
    /// Significant causes, strongest first: `gain`, `time_constant`, `delay`, `dynamics`.
    pub causes: Vec<String>,
    /// The submodel as the model gives it.
    pub model: SubmodelDto,
    /// The submodel re-identified from the identification samples.
    pub estimate: SubmodelDto,
    /// The estimate relative to the model, with standard errors.
    pub perturbation: PerturbationDto,
    pub std_error: Option<PerturbationDto>,
    pub evidence: Vec<EvidenceDto>,
}

#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct ImprovementDto {
    /// First and one-past-last held-out sample.
    pub held_out: [usize; 2],
    pub outputs: Vec<OutputImprovementDto>,
}

#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct OutputImprovementDto {
    pub output: usize,
    pub residual_variance_before: f64,
    pub residual_variance_after: f64,
    pub reduction_pct: f64,
    pub ppe_before: f64,
    pub ppe_after: f64,
}

#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct ConsistencyDto {
    /// Nothing flagged.
    pub consistent: bool,
    pub message: String,
    /// Largest of the per-submodel smallest detectable gain changes (percent).
    pub detectable_gain_change_pct: Option<f64>,
}

#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct DataDto {
    pub n_samples: usize,
    /// Samples `0..n_identification` estimated the findings; the rest judged them.
    pub n_identification: usize,
}

pub fn submodel_name(output: usize, input: usize) -> String {
    format!("G{}{}", output + 1, input + 1)
}

/// Finite numbers only on the wire: JSON has no NaN, so an undefined value is `None`.
fn finite(value: f64) -> Option<f64> {
    value.is_finite().then_some(value)
}

impl AnalysisReport {
    pub fn new(analysis: &Analysis, n_samples: usize) -> Self {
        let localisation = &analysis.localisation;
        let submodels: Vec<SubmodelTestDto> = localisation.tests.iter().flatten().map(test_dto).collect();
        let flagged = localisation.flagged().into_iter().map(|(i, j)| submodel_name(i, j)).collect::<Vec<_>>();
        let detectable = submodels.iter().filter_map(|s| s.detectable_gain_change_pct).reduce(f64::max);
        let consistent = flagged.is_empty();
        let message = match (consistent, detectable) {
            (true, Some(d)) => format!(
                "the model is consistent with the data at the excitation present: no submodel's gain is off by \
                 {d:.2} % or more (the largest change these data could have missed)"
            ),
            (true, None) => "the model is consistent with the data, but no submodel could be tested".to_string(),
            (false, _) => format!("{} submodel(s) contradict the data", flagged.len()),
        };
        Self {
            method: MethodDto {
                name: DEFAULT_METHOD.into(),
                description: "structured re-identification of each output row (gain factor, time-constant factor, \
                              added dead time per submodel); one F test per submodel of holding it at the model's \
                              value; Bonferroni limit over all submodels"
                    .into(),
                family_alpha: localisation.family_alpha,
                per_test_alpha: localisation.per_test_alpha,
            },
            flagged,
            findings: analysis.findings.iter().map(finding_dto).collect(),
            extended_model: ModelDto::from(&analysis.extended_model),
            improvement: ImprovementDto {
                held_out: [analysis.improvement.held_out.start, analysis.improvement.held_out.end],
                outputs: analysis.improvement.outputs.iter().map(improvement_dto).collect(),
            },
            submodels,
            consistency: ConsistencyDto { consistent, message, detectable_gain_change_pct: detectable },
            data: DataDto { n_samples, n_identification: analysis.n_identification },
        }
    }
}

fn test_dto(t: &SubmodelTest) -> SubmodelTestDto {
    SubmodelTestDto {
        submodel: submodel_name(t.output, t.input),
        output: t.output + 1,
        input: t.input + 1,
        tested: t.tested,
        statistic: t.statistic,
        dof: [t.dof.0, t.dof.1],
        p_value: t.p_value,
        flagged: t.flagged,
        estimate: PerturbationDto::from(&t.estimate),
        std_error: t.std_error.as_ref().map(PerturbationDto::from),
        detectable_gain_change_pct: finite(100.0 * t.detectable_gain_change),
    }
}

fn evidence_dto(e: &CauseEvidence) -> EvidenceDto {
    EvidenceDto { cause: e.cause.as_str().into(), statistic: e.statistic, p_value: e.p_value, significant: e.significant }
}

fn finding_dto(f: &Finding) -> FindingDto {
    FindingDto {
        submodel: submodel_name(f.output, f.input),
        output: f.output + 1,
        input: f.input + 1,
        causes: f.causes.iter().map(|c| c.as_str().to_string()).collect(),
        model: SubmodelDto::from(&f.model),
        estimate: SubmodelDto::from(&f.estimate),
        perturbation: PerturbationDto::from(&f.perturbation),
        std_error: f.std_error.as_ref().map(PerturbationDto::from),
        evidence: f.evidence.iter().map(evidence_dto).collect(),
    }
}

fn improvement_dto(o: &OutputImprovement) -> OutputImprovementDto {
    OutputImprovementDto {
        output: o.output,
        residual_variance_before: o.residual_variance_before,
        residual_variance_after: o.residual_variance_after,
        reduction_pct: o.reduction_pct,
        ppe_before: o.ppe_before,
        ppe_after: o.ppe_after,
    }
}

/// The report on `analysis` as JSON (what the service stores and the CLI prints).
pub fn report_json(analysis: &Analysis, n_samples: usize) -> serde_json::Value {
    // Serialising plain structs of numbers and strings cannot fail.
    serde_json::to_value(AnalysisReport::new(analysis, n_samples)).expect("report serialises")
}

