//! Models: a transfer-function matrix, and a reference to one by preset name or inline.

use super::FieldError;
use crate::plant::{Fopdt, OperatingPoint, Rational, Submodel, TfMatrix, TimeUnit, Units};
use serde::{Deserialize, Deserializer, Serialize};
use utoipa::ToSchema;

/// A continuous transfer-function matrix: row i is output i, column j input j (`Gij`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
#[schema(example = json!({
    "ts": 1.0, "inputs": ["R", "S"], "outputs": ["XD", "XB"],
    "submodels": [[{"gain": 12.8, "tau": 16.7, "delay": 1.0}, {"gain": -18.9, "tau": 21.0, "delay": 3.0}],
                  [{"gain": 6.6, "tau": 10.9, "delay": 7.0}, {"gain": -19.4, "tau": 14.4, "delay": 3.0}]],
    "operating_point": {"inputs": [1.95, 1.71], "outputs": [96.0, 0.5]},
    "units": {"inputs": ["lb/min", "lb/min"], "outputs": ["wt %", "wt %"], "time": "min"}
}))]
pub struct ModelDto {
    /// Sample time; `tau` and `delay` are in the same time unit.
    #[schema(exclusive_minimum = 0.0)]
    pub ts: f64,
    /// Input (MV) names; `u1, u2, …` when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub inputs: Option<Vec<String>>,
    /// Output (CV) names; `y1, y2, …` when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub outputs: Option<Vec<String>>,
    // Described in its schema, `submodel_rows`.
    /// The submodels row by row: `submodels[i][j]` is `G(i+1)(j+1)`, output i, input j.
    #[schema(schema_with = submodel_rows)]
    pub submodels: Vec<Vec<SubmodelDto>>,
    /// The steady state the deviation variables are taken around, in the plant's absolute
    /// units: data recorded in those units are analysed as deviations from it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub operating_point: Option<OperatingPointDto>,
    /// What the inputs, outputs and time are measured in.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub units: Option<UnitsDto>,
}

/// The schema of `submodels`: a matrix has at least one row and each row at least one column.
fn submodel_rows() -> utoipa::openapi::schema::Array {
    use utoipa::openapi::schema::{ArrayBuilder, Ref};
    let row = ArrayBuilder::new().items(Ref::from_schema_name("SubmodelDto")).min_items(Some(1));
    ArrayBuilder::new()
        .items(row)
        .min_items(Some(1))
        .description(Some("One row per output, one submodel per input; every row has as many submodels."))
        .build()
}

/// One steady-state value per input and per output.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
#[schema(example = json!({"inputs": [1.95, 1.71], "outputs": [96.0, 0.5]}))]
pub struct OperatingPointDto {
    /// One value per input, in the model's input order.
    pub inputs: Vec<f64>,
    /// One value per output, in the model's output order.
    pub outputs: Vec<f64>,
}

impl From<OperatingPointDto> for OperatingPoint {
    fn from(dto: OperatingPointDto) -> Self {
        OperatingPoint { inputs: dto.inputs, outputs: dto.outputs }
    }
}

impl From<&OperatingPoint> for OperatingPointDto {
    fn from(point: &OperatingPoint) -> Self {
        OperatingPointDto { inputs: point.inputs.clone(), outputs: point.outputs.clone() }
    }
}

/// Units as the plant writes them, one per input and per output; `time` is the unit of `ts`,
/// `tau` and `delay` (`s`, `min` or `h`), which timestamps in the data are converted to
/// (minutes when absent, and the report says so).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct UnitsDto {
    /// One unit per input.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub inputs: Option<Vec<String>>,
    /// One unit per output.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub outputs: Option<Vec<String>>,
    /// The unit of `ts`, `tau` and `delay`: `s`, `min` or `h`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(example = "min")]
    pub time: Option<String>,
}

impl UnitsDto {
    fn into_units(self, path: &str) -> Result<Units, FieldError> {
        let time = self
            .time
            .map(|text| {
                TimeUnit::parse(&text).ok_or_else(|| {
                    FieldError::new(
                        "invalid_model",
                        format!("{path}.units.time"),
                        format!("{text:?} is not one of s, min, h"),
                    )
                })
            })
            .transpose()?;
        Ok(Units { inputs: self.inputs, outputs: self.outputs, time })
    }
}

impl From<&Units> for UnitsDto {
    fn from(units: &Units) -> Self {
        UnitsDto {
            inputs: units.inputs.clone(),
            outputs: units.outputs.clone(),
            time: units.time.map(|unit| unit.as_str().to_string()),
        }
    }
}

/// One submodel: `{"gain","tau","delay"}` (first order plus dead time; `tau` and `delay`
/// default to 0), `{"num","den","delay"}` (continuous coefficients, highest power of s
/// first) or `{"gain":0}` (no path).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct SubmodelDto {
    /// Steady-state gain.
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
    pub(super) fn into_submodel(self, path: &str) -> Result<Submodel, FieldError> {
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
        let invalid = |e: crate::plant::PlantError| {
            FieldError::new("invalid_model", format!("{path}.{}", e.field()), e.to_string())
        };
        let mut model =
            TfMatrix::new(self.ts, submodels, self.inputs.unwrap_or_default(), self.outputs.unwrap_or_default())
                .map_err(invalid)?;
        if let Some(units) = self.units {
            model = model.with_units(units.into_units(path)?).map_err(invalid)?;
        }
        if let Some(point) = self.operating_point {
            model = model.with_operating_point(point.into()).map_err(invalid)?;
        }
        Ok(model)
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
            operating_point: model.operating_point().map(OperatingPointDto::from),
            units: Some(UnitsDto::from(model.units())).filter(|units| *units != UnitsDto::default()),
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
    /// A model given in the request itself.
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
        let preset = crate::plant::wood_berry();
        assert_eq!(TfMatrix::try_from(ModelDto::from(&preset)).unwrap(), preset, "operating point and units survive");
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
            (
                r#"{"ts":1,"submodels":[[{"gain":1}]],"operating_point":{"inputs":[1,2],"outputs":[3]}}"#,
                "model.operating_point.inputs",
            ),
            (r#"{"ts":1,"submodels":[[{"gain":1}]],"units":{"outputs":["a","b"]}}"#, "model.units.outputs"),
            (r#"{"ts":1,"submodels":[[{"gain":1}]],"units":{"time":"minutes"}}"#, "model.units.time"),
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
