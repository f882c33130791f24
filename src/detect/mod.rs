//! Detection: which submodels of a model the closed-loop data contradict (partial correlation
//! after Badwe et al. 2009, cross-correlation, limits, and better localisation).

mod structure;

pub use structure::{RowStructure, StructureTest, enrich_row, structure_test};

mod localise;

pub(crate) use localise::demeaned_difference;

pub use localise::{
    DetectError, LoadSteps, Localisation, LocaliseSettings, ModelPrediction, SubmodelTest, Verdict, WhitenedRow,
    check_dimensions, checked_predictions, fit_row, localise, localise_reporting, model_predictions, row_targets,
};

mod crosscorr;

pub use crosscorr::{CrossCorrError, CrossCorrelation, crosscorr};

mod paper;

pub use paper::{
    CorrelationStatus, DecorrelationFamily, DecorrelationModel, DecorrelationRole, PaperDelays, PaperLimits,
    PaperReport, PaperSettings, SubmodelCorrelation, baseline_limits, model_residuals, paper_method,
    paper_method_on_residuals, paper_method_predicted,
};
