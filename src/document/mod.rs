//! The JSON documents the service stores and serves and the command line reads: models, the
//! simulation and analysis requests, how to read an upload and how to prepare measured data,
//! the analysis report, with their conversions to and from the domain types. `app` stores and runs them and `api` puts them on the wire (with the request types
//! of its own routes), so both depend on this room and not on each other.
//!
//! Every document that arrives from outside denies unknown fields so that a typo fails loudly
//! instead of being silently ignored; every type derives `ToSchema` so that the OpenAPI
//! document is generated from the same definitions that parse them. Conversion errors name
//! the JSON path of the field at fault (`model.submodels[0][1].tau`), whichever document the
//! model came from.

mod analysis;
pub mod comparison;
mod model;
mod preparation;
pub mod report;
mod simulation;
mod upload;

pub use analysis::{AnalysisMethod, AnalysisRequest, PaperOptionsDto};
pub use model::{ModelDto, ModelRef, OperatingPointDto, SubmodelDto, UnitsDto};
pub use preparation::{
    ChannelDto, ChannelGapDto, ChannelsDto, GapsDto, OperatingPointUsedDto, OutputOffsetDto, PreparationDto,
    PreparationRequest, ResamplingDto, SampleTimeDto, UnitsChoice,
};
pub use simulation::{
    DisturbanceDto, DisturbanceSignalDto, DisturbanceStepDto, MismatchDto, MpcDto, NoiseDto, SetpointsDto,
    SimulationRequest, parse_submodel_name,
};
pub use upload::{
    ColumnMappingDto, MAX_COLUMN_CHARS, MAX_MARKERS, SettingSource, UploadReadingDto, UploadSettings, UploadSettingsDto,
};

/// A validation failure in a request body, with the JSON path of the field at fault.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{field}: {message}")]
pub struct FieldError {
    /// Stable snake_case code, e.g. `invalid_model`.
    pub code: &'static str,
    /// JSON path, e.g. `model.submodels[0][1].tau`.
    pub field: String,
    /// What is wrong, for people.
    pub message: String,
}

impl FieldError {
    /// An error with `code` at `field`, told by `message`.
    pub fn new(code: &'static str, field: impl Into<String>, message: impl Into<String>) -> Self {
        Self { code, field: field.into(), message: message.into() }
    }
}
