//! Filtering kernels shared by fitted models and the order sweep. Samples before 0 are zero
//! (zero initial conditions at k = 0), as MATLAB's `sim` and `predict` assume by default.

use crate::signal::Signals;
use std::ops::Range;

/// `Σ_j B_j(q) u_j(k)` for `k` in `0..end`; `b[j][l]` multiplies `u_j(k − l)`.
///
/// Loops over coefficients outside and samples inside, so that the inner loop is a
/// contiguous `axpy` the compiler vectorises.
pub(crate) fn input_response(b: &[Vec<f64>], u: &Signals, end: usize) -> Vec<f64> {
    let mut out = vec![0.0; end];
    for (bj, uj) in b.iter().zip(u.channels()) {
        for (lag, &c) in bj.iter().enumerate() {
            if c == 0.0 || lag >= end {
                continue;
            }
            for (o, x) in out[lag..].iter_mut().zip(&uj[..end - lag]) {
                *o += c * x;
            }
        }
    }
    out
}

/// One-step-ahead prediction `ŷ(k) = bu(k) − Σ a_i y(k − i)` for `k` in `range`, from measured
/// past outputs; `bu` must cover `0..range.end`.
pub(crate) fn one_step(a: &[f64], bu: &[f64], y: &[f64], range: Range<usize>) -> Vec<f64> {
    let start = range.start;
    let mut out = bu[range.clone()].to_vec();
    for (i, &ai) in a.iter().enumerate().skip(1) {
        if ai == 0.0 {
            continue;
        }
        // Rows k ≥ i have a measured y(k − i); earlier ones see the zero prehistory.
        let first = start.max(i);
        if first >= range.end {
            continue;
        }
        for (o, x) in out[first - start..].iter_mut().zip(&y[first - i..range.end - i]) {
            *o -= ai * x;
        }
    }
    out
}

/// Simulation `y_s(k) = bu(k) − Σ a_i y_s(k − i)` for `k` in `0..bu.len()`: the output the
/// model gives from the inputs alone.
pub(crate) fn simulate(a: &[f64], bu: &[f64]) -> Vec<f64> {
    let na = a.len().saturating_sub(1);
    let mut ys = bu.to_vec();
    if na == 0 {
        return ys;
    }
    let warm = na.min(ys.len());
    for k in 0..warm {
        let mut acc = ys[k];
        for i in 1..=k {
            acc -= a[i] * ys[k - i];
        }
        ys[k] = acc;
    }
    let a_rev: Vec<f64> = a[1..].iter().rev().copied().collect();
    for k in warm..ys.len() {
        // ys[k − na .. k] against a_na .. a_1: a fixed-length dot product without bounds checks.
        let past = &ys[k - na..k];
        let acc: f64 = past.iter().zip(&a_rev).map(|(y, c)| y * c).sum();
        ys[k] -= acc;
    }
    ys
}

/// Sum of squares of `y[range] − y_hat`.
pub(crate) fn sum_squared_error(y: &[f64], y_hat: &[f64], range: Range<usize>) -> f64 {
    y[range].iter().zip(y_hat).map(|(a, b)| (a - b) * (a - b)).sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn simulation_of_a_first_order_system_follows_the_recursion() {
        // y(k) = 0.5 y(k−1) + 2 u(k−1), unit step from k = 0.
        let u = Signals::from_channels(vec![vec![1.0; 5]]).expect("one channel is never ragged");
        let bu = input_response(&[vec![0.0, 2.0]], &u, 5);
        let ys = simulate(&[1.0, -0.5], &bu);
        let expected = [0.0, 2.0, 3.0, 3.5, 3.75];
        for (a, b) in ys.iter().zip(&expected) {
            assert!((a - b).abs() < 1e-15, "{ys:?}");
        }
    }

    #[test]
    fn input_response_equals_the_convolution_for_every_length() {
        let u1: Vec<f64> = (0..23).map(|k| ((k * 7 % 5) as f64) - 2.0).collect();
        let u2: Vec<f64> = (0..23).map(|k| (k as f64 * 0.4).cos()).collect();
        let u = Signals::from_channels(vec![u1.clone(), u2.clone()]).expect("equal lengths");
        let b = vec![vec![0.0, 0.5, -1.0, 2.0, 0.25, 3.0, -0.5, 1.5, 0.75, -2.0], vec![1.0, 0.0, 2.0]];
        for end in [0, 2, 5, 23] {
            let got = input_response(&b, &u, end);
            for k in 0..end {
                let mut want = 0.0;
                for (bj, uj) in b.iter().zip([&u1, &u2]) {
                    for (l, c) in bj.iter().enumerate().filter(|(l, _)| k >= *l) {
                        want += c * uj[k - l];
                    }
                }
                assert!((got[k] - want).abs() < 1e-12, "end {end}, k {k}: {} vs {want}", got[k]);
            }
        }
    }

    #[test]
    fn one_step_prediction_uses_measured_outputs() {
        let u = Signals::from_channels(vec![vec![1.0, 0.0, 0.0, 0.0]]).expect("one channel is never ragged");
        let y = [0.0, 10.0, 20.0, 30.0];
        let bu = input_response(&[vec![0.0, 1.0]], &u, 4);
        let yhat = one_step(&[1.0, -0.5], &bu, &y, 1..4);
        assert_eq!(yhat, vec![1.0, 5.0, 10.0]);
    }
}
