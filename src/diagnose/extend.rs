//! Re-identification of each flagged submodel on the identification samples, and the extended
//! model built from the findings.

use super::cause::{Cause, CauseEvidence, dynamics_test, parameter_evidence, ranked_causes};
use crate::data::Dataset;
use crate::detect::{DetectError, FittedRow, LocaliseSettings, Localisation, RowProblem, row_targets};
use crate::plant::{Perturbation, Rational, Submodel, TfMatrix};

/// What is wrong with one flagged submodel.
#[derive(Debug, Clone, PartialEq)]
pub struct Finding {
    /// 0-based output (row) and input (column).
    pub output: usize,
    pub input: usize,
    /// Significant causes, strongest first.
    pub causes: Vec<Cause>,
    pub evidence: Vec<CauseEvidence>,
    /// The submodel as the model gives it.
    pub model: Submodel,
    /// The submodel re-identified from the data (in the model's structure, or a richer one when
    /// the cause is `dynamics`).
    pub estimate: Submodel,
    /// The estimate relative to the model, with standard errors (model structure).
    pub perturbation: Perturbation,
    pub std_error: Option<Perturbation>,
}

/// Second-to-first time-constant ratios tried for a second-order lag where a first-order one
/// cannot express the response; `0` is the first-order structure itself.
const SECOND_ORDER_RATIOS: [f64; 6] = [0.1, 0.2, 0.35, 0.5, 0.75, 1.0];

pub(super) fn diagnose_flagged(
    dataset: &Dataset,
    model: &TfMatrix,
    localisation: &Localisation,
    n_identification: usize,
    settings: &LocaliseSettings,
) -> Result<Vec<Finding>, DetectError> {
    let targets = row_targets(dataset, model);
    let alpha = localisation.per_test_alpha;
    let mut findings = Vec::new();
    for (i, target) in targets.iter().enumerate() {
        let flagged: Vec<usize> = localisation.tests[i].iter().filter(|t| t.flagged).map(|t| t.input).collect();
        if flagged.is_empty() {
            continue;
        }
        let problem = RowProblem::new(model, i, target, &dataset.u, 0..n_identification);
        let start = &localisation.rows[i].perturbations;
        let fit = problem.fit(&[], Some(start), &settings.fit)?;
        let residual: Vec<f64> = target.iter().zip(&fit.prediction).map(|(t, p)| t - p).collect();
        for &j in &flagged {
            findings.push(finding(dataset, model, &problem, &fit, &residual[..n_identification], j, alpha, settings)?);
        }
    }
    Ok(findings)
}

#[allow(clippy::too_many_arguments)]
fn finding(
    dataset: &Dataset,
    model: &TfMatrix,
    problem: &RowProblem<'_>,
    fit: &FittedRow,
    residual: &[f64],
    j: usize,
    alpha: f64,
    settings: &LocaliseSettings,
) -> Result<Finding, DetectError> {
    let i = problem.output;
    let nominal = model.submodel(i, j).clone();
    let perturbation = fit.perturbations[j];
    let std_error = fit.std_errors[j];
    let evidence = std_error.map(|se| parameter_evidence(&perturbation, &se, alpha)).unwrap_or_default();
    let delay_samples = ((nominal.delay() + perturbation.added_delay) / model.ts()).floor().max(0.0) as usize;
    let dynamics = dynamics_test(residual, &dataset.u, j, delay_samples, alpha);
    let causes = ranked_causes(&evidence, dynamics.as_ref());
    let structured = nominal.perturbed(&perturbation).unwrap_or_else(|_| nominal.clone());
    let estimate = match (&dynamics, &nominal) {
        (Some(d), Submodel::Fopdt(f)) if d.significant && f.tau > 0.0 => {
            second_order_estimate(problem, fit, j, f.gain, f.tau, f.delay, settings)?.unwrap_or(structured)
        }
        _ => structured,
    };
    let mut all_evidence = evidence;
    all_evidence.extend(dynamics);
    Ok(Finding {
        output: i,
        input: j,
        causes,
        evidence: all_evidence,
        model: nominal,
        estimate,
        perturbation,
        std_error,
    })
}

/// The best second-order-plus-dead-time lag for submodel `j`, if one fits the identification
/// samples better than the first-order structure.
fn second_order_estimate(
    problem: &RowProblem<'_>,
    first_order: &FittedRow,
    j: usize,
    gain: f64,
    tau: f64,
    delay: f64,
    settings: &LocaliseSettings,
) -> Result<Option<Submodel>, DetectError> {
    let mut best: Option<(f64, Submodel)> = None;
    for ratio in SECOND_ORDER_RATIOS {
        let (tau1, tau2) = (tau / (1.0 + ratio), tau * ratio / (1.0 + ratio));
        let shape = Submodel::Rational(Rational { num: vec![gain], den: vec![tau1 * tau2, tau1 + tau2, 1.0], delay });
        // A candidate shape the model cannot hold (it cannot fail for a positive lag) is skipped.
        let Ok(candidate_model) = problem.model.with_submodel(problem.output, j, shape.clone()) else { continue };
        let candidate = problem.with_model(&candidate_model);
        let mut start = first_order.perturbations.clone();
        start[j] = Perturbation { tau_factor: 1.0, ..first_order.perturbations[j] };
        let fit = candidate.fit(&[], None, &settings.fit)?;
        let fit = match candidate.fit(&[], Some(&start), &settings.fit) {
            Ok(warm) if warm.rss < fit.rss => warm,
            _ => fit,
        };
        if fit.rss < first_order.rss && best.as_ref().is_none_or(|(rss, _)| fit.rss < *rss) {
            if let Ok(estimate) = shape.perturbed(&fit.perturbations[j]) {
                best = Some((fit.rss, estimate));
            }
        }
    }
    Ok(best.map(|(_, estimate)| estimate))
}

/// The model with every finding's estimate in place of the submodel it names.
pub(super) fn extended_model(model: &TfMatrix, findings: &[Finding]) -> TfMatrix {
    findings.iter().fold(model.clone(), |extended, f| {
        // Estimates are built by `perturbed`, which validates them, so replacing cannot fail;
        // keeping the model's submodel is the safe answer if it ever did.
        extended.with_submodel(f.output, f.input, f.estimate.clone()).unwrap_or(extended)
    })
}
