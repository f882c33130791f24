//! Signals and excitation: the channels × samples container, PRBS with MATLAB `idinput`
//! semantics, seeded white and coloured noise.

mod signals;

pub use signals::{Signals, SignalsError};
