//! Huber's M-estimate of a whitened row whose errors are heavy-tailed (a load that steps), in
//! place of least squares, with the variance correction its tests need.

use super::f_test::{TestLimits, test_row};
use super::rows::WhitenedRow;
use super::{DetectError, SubmodelTest};
use crate::plant::TfMatrix;
use crate::reidentify::{FittedRow, RowFitSettings};
use crate::signal::Samples;
use crate::signal::robust::{self, HUBER_CLIP, robust_scale};

/// Rounds of Huber pseudo-observations (each one least-squares fit) on a heavy-tailed row:
/// the first moves the estimate most of the way from the least-squares one to the Huber one.
const HUBER_ROUNDS: usize = 3;

/// A whitened row's Huber M-estimate in a given structure: the pseudo-observations whose
/// least-squares fit it is, that fit, and its variance correction.
pub(super) struct RobustRow {
    target: Vec<f64>,
    pub(super) fit: FittedRow,
    variance_inflation: f64,
}

impl RobustRow {
    /// The M-estimate started from the least-squares `fit` of `row` in `structure`, or `None`
    /// when that fit's errors are not [`heavy_tailed`] and least squares stands.
    pub(super) fn huber(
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
            let base = row.problem(model, i, Some(&target));
            let fit = base.with_structure(structure).fit(held, Some(&start), settings)?;
            (prediction, start) = (fit.prediction.clone(), fit.perturbations.clone());
            robust = Some(Self { target, fit, variance_inflation });
        }
        Ok(robust)
    }

    /// The tests of the row on the pseudo-observations, corrected for the M-estimate's variance.
    pub(super) fn test(
        self,
        row: &WhitenedRow,
        model: &TfMatrix,
        structure: &TfMatrix,
        i: usize,
        limits: TestLimits,
        settings: &RowFitSettings,
    ) -> Result<(FittedRow, Vec<SubmodelTest>), DetectError> {
        let base = row.problem(model, i, Some(&self.target));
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
pub(super) fn sum_of_squares(target: &[f64], prediction: &[f64], rows: &Samples) -> f64 {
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
