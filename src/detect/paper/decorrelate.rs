//! The decorrelation models of one analysis: order sweeps of the signals that share regressors,
//! run together, each chosen model simulated over every sample.

use std::ops::Range;

use super::{DecorrelationModel, DecorrelationRole, DetectError, PaperSettings};
use crate::ident::{IdentError, OrderSweep, sweep_orders_together};
use crate::signal::Signals;

/// The settings every decorrelation model of one analysis shares.
pub(super) struct Decorrelator<'a> {
    pub(super) settings: &'a PaperSettings,
    pub(super) id_rows: Range<usize>,
    pub(super) val_rows: Range<usize>,
}

/// A signal a decorrelation model explains, with its names.
pub(super) struct Explained<'d> {
    pub(super) role: DecorrelationRole,
    pub(super) name: String,
    pub(super) target: String,
    pub(super) y: &'d [f64],
}

pub(super) struct Fitted {
    pub(super) model: DecorrelationModel,
    /// The chosen model's simulated response to its regressors, over every sample.
    pub(super) simulated: Vec<f64>,
}

impl Decorrelator<'_> {
    /// The decorrelation models of signals explained by the same regressors `u` (one sweep
    /// each, run together so that they share what the regressors alone determine), with each
    /// chosen model's response to `u`. Fails with the first signal's error, in order.
    pub(super) fn fit(
        &self,
        explained: Vec<Explained<'_>>,
        regressors: Vec<String>,
        u: &Signals,
        nk: usize,
    ) -> Result<Vec<Fitted>, DetectError> {
        self.fit_reporting(explained, regressors, u, nk).map_err(|(_, err)| err)
    }

    /// [`Decorrelator::fit`], with the index of the signal that failed.
    pub(super) fn fit_reporting(
        &self,
        explained: Vec<Explained<'_>>,
        regressors: Vec<String>,
        u: &Signals,
        nk: usize,
    ) -> Result<Vec<Fitted>, (usize, DetectError)> {
        let sweep = OrderSweep {
            family: self.settings.sweep_family(),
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
