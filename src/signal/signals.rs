//! `Signals`: the one orientation every room uses, channels × samples.

use thiserror::Error;

/// A bundle of equally long time series, one per channel (channels × samples).
///
/// Each channel is stored contiguously so that regressions and correlations can borrow a
/// channel as a slice without copying.
#[derive(Debug, Clone, PartialEq)]
pub struct Signals {
    channels: Vec<Vec<f64>>,
}

/// Why channels do not make [`Signals`].
#[derive(Debug, Clone, PartialEq, Error)]
pub enum SignalsError {
    /// Channels of different lengths.
    #[error("channel {channel} has {found} samples, expected {expected} like channel 1")]
    Ragged {
        /// The channel, 1-based.
        channel: usize,
        /// Samples of channel 1.
        expected: usize,
        /// Samples of this channel.
        found: usize,
    },
}

impl Signals {
    /// Builds from one `Vec` per channel; every channel must have the same length.
    pub fn from_channels(channels: Vec<Vec<f64>>) -> Result<Self, SignalsError> {
        if let Some(first) = channels.first() {
            let expected = first.len();
            if let Some((index, ch)) = channels.iter().enumerate().find(|(_, ch)| ch.len() != expected) {
                return Err(SignalsError::Ragged { channel: index + 1, expected, found: ch.len() });
            }
        }
        Ok(Self { channels })
    }

    /// `n_channels` channels of `n_samples` zeros.
    pub fn zeros(n_channels: usize, n_samples: usize) -> Self {
        Self { channels: vec![vec![0.0; n_samples]; n_channels] }
    }

    /// Channels.
    pub fn n_channels(&self) -> usize {
        self.channels.len()
    }

    /// Samples per channel; 0 without channels.
    pub fn n_samples(&self) -> usize {
        self.channels.first().map_or(0, Vec::len)
    }

    /// Channel `index` (0-based) as a slice.
    pub fn channel(&self, index: usize) -> &[f64] {
        &self.channels[index]
    }

    /// Channel `index` (0-based), to write.
    pub fn channel_mut(&mut self, index: usize) -> &mut [f64] {
        &mut self.channels[index]
    }

    /// Every channel, in order.
    pub fn channels(&self) -> &[Vec<f64>] {
        &self.channels
    }

    /// The channels, taken out.
    pub fn into_channels(self) -> Vec<Vec<f64>> {
        self.channels
    }

    /// The value of every channel at sample `k`.
    pub fn sample(&self, k: usize) -> Vec<f64> {
        self.channels.iter().map(|ch| ch[k]).collect()
    }

    /// Samples `range` of every channel.
    pub fn slice(&self, range: std::ops::Range<usize>) -> Self {
        Self { channels: self.channels.iter().map(|ch| ch[range.clone()].to_vec()).collect() }
    }

    /// `self − other`, channel by channel; both must have the same shape.
    pub fn minus(&self, other: &Signals) -> Signals {
        self.zip_with(other, |x, y| x - y)
    }

    /// `self + other`, channel by channel, in `self`'s room (a long record's channels are
    /// large); both must have the same shape.
    pub fn plus(mut self, other: &Signals) -> Signals {
        self.check_same_shape(other);
        for (a, b) in self.channels.iter_mut().zip(&other.channels) {
            for (x, y) in a.iter_mut().zip(b) {
                *x += y;
            }
        }
        self
    }

    fn zip_with(&self, other: &Signals, op: impl Fn(f64, f64) -> f64) -> Signals {
        self.check_same_shape(other);
        let channels = self
            .channels
            .iter()
            .zip(&other.channels)
            .map(|(a, b)| a.iter().zip(b).map(|(&x, &y)| op(x, y)).collect())
            .collect();
        Signals { channels }
    }

    fn check_same_shape(&self, other: &Signals) {
        assert_eq!(
            (self.n_channels(), self.n_samples()),
            (other.n_channels(), other.n_samples()),
            "element-wise operations need equal shapes (callers check shapes at construction)"
        );
    }
}

/// The median of the finite values, `None` when there are none.
pub fn median(values: &[f64]) -> Option<f64> {
    median_in_place(&mut finite_values(values))
}

/// The finite values, in order, in a column allocated once at `values`' length: collected
/// through a filter, which cannot tell how many pass, a long record's column grew by doubling,
/// copying and touching twice its memory.
pub(super) fn finite_values(values: &[f64]) -> Vec<f64> {
    let mut finite = Vec::with_capacity(values.len());
    finite.extend(values.iter().copied().filter(|v| v.is_finite()));
    finite
}

/// The median of `finite`, all finite, reordered; `None` when it is empty.
pub(super) fn median_in_place(finite: &mut [f64]) -> Option<f64> {
    if finite.is_empty() {
        return None;
    }
    // Selecting the middle is linear where sorting a long record is not; the values picked
    // are the ones a sort would put there.
    let (n, mid) = (finite.len(), finite.len() / 2);
    let (below, &mut upper, _) = finite.select_nth_unstable_by(mid, f64::total_cmp);
    if n % 2 == 1 {
        return Some(upper);
    }
    let lower = below.iter().copied().max_by(f64::total_cmp).expect("an even count has a lower half");
    Some(0.5 * (lower + upper))
}

#[cfg(test)]
mod tests {
    use super::median;

    #[test]
    fn the_median_is_the_middle_value_or_the_mean_of_the_middle_two_of_the_finite_ones() {
        assert_eq!(median(&[5.0, f64::NAN, 1.0, 3.0]), Some(3.0));
        assert_eq!(median(&[4.0, 1.0, f64::INFINITY, 3.0, 2.0]), Some(2.5));
        assert_eq!(median(&[2.0, 2.0, 7.0, 2.0]), Some(2.0));
        assert_eq!(median(&[f64::NAN]), None);
    }
}
