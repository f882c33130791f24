//! The kept columns of a model with exactly dependent ones, and its minimum-norm solution
//! without an SVD.
//!
//! Every column is `c_j = Σ_k T_jk c_k` over the kept ones (`T` is the identity on kept rows and
//! the dependence coefficients `α_j` on the others), so `Φθ = Φ_K Tᵀθ` and the least-squares
//! solutions are the `θ` with `Tᵀθ = x` for the kept solution `x`. The shortest of them, numpy's
//! `lstsq` answer on exactly dependent columns, is `θ = T (TᵀT)⁻¹ x`: `O(p² · min(nullity,
//! rank))`, by Woodbury.

use crate::linalg::cholesky::{definite, factor_in_place};
use crate::linalg::dot;
use crate::linalg::triangular::{solve_lower, solve_lower_transposed, solve_upper};
use std::sync::Arc;

/// The kept columns of a model: their triangle `R_KK` and, per dependent column, its
/// coefficients `α_j` on them (`c_j = Σ_k α_jk c_k`).
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct KeptBasis {
    /// The model's columns (a leading set of the sweep's).
    pub(super) q: usize,
    /// Its kept columns, in order.
    pub(super) kept: Vec<usize>,
    /// `|K| × |K|` upper triangular, row-major.
    pub(super) rk: Vec<f64>,
    /// The dependent columns' coefficients, shared by every order of a sweep, and how many of
    /// them (the leading ones) this model has.
    pub(super) dependence: Option<(Arc<Dependence>, usize)>,
    /// Condition estimate of the equilibrated kept columns.
    pub(super) condition: f64,
}

/// The dependent columns of a model and their coefficients on its kept columns, with what the
/// minimum-norm solution needs. Every leading set of columns (a smaller model of the sweep) has
/// the leading dependent columns and the leading part of everything here: each `α_j` involves
/// only kept columns before `j`, and `I + AAᵀ` (hence its Cholesky factor) is nested too.
#[derive(Debug, PartialEq)]
pub(crate) struct Dependence {
    dependent: Vec<usize>,
    /// Row `d`: `α` of `dependent[d]` over the kept columns (`n_kept` wide, zero past the column).
    alpha: Vec<f64>,
    n_kept: usize,
    /// Lower Cholesky factor of `I + AAᵀ`, row-major `nd × nd`.
    woodbury: Vec<f64>,
}

impl Dependence {
    /// From the kept triangle `rk` (`n_kept` columns) and each dependent column's coordinates
    /// on the kept columns (`R_Kj`): `α_j = R_KK⁻¹ R_Kj`.
    pub(super) fn new(rk: &[f64], n_kept: usize, coordinates: Vec<(usize, Vec<f64>)>) -> Self {
        let nd = coordinates.len();
        let mut alpha = vec![0.0; nd * n_kept];
        let mut dependent = Vec::with_capacity(nd);
        for (d, (j, mut column)) in coordinates.into_iter().enumerate() {
            solve_upper(rk, n_kept, n_kept, &mut column);
            alpha[d * n_kept..(d + 1) * n_kept].copy_from_slice(&column);
            dependent.push(j);
        }
        let mut woodbury = vec![0.0; nd * nd];
        for i in 0..nd {
            for j in 0..=i {
                let v = dot(&alpha[i * n_kept..(i + 1) * n_kept], &alpha[j * n_kept..(j + 1) * n_kept]);
                woodbury[i * nd + j] = v + if i == j { 1.0 } else { 0.0 };
            }
        }
        let factored = factor_in_place(&mut woodbury, nd, definite).is_some();
        debug_assert!(factored, "I + AAᵀ has every eigenvalue at least 1");
        Self { dependent, alpha, n_kept, woodbury }
    }

    fn alpha(&self, d: usize, nk: usize) -> &[f64] {
        &self.alpha[d * self.n_kept..d * self.n_kept + nk]
    }

    /// `x ← (TᵀT)⁻¹ x = (I + AᵀA)⁻¹ x = x − Aᵀ (I + AAᵀ)⁻¹ A x` (Woodbury) for the model with
    /// the first `nd` dependent and the first `x.len()` kept columns.
    fn apply_min_norm(&self, nd: usize, x: &mut [f64]) {
        let nk = x.len();
        let mut v: Vec<f64> = (0..nd).map(|d| dot(self.alpha(d, nk), x)).collect();
        let stride = self.dependent.len();
        solve_lower(&self.woodbury, stride, nd, &mut v);
        solve_lower_transposed(&self.woodbury, stride, nd, &mut v);
        for (d, vd) in v.iter().enumerate() {
            for (xk, a) in x.iter_mut().zip(self.alpha(d, nk)) {
                *xk -= a * vd;
            }
        }
    }
}

impl KeptBasis {
    /// `θ = T (TᵀT)⁻¹ x` for the kept solution `x` of `R_KK x = z_K`.
    pub(super) fn min_norm_theta(&self, z_kept: &[f64]) -> Vec<f64> {
        let nk = self.kept.len();
        let mut x = z_kept.to_vec();
        solve_upper(&self.rk, nk, nk, &mut x);
        self.apply_min_norm(&mut x);
        self.expand(&x)
    }

    fn apply_min_norm(&self, x: &mut [f64]) {
        if let Some((dependence, nd)) = &self.dependence {
            dependence.apply_min_norm(*nd, x);
        }
    }

    /// `T x`: kept columns take `x`, a dependent one `α_j · x`.
    fn expand(&self, x: &[f64]) -> Vec<f64> {
        let mut theta = vec![0.0; self.q];
        for (&k, v) in self.kept.iter().zip(x) {
            theta[k] = *v;
        }
        if let Some((dependence, nd)) = &self.dependence {
            for d in 0..*nd {
                theta[dependence.dependent[d]] = dot(dependence.alpha(d, x.len()), x);
            }
        }
        theta
    }

    /// `(ΦᵀΦ)⁺ = B Bᵀ` with `B = T (TᵀT)⁻¹ R_KK⁻¹`, row-major `q × q`.
    pub fn inverse_gram(&self) -> Vec<f64> {
        let (q, nk) = (self.q, self.kept.len());
        // Columns of R_KK⁻¹, each taken through (TᵀT)⁻¹ and T: the columns of B.
        let mut b = vec![0.0; q * nk];
        for c in 0..nk {
            let mut e = vec![0.0; nk];
            e[c] = 1.0;
            solve_upper(&self.rk, nk, nk, &mut e);
            self.apply_min_norm(&mut e);
            for (i, v) in self.expand(&e).into_iter().enumerate() {
                b[i * nk + c] = v;
            }
        }
        let mut out = vec![0.0; q * q];
        for i in 0..q {
            for j in 0..=i {
                let v = dot(&b[i * nk..(i + 1) * nk], &b[j * nk..(j + 1) * nk]);
                out[i * q + j] = v;
                out[j * q + i] = v;
            }
        }
        out
    }
}
