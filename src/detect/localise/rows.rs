//! An output row's data as the localisation fits it: the targets the row's submodels must
//! explain, the row seen through its noise model, the row's fit, and the residuals the noise
//! models are estimated on.

use std::borrow::Cow;

use super::DetectError;
use super::robust::RobustRow;
use crate::data::{Dataset, LARGEST_VALUE};
use crate::detect::structure::refit_shapes_when_held;
use crate::ident::NoiseModel;
use crate::plant::{Perturbation, Submodel, TfMatrix};
use crate::reidentify::{FittedRow, RowFitSettings, RowProblem};
use crate::signal::{Samples, Signals};

/// The model's own prediction of `y` from `u`. A dataset's `ym` is never taken for it: it may
/// come from another model than the one under test (the controller's own, say).
pub fn model_predictions(dataset: &Dataset, model: &TfMatrix) -> Signals {
    model.discretise().simulate(&dataset.u)
}

/// The model's own prediction of a dataset's outputs ([`model_predictions`]), known to stay
/// within [`LARGEST_VALUE`]. Only [`checked_predictions`] makes one, so that whatever is handed
/// one to read (an analysis, the comparison with a file's own `ym`) reads the model's, never a
/// file's.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelPrediction(Signals);

impl ModelPrediction {
    /// Every output's prediction.
    pub fn signals(&self) -> &Signals {
        &self.0
    }

    /// The prediction, taken out.
    pub fn into_signals(self) -> Signals {
        self.0
    }

    /// The prediction [`checked_predictions`] made of `dataset`, made again for a caller that
    /// let it go while it needed the memory: the same simulation gives the same values, so
    /// the check still holds.
    pub(crate) fn remade(dataset: &Dataset, model: &TfMatrix) -> Self {
        Self(model_predictions(dataset, model))
    }
}

/// The model's own prediction ([`model_predictions`]), once it is known to stay within
/// [`LARGEST_VALUE`] for every output, as the recorded values do: a gain near the largest
/// float, or dynamics beyond what floating point can sample, would otherwise run every method
/// on infinities, or on values whose squares are, and report their verdicts as if they meant
/// something.
pub fn checked_predictions(dataset: &Dataset, model: &TfMatrix) -> Result<ModelPrediction, DetectError> {
    check_dimensions(dataset, model)?;
    let prediction = model_predictions(dataset, model);
    for (channel, name) in prediction.channels().iter().zip(model.outputs()) {
        if let Some(k) = channel.iter().position(|v| v.is_nan() || v.abs() > LARGEST_VALUE) {
            return Err(DetectError::Unpredictable(format!(
                "the model's prediction of {name} is {} at sample {}, beyond the {LARGEST_VALUE:e} the \
                 analysis's sums of squares can hold: its gains or dynamics are out of all proportion",
                channel[k],
                k + 1
            )));
        }
    }
    Ok(ModelPrediction(prediction))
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
pub fn row_targets<'d>(dataset: &'d Dataset, model: &TfMatrix) -> Vec<Cow<'d, [f64]>> {
    let mut targets: Vec<Cow<'d, [f64]>> = dataset.y.channels().iter().map(|y| Cow::Borrowed(&y[..])).collect();
    if dataset.n_excluded() == 0 {
        return targets;
    }
    let recorded = dataset.recorded();
    let prediction = model_predictions(dataset, model);
    for (target, ym) in targets.iter_mut().zip(prediction.channels()) {
        let target = target.to_mut();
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
pub struct WhitenedRow<'d> {
    /// The filtered target, less the other outputs' predicted residuals; the target itself
    /// under a white noise model (a long record's row is not copied to be left as it is).
    pub target: Cow<'d, [f64]>,
    /// The filtered inputs, or the inputs themselves under a white noise model.
    pub u: Cow<'d, Signals>,
    /// The samples whose prediction error the filter defines: the recorded ones whose
    /// filter window holds no gap and that the filter has forgotten the gaps by
    /// ([`NoiseModel::settling`]).
    pub rows: Samples,
    /// Where the row's level may jump (the load steps' breaks): none under a differenced
    /// noise model, whose filter removes every level.
    pub level_breaks: Vec<usize>,
}

impl<'d> WhitenedRow<'d> {
    /// The row on the `recorded` samples (the others were filled in, or lie in a load step's
    /// transient, and carry no output the fit can use), its level free to jump at
    /// `level_breaks`.
    pub fn new(
        noise: &NoiseModel,
        target: &'d [f64],
        u: &'d Signals,
        residuals: &[Vec<f64>],
        recorded: &Samples,
        level_breaks: &[usize],
    ) -> Self {
        let rows = noise.innovation_rows(recorded);
        let level_breaks = if noise.differenced { Vec::new() } else { level_breaks.to_vec() };
        if noise.is_white() {
            return Self { target: Cow::Borrowed(target), u: Cow::Borrowed(u), rows, level_breaks };
        }
        let mut filtered = noise.filter(target);
        for (t, c) in filtered.iter_mut().zip(noise.cross_prediction(residuals)) {
            *t -= c;
        }
        let channels = u.channels().iter().map(|c| noise.filter(c)).collect();
        // Filtering keeps the channel count and the length, so the signals are well formed.
        let u = Signals::from_channels(channels).expect("filtered channels keep their shape");
        Self { target: Cow::Owned(filtered), u: Cow::Owned(u), rows, level_breaks }
    }

    /// The problem of fitting row `i` of `model` to this row's data, or to `target` in its
    /// place (a robust fit's pseudo-observations).
    pub fn problem<'a>(&'a self, model: &'a TfMatrix, i: usize, target: Option<&'a [f64]>) -> RowProblem<'a> {
        let target = target.unwrap_or(&self.target);
        RowProblem::new(model, i, target, &self.u, self.rows.clone()).with_level_breaks(&self.level_breaks)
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
    let problem = row.problem(model, i, None);
    let problem = problem.with_structure(structure);
    let fit = problem.fit(held, start, settings)?;
    let fit = if held.is_empty() { fit } else { refit_shapes_when_held(&problem, held, fit, settings) };
    Ok(match RobustRow::huber(row, model, structure, i, held, &fit, settings)? {
        Some(huber) => huber.fit,
        None => fit,
    })
}

/// Each row's residual `y_i − Σ_j G'_ij u_j − level` at `perturbations`, over every sample
/// (each level the mean over the `recorded` samples between two of `level_breaks`).
pub(super) fn row_residuals(
    model: &TfMatrix,
    targets: &[Cow<'_, [f64]>],
    u: &Signals,
    perturbations: &[Vec<Perturbation>],
    recorded: &Samples,
    level_breaks: &[usize],
) -> Vec<Vec<f64>> {
    row_differences(model, targets, u, perturbations)
        .map(|difference| demeaned(difference, recorded, level_breaks))
        .collect()
}

/// `changes[s][i]`: how far output `i`'s level (the mean of `y_i − Σ_j G'_ij u_j` at
/// `perturbations` over the `recorded` samples of a stretch) moves across `level_breaks[s]`.
pub(super) fn level_changes(
    model: &TfMatrix,
    targets: &[Cow<'_, [f64]>],
    u: &Signals,
    perturbations: &[Vec<Perturbation>],
    recorded: &Samples,
    level_breaks: &[usize],
) -> Vec<Vec<f64>> {
    let levels: Vec<Vec<f64>> = row_differences(model, targets, u, perturbations)
        .map(|difference| stretch_levels(&difference, recorded, level_breaks))
        .collect();
    (0..level_breaks.len()).map(|s| levels.iter().map(|output| output[s + 1] - output[s]).collect()).collect()
}

/// Each row's `y_i − Σ_j G'_ij u_j` at `perturbations`, over every sample.
fn row_differences<'a>(
    model: &'a TfMatrix,
    targets: &'a [Cow<'a, [f64]>],
    u: &'a Signals,
    perturbations: &'a [Vec<Perturbation>],
) -> impl Iterator<Item = Vec<f64>> + 'a {
    targets.iter().enumerate().map(move |(i, target)| {
        let response = RowProblem::new(model, i, target, u, 0..target.len()).response(&perturbations[i]);
        target.iter().zip(&response).map(|(y, x)| y - x).collect()
    })
}

/// `structure` with row `i`'s submodels replaced where `enriched` holds one.
pub(super) fn with_enriched_row(
    structure: TfMatrix,
    i: usize,
    enriched: impl IntoIterator<Item = Option<Submodel>>,
) -> TfMatrix {
    enriched.into_iter().enumerate().fold(structure, |structure, (j, sub)| match sub {
        // The enriched shapes are valid submodels by construction (enrich_row built them
        // through `with_submodel`).
        Some(sub) => structure.with_submodel(i, j, sub).expect("validated by enrich_row"),
        None => structure,
    })
}

/// `y − x` less its mean over the `recorded` samples of each stretch between two of
/// `level_breaks` (over the whole record without breaks): a residual as the noise models are
/// estimated on it.
pub(crate) fn demeaned_difference(y: &[f64], x: &[f64], recorded: &Samples, level_breaks: &[usize]) -> Vec<f64> {
    demeaned(y.iter().zip(x).map(|(y, x)| y - x).collect(), recorded, level_breaks)
}

/// `w` less its mean over the `recorded` samples of each stretch between two of `level_breaks`.
fn demeaned(mut w: Vec<f64>, recorded: &Samples, level_breaks: &[usize]) -> Vec<f64> {
    let levels = stretch_levels(&w, recorded, level_breaks);
    for (stretch, level) in stretches(w.len(), level_breaks).zip(levels) {
        w[stretch].iter_mut().for_each(|v| *v -= level);
    }
    w
}

/// The mean of `w` over the `recorded` samples of each stretch between two of `level_breaks`,
/// in order. A stretch with no recorded sample keeps the level of the one before it (0 for the
/// first): nothing there says it moved.
fn stretch_levels(w: &[f64], recorded: &Samples, level_breaks: &[usize]) -> Vec<f64> {
    let mut mean = 0.0;
    stretches(w.len(), level_breaks)
        .map(|stretch| {
            let rows = recorded.within(stretch);
            if !rows.is_empty() {
                mean = rows.iter().map(|k| w[k]).sum::<f64>() / rows.len() as f64;
            }
            mean
        })
        .collect()
}

/// The stretches `[0, b₁), [b₁, b₂), …, [b_last, n)` of `n` samples between `level_breaks`.
fn stretches(n: usize, level_breaks: &[usize]) -> impl Iterator<Item = std::ops::Range<usize>> + '_ {
    let starts = std::iter::once(0).chain(level_breaks.iter().copied());
    let ends = level_breaks.iter().copied().chain([n]);
    starts.zip(ends).map(|(start, end)| start..end)
}
