//! The numerical work behind the jobs, behind a trait so that the service can be exercised
//! with engines that fail, panic or block on purpose (the job runner's guarantees are tested
//! through the API that way), while the server runs [`Numerics`].

use super::jobs::{JobFailure, Progress};
use crate::data::{Dataset, PREDICTION_TOLERANCE, PrepareError, PrepareSettings, check_predictions, prepare};
use crate::detect::{DetectError, LocaliseSettings, PaperSettings, checked_predictions};
use crate::document::PreparationDto;
use crate::document::comparison::{ComparisonDto, PREDICTION_POINTS, STEP_POINTS, StepResponseDto};
use crate::document::report::{AnalysisReport, ControllerPredictionsDto};
use crate::plant::TfMatrix;
use crate::sim::{ClosedLoopSpec, SimError, run_closed_loop_reporting};
use crate::{analysis, diagnose};

/// What a simulation job produces.
#[derive(Debug, Clone, PartialEq)]
pub struct SimulationOutput {
    /// The closed-loop data to store.
    pub dataset: Dataset,
    /// A short JSON summary of the run (how the MPC solved its steps, …).
    pub summary: serde_json::Value,
}

/// The numerical work of the jobs. Implementations run on worker threads, may take long, and
/// report their progress through `progress`.
pub trait Engine: Send + Sync + 'static {
    /// The closed loop `spec` describes, run to its end.
    fn simulate(&self, spec: &ClosedLoopSpec, progress: &Progress) -> Result<SimulationOutput, JobFailure>;

    /// The analysis report (`flagged`, `findings`, `extended_model`, `improvement`, …) as JSON.
    /// The dataset is handed over, so that preparing it need not copy it.
    fn analyze(
        &self,
        dataset: Dataset,
        model: &TfMatrix,
        options: &AnalysisOptions,
        origin: Option<&ClosedLoopSpec>,
        progress: &Progress,
    ) -> Result<Box<serde_json::value::RawValue>, JobFailure>;
}

/// The options of one analysis, validated against the service's limits.
#[derive(Debug, Clone, PartialEq)]
pub struct AnalysisOptions {
    /// Whose verdict becomes `flagged`; every method is reported.
    pub method: analysis::Method,
    /// Share of the samples (from the start) that estimation may use; the rest judge the
    /// extended model.
    pub identification_fraction: f64,
    /// Probability of flagging any submodel when the model is right (all submodels together).
    pub family_alpha: f64,
    /// How the data are made ready: units, operating point, resampling.
    pub preparation: PrepareSettings,
    /// The paper's method (its ARX and FIR runs alike): orders swept, largest lag, limit.
    pub paper: PaperSettings,
}

impl Default for AnalysisOptions {
    /// The numerics' own defaults.
    fn default() -> Self {
        let settings = analysis::AnalysisSettings::default();
        Self {
            method: settings.method,
            identification_fraction: settings.identification_fraction,
            family_alpha: settings.localise.family_alpha,
            preparation: PrepareSettings::default(),
            paper: settings.paper,
        }
    }
}

/// The project's numerical rooms.
#[derive(Debug, Clone, Copy, Default)]
pub struct Numerics;

impl Engine for Numerics {
    fn simulate(&self, spec: &ClosedLoopSpec, progress: &Progress) -> Result<SimulationOutput, JobFailure> {
        let n = spec.n_samples.max(1) as f64;
        let run = run_closed_loop_reporting(spec, &mut |p| progress.set(p.done as f64 / n)).map_err(sim_failure)?;
        let summary = serde_json::json!({
            "solve_counts": {
                "unconstrained": run.counts.unconstrained,
                "constrained": run.counts.constrained,
                "fallback": run.counts.fallback,
            },
            "qp_fraction": run.counts.qp_fraction(),
        });
        Ok(SimulationOutput { dataset: run.dataset, summary })
    }

    fn analyze(
        &self,
        dataset: Dataset,
        model: &TfMatrix,
        options: &AnalysisOptions,
        origin: Option<&ClosedLoopSpec>,
        progress: &Progress,
    ) -> Result<Box<serde_json::value::RawValue>, JobFailure> {
        let report = analysis_report(dataset, model, options, origin, &|done, stage| progress.set_stage(done, stage))?;
        serde_json::value::to_raw_value(&report).map_err(|e| JobFailure::new("internal_error", e.to_string()))
    }
}

/// The stages of an analysis, in the order it goes through them, each with the share of the
/// work taken to be done as it begins (the testing stage moves on as each output row is
/// tested). The closed-loop stage is passed over when nothing was flagged.
pub const ANALYSIS_STAGES: [(f64, &str); 5] = [
    (0.0, "preparing the data"),
    (0.05, "testing every submodel"),
    (0.65, "diagnosing the flagged submodels and judging the extension on held-out samples"),
    (0.85, "re-running the closed loop with the extended model"),
    (0.95, "comparing the predictions and writing the report"),
];

/// Tells `progress` that stage `stage` (an index into [`ANALYSIS_STAGES`]) begins.
fn begin(progress: &(dyn Fn(f64, &str) + Sync), stage: usize) {
    let (share, words) = ANALYSIS_STAGES[stage];
    progress(share, words);
}

/// The share done and the words for `step` of the analysis proper.
fn analysis_step(progress: &(dyn Fn(f64, &str) + Sync), step: analysis::AnalysisStep) {
    match step {
        analysis::AnalysisStep::Testing { done, rows } => {
            let (from, words) = ANALYSIS_STAGES[1];
            let to = ANALYSIS_STAGES[2].0;
            let share = from + (to - from) * done as f64 / rows.max(1) as f64;
            progress(share, &format!("{words} ({done} of {rows} output rows done)"));
        }
        analysis::AnalysisStep::Diagnosing => begin(progress, 2),
    }
}

/// The whole analysis of recorded data, as the service's jobs and the command line run it: the
/// data prepared (deviation variables, the model at their sample time, gaps filled and
/// excluded), checked for enough clean samples, analysed and reported with what was done, and
/// the file's own predictions `ym`, when it has them, compared with the model's. `origin` is the
/// loop the data were simulated in, when they were: the closed-loop comparison then runs on its
/// true plant instead of the extended model. `progress` hears the share done and the stage in words as each of the [`ANALYSIS_STAGES`]
/// begins, and as each output row is tested (from the threads that test them). The dataset is
/// taken because preparing it works in place.
pub fn analysis_report(
    dataset: Dataset,
    model: &TfMatrix,
    options: &AnalysisOptions,
    origin: Option<&ClosedLoopSpec>,
    progress: &(dyn Fn(f64, &str) + Sync),
) -> Result<AnalysisReport, JobFailure> {
    begin(progress, 0);
    let mut prepared = prepare(dataset, model, &options.preparation).map_err(prepare_failure)?;
    let needed = super::required_samples(options, &prepared.model).map_err(|e| super::job_failure(&e))?;
    prepared.check_clean(needed).map_err(prepare_failure)?;
    // The model's own prediction is simulated once: the file's predictions are compared with
    // it, and the analysis reads it. The file's are as large as the outputs, so they are let go
    // before the analysis needs the memory.
    let nominal = checked_predictions(&prepared.dataset, &prepared.model).map_err(detect_failure)?;
    let predictions =
        prepared.dataset.ym.as_ref().and_then(|_| {
            check_predictions(&prepared.dataset, &prepared.model, nominal.signals(), PREDICTION_TOLERANCE)
        });
    prepared.dataset.ym = None;
    let defaults = analysis::AnalysisSettings::default();
    let settings = analysis::AnalysisSettings {
        method: options.method,
        localise: LocaliseSettings { family_alpha: options.family_alpha, ..defaults.localise },
        identification_fraction: options.identification_fraction,
        paper: options.paper.clone(),
    };
    let (data, model) = (&prepared.dataset, &prepared.model);
    let analysis = analysis::analyze_predicted(data, model, nominal, &settings, &|step| analysis_step(progress, step))
        .map_err(detect_failure)?;
    // The loop the data came from is re-run when it was simulated here; other data have the
    // extended model as the only estimate of their plant. A failure costs the comparison only.
    let closed_loop = if analysis.findings.is_empty() {
        None
    } else {
        begin(progress, 3);
        let extended = &analysis.extended_model;
        match origin {
            Some(spec) => diagnose::closed_loop_comparison(spec, extended, &analysis.findings),
            None => diagnose::estimated_closed_loop_comparison(model, extended),
        }
        .ok()
    };
    begin(progress, 4);
    let preparation = PreparationDto::new(&prepared.preparation, model).with_offsets(&analysis, model);
    let comparison = diagnose::compare_predictions(
        data,
        model,
        &analysis.held_out_extension,
        &analysis.prediction,
        analysis.improvement.held_out.clone(),
        PREDICTION_POINTS,
    )
    .unestimated(&analysis.improvement.unestimated);
    let steps = diagnose::step_responses(model, &analysis.extended_model, STEP_POINTS);
    let report = AnalysisReport::new(&analysis, data.n_samples(), closed_loop.as_ref())
        .with_preparation(preparation)
        .with_comparison(ComparisonDto::from(&comparison), steps.iter().map(StepResponseDto::from).collect());
    Ok(match predictions {
        Some(check) => report.with_controller_predictions(ControllerPredictionsDto::new(&check, model)),
        None => report,
    })
}

/// Data that cannot be made ready for the analysis.
pub fn prepare_failure(error: PrepareError) -> JobFailure {
    JobFailure::new(error.code(), error.to_string()).with_field(error.field())
}

fn detect_failure(error: DetectError) -> JobFailure {
    let code = match error {
        DetectError::Dimension { .. } => "dimension_mismatch",
        DetectError::Setting { .. } => "invalid_value",
        DetectError::Unpredictable(_) => "invalid_model",
        _ => "analysis_failed",
    };
    JobFailure::new(code, error.to_string()).with_field(error.field())
}

/// A simulation that validation let through but that failed while running (it diverged, …).
pub fn sim_failure(error: SimError) -> JobFailure {
    let code = match error {
        SimError::Diverged { .. } => "simulation_diverged",
        _ => "invalid_simulation",
    };
    JobFailure::new(code, error.to_string()).with_field(error.field())
}
