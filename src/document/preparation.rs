//! How measured data were made ready for the analysis, as requests ask for it and reports show
//! it: the units and operating point, the sample time, the gaps.

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use super::{FieldError, OperatingPointDto};
use crate::analysis::Analysis;
use crate::data::{DataUnits, OperatingPointSource, Preparation, PrepareSettings, TimeBase};
use crate::plant::TfMatrix;

/// How to read the data's values and time; every field is optional.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
#[schema(example = json!({"units": "absolute", "operating_point": {"inputs": [1.95, 1.71], "outputs": [96.0, 0.5]}}))]
pub struct PreparationRequest {
    /// `auto` (the default) decides from the data: with an operating point, absolute when the
    /// data's levels lie nearer it than zero (each channel weighed by its spread); without
    /// one, absolute when an output starts farther from zero than one standard deviation of
    /// its record. `absolute` and `deviation` say it outright.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub units: Option<UnitsChoice>,
    /// Subtracted from absolute data instead of the model's operating point. Without either,
    /// the record's initial steady state is estimated.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub operating_point: Option<OperatingPointDto>,
    /// Put irregularly spaced samples on the regular grid of the median spacing (inputs and
    /// setpoints held, outputs interpolated linearly) instead of refusing them (default false).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub resample: Option<bool>,
}

/// In which units the data's values are: decided from the data, or given.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum UnitsChoice {
    /// Decided from the data.
    Auto,
    /// In the plant's absolute units, around the operating point.
    Absolute,
    /// Deviations from the operating point already.
    Deviation,
}

impl PreparationRequest {
    /// The request as the preparation's settings, the defaults where it says nothing.
    pub fn settings(&self) -> PrepareSettings {
        let defaults = PrepareSettings::default();
        PrepareSettings {
            units: match self.units {
                None | Some(UnitsChoice::Auto) => DataUnits::Auto,
                Some(UnitsChoice::Absolute) => DataUnits::Absolute,
                Some(UnitsChoice::Deviation) => DataUnits::Deviation,
            },
            operating_point: self.operating_point.clone().map(Into::into),
            resample: self.resample.unwrap_or(defaults.resample),
            ..defaults
        }
    }

    /// Checks the operating point against the model's channels (errors name
    /// `preparation.operating_point.…`).
    pub fn check(&self, model: &TfMatrix) -> Result<(), FieldError> {
        if let Some(point) = &self.operating_point {
            model
                .with_operating_point(point.clone().into())
                .map_err(|e| FieldError::new("invalid_value", format!("preparation.{}", e.field()), e.to_string()))?;
        }
        Ok(())
    }
}

/// What was done to the data before the analysis, in the model's names and units.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct PreparationDto {
    /// One sentence per conversion and exclusion, for people.
    pub summary: Vec<String>,
    /// The channels' names and units.
    pub channels: ChannelsDto,
    /// The data's sample time and what became of the model's.
    pub sample_time: SampleTimeDto,
    /// The units read and the operating point subtracted.
    pub operating_point: OperatingPointUsedDto,
    /// The samples filled in and excluded.
    pub gaps: GapsDto,
    /// In an analysis report: the constant each output's free fit needed besides the
    /// submodels. An offset is a bias of the operating point, never a mismatch of a submodel.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub output_offsets: Option<Vec<OutputOffsetDto>>,
}

/// The model's channels, as the report names them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ChannelsDto {
    /// One per input.
    pub inputs: Vec<ChannelDto>,
    /// One per output.
    pub outputs: Vec<ChannelDto>,
    /// The unit of time of `ts`, `tau` and `delay`, when the model gives it.
    pub time_unit: Option<String>,
}

/// One channel's name and unit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ChannelDto {
    /// The model's name for it, or `u1`, `y2`, … when it gives none.
    pub name: String,
    /// Its unit, when the model gives one.
    pub unit: Option<String>,
}

/// The data's time axis against the model's sample time.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct SampleTimeDto {
    /// `index` (a `k` column or none: one sample per model `ts`), `number` (times in the
    /// model's time unit) or `timestamp`.
    pub time_column: String,
    /// The data's sample time, in the model's time unit.
    pub data: f64,
    /// The model's `ts` as given.
    pub model: f64,
    /// The model was sampled anew at the data's sample time (its time constants and dead
    /// times unchanged in time units); the report's models have that `ts`.
    pub model_resampled: bool,
    /// The unit timestamps were converted to.
    pub time_unit: Option<String>,
    /// The model gives no time unit: minutes were assumed.
    pub time_unit_assumed: bool,
    /// Set when the data were put on a regular grid.
    pub resampling: Option<ResamplingDto>,
}

/// How irregular samples were put on a regular grid.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ResamplingDto {
    /// Samples in the record.
    pub n_samples_before: usize,
    /// Samples on the regular grid.
    pub n_samples_after: usize,
    /// The first data rows (0-based) whose spacing to the next was irregular.
    pub irregular_rows: Vec<usize>,
}

/// The units the data were read in and the operating point taken off them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct OperatingPointUsedDto {
    /// `absolute` or `deviation`: what the data were read as.
    pub units: String,
    /// Why.
    pub reason: String,
    /// `request`, `model`, `estimated` (the record's initial steady state) or `none`.
    pub source: String,
    /// What was subtracted: inputs from `u`, outputs from `y`, `r` and `ym`.
    pub inputs: Option<Vec<f64>>,
    /// What was subtracted from `y`, `r` and `ym`.
    pub outputs: Option<Vec<f64>>,
    /// The samples `[start, end)` an estimate averages.
    pub estimate_window: Option<[usize; 2]>,
    /// Caveats worth a reader's attention.
    pub notes: Vec<String>,
}

/// The record's missing samples.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct GapsDto {
    /// Samples in the record.
    pub n_samples: usize,
    /// Samples with a missing value: no fit or test reads them, and every filter restarts
    /// after each gap (the paper's method runs on the longest stretch without one).
    pub n_excluded: usize,
    /// `n_excluded / n_samples`.
    pub share: f64,
    /// Every channel with a missing value, and how many.
    pub missing_per_channel: Vec<ChannelGapDto>,
    /// Runs of excluded samples `[start, end)`, 0-based.
    pub runs: Vec<[usize; 2]>,
}

/// How many values of one channel are missing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ChannelGapDto {
    /// `r1`, `u2`, `y1`, `ym1`, …
    pub channel: String,
    /// Missing values.
    pub missing: usize,
}

/// The constant an output's free fit needed besides its submodels.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct OutputOffsetDto {
    /// The output's name.
    pub output: String,
    /// Its unit, when the model gives one.
    pub unit: Option<String>,
    /// The constant, in the output's unit.
    pub offset: Option<f64>,
    /// Standard deviation of the fit's residual, to judge the offset against.
    pub residual_std: Option<f64>,
}

impl PreparationDto {
    /// `model` is the model the analysis used (at the data's sample time).
    pub fn new(preparation: &Preparation, model: &TfMatrix) -> Self {
        let units = model.units();
        let channel = |names: &[String], units: &Option<Vec<String>>| -> Vec<ChannelDto> {
            names
                .iter()
                .enumerate()
                .map(|(i, name)| ChannelDto { name: name.clone(), unit: units.as_ref().map(|u| u[i].clone()) })
                .collect()
        };
        let sampling = &preparation.sampling;
        let levels = &preparation.levels;
        let gaps = &preparation.gaps;
        PreparationDto {
            summary: summary(preparation, model),
            channels: ChannelsDto {
                inputs: channel(model.inputs(), &units.inputs),
                outputs: channel(model.outputs(), &units.outputs),
                time_unit: units.time.map(|u| u.as_str().to_string()),
            },
            sample_time: SampleTimeDto {
                time_column: time_base_name(sampling.time_base).into(),
                data: sampling.sample_time,
                model: sampling.model_sample_time,
                model_resampled: sampling.model_resampled,
                time_unit: sampling.time_unit.map(|u| u.as_str().to_string()),
                time_unit_assumed: sampling.time_unit_assumed,
                resampling: sampling.resampling.as_ref().map(|r| ResamplingDto {
                    n_samples_before: r.n_samples_before,
                    n_samples_after: r.n_samples_after,
                    irregular_rows: r.irregular_rows.clone(),
                }),
            },
            operating_point: OperatingPointUsedDto {
                units: if levels.absolute { "absolute" } else { "deviation" }.into(),
                reason: levels.reason.clone(),
                source: source_name(levels.source).into(),
                inputs: levels.operating_point.as_ref().map(|p| p.inputs.clone()),
                outputs: levels.operating_point.as_ref().map(|p| p.outputs.clone()),
                estimate_window: levels.estimate_window.as_ref().map(|w| [w.start, w.end]),
                notes: levels.notes.clone(),
            },
            gaps: GapsDto {
                n_samples: gaps.n_samples,
                n_excluded: gaps.n_excluded,
                share: gaps.share,
                missing_per_channel: gaps
                    .missing_per_channel
                    .iter()
                    .map(|(channel, missing)| ChannelGapDto { channel: channel.clone(), missing: *missing })
                    .collect(),
                runs: gaps.runs.iter().map(|r| [r.start, r.end]).collect(),
            },
            output_offsets: None,
        }
    }

    /// Adds each output's fitted offset from the analysis.
    pub fn with_offsets(mut self, analysis: &Analysis, model: &TfMatrix) -> Self {
        let units = model.units().outputs.as_ref();
        let offsets = analysis
            .localisation
            .rows
            .iter()
            .zip(model.outputs())
            .enumerate()
            .map(|(i, (row, name))| OutputOffsetDto {
                output: name.clone(),
                unit: units.map(|u| u[i].clone()),
                offset: Some(row.offset).filter(|v| v.is_finite()),
                residual_std: Some(row.noise_variance().sqrt()).filter(|v| v.is_finite()),
            })
            .collect();
        self.output_offsets = Some(offsets);
        self
    }
}

fn time_base_name(base: TimeBase) -> &'static str {
    match base {
        TimeBase::Index => "index",
        TimeBase::Number => "number",
        TimeBase::Timestamp => "timestamp",
    }
}

fn source_name(source: OperatingPointSource) -> &'static str {
    match source {
        OperatingPointSource::Request => "request",
        OperatingPointSource::Model => "model",
        OperatingPointSource::Estimated => "estimated",
        OperatingPointSource::None => "none",
    }
}

fn summary(preparation: &Preparation, model: &TfMatrix) -> Vec<String> {
    let mut lines = Vec::new();
    let sampling = &preparation.sampling;
    let unit = model.units().time.map_or(String::new(), |u| format!(" {}", u.as_str()));
    if let Some(resampling) = &sampling.resampling {
        lines.push(format!(
            "Resampled {} irregularly spaced samples onto {} samples every {}{unit} (inputs and setpoints held, outputs \
             interpolated).",
            resampling.n_samples_before, resampling.n_samples_after, sampling.sample_time
        ));
    }
    if sampling.time_unit_assumed {
        lines.push("The model gives no time unit: the timestamps were read in minutes.".into());
    }
    if sampling.model_resampled {
        lines.push(format!(
            "The data are sampled every {}{unit}, the model every {}{unit}: the model was discretised at the data's \
             sample time.",
            sampling.sample_time, sampling.model_sample_time
        ));
    }
    let levels = &preparation.levels;
    match (&levels.operating_point, levels.source) {
        (Some(point), source) => lines.push(format!(
            "Converted from absolute units to deviations around the {} operating point (inputs {:?}, outputs {:?}).",
            match source {
                OperatingPointSource::Request => "request's",
                OperatingPointSource::Model => "model's",
                _ => "estimated",
            },
            point.inputs,
            point.outputs
        )),
        (None, _) => lines.push("The data were analysed as deviation variables, as given.".into()),
    }
    let gaps = &preparation.gaps;
    if gaps.n_excluded > 0 {
        lines.push(format!(
            "Excluded {} of {} samples ({:.2} %) in {} runs where values were missing: no fit or test reads them \
             and every filter restarts after each gap; the paper's method used the longest stretch without one.",
            gaps.n_excluded,
            gaps.n_samples,
            100.0 * gaps.share,
            gaps.runs.len()
        ));
    }
    lines
}
