//! How the paper's method is run: the decorrelation models' family, orders and delays, the
//! limit band, and the checks of those settings against the data.

use std::ops::{Range, RangeInclusive};

use super::DetectError;
use crate::ident::{Criterion, Prediction, RowStart, SweepFamily};

/// The model family of every decorrelation model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum DecorrelationFamily {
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
    /// (no-mismatch) data set through [`baseline_limits`](crate::detect::baseline_limits).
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
    /// The family of every decorrelation model.
    pub family: DecorrelationFamily,
    /// ARX orders `na = nb` swept for every decorrelation model.
    pub arx_orders: RangeInclusive<usize>,
    /// FIR orders `m` swept for every decorrelation model.
    pub fir_orders: RangeInclusive<usize>,
    /// Where each order's identification equations begin: at its own first usable sample
    /// ([`RowStart::PerOrder`], what MATLAB's `arx` and the reference analysis do).
    pub row_start: RowStart,
    /// The correlation function covers lags `−max_lag..=max_lag`.
    pub max_lag: usize,
    /// The limit band each submodel's correlation is compared with.
    pub limits: PaperLimits,
    /// The first `round(id_fraction · N)` samples identify each decorrelation model, the rest
    /// validate it.
    pub id_fraction: f64,
    /// How each sweep chooses its order: the PPE of simulation on the validation samples.
    pub selection: Criterion,
    /// The input delays of the three kinds of decorrelation model.
    pub delays: PaperDelays,
}

impl Default for PaperSettings {
    fn default() -> Self {
        Self {
            family: DecorrelationFamily::Arx,
            arx_orders: SweepFamily::DEFAULT_ARX_ORDERS,
            fir_orders: SweepFamily::DEFAULT_FIR_ORDERS,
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
        Self { family: DecorrelationFamily::Fir, ..Self::default() }
    }

    pub(super) fn orders_field(&self) -> &'static str {
        match self.family {
            DecorrelationFamily::Arx => "arx_orders",
            DecorrelationFamily::Fir => "fir_orders",
        }
    }

    pub(super) fn sweep_family(&self) -> SweepFamily {
        match self.family {
            DecorrelationFamily::Arx => SweepFamily::Arx { orders: self.arx_orders.clone() },
            DecorrelationFamily::Fir => SweepFamily::Fir { orders: self.fir_orders.clone() },
        }
    }

    /// The identification and validation samples of `n_samples`.
    pub(super) fn split(&self, n_samples: usize) -> (Range<usize>, Range<usize>) {
        // id_fraction lies in (0, 1), so the product is a finite sample count.
        let split = (self.id_fraction * n_samples as f64).round() as usize;
        (0..split, split..n_samples)
    }

    /// Checks the settings against the data's shape before anything is fitted.
    pub(super) fn validate(&self, n_outputs: usize, n_inputs: usize, n_samples: usize) -> Result<(), DetectError> {
        let setting = |field: &'static str, reason: String| DetectError::Setting { field, reason };
        let orders = match self.family {
            DecorrelationFamily::Arx => &self.arx_orders,
            DecorrelationFamily::Fir => &self.fir_orders,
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
