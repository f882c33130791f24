//! The default localisation: one likelihood-ratio (F) test per submodel on the structured
//! re-identification of its output row, with a family-wise error rate held over all m×n tests.
//!
//! For submodel `Gij` the row is fitted twice: with every submodel free in the model's own
//! structure, and with `Gij` held at the model's value. If `Gij` is right, the second fit loses
//! only noise, and `F = (ΔRSS/q) / (RSS/(N−p))` follows an F(q, N−p) distribution; a mismatch at
//! another submodel of the row is absorbed by that submodel's own free parameters in both fits,
//! so it cannot raise `Gij`'s statistic. Bonferroni over the m×n tests keeps the chance of any
//! false alarm at or below `family_alpha`.
//!
//! The rows are fitted and tested on data whitened by each output's noise model (the
//! prediction-error fit, consistent in closed loop); a whitened row whose errors are
//! heavy-tailed (a load that steps) is fitted and tested as Huber's M-estimate instead. The
//! method and its reasons are in docs/closed-loop-noise.md.
//!
//! The room's files: the rows' data and fit in `rows`, the noise models in `noise`, the F tests
//! in `f_test`, Huber's M-estimate in `robust`.

use std::borrow::Cow;

use rayon::prelude::*;

use super::structure::{StructureTest, enrich_row};
use crate::data::Dataset;
use crate::ident::{NoiseModel, NoiseModelSettings, fit_noise_model};
use crate::plant::{Perturbation, Submodel, TfMatrix};
use crate::reidentify::{FittedRow, ReidentifyError, RowFitSettings, RowProblem};
use crate::signal::{Samples, Signals};

mod f_test;
mod noise;
mod robust;
mod rows;
mod steps;

use f_test::{TestLimits, test_row};
use noise::{NoiseRounds, noise_models};
use robust::{RobustRow, sum_of_squares};
pub(crate) use rows::demeaned_difference;
use rows::with_enriched_row;
pub use rows::{
    ModelPrediction, WhitenedRow, check_dimensions, checked_predictions, fit_row, model_predictions, row_targets,
};
pub use steps::LoadSteps;
use steps::SetpointMoves;

/// How the localisation fits and tests each output row.
#[derive(Debug, Clone, PartialEq)]
pub struct LocaliseSettings {
    /// Probability of flagging anything when the model is right (family-wise, all submodels).
    pub family_alpha: f64,
    /// The nonlinear fit of each row.
    pub fit: RowFitSettings,
    /// The search for each row's noise model; `None` fits output error (white noise assumed).
    pub noise_model: Option<NoiseModelSettings>,
    /// A submodel the data do not contradict is still "cannot tell" when its test could not
    /// see a gain change smaller than this fraction of the model's gain.
    pub max_detectable_gain_change: f64,
}

impl Default for LocaliseSettings {
    fn default() -> Self {
        Self {
            family_alpha: 0.01,
            fit: RowFitSettings::default(),
            noise_model: Some(NoiseModelSettings::default()),
            max_detectable_gain_change: 0.2,
        }
    }
}

/// Rounds of (noise model from the residuals, fit of the whitened row) before the tests: the
/// first noise model comes from an output-error fit, which a load disturbance biases; one
/// refit on whitened data removes most of that bias from the residuals the final model sees.
const NOISE_MODEL_ROUNDS: usize = 2;

/// What the data say of one submodel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// The data contradict the model's submodel (flagged).
    Mismatch,
    /// The data do not contradict it, and would have shown a gain change of the settings'
    /// `max_detectable_gain_change`.
    Consistent,
    /// Not contradicted, but the test could not have seen a change that size: too little
    /// excitation or too much noise. Not a sign the submodel is right.
    CannotTell,
    /// Neither the model nor the structure has a path here: nothing to test.
    NoPath,
}

/// The test of one submodel.
#[derive(Debug, Clone, PartialEq)]
pub struct SubmodelTest {
    /// 0-based output (row).
    pub output: usize,
    /// 0-based input (column).
    pub input: usize,
    /// `false` for a submodel without a path in the model: nothing to test.
    pub tested: bool,
    /// `F = (ΔRSS/q) / (RSS/(N−p))` of holding the submodel at the model's.
    pub statistic: f64,
    /// Numerator and denominator degrees of freedom.
    pub dof: (usize, usize),
    /// The statistic's p-value under `F(q, N−p)`.
    pub p_value: f64,
    /// Whether the p-value is below the per-test level: the data contradict the submodel.
    pub flagged: bool,
    /// What the test says of the submodel.
    pub verdict: Verdict,
    /// The submodel's re-identified perturbation (free fit of the whole row) and its standard
    /// errors.
    pub estimate: Perturbation,
    /// The standard errors of `estimate`, where the fit could estimate them.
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

/// What the localisation found: every submodel's test, with the fits and noise models behind
/// them.
#[derive(Debug, Clone, PartialEq)]
pub struct Localisation {
    /// `tests[i][j]` is the test of `Gij` (0-based).
    pub tests: Vec<Vec<SubmodelTest>>,
    /// Each test's level: `family_alpha` over the number of submodels (Bonferroni).
    pub per_test_alpha: f64,
    /// The chance of any false alarm when the model is right.
    pub family_alpha: f64,
    /// The free fit of each output row, on its whitened data.
    pub rows: Vec<FittedRow>,
    /// The noise model of each output row that the fits and tests whiten with.
    pub noise_models: Vec<NoiseModel>,
    /// Every output's residual `y − Σ_j G'_ij u_j` at the free fits' estimates, over every
    /// sample: what the noise models' cross terms read.
    pub residuals: Vec<Vec<f64>>,
    /// The model with the richer submodels the structure tests called for: what `rows` and
    /// every `estimate` are relative to.
    pub structure: TfMatrix,
    /// The steps of an unmeasured load the fits and tests left out, with a level after each.
    pub load_steps: LoadSteps,
}

impl Localisation {
    /// The samples of `dataset` the fits and tests read: the recorded ones outside the load
    /// steps' transients.
    pub fn judged(&self, dataset: &Dataset) -> Samples {
        self.load_steps.judged(&dataset.recorded())
    }

    /// `(output, input)` pairs, 0-based, row by row.
    pub fn flagged(&self) -> Vec<(usize, usize)> {
        self.tests.iter().flatten().filter(|t| t.flagged).map(|t| (t.output, t.input)).collect()
    }
}

/// Why a detection method could not run on the data.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum DetectError {
    /// A count does not match: the data's inputs or outputs against the model's, or a
    /// setting's rows or columns against them.
    #[error("the data have {found} {field}, the model has {expected}")]
    Dimension {
        /// `inputs`, `outputs`, or the setting at fault.
        field: &'static str,
        /// The count the model calls for.
        expected: usize,
        /// The count given.
        found: usize,
    },
    /// A row could not be fitted.
    #[error(transparent)]
    Fit(#[from] ReidentifyError),
    /// The model's prediction of the data is not a number throughout.
    #[error("{0}")]
    Unpredictable(String),
    /// A setting is out of its range, or does not suit the data.
    #[error("{field}: {reason}")]
    Setting {
        /// The setting.
        field: &'static str,
        /// What is wrong with it.
        reason: String,
    },
}

impl DetectError {
    /// The name of the field at fault, for error bodies (`dataset` when a row cannot be fitted).
    pub fn field(&self) -> &'static str {
        match self {
            DetectError::Dimension { field, .. } | DetectError::Setting { field, .. } => field,
            DetectError::Fit(_) => "dataset",
            DetectError::Unpredictable(_) => "model",
        }
    }
}

/// Tests every submodel of `model` against `dataset`.
pub fn localise(dataset: &Dataset, model: &TfMatrix, settings: &LocaliseSettings) -> Result<Localisation, DetectError> {
    localise_reporting(dataset, model, settings, &|| {})
}

/// [`localise`], calling `row_tested` as the tests of each output row are done (on the pool's
/// threads, in any order), so that a caller can tell how far it has got.
pub fn localise_reporting(
    dataset: &Dataset,
    model: &TfMatrix,
    settings: &LocaliseSettings,
    row_tested: &(dyn Fn() + Sync),
) -> Result<Localisation, DetectError> {
    check_dimensions(dataset, model)?;
    if !(settings.family_alpha > 0.0 && settings.family_alpha < 1.0) {
        return Err(DetectError::Setting {
            field: "family_alpha",
            reason: format!("must lie strictly between 0 and 1, got {}", settings.family_alpha),
        });
    }
    let record = Record {
        targets: row_targets(dataset, model),
        recorded: dataset.recorded(),
        setpoints: SetpointMoves::new(&dataset.r, model),
    };
    let first = localise_fitted_in(dataset, model, model, &record, settings, row_tested)?;
    // The load steps are searched for in the residuals of fits in the model's structure, where
    // dynamics it cannot express (a second-order lag) miss every setpoint change by bursts that
    // settle, and read as steps: 18 % of the diagnosis study's records, which have no load, had
    // some, up to half of their samples left out. Searched again with the noise rounds fitted
    // in the structure the tests called for, the misfit is gone and a real step is still there.
    if first.structure == *model || first.load_steps.is_empty() {
        return Ok(first);
    }
    // Only the structure is read again: the first run's residuals, as long as the record, go.
    let Localisation { structure, .. } = first;
    localise_fitted_in(dataset, model, &structure, &record, settings, &|| {})
}

/// What every run of the localisation reads of the record, made once: each row's target (a
/// record with gaps simulates the whole model for it), the recorded samples and where the
/// setpoints changed.
struct Record<'d> {
    targets: Vec<Cow<'d, [f64]>>,
    recorded: Samples,
    setpoints: SetpointMoves,
}

/// [`localise_reporting`] with the noise rounds, and so the search for load steps, fitted in
/// `fitted_in`: the model itself, or the structure an earlier localisation found.
fn localise_fitted_in(
    dataset: &Dataset,
    model: &TfMatrix,
    fitted_in: &TfMatrix,
    Record { targets, recorded, setpoints }: &Record<'_>,
    settings: &LocaliseSettings,
    row_tested: &(dyn Fn() + Sync),
) -> Result<Localisation, DetectError> {
    let n_tests = model.n_outputs() * model.n_inputs();
    let per_test_alpha = settings.family_alpha / n_tests as f64;
    let NoiseRounds { noise: noise_models, residuals, perturbations, steps: load_steps } =
        noise_models(fitted_in, targets, &dataset.u, recorded, setpoints, settings)?;
    // A fit's perturbations are of the submodels it was fitted in: the rows' own fits start
    // from them only when those are the model's.
    let starts = if fitted_in == model { perturbations } else { Vec::new() };
    let judged = load_steps.judged(recorded);
    let breaks = load_steps.level_breaks();
    // Each row's fits read only that row's submodels, so the rows are fitted side by side on
    // the work-stealing pool; results (and the first error) are taken in row order.
    let fitted: Vec<Result<LocalisedRow, DetectError>> = targets
        .par_iter()
        .enumerate()
        .map(|(i, target)| {
            let row = WhitenedRow::new(&noise_models[i], target, &dataset.u, &residuals, &judged, &breaks);
            let start = starts.get(i).map(Vec::as_slice);
            let outcome =
                localise_row(&row, start, model, i, per_test_alpha, settings, settings.noise_model.is_some())?;
            match settings.noise_model.as_ref().filter(|_| outcome.is_enriched()) {
                Some(noise_settings) => {
                    let refitted = refit_enriched_row(
                        model,
                        i,
                        target,
                        &dataset.u,
                        &residuals,
                        (&judged, &breaks),
                        per_test_alpha,
                        settings,
                        noise_settings,
                    )?;
                    Ok((refitted.0, Some(refitted.1)))
                }
                None => Ok((outcome, None)),
            }
        })
        .inspect(|_| row_tested())
        .collect();
    let (mut noise_models, mut residuals) = (noise_models, residuals);
    let mut tests = Vec::with_capacity(model.n_outputs());
    let mut rows = Vec::with_capacity(model.n_outputs());
    let mut structure = model.clone();
    for (i, outcome) in fitted.into_iter().enumerate() {
        let (RowOutcome { tests: row_tests, full, enriched }, refitted) = outcome?;
        if let Some((noise, residual)) = refitted {
            (noise_models[i], residuals[i]) = (noise, residual);
        }
        structure = with_enriched_row(structure, i, enriched);
        tests.push(row_tests);
        // What follows reads the fit's estimates and sums; its prediction is a column as long
        // as the record, which a long record's diagnosis needs the room for.
        rows.push(FittedRow { prediction: Vec::new(), ..full });
    }
    Ok(Localisation {
        tests,
        per_test_alpha,
        family_alpha: settings.family_alpha,
        rows,
        noise_models,
        residuals,
        structure,
        load_steps,
    })
}

/// A row's outcome, with the noise model and residual it was refitted with when its
/// structure was enriched.
type LocalisedRow = (RowOutcome, Option<(NoiseModel, Vec<f64>)>);

/// What the tests of one output row found.
struct RowOutcome {
    tests: Vec<SubmodelTest>,
    full: FittedRow,
    /// Per input, the richer submodel the structure test chose, if any.
    enriched: Vec<Option<Submodel>>,
}

impl RowOutcome {
    fn is_enriched(&self) -> bool {
        self.enriched.iter().any(Option::is_some)
    }
}

/// The free fit of row `i` (from `start`, or from the start grid), its tests, and, when the
/// structure test finds dynamics the model's structure cannot express, the tests again in the
/// enriched structure. With `robust`, a row
/// whose errors in the final structure are heavy-tailed is tested on Huber's pseudo-observations
/// ([`RobustRow`]); the structure itself is chosen by least squares, since pseudo-observations
/// built around a structure that cannot express the data would hide what it lacks.
fn localise_row(
    row: &WhitenedRow,
    start: Option<&[Perturbation]>,
    model: &TfMatrix,
    i: usize,
    per_test_alpha: f64,
    localise: &LocaliseSettings,
    robust: bool,
) -> Result<RowOutcome, DetectError> {
    let settings = &localise.fit;
    let problem = row.problem(model, i, None);
    let first = problem.fit(&[], start, settings)?;
    // The restricted fits of the tests also repair a free fit stuck in a local minimum, so the
    // structure is judged on the repaired fit: a local minimum's leftover is not a shape the
    // model cannot express.
    let limits = TestLimits {
        alpha: per_test_alpha,
        max_detectable_gain_change: localise.max_detectable_gain_change,
        variance_inflation: 1.0,
    };
    let (full, row_tests) = test_row(&problem, first, &limits, settings)?;
    let (row_structure, enriched) = enrich_row(&problem, full.clone(), per_test_alpha, settings)?;
    let model_row = &model.submodels()[i];
    let unchanged = row_structure.submodels == *model_row;
    let structure = with_enriched_row(model.clone(), i, row_structure.submodels.iter().cloned().map(Some));
    let fit = if unchanged { &full } else { &enriched };
    let huber = if robust { RobustRow::huber(row, model, &structure, i, &[], fit, settings)? } else { None };
    let (full, mut row_tests) = match huber {
        Some(huber) => huber.test(row, model, &structure, i, limits, settings)?,
        None if unchanged => (full, row_tests),
        None => test_row(&problem.with_structure(&structure), enriched, &limits, settings)?,
    };
    for (test, structure_test) in row_tests.iter_mut().zip(&row_structure.tests) {
        test.structure_test = *structure_test;
    }
    let changed =
        if unchanged { vec![None; model_row.len()] } else { row_structure.submodels.into_iter().map(Some).collect() };
    Ok(RowOutcome { tests: row_tests, full, enriched: changed })
}

/// A row the structure test enriched, localised again from its output-error fit. Its first
/// noise model was fitted to the residual of the model's structure, which holds what that
/// structure cannot express (a path the model lacks, a second-order lag): a function of the
/// inputs that the noise model partly absorbs, so the richer submodel is then estimated on data
/// that no longer show it. The structure is found on the raw row instead, the noise model is
/// fitted to what that structure leaves, and the tests run again on data whitened by it (or
/// stand as they are when that residual is white).
#[allow(clippy::too_many_arguments)]
fn refit_enriched_row(
    model: &TfMatrix,
    i: usize,
    target: &[f64],
    u: &Signals,
    residuals: &[Vec<f64>],
    (judged, breaks): (&Samples, &[usize]),
    per_test_alpha: f64,
    settings: &LocaliseSettings,
    noise_settings: &NoiseModelSettings,
) -> Result<(RowOutcome, (NoiseModel, Vec<f64>)), DetectError> {
    let n = target.len();
    let white = NoiseModel::white(i, residuals.len());
    let raw = WhitenedRow::new(&white, target, u, residuals, judged, breaks);
    let limits = TestLimits {
        alpha: per_test_alpha,
        max_detectable_gain_change: settings.max_detectable_gain_change,
        variance_inflation: 1.0,
    };
    let mut outcome = localise_row(&raw, None, model, i, per_test_alpha, settings, false)?;
    let mut row_residuals = residuals.to_vec();
    let mut noise = white;
    for _ in 0..NOISE_MODEL_ROUNDS {
        let structure = with_enriched_row(model.clone(), i, outcome.enriched.iter().cloned());
        let response =
            RowProblem::new(model, i, target, u, 0..n).with_structure(&structure).response(&outcome.full.perturbations);
        row_residuals[i] = demeaned_difference(target, &response, judged, breaks);
        noise = fit_noise_model(&row_residuals, i, judged, noise_settings);
        if noise.is_white() {
            break;
        }
        let row = WhitenedRow::new(&noise, target, u, &row_residuals, judged, breaks);
        let base = row.problem(model, i, None);
        let problem = base.with_structure(&structure);
        let start = problem.fit_best_of(&[], &[Some(&outcome.full.perturbations), None], &settings.fit)?;
        let (full, mut tests) = match RobustRow::huber(&row, model, &structure, i, &[], &start, &settings.fit)? {
            Some(huber) => huber.test(&row, model, &structure, i, limits, &settings.fit)?,
            None => test_row(&problem, start, &limits, &settings.fit)?,
        };
        for (test, before) in tests.iter_mut().zip(&outcome.tests) {
            test.structure_test = before.structure_test;
        }
        let kept = RowOutcome { tests, full, enriched: outcome.enriched };
        // A large load moves the output-error fit's shape (its residual is mostly the load),
        // so the shape is also searched again on the whitened row; the closer fit is kept, and
        // the noise model is fitted again to what it leaves.
        let searched = localise_row(&row, None, model, i, per_test_alpha, settings, true)?;
        // Compared on the whitened row itself: a Huber fit's own sum is over its pseudo-observations.
        let misfit = |outcome: &RowOutcome| sum_of_squares(&row.target, &outcome.full.prediction, &row.rows);
        outcome = if searched.is_enriched() && misfit(&searched) < misfit(&kept) { searched } else { kept };
    }
    Ok((outcome, (noise, row_residuals.swap_remove(i))))
}
