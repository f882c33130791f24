//! The numerical work behind the jobs, behind a trait so that the service can be exercised
//! with engines that fail, panic or block on purpose (the job runner's guarantees are tested
//! through the API that way), while the server runs [`Numerics`].

use super::jobs::{JobFailure, Progress};
use crate::data::Dataset;
use crate::plant::TfMatrix;
use crate::sim::{ClosedLoopSpec, SimError, run_closed_loop};
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

/// What a simulation job produces.
#[derive(Debug, Clone, PartialEq)]
pub struct SimulationOutput {
    pub dataset: Dataset,
    /// A short JSON summary of the run (how the MPC solved its steps, …).
    pub summary: serde_json::Value,
}

/// The numerical work of the jobs. Implementations run on worker threads, may take long, and
/// report their progress through `progress`.
pub trait Engine: Send + Sync + 'static {
    fn simulate(&self, spec: &ClosedLoopSpec, progress: &Progress) -> Result<SimulationOutput, JobFailure>;

    /// The analysis report (`flagged`, `findings`, `extended_model`, `improvement`, …) as JSON.
    fn analyze(
        &self,
        dataset: &Dataset,
        model: &TfMatrix,
        settings: &AnalysisSettings,
        progress: &Progress,
    ) -> Result<serde_json::Value, JobFailure>;
}

/// Detection method of an analysis.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum AnalysisMethod {
    /// Partial correlation with ARX decorrelation models (the paper's default).
    #[default]
    Arx,
    /// Partial correlation with FIR decorrelation models.
    Fir,
}

/// The options of one analysis, validated against the service's limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AnalysisSettings {
    pub method: AnalysisMethod,
    /// Highest ARX/FIR order the order search may try.
    pub max_order: usize,
    /// Share of the samples that identifies; the rest validates.
    pub identification_fraction: f64,
}

/// The reference analysis searches orders 1 to 12 (its `orders.step_a`).
pub const DEFAULT_MAX_ORDER: usize = 12;
/// The paper identifies on the first half and validates on the second.
pub const DEFAULT_IDENTIFICATION_FRACTION: f64 = 0.5;

impl Default for AnalysisSettings {
    fn default() -> Self {
        Self {
            method: AnalysisMethod::default(),
            max_order: DEFAULT_MAX_ORDER,
            identification_fraction: DEFAULT_IDENTIFICATION_FRACTION,
        }
    }
}

/// The project's numerical rooms.
#[derive(Debug, Clone, Copy, Default)]
pub struct Numerics;

impl Engine for Numerics {
    fn simulate(&self, spec: &ClosedLoopSpec, progress: &Progress) -> Result<SimulationOutput, JobFailure> {
        let run = run_closed_loop(spec).map_err(sim_failure)?;
        progress.set(1.0);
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
        _dataset: &Dataset,
        _model: &TfMatrix,
        _settings: &AnalysisSettings,
        _progress: &Progress,
    ) -> Result<serde_json::Value, JobFailure> {
        // The lead wires `diagnose::analyze` here once the numerics team has written it.
        Err(JobFailure::new(
            "analysis_unavailable",
            "this build has no analysis engine yet: diagnose::analyze is not wired into the service",
        ))
    }
}

/// A simulation that validation let through but that failed while running (it diverged, …).
pub fn sim_failure(error: SimError) -> JobFailure {
    let code = match error {
        SimError::Diverged { .. } => "simulation_diverged",
        _ => "invalid_simulation",
    };
    JobFailure::new(code, error.to_string()).with_field(error.field())
}
