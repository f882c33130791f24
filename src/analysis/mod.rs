//! The analysis pipeline: detect, diagnose, extend, measure, all from one dataset and one
//! model, top down through the numerical rooms.
//!
//! Flow of [`analyze`]: the three detection methods run side by side ([`run_methods`]):
//! [`crate::detect::localise`] tests every submodel on all samples, and the paper's method
//! ([`crate::detect::paper_method`]) runs with ARX and with FIR decorrelation. The chosen
//! method's flagged submodels are then diagnosed ([`crate::diagnose`]): each flagged
//! submodel's row is re-identified and its causes named, in a richer structure where detection
//! found dynamics the model's cannot express. The findings and the extended model use every
//! sample (the most precise estimate, the one to put back into the controller); the
//! improvement is measured honestly, by repeating the re-identification on the identification
//! part only (the first `identification_fraction` of the samples) and judging that extension
//! on the samples it never saw ([`crate::diagnose::improvement`]).

use crate::data::Dataset;
use crate::detect::{
    DecorrelationFamily, DetectError, Localisation, LocaliseSettings, ModelPrediction, PaperReport, PaperSettings,
    checked_predictions, localise_reporting, model_predictions, model_residuals, paper_method_on_residuals,
};
use crate::diagnose::{self, Finding, Improvement, LeadingDiagnosis, diagnose_rows, every_finding, improvement};
use crate::plant::TfMatrix;
use crate::signal::Signals;
use std::sync::atomic::{AtomicUsize, Ordering};

/// Which method's verdict becomes `flagged` (and so the findings); the others are reported
/// beside it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Method {
    /// Structured re-identification with one F test per submodel ([`crate::detect::localise`]).
    #[default]
    Structured,
    /// The paper's partial correlation with ARX or FIR decorrelation models.
    Paper(DecorrelationFamily),
}

/// How an analysis runs; the default is the structured method with the paper's ARX settings
/// beside it and half the samples held out.
#[derive(Debug, Clone, PartialEq)]
pub struct AnalysisSettings {
    /// Whose verdict becomes `flagged` and is diagnosed.
    pub method: Method,
    /// The structured localisation, and the row fits of the diagnosis.
    pub localise: LocaliseSettings,
    /// Share of the samples (from the start) that estimation may use; the rest judge the
    /// extended model.
    pub identification_fraction: f64,
    /// The paper's method as it runs with ARX decorrelation models; the FIR run takes the same
    /// settings with FIR models.
    pub paper: PaperSettings,
}

impl Default for AnalysisSettings {
    fn default() -> Self {
        Self {
            method: Method::default(),
            localise: LocaliseSettings::default(),
            identification_fraction: 0.5,
            paper: PaperSettings::arx(),
        }
    }
}

/// Everything an analysis finds in one dataset: the chosen method's verdict beside the other
/// methods' reports, the findings, the extended model and the improvement it brings.
#[derive(Debug, Clone, PartialEq)]
pub struct Analysis {
    /// The method whose verdict `flagged` is.
    pub method: Method,
    /// The submodels the chosen method calls mismatched, `(output, input)` 0-based.
    pub flagged: Vec<(usize, usize)>,
    /// The structured method's tests of every submodel, whichever method was chosen.
    pub localisation: Localisation,
    /// The paper's method with ARX decorrelation models (or why it could not run on these
    /// data).
    pub paper_arx: PaperOutcome,
    /// As `paper_arx`, with FIR decorrelation models.
    pub paper_fir: PaperOutcome,
    /// What is wrong with each flagged submodel, estimated on every sample.
    pub findings: Vec<Finding>,
    /// The model with every finding's estimate in place of its submodel.
    pub extended_model: TfMatrix,
    /// The extension estimated on the samples `0..n_identification` alone: the one
    /// `improvement` judges on the rest. A row those samples were too few to estimate keeps
    /// the model's submodels (`improvement.unestimated`).
    pub held_out_extension: TfMatrix,
    /// What `held_out_extension` gains over the model on the held-out samples.
    pub improvement: Improvement,
    /// The samples `0..n_identification` estimate the held-out extension; the rest are held
    /// out.
    pub n_identification: usize,
    /// The model's own prediction of the outputs from the inputs, `ym`, which the residuals
    /// and the improvement are measured against.
    pub prediction: Signals,
}

/// The paper's method's report, or why it could not run on the data.
pub type PaperOutcome = Result<PaperReport, DetectError>;

/// The three methods, which are independent and read the same data, side by side on the
/// work-stealing pool (as are the paper's decorrelation sweeps within each method), so that
/// whichever core is free takes the next piece of work (past [`SIDE_BY_SIDE_SAMPLES`], the
/// paper's method first and then the structured one). A panic in a method reaches the
/// caller (a job turns it into a failed job). The paper's method has no notion of excluded
/// samples, so it runs on the longest stretch without any.
pub fn run_methods(
    dataset: &Dataset,
    model: &TfMatrix,
    settings: &LocaliseSettings,
) -> (Result<Localisation, DetectError>, PaperOutcome, PaperOutcome) {
    match checked_predictions(dataset, model) {
        Err(error) => (Err(error.clone()), Err(error.clone()), Err(error)),
        Ok(ym) => {
            let (structured, arx, fir, _) =
                run_methods_with(dataset, model, ym, settings, &PaperSettings::arx(), &|| {});
            (structured, arx, fir)
        }
    }
}

/// Records up to this long have their methods run side by side. At 10^6 samples one after the
/// other took the same time (`cargo bench --bench cli`) and 20 MB less; at 50 000 it took a
/// tenth longer.
const SIDE_BY_SIDE_SAMPLES: usize = 200_000;

/// [`run_methods`] given the model's prediction `ym` of `dataset` ([`checked_predictions`]), with
/// the paper's method run with `paper`, once with its ARX decorrelation models and once with
/// FIR ones; `row_tested` is called as the structured method finishes each output row. The
/// prediction is handed back, unless a long record's was let go while the methods ran
/// (the caller simulates it again).
pub fn run_methods_with(
    dataset: &Dataset,
    model: &TfMatrix,
    ym: ModelPrediction,
    settings: &LocaliseSettings,
    paper: &PaperSettings,
    row_tested: &(dyn Fn() + Sync),
) -> (Result<Localisation, DetectError>, PaperOutcome, PaperOutcome, Option<ModelPrediction>) {
    let arx = PaperSettings { family: DecorrelationFamily::Arx, ..paper.clone() };
    let fir = PaperSettings { family: DecorrelationFamily::Fir, ..paper.clone() };
    let clean = (dataset.n_excluded() > 0).then(|| dataset.slice(dataset.longest_clean_segment()));
    let paper_data = clean.as_ref().unwrap_or(dataset);
    // Each method holds several columns as long as the record while it runs, and within each
    // the work already spreads over the cores: a long record's methods (and the paper's two
    // runs) go one after the other, which bounds the memory by the largest of them at little
    // cost in time.
    let one_at_a_time = dataset.n_samples() > SIDE_BY_SIDE_SAMPLES;
    // Both runs of the paper's method read the same residuals.
    let residuals = match &clean {
        // The longest clean stretch is simulated from rest, as a record that began there.
        Some(stretch) => model_residuals(stretch, &model_predictions(stretch, model)),
        None => model_residuals(dataset, ym.signals()),
    };
    // Neither method reads the prediction itself: a long record's, as large as its outputs,
    // goes while they run.
    let kept = (!one_at_a_time).then_some(ym);
    let paper = || {
        let run = |settings| paper_method_on_residuals(paper_data, model, &residuals, settings);
        if one_at_a_time { (run(&arx), run(&fir)) } else { rayon::join(|| run(&arx), || run(&fir)) }
    };
    let structured = || localise_reporting(dataset, model, settings, row_tested);
    let ((arx, fir), structured) = if one_at_a_time {
        let paper = paper();
        drop(residuals);
        (paper, structured())
    } else {
        rayon::join(paper, structured)
    };
    (structured, arx, fir, kept)
}

/// How far an analysis has got, as [`analyze_reporting`] tells its caller.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AnalysisStep {
    /// The methods run: the structured one has tested `done` of the model's `rows` output
    /// rows (the paper's method runs beside it).
    Testing {
        /// Output rows whose submodels are tested.
        done: usize,
        /// The model's output rows.
        rows: usize,
    },
    /// Every method has run: the flagged submodels are diagnosed, and the extension judged on
    /// the held-out samples.
    Diagnosing,
}

/// Detects, diagnoses, extends and measures, all from `dataset` and `model`.
pub fn analyze(dataset: &Dataset, model: &TfMatrix, settings: &AnalysisSettings) -> Result<Analysis, DetectError> {
    analyze_reporting(dataset, model, settings, &|_| {})
}

/// [`analyze`], telling `step` where it has got as it goes (from the pool's threads).
pub fn analyze_reporting(
    dataset: &Dataset,
    model: &TfMatrix,
    settings: &AnalysisSettings,
    step: &(dyn Fn(AnalysisStep) + Sync),
) -> Result<Analysis, DetectError> {
    analyze_predicted(dataset, model, checked_predictions(dataset, model)?, settings, step)
}

/// [`analyze_reporting`] given the model's prediction of `dataset` as [`checked_predictions`]
/// makes it: a caller that needs it before the analysis (to compare a file's own predictions
/// with it) hands it on, and the long simulation is made once.
pub fn analyze_predicted(
    dataset: &Dataset,
    model: &TfMatrix,
    prediction: ModelPrediction,
    settings: &AnalysisSettings,
    step: &(dyn Fn(AnalysisStep) + Sync),
) -> Result<Analysis, DetectError> {
    let fraction = settings.identification_fraction;
    if !(fraction > 0.0 && fraction < 1.0) {
        return Err(DetectError::Setting {
            field: "identification_fraction",
            reason: format!("must lie strictly between 0 and 1, got {fraction}"),
        });
    }
    let rows = model.n_outputs();
    let tested = AtomicUsize::new(0);
    step(AnalysisStep::Testing { done: 0, rows });
    let row_tested = || step(AnalysisStep::Testing { done: tested.fetch_add(1, Ordering::Relaxed) + 1, rows });
    let (localisation, paper_arx, paper_fir, kept) =
        run_methods_with(dataset, model, prediction, &settings.localise, &settings.paper, &row_tested);
    // A long record's prediction is simulated again for the diagnosis.
    let prediction = kept.unwrap_or_else(|| ModelPrediction::remade(dataset, model));
    let localisation = localisation?;
    step(AnalysisStep::Diagnosing);
    let flagged = match settings.method {
        Method::Structured => localisation.flagged(),
        Method::Paper(DecorrelationFamily::Arx) => paper_arx.as_ref().map_err(Clone::clone)?.flagged.clone(),
        Method::Paper(DecorrelationFamily::Fir) => paper_fir.as_ref().map_err(Clone::clone)?.flagged.clone(),
    };
    let n_identification = ((dataset.n_samples() as f64) * fraction).round() as usize;
    let diagnose_on =
        |samples: usize| diagnose_rows(dataset, model, &localisation, &flagged, samples, &settings.localise);
    // The diagnosis on every sample and the held-out check (its own diagnosis on the leading
    // samples, then the improvement on the rest) share nothing, so they run side by side.
    let (findings, improvement) = rayon::join(
        || every_finding(diagnose_on(dataset.n_samples())),
        || {
            let leading = LeadingDiagnosis::from_rows(diagnose_on(n_identification))?;
            let held_out_extension = diagnose::extended_model(model, &leading.findings);
            let improvement = improvement(
                dataset,
                model,
                prediction.signals(),
                &held_out_extension,
                &localisation.noise_models,
                &localisation.load_steps,
                n_identification..dataset.n_samples(),
            )
            .unestimated(&leading.unestimated);
            Ok::<_, DetectError>((held_out_extension, improvement))
        },
    );
    let (findings, (held_out_extension, improvement)) = (findings?, improvement?);
    let extended_model = diagnose::extended_model(model, &findings);
    Ok(Analysis {
        method: settings.method,
        flagged,
        localisation,
        paper_arx,
        paper_fir,
        findings,
        extended_model,
        held_out_extension,
        improvement,
        n_identification,
        prediction: prediction.into_signals(),
    })
}
