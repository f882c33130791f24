//! The dot product every room uses.

/// The independent partial sums of [`dot`]. The Gram round-off model (`ident::gram`) counts on
/// them.
pub(crate) const DOT_LANES: usize = 16;

/// Dot product with sixteen independent partial sums: a single running sum (which the
/// compiler may not reorder) is a chain of dependent additions, and even four leave the loop
/// waiting on the adder; sixteen keep it busy, and vectorise to whole registers with or without
/// AVX2. Somewhat more accurate on long series too. Always inlined, so that inside a
/// `with_avx2!` kernel it is compiled for AVX2 as well; where a caller is not such a kernel,
/// wrap it in one.
#[inline(always)]
pub(crate) fn dot(a: &[f64], b: &[f64]) -> f64 {
    const WIDE: usize = DOT_LANES;
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    if n < WIDE {
        // The short rows of a small factor: the same sum as below (the lanes would add zeros),
        // without zeroing and folding them.
        return 0.0 + a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
    }
    let mut acc = [0.0f64; WIDE];
    let (wa, wb) = (a.chunks_exact(WIDE), b.chunks_exact(WIDE));
    let tail: f64 = wa.remainder().iter().zip(wb.remainder()).map(|(x, y)| x * y).sum();
    for (x, y) in wa.zip(wb) {
        for i in 0..WIDE {
            acc[i] += x[i] * y[i];
        }
    }
    let mut half = WIDE;
    while half > 1 {
        half /= 2;
        for i in 0..half {
            acc[i] += acc[i + half];
        }
    }
    acc[0] + tail
}

with_avx2! {
    /// [`dot`] for a caller that is not itself a `with_avx2!` kernel: compiled for AVX2 as well
    /// and chosen at run time. AVX2 pays here because the products are bound by the number of
    /// instructions, which 256-bit lanes halve.
    pub(crate) fn dispatched_dot(a: &[f64], b: &[f64]) -> f64 => dot
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_dot_chosen_at_run_time_equals_the_portable_one_bit_for_bit() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        for n in [5, 3 * DOT_LANES + 7, 1037] {
            let (a, b): (Vec<f64>, Vec<f64>) = (0..n).map(|_| (rng.random::<f64>() - 0.5, rng.random::<f64>())).unzip();
            assert_eq!(dispatched_dot(&a, &b).to_bits(), dot(&a, &b).to_bits(), "n = {n}");
        }
    }

    #[test]
    fn dot_sums_every_product_whatever_the_remainder_of_the_lanes() {
        for n in [0, 1, DOT_LANES - 1, DOT_LANES, 3 * DOT_LANES + 5] {
            let a: Vec<f64> = (0..n).map(|k| k as f64 + 1.0).collect();
            let b: Vec<f64> = (0..n).map(|k| if k % 2 == 0 { 1.0 } else { -0.5 }).collect();
            let want: f64 = a.iter().zip(&b).map(|(x, y)| x * y).sum();
            assert_eq!(dot(&a, &b), want, "n = {n}");
        }
    }

    #[test]
    fn dot_reads_the_common_length_of_its_arguments() {
        assert_eq!(dot(&[1.0, 2.0, 3.0], &[4.0, 5.0]), 14.0);
    }
}
