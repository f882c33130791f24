//! The paper's method: partial correlation between each input and each model residual after
//! Badwe et al. (2009), with ARX or FIR decorrelation models whose orders are chosen by the
//! Percentage Prediction Error (PPE) on held-out samples, as the seed paper applies it.
//!
//! For every submodel `Gij` (output `i`, input `j`):
//!
//! 1. (a) the disturbance-free part of each input, `û^r_j`: `u_j` identified from all setpoints
//!    `r` (Eq. 13–14) and replaced by that model's simulated response to `r`;
//! 2. (b) `ε_uj = û^r_j − G_j · û^r_{others}`: the part of `û^r_j` the other inputs' `û^r` do not
//!    explain (Eq. 15–16);
//! 3. (c) `ε_eij = e_i − G_eij · û^r_{others}` with `e_i = y_i − ym_i`: the residual freed from the
//!    inputs other than `j` (Eq. 17–18);
//! 4. (d) the cross-correlation of `ε_uj` and `ε_eij` over lags `−max_lag..=max_lag` (MATLAB
//!    `crosscorr`), flagged when any lag leaves the limit band (Eq. 11).
//!
//! Each decorrelation model is a sweep over orders ([`sweep_orders`]: one set of sufficient
//! statistics for the whole sweep), fitted on the first part of the data and chosen by the PPE
//! of its simulated prediction on the rest among the stable models; every row of the sweep is
//! kept (the paper's Tables 1 and 3) with the chosen model's parameters (Tables 2 and 4). The
//! decorrelated signals are simulated responses from zero initial conditions over all samples,
//! and the correlation uses all samples, as the paper's ±3/√N = 0.0671 for N = 2000 implies.
//!
//! The method is kept because it is the paper's; it is not the default. Its step (a) estimate
//! leaks the disturbance-driven part of `u` and nothing controls the error rate over many lags
//! and submodels, so it often flags the other submodels of a mismatched row as well
//! (`docs/paper-reproduction.md` has the measurements).

use rayon::prelude::*;

use super::crosscorr::{CrossCorrError, CrossCorrelation, crosscorr};
use super::localise::{DetectError, check_dimensions, model_predictions};
use crate::data::Dataset;
use crate::plant::TfMatrix;
use crate::signal::Signals;

mod decorrelate;
mod report;
mod settings;

use decorrelate::{Decorrelator, Explained, Fitted};
pub use report::{CorrelationStatus, DecorrelationModel, DecorrelationRole, PaperReport, SubmodelCorrelation};
pub use settings::{DecorrelationFamily, PaperDelays, PaperLimits, PaperSettings};

/// A signal whose RMS is below this fraction of the RMS of what it was derived from is
/// floating-point round-off (a residual of a model that explains the output exactly, an input
/// the others explain exactly), not information: correlating it would only measure how the
/// simulation rounds.
const ROUND_OFF: f64 = 1e-9;

/// Per-submodel limits from a baseline (no-mismatch) analysis, for data of `n_samples`: the
/// baseline correlation's mean plus three standard deviations over its lags, in magnitude
/// (the paper's "3σ from the mean" taken from data that contain the disturbance and the
/// decorrelation's imperfections but no mismatch). The spread of a sample correlation shrinks
/// as `1/√N`, so the baseline's is rescaled by `√(N_baseline / n_samples)`; a submodel the
/// baseline could not test keeps `3/√n_samples`.
pub fn baseline_limits(baseline: &PaperReport, n_samples: usize) -> Vec<Vec<f64>> {
    let white = 3.0 / (n_samples as f64).sqrt();
    let scale = (baseline.n_samples as f64 / n_samples as f64).sqrt();
    baseline.per_submodel(|s| {
        if s.status != CorrelationStatus::Computed {
            return white;
        }
        let values = &s.correlation.values;
        let n = values.len() as f64;
        let mean = values.iter().sum::<f64>() / n;
        let sd = (values.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n).sqrt();
        mean.abs() + 3.0 * sd * scale
    })
}

/// Runs the paper's partial-correlation analysis of `dataset` against `model`, whose own
/// prediction from `u` gives the residuals.
///
/// Checks the shapes and settings first. Fails with a [`DetectError`] naming the field when
/// a signal a decorrelation model needs does not vary over the validation samples or the data
/// are too short for the largest order.
pub fn paper_method(dataset: &Dataset, model: &TfMatrix, settings: &PaperSettings) -> Result<PaperReport, DetectError> {
    check_dimensions(dataset, model)?;
    paper_method_predicted(dataset, model, &model_predictions(dataset, model), settings)
}

/// [`paper_method`] given the model's prediction `ym` of `dataset` ([`model_predictions`]),
/// for callers that run the method more than once on the same data.
pub fn paper_method_predicted(
    dataset: &Dataset,
    model: &TfMatrix,
    ym: &Signals,
    settings: &PaperSettings,
) -> Result<PaperReport, DetectError> {
    if (ym.n_channels(), ym.n_samples()) != (dataset.n_outputs(), dataset.n_samples()) {
        let reason = format!(
            "the prediction has {} outputs of {} samples, the data {} of {}",
            ym.n_channels(),
            ym.n_samples(),
            dataset.n_outputs(),
            dataset.n_samples()
        );
        return Err(DetectError::Setting { field: "ym", reason });
    }
    paper_method_on_residuals(dataset, model, &model_residuals(dataset, ym), settings)
}

/// Every output's residual `e = y − ym` given the model's prediction `ym` (of the same shape
/// as the outputs): what [`paper_method_on_residuals`] reads.
pub fn model_residuals(dataset: &Dataset, ym: &Signals) -> Vec<Vec<f64>> {
    (0..dataset.n_outputs()).map(|i| difference(dataset.y.channel(i), ym.channel(i))).collect()
}

/// [`paper_method`] given every output's residual `e = y − ym` ([`model_residuals`]): a caller
/// that runs the method more than once on a long record holds the residuals alone, not the
/// prediction as well.
pub fn paper_method_on_residuals(
    dataset: &Dataset,
    model: &TfMatrix,
    residuals: &[Vec<f64>],
    settings: &PaperSettings,
) -> Result<PaperReport, DetectError> {
    check_dimensions(dataset, model)?;
    if residuals.len() != dataset.n_outputs() || residuals.iter().any(|e| e.len() != dataset.n_samples()) {
        let reason = format!(
            "the residuals have {} outputs, the data {} of {} samples each",
            residuals.len(),
            dataset.n_outputs(),
            dataset.n_samples()
        );
        return Err(DetectError::Setting { field: "residuals", reason });
    }
    let (n_outputs, n_inputs, n_samples) = (dataset.n_outputs(), dataset.n_inputs(), dataset.n_samples());
    settings.validate(n_outputs, n_inputs, n_samples)?;
    let (id_rows, val_rows) = settings.split(n_samples);
    let decorrelator = Decorrelator { settings, id_rows: id_rows.clone(), val_rows: val_rows.clone() };
    let mut models = Vec::new();

    // (a) û^r_j: the part of each input the setpoints explain. Every input has the same
    // regressors, so the sweeps run together (sharing what the regressors alone determine).
    let setpoint_names: Vec<String> = (1..=dataset.r.n_channels()).map(|k| format!("r{k}")).collect();
    let explained = (0..n_inputs)
        .map(|j| Explained {
            role: DecorrelationRole::InputFromSetpoints { input: j },
            name: format!("u{}_r", j + 1),
            target: format!("u{}", j + 1),
            y: dataset.u.channel(j),
        })
        .collect();
    let step_a = decorrelator.fit(explained, setpoint_names, &dataset.r, settings.delays.r_to_u)?;
    let (u_r, step_a_models): (Vec<Vec<f64>>, Vec<DecorrelationModel>) =
        step_a.into_iter().map(|fitted| (fitted.simulated, fitted.model)).unzip();
    models.extend(step_a_models);
    let u_r_names: Vec<String> = (1..=n_inputs).map(|j| format!("u{j}_r")).collect();

    // (b) ε_uj: û^r_j without what the other inputs' û^r explain. Steps (b) and (c) read
    // each input's û^r only among the others' regressors.
    let (eps_u, others_of) = if n_inputs == 1 {
        (u_r, Vec::new())
    } else {
        let others_of = leave_one_out(&u_r_names, u_r);
        // Each input has other regressors: the sweeps run side by side.
        let step_b = in_parallel(n_inputs, |j| {
            let (names, others) = &others_of[j];
            let explained = vec![Explained {
                role: DecorrelationRole::InputFromOtherInputs { input: j },
                name: format!("eps_u{}", j + 1),
                target: u_r_names[j].clone(),
                y: among_others(&others_of, j),
            }];
            let mut fitted = decorrelator.fit(explained, names.clone(), others, settings.delays.u_to_u)?;
            Ok(fitted.pop().expect("one model per signal explained"))
        })?;
        let eps_u = step_b
            .into_iter()
            .enumerate()
            .map(|(j, fitted)| {
                models.push(fitted.model);
                subtracted_from(among_others(&others_of, j), fitted.simulated)
            })
            .collect();
        (eps_u, others_of)
    };
    let input_excited: Vec<bool> = (0..n_inputs).map(|j| !is_round_off(&eps_u[j], rms(dataset.u.channel(j)))).collect();

    // (c) ε_eij, for every submodel that has a residual and an excited input; then (d).
    let zero_residual: Vec<bool> = (0..n_outputs)
        .map(|i| {
            let y = dataset.y.channel(i);
            let ym_rms = rms_of(y.iter().zip(&residuals[i]).map(|(y, e)| y - e), y.len());
            is_round_off(&residuals[i], rms(y).max(ym_rms))
        })
        .collect();
    let status = |i: usize, j: usize| {
        if zero_residual[i] {
            CorrelationStatus::ZeroResidual
        } else if !input_excited[j] {
            CorrelationStatus::InputNotExcited
        } else {
            CorrelationStatus::Computed
        }
    };
    let computed: Vec<(usize, usize)> = (0..n_outputs)
        .flat_map(|i| (0..n_inputs).map(move |j| (i, j)))
        .filter(|&(i, j)| status(i, j) == CorrelationStatus::Computed)
        .collect();
    // The residuals decorrelated from the same inputs (all but `j`) run together; the inputs
    // side by side. A failing fit is reported as the first in row order, before any failing
    // correlation.
    let step_c: Vec<Result<Vec<Fitted>, (usize, DetectError)>> = (0..n_inputs)
        .into_par_iter()
        .map(|j| {
            let outputs: Vec<usize> = computed.iter().filter(|&&(_, jj)| jj == j).map(|&(i, _)| i).collect();
            if n_inputs == 1 || outputs.is_empty() {
                return Ok(Vec::new());
            }
            let explained = outputs
                .iter()
                .map(|&i| Explained {
                    role: DecorrelationRole::ResidualFromOtherInputs { output: i, input: j },
                    name: format!("eps_e{}|u{}", i + 1, j + 1),
                    target: format!("e{}", i + 1),
                    y: &residuals[i],
                })
                .collect();
            let (names, others) = &others_of[j];
            decorrelator
                .fit_reporting(explained, names.clone(), others, settings.delays.u_to_e)
                .map_err(|(t, err)| (outputs[t], err))
        })
        .collect();
    let mut step_c_fits = Vec::with_capacity(n_inputs);
    let mut first_failure: Option<((usize, usize), DetectError)> = None;
    for (j, result) in step_c.into_iter().enumerate() {
        match result {
            Ok(fitted) => step_c_fits.push(fitted.into_iter()),
            Err((i, err)) => {
                if first_failure.as_ref().is_none_or(|(at, _)| (i, j) < *at) {
                    first_failure = Some(((i, j), err));
                }
                step_c_fits.push(Vec::new().into_iter());
            }
        }
    }
    if let Some((_, err)) = first_failure {
        return Err(err);
    }
    // The setpoints' parts of the inputs are as large as the data, and the correlations below
    // do not need them.
    drop(others_of);
    // (d) the correlation of each computed submodel, in row order.
    let decorrelated: Vec<(Vec<f64>, Option<DecorrelationModel>)> = computed
        .iter()
        .map(|&(i, j)| match step_c_fits[j].next() {
            Some(fitted) => (subtracted_from(&residuals[i], fitted.simulated), Some(fitted.model)),
            None => (residuals[i].clone(), None),
        })
        .collect();
    let step_c = in_parallel(computed.len(), |t| {
        let (i, j) = computed[t];
        crosscorr(&eps_u[j], &decorrelated[t].0, settings.max_lag).map_err(|err| correlation_failure(i, j, err))
    })?;
    let mut decorrelation_models = decorrelated.into_iter().map(|(_, model)| model);
    let step_c: Vec<(CrossCorrelation, Option<DecorrelationModel>)> = step_c
        .into_iter()
        .map(|correlation| (correlation, decorrelation_models.next().expect("one per computed submodel")))
        .collect();
    let mut correlations = step_c.into_iter();
    let mut submodels = Vec::with_capacity(n_outputs);
    for i in 0..n_outputs {
        let mut row = Vec::with_capacity(n_inputs);
        for j in 0..n_inputs {
            let correlation = match status(i, j) {
                CorrelationStatus::Computed => {
                    let (correlation, model) = correlations.next().expect("one correlation per computed submodel");
                    models.extend(model);
                    correlation
                }
                _ => silent_correlation(n_samples, settings.max_lag),
            };
            row.push(verdict(i, j, correlation, status(i, j), &settings.limits));
        }
        submodels.push(row);
    }
    let flagged = submodels.iter().flatten().filter(|s| s.flagged).map(|s| (s.output, s.input)).collect();
    Ok(PaperReport { settings: settings.clone(), n_samples, id_rows, val_rows, submodels, flagged, models })
}

fn correlation_failure(output: usize, input: usize, err: CrossCorrError) -> DetectError {
    DetectError::Setting {
        field: "dataset",
        reason: format!("the correlation of G{}{} cannot be computed: {err}", output + 1, input + 1),
    }
}

fn verdict(
    output: usize,
    input: usize,
    correlation: CrossCorrelation,
    status: CorrelationStatus,
    limits: &PaperLimits,
) -> SubmodelCorrelation {
    let limit = match limits {
        PaperLimits::Sigma3 => correlation.limit,
        // The correlation's own limit is the 3σ one, 3/√N.
        PaperLimits::Sigmas(k) => correlation.limit * k / 3.0,
        PaperLimits::Baseline(limits) => limits[output][input],
    };
    let (lag_of_max, peak) = correlation.peak();
    let max_abs = peak.abs();
    SubmodelCorrelation {
        output,
        input,
        flagged: status == CorrelationStatus::Computed && max_abs > limit,
        correlation,
        limit,
        max_abs,
        lag_of_max,
        status,
    }
}

/// A correlation function that is zero at every lag, for a submodel with nothing to correlate.
fn silent_correlation(n_samples: usize, max_lag: usize) -> CrossCorrelation {
    // max_lag < n_samples was checked, and n_samples fits in memory, so it fits in i32 for any
    // data set a correlation is computed on; saturate rather than wrap otherwise.
    let max = i32::try_from(max_lag).unwrap_or(i32::MAX);
    let lags: Vec<i32> = (-max..=max).collect();
    CrossCorrelation { values: vec![0.0; lags.len()], lags, limit: 3.0 / (n_samples as f64).sqrt() }
}

/// `task(0..n)` side by side on the work-stealing pool, in index order; the first error in that
/// order, whichever thread met it, so that a failure reads the same on every run.
fn in_parallel<T: Send>(
    n: usize,
    task: impl Fn(usize) -> Result<T, DetectError> + Sync + Send,
) -> Result<Vec<T>, DetectError> {
    let results: Vec<Result<T, DetectError>> = (0..n).into_par_iter().map(task).collect();
    results.into_iter().collect()
}

/// For each of two or more channels, the names and signals of all the others. Each channel is
/// moved into the last set that holds it and copied into the ones before: a long record's
/// columns, which two inputs' sets hold once each, as the channels did.
fn leave_one_out(names: &[String], signals: Vec<Vec<f64>>) -> Vec<(Vec<String>, Signals)> {
    let n = signals.len();
    let last_set_of = |k: usize| if k == n - 1 { n - 2 } else { n - 1 };
    let mut channels: Vec<Option<Vec<f64>>> = signals.into_iter().map(Some).collect();
    (0..n)
        .map(|skip| {
            let others: Vec<usize> = (0..n).filter(|&k| k != skip).collect();
            let names = others.iter().map(|&k| names[k].clone()).collect();
            let signals = others
                .iter()
                .map(|&k| {
                    let channel = &mut channels[k];
                    if last_set_of(k) == skip { channel.take() } else { channel.clone() }
                        .expect("a channel is moved out only into its last set")
                })
                .collect();
            // Every channel is a simulation over the same samples, so they cannot be ragged.
            (names, Signals::from_channels(signals).expect("simulations share one length"))
        })
        .collect()
}

/// Channel `j` of [`leave_one_out`]'s sets, read from a set that holds it.
fn among_others(others_of: &[(Vec<String>, Signals)], j: usize) -> &[f64] {
    let set = if j == 0 { 1 } else { 0 };
    others_of[set].1.channel(if j < set { j } else { j - 1 })
}

fn difference(a: &[f64], b: &[f64]) -> Vec<f64> {
    a.iter().zip(b).map(|(x, y)| x - y).collect()
}

/// `a − b` in `b`'s buffer: a long record's decorrelated signals then cost no second copy.
fn subtracted_from(a: &[f64], mut b: Vec<f64>) -> Vec<f64> {
    for (b, a) in b.iter_mut().zip(a) {
        *b = a - *b;
    }
    b
}

fn rms(v: &[f64]) -> f64 {
    rms_of(v.iter().copied(), v.len())
}

/// The root mean square of the `n` values of `values`.
fn rms_of(values: impl Iterator<Item = f64>, n: usize) -> f64 {
    (values.map(|x| x * x).sum::<f64>() / n.max(1) as f64).sqrt()
}

fn is_round_off(signal: &[f64], scale: f64) -> bool {
    rms(signal) <= ROUND_OFF * scale
}
