//! Model predictive control: prediction matrices, the unconstrained gain, the constrained QP,
//! receding horizon with IMC/DMC residual feedback and a per-step solve status.
//!
//! Build an [`MpcController`] once from the controller model ([`crate::plant::StateSpace`]) and
//! [`MpcSettings`] (default: the paper's tuning); call [`MpcController::step`] every sample with
//! the controller model's state, the previous input, the residual `y − ym` and the setpoint.

mod active_set;
mod controller;
mod plan;
mod prediction;
mod qp;
mod settings;

pub use controller::{MpcController, MpcMove, SolveStatus};
pub use prediction::PredictionMatrices;
pub use qp::FallbackReason;
pub use settings::{Bounds, MpcError, MpcSettings, PAPER_CONTROL_HORIZON, PAPER_PREDICTION_HORIZON};
