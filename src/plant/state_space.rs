//! Discrete state-space form `x(k+1) = A x(k) + B u(k)`, `y(k) = C x(k) + D u(k)`: the shape
//! the MPC predicts with and the closed loop steps with.

use nalgebra::{DMatrix, DVector};

/// A discrete state-space model `x(k+1) = A x(k) + B u(k)`, `y(k) = C x(k) + D u(k)`.
#[derive(Debug, Clone, PartialEq)]
pub struct StateSpace {
    /// The state matrix `A`.
    pub a: DMatrix<f64>,
    /// The input matrix `B`.
    pub b: DMatrix<f64>,
    /// The output matrix `C`.
    pub c: DMatrix<f64>,
    /// The feedthrough matrix `D`.
    pub d: DMatrix<f64>,
}

impl StateSpace {
    /// States.
    pub fn n_states(&self) -> usize {
        self.a.nrows()
    }
    /// Inputs.
    pub fn n_inputs(&self) -> usize {
        self.b.ncols()
    }
    /// Outputs.
    pub fn n_outputs(&self) -> usize {
        self.c.nrows()
    }

    /// The output at the current state for input `u`: `C x + D u`.
    pub fn output(&self, x: &DVector<f64>, u: &DVector<f64>) -> DVector<f64> {
        &self.c * x + &self.d * u
    }

    /// Advances the state one sample under input `u`: `x ← A x + B u`.
    pub fn advance(&self, x: &mut DVector<f64>, u: &DVector<f64>) {
        let next = &self.a * &*x + &self.b * u;
        *x = next;
    }
}
