//! `Dataset`: closed-loop records, setpoints `r`, inputs `u`, outputs `y` and the controller
//! model's own predictions `ym`, all on one time base.

use crate::signal::Signals;
use thiserror::Error;

#[derive(Debug, Clone, PartialEq)]
pub struct Dataset {
    /// Sample index or time stamp of each sample (`k` or `t` of a CSV).
    pub time: Vec<f64>,
    /// Setpoints, one channel per output.
    pub r: Signals,
    /// Manipulated inputs (MVs).
    pub u: Signals,
    /// Measured outputs (CVs).
    pub y: Signals,
    /// The controller model's predictions of `y` from `u`; `None` until computed from a model.
    pub ym: Option<Signals>,
}

#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum DatasetError {
    #[error("{field} has {found} samples, expected {expected}")]
    Length { field: &'static str, expected: usize, found: usize },
    #[error("{field} has {found} channels, expected {expected}")]
    Channels { field: &'static str, expected: usize, found: usize },
    #[error("the dataset has no samples")]
    Empty,
}

impl DatasetError {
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
        Ok(Self { time, r, u, y, ym })
    }

    pub fn n_samples(&self) -> usize {
        self.y.n_samples()
    }
    pub fn n_inputs(&self) -> usize {
        self.u.n_channels()
    }
    pub fn n_outputs(&self) -> usize {
        self.y.n_channels()
    }
}
