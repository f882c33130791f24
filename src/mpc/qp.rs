//! The constrained move problem, with matrices fixed at construction; each solve only rewrites
//! the linear term `q` and the right-hand side `b`.
//!
//! It is solved first by the dense dual active-set method ([`super::active_set`]), whose cost
//! follows the few rows that are active rather than the ~200 that exist, and whose stopping
//! test checks every row. Only when that method gives no answer (infeasible hard bounds, an
//! iteration limit, a failed optimality check) does Clarabel solve the same problem (set up at
//! the first such step, then updated without new allocations), and its status is the step's.
//!
//! Decision variables `v = [ΔU; ε]` (moves over the control horizon, then one slack per output
//! with a finite bound). With `z = [x; u(k−1); e; r]`:
//!
//! ```text
//! min ½ vᵀ P v + qᵀ v     P = blkdiag(H, ρ I),  q = [F z; ρ 1]
//! s.t. A v + s = b, s ≥ 0  b = b0 + Bz z
//! ```
//!
//! with rows `±ΔU ≤ ±Δu bounds`, `±(Tc ΔU) ≤ ±(u bounds − u(k−1))`,
//! `±(Θ ΔU) − ε ≤ ±(y bounds − Y_free)` for finite output bounds, and `−ε ≤ 0`.

use super::active_set::DualActiveSet;
use super::settings::Bounds;
use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus, SupportedConeT};
use nalgebra::{DMatrix, DVector, DVectorViewMut};

/// Why the QP gave no usable move.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum FallbackReason {
    /// The constraints cannot all hold.
    PrimalInfeasible,
    /// The QP is unbounded below.
    DualInfeasible,
    /// The solver ran out of iterations.
    MaxIterations,
    /// The solver ran out of time.
    MaxTime,
    /// The solver failed numerically.
    NumericalError,
    /// The solver stopped making progress.
    InsufficientProgress,
    /// The solver refused the per-step data update (never expected: dimensions are fixed).
    DataUpdate,
    /// The solver refused the problem at its set-up (never expected: checked in `new`).
    Setup,
    /// Any other outcome the solver may add in later versions.
    Other,
}

impl FallbackReason {
    fn from_status(status: SolverStatus) -> Self {
        match status {
            SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => Self::PrimalInfeasible,
            SolverStatus::DualInfeasible | SolverStatus::AlmostDualInfeasible => Self::DualInfeasible,
            SolverStatus::MaxIterations => Self::MaxIterations,
            SolverStatus::MaxTime => Self::MaxTime,
            SolverStatus::NumericalError => Self::NumericalError,
            SolverStatus::InsufficientProgress => Self::InsufficientProgress,
            _ => Self::Other,
        }
    }
}

/// One row block of the constraints `±M v ≤ ±(bound − offset)` for a stacked quantity `M v + offset`.
pub(crate) struct StackedLimit<'a> {
    /// Rows of the quantity as a function of the moves.
    pub of_moves: &'a DMatrix<f64>,
    /// Rows of the offset as a function of `z`.
    pub of_z: &'a DMatrix<f64>,
    /// Bounds of each row.
    pub bounds: &'a [Bounds],
    /// Slack column (index among the slacks) relaxing each row, if soft.
    pub slack: Option<&'a [Option<usize>]>,
}

/// The fixed matrices both methods are made from at the first step that needs the QP.
struct QpMatrices {
    p: CscMatrix<f64>,
    a: CscMatrix<f64>,
    cones: [SupportedConeT<f64>; 1],
}

/// The active-set method's factors, made from [`QpMatrices`] at the first step that needs the QP.
enum ActiveSet {
    NotBuilt,
    Ready(Box<DualActiveSet>),
    /// `P` was not positive definite (never expected: `new`'s caller checks the Hessian).
    Unavailable,
}

pub(crate) struct Qp {
    /// Both methods read the same fixed matrices, `matrices`; neither is made before a step
    /// needs the QP, which most runs never do.
    active_set: ActiveSet,
    /// Clarabel's set-up (ordering and symbolic factorisation of the KKT system) costs about as
    /// much as a few hundred unconstrained steps, and most runs never need the QP: the solver
    /// is made once, at the first step that does, from matrices built and checked in `new`.
    matrices: QpMatrices,
    solver: Option<DefaultSolver<f64>>,
    /// Linear term of the moves: `f = F z`.
    f_of_z: DMatrix<f64>,
    b0: DVector<f64>,
    b_of_z: DMatrix<f64>,
    n_moves: usize,
    /// The moves of the last solution, by either method.
    moves: Vec<f64>,
    q: Vec<f64>,
    b: Vec<f64>,
    slack_weight: f64,
}

impl Qp {
    /// Builds the QP's matrices once; `hessian` must be symmetric positive definite.
    pub fn new(
        hessian: &DMatrix<f64>,
        f_of_z: DMatrix<f64>,
        n_slacks: usize,
        slack_weight: f64,
        limits: &[StackedLimit<'_>],
    ) -> Result<Self, String> {
        let n_moves = hessian.nrows();
        let n_z = f_of_z.ncols();
        let n_vars = n_moves + n_slacks;

        let mut a_rows: Vec<Vec<(usize, f64)>> = Vec::new();
        let mut b0 = Vec::new();
        let mut b_of_z_rows: Vec<Vec<f64>> = Vec::new();
        for limit in limits {
            for (row, bounds) in limit.bounds.iter().enumerate() {
                let slack = limit.slack.and_then(|s| s[row]).map(|s| n_moves + s);
                for (sign, bound) in [(1.0, bounds.hi), (-1.0, bounds.lo)] {
                    if !bound.is_finite() {
                        continue;
                    }
                    let mut entries: Vec<(usize, f64)> = (0..n_moves)
                        .filter_map(|col| {
                            let value = limit.of_moves[(row, col)];
                            (value != 0.0).then_some((col, sign * value))
                        })
                        .collect();
                    if let Some(col) = slack {
                        entries.push((col, -1.0));
                    }
                    a_rows.push(entries);
                    b0.push(sign * bound);
                    b_of_z_rows.push((0..n_z).map(|col| -sign * limit.of_z[(row, col)]).collect());
                }
            }
        }
        for s in 0..n_slacks {
            a_rows.push(vec![(n_moves + s, -1.0)]);
            b0.push(0.0);
            b_of_z_rows.push(vec![0.0; n_z]);
        }
        let n_rows = a_rows.len();
        let a = csc_from_rows(n_rows, n_vars, &a_rows);
        let mut p_dense = DMatrix::zeros(n_vars, n_vars);
        p_dense.view_mut((0, 0), (n_moves, n_moves)).copy_from(hessian);
        for s in 0..n_slacks {
            p_dense[(n_moves + s, n_moves + s)] = slack_weight;
        }
        let p = csc_upper_triangle(&p_dense);
        p.check_format().map_err(|e| format!("P: {e}"))?;
        a.check_format().map_err(|e| format!("A: {e}"))?;
        Ok(Self {
            active_set: ActiveSet::NotBuilt,
            matrices: QpMatrices { p, a, cones: [NonnegativeConeT(n_rows)] },
            solver: None,
            f_of_z,
            b0: DVector::from_vec(b0),
            b_of_z: DMatrix::from_fn(n_rows, n_z, |i, j| b_of_z_rows[i][j]),
            n_moves,
            moves: vec![0.0; n_moves],
            q: vec![0.0; n_vars],
            b: vec![0.0; n_rows],
            slack_weight,
        })
    }

    /// Solves for the current `z`; the optimal moves on success.
    pub fn solve(&mut self, z: &DVector<f64>) -> Result<&[f64], FallbackReason> {
        self.set_data(z);
        self.build_active_set();
        if let ActiveSet::Ready(method) = &mut self.active_set
            && method.solve(&self.q, &self.b).is_ok()
        {
            self.moves.copy_from_slice(&method.solution()[..self.n_moves]);
        } else {
            self.solve_interior_point()?;
        }
        Ok(&self.moves)
    }

    /// Makes the active-set method on first use.
    fn build_active_set(&mut self) {
        if let ActiveSet::NotBuilt = self.active_set {
            let (p, a) = (&self.matrices.p, &self.matrices.a);
            self.active_set = match DualActiveSet::new(&symmetric_from_upper(p), &rows_of(a)) {
                Some(method) => ActiveSet::Ready(Box::new(method)),
                None => ActiveSet::Unavailable,
            };
        }
    }

    /// `q = [F z; ρ 1]` and `b = b0 + Bz z`.
    fn set_data(&mut self, z: &DVector<f64>) {
        let (moves, slacks) = self.q.split_at_mut(self.n_moves);
        DVectorViewMut::from_slice(moves, self.n_moves).gemv(1.0, &self.f_of_z, z, 0.0);
        slacks.fill(self.slack_weight);
        let n_rows = self.b.len();
        let mut b = DVectorViewMut::from_slice(&mut self.b, n_rows);
        b.copy_from(&self.b0);
        b.gemv(1.0, &self.b_of_z, z, 1.0);
    }

    /// A Clarabel solver for the fixed matrices and the current `q` and `b`.
    fn interior_point_solver(&self, settings: DefaultSettings<f64>) -> Result<DefaultSolver<f64>, FallbackReason> {
        let s = &self.matrices;
        DefaultSolver::new(&s.p, &self.q, &s.a, &self.b, &s.cones, settings).map_err(|_| FallbackReason::Setup)
    }

    /// Clarabel on the data of the last [`Self::set_data`], its moves into `moves`.
    fn solve_interior_point(&mut self) -> Result<(), FallbackReason> {
        let solver = match self.solver.take() {
            Some(solver) => solver,
            None => self.interior_point_solver(interior_point_settings())?,
        };
        let solver = self.solver.insert(solver);
        // Redundant for a fresh solver, which already holds this q and b: harmless, once.
        solver.update_q(&self.q).map_err(|_| FallbackReason::DataUpdate)?;
        solver.update_b(&self.b).map_err(|_| FallbackReason::DataUpdate)?;
        solver.solve();
        match solver.solution.status {
            SolverStatus::Solved | SolverStatus::AlmostSolved => {
                self.moves.copy_from_slice(&solver.solution.x[..self.n_moves]);
                Ok(())
            }
            other => Err(FallbackReason::from_status(other)),
        }
    }
}

/// The dense symmetric matrix whose upper triangle `upper` holds.
fn symmetric_from_upper(upper: &CscMatrix<f64>) -> DMatrix<f64> {
    let mut dense = DMatrix::zeros(upper.m, upper.n);
    for col in 0..upper.n {
        for k in upper.colptr[col]..upper.colptr[col + 1] {
            let row = upper.rowval[k];
            dense[(row, col)] = upper.nzval[k];
            dense[(col, row)] = upper.nzval[k];
        }
    }
    dense
}

/// The rows of `a` as `(column, value)` lists in increasing column order.
fn rows_of(a: &CscMatrix<f64>) -> Vec<Vec<(usize, f64)>> {
    let mut rows = vec![Vec::new(); a.m];
    for col in 0..a.n {
        for k in a.colptr[col]..a.colptr[col + 1] {
            rows[a.rowval[k]].push((col, a.nzval[k]));
        }
    }
    rows
}

fn interior_point_settings() -> DefaultSettings<f64> {
    DefaultSettings {
        verbose: false,
        // Per-step updates of q and b are refused once the presolver or zero-dropping has
        // changed the problem's structure.
        presolve_enable: false,
        input_sparse_dropzeros: false,
        ..DefaultSettings::default()
    }
}

fn csc_from_rows(n_rows: usize, n_cols: usize, rows: &[Vec<(usize, f64)>]) -> CscMatrix<f64> {
    let mut columns: Vec<Vec<(usize, f64)>> = vec![Vec::new(); n_cols];
    for (row, entries) in rows.iter().enumerate() {
        for &(col, value) in entries {
            columns[col].push((row, value));
        }
    }
    csc_from_columns(n_rows, n_cols, columns)
}

fn csc_upper_triangle(dense: &DMatrix<f64>) -> CscMatrix<f64> {
    let columns = (0..dense.ncols())
        .map(|col| (0..=col).filter(|&row| dense[(row, col)] != 0.0).map(|row| (row, dense[(row, col)])).collect())
        .collect();
    csc_from_columns(dense.nrows(), dense.ncols(), columns)
}

/// Entries of each column must come in increasing row order.
fn csc_from_columns(n_rows: usize, n_cols: usize, columns: Vec<Vec<(usize, f64)>>) -> CscMatrix<f64> {
    let mut colptr = Vec::with_capacity(n_cols + 1);
    let mut rowval = Vec::new();
    let mut nzval = Vec::new();
    colptr.push(0);
    for column in columns {
        for (row, value) in column {
            rowval.push(row);
            nzval.push(value);
        }
        colptr.push(rowval.len());
    }
    CscMatrix::new(n_rows, n_cols, colptr, rowval, nzval)
}

/// Both methods on one problem, for tests: full solutions `[moves; slacks]`, their objectives
/// `½ vᵀ P v + qᵀ v` and worst violations `max (A v − b)`.
#[cfg(test)]
#[derive(Debug)]
pub(crate) struct MethodComparison {
    pub active_set: Vec<f64>,
    pub interior_point: Vec<f64>,
    pub objectives: (f64, f64),
    pub violations: (f64, f64),
    /// Rows active at the active-set solution.
    pub n_active: usize,
    /// The smallest eigenvalue of `P`: the objective's strong-convexity modulus.
    pub min_curvature: f64,
}

#[cfg(test)]
impl Qp {
    /// Solves the problem at `z` by the active-set method, and by a fresh Clarabel solver
    /// whose gap and feasibility tolerances are `reference_tolerance` instead of 1e-8.
    pub fn compare_methods(&mut self, z: &DVector<f64>, reference_tolerance: f64) -> MethodComparison {
        self.set_data(z);
        self.build_active_set();
        let (q, b) = (self.q.clone(), self.b.clone());
        let ActiveSet::Ready(method) = &mut self.active_set else {
            panic!("P is positive definite");
        };
        method.solve(&q, &b).expect("the compared problems are solvable");
        let active_set = method.solution().to_vec();
        let n_active = method.active_rows().len();
        let min_curvature = method.min_curvature();
        let mut reference = self
            .interior_point_solver(DefaultSettings {
                tol_gap_abs: reference_tolerance,
                tol_gap_rel: reference_tolerance,
                tol_feas: reference_tolerance,
                max_iter: 500,
                ..interior_point_settings()
            })
            .expect("the matrices were checked in new");
        reference.solve();
        assert!(
            matches!(reference.solution.status, SolverStatus::Solved | SolverStatus::AlmostSolved),
            "{:?}",
            reference.solution.status
        );
        let interior_point = reference.solution.x.clone();
        let ActiveSet::Ready(method) = &self.active_set else {
            panic!("built above");
        };
        let (fast, slow) = (method.assess(&active_set, &q, &b), method.assess(&interior_point, &q, &b));
        MethodComparison {
            active_set,
            interior_point,
            objectives: (fast.0, slow.0),
            violations: (fast.1, slow.1),
            n_active,
            min_curvature,
        }
    }
}
