//! The default localisation: one likelihood-ratio (F) test per submodel on the structured
//! re-identification of its output row, with a family-wise error rate held over all m×n tests.
//!
//! For submodel `Gij` the row is fitted twice: with every submodel free in the model's own
//! structure, and with `Gij` held at the model's value. If `Gij` is right, the second fit loses
//! only noise, and `F = (ΔRSS/q) / (RSS/(N−p))` follows an F(q, N−p) distribution; a mismatch at
//! another submodel of the row is absorbed by that submodel's own free parameters in both fits,
//! so it cannot raise `Gij`'s statistic. Bonferroni over the m×n tests keeps the chance of any
//! false alarm at or below `family_alpha`.

use rayon::prelude::*;
use statrs::distribution::{ContinuousCDF, FisherSnedecor};

use super::reidentify::{FittedRow, ReidentifyError, RowFitSettings, RowProblem, submodel_response};
use super::structure::{StructureTest, enrich_row};
use crate::data::Dataset;
use crate::plant::{Perturbation, Submodel, TfMatrix};
use crate::signal::Signals;

#[derive(Debug, Clone, PartialEq)]
pub struct LocaliseSettings {
    /// Probability of flagging anything when the model is right (family-wise, all submodels).
    pub family_alpha: f64,
    pub fit: RowFitSettings,
}

impl Default for LocaliseSettings {
    fn default() -> Self {
        Self { family_alpha: 0.01, fit: RowFitSettings::default() }
    }
}

/// The test of one submodel.
#[derive(Debug, Clone, PartialEq)]
pub struct SubmodelTest {
    /// 0-based output (row) and input (column).
    pub output: usize,
    pub input: usize,
    /// `false` for a submodel without a path in the model: nothing to test.
    pub tested: bool,
    pub statistic: f64,
    /// Numerator and denominator degrees of freedom.
    pub dof: (usize, usize),
    pub p_value: f64,
    pub flagged: bool,
    /// The submodel's re-identified perturbation (free fit of the whole row) and its standard
    /// errors.
    pub estimate: Perturbation,
    pub std_error: Option<Perturbation>,
    /// The smallest gain change (as a fraction of the model's gain) this test would flag at this
    /// excitation and noise: what "consistent with the data" is worth.
    pub detectable_gain_change: f64,
    /// Whether the model's structure could express what the data show for this submodel.
    pub structure_test: Option<StructureTest>,
    /// The submodel `estimate` perturbs: the model's, or a richer one when `structure_test`
    /// found dynamics the model's structure cannot express.
    pub structure: Submodel,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Localisation {
    /// `tests[i][j]` is the test of `Gij` (0-based).
    pub tests: Vec<Vec<SubmodelTest>>,
    pub per_test_alpha: f64,
    pub family_alpha: f64,
    /// The free fit of each output row.
    pub rows: Vec<FittedRow>,
    /// The model with the richer submodels the structure tests called for: what `rows` and
    /// every `estimate` are relative to.
    pub structure: TfMatrix,
}

impl Localisation {
    /// `(output, input)` pairs, 0-based, row by row.
    pub fn flagged(&self) -> Vec<(usize, usize)> {
        self.tests.iter().flatten().filter(|t| t.flagged).map(|t| (t.output, t.input)).collect()
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum DetectError {
    #[error("the data have {found} {field}, the model has {expected}")]
    Dimension { field: &'static str, expected: usize, found: usize },
    #[error(transparent)]
    Fit(#[from] ReidentifyError),
    #[error("{field}: {reason}")]
    Setting { field: &'static str, reason: String },
}

impl DetectError {
    pub fn field(&self) -> &'static str {
        match self {
            DetectError::Dimension { field, .. } | DetectError::Setting { field, .. } => field,
            DetectError::Fit(_) => "dataset",
        }
    }
}

/// `ym` of the dataset, or the model's simulation from `u` when the dataset has none.
pub fn model_predictions(dataset: &Dataset, model: &TfMatrix) -> Signals {
    dataset.ym.clone().unwrap_or_else(|| model.discretise().simulate(&dataset.u))
}

/// Checks that the dataset and the model have the same inputs and outputs.
pub fn check_dimensions(dataset: &Dataset, model: &TfMatrix) -> Result<(), DetectError> {
    if dataset.n_inputs() != model.n_inputs() {
        return Err(DetectError::Dimension { field: "inputs", expected: model.n_inputs(), found: dataset.n_inputs() });
    }
    if dataset.n_outputs() != model.n_outputs() {
        return Err(DetectError::Dimension {
            field: "outputs",
            expected: model.n_outputs(),
            found: dataset.n_outputs(),
        });
    }
    Ok(())
}

/// What the submodels of each row must explain together: `e_i + Σ_j G_ij u_j` (equal to `y_i`
/// when `ym` is the model's own simulation, but honest to an uploaded `ym` otherwise).
pub fn row_targets(dataset: &Dataset, model: &TfMatrix) -> Vec<Vec<f64>> {
    // Without an uploaded `ym` the model's simulation is both `ym` and `Σ_j G_ij u_j`.
    let Some(ym) = &dataset.ym else { return dataset.y.channels().to_vec() };
    (0..model.n_outputs())
        .map(|i| {
            let mut target: Vec<f64> = dataset.y.channel(i).iter().zip(ym.channel(i)).map(|(y, m)| y - m).collect();
            // Submodel by submodel: a transfer function per path is cheaper to run than the
            // state-space realisation of the whole matrix, and gives the same sum.
            for j in 0..model.n_inputs() {
                let nominal = submodel_response(model.submodel(i, j), model.ts(), dataset.u.channel(j));
                for (t, x) in target.iter_mut().zip(&nominal) {
                    *t += x;
                }
            }
            target
        })
        .collect()
}

/// Tests every submodel of `model` against `dataset`.
pub fn localise(dataset: &Dataset, model: &TfMatrix, settings: &LocaliseSettings) -> Result<Localisation, DetectError> {
    check_dimensions(dataset, model)?;
    if !(settings.family_alpha > 0.0 && settings.family_alpha < 1.0) {
        return Err(DetectError::Setting {
            field: "family_alpha",
            reason: format!("must lie strictly between 0 and 1, got {}", settings.family_alpha),
        });
    }
    let n_tests = model.n_outputs() * model.n_inputs();
    let per_test_alpha = settings.family_alpha / n_tests as f64;
    let targets = row_targets(dataset, model);
    // Each row's fits read only that row's submodels, so the rows are fitted side by side on
    // the work-stealing pool; results (and the first error) are taken in row order.
    let fitted: Vec<Result<RowOutcome, DetectError>> = targets
        .par_iter()
        .enumerate()
        .map(|(i, target)| localise_row(dataset, model, i, target, per_test_alpha, &settings.fit))
        .collect();
    let mut tests = Vec::with_capacity(model.n_outputs());
    let mut rows = Vec::with_capacity(model.n_outputs());
    let mut structure = model.clone();
    for (i, outcome) in fitted.into_iter().enumerate() {
        let RowOutcome { tests: row_tests, full, enriched } = outcome?;
        for (j, sub) in enriched.into_iter().enumerate().flat_map(|(j, sub)| sub.map(|s| (j, s))) {
            // The enriched shapes are valid submodels by construction (enrich_row built them
            // through `with_submodel`).
            structure = structure.with_submodel(i, j, sub).expect("validated by enrich_row");
        }
        tests.push(row_tests);
        rows.push(full);
    }
    Ok(Localisation { tests, per_test_alpha, family_alpha: settings.family_alpha, rows, structure })
}

/// What the tests of one output row found.
struct RowOutcome {
    tests: Vec<SubmodelTest>,
    full: FittedRow,
    /// Per input, the richer submodel the structure test chose, if any.
    enriched: Vec<Option<Submodel>>,
}

/// The free fit of row `i`, its tests, and, when the structure test finds dynamics the model's
/// structure cannot express, the tests again in the enriched structure.
fn localise_row(
    dataset: &Dataset,
    model: &TfMatrix,
    i: usize,
    target: &[f64],
    per_test_alpha: f64,
    settings: &RowFitSettings,
) -> Result<RowOutcome, DetectError> {
    let problem = RowProblem::new(model, i, target, &dataset.u, 0..dataset.n_samples());
    let first = problem.fit(&[], None, settings)?;
    // The restricted fits of the tests also repair a free fit stuck in a local minimum, so the
    // structure is judged on the repaired fit: a local minimum's leftover is not a shape the
    // model cannot express.
    let (full, row_tests) = test_row(&problem, first, per_test_alpha, settings)?;
    let (row_structure, enriched) = enrich_row(&problem, full.clone(), per_test_alpha, settings)?;
    let model_row = &model.submodels()[i];
    let (full, mut row_tests, changed) = if row_structure.submodels == *model_row {
        (full, row_tests, vec![None; model_row.len()])
    } else {
        let mut structure = model.clone();
        for (j, sub) in row_structure.submodels.iter().enumerate() {
            // The enriched shapes are valid submodels by construction (enrich_row built them
            // through `with_submodel`).
            structure = structure.with_submodel(i, j, sub.clone()).expect("validated by enrich_row");
        }
        let (full, row_tests) = test_row(&problem.with_structure(&structure), enriched, per_test_alpha, settings)?;
        (full, row_tests, row_structure.submodels.iter().cloned().map(Some).collect())
    };
    for (test, structure_test) in row_tests.iter_mut().zip(&row_structure.tests) {
        test.structure_test = *structure_test;
    }
    Ok(RowOutcome { tests: row_tests, full, enriched: changed })
}

fn test_row(
    problem: &RowProblem<'_>,
    first: FittedRow,
    per_test_alpha: f64,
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
        let held = problem.fit_best_of(&[j], &[Some(&full.perturbations), None], settings)?;
        // A restricted fit below the free one means the free fit stopped in a local minimum:
        // the restricted optimum is a point of the free fit's space too, so the free fit
        // restarts from it and can only improve. Every statistic stays non-negative and honest.
        if held.rss < full.rss {
            full = problem.fit(&[], Some(&held.perturbations), settings)?;
        }
        restricted.push(Some(held));
    }
    let row_tests = (0..problem.model.n_inputs())
        .map(|j| match &restricted[j] {
            None => untested(problem.output, j, problem.structure_submodel(j)),
            Some(held) => {
                submodel_test((problem.output, j), problem.structure_submodel(j), &full, held, per_test_alpha)
            }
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
    alpha: f64,
) -> SubmodelTest {
    let q = full.n_params - held.n_params;
    let denominator_dof = full.n_rows - full.n_params;
    let sigma2 = full.noise_variance();
    let statistic = ((held.rss - full.rss).max(0.0) / q as f64) / sigma2.max(f64::MIN_POSITIVE);
    // Both degrees of freedom are positive by construction (q ≥ 2 free parameters per free
    // submodel; the fit refuses rows with fewer samples than parameters + 10).
    let distribution =
        FisherSnedecor::new(q as f64, denominator_dof as f64).expect("positive degrees of freedom by construction");
    let p_value = distribution.sf(statistic);
    let critical = distribution.inverse_cdf(1.0 - alpha);
    let std_error = full.std_errors[input];
    // A pure gain change Δ moves the statistic by about (Δ/se)²/q: solve for the critical value.
    let detectable_gain_change = std_error.map_or(f64::NAN, |se| se.gain_factor * (q as f64 * critical).sqrt());
    SubmodelTest {
        output,
        input,
        tested: true,
        statistic,
        dof: (q, denominator_dof),
        p_value,
        flagged: p_value < alpha,
        estimate: full.perturbations[input],
        std_error,
        detectable_gain_change,
        structure_test: None,
        structure: structure.clone(),
    }
}
