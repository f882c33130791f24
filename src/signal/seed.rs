//! Seeded randomness: every random signal in the crate comes from a ChaCha8 stream whose seed is
//! derived from the caller's seed and a stream label, so the same seed always gives the same
//! bits and different labels give statistically independent streams.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// A seed for the stream labelled `stream` under the user's `seed`.
///
/// SplitMix64 finalisation of both halves: neighbouring seeds and labels (0, 1, 2, …) map to
/// unrelated 64-bit values, so channel 1 under seed 1 is not channel 0 under seed 2.
pub fn derive_seed(seed: u64, stream: u64) -> u64 {
    splitmix64(seed ^ splitmix64(stream.wrapping_add(0x6A09_E667_F3BC_C909)))
}

/// The random number generator of `seed` (use [`derive_seed`] for sub-streams).
pub fn seeded_rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

fn splitmix64(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn derived_seeds_differ_across_streams_and_seeds_and_repeat_for_equal_inputs() {
        let mut seen = std::collections::HashSet::new();
        for seed in 0..20 {
            for stream in 0..20 {
                assert!(seen.insert(derive_seed(seed, stream)), "collision at seed {seed}, stream {stream}");
            }
        }
        assert_eq!(derive_seed(7, 3), derive_seed(7, 3));
    }
}
