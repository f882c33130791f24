//! Model orders and the regressor layout they imply.

use super::error::IdentError;
use crate::signal::Signals;
use std::fmt;

/// The structure of a multi-input ARX model (FIR when `na == 0`):
///
/// `y(k) + a1 y(k−1) + … + a_na y(k−na) = Σ_j [b_j,nk_j u_j(k−nk_j) + … + b_j,nk_j+nb_j−1 u_j(k−nk_j−nb_j+1)] + e(k)`
///
/// `nb[j]` and `nk[j]` belong to input `j` (0-based); `nb[j] == 0` leaves input `j` out.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct ArxOrders {
    /// Order of `A`, the output's lags (0 for FIR).
    pub na: usize,
    /// Per input, the number of `B` coefficients.
    pub nb: Vec<usize>,
    /// Per input, the delay in samples of the first `B` coefficient.
    pub nk: Vec<usize>,
}

impl ArxOrders {
    /// The same `nb` and `nk` for each of `n_inputs` inputs, MATLAB's `[na nb nk]`.
    pub fn arx(na: usize, nb: usize, nk: usize, n_inputs: usize) -> Self {
        Self { na, nb: vec![nb; n_inputs], nk: vec![nk; n_inputs] }
    }

    /// A FIR model of `m` taps per input, the first at delay `nk`.
    pub fn fir(m: usize, nk: usize, n_inputs: usize) -> Self {
        Self::arx(0, m, nk, n_inputs)
    }

    /// The inputs the orders cover.
    pub fn n_inputs(&self) -> usize {
        self.nb.len()
    }

    /// No output lags: a FIR model.
    pub fn is_fir(&self) -> bool {
        self.na == 0
    }

    /// `na + Σ nb`, the length of `theta`.
    pub fn n_params(&self) -> usize {
        self.na + self.nb.iter().sum::<usize>()
    }

    /// `n0 = max(na, nk_j + nb_j − 1)`: the first sample whose regressors all exist (no padding).
    pub fn first_row(&self) -> usize {
        self.nb.iter().zip(&self.nk).filter(|(nb, _)| **nb > 0).map(|(nb, nk)| nk + nb - 1).fold(self.na, usize::max)
    }

    /// Checks the orders against the number of inputs of the data.
    pub(crate) fn check(&self, n_inputs: usize) -> Result<(), IdentError> {
        if self.nb.len() != n_inputs {
            return Err(IdentError::OrdersPerInput { field: "orders.nb", expected: n_inputs, found: self.nb.len() });
        }
        if self.nk.len() != n_inputs {
            return Err(IdentError::OrdersPerInput { field: "orders.nk", expected: n_inputs, found: self.nk.len() });
        }
        if self.n_params() == 0 {
            return Err(IdentError::NoParameters { orders: self.to_string() });
        }
        Ok(())
    }

    /// Position in `theta` (canonical order: a_1..a_na, then b of input 1, input 2, …) of the
    /// parameter multiplying `signal` (0 = y, j + 1 = u_j) at `lag`.
    pub(crate) fn canonical_index(&self, signal: usize, lag: usize) -> usize {
        if signal == 0 {
            return lag - 1;
        }
        let input = signal - 1;
        self.na + self.nb[..input].iter().sum::<usize>() + (lag - self.nk[input])
    }
}

impl fmt::Display for ArxOrders {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "[na={} nb={:?} nk={:?}]", self.na, self.nb, self.nk)
    }
}

/// One regressor column: `sign · s_signal(k − lag)` where signal 0 is y and j + 1 is input j.
/// The AR columns carry sign −1 so that `theta` holds the coefficients of A directly.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Column {
    pub signal: usize,
    pub lag: usize,
    pub sign: f64,
}

/// The regressor columns in canonical order (the order of `theta`).
pub(crate) fn canonical_columns(orders: &ArxOrders) -> Vec<Column> {
    let ar = (1..=orders.na).map(|lag| Column { signal: 0, lag, sign: -1.0 });
    let x = orders
        .nb
        .iter()
        .zip(&orders.nk)
        .enumerate()
        .flat_map(|(j, (&nb, &nk))| (nk..nk + nb).map(move |lag| Column { signal: j + 1, lag, sign: 1.0 }));
    ar.chain(x).collect()
}

/// y followed by the inputs, indexed as [`Column::signal`] expects.
pub(crate) fn series<'a>(y: &'a [f64], u: &'a Signals) -> Vec<&'a [f64]> {
    std::iter::once(y).chain(u.channels().iter().map(Vec::as_slice)).collect()
}

/// Fills `phi` with the regressors of sample `k`; every lag must be `≤ k`.
#[inline]
pub(crate) fn fill_row(columns: &[Column], series: &[&[f64]], k: usize, phi: &mut [f64]) {
    for (p, c) in phi.iter_mut().zip(columns) {
        *p = c.sign * series[c.signal][k - c.lag];
    }
}

/// Shape and finiteness checks shared by fitting and prediction.
pub(crate) fn check_data(y: &[f64], u: &Signals) -> Result<(), IdentError> {
    if y.is_empty() {
        return Err(IdentError::Empty { field: "y" });
    }
    if u.n_channels() > 0 && u.n_samples() != y.len() {
        return Err(IdentError::Ragged { field: "u", expected: y.len(), found: u.n_samples() });
    }
    super::error::check_finite(|| "y".into(), y)?;
    check_inputs_finite(u)
}

pub(crate) fn check_inputs_finite(u: &Signals) -> Result<(), IdentError> {
    for (j, ch) in u.channels().iter().enumerate() {
        super::error::check_finite(|| format!("u{}", j + 1), ch)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_row_is_the_largest_lag_of_any_regressor() {
        assert_eq!(ArxOrders::arx(2, 2, 1, 2).first_row(), 2);
        assert_eq!(ArxOrders::arx(1, 3, 2, 1).first_row(), 4);
        assert_eq!(ArxOrders::arx(2, 2, 0, 2).first_row(), 2);
        assert_eq!(ArxOrders::fir(10, 1, 2).first_row(), 10);
        let skipped = ArxOrders { na: 1, nb: vec![0, 2], nk: vec![9, 1] };
        assert_eq!(skipped.first_row(), 2);
    }

    #[test]
    fn canonical_columns_follow_theta_order() {
        let orders = ArxOrders { na: 2, nb: vec![1, 2], nk: vec![0, 3] };
        let cols = canonical_columns(&orders);
        let got: Vec<(usize, usize)> = cols.iter().map(|c| (c.signal, c.lag)).collect();
        assert_eq!(got, vec![(0, 1), (0, 2), (1, 0), (2, 3), (2, 4)]);
        for (i, c) in cols.iter().enumerate() {
            assert_eq!(orders.canonical_index(c.signal, c.lag), i);
        }
    }

    #[test]
    fn orders_are_checked_against_the_inputs() {
        let orders = ArxOrders { na: 1, nb: vec![1], nk: vec![1, 1] };
        assert_eq!(orders.check(1).unwrap_err().field(), "orders.nk");
        assert_eq!(ArxOrders::arx(1, 1, 1, 2).check(3).unwrap_err().field(), "orders.nb");
        assert!(matches!(ArxOrders::fir(0, 1, 2).check(2), Err(IdentError::NoParameters { .. })));
    }
}
