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
use std::ops::{Range, RangeInclusive};

use super::crosscorr::{CrossCorrError, CrossCorrelation, crosscorr};
use super::localise::{DetectError, check_dimensions, model_predictions};
use crate::data::Dataset;
use crate::ident::{
    ArxOrders, Criterion, FittedArx, IdentError, OrderSweep, Prediction, RowStart, SweepResult, SweepRow,
    SweepStructure, sweep_orders_together,
};
use crate::plant::TfMatrix;
use crate::signal::Signals;

/// A signal whose RMS is below this fraction of the RMS of what it was derived from is
/// floating-point round-off (a residual of a model that explains the output exactly, an input
/// the others explain exactly), not information: correlating it would only measure how the
/// simulation rounds.
const ROUND_OFF: f64 = 1e-9;

/// The model family of every decorrelation model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum DecorrelationStructure {
    /// ARX `[n n nk]` (the same `nb = n` for every regressor), `n` from
    /// [`PaperSettings::arx_orders`].
    Arx,
    /// FIR with `m` taps per regressor, `m` from [`PaperSettings::fir_orders`].
    Fir,
}

/// The limit band a submodel's correlation function is compared with, at every lag.
#[derive(Debug, Clone, PartialEq)]
pub enum PaperLimits {
    /// `±3/√N` (the paper's 0.0671 for N = 2000): the 3σ band of the correlation of two
    /// independent white series.
    Sigma3,
    /// `±k/√N` for another `k`: a wider band for fewer false alarms, a narrower one to see more.
    Sigmas(f64),
    /// One limit per submodel, `limits[i][j]` for `Gij` (0-based), usually from a baseline
    /// (no-mismatch) data set through [`baseline_limits`].
    Baseline(Vec<Vec<f64>>),
}

/// The input delays of the three kinds of decorrelation model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct PaperDelays {
    /// Step (a), setpoints → input: 0, the controller moves `u(k)` on `r(k)`.
    pub r_to_u: usize,
    /// Step (b), the other inputs' `û^r` → `û^r_j`: 0, inputs move together at the same sample.
    pub u_to_u: usize,
    /// Step (c), the other inputs' `û^r` → residual: 1, no plant responds within the sample.
    pub u_to_e: usize,
}

impl Default for PaperDelays {
    fn default() -> Self {
        Self { r_to_u: 0, u_to_u: 0, u_to_e: 1 }
    }
}

/// How the paper's method is run. [`PaperSettings::default`] is the paper's analysis with ARX
/// decorrelation models; [`PaperSettings::fir`] the same with FIR.
#[derive(Debug, Clone, PartialEq)]
pub struct PaperSettings {
    pub structure: DecorrelationStructure,
    /// ARX orders `na = nb` swept for every decorrelation model.
    pub arx_orders: RangeInclusive<usize>,
    /// FIR orders `m` swept for every decorrelation model.
    pub fir_orders: RangeInclusive<usize>,
    /// Where each order's identification equations begin: at its own first usable sample
    /// ([`RowStart::PerOrder`], what MATLAB's `arx` and the reference analysis do).
    pub row_start: RowStart,
    /// The correlation function covers lags `−max_lag..=max_lag`.
    pub max_lag: usize,
    pub limits: PaperLimits,
    /// The first `round(id_fraction · N)` samples identify each decorrelation model, the rest
    /// validate it.
    pub id_fraction: f64,
    /// How each sweep chooses its order: the PPE of simulation on the validation samples.
    pub selection: Criterion,
    pub delays: PaperDelays,
}

impl Default for PaperSettings {
    fn default() -> Self {
        Self {
            structure: DecorrelationStructure::Arx,
            arx_orders: SweepStructure::DEFAULT_ARX_ORDERS,
            fir_orders: SweepStructure::DEFAULT_FIR_ORDERS,
            row_start: RowStart::PerOrder,
            max_lag: 20,
            limits: PaperLimits::Sigma3,
            id_fraction: 0.5,
            selection: Criterion::Ppe(Prediction::Simulation),
            delays: PaperDelays::default(),
        }
    }
}

impl PaperSettings {
    /// The paper's analysis with ARX decorrelation models.
    pub fn arx() -> Self {
        Self::default()
    }

    /// The paper's analysis with FIR decorrelation models.
    pub fn fir() -> Self {
        Self { structure: DecorrelationStructure::Fir, ..Self::default() }
    }

    fn orders_field(&self) -> &'static str {
        match self.structure {
            DecorrelationStructure::Arx => "arx_orders",
            DecorrelationStructure::Fir => "fir_orders",
        }
    }

    fn sweep_structure(&self) -> SweepStructure {
        match self.structure {
            DecorrelationStructure::Arx => SweepStructure::Arx { orders: self.arx_orders.clone() },
            DecorrelationStructure::Fir => SweepStructure::Fir { orders: self.fir_orders.clone() },
        }
    }

    /// The identification and validation samples of `n_samples`.
    fn split(&self, n_samples: usize) -> (Range<usize>, Range<usize>) {
        // id_fraction lies in (0, 1), so the product is a finite sample count.
        let split = (self.id_fraction * n_samples as f64).round() as usize;
        (0..split, split..n_samples)
    }

    /// Checks the settings against the data's shape before anything is fitted.
    fn validate(&self, n_outputs: usize, n_inputs: usize, n_samples: usize) -> Result<(), DetectError> {
        let setting = |field: &'static str, reason: String| DetectError::Setting { field, reason };
        let orders = match self.structure {
            DecorrelationStructure::Arx => &self.arx_orders,
            DecorrelationStructure::Fir => &self.fir_orders,
        };
        if *orders.start() == 0 || orders.start() > orders.end() {
            return Err(setting(
                self.orders_field(),
                format!("must be a non-empty range of orders from 1 up, got {}..={}", orders.start(), orders.end()),
            ));
        }
        if !(self.id_fraction > 0.0 && self.id_fraction < 1.0) {
            return Err(setting("id_fraction", format!("must lie strictly between 0 and 1, got {}", self.id_fraction)));
        }
        let (id, val) = self.split(n_samples);
        if id.is_empty() || val.is_empty() {
            return Err(setting(
                "id_fraction",
                format!("leaves no identification or no validation sample of the {n_samples} samples"),
            ));
        }
        if self.max_lag >= n_samples {
            return Err(setting("max_lag", format!("must be below the {n_samples} samples, got {}", self.max_lag)));
        }
        if let PaperLimits::Sigmas(k) = self.limits
            && !(k.is_finite() && k > 0.0)
        {
            return Err(setting("limits", format!("the limit must be a positive number of sigmas, got {k}")));
        }
        if let PaperLimits::Baseline(limits) = &self.limits {
            if limits.len() != n_outputs {
                return Err(DetectError::Dimension { field: "limits", expected: n_outputs, found: limits.len() });
            }
            for row in limits {
                if row.len() != n_inputs {
                    return Err(DetectError::Dimension { field: "limits", expected: n_inputs, found: row.len() });
                }
                if let Some(bad) = row.iter().find(|l| !(l.is_finite() && **l > 0.0)) {
                    return Err(setting(
                        "limits",
                        format!("every baseline limit must be finite and positive, got {bad}"),
                    ));
                }
            }
        }
        Ok(())
    }
}

/// What a decorrelation model explains, and from what (0-based indices).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum DecorrelationRole {
    /// Step (a): `u_j` from every setpoint; its simulation is `û^r_j`.
    InputFromSetpoints { input: usize },
    /// Step (b): `û^r_j` from the other inputs' `û^r`; what is left is `ε_uj`.
    InputFromOtherInputs { input: usize },
    /// Step (c): `e_output` from the `û^r` of every input but `input`; what is left is the
    /// residual side of the correlation for `G(output, input)`.
    ResidualFromOtherInputs { output: usize, input: usize },
}

/// One decorrelation model: its order sweep (every row) and the chosen model.
#[derive(Debug, Clone, PartialEq)]
pub struct DecorrelationModel {
    /// `u1_r`, `eps_u1` or `eps_e1|u2` (1-based, the names of the reference analysis; for
    /// `eps_e{i}|u{j}` the model serves `Gij`, so `u_j` is the input it is *not* given).
    pub name: String,
    pub role: DecorrelationRole,
    /// The signal explained: `u1`, `u1_r`, `e1`.
    pub target: String,
    /// The regressors, in the order of the model's `B` polynomials: `r1`, `u2_r`, ….
    pub regressors: Vec<String>,
    /// The input delay of every regressor.
    pub nk: usize,
    /// Every order tried (PPE one-step and simulation on the validation samples, stability)
    /// and the chosen one.
    pub sweep: SweepResult,
}

impl DecorrelationModel {
    pub fn chosen_row(&self) -> &SweepRow {
        &self.sweep.rows[self.sweep.chosen]
    }

    pub fn chosen_orders(&self) -> &ArxOrders {
        &self.chosen_row().orders
    }

    /// The chosen model: `a()` and `b()` are the paper's Tables 2 and 4.
    pub fn chosen_model(&self) -> &FittedArx {
        &self.sweep.chosen_model
    }
}

/// Whether a submodel's correlation could be computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum CorrelationStatus {
    Computed,
    /// The residual `e_i` is round-off of the model's own prediction: the model explains
    /// `y_i` exactly, nothing correlates with it (reported as zero at every lag).
    ZeroResidual,
    /// Nothing of `u_j` is left once the setpoints' effect is kept and the other inputs are
    /// removed: the data do not excite this input on its own, so the method cannot test it.
    InputNotExcited,
}

/// The correlation function of one submodel and its verdict.
#[derive(Debug, Clone, PartialEq)]
pub struct SubmodelCorrelation {
    /// 0-based output (row) and input (column).
    pub output: usize,
    pub input: usize,
    /// `corr(ε_uj, ε_eij)` at each lag; a positive lag means the residual lags the input. Its
    /// `limit` field is `3/√N` whatever limit was applied.
    pub correlation: CrossCorrelation,
    /// The limit applied at every lag.
    pub limit: f64,
    pub max_abs: f64,
    pub lag_of_max: i32,
    pub flagged: bool,
    pub status: CorrelationStatus,
}

/// What the paper's method found.
#[derive(Debug, Clone, PartialEq)]
pub struct PaperReport {
    pub settings: PaperSettings,
    pub n_samples: usize,
    pub id_rows: Range<usize>,
    pub val_rows: Range<usize>,
    /// `submodels[i][j]` for `Gij` (0-based).
    pub submodels: Vec<Vec<SubmodelCorrelation>>,
    /// Flagged `(output, input)` pairs, 0-based, row by row.
    pub flagged: Vec<(usize, usize)>,
    /// Every decorrelation model: step (a) per input, step (b) per input (when there is more
    /// than one input), step (c) per submodel whose residual is not zero.
    pub models: Vec<DecorrelationModel>,
}

impl PaperReport {
    /// The m×n matrix of max |correlation| over the lags (Eq. 11).
    pub fn max_abs_corr(&self) -> Vec<Vec<f64>> {
        self.per_submodel(|s| s.max_abs)
    }

    /// The lag at which each max |correlation| occurs.
    pub fn lag_of_max(&self) -> Vec<Vec<i32>> {
        self.per_submodel(|s| s.lag_of_max)
    }

    /// The limit applied to each submodel.
    pub fn limits(&self) -> Vec<Vec<f64>> {
        self.per_submodel(|s| s.limit)
    }

    /// The decorrelation model called `name` (`u1_r`, `eps_u2`, `eps_e1|u2`, …).
    pub fn model(&self, name: &str) -> Option<&DecorrelationModel> {
        self.models.iter().find(|m| m.name == name)
    }

    fn per_submodel<T>(&self, f: impl Fn(&SubmodelCorrelation) -> T) -> Vec<Vec<T>> {
        self.submodels.iter().map(|row| row.iter().map(&f).collect()).collect()
    }
}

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

/// Runs the paper's partial-correlation analysis of `dataset` against `model`.
///
/// Checks the shapes and settings first; `ym` is the dataset's or, when it has none, the
/// model's simulation from `u`. Fails with a [`DetectError`] naming the field when a signal
/// a decorrelation model needs does not vary over the validation samples or the data are too
/// short for the largest order.
pub fn paper_method(dataset: &Dataset, model: &TfMatrix, settings: &PaperSettings) -> Result<PaperReport, DetectError> {
    check_dimensions(dataset, model)?;
    let (n_outputs, n_inputs, n_samples) = (dataset.n_outputs(), dataset.n_inputs(), dataset.n_samples());
    settings.validate(n_outputs, n_inputs, n_samples)?;
    let (id_rows, val_rows) = settings.split(n_samples);
    let decorrelator = Decorrelator { settings, id_rows: id_rows.clone(), val_rows: val_rows.clone() };
    let ym = model_predictions(dataset, model);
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

    // (b) ε_uj: û^r_j without what the other inputs' û^r explain.
    let eps_u = if n_inputs == 1 {
        u_r.clone()
    } else {
        // Each input has other regressors: the sweeps run side by side.
        let step_b = in_parallel(n_inputs, |j| {
            let (names, others) = all_but(j, &u_r_names, &u_r);
            let explained = vec![Explained {
                role: DecorrelationRole::InputFromOtherInputs { input: j },
                name: format!("eps_u{}", j + 1),
                target: u_r_names[j].clone(),
                y: &u_r[j],
            }];
            let mut fitted = decorrelator.fit(explained, names, &others, settings.delays.u_to_u)?;
            Ok(fitted.pop().expect("one model per signal explained"))
        })?;
        step_b
            .into_iter()
            .enumerate()
            .map(|(j, fitted)| {
                models.push(fitted.model);
                difference(&u_r[j], &fitted.simulated)
            })
            .collect()
    };
    let input_excited: Vec<bool> = (0..n_inputs).map(|j| !is_round_off(&eps_u[j], rms(dataset.u.channel(j)))).collect();

    // (c) ε_eij, for every submodel that has a residual and an excited input; then (d).
    let residuals: Vec<Vec<f64>> = (0..n_outputs).map(|i| difference(dataset.y.channel(i), ym.channel(i))).collect();
    let zero_residual: Vec<bool> = (0..n_outputs)
        .map(|i| is_round_off(&residuals[i], rms(dataset.y.channel(i)).max(rms(ym.channel(i)))))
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
            let (names, others) = all_but(j, &u_r_names, &u_r);
            decorrelator
                .fit_reporting(explained, names, &others, settings.delays.u_to_e)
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
    // (d) the correlation of each computed submodel, in row order.
    let decorrelated: Vec<(Vec<f64>, Option<DecorrelationModel>)> = computed
        .iter()
        .map(|&(i, j)| match step_c_fits[j].next() {
            Some(fitted) => (difference(&residuals[i], &fitted.simulated), Some(fitted.model)),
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

/// The settings every decorrelation model of one analysis shares.
struct Decorrelator<'a> {
    settings: &'a PaperSettings,
    id_rows: Range<usize>,
    val_rows: Range<usize>,
}

/// A signal a decorrelation model explains, with its names.
struct Explained<'d> {
    role: DecorrelationRole,
    name: String,
    target: String,
    y: &'d [f64],
}

struct Fitted {
    model: DecorrelationModel,
    /// The chosen model's simulated response to its regressors, over every sample.
    simulated: Vec<f64>,
}

impl Decorrelator<'_> {
    /// The decorrelation models of signals explained by the same regressors `u` (one sweep
    /// each, run together so that they share what the regressors alone determine), with each
    /// chosen model's response to `u`. Fails with the first signal's error, in order.
    fn fit(
        &self,
        explained: Vec<Explained<'_>>,
        regressors: Vec<String>,
        u: &Signals,
        nk: usize,
    ) -> Result<Vec<Fitted>, DetectError> {
        self.fit_reporting(explained, regressors, u, nk).map_err(|(_, err)| err)
    }

    /// [`Decorrelator::fit`], with the index of the signal that failed.
    fn fit_reporting(
        &self,
        explained: Vec<Explained<'_>>,
        regressors: Vec<String>,
        u: &Signals,
        nk: usize,
    ) -> Result<Vec<Fitted>, (usize, DetectError)> {
        let sweep = OrderSweep {
            structure: self.settings.sweep_structure(),
            nk: vec![nk; u.n_channels()],
            id_rows: self.id_rows.clone(),
            val_rows: self.val_rows.clone(),
            criterion: self.settings.selection,
            row_start: self.settings.row_start,
        };
        let ys: Vec<&[f64]> = explained.iter().map(|e| e.y).collect();
        let failure =
            |t: usize, e: &Explained<'_>, err: IdentError| (t, self.fit_failure(&e.name, &e.target, e.role, err));
        let results = sweep_orders_together(&ys, u, &sweep).map_err(|(t, err)| failure(t, &explained[t], err))?;
        explained
            .into_iter()
            .zip(results)
            .enumerate()
            .map(|(t, (e, result))| {
                let simulated = result.chosen_model.simulate(u).map_err(|err| failure(t, &e, err))?;
                let model = DecorrelationModel {
                    name: e.name,
                    role: e.role,
                    target: e.target,
                    regressors: regressors.clone(),
                    nk,
                    sweep: result,
                };
                Ok(Fitted { model, simulated })
            })
            .collect()
    }

    /// The error a caller can act on: a signal that does not vary, or data too short for the
    /// orders asked for.
    fn fit_failure(&self, name: &str, target: &str, role: DecorrelationRole, err: IdentError) -> DetectError {
        let field = match (&err, role) {
            (IdentError::TooFewSamples { .. }, _) => self.settings.orders_field(),
            (_, DecorrelationRole::ResidualFromOtherInputs { .. }) => "y",
            (_, DecorrelationRole::InputFromSetpoints { .. }) => "u",
            (_, DecorrelationRole::InputFromOtherInputs { .. }) => "u",
        };
        DetectError::Setting { field, reason: format!("decorrelation model {name} (explaining {target}): {err}") }
    }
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

/// The names and signals of every channel but `skip`.
fn all_but(skip: usize, names: &[String], signals: &[Vec<f64>]) -> (Vec<String>, Signals) {
    let names = names.iter().enumerate().filter(|(k, _)| *k != skip).map(|(_, n)| n.clone()).collect();
    let channels = signals.iter().enumerate().filter(|(k, _)| *k != skip).map(|(_, s)| s.clone()).collect();
    // Every channel is a simulation over the same samples, so they cannot be ragged.
    let signals = Signals::from_channels(channels).expect("simulations share one length");
    (names, signals)
}

fn difference(a: &[f64], b: &[f64]) -> Vec<f64> {
    a.iter().zip(b).map(|(x, y)| x - y).collect()
}

fn rms(v: &[f64]) -> f64 {
    (v.iter().map(|x| x * x).sum::<f64>() / v.len().max(1) as f64).sqrt()
}

fn is_round_off(signal: &[f64], scale: f64) -> bool {
    rms(signal) <= ROUND_OFF * scale
}
