//! The stability margin of a loop: the spectral radius of the unconstrained MPC closed around
//! a plant.
//!
//! Away from its bounds the MPC of [`super::run_closed_loop`] is a linear controller, so the
//! loop is a linear system and its spectral radius says whether it returns to rest (below 1)
//! or drifts away however small the excitation (above 1). With the states of the plant `xp`,
//! of the controller's model `xm` and the previous input `u(k−1)` (the same timing as the run:
//! measure, then act, then advance), the residual is `e = Cp xp − Cm xm` and the first move of
//! the unconstrained plan `Δu = Kx xm + Ku u(k−1) + Ke e + Kr r`, so with `r = 0`
//!
//! ```text
//! u(k) = L w(k),   L = [Ke Cp,  Kx − Ke Cm,  I + Ku],   w = [xp; xm; u(k−1)]
//! w(k+1) = diag(Ap, Am, 0) w(k) + [Bp; Bm; I] u(k)
//! ```
//!
//! Constraints can only be active for a while: a loop whose radius is above 1 diverges
//! until the bounds hold it, and then it cycles on them.

use super::error::SimError;
use crate::mpc::{MpcController, MpcSettings};
use crate::plant::{DiscreteModel, StateSpace, TfMatrix};
use nalgebra::DMatrix;
use nalgebra::linalg::Schur;

/// Largest state dimension of the closed loop (plant, controller model and the previous
/// input) whose eigenvalues are computed: their cost grows with its cube, and a few hundred
/// states take well under a second.
pub const MAX_LOOP_STATES: usize = 400;

/// Iterations the Schur decomposition may take before it is given up, far more than the few
/// per eigenvalue it needs on matrices of [`MAX_LOOP_STATES`] states.
const MAX_SCHUR_ITERATIONS: usize = 100 * MAX_LOOP_STATES;

/// The stability of one loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopStability {
    /// The largest eigenvalue modulus of the loop's state matrix.
    pub spectral_radius: f64,
    /// The loop's state dimension.
    pub n_states: usize,
}

impl LoopStability {
    /// Whether the unconstrained loop returns to rest from any state.
    pub fn is_stable(&self) -> bool {
        self.spectral_radius < 1.0
    }
}

/// The stability of the unconstrained MPC with `model` and `settings` controlling `plant`
/// (both at the same sample time, of the same size).
pub fn loop_stability(plant: &TfMatrix, model: &TfMatrix, settings: &MpcSettings) -> Result<LoopStability, SimError> {
    let (plant, model) = (plant.discretise(), model.discretise());
    let states = plant.n_states() + model.n_states() + model.n_inputs();
    if states > MAX_LOOP_STATES {
        return Err(SimError::LoopStates { states, limit: MAX_LOOP_STATES });
    }
    let (plant, model) = (strictly_proper("plant", &plant)?, strictly_proper("model", &model)?);
    let mpc = MpcController::new(&model, settings.clone()).map_err(SimError::Mpc)?;
    let a = closed_loop_matrix(&plant, &model, mpc.unconstrained_gain());
    Ok(LoopStability { spectral_radius: spectral_radius(a)?, n_states: states })
}

/// The realisation of a model the loop can close (no input reaches an output within the sample).
fn strictly_proper(field: &'static str, model: &DiscreteModel) -> Result<StateSpace, SimError> {
    match model.direct_feedthrough() {
        Some((output, input)) => Err(SimError::DirectFeedthrough { field, output, input }),
        None => Ok(model.realise()),
    }
}

/// The state matrix of the loop on `w = [xp; xm; u(k−1)]` (see the module documentation);
/// `gain` is the controller's [`MpcController::unconstrained_gain`].
pub fn closed_loop_matrix(plant: &StateSpace, model: &StateSpace, gain: &DMatrix<f64>) -> DMatrix<f64> {
    let (np, nm, m, p) = (plant.n_states(), model.n_states(), model.n_inputs(), model.n_outputs());
    let kx = gain.view((0, 0), (m, nm));
    let ku = gain.view((0, nm), (m, m));
    let ke = gain.view((0, nm + m), (m, p));
    let n = np + nm + m;
    let mut l = DMatrix::zeros(m, n);
    l.view_mut((0, 0), (m, np)).copy_from(&(ke * &plant.c));
    l.view_mut((0, np), (m, nm)).copy_from(&(kx - ke * &model.c));
    l.view_mut((0, np + nm), (m, m)).copy_from(&(DMatrix::identity(m, m) + ku));
    let mut input_into = DMatrix::zeros(n, m);
    input_into.view_mut((0, 0), (np, m)).copy_from(&plant.b);
    input_into.view_mut((np, 0), (nm, m)).copy_from(&model.b);
    input_into.view_mut((np + nm, 0), (m, m)).fill_with_identity();
    let mut a = input_into * l;
    let mut plant_block = a.view_mut((0, 0), (np, np));
    plant_block += &plant.a;
    let mut model_block = a.view_mut((np, np), (nm, nm));
    model_block += &model.a;
    a
}

/// The largest eigenvalue modulus of `a`.
pub fn spectral_radius(a: DMatrix<f64>) -> Result<f64, SimError> {
    let states = a.nrows();
    let schur = Schur::try_new(a, f64::EPSILON, MAX_SCHUR_ITERATIONS).ok_or(SimError::NoSpectrum { states })?;
    Ok(schur.complex_eigenvalues().iter().map(|z| z.norm()).fold(0.0, f64::max))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plant::wood_berry;
    use nalgebra::dmatrix;

    #[test]
    fn the_spectral_radius_is_the_largest_eigenvalue_modulus_complex_pairs_included() {
        // Eigenvalues 0.5 ± 0.8i (modulus √0.89) and −0.3.
        let a = dmatrix![0.5, -0.8, 0.0; 0.8, 0.5, 0.0; 0.0, 0.0, -0.3];
        assert!((spectral_radius(a).unwrap() - 0.89_f64.sqrt()).abs() < 1e-12);
    }

    #[test]
    fn the_nominal_wood_berry_loop_is_stable() {
        let stability = loop_stability(&wood_berry(), &wood_berry(), &MpcSettings::default()).unwrap();
        assert!(stability.is_stable(), "{stability:?}");
    }
}
