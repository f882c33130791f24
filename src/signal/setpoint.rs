//! Setpoint trajectories for closed-loop experiments: PRBS per output or a user series.

use super::error::SignalError;
use super::prbs::{check_levels, clock_period, prbs_channels};
use super::signals::Signals;

/// The paper's setpoint band: each PRBS level held 250 samples.
pub const PAPER_BAND: f64 = 0.004;
/// The paper's setpoint levels for r1 (XD) and r2 (XB), deviation variables.
pub const PAPER_LEVELS: [(f64, f64); 2] = [(-3.0, 3.0), (-0.3, 0.3)];

/// How the setpoints `r` of a closed-loop run are made.
#[derive(Debug, Clone, PartialEq)]
pub enum SetpointSpec {
    /// One PRBS per output, MATLAB `idinput(N, 'prbs', [0 band], levels[i])` semantics.
    Prbs {
        /// The band `B` of `[0 B]`, a fraction of the Nyquist frequency.
        band: f64,
        /// `(low, high)` of each output's PRBS.
        levels: Vec<(f64, f64)>,
    },
    /// Setpoints given sample by sample, one channel per output.
    Series(Signals),
}

impl SetpointSpec {
    /// The paper's setpoints for two outputs; for other sizes the paper's band with levels ±1
    /// on every output (a unit excitation, no plant-specific scale assumed).
    pub fn default_for(n_outputs: usize) -> Self {
        let levels = if n_outputs == PAPER_LEVELS.len() { PAPER_LEVELS.to_vec() } else { vec![(-1.0, 1.0); n_outputs] };
        SetpointSpec::Prbs { band: PAPER_BAND, levels }
    }

    /// Setpoint channels: one per output.
    pub fn n_channels(&self) -> usize {
        match self {
            SetpointSpec::Prbs { levels, .. } => levels.len(),
            SetpointSpec::Series(s) => s.n_channels(),
        }
    }

    /// Checks the spec against the run it will drive without generating anything.
    pub fn validate(&self, n_outputs: usize, n_samples: usize) -> Result<(), SignalError> {
        if self.n_channels() != n_outputs {
            return Err(SignalError::Channels { field: "setpoints", expected: n_outputs, found: self.n_channels() });
        }
        match self {
            SetpointSpec::Prbs { band, levels } => {
                clock_period(*band)?;
                check_levels(levels)
            }
            SetpointSpec::Series(series) => {
                if series.n_samples() != n_samples {
                    return Err(SignalError::Samples {
                        field: "setpoints",
                        expected: n_samples,
                        found: series.n_samples(),
                    });
                }
                for (channel, values) in series.channels().iter().enumerate() {
                    if let Some((sample, &value)) = values.iter().enumerate().find(|(_, v)| !v.is_finite()) {
                        return Err(SignalError::NotFinite { field: "setpoints", channel: channel + 1, sample, value });
                    }
                }
                Ok(())
            }
        }
    }

    /// The setpoint signals (`n_outputs` × `n_samples`).
    pub fn generate(&self, n_outputs: usize, n_samples: usize, seed: u64) -> Result<Signals, SignalError> {
        self.validate(n_outputs, n_samples)?;
        match self {
            SetpointSpec::Prbs { band, levels } => prbs_channels(n_samples, *band, levels, seed),
            SetpointSpec::Series(series) => Ok(series.clone()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_default_has_two_channels_with_the_paper_levels() {
        let r = SetpointSpec::default_for(2).generate(2, 2000, 1).unwrap();
        assert_eq!((r.n_channels(), r.n_samples()), (2, 2000));
        assert!(r.channel(0).iter().all(|&v| v.abs() == 3.0));
        assert!(r.channel(1).iter().all(|&v| v.abs() == 0.3));
    }

    #[test]
    fn other_sizes_get_unit_levels_on_every_output() {
        let spec = SetpointSpec::default_for(3);
        let r = spec.generate(3, 600, 2).unwrap();
        assert_eq!(r.n_channels(), 3);
        assert!(r.channels().iter().flatten().all(|&v| v.abs() == 1.0));
    }

    #[test]
    fn series_must_match_outputs_and_samples_and_be_finite() {
        let series = Signals::from_channels(vec![vec![1.0; 10]]).unwrap();
        let spec = SetpointSpec::Series(series);
        assert_eq!(spec.generate(1, 10, 0).unwrap().channel(0), &[1.0; 10]);
        assert_eq!(spec.validate(2, 10), Err(SignalError::Channels { field: "setpoints", expected: 2, found: 1 }));
        assert_eq!(spec.validate(1, 11).unwrap_err().field(), "setpoints");
        let bad = SetpointSpec::Series(Signals::from_channels(vec![vec![0.0, f64::NAN]]).unwrap());
        assert!(matches!(bad.validate(1, 2), Err(SignalError::NotFinite { sample: 1, .. })));
    }
}
