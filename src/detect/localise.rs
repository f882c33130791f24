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

use rayon::prelude::*;
use statrs::distribution::{ContinuousCDF, FisherSnedecor};

use super::structure::{StructureTest, enrich_row, refit_shapes_when_held};
use crate::data::Dataset;
use crate::ident::{NoiseModel, NoiseModelSettings, fit_noise_model};
use crate::plant::{Perturbation, Submodel, TfMatrix};
use crate::reidentify::{FittedRow, ReidentifyError, RowFitSettings, RowProblem};
use crate::signal::robust::{self, HUBER_CLIP, robust_scale};
use crate::signal::{Samples, Signals};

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
    /// What the test says of the submodel.
    pub verdict: Verdict,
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

/// The model's own prediction of `y` from `u`. A dataset's `ym` is never taken for it: it may
/// come from another model than the one under test (the controller's own, say).
pub fn model_predictions(dataset: &Dataset, model: &TfMatrix) -> Signals {
    model.discretise().simulate(&dataset.u)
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

/// What the submodels of each row must explain together: the measured output `y_i`, and in a
/// gap the model's prediction plus the residual `y_i − ym_i` interpolated linearly between the
/// recorded samples on either side (held beyond the first and the last). No fit reads a gap,
/// but a noise model's filter with a moving average remembers it for a while after: the held
/// values a record's preparation filled in would leave a step in the residual there (the
/// output moved while it was not recorded), the interpolation leaves about one noise level.
pub fn row_targets(dataset: &Dataset, model: &TfMatrix) -> Vec<Vec<f64>> {
    let mut targets = dataset.y.channels().to_vec();
    if dataset.n_excluded() == 0 {
        return targets;
    }
    let recorded = dataset.recorded();
    let prediction = model_predictions(dataset, model);
    for (target, ym) in targets.iter_mut().zip(prediction.channels()) {
        let n = target.len();
        for gap in recorded.gaps(n) {
            let left = gap.start.checked_sub(1).map(|k| (k, target[k] - ym[k]));
            let right = (gap.end < n).then(|| (gap.end, target[gap.end] - ym[gap.end]));
            for k in gap {
                let e = match (left, right) {
                    (Some((a, l)), Some((b, r))) => l + (r - l) * (k - a) as f64 / (b - a) as f64,
                    (Some((_, e)), None) | (None, Some((_, e))) => e,
                    (None, None) => 0.0,
                };
                target[k] = ym[k] + e;
            }
        }
    }
    targets
}

/// One output row's data seen through its noise model: `C(q) y_i` less what the other
/// outputs' residuals predict, and every input through `C(q)`. Responses simulated from the
/// filtered inputs are the filtered responses (both start at rest), so a fit of these data
/// in the model's structure is the prediction-error fit with that noise model.
pub struct WhitenedRow {
    pub target: Vec<f64>,
    pub u: Signals,
    /// The samples whose prediction error the filter defines: the recorded ones whose
    /// filter window holds no gap and that the filter has forgotten the gaps by
    /// ([`NoiseModel::settling`]).
    pub rows: Samples,
}

impl WhitenedRow {
    /// The row on the `recorded` samples (the others were filled in and carry no output).
    pub fn new(noise: &NoiseModel, target: &[f64], u: &Signals, residuals: &[Vec<f64>], recorded: &Samples) -> Self {
        let rows = noise.innovation_rows(recorded);
        if noise.is_white() {
            return Self { target: target.to_vec(), u: u.clone(), rows };
        }
        let mut filtered = noise.filter(target);
        for (t, c) in filtered.iter_mut().zip(noise.cross_prediction(residuals)) {
            *t -= c;
        }
        let channels = u.channels().iter().map(|c| noise.filter(c)).collect();
        // Filtering keeps the channel count and the length, so the signals are well formed.
        let u = Signals::from_channels(channels).expect("filtered channels keep their shape");
        Self { target: filtered, u, rows }
    }
}

/// Row `i`'s fit in `structure` with the submodels `held` at `structure`'s, on `row`, as the
/// localisation fits a row: least squares, with the ratio of every second-order shape searched
/// again when some submodels are held, then Huber's M-estimate when its errors are
/// heavy-tailed.
pub fn fit_row(
    row: &WhitenedRow,
    model: &TfMatrix,
    structure: &TfMatrix,
    i: usize,
    held: &[usize],
    start: Option<&[Perturbation]>,
    settings: &RowFitSettings,
) -> Result<FittedRow, DetectError> {
    let problem = RowProblem::new(model, i, &row.target, &row.u, row.rows.clone());
    let problem = problem.with_structure(structure);
    let fit = problem.fit(held, start, settings)?;
    let fit = if held.is_empty() { fit } else { refit_shapes_when_held(&problem, held, fit, settings) };
    Ok(match RobustRow::huber(row, model, structure, i, held, &fit, settings)? {
        Some(huber) => huber.fit,
        None => fit,
    })
}

/// Each row's residual `y_i − Σ_j G'_ij u_j − mean` at `perturbations`, over every sample (the
/// mean over the `recorded` ones).
fn row_residuals(
    model: &TfMatrix,
    targets: &[Vec<f64>],
    u: &Signals,
    perturbations: &[Vec<Perturbation>],
    recorded: &Samples,
) -> Vec<Vec<f64>> {
    targets
        .iter()
        .enumerate()
        .map(|(i, target)| {
            let response = RowProblem::new(model, i, target, u, 0..target.len()).response(&perturbations[i]);
            demeaned_difference(target, &response, recorded)
        })
        .collect()
}

/// `structure` with row `i`'s submodels replaced where `enriched` holds one.
fn with_enriched_row(structure: TfMatrix, i: usize, enriched: impl IntoIterator<Item = Option<Submodel>>) -> TfMatrix {
    enriched.into_iter().enumerate().fold(structure, |structure, (j, sub)| match sub {
        // The enriched shapes are valid submodels by construction (enrich_row built them
        // through `with_submodel`).
        Some(sub) => structure.with_submodel(i, j, sub).expect("validated by enrich_row"),
        None => structure,
    })
}

/// `y − x` less its mean over `recorded`: a residual as the noise models are estimated on it.
pub(crate) fn demeaned_difference(y: &[f64], x: &[f64], recorded: &Samples) -> Vec<f64> {
    let mut w: Vec<f64> = y.iter().zip(x).map(|(y, x)| y - x).collect();
    let mean = recorded.iter().map(|k| w[k]).sum::<f64>() / recorded.len().max(1) as f64;
    w.iter_mut().for_each(|v| *v -= mean);
    w
}

/// What the alternation of noise models and fits leaves for the tests.
struct NoiseRounds {
    /// The noise model of each row that the tests whiten with.
    noise: Vec<NoiseModel>,
    /// Every output's residual at the last fits (empty without a noise-model search).
    residuals: Vec<Vec<f64>>,
    /// Each row's last free fit: where the tests' own free fit starts.
    perturbations: Vec<Vec<Perturbation>>,
}

/// The noise model of every row, starting from output-error fits and alternating with fits of
/// the whitened rows ([`NOISE_MODEL_ROUNDS`]); with the residuals of the last fits.
fn noise_models(
    model: &TfMatrix,
    targets: &[Vec<f64>],
    u: &Signals,
    recorded: &Samples,
    settings: &LocaliseSettings,
) -> Result<NoiseRounds, DetectError> {
    let white = || (0..targets.len()).map(|i| NoiseModel::white(i, targets.len())).collect::<Vec<_>>();
    let Some(noise_settings) = &settings.noise_model else {
        return Ok(NoiseRounds { noise: white(), residuals: Vec::new(), perturbations: Vec::new() });
    };
    let mut noise = white();
    // The noise model each row's last fit whitened with: a row whose new model is the same
    // needs no new fit, and once no row needs one the residuals, and so the models, are final.
    let mut fitted_with = white();
    let mut perturbations: Vec<Vec<Perturbation>> = Vec::new();
    for round in 0..=NOISE_MODEL_ROUNDS {
        let residuals =
            if round == 0 { Vec::new() } else { row_residuals(model, targets, u, &perturbations, recorded) };
        if round > 0 {
            noise = (0..targets.len()).map(|i| fit_noise_model(&residuals, i, recorded, noise_settings)).collect();
        }
        if round == NOISE_MODEL_ROUNDS || (round > 0 && noise == fitted_with) {
            return Ok(NoiseRounds { noise, residuals, perturbations });
        }
        let previous = std::mem::take(&mut perturbations);
        perturbations = targets
            .par_iter()
            .enumerate()
            .map(|(i, target)| {
                if let Some(p) = previous.get(i).filter(|_| noise[i] == fitted_with[i]) {
                    return Ok(p.clone());
                }
                let row = WhitenedRow::new(&noise[i], target, u, &residuals, recorded);
                let problem = RowProblem::new(model, i, &row.target, &row.u, row.rows.clone());
                let starts: Vec<Option<&[Perturbation]>> = match previous.get(i) {
                    Some(p) => vec![Some(p.as_slice()), None],
                    None => vec![None],
                };
                Ok(problem.fit_best_of(&[], &starts, &settings.fit)?.perturbations)
            })
            .collect::<Result<_, DetectError>>()?;
        fitted_with.clone_from(&noise);
    }
    unreachable!("the last round returns")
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
    let recorded = dataset.recorded();
    let NoiseRounds { noise: noise_models, residuals, perturbations: starts } =
        noise_models(model, &targets, &dataset.u, &recorded, settings)?;
    // Each row's fits read only that row's submodels, so the rows are fitted side by side on
    // the work-stealing pool; results (and the first error) are taken in row order.
    let fitted: Vec<Result<LocalisedRow, DetectError>> = targets
        .par_iter()
        .enumerate()
        .map(|(i, target)| {
            let row = WhitenedRow::new(&noise_models[i], target, &dataset.u, &residuals, &recorded);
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
                        &recorded,
                        per_test_alpha,
                        settings,
                        noise_settings,
                    )?;
                    Ok((refitted.0, Some(refitted.1)))
                }
                None => Ok((outcome, None)),
            }
        })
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
        rows.push(full);
    }
    Ok(Localisation {
        tests,
        per_test_alpha,
        family_alpha: settings.family_alpha,
        rows,
        noise_models,
        residuals,
        structure,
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
    let problem = RowProblem::new(model, i, &row.target, &row.u, row.rows.clone());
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

/// What a submodel's test compares with: its share of the family's error rate, and the
/// largest gain change a "consistent" verdict may leave unseen.
#[derive(Clone, Copy)]
struct TestLimits {
    alpha: f64,
    max_detectable_gain_change: f64,
    /// How much the variance of the estimates exceeds what least squares on the row's target
    /// assumes: 1, or the Huber correction when the target holds pseudo-observations.
    variance_inflation: f64,
}

/// Rounds of Huber pseudo-observations (each one least-squares fit) on a heavy-tailed row:
/// the first moves the estimate most of the way from the least-squares one to the Huber one.
const HUBER_ROUNDS: usize = 3;

/// A whitened row's Huber M-estimate in a given structure: the pseudo-observations whose
/// least-squares fit it is, that fit, and its variance correction.
struct RobustRow {
    target: Vec<f64>,
    fit: FittedRow,
    variance_inflation: f64,
}

impl RobustRow {
    /// The M-estimate started from the least-squares `fit` of `row` in `structure`, or `None`
    /// when that fit's errors are not [`heavy_tailed`] and least squares stands.
    fn huber(
        row: &WhitenedRow,
        model: &TfMatrix,
        structure: &TfMatrix,
        i: usize,
        held: &[usize],
        fit: &FittedRow,
        settings: &RowFitSettings,
    ) -> Result<Option<Self>, DetectError> {
        let rows = &row.rows;
        if !heavy_tailed(&row.target, &fit.prediction, rows) {
            return Ok(None);
        }
        let (mut prediction, mut start) = (fit.prediction.clone(), fit.perturbations.clone());
        let mut robust = None;
        for _ in 0..HUBER_ROUNDS {
            let (target, variance_inflation) = huber_pseudo_observations(&row.target, &prediction, rows);
            let base = RowProblem::new(model, i, &target, &row.u, rows.clone());
            let fit = base.with_structure(structure).fit(held, Some(&start), settings)?;
            (prediction, start) = (fit.prediction.clone(), fit.perturbations.clone());
            robust = Some(Self { target, fit, variance_inflation });
        }
        Ok(robust)
    }

    /// The tests of the row on the pseudo-observations, corrected for the M-estimate's variance.
    fn test(
        self,
        row: &WhitenedRow,
        model: &TfMatrix,
        structure: &TfMatrix,
        i: usize,
        limits: TestLimits,
        settings: &RowFitSettings,
    ) -> Result<(FittedRow, Vec<SubmodelTest>), DetectError> {
        let base = RowProblem::new(model, i, &self.target, &row.u, row.rows.clone());
        let limits = TestLimits { variance_inflation: self.variance_inflation, ..limits };
        test_row(&base.with_structure(structure), self.fit, &limits, settings)
    }
}

/// Whether the row's errors over `rows` are heavy-tailed ([`robust::heavy_tailed`]): Gaussian
/// rows keep least squares, the efficient estimate.
fn heavy_tailed(target: &[f64], prediction: &[f64], rows: &Samples) -> bool {
    let residual: Vec<f64> = rows.iter().map(|k| target[k] - prediction[k]).collect();
    robust::heavy_tailed(&residual)
}

/// `Σ_{k ∈ rows} (target[k] − prediction[k])²`.
fn sum_of_squares(target: &[f64], prediction: &[f64], rows: &Samples) -> f64 {
    rows.iter().map(|k| (target[k] - prediction[k]).powi(2)).sum()
}

/// Huber's pseudo-observations `ŷ + ψ(y − ŷ)` over `rows` (the target elsewhere): least squares
/// on them is one step of the M-estimate, and iterated it converges to it. The second value is
/// the M-estimate's variance over that least squares assumes, `1 / m²` with `m` the share of
/// residuals left unclipped (the mean of ψ′).
fn huber_pseudo_observations(target: &[f64], prediction: &[f64], rows: &Samples) -> (Vec<f64>, f64) {
    let residual: Vec<f64> = rows.iter().map(|k| target[k] - prediction[k]).collect();
    let clip = HUBER_CLIP * robust_scale(&residual);
    let mut pseudo = target.to_vec();
    let mut unclipped = 0usize;
    for (k, e) in rows.iter().zip(&residual) {
        unclipped += usize::from(e.abs() <= clip);
        pseudo[k] = prediction[k] + e.clamp(-clip, clip);
    }
    let share = unclipped.max(1) as f64 / residual.len().max(1) as f64;
    (pseudo, 1.0 / (share * share))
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
    recorded: &Samples,
    per_test_alpha: f64,
    settings: &LocaliseSettings,
    noise_settings: &NoiseModelSettings,
) -> Result<(RowOutcome, (NoiseModel, Vec<f64>)), DetectError> {
    let n = target.len();
    let white = NoiseModel::white(i, residuals.len());
    let raw = WhitenedRow::new(&white, target, u, residuals, recorded);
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
        row_residuals[i] = demeaned_difference(target, &response, recorded);
        noise = fit_noise_model(&row_residuals, i, recorded, noise_settings);
        if noise.is_white() {
            break;
        }
        let row = WhitenedRow::new(&noise, target, u, &row_residuals, recorded);
        let base = RowProblem::new(model, i, &row.target, &row.u, row.rows.clone());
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

fn test_row(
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

#[cfg(test)]
mod tests {
    use super::*;

    fn gaussian(n: usize, seed: u64) -> Vec<f64> {
        crate::signal::white_noise(n, 1.0, seed).expect("a unit standard deviation is valid")
    }

    #[test]
    fn only_the_rows_judged_make_a_row_heavy_tailed() {
        // Four transients of five samples, 30 sigma, all before sample 3600.
        let n = 4000;
        let mut e = gaussian(n, 5);
        for at in [500, 1400, 2600, 3500] {
            for (lag, decay) in [1.0, 0.8, 0.6, 0.4, 0.2].iter().enumerate() {
                e[at + lag] += 30.0 * decay;
            }
        }
        assert!(heavy_tailed(&e, &vec![0.0; n], &(0..n).into()));
        assert!(!heavy_tailed(&e, &vec![0.0; n], &(3600..n).into()));
    }

    #[test]
    fn pseudo_observations_clip_only_the_large_errors_and_correct_the_variance_by_the_share_kept() {
        let n = 1000;
        let e = gaussian(n, 6);
        let prediction: Vec<f64> = (0..n).map(|k| (k as f64 * 0.01).sin()).collect();
        let target: Vec<f64> = prediction.iter().zip(&e).map(|(p, e)| p + e).collect();
        let (pseudo, inflation) = huber_pseudo_observations(&target, &prediction, &(10..n).into());
        let clip = HUBER_CLIP * robust_scale(&e[10..]);
        let mut kept = 0;
        for k in 0..n {
            let residual = pseudo[k] - prediction[k];
            if k < 10 {
                assert_eq!(pseudo[k], target[k]);
            } else if e[k].abs() <= clip {
                assert!((residual - e[k]).abs() < 1e-12);
                kept += 1;
            } else {
                assert!((residual.abs() - clip).abs() < 1e-12 && residual.signum() == e[k].signum());
            }
        }
        let share = kept as f64 / (n - 10) as f64;
        assert!((inflation - 1.0 / (share * share)).abs() < 1e-12);
        // About 95 % of Gaussian errors lie within two standard deviations.
        assert!((0.93..0.97).contains(&share), "{share}");
    }
}
