//! A dense dual active-set QP solver (Goldfarb & Idnani, 1983) for the small, strictly convex
//! problems of one MPC step:
//!
//! ```text
//! min ½ xᵀ G x + qᵀ x   s.t.  A x ≤ b
//! ```
//!
//! with `G` and `A` fixed at construction and `q`, `b` new at every solve.
//!
//! Why this and not the interior-point solver alone: the move problem has ~40 variables and
//! ~200 rows, most of them dense (the dynamic matrix), but only a handful of rows are active at
//! the optimum. An interior-point method pays a factorisation of the whole KKT system at each of
//! its ~13 iterations whatever the active set (≈3 ms per step); the dual method starts from the
//! unconstrained minimiser and adds one violated row at a time, so its cost follows the number
//! of active rows (tens of µs). Its answer is the exact optimum up to rounding, not up to an
//! interior-point tolerance.
//!
//! The method keeps `J = L⁻ᵀ Q` (with `G = L Lᵀ`) and an upper-triangular `R` such that the
//! first `q` columns of `Jᵀ` map the active normals to `R` (`J₁ᵀ N = R`); adding or dropping a
//! row is a sequence of Givens rotations on `J` and `R`. Every iterate is dual feasible (the
//! minimiser on its active set, multipliers ≥ 0); it stops when no row is violated. Notation
//! follows the paper with normals `n = −a` so that the rows read `nᵀ x ≥ −b`.

use super::plan::BlockedMatrix;

/// Relative feasibility tolerance: a row counts as violated when `aᵀx − b` exceeds this times
/// `1 + |b|`. Far tighter than the interior-point solver's 1e-8, so both agree to its tolerance.
const FEASIBILITY_TOLERANCE: f64 = 1e-9;
/// A new row whose normal keeps less than this fraction of its length outside the span of the
/// active normals (in the metric of `G⁻¹`) is treated as linearly dependent on them.
const DEPENDENCE_TOLERANCE: f64 = 1e-10;
/// The final stationarity residual `G x + q + Aᵀ u` must be below this times the size of the
/// gradient terms; otherwise rounding has spoilt the factors and the caller is told so.
const STATIONARITY_TOLERANCE: f64 = 1e-8;

/// Why no solution was returned.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum ActiveSetStop {
    /// A violated row cannot be satisfied together with the active ones.
    Infeasible,
    /// More iterations than any non-cycling run needs.
    IterationLimit,
    /// The result failed its final optimality check.
    Inaccurate,
}

/// The rows of `A`, compressed by row.
#[derive(Debug, Clone)]
struct SparseRows {
    start: Vec<usize>,
    col: Vec<usize>,
    value: Vec<f64>,
}

impl SparseRows {
    fn row(&self, i: usize) -> (&[usize], &[f64]) {
        let range = self.start[i]..self.start[i + 1];
        (&self.col[range.clone()], &self.value[range])
    }

    fn dot(&self, i: usize, x: &[f64]) -> f64 {
        let (cols, values) = self.row(i);
        cols.iter().zip(values).map(|(&c, v)| v * x[c]).sum()
    }

    fn n_rows(&self) -> usize {
        self.start.len() - 1
    }
}

/// Where entry `(row, col)` of a column-major matrix with `n` rows is stored.
#[inline]
fn at(n: usize, row: usize, col: usize) -> usize {
    col * n + row
}

/// Rotates columns `a` and `b` of the column-major `n × n` matrix `m` by `(c, s)`:
/// `col_a ← c·col_a + s·col_b`, `col_b ← −s·col_a + c·col_b`.
fn rotate_columns(m: &mut [f64], n: usize, a: usize, b: usize, c: f64, s: f64) {
    debug_assert!(a < b);
    let (left, right) = m.split_at_mut(b * n);
    let col_a = &mut left[a * n..(a + 1) * n];
    let col_b = &mut right[..n];
    for (x, y) in col_a.iter_mut().zip(col_b.iter_mut()) {
        let (xa, yb) = (*x, *y);
        *x = c * xa + s * yb;
        *y = c * yb - s * xa;
    }
}

/// `(c, s, h)` with `c·x + s·y = h = √(x² + y²)` and `−s·x + c·y = 0`. Not `hypot`, which
/// guards against overflow past 1e154 at a fifth of a solve's time here.
fn givens(x: f64, y: f64) -> (f64, f64, f64) {
    let h = (x * x + y * y).sqrt();
    if h == 0.0 { (1.0, 0.0, 0.0) } else { (x / h, y / h, h) }
}

pub(crate) struct DualActiveSet {
    n: usize,
    /// `G`, column-major, for the final stationarity check.
    g: Vec<f64>,
    /// `L⁻ᵀ`, column-major: the factor `J` with no row active.
    j0: Vec<f64>,
    rows: SparseRows,
    /// `A` again, for the product with every row that each search for a violated row needs:
    /// dense blocks beat the sparse rows' indexed loads there (the dynamic matrix is half full).
    dense_rows: BlockedMatrix,
    row_norms: Vec<f64>,
    /// Largest `|G|` of each column: bounds the size of `G x` for the stationarity test.
    g_column_max: Vec<f64>,
    max_iterations: usize,
    // Workspace, sized at construction so that a solve allocates nothing.
    j: Vec<f64>,
    /// Upper triangle of the first `active.len()` columns, column-major `n × n`.
    r: Vec<f64>,
    /// Active rows in the order of `R`'s columns, and their multipliers.
    active: Vec<usize>,
    u: Vec<f64>,
    is_active: Vec<bool>,
    x: Vec<f64>,
    d: Vec<f64>,
    z: Vec<f64>,
    step_u: Vec<f64>,
    residual: Vec<f64>,
    /// `A x`, padded.
    ax: Vec<f64>,
}

impl DualActiveSet {
    /// `g` is `G` (`n × n`, symmetric positive definite), `rows` the rows of `A` as
    /// `(column, value)` lists with columns below `n`. `None` when `G` is not positive definite.
    pub fn new(g: &nalgebra::DMatrix<f64>, rows: &[Vec<(usize, f64)>]) -> Option<Self> {
        let n = g.nrows();
        let cholesky = g.clone().cholesky()?;
        let l_inverse = cholesky.l().solve_lower_triangular(&nalgebra::DMatrix::identity(n, n))?;
        let j0: Vec<f64> = l_inverse.transpose().as_slice().to_vec();
        let mut start = Vec::with_capacity(rows.len() + 1);
        let (mut col, mut value) = (Vec::new(), Vec::new());
        start.push(0);
        for row in rows {
            for &(c, v) in row {
                debug_assert!(c < n);
                col.push(c);
                value.push(v);
            }
            start.push(col.len());
        }
        let row_norms = rows.iter().map(|row| row.iter().map(|(_, v)| v * v).sum::<f64>().sqrt()).collect();
        let m = rows.len();
        let mut dense = nalgebra::DMatrix::zeros(m, n);
        for (i, row) in rows.iter().enumerate() {
            for &(c, v) in row {
                dense[(i, c)] = v;
            }
        }
        let dense_rows = BlockedMatrix::new(&dense);
        Some(Self {
            n,
            g: g.as_slice().to_vec(),
            g_column_max: g.column_iter().map(|c| c.iter().fold(0.0_f64, |m, v| m.max(v.abs()))).collect(),
            ax: vec![0.0; dense_rows.padded_rows()],
            dense_rows,
            j: j0.clone(),
            j0,
            rows: SparseRows { start, col, value },
            row_norms,
            // Each row enters at most a few times in practice; this bound only stops cycling.
            max_iterations: 10 * (n + m) + 100,
            r: vec![0.0; n * n],
            active: Vec::with_capacity(n),
            u: Vec::with_capacity(n),
            is_active: vec![false; m],
            x: vec![0.0; n],
            d: vec![0.0; n],
            z: vec![0.0; n],
            step_u: vec![0.0; n],
            residual: vec![0.0; n],
        })
    }

    /// Finds the minimiser for linear term `q` and right-hand side `b` ([`Self::solution`]).
    pub fn solve(&mut self, q: &[f64], b: &[f64]) -> Result<(), ActiveSetStop> {
        let n = self.n;
        debug_assert_eq!(q.len(), n);
        debug_assert_eq!(b.len(), self.rows.n_rows());
        self.reset(q);
        let mut iterations = 0;
        while let Some(p) = self.most_violated(b) {
            // The row's multiplier grows from 0 while it is being made feasible.
            let mut u_p = 0.0;
            loop {
                iterations += 1;
                if iterations > self.max_iterations {
                    return Err(ActiveSetStop::IterationLimit);
                }
                self.directions(p);
                let q_active = self.active.len();
                // Partial step: the largest dual step that keeps every active multiplier ≥ 0.
                let mut partial = f64::INFINITY;
                let mut leaving = None;
                for k in 0..q_active {
                    if self.step_u[k] > 0.0 {
                        let ratio = self.u[k] / self.step_u[k];
                        if ratio < partial {
                            partial = ratio;
                            leaving = Some(k);
                        }
                    }
                }
                // Full step: the primal step that makes row p hold with equality.
                let free_norm2: f64 = self.d[q_active..].iter().map(|v| v * v).sum();
                let norm2: f64 = self.d.iter().map(|v| v * v).sum();
                let full = if free_norm2 <= DEPENDENCE_TOLERANCE * DEPENDENCE_TOLERANCE * norm2 {
                    f64::INFINITY
                } else {
                    // s_p = b_p − a_pᵀx < 0 while violated; zᵀn_p = ‖d₂‖².
                    (self.rows.dot(p, &self.x) - b[p]) / free_norm2
                };
                let t = partial.min(full);
                if t == f64::INFINITY {
                    return Err(ActiveSetStop::Infeasible);
                }
                // The ratio test keeps every multiplier ≥ 0 in exact arithmetic; the clamp
                // removes the rounding below zero at the one that reaches it.
                for k in 0..q_active {
                    self.u[k] = (self.u[k] - t * self.step_u[k]).max(0.0);
                }
                u_p += t;
                if full.is_finite() {
                    for (x, z) in self.x.iter_mut().zip(&self.z) {
                        *x += t * z;
                    }
                }
                if full <= partial {
                    self.add(p, u_p);
                    break;
                }
                // A partial step ends at a multiplier reaching zero: that row leaves.
                let leaving = leaving.expect("a finite partial step has a leaving row");
                self.drop(leaving);
            }
        }
        self.check_stationarity(q)
    }

    /// The minimiser found by the last successful [`Self::solve`].
    pub fn solution(&self) -> &[f64] {
        &self.x
    }

    /// The unconstrained minimiser `x = −G⁻¹ q = −J₀ J₀ᵀ q`, with nothing active.
    fn reset(&mut self, q: &[f64]) {
        let n = self.n;
        self.j.copy_from_slice(&self.j0);
        for &i in &self.active {
            self.is_active[i] = false;
        }
        self.active.clear();
        self.u.clear();
        // J₀ is upper triangular (the transpose of a lower-triangular inverse).
        for col in 0..n {
            let column = &self.j0[col * n..col * n + col + 1];
            self.d[col] = column.iter().zip(q).map(|(a, b)| a * b).sum();
        }
        self.x.fill(0.0);
        for col in 0..n {
            let scale = -self.d[col];
            let column = &self.j0[col * n..col * n + col + 1];
            for (x, a) in self.x.iter_mut().zip(column) {
                *x += scale * a;
            }
        }
    }

    /// The inactive row with the largest violation in distance (violation over row norm).
    fn most_violated(&mut self, b: &[f64]) -> Option<usize> {
        self.dense_rows.product_into(&self.x, &mut self.ax);
        let mut worst = None;
        let mut worst_distance = 0.0;
        for (i, (&bound, &ax)) in b.iter().zip(&self.ax).enumerate() {
            if self.is_active[i] {
                continue;
            }
            let excess = ax - bound;
            if excess > FEASIBILITY_TOLERANCE * (1.0 + bound.abs()) {
                let distance = excess / self.row_norms[i];
                if distance > worst_distance {
                    worst_distance = distance;
                    worst = Some(i);
                }
            }
        }
        worst
    }

    /// For row `p` with normal `n_p = −a_p`: `d = Jᵀ n_p`, the primal direction `z = J₂ d₂`
    /// and the dual direction `step_u = R⁻¹ d₁`.
    fn directions(&mut self, p: usize) {
        let n = self.n;
        let q_active = self.active.len();
        let (cols, values) = self.rows.row(p);
        for (col, d) in self.d.iter_mut().enumerate() {
            let column = &self.j[col * n..(col + 1) * n];
            *d = -cols.iter().zip(values).map(|(&c, v)| v * column[c]).sum::<f64>();
        }
        self.z.fill(0.0);
        for col in q_active..n {
            let scale = self.d[col];
            if scale != 0.0 {
                let column = &self.j[col * n..(col + 1) * n];
                for (z, a) in self.z.iter_mut().zip(column) {
                    *z += scale * a;
                }
            }
        }
        for k in (0..q_active).rev() {
            let mut sum = self.d[k];
            for l in k + 1..q_active {
                sum -= self.r[at(n, k, l)] * self.step_u[l];
            }
            self.step_u[k] = sum / self.r[at(n, k, k)];
        }
    }

    /// Makes row `p` active: rotates `d`'s tail into its entry `q` (and `J` alike) so that
    /// `d[..=q]` is `R`'s new column.
    fn add(&mut self, p: usize, u_p: f64) {
        let n = self.n;
        let q_active = self.active.len();
        for col in (q_active + 1..n).rev() {
            if self.d[col] != 0.0 {
                let (c, s, h) = givens(self.d[col - 1], self.d[col]);
                self.d[col - 1] = h;
                self.d[col] = 0.0;
                rotate_columns(&mut self.j, n, col - 1, col, c, s);
            }
        }
        self.r[at(n, 0, q_active)..=at(n, q_active, q_active)].copy_from_slice(&self.d[..=q_active]);
        self.active.push(p);
        self.u.push(u_p);
        self.is_active[p] = true;
    }

    /// Makes the `k`-th active row inactive: deletes `R`'s column `k` and restores its upper
    /// triangle with rotations of adjacent rows, applied to `J`'s columns too.
    fn drop(&mut self, k: usize) {
        let n = self.n;
        let q_active = self.active.len();
        self.is_active[self.active[k]] = false;
        self.active.remove(k);
        self.u.remove(k);
        for col in k..q_active - 1 {
            let (to, from) = (at(n, 0, col), at(n, 0, col + 1));
            self.r.copy_within(from..from + col + 2, to);
        }
        for row in k..q_active - 1 {
            let (c, s, h) = givens(self.r[at(n, row, row)], self.r[at(n, row + 1, row)]);
            self.r[at(n, row, row)] = h;
            self.r[at(n, row + 1, row)] = 0.0;
            for col in row + 1..q_active - 1 {
                let (a, b) = (self.r[at(n, row, col)], self.r[at(n, row + 1, col)]);
                self.r[at(n, row, col)] = c * a + s * b;
                self.r[at(n, row + 1, col)] = c * b - s * a;
            }
            rotate_columns(&mut self.j, n, row, row + 1, c, s);
        }
    }

    /// `G x + q + Σ u_k a_k ≈ 0` (with `u ≥ 0` by construction): the KKT condition the
    /// iterations keep in exact arithmetic, checked once at the end against rounding.
    fn check_stationarity(&mut self, q: &[f64]) -> Result<(), ActiveSetStop> {
        let n = self.n;
        self.residual.copy_from_slice(q);
        let mut scale = q.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
        for col in 0..n {
            let xc = self.x[col];
            scale = scale.max(xc.abs() * self.g_column_max[col]);
            for (res, g) in self.residual.iter_mut().zip(&self.g[col * n..(col + 1) * n]) {
                *res += g * xc;
            }
        }
        for (&row, &u) in self.active.iter().zip(&self.u) {
            let (cols, values) = self.rows.row(row);
            for (&c, v) in cols.iter().zip(values) {
                self.residual[c] += u * v;
                scale = scale.max((u * v).abs());
            }
        }
        let worst = self.residual.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
        if worst <= STATIONARITY_TOLERANCE * (1.0 + scale) { Ok(()) } else { Err(ActiveSetStop::Inaccurate) }
    }

    /// `(½ vᵀ G v + qᵀ v, max_i (a_iᵀ v − b_i))`: the objective and worst violation of `v`.
    #[cfg(test)]
    pub fn assess(&self, v: &[f64], q: &[f64], b: &[f64]) -> (f64, f64) {
        let n = self.n;
        let mut objective = 0.0;
        for col in 0..n {
            let gv: f64 = (0..n).map(|row| self.g[at(n, row, col)] * v[row]).sum();
            objective += v[col] * (0.5 * gv + q[col]);
        }
        let worst = (0..b.len()).map(|i| self.rows.dot(i, v) - b[i]).fold(f64::NEG_INFINITY, f64::max);
        (objective, worst)
    }

    /// The smallest eigenvalue of `G`.
    #[cfg(test)]
    pub fn min_curvature(&self) -> f64 {
        let g = nalgebra::DMatrix::from_column_slice(self.n, self.n, &self.g);
        g.symmetric_eigenvalues().min()
    }

    /// Rows active at the last solution.
    #[cfg(test)]
    pub fn active_rows(&self) -> &[usize] {
        &self.active
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{DMatrix, DVector};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn dense_rows(a: &DMatrix<f64>) -> Vec<Vec<(usize, f64)>> {
        a.row_iter()
            .map(|row| row.iter().enumerate().filter(|(_, v)| **v != 0.0).map(|(c, v)| (c, *v)).collect())
            .collect()
    }

    fn objective(g: &DMatrix<f64>, q: &DVector<f64>, x: &DVector<f64>) -> f64 {
        0.5 * x.dot(&(g * x)) + q.dot(x)
    }

    /// The optimum by enumeration: every subset of rows held with equality gives a candidate
    /// (the minimiser on that face); the feasible candidate of least objective is the optimum
    /// of a strictly convex QP, since the optimum is such a candidate for its own active set.
    fn brute_force(g: &DMatrix<f64>, q: &DVector<f64>, a: &DMatrix<f64>, b: &DVector<f64>) -> Option<DVector<f64>> {
        let (n, m) = (g.nrows(), a.nrows());
        let mut best: Option<(f64, DVector<f64>)> = None;
        for subset in 0u32..1 << m {
            let rows: Vec<usize> = (0..m).filter(|i| subset & (1 << i) != 0).collect();
            if rows.len() > n {
                continue;
            }
            let k = rows.len();
            let mut kkt = DMatrix::zeros(n + k, n + k);
            kkt.view_mut((0, 0), (n, n)).copy_from(g);
            let mut rhs = DVector::zeros(n + k);
            rhs.rows_mut(0, n).copy_from(&(-q));
            for (e, &i) in rows.iter().enumerate() {
                for c in 0..n {
                    kkt[(n + e, c)] = a[(i, c)];
                    kkt[(c, n + e)] = a[(i, c)];
                }
                rhs[n + e] = b[i];
            }
            let Some(solution) = kkt.lu().solve(&rhs) else {
                continue;
            };
            let x = solution.rows(0, n).into_owned();
            if (a * &x - b).iter().any(|v| *v > 1e-9) {
                continue;
            }
            let j = objective(g, q, &x);
            if best.as_ref().is_none_or(|(bj, _)| j < *bj) {
                best = Some((j, x));
            }
        }
        best.map(|(_, x)| x)
    }

    fn random_problem(
        rng: &mut ChaCha8Rng,
        n: usize,
        m: usize,
    ) -> (DMatrix<f64>, DVector<f64>, DMatrix<f64>, DVector<f64>) {
        let f = DMatrix::from_fn(n, n, |_, _| rng.random_range(-1.0..1.0));
        let g = &f * f.transpose() + DMatrix::identity(n, n) * 0.1;
        let q = DVector::from_fn(n, |_, _| rng.random_range(-5.0..5.0));
        // Sparse rows, as the MPC's are: some entries exactly zero.
        let a = DMatrix::from_fn(m, n, |_, _| if rng.random_bool(0.3) { 0.0 } else { rng.random_range(-1.0..1.0) });
        let b = DVector::from_fn(m, |_, _| rng.random_range(-1.0..1.0));
        (g, q, a, b)
    }

    #[test]
    fn solution_is_the_enumerated_optimum_of_random_feasible_problems() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut solved = 0;
        let mut with_active_rows = 0;
        while solved < 300 {
            let (n, m) = (rng.random_range(1..=4), rng.random_range(1..=7));
            let (g, q, a, b) = random_problem(&mut rng, n, m);
            let Some(expected) = brute_force(&g, &q, &a, &b) else {
                continue;
            };
            let mut qp = DualActiveSet::new(&g, &dense_rows(&a)).unwrap();
            qp.solve(q.as_slice(), b.as_slice()).unwrap();
            let x = DVector::from_column_slice(qp.solution());
            assert!((&x - &expected).amax() < 1e-7 * (1.0 + expected.amax()), "n {n} m {m}: {x} vs {expected}");
            solved += 1;
            with_active_rows += usize::from(!qp.active_rows().is_empty());
        }
        // Most draws cut the unconstrained minimiser off: the test exercises the iterations.
        assert!(with_active_rows > 200, "{with_active_rows}");
    }

    #[test]
    fn contradictory_rows_are_reported_infeasible() {
        let g = DMatrix::identity(2, 2);
        // x₁ ≤ −1 and x₁ ≥ 1, whatever x₂.
        let rows = vec![vec![(0, 1.0)], vec![(0, -1.0)], vec![(1, 1.0)]];
        let mut qp = DualActiveSet::new(&g, &rows).unwrap();
        assert_eq!(qp.solve(&[0.0, 0.0], &[-1.0, -1.0, 5.0]), Err(ActiveSetStop::Infeasible));
        // The same rows with a gap between the bounds are fine, and the solver recovers.
        qp.solve(&[0.0, -10.0], &[2.0, -1.0, 5.0]).unwrap();
        assert_eq!(qp.solution(), &[1.0, 5.0]);
    }

    #[test]
    fn repeated_and_dependent_rows_give_the_same_optimum() {
        // min ½‖x‖² − 3x₁ − 3x₂ s.t. x₁ + x₂ ≤ 2: the optimum is (1, 1).
        let g = DMatrix::identity(2, 2);
        let q = [-3.0, -3.0];
        let single = vec![vec![(0, 1.0), (1, 1.0)]];
        let mut qp = DualActiveSet::new(&g, &single).unwrap();
        qp.solve(&q, &[2.0]).unwrap();
        let expected = qp.solution().to_vec();
        assert!((expected[0] - 1.0).abs() < 1e-12 && (expected[1] - 1.0).abs() < 1e-12);
        // The row twice, scaled, and the box corner that the row implies at the optimum.
        let many = vec![
            vec![(0, 1.0), (1, 1.0)],
            vec![(0, 2.0), (1, 2.0)],
            vec![(0, 1.0), (1, 1.0)],
            vec![(0, 1.0)],
            vec![(1, 1.0)],
        ];
        let mut qp = DualActiveSet::new(&g, &many).unwrap();
        qp.solve(&q, &[2.0, 4.0, 2.0, 1.0, 1.0]).unwrap();
        for (a, b) in qp.solution().iter().zip(&expected) {
            assert!((a - b).abs() < 1e-12, "{:?}", qp.solution());
        }
    }

    #[test]
    fn new_refuses_a_hessian_that_is_not_positive_definite() {
        let g = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 2.0, 1.0]);
        assert!(DualActiveSet::new(&g, &[]).is_none());
    }
}
