//! Sample cross-correlation with MATLAB `crosscorr` normalisation and the paper's ±3/√N limits.

use crate::ident::lagged_dots;
use thiserror::Error;

/// The cross-correlation of `x` and `y` at lags `−max_lag..=max_lag`.
///
/// `values[i]` is `r(lags[i]) = c_xy(k) / (s_x s_y)` with
/// `c_xy(k) = 1/N Σ_t (x_t − x̄)(y_{t+k} − ȳ)` and population standard deviations: a positive
/// lag means `y` lags `x` (a change in `x` shows in `y` k samples later).
#[derive(Debug, Clone, PartialEq)]
pub struct CrossCorrelation {
    /// `−max_lag..=max_lag`.
    pub lags: Vec<i32>,
    /// The correlation at each lag.
    pub values: Vec<f64>,
    /// `3/√N`: the paper's ±3σ band for uncorrelated white series.
    pub limit: f64,
}

impl CrossCorrelation {
    /// The lag and value of the largest `|r|` (the first such lag on ties).
    pub fn peak(&self) -> (i32, f64) {
        self.lags.iter().zip(&self.values).fold(
            (0, 0.0),
            |best, (&lag, &r)| {
                if r.abs() > best.1.abs() { (lag, r) } else { best }
            },
        )
    }

    /// Whether any lag leaves the ±`limit` band.
    pub fn exceeds_limit(&self) -> bool {
        self.values.iter().any(|r| r.abs() > self.limit)
    }
}

/// What is wrong with the series or the lag range handed to [`crosscorr`].
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum CrossCorrError {
    /// A series has no samples.
    #[error("{field} has no samples")]
    Empty {
        /// `x` or `y`.
        field: &'static str,
    },
    /// The series differ in length.
    #[error("y has {found} samples, expected {expected} like x")]
    Length {
        /// The length of `x`.
        expected: usize,
        /// The length of `y`.
        found: usize,
    },
    /// A sample is NaN or infinite.
    #[error("{field}[{index}] must be finite, got {value}")]
    NotFinite {
        /// `x` or `y`.
        field: &'static str,
        /// The first sample at fault.
        index: usize,
        /// Its value.
        value: f64,
    },
    /// Lags as long as the series or longer.
    #[error("max_lag must be below the {n_samples} samples, got {max_lag}")]
    MaxLag {
        /// The largest lag asked for.
        max_lag: usize,
        /// The series' length.
        n_samples: usize,
    },
    /// A series does not vary.
    #[error("{field} is constant, so its correlation with anything is undefined")]
    Constant {
        /// `x` or `y`.
        field: &'static str,
    },
}

impl CrossCorrError {
    /// The name of the argument at fault, for error bodies.
    pub fn field(&self) -> &'static str {
        match self {
            CrossCorrError::Empty { field }
            | CrossCorrError::NotFinite { field, .. }
            | CrossCorrError::Constant { field } => field,
            CrossCorrError::Length { .. } => "y",
            CrossCorrError::MaxLag { .. } => "max_lag",
        }
    }
}

/// MATLAB `crosscorr(x, y, NumLags = max_lag)`: direct sums, `O(N · max_lag)`.
pub fn crosscorr(x: &[f64], y: &[f64], max_lag: usize) -> Result<CrossCorrelation, CrossCorrError> {
    let n = x.len();
    if n == 0 {
        return Err(CrossCorrError::Empty { field: "x" });
    }
    if y.len() != n {
        return Err(CrossCorrError::Length { expected: n, found: y.len() });
    }
    for (field, series) in [("x", x), ("y", y)] {
        if let Some(index) = series.iter().position(|v| !v.is_finite()) {
            return Err(CrossCorrError::NotFinite { field, index, value: series[index] });
        }
    }
    // Lags are reported as i32: a lag that does not fit is also far beyond any series here.
    if max_lag >= n || i32::try_from(max_lag).is_err() {
        return Err(CrossCorrError::MaxLag { max_lag, n_samples: n });
    }
    let xc = centred(x);
    let yc = centred(y);
    let sx = (xc.iter().map(|v| v * v).sum::<f64>() / n as f64).sqrt();
    let sy = (yc.iter().map(|v| v * v).sum::<f64>() / n as f64).sqrt();
    for (field, s) in [("x", sx), ("y", sy)] {
        if s == 0.0 {
            return Err(CrossCorrError::Constant { field });
        }
    }
    let scale = 1.0 / (n as f64 * sx * sy);
    let max = max_lag as i32;
    let lags: Vec<i32> = (-max..=max).collect();
    // Σ_t behind_t · ahead_{t+k} for every lag: with m = t + k, Σ_{m ≥ k} ahead_m · behind_{m−k},
    // summed for all lags at once over the rows every lag has (m ≥ max_lag), then each lag's
    // few earlier rows.
    let max_lag = max as usize;
    let one_side = |ahead: &[f64], behind: &[f64]| -> Vec<f64> {
        let mut sums = lagged_dots(ahead, 0, behind, 0..max_lag + 1, max_lag..n);
        for (k, sum) in sums.iter_mut().enumerate() {
            *sum += (k..max_lag).map(|m| ahead[m] * behind[m - k]).sum::<f64>();
        }
        sums
    };
    // Positive lags: y lags x; negative ones: x lags y (lag 0 is in both, taken once).
    let (positive, negative) = (one_side(&yc, &xc), one_side(&xc, &yc));
    let sums: Vec<f64> = negative.into_iter().skip(1).rev().chain(positive).collect();
    let values = sums.into_iter().map(|s| s * scale).collect();
    Ok(CrossCorrelation { lags, values, limit: 3.0 / (n as f64).sqrt() })
}

fn centred(v: &[f64]) -> Vec<f64> {
    let mean = v.iter().sum::<f64>() / v.len() as f64;
    v.iter().map(|x| x - mean).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Deserialize;

    #[derive(Deserialize)]
    struct Fixture {
        x: Vec<f64>,
        y: Vec<f64>,
        lags: Vec<i32>,
        r: Vec<f64>,
        limit_3sigma: f64,
    }

    fn fixture() -> Fixture {
        let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/crosscorr.json"))
            .expect("the fixture ships with the crate");
        serde_json::from_str(&text).expect("the fixture is valid JSON of this shape")
    }

    #[test]
    fn crosscorr_matches_the_matlab_convention_of_the_fixture() {
        let f = fixture();
        let max_lag = f.lags.iter().map(|l| l.unsigned_abs() as usize).max().expect("the fixture has lags");
        let cc = crosscorr(&f.x, &f.y, max_lag).expect("valid series");
        assert_eq!(cc.lags, f.lags);
        for (lag, (got, want)) in cc.lags.iter().zip(cc.values.iter().zip(&f.r)) {
            assert!((got - want).abs() < 1e-12, "lag {lag}: {got} vs {want}");
        }
        assert!((cc.limit - f.limit_3sigma).abs() < 1e-15);
    }

    #[test]
    fn a_delayed_copy_peaks_at_a_positive_lag() {
        let x: Vec<f64> = (0..200).map(|k| ((k * 7919 % 101) as f64 - 50.0) / 50.0).collect();
        let y: Vec<f64> = (0..200).map(|k| if k >= 3 { 2.0 * x[k - 3] } else { 0.0 }).collect();
        let cc = crosscorr(&x, &y, 10).expect("valid series");
        let (lag, value) = cc.peak();
        assert_eq!(lag, 3);
        assert!(value > 0.9 && cc.exceeds_limit(), "{value}");
    }

    #[test]
    fn crosscorr_names_what_is_wrong_with_its_arguments() {
        let x = [1.0, 2.0, 3.0];
        assert_eq!(crosscorr(&[], &[], 0).unwrap_err().field(), "x");
        assert_eq!(crosscorr(&x, &[1.0, 2.0], 1).unwrap_err().field(), "y");
        assert_eq!(crosscorr(&x, &[1.0, f64::NAN, 0.0], 1).unwrap_err().field(), "y");
        assert_eq!(crosscorr(&x, &[3.0, 1.0, 2.0], 3).unwrap_err().field(), "max_lag");
        assert_eq!(crosscorr(&x, &[2.0; 3], 1).unwrap_err(), CrossCorrError::Constant { field: "y" });
    }

    #[test]
    fn correlation_is_bounded_and_one_with_itself_at_lag_zero() {
        let x: Vec<f64> = (0..50).map(|k| (k as f64 * 0.3).sin() + 0.1 * k as f64).collect();
        let cc = crosscorr(&x, &x, 20).expect("valid series");
        assert!((cc.values[20] - 1.0).abs() < 1e-14);
        assert!(cc.values.iter().all(|r| r.abs() <= 1.0 + 1e-12));
        // Autocorrelation is symmetric in the lag.
        for k in 0..20 {
            assert!((cc.values[k] - cc.values[40 - k]).abs() < 1e-14);
        }
    }

    proptest::proptest! {
        /// The tiled sums equal the definition's direct sums for any length and number of lags
        /// (whole tiles, left-over lags, more than one block of rows).
        #[test]
        fn crosscorr_equals_the_direct_sums_of_its_definition(
            n in 30usize..3000,
            lag_share in 0.0f64..1.0,
            seed in 0u64..1000,
        ) {
            let max_lag = ((lag_share * 45.0) as usize).min(n - 1);
            let value = |k: usize, salt: u64| (((k as u64 * 2654435761 + seed * 97 + salt) % 1000) as f64 - 500.0) / 250.0;
            let x: Vec<f64> = (0..n).map(|k| value(k, 1)).collect();
            let y: Vec<f64> = (0..n).map(|k| 0.5 * value(k, 7) + if k >= 2 { x[k - 2] } else { 0.0 }).collect();
            let cc = crosscorr(&x, &y, max_lag).expect("valid series");
            let centred = |v: &[f64]| -> Vec<f64> {
                let mean = v.iter().sum::<f64>() / n as f64;
                v.iter().map(|a| a - mean).collect()
            };
            let (xc, yc) = (centred(&x), centred(&y));
            let spread = |v: &[f64]| (v.iter().map(|a| a * a).sum::<f64>() / n as f64).sqrt();
            let scale = n as f64 * spread(&xc) * spread(&yc);
            for (&lag, got) in cc.lags.iter().zip(&cc.values) {
                let k = lag.unsigned_abs() as usize;
                let direct: f64 = if lag >= 0 {
                    (0..n - k).map(|t| xc[t] * yc[t + k]).sum()
                } else {
                    (0..n - k).map(|t| yc[t] * xc[t + k]).sum()
                };
                proptest::prop_assert!((got - direct / scale).abs() < 1e-12, "lag {}: {} vs {}", lag, got, direct / scale);
            }
        }
    }
}
