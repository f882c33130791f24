//! Steps of an unmeasured load, found in the outputs' innovations and left out of the fits
//! like gaps, each output's level after a step estimated with the row's submodels.
//!
//! Why: a load that steps a few times (a feed change) moves an output by hundreds of noise
//! deviations. A differenced noise model turns each step into a short burst of innovations, but
//! between the steps it over-differences the noise's own autocorrelation, and the F tests on
//! those innovations are no longer exact (clean records flagged at p 1e-5). No time-invariant
//! filter can do both: removing a level step needs a zero at frequency 0, and that zero colours
//! any noise without a pole there. So a step is treated as an event instead. Its transient, from
//! the burst until the level the noise model says it settles at is reached, is left out of the
//! rows like a gap, and the level of every output after it is a parameter of the row fit
//! ([`crate::reidentify::RowProblem::with_level_breaks`]), estimated jointly with the gains: a
//! level held at the free fit's value would make every restricted fit worse than it is, and the
//! test anti-conservative. The noise between the steps is then modelled on levels, where an
//! autoregression whitens it.
//!
//! A burst counts as a step only when the noise model says it moves the level for good: a
//! model's misfit at a setpoint change (a shape its structure cannot express) is a transient
//! that returns, and the data it sits in are what its test needs.

use std::ops::Range;

use crate::ident::NoiseModel;
use crate::plant::TfMatrix;
use crate::signal::robust::robust_scale;
use crate::signal::{Samples, Signals, median};

/// Innovations beyond this many robust standard deviations start a burst. Gaussian
/// innovations pass it once in about 10^15 samples.
const BURST_INNOVATIONS: f64 = 8.0;

/// Large innovations at most this many samples apart belong to one burst.
const BURST_GAP: usize = 5;

/// A burst is a step when the level it settles at is at least this share of the farthest the
/// model's output moves on the way.
const SETTLED_SHARE: f64 = 0.5;

/// Of one output's bursts, only those whose largest innovation is at least this share of the
/// largest burst's are steps in one search; the rest wait for the next. A step left out of the
/// fits biases them, since the controller acted on it, and the biased fit misses the model's
/// responses to the setpoint moves by bursts of their own: 8 to 10 deviations after steps of
/// 53 to 63, and setpoint changes that many bursts follow read as the model's misfit (the
/// steps among them were then kept in). Fitted with the large steps' levels, those echoes go.
const ECHO_SHARE: f64 = 0.25;

/// The longest transient left out for one step, in samples.
const MAX_TRANSIENT: usize = 500;

/// Steps are not events when their transients would leave out more than this share of the
/// record: the load then is a process of its own, which the noise model has to carry.
const MAX_LEFT_OUT_SHARE: f64 = 0.5;

/// A burst that starts within this many samples past the model's longest dead time after a
/// setpoint change may be the model's misfit to the moves that change caused.
const SETPOINT_REACH: usize = 10;

/// Bursts that follow setpoint changes this improbably often for loads that come at random
/// are the model's misfit, not loads.
const MISFIT_LEVEL: f64 = 0.01;

/// Where the setpoints changed, and how long after a change the model's misfit to the moves
/// it caused may start.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(super) struct SetpointMoves {
    changes: Vec<usize>,
    reach: usize,
}

impl SetpointMoves {
    /// The samples at which any of `r`'s channels changes, with the reach of a misfit after it:
    /// the longest dead time of `model` (in samples) and [`SETPOINT_REACH`] more.
    pub(super) fn new(r: &Signals, model: &TfMatrix) -> Self {
        let n = r.n_samples();
        let changes = (1..n).filter(|&k| r.channels().iter().any(|c| c[k] != c[k - 1])).collect();
        Self { changes, reach: longest_dead_time(model) + SETPOINT_REACH }
    }

    /// Whether a burst at `start` begins within the reach of a change.
    fn follows(&self, start: usize) -> bool {
        let after = self.changes.partition_point(|&c| c <= start);
        after > 0 && start - self.changes[after - 1] < self.reach
    }

    /// The share of `n` samples within the reach of a change: how often a burst at a random
    /// sample follows one.
    fn coverage(&self, n: usize) -> f64 {
        let mut covered = 0;
        let mut until = 0;
        for &c in &self.changes {
            let end = (c + self.reach).min(n);
            covered += end.saturating_sub(c.max(until));
            until = until.max(end);
        }
        covered as f64 / n.max(1) as f64
    }

    /// Whether `bursts` follow setpoint changes more often than loads arriving at random
    /// could (a binomial tail below [`MISFIT_LEVEL`]): then those that follow one are the
    /// model's misfit to the moves, a path it lacks or gets wrong, and that misfit is what the
    /// tests must see.
    fn explain(&self, bursts: &[Range<usize>], n: usize) -> bool {
        let following = bursts.iter().filter(|b| self.follows(b.start)).count();
        binomial_tail(bursts.len(), following, self.coverage(n)) < MISFIT_LEVEL
    }
}

/// The longest dead time of `model`'s submodels, in whole samples (rounded up).
pub(super) fn longest_dead_time(model: &TfMatrix) -> usize {
    model.submodels().iter().flatten().map(|s| s.delay() / model.ts()).fold(0.0, f64::max).ceil() as usize
}

/// `P(X ≥ k)` for `X ~ Binomial(n, p)`.
fn binomial_tail(n: usize, k: usize, p: f64) -> f64 {
    if k == 0 {
        return 1.0;
    }
    let mut term = (1.0 - p).powi(n as i32);
    let mut below = 0.0;
    for i in 0..k {
        below += term;
        term *= (n - i) as f64 / (i + 1) as f64 * p / (1.0 - p);
    }
    (1.0 - below).max(0.0)
}

/// The steps of an unmeasured load found in a record.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct LoadSteps {
    /// Each step's transient, sorted and disjoint: from the first large innovation until the
    /// level has settled. Left out of every fit; the level may differ after each one.
    pub transients: Vec<Range<usize>>,
    /// `level_changes[s][i]`: how far output `i`'s level moves across step `s`, in its units,
    /// at the last prediction-error fits (empty until they are made).
    pub level_changes: Vec<Vec<f64>>,
}

impl LoadSteps {
    /// Whether no step was found.
    pub fn is_empty(&self) -> bool {
        self.transients.is_empty()
    }

    /// Where each output's level may jump: the start of every transient.
    pub fn level_breaks(&self) -> Vec<usize> {
        self.transients.iter().map(|t| t.start).collect()
    }

    /// The samples of `recorded` outside every transient: what the fits and tests read.
    pub fn judged(&self, recorded: &Samples) -> Samples {
        recorded.without(&self.transients)
    }
}

/// `known` with the load steps added that `residuals` (every output's, over every sample)
/// show outside its transients: the bursts of each output's model in `noise`, differenced
/// ([`with_difference`]), on the `recorded` samples. The transients of both are merged where
/// they overlap. Each new transient starts `onset_margin` samples before its burst: a load
/// reaches the outputs after different dead times, and where it arrives first its first
/// innovations may stay below a burst's, so a transient that began at the burst left the
/// start of the step's rise in the data (3 samples of up to 19 deviations on a clean record,
/// which flagged the row at p 3e-4). The margin is the model's longest dead time, the spread
/// of arrivals a load's paths are taken to have.
pub(super) fn find_load_steps(
    residuals: &[Vec<f64>],
    noise: &[NoiseModel],
    recorded: &Samples,
    known: &LoadSteps,
    setpoints: &SetpointMoves,
    onset_margin: usize,
) -> LoadSteps {
    let judged = known.judged(recorded);
    // One step shows in every output it reaches: merged, the bursts are one per event.
    let found =
        merged(noise.iter().map(with_difference).flat_map(|model| bursts(&model, residuals, &judged)).collect());
    let n = residuals.first().map_or(0, Vec::len);
    let found: Vec<Range<usize>> = if setpoints.explain(&found, n) {
        found.into_iter().filter(|burst| !setpoints.follows(burst.start)).collect()
    } else {
        found
    };
    let early = found.into_iter().map(|burst| burst.start.saturating_sub(onset_margin).max(1)..burst.end);
    let mut merged = merged(early.chain(known.transients.iter().cloned()).collect());
    for k in 0..merged.len() {
        let limit = merged.get(k + 1).map_or(n, |next| next.start).min(merged[k].start + MAX_TRANSIENT);
        let end = residuals.iter().map(|w| settled_in_data(w, merged[k].end, limit)).max().unwrap_or(merged[k].end);
        merged[k].end = end.max(merged[k].end);
    }
    let left_out = recorded.len() - recorded.without(&merged).len();
    if left_out as f64 > MAX_LEFT_OUT_SHARE * recorded.len() as f64 {
        return known.clone();
    }
    LoadSteps { transients: merged, level_changes: Vec::new() }
}

/// `model`'s filter behind a difference, whichever form the model selection chose. A step
/// through a lag starts as a burst of differenced innovations in every output it reaches,
/// where an autoregression on levels spreads it into an offset that lasts and that no single
/// innovation shows. Searched in one output alone, a step's transient began where it reached
/// that output: 5 samples after it had reached the other one, whose model was on levels, and
/// those samples' innovations of hundreds of deviations were left in and flagged its row.
fn with_difference(model: &NoiseModel) -> NoiseModel {
    NoiseModel { differenced: true, ..model.clone() }
}

/// `transients` sorted, those that overlap merged into one.
fn merged(mut transients: Vec<Range<usize>>) -> Vec<Range<usize>> {
    transients.sort_by_key(|t| t.start);
    let mut merged: Vec<Range<usize>> = Vec::with_capacity(transients.len());
    for transient in transients {
        match merged.last_mut() {
            Some(last) if transient.start <= last.end => last.end = last.end.max(transient.end),
            _ => merged.push(transient),
        }
    }
    merged
}

/// Samples per block of [`settled_in_data`]: a block's mean is compared with the level.
const SETTLING_BLOCK: usize = 10;

/// Blocks after a transient that give the level it settles at and the spread of a block's mean.
const SETTLED_BLOCKS: usize = 20;

/// A block whose mean lies more than this many robust deviations of a block's mean from the
/// level is still on its way there.
const SETTLING_DEVIATIONS: f64 = 3.0;

/// Where the residual `w` has settled after a transient that the noise model ends at `end`:
/// block by block, until a block's mean lies within [`SETTLING_DEVIATIONS`] of the level the
/// blocks after it share (their median, with their spread as the scale), at most up to `limit`.
/// The model's level settles where its forecast from the burst does, but a load that reaches
/// the output through a lag keeps moving it after the burst by innovations each too small to
/// count: at 1500 noise deviations a step's tail was still four off its level there, and
/// it followed the controller's moves.
fn settled_in_data(w: &[f64], end: usize, limit: usize) -> usize {
    let means: Vec<f64> = (0..SETTLED_BLOCKS)
        .map(|b| end + b * SETTLING_BLOCK)
        .take_while(|start| start + SETTLING_BLOCK <= limit)
        .map(|start| w[start..start + SETTLING_BLOCK].iter().sum::<f64>() / SETTLING_BLOCK as f64)
        .collect();
    // Too short a stretch says nothing reliable of its own level.
    if means.len() < SETTLED_BLOCKS / 2 {
        return end;
    }
    let level = median(&means).unwrap_or(0.0);
    let spread = SETTLING_DEVIATIONS * robust_scale(&means);
    end + SETTLING_BLOCK * means.iter().take_while(|mean| (*mean - level).abs() > spread).count()
}

/// The transient of every burst of `model`'s innovations that moves the level for good.
fn bursts(model: &NoiseModel, residuals: &[Vec<f64>], recorded: &Samples) -> Vec<Range<usize>> {
    // A differenced filter from rest reads the record's first level as a step up from zero at
    // its first sample; measured from that sample, the record starts level.
    let from_first: Vec<Vec<f64>> = residuals
        .iter()
        .map(|w| {
            let first = w.first().copied().unwrap_or(0.0);
            w.iter().map(|v| v - first).collect()
        })
        .collect();
    let innovations = model.innovations(&from_first);
    let rows = model.innovation_rows(recorded);
    let scale = robust_scale(&rows.gather(&innovations));
    // A scale of zero (or NaN) leaves nothing to measure a burst against.
    if scale.is_nan() || scale <= 0.0 {
        return Vec::new();
    }
    let large: Vec<usize> = rows.iter().filter(|&k| innovations[k].abs() > BURST_INNOVATIONS * scale).collect();
    let mut groups: Vec<Range<usize>> = Vec::new();
    for k in large {
        match groups.last_mut() {
            Some(group) if k < group.end + BURST_GAP => group.end = k + 1,
            _ => groups.push(k..k + 1),
        }
    }
    let n = innovations.len();
    let steps: Vec<(Range<usize>, f64)> = groups
        .into_iter()
        .filter_map(|burst| {
            let peak = innovations[burst.clone()].iter().fold(0.0_f64, |m, v| m.max(v.abs()));
            settled_transient(model, &innovations, burst, scale, n).map(|transient| (transient, peak))
        })
        .collect();
    let largest = steps.iter().fold(0.0_f64, |m, (_, peak)| m.max(*peak));
    steps.into_iter().filter(|(_, peak)| *peak >= ECHO_SHARE * largest).map(|(transient, _)| transient).collect()
}

/// From the burst's start until the level the model makes of the burst's innovations stays
/// within `scale` of where it settles; `None` when that level is not a lasting move.
fn settled_transient(
    model: &NoiseModel,
    innovations: &[f64],
    burst: Range<usize>,
    scale: f64,
    n: usize,
) -> Option<Range<usize>> {
    let horizon = n.min(burst.end + MAX_TRANSIENT);
    let mut driven = vec![0.0; horizon - burst.start];
    driven[..burst.len()].copy_from_slice(&innovations[burst.clone()]);
    let level = model.colour(&driven);
    let settled = *level.last()?;
    let farthest = level.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
    if settled.abs() < SETTLED_SHARE * farthest {
        return None;
    }
    let unsettled = level.iter().rposition(|v| (v - settled).abs() > scale).map_or(0, |k| k + 1);
    Some(burst.start..(burst.start + unsettled).max(burst.end))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn no_moves() -> SetpointMoves {
        SetpointMoves { changes: Vec::new(), reach: SETPOINT_REACH }
    }

    #[test]
    fn bursts_that_follow_setpoint_changes_beyond_chance_are_misfit_not_loads() {
        let moves = SetpointMoves { changes: (1..20).map(|k| k * 100).collect(), reach: 17 };
        assert!((moves.coverage(2000) - 19.0 * 17.0 / 2000.0).abs() < 1e-12);
        let after = |starts: &[usize]| starts.iter().map(|&s| s..s + 40).collect::<Vec<_>>();
        // Every burst a few samples after a change: a path the model lacks.
        assert!(moves.explain(&after(&[104, 305, 503, 704, 1103, 1502]), 2000));
        // Loads at random: one of four after a change is what chance gives.
        assert!(!moves.explain(&after(&[150, 705, 1240, 1777]), 2000));
        assert!(!moves.explain(&after(&[]), 2000));
    }

    #[test]
    fn the_binomial_tail_sums_the_upper_terms() {
        assert!((binomial_tail(3, 2, 0.5) - 0.5).abs() < 1e-12);
        assert!((binomial_tail(4, 4, 0.1) - 1e-4).abs() < 1e-15);
        assert_eq!(binomial_tail(5, 0, 0.3), 1.0);
    }

    fn differenced(order_one: f64) -> NoiseModel {
        NoiseModel {
            output: 0,
            differenced: true,
            moving_average: 0.0,
            order: 1,
            coefficients: vec![vec![order_one]],
            innovation_variance: 1.0,
        }
    }

    fn gaussian(n: usize, seed: u64) -> Vec<f64> {
        crate::signal::white_noise(n, 1.0, seed).expect("a unit standard deviation is valid")
    }

    /// White noise plus steps of `size` at `at`, each reaching the output through a first-order
    /// lag with pole `pole`.
    fn stepped(n: usize, at: &[usize], size: f64, pole: f64) -> Vec<f64> {
        let mut load = 0.0;
        let mut level = 0.0;
        let noise = gaussian(n, 9);
        (0..n)
            .map(|k| {
                if at.contains(&k) {
                    level += size;
                }
                load = pole * load + (1.0 - pole) * level;
                load + noise[k]
            })
            .collect()
    }

    #[test]
    fn steps_through_a_lag_are_left_out_until_they_settle() {
        let n = 4000;
        let w = stepped(n, &[1000, 2500], 500.0, 0.9);
        let steps = find_load_steps(&[w], &[differenced(0.9)], &(0..n).into(), &LoadSteps::default(), &no_moves(), 0);
        assert_eq!(steps.transients.len(), 2, "{steps:?}");
        for (transient, at) in steps.transients.iter().zip([1000, 2500]) {
            // The lag's transient falls below the innovations' scale (2.3) after about 50 samples.
            assert!(transient.start.abs_diff(at) <= 1, "{transient:?}");
            assert!((40..120).contains(&transient.len()), "{transient:?}");
        }
        assert_eq!(steps.level_breaks(), steps.transients.iter().map(|t| t.start).collect::<Vec<_>>());
        assert_eq!(steps.judged(&(0..n).into()).len(), n - steps.transients.iter().map(|t| t.len()).sum::<usize>());
    }

    #[test]
    fn a_step_is_found_under_a_noise_model_on_levels_too() {
        let n = 4000;
        let w = stepped(n, &[1500], 400.0, 0.9);
        let levels = NoiseModel { differenced: false, ..differenced(0.5) };
        let steps = find_load_steps(&[w], &[levels], &(0..n).into(), &LoadSteps::default(), &no_moves(), 0);
        assert_eq!(steps.transients.len(), 1, "{steps:?}");
        assert!(steps.transients[0].start.abs_diff(1500) <= 1, "{steps:?}");
    }

    #[test]
    fn one_search_takes_the_largest_bursts_and_leaves_the_small_for_the_next() {
        let n = 4000;
        let large = stepped(n, &[1000], 600.0, 0.0);
        let small = stepped(n, &[3000], 60.0, 0.0);
        let w: Vec<f64> = large.iter().zip(&small).zip(gaussian(n, 9)).map(|((a, b), e)| a + b - e).collect();
        let first = find_load_steps(
            std::slice::from_ref(&w),
            &[differenced(0.0)],
            &(0..n).into(),
            &LoadSteps::default(),
            &no_moves(),
            0,
        );
        assert_eq!(first.level_breaks(), [1000], "{first:?}");
        let second = find_load_steps(&[w], &[differenced(0.0)], &(0..n).into(), &first, &no_moves(), 0);
        assert_eq!(second.level_breaks(), [1000, 3000], "{second:?}");
    }

    #[test]
    fn a_transient_that_returns_is_no_step_and_gaussian_noise_has_none() {
        let n = 4000;
        let mut w = gaussian(n, 10);
        // A blip that comes back: a misfit at a setpoint change, not a load.
        for (k, v) in [60.0, 120.0, 60.0].iter().enumerate() {
            w[2000 + k] += v;
        }
        let steps = find_load_steps(&[w], &[differenced(0.0)], &(0..n).into(), &LoadSteps::default(), &no_moves(), 0);
        assert!(steps.is_empty(), "{steps:?}");
        let steps = find_load_steps(
            &[gaussian(n, 11)],
            &[differenced(0.0)],
            &(0..n).into(),
            &LoadSteps::default(),
            &no_moves(),
            0,
        );
        assert!(steps.is_empty(), "{steps:?}");
    }

    #[test]
    fn a_record_that_starts_away_from_zero_has_no_step_at_its_start() {
        let n = 4000;
        let w: Vec<f64> = gaussian(n, 12).iter().map(|v| v - 80.0).collect();
        let steps = find_load_steps(&[w], &[differenced(0.9)], &(0..n).into(), &LoadSteps::default(), &no_moves(), 0);
        assert!(steps.is_empty(), "{steps:?}");
    }

    #[test]
    fn steps_that_would_leave_out_most_of_the_record_are_no_events() {
        let n = 2000;
        let at: Vec<usize> = (1..20).map(|k| k * 100).collect();
        let w = stepped(n, &at, 2000.0, 0.97);
        let steps = find_load_steps(&[w], &[differenced(0.97)], &(0..n).into(), &LoadSteps::default(), &no_moves(), 0);
        assert!(steps.is_empty(), "{steps:?}");
    }
}
