//! The units of the data: whether they are absolute or deviations, decided from the data when
//! not given, and the operating point taken off absolute data.

use super::{DataUnits, Levels, OperatingPointSource, PrepareError, PrepareSettings, clean_moments};
use crate::data::Dataset;
use crate::plant::{OperatingPoint, TfMatrix};
use crate::signal::Signals;
use std::ops::Range;

/// A channel's departure from its first value, as a share of its range over the record, that
/// ends the initial rest: a deliberate move is a large part of the range, noise a small one.
const REST_DEPARTURE: f64 = 0.05;

/// Decides the units and subtracts the operating point when the data are absolute.
pub(super) fn remove_levels(
    data: &mut Dataset,
    model: &TfMatrix,
    settings: &PrepareSettings,
) -> Result<Levels, PrepareError> {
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
