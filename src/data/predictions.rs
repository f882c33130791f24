//! The controller's own predictions `ym`, when a file carries them, against the prediction of
//! the model under test.
//!
//! An analysis never takes a file's `ym` for the model's prediction: the controller that
//! recorded it may run another model than the one under test. The two are compared instead,
//! and where they differ beyond round-off the controller's model is not the one given: a
//! finding of its own, whatever the detection says of the model against the plant.
//!
//! The comparison reads the prepared data (deviation variables, the model at the data's sample
//! time), so it must not see as a disagreement what the preparation changed:
//!
//! - **Levels.** A constant difference is an operating point (the file's `ym` around the
//!   controller's, the data around an estimated one), not a model: it is reported as the
//!   `offset` and left out of the difference.
//! - **Excluded samples.** They are not compared, and neither are the samples within the
//!   model's memory after one: an input filled in there moves the prediction for as long as the
//!   model remembers it. The record's start counts as such a gap, since the controller's model
//!   need not have been at rest when the record began, while the prediction starts from rest.

use super::Dataset;
use crate::plant::TfMatrix;
use crate::signal::Signals;

/// Largest RMS difference between a file's `ym` and the model's prediction, as a share of the
/// larger of their RMS values, for which the file's predictions still count as the model's
/// own.
///
/// Round-off stays far below it: exported numbers keep at least six significant digits (a
/// relative error of 5·10⁻⁷ of the level; in deviation variables the level may be a hundred
/// times the signal's spread, as a composition of 96 % moving by 1 %, so up to 5·10⁻⁵ of
/// the RMS), and the controller's own arithmetic (its realisation of the same discrete model,
/// perhaps in single precision) adds about 10⁻⁷. A model that differs enough to matter moves
/// the prediction by more: a gain 1 % off on a path that carries a tenth of an output's
/// movement already gives 10⁻³. Measured on the paper's case exported in absolute units at six
/// significant digits with gaps (`tests/measured_data.rs`): 3·10⁻⁵ at XD and 4·10⁻⁵ at XB
/// from the controller's own model, 0.18 at XB with G21's gain 1 % off.
pub const PREDICTION_TOLERANCE: f64 = 1e-3;

/// What the file's `ym` say of the model under test.
#[derive(Debug, Clone, PartialEq)]
pub struct PredictionCheck {
    /// The share of the RMS the predictions may differ by (see [`PREDICTION_TOLERANCE`]).
    pub tolerance: f64,
    /// Samples left out after the record's start and after each excluded sample: the model's
    /// memory, until a transient as large as the signal has decayed below `tolerance`.
    pub memory: usize,
    /// Samples compared.
    pub n_compared: usize,
    /// One per output.
    pub outputs: Vec<OutputPredictionCheck>,
}

/// One output's comparison, over the compared samples.
#[derive(Debug, Clone, PartialEq)]
pub struct OutputPredictionCheck {
    /// 0-based output.
    pub output: usize,
    /// RMS of `ym − prediction` less its mean.
    pub rms_difference: f64,
    /// RMS of the model's prediction less its mean.
    pub rms_prediction: f64,
    /// RMS of the file's `ym` less its mean.
    pub rms_recorded: f64,
    /// `rms_difference` over the larger of `rms_prediction` and `rms_recorded` (0 when both
    /// are 0).
    pub share: f64,
    /// Mean of `ym − prediction`: a difference of levels, not of models.
    pub offset: f64,
    /// `share ≤ tolerance`; `None` when no sample could be compared.
    pub agrees: Option<bool>,
}

impl PredictionCheck {
    /// The outputs whose file predictions do not come from the model.
    pub fn disagreeing(&self) -> impl Iterator<Item = &OutputPredictionCheck> {
        self.outputs.iter().filter(|o| o.agrees == Some(false))
    }
}

/// The file's `ym` of `dataset` against `predicted`, the prediction of `model` from the
/// dataset's `u` (both as prepared); `None` when the dataset has no `ym`.
pub fn check_predictions(
    dataset: &Dataset,
    model: &TfMatrix,
    predicted: &Signals,
    tolerance: f64,
) -> Option<PredictionCheck> {
    let recorded = dataset.ym.as_ref()?;
    let memory = memory_samples(model, tolerance);
    let compared = compared_samples(&dataset.excluded, memory);
    let outputs = (0..recorded.n_channels())
        .map(|i| compare_output(i, recorded.channel(i), predicted.channel(i), &compared, tolerance))
        .collect();
    Some(PredictionCheck { tolerance, memory, n_compared: compared.len(), outputs })
}

/// Samples after which a transient of the model has decayed to `tolerance` of its size: the
/// longest dead time plus `ln(1/tolerance)` times the sum of the time constants on any path
/// (a chain of lags settles no later than that), and the sample the hold adds.
fn memory_samples(model: &TfMatrix, tolerance: f64) -> usize {
    let decay = (1.0 / tolerance).ln();
    let longest = model
        .submodels()
        .iter()
        .flatten()
        .map(|s| s.delay() + decay * s.time_constants().iter().sum::<f64>())
        .fold(0.0, f64::max);
    // An integrating path never forgets (infinite memory), which the cast saturates.
    (longest / model.ts()).ceil() as usize + 1
}

/// The samples neither excluded nor within `memory` after an excluded sample or the start.
fn compared_samples(excluded: &[bool], memory: usize) -> Vec<usize> {
    let mut resume = memory;
    let mut compared = Vec::with_capacity(excluded.len());
    for (k, &bad) in excluded.iter().enumerate() {
        if bad {
            resume = k.saturating_add(1).saturating_add(memory);
        } else if k >= resume {
            compared.push(k);
        }
    }
    compared
}

fn compare_output(
    output: usize,
    recorded: &[f64],
    predicted: &[f64],
    compared: &[usize],
    tolerance: f64,
) -> OutputPredictionCheck {
    let n = compared.len().max(1) as f64;
    let mean = |values: &dyn Fn(usize) -> f64| compared.iter().map(|&k| values(k)).sum::<f64>() / n;
    let rms_about_mean = |values: &dyn Fn(usize) -> f64| {
        let centre = mean(values);
        (compared.iter().map(|&k| (values(k) - centre).powi(2)).sum::<f64>() / n).sqrt()
    };
    let difference = |k: usize| recorded[k] - predicted[k];
    let rms_difference = rms_about_mean(&difference);
    let rms_prediction = rms_about_mean(&|k| predicted[k]);
    let rms_recorded = rms_about_mean(&|k| recorded[k]);
    let scale = rms_prediction.max(rms_recorded);
    // The difference's RMS is at most the sum of the two, so both flat means no difference.
    let share = if scale > 0.0 { rms_difference / scale } else { 0.0 };
    OutputPredictionCheck {
        output,
        rms_difference,
        rms_prediction,
        rms_recorded,
        share,
        offset: mean(&difference),
        agrees: (!compared.is_empty()).then_some(share <= tolerance),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plant::{Submodel, wood_berry};

    fn first_order(gain: f64) -> TfMatrix {
        TfMatrix::new(1.0, vec![vec![Submodel::fopdt(gain, 2.0, 1.0)]], vec![], vec![]).unwrap()
    }

    fn dataset(u: Vec<f64>, ym: Vec<f64>) -> Dataset {
        let n = u.len();
        let one = |v: Vec<f64>| Signals::from_channels(vec![v]).unwrap();
        Dataset::new(None, Signals::zeros(1, n), one(u), Signals::zeros(1, n), Some(one(ym))).unwrap()
    }

    fn square_wave(n: usize) -> Vec<f64> {
        (0..n).map(|k| if (k / 25) % 2 == 0 { 1.0 } else { -1.0 }).collect()
    }

    #[test]
    fn the_models_own_predictions_agree_up_to_an_offset_and_another_gain_does_not() {
        let model = first_order(2.0);
        let u = square_wave(400);
        let data = Dataset { ym: None, ..dataset(u.clone(), vec![0.0; 400]) };
        let predicted = model.discretise().simulate(&data.u);
        assert_eq!(check_predictions(&data, &model, &predicted, PREDICTION_TOLERANCE), None, "no ym, no check");

        let shifted: Vec<f64> = predicted.channel(0).iter().map(|p| p + 0.3).collect();
        let check = check_predictions(&dataset(u.clone(), shifted), &model, &predicted, PREDICTION_TOLERANCE).unwrap();
        let output = &check.outputs[0];
        assert_eq!(output.agrees, Some(true), "{output:?}");
        assert!((output.offset - 0.3).abs() < 1e-12 && output.share < 1e-12, "{output:?}");

        let other = first_order(2.1).discretise().simulate(&data.u);
        let check = check_predictions(&dataset(u, other.channel(0).to_vec()), &model, &predicted, PREDICTION_TOLERANCE)
            .unwrap();
        let output = &check.outputs[0];
        assert_eq!(output.agrees, Some(false), "{output:?}");
        assert!((output.share - 0.05 / 1.05).abs() < 1e-9, "a 5 % gain is 5 % of the larger RMS: {output:?}");
        assert_eq!(check.disagreeing().count(), 1);
    }

    #[test]
    fn samples_within_the_models_memory_after_a_gap_or_the_start_are_not_compared() {
        // Delay 1 plus ln(1000)·2 = 14.8, ceiled, plus the hold's sample.
        let model = first_order(2.0);
        assert_eq!(memory_samples(&model, PREDICTION_TOLERANCE), 16);
        assert_eq!(memory_samples(&wood_berry(), PREDICTION_TOLERANCE), 150, "G12: 3 + 6.9 × 21 = 148.1");
        let mut excluded = vec![false; 60];
        excluded[30] = true;
        let compared = compared_samples(&excluded, 16);
        assert_eq!(compared, (16..30).chain(47..60).collect::<Vec<_>>());
        assert!(compared_samples(&excluded, usize::MAX).is_empty(), "an integrator never forgets");

        // The record starts with the controller's model away from rest, and an input is filled
        // in at sample 200: neither shows as a disagreement.
        let u = square_wave(400);
        let mut truth = model.discretise().simulate(&Signals::from_channels(vec![u.clone()]).unwrap()).into_channels();
        truth[0].iter_mut().take(16).enumerate().for_each(|(k, v)| *v += 5.0 * 0.6f64.powi(k as i32));
        let mut filled = u.clone();
        filled[200] = filled[199] + 3.0;
        let data = dataset(filled, truth.remove(0));
        let mut mask = vec![false; 400];
        mask[200] = true;
        let data = data.with_excluded(mask).unwrap();
        let predicted = model.discretise().simulate(&data.u);
        let check = check_predictions(&data, &model, &predicted, PREDICTION_TOLERANCE).unwrap();
        assert_eq!(check.n_compared, 400 - 16 - 17);
        assert_eq!(check.outputs[0].agrees, Some(true), "{:?}", check.outputs[0]);

        let short = dataset(vec![1.0; 10], vec![0.0; 10]);
        let predicted = model.discretise().simulate(&short.u);
        let check = check_predictions(&short, &model, &predicted, PREDICTION_TOLERANCE).unwrap();
        assert_eq!((check.n_compared, check.outputs[0].agrees), (0, None), "nothing left to compare");
    }
}
