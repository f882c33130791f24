//! The plant-model ratio cross-check: `PMR(ω) = G_estimate(jω) / G_model(jω)` read the way a
//! control engineer reads it. A flat magnitude away from 1 is a gain error; a magnitude that
//! moves between low and high frequency is a time-constant error (a delay leaves the magnitude
//! alone); a phase falling linearly with frequency is a dead-time error. It looks at the same
//! estimate from the frequency side, so when it disagrees with the parameter tests the report
//! shows both.

use nalgebra::Complex;

use super::cause::Cause;
use crate::plant::Submodel;

/// Relative deviations the reading calls a change: a 5 % gain, a 10 % move of the magnitude
/// between low and high frequency, a quarter sample of dead time. They are the resolutions at
/// which an engineer would act on a plot of the ratio, not statistical limits (those are the
/// parameter tests').
const GAIN_TOLERANCE: f64 = 0.05;
const MAGNITUDE_SHIFT_TOLERANCE: f64 = 0.10;
const DELAY_TOLERANCE_SAMPLES: f64 = 0.25;

/// Frequencies of the phase reading.
const PHASE_POINTS: usize = 64;
/// The highest of them, as a share of the Nyquist frequency.
const HIGHEST_SHARE_OF_NYQUIST: f64 = 0.9;

/// What the plant-model ratio of one finding shows.
#[derive(Debug, Clone, PartialEq)]
pub struct PmrCheck {
    /// `|PMR|` at zero frequency: the gain ratio.
    pub low_frequency_magnitude: f64,
    /// `|PMR|` near the Nyquist frequency over its low-frequency value.
    pub high_to_low_magnitude: f64,
    /// Dead-time change read off the phase slope at high frequency, in samples.
    pub delay_samples: f64,
    /// What the ratio shows, most pronounced first.
    pub causes: Vec<Cause>,
}

fn frequency_response(sub: &Submodel, omega: f64) -> Complex<f64> {
    let s = Complex::new(0.0, omega);
    let delay = Complex::new(0.0, -omega * sub.delay()).exp();
    let polynomial = |coefficients: &[f64]| coefficients.iter().fold(Complex::new(0.0, 0.0), |acc, &c| acc * s + c);
    let rational = match sub {
        Submodel::Zero => Complex::new(0.0, 0.0),
        Submodel::Fopdt(f) => Complex::new(f.gain, 0.0) / (s * f.tau + 1.0),
        Submodel::Rational(r) => polynomial(&r.num) / polynomial(&r.den),
    };
    rational * delay
}

/// Reads the ratio of `estimate` to `model` (both with a path) sampled every `ts`.
pub fn pmr_check(model: &Submodel, estimate: &Submodel, ts: f64) -> Option<PmrCheck> {
    let ratio = |omega: f64| {
        let m = frequency_response(model, omega);
        (m.norm() > 0.0).then(|| frequency_response(estimate, omega) / m)
    };
    let nyquist = std::f64::consts::PI / ts;
    let low = ratio(0.0)?;
    let high = ratio(HIGHEST_SHARE_OF_NYQUIST * nyquist)?;
    let low_frequency_magnitude = low.norm();
    let high_to_low_magnitude = high.norm() / low_frequency_magnitude;
    // Unwrapped phase over the upper half of the band, where the lags' phases have settled
    // and what still falls with frequency is dead time.
    let omegas: Vec<f64> = (0..PHASE_POINTS)
        .map(|k| nyquist * (0.5 + (HIGHEST_SHARE_OF_NYQUIST - 0.5) * k as f64 / (PHASE_POINTS - 1) as f64))
        .collect();
    let mut phases = Vec::with_capacity(PHASE_POINTS);
    for &omega in &omegas {
        let mut phase = ratio(omega)?.arg();
        if let Some(&previous) = phases.last() {
            while phase - previous > std::f64::consts::PI {
                phase -= 2.0 * std::f64::consts::PI;
            }
            while previous - phase > std::f64::consts::PI {
                phase += 2.0 * std::f64::consts::PI;
            }
        }
        phases.push(phase);
    }
    let slope = (phases[PHASE_POINTS - 1] - phases[0]) / (omegas[PHASE_POINTS - 1] - omegas[0]);
    let delay_samples = -slope / ts;
    let mut shown: Vec<(f64, Cause)> = [
        ((low_frequency_magnitude - 1.0).abs() / GAIN_TOLERANCE, Cause::Gain),
        ((high_to_low_magnitude - 1.0).abs() / MAGNITUDE_SHIFT_TOLERANCE, Cause::TimeConstant),
        (delay_samples.abs() / DELAY_TOLERANCE_SAMPLES, Cause::Delay),
    ]
    .into_iter()
    .filter(|(size, _)| *size > 1.0)
    .collect();
    shown.sort_by(|a, b| b.0.total_cmp(&a.0));
    let mut causes: Vec<Cause> = shown.into_iter().map(|(_, c)| c).collect();
    if std::mem::discriminant(model) != std::mem::discriminant(estimate) {
        causes.insert(0, Cause::Dynamics);
    }
    Some(PmrCheck { low_frequency_magnitude, high_to_low_magnitude, delay_samples, causes })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn read(estimate: Submodel) -> PmrCheck {
        pmr_check(&Submodel::fopdt(12.8, 16.7, 1.0), &estimate, 1.0).unwrap()
    }

    #[test]
    fn each_single_change_reads_as_its_own_cause() {
        let gain = read(Submodel::fopdt(12.8 / 1.3, 16.7, 1.0));
        assert_eq!(gain.causes, vec![Cause::Gain]);
        assert!((gain.low_frequency_magnitude - 1.0 / 1.3).abs() < 1e-12);
        let tau = read(Submodel::fopdt(12.8, 2.0 * 16.7, 1.0));
        assert_eq!(tau.causes, vec![Cause::TimeConstant]);
        let delay = read(Submodel::fopdt(12.8, 16.7, 4.0));
        assert_eq!(delay.causes, vec![Cause::Delay]);
        assert!((delay.delay_samples - 3.0).abs() < 0.05, "{delay:?}");
        assert!(read(Submodel::fopdt(12.8, 16.7, 1.0)).causes.is_empty());
    }
}
