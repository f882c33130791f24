//! The model and its extension side by side, as an engineer checks a model by eye: their
//! predictions against the measured outputs, with the fit on the held-out samples, and their
//! unit-step responses submodel by submodel. The series are thinned to a fixed number of
//! points, so that what a report carries for plotting does not grow with the data.

use std::ops::Range;

use super::improvement::extension_change;
use crate::data::Dataset;
use crate::plant::{Submodel, TfMatrix, discretise};
use crate::signal::{Samples, Signals};

/// Each output's measurement and both predictions, every `stride`-th sample.
#[derive(Debug, Clone, PartialEq)]
pub struct PredictionComparison {
    /// The samples the fit is computed on, `[start, end)`; the ones before estimated the extension.
    pub held_out: Range<usize>,
    /// The sample index of each point of the series.
    pub samples: Vec<usize>,
    /// One per output.
    pub outputs: Vec<OutputComparison>,
}

/// One output of a [`PredictionComparison`].
#[derive(Debug, Clone, PartialEq)]
pub struct OutputComparison {
    /// 1-based output.
    pub output: usize,
    /// [`fit_pct`] of the given model's prediction on the recorded held-out samples.
    pub fit_model_pct: f64,
    /// The same for the extended model's.
    pub fit_extended_pct: f64,
    /// The measured output at each point; `None` where the sample was filled in, not recorded.
    pub measured: Vec<Option<f64>>,
    /// The given model's prediction from the recorded inputs.
    pub model: Vec<f64>,
    /// The extended model's.
    pub extended: Vec<f64>,
}

/// The fit of `prediction` to `y` over `rows`, in percent: `100 · (1 − ‖y − ŷ‖ / ‖y − ȳ‖)`
/// (as MATLAB's `compare` reports it). 100 is exact, 0 no better than the mean, negative
/// worse; NaN where `y` does not vary over `rows`.
pub fn fit_pct(y: &[f64], prediction: &[f64], rows: &Samples) -> f64 {
    let n = rows.len();
    if n == 0 {
        return f64::NAN;
    }
    let mean = rows.iter().map(|k| y[k]).sum::<f64>() / n as f64;
    let error: f64 = rows.iter().map(|k| (y[k] - prediction[k]).powi(2)).sum();
    let spread: f64 = rows.iter().map(|k| (y[k] - mean).powi(2)).sum();
    if spread > 0.0 { 100.0 * (1.0 - (error / spread).sqrt()) } else { f64::NAN }
}

/// The measured outputs against `model`'s prediction `nominal` (its simulation from the
/// recorded inputs) and the extended model's, with the fit of each on the recorded samples of
/// `held_out`; the series keep at most `max_points` points of the whole run.
pub fn compare_predictions(
    dataset: &Dataset,
    model: &TfMatrix,
    extended: &TfMatrix,
    nominal: &Signals,
    held_out: Range<usize>,
    max_points: usize,
) -> PredictionComparison {
    let extended_prediction = extension_change(dataset, model, extended).plus(nominal);
    let recorded = dataset.recorded();
    let judged = recorded.within(held_out.clone());
    let mut is_recorded = vec![false; dataset.n_samples()];
    recorded.iter().for_each(|k| is_recorded[k] = true);
    let samples = thinned(dataset.n_samples(), max_points);
    let pick = |x: &[f64]| samples.iter().map(|&k| x[k]).collect::<Vec<f64>>();
    let outputs = (0..dataset.n_outputs())
        .map(|i| {
            let y = dataset.y.channel(i);
            OutputComparison {
                output: i + 1,
                fit_model_pct: fit_pct(y, nominal.channel(i), &judged),
                fit_extended_pct: fit_pct(y, extended_prediction.channel(i), &judged),
                measured: samples.iter().map(|&k| is_recorded[k].then_some(y[k])).collect(),
                model: pick(nominal.channel(i)),
                extended: pick(extended_prediction.channel(i)),
            }
        })
        .collect();
    PredictionComparison { held_out, samples, outputs }
}

impl PredictionComparison {
    /// The comparison with no fit claimed for the extension of the `unestimated` outputs
    /// (0-based; see [`super::Improvement::unestimated`]): their held-out extension is the model.
    pub fn unestimated(mut self, unestimated: &[usize]) -> Self {
        for output in self.outputs.iter_mut().filter(|o| unestimated.contains(&(o.output - 1))) {
            output.fit_extended_pct = f64::NAN;
        }
        self
    }
}

/// The unit-step response of one submodel under the given model and under the extension.
#[derive(Debug, Clone, PartialEq)]
pub struct StepComparison {
    /// 0-based output.
    pub output: usize,
    /// 0-based input.
    pub input: usize,
    /// The time of each point, in the unit of the model's sample time, from the step at 0.
    pub time: Vec<f64>,
    /// The given model's submodel's response at each time.
    pub model: Vec<f64>,
    /// The extended model's submodel's response at each time.
    pub extended: Vec<f64>,
}

/// How long a step response is followed, in time constants past the dead time: 5 leaves less
/// than 1 % of a first-order lag's change to come.
const SETTLING_TIME_CONSTANTS: f64 = 5.0;
/// The longest step response simulated, in samples: a pole near the origin (a near-integrator)
/// would otherwise ask for millions.
const MAX_STEP_SAMPLES: usize = 5000;

/// The sampled unit-step responses (zero-order hold, the same discretisation the analysis
/// simulates with) of every submodel with a path under `model` or `extended`, each followed
/// until both have settled and thinned to at most `max_points` points.
pub fn step_responses(model: &TfMatrix, extended: &TfMatrix, max_points: usize) -> Vec<StepComparison> {
    let ts = model.ts();
    let mut responses = Vec::new();
    for i in 0..model.n_outputs() {
        for j in 0..model.n_inputs() {
            let (given, estimate) = (model.submodel(i, j), extended.submodel(i, j));
            if matches!((given, estimate), (Submodel::Zero, Submodel::Zero)) {
                continue;
            }
            let settled = settling_time(given).max(settling_time(estimate));
            let n = ((settled / ts).ceil() as usize + 1).clamp(10, MAX_STEP_SAMPLES);
            let step = vec![1.0; n];
            let samples = thinned(n, max_points);
            let respond = |sub: &Submodel| {
                let y = discretise(sub, ts).simulate(&step);
                samples.iter().map(|&k| y[k]).collect::<Vec<f64>>()
            };
            responses.push(StepComparison {
                output: i,
                input: j,
                time: samples.iter().map(|&k| k as f64 * ts).collect(),
                model: respond(given),
                extended: respond(estimate),
            });
        }
    }
    responses
}

/// The dead time plus [`SETTLING_TIME_CONSTANTS`] of the slowest time constant; infinite for
/// an integrator, which the caller's cap then bounds.
fn settling_time(sub: &Submodel) -> f64 {
    let slowest = sub.time_constants().into_iter().fold(0.0, f64::max);
    sub.delay() + SETTLING_TIME_CONSTANTS * slowest
}

/// Every `⌈n / max_points⌉`-th sample index of `0..n`, and the last, so that a plot of the
/// points spans the whole run.
fn thinned(n: usize, max_points: usize) -> Vec<usize> {
    if n == 0 {
        return Vec::new();
    }
    let stride = n.div_ceil(max_points.max(2) - 1).max(1);
    let mut samples: Vec<usize> = (0..n).step_by(stride).collect();
    if samples.last() != Some(&(n - 1)) {
        samples.push(n - 1);
    }
    samples
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plant::wood_berry;

    #[test]
    fn fit_is_100_for_an_exact_prediction_0_for_the_mean_and_negative_when_worse() {
        let y = [1.0, 3.0, 2.0, 6.0];
        let rows = Samples::range(0..4);
        assert_eq!(fit_pct(&y, &y, &rows), 100.0);
        assert!(fit_pct(&y, &[3.0; 4], &rows).abs() < 1e-12);
        assert!(fit_pct(&y, &[-y[0], -y[1], -y[2], -y[3]], &rows) < 0.0);
        assert!(fit_pct(&[2.0; 4], &[1.0; 4], &rows).is_nan());
    }

    #[test]
    fn fit_reads_only_the_rows_it_is_given() {
        let y = [100.0, 1.0, 3.0];
        let prediction = [-100.0, 1.0, 3.0];
        assert_eq!(fit_pct(&y, &prediction, &Samples::range(1..3)), 100.0);
    }

    #[test]
    fn thinning_keeps_the_first_and_last_sample_and_at_most_the_points_asked() {
        assert_eq!(thinned(5, 100), vec![0, 1, 2, 3, 4]);
        let many = thinned(1_000_000, 500);
        assert!(many.len() <= 501, "{} points", many.len());
        assert_eq!((many[0], *many.last().unwrap()), (0, 999_999));
        assert!(thinned(0, 10).is_empty());
    }

    #[test]
    fn a_step_response_settles_at_the_gain_after_the_dead_time() {
        let model = wood_berry();
        let extended = model.with_submodel(0, 0, Submodel::fopdt(9.0, 16.7, 4.0)).expect("a valid submodel");
        let responses = step_responses(&model, &extended, 200);
        assert_eq!(responses.len(), 4);
        let g11 = &responses[0];
        assert_eq!((g11.output, g11.input), (0, 0));
        assert!((g11.model.last().unwrap() - 12.8).abs() < 0.15, "{:?}", g11.model.last());
        assert!((g11.extended.last().unwrap() - 9.0).abs() < 0.15, "{:?}", g11.extended.last());
        // Nothing moves before the dead time: 1 for the model, 4 for the extension.
        for (t, (m, e)) in g11.time.iter().zip(g11.model.iter().zip(&g11.extended)) {
            if *t <= 1.0 {
                assert_eq!(*m, 0.0, "model at t = {t}");
            }
            if *t <= 4.0 {
                assert_eq!(*e, 0.0, "extension at t = {t}");
            }
        }
        let g12 = &responses[1];
        assert_eq!(g12.model, g12.extended, "an unchanged submodel keeps its response");
    }
}
