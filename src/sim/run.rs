//! The closed loop itself.
//!
//! Timing within sample `k`: the plant output `y(k)` is measured (plus noise and any
//! unmeasured disturbance), the controller model gives `ym(k)`, the residual is
//! `e(k) = y(k) − ym(k)`, the MPC computes `u(k)`, then plant and model both advance with
//! `u(k)`. Both start at rest (deviation variables) with `u(−1) = 0`.

use super::error::SimError;
use super::spec::{ClosedLoopSpec, streams};
use crate::data::{ChannelKind, Dataset};
use crate::mpc::{MpcController, MpcMove, SolveStatus};
use crate::plant::{DiscreteModel, StateSpace, TfMatrix};
use crate::signal::{Signals, derive_seed};
use nalgebra::DVector;

/// How often each kind of move was used.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SolveCounts {
    /// Moves where the unconstrained optimum respected every bound.
    pub unconstrained: usize,
    /// Moves the constrained QP found.
    pub constrained: usize,
    /// Moves where the QP failed and the fallback was applied.
    pub fallback: usize,
}

impl SolveCounts {
    fn record(&mut self, status: SolveStatus) {
        match status {
            SolveStatus::Unconstrained => self.unconstrained += 1,
            SolveStatus::Constrained => self.constrained += 1,
            SolveStatus::Fallback(_) => self.fallback += 1,
        }
    }

    /// Moves in all.
    pub fn total(&self) -> usize {
        self.unconstrained + self.constrained + self.fallback
    }

    /// Share of steps that needed the QP (solved or failed), 0 for an empty run.
    pub fn qp_fraction(&self) -> f64 {
        match self.total() {
            0 => 0.0,
            total => (self.constrained + self.fallback) as f64 / total as f64,
        }
    }
}

/// The outcome of [`run_closed_loop`].
#[derive(Debug, Clone, PartialEq)]
pub struct ClosedLoopRun {
    /// `time` is the sample index `k`; `ym` is always present.
    pub dataset: Dataset,
    /// How each sample's move was obtained.
    pub statuses: Vec<SolveStatus>,
    /// How often each kind of move was used.
    pub counts: SolveCounts,
    /// The plant that was simulated, mismatches applied.
    pub plant: TfMatrix,
}

/// Simulates the plant under the MPC for `spec.n_samples` samples.
pub fn run_closed_loop(spec: &ClosedLoopSpec) -> Result<ClosedLoopRun, SimError> {
    run_closed_loop_reporting(spec, &mut |_| {})
}

/// How often [`run_closed_loop_reporting`] says how far it has got, in samples: often enough
/// for a progress bar, rarely enough to cost nothing against the MPC's step.
pub const PROGRESS_EVERY: usize = 1024;

/// How far a closed loop has got, as [`run_closed_loop_reporting`] tells its caller: the
/// samples `0..done` are final, so a caller can put them out while the loop goes on.
pub struct LoopProgress<'a> {
    /// Samples simulated so far.
    pub done: usize,
    r: &'a Signals,
    u: &'a Signals,
    y: &'a Signals,
    ym: &'a Signals,
}

impl LoopProgress<'_> {
    /// The finished samples `from..done` of every channel with its kind, in the order of the
    /// dataset's columns: `r`, `u`, `y`, then `ym`.
    pub fn finished_columns(&self, from: usize) -> impl Iterator<Item = (ChannelKind, &[f64])> {
        let (start, end) = (from.min(self.done), self.done);
        let groups =
            [(ChannelKind::R, self.r), (ChannelKind::U, self.u), (ChannelKind::Y, self.y), (ChannelKind::Ym, self.ym)];
        groups.into_iter().flat_map(move |(kind, s)| s.channels().iter().map(move |c| (kind, &c[start..end])))
    }
}

/// [`run_closed_loop`], telling `samples_done` how far it has got (with the finished samples)
/// every [`PROGRESS_EVERY`] samples and once at the end.
pub fn run_closed_loop_reporting(
    spec: &ClosedLoopSpec,
    samples_done: &mut dyn FnMut(LoopProgress<'_>),
) -> Result<ClosedLoopRun, SimError> {
    spec.validate()?;
    let plant_tf = spec.effective_plant()?;
    let plant = plant_tf.discretise();
    let model = spec.model.discretise();
    check_strictly_proper("plant", &plant)?;
    check_strictly_proper("model", &model)?;
    // Only the controller's model is realised in state space, which its prediction matrices need
    // (`validate` has bounded its state dimension); the plant runs as a delay line, linear in
    // its dead times.
    let model_state_space = model.realise();
    let mut mpc = MpcController::new(&model_state_space, spec.mpc.clone()).map_err(SimError::Mpc)?;

    let n = spec.n_samples;
    let (m, p) = (model.n_inputs(), model.n_outputs());
    let r = spec
        .setpoints
        .generate(p, n, derive_seed(spec.seed, streams::SETPOINTS))
        .map_err(|e| SimError::signal("setpoints", e))?;
    // y starts as everything that is not the plant's response to u, which is added per sample.
    let mut y =
        spec.noise.generate(n, derive_seed(spec.seed, streams::NOISE)).map_err(|e| SimError::signal("noise", e))?;
    if let Some(feed) = &spec.feed_disturbance {
        let effect = feed.path.discretise().simulate(&feed.generate(n, spec.seed)?);
        for i in 0..p {
            for (yk, dk) in y.channel_mut(i).iter_mut().zip(effect.channel(i)) {
                *yk += dk;
            }
        }
    }

    let mut ym = Signals::zeros(p, n);
    let mut u = Signals::zeros(m, n);
    let mut statuses = Vec::with_capacity(n);
    let mut counts = SolveCounts::default();
    let mut plant_state = plant.delay_line();
    let mut model_state = Stepper::new(&model_state_space);
    let mut u_prev = vec![0.0; m];
    let mut mv = MpcMove { u: vec![0.0; m], du: vec![0.0; m], status: SolveStatus::Unconstrained };
    let mut residual = vec![0.0; p];
    let mut setpoint = vec![0.0; p];
    for k in 0..n {
        if k % PROGRESS_EVERY == 0 {
            samples_done(LoopProgress { done: k, r: &r, u: &u, y: &y, ym: &ym });
        }
        let yp = plant_state.output();
        let ymk = model_state.output();
        for i in 0..p {
            let yk = &mut y.channel_mut(i)[k];
            *yk += yp[i];
            if !yk.is_finite() {
                return Err(SimError::Diverged { sample: k, field: "y" });
            }
            residual[i] = *yk - ymk[i];
            ym.channel_mut(i)[k] = ymk[i];
            setpoint[i] = r.channel(i)[k];
        }
        mpc.step_into(model_state.state(), &u_prev, &residual, &setpoint, &mut mv).map_err(SimError::Mpc)?;
        if mv.u.iter().any(|v| !v.is_finite()) {
            return Err(SimError::Diverged { sample: k, field: "u" });
        }
        for (j, &value) in mv.u.iter().enumerate() {
            u.channel_mut(j)[k] = value;
        }
        plant_state.advance(&mv.u);
        model_state.advance(&mv.u);
        u_prev.copy_from_slice(&mv.u);
        counts.record(mv.status);
        statuses.push(mv.status);
    }
    samples_done(LoopProgress { done: n, r: &r, u: &u, y: &y, ym: &ym });

    let time = (0..n).map(|k| k as f64).collect();
    let dataset = Dataset::new(Some(time), r, u, y, Some(ym)).map_err(SimError::Dataset)?;
    Ok(ClosedLoopRun { dataset, statuses, counts, plant: plant_tf })
}

/// The loop measures before it acts, so no output may depend on the same sample's input.
fn check_strictly_proper(field: &'static str, model: &DiscreteModel) -> Result<(), SimError> {
    match model.direct_feedthrough() {
        Some((output, input)) => Err(SimError::DirectFeedthrough { field, output, input }),
        None => Ok(()),
    }
}

/// A state-space model stepped in place without allocating. The realisations of sampled
/// transfer-function matrices are mostly shift registers and small diagonal blocks, so `A`,
/// `B` and `C` are stored by their non-zeros: a step then costs a few dozen multiply-adds
/// instead of the dense `n²`.
struct Stepper {
    a: SparseRows,
    b: SparseRows,
    c: SparseRows,
    x: DVector<f64>,
    next: DVector<f64>,
    y: Vec<f64>,
}

impl Stepper {
    fn new(ss: &StateSpace) -> Self {
        Self {
            a: SparseRows::new(&ss.a),
            b: SparseRows::new(&ss.b),
            c: SparseRows::new(&ss.c),
            x: DVector::zeros(ss.n_states()),
            next: DVector::zeros(ss.n_states()),
            y: vec![0.0; ss.n_outputs()],
        }
    }

    fn state(&self) -> &DVector<f64> {
        &self.x
    }

    /// `C x` (the loop has checked that `D = 0`).
    fn output(&mut self) -> &[f64] {
        self.c.apply(self.x.as_slice(), &mut self.y, false);
        &self.y
    }

    fn advance(&mut self, u: &[f64]) {
        self.a.apply(self.x.as_slice(), self.next.as_mut_slice(), false);
        self.b.apply(u, self.next.as_mut_slice(), true);
        std::mem::swap(&mut self.x, &mut self.next);
    }
}

/// A matrix by rows of its non-zero entries (compressed sparse rows).
struct SparseRows {
    row_start: Vec<usize>,
    cols: Vec<usize>,
    values: Vec<f64>,
}

impl SparseRows {
    fn new(dense: &nalgebra::DMatrix<f64>) -> Self {
        let mut row_start = vec![0];
        let mut cols = Vec::new();
        let mut values = Vec::new();
        for row in dense.row_iter() {
            for (col, &value) in row.iter().enumerate() {
                if value != 0.0 {
                    cols.push(col);
                    values.push(value);
                }
            }
            row_start.push(cols.len());
        }
        Self { row_start, cols, values }
    }

    /// `out = M x`, or `out += M x` when `accumulate`.
    fn apply(&self, x: &[f64], out: &mut [f64], accumulate: bool) {
        for (row, slot) in out.iter_mut().enumerate() {
            let range = self.row_start[row]..self.row_start[row + 1];
            let sum: f64 = self.cols[range.clone()].iter().zip(&self.values[range]).map(|(&c, v)| v * x[c]).sum();
            *slot = if accumulate { *slot + sum } else { sum };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plant::{Rational, Submodel};
    use nalgebra::dmatrix;

    #[test]
    fn sparse_rows_reproduce_the_dense_product() {
        let dense = dmatrix![0.0, 2.0, 0.0; -1.5, 0.0, 0.25; 0.0, 0.0, 0.0];
        let sparse = SparseRows::new(&dense);
        assert_eq!(sparse.values.len(), 3);
        let x = [1.0, -2.0, 4.0];
        let mut out = [10.0; 3];
        sparse.apply(&x, &mut out, false);
        assert_eq!(out, [-4.0, -0.5, 0.0]);
        sparse.apply(&x, &mut out, true);
        assert_eq!(out, [-8.0, -1.0, 0.0]);
    }

    #[test]
    fn a_plant_passing_its_input_straight_through_is_rejected_naming_the_submodel() {
        let lead_lag = Submodel::Rational(Rational { num: vec![3.0, 1.0], den: vec![1.5, 1.0], delay: 0.0 });
        let model = TfMatrix::new(1.0, vec![vec![Submodel::fopdt(1.0, 5.0, 1.0), lead_lag]], vec![], vec![])
            .expect("a valid model");
        let spec = ClosedLoopSpec { n_samples: 10, ..ClosedLoopSpec::for_model(model) };
        let err = run_closed_loop(&spec).expect_err("D ≠ 0 cannot be closed by a measure-then-act loop");
        assert_eq!(err, SimError::DirectFeedthrough { field: "plant", output: 0, input: 1 });
        assert_eq!(err.field(), "plant.submodels[0][1]");
    }
}
