//! Discrete state-space form `x(k+1) = A x(k) + B u(k)`, `y(k) = C x(k) + D u(k)`: the shape
//! the MPC predicts with and the closed loop steps with.

use nalgebra::{DMatrix, DVector};

#[derive(Debug, Clone, PartialEq)]
pub struct StateSpace {
    pub a: DMatrix<f64>,
    pub b: DMatrix<f64>,
    pub c: DMatrix<f64>,
    pub d: DMatrix<f64>,
}

impl StateSpace {
    pub fn n_states(&self) -> usize {
        self.a.nrows()
    }
    pub fn n_inputs(&self) -> usize {
        self.b.ncols()
    }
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
