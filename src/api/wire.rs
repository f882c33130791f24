//! Wire types: the JSON shapes of the API (and of the command line's model files).
//!
//! Every request type denies unknown fields so that a typo fails loudly instead of being
//! silently ignored; every type derives `ToSchema` so that the OpenAPI document is generated
//! from the same definitions that parse the requests. Conversions into domain types happen
//! here, at the boundary, and their errors name the JSON path of the field at fault
//! (`model.submodels[0][1].tau`), whichever document the model came from.

pub use crate::app::JobStatus;
use crate::data::ColumnMapping;
use crate::mpc::{Bounds, MpcSettings};
use crate::plant::{Fopdt, Perturbation, Rational, Submodel, TfMatrix};
use crate::signal::{NoiseSpec, SetpointSpec, Signals};
use crate::sim::{ClosedLoopSpec, Mismatch};
use serde::{Deserialize, Deserializer, Serialize};
use serde_json::value::RawValue;
use utoipa::ToSchema;

/// A validation failure in a request body, with the JSON path of the field at fault.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{field}: {message}")]
pub struct FieldError {
    /// Stable snake_case code, e.g. `invalid_model`.
    pub code: &'static str,
    /// JSON path, e.g. `model.submodels[0][1].tau`.
    pub field: String,
    pub message: String,
}

impl FieldError {
    pub fn new(code: &'static str, field: impl Into<String>, message: impl Into<String>) -> Self {
        Self { code, field: field.into(), message: message.into() }
    }
}

/// A continuous transfer-function matrix: row i is output i, column j input j (`Gij`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
#[schema(example = json!({
    "ts": 1.0, "inputs": ["R", "S"], "outputs": ["XD", "XB"],
    "submodels": [[{"gain": 12.8, "tau": 16.7, "delay": 1.0}, {"gain": -18.9, "tau": 21.0, "delay": 3.0}],
                  [{"gain": 6.6, "tau": 10.9, "delay": 7.0}, {"gain": -19.4, "tau": 14.4, "delay": 3.0}]]
}))]
pub struct ModelDto {
    /// Sample time; `tau` and `delay` are in the same time unit.
    pub ts: f64,
    /// Input (MV) names; `u1, u2, …` when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub inputs: Option<Vec<String>>,
    /// Output (CV) names; `y1, y2, …` when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub outputs: Option<Vec<String>>,
    /// One row per output, one submodel per input.
    pub submodels: Vec<Vec<SubmodelDto>>,
}

/// One submodel: `{"gain","tau","delay"}` (first order plus dead time; `tau` and `delay`
/// default to 0), `{"num","den","delay"}` (continuous coefficients, highest power of s
/// first) or `{"gain":0}` (no path).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct SubmodelDto {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gain: Option<f64>,
    /// Time constant.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tau: Option<f64>,
    /// Dead time.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub delay: Option<f64>,
    /// Numerator coefficients, highest power of s first.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub num: Option<Vec<f64>>,
    /// Denominator coefficients, highest power of s first.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub den: Option<Vec<f64>>,
}

impl SubmodelDto {
    fn into_submodel(self, path: &str) -> Result<Submodel, FieldError> {
        let invalid = |field: &str, message: &str| FieldError::new("invalid_model", format!("{path}.{field}"), message);
        match self {
            SubmodelDto { gain: Some(0.0), tau: None, delay: None, num: None, den: None } => Ok(Submodel::Zero),
            SubmodelDto { gain: Some(gain), tau, delay, num: None, den: None } => {
                Ok(Submodel::Fopdt(Fopdt { gain, tau: tau.unwrap_or(0.0), delay: delay.unwrap_or(0.0) }))
            }
            SubmodelDto { gain: None, tau: None, delay, num: Some(num), den: Some(den) } => {
                Ok(Submodel::Rational(Rational { num, den, delay: delay.unwrap_or(0.0) }))
            }
            SubmodelDto { gain: None, tau: None, num: Some(_), den: None, .. } => {
                Err(invalid("den", "a rational submodel needs den as well as num"))
            }
            SubmodelDto { gain: None, tau: None, num: None, den: Some(_), .. } => {
                Err(invalid("num", "a rational submodel needs num as well as den"))
            }
            SubmodelDto { gain: None, num: None, den: None, .. } => {
                Err(invalid("gain", "a first-order submodel needs a gain ({\"gain\":0} means no path)"))
            }
            _ => Err(FieldError::new(
                "invalid_model",
                path,
                "give either gain, tau and delay, or num, den and delay, not a mixture",
            )),
        }
    }
}

impl From<&Submodel> for SubmodelDto {
    fn from(model: &Submodel) -> Self {
        match model {
            Submodel::Zero => SubmodelDto { gain: Some(0.0), ..Default::default() },
            Submodel::Fopdt(f) => {
                SubmodelDto { gain: Some(f.gain), tau: Some(f.tau), delay: Some(f.delay), ..Default::default() }
            }
            Submodel::Rational(r) => SubmodelDto {
                num: Some(r.num.clone()),
                den: Some(r.den.clone()),
                delay: Some(r.delay),
                ..Default::default()
            },
        }
    }
}

impl ModelDto {
    /// Validates into a [`TfMatrix`]; error fields are prefixed with `path` (`"model"`,
    /// `"plant"`, …) so they point into the document the model came from.
    pub fn into_tf_matrix(self, path: &str) -> Result<TfMatrix, FieldError> {
        let submodels = self
            .submodels
            .into_iter()
            .enumerate()
            .map(|(i, row)| {
                row.into_iter()
                    .enumerate()
                    .map(|(j, model)| model.into_submodel(&format!("{path}.submodels[{i}][{j}]")))
                    .collect::<Result<Vec<_>, _>>()
            })
            .collect::<Result<Vec<_>, _>>()?;
        TfMatrix::new(self.ts, submodels, self.inputs.unwrap_or_default(), self.outputs.unwrap_or_default())
            .map_err(|e| FieldError::new("invalid_model", format!("{path}.{}", e.field()), e.to_string()))
    }
}

impl TryFrom<ModelDto> for TfMatrix {
    type Error = FieldError;

    /// Field paths start with `model.`; use [`ModelDto::into_tf_matrix`] for another prefix.
    fn try_from(dto: ModelDto) -> Result<Self, FieldError> {
        dto.into_tf_matrix("model")
    }
}

impl From<&TfMatrix> for ModelDto {
    fn from(model: &TfMatrix) -> Self {
        ModelDto {
            ts: model.ts(),
            inputs: Some(model.inputs().to_vec()),
            outputs: Some(model.outputs().to_vec()),
            submodels: model.submodels().iter().map(|row| row.iter().map(SubmodelDto::from).collect()).collect(),
        }
    }
}

/// A plant or model given by name (a preset such as `"wood-berry"`, or a stored plant) or
/// inline as a model.
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
#[serde(untagged)]
pub enum ModelRef {
    /// A preset or a stored plant, by name.
    Name(String),
    Model(ModelDto),
}

/// Hand-written so that an inline model keeps its precise errors (an untagged enum would only
/// say that nothing matched).
impl<'de> Deserialize<'de> for ModelRef {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct Visitor;
        impl<'de> serde::de::Visitor<'de> for Visitor {
            type Value = ModelRef;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a plant name such as \"wood-berry\" or a model object {\"ts\", \"submodels\"}")
            }
            fn visit_str<E: serde::de::Error>(self, name: &str) -> Result<ModelRef, E> {
                Ok(ModelRef::Name(name.to_string()))
            }
            fn visit_map<A: serde::de::MapAccess<'de>>(self, map: A) -> Result<ModelRef, A::Error> {
                ModelDto::deserialize(serde::de::value::MapAccessDeserializer::new(map)).map(ModelRef::Model)
            }
        }
        deserializer.deserialize_any(Visitor)
    }
}

/// Names of CSV columns to read when they are not `r1.., u1.., y1.., ym1.., k|t`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
#[schema(example = json!({"r": ["SP1", "SP2"], "u": ["MV1", "MV2"], "y": ["PV1", "PV2"], "time": "t"}))]
pub struct ColumnMappingDto {
    /// Setpoint columns, one per output.
    pub r: Vec<String>,
    /// Input (MV) columns.
    pub u: Vec<String>,
    /// Output (CV) columns.
    pub y: Vec<String>,
    /// The controller model's predictions, one per output (optional).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub ym: Vec<String>,
    /// The sample index or time column (optional).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub time: Option<String>,
}

impl From<ColumnMappingDto> for ColumnMapping {
    fn from(dto: ColumnMappingDto) -> Self {
        ColumnMapping { r: dto.r, u: dto.u, y: dto.y, ym: dto.ym, time: dto.time }
    }
}

/// The error body of every failure.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[schema(example = json!({"error": {"code": "invalid_model", "message": "G12.tau must not be negative, got -2", "field": "model.submodels[0][1].tau"}}))]
pub struct ErrorBody {
    pub error: ErrorDetail,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ErrorDetail {
    /// Stable snake_case code that scripts can match on.
    pub code: String,
    /// What went wrong, for people.
    pub message: String,
    /// The request field, CSV column or path parameter at fault, when there is one.
    pub field: Option<String>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Health {
    /// Always `ok` when the server answers.
    pub status: String,
    pub version: String,
    pub workers: usize,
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
    pub limit: usize,
    /// Items to skip.
    #[serde(default)]
    pub offset: usize,
}

impl Page {
    pub const MAX_LIMIT: usize = 1000;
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
    pub items: Vec<T>,
    /// Items in the whole collection.
    pub total: usize,
    pub limit: usize,
    pub offset: usize,
}

/// A stored dataset (without its samples).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct DatasetMeta {
    pub id: String,
    pub name: Option<String>,
    pub n_samples: usize,
    pub n_inputs: usize,
    pub n_outputs: usize,
    /// Whether the data carries the controller model's predictions `ym`.
    pub has_model_predictions: bool,
    /// `upload` or `simulation`.
    pub source: String,
    /// The simulation that produced it, for simulated data.
    pub simulation_id: Option<String>,
    /// RFC 3339 UTC.
    pub created_at: String,
}

/// A dataset's samples: each signal is channels × samples.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct DatasetJson {
    pub id: String,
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

/// What a POST of a job answers at once.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct JobAccepted {
    pub id: String,
    pub status: JobStatus,
}

/// A job in a listing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct JobSummary {
    pub id: String,
    pub status: JobStatus,
    /// 0 to 1.
    pub progress: f64,
    pub created_at: String,
    pub finished_at: Option<String>,
    /// Simulations: the dataset produced once succeeded. Analyses: the dataset analysed.
    pub dataset_id: Option<String>,
}

/// A simulation job.
// The JSON a job stores (summary, request, report) is served as it was written: a report is
// large, and parsing it on every read only to write it out again cost more than the read.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct SimulationView {
    pub id: String,
    pub status: JobStatus,
    /// 0 to 1.
    pub progress: f64,
    /// The dataset produced, once succeeded.
    pub dataset_id: Option<String>,
    /// How the run went (the MPC's solve counts, …), once succeeded.
    #[schema(value_type = Option<serde_json::Value>)]
    pub summary: Option<Box<RawValue>>,
    /// Why it failed, once failed.
    pub error: Option<ErrorDetail>,
    /// The request as submitted.
    #[schema(value_type = serde_json::Value)]
    pub request: Box<RawValue>,
    pub created_at: String,
    pub started_at: Option<String>,
    pub finished_at: Option<String>,
}

/// An analysis job.
// Its stored JSON is served as written, as a simulation's is.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct AnalysisView {
    pub id: String,
    pub status: JobStatus,
    /// 0 to 1.
    pub progress: f64,
    /// The dataset analysed.
    pub dataset_id: Option<String>,
    /// The findings, once succeeded: `flagged`, `findings`, `extended_model`, `improvement`, …
    /// Stored as the job wrote it, so it is kept as JSON here; its shape is `AnalysisReport`.
    #[schema(value_type = Option<super::report::AnalysisReport>)]
    pub report: Option<Box<RawValue>>,
    /// Why it failed, once failed.
    pub error: Option<ErrorDetail>,
    /// The request as submitted.
    #[schema(value_type = serde_json::Value)]
    pub request: Box<RawValue>,
    pub created_at: String,
    pub started_at: Option<String>,
    pub finished_at: Option<String>,
}

/// A mismatch injected into the simulated plant relative to the controller model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
#[schema(example = json!({"submodel": "G11", "gain": 0.7692}))]
pub struct MismatchDto {
    /// `Gij`: output i, input j, 1-based.
    pub submodel: String,
    /// The plant's gain is this factor times the model's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gain: Option<f64>,
    /// The plant's time constant is this factor times the model's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tau: Option<f64>,
    /// The plant's dead time is the model's plus this, in time units.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub delay: Option<f64>,
}

/// A closed-loop simulation: a plant under MPC with a (perhaps wrong) controller model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
#[schema(example = json!({"plant": "wood-berry", "mismatches": [{"submodel": "G11", "gain": 0.7692}], "n_samples": 2000, "seed": 1}))]
pub struct SimulationRequest {
    /// The true plant: a preset or stored plant name, or a model.
    pub plant: ModelRef,
    /// The controller's model; the plant itself when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub model: Option<ModelRef>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub mismatches: Vec<MismatchDto>,
    /// Samples to simulate (default 2000).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub n_samples: Option<usize>,
    /// Seed of every random draw (default 1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
    /// Output measurement noise (default: the paper's σ for a 2×2, 0.001 otherwise).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub noise: Option<NoiseDto>,
    /// Setpoint excitation (default: the paper's PRBS).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub setpoints: Option<SetpointsDto>,
    /// MPC tuning; every field left out keeps the default for the model's size.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mpc: Option<MpcDto>,
    /// Name given to the dataset produced.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
}

/// Measurement noise added to each plant output.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
#[schema(example = json!({"sigma": [0.001, 0.0001]}))]
pub struct NoiseDto {
    /// Standard deviation per output.
    pub sigma: Vec<f64>,
    /// Pole `a` of a first-order colouring filter `1/(1 − a z⁻¹)`, |a| < 1; white when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub colour: Option<f64>,
}

/// Setpoints: one PRBS per output (`band`, `levels`) or a series given sample by sample.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
#[schema(example = json!({"band": 0.004, "levels": [[-3.0, 3.0], [-0.3, 0.3]]}))]
pub struct SetpointsDto {
    /// PRBS band `[0 band]` as in MATLAB `idinput` (0.004: each level held 250 samples).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub band: Option<f64>,
    /// PRBS `[low, high]` per output.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub levels: Option<Vec<[f64; 2]>>,
    /// Setpoints sample by sample, one array per output (instead of a PRBS).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub series: Option<Vec<Vec<f64>>>,
}

/// MPC tuning. Bounds are `[low, high]`; `null` leaves that side unbounded.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct MpcDto {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub prediction_horizon: Option<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub control_horizon: Option<usize>,
    /// Weight on each input's level.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub input_weights: Option<Vec<f64>>,
    /// Weight on each input's move.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub input_rate_weights: Option<Vec<f64>>,
    /// Weight on each output's tracking error.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub output_weights: Option<Vec<f64>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub input_rate_bounds: Option<Vec<[Option<f64>; 2]>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub input_bounds: Option<Vec<[Option<f64>; 2]>>,
    /// Soft bounds on the outputs (deviation variables).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub output_bounds: Option<Vec<[Option<f64>; 2]>>,
    /// Penalty on output-bound violations.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub slack_weight: Option<f64>,
}

impl SimulationRequest {
    /// Applies everything but `plant`, `model` and `name` to `spec` (which
    /// [`ClosedLoopSpec::for_model`] sized to the model); errors name the request field.
    pub fn apply_to(&self, spec: &mut ClosedLoopSpec) -> Result<(), FieldError> {
        let (m, p) = (spec.model.n_inputs(), spec.model.n_outputs());
        spec.mismatches = self
            .mismatches
            .iter()
            .enumerate()
            .map(|(index, mismatch)| mismatch.to_mismatch(&format!("mismatches[{index}]"), m, p))
            .collect::<Result<_, _>>()?;
        if let Some(n) = self.n_samples {
            spec.n_samples = n;
        }
        if let Some(seed) = self.seed {
            spec.seed = seed;
        }
        if let Some(noise) = &self.noise {
            spec.noise = NoiseSpec { sigma: noise.sigma.clone(), colour: noise.colour };
        }
        if let Some(setpoints) = &self.setpoints {
            spec.setpoints = setpoints.to_spec(&spec.setpoints)?;
        }
        if let Some(mpc) = &self.mpc {
            mpc.apply_to(&mut spec.mpc);
        }
        Ok(())
    }
}

impl MismatchDto {
    fn to_mismatch(&self, path: &str, n_inputs: usize, n_outputs: usize) -> Result<Mismatch, FieldError> {
        let field = format!("{path}.submodel");
        let (output, input) = parse_submodel_name(&self.submodel).ok_or_else(|| {
            FieldError::new("invalid_value", &field, format!("{:?} is not a submodel name like \"G12\"", self.submodel))
        })?;
        if output == 0 || input == 0 || output > n_outputs || input > n_inputs {
            return Err(FieldError::new(
                "invalid_value",
                field,
                format!("the model has G11 to G{n_outputs}{n_inputs}; there is no {}", self.submodel),
            ));
        }
        if self.gain.is_none() && self.tau.is_none() && self.delay.is_none() {
            return Err(FieldError::new("invalid_value", path, "a mismatch changes at least one of gain, tau, delay"));
        }
        let defaults = Perturbation::default();
        Ok(Mismatch {
            output: output - 1,
            input: input - 1,
            perturbation: Perturbation {
                gain_factor: self.gain.unwrap_or(defaults.gain_factor),
                tau_factor: self.tau.unwrap_or(defaults.tau_factor),
                added_delay: self.delay.unwrap_or(defaults.added_delay),
            },
        })
    }
}

/// `G12` → (1, 2); `G1_12` (for ten or more channels) → (1, 12).
pub fn parse_submodel_name(name: &str) -> Option<(usize, usize)> {
    let digits = name.strip_prefix('G').or_else(|| name.strip_prefix('g'))?;
    if let Some((i, j)) = digits.split_once('_') {
        return Some((i.parse().ok()?, j.parse().ok()?));
    }
    if digits.len() != 2 || !digits.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    let (i, j) = digits.split_at(1);
    Some((i.parse().ok()?, j.parse().ok()?))
}

impl SetpointsDto {
    fn to_spec(&self, default: &SetpointSpec) -> Result<SetpointSpec, FieldError> {
        match (&self.series, self.band, &self.levels) {
            (Some(series), None, None) => Signals::from_channels(series.clone())
                .map(SetpointSpec::Series)
                .map_err(|e| FieldError::new("invalid_value", "setpoints.series", e.to_string())),
            (Some(_), _, _) => {
                Err(FieldError::new("invalid_value", "setpoints", "give either series or band and levels, not both"))
            }
            (None, band, levels) => {
                let (default_band, default_levels) = match default {
                    SetpointSpec::Prbs { band, levels } => (*band, levels.clone()),
                    SetpointSpec::Series(_) => (crate::signal::PAPER_BAND, Vec::new()),
                };
                Ok(SetpointSpec::Prbs {
                    band: band.unwrap_or(default_band),
                    levels: levels.as_ref().map_or(default_levels, |l| l.iter().map(|[lo, hi]| (*lo, *hi)).collect()),
                })
            }
        }
    }
}

impl MpcDto {
    fn apply_to(&self, mpc: &mut MpcSettings) {
        let bounds = |list: &Vec<[Option<f64>; 2]>| -> Vec<Bounds> {
            list.iter()
                .map(|[lo, hi]| Bounds { lo: lo.unwrap_or(f64::NEG_INFINITY), hi: hi.unwrap_or(f64::INFINITY) })
                .collect()
        };
        if let Some(v) = self.prediction_horizon {
            mpc.prediction_horizon = v;
        }
        if let Some(v) = self.control_horizon {
            mpc.control_horizon = v;
        }
        if let Some(v) = &self.input_weights {
            mpc.input_weights = v.clone();
        }
        if let Some(v) = &self.input_rate_weights {
            mpc.input_rate_weights = v.clone();
        }
        if let Some(v) = &self.output_weights {
            mpc.output_weights = v.clone();
        }
        if let Some(v) = &self.input_rate_bounds {
            mpc.input_rate_bounds = bounds(v);
        }
        if let Some(v) = &self.input_bounds {
            mpc.input_bounds = Some(bounds(v));
        }
        if let Some(v) = &self.output_bounds {
            mpc.output_bounds = bounds(v);
        }
        if let Some(v) = self.slack_weight {
            mpc.slack_weight = v;
        }
    }
}

/// An analysis of a stored dataset against the controller's model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
#[schema(example = json!({"dataset_id": "ds_0123456789abcdef", "model": "wood-berry"}))]
pub struct AnalysisRequest {
    pub dataset_id: String,
    /// The controller's model: a preset or stored plant name, or a model.
    pub model: ModelRef,
    /// Whose verdict becomes `flagged` and is diagnosed (default `structured`); the report
    /// shows every method side by side.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub method: Option<AnalysisMethod>,
    /// Share of the samples, from the start, that estimation uses; the rest judge the extended
    /// model (default 0.5, the paper's halves).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub identification_fraction: Option<f64>,
    /// Probability of flagging any submodel when the model is right, all submodels together
    /// (default 0.01).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub family_alpha: Option<f64>,
}

/// Detection methods.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum AnalysisMethod {
    /// Structured re-identification, one F test per submodel, Bonferroni over all (default).
    Structured,
    /// The paper's partial correlation with ARX decorrelation models.
    PaperArx,
    /// The paper's partial correlation with FIR decorrelation models.
    PaperFir,
}

impl From<AnalysisMethod> for crate::diagnose::Method {
    fn from(method: AnalysisMethod) -> Self {
        use crate::detect::DecorrelationStructure;
        match method {
            AnalysisMethod::Structured => Self::Structured,
            AnalysisMethod::PaperArx => Self::Paper(DecorrelationStructure::Arx),
            AnalysisMethod::PaperFir => Self::Paper(DecorrelationStructure::Fir),
        }
    }
}

/// A user-defined plant.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct PlantCreate {
    /// Unique name: letters, digits, `-` and `_`, at most 64 characters.
    pub name: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub description: Option<String>,
    pub model: ModelDto,
}

/// A preset or user-defined plant.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct PlantView {
    pub name: String,
    /// `preset` or `user`.
    pub kind: String,
    pub description: Option<String>,
    pub model: ModelDto,
    pub n_inputs: usize,
    pub n_outputs: usize,
    /// RFC 3339 UTC; absent for presets.
    pub created_at: Option<String>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct PlantList {
    pub items: Vec<PlantView>,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(json: &str) -> Result<TfMatrix, FieldError> {
        let dto: ModelDto = serde_json::from_str(json).expect("the test's JSON parses");
        TfMatrix::try_from(dto)
    }

    #[test]
    fn a_model_round_trips_through_its_json() {
        let text = r#"{"ts":1.0,"inputs":["R","S"],"outputs":["XD","XB"],"submodels":[
            [{"gain":12.8,"tau":16.7,"delay":1.0},{"gain":0}],
            [{"num":[1.0],"den":[2.0,3.0,1.0],"delay":0.5},{"gain":-19.4,"tau":14.4,"delay":3.0}]]}"#;
        let model = parse(text).unwrap();
        assert_eq!(model.submodel(0, 1), &Submodel::Zero);
        assert!(matches!(model.submodel(1, 0), Submodel::Rational(_)));
        let back = TfMatrix::try_from(ModelDto::from(&model)).unwrap();
        assert_eq!(back, model);
    }

    #[test]
    fn errors_carry_the_json_path_of_the_field() {
        let cases = [
            (r#"{"ts":1,"submodels":[[{"gain":1,"tau":1},{"gain":1,"tau":-2}]]}"#, "model.submodels[0][1].tau"),
            (r#"{"ts":0,"submodels":[[{"gain":1}]]}"#, "model.ts"),
            (r#"{"ts":1,"submodels":[[{"gain":1}],[]]}"#, "model.submodels"),
            (r#"{"ts":1,"submodels":[[{"tau":1}]]}"#, "model.submodels[0][0].gain"),
            (r#"{"ts":1,"submodels":[[{"num":[1]}]]}"#, "model.submodels[0][0].den"),
            (r#"{"ts":1,"submodels":[[{"gain":1,"num":[1],"den":[1,1]}]]}"#, "model.submodels[0][0]"),
            (r#"{"ts":1,"submodels":[[{"num":[1],"den":[1,-1]}]]}"#, "model.submodels[0][0].den"),
            (r#"{"ts":1,"inputs":["a","b"],"submodels":[[{"gain":1}]]}"#, "model.inputs"),
        ];
        for (text, field) in cases {
            assert_eq!(parse(text).unwrap_err().field, field, "{text}");
        }
    }

    #[test]
    fn a_model_reference_is_a_name_or_an_inline_model() {
        let name: ModelRef = serde_json::from_str(r#""wood-berry""#).unwrap();
        assert_eq!(name, ModelRef::Name("wood-berry".into()));
        let inline: ModelRef = serde_json::from_str(r#"{"ts":1,"submodels":[[{"gain":2}]]}"#).unwrap();
        assert!(matches!(inline, ModelRef::Model(_)));
        let typo = serde_json::from_str::<ModelRef>(r#"{"ts":1,"submodel":[]}"#).unwrap_err();
        assert!(typo.to_string().contains("unknown field `submodel`"), "{typo}");
    }
}
