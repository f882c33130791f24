//! Diagnosis: the cause of each flagged submodel, the extended model and the improvement it
//! brings on held-out data; and the comparisons the report shows beside them (predictions,
//! step responses, closed-loop tracking).
//!
//! Each flagged submodel's row is re-identified ([`diagnose_rows`]) and its causes named
//! ([`Cause`]), in a richer structure where detection found dynamics the model's cannot
//! express; the findings replace their submodels in the extended model ([`extended_model`]),
//! and [`improvement`] judges an extension on samples it was not estimated on.
//! [`crate::analysis`] runs these stages after detection.

mod cause;
mod closed_loop;
mod compare;
mod extend;
mod improvement;
mod pmr;

pub use cause::{Cause, CauseEvidence};
pub use closed_loop::{
    ClosedLoopComparison, ComparisonPlant, StabilityChange, SubmodelDistance, TrackingChange, closed_loop_comparison,
    estimated_closed_loop_comparison,
};
pub use compare::{
    OutputComparison, PredictionComparison, StepComparison, compare_predictions, fit_pct, step_responses,
};
pub use extend::{Finding, LeadingDiagnosis, diagnose_rows, every_finding, extended_model};
pub use improvement::{Improvement, OutputImprovement, improvement};
pub use pmr::{PmrCheck, pmr_check};
