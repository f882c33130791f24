//! Diagnosis: the cause of each flagged submodel, the extended model and the improvement it
//! brings on held-out data.
//!
//! Flow of [`analyze`]: [`crate::detect::localise`] tests every submodel on all samples; each
//! flagged submodel's row is then re-identified and its causes named ([`Cause`]), in a richer
//! structure where detection found dynamics the model's cannot express. The findings and the
//! extended model use every sample (the most precise estimate, the one to put back into the
//! controller); the improvement is measured honestly, by repeating the re-identification on the
//! identification part only (the first `identification_fraction` of the samples) and judging
//! that extension on the samples it never saw ([`improvement`]).

mod cause;
mod closed_loop;
mod extend;
mod improvement;
mod pmr;

pub use cause::{Cause, CauseEvidence};
pub use closed_loop::{ClosedLoopComparison, SubmodelDistance, TrackingChange, closed_loop_comparison};
pub use extend::Finding;
pub use improvement::{Improvement, OutputImprovement, improvement};
pub use pmr::{PmrCheck, pmr_check};

use crate::data::Dataset;
use crate::detect::{
    DecorrelationStructure, DetectError, Localisation, LocaliseSettings, PaperReport, PaperSettings, localise,
    paper_method,
};
use crate::plant::TfMatrix;
use std::sync::OnceLock;
use std::sync::atomic::{AtomicUsize, Ordering};

/// Which method's verdict becomes `flagged` (and so the findings); the others are reported
/// beside it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Method {
    /// Structured re-identification with one F test per submodel ([`crate::detect::localise`]).
    #[default]
    Structured,
    /// The paper's partial correlation with ARX or FIR decorrelation models.
    Paper(DecorrelationStructure),
}

#[derive(Debug, Clone, PartialEq)]
pub struct AnalysisSettings {
    pub method: Method,
    pub localise: LocaliseSettings,
    /// Share of the samples (from the start) that estimation may use; the rest judge the
    /// extended model.
    pub identification_fraction: f64,
}

impl Default for AnalysisSettings {
    fn default() -> Self {
        Self { method: Method::default(), localise: LocaliseSettings::default(), identification_fraction: 0.5 }
    }
}

/// Everything the default method finds in one dataset.
#[derive(Debug, Clone, PartialEq)]
pub struct Analysis {
    pub method: Method,
    /// The submodels the chosen method calls mismatched, `(output, input)` 0-based.
    pub flagged: Vec<(usize, usize)>,
    pub localisation: Localisation,
    /// The paper's method with ARX and with FIR decorrelation, side by side (or why it could
    /// not run on these data).
    pub paper_arx: Result<PaperReport, DetectError>,
    pub paper_fir: Result<PaperReport, DetectError>,
    pub findings: Vec<Finding>,
    pub extended_model: TfMatrix,
    pub improvement: Improvement,
    /// The improvement is measured with an extension estimated on `0..n_identification` only;
    /// the rest are held out.
    pub n_identification: usize,
}

pub type PaperOutcome = Result<PaperReport, DetectError>;

/// The three methods, which are independent and read the same data, on as many threads as
/// there are cores (at most three): each thread takes the next method until none is left.
/// The paper's ARX sweeps (they simulate every order) usually cost most, so they go first;
/// on two cores they then run beside the other two, which is the balanced split.
pub fn run_methods(
    dataset: &Dataset,
    model: &TfMatrix,
    settings: &LocaliseSettings,
) -> (Result<Localisation, DetectError>, PaperOutcome, PaperOutcome) {
    let (arx, structured, fir) = (OnceLock::new(), OnceLock::new(), OnceLock::new());
    let next = AtomicUsize::new(0);
    let work = || {
        loop {
            match next.fetch_add(1, Ordering::Relaxed) {
                0 => _ = arx.set(paper_method(dataset, model, &PaperSettings::arx())),
                1 => _ = structured.set(localise(dataset, model, settings)),
                2 => _ = fir.set(paper_method(dataset, model, &PaperSettings::fir())),
                _ => break,
            }
        }
    };
    let helpers = std::thread::available_parallelism().map_or(1, usize::from).clamp(1, 3) - 1;
    std::thread::scope(|scope| {
        let handles: Vec<_> = (0..helpers).map(|_| scope.spawn(work)).collect();
        work();
        // A panic in a method is the caller's to see (a job turns it into a failed job).
        for handle in handles {
            handle.join().unwrap_or_else(|panic| std::panic::resume_unwind(panic));
        }
    });
    // Every index below three was taken by a thread that returned, so every slot is set.
    let taken = "each method ran on a thread that finished";
    (structured.into_inner().expect(taken), arx.into_inner().expect(taken), fir.into_inner().expect(taken))
}

/// Detects, diagnoses, extends and measures, all from `dataset` and `model`.
pub fn analyze(dataset: &Dataset, model: &TfMatrix, settings: &AnalysisSettings) -> Result<Analysis, DetectError> {
    let fraction = settings.identification_fraction;
    if !(fraction > 0.0 && fraction < 1.0) {
        return Err(DetectError::Setting {
            field: "identification_fraction",
            reason: format!("must lie strictly between 0 and 1, got {fraction}"),
        });
    }
    let (localisation, paper_arx, paper_fir) = run_methods(dataset, model, &settings.localise);
    let localisation = localisation?;
    let flagged = match settings.method {
        Method::Structured => localisation.flagged(),
        Method::Paper(DecorrelationStructure::Arx) => paper_arx.as_ref().map_err(Clone::clone)?.flagged.clone(),
        Method::Paper(DecorrelationStructure::Fir) => paper_fir.as_ref().map_err(Clone::clone)?.flagged.clone(),
    };
    let n_identification = ((dataset.n_samples() as f64) * fraction).round() as usize;
    let diagnose_on =
        |samples: usize| extend::diagnose_flagged(dataset, model, &localisation, &flagged, samples, &settings.localise);
    let findings = diagnose_on(dataset.n_samples())?;
    let extended_model = extend::extended_model(model, &findings);
    let held_out_extension = extend::extended_model(model, &diagnose_on(n_identification)?);
    let improvement = improvement(dataset, model, &held_out_extension, n_identification..dataset.n_samples());
    Ok(Analysis {
        method: settings.method,
        flagged,
        localisation,
        paper_arx,
        paper_fir,
        findings,
        extended_model,
        improvement,
        n_identification,
    })
}
