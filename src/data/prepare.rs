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
use levels::remove_levels;
use std::ops::Range;
use thiserror::Error;

mod levels;

/// In which units the data's values are.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum DataUnits {
    /// Decided from the data (see the module docs).
    #[default]
    Auto,
    /// In the plant's absolute units, around its operating point.
    Absolute,
    /// Deviations from the operating point already.
    Deviation,
}

/// How data are to be prepared for an analysis; the default decides the units from the data and refuses irregular sampling.
#[derive(Debug, Clone, PartialEq)]
pub struct PrepareSettings {
    /// In which units the data's values are.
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
    /// The data as the analysis reads them: deviations, on a regular grid, gaps filled and excluded.
    pub dataset: Dataset,
    /// The model, at the data's sample time.
    pub model: TfMatrix,
    /// What was done, for the report.
    pub preparation: Preparation,
}

/// What preparing the data did: to the time axis, to the levels, to the gaps.
#[derive(Debug, Clone, PartialEq)]
pub struct Preparation {
    /// The sample time found and what became of the model's.
    pub sampling: Sampling,
    /// The units read and the operating point subtracted.
    pub levels: Levels,
    /// The samples filled in and excluded.
    pub gaps: Gaps,
}

/// The data's time axis against the model's sample time.
#[derive(Debug, Clone, PartialEq)]
pub struct Sampling {
    /// What the data's time counts.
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

/// How irregular samples were put on a regular grid.
#[derive(Debug, Clone, PartialEq)]
pub struct Resampling {
    /// Samples in the record.
    pub n_samples_before: usize,
    /// Samples on the regular grid.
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

/// The units the data were read in, and the operating point taken off them.
#[derive(Debug, Clone, PartialEq)]
pub struct Levels {
    /// Whether the data were in absolute units.
    pub absolute: bool,
    /// Why they were taken to be (or not to be).
    pub reason: String,
    /// Where the operating point came from.
    pub source: OperatingPointSource,
    /// What was subtracted (inputs from `u`, outputs from `y`, `r` and `ym`).
    pub operating_point: Option<OperatingPoint>,
    /// The samples an estimated operating point averages: the record's initial rest.
    pub estimate_window: Option<Range<usize>>,
    /// Caveats worth a reader's attention.
    pub notes: Vec<String>,
}

/// The missing samples of the record.
#[derive(Debug, Clone, PartialEq)]
pub struct Gaps {
    /// Samples in the record.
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

/// Why the data cannot be prepared for the model; [`PrepareError::field`] names what is at fault.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum PrepareError {
    /// The time column does not increase.
    #[error("the time does not increase from data row {row} to row {next} ({from} then {to})", next = row + 1)]
    TimeNotIncreasing {
        /// The data row (0-based) the decrease starts at.
        row: usize,
        /// Its time.
        from: f64,
        /// The next row's.
        to: f64,
    },
    /// The spacing of the samples varies and resampling was not asked for.
    #[error(
        "the samples are not evenly spaced: the median spacing is {median}, but {}; ask for resampling to put them on a regular grid",
        describe_breaks(.breaks)
    )]
    IrregularSampling {
        /// The median spacing.
        median: f64,
        /// The first irregular spacings, `(row, spacing)`.
        breaks: Vec<(usize, f64)>,
        /// How many there are in all.
        n_breaks: usize,
    },
    /// The model and the data have different numbers of channels.
    #[error("the model has {model} {what}, the data {data}")]
    Dimension {
        /// `inputs` or `outputs`.
        what: &'static str,
        /// How many the model has.
        model: usize,
        /// How many the data have.
        data: usize,
    },
    /// A channel without a single recorded value.
    #[error("channel {channel} has no recorded value at all")]
    NoValues {
        /// The channel (`u1`, `y2`, …).
        channel: String,
    },
    /// Too few samples without a missing value for the model's fits.
    #[error(
        "{clean} of {n_samples} samples are clean (none of their values missing), at least {needed} are needed for this model"
    )]
    TooLittleCleanData {
        /// Samples without a missing value.
        clean: usize,
        /// The fewest the model's fits take.
        needed: usize,
        /// Samples in the record.
        n_samples: usize,
    },
    /// A recorded value too large for the analysis's arithmetic.
    #[error(
        "{channel} is {value:e} at data row {row}, beyond the {LARGEST_VALUE:e} an analysis can take: check the file's units"
    )]
    TooLarge {
        /// The channel (`u1`, `y2`, …).
        channel: String,
        /// The data row, 1-based.
        row: usize,
        /// The value.
        value: f64,
    },
    /// The operating point given does not fit the model.
    #[error("{0}")]
    OperatingPoint(PlantError),
    /// A setting is out of its range.
    #[error("{field}: {reason}")]
    Setting {
        /// The setting.
        field: &'static str,
        /// What is wrong with it.
        reason: String,
    },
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
            PrepareError::NoValues { .. } | PrepareError::TooLittleCleanData { .. } | PrepareError::TooLarge { .. } => {
                "dataset_id"
            }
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
            PrepareError::TooLarge { .. } => "value_too_large",
            PrepareError::OperatingPoint(_) | PrepareError::Setting { .. } => "invalid_value",
        }
    }
}

/// How many irregular spacings an error or a report names.
const BREAKS_NAMED: usize = 3;

/// The dataset and the model as the analysis needs them; see the module docs. The dataset is
/// taken, not borrowed: regular data are prepared in place rather than copied.
pub fn prepare(dataset: Dataset, model: &TfMatrix, settings: &PrepareSettings) -> Result<Prepared, PrepareError> {
    for (what, model, data) in
        [("inputs", model.n_inputs(), dataset.n_inputs()), ("outputs", model.n_outputs(), dataset.n_outputs())]
    {
        if model != data {
            return Err(PrepareError::Dimension { what, model, data });
        }
    }
    check_magnitudes(&dataset)?;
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

/// The largest magnitude of a recorded input or output, or of the model's prediction of one,
/// that an analysis takes: far above any quantity in any unit, far below where the sums of
/// squares of a billion such values overflow (about 1e149 each), which the fits and their
/// statistics are made of.
pub const LARGEST_VALUE: f64 = 1e100;

/// Refuses an input or output beyond [`LARGEST_VALUE`]; missing values (NaN) are for the gap
/// filling.
fn check_magnitudes(dataset: &Dataset) -> Result<(), PrepareError> {
    for (kind, signals) in [("u", &dataset.u), ("y", &dataset.y)] {
        for (channel, values) in signals.channels().iter().enumerate() {
            if let Some(row) = values.iter().position(|v| v.abs() > LARGEST_VALUE) {
                return Err(PrepareError::TooLarge {
                    channel: format!("{kind}{}", channel + 1),
                    row: row + 1,
                    value: values[row],
                });
            }
        }
    }
    Ok(())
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
    dataset: Dataset,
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
        return Ok((dataset, sampling));
    }
    if !settings.resample {
        let breaks = irregular.iter().take(BREAKS_NAMED).map(|&k| (k + 1, spacings[k] / scale)).collect();
        return Err(PrepareError::IrregularSampling { median: median / scale, breaks, n_breaks: irregular.len() });
    }
    let resampled = resample(&dataset, &times, median, scale);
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
    let clean = || values.iter().zip(excluded).filter(|(_, e)| !**e).map(|(v, _)| *v);
    let n = clean().count().max(1) as f64;
    let mean = clean().sum::<f64>() / n;
    let variance = clean().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
    (mean, variance.sqrt())
}

#[cfg(test)]
mod tests;
