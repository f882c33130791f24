//! Hager's 1-norm condition estimate, the one LAPACK's `*gecon` refines: a few solves, no
//! inverse.

use super::dot;
use super::triangular::{solve_upper, solve_upper_transposed};

/// Hager's estimate (the one LAPACK's `*gecon` refines) of `‖B‖₁` for `B = M⁻¹`, an `n × n`
/// matrix known only through `solve` (`x ← Bx`) and `solve_t` (`x ← Bᵀx`). A lower bound that is
/// usually within a small factor of the truth; a few solves, no inverse.
///
/// It starts from `e/n`, or from the unit vector `e_start` when given: the vertex where the
/// estimate of a similar matrix ended (the leading block of the next larger model), which
/// usually passes the optimality test at once and halves the solves. Returns the estimate and
/// the vertex it ended on.
pub(crate) fn inverse_norm1_estimate(
    n: usize,
    start: Option<usize>,
    mut solve: impl FnMut(&mut [f64]),
    mut solve_t: impl FnMut(&mut [f64]),
) -> (f64, usize) {
    let mut x = vec![1.0 / n as f64; n];
    let mut vertex = start.filter(|&j| j < n);
    if let Some(j) = vertex {
        x.fill(0.0);
        x[j] = 1.0;
    }
    let mut estimate: f64 = 0.0;
    for _ in 0..5 {
        let probe = x.clone();
        solve(&mut x);
        let norm: f64 = x.iter().map(|v| v.abs()).sum();
        if !norm.is_finite() {
            return (f64::INFINITY, vertex.unwrap_or(0));
        }
        estimate = estimate.max(norm);
        let mut z: Vec<f64> = x.iter().map(|v| if *v >= 0.0 { 1.0 } else { -1.0 }).collect();
        solve_t(&mut z);
        let (j, z_max) = z
            .iter()
            .map(|v| v.abs())
            .enumerate()
            .fold((0, f64::NEG_INFINITY), |best, (i, v)| if v > best.1 { (i, v) } else { best });
        if !z_max.is_finite() {
            return (f64::INFINITY, vertex.unwrap_or(0));
        }
        // Hager's optimality test: no vertex of the unit 1-ball improves on the current probe.
        if z_max <= dot(&z, &probe) {
            break;
        }
        x.iter_mut().for_each(|v| *v = 0.0);
        x[j] = 1.0;
        vertex = Some(j);
    }
    (estimate, vertex.unwrap_or(0))
}

/// Hager's condition estimate of an upper triangle `r` (`n × n`) with its columns scaled to
/// unit norm (`norm2` their squared norms): the regressors' condition, free of units. The
/// scaling `D` is applied in the solves (`(RD)⁻¹ = D⁻¹R⁻¹`), not to a copy of `r`. `start` and
/// the vertex returned are as in [`inverse_norm1_estimate`].
pub(crate) fn equilibrated_condition(
    r: &[f64],
    n: usize,
    norm2: impl Iterator<Item = f64>,
    start: Option<usize>,
) -> (f64, usize) {
    if n == 0 {
        return (1.0, 0);
    }
    let norm: Vec<f64> = norm2.map(|s| if s > 0.0 { s.sqrt() } else { 1.0 }).collect();
    let mut column_sums = vec![0.0; n];
    for i in 0..n {
        for (sum, v) in column_sums[i..].iter_mut().zip(&r[i * n + i..(i + 1) * n]) {
            *sum += v.abs();
        }
    }
    let norm1 = column_sums.iter().zip(&norm).map(|(s, c)| s / c).fold(0.0, f64::max);
    let (inverse_norm1, vertex) = inverse_norm1_estimate(
        n,
        start,
        |x| {
            solve_upper(r, n, n, x);
            x.iter_mut().zip(&norm).for_each(|(v, c)| *v *= c);
        },
        |x| {
            x.iter_mut().zip(&norm).for_each(|(v, c)| *v *= c);
            solve_upper_transposed(r, n, n, x);
        },
    );
    (norm1 * inverse_norm1, vertex)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linalg::triangular::{solve_lower, solve_lower_transposed};

    #[test]
    fn condition_estimate_is_close_to_the_true_inverse_norm() {
        // diag(1, 1e-6): ‖M⁻¹‖₁ = 1e6 exactly.
        let l = vec![1.0, 0.0, 0.0, 1e-3];
        let (est, _) = inverse_norm1_estimate(
            2,
            None,
            |x| {
                solve_lower(&l, 2, 2, x);
                solve_lower_transposed(&l, 2, 2, x)
            },
            |x| {
                solve_lower(&l, 2, 2, x);
                solve_lower_transposed(&l, 2, 2, x)
            },
        );
        assert!((est - 1e6).abs() < 1e-3 * 1e6, "{est}");
    }
}
