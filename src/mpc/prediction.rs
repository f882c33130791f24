//! Prediction matrices of a discrete state-space model over a receding horizon.
//!
//! With moves `ΔU = [Δu(k); …; Δu(k+Hc−1)]` (and `Δu = 0` after the control horizon), the
//! stacked outputs `Y = [y(k+1); …; y(k+Hp)]` of the model started from `x(k)` with the input
//! held at `u(k−1)` before the first move are
//!
//! `Y = Ψ x(k) + Γ u(k−1) + Θ ΔU`,
//!
//! where block `j` of `Ψ` is `C A^j`, block `j` of `Γ` is the step response `S(j)` and block
//! `(j, l)` of `Θ` is `S(j − l)` for `j ≥ l` (zero above), with `S(0) = D` and
//! `S(j) = S(j−1) + C A^(j−1) B`.

use crate::plant::StateSpace;
use nalgebra::DMatrix;

/// The outputs over the prediction horizon as a function of the state and of the planned moves; see the module docs.
#[derive(Debug, Clone, PartialEq)]
pub struct PredictionMatrices {
    /// `(Hp·p) × n`: free response to the state.
    pub psi: DMatrix<f64>,
    /// `(Hp·p) × m`: response to the input held at its last value.
    pub gamma: DMatrix<f64>,
    /// `(Hp·p) × (Hc·m)`: response to the moves (the dynamic matrix of DMC).
    pub theta: DMatrix<f64>,
}

impl PredictionMatrices {
    /// Callers check that the model is consistently shaped and `1 ≤ hc ≤ hp`.
    pub fn new(model: &StateSpace, hp: usize, hc: usize) -> Self {
        let (n, m, p) = (model.n_states(), model.n_inputs(), model.n_outputs());
        let mut psi = DMatrix::zeros(hp * p, n);
        let mut gamma = DMatrix::zeros(hp * p, m);
        let mut theta = DMatrix::zeros(hp * p, hc * m);
        // steps[j] = S(j), j = 0..=hp.
        let mut steps = Vec::with_capacity(hp + 1);
        steps.push(model.d.clone());
        let mut c_a_power = model.c.clone(); // C A^(j−1) at the top of iteration j
        for j in 1..=hp {
            let next = &steps[j - 1] + &c_a_power * &model.b;
            steps.push(next);
            c_a_power = &c_a_power * &model.a;
            psi.view_mut(((j - 1) * p, 0), (p, n)).copy_from(&c_a_power);
            gamma.view_mut(((j - 1) * p, 0), (p, m)).copy_from(&steps[j]);
        }
        for j in 1..=hp {
            for l in 0..hc.min(j + 1) {
                theta.view_mut(((j - 1) * p, l * m), (p, m)).copy_from(&steps[j - l]);
            }
        }
        Self { psi, gamma, theta }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use nalgebra::{DVector, dmatrix};

    /// A 3-state, 2-input, 2-output model with direct feedthrough to exercise every term.
    pub(crate) fn test_model() -> StateSpace {
        StateSpace {
            a: dmatrix![0.9, 0.1, 0.0; 0.0, 0.8, 0.05; 0.02, 0.0, 0.7],
            b: dmatrix![1.0, 0.0; 0.3, 0.5; 0.0, 1.0],
            c: dmatrix![1.0, 0.0, 0.5; 0.0, 1.0, 0.0],
            d: dmatrix![0.1, 0.0; 0.0, 0.2],
        }
    }

    #[test]
    fn stacked_prediction_equals_step_by_step_simulation() {
        let model = test_model();
        let (hp, hc) = (7, 3);
        let pm = PredictionMatrices::new(&model, hp, hc);
        let x0 = DVector::from_vec(vec![0.3, -0.2, 1.0]);
        let u_prev = DVector::from_vec(vec![0.5, -1.0]);
        let du: Vec<f64> = (0..hc * 2).map(|i| (i as f64 * 0.7).sin()).collect();

        let mut x = x0.clone();
        let mut u = u_prev.clone();
        let mut simulated = Vec::new();
        for j in 0..hp {
            if j < hc {
                u += DVector::from_column_slice(&du[j * 2..j * 2 + 2]);
            }
            model.advance(&mut x, &u);
            // y(k+j+1) sees u(k+j+1), which equals u(k+j) except for a move at j+1 < hc.
            let u_next =
                if j + 1 < hc { &u + DVector::from_column_slice(&du[(j + 1) * 2..(j + 2) * 2]) } else { u.clone() };
            simulated.extend(model.output(&x, &u_next).iter().copied());
        }
        let predicted = &pm.psi * &x0 + &pm.gamma * &u_prev + &pm.theta * DVector::from_vec(du);
        for (a, b) in predicted.iter().zip(&simulated) {
            assert!((a - b).abs() < 1e-12, "{a} vs {b}");
        }
    }

    #[test]
    fn dynamic_matrix_is_block_lower_triangular() {
        let mut model = test_model();
        model.d = DMatrix::zeros(2, 2);
        let pm = PredictionMatrices::new(&model, 5, 4);
        // Move l cannot act before sample k+l+1 without feedthrough.
        for l in 0..4 {
            for j in 1..=l {
                assert_eq!(pm.theta.view(((j - 1) * 2, l * 2), (2, 2)).norm(), 0.0);
            }
            assert!(pm.theta.view((l * 2, l * 2), (2, 2)).norm() > 0.0);
        }
    }
}
