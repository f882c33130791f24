//! Measured data as plants record them, turned into what the analysis assumes: deviation
//! variables, one sample per `ts` of the model, a value at every sample.
//!
//! [`prepare`] works in three steps and records each in a [`Preparation`] that the report
//! shows:
//!
//! 1. **Time.** The sample time is read from the time column (a sample index counts in the
//!    model's `ts`; numbers are in the model's time unit; timestamps are converted to it).
//!    Spacings that depart from the median spacing by more than `spacing_tolerance` are an
//!    error naming the first rows where it happens, unless resampling is asked for: then every
//!    channel is put on the regular grid at the median spacing, the inputs and setpoints held
//!    (an actuator and a setpoint keep their value between records), the outputs interpolated
//!    linearly. Where the data's sample time is not the model's, the model, being continuous,
//!    is sampled at the data's (time constants and dead times stay in time units).
//! 2. **Gaps.** A missing value (NaN, as the reader writes empty cells and bad-quality
//!    markers) is filled with the channel's last good value (the first good one before any)
//!    and its sample is marked excluded: an actuator holds its last value, and an output
//!    filled in carries no information, so no fit may be judged on it.
//! 3. **Levels.** Data in absolute units are turned into deviations from an operating point:
//!    the request's, else the model's, else the initial steady state estimated from the
//!    record. Setpoints and the controller's predictions are taken around the outputs' values.
//!    With `units: auto` the data are absolute when (with an operating point) their levels lie
//!    nearer it than zero, weighing each channel by its spread, or (without one) when some
//!    output starts farther from zero than one standard deviation of its record: deviation
//!    variables start at zero.

use super::{Dataset, TimeBase};
use crate::plant::{OperatingPoint, PlantError, TfMatrix, TimeUnit};
use crate::signal::{Signals, median};
use std::ops::Range;
use thiserror::Error;

/// In which units the data's values are.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum DataUnits {
    /// Decided from the data (see the module docs).
    #[default]
    Auto,
    Absolute,
    Deviation,
}

#[derive(Debug, Clone, PartialEq)]
pub struct PrepareSettings {
    pub units: DataUnits,
    /// Overrides the model's operating point.
    pub operating_point: Option<OperatingPoint>,
    /// Put irregularly spaced samples on a regular grid instead of refusing them.
    pub resample: bool,
    /// Largest relative departure of a spacing from the median spacing that still counts as
    /// regular; also how far the data's sample time may be from the model's before the model
    /// is sampled anew.
    pub spacing_tolerance: f64,
}

impl Default for PrepareSettings {
    fn default() -> Self {
        Self { units: DataUnits::Auto, operating_point: None, resample: false, spacing_tolerance: 0.01 }
    }
}

/// The prepared data, the model at their sample time, and what was done to get them.
#[derive(Debug, Clone, PartialEq)]
pub struct Prepared {
    pub dataset: Dataset,
    pub model: TfMatrix,
    pub preparation: Preparation,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Preparation {
    pub sampling: Sampling,
    pub levels: Levels,
    pub gaps: Gaps,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Sampling {
    pub time_base: TimeBase,
    /// The data's sample time, in the model's time unit.
    pub sample_time: f64,
    /// The model's `ts` as given.
    pub model_sample_time: f64,
    /// The model was sampled anew at `sample_time`.
    pub model_resampled: bool,
    /// The unit timestamps were converted to, for timestamped data.
    pub time_unit: Option<TimeUnit>,
    /// The model gives no time unit, so minutes were assumed for the timestamps.
    pub time_unit_assumed: bool,
    /// Set when the data were put on a regular grid.
    pub resampling: Option<Resampling>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Resampling {
    pub n_samples_before: usize,
    pub n_samples_after: usize,
    /// Data rows (0-based) whose spacing to the next row was irregular, the first few.
    pub irregular_rows: Vec<usize>,
}

/// Where the operating point subtracted from the data came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OperatingPointSource {
    /// Given with the analysis.
    Request,
    /// The model's own.
    Model,
    /// The initial steady state of the record.
    Estimated,
    /// Nothing was subtracted: the data are deviation variables.
    None,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Levels {
    /// Whether the data were in absolute units.
    pub absolute: bool,
    /// Why they were taken to be (or not to be).
    pub reason: String,
    pub source: OperatingPointSource,
    /// What was subtracted (inputs from `u`, outputs from `y`, `r` and `ym`).
    pub operating_point: Option<OperatingPoint>,
    /// The samples an estimated operating point averages: the record's initial rest.
    pub estimate_window: Option<Range<usize>>,
    /// Caveats worth a reader's attention.
    pub notes: Vec<String>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Gaps {
    pub n_samples: usize,
    /// Samples with at least one missing value, filled in and excluded.
    pub n_excluded: usize,
    /// `n_excluded / n_samples`.
    pub share: f64,
    /// `(channel, missing values)` for every channel with any (`r1`, `u2`, `y1`, `ym1`, …).
    pub missing_per_channel: Vec<(String, usize)>,
    /// The runs of excluded samples, `[start, end)`, 0-based.
    pub runs: Vec<Range<usize>>,
}

#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum PrepareError {
    #[error("the time does not increase from data row {row} to row {next} ({from} then {to})", next = row + 1)]
    TimeNotIncreasing { row: usize, from: f64, to: f64 },
    #[error(
        "the samples are not evenly spaced: the median spacing is {median}, but {}; ask for resampling to put them on a regular grid",
        describe_breaks(.breaks)
    )]
    IrregularSampling { median: f64, breaks: Vec<(usize, f64)>, n_breaks: usize },
    #[error("the model has {model} {what}, the data {data}")]
    Dimension { what: &'static str, model: usize, data: usize },
    #[error("channel {channel} has no recorded value at all")]
    NoValues { channel: String },
    #[error(
        "{clean} of {n_samples} samples are clean (none of their values missing), at least {needed} are needed for this model"
    )]
    TooLittleCleanData { clean: usize, needed: usize, n_samples: usize },
    #[error("{0}")]
    OperatingPoint(PlantError),
    #[error("{field}: {reason}")]
    Setting { field: &'static str, reason: String },
}

fn describe_breaks(breaks: &[(usize, f64)]) -> String {
    let parts: Vec<String> =
        breaks.iter().map(|(row, spacing)| format!("data rows {row} to {} are {spacing} apart", row + 1)).collect();
    parts.join(", ")
}

impl PrepareError {
    /// The part of the request or the file at fault.
    pub fn field(&self) -> &'static str {
        match self {
            PrepareError::TimeNotIncreasing { .. } | PrepareError::IrregularSampling { .. } => "t",
            PrepareError::NoValues { .. } | PrepareError::TooLittleCleanData { .. } => "dataset_id",
            PrepareError::Dimension { .. } => "model.submodels",
            PrepareError::OperatingPoint(_) => "preparation.operating_point",
            PrepareError::Setting { field, .. } => field,
        }
    }

    /// A stable snake_case code.
    pub fn code(&self) -> &'static str {
        match self {
            PrepareError::TimeNotIncreasing { .. } => "time_not_increasing",
            PrepareError::IrregularSampling { .. } => "irregular_sampling",
            PrepareError::NoValues { .. } => "no_values",
            PrepareError::Dimension { .. } => "dimension_mismatch",
            PrepareError::TooLittleCleanData { .. } => "too_few_samples",
            PrepareError::OperatingPoint(_) | PrepareError::Setting { .. } => "invalid_value",
        }
    }
}

/// How many irregular spacings an error or a report names.
const BREAKS_NAMED: usize = 3;
/// A channel's departure from its first value, as a share of its range over the record, that
/// ends the initial rest: a deliberate move is a large part of the range, noise a small one.
const REST_DEPARTURE: f64 = 0.05;

/// The dataset and the model as the analysis needs them; see the module docs.
pub fn prepare(dataset: &Dataset, model: &TfMatrix, settings: &PrepareSettings) -> Result<Prepared, PrepareError> {
    for (what, model, data) in
        [("inputs", model.n_inputs(), dataset.n_inputs()), ("outputs", model.n_outputs(), dataset.n_outputs())]
    {
        if model != data {
            return Err(PrepareError::Dimension { what, model, data });
        }
    }
    let tolerance = settings.spacing_tolerance;
    if !(tolerance > 0.0 && tolerance < 0.5) {
        return Err(PrepareError::Setting {
            field: "spacing_tolerance",
            reason: format!("must lie strictly between 0 and 0.5, got {tolerance}"),
        });
    }
    let (mut data, sampling) = regular_samples(dataset, model, settings)?;
    let model = if sampling.model_resampled {
        model.with_ts(sampling.sample_time).map_err(PrepareError::OperatingPoint)?
    } else {
        model.clone()
    };
    let gaps = fill_gaps(&mut data)?;
    let levels = remove_levels(&mut data, &model, settings)?;
    Ok(Prepared { dataset: data, model, preparation: Preparation { sampling, levels, gaps } })
}

impl Prepared {
    /// Checks that at least `needed` samples (what the analysis of this model needs, at the
    /// data's sample time) are clean.
    pub fn check_clean(&self, needed: usize) -> Result<(), PrepareError> {
        let clean = self.dataset.n_samples() - self.dataset.n_excluded();
        if clean < needed {
            return Err(PrepareError::TooLittleCleanData { clean, needed, n_samples: self.dataset.n_samples() });
        }
        Ok(())
    }
}

/// The data on a regular grid and their sample time in the model's time unit.
fn regular_samples(
    dataset: &Dataset,
    model: &TfMatrix,
    settings: &PrepareSettings,
) -> Result<(Dataset, Sampling), PrepareError> {
    let unit = model.units().time;
    let scale = match dataset.time_base {
        TimeBase::Index => model.ts(),
        TimeBase::Number => 1.0,
        TimeBase::Timestamp => 1.0 / unit.unwrap_or(TimeUnit::Minute).seconds(),
    };
    let times: Vec<f64> = dataset.time.iter().map(|t| t * scale).collect();
    let spacings: Vec<f64> = times.windows(2).map(|w| w[1] - w[0]).collect();
    // A NaN spacing is no increase either.
    if let Some(row) = spacings.iter().position(|&d| d.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater)) {
        return Err(PrepareError::TimeNotIncreasing {
            row: row + 1,
            from: dataset.time[row],
            to: dataset.time[row + 1],
        });
    }
    let median = median(&spacings).unwrap_or(model.ts());
    let irregular: Vec<usize> =
        (0..spacings.len()).filter(|&k| (spacings[k] - median).abs() > settings.spacing_tolerance * median).collect();
    let mut sampling = Sampling {
        time_base: dataset.time_base,
        sample_time: median,
        model_sample_time: model.ts(),
        model_resampled: (median - model.ts()).abs() > settings.spacing_tolerance * model.ts(),
        time_unit: (dataset.time_base == TimeBase::Timestamp).then(|| unit.unwrap_or(TimeUnit::Minute)),
        time_unit_assumed: dataset.time_base == TimeBase::Timestamp && unit.is_none(),
        resampling: None,
    };
    if irregular.is_empty() {
        return Ok((dataset.clone(), sampling));
    }
    if !settings.resample {
        let breaks = irregular.iter().take(BREAKS_NAMED).map(|&k| (k + 1, spacings[k] / scale)).collect();
        return Err(PrepareError::IrregularSampling { median: median / scale, breaks, n_breaks: irregular.len() });
    }
    let resampled = resample(dataset, &times, median, scale);
    sampling.resampling = Some(Resampling {
        n_samples_before: dataset.n_samples(),
        n_samples_after: resampled.n_samples(),
        irregular_rows: irregular.into_iter().take(BREAKS_NAMED).collect(),
    });
    Ok((resampled, sampling))
}

/// Every channel on `times[0] + k·spacing`: inputs and setpoints held, outputs and predictions
/// interpolated linearly (NaN next to a missing value, which the gap step then fills).
fn resample(dataset: &Dataset, times: &[f64], spacing: f64, scale: f64) -> Dataset {
    let (start, end) = (times[0], times[times.len() - 1]);
    // The last grid point may fall a rounding error past the last sample.
    let n = ((end - start) / spacing + 1e-9).floor() as usize + 1;
    let grid: Vec<f64> = (0..n).map(|k| start + k as f64 * spacing).collect();
    // For each grid point, the last sample at or before it.
    let mut left = Vec::with_capacity(n);
    let mut at = 0;
    for &g in &grid {
        while at + 1 < times.len() && times[at + 1] <= g {
            at += 1;
        }
        left.push(at);
    }
    let held = |signals: &Signals| {
        let channels = signals.channels().iter().map(|ch| left.iter().map(|&k| ch[k]).collect()).collect();
        Signals::from_channels(channels).expect("every channel has one value per grid point")
    };
    let interpolated = |signals: &Signals| {
        let channels = signals
            .channels()
            .iter()
            .map(|ch| {
                grid.iter()
                    .zip(&left)
                    .map(|(&g, &k)| {
                        let weight = if k + 1 < times.len() { (g - times[k]) / (times[k + 1] - times[k]) } else { 0.0 };
                        if weight == 0.0 { ch[k] } else { ch[k] + weight * (ch[k + 1] - ch[k]) }
                    })
                    .collect()
            })
            .collect();
        Signals::from_channels(channels).expect("every channel has one value per grid point")
    };
    let time = grid.iter().map(|g| g / scale).collect();
    Dataset::new(
        Some(time),
        held(&dataset.r),
        held(&dataset.u),
        interpolated(&dataset.y),
        dataset.ym.as_ref().map(interpolated),
    )
    .expect("all channels were put on the same grid")
    .with_time_base(dataset.time_base)
}

/// Fills every missing value with its channel's last good one and excludes its sample.
fn fill_gaps(data: &mut Dataset) -> Result<Gaps, PrepareError> {
    let n = data.n_samples();
    let mut excluded = data.excluded.clone();
    let mut missing_per_channel = Vec::new();
    let groups =
        [("r", Some(&mut data.r)), ("u", Some(&mut data.u)), ("y", Some(&mut data.y)), ("ym", data.ym.as_mut())];
    for (prefix, signals) in groups {
        let Some(signals) = signals else { continue };
        for c in 0..signals.n_channels() {
            let name = format!("{prefix}{}", c + 1);
            let channel = signals.channel_mut(c);
            let first_good = channel.iter().copied().find(|v| !v.is_nan());
            let Some(mut last) = first_good else { return Err(PrepareError::NoValues { channel: name }) };
            let mut count = 0;
            for (k, value) in channel.iter_mut().enumerate() {
                if value.is_nan() {
                    *value = last;
                    excluded[k] = true;
                    count += 1;
                } else {
                    last = *value;
                }
            }
            if count > 0 {
                missing_per_channel.push((name, count));
            }
        }
    }
    let mut runs: Vec<Range<usize>> = Vec::new();
    for (k, _) in excluded.iter().enumerate().filter(|(_, e)| **e) {
        match runs.last_mut() {
            Some(run) if run.end == k => run.end = k + 1,
            _ => runs.push(k..k + 1),
        }
    }
    data.excluded = excluded;
    let n_excluded = data.n_excluded();
    Ok(Gaps { n_samples: n, n_excluded, share: n_excluded as f64 / n as f64, missing_per_channel, runs })
}

/// Mean and standard deviation of the clean samples of a channel.
fn clean_moments(values: &[f64], excluded: &[bool]) -> (f64, f64) {
    let clean: Vec<f64> = values.iter().zip(excluded).filter(|(_, e)| !**e).map(|(v, _)| *v).collect();
    let n = clean.len().max(1) as f64;
    let mean = clean.iter().sum::<f64>() / n;
    let variance = clean.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
    (mean, variance.sqrt())
}

/// Decides the units and subtracts the operating point when the data are absolute.
fn remove_levels(data: &mut Dataset, model: &TfMatrix, settings: &PrepareSettings) -> Result<Levels, PrepareError> {
    let given = match &settings.operating_point {
        Some(point) => {
            // Checked against the model's channels like a model's own.
            model.with_operating_point(point.clone()).map_err(PrepareError::OperatingPoint)?;
            Some((point.clone(), OperatingPointSource::Request))
        }
        None => model.operating_point().map(|point| (point.clone(), OperatingPointSource::Model)),
    };
    let (absolute, reason) = match (settings.units, &given) {
        (DataUnits::Absolute, _) => (true, "the request says the data are in absolute units".to_string()),
        (DataUnits::Deviation, _) => (false, "the request says the data are deviation variables".to_string()),
        (DataUnits::Auto, Some((point, _))) => nearer_operating_point(data, model, point),
        (DataUnits::Auto, None) => starts_away_from_zero(data, model),
    };
    let mut notes = Vec::new();
    if !absolute {
        if let Some((_, source)) = &given {
            let whose = if *source == OperatingPointSource::Request { "the request's" } else { "the model's" };
            notes.push(format!("{whose} operating point was not subtracted"));
        }
        return Ok(Levels {
            absolute,
            reason,
            source: OperatingPointSource::None,
            operating_point: None,
            estimate_window: None,
            notes,
        });
    }
    let (point, source, window) = match given {
        Some((point, source)) => (point, source, None),
        None => {
            let window = initial_rest(data);
            if window.len() == 1 {
                notes.push(
                    "the record moves from its first sample on, so the estimated operating point is that sample's \
                     values; give the operating point if the plant was not at rest there"
                        .to_string(),
                );
            }
            let mean = |values: &[f64]| {
                let (sum, count) = values[window.clone()]
                    .iter()
                    .zip(&data.excluded[window.clone()])
                    .filter(|(_, e)| !**e)
                    .fold((0.0, 0usize), |(s, c), (v, _)| (s + v, c + 1));
                if count == 0 { values[window.start] } else { sum / count as f64 }
            };
            let point = OperatingPoint {
                inputs: data.u.channels().iter().map(|ch| mean(ch)).collect(),
                outputs: data.y.channels().iter().map(|ch| mean(ch)).collect(),
            };
            (point, OperatingPointSource::Estimated, Some(window))
        }
    };
    let subtract = |signals: &mut Signals, levels: &[f64]| {
        for (c, level) in levels.iter().enumerate() {
            signals.channel_mut(c).iter_mut().for_each(|v| *v -= level);
        }
    };
    subtract(&mut data.u, &point.inputs);
    subtract(&mut data.y, &point.outputs);
    subtract(&mut data.r, &point.outputs);
    if let Some(ym) = data.ym.as_mut() {
        subtract(ym, &point.outputs);
    }
    Ok(Levels { absolute, reason, source, operating_point: Some(point), estimate_window: window, notes })
}

/// With an operating point: the two readings of each channel's mean `m`, "a deviation near 0"
/// and "an absolute value near the operating point `p`", are weighed by the log-likelihood
/// ratio `(m² − (m − p)²) / (2 s²)` with the channel's spread `s`, summed over the channels;
/// the data are absolute when it is positive.
fn nearer_operating_point(data: &Dataset, model: &TfMatrix, point: &OperatingPoint) -> (bool, String) {
    let channels = data
        .u
        .channels()
        .iter()
        .zip(&point.inputs)
        .zip(model.inputs())
        .chain(data.y.channels().iter().zip(&point.outputs).zip(model.outputs()))
        .chain(data.r.channels().iter().zip(&point.outputs).zip(model.outputs()));
    let mut total = 0.0;
    let mut strongest: Option<(f64, String, f64, f64)> = None;
    for ((values, &level), name) in channels {
        let (mean, spread) = clean_moments(values, &data.excluded);
        // A constant channel has no spread to weigh by; its scale is then its own size.
        let scale = if spread > 0.0 { spread } else { mean.abs().max(level.abs()).max(f64::MIN_POSITIVE) };
        let score = (mean * mean - (mean - level).powi(2)) / (2.0 * scale * scale);
        total += score;
        if strongest.as_ref().is_none_or(|(s, ..)| score.abs() > s.abs()) {
            strongest = Some((score, name.clone(), mean, level));
        }
    }
    let (_, name, mean, level) = strongest.expect("a model has at least one input and one output");
    let absolute = total > 0.0;
    let nearer = if absolute { "the operating point" } else { "zero" };
    (
        absolute,
        format!(
            "the data's levels lie nearer {nearer} than the other (most clearly {name}: mean {mean:.4} against {level})"
        ),
    )
}

/// Without an operating point: deviation variables start at zero, so an output whose initial
/// level is farther from zero than its record's standard deviation marks absolute data.
fn starts_away_from_zero(data: &Dataset, model: &TfMatrix) -> (bool, String) {
    let window = initial_rest(data);
    let mut farthest: Option<(f64, &str, f64)> = None;
    for (values, name) in data.y.channels().iter().zip(model.outputs()) {
        let start = values[window.start];
        let (_, spread) = clean_moments(values, &data.excluded);
        let distance = if spread > 0.0 {
            start.abs() / spread
        } else if start == 0.0 {
            0.0
        } else {
            f64::INFINITY
        };
        if farthest.is_none_or(|(d, ..)| distance > d) {
            farthest = Some((distance, name, start));
        }
    }
    let (distance, name, start) = farthest.expect("a model has at least one output");
    let absolute = distance > 1.0;
    let verdict = if absolute { "absolute units" } else { "deviation variables" };
    (
        absolute,
        format!("{name} starts at {start:.4}, {distance:.1} standard deviations of its record from zero: {verdict}"),
    )
}

/// The samples before the record's first move: before any setpoint changes and before any
/// input or output departs from its first value by more than [`REST_DEPARTURE`] of its range.
/// At least the first sample.
fn initial_rest(data: &Dataset) -> Range<usize> {
    let n = data.n_samples();
    let first_move = |values: &[f64], threshold: f64| values.iter().position(|v| (v - values[0]).abs() > threshold);
    let range = |values: &[f64]| {
        let clean = values.iter().zip(&data.excluded).filter(|(_, e)| !**e).map(|(v, _)| *v);
        let (lo, hi) = clean.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| (lo.min(v), hi.max(v)));
        if hi > lo { hi - lo } else { 0.0 }
    };
    let setpoints = data.r.channels().iter().filter_map(|ch| first_move(ch, 1e-9 * ch[0].abs().max(1.0)));
    let signals =
        data.u.channels().iter().chain(data.y.channels()).filter_map(|ch| first_move(ch, REST_DEPARTURE * range(ch)));
    let end = setpoints.chain(signals).min().unwrap_or(n).max(1);
    0..end
}

#[cfg(test)]
mod tests;
