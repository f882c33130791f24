//! Wire types: the JSON shapes of the API's routes. The documents it shares with the store and
//! the command line (models, the simulation and analysis requests, the report) are the `document` room's,
//! re-exported here so that every wire type has one path.
//!
//! Every request type denies unknown fields so that a typo fails loudly instead of being
//! silently ignored; every type derives `ToSchema` so that the OpenAPI document is generated
//! from the same definitions that parse the requests.

pub use crate::app::JobStatus;
use crate::app::{JobRow, store::rfc3339};
pub use crate::document::{
    AnalysisMethod, AnalysisRequest, ColumnMappingDto, DisturbanceDto, DisturbanceSignalDto, DisturbanceStepDto,
    FieldError, MismatchDto, ModelDto, ModelRef, MpcDto, NoiseDto, PreparationDto, PreparationRequest, SetpointsDto,
    SettingSource, SimulationRequest, SubmodelDto, UploadReadingDto, UploadSettingsDto, parse_submodel_name,
};
use serde::{Deserialize, Serialize};
use serde_json::value::RawValue;
use utoipa::ToSchema;

/// The error body of every failure.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[schema(example = json!({"error": {"code": "invalid_model", "message": "G12.tau must not be negative, got -2", "field": "model.submodels[0][1].tau"}}))]
pub struct ErrorBody {
    /// What went wrong.
    pub error: ErrorDetail,
}

/// The detail of an error: its code, its message and the field at fault.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ErrorDetail {
    /// Stable snake_case code that scripts can match on.
    pub code: String,
    /// What went wrong, for people.
    pub message: String,
    /// The request field, CSV column or path parameter at fault, when there is one.
    pub field: Option<String>,
}

/// The answer of `GET /healthz`: the status and the job runner's load.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Health {
    /// `ok`, or `degraded` while the store cannot take more data (a full disk, the size limit
    /// reached, a read-only disk); reads and deletes still work then.
    pub status: String,
    /// Why the status is `degraded`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
    /// The server's version (the crate's).
    pub version: String,
    /// Worker threads running jobs.
    pub workers: usize,
    /// Jobs that may wait for a worker before submissions get 503.
    pub queue_capacity: usize,
    /// Jobs waiting for a worker.
    pub queued: usize,
    /// Jobs on a worker now.
    pub running: usize,
}

/// Paging of a listing, newest first.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, ToSchema, utoipa::IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct Page {
    /// Most items to return (1–1000, default 100).
    #[serde(default = "Page::default_limit")]
    #[param(minimum = 1, maximum = 1000)]
    #[schema(minimum = 1, maximum = 1000)]
    pub limit: usize,
    /// Items to skip (at most 2^53 − 1).
    #[serde(default)]
    #[param(minimum = 0, maximum = 9_007_199_254_740_991_f64)]
    #[schema(minimum = 0, maximum = 9_007_199_254_740_991_f64)]
    pub offset: usize,
}

impl Page {
    /// The most items one page holds.
    pub const MAX_LIMIT: usize = 1000;
    /// The largest integer that every JSON reader holds exactly; SQLite takes an offset as an
    /// i64, which a larger usize would overflow.
    pub const MAX_OFFSET: usize = (1 << 53) - 1;
    fn default_limit() -> usize {
        100
    }
}

impl Default for Page {
    fn default() -> Self {
        Self { limit: Self::default_limit(), offset: 0 }
    }
}

/// One page of a listing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct List<T> {
    /// This page's items.
    pub items: Vec<T>,
    /// Items in the whole collection.
    pub total: usize,
    /// The most items asked for.
    pub limit: usize,
    /// Items skipped before this page.
    pub offset: usize,
}

/// A stored dataset (without its samples).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct DatasetMeta {
    /// The dataset's id (`ds_…`).
    pub id: String,
    /// The name given at upload or simulation, if any.
    pub name: Option<String>,
    /// Samples per channel.
    pub n_samples: usize,
    /// Inputs (MVs) `u`.
    pub n_inputs: usize,
    /// Outputs (CVs) `y`, and as many setpoints `r`.
    pub n_outputs: usize,
    /// Whether the data carries the controller model's predictions `ym`.
    pub has_model_predictions: bool,
    /// `upload` or `simulation`.
    pub source: String,
    /// The simulation that produced it, for simulated data.
    pub simulation_id: Option<String>,
    /// RFC 3339 UTC.
    pub created_at: String,
    /// For uploads: the column mapping and markers of missing samples the CSV was read with,
    /// and where each came from (the upload itself, the plant it named, or neither). `null`
    /// for simulated data and for uploads stored before this was kept.
    pub reading: Option<UploadReadingDto>,
    /// Kept, with its analyses, by the retention limits (`PUT`/`DELETE …/pin`).
    pub pinned: bool,
}

/// A dataset's samples: each signal is channels × samples.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct DatasetJson {
    /// The dataset's id.
    pub id: String,
    /// Samples per channel.
    pub n_samples: usize,
    /// The sample index or time stamp of each sample.
    pub time: Vec<f64>,
    /// Setpoints, one array per output.
    pub r: Vec<Vec<f64>>,
    /// Inputs (MVs), one array per input.
    pub u: Vec<Vec<f64>>,
    /// Outputs (CVs), one array per output.
    pub y: Vec<Vec<f64>>,
    /// The controller model's predictions, when the data has them.
    pub ym: Option<Vec<Vec<f64>>>,
}

/// A first look at a dataset before it is analysed: the first rows and every column's summary,
/// with the inputs and outputs thinned for a small plot. Missing samples are `null`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct DatasetPreview {
    /// The dataset's id.
    pub id: String,
    /// Samples per channel.
    pub n_samples: usize,
    /// The columns in CSV order: `k` or `t`, `r1`…, `u1`…, `y1`…, `ym1`….
    pub columns: Vec<String>,
    /// The first `rows` samples, one array per sample in the order of `columns`.
    pub rows: Vec<Vec<Option<f64>>>,
    /// Per column, in the order of `columns`: its recorded samples, smallest, largest and mean.
    pub summary: Vec<ColumnSummaryDto>,
    /// Every `stride`-th sample of the time, the inputs and the outputs: at most `points` of
    /// each, for a plot that need not carry the whole record.
    pub plot: PreviewPlot,
}

/// One column in summary.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ColumnSummaryDto {
    /// The column's CSV name.
    pub column: String,
    /// Recorded samples (missing ones are not counted).
    pub count: usize,
    /// Smallest recorded value; `null` when nothing was recorded.
    pub min: Option<f64>,
    /// Largest recorded value.
    pub max: Option<f64>,
    /// Mean of the recorded values.
    pub mean: Option<f64>,
}

impl From<crate::data::ColumnSummary> for ColumnSummaryDto {
    fn from(s: crate::data::ColumnSummary) -> Self {
        Self { column: s.column, count: s.count, min: s.min, max: s.max, mean: s.mean }
    }
}

/// The inputs and outputs of a dataset, thinned to every `stride`-th sample.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct PreviewPlot {
    /// Samples skipped between two kept ones, plus one (1: every sample).
    pub stride: usize,
    /// The kept samples' index or time.
    pub time: Vec<f64>,
    /// Inputs (MVs), one array per input.
    pub u: Vec<Vec<Option<f64>>>,
    /// Outputs (CVs), one array per output.
    pub y: Vec<Vec<Option<f64>>>,
}

/// A dataset thinned for a chart: every sample of the window when `points` of them fit,
/// otherwise groups of consecutive samples, each as its smallest and largest value in the
/// order they occur, so that every spike a chart could show stays in it. Missing samples, and
/// groups with nothing recorded, are `null`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct DatasetPlot {
    /// The dataset's id.
    pub id: String,
    /// Samples of the whole record.
    pub n_samples: usize,
    /// The window's first sample: the last one before `from` when there is one.
    pub start: usize,
    /// One past the window's last sample, the first one after `to` included.
    pub end: usize,
    /// Samples per group (1: every sample of the window).
    pub group: usize,
    /// Per point, the index or time of the sample it stands for: per group, its first and
    /// its last sample.
    pub time: Vec<f64>,
    /// Setpoints, one array per output.
    pub r: Vec<Vec<Option<f64>>>,
    /// Inputs (MVs), one array per input.
    pub u: Vec<Vec<Option<f64>>>,
    /// Outputs (CVs), one array per output.
    pub y: Vec<Vec<Option<f64>>>,
    /// The controller model's predictions, when the data has them.
    pub ym: Option<Vec<Vec<Option<f64>>>>,
    /// `y − ym` per output, thinned as a signal of its own (the extremes of a difference are
    /// not the differences of the extremes); absent without `ym`.
    pub residual: Option<Vec<Vec<Option<f64>>>>,
}

/// What a POST of a job answers at once.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct JobAccepted {
    /// The job's id (`sim_…` or `an_…`).
    pub id: String,
    /// `queued` at once, or where a retried job stands.
    pub status: JobStatus,
}

/// A job in a listing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct JobSummary {
    /// The job's id.
    pub id: String,
    /// Where the job stands.
    pub status: JobStatus,
    /// 0 to 1.
    pub progress: f64,
    /// When it was submitted, RFC 3339 UTC.
    pub created_at: String,
    /// When it succeeded or failed, RFC 3339 UTC.
    pub finished_at: Option<String>,
    /// Simulations: the dataset produced once succeeded. Analyses: the dataset analysed.
    pub dataset_id: Option<String>,
    /// The request as submitted: what a list of past runs shows without reading each job.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub request: Option<serde_json::Value>,
    /// Analyses, once succeeded: the report's `flagged`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub flagged: Option<Vec<String>>,
    /// Analyses, once succeeded: each submodel's verdict in the report's `tests` (`mismatch`,
    /// `consistent`, `cannot_tell` or `no_path`), by `Gij`: enough for a small verdict grid.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub verdicts: Option<std::collections::BTreeMap<String, String>>,
    /// Why it failed, once failed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<ErrorDetail>,
}

/// Declares a job's view: the fields every job shows around those of its kind (`fields`,
/// placed after `attempts`), and `new`, which builds the view from the stored row.
macro_rules! job_view {
    ($(#[$meta:meta])* pub struct $name:ident { $($(#[$field_meta:meta])* pub $field:ident: $type:ty,)* }) => {
        $(#[$meta])*
        #[derive(Debug, Clone, Serialize, ToSchema)]
        pub struct $name {
            /// The job's id (`sim_…` or `an_…`).
            pub id: String,
            /// Where the job stands.
            pub status: JobStatus,
            /// 0 to 1. A simulation: the share of `n_samples` simulated, updated every 1024
            /// samples. An analysis: the share as each stage begins, as `stage` names it: 0
            /// preparing the data; 0.05 testing every submodel, moving on to 0.65 as each output
            /// row is tested; 0.65 diagnosing the flagged submodels and judging the extension on
            /// held-out samples; 0.85 re-running the closed loop with the extended model
            /// (something flagged); 0.95 comparing the predictions and writing the report.
            pub progress: f64,
            /// While an analysis runs: its stage in words, the testing stage with the output
            /// rows done (`testing every submodel (1 of 2 output rows done)`).
            #[serde(skip_serializing_if = "Option::is_none")]
            pub stage: Option<String>,
            /// How many times a worker started it; a restart that interrupts it queues it again,
            /// up to `MPMSCOPE_MAX_ATTEMPTS` starts.
            pub attempts: u32,
            $($(#[$field_meta])* pub $field: $type,)*
            /// Why it failed, once failed.
            pub error: Option<ErrorDetail>,
            /// The request as submitted.
            #[schema(value_type = serde_json::Value)]
            pub request: Box<RawValue>,
            /// When it was submitted, RFC 3339 UTC.
            pub created_at: String,
            /// When a worker last started it, RFC 3339 UTC.
            pub started_at: Option<String>,
            /// When it succeeded or failed, RFC 3339 UTC.
            pub finished_at: Option<String>,
        }

        impl $name {
            /// The view of `row`, whose stored `error` and `request` come parsed, with the
            /// fields of its kind.
            pub(crate) fn new(row: JobRow, error: Option<ErrorDetail>, request: Box<RawValue>, $($field: $type),*) -> Self {
                Self {
                    id: row.id,
                    status: row.status,
                    progress: row.progress,
                    stage: row.stage,
                    attempts: row.attempts,
                    $($field,)*
                    error,
                    request,
                    created_at: rfc3339(row.created_at),
                    started_at: row.started_at.map(rfc3339),
                    finished_at: row.finished_at.map(rfc3339),
                }
            }
        }
    };
}

job_view! {
    /// A simulation job.
    // The JSON a job stores (summary, request, report) is served as it was written: a report is
    // large, and parsing it on every read only to write it out again cost more than the read.
    pub struct SimulationView {
        /// The dataset produced, once succeeded (absent again once that dataset is deleted).
        pub dataset_id: Option<String>,
        /// How the run went (the MPC's solve counts, …), once succeeded.
        #[schema(value_type = Option<serde_json::Value>)]
        pub summary: Option<Box<RawValue>>,
    }
}

job_view! {
    /// An analysis job.
    // Its stored JSON is served as written, as a simulation's is.
    pub struct AnalysisView {
        /// The dataset analysed.
        pub dataset_id: Option<String>,
        /// The findings, once succeeded: `flagged`, `findings`, `extended_model`, `improvement`, …
        /// Stored as the job wrote it, so it is kept as JSON here; its shape is `AnalysisReport`.
        #[schema(value_type = Option<super::report::AnalysisReport>)]
        pub report: Option<Box<RawValue>>,
    }
}

/// A dry run of the first step of an analysis: how the stored data would be read against this
/// model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
#[schema(example = json!({"model": "wood-berry", "preparation": {"units": "auto"}}))]
pub struct PreparationCheck {
    /// The controller's model: a preset or stored plant name, or a model.
    pub model: ModelRef,
    /// How the data are prepared (units, operating point, gaps); the defaults when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub preparation: Option<PreparationRequest>,
}

/// A user-defined plant.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct PlantCreate {
    /// Unique name: letters, digits, `-` and `_`, at most 64 characters.
    #[schema(pattern = "^[A-Za-z0-9_-]{1,64}$")]
    pub name: String,
    /// A free text shown with the plant.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(max_length = 2000)]
    pub description: Option<String>,
    /// The plant's transfer-function matrix.
    pub model: ModelDto,
    /// How uploads that name this plant are read when they give no column mapping or markers
    /// of their own; the mapping must fit `model`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub upload: Option<UploadSettingsDto>,
}

/// A preset or user-defined plant.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct PlantView {
    /// The preset's or plant's name.
    pub name: String,
    /// `preset` or `user`.
    pub kind: String,
    /// The free text given with a user-defined plant.
    pub description: Option<String>,
    /// The plant's transfer-function matrix.
    pub model: ModelDto,
    /// Inputs of the model.
    pub n_inputs: usize,
    /// Outputs of the model.
    pub n_outputs: usize,
    /// RFC 3339 UTC; absent for presets.
    pub created_at: Option<String>,
    /// How uploads that name this plant are read when they say nothing themselves; `null`
    /// when nothing is saved (always for presets).
    pub upload: Option<UploadSettingsDto>,
}

/// The presets or plants, by name.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct PlantList {
    /// One entry per plant.
    pub items: Vec<PlantView>,
}

/// The store's size, in bytes where not a count.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct StorageView {
    /// Pages in use by the database.
    pub database_bytes: u64,
    /// Free pages inside the database file, not yet given back to the disk.
    pub free_bytes: u64,
    /// The write-ahead log on disk.
    pub wal_bytes: u64,
    /// The size limit of the database (`MPMSCOPE_MAX_STORE_BYTES`), if any.
    pub max_bytes: Option<u64>,
    /// How long datasets and finished jobs are kept (`MPMSCOPE_RETAIN_HOURS`), if limited.
    pub retain_seconds: Option<u64>,
    /// What datasets and jobs may hold before the oldest datasets go (`MPMSCOPE_RETAIN_BYTES`).
    pub retain_bytes: Option<u64>,
    /// Datasets stored.
    pub datasets: usize,
    /// The samples of all datasets.
    pub dataset_bytes: u64,
    /// Simulations and analyses.
    pub jobs: usize,
    /// Their requests, reports and errors.
    pub job_bytes: u64,
}
