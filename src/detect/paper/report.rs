//! What the paper's method reports: every decorrelation model with its order sweep, and each
//! submodel's correlation function and verdict.

use std::ops::Range;

use super::PaperSettings;
use crate::detect::CrossCorrelation;
use crate::ident::{ArxOrders, FittedArx, SweepResult, SweepRow};

/// What a decorrelation model explains, and from what (0-based indices).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum DecorrelationRole {
    /// Step (a): `u_j` from every setpoint; its simulation is `û^r_j`.
    InputFromSetpoints {
        /// `j`.
        input: usize,
    },
    /// Step (b): `û^r_j` from the other inputs' `û^r`; what is left is `ε_uj`.
    InputFromOtherInputs {
        /// `j`.
        input: usize,
    },
    /// Step (c): `e_output` from the `û^r` of every input but `input`; what is left is the
    /// residual side of the correlation for `G(output, input)`.
    ResidualFromOtherInputs {
        /// The residual's output `i`.
        output: usize,
        /// The input `j` left out of the regressors.
        input: usize,
    },
}

/// One decorrelation model: its order sweep (every row) and the chosen model.
#[derive(Debug, Clone, PartialEq)]
pub struct DecorrelationModel {
    /// `u1_r`, `eps_u1` or `eps_e1|u2` (1-based, the names of the reference analysis; for
    /// `eps_e{i}|u{j}` the model serves `Gij`, so `u_j` is the input it is *not* given).
    pub name: String,
    /// What it explains, and from what.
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
    /// The chosen order's row of the sweep.
    pub fn chosen_row(&self) -> &SweepRow {
        &self.sweep.rows[self.sweep.chosen]
    }

    /// The chosen orders.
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
    /// Both sides of the correlation carry information, and it was computed.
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
    /// 0-based output (row).
    pub output: usize,
    /// 0-based input (column).
    pub input: usize,
    /// `corr(ε_uj, ε_eij)` at each lag; a positive lag means the residual lags the input. Its
    /// `limit` field is `3/√N` whatever limit was applied.
    pub correlation: CrossCorrelation,
    /// The limit applied at every lag.
    pub limit: f64,
    /// The largest `|corr|` over the lags.
    pub max_abs: f64,
    /// The lag where it is reached.
    pub lag_of_max: i32,
    /// Whether any lag leaves the limit band.
    pub flagged: bool,
    /// Whether the correlation could be computed.
    pub status: CorrelationStatus,
}

/// What the paper's method found.
#[derive(Debug, Clone, PartialEq)]
pub struct PaperReport {
    /// The settings the method ran with.
    pub settings: PaperSettings,
    /// The samples analysed.
    pub n_samples: usize,
    /// The samples that identify each decorrelation model.
    pub id_rows: Range<usize>,
    /// The samples that validate them (their PPE).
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

    pub(super) fn per_submodel<T>(&self, f: impl Fn(&SubmodelCorrelation) -> T) -> Vec<Vec<T>> {
        self.submodels.iter().map(|row| row.iter().map(&f).collect()).collect()
    }
}
