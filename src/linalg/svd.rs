//! The singular value decomposition a rank-deficient least-squares solve needs: one-sided
//! Jacobi on a pivoted triangle.
//!
//! Ours rather than nalgebra's: nalgebra's SVD (0.34.2) returns wrong singular values, and
//! factors that do not reproduce the matrix, on exactly rank-deficient input such as the equal
//! columns of a constant input's lags, which are the very case the SVD is called for here
//! (dimforge/nalgebra#1172, still open). The test
//! `nalgebra_svd_misses_the_singular_values_of_equal_columns` shows it; when it starts failing,
//! nalgebra has been fixed and can take this module's place.

use super::dot;

/// The singular value decomposition of a square `n × n` matrix `R` (row-major) as far as a
/// least-squares solve needs it, by one-sided Jacobi (Hestenes) on `Rᵀ`: plane rotations
/// orthogonalise the columns of `Rᵀ V` until every pair is orthogonal to working precision.
/// Slower than bidiagonalisation for large matrices, but simple, and accurate even for the
/// tiny singular values a rank decision depends on.
///
/// With `R = V Σ Uᵀ`, returns `(w, q)`: `w` column-major with column `j` equal to `σ_j u_j` (the
/// right singular vectors of `R`, scaled), and `q = Vᵀ z`. Then the minimum-norm solution of
/// `R θ = z` is `Σ_j w_j q_j / σ_j²` and `V` itself is never formed. `None` if the sweeps do not
/// converge (not seen on finite input).
pub(crate) fn jacobi_svd(r: &[f64], n: usize, z: &[f64]) -> Option<(Vec<f64>, Vec<f64>)> {
    // The columns of Rᵀ are the rows of R.
    let mut w = r[..n * n].to_vec();
    let mut q = z.to_vec();
    let tol = n as f64 * f64::EPSILON;
    // Columns this small are rounding noise (their singular values lie far below any rank
    // cut-off); rotating them against each other would never settle.
    let negligible = (f64::EPSILON * dot(r, r).sqrt()).powi(2);
    let mut norms = vec![0.0; n];
    for _ in 0..100 {
        // Fresh norms each sweep; within a sweep they follow the rotations exactly.
        for (j, norm) in norms.iter_mut().enumerate() {
            let col = &w[j * n..(j + 1) * n];
            *norm = dot(col, col);
        }
        let mut rotated = false;
        for i in 0..n {
            for j in i + 1..n {
                let (alpha, beta) = (norms[i], norms[j]);
                if alpha <= negligible || beta <= negligible {
                    continue;
                }
                let gamma = dot(&w[i * n..(i + 1) * n], &w[j * n..(j + 1) * n]);
                if gamma.abs() <= tol * (alpha * beta).sqrt() {
                    continue;
                }
                rotated = true;
                let zeta = (beta - alpha) / (2.0 * gamma);
                // The smaller root of t² + 2ζt − 1 = 0: the rotation that zeroes γ.
                let t = zeta.signum() / (zeta.abs() + (1.0 + zeta * zeta).sqrt());
                let c = 1.0 / (1.0 + t * t).sqrt();
                let s = c * t;
                rotate_columns(&mut w, n, i, j, c, s);
                let (qi, qj) = (q[i], q[j]);
                q[i] = c * qi - s * qj;
                q[j] = s * qi + c * qj;
                norms[i] = alpha - t * gamma;
                norms[j] = beta + t * gamma;
            }
        }
        if !rotated {
            return Some((w, q));
        }
    }
    None
}

/// `(x_i, x_j) ← (c x_i − s x_j, s x_i + c x_j)` for columns `i < j` of a column-major matrix.
fn rotate_columns(m: &mut [f64], n: usize, i: usize, j: usize, c: f64, s: f64) {
    let (left, right) = m.split_at_mut(j * n);
    for (x, y) in left[i * n..(i + 1) * n].iter_mut().zip(&mut right[..n]) {
        let (a, b) = (*x, *y);
        *x = c * a - s * b;
        *y = s * a + c * b;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linalg::qr::GivensQr;

    /// `Σ_j w_j w_jᵀ / σ_j²` over the kept columns: the projector onto the row space of `R`.
    fn kept(w: &[f64], n: usize, cut: f64) -> Vec<usize> {
        let smax = (0..n).map(|j| dot(&w[j * n..(j + 1) * n], &w[j * n..(j + 1) * n]).sqrt()).fold(0.0, f64::max);
        (0..n).filter(|&j| dot(&w[j * n..(j + 1) * n], &w[j * n..(j + 1) * n]).sqrt() > cut * smax).collect()
    }

    #[test]
    fn jacobi_svd_gives_the_minimum_norm_solution_of_a_rank_deficient_system() {
        // Columns 0, 2 and 4 identical (the lags of a constant input), as in the paper's data.
        let n = 5;
        let a: Vec<f64> = (0..n * n)
            .map(|k| {
                let (i, j) = (k / n, k % n);
                if j % 2 == 0 { 3.0 } else { ((i * 3 + j * 7) % 5) as f64 - 2.0 }
            })
            .collect();
        let x_true = [0.6, 1.0, 0.6, -2.0, 0.6];
        let z: Vec<f64> = (0..n).map(|i| dot(&a[i * n..(i + 1) * n], &x_true)).collect();
        let (w, q) = jacobi_svd(&a, n, &z).expect("converges");
        let keep = kept(&w, n, 1e-12);
        assert_eq!(keep.len(), 3);
        let mut theta = vec![0.0; n];
        for &j in &keep {
            let col = &w[j * n..(j + 1) * n];
            let s2 = dot(col, col);
            for (t, v) in theta.iter_mut().zip(col) {
                *t += v * q[j] / s2;
            }
        }
        // x_true splits the constant's weight equally, so it is itself the minimum-norm solution.
        for (t, x) in theta.iter().zip(&x_true) {
            assert!((t - x).abs() < 1e-13, "{theta:?}");
        }
        // The kept columns are orthogonal.
        for &p in &keep {
            for &r in keep.iter().filter(|&&r| r != p) {
                let (cp, cr) = (&w[p * n..(p + 1) * n], &w[r * n..(r + 1) * n]);
                assert!(dot(cp, cr).abs() < 1e-12 * (dot(cp, cp) * dot(cr, cr)).sqrt());
            }
        }
    }

    #[test]
    fn jacobi_svd_converges_when_many_columns_are_rounding_noise() {
        // R of 60 regressors, 30 of them copies of one constant column: after QR the copies
        // leave columns of rounding noise that must not keep the sweeps going.
        let p = 60;
        let mut qr = GivensQr::new(p);
        for k in 0..400 {
            let mut row: Vec<f64> =
                (0..=p).map(|j| if j % 2 == 0 { 3.0 } else { (k as f64 * (0.37 + 0.11 * j as f64)).sin() }).collect();
            qr.add_row(&mut row);
        }
        let (r, z) = qr.split();
        let (w, _) = jacobi_svd(&r, p, &z).expect("converges");
        assert_eq!(kept(&w, p, 1e-10).len(), 31);
    }

    /// The triangle `R` of a QR of `n` rows of ones at `p` lags, the regressors of a constant
    /// input, as a least-squares solve hands it to the SVD: rank one, `σ_1 = √(n p)`.
    fn constant_input_triangle(n: usize, p: usize) -> (Vec<f64>, Vec<f64>) {
        let mut qr = GivensQr::new(p);
        for _ in 0..n {
            let mut row: Vec<f64> = (0..=p).map(|j| if j < p { 1.0 } else { 0.0 }).collect();
            qr.add_row(&mut row);
        }
        qr.split()
    }

    #[test]
    fn nalgebra_svd_misses_the_singular_values_of_equal_columns() {
        // dimforge/nalgebra#1172's reproducer, the 3 × 5 matrix of ones (σ_1 = √15 = 3.87):
        // with singular vectors requested, nalgebra 0.34.2 gives σ_1 = 4.54, Σσ² = 20.6 where
        // ‖M‖²_F = 15, and factors that rebuild M only to 60 %.
        let ones = nalgebra::DMatrix::from_element(3, 5, 1.0);
        let svd = nalgebra::SVD::new(ones.clone(), true, true);
        let sum_of_squares: f64 = svd.singular_values.iter().map(|s| s * s).sum();
        assert!((sum_of_squares - 15.0).abs() > 1.0, "nalgebra's SVD now gets Σσ² = {sum_of_squares}");
        // And on the triangle of a constant input at six lags over 100 rows (σ_1 = √600), the
        // matrix a rank-deficient solve here would give it, it is 18 % off.
        let (n, p) = (100, 6);
        let (r, _) = constant_input_triangle(n, p);
        let r = nalgebra::DMatrix::from_row_slice(p, p, &r);
        let rebuilt = nalgebra::SVD::new(r.clone(), true, true).recompose().expect("both factors were computed");
        assert!((rebuilt - &r).norm() > 0.1 * r.norm());
    }

    #[test]
    fn jacobi_svd_gets_the_singular_values_of_equal_columns() {
        let (n, p) = (100, 6);
        let (r, z) = constant_input_triangle(n, p);
        let (w, _) = jacobi_svd(&r, p, &z).expect("converges");
        let mut sigma: Vec<f64> = w.chunks(p).map(|col| dot(col, col).sqrt()).collect();
        sigma.sort_by(|a, b| b.total_cmp(a));
        let exact = ((n * p) as f64).sqrt();
        assert!((sigma[0] - exact).abs() < 1e-13 * exact, "{sigma:?}");
        assert!(sigma[1..].iter().all(|s| *s < 1e-13 * exact), "{sigma:?}");
    }
}
