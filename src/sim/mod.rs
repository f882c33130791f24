//! The closed loop: plant + controller model + mismatches + disturbances + seed -> Dataset.
//!
//! [`ClosedLoopSpec::default`] is the paper's experiment; [`run_closed_loop`] validates a spec
//! (typed errors naming the field), builds the plant with its mismatches, the controller and
//! every signal from the seed, and steps the loop of the paper's Fig. 1. Same spec and seed give
//! a bit-identical [`ClosedLoopRun`]. [`loop_stability`] is the spectral radius of the loop with
//! the MPC away from its bounds, where it is linear.

mod cost;
mod error;
mod performance;
mod run;
mod spec;
mod stability;

pub use cost::{JobCost, MAX_DELAY_SAMPLES, MAX_MODEL_STATES, MAX_TAU_SAMPLES, MIN_TAU_SAMPLES};
pub use error::SimError;
pub use performance::{OutputTracking, TrackingPerformance, tracking_performance};
pub use run::{ClosedLoopRun, LoopProgress, PROGRESS_EVERY, SolveCounts, run_closed_loop, run_closed_loop_reporting};
pub use spec::{
    ClosedLoopSpec, DEFAULT_NOISE_SIGMA, DisturbanceSignal, DisturbanceStep, FeedDisturbance, Mismatch,
    PAPER_N_SAMPLES, PAPER_NOISE_SIGMA,
};
pub use stability::{LoopStability, MAX_LOOP_STATES, closed_loop_matrix, loop_stability, spectral_radius};
