//! Plants and models: continuous transfer-function matrices (FOPDT, rational with dead time,
//! zero), exact zero-order-hold discretisation, discrete MIMO simulation, step responses and
//! presets.

mod discrete_model;
mod discrete_tf;
mod model;
mod perturbation;
pub mod presets;
mod state_space;
mod zoh;

pub use discrete_model::{DelayLine, DiscreteModel};
pub use discrete_tf::{DiscreteTf, LagSensitivities, SampledLag, discretise};
pub use model::{Fopdt, OperatingPoint, PlantError, Rational, Submodel, SubmodelField, TfMatrix, TimeUnit, Units};
pub use perturbation::Perturbation;
pub use presets::{PRESET_NAMES, ogunnaike_ray, preset, wood_berry, wood_berry_feed};
pub use state_space::StateSpace;
