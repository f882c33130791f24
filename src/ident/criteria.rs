//! How well a model explains data: the paper's Percentage Prediction Error (Eq. 19) on held-out
//! samples, and AIC, BIC and FPE from the identification residuals.

use super::error::IdentError;

/// Which prediction a PPE is computed from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Prediction {
    /// `ŷ(k)` from measured past outputs and inputs (the predictor the fit minimises).
    OneStep,
    /// `ŷ(k)` from the inputs alone, filtered through B/A from zero initial conditions at k = 0.
    Simulation,
}

/// Percentage Prediction Error, the paper's Eq. 19: `100 · Σ (y − ŷ)² / Σ (y − ȳ)²` with `ȳ`
/// the mean of `y` over the same samples. 0 is perfect, 100 is no better than the mean.
pub fn ppe(y: &[f64], y_hat: &[f64]) -> Result<f64, IdentError> {
    if y.is_empty() {
        return Err(IdentError::Empty { field: "y" });
    }
    if y_hat.len() != y.len() {
        return Err(IdentError::PredictionLength { field: "y_hat", expected: y.len(), found: y_hat.len() });
    }
    let mean = y.iter().sum::<f64>() / y.len() as f64;
    let spread: f64 = y.iter().map(|v| (v - mean) * (v - mean)).sum();
    if spread.is_nan() || spread <= 0.0 {
        return Err(IdentError::ConstantOutput { field: "y" });
    }
    let error: f64 = y.iter().zip(y_hat).map(|(a, b)| (a - b) * (a - b)).sum();
    Ok(100.0 * error / spread)
}

/// Information criteria of a fit with loss `V = RSS / N` over `N` equations and `d` parameters,
/// in MATLAB's conventions (Gaussian log-likelihood, so that fits over slightly different
/// numbers of equations stay comparable). Lower is better for all three.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InformationCriteria {
    /// `N ln V + 2d + N (ln 2π + 1)`.
    pub aic: f64,
    /// `N ln V + d ln N + N (ln 2π + 1)`.
    pub bic: f64,
    /// Akaike's final prediction error `V (1 + d/N) / (1 − d/N)`.
    pub fpe: f64,
}

impl InformationCriteria {
    /// A perfect fit (`V = 0`) gives `−∞` for AIC and BIC and 0 for FPE; `n_rows > n_params`
    /// is checked by every caller.
    pub(crate) fn new(rss: f64, n_rows: usize, n_params: usize) -> Self {
        let n = n_rows as f64;
        let d = n_params as f64;
        let v = rss / n;
        let log_likelihood_term = n * v.ln() + n * ((2.0 * std::f64::consts::PI).ln() + 1.0);
        Self { aic: log_likelihood_term + 2.0 * d, bic: log_likelihood_term + d * n.ln(), fpe: v * (n + d) / (n - d) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ppe_is_zero_for_a_perfect_prediction_and_one_hundred_for_the_mean() {
        let y = [1.0, 2.0, 4.0, 7.0];
        assert_eq!(ppe(&y, &y).expect("valid"), 0.0);
        let mean = [3.5; 4];
        assert!((ppe(&y, &mean).expect("valid") - 100.0).abs() < 1e-12);
    }

    #[test]
    fn ppe_refuses_a_constant_output_and_mismatched_lengths() {
        assert!(matches!(ppe(&[2.0; 3], &[1.0; 3]), Err(IdentError::ConstantOutput { .. })));
        assert!(matches!(ppe(&[1.0, 2.0], &[1.0]), Err(IdentError::PredictionLength { .. })));
        assert!(matches!(ppe(&[], &[]), Err(IdentError::Empty { .. })));
    }

    #[test]
    fn criteria_penalise_parameters_at_equal_loss() {
        let small = InformationCriteria::new(1.0, 100, 2);
        let large = InformationCriteria::new(1.0, 100, 10);
        assert!(large.aic > small.aic && large.bic > small.bic && large.fpe > small.fpe);
        // BIC charges ln N > 2 per parameter when N > e².
        assert!(large.bic - small.bic > large.aic - small.aic);
        assert!((small.fpe - 0.01 * 102.0 / 98.0).abs() < 1e-15);
    }
}
