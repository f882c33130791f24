//! The controller with the extended model against the controller with the given one: the
//! tracking of a closed loop run with each, and the stability margin of each unconstrained loop.
//!
//! For data simulated here the plant is known: the loop the data came from is run again, and
//! each re-identified submodel is compared with the true one. For other data the extended
//! model is the best estimate of the plant there is, so the comparison closes the default
//! experiment ([`ClosedLoopSpec::for_model`]: the project's MPC tuning, PRBS setpoints and noise
//! for the model's size, seed 1, a fixed number of samples whatever the data's length) around
//! it: what deploying the extended model should gain, and whether today's controller is stable
//! on the plant the data describe.

use super::extend::Finding;
use crate::plant::{Submodel, TfMatrix, discretise};
use crate::sim::{
    ClosedLoopSpec, LoopStability, OutputTracking, SimError, loop_stability, run_closed_loop, tracking_performance,
};

/// Tracking of one output under the given and under the extended controller model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackingChange {
    /// 1-based output.
    pub output: usize,
    /// With the given model in the controller.
    pub before: OutputTracking,
    /// With the extended model in the controller.
    pub after: OutputTracking,
}

impl TrackingChange {
    /// The extended model tracks this output worse (a larger ISE): an extension that helps
    /// one output can cost another through the coupling.
    pub fn got_worse(&self) -> bool {
        self.after.ise > self.before.ise
    }
}

/// How far a submodel is from the true plant's: the relative 2-norm of the difference of the
/// unit-step responses over `STEP_SAMPLES` samples.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SubmodelDistance {
    /// 0-based output (row).
    pub output: usize,
    /// 0-based input (column).
    pub input: usize,
    /// The model's submodel against the truth.
    pub model: f64,
    /// The re-identified submodel against the truth.
    pub estimate: f64,
}

/// Which plant the loops were closed around.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ComparisonPlant {
    /// The true plant of the simulation the data came from.
    Simulated,
    /// The extended model, standing in for a plant that is not known.
    Estimate,
}

/// The stability of the unconstrained loop with the given and with the extended model in the
/// controller; `None` where it could not be computed (a loop of more than
/// [`crate::sim::MAX_LOOP_STATES`] states).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StabilityChange {
    /// With the given model in the controller.
    pub before: Option<LoopStability>,
    /// With the extended model in the controller.
    pub after: Option<LoopStability>,
}

/// The loop run with the extended model, beside the loop with the given one.
#[derive(Debug, Clone, PartialEq)]
pub struct ClosedLoopComparison {
    /// The plant of both loops.
    pub plant: ComparisonPlant,
    /// Per output, the tracking before and after.
    pub tracking: Vec<TrackingChange>,
    /// Per finding, how far the model's and the estimate's submodel are from the plant's; empty
    /// when the plant is the estimate, which has no truth to be measured against.
    pub distances: Vec<SubmodelDistance>,
    /// The unconstrained loops' stability before and after.
    pub stability: StabilityChange,
}

/// Long enough for the step responses of process submodels sampled a few times per time
/// constant to settle.
const STEP_SAMPLES: usize = 300;

/// Runs `spec` (the loop the data came from) again with `extended` as the controller's model
/// and the same plant, setpoints, noise and seed.
pub fn closed_loop_comparison(
    spec: &ClosedLoopSpec,
    extended: &TfMatrix,
    findings: &[Finding],
) -> Result<ClosedLoopComparison, SimError> {
    let plant = spec.effective_plant()?;
    // Mismatches are relative to the controller's model: both loops get the plant they
    // produced, stated outright.
    let stated = ClosedLoopSpec { plant: plant.clone(), mismatches: Vec::new(), ..spec.clone() };
    let (tracking, stability) = compare(&stated, extended)?;
    let distances = findings
        .iter()
        .map(|f| {
            let truth = plant.submodel(f.output, f.input);
            let distance = |sub: &Submodel| step_distance(sub, truth, plant.ts());
            SubmodelDistance {
                output: f.output,
                input: f.input,
                model: distance(&f.model),
                estimate: distance(&f.estimate),
            }
        })
        .collect();
    Ok(ClosedLoopComparison { plant: ComparisonPlant::Simulated, tracking, distances, stability })
}

/// The default experiment for `model` closed around `extended` as the plant, with `model` and
/// then `extended` in the controller: for data whose plant is not known.
pub fn estimated_closed_loop_comparison(
    model: &TfMatrix,
    extended: &TfMatrix,
) -> Result<ClosedLoopComparison, SimError> {
    let spec = ClosedLoopSpec { plant: extended.clone(), ..ClosedLoopSpec::for_model(model.clone()) };
    let (tracking, stability) = compare(&spec, extended)?;
    Ok(ClosedLoopComparison { plant: ComparisonPlant::Estimate, tracking, distances: Vec::new(), stability })
}

/// `spec` (its plant stated, no mismatches) as it is and with `extended` in the controller.
fn compare(spec: &ClosedLoopSpec, extended: &TfMatrix) -> Result<(Vec<TrackingChange>, StabilityChange), SimError> {
    let after_spec = ClosedLoopSpec { model: extended.clone(), ..spec.clone() };
    let before = tracking_performance(&run_closed_loop(spec)?.dataset);
    let after = tracking_performance(&run_closed_loop(&after_spec)?.dataset);
    let tracking = before
        .outputs
        .iter()
        .zip(&after.outputs)
        .enumerate()
        .map(|(i, (b, a))| TrackingChange { output: i + 1, before: *b, after: *a })
        .collect();
    // A loop too large for its eigenvalues keeps its tracking comparison.
    let margin = |s: &ClosedLoopSpec| loop_stability(&s.plant, &s.model, &s.mpc).ok();
    Ok((tracking, StabilityChange { before: margin(spec), after: margin(&after_spec) }))
}

fn step_distance(sub: &Submodel, truth: &Submodel, ts: f64) -> f64 {
    let s = discretise(sub, ts).step_response(STEP_SAMPLES);
    let t = discretise(truth, ts).step_response(STEP_SAMPLES);
    let difference = s.iter().zip(&t).map(|(a, b)| (a - b).powi(2)).sum::<f64>().sqrt();
    let size = t.iter().map(|b| b * b).sum::<f64>().sqrt();
    if size > 0.0 { difference / size } else { difference }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::analysis::{AnalysisSettings, analyze};
    use crate::plant::{Perturbation, wood_berry};
    use crate::sim::Mismatch;

    #[test]
    fn the_extended_model_tracks_better_and_its_submodel_is_closer_to_the_truth() {
        let spec = ClosedLoopSpec {
            mismatches: vec![Mismatch {
                output: 0,
                input: 0,
                perturbation: Perturbation { gain_factor: 0.6, ..Perturbation::default() },
            }],
            ..ClosedLoopSpec::default()
        };
        let data = run_closed_loop(&spec).unwrap().dataset;
        let analysis = analyze(&data, &wood_berry(), &AnalysisSettings::default()).unwrap();
        let comparison = closed_loop_comparison(&spec, &analysis.extended_model, &analysis.findings).unwrap();
        let xd = comparison.tracking[0];
        assert!(xd.after.ise < xd.before.ise, "{xd:?}");
        let g11 = comparison.distances[0];
        assert!(g11.model > 0.3 && g11.estimate < 0.01, "{g11:?}");
    }

    #[test]
    fn without_a_known_plant_the_default_experiment_is_closed_around_the_extended_model() {
        let model = wood_berry();
        let g11 =
            model.submodel(0, 0).perturbed(&Perturbation { gain_factor: 0.6, ..Perturbation::default() }).unwrap();
        let extended = model.with_submodel(0, 0, g11).unwrap();
        let comparison = estimated_closed_loop_comparison(&model, &extended).unwrap();
        assert_eq!(comparison.plant, ComparisonPlant::Estimate);
        assert!(comparison.distances.is_empty());
        let xd = comparison.tracking[0];
        assert!(xd.after.ise < xd.before.ise && !xd.got_worse(), "{xd:?}");
        let default = ClosedLoopSpec { plant: extended.clone(), ..ClosedLoopSpec::for_model(model) };
        let before = tracking_performance(&run_closed_loop(&default).unwrap().dataset);
        assert_eq!(xd.before, before.outputs[0], "the default experiment, seeded as it is");
        let after = comparison.stability.after.expect("a 2×2 loop is small enough");
        assert!(after.is_stable(), "the extended model controls its own plant: {after:?}");
    }
}
