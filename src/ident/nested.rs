//! Nested least squares from one Gram matrix, exact rank deficiency included.
//!
//! The Gram matrix of the largest model, augmented by `Φᵀy` and `yᵀy`, is factored by an
//! equilibrated Cholesky in the nested column order. A column whose pivot (the squared sine of
//! its angle to the span of the columns before it) is at round-off level lies in that span: it
//! is marked *dependent* and factored no further, but its coordinates on the kept columns stay
//! in its column of `R`. Because the order is nested, every smaller model drops the same
//! columns, and its reduction is the leading block of the largest one's.
//!
//! For a model with dependent columns, every column is `c_j = Σ_k T_jk c_k` over the kept ones
//! (`T` is the identity on kept rows and the dependence coefficients `α_j` on the others), so
//! `Φθ = Φ_K Tᵀθ` and the least-squares solutions are the `θ` with `Tᵀθ = x` for the kept
//! solution `x`. The shortest of them, numpy's `lstsq` answer on exactly dependent columns, is
//! `θ = T (TᵀT)⁻¹ x`: `O(p² · min(nullity, rank))` and no SVD. A pivot that is small but above
//! round-off (near, not exact, dependence) is ambiguous: the reduction then refuses, and the
//! caller takes the QR and SVD path, whose cut-off decides.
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

use super::dense;
use super::gram::ROW_BLOCK;
use super::lsq::{Factor, FitStatus, GRAM_CONDITION_LIMIT, ILL_CONDITIONED, LsSolution, SVD_CONDITION, Triangular};
use std::cell::Cell;
use std::sync::{Arc, OnceLock};

/// A kept column's pivot is at least this (the normal equations are used only for regressors
/// of condition up to `√GRAM_CONDITION_LIMIT`); a smaller one above round-off is ambiguous.
const INDEPENDENT_PIVOT: f64 = 1.0 / GRAM_CONDITION_LIMIT;

/// The margin of [`gram_round_off`] over its model of independent rounding errors, which
/// leaves out the constants of each step.
const ROUND_OFF_UNITS: f64 = 16.0;

/// The relative round-off `γ` of a quadratic form in a Gram of `p` columns over `n_rows`:
/// `yᵀy − 2θᵀΦᵀy + θᵀΦᵀΦθ` is known to `γ s²` with [`quadratic_scale`] `s`.
///
/// A Gram entry is summed over blocks of [`ROW_BLOCK`] rows, the blocks then added, and within
/// a block in running sums no longer than [`dense::DOT_LANES`] partial sums of the block's
/// rows would be (a dot product's lanes, or `gram::lagged_dots`'s chains and sub-block
/// totals): its rounding errors grow like the square root of the terms per partial sum plus
/// that of the number of blocks, not like `√N`; the lag recursion, the factorisation and the
/// form itself add sums of about `p` terms, `√p` more.
pub(crate) fn gram_round_off(n_rows: usize, p: usize) -> f64 {
    let n = n_rows as f64;
    let per_lane = (n.min(ROW_BLOCK as f64) / dense::DOT_LANES as f64).sqrt();
    let blocks = (n / ROW_BLOCK as f64).sqrt();
    ROUND_OFF_UNITS * f64::EPSILON * (per_lane + blocks + (p as f64 + 1.0).sqrt())
}

/// `s = ‖y‖ + (Σ θ_j² ‖φ_j‖²)^½`, the scale of `‖y − Φθ‖²`'s round-off in the Gram form.
///
/// Each Gram entry's error is about `γ ‖φ_i‖ ‖φ_j‖`; were all of them aligned, the form's
/// error would reach `γ (‖y‖ + Σ |θ_j| ‖φ_j‖)²`, but rounding errors are independent and add
/// in quadrature (Higham's rule of thumb), which the ℓ2 sum states. Measured errors lie one to
/// four orders of magnitude below `γ s²`.
pub(crate) fn quadratic_scale(yy: f64, theta: &[f64], norm2: impl Iterator<Item = f64>) -> f64 {
    yy.sqrt() + theta.iter().zip(norm2).map(|(t, n)| t * t * n).sum::<f64>().sqrt()
}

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
    /// From a Gram: its equilibrated factor and scaling, which another target of the same
    /// regressors reuses ([`NestedReduction::retarget`]).
    factor: Option<Arc<GramFactor>>,
}

/// The equilibrated lower factor of the regressors' Gram (row-major, stride `p + 1`, the
/// target's row not included) and the columns' scales.
#[derive(Debug)]
struct GramFactor {
    l: Vec<f64>,
    scale: Vec<f64>,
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
        let scale_of = |square: f64| if square > 0.0 { square.sqrt() } else { 1.0 };
        let mut scale: Vec<f64> = (0..p).map(|j| scale_of(gram[j * p + j])).collect();
        scale.push(scale_of(yy));
        if scale.iter().any(|s| !s.is_finite()) {
            return None;
        }
        // The equilibrated augmented Gram, lower triangle; overwritten by its factor.
        let mut l = vec![0.0; w * w];
        for i in 0..w {
            for j in 0..=i {
                let m = match (i == p, j == p) {
                    (false, _) => gram[i * p + j],
                    (true, false) => rhs[j],
                    (true, true) => yy,
                };
                l[i * w + j] = m / (scale[i] * scale[j]);
            }
        }
        let equilibrated = l.clone();
        let mut dependent = vec![false; p];
        let mut growth = vec![0.0; p];
        for j in 0..w {
            for k in 0..j {
                let (upper, lower) = l.split_at_mut(j * w);
                let row_j = &mut lower[..w];
                row_j[k] = if dependent[k] {
                    0.0
                } else {
                    (row_j[k] - dense::dot(&row_j[..k], &upper[k * w..k * w + k])) / upper[k * w + k]
                };
            }
            let row_j = &l[j * w..j * w + j];
            let d = l[j * w + j] - dense::dot(row_j, row_j);
            if d.is_nan() {
                return None;
            }
            if j == p {
                l[j * w + j] = d.max(0.0).sqrt();
            } else if d > INDEPENDENT_PIVOT {
                l[j * w + j] = d.sqrt();
            } else {
                // β = L_K⁻ᵀ l_j, the column's equilibrated coordinates on the kept columns.
                let mut beta = row_j.to_vec();
                solve_lower_transposed_kept(&l, w, &dependent[..j], &mut beta);
                let g = (1.0 + beta.iter().map(|b| b.abs()).sum::<f64>()).powi(2);
                if d > round_off_pivot(n_rows, p, g) {
                    return None;
                }
                dependent[j] = true;
                growth[j] = g;
                l[j * w + j] = 0.0;
            }
        }
        if kept_condition(&equilibrated, &l, w, &dependent) > GRAM_CONDITION_LIMIT {
            return None;
        }
        // D Ḡ D = L Lᵀ with D = diag(1/scale), so Ḡ = RᵀR with R = Lᵀ D⁻¹.
        let mut r = vec![0.0; w * w];
        for i in 0..w {
            for j in i..w {
                r[i * w + j] = l[j * w + i] * scale[j];
            }
        }
        let rho = r[w * w - 1];
        r[w * w - 1] = 0.0;
        let norm2 = (0..p).map(|j| gram[j * p + j]).collect();
        let sigma_max = largest_singular_value_at_least(&r, w, p);
        l.truncate(p * w);
        scale.truncate(p);
        Some(Self {
            p,
            r,
            rss: rho * rho,
            yy,
            norm2,
            dependent,
            growth,
            n_rows,
            q: p,
            shared: OnceLock::new(),
            sigma_max,
            condition_vertex: Cell::new(None),
            factor: Some(Arc::new(GramFactor { l, scale })),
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
            dense::solve_upper(&rk, nk, nk, &mut beta);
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
            dense::solve_upper(&rk, nk, nk, &mut alpha);
            let length = (1.0 + dense::dot(&alpha, &alpha)).sqrt();
            // The fractional parts of multiples of the golden ratio: weights in [1, 2) that no
            // pattern of the data can cancel.
            let weight = (1.0 + (d as f64 * 0.618_033_988_749_895).fract()) / length;
            v[j] += weight;
            for (&k, a) in kept.iter().zip(&alpha) {
                v[k] -= weight * a;
            }
        }
        let length = dense::dot(&v, &v).sqrt();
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
            let h = dense::rotation_length(rii, xi);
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
    /// `rhs = Φᵀy'` and `yy = y'ᵀy'`: only the target's row of the factor is computed, exactly as
    /// [`NestedReduction::from_gram`] would (so the result is the same bit for bit). `None` when
    /// this reduction was not made from a Gram, has already been truncated or taken rows, or
    /// the target's row is not finite.
    pub fn retarget(&self, rhs: &[f64], yy: f64) -> Option<Self> {
        let factor = self.factor.as_ref()?;
        let (p, w) = (self.p, self.p + 1);
        if rhs.len() != p {
            return None;
        }
        let scale_y = if yy > 0.0 { yy.sqrt() } else { 1.0 };
        if !scale_y.is_finite() {
            return None;
        }
        let l = &factor.l;
        let mut row: Vec<f64> = (0..w)
            .map(|k| if k < p { rhs[k] / (scale_y * factor.scale[k]) } else { yy / (scale_y * scale_y) })
            .collect();
        for k in 0..p {
            row[k] = if self.dependent[k] {
                0.0
            } else {
                (row[k] - dense::dot(&row[..k], &l[k * w..k * w + k])) / l[k * w + k]
            };
        }
        let d = row[p] - dense::dot(&row[..p], &row[..p]);
        if d.is_nan() {
            return None;
        }
        let mut r = self.r.clone();
        for i in 0..p {
            r[i * w + p] = row[i] * scale_y;
        }
        let rho = d.max(0.0).sqrt() * scale_y;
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
        let status = basis.status();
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

/// The kept columns of a model: their triangle `R_KK` and, per dependent column, its
/// coefficients `α_j` on them (`c_j = Σ_k α_jk c_k`).
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct KeptBasis {
    q: usize,
    kept: Vec<usize>,
    /// `|K| × |K|` upper triangular, row-major.
    rk: Vec<f64>,
    /// The dependent columns' coefficients, shared by every order of a sweep, and how many of
    /// them (the leading ones) this model has.
    dependence: Option<(Arc<Dependence>, usize)>,
    /// Condition estimate of the equilibrated kept columns.
    condition: f64,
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
    fn new(rk: &[f64], n_kept: usize, coordinates: Vec<(usize, Vec<f64>)>) -> Self {
        let nd = coordinates.len();
        let mut alpha = vec![0.0; nd * n_kept];
        let mut dependent = Vec::with_capacity(nd);
        for (d, (j, mut column)) in coordinates.into_iter().enumerate() {
            dense::solve_upper(rk, n_kept, n_kept, &mut column);
            alpha[d * n_kept..(d + 1) * n_kept].copy_from_slice(&column);
            dependent.push(j);
        }
        let mut woodbury = vec![0.0; nd * nd];
        for i in 0..nd {
            for j in 0..=i {
                let v = dense::dot(&alpha[i * n_kept..(i + 1) * n_kept], &alpha[j * n_kept..(j + 1) * n_kept]);
                woodbury[i * nd + j] = v + if i == j { 1.0 } else { 0.0 };
            }
        }
        let factored = dense::cholesky_in_place(&mut woodbury, nd, 0.0);
        debug_assert_eq!(factored, nd, "I + AAᵀ has every eigenvalue at least 1");
        Self { dependent, alpha, n_kept, woodbury }
    }

    fn alpha(&self, d: usize, nk: usize) -> &[f64] {
        &self.alpha[d * self.n_kept..d * self.n_kept + nk]
    }

    /// `x ← (TᵀT)⁻¹ x = (I + AᵀA)⁻¹ x = x − Aᵀ (I + AAᵀ)⁻¹ A x` (Woodbury) for the model with
    /// the first `nd` dependent and the first `x.len()` kept columns.
    fn apply_min_norm(&self, nd: usize, x: &mut [f64]) {
        let nk = x.len();
        let mut v: Vec<f64> = (0..nd).map(|d| dense::dot(self.alpha(d, nk), x)).collect();
        let stride = self.dependent.len();
        dense::solve_lower(&self.woodbury, stride, nd, &mut v);
        dense::solve_lower_transposed(&self.woodbury, stride, nd, &mut v);
        for (d, vd) in v.iter().enumerate() {
            for (xk, a) in x.iter_mut().zip(self.alpha(d, nk)) {
                *xk -= a * vd;
            }
        }
    }
}

impl KeptBasis {
    fn status(&self) -> FitStatus {
        if self.dependence.is_some() {
            FitStatus::RankDeficient { rank: self.kept.len() }
        } else if self.condition > ILL_CONDITIONED {
            FitStatus::IllConditioned
        } else {
            FitStatus::Solved
        }
    }

    /// `θ = T (TᵀT)⁻¹ x` for the kept solution `x` of `R_KK x = z_K`.
    fn min_norm_theta(&self, z_kept: &[f64]) -> Vec<f64> {
        let nk = self.kept.len();
        let mut x = z_kept.to_vec();
        dense::solve_upper(&self.rk, nk, nk, &mut x);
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
                theta[dependence.dependent[d]] = dense::dot(dependence.alpha(d, x.len()), x);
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
            dense::solve_upper(&self.rk, nk, nk, &mut e);
            self.apply_min_norm(&mut e);
            for (i, v) in self.expand(&e).into_iter().enumerate() {
                b[i * nk + c] = v;
            }
        }
        let mut out = vec![0.0; q * q];
        for i in 0..q {
            for j in 0..=i {
                let v = dense::dot(&b[i * nk..(i + 1) * nk], &b[j * nk..(j + 1) * nk]);
                out[i * q + j] = v;
                out[j * q + i] = v;
            }
        }
        out
    }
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
            *out = dense::dot(&r[i * stride + i..i * stride + p], &v[i..]);
        }
        sigma = sigma.max(dense::dot(&rv, &rv).sqrt());
        for (j, vj) in v.iter_mut().enumerate() {
            *vj = (0..=j).map(|i| r[i * stride + j] * rv[i]).sum();
        }
        let norm = dense::dot(&v, &v).sqrt();
        if norm.is_nan() || norm <= 0.0 {
            break;
        }
        v.iter_mut().for_each(|x| *x /= norm);
    }
    sigma
}

/// Solves `L_Kᵀ x = b` over the kept columns of a lower factor with `stride` (entries of
/// dependent columns are left at zero); `b.len()` columns.
fn solve_lower_transposed_kept(l: &[f64], stride: usize, dependent: &[bool], b: &mut [f64]) {
    for i in (0..b.len()).rev() {
        if dependent[i] {
            b[i] = 0.0;
            continue;
        }
        b[i] /= l[i * stride + i];
        let xi = b[i];
        for (k, bk) in b[..i].iter_mut().enumerate() {
            *bk -= l[i * stride + k] * xi;
        }
    }
}

/// Hager's condition estimate of the kept block of the equilibrated Gram `m` (lower triangle,
/// unit diagonal) from its factor `l`, both with `stride`, as the full-rank path always did.
fn kept_condition(m: &[f64], l: &[f64], stride: usize, dependent: &[bool]) -> f64 {
    let kept: Vec<usize> = (0..dependent.len()).filter(|&j| !dependent[j]).collect();
    let nk = kept.len();
    if nk == 0 {
        return 1.0;
    }
    let mut lk = vec![0.0; nk * nk];
    for (a, &i) in kept.iter().enumerate() {
        for (b, &j) in kept.iter().enumerate().take(a + 1) {
            lk[a * nk + b] = l[i * stride + j];
        }
    }
    let entry = |i: usize, j: usize| if i >= j { m[i * stride + j] } else { m[j * stride + i] };
    let norm1 = kept.iter().map(|&j| kept.iter().map(|&i| entry(i, j).abs()).sum::<f64>()).fold(0.0, f64::max);
    let solve = |x: &mut [f64]| {
        dense::solve_lower(&lk, nk, nk, x);
        dense::solve_lower_transposed(&lk, nk, nk, x);
    };
    norm1 * dense::inverse_norm1_estimate(nk, None, solve, solve).0
}

/// Hager's condition estimate of an upper triangle `r` (`n × n`) with its columns scaled to
/// unit norm (`norm2` their squared norms): the regressors' condition, free of units. The
/// scaling `D` is applied in the solves (`(RD)⁻¹ = D⁻¹R⁻¹`), not to a copy of `r`. `start` and
/// the vertex returned are as in [`dense::inverse_norm1_estimate`].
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
    let (inverse_norm1, vertex) = dense::inverse_norm1_estimate(
        n,
        start,
        |x| {
            dense::solve_upper(r, n, n, x);
            x.iter_mut().zip(&norm).for_each(|(v, c)| *v *= c);
        },
        |x| {
            x.iter_mut().zip(&norm).for_each(|(v, c)| *v *= c);
            dense::solve_upper_transposed(r, n, n, x);
        },
    );
    (norm1 * inverse_norm1, vertex)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ident::lsq::solve_qr;
    use crate::ident::orders::{Column, fill_row};

    /// Columns `signal ≥ 1` at lag 0 against `series[0]`.
    fn columns(n: usize) -> Vec<Column> {
        (1..=n).map(|signal| Column { signal, lag: 0, sign: 1.0 }).collect()
    }

    /// The Gram, `Φᵀy` and `yᵀy` of `columns` over `rows`, summed directly.
    fn statistics(cols: &[Column], series: &[&[f64]], rows: std::ops::Range<usize>) -> (Vec<f64>, Vec<f64>, f64) {
        let p = cols.len();
        let (mut gram, mut rhs, mut yy) = (vec![0.0; p * p], vec![0.0; p], 0.0);
        let mut phi = vec![0.0; p];
        for k in rows {
            fill_row(cols, series, k, &mut phi);
            for i in 0..p {
                rhs[i] += phi[i] * series[0][k];
                for j in 0..p {
                    gram[i * p + j] += phi[i] * phi[j];
                }
            }
            yy += series[0][k] * series[0][k];
        }
        (gram, rhs, yy)
    }

    fn assert_same_fit(got: &LsSolution, want: &LsSolution, tol: f64) {
        assert_eq!(got.status, want.status);
        for (a, b) in got.theta.iter().zip(&want.theta) {
            assert!((a - b).abs() <= tol * (1.0 + b.abs()), "{:?} vs {:?}", got.theta, want.theta);
        }
        let (gi, wi) = (got.factor.inverse_gram(got.theta.len()), want.factor.inverse_gram(want.theta.len()));
        assert!((gi - &wi).abs().max() <= tol * (1.0 + wi.abs().max()), "pseudo-inverses differ");
    }

    /// A varying input, a constant one, the same constant scaled by −1/10 (the paper's r2 on its
    /// identification half) and a copy of the first: two exactly dependent columns and one
    /// proportional one.
    fn dependent_data(n: usize) -> Vec<Vec<f64>> {
        let x: Vec<f64> = (0..n).map(|k| (k as f64 * 0.37).sin() + 0.2 * (k as f64 * 1.3).cos()).collect();
        let c = vec![3.0; n];
        let c2: Vec<f64> = c.iter().map(|v| -v / 10.0).collect();
        let y: Vec<f64> = (0..n).map(|k| 0.8 * x[k] + 0.1 * c[k] + 1e-3 * (k as f64 * 2.1).sin()).collect();
        vec![y, x.clone(), c, c2, x]
    }

    #[test]
    fn exactly_dependent_columns_get_numpys_minimum_norm_solution_without_an_svd() {
        let data = dependent_data(200);
        let series: Vec<&[f64]> = data.iter().map(Vec::as_slice).collect();
        let cols = columns(4);
        let (gram, rhs, yy) = statistics(&cols, &series, 0..200);
        let reduction = NestedReduction::from_gram(&gram, &rhs, yy, 200).expect("dependence is exact");
        let fit = reduction.solve().expect("the kept columns are well conditioned");
        let reference = solve_qr(&cols, &series, 0..200);
        assert_eq!(fit.solution.status, FitStatus::RankDeficient { rank: 2 });
        assert_same_fit(&fit.solution, &reference, 1e-10);
        // A coefficient splits over dependent columns as their sizes: x's 0.8 in halves, and the
        // constant's between 3 and −0.3 so that θ₃ = −θ₂ / 10.
        let t = &fit.solution.theta;
        assert!((t[2] + t[1] / 10.0).abs() < 1e-12 && (t[0] - t[3]).abs() < 1e-12, "{t:?}");
        assert!((t[0] - 0.4).abs() < 1e-3, "{t:?}");
        assert!((fit.rss - reference_rss(&data, t)).abs() < 1e-12);
    }

    fn reference_rss(data: &[Vec<f64>], theta: &[f64]) -> f64 {
        (0..data[0].len())
            .map(|k| {
                let fit: f64 = theta.iter().enumerate().map(|(j, t)| t * data[j + 1][k]).sum();
                (data[0][k] - fit).powi(2)
            })
            .sum()
    }

    #[test]
    fn leading_blocks_drop_the_same_columns_as_separate_reductions() {
        let data = dependent_data(120);
        let series: Vec<&[f64]> = data.iter().map(Vec::as_slice).collect();
        let cols = columns(4);
        let (gram, rhs, yy) = statistics(&cols, &series, 0..120);
        let mut nested = NestedReduction::from_gram(&gram, &rhs, yy, 120).expect("dependence is exact");
        for q in (1..=4).rev() {
            nested.truncate(q);
            let got = nested.solve().expect("well conditioned kept columns");
            assert_same_fit(&got.solution, &solve_qr(&cols[..q], &series, 0..120), 1e-10);
        }
    }

    /// Rows added by Givens either keep a dependence (at round-off it stays) or break it (the
    /// column gets its own pivot), and the result is that of a QR of all the rows.
    #[test]
    fn early_rows_keep_or_break_a_dependence_as_a_qr_of_all_rows_would() {
        for break_it in [false, true] {
            let mut data = dependent_data(150);
            if break_it {
                // Before row 20 the "constant" setpoint was elsewhere.
                data[2][..20].fill(-1.0);
            }
            let series: Vec<&[f64]> = data.iter().map(Vec::as_slice).collect();
            let cols = columns(3);
            let (gram, rhs, yy) = statistics(&cols, &series, 20..150);
            let mut reduction = NestedReduction::from_gram(&gram, &rhs, yy, 130).expect("exact on rows 20..");
            let mut row = vec![0.0; 4];
            for k in 0..20 {
                fill_row(&cols, &series, k, &mut row[..3]);
                row[3] = series[0][k];
                assert!(reduction.add_row(&mut row), "row {k} is decided");
            }
            let got = reduction.solve().expect("well conditioned").solution;
            let want = solve_qr(&cols, &series, 0..150);
            let rank = if break_it { 3 } else { 2 };
            assert_eq!(want.status == FitStatus::RankDeficient { rank: 2 }, !break_it);
            assert_eq!(got.status == FitStatus::RankDeficient { rank }, !break_it, "{:?}", got.status);
            assert_same_fit(&got, &want, 1e-9);
        }
    }

    /// The dependence coefficients are shared down the orders; a row that then breaks a
    /// dependence must not leave the next solve with the stale ones.
    #[test]
    fn a_dependence_broken_after_a_solve_is_not_reused() {
        let mut data = dependent_data(150);
        data[3][..10].fill(0.7);
        let series: Vec<&[f64]> = data.iter().map(Vec::as_slice).collect();
        let cols = columns(4);
        let (gram, rhs, yy) = statistics(&cols, &series, 10..150);
        let mut reduction = NestedReduction::from_gram(&gram, &rhs, yy, 140).expect("exact on rows 10..");
        let before = reduction.solve().expect("well conditioned").solution;
        assert_same_fit(&before, &solve_qr(&cols, &series, 10..150), 1e-10);
        // Rows where c2 is not −c1/10: it becomes independent, the copy of x stays dependent
        // (stale coefficients would put the copy's α on c2).
        let mut row = vec![0.0; 5];
        for k in 0..10 {
            fill_row(&cols, &series, k, &mut row[..4]);
            row[4] = series[0][k];
            assert!(reduction.add_row(&mut row), "row {k} is decided");
        }
        let after = reduction.solve().expect("well conditioned").solution;
        assert_eq!(after.status, FitStatus::RankDeficient { rank: 3 });
        assert_same_fit(&after, &solve_qr(&cols, &series, 0..150), 1e-9);
    }

    /// `‖Φ v‖` over `rows`, summed directly.
    fn residual_of(v: &[f64], cols: &[Column], series: &[&[f64]], rows: std::ops::Range<usize>) -> f64 {
        let mut phi = vec![0.0; cols.len()];
        rows.map(|k| {
            fill_row(cols, series, k, &mut phi);
            dense::dot(&phi, v).powi(2)
        })
        .sum::<f64>()
        .sqrt()
    }

    /// A copy of x off by a part in 10⁹ looks exactly dependent in the Gram (its pivot is 1e-18)
    /// but not on the data, where numpy keeps it: the null-vector check tells them apart.
    #[test]
    fn the_data_tell_an_exact_dependence_from_one_the_gram_cannot_resolve() {
        for offset in [0.0, 1e-9] {
            let mut data = dependent_data(200);
            for (k, v) in data[4].iter_mut().enumerate() {
                *v += offset * (k as f64 * 0.9).cos();
            }
            let series: Vec<&[f64]> = data.iter().map(Vec::as_slice).collect();
            let cols = columns(4);
            let (gram, rhs, yy) = statistics(&cols, &series, 0..200);
            let reduction = NestedReduction::from_gram(&gram, &rhs, yy, 200).expect("both look exact in the Gram");
            let (v, bound) = reduction.null_combination().expect("dependent columns");
            let holds = residual_of(&v, &cols, &series, 0..200) <= bound;
            assert_eq!(holds, offset == 0.0, "offset {offset}");
        }
    }

    /// From a QR triangle, exactly dependent columns are dropped and the rest solved as the
    /// SVD path solves them; a near dependence (a part in 10⁹) is kept, as numpy keeps it.
    #[test]
    fn a_qr_triangle_resolves_dependences_at_the_precision_of_the_data() {
        for offset in [0.0, 1e-9] {
            let mut data = dependent_data(200);
            for (k, v) in data[4].iter_mut().enumerate() {
                *v += offset * (k as f64 * 0.9).cos();
            }
            let series: Vec<&[f64]> = data.iter().map(Vec::as_slice).collect();
            let cols = columns(4);
            let triangle = crate::ident::lsq::augmented_qr(&cols, &series, 0..200);
            let reduction = NestedReduction::from_triangle(triangle, 4, 200).expect("decided by QR");
            let got = reduction.solve().expect("well enough conditioned").solution;
            let want = solve_qr(&cols, &series, 0..200);
            let rank = if offset == 0.0 { 2 } else { 3 };
            assert_eq!(got.status, FitStatus::RankDeficient { rank }, "offset {offset}");
            assert_eq!(got.status, want.status, "offset {offset}");
            // A dependence this weak leaves its split to κ ε ≈ 1e-7; the exact one is tight.
            assert_same_fit(&got, &want, if offset == 0.0 { 1e-10 } else { 1e-6 });
        }
    }

    #[test]
    fn a_nearly_dependent_column_is_left_to_the_qr_path() {
        let mut data = dependent_data(100);
        // The copy of x differs by a part in 10⁶: neither round-off nor independent enough.
        for (k, v) in data[4].iter_mut().enumerate() {
            *v += 1e-6 * (k as f64 * 0.9).cos();
        }
        let series: Vec<&[f64]> = data.iter().map(Vec::as_slice).collect();
        let cols = vec![Column { signal: 1, lag: 0, sign: 1.0 }, Column { signal: 4, lag: 0, sign: 1.0 }];
        let (gram, rhs, yy) = statistics(&cols, &series, 0..100);
        assert!(NestedReduction::from_gram(&gram, &rhs, yy, 100).is_none());
    }

    #[test]
    fn a_zero_column_is_dependent_and_gets_a_zero_parameter() {
        let data =
            [(0..30).map(|k| 2.0 * k as f64).collect::<Vec<f64>>(), (0..30).map(|k| k as f64).collect(), vec![0.0; 30]];
        let series: Vec<&[f64]> = data.iter().map(Vec::as_slice).collect();
        let cols = columns(2);
        let (gram, rhs, yy) = statistics(&cols, &series, 0..30);
        let fit =
            NestedReduction::from_gram(&gram, &rhs, yy, 30).expect("a zero column is exact").solve().expect("solved");
        assert_eq!(fit.solution.status, FitStatus::RankDeficient { rank: 1 });
        assert!((fit.solution.theta[0] - 2.0).abs() < 1e-12 && fit.solution.theta[1] == 0.0);
        assert!(fit.rss.abs() < 1e-18 && fit.rss_round_off > 0.0);
    }
}
