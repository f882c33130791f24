//! Re-identification of each flagged submodel on the identification samples, and the extended
//! model built from the findings.

use super::cause::{Cause, CauseEvidence, parameter_evidence, ranked_causes};
use super::pmr::{PmrCheck, pmr_check};
use crate::data::Dataset;
use crate::detect::{DetectError, Localisation, LocaliseSettings, SubmodelTest, WhitenedRow, fit_row, row_targets};
use crate::plant::{Perturbation, Submodel, TfMatrix};
use crate::reidentify::ReidentifyError;

/// What is wrong with one flagged submodel.
#[derive(Debug, Clone, PartialEq)]
pub struct Finding {
    /// 0-based output (row).
    pub output: usize,
    /// 0-based input (column).
    pub input: usize,
    /// Significant causes, strongest first.
    pub causes: Vec<Cause>,
    /// Every cause's test, significant or not.
    pub evidence: Vec<CauseEvidence>,
    /// The submodel as the model gives it.
    pub model: Submodel,
    /// The submodel re-identified from the data (in the model's structure, or a richer one when
    /// the cause is `dynamics`).
    pub estimate: Submodel,
    /// The estimate relative to the structure it was fitted in (the model's submodel, or the
    /// second-order shape of a `dynamics` finding).
    pub perturbation: Perturbation,
    /// The standard errors of `perturbation`, where the fit could estimate them.
    pub std_error: Option<Perturbation>,
    /// The same estimate read as a plant-model ratio in frequency.
    pub pmr: Option<PmrCheck>,
}

/// Every finding of `rows` ([`diagnose_rows`]), or the first row's error.
pub fn every_finding(rows: Vec<Result<Vec<Finding>, DetectError>>) -> Result<Vec<Finding>, DetectError> {
    Ok(rows.into_iter().collect::<Result<Vec<_>, _>>()?.into_iter().flatten().collect())
}

/// What the rows diagnosed on the leading samples alone, for the held-out check, could
/// estimate there.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LeadingDiagnosis {
    /// The findings of the rows it could estimate.
    pub findings: Vec<Finding>,
    /// 0-based outputs with flagged submodels whose leading samples were too few to fit.
    pub unestimated: Vec<usize>,
}

impl LeadingDiagnosis {
    /// A row whose leading samples are too few to estimate it on (a record whose first part is
    /// mostly load steps' transients) is left as the model has it and listed as unestimated:
    /// the extension estimated on every sample would be judged on samples it was fitted to.
    /// Any other error is the diagnosis's.
    pub fn from_rows(rows: Vec<Result<Vec<Finding>, DetectError>>) -> Result<Self, DetectError> {
        let mut leading = Self::default();
        for (i, row) in rows.into_iter().enumerate() {
            match row {
                Ok(findings) => leading.findings.extend(findings),
                Err(DetectError::Fit(ReidentifyError::TooFewSamples { .. })) => leading.unestimated.push(i),
                Err(e) => return Err(e),
            }
        }
        Ok(leading)
    }
}

/// Row by row, the finding of each `flagged` submodel (`(output, input)`, 0-based), its row
/// re-identified on the samples `0..n_samples` in the localisation's structure and with its
/// noise model, the submodels the localisation found consistent held at the model's; or why
/// the row's fit failed.
pub fn diagnose_rows(
    dataset: &Dataset,
    model: &TfMatrix,
    localisation: &Localisation,
    flagged: &[(usize, usize)],
    n_samples: usize,
    settings: &LocaliseSettings,
) -> Vec<Result<Vec<Finding>, DetectError>> {
    let targets = row_targets(dataset, model);
    let alpha = localisation.per_test_alpha;
    let diagnose_row = |i: usize, target: &[f64]| -> Result<Vec<Finding>, DetectError> {
        let mut findings = Vec::new();
        // A submodel without a path has nothing to re-identify, whatever a method says of it.
        let flagged: Vec<&SubmodelTest> =
            localisation.tests[i].iter().filter(|t| t.tested && flagged.contains(&(t.output, t.input))).collect();
        if flagged.is_empty() {
            return Ok(findings);
        }
        // The extension keeps the submodels the analysis found consistent, so the flagged ones
        // are estimated with those held at the model's: the free fit's estimate of a flagged
        // submodel leans on the free fit's small moves of the others (in closed loop the
        // inputs move together), and put in place alone it can make the output's prediction
        // worse than the model's. On every sample with nothing held, the localisation's free
        // fit is the estimate already.
        let flagged_inputs: Vec<usize> = flagged.iter().map(|t| t.input).collect();
        let held: Vec<usize> = localisation.tests[i]
            .iter()
            .filter(|t| t.tested && !flagged_inputs.contains(&t.input))
            .map(|t| t.input)
            .collect();
        let full = &localisation.rows[i];
        let fit = if n_samples == dataset.n_samples() && held.is_empty() {
            full.clone()
        } else {
            // The same noise model as the localisation's: a prediction-error fit.
            let mut row = WhitenedRow::new(
                &localisation.noise_models[i],
                target,
                &dataset.u,
                &localisation.residuals,
                &localisation.judged(dataset),
                &localisation.load_steps.level_breaks(),
            );
            row.rows = row.rows.within(0..n_samples);
            let structure = held.iter().fold(localisation.structure.clone(), |structure, &j| {
                // The model's own submodel passed the same validation when the model was built.
                structure.with_submodel(i, j, model.submodel(i, j).clone()).expect("the model's submodel is valid")
            });
            fit_row(&row, model, &structure, i, &held, Some(&full.perturbations), &settings.fit)?
        };
        for test in flagged {
            let j = test.input;
            let perturbation = fit.perturbations[j];
            let std_error = fit.std_errors[j];
            // A path the model lacks has no parameters of the model's to compare with.
            let has_path = !matches!(model.submodel(i, j), Submodel::Zero);
            let mut evidence = std_error
                .filter(|_| has_path)
                .map(|se| parameter_evidence(&perturbation, &se, alpha))
                .unwrap_or_default();
            let dynamics =
                test.structure_test.filter(|_| &test.structure != model.submodel(i, j)).map(|t| CauseEvidence {
                    cause: Cause::Dynamics,
                    statistic: t.statistic,
                    p_value: t.p_value,
                    significant: t.significant,
                });
            let causes = ranked_causes(&evidence, dynamics.as_ref());
            evidence.extend(dynamics);
            let estimate = test.structure.perturbed(&perturbation).unwrap_or_else(|_| test.structure.clone());
            let pmr = pmr_check(model.submodel(i, j), &estimate, model.ts());
            findings.push(Finding {
                output: i,
                input: j,
                causes,
                evidence,
                model: model.submodel(i, j).clone(),
                estimate,
                perturbation,
                std_error,
                pmr,
            });
        }
        Ok(findings)
    };
    targets.iter().enumerate().map(|(i, target)| diagnose_row(i, target)).collect()
}

/// The model with every finding's estimate in place of the submodel it names.
pub fn extended_model(model: &TfMatrix, findings: &[Finding]) -> TfMatrix {
    findings.iter().fold(model.clone(), |extended, f| {
        // Estimates are built by `perturbed`, which validates them, so replacing cannot fail;
        // keeping the model's submodel is the safe answer if it ever did.
        extended.with_submodel(f.output, f.input, f.estimate.clone()).unwrap_or(extended)
    })
}
