//! One Cholesky factorisation for every symmetric system of the numerics: the Gram of a sweep's
//! nested models, the explained sum of squares of a structure test, the Gauss–Newton steps of a
//! re-identification and the small Woodbury system of a minimum-norm solution.
//!
//! The factor is built column by column, and the caller's rule ([`Pivot`]) decides each pivot:
//! keep it, refuse the factor, or mark the column *dependent*. On a matrix equilibrated to unit
//! diagonal ([`Cholesky::equilibrated`]), a pivot is the squared sine of the angle between a
//! column and the span of the earlier ones, so the rules are unit-free:
//!
//! - [`definite`]: a non-positive pivot refuses the factor;
//! - [`dropping_collinear`]: a pivot at most [`COLLINEAR_PIVOT`] marks the column dependent.
//!
//! A dependent column is factored no further (its column of `L` is zero, its diagonal too), but
//! its row keeps its coordinates on the kept columns, and the factorisation goes on: every
//! leading block of the factor is the factor of that leading block, dependences included.
//!
//! A [`Cholesky`] owns its factor, allocated when it is built. The systems have at most a few
//! dozen columns, and forming them (a Gram over N samples, `O(N p²)`) costs a hundred times and more
//! that allocation, so a caller gains nothing from keeping a workspace across factorisations.

use super::condition::inverse_norm1_estimate;
use super::dot;

/// An equilibrated pivot (squared sine) at most this is a column in the span of the earlier
/// ones, as far as the normal equations can tell: a smaller sine takes the Gram's condition
/// past `1e10` (the regressors' past `1e5`), where the normal equations stop being used.
pub(crate) const COLLINEAR_PIVOT: f64 = 1e-10;

/// What the factorisation does with column `j`, decided from its pivot.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Pivot {
    /// Factor the column: its diagonal is the pivot's root.
    Keep,
    /// The column lies in the span of the earlier ones: leave it out and go on.
    Dependent,
    /// Give up: the factor is not usable.
    Refuse,
}

/// The rule of a definite system: any pivot that is not positive refuses the factor.
pub(crate) fn definite(_: usize, pivot: f64, _: &[f64], _: &[bool]) -> Pivot {
    if pivot > 0.0 { Pivot::Keep } else { Pivot::Refuse }
}

/// The rule of a rank-revealing solve: a pivot at most [`COLLINEAR_PIVOT`] leaves the column
/// out, as a rank-revealing factorisation would.
pub(crate) fn dropping_collinear(_: usize, pivot: f64, _: &[f64], _: &[bool]) -> Pivot {
    if pivot > COLLINEAR_PIVOT { Pivot::Keep } else { Pivot::Dependent }
}

/// In-place lower Cholesky factor of the symmetric `n × n` matrix `a` (row-major, stride `n`; the
/// lower triangle is read and overwritten, the upper triangle is left as it was).
///
/// Before column `j` is factored, `judge(j, pivot, factor, dependent)` decides it, with the
/// factor so far (row `j` holds the column's coordinates on the earlier ones) and which of the
/// earlier columns are dependent. A pivot that is NaN refuses the factor whatever the rule.
/// Returns which columns are dependent, or `None` when refused.
pub(crate) fn factor_in_place(
    a: &mut [f64],
    n: usize,
    mut judge: impl FnMut(usize, f64, &[f64], &[bool]) -> Pivot,
) -> Option<Vec<bool>> {
    let mut dependent = vec![false; n];
    for j in 0..n {
        let row_j = &a[j * n..j * n + j];
        let pivot = a[j * n + j] - dot(row_j, row_j);
        if pivot.is_nan() {
            return None;
        }
        match judge(j, pivot, a, &dependent[..j]) {
            Pivot::Refuse => return None,
            Pivot::Dependent => {
                dependent[j] = true;
                for i in j..n {
                    a[i * n + j] = 0.0;
                }
            }
            Pivot::Keep => {
                let ljj = pivot.sqrt();
                a[j * n + j] = ljj;
                for i in j + 1..n {
                    let (upper, lower) = a.split_at_mut(i * n);
                    let row_j = &upper[j * n..j * n + j];
                    let row_i = &mut lower[..n];
                    row_i[j] = (row_i[j] - dot(&row_i[..j], row_j)) / ljj;
                }
            }
        }
    }
    Some(dependent)
}

/// Solves `L_Kᵀ x = b` over the kept columns of a lower factor with `stride` (entries of
/// dependent columns come out zero); `b.len()` columns.
pub(crate) fn solve_lower_transposed_kept(l: &[f64], stride: usize, dependent: &[bool], b: &mut [f64]) {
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

/// The Cholesky factor of a symmetric matrix `A` equilibrated to unit diagonal, `D⁻¹ A D⁻¹ = L Lᵀ`
/// with `D` the roots of the diagonal: regressors of very different sizes (a gain factor next
/// to a dead time, an input in lb/min next to an output in wt%) do not spoil the pivots, and
/// the pivot rules are unit-free.
#[derive(Debug, Clone)]
pub(crate) struct Cholesky {
    n: usize,
    /// `√a_jj` per column (1 where the diagonal is not positive).
    scale: Vec<f64>,
    /// `n × n` lower factor of the equilibrated matrix, row-major.
    l: Vec<f64>,
    dependent: Vec<bool>,
}

impl Cholesky {
    /// Factors the `n × n` symmetric `a` (row-major; its lower triangle is read) equilibrated,
    /// each pivot decided by `judge` as in [`factor_in_place`]. `None` when refused or a
    /// diagonal entry is not finite.
    pub fn equilibrated(a: &[f64], n: usize, judge: impl FnMut(usize, f64, &[f64], &[bool]) -> Pivot) -> Option<Self> {
        Self::equilibrated_by(n, |i, j| a[i * n + j], judge)
    }

    /// [`Cholesky::equilibrated`] of the matrix whose entry `(i, j)` is `entry(i, j)` (read for
    /// `j ≤ i`), without a row-major copy of it.
    pub fn equilibrated_by(
        n: usize,
        entry: impl Fn(usize, usize) -> f64,
        judge: impl FnMut(usize, f64, &[f64], &[bool]) -> Pivot,
    ) -> Option<Self> {
        let scale: Vec<f64> = (0..n).map(|j| equilibrating_scale(entry(j, j))).collect();
        if scale.iter().any(|s| !s.is_finite()) {
            return None;
        }
        let mut l = vec![0.0; n * n];
        for i in 0..n {
            for j in 0..=i {
                l[i * n + j] = entry(i, j) / (scale[i] * scale[j]);
            }
        }
        let dependent = factor_in_place(&mut l, n, judge)?;
        Some(Self { n, scale, l, dependent })
    }

    /// `√a_jj` per column (1 where the diagonal is not positive): `D`.
    pub fn scale(&self) -> &[f64] {
        &self.scale
    }

    /// The lower factor of the equilibrated matrix, row-major `n × n`; a dependent column is
    /// zero.
    pub fn factor(&self) -> &[f64] {
        &self.l
    }

    /// The columns marked dependent.
    pub fn dependent(&self) -> &[bool] {
        &self.dependent
    }

    /// Solves `L x = b` in place over the kept columns for an equilibrated `b` (already divided
    /// by `D`); a dependent column's entry comes out zero. `b` may be a leading part.
    pub fn solve_lower_kept(&self, b: &mut [f64]) {
        let (n, l) = (self.n, &self.l);
        for k in 0..b.len().min(n) {
            b[k] = if self.dependent[k] { 0.0 } else { (b[k] - dot(&b[..k], &l[k * n..k * n + k])) / l[k * n + k] };
        }
    }

    /// Solves `A x = b` in place, leaving the dependent columns out (their entries are zero): the
    /// exact solution when none is dependent.
    pub fn solve(&self, b: &mut [f64]) {
        for (v, s) in b.iter_mut().zip(&self.scale) {
            *v /= s;
        }
        self.solve_lower_kept(b);
        solve_lower_transposed_kept(&self.l, self.n, &self.dependent, b);
        for (v, s) in b.iter_mut().zip(&self.scale) {
            *v /= s;
        }
    }

    /// `A⁻¹` (dependent columns left out: their rows and columns are zero), row-major.
    pub fn inverse(&self) -> Vec<f64> {
        let n = self.n;
        let mut inverse = vec![0.0; n * n];
        for c in 0..n {
            let mut e = vec![0.0; n];
            e[c] = 1.0;
            self.solve(&mut e);
            for (r, v) in e.into_iter().enumerate() {
                inverse[r * n + c] = v;
            }
        }
        inverse
    }

    /// Hager's estimate of the 1-norm condition of the kept columns' block of the equilibrated
    /// `a` (the matrix this was factored from).
    pub fn kept_condition(&self, a: &[f64]) -> f64 {
        let n = self.n;
        let kept: Vec<usize> = (0..n).filter(|&j| !self.dependent[j]).collect();
        let nk = kept.len();
        if nk == 0 {
            return 1.0;
        }
        let mut lk = vec![0.0; nk * nk];
        for (x, &i) in kept.iter().enumerate() {
            for (y, &j) in kept.iter().enumerate().take(x + 1) {
                lk[x * nk + y] = self.l[i * n + j];
            }
        }
        let entry = |i: usize, j: usize| {
            let (i, j) = if i >= j { (i, j) } else { (j, i) };
            a[i * n + j] / (self.scale[i] * self.scale[j])
        };
        let norm1 = kept.iter().map(|&j| kept.iter().map(|&i| entry(i, j).abs()).sum::<f64>()).fold(0.0, f64::max);
        let solve = |x: &mut [f64]| {
            super::triangular::solve_lower(&lk, nk, nk, x);
            super::triangular::solve_lower_transposed(&lk, nk, nk, x);
        };
        norm1 * inverse_norm1_estimate(nk, None, solve, solve).0
    }
}

/// `√s` for a positive diagonal entry `s`, else 1 (a zero column stays zero).
fn equilibrating_scale(square: f64) -> f64 {
    if square > 0.0 { square.sqrt() } else { 1.0 }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spd(n: usize) -> Vec<f64> {
        // A Hilbert-like but well-conditioned symmetric positive definite matrix.
        let mut a = vec![0.0; n * n];
        for i in 0..n {
            for j in 0..n {
                a[i * n + j] = 1.0 / (1.0 + (i as f64 - j as f64).abs()) + if i == j { n as f64 } else { 0.0 };
            }
        }
        a
    }

    fn matvec(a: &[f64], n: usize, x: &[f64]) -> Vec<f64> {
        (0..n).map(|i| dot(&a[i * n..(i + 1) * n], x)).collect()
    }

    #[test]
    fn cholesky_solves_a_symmetric_positive_definite_system() {
        let n = 6;
        // Rows and columns of very different sizes, which equilibration takes out.
        let sizes: Vec<f64> = (0..n).map(|i| 10f64.powi(3 * i as i32 - 6)).collect();
        let a: Vec<f64> = spd(n).iter().enumerate().map(|(k, v)| v * sizes[k / n] * sizes[k % n]).collect();
        let x_true: Vec<f64> = (0..n).map(|i| (i as f64 - 2.5) / sizes[i]).collect();
        let b = matvec(&a, n, &x_true);
        let cholesky = Cholesky::equilibrated(&a, n, definite).expect("definite");
        let mut x = b.clone();
        cholesky.solve(&mut x);
        for (xi, ti) in x.iter().zip(&x_true) {
            assert!((xi - ti).abs() < 1e-12 * ti.abs(), "{xi} vs {ti}");
        }
        let inverse = cholesky.inverse();
        for (i, row) in inverse.chunks(n).enumerate() {
            assert!((dot(row, &b) - x_true[i]).abs() < 1e-12 * x_true[i].abs());
        }
    }

    #[test]
    fn a_definite_factor_is_refused_at_a_repeated_column() {
        // Column 2 repeats column 1, so the third pivot is zero.
        let a = vec![2.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0];
        let mut judged = Vec::new();
        let rule = |j: usize, pivot: f64, l: &[f64], d: &[bool]| {
            judged.push(j);
            definite(j, pivot, l, d)
        };
        assert!(factor_in_place(&mut a.clone(), 3, rule).is_none());
        assert_eq!(judged, [0, 1, 2]);
    }

    #[test]
    fn a_collinear_column_is_left_out_and_the_factor_goes_on() {
        // Columns x, 2x and y of a Gram: the second is dependent, the third is kept.
        let (x, y) = ([1.0, 2.0, 0.5, -1.0], [0.3, -1.0, 2.0, 1.0]);
        let columns = [x, x.map(|v| 2.0 * v), y];
        let a: Vec<f64> = (0..9).map(|k| dot(&columns[k / 3], &columns[k % 3])).collect();
        let cholesky = Cholesky::equilibrated(&a, 3, dropping_collinear).expect("never refuses");
        assert_eq!(cholesky.dependent(), [false, true, false]);
        // The solve of a target in the span of x and y gives the basic solution on them.
        let b: Vec<f64> =
            (0..3).map(|i| dot(&columns[i], &x.iter().zip(&y).map(|(a, b)| 2.0 * a - b).collect::<Vec<_>>())).collect();
        let mut theta = b.clone();
        cholesky.solve(&mut theta);
        let want = [2.0, 0.0, -1.0];
        assert!(theta.iter().zip(&want).all(|(t, w)| (t - w).abs() < 1e-12), "{theta:?}");
        assert!(cholesky.kept_condition(&a).is_finite());
    }
}
