//! Nested least squares from one Gram matrix, exact rank deficiency included.
//!
//! The Gram matrix of the largest model, augmented by `Φᵀy` and `yᵀy`, is factored by an
//! equilibrated Cholesky in the nested column order. A column whose pivot (the squared sine of
//! its angle to the span of the columns before it) is at round-off level lies in that span: it
//! is marked *dependent* and factored no further, but its coordinates on the kept columns stay
//! in its column of `R`. Because the order is nested, every smaller model drops the same
//! columns, and its reduction is the leading block of the largest one's.
//!
//! A model with dependent columns gets numpy's minimum-norm solution from its kept columns
//! without an SVD ([`super::kept`]). A pivot that is small but above round-off (near, not exact,
//! dependence) is ambiguous: the reduction then refuses, and the caller takes the QR and SVD
//! path, whose cut-off decides.
//!
//! The reduction keeps the augmented triangle `[R z; 0 ρ]` with `ρ² = RSS`, so it can walk down
//! the orders (dropping trailing columns adds their `z_i²` to `ρ²`) and take, by Givens
//! rotations, the early equations a smaller order is entitled to ([`super::RowStart::PerOrder`]).
//! Such a row may break a dependence; the rotation then gives that column its own pivot, as a
//! QR of the rows would.
//!
//! The Gram holds squares, so it resolves a dependence only to a sine of about `√γ` (`γ` its
//! relative round-off): a column that nearly lies in the span, which numpy keeps, looks exact
//! there. [`NestedReduction::null_combination`] gives the caller one vector to check on the
//! data. A QR triangle ([`NestedReduction::from_triangle`]) resolves dependences to the
//! precision of the data and is reduced the same way, deciding against numpy's cut-off.

use super::gram::{gram_round_off, quadratic_scale};
use super::kept::{Dependence, KeptBasis};
use super::lsq::Triangular;
use super::solution::{Factor, FitStatus, GRAM_CONDITION_LIMIT, LsSolution, SVD_CONDITION};
use crate::linalg::cholesky::{COLLINEAR_PIVOT, Cholesky, Pivot, solve_lower_transposed_kept};
use crate::linalg::condition::equilibrated_condition;
use crate::linalg::qr::rotation_length;
use crate::linalg::{dot, triangular};
use std::cell::Cell;
use std::sync::{Arc, OnceLock};

/// A kept column's pivot is above this (the normal equations are used only for regressors of
/// condition up to `√GRAM_CONDITION_LIMIT`); a smaller one above round-off is ambiguous.
const INDEPENDENT_PIVOT: f64 = COLLINEAR_PIVOT;

/// The equilibrated pivot (squared sine) of a column the earlier ones explain exactly is at
/// most this; `growth = (1 + ‖β‖₁)²` for its equilibrated coordinates `β`.
fn round_off_pivot(n_rows: usize, p: usize, growth: f64) -> f64 {
    gram_round_off(n_rows, p) * growth
}

/// The least-squares problem of the largest model over some equations, reduced to an
/// augmented triangle, with the columns that depend exactly on earlier ones marked.
#[derive(Debug, Clone)]
pub(crate) struct NestedReduction {
    p: usize,
    /// `(p + 1) × (p + 1)`, row-major: `R` in the leading block, `z = Qᵀy` in column `p`. The
    /// row of a dependent column is zero; its column above the diagonal holds its coordinates.
    r: Vec<f64>,
    /// `ρ²`: the residual sum of squares of the current model over the current equations.
    rss: f64,
    /// `Σ y²` over the equations.
    yy: f64,
    /// `Σ φ_j²` over the equations, per column.
    norm2: Vec<f64>,
    dependent: Vec<bool>,
    /// `(1 + ‖β‖₁)²` of a dependent column (its equilibrated coordinates `β`): how much the
    /// round-off of the entries grows in its pivot.
    growth: Vec<f64>,
    n_rows: usize,
    /// The columns of the current model (a leading set).
    q: usize,
    /// The dependence of the first model that had dependent columns, valid for every smaller
    /// model until an added row makes a dependent column independent.
    shared: OnceLock<Arc<Dependence>>,
    /// A lower bound on the regressors' largest singular value, for numpy's cut-off.
    sigma_max: f64,
    /// Where the last condition estimate ended: the next (smaller) model's estimate starts
    /// there.
    condition_vertex: Cell<Option<usize>>,
    /// From a Gram: the equilibrated factor of the regressors' Gram (the target's row not
    /// included), which another target of the same regressors reuses
    /// ([`NestedReduction::retarget`]).
    factor: Option<Arc<Cholesky>>,
}

/// The least-squares solution of the current model of a [`NestedReduction`].
#[derive(Debug, Clone)]
pub(crate) struct NestedSolution {
    /// Parameters in column order, status, condition and what the covariance needs.
    pub solution: LsSolution,
    /// Residual sum of squares over the equations, from the reduction.
    pub rss: f64,
    /// An estimate of the round-off of `rss`, `γ s²` ([`quadratic_scale`]): the Gram holds
    /// squares, so a fit far better than its data's scale loses the residual to cancellation.
    pub rss_round_off: f64,
}

impl NestedReduction {
    /// Reduces `gram = ΦᵀΦ` (row-major `p × p`), `rhs = Φᵀy` and `yy = yᵀy` over `n_rows`
    /// equations. `None` when a pivot is neither at round-off nor clearly independent, or the
    /// kept columns are too ill-conditioned for the normal equations: then use QR.
    pub fn from_gram(gram: &[f64], rhs: &[f64], yy: f64, n_rows: usize) -> Option<Self> {
        let p = rhs.len();
        let w = p + 1;
        let mut growth = vec![0.0; p];
        let judge = |j: usize, pivot: f64, l: &[f64], dependent: &[bool]| {
            if pivot > INDEPENDENT_PIVOT {
                return Pivot::Keep;
            }
            // β = L_K⁻ᵀ l_j, the column's equilibrated coordinates on the kept columns.
            let mut beta = l[j * p..j * p + j].to_vec();
            solve_lower_transposed_kept(l, p, dependent, &mut beta);
            let g = (1.0 + beta.iter().map(|b| b.abs()).sum::<f64>()).powi(2);
            if pivot > round_off_pivot(n_rows, p, g) {
                return Pivot::Refuse;
            }
            growth[j] = g;
            Pivot::Dependent
        };
        let cholesky = Cholesky::equilibrated(gram, p, judge)?;
        if cholesky.kept_condition(gram) > GRAM_CONDITION_LIMIT {
            return None;
        }
        let (target, rho) = target_row(&cholesky, rhs, yy)?;
        // D Ḡ D = L Lᵀ with D = diag(1/scale), so Ḡ = RᵀR with R = Lᵀ D⁻¹.
        let l = cholesky.factor();
        let scale = cholesky.scale();
        let mut r = vec![0.0; w * w];
        for i in 0..p {
            for j in i..p {
                r[i * w + j] = l[j * p + i] * scale[j];
            }
            r[i * w + p] = target[i];
        }
        let norm2 = (0..p).map(|j| gram[j * p + j]).collect();
        let sigma_max = largest_singular_value_at_least(&r, w, p);
        Some(Self {
            p,
            r,
            rss: rho * rho,
            yy,
            norm2,
            dependent: cholesky.dependent().to_vec(),
            growth,
            n_rows,
            q: p,
            shared: OnceLock::new(),
            sigma_max,
            condition_vertex: Cell::new(None),
            factor: Some(Arc::new(cholesky)),
        })
    }

    /// From a QR of the rows, the augmented triangle `[R z; 0 ρ]` (row-major `(p + 1)²`) over
    /// `n_rows` equations, for a Gram too ill-conditioned to decide by itself. QR resolves a
    /// dependence to the round-off of the data, not of their squares: a column whose diagonal
    /// is below half of `max(N, p) ε σ` for a lower bound `σ` of the largest singular value, so
    /// under numpy's `lstsq` cut-off, is dependent (numpy drops a direction for it), and its row of
    /// `R` is rotated into the rows below (the data then move by that diagonal only). `None`
    /// when a diagonal lies between that and twice the cut-off's upper bound: the SVD decides.
    pub fn from_triangle(mut r: Vec<f64>, p: usize, n_rows: usize) -> Option<Self> {
        let w = p + 1;
        let rho = r[w * w - 1];
        r[w * w - 1] = 0.0;
        let norm2: Vec<f64> = (0..p).map(|j| (0..=j).map(|i| r[i * w + j].powi(2)).sum()).collect();
        let yy = (0..p).map(|i| r[i * w + p].powi(2)).sum::<f64>() + rho * rho;
        let cutoff = n_rows.max(p) as f64 * f64::EPSILON;
        let sigma_max = largest_singular_value_at_least(&r, w, p);
        let below = cutoff * sigma_max / 2.0;
        let above = 2.0 * cutoff * norm2.iter().sum::<f64>().sqrt();
        let mut reduction = Self {
            p,
            r,
            rss: rho * rho,
            yy,
            norm2,
            dependent: vec![false; p],
            growth: vec![0.0; p],
            n_rows,
            q: p,
            shared: OnceLock::new(),
            sigma_max,
            condition_vertex: Cell::new(None),
            factor: None,
        };
        for j in 0..p {
            let rjj = reduction.r[j * w + j].abs();
            if rjj > above {
                continue;
            }
            if rjj > below {
                return None;
            }
            // β, the column's equilibrated coordinates on the kept columns before it, scales
            // the round-off of later rows' test of this dependence.
            let kept: Vec<usize> = (0..j).filter(|&i| !reduction.dependent[i]).collect();
            let nk = kept.len();
            let mut rk = vec![0.0; nk * nk];
            for (a, &i) in kept.iter().enumerate() {
                for (b, &k) in kept.iter().enumerate().skip(a) {
                    rk[a * nk + b] = reduction.r[i * w + k];
                }
            }
            let mut beta: Vec<f64> = kept.iter().map(|&i| reduction.r[i * w + j]).collect();
            triangular::solve_upper(&rk, nk, nk, &mut beta);
            let norm = reduction.norm2[j].sqrt().max(f64::MIN_POSITIVE);
            let spread: f64 = kept.iter().zip(&beta).map(|(&k, b)| (b * reduction.norm2[k].sqrt() / norm).abs()).sum();
            reduction.growth[j] = (1.0 + spread).powi(2);
            reduction.dependent[j] = true;
            let mut tail = vec![0.0; w];
            tail[j + 1..].copy_from_slice(&reduction.r[j * w + j + 1..(j + 1) * w]);
            reduction.r[j * w + j..(j + 1) * w].fill(0.0);
            // Columns after j are not classified yet: the rotation cannot meet a dependence.
            reduction.rotate_in(&mut tail);
        }
        Some(reduction)
    }

    /// The current model's `R θ = z` (a dependent column's row is zero, which leaves `RᵀR` the
    /// Gram), for an SVD where [`NestedReduction::solve`] declines. Meaningful when the
    /// reduction came from QR: a Gram-built triangle carries the Gram's round-off.
    pub fn triangle(&self) -> Triangular {
        let (q, w) = (self.q, self.p + 1);
        let mut r = vec![0.0; q * q];
        for i in 0..q {
            r[i * q + i..(i + 1) * q].copy_from_slice(&self.r[i * w + i..i * w + q]);
        }
        Triangular { r, z: (0..q).map(|i| self.r[i * w + self.p]).collect() }
    }

    pub fn n_rows(&self) -> usize {
        self.n_rows
    }

    /// numpy's `lstsq` cut-off `max(N, p) ε σ_max` with the lower bound of `σ_max`.
    fn cutoff(&self) -> f64 {
        self.n_rows.max(self.p) as f64 * f64::EPSILON * self.sigma_max
    }

    /// A combination `v` of the dependent columns' null vectors (`e_j − α_j` over the kept
    /// columns, each of unit length, with fixed irregular weights), with the bound `‖Φ v‖` must
    /// stay under for every dependence to hold on the data, not just in the Gram; `None`
    /// without dependent columns. The Gram resolves a dependence only to a sine of about `√γ`:
    /// a column that nearly lies in the span (which numpy keeps) looks the same there. One pass
    /// over the rows with `v` tells them apart.
    pub fn null_combination(&self) -> Option<(Vec<f64>, f64)> {
        let (p, w) = (self.p, self.p + 1);
        let kept: Vec<usize> = (0..p).filter(|&j| !self.dependent[j]).collect();
        let nk = kept.len();
        if nk == p {
            return None;
        }
        let mut rk = vec![0.0; nk * nk];
        for (a, &i) in kept.iter().enumerate() {
            for (b, &j) in kept.iter().enumerate().skip(a) {
                rk[a * nk + b] = self.r[i * w + j];
            }
        }
        let mut v = vec![0.0; p];
        for (d, j) in (0..p).filter(|&j| self.dependent[j]).enumerate() {
            let mut alpha: Vec<f64> = kept.iter().map(|&i| if i < j { self.r[i * w + j] } else { 0.0 }).collect();
            triangular::solve_upper(&rk, nk, nk, &mut alpha);
            let length = (1.0 + dot(&alpha, &alpha)).sqrt();
            // The fractional parts of multiples of the golden ratio: weights in [1, 2) that no
            // pattern of the data can cancel.
            let weight = (1.0 + (d as f64 * 0.618_033_988_749_895).fract()) / length;
            v[j] += weight;
            for (&k, a) in kept.iter().zip(&alpha) {
                v[k] -= weight * a;
            }
        }
        let length = dot(&v, &v).sqrt();
        Some((v, self.cutoff() / 2.0 * length))
    }

    /// Drops the trailing columns down to the first `q`: their share of `z` joins the residual.
    pub fn truncate(&mut self, q: usize) {
        if q < self.q {
            self.factor = None;
        }
        let w = self.p + 1;
        for i in q..self.q {
            self.rss += self.r[i * w + self.p].powi(2);
        }
        self.q = self.q.min(q);
    }

    /// Adds one equation by Givens rotations: `row[..q]` are its regressors, `row[p]` its
    /// output (the rest is ignored; the row is used as scratch). Returns false when the row
    /// leaves a dependent column neither dependent nor clearly independent: the reduction is
    /// then spoiled and QR must decide.
    pub fn add_row(&mut self, row: &mut [f64]) -> bool {
        self.factor = None;
        let (p, q) = (self.p, self.q);
        for (n, x) in self.norm2[..q].iter_mut().zip(&row[..q]) {
            *n += x * x;
        }
        self.yy += row[p] * row[p];
        self.n_rows += 1;
        self.rotate_in(row)
    }

    /// Rotates `row` (layout as in [`NestedReduction::add_row`]) into the triangle, its
    /// leftover output into the residual; false when it leaves a dependence undecided.
    fn rotate_in(&mut self, row: &mut [f64]) -> bool {
        let (p, q, w) = (self.p, self.q, self.p + 1);
        for i in 0..q {
            let xi = row[i];
            if xi == 0.0 {
                continue;
            }
            if self.dependent[i] {
                // What is left of the row's entry once the kept columns before it are rotated
                // out is the new row's distance from the dependence: at round-off it is the
                // same dependence, clearly above it the column has become independent.
                let sine2 = xi * xi / self.norm2[i];
                if sine2 <= round_off_pivot(self.n_rows, p, self.growth[i]) {
                    // Also under numpy's cut-off, or numpy would keep what is left.
                    if xi.abs() > self.cutoff() / 2.0 {
                        return false;
                    }
                    row[i] = 0.0;
                    continue;
                }
                if sine2 < INDEPENDENT_PIVOT {
                    return false;
                }
                self.dependent[i] = false;
                self.shared = OnceLock::new();
            }
            let rii = self.r[i * w + i];
            let h = rotation_length(rii, xi);
            let (c, s) = (rii / h, xi / h);
            self.r[i * w + i] = h;
            let rotate = |a: &mut f64, b: &mut f64| {
                let (x, y) = (*a, *b);
                *a = c * x + s * y;
                *b = c * y - s * x;
            };
            let (head, tail) = self.r.split_at_mut(i * w + p);
            for (rij, xj) in head[i * w + i + 1..i * w + q].iter_mut().zip(&mut row[i + 1..q]) {
                rotate(rij, xj);
            }
            let (zi, yk) = (&mut tail[0], &mut row[p]);
            rotate(zi, yk);
        }
        self.rss += row[p] * row[p];
        true
    }

    /// The same reduction for another target `y'` of the same regressors and equations, from
    /// `rhs = Φᵀy'` and `yy = y'ᵀy'`: only the target's row of the factor is computed, by the
    /// [`target_row`] of [`NestedReduction::from_gram`] (so the result is the same bit for bit). `None` when
    /// this reduction was not made from a Gram, has already been truncated or taken rows, or
    /// the target's row is not finite.
    pub fn retarget(&self, rhs: &[f64], yy: f64) -> Option<Self> {
        let factor = self.factor.as_ref()?;
        let (p, w) = (self.p, self.p + 1);
        if rhs.len() != p {
            return None;
        }
        let (target, rho) = target_row(factor, rhs, yy)?;
        let mut r = self.r.clone();
        for (i, v) in target.into_iter().enumerate() {
            r[i * w + p] = v;
        }
        Some(Self { r, rss: rho * rho, yy, condition_vertex: Cell::new(None), ..self.clone() })
    }

    /// Solves the current model. `None` when its kept columns are too ill-conditioned for a
    /// triangular solve or, with dependent columns, when an SVD cut-off might drop a kept
    /// direction too: the QR and SVD path decides those. (The sweep takes the basis and the
    /// solve apart, to share the basis between targets.)
    #[cfg(test)]
    pub fn solve(&self) -> Option<NestedSolution> {
        Some(self.solve_in(self.kept_basis()?))
    }

    /// Solves the current model in `basis`: its own [`NestedReduction::kept_basis`], or that of
    /// a reduction of another target with the same regressors and equations (rotations by the
    /// same rows leave both the same triangle), which saves the condition estimate.
    pub fn solve_in(&self, basis: KeptBasis) -> NestedSolution {
        let theta = basis.min_norm_theta(&self.z_kept(&basis.kept));
        let s = quadratic_scale(self.yy, &theta, self.norm2.iter().copied());
        let rss_round_off = gram_round_off(self.n_rows, self.q) * s * s;
        let status = FitStatus::of(basis.kept.len(), self.q, basis.condition);
        let condition = if basis.dependence.is_none() { basis.condition } else { f64::INFINITY };
        let solution = LsSolution::new(theta, status, condition, Factor::Kept(basis));
        NestedSolution { solution, rss: self.rss, rss_round_off }
    }

    fn z_kept(&self, kept: &[usize]) -> Vec<f64> {
        let w = self.p + 1;
        kept.iter().map(|&i| self.r[i * w + self.p]).collect()
    }

    /// The kept columns' triangle, their condition and the dependent columns' coefficients;
    /// `None` where [`NestedReduction::solve`] declines.
    pub fn kept_basis(&self) -> Option<KeptBasis> {
        let (q, w) = (self.q, self.p + 1);
        let kept: Vec<usize> = (0..q).filter(|&j| !self.dependent[j]).collect();
        let nk = kept.len();
        let mut rk = vec![0.0; nk * nk];
        for (a, &i) in kept.iter().enumerate() {
            for (b, &j) in kept.iter().enumerate().skip(a) {
                rk[a * nk + b] = self.r[i * w + j];
            }
        }
        let norm2 = kept.iter().map(|&j| self.norm2[j]);
        let (condition, vertex) = equilibrated_condition(&rk, nk, norm2, self.condition_vertex.get());
        self.condition_vertex.set(Some(vertex));
        // NaN (a singular block) fails this as well.
        if condition.is_nan() || condition > SVD_CONDITION {
            return None;
        }
        let nd = (0..q).filter(|&j| self.dependent[j]).count();
        if nd > 0 && nk > 0 {
            // The SVD keeps every kept direction when the smallest singular value of Φ_K,
            // at least min ‖c_k‖ / (√|K| κ), is far above its cut-off max(N, p) ε σ_max.
            let frobenius = (0..q).map(|j| self.norm2[j]).sum::<f64>().sqrt();
            let smallest = kept.iter().map(|&j| self.norm2[j].sqrt()).fold(f64::INFINITY, f64::min);
            let cutoff = self.n_rows.max(q) as f64 * f64::EPSILON * frobenius;
            if smallest / ((nk as f64).sqrt() * condition) <= 1e3 * cutoff {
                return None;
            }
        }
        let dependence = (nd > 0).then(|| {
            let shared = self.shared.get_or_init(|| {
                // c_j = Σ_k R_kj q_k over the kept k < j, and c_k = Σ R_ik q_i: α = R_KK⁻¹ R_Kj.
                let coordinates = (0..q)
                    .filter(|&j| self.dependent[j])
                    .map(|j| (j, kept.iter().map(|&i| if i < j { self.r[i * w + j] } else { 0.0 }).collect()))
                    .collect();
                Arc::new(Dependence::new(&rk, nk, coordinates))
            });
            (Arc::clone(shared), nd)
        });
        Some(KeptBasis { q, kept, rk, dependence, condition })
    }
}

/// The target's row of the augmented Gram's factor, given the regressors' `factor`: `z = Qᵀy`
/// (unscaled, a dependent column's entry zero) and the residual norm `ρ`. `None` when the
/// target's scale or row is not finite.
fn target_row(factor: &Cholesky, rhs: &[f64], yy: f64) -> Option<(Vec<f64>, f64)> {
    let scale_y = if yy > 0.0 { yy.sqrt() } else { 1.0 };
    if !scale_y.is_finite() {
        return None;
    }
    let mut row: Vec<f64> = rhs.iter().zip(factor.scale()).map(|(b, s)| b / (scale_y * s)).collect();
    factor.solve_lower_kept(&mut row);
    let d = yy / (scale_y * scale_y) - dot(&row, &row);
    if d.is_nan() {
        return None;
    }
    let rho = d.max(0.0).sqrt() * scale_y;
    Some((row.into_iter().map(|v| v * scale_y).collect(), rho))
}

/// A lower bound on the largest singular value of the `p × p` upper triangle `r` (stride
/// `stride`): `‖R v‖` for a unit `v` from a few power iterations on `RᵀR`, which for the
/// strongly correlated columns of lagged signals is close to the truth (and never above it).
fn largest_singular_value_at_least(r: &[f64], stride: usize, p: usize) -> f64 {
    let mut v = vec![1.0 / (p.max(1) as f64).sqrt(); p];
    let mut rv = vec![0.0; p];
    let mut sigma: f64 = 0.0;
    for _ in 0..8 {
        for (i, out) in rv.iter_mut().enumerate() {
            *out = dot(&r[i * stride + i..i * stride + p], &v[i..]);
        }
        sigma = sigma.max(dot(&rv, &rv).sqrt());
        for (j, vj) in v.iter_mut().enumerate() {
            *vj = (0..=j).map(|i| r[i * stride + j] * rv[i]).sum();
        }
        let norm = dot(&v, &v).sqrt();
        if norm.is_nan() || norm <= 0.0 {
            break;
        }
        v.iter_mut().for_each(|x| *x /= norm);
    }
    sigma
}

#[cfg(test)]
mod tests;
