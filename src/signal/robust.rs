//! Robust statistics of a sequence of errors: their scale, whether they are heavy-tailed, and
//! where Huber's M-estimate clips them.
//!
//! Why: an unmeasured load that steps now and then leaves a few innovations tens or thousands
//! of noise deviations large. Least squares weighs them by their square however few they
//! are, so an estimate built for Gaussian errors is set by a handful of samples and describes
//! neither the load nor the noise.

use super::signals::{finite_values, median_in_place};

/// Errors beyond this many robust standard deviations are clipped (Huber's ψ).
pub const HUBER_CLIP: f64 = 2.0;

/// How far, in units of `√(8/N)`, the errors' variance may exceed the square of their robust
/// scale before they count as heavy-tailed.
const HEAVY_TAIL_MARGIN: f64 = 1.5;

/// `1.4826 · median |e − median e|`: the standard deviation of Gaussian errors, which a few
/// large ones do not move.
pub fn robust_scale(errors: &[f64]) -> f64 {
    // One working copy serves both medians: a long record's errors are a column as long as
    // the record, and the deviations' median needs them only as a multiset.
    let mut finite = finite_values(errors);
    let centre = median_in_place(&mut finite).unwrap_or(0.0);
    finite.iter_mut().for_each(|e| *e = (*e - centre).abs());
    // A deviation can overflow where the error did not; the non-finite ones have no median.
    finite.retain(|d| d.is_finite());
    1.4826 * median_in_place(&mut finite).unwrap_or(0.0)
}

/// Whether the errors are heavy-tailed: their variance above the square of their robust
/// scale. For Gaussian errors the ratio is 1 with a standard deviation near `2/√N` (`√(8/N)`
/// bounds it), so the margin trips on about one Gaussian sequence in fifty; the few large
/// innovations of a load that steps lift it well above. The judgement leans to robustness: a
/// Gaussian sequence fitted by the M-estimate loses a few per cent of efficiency, a
/// heavy-tailed one fitted by least squares raises false alarms (a ratio of 1.11 at N = 2522
/// still flagged a clean G11 at p 4e-5).
pub fn heavy_tailed(errors: &[f64]) -> bool {
    let n = errors.len() as f64;
    let scale = robust_scale(errors);
    if !(scale > 0.0 && n > 0.0) {
        return false;
    }
    let mean = errors.iter().sum::<f64>() / n;
    let variance = errors.iter().map(|e| (e - mean).powi(2)).sum::<f64>() / n;
    variance / (scale * scale) > 1.0 + HEAVY_TAIL_MARGIN * (8.0 / n).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gaussian(n: usize, seed: u64) -> Vec<f64> {
        crate::signal::white_noise(n, 1.0, seed).expect("a unit standard deviation is valid")
    }

    #[test]
    fn gaussian_errors_of_any_length_are_not_heavy_tailed() {
        for (n, seed) in [(500, 1), (2000, 2), (8000, 3), (50_000, 4)] {
            assert!(!heavy_tailed(&gaussian(n, seed)), "N {n}");
        }
    }

    #[test]
    fn a_few_large_innovations_make_errors_heavy_tailed_though_they_are_few() {
        // Four transients of five samples, 30 sigma: 0.5 % of the samples, most of the energy.
        let mut e = gaussian(4000, 5);
        for at in [400, 1300, 2200, 3500] {
            e[at..at + 5].iter_mut().for_each(|x| *x += 30.0);
        }
        assert!(heavy_tailed(&e));
        let scale = robust_scale(&e);
        assert!((scale - 1.0).abs() < 0.1, "the scale stays the noise's: {scale}");
    }
}
