//! The F tests of one output row: each submodel held at the model's against the free fit,
//! with the restricted fits repairing a free fit stuck in a local minimum.

use statrs::distribution::{ContinuousCDF, FisherSnedecor};

use super::{DetectError, SubmodelTest, Verdict};
use crate::detect::structure::refit_shapes_when_held;
use crate::plant::{Perturbation, Submodel};
use crate::reidentify::{FittedRow, RowFitSettings, RowProblem};

/// What a submodel's test compares with: its share of the family's error rate, and the
/// largest gain change a "consistent" verdict may leave unseen.
#[derive(Clone, Copy)]
pub(super) struct TestLimits {
    pub(super) alpha: f64,
    pub(super) max_detectable_gain_change: f64,
    /// How much the variance of the estimates exceeds what least squares on the row's target
    /// assumes: 1, or the Huber correction when the target holds pseudo-observations.
    pub(super) variance_inflation: f64,
}

/// The free fit of the row (repaired where a restricted fit beat it) and the test of each of
/// its submodels.
pub(super) fn test_row(
    problem: &RowProblem<'_>,
    first: FittedRow,
    limits: &TestLimits,
    settings: &RowFitSettings,
) -> Result<(FittedRow, Vec<SubmodelTest>), DetectError> {
    let mut full = first;
    let mut restricted = Vec::with_capacity(problem.model.n_inputs());
    for j in 0..problem.model.n_inputs() {
        if !full.free[j] {
            restricted.push(None);
            continue;
        }
        // Warm from the free fit and cold from a fresh grid: a dead time the free fit missed
        // (a local minimum) is often found once the submodel that compensated for it is held,
        // and then repairs the free fit below. Both always run: a warm fit that clears the
        // submodel says nothing about whether the free fit it started from is the optimum.
        // The tests compare sums: a long record's prediction, as large as the data, is not made.
        let held = problem.fit_best_of_sums(&[j], &[Some(&full.perturbations), None], settings)?;
        // A restricted fit below the free one means the free fit stopped in a local minimum:
        // the restricted optimum is a point of the free fit's space too, so the free fit
        // restarts from it and can only improve. Every statistic stays non-negative and honest.
        if held.rss < full.rss {
            full = problem.fit(&[], Some(&held.perturbations), settings)?;
        }
        restricted.push(Some(held));
    }
    let row_tests = (0..problem.model.n_inputs())
        .map(|j| {
            let Some(held) = restricted[j].take() else {
                return untested(problem.output, j, problem.structure_submodel(j));
            };
            let test = |held: &FittedRow| {
                submodel_test((problem.output, j), problem.structure_submodel(j), &full, held, limits)
            };
            let first = test(&held);
            // Letting the row's second-order shapes move can only lower the restricted fit's
            // sum, so only a flag can change: the search runs for flagged submodels alone.
            if !first.flagged {
                return first;
            }
            test(&refit_shapes_when_held(problem, &[j], held, settings))
        })
        .collect();
    Ok((full, row_tests))
}

fn untested(output: usize, input: usize, structure: &Submodel) -> SubmodelTest {
    SubmodelTest {
        output,
        input,
        tested: false,
        statistic: 0.0,
        dof: (0, 0),
        p_value: 1.0,
        flagged: false,
        verdict: Verdict::NoPath,
        estimate: Perturbation::default(),
        std_error: None,
        detectable_gain_change: f64::NAN,
        structure_test: None,
        structure: structure.clone(),
    }
}

fn submodel_test(
    (output, input): (usize, usize),
    structure: &Submodel,
    full: &FittedRow,
    held: &FittedRow,
    limits: &TestLimits,
) -> SubmodelTest {
    let alpha = limits.alpha;
    let q = full.n_params - held.n_params;
    let denominator_dof = full.n_rows - full.n_params;
    let sigma2 = full.noise_variance();
    let statistic =
        ((held.rss - full.rss).max(0.0) / q as f64) / (sigma2 * limits.variance_inflation).max(f64::MIN_POSITIVE);
    // Both degrees of freedom are positive by construction (q ≥ 2 free parameters per free
    // submodel; the fit refuses rows with fewer samples than parameters + 10).
    let distribution =
        FisherSnedecor::new(q as f64, denominator_dof as f64).expect("positive degrees of freedom by construction");
    let p_value = distribution.sf(statistic);
    let critical = distribution.inverse_cdf(1.0 - alpha);
    let inflation = limits.variance_inflation.sqrt();
    let std_error = full.std_errors[input].map(|se| Perturbation {
        gain_factor: se.gain_factor * inflation,
        tau_factor: se.tau_factor * inflation,
        added_delay: se.added_delay * inflation,
    });
    // A pure gain change Δ moves the statistic by about (Δ/se)²/q: solve for the critical value.
    let detectable_gain_change = std_error.map_or(f64::NAN, |se| se.gain_factor * (q as f64 * critical).sqrt());
    let flagged = p_value < alpha;
    // NaN (no standard error) is no power either.
    let powerful = detectable_gain_change <= limits.max_detectable_gain_change;
    let verdict = match (flagged, powerful) {
        (true, _) => Verdict::Mismatch,
        (false, true) => Verdict::Consistent,
        (false, false) => Verdict::CannotTell,
    };
    SubmodelTest {
        output,
        input,
        tested: true,
        statistic,
        dof: (q, denominator_dof),
        p_value,
        flagged,
        verdict,
        estimate: full.perturbations[input],
        std_error,
        detectable_gain_change,
        structure_test: None,
        structure: structure.clone(),
    }
}
