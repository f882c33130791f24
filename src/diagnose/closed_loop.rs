//! For a simulated plant: how much better the controller does with the extended model, and
//! how far each re-identified submodel is from the true one.

use super::extend::Finding;
use crate::plant::{Submodel, TfMatrix, discretise};
use crate::sim::{ClosedLoopSpec, OutputTracking, SimError, run_closed_loop, tracking_performance};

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

/// The loop run again with the extended model, beside the re-identified submodels' distances
/// from the true plant's.
#[derive(Debug, Clone, PartialEq)]
pub struct ClosedLoopComparison {
    /// Per output, the tracking before and after.
    pub tracking: Vec<TrackingChange>,
    /// Per finding, how far the model's and the estimate's submodel are from the plant's.
    pub distances: Vec<SubmodelDistance>,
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
    let before = tracking_performance(&run_closed_loop(spec)?.dataset);
    // Mismatches are relative to the controller's model: the extended loop gets the plant
    // they produced, stated outright.
    let extended_spec =
        ClosedLoopSpec { plant: plant.clone(), model: extended.clone(), mismatches: Vec::new(), ..spec.clone() };
    let after = tracking_performance(&run_closed_loop(&extended_spec)?.dataset);
    let tracking = before
        .outputs
        .iter()
        .zip(&after.outputs)
        .enumerate()
        .map(|(i, (b, a))| TrackingChange { output: i + 1, before: *b, after: *a })
        .collect();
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
    Ok(ClosedLoopComparison { tracking, distances })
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
}
