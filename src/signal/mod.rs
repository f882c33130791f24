//! Signals and excitation: the channels × samples container, PRBS with MATLAB `idinput`
//! semantics, seeded white and coloured noise, random walks, setpoint specifications.
//!
//! Everything random here is a pure function of an explicit seed: the same seed gives
//! bit-identical signals on every run and machine (ChaCha8 streams, see [`derive_seed`]).

mod error;
mod noise;
mod prbs;
pub mod robust;
mod samples;
mod seed;
mod setpoint;
mod signals;

pub use error::SignalError;
pub use noise::{NoiseSpec, random_walk, white_noise};
pub(crate) use prbs::check_levels;
pub use prbs::{clock_period, prbs, prbs_channels};
pub use samples::{SampleIndices, Samples};
pub use seed::{derive_seed, seeded_rng};
pub use setpoint::{PAPER_BAND, PAPER_LEVELS, SetpointSpec};
pub use signals::{Signals, SignalsError, median};
