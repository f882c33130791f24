//! How an upload's CSV is read: the column mapping for files whose columns are not named
//! `r1.., u1.., y1.., ym1.., k|t`, and the markers of missing samples. A plant may keep both, so
//! that the next upload from the same historian needs neither; the upload's answer says which
//! were used and where they came from.

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use super::FieldError;
use crate::data::{ColumnMapping, MissingMarkers};
use crate::plant::TfMatrix;

/// Most markers of missing samples a plant keeps.
pub const MAX_MARKERS: usize = 64;
/// Longest column name or marker a plant keeps, in characters.
pub const MAX_COLUMN_CHARS: usize = 200;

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

impl From<&ColumnMapping> for ColumnMappingDto {
    fn from(mapping: &ColumnMapping) -> Self {
        ColumnMappingDto {
            r: mapping.r.clone(),
            u: mapping.u.clone(),
            y: mapping.y.clone(),
            ym: mapping.ym.clone(),
            time: mapping.time.clone(),
        }
    }
}

/// How uploads that name the plant are read when they say nothing themselves.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
#[schema(example = json!({
    "columns": {"r": ["AC101.SP", "AC102.SP"], "u": ["FC101.SP", "FC102.SP"], "y": ["AC101.PV", "AC102.PV"],
                "time": "Timestamp"},
    "missing": ["Bad", "No Data"]
}))]
pub struct UploadSettingsDto {
    /// The column mapping: one column per setpoint and output of the plant's model, one per
    /// input.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub columns: Option<ColumnMappingDto>,
    /// Cell texts that mark a missing sample, in place of the default list; empty cells and
    /// `NaN` always mark one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub missing: Option<Vec<String>>,
}

impl UploadSettingsDto {
    /// Checks the mapping against the plant's `model` (one column per setpoint and per output,
    /// one per input, the predictions' optional) and the lengths; errors name
    /// `{field}.columns.u`, `{field}.missing[2]`, … (`columns.u` for an empty `field`).
    pub fn check(&self, model: &TfMatrix, field: &str) -> Result<(), FieldError> {
        let at = |path: &str| if field.is_empty() { path.to_string() } else { format!("{field}.{path}") };
        let name_error = |path: String, text: &str| -> Option<FieldError> {
            let length = text.chars().count();
            if text.trim().is_empty() {
                Some(FieldError::new("invalid_value", path, "a column name must not be empty"))
            } else if length > MAX_COLUMN_CHARS {
                Some(FieldError::new(
                    "too_long",
                    path,
                    format!("{length} characters; at most {MAX_COLUMN_CHARS} are kept"),
                ))
            } else {
                None
            }
        };
        if let Some(columns) = &self.columns {
            let (outputs, inputs) = (model.n_outputs(), model.n_inputs());
            let groups = [
                ("r", &columns.r, outputs, "setpoint"),
                ("u", &columns.u, inputs, "input"),
                ("y", &columns.y, outputs, "output"),
                ("ym", &columns.ym, outputs, "prediction"),
            ];
            for (group, names, expected, what) in groups {
                let path = at(&format!("columns.{group}"));
                if names.len() != expected && !(group == "ym" && names.is_empty()) {
                    return Err(FieldError::new(
                        "dimension_mismatch",
                        path,
                        format!(
                            "the plant's model has {expected} {what} channels, the mapping names {} columns",
                            names.len()
                        ),
                    ));
                }
                if let Some(error) = names.iter().enumerate().find_map(|(k, n)| name_error(format!("{path}[{k}]"), n)) {
                    return Err(error);
                }
            }
            if let Some(error) = columns.time.as_deref().and_then(|t| name_error(at("columns.time"), t)) {
                return Err(error);
            }
        }
        if let Some(markers) = &self.missing {
            if markers.len() > MAX_MARKERS {
                return Err(FieldError::new(
                    "limit_exceeded",
                    at("missing"),
                    format!("{} markers; at most {MAX_MARKERS} are kept", markers.len()),
                ));
            }
            if let Some((k, marker)) = markers.iter().enumerate().find(|(_, m)| m.chars().count() > MAX_COLUMN_CHARS) {
                return Err(FieldError::new(
                    "too_long",
                    at(&format!("missing[{k}]")),
                    format!("{} characters; at most {MAX_COLUMN_CHARS} are kept", marker.chars().count()),
                ));
            }
        }
        Ok(())
    }
}

/// [`UploadSettingsDto`] as the application holds it.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct UploadSettings {
    /// The column mapping, when one is saved.
    pub columns: Option<ColumnMapping>,
    /// The markers of a missing sample, when saved.
    pub missing: Option<MissingMarkers>,
}

impl UploadSettings {
    /// Neither a mapping nor markers: nothing to keep.
    pub fn is_empty(&self) -> bool {
        self.columns.is_none() && self.missing.is_none()
    }
}

impl From<UploadSettingsDto> for UploadSettings {
    fn from(dto: UploadSettingsDto) -> Self {
        UploadSettings { columns: dto.columns.map(Into::into), missing: dto.missing.map(MissingMarkers) }
    }
}

impl From<&UploadSettings> for UploadSettingsDto {
    fn from(settings: &UploadSettings) -> Self {
        UploadSettingsDto {
            columns: settings.columns.as_ref().map(Into::into),
            missing: settings.missing.as_ref().map(|m| m.0.clone()),
        }
    }
}

/// Where a setting of an upload came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum SettingSource {
    /// The upload's own query parameters or form parts.
    Request,
    /// Saved with the plant the upload named.
    Plant,
    /// Neither: the header's standard names, the default markers.
    Default,
}

/// How an upload was read.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct UploadReadingDto {
    /// The plant the upload named, if any.
    pub plant: Option<String>,
    /// The column mapping used; `null` when the header's standard names were read.
    pub columns: Option<ColumnMappingDto>,
    /// Where the mapping came from.
    pub columns_source: SettingSource,
    /// The markers of missing samples used (besides empty cells and `NaN`).
    pub missing: Vec<String>,
    /// Where the markers came from.
    pub missing_source: SettingSource,
}
