//! The closed-loop part of the report's `improvement`: the controller with the extended model
//! against the controller with the given one, on the simulated plant or on the extended model
//! as the plant's estimate.

use super::{finite, submodel_name};
use crate::diagnose::{ClosedLoopComparison, ComparisonPlant};
use crate::sim::LoopStability;
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

/// A closed loop run with the given and with the extended model in the controller.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ClosedLoopDto {
    /// The plant both loops were closed around. Reports written before the field existed
    /// compared on simulated plants only.
    #[serde(default)]
    pub plant: ClosedLoopPlant,
    /// Each output's tracking before and after.
    pub outputs: Vec<TrackingDto>,
    /// Each finding's distance from the true submodel; empty when the plant is the estimate.
    pub submodels: Vec<DistanceDto>,
    /// The stability margin of the unconstrained loop before and after; absent in reports
    /// written before it was computed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stability: Option<StabilityDto>,
}

/// Which plant a closed-loop comparison used.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum ClosedLoopPlant {
    /// The true plant of the simulation the data came from (mismatches applied), in the loop
    /// the data were recorded in.
    #[default]
    Simulated,
    /// The extended model as the estimate of a plant that is not known (uploaded data), in the
    /// default experiment for the model's size: the project's MPC tuning, PRBS setpoints,
    /// noise, seed 1 and a fixed length.
    Estimate,
}

/// Tracking error sums over the run, `Σ (r − y)²` and `Σ |r − y|`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct TrackingDto {
    /// 1-based output.
    pub output: usize,
    /// `Σ (r − y)²` with the given model in the controller.
    pub ise_before: Option<f64>,
    /// The same with the extended model.
    pub ise_after: Option<f64>,
    /// `Σ |r − y|` with the given model in the controller.
    pub iae_before: Option<f64>,
    /// The same with the extended model.
    pub iae_after: Option<f64>,
    /// `100 · (before − after) / before` of the ISE.
    pub ise_reduction_pct: Option<f64>,
    /// The extended model tracks this output worse (a larger ISE).
    #[serde(default)]
    pub worse: bool,
}

/// Relative 2-norm distance of unit-step responses from the true plant's submodel.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct DistanceDto {
    /// `Gij`.
    pub submodel: String,
    /// The given model's submodel's distance.
    pub model: Option<f64>,
    /// The estimate's distance.
    pub estimate: Option<f64>,
}

/// The spectral radius of the loop of the plant and the unconstrained MPC (the controller away
/// from its bounds is linear): below 1 the loop returns to rest from any state, above 1 it
/// drifts away until the bounds hold it. `null` where the loop has more states than its
/// eigenvalues are computed for.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct StabilityDto {
    /// With the given model in the controller.
    pub spectral_radius_before: Option<f64>,
    /// With the extended model in the controller.
    pub spectral_radius_after: Option<f64>,
    /// `spectral_radius_before` < 1.
    pub stable_before: Option<bool>,
    /// `spectral_radius_after` < 1.
    pub stable_after: Option<bool>,
}

impl From<&ClosedLoopComparison> for ClosedLoopDto {
    fn from(c: &ClosedLoopComparison) -> Self {
        let radius = |s: Option<LoopStability>| s.and_then(|s| finite(s.spectral_radius));
        let stable = |s: Option<LoopStability>| s.map(|s| s.is_stable());
        let (before, after) = (c.stability.before, c.stability.after);
        ClosedLoopDto {
            plant: match c.plant {
                ComparisonPlant::Simulated => ClosedLoopPlant::Simulated,
                ComparisonPlant::Estimate => ClosedLoopPlant::Estimate,
            },
            outputs: c
                .tracking
                .iter()
                .map(|t| TrackingDto {
                    output: t.output,
                    ise_before: finite(t.before.ise),
                    ise_after: finite(t.after.ise),
                    iae_before: finite(t.before.iae),
                    iae_after: finite(t.after.iae),
                    ise_reduction_pct: finite(100.0 * (t.before.ise - t.after.ise) / t.before.ise),
                    worse: t.got_worse(),
                })
                .collect(),
            submodels: c
                .distances
                .iter()
                .map(|d| DistanceDto {
                    submodel: submodel_name(d.output, d.input),
                    model: finite(d.model),
                    estimate: finite(d.estimate),
                })
                .collect(),
            stability: Some(StabilityDto {
                spectral_radius_before: radius(before),
                spectral_radius_after: radius(after),
                stable_before: stable(before),
                stable_after: stable(after),
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_closed_loop_section_stored_before_the_plant_and_stability_fields_still_reads() {
        let stored = r#"{"outputs":[{"output":1,"ise_before":2.0,"ise_after":1.0,"iae_before":3.0,
            "iae_after":2.0,"ise_reduction_pct":50.0}],"submodels":[{"submodel":"G11","model":0.4,"estimate":0.01}]}"#;
        let read: ClosedLoopDto = serde_json::from_str(stored).unwrap();
        assert_eq!(read.plant, ClosedLoopPlant::Simulated);
        assert!(read.stability.is_none() && !read.outputs[0].worse);
    }
}
