//! The settings of a row fit.

use std::ops::Range;

/// Knobs of the nonlinear fit; the defaults suit sampled FOPDT-like process data.
#[derive(Debug, Clone, PartialEq)]
pub struct RowFitSettings {
    /// Added dead times tried (in samples) when looking for a start point.
    pub delay_grid_samples: Range<i32>,
    /// Time-constant factors tried when looking for a start point. The default steps by √2:
    /// in a loop that swings, a time constant halfway between factors 2 apart is matched
    /// better by a whole sample or two of dead time, and the iteration from that start stops
    /// in another minimum.
    pub tau_grid: Vec<f64>,
    /// Most Levenberg–Marquardt iterations of one fit.
    pub max_iterations: usize,
    /// The fit has converged when a Gauss–Newton step would lower the RSS by less than this
    /// many noise variances: an F statistic `ΔRSS/(q σ²)` then moves by less than
    /// `rss_tolerance / q`, and every estimate lies within `√rss_tolerance` standard errors of
    /// the optimum. A step that lowered it by less than ten times this also ends the fit (at a
    /// kink the linear model's prediction is the weaker sign).
    pub rss_tolerance: f64,
    /// Fits of more rows than this iterate on the leading `subset_rows` rows (plenty to place
    /// the optimum within a fraction of its basin) and then finish on all rows, so that a long
    /// record costs a few passes over it per fit.
    pub subset_rows: usize,
}

impl Default for RowFitSettings {
    fn default() -> Self {
        Self {
            delay_grid_samples: -2..8,
            tau_grid: vec![0.5, std::f64::consts::FRAC_1_SQRT_2, 1.0, std::f64::consts::SQRT_2, 2.0],
            max_iterations: 60,
            rss_tolerance: 1e-3,
            subset_rows: 20_000,
        }
    }
}
