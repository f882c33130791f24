//! `fit_arx`: orders and data in, a fitted ARX (or FIR) model out, with its prediction,
//! simulation, stability and parameter covariance.

use super::criteria::{InformationCriteria, Prediction, ppe};
use super::error::{IdentError, check_rows};
use super::lsq;
use super::orders::{ArxOrders, Column, canonical_columns, check_data, check_inputs_finite, series};
use super::predict;
use super::solution::{Factor, FitStatus, LsSolution};
use crate::signal::Signals;
use nalgebra::{Complex, DMatrix};
use std::ops::Range;

/// An ARX model estimated by least squares.
///
/// `theta` is `[a_1 … a_na, b_1 (nb_1 values from delay nk_1), b_2 …]`, MATLAB's order; `a` is
/// monic (`a[0] = 1`) and each `b[j]` starts with `nk[j]` zeros, so `b[j][l]` multiplies
/// `u_j(k − l)`.
#[derive(Debug, Clone, PartialEq)]
pub struct FittedArx {
    orders: ArxOrders,
    a: Vec<f64>,
    b: Vec<Vec<f64>>,
    theta: Vec<f64>,
    /// What `(ΦᵀΦ)⁻¹` is computed from, on demand (the covariance is `σ²` times it), in the
    /// order of the solve's columns; `to_canonical[c]` is column `c`'s place in `theta`.
    factor: Factor,
    to_canonical: Vec<usize>,
    rss: f64,
    rows: Range<usize>,
    status: FitStatus,
    condition: f64,
}

/// Fits `y` on the inputs `u` with the given orders, using the equations of the samples `k` in
/// `rows` with `k ≥ n0 = orders.first_row()` (no padding: regressors may reach back before
/// `rows.start` into the data, never before sample 0).
///
/// Solved by Householder QR in blocks of rows (memory independent of the number of samples), with a truncated SVD
/// when the regressors are rank deficient; the outcome is in [`FittedArx::status`].
pub fn fit_arx(y: &[f64], u: &Signals, orders: &ArxOrders, rows: Range<usize>) -> Result<FittedArx, IdentError> {
    check_data(y, u)?;
    orders.check(u.n_channels())?;
    check_rows("rows", &rows, y.len())?;
    let equations = equation_rows(orders, "rows", &rows)?;
    let columns = canonical_columns(orders);
    let series = series(y, u);
    let solution = lsq::solve_qr(&columns, &series, equations.clone());
    Ok(FittedArx::from_solution(orders.clone(), &columns, &solution, &series, u, equations))
}

/// The equations a fit of `orders` uses in `rows`, or the error saying how many samples it needs.
pub(crate) fn equation_rows(
    orders: &ArxOrders,
    field: &'static str,
    rows: &Range<usize>,
) -> Result<Range<usize>, IdentError> {
    let first_row = orders.first_row();
    let start = rows.start.max(first_row);
    let n_params = orders.n_params();
    let needed = start - rows.start + n_params + 1;
    if rows.len() < needed {
        return Err(IdentError::TooFewSamples {
            field,
            orders: orders.to_string(),
            start: rows.start,
            end: rows.end,
            first_row,
            n_params,
            needed,
            available: rows.len(),
        });
    }
    Ok(start..rows.end)
}

impl FittedArx {
    /// Assembles a model from a solve whose parameters follow `columns`, computing the
    /// residuals over `equations` exactly (not from the Gram matrix, which loses digits when
    /// the fit is good).
    pub(crate) fn from_solution(
        orders: ArxOrders,
        columns: &[Column],
        solution: &LsSolution,
        series: &[&[f64]],
        u: &Signals,
        equations: Range<usize>,
    ) -> Self {
        let to_canonical: Vec<usize> = columns.iter().map(|c| orders.canonical_index(c.signal, c.lag)).collect();
        let mut theta = vec![0.0; columns.len()];
        for (c, &i) in to_canonical.iter().enumerate() {
            theta[i] = solution.theta[c];
        }
        let (a, b) = polynomials(&orders, &theta);
        let rss = predict::one_step_sse(&a, &b, series[0], u, equations.clone());
        Self {
            orders,
            a,
            b,
            theta,
            factor: solution.factor.clone(),
            to_canonical,
            rss,
            rows: equations,
            status: solution.status,
            condition: solution.condition,
        }
    }

    /// `(ΦᵀΦ)⁻¹` in `theta` order (a pseudo-inverse when rank deficient).
    fn inverse_gram(&self) -> DMatrix<f64> {
        let p = self.n_params();
        let by_column = self.factor.inverse_gram(p);
        let mut out = DMatrix::zeros(p, p);
        for (c, &i) in self.to_canonical.iter().enumerate() {
            for (d, &j) in self.to_canonical.iter().enumerate() {
                out[(i, j)] = by_column[(c, d)];
            }
        }
        out
    }

    /// The orders fitted.
    pub fn orders(&self) -> &ArxOrders {
        &self.orders
    }

    /// `[1, a_1, …, a_na]`.
    pub fn a(&self) -> &[f64] {
        &self.a
    }

    /// Per input `[0 (nk times), b_nk, …]`: `b[j][l]` multiplies `u_j(k − l)`.
    pub fn b(&self) -> &[Vec<f64>] {
        &self.b
    }

    /// `[a_1 … a_na, b_1 …, b_2 …]` without the leading 1 and zeros.
    pub fn theta(&self) -> &[f64] {
        &self.theta
    }

    /// The parameters estimated, `theta`'s length.
    pub fn n_params(&self) -> usize {
        self.theta.len()
    }

    /// Number of equations (samples) the fit used.
    pub fn n_rows(&self) -> usize {
        self.rows.len()
    }

    /// The samples whose equations the fit used: `max(rows.start, n0)..rows.end`.
    pub fn rows(&self) -> Range<usize> {
        self.rows.clone()
    }

    /// Residual sum of squares over the identification equations.
    pub fn rss(&self) -> f64 {
        self.rss
    }

    /// Loss `V = RSS / N`, MATLAB's `sys.Report.Fit.MSE`.
    pub fn loss(&self) -> f64 {
        self.rss / self.n_rows() as f64
    }

    /// Residual variance `σ² = RSS / (N − d)`, unbiased for a full-rank fit (`d` counts every
    /// parameter, also when [`FitStatus::RankDeficient`]).
    pub fn sigma2(&self) -> f64 {
        self.rss / (self.n_rows() - self.n_params()) as f64
    }

    /// Parameter covariance `σ² (ΦᵀΦ)⁻¹` in `theta` order (a pseudo-inverse when
    /// [`FitStatus::RankDeficient`]).
    pub fn covariance(&self) -> DMatrix<f64> {
        self.inverse_gram() * self.sigma2()
    }

    /// Standard errors of `theta`, the square roots of the covariance diagonal.
    pub fn standard_errors(&self) -> Vec<f64> {
        let s2 = self.sigma2();
        self.inverse_gram().diagonal().iter().map(|v| (s2 * v).max(0.0).sqrt()).collect()
    }

    /// How the least-squares solve went.
    pub fn status(&self) -> FitStatus {
        self.status
    }

    /// Condition estimate of the column-equilibrated regressors: 1 is ideal, infinite when they
    /// are exactly collinear.
    pub fn condition(&self) -> f64 {
        self.condition
    }

    /// AIC, BIC and FPE from the identification residuals.
    pub fn criteria(&self) -> InformationCriteria {
        InformationCriteria::new(self.rss, self.n_rows(), self.n_params())
    }

    /// One-step-ahead prediction of every sample from measured past `y` and `u` (samples before
    /// 0 count as zero).
    pub fn predict_one_step(&self, y: &[f64], u: &Signals) -> Result<Vec<f64>, IdentError> {
        self.check_inputs(u)?;
        check_data(y, u)?;
        let bu = predict::input_response(&self.b, u, y.len());
        Ok(predict::one_step(&self.a, &bu, y, 0..y.len()))
    }

    /// The response to `u` alone, B/A filtering from zero initial conditions at k = 0.
    pub fn simulate(&self, u: &Signals) -> Result<Vec<f64>, IdentError> {
        self.check_inputs(u)?;
        check_inputs_finite(u)?;
        let bu = predict::input_response(&self.b, u, u.n_samples());
        Ok(predict::simulate(&self.a, bu))
    }

    /// The prediction of kind `prediction` for every sample.
    pub fn predict(&self, y: &[f64], u: &Signals, prediction: Prediction) -> Result<Vec<f64>, IdentError> {
        match prediction {
            Prediction::OneStep => self.predict_one_step(y, u),
            Prediction::Simulation => {
                check_data(y, u)?;
                self.simulate(u)
            }
        }
    }

    /// `y − ŷ` with the one-step prediction: the part of `y` the model does not explain.
    pub fn residuals(&self, y: &[f64], u: &Signals) -> Result<Vec<f64>, IdentError> {
        let y_hat = self.predict_one_step(y, u)?;
        Ok(y.iter().zip(&y_hat).map(|(a, b)| a - b).collect())
    }

    /// The paper's PPE (Eq. 19) of `prediction` over the samples `rows` (simulation still starts
    /// from zero initial conditions at k = 0).
    pub fn ppe(&self, y: &[f64], u: &Signals, rows: Range<usize>, prediction: Prediction) -> Result<f64, IdentError> {
        check_data(y, u)?;
        check_rows("rows", &rows, y.len())?;
        let y_hat = self.predict(y, u, prediction)?;
        ppe(&y[rows.clone()], &y_hat[rows])
    }

    /// Whether every pole (root of A) lies strictly inside the unit circle. FIR models are.
    pub fn is_stable(&self) -> bool {
        is_monic_stable(&self.a)
    }

    /// The roots of A, eigenvalues of its companion matrix (empty for FIR).
    pub fn poles(&self) -> Vec<Complex<f64>> {
        poles(&self.a)
    }

    fn check_inputs(&self, u: &Signals) -> Result<(), IdentError> {
        if u.n_channels() != self.orders.n_inputs() {
            return Err(IdentError::Channels { field: "u", expected: self.orders.n_inputs(), found: u.n_channels() });
        }
        if u.n_samples() == 0 && u.n_channels() > 0 {
            return Err(IdentError::Empty { field: "u" });
        }
        Ok(())
    }
}

/// `(a, b)` polynomials from canonical `theta`.
pub(crate) fn polynomials(orders: &ArxOrders, theta: &[f64]) -> (Vec<f64>, Vec<Vec<f64>>) {
    let mut a = Vec::with_capacity(orders.na + 1);
    a.push(1.0);
    a.extend_from_slice(&theta[..orders.na]);
    let mut offset = orders.na;
    let b = orders
        .nb
        .iter()
        .zip(&orders.nk)
        .map(|(&nb, &nk)| {
            let mut bj = vec![0.0; nk + nb];
            bj[nk..].copy_from_slice(&theta[offset..offset + nb]);
            offset += nb;
            bj
        })
        .collect();
    (a, b)
}

/// Whether every root of the monic `A(z) = 1 + a_1 z⁻¹ + … + a_n z⁻ⁿ` lies strictly inside the
/// unit circle, by the Schur–Cohn step-down recursion: `n` reflection coefficients, all of
/// magnitude below one. Exact in `O(n²)`, no eigenvalue iteration.
pub fn is_monic_stable(a: &[f64]) -> bool {
    let mut c: Vec<f64> = a.iter().skip(1).copied().collect();
    while let Some(&k) = c.last() {
        if k.is_nan() || k.abs() >= 1.0 {
            return false;
        }
        let n = c.len();
        let denom = 1.0 - k * k;
        c = (1..n).map(|i| (c[i - 1] - k * c[n - i - 1]) / denom).collect();
    }
    true
}

/// Roots of the monic `A`, the eigenvalues of its companion matrix.
pub fn poles(a: &[f64]) -> Vec<Complex<f64>> {
    let n = a.len().saturating_sub(1);
    if n == 0 {
        return Vec::new();
    }
    if a.iter().any(|v| !v.is_finite()) {
        return vec![Complex::new(f64::NAN, f64::NAN); n];
    }
    let mut companion = DMatrix::zeros(n, n);
    for j in 0..n {
        companion[(0, j)] = -a[j + 1];
    }
    for i in 1..n {
        companion[(i, i - 1)] = 1.0;
    }
    companion.complex_eigenvalues().iter().copied().collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schur_cohn_agrees_with_the_pole_magnitudes() {
        let cases: [(&[f64], bool); 6] = [
            (&[1.0, -1.2, 0.5], true),
            (&[1.0, -2.5, 1.0], false),
            (&[1.0, -1.0], false),
            (&[1.0, 0.999], true),
            (&[1.0, 0.0, 0.0, 0.9], true),
            (&[1.0], true),
        ];
        for (a, stable) in cases {
            assert_eq!(is_monic_stable(a), stable, "{a:?}");
            let inside = poles(a).iter().all(|p| p.norm() < 1.0);
            assert_eq!(inside, stable, "{a:?}: {:?}", poles(a));
        }
    }

    fn ramp_data(n: usize) -> (Vec<f64>, Signals) {
        let u: Vec<f64> = (0..n).map(|k| ((k * 13 % 7) as f64) - 3.0).collect();
        let mut y = vec![0.0; n];
        for k in 1..n {
            y[k] = 0.6 * y[k - 1] + u[k - 1];
        }
        (y, Signals::from_channels(vec![u]).expect("one channel is never ragged"))
    }

    #[test]
    fn fit_arx_says_how_many_samples_the_orders_need() {
        let (y, u) = ramp_data(30);
        let err = fit_arx(&y, &u, &ArxOrders::arx(4, 4, 2, 1), 0..10).expect_err("too few samples");
        // n0 = max(4, 2 + 4 − 1) = 5, then 8 parameters plus one.
        match err {
            IdentError::TooFewSamples { needed, available, first_row, .. } => {
                assert_eq!((needed, available, first_row), (14, 10, 5))
            }
            other => panic!("expected TooFewSamples, got {other:?}"),
        }
        assert!(fit_arx(&y, &u, &ArxOrders::arx(4, 4, 2, 1), 0..14).is_ok());
    }

    #[test]
    fn fit_arx_names_the_bad_argument() {
        let (y, u) = ramp_data(30);
        let orders = ArxOrders::arx(1, 1, 1, 1);
        let field =
            |y: &[f64], u: &Signals, rows: Range<usize>| fit_arx(y, u, &orders, rows).expect_err("invalid").field();
        assert_eq!(field(&[], &u, 0..1), "y");
        assert_eq!(field(&y[..20], &u, 0..20), "u");
        let mut bad = u.clone();
        bad.channel_mut(0)[3] = f64::INFINITY;
        assert_eq!(field(&y, &bad, 0..30), "u1");
        assert_eq!(field(&y, &u, 5..40), "rows");
        let model = fit_arx(&y, &u, &orders, 0..30).expect("valid");
        let two = Signals::zeros(2, 30);
        assert_eq!(model.simulate(&two).expect_err("two channels").field(), "u");
    }

    #[test]
    fn a_pure_autoregression_needs_no_inputs() {
        // Both modes (0.5 and 0.6) excited, so that two lags are identifiable.
        let mut y = vec![1.0, 0.0];
        for k in 2..50 {
            y.push(1.1 * y[k - 1] - 0.3 * y[k - 2]);
        }
        let none = Signals::from_channels(Vec::new()).expect("no channels is not ragged");
        let orders = ArxOrders { na: 2, nb: Vec::new(), nk: Vec::new() };
        let model = fit_arx(&y, &none, &orders, 0..50).expect("valid");
        assert!((model.a()[1] + 1.1).abs() < 1e-10 && (model.a()[2] - 0.3).abs() < 1e-10, "{:?}", model.a());
        let residuals = model.residuals(&y, &none).expect("same shapes");
        assert!(residuals[2..].iter().all(|e| e.abs() < 1e-10));
    }

    #[test]
    fn standard_errors_shrink_with_more_data() {
        let n = 400;
        let u: Vec<f64> = (0..n).map(|k| if (k * 7919 % 13) < 6 { 1.0 } else { -1.0 }).collect();
        let w: Vec<f64> = (0..n).map(|k| (((k * 104_729) % 1000) as f64 / 1000.0 - 0.5) * 0.1).collect();
        let mut y = vec![0.0; n];
        for k in 1..n {
            y[k] = 0.7 * y[k - 1] + 0.5 * u[k - 1] + w[k];
        }
        let u = Signals::from_channels(vec![u]).expect("one channel is never ragged");
        let orders = ArxOrders::arx(1, 1, 1, 1);
        let short = fit_arx(&y, &u, &orders, 0..100).expect("valid");
        let long = fit_arx(&y, &u, &orders, 0..400).expect("valid");
        for (s, l) in short.standard_errors().iter().zip(long.standard_errors()) {
            assert!(l < *s && l > 0.0, "{s} vs {l}");
        }
        let cov = long.covariance();
        assert!((cov[(0, 1)] - cov[(1, 0)]).abs() < 1e-15 && cov[(0, 0)] > 0.0);
    }

    #[test]
    fn polynomials_put_nk_zeros_before_each_input() {
        let orders = ArxOrders { na: 1, nb: vec![2, 1], nk: vec![1, 0] };
        let (a, b) = polynomials(&orders, &[0.5, 1.0, 2.0, 3.0]);
        assert_eq!(a, vec![1.0, 0.5]);
        assert_eq!(b, vec![vec![0.0, 1.0, 2.0], vec![3.0]]);
    }
}
