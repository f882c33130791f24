//! Detection: which submodels of a model the closed-loop data contradict (partial correlation
//! after Badwe et al. 2009, cross-correlation, limits, and better localisation).

mod reidentify;

pub use reidentify::{FittedRow, ReidentifyError, RowFitSettings, RowProblem};

mod localise;

pub use localise::{
    DetectError, LocaliseSettings, Localisation, SubmodelTest, check_dimensions, localise, model_predictions,
    row_targets,
};

mod crosscorr;

pub use crosscorr::{CrossCorrError, CrossCorrelation, crosscorr};
