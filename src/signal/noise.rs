//! Seeded Gaussian noise per channel, white or coloured by a first-order filter that keeps the
//! stated standard deviation.

use super::error::SignalError;
use super::seed::{derive_seed, seeded_rng};
use super::signals::Signals;
use rand_distr::{Distribution, StandardNormal};

/// Noise on each output channel: zero-mean Gaussian with standard deviation `sigma[i]`.
///
/// With `colour = Some(a)` the noise is `v(k) = a·v(k−1) + √(1−a²)·w(k)` driven by white `w` of
/// the same σ and started from its stationary distribution, so `v` keeps the stated σ at every
/// sample while its spectrum is low-pass (a > 0) or high-pass (a < 0).
#[derive(Debug, Clone, PartialEq)]
pub struct NoiseSpec {
    /// σ of each channel.
    pub sigma: Vec<f64>,
    /// The pole `a` of first-order coloured noise; white when `None`.
    pub colour: Option<f64>,
}

impl NoiseSpec {
    /// White noise with the given σ per channel.
    pub fn white(sigma: Vec<f64>) -> Self {
        Self { sigma, colour: None }
    }

    /// No noise on `n_channels` channels.
    pub fn none(n_channels: usize) -> Self {
        Self::white(vec![0.0; n_channels])
    }

    /// Channels the noise is for.
    pub fn n_channels(&self) -> usize {
        self.sigma.len()
    }

    /// Checks every σ (finite, ≥ 0) and the colour pole (finite, |a| < 1).
    pub fn validate(&self) -> Result<(), SignalError> {
        for (channel, &value) in self.sigma.iter().enumerate() {
            if !(value.is_finite() && value >= 0.0) {
                return Err(SignalError::Sigma { channel: channel + 1, value });
            }
        }
        match self.colour {
            Some(a) if !(a.is_finite() && a.abs() < 1.0) => Err(SignalError::ColourPole(a)),
            _ => Ok(()),
        }
    }

    /// `n_samples` samples per channel; channel `i` draws from stream `i` of `seed`, so adding a
    /// channel does not change the others.
    pub fn generate(&self, n_samples: usize, seed: u64) -> Result<Signals, SignalError> {
        self.validate()?;
        let channels = self
            .sigma
            .iter()
            .enumerate()
            .map(|(channel, &sigma)| {
                let mut v = gaussian(n_samples, sigma, derive_seed(seed, channel as u64));
                if let Some(a) = self.colour {
                    colour_in_place(&mut v, a);
                }
                v
            })
            .collect();
        // Every channel was drawn with n_samples samples.
        Ok(Signals::from_channels(channels).expect("all noise channels have n_samples samples"))
    }
}

/// `n_samples` independent draws from N(0, σ²) of the stream `seed`.
pub fn white_noise(n_samples: usize, sigma: f64, seed: u64) -> Result<Vec<f64>, SignalError> {
    if !(sigma.is_finite() && sigma >= 0.0) {
        return Err(SignalError::Sigma { channel: 1, value: sigma });
    }
    Ok(gaussian(n_samples, sigma, seed))
}

/// A random walk of `n_samples` samples from the stream `seed`: `d(0) = 0` (the plant starts at
/// rest) and `d(k) = d(k−1) + w(k−1)` with independent increments `w ~ N(0, σ²)`, so that
/// `var d(k) = k·σ²`, the drifting load a plant sees from a slowly wandering feed.
pub fn random_walk(n_samples: usize, sigma: f64, seed: u64) -> Result<Vec<f64>, SignalError> {
    let mut walk = white_noise(n_samples, sigma, seed)?;
    let mut level = 0.0;
    for value in &mut walk {
        let increment = *value;
        *value = level;
        level += increment;
    }
    Ok(walk)
}

fn gaussian(n_samples: usize, sigma: f64, seed: u64) -> Vec<f64> {
    let mut rng = seeded_rng(seed);
    (0..n_samples)
        .map(|_| {
            let z: f64 = StandardNormal.sample(&mut rng);
            sigma * z
        })
        .collect()
}

/// Filters white noise in place; `v(0) = w(0)` is already a draw of the stationary law.
fn colour_in_place(w: &mut [f64], a: f64) {
    let gain = (1.0 - a * a).sqrt();
    for k in 1..w.len() {
        w[k] = a * w[k - 1] + gain * w[k];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn std_dev(v: &[f64]) -> f64 {
        let mean = v.iter().sum::<f64>() / v.len() as f64;
        (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / v.len() as f64).sqrt()
    }

    fn lag_one_correlation(v: &[f64]) -> f64 {
        let num: f64 = v.windows(2).map(|w| w[0] * w[1]).sum();
        num / v.iter().map(|x| x * x).sum::<f64>()
    }

    #[test]
    fn white_noise_has_the_stated_sigma_and_no_memory() {
        let spec = NoiseSpec::white(vec![0.001, 0.0001]);
        let n = 200_000;
        let noise = spec.generate(n, 1).unwrap();
        // The sample σ of n Gaussian draws has relative standard error 1/√(2n) ≈ 0.16 %.
        for (channel, &sigma) in spec.sigma.iter().enumerate() {
            let s = std_dev(noise.channel(channel));
            assert!((s / sigma - 1.0).abs() < 0.01, "channel {channel}: {s}");
            assert!(lag_one_correlation(noise.channel(channel)).abs() < 0.01);
        }
    }

    #[test]
    fn coloured_noise_keeps_sigma_and_has_the_pole_as_lag_one_correlation() {
        let a = 0.9;
        let spec = NoiseSpec { sigma: vec![2.0], colour: Some(a) };
        let noise = spec.generate(400_000, 3).unwrap();
        let v = noise.channel(0);
        assert!((std_dev(v) / 2.0 - 1.0).abs() < 0.02);
        assert!((lag_one_correlation(v) - a).abs() < 0.01);
    }

    #[test]
    fn same_seed_is_bit_identical_and_channels_and_seeds_are_independent() {
        let spec = NoiseSpec::white(vec![1.0, 1.0]);
        let a = spec.generate(1000, 42).unwrap();
        assert_eq!(a, spec.generate(1000, 42).unwrap());
        assert_ne!(a.channel(0), a.channel(1));
        assert_ne!(a, spec.generate(1000, 43).unwrap());
        let cross: f64 = a.channel(0).iter().zip(a.channel(1)).map(|(x, y)| x * y).sum::<f64>() / 1000.0;
        // 1/√1000 ≈ 0.032 is one standard error of a zero correlation.
        assert!(cross.abs() < 0.15);
    }

    #[test]
    fn adding_a_channel_leaves_the_existing_ones_unchanged() {
        let two = NoiseSpec::white(vec![1.0, 0.5]).generate(100, 9).unwrap();
        let three = NoiseSpec::white(vec![1.0, 0.5, 2.0]).generate(100, 9).unwrap();
        assert_eq!(two.channel(0), three.channel(0));
        assert_eq!(two.channel(1), three.channel(1));
    }

    #[test]
    fn invalid_sigma_and_pole_name_their_field() {
        let err = NoiseSpec::white(vec![0.1, -1.0]).generate(10, 0).unwrap_err();
        assert_eq!(err, SignalError::Sigma { channel: 2, value: -1.0 });
        assert_eq!(err.field(), "sigma");
        let err = NoiseSpec { sigma: vec![1.0], colour: Some(1.0) }.validate().unwrap_err();
        assert_eq!(err.field(), "colour");
        assert!(white_noise(5, f64::NAN, 0).is_err());
    }

    #[test]
    fn a_random_walk_starts_at_rest_with_independent_increments_of_the_stated_sigma() {
        let (n, sigma) = (200_000, 0.002);
        let walk = random_walk(n, sigma, 5).unwrap();
        assert_eq!(walk[0], 0.0);
        let increments: Vec<f64> = walk.windows(2).map(|w| w[1] - w[0]).collect();
        assert!((std_dev(&increments) / sigma - 1.0).abs() < 0.01);
        assert!(lag_one_correlation(&increments).abs() < 0.01);
        assert_eq!(walk, random_walk(n, sigma, 5).unwrap());
    }

    #[test]
    fn a_random_walk_spreads_as_the_square_root_of_time() {
        // Across independent walks d(k) has variance k·σ²; the sample variance of 2000 of them has
        // a standard error of √(2/2000) ≈ 3.2 %, so 10 % is three of them.
        let (k, sigma, walks) = (400, 0.5, 2000);
        let ends: Vec<f64> = (0..walks).map(|seed| random_walk(k + 1, sigma, seed).unwrap()[k]).collect();
        let variance = ends.iter().map(|d| d * d).sum::<f64>() / walks as f64;
        let expected = k as f64 * sigma * sigma;
        assert!((variance / expected - 1.0).abs() < 0.1, "var d({k}) = {variance}, expected {expected}");
        assert_eq!(random_walk(10, -1.0, 0).unwrap_err().field(), "sigma");
    }

    #[test]
    fn zero_sigma_gives_exact_zeros() {
        let v = white_noise(50, 0.0, 4).unwrap();
        assert!(v.iter().all(|&x| x == 0.0));
    }
}
