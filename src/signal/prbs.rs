//! Pseudo-random binary sequences with the semantics of MATLAB's `idinput(N, 'prbs', [0 B],
//! [lo hi])`: a maximum-length shift-register sequence clocked every `P = round(1/B)` samples
//! (each level is held `P` samples), the register being the shortest whose full period
//! `(2^n − 1)·P` covers the `N` samples asked for, so the delivered signal is the first `N`
//! values of one period and never repeats itself.
//!
//! MATLAB always starts the register from the same state; here the initial state comes from a
//! seeded ChaCha8 stream (never all-zero, which would lock the register), so different seeds
//! give different, reproducible sequences.

use super::error::SignalError;
use super::seed::seeded_rng;
use super::signals::Signals;
use rand::Rng;

/// Feedback taps of maximal-length Fibonacci registers of order 2..=32 (1-based positions, the
/// primitive-polynomial table of Xilinx XAPP052). Index `n − 2` is order `n`.
const TAPS: [&[u32]; 31] = [
    &[2, 1],
    &[3, 2],
    &[4, 3],
    &[5, 3],
    &[6, 5],
    &[7, 6],
    &[8, 6, 5, 4],
    &[9, 5],
    &[10, 7],
    &[11, 9],
    &[12, 6, 4, 1],
    &[13, 4, 3, 1],
    &[14, 5, 3, 1],
    &[15, 14],
    &[16, 15, 13, 4],
    &[17, 14],
    &[18, 11],
    &[19, 6, 2, 1],
    &[20, 17],
    &[21, 19],
    &[22, 21],
    &[23, 18],
    &[24, 23, 22, 17],
    &[25, 22],
    &[26, 6, 2, 1],
    &[27, 5, 2, 1],
    &[28, 25],
    &[29, 27],
    &[30, 6, 4, 1],
    &[31, 28],
    &[32, 22, 2, 1],
];

const MIN_ORDER: u32 = 2;
const MAX_ORDER: u32 = 32;

/// A maximal-length linear feedback shift register of order `n`.
#[derive(Debug, Clone)]
struct ShiftRegister {
    state: u64,
    order: u32,
    tap_mask: u64,
}

impl ShiftRegister {
    /// `state` must be non-zero in its low `order` bits (callers draw it so).
    fn new(order: u32, state: u64) -> Self {
        let taps = TAPS[(order - MIN_ORDER) as usize];
        // Tap position t feeds from bit n − t so that tap n (always present) is the bit that
        // leaves the register: the recurrence then has full order n, which maximal length needs.
        let tap_mask = taps.iter().fold(0u64, |mask, &t| mask | 1 << (order - t));
        Self { state, order, tap_mask }
    }

    fn mask(order: u32) -> u64 {
        (1u64 << order) - 1
    }

    /// The bit leaving the register this clock.
    fn clock(&mut self) -> bool {
        let out = self.state & 1 == 1;
        let feedback = u64::from((self.state & self.tap_mask).count_ones() & 1);
        self.state = (self.state >> 1) | (feedback << (self.order - 1));
        out
    }
}

/// Samples each level is held: `round(1/B)`, at least one.
pub fn clock_period(band: f64) -> Result<usize, SignalError> {
    if !(band.is_finite() && band > 0.0 && band <= 1.0) {
        return Err(SignalError::Band(band));
    }
    // band ≤ 1 makes 1/band ≥ 1 and finite, so the cast cannot saturate below 1.
    Ok((1.0 / band).round() as usize)
}

/// Every level pair must be finite (`lo > hi` is allowed: it only inverts the sequence).
pub(crate) fn check_levels(levels: &[(f64, f64)]) -> Result<(), SignalError> {
    match levels.iter().position(|(lo, hi)| !(lo.is_finite() && hi.is_finite())) {
        Some(index) => Err(SignalError::Levels { channel: index + 1, lo: levels[index].0, hi: levels[index].1 }),
        None => Ok(()),
    }
}

/// The shortest register order whose full period of clocks covers `n_clocks`; orders above 32
/// are never needed in practice (2^32 − 1 clocks), and the sequence would repeat past that.
fn register_order(n_clocks: usize) -> u32 {
    (MIN_ORDER..=MAX_ORDER).find(|&n| ShiftRegister::mask(n) as u128 >= n_clocks as u128).unwrap_or(MAX_ORDER)
}

/// One PRBS channel of `n_samples` samples, levels `lo`/`hi`, each held `round(1/band)` samples.
///
/// ```
/// let r = mpmscope::signal::prbs(2000, 0.004, (-3.0, 3.0), 1).unwrap();
/// assert_eq!(r.len(), 2000);
/// assert!(r[..250].iter().all(|&v| v == r[0])); // one level per 250 samples
/// ```
pub fn prbs(n_samples: usize, band: f64, levels: (f64, f64), seed: u64) -> Result<Vec<f64>, SignalError> {
    let channels = prbs_channels(n_samples, band, &[levels], seed)?;
    Ok(channels.into_channels().into_iter().next().unwrap_or_default())
}

/// One PRBS per entry of `levels`, sharing the clock period, each from its own register start.
///
/// The starts are drawn without replacement from one seeded stream while the register has
/// enough distinct states, so no two channels are the same sequence (they would make the
/// setpoints, and everything identified from them, collinear).
pub fn prbs_channels(n_samples: usize, band: f64, levels: &[(f64, f64)], seed: u64) -> Result<Signals, SignalError> {
    let period = clock_period(band)?;
    check_levels(levels)?;
    let n_clocks = n_samples.div_ceil(period);
    let order = register_order(n_clocks);
    let mask = ShiftRegister::mask(order);
    let mut rng = seeded_rng(seed);
    let mut starts: Vec<u64> = Vec::with_capacity(levels.len());
    for _ in levels {
        let distinct_left = (starts.len() as u64) < mask;
        let start = loop {
            let candidate = rng.random::<u64>() & mask;
            if candidate != 0 && !(distinct_left && starts.contains(&candidate)) {
                break candidate;
            }
        };
        starts.push(start);
    }
    let channels = levels
        .iter()
        .zip(&starts)
        .map(|(&(lo, hi), &start)| {
            let mut register = ShiftRegister::new(order, start);
            let mut out = Vec::with_capacity(n_samples);
            while out.len() < n_samples {
                let level = if register.clock() { hi } else { lo };
                let held = period.min(n_samples - out.len());
                out.extend(std::iter::repeat_n(level, held));
            }
            out
        })
        .collect();
    // Every channel was built with exactly n_samples samples.
    Ok(Signals::from_channels(channels).expect("all PRBS channels have n_samples samples"))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn period_of(order: u32) -> u64 {
        let mut register = ShiftRegister::new(order, 1);
        let start = register.state;
        let mut steps = 0u64;
        loop {
            register.clock();
            steps += 1;
            if register.state == start {
                return steps;
            }
        }
    }

    #[test]
    fn every_register_up_to_order_twenty_has_maximal_period() {
        for order in MIN_ORDER..=20 {
            assert_eq!(period_of(order), (1u64 << order) - 1, "order {order}");
        }
    }

    #[test]
    fn a_full_period_has_one_more_one_than_zeros() {
        let order = 7;
        let n = (1usize << order) - 1;
        let bits = prbs(n, 1.0, (0.0, 1.0), 5).unwrap();
        let ones = bits.iter().filter(|&&b| b == 1.0).count();
        assert_eq!(ones, n.div_ceil(2));
    }

    #[test]
    fn paper_band_holds_each_level_two_hundred_fifty_samples() {
        let r = prbs(2000, 0.004, (-3.0, 3.0), 1).unwrap();
        for block in r.chunks(250) {
            assert!(block.iter().all(|&v| v == block[0]));
            assert!(block[0] == 3.0 || block[0] == -3.0);
        }
        // A maximal-length window of eight clocks is never constant.
        assert!(r.contains(&3.0) && r.contains(&-3.0));
    }

    #[test]
    fn clock_period_rounds_the_reciprocal_band() {
        assert_eq!(clock_period(0.004).unwrap(), 250);
        assert_eq!(clock_period(0.3).unwrap(), 3);
        assert_eq!(clock_period(1.0).unwrap(), 1);
        assert_eq!(clock_period(0.0), Err(SignalError::Band(0.0)));
        assert_eq!(clock_period(1.5).unwrap_err().field(), "band");
        assert!(clock_period(f64::NAN).is_err());
    }

    #[test]
    fn register_order_is_the_shortest_covering_the_clocks() {
        assert_eq!(register_order(8), 4);
        assert_eq!(register_order(15), 4);
        assert_eq!(register_order(16), 5);
        assert_eq!(register_order(1), MIN_ORDER);
    }

    #[test]
    fn same_seed_repeats_and_other_seeds_differ() {
        let a = prbs(5000, 0.05, (-1.0, 1.0), 11).unwrap();
        assert_eq!(a, prbs(5000, 0.05, (-1.0, 1.0), 11).unwrap());
        let differing = (12..20).filter(|&s| prbs(5000, 0.05, (-1.0, 1.0), s).unwrap() != a).count();
        assert_eq!(differing, 8);
    }

    #[test]
    fn channels_of_one_call_are_distinct_sequences() {
        for seed in 0..50 {
            let s = prbs_channels(2000, 0.004, &[(-1.0, 1.0), (-1.0, 1.0)], seed).unwrap();
            assert_ne!(s.channel(0), s.channel(1), "seed {seed}");
        }
    }

    #[test]
    fn non_finite_levels_are_rejected_with_their_channel() {
        let err = prbs_channels(10, 0.5, &[(0.0, 1.0), (f64::INFINITY, 1.0)], 0).unwrap_err();
        assert_eq!(err, SignalError::Levels { channel: 2, lo: f64::INFINITY, hi: 1.0 });
        assert_eq!(err.field(), "levels");
    }

    #[test]
    fn zero_samples_give_an_empty_channel() {
        assert!(prbs(0, 0.1, (0.0, 1.0), 3).unwrap().is_empty());
    }
}
