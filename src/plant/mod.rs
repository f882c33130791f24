//! Plants and models: continuous transfer-function matrices (FOPDT, rational with dead time,
//! zero), exact zero-order-hold discretisation, discrete MIMO simulation, step responses and
//! presets.

mod model;
mod state_space;

pub use model::{Fopdt, PlantError, Rational, Submodel, SubmodelField, TfMatrix};
pub use state_space::StateSpace;
