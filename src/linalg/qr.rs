//! QR factorisations of least-squares problems: of a tall regression taken a row, or a block
//! of rows, at a time in `O(p²)` memory (Householder reflections over blocks, Givens rotations
//! for single rows), and a column-pivoted QR of a square triangle before [`super::svd`].

use super::dot;

/// `√(a² + b²)`, the length a Givens rotation gives. `hypot` is exact but slow (a third of a
/// sweep's time once); the plain root is as accurate whenever the squares neither overflow nor
/// underflow, and `hypot` takes the rest.
#[inline]
pub(crate) fn rotation_length(a: f64, b: f64) -> f64 {
    let h2 = a * a + b * b;
    if h2.is_finite() && h2 > f64::MIN_POSITIVE { h2.sqrt() } else { a.hypot(b) }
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
pub(crate) fn split_augmented(augmented: &[f64], width: usize) -> (Vec<f64>, Vec<f64>) {
    let p = width - 1;
    let mut r = vec![0.0; p * p];
    for i in 0..p {
        r[i * p..(i + 1) * p].copy_from_slice(&augmented[i * width..i * width + p]);
    }
    let z = (0..p).map(|i| augmented[i * width + p]).collect();
    (r, z)
}

/// Householder QR with column pivoting of the square `n × n` matrix `a` (row-major, in
/// place): afterwards `a` is upper triangular with non-increasing diagonal magnitudes, `z` is
/// replaced by `Qᵀz`, and the returned `perm` says which original column each column now is.
///
/// Used before [`super::svd::jacobi_svd`]: the rows of a pivoted triangular factor are graded, so Jacobi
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linalg::triangular::solve_upper;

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
}
