//! The simulation request: the closed loop to run (mismatches, noise, setpoints, controller).

use super::{FieldError, ModelRef, SubmodelDto};
use crate::mpc::{Bounds, MpcSettings};
use crate::plant::{Perturbation, TfMatrix};
use crate::signal::{NoiseSpec, SetpointSpec, Signals};
use crate::sim::{ClosedLoopSpec, DisturbanceSignal, DisturbanceStep, FeedDisturbance, Mismatch};
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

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
    /// Mismatches injected into the plant relative to the controller's model.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub mismatches: Vec<MismatchDto>,
    /// Samples to simulate (default 2000).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(minimum = 1)]
    pub n_samples: Option<usize>,
    /// Seed of every random draw (default 1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
    /// Output measurement noise (default: the paper's σ for a 2×2, 0.001 otherwise).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub noise: Option<NoiseDto>,
    /// An unmeasured load disturbance on the outputs (default: none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub disturbance: Option<DisturbanceDto>,
    /// Setpoint excitation (default: the paper's PRBS).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub setpoints: Option<SetpointsDto>,
    /// MPC tuning; every field left out keeps the default for the model's size.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mpc: Option<MpcDto>,
    /// Name given to the dataset produced.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(max_length = 200)]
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

/// An unmeasured load disturbance: one signal entering each output through its own transfer
/// function. The measured outputs `y` carry it; the controller does not measure it, and its
/// model's prediction `ym` never contains it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
#[schema(example = json!({"signal": {"kind": "steps", "steps": [{"at": 300, "size": 0.05}, {"at": 900, "size": -0.03}]}}))]
pub struct DisturbanceDto {
    /// The disturbance's signal.
    pub signal: DisturbanceSignalDto,
    /// The path into each output: one row per output holding one submodel (the model
    /// document's submodel shape, time in the model's unit). Default: the Wood-Berry feed
    /// paths `3.8e^-8.1s/(14.9s+1)` on output 1 and `4.9e^-3.4s/(13.2s+1)` on output 2, which
    /// only a plant of two outputs and two inputs may rely on.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(example = json!([[{"gain": 3.8, "tau": 14.9, "delay": 8.1}], [{"gain": 4.9, "tau": 13.2, "delay": 3.4}]]))]
    pub path: Option<Vec<Vec<SubmodelDto>>>,
}

/// The disturbance's time course, by `kind`. Random kinds draw from their own stream of the
/// request's `seed`, so adding a disturbance leaves the setpoints and the noise unchanged.
// Read through `SignalFields`: serde buffers an internally tagged enum before it knows the
// variant, and an error inside the buffer loses its path (`steps[0].at` became `signal`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields, try_from = "SignalFields")]
#[schema(example = json!({"kind": "random_walk", "sigma": 0.001}))]
pub enum DisturbanceSignalDto {
    /// Steps that add up: each `size` is added from sample `at` on.
    Steps {
        /// In any order; steps at the same sample add up too.
        steps: Vec<DisturbanceStepDto>,
    },
    /// A random walk from 0 with independent increments N(0, sigma²) per sample.
    RandomWalk {
        /// Standard deviation of each increment (≥ 0); after k samples the walk's is σ·√k.
        sigma: f64,
    },
    /// A PRBS like the setpoints'.
    Prbs {
        /// Band `[0 band]` as in MATLAB `idinput`: each level held `round(1/band)` samples.
        band: f64,
        /// `[low, high]`.
        #[schema(min_items = 2, max_items = 2)]
        levels: [f64; 2],
    },
    /// The disturbance sample by sample.
    Series {
        /// `n_samples` finite values.
        values: Vec<f64>,
    },
}

/// Every field a disturbance signal may have, read in one pass so that errors keep their path;
/// [`DisturbanceSignalDto`]'s `TryFrom` then takes those of its `kind`.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SignalFields {
    kind: SignalKind,
    steps: Option<Vec<DisturbanceStepDto>>,
    sigma: Option<f64>,
    band: Option<f64>,
    levels: Option<[f64; 2]>,
    values: Option<Vec<f64>>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
enum SignalKind {
    Steps,
    RandomWalk,
    Prbs,
    Series,
}

impl TryFrom<SignalFields> for DisturbanceSignalDto {
    /// Worded as serde words its own errors, which the API reads for the code and the field.
    type Error = String;

    fn try_from(fields: SignalFields) -> Result<Self, String> {
        let SignalFields { kind, steps, sigma, band, levels, values } = fields;
        let (own, given): (&[&str], [(&str, bool); 5]) = (
            match kind {
                SignalKind::Steps => &["steps"],
                SignalKind::RandomWalk => &["sigma"],
                SignalKind::Prbs => &["band", "levels"],
                SignalKind::Series => &["values"],
            },
            [
                ("steps", steps.is_some()),
                ("sigma", sigma.is_some()),
                ("band", band.is_some()),
                ("levels", levels.is_some()),
                ("values", values.is_some()),
            ],
        );
        if let Some((name, _)) = given.iter().find(|(name, present)| *present && !own.contains(name)) {
            let expected = own.iter().map(|f| format!("`{f}`")).collect::<Vec<_>>().join(" or ");
            return Err(format!("unknown field `{name}`, expected `kind` or {expected}"));
        }
        let missing = |name: &str| format!("missing field `{name}`");
        Ok(match kind {
            SignalKind::Steps => DisturbanceSignalDto::Steps { steps: steps.ok_or_else(|| missing("steps"))? },
            SignalKind::RandomWalk => {
                DisturbanceSignalDto::RandomWalk { sigma: sigma.ok_or_else(|| missing("sigma"))? }
            }
            SignalKind::Prbs => DisturbanceSignalDto::Prbs {
                band: band.ok_or_else(|| missing("band"))?,
                levels: levels.ok_or_else(|| missing("levels"))?,
            },
            SignalKind::Series => DisturbanceSignalDto::Series { values: values.ok_or_else(|| missing("values"))? },
        })
    }
}

/// One step of a `steps` disturbance.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
#[schema(example = json!({"at": 300, "size": 0.05}))]
pub struct DisturbanceStepDto {
    /// The sample (0-based, below `n_samples`) from which `size` is added.
    pub at: usize,
    /// The change of the disturbance, in its own unit (lb/min for the Wood-Berry feed).
    pub size: f64,
}

/// Setpoints: one PRBS per output (`band`, `levels`) or a series given sample by sample.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
#[schema(example = json!({"band": 0.004, "levels": [[-3.0, 3.0], [-0.3, 0.3]]}))]
pub struct SetpointsDto {
    /// PRBS band `[0 band]` as in MATLAB `idinput` (0.004: each level held 250 samples).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub band: Option<f64>,
    // Described in its schema, `level_pairs`.
    /// PRBS levels `[low, high]`, one pair per setpoint.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(schema_with = level_pairs)]
    pub levels: Option<Vec<[f64; 2]>>,
    /// Setpoints sample by sample, one array per output (instead of a PRBS).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub series: Option<Vec<Vec<f64>>>,
}

/// MPC tuning. Bounds are `[low, high]`; `null` leaves that side unbounded.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct MpcDto {
    /// Samples the MPC predicts ahead.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(minimum = 1)]
    pub prediction_horizon: Option<usize>,
    /// Moves the MPC plans ahead.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(minimum = 1)]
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
    /// Bounds on each input's move per sample.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(schema_with = bound_pairs)]
    pub input_rate_bounds: Option<Vec<[Option<f64>; 2]>>,
    /// Bounds on each input's level.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(schema_with = bound_pairs)]
    pub input_bounds: Option<Vec<[Option<f64>; 2]>>,
    // Described in its schema, `output_bound_pairs`.
    /// Bounds on each output, soft: a violation costs `slack_weight`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(schema_with = output_bound_pairs)]
    pub output_bounds: Option<Vec<[Option<f64>; 2]>>,
    /// Penalty on output-bound violations.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub slack_weight: Option<f64>,
}

/// The schema of a list of `[low, high]` pairs, one per channel, or `null`; `sides` is the
/// type of each side. utoipa writes a Rust pair as an array of any length.
fn pairs(sides: utoipa::openapi::schema::SchemaType, description: Option<&str>) -> utoipa::openapi::schema::Array {
    use utoipa::openapi::schema::{ArrayBuilder, KnownFormat, ObjectBuilder, SchemaFormat, SchemaType, Type};
    let side = ObjectBuilder::new().schema_type(sides).format(Some(SchemaFormat::KnownFormat(KnownFormat::Double)));
    let pair = ArrayBuilder::new().items(side).min_items(Some(2)).max_items(Some(2));
    ArrayBuilder::new()
        .schema_type(SchemaType::from_iter([Type::Array, Type::Null]))
        .items(pair)
        .description(description)
        .build()
}

fn bound_pairs() -> utoipa::openapi::schema::Array {
    use utoipa::openapi::schema::{SchemaType, Type};
    pairs(SchemaType::from_iter([Type::Number, Type::Null]), None)
}

fn output_bound_pairs() -> utoipa::openapi::schema::Array {
    use utoipa::openapi::schema::{SchemaType, Type};
    pairs(SchemaType::from_iter([Type::Number, Type::Null]), Some("Soft bounds on the outputs (deviation variables)."))
}

fn level_pairs() -> utoipa::openapi::schema::Array {
    use utoipa::openapi::schema::{SchemaType, Type};
    pairs(SchemaType::Type(Type::Number), Some("PRBS `[low, high]` per output."))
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
            // The document's range: an int64, which every JSON reader holds exactly.
            if i64::try_from(seed).is_err() {
                return Err(FieldError::new(
                    "invalid_value",
                    "seed",
                    format!("seed must lie in 0 … {}, got {seed}", i64::MAX),
                ));
            }
            spec.seed = seed;
        }
        if let Some(noise) = &self.noise {
            spec.noise = NoiseSpec { sigma: noise.sigma.clone(), colour: noise.colour };
        }
        if let Some(disturbance) = &self.disturbance {
            spec.feed_disturbance = Some(disturbance.to_feed(&spec.model, spec.n_samples)?);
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

const PATH_FIELD: &str = "disturbance.path";

impl DisturbanceDto {
    /// The disturbance of a run of `n_samples` samples of `model`, checked with errors that name
    /// the request field (`disturbance.signal.sigma`, `disturbance.path[1][0].tau`).
    fn to_feed(&self, model: &TfMatrix, n_samples: usize) -> Result<FeedDisturbance, FieldError> {
        let path = match &self.path {
            Some(rows) => path_matrix(rows, model)?,
            None => FeedDisturbance::default_path_for(model).ok_or_else(|| {
                FieldError::new(
                    "invalid_value",
                    PATH_FIELD,
                    format!(
                        "the default path (the Wood-Berry feed paths) fits a plant of two outputs and two inputs; \
                         this one has {} outputs and {} inputs, so give one submodel per output",
                        model.n_outputs(),
                        model.n_inputs()
                    ),
                )
            })?,
        };
        let signal = self.signal.to_signal();
        signal.validate(n_samples).map_err(|e| {
            FieldError::new("invalid_simulation", format!("disturbance.signal.{}", e.field()), e.to_string())
        })?;
        Ok(FeedDisturbance { path, signals: vec![signal] })
    }
}

/// The `path` rows as a matrix of one column sampled like `model`.
fn path_matrix(rows: &[Vec<SubmodelDto>], model: &TfMatrix) -> Result<TfMatrix, FieldError> {
    if rows.len() != model.n_outputs() {
        return Err(FieldError::new(
            "invalid_value",
            PATH_FIELD,
            format!("the path has {} rows, expected one per output ({})", rows.len(), model.n_outputs()),
        ));
    }
    if let Some(i) = rows.iter().position(|row| row.len() != 1) {
        return Err(FieldError::new(
            "invalid_value",
            format!("{PATH_FIELD}[{i}]"),
            format!("row {i} has {} submodels; each row holds the one path into its output", rows[i].len()),
        ));
    }
    let submodels = rows
        .iter()
        .enumerate()
        .map(|(i, row)| row.iter().map(|s| s.clone().into_submodel(&format!("{PATH_FIELD}[{i}][0]"))).collect())
        .collect::<Result<Vec<Vec<_>>, _>>()?;
    // The matrix's own field paths start with `submodels`, which is the path itself here.
    TfMatrix::new(model.ts(), submodels, Vec::new(), Vec::new()).map_err(|e| {
        let inner = e.field();
        FieldError::new(
            "invalid_model",
            format!("{PATH_FIELD}{}", inner.trim_start_matches("submodels")),
            e.to_string(),
        )
    })
}

impl DisturbanceSignalDto {
    fn to_signal(&self) -> DisturbanceSignal {
        match self {
            DisturbanceSignalDto::Steps { steps } => {
                DisturbanceSignal::Steps(steps.iter().map(|s| DisturbanceStep { at: s.at, size: s.size }).collect())
            }
            DisturbanceSignalDto::RandomWalk { sigma } => DisturbanceSignal::RandomWalk { sigma: *sigma },
            DisturbanceSignalDto::Prbs { band, levels: [lo, hi] } => {
                DisturbanceSignal::Prbs { band: *band, levels: (*lo, *hi) }
            }
            DisturbanceSignalDto::Series { values } => DisturbanceSignal::Series(values.clone()),
        }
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
