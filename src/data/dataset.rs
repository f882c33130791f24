//! `Dataset`: closed-loop records, setpoints `r`, inputs `u`, outputs `y` and the controller
//! model's own predictions `ym`, all on one time base.
//!
//! A dataset as read from a file may hold NaN where the plant recorded no good value;
//! [`super::prepare`] fills those and marks them in `excluded`, and every analysis works on a
//! prepared dataset.

use crate::signal::{Samples, Signals};
use std::ops::Range;
use thiserror::Error;

/// What the `time` of a dataset counts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum TimeBase {
    /// The sample index `k`: one sample per sample time of whatever model analyses it.
    #[default]
    Index,
    /// Times in the time unit of the model (`t` as numbers).
    Number,
    /// Unix seconds, read from ISO 8601 timestamps.
    Timestamp,
}

/// Closed-loop data: setpoints, inputs, outputs and perhaps the controller's predictions, channels × samples, on one time axis.
#[derive(Debug, Clone, PartialEq)]
pub struct Dataset {
    /// Sample index or time of each sample (`k` or `t` of a CSV), as `time_base` says.
    pub time: Vec<f64>,
    /// What `time` counts: a sample index, a number in the model's time unit, or Unix seconds.
    pub time_base: TimeBase,
    /// Setpoints, one channel per output.
    pub r: Signals,
    /// Manipulated inputs (MVs).
    pub u: Signals,
    /// Measured outputs (CVs).
    pub y: Signals,
    /// The running controller's own predictions of `y`, as a simulation or a file recorded
    /// them; `None` when the file has none. Never taken for the prediction of the model under
    /// test, only compared with it ([`super::check_predictions`]).
    pub ym: Option<Signals>,
    /// `excluded[k]`: sample `k` holds a value the plant did not record (filled in), so it must
    /// not be used to judge a fit. All `false` unless set with [`Dataset::with_excluded`].
    pub excluded: Vec<bool>,
}

/// Why signals do not make a dataset.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum DatasetError {
    /// A signal has another number of samples than the others.
    #[error("{field} has {found} samples, expected {expected}")]
    Length {
        /// The signal (`time`, `r`, `u`, `y`, `ym`, `excluded`).
        field: &'static str,
        /// Samples the others have.
        expected: usize,
        /// Samples it has.
        found: usize,
    },
    /// A signal has another number of channels than its role asks for.
    #[error("{field} has {found} channels, expected {expected}")]
    Channels {
        /// The signal (`r` or `ym`, which have one channel per output).
        field: &'static str,
        /// Channels asked for (the outputs').
        expected: usize,
        /// Channels it has.
        found: usize,
    },
    /// No samples at all.
    #[error("the dataset has no samples")]
    Empty,
}

impl DatasetError {
    /// The signal at fault, as a field name.
    pub fn field(&self) -> &'static str {
        match self {
            DatasetError::Length { field, .. } | DatasetError::Channels { field, .. } => field,
            DatasetError::Empty => "data",
        }
    }
}

impl Dataset {
    /// Checks that every signal has the same number of samples, `r` and `y` (and `ym`) the same
    /// number of channels; `time` defaults to 0, 1, 2, ….
    pub fn new(
        time: Option<Vec<f64>>,
        r: Signals,
        u: Signals,
        y: Signals,
        ym: Option<Signals>,
    ) -> Result<Self, DatasetError> {
        let n = y.n_samples();
        if n == 0 {
            return Err(DatasetError::Empty);
        }
        let time = time.unwrap_or_else(|| (0..n).map(|k| k as f64).collect());
        let lengths = [("time", time.len()), ("r", r.n_samples()), ("u", u.n_samples())];
        for (field, found) in lengths.into_iter().chain(ym.as_ref().map(|s| ("ym", s.n_samples()))) {
            if found != n {
                return Err(DatasetError::Length { field, expected: n, found });
            }
        }
        if r.n_channels() != y.n_channels() {
            return Err(DatasetError::Channels { field: "r", expected: y.n_channels(), found: r.n_channels() });
        }
        if let Some(ym) = &ym
            && ym.n_channels() != y.n_channels()
        {
            return Err(DatasetError::Channels { field: "ym", expected: y.n_channels(), found: ym.n_channels() });
        }
        Ok(Self { time, time_base: TimeBase::Index, r, u, y, ym, excluded: vec![false; n] })
    }

    /// The same data with `time` read as `time_base`.
    pub fn with_time_base(self, time_base: TimeBase) -> Self {
        Self { time_base, ..self }
    }

    /// The same data with the samples where `excluded` is true marked as not to be judged.
    pub fn with_excluded(self, excluded: Vec<bool>) -> Result<Self, DatasetError> {
        if excluded.len() != self.n_samples() {
            return Err(DatasetError::Length { field: "excluded", expected: self.n_samples(), found: excluded.len() });
        }
        Ok(Self { excluded, ..self })
    }

    /// How many samples are marked as not to be judged.
    pub fn n_excluded(&self) -> usize {
        self.excluded.iter().filter(|&&e| e).count()
    }

    /// The samples none of whose values was filled in, in runs between the gaps.
    pub fn recorded(&self) -> Samples {
        Samples::clean(&self.excluded)
    }

    /// The longest run of samples none of which is excluded (the first of equal length).
    pub fn longest_clean_segment(&self) -> Range<usize> {
        let recorded = self.recorded();
        let longest = recorded.runs().iter().rev().max_by_key(|run| run.len());
        longest.cloned().unwrap_or(0..0)
    }

    /// Samples `range` as a dataset of their own.
    pub fn slice(&self, range: Range<usize>) -> Self {
        Self {
            time: self.time[range.clone()].to_vec(),
            time_base: self.time_base,
            r: self.r.slice(range.clone()),
            u: self.u.slice(range.clone()),
            y: self.y.slice(range.clone()),
            ym: self.ym.as_ref().map(|ym| ym.slice(range.clone())),
            excluded: self.excluded[range].to_vec(),
        }
    }

    /// Samples per channel.
    pub fn n_samples(&self) -> usize {
        self.y.n_samples()
    }
    /// Inputs (MVs), the channels of `u`.
    pub fn n_inputs(&self) -> usize {
        self.u.n_channels()
    }
    /// Outputs (CVs), the channels of `y` (and of `r`).
    pub fn n_outputs(&self) -> usize {
        self.y.n_channels()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_longest_clean_segment_skips_every_excluded_sample() {
        let data = Dataset::new(None, Signals::zeros(1, 9), Signals::zeros(1, 9), Signals::zeros(1, 9), None).unwrap();
        assert_eq!(data.longest_clean_segment(), 0..9);
        let mask = [false, false, true, false, false, false, true, true, false].to_vec();
        let data = data.with_excluded(mask).unwrap();
        assert_eq!((data.longest_clean_segment(), data.n_excluded()), (3..6, 3));
        assert_eq!(data.slice(3..6).excluded, vec![false; 3]);
        assert!(data.with_excluded(vec![true]).is_err());
    }
}
