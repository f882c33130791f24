//! The receding-horizon controller in the IMC/DMC arrangement of the paper's Fig. 1.
//!
//! The controller model runs in parallel with the plant (the caller keeps its state); the
//! residual `e(k) = y(k) − ym(k)` is the estimate of an output disturbance and is held constant
//! over the prediction horizon. Everything a step needs is built once in
//! [`MpcController::new`]: the prediction matrices, the unconstrained gain over the whole
//! control horizon, the matrix that maps the step's data straight to the unconstrained moves and
//! predicted outputs (one mat-vec), and the QP's fixed matrices with the factors of its
//! Hessian. A step applies the unconstrained first move when the whole unconstrained plan
//! satisfies every bound over the horizon, and only otherwise solves the QP, updating just its
//! linear term and right-hand side: by a dense dual active-set method, with Clarabel (set up at
//! the first step that needs it) only where that method gives no answer.

use super::plan::PlanCheck;
use super::prediction::PredictionMatrices;
use super::qp::{FallbackReason, Qp, StackedLimit};
use super::settings::{Bounds, MpcError, MpcSettings};
use crate::plant::StateSpace;
use nalgebra::{DMatrix, DVector};

/// How a step's move was obtained.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SolveStatus {
    /// The unconstrained optimum satisfied every bound over the horizon.
    Unconstrained,
    /// The constrained QP was solved.
    Constrained,
    /// The QP failed; the unconstrained move clipped to the hard bounds was applied.
    Fallback(FallbackReason),
}

/// The input to apply now and how it was found.
#[derive(Debug, Clone, PartialEq)]
pub struct MpcMove {
    /// `u(k)`.
    pub u: Vec<f64>,
    /// `Δu(k) = u(k) − u(k−1)`.
    pub du: Vec<f64>,
    /// Whether the unconstrained move was kept, the QP solved, or its fallback taken.
    pub status: SolveStatus,
}

/// A receding-horizon controller built once for a model and a tuning; [`MpcController::step`] computes each move.
pub struct MpcController {
    settings: MpcSettings,
    n_states: usize,
    n_inputs: usize,
    n_outputs: usize,
    prediction: PredictionMatrices,
    /// Maps `z = [x; u(k−1); e; r]` to the unconstrained moves over the control horizon.
    gain: DMatrix<f64>,
    /// The moves, then each bounded predicted output and input of the unconstrained plan, as
    /// functions of `z`: one mat-vec per step tells whether the plan is feasible.
    plan: PlanCheck,
    z: DVector<f64>,
    qp: Qp,
}

impl std::fmt::Debug for MpcController {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MpcController")
            .field("n_states", &self.n_states)
            .field("n_inputs", &self.n_inputs)
            .field("n_outputs", &self.n_outputs)
            .field("settings", &self.settings)
            .finish_non_exhaustive()
    }
}

impl MpcController {
    /// Checks the model and the settings against each other, then builds everything a step needs.
    pub fn new(model: &StateSpace, settings: MpcSettings) -> Result<Self, MpcError> {
        let (n, m, p) = check_model(model)?;
        settings.validate_for(m, p)?;
        let (hp, hc) = (settings.prediction_horizon, settings.control_horizon);
        let pm = PredictionMatrices::new(model, hp, hc);
        let nz = n + m + 2 * p;

        let qy: Vec<f64> = (0..hp * p).map(|r| settings.output_weights[r % p].powi(2)).collect();
        let qu: Vec<f64> = (0..hp * m).map(|r| settings.input_weights[r % m].powi(2)).collect();
        let rdu: Vec<f64> = (0..hc * m).map(|r| settings.input_rate_weights[r % m].powi(2)).collect();
        // u(k+i) = u(k−1) + Σ_{l ≤ min(i, hc−1)} Δu(k+l): T sums the moves, L repeats u(k−1).
        let t = DMatrix::from_fn(hp * m, hc * m, |row, col| {
            let (i, l) = (row / m, col / m);
            if row % m == col % m && l <= i.min(hc - 1) { 1.0 } else { 0.0 }
        });
        let repeat_u = DMatrix::from_fn(hp * m, m, |row, col| if row % m == col { 1.0 } else { 0.0 });
        let repeat_y = DMatrix::from_fn(hp * p, p, |row, col| if row % p == col { 1.0 } else { 0.0 });

        let theta_t_qy = scale_columns(pm.theta.transpose(), &qy);
        let t_t_qu = scale_columns(t.transpose(), &qu);
        let mut hessian = &theta_t_qy * &pm.theta + &t_t_qu * &t;
        for (i, w) in rdu.iter().enumerate() {
            hessian[(i, i)] += w;
        }
        // Symmetrise away rounding so the upper triangle handed to the QP is the true Hessian.
        let hessian = (&hessian + hessian.transpose()) * 0.5;

        // f = F z, split by the blocks of z.
        let theta_t_qy_e = &theta_t_qy * &repeat_y;
        let f_of_z = hstack(&[
            &theta_t_qy * &pm.psi,
            &theta_t_qy * &pm.gamma + &t_t_qu * &repeat_u,
            theta_t_qy_e.clone(),
            -theta_t_qy_e,
        ]);
        let cholesky = hessian.clone().cholesky().ok_or(MpcError::SingularHessian)?;
        let gain = -cholesky.solve(&f_of_z);

        // Y_free = M0 z with M0 = [Ψ Γ E 0]; the unconstrained plan predicts M0 z + Θ K z.
        let free_outputs = hstack(&[pm.psi.clone(), pm.gamma.clone(), repeat_y.clone(), DMatrix::zeros(hp * p, p)]);
        let planned_outputs = &free_outputs + &pm.theta * &gain;
        let t_c = t.rows(0, hc * m).into_owned();
        let held_inputs =
            hstack(&[DMatrix::zeros(hc * m, n), repeat_u.rows(0, hc * m).into_owned(), DMatrix::zeros(hc * m, 2 * p)]);
        let planned_inputs = &held_inputs + &t_c * &gain;

        let rate_bounds: Vec<Bounds> = (0..hc * m).map(|r| settings.input_rate_bounds[r % m]).collect();
        let output_bounds: Vec<Bounds> = (0..hp * p).map(|r| settings.output_bounds[r % p]).collect();
        let input_bounds: Option<Vec<Bounds>> =
            settings.input_bounds.as_ref().map(|b| (0..hc * m).map(|r| b[r % m]).collect());

        let bounded = |b: &Bounds| b.lo.is_finite() || b.hi.is_finite();
        let mut plan_rows: Vec<(&DMatrix<f64>, usize)> = (0..hc * m).map(|r| (&gain, r)).collect();
        let mut plan_bounds = rate_bounds.clone();
        for (r, b) in output_bounds.iter().enumerate().filter(|(_, b)| bounded(b)) {
            plan_rows.push((&planned_outputs, r));
            plan_bounds.push(*b);
        }
        if let Some(bounds) = &input_bounds {
            for (r, b) in bounds.iter().enumerate().filter(|(_, b)| bounded(b)) {
                plan_rows.push((&planned_inputs, r));
                plan_bounds.push(*b);
            }
        }
        let plan = PlanCheck::new(
            &DMatrix::from_fn(plan_rows.len(), nz, |i, j| {
                let (source, row) = plan_rows[i];
                source[(row, j)]
            }),
            &plan_bounds,
            m,
        );

        // One slack per output with a finite bound, shared by every sample of the horizon.
        let mut slack_of_output = vec![None; p];
        let mut n_slacks = 0;
        for (i, b) in settings.output_bounds.iter().enumerate() {
            if bounded(b) {
                slack_of_output[i] = Some(n_slacks);
                n_slacks += 1;
            }
        }
        let slack_rows: Vec<Option<usize>> = (0..hp * p).map(|r| slack_of_output[r % p]).collect();
        let identity = DMatrix::identity(hc * m, hc * m);
        let no_offset = DMatrix::zeros(hc * m, nz);
        let mut limits =
            vec![StackedLimit { of_moves: &identity, of_z: &no_offset, bounds: &rate_bounds, slack: None }];
        if let Some(bounds) = &input_bounds {
            limits.push(StackedLimit { of_moves: &t_c, of_z: &held_inputs, bounds, slack: None });
        }
        limits.push(StackedLimit {
            of_moves: &pm.theta,
            of_z: &free_outputs,
            bounds: &output_bounds,
            slack: Some(&slack_rows),
        });
        let qp = Qp::new(&hessian, f_of_z, n_slacks, settings.slack_weight, &limits).map_err(MpcError::SolverSetup)?;

        Ok(Self {
            n_states: n,
            n_inputs: m,
            n_outputs: p,
            prediction: pm,
            z: DVector::zeros(nz),
            gain,
            plan,
            qp,
            settings,
        })
    }

    /// The tuning it was built with.
    pub fn settings(&self) -> &MpcSettings {
        &self.settings
    }
    /// States of the model's state-space form.
    pub fn n_states(&self) -> usize {
        self.n_states
    }
    /// Inputs it moves.
    pub fn n_inputs(&self) -> usize {
        self.n_inputs
    }
    /// Outputs it controls.
    pub fn n_outputs(&self) -> usize {
        self.n_outputs
    }
    /// The prediction matrices over the horizons.
    pub fn prediction(&self) -> &PredictionMatrices {
        &self.prediction
    }

    /// `(Hc·m) × (n + m + 2p)`: the unconstrained moves over the control horizon are
    /// `gain · [x; u(k−1); e; r]`; its first `m` rows are the applied feedback gain.
    pub fn unconstrained_gain(&self) -> &DMatrix<f64> {
        &self.gain
    }

    /// The move at sample `k` from the controller model's state `x(k)`, the input `u(k−1)`
    /// applied at the previous sample, the residual `e(k) = y(k) − ym(k)` and the setpoint `r(k)`.
    pub fn step(
        &mut self,
        model_state: &DVector<f64>,
        u_prev: &[f64],
        residual: &[f64],
        setpoint: &[f64],
    ) -> Result<MpcMove, MpcError> {
        let mut out = MpcMove { u: Vec::new(), du: Vec::new(), status: SolveStatus::Unconstrained };
        self.step_into(model_state, u_prev, residual, setpoint, &mut out)?;
        Ok(out)
    }

    /// [`Self::step`] writing into `out`, whose vectors are reused: a loop that keeps one
    /// `MpcMove` allocates nothing per step on the unconstrained path.
    pub fn step_into(
        &mut self,
        model_state: &DVector<f64>,
        u_prev: &[f64],
        residual: &[f64],
        setpoint: &[f64],
        out: &mut MpcMove,
    ) -> Result<(), MpcError> {
        let (n, m, p) = (self.n_states, self.n_inputs, self.n_outputs);
        let args: [(&'static str, &[f64], usize); 4] = [
            ("model_state", model_state.as_slice(), n),
            ("u_prev", u_prev, m),
            ("residual", residual, p),
            ("setpoint", setpoint, p),
        ];
        let mut offset = 0;
        for (field, values, expected) in args {
            if values.len() != expected {
                return Err(MpcError::StepArgument { field, expected, found: values.len() });
            }
            if let Some(index) = values.iter().position(|v| !v.is_finite()) {
                return Err(MpcError::StepNotFinite { field, index: index + 1, value: values[index] });
            }
            self.z.rows_mut(offset, expected).copy_from_slice(values);
            offset += expected;
        }

        out.du.clear();
        out.status = if self.plan.evaluate(self.z.as_slice()) {
            out.du.extend_from_slice(self.plan.leading());
            SolveStatus::Unconstrained
        } else {
            match self.qp.solve(&self.z) {
                Ok(moves) => {
                    out.du.extend_from_slice(&moves[..m]);
                    SolveStatus::Constrained
                }
                Err(reason) => {
                    out.du.extend_from_slice(self.plan.leading());
                    SolveStatus::Fallback(reason)
                }
            }
        };
        out.u.clear();
        out.u.extend(u_prev.iter().zip(&out.du).map(|(a, b)| a + b));
        if out.status != SolveStatus::Unconstrained {
            self.clip_to_hard_bounds(out, u_prev);
        }
        Ok(())
    }

    /// The interior-point solution may overshoot the hard bounds by its tolerance, and a
    /// fallback move was never checked. Input bounds win over rate bounds when `u(k−1)` lies
    /// outside them.
    fn clip_to_hard_bounds(&self, out: &mut MpcMove, u_prev: &[f64]) {
        let moves = out.du.iter_mut().zip(out.u.iter_mut());
        for ((step, value), (b, before)) in moves.zip(self.settings.input_rate_bounds.iter().zip(u_prev)) {
            if !b.contains(*step) {
                *step = b.clamp(*step);
                *value = before + *step;
            }
        }
        let Some(bounds) = &self.settings.input_bounds else {
            return;
        };
        let moves = out.du.iter_mut().zip(out.u.iter_mut());
        for ((step, value), (b, before)) in moves.zip(bounds.iter().zip(u_prev)) {
            if !b.contains(*value) {
                *value = b.clamp(*value);
                *step = *value - before;
            }
        }
    }
}

fn check_model(model: &StateSpace) -> Result<(usize, usize, usize), MpcError> {
    let (n, m, p) = (model.a.nrows(), model.b.ncols(), model.c.nrows());
    let shapes: [(&'static str, &DMatrix<f64>, usize, usize); 4] =
        [("a", &model.a, n, n), ("b", &model.b, n, m), ("c", &model.c, p, n), ("d", &model.d, p, m)];
    for (field, matrix, rows, cols) in shapes {
        if matrix.shape() != (rows, cols) {
            return Err(MpcError::ModelShape {
                field,
                expected_rows: rows,
                expected_cols: cols,
                found_rows: matrix.nrows(),
                found_cols: matrix.ncols(),
            });
        }
        if matrix.iter().any(|v| !v.is_finite()) {
            return Err(MpcError::ModelNotFinite { field });
        }
    }
    if m == 0 {
        return Err(MpcError::EmptyModel { field: "b", what: "inputs" });
    }
    if p == 0 {
        return Err(MpcError::EmptyModel { field: "c", what: "outputs" });
    }
    Ok((n, m, p))
}

fn scale_columns(mut matrix: DMatrix<f64>, factors: &[f64]) -> DMatrix<f64> {
    for (mut column, f) in matrix.column_iter_mut().zip(factors) {
        column *= *f;
    }
    matrix
}

/// Side-by-side concatenation of blocks with equal row counts (callers build them so).
fn hstack(blocks: &[DMatrix<f64>]) -> DMatrix<f64> {
    let rows = blocks[0].nrows();
    let cols = blocks.iter().map(DMatrix::ncols).sum();
    let mut out = DMatrix::zeros(rows, cols);
    let mut at = 0;
    for block in blocks {
        out.view_mut((0, at), block.shape()).copy_from(block);
        at += block.ncols();
    }
    out
}

#[cfg(test)]
mod tests;
