//! Small dense kernels for least squares: Cholesky that reports where it broke down, triangular
//! solves on leading blocks, Hager's 1-norm condition estimate and a Givens QR that takes one
//! regressor row at a time.
//!
//! Matrices are flat, row-major, with an explicit `stride` so that the leading `n × n` block of a
//! larger factor can be used in place: the sweep factors the largest model once and solves every
//! smaller nested model on a leading block.

/// In-place lower Cholesky factor of the symmetric `n × n` matrix `a` (row-major, stride `n`;
/// the lower triangle is read and overwritten, the upper triangle is left as it was).
///
/// Stops at the first pivot that is not larger than `pivot_floor` and returns how many columns
/// were factored: the leading `j × j` block is a valid factor even when `j < n`. On a unit
/// diagonal matrix a pivot is the squared sine of the angle between a column and the span of the
/// previous ones, so a floor of `1/limit` refuses blocks whose condition exceeds `limit`.
pub(crate) fn cholesky_in_place(a: &mut [f64], n: usize, pivot_floor: f64) -> usize {
    for j in 0..n {
        let row_j = &mut a[j * n..(j + 1) * n];
        let d = row_j[j] - dot(&row_j[..j], &row_j[..j]);
        if d.is_nan() || d <= pivot_floor {
            return j;
        }
        let ljj = d.sqrt();
        row_j[j] = ljj;
        for i in j + 1..n {
            let (upper, lower) = a.split_at_mut(i * n);
            let row_j = &upper[j * n..j * n + j];
            let row_i = &mut lower[..n];
            row_i[j] = (row_i[j] - dot(&row_i[..j], row_j)) / ljj;
        }
    }
    n
}

/// Solves `L x = b` in place for the leading `n × n` block of a lower factor with `stride`.
pub(crate) fn solve_lower(l: &[f64], stride: usize, n: usize, b: &mut [f64]) {
    for i in 0..n {
        let row = &l[i * stride..i * stride + i];
        b[i] = (b[i] - dot(row, &b[..i])) / l[i * stride + i];
    }
}

/// Solves `Lᵀ x = b` in place for the leading `n × n` block of a lower factor with `stride`.
pub(crate) fn solve_lower_transposed(l: &[f64], stride: usize, n: usize, b: &mut [f64]) {
    for i in (0..n).rev() {
        b[i] /= l[i * stride + i];
        let xi = b[i];
        for (k, bk) in b[..i].iter_mut().enumerate() {
            *bk -= l[i * stride + k] * xi;
        }
    }
}

/// Solves `R x = b` in place for the leading `n × n` block of an upper factor with `stride`.
pub(crate) fn solve_upper(r: &[f64], stride: usize, n: usize, b: &mut [f64]) {
    for i in (0..n).rev() {
        let row = &r[i * stride + i + 1..i * stride + n];
        b[i] = (b[i] - dot(row, &b[i + 1..n])) / r[i * stride + i];
    }
}

/// Solves `Rᵀ x = b` in place for the leading `n × n` block of an upper factor with `stride`.
pub(crate) fn solve_upper_transposed(r: &[f64], stride: usize, n: usize, b: &mut [f64]) {
    for i in 0..n {
        b[i] /= r[i * stride + i];
        let xi = b[i];
        for (k, bk) in b[i + 1..n].iter_mut().enumerate() {
            *bk -= r[i * stride + i + 1 + k] * xi;
        }
    }
}

/// `√(a² + b²)`, the length a Givens rotation gives. `hypot` is exact but slow (a third of a
/// sweep's time once); the plain root is as accurate whenever the squares neither overflow nor
/// underflow, and `hypot` takes the rest.
#[inline]
pub(crate) fn rotation_length(a: f64, b: f64) -> f64 {
    let h2 = a * a + b * b;
    if h2.is_finite() && h2 > f64::MIN_POSITIVE { h2.sqrt() } else { a.hypot(b) }
}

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

/// Householder QR with column pivoting of the square `n × n` matrix `a` (row-major, in
/// place): afterwards `a` is upper triangular with non-increasing diagonal magnitudes, `z` is
/// replaced by `Qᵀz`, and the returned `perm` says which original column each column now is.
///
/// Used before [`jacobi_svd`]: the rows of a pivoted triangular factor are graded, so Jacobi
/// on them converges in a few sweeps, and columns that depend on others end up as negligible
/// trailing rows that Jacobi skips at once.
pub(crate) fn pivoted_qr(a: &mut [f64], n: usize, z: &mut [f64]) -> Vec<usize> {
    let mut perm: Vec<usize> = (0..n).collect();
    let mut v = vec![0.0; n];
    for k in 0..n {
        let column_norm = |a: &[f64], j: usize| (k..n).map(|i| a[i * n + j] * a[i * n + j]).sum::<f64>();
        let (best, best_norm) =
            (k..n).map(|j| (j, column_norm(a, j))).fold((k, -1.0), |b, c| if c.1 > b.1 { c } else { b });
        if best_norm <= 0.0 {
            break;
        }
        if best != k {
            for i in 0..n {
                a.swap(i * n + k, i * n + best);
            }
            perm.swap(k, best);
        }
        let norm = best_norm.sqrt();
        let alpha = if a[k * n + k] > 0.0 { -norm } else { norm };
        let m = n - k;
        for (i, vi) in v[..m].iter_mut().enumerate() {
            *vi = a[(k + i) * n + k];
        }
        v[0] -= alpha;
        let v_norm2: f64 = v[..m].iter().map(|x| x * x).sum();
        a[k * n + k] = alpha;
        for i in k + 1..n {
            a[i * n + k] = 0.0;
        }
        if v_norm2 == 0.0 {
            continue;
        }
        for j in k + 1..n {
            let s: f64 = (0..m).map(|i| v[i] * a[(k + i) * n + j]).sum();
            let f = 2.0 * s / v_norm2;
            for i in 0..m {
                a[(k + i) * n + j] -= f * v[i];
            }
        }
        let s: f64 = (0..m).map(|i| v[i] * z[k + i]).sum();
        let f = 2.0 * s / v_norm2;
        for i in 0..m {
            z[k + i] -= f * v[i];
        }
    }
    perm
}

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

/// The independent partial sums of [`dot`].
pub(crate) const DOT_LANES: usize = 16;

/// Dot product with sixteen independent partial sums: a single running sum (which the
/// compiler may not reorder) is a chain of dependent additions, and even four leave the loop
/// waiting on the adder; sixteen keep it busy. Somewhat more accurate on long series too.
#[inline]
pub(crate) fn dot(a: &[f64], b: &[f64]) -> f64 {
    const WIDE: usize = DOT_LANES;
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut acc = [0.0f64; WIDE];
    let (wa, wb) = (a.chunks_exact(WIDE), b.chunks_exact(WIDE));
    let tail: f64 = wa.remainder().iter().zip(wb.remainder()).map(|(x, y)| x * y).sum();
    for (x, y) in wa.zip(wb) {
        for i in 0..WIDE {
            acc[i] += x[i] * y[i];
        }
    }
    let mut half = WIDE;
    while half > 1 {
        half /= 2;
        for i in 0..half {
            acc[i] += acc[i + half];
        }
    }
    acc[0] + tail
}

/// QR of a tall matrix fed a row at a time but reduced by blocks of rows with Householder
/// reflections (the "triangle on top of a block" step of TSQR): memory `O(p²)` whatever the
/// number of rows, the backward stability of an orthogonal factorisation, and half the
/// arithmetic of Givens rotations in loops over a block's rows that the compiler vectorises.
///
/// Rows are `[φ(k)ᵀ, y(k)]`, `p + 1` long; [`BlockQr::split`] gives `R` (with a non-negative
/// diagonal) and `Qᵀy`, as [`GivensQr`] does.
pub(crate) struct BlockQr {
    width: usize,
    /// `width × width` upper triangle, row-major.
    r: Vec<f64>,
    /// The pending rows, column-major (`width` columns of [`BlockQr::BLOCK`]).
    block: Vec<f64>,
    filled: usize,
}

impl BlockQr {
    const BLOCK: usize = 64;

    pub fn new(n_params: usize) -> Self {
        let width = n_params + 1;
        Self { width, r: vec![0.0; width * width], block: vec![0.0; width * Self::BLOCK], filled: 0 }
    }

    pub fn push_row(&mut self, row: &[f64]) {
        for (j, &x) in row[..self.width].iter().enumerate() {
            self.block[j * Self::BLOCK + self.filled] = x;
        }
        self.filled += 1;
        if self.filled == Self::BLOCK {
            self.reduce();
        }
    }

    /// Folds the pending rows into the triangle.
    fn reduce(&mut self) {
        reflect_block(&mut self.r, &mut self.block, self.width, self.filled, Self::BLOCK);
        self.filled = 0;
    }

    /// The augmented triangle `[R Qᵀy; 0 ρ]`, row-major `(p + 1) × (p + 1)`, `ρ` the residual
    /// norm of the rows.
    pub fn into_augmented(mut self) -> Vec<f64> {
        if self.filled > 0 {
            self.reduce();
        }
        self.r
    }

    /// `(R, Qᵀy)`: the `p × p` upper factor (row-major) and the reduced right-hand side.
    #[cfg(test)]
    pub fn split(mut self) -> (Vec<f64>, Vec<f64>) {
        if self.filled > 0 {
            self.reduce();
        }
        split_augmented(&self.r, self.width)
    }
}

with_avx2! {
    /// Folds the `filled` pending rows of `block` (column-major, `stride` rows per column) into
    /// the `width × width` triangle `r`: for each column a reflection that maps its diagonal
    /// entry and the block's column onto the diagonal. Its loops are dot products and
    /// multiply-adds over a block's column, which 256-bit lanes halve.
    fn reflect_block(r: &mut [f64], block: &mut [f64], width: usize, filled: usize, stride: usize) {
        let (w, n) = (width, stride);
        for i in 0..w {
            let (head, tail) = block.split_at_mut((i + 1) * n);
            let x = &mut head[i * n..i * n + filled];
            let sigma = dot(x, x);
            if sigma == 0.0 {
                continue;
            }
            let alpha = r[i * w + i];
            let beta = (alpha * alpha + sigma).sqrt();
            // v = [1; x / v0] with v0 = α − β, computed without cancellation (Parlett).
            let v0 = if alpha <= 0.0 { alpha - beta } else { -sigma / (alpha + beta) };
            let tau = 2.0 * v0 * v0 / (sigma + v0 * v0);
            r[i * w + i] = beta;
            let inv = 1.0 / v0;
            x.iter_mut().for_each(|v| *v *= inv);
            for (j, column) in tail.chunks_exact_mut(n).enumerate() {
                let rij = &mut r[i * w + i + 1 + j];
                let column = &mut column[..filled];
                let s = tau * (*rij + dot(x, column));
                *rij -= s;
                for (c, v) in column.iter_mut().zip(x.iter()) {
                    *c -= s * v;
                }
            }
        }
    }
}

/// Householder-free QR of a tall matrix fed one row at a time by Givens rotations (the
/// sequential scheme of Gentleman and Miller's AS 274): memory `O(p²)` whatever the number of
/// rows, and the backward stability of an orthogonal factorisation.
///
/// Rows are `[φ(k)ᵀ, y(k)]`, `p + 1` long. After all rows the leading `p × p` block of the upper
/// triangle is `R`, the first `p` entries of the last column are `Qᵀy` and the last diagonal
/// entry is the residual norm (up to sign).
pub(crate) struct GivensQr {
    width: usize,
    r: Vec<f64>,
}

impl GivensQr {
    pub fn new(n_params: usize) -> Self {
        let width = n_params + 1;
        Self { width, r: vec![0.0; width * width] }
    }

    /// Rotates `row` (length `p + 1`, consumed as scratch) into the factor.
    pub fn add_row(&mut self, row: &mut [f64]) {
        let w = self.width;
        for i in 0..w {
            let xi = row[i];
            if xi == 0.0 {
                continue;
            }
            let rii = self.r[i * w + i];
            let h = rotation_length(rii, xi);
            let (c, s) = (rii / h, xi / h);
            self.r[i * w + i] = h;
            let r_row = &mut self.r[i * w + i + 1..(i + 1) * w];
            for (rij, xj) in r_row.iter_mut().zip(&mut row[i + 1..]) {
                let (a, b) = (*rij, *xj);
                *rij = c * a + s * b;
                *xj = c * b - s * a;
            }
        }
    }

    /// Starts from an existing reduction `R θ = z` (`r` row-major `p × p` upper triangular), as
    /// if the rows behind it had been added already. The residual entry starts at zero, so it
    /// only accumulates the residual of rows added from now on.
    pub fn from_upper(r: &[f64], z: &[f64]) -> Self {
        let p = z.len();
        let mut qr = Self::new(p);
        let w = qr.width;
        for i in 0..p {
            qr.r[i * w + i..i * w + p].copy_from_slice(&r[i * p + i..(i + 1) * p]);
            qr.r[i * w + p] = z[i];
        }
        qr
    }

    /// `(R, Qᵀy)`: the `p × p` upper factor (row-major) and the reduced right-hand side.
    pub fn split(&self) -> (Vec<f64>, Vec<f64>) {
        split_augmented(&self.r, self.width)
    }

    /// The residual norm of the rows added (up to sign).
    #[cfg(test)]
    pub fn residual_norm(&self) -> f64 {
        let w = self.width;
        self.r[w * w - 1].abs()
    }
}

/// `(R, Qᵀy)` from an augmented triangle `[R Qᵀy; 0 ρ]` (row-major, `width = p + 1` wide).
fn split_augmented(augmented: &[f64], width: usize) -> (Vec<f64>, Vec<f64>) {
    let p = width - 1;
    let mut r = vec![0.0; p * p];
    for i in 0..p {
        r[i * p..(i + 1) * p].copy_from_slice(&augmented[i * width..i * width + p]);
    }
    let z = (0..p).map(|i| augmented[i * width + p]).collect();
    (r, z)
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
        let a = spd(n);
        let x_true: Vec<f64> = (0..n).map(|i| i as f64 - 2.5).collect();
        let b = matvec(&a, n, &x_true);
        let mut l = a.clone();
        assert_eq!(cholesky_in_place(&mut l, n, 0.0), n);
        let mut x = b.clone();
        solve_lower(&l, n, n, &mut x);
        solve_lower_transposed(&l, n, n, &mut x);
        for (xi, ti) in x.iter().zip(&x_true) {
            assert!((xi - ti).abs() < 1e-12, "{xi} vs {ti}");
        }
    }

    #[test]
    fn cholesky_reports_the_column_where_it_breaks_down() {
        // Column 2 repeats column 1, so the third pivot is zero.
        let a = vec![2.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0];
        let mut l = a.clone();
        assert_eq!(cholesky_in_place(&mut l, 3, 1e-12), 2);
    }

    #[test]
    fn block_householder_and_givens_give_the_same_triangle() {
        // 150 rows: two full blocks and a partial one; R is unique with a positive diagonal.
        let rows: Vec<[f64; 4]> = (0..150)
            .map(|k| {
                let t = k as f64;
                [(t * 0.3).sin(), (t * 0.11).cos() * 2.0, 1.0, (t * 0.7).sin() + 0.1 * t.cos()]
            })
            .collect();
        let (mut givens, mut block) = (GivensQr::new(3), BlockQr::new(3));
        for row in &rows {
            block.push_row(row);
            givens.add_row(&mut row.clone());
        }
        let ((rg, zg), (rb, zb)) = (givens.split(), block.split());
        for (a, b) in rg.iter().chain(&zg).zip(rb.iter().chain(&zb)) {
            assert!((a - b).abs() < 1e-12 * (1.0 + a.abs()), "{rg:?} {zg:?} vs {rb:?} {zb:?}");
        }
    }

    #[test]
    fn givens_qr_gives_the_least_squares_solution_and_residual() {
        // y = 1 + 2 t with one perturbed sample: residual known in closed form.
        let rows = [(1.0, 0.0, 1.0), (1.0, 1.0, 3.0), (1.0, 2.0, 5.0), (1.0, 3.0, 8.0)];
        let mut qr = GivensQr::new(2);
        for &(a, b, y) in &rows {
            qr.add_row(&mut [a, b, y]);
        }
        let (r, mut z) = qr.split();
        solve_upper(&r, 2, 2, &mut z);
        // Normal equations: [4 6; 6 14] θ = [17 37] → θ = [0.8, 2.3].
        assert!((z[0] - 0.8).abs() < 1e-12 && (z[1] - 2.3).abs() < 1e-12, "{z:?}");
        let rss: f64 = rows.iter().map(|&(a, b, y)| (y - 0.8 * a - 2.3 * b).powi(2)).sum();
        assert!((qr.residual_norm().powi(2) - rss).abs() < 1e-12);
    }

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

    #[test]
    fn pivoted_qr_preserves_the_least_squares_problem() {
        let n = 4;
        let a: Vec<f64> = vec![1.0, 2.0, 0.5, 2.0, 0.0, 3.0, 1.0, 6.0, 0.0, 0.0, 4.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        let z = vec![1.0, -2.0, 0.5, 0.0];
        let (mut r, mut qz) = (a.clone(), z.clone());
        let perm = pivoted_qr(&mut r, n, &mut qz);
        // Orthogonal transforms keep ‖z‖, and Aᵀz = P Rᵀ (Qᵀz).
        assert!((dot(&qz, &qz) - dot(&z, &z)).abs() < 1e-13);
        for (k, &orig) in perm.iter().enumerate() {
            let atz: f64 = (0..n).map(|i| a[i * n + orig] * z[i]).sum();
            let rtqz: f64 = (0..n).map(|i| r[i * n + k] * qz[i]).sum();
            assert!((atz - rtqz).abs() < 1e-12, "column {orig}: {atz} vs {rtqz}");
        }
        for k in 1..n {
            assert!(r[k * n + k].abs() <= r[(k - 1) * n + k - 1].abs() + 1e-12);
            assert!((0..k).all(|j| r[k * n + j] == 0.0));
        }
    }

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
