//! MPC tuning with the paper's defaults, and the errors of building or stepping a controller.

use thiserror::Error;

/// A closed interval `[lo, hi]`; either end may be infinite (no bound on that side).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bounds {
    /// The lower end.
    pub lo: f64,
    /// The upper end.
    pub hi: f64,
}

impl Bounds {
    /// `(−∞, ∞)`: no bound.
    pub const UNBOUNDED: Bounds = Bounds { lo: f64::NEG_INFINITY, hi: f64::INFINITY };

    /// `[lo, hi]`.
    pub fn new(lo: f64, hi: f64) -> Self {
        Self { lo, hi }
    }

    /// `[−half_width, half_width]`.
    pub fn symmetric(half_width: f64) -> Self {
        Self { lo: -half_width, hi: half_width }
    }

    /// Whether `value` lies in the interval.
    pub fn contains(&self, value: f64) -> bool {
        self.lo <= value && value <= self.hi
    }

    /// `value` moved into the interval.
    pub fn clamp(&self, value: f64) -> f64 {
        value.max(self.lo).min(self.hi)
    }

    fn is_valid(&self) -> bool {
        !self.lo.is_nan()
            && !self.hi.is_nan()
            && self.lo <= self.hi
            && self.lo < f64::INFINITY
            && self.hi > f64::NEG_INFINITY
    }
}

/// The paper's prediction horizon (samples).
pub const PAPER_PREDICTION_HORIZON: usize = 30;
/// The paper's control horizon (moves).
pub const PAPER_CONTROL_HORIZON: usize = 20;

/// Tuning of [`super::MpcController`].
///
/// Weights are those of MATLAB's MPC toolbox: the cost is
/// `Σ_j Σ_i (wy_i·(y_i(k+j) − r_i))² + Σ_l Σ_q (wΔu_q·Δu_q(k+l))² + Σ_j Σ_q (wu_q·u_q(k+j))²`,
/// outputs over `j = 1..=prediction_horizon`, moves over the control horizon, inputs (towards 0,
/// the nominal operating point in deviation variables) over the prediction horizon. Input-rate
/// and input bounds are hard; output bounds are soft: each output with a finite bound has a
/// slack `ε ≥ 0` penalised by `slack_weight·(ε²/2 + ε)`, so the QP is always feasible when the
/// hard bounds are.
#[derive(Debug, Clone, PartialEq)]
pub struct MpcSettings {
    /// Samples the controller predicts ahead.
    pub prediction_horizon: usize,
    /// Moves it plans ahead; the input holds after the last.
    pub control_horizon: usize,
    /// One per input.
    pub input_weights: Vec<f64>,
    /// One per input; must make the QP strictly convex (positive unless the outputs alone do).
    pub input_rate_weights: Vec<f64>,
    /// One per output.
    pub output_weights: Vec<f64>,
    /// One per input; each must contain 0 (holding an input is always allowed).
    pub input_rate_bounds: Vec<Bounds>,
    /// One per input when given.
    pub input_bounds: Option<Vec<Bounds>>,
    /// One per output, deviation variables, soft.
    pub output_bounds: Vec<Bounds>,
    /// Penalty on output-bound violation.
    pub slack_weight: f64,
}

impl Default for MpcSettings {
    /// The paper's tuning for the 2×2 Wood-Berry column.
    fn default() -> Self {
        Self::for_size(2, 2)
    }
}

impl MpcSettings {
    /// The paper's tuning where it is defined by size; otherwise output weights 1, no output
    /// bounds (the paper's are the composition range of its column, meaningless elsewhere).
    pub fn for_size(n_inputs: usize, n_outputs: usize) -> Self {
        let paper = (n_inputs, n_outputs) == (2, 2);
        Self {
            prediction_horizon: PAPER_PREDICTION_HORIZON,
            control_horizon: PAPER_CONTROL_HORIZON,
            input_weights: vec![0.0; n_inputs],
            input_rate_weights: vec![0.1; n_inputs],
            output_weights: if paper { vec![1.5, 1.0] } else { vec![1.0; n_outputs] },
            input_rate_bounds: vec![Bounds::symmetric(10.0); n_inputs],
            input_bounds: None,
            // The paper's: XD and XB stay within 0..100 wt% around their 96 and 0.5 steady state.
            output_bounds: if paper {
                vec![Bounds::new(-96.0, 4.0), Bounds::new(-0.5, 99.5)]
            } else {
                vec![Bounds::UNBOUNDED; n_outputs]
            },
            slack_weight: 1e5,
        }
    }

    /// Inputs the tuning is for, by its per-input lists.
    pub fn n_inputs(&self) -> usize {
        self.input_rate_weights.len()
    }

    /// Outputs the tuning is for, by its per-output lists.
    pub fn n_outputs(&self) -> usize {
        self.output_weights.len()
    }

    /// Checks horizons, weights, bounds and that the per-channel lists agree in length.
    pub fn validate(&self) -> Result<(), MpcError> {
        if self.prediction_horizon == 0 {
            return Err(MpcError::Horizon { field: "prediction_horizon", value: 0 });
        }
        if self.control_horizon == 0 {
            return Err(MpcError::Horizon { field: "control_horizon", value: 0 });
        }
        if self.control_horizon > self.prediction_horizon {
            return Err(MpcError::ControlHorizon {
                control: self.control_horizon,
                prediction: self.prediction_horizon,
            });
        }
        let m = self.n_inputs();
        let p = self.n_outputs();
        check_len("input_weights", self.input_weights.len(), m)?;
        check_len("input_rate_bounds", self.input_rate_bounds.len(), m)?;
        check_len("output_bounds", self.output_bounds.len(), p)?;
        if let Some(bounds) = &self.input_bounds {
            check_len("input_bounds", bounds.len(), m)?;
        }
        check_weights("input_weights", &self.input_weights)?;
        check_weights("input_rate_weights", &self.input_rate_weights)?;
        check_weights("output_weights", &self.output_weights)?;
        check_bounds("input_rate_bounds", &self.input_rate_bounds)?;
        check_bounds("output_bounds", &self.output_bounds)?;
        if let Some(bounds) = &self.input_bounds {
            check_bounds("input_bounds", bounds)?;
        }
        if let Some(index) = self.input_rate_bounds.iter().position(|b| !b.contains(0.0)) {
            let b = self.input_rate_bounds[index];
            return Err(MpcError::RateBoundsExcludeZero { index: index + 1, lo: b.lo, hi: b.hi });
        }
        if !(self.slack_weight.is_finite() && self.slack_weight > 0.0) {
            return Err(MpcError::SlackWeight(self.slack_weight));
        }
        Ok(())
    }

    /// [`Self::validate`], then the sizes against a model with `n_inputs` and `n_outputs`.
    pub fn validate_for(&self, n_inputs: usize, n_outputs: usize) -> Result<(), MpcError> {
        check_len("input_rate_weights", self.n_inputs(), n_inputs)?;
        check_len("output_weights", self.n_outputs(), n_outputs)?;
        self.validate()
    }
}

impl MpcSettings {
    /// The `f64`s a controller for a model of `n_states` states, `n_inputs` inputs and
    /// `n_outputs` outputs holds at its largest, while [`super::MpcController::new`] builds it:
    /// the model's `A` (`n²`), then with `nz = n + m + 2p` the stacked prediction (`Hp·p` rows by
    /// `n`, `m` and `Hc·m` columns), the matrices that map `z` to the moves, the planned outputs
    /// and the QP's stacked limits (each `Hc·m` or `Hp·p` rows by `nz`, counted twice for the
    /// temporaries their products make), and the Hessians (`(Hc·m)²`). An estimate to refuse
    /// what cannot fit, in `f64` so that it cannot overflow.
    pub fn controller_values(&self, n_states: usize, n_inputs: usize, n_outputs: usize) -> f64 {
        let (n, m, p) = (n_states as f64, n_inputs as f64, n_outputs as f64);
        let (hp, hc) = (self.prediction_horizon as f64, self.control_horizon as f64);
        let (rows_y, moves) = (hp * p, hc * m);
        let nz = n + m + 2.0 * p;
        let model = n * n + n * (m + p) + m * p;
        let prediction = rows_y * (n + m + moves) + hp * m * (moves + m);
        let maps = 2.0 * (4.0 * moves + 3.0 * rows_y) * nz;
        let hessians = 4.0 * moves * moves;
        model + prediction + maps + hessians
    }
}

fn check_len(field: &'static str, found: usize, expected: usize) -> Result<(), MpcError> {
    if found == expected { Ok(()) } else { Err(MpcError::Length { field, expected, found }) }
}

fn check_weights(field: &'static str, weights: &[f64]) -> Result<(), MpcError> {
    match weights.iter().position(|w| !(w.is_finite() && *w >= 0.0)) {
        Some(index) => Err(MpcError::Weight { field, index: index + 1, value: weights[index] }),
        None => Ok(()),
    }
}

fn check_bounds(field: &'static str, bounds: &[Bounds]) -> Result<(), MpcError> {
    match bounds.iter().position(|b| !b.is_valid()) {
        Some(index) => Err(MpcError::Bounds { field, index: index + 1, lo: bounds[index].lo, hi: bounds[index].hi }),
        None => Ok(()),
    }
}

/// Why a controller could not be built or a step could not be taken. Indices are 1-based.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum MpcError {
    /// A horizon of 0.
    #[error("{field} must be at least 1, got {value}")]
    Horizon {
        /// Which horizon.
        field: &'static str,
        /// The value given.
        value: usize,
    },
    /// A control horizon longer than the prediction horizon.
    #[error("control_horizon ({control}) must not exceed prediction_horizon ({prediction})")]
    ControlHorizon {
        /// The control horizon.
        control: usize,
        /// The prediction horizon.
        prediction: usize,
    },
    /// A per-channel list of the wrong length.
    #[error("{field} has {found} entries, expected {expected}")]
    Length {
        /// The list.
        field: &'static str,
        /// Entries the model's channels ask for.
        expected: usize,
        /// Entries given.
        found: usize,
    },
    /// A negative or non-finite weight.
    #[error("{field}[{index}] must be finite and non-negative, got {value}")]
    Weight {
        /// The weight list.
        field: &'static str,
        /// The entry, 1-based.
        index: usize,
        /// Its value.
        value: f64,
    },
    /// An empty or NaN interval, or one without a finite point.
    #[error(
        "{field}[{index}] must be an interval lo ≤ hi without NaN and with at least one finite point, got [{lo}, {hi}]"
    )]
    Bounds {
        /// The bound list.
        field: &'static str,
        /// The entry, 1-based.
        index: usize,
        /// Its lower end.
        lo: f64,
        /// Its upper end.
        hi: f64,
    },
    /// Input-rate bounds that forbid holding the input.
    #[error("input_rate_bounds[{index}] must contain 0 so that holding the input is allowed, got [{lo}, {hi}]")]
    RateBoundsExcludeZero {
        /// The input, 1-based.
        index: usize,
        /// The lower end.
        lo: f64,
        /// The upper end.
        hi: f64,
    },
    /// A slack weight that is not finite and positive.
    #[error("slack_weight must be finite and positive, got {0}")]
    SlackWeight(f64),
    /// A model matrix of the wrong shape.
    #[error("model.{field} is {found_rows}×{found_cols}, expected {expected_rows}×{expected_cols}")]
    ModelShape {
        /// The matrix (`a`, `b`, `c` or `d`).
        field: &'static str,
        /// Rows expected.
        expected_rows: usize,
        /// Columns expected.
        expected_cols: usize,
        /// Rows found.
        found_rows: usize,
        /// Columns found.
        found_cols: usize,
    },
    /// A model without inputs or outputs.
    #[error("model.{field} is empty: the model has no {what}")]
    EmptyModel {
        /// The matrix found empty.
        field: &'static str,
        /// What the model lacks (`inputs`, `outputs`).
        what: &'static str,
    },
    /// A model matrix with a NaN or infinite entry.
    #[error("model.{field} has a non-finite entry")]
    ModelNotFinite {
        /// The matrix.
        field: &'static str,
    },
    /// The QP's Hessian is singular: some move costs nothing.
    #[error("the QP is not strictly convex for this model and tuning: make input_rate_weights positive")]
    SingularHessian,
    /// The QP solver refused the problem.
    #[error("the QP solver rejected the problem set-up: {0}")]
    SolverSetup(String),
    /// A step's argument of the wrong length.
    #[error("{field} has {found} entries, expected {expected}")]
    StepArgument {
        /// The argument (`model_state`, `u_prev`, `residual`, `setpoint`).
        field: &'static str,
        /// Entries the controller needs.
        expected: usize,
        /// Entries given.
        found: usize,
    },
    /// A step's argument with a NaN or infinite entry.
    #[error("{field}[{index}] must be finite, got {value}")]
    StepNotFinite {
        /// The argument.
        field: &'static str,
        /// The entry, 1-based.
        index: usize,
        /// Its value.
        value: f64,
    },
}

impl MpcError {
    /// The name of the field at fault, for error bodies (`output_weights[2]`, `model.b`).
    pub fn field(&self) -> String {
        match self {
            MpcError::Horizon { field, .. } | MpcError::Length { field, .. } | MpcError::StepArgument { field, .. } => {
                (*field).into()
            }
            MpcError::ControlHorizon { .. } => "control_horizon".into(),
            MpcError::Weight { field, index, .. }
            | MpcError::Bounds { field, index, .. }
            | MpcError::StepNotFinite { field, index, .. } => format!("{field}[{index}]"),
            MpcError::RateBoundsExcludeZero { index, .. } => format!("input_rate_bounds[{index}]"),
            MpcError::SlackWeight(_) => "slack_weight".into(),
            MpcError::ModelShape { field, .. }
            | MpcError::EmptyModel { field, .. }
            | MpcError::ModelNotFinite { field } => format!("model.{field}"),
            MpcError::SingularHessian => "input_rate_weights".into(),
            MpcError::SolverSetup(_) => "model".into(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_is_the_paper_tuning() {
        let s = MpcSettings::default();
        assert_eq!((s.prediction_horizon, s.control_horizon), (30, 20));
        assert_eq!(s.input_weights, vec![0.0, 0.0]);
        assert_eq!(s.input_rate_weights, vec![0.1, 0.1]);
        assert_eq!(s.output_weights, vec![1.5, 1.0]);
        assert_eq!(s.input_rate_bounds, vec![Bounds::symmetric(10.0); 2]);
        assert_eq!(s.output_bounds, vec![Bounds::new(-96.0, 4.0), Bounds::new(-0.5, 99.5)]);
        assert_eq!(s.input_bounds, None);
        assert!(s.validate().is_ok());
    }

    #[test]
    fn other_sizes_weight_every_output_by_one_without_output_bounds() {
        let s = MpcSettings::for_size(3, 4);
        assert_eq!(s.output_weights, vec![1.0; 4]);
        assert_eq!(s.output_bounds, vec![Bounds::UNBOUNDED; 4]);
        assert_eq!(s.input_rate_weights.len(), 3);
        assert!(s.validate_for(3, 4).is_ok());
        assert_eq!(s.validate_for(2, 4).unwrap_err().field(), "input_rate_weights");
    }

    #[test]
    fn validate_names_the_field_at_fault() {
        let with = |edit: fn(&mut MpcSettings)| {
            let mut s = MpcSettings::default();
            edit(&mut s);
            s.validate().unwrap_err().field()
        };
        assert_eq!(with(|s| s.prediction_horizon = 0), "prediction_horizon");
        assert_eq!(with(|s| s.control_horizon = 31), "control_horizon");
        assert_eq!(with(|s| s.output_weights[1] = -1.0), "output_weights[2]");
        assert_eq!(with(|s| s.input_rate_weights[0] = f64::NAN), "input_rate_weights[1]");
        assert_eq!(with(|s| s.output_bounds[0] = Bounds::new(1.0, 0.0)), "output_bounds[1]");
        assert_eq!(with(|s| s.input_rate_bounds[1] = Bounds::new(0.5, 1.0)), "input_rate_bounds[2]");
        assert_eq!(with(|s| s.input_bounds = Some(vec![Bounds::UNBOUNDED])), "input_bounds");
        assert_eq!(with(|s| s.input_weights.push(0.0)), "input_weights");
        assert_eq!(with(|s| s.slack_weight = 0.0), "slack_weight");
        assert_eq!(with(|s| s.output_bounds[0] = Bounds::new(f64::INFINITY, f64::INFINITY)), "output_bounds[1]");
    }
}
