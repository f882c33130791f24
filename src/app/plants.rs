//! Plants: the presets and the user-defined models the store keeps, with the settings their
//! uploads are read with; and the models a request names or gives inline.

use super::{App, AppError, PlantRow, StoreError, not_found, store};
use crate::document::{ModelDto, ModelRef, UploadSettings, UploadSettingsDto};
use crate::plant::{Submodel, TfMatrix, presets};

/// A plant or model as a request names it.
#[derive(Debug, Clone, PartialEq)]
pub enum ModelSource {
    /// A preset or a stored plant.
    Name(String),
    /// A model given in the request itself, already validated.
    Inline(TfMatrix),
}

impl ModelSource {
    /// A request's model reference; an inline model is validated here (errors name `field`).
    pub fn from_ref(reference: ModelRef, field: &str) -> Result<Self, AppError> {
        Ok(match reference {
            ModelRef::Name(name) => ModelSource::Name(name),
            ModelRef::Model(dto) => ModelSource::Inline(dto.into_tf_matrix(field)?),
        })
    }
}

/// A preset or user-defined plant.
#[derive(Debug, Clone, PartialEq)]
pub struct PlantInfo {
    /// The preset's or plant's name.
    pub name: String,
    /// A built-in preset, which cannot be changed or deleted.
    pub preset: bool,
    /// The free text given with a user-defined plant.
    pub description: Option<String>,
    /// The plant's transfer-function matrix.
    pub model: TfMatrix,
    /// When it was stored (Unix ms); `None` for presets.
    pub created_at: Option<i64>,
    /// How uploads that name the plant are read when they say nothing themselves; empty for
    /// presets.
    pub upload: UploadSettings,
}

impl App {
    /// The presets, then the stored plants by name.
    pub fn list_plants(&self) -> Result<Vec<PlantInfo>, AppError> {
        let presets = presets::PRESET_NAMES.iter().map(|name| preset_info(name));
        let stored = self.store().list_plants()?.into_iter().map(stored_plant);
        presets.map(Ok).chain(stored).collect()
    }

    /// The preset or stored plant `name`; 404 when there is none.
    pub fn plant(&self, name: &str) -> Result<PlantInfo, AppError> {
        if presets::preset(name).is_some() {
            return Ok(preset_info(name));
        }
        match self.store().plant(name)? {
            Some(row) => stored_plant(row),
            None => Err(not_found("plant", name, "name")),
        }
    }

    /// The preset or stored plant `name`, which a request names in `field`: 422
    /// `unknown_plant` when there is none.
    pub(super) fn named_plant(&self, name: &str, field: &str) -> Result<PlantInfo, AppError> {
        match self.plant(name) {
            Err(AppError::NotFound { .. }) => {
                let presets = presets::PRESET_NAMES.join(", ");
                Err(AppError::invalid(
                    "unknown_plant",
                    field,
                    format!("no preset or stored plant is called {name:?} (presets: {presets})"),
                ))
            }
            other => other,
        }
    }

    /// Stores a user-defined plant under a new name, with the settings its uploads are read
    /// with (checked against its model; errors name `upload.…`).
    pub fn create_plant(
        &self,
        name: String,
        description: Option<String>,
        model: TfMatrix,
        upload: UploadSettingsDto,
    ) -> Result<PlantInfo, AppError> {
        let valid = !name.is_empty()
            && name.len() <= 64
            && name.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_');
        if !valid {
            return Err(AppError::invalid(
                "invalid_name",
                "name",
                "a plant name has 1 to 64 letters, digits, '-' or '_'",
            ));
        }
        self.check_model_size(&model, "model")?;
        upload.check(&model, "upload")?;
        if presets::preset(&name).is_some() {
            return Err(AppError::Conflict {
                code: "plant_exists",
                field: Some("name".into()),
                message: format!("{name:?} is the name of a preset"),
            });
        }
        let json = serde_json::to_string(&ModelDto::from(&model)).expect("a model of numbers and names serialises");
        let row =
            PlantRow { name, description, model: json, created_at: store::now_millis(), upload: upload_json(upload) };
        match self.store().insert_plant(&row) {
            Err(StoreError::PlantExists(name)) => Err(AppError::Conflict {
                code: "plant_exists",
                field: Some("name".into()),
                message: format!("a plant named {name:?} already exists"),
            }),
            other => other.map_err(AppError::from),
        }?;
        stored_plant(row)
    }

    /// Replaces the settings uploads naming plant `name` are read with (checked against its
    /// model; `{}` forgets them). Presets have none.
    pub fn set_plant_upload(&self, name: &str, upload: UploadSettingsDto) -> Result<PlantInfo, AppError> {
        if presets::preset(name).is_some() {
            return Err(preset_read_only(name, "changed"));
        }
        let plant = self.plant(name)?;
        upload.check(&plant.model, "")?;
        if !self.store().set_plant_upload(name, upload_json(upload.clone()).as_deref())? {
            return Err(not_found("plant", name, "name"));
        }
        Ok(PlantInfo { upload: upload.into(), ..plant })
    }

    /// Deletes a user-defined plant; presets cannot be deleted.
    pub fn delete_plant(&self, name: &str) -> Result<(), AppError> {
        if presets::preset(name).is_some() {
            return Err(preset_read_only(name, "deleted"));
        }
        if self.store().delete_plant(name)? { Ok(()) } else { Err(not_found("plant", name, "name")) }
    }

    /// The model a request names or gives inline; `field` names it in errors.
    pub fn resolve_model(&self, source: ModelSource, field: &str) -> Result<TfMatrix, AppError> {
        let model = match source {
            ModelSource::Inline(model) => model,
            ModelSource::Name(name) => self.named_plant(&name, field)?.model,
        };
        self.check_model_size(&model, field)?;
        Ok(model)
    }

    fn check_model_size(&self, model: &TfMatrix, field: &str) -> Result<(), AppError> {
        let max_order = self.inner.settings.max_order;
        for (i, row) in model.submodels().iter().enumerate() {
            for (j, submodel) in row.iter().enumerate() {
                if let Submodel::Rational(r) = submodel {
                    let order = r.den.iter().position(|&c| c != 0.0).map_or(0, |first| r.den.len() - 1 - first);
                    if order > max_order {
                        return Err(AppError::invalid(
                            "limit_exceeded",
                            format!("{field}.submodels[{i}][{j}].den"),
                            format!("the denominator has degree {order}, the limit is {max_order}"),
                        ));
                    }
                }
            }
        }
        let limit = self.inner.settings.max_channels;
        for (what, count) in [("inputs", model.n_inputs()), ("outputs", model.n_outputs())] {
            if count > limit {
                return Err(AppError::invalid(
                    "limit_exceeded",
                    format!("{field}.submodels"),
                    format!("the model has {count} {what}, the limit is {limit}"),
                ));
            }
        }
        Ok(())
    }
}

fn preset_info(name: &str) -> PlantInfo {
    PlantInfo {
        name: name.to_string(),
        preset: true,
        description: None,
        model: presets::preset(name).expect("PRESET_NAMES lists only names that preset() knows"),
        created_at: None,
        upload: UploadSettings::default(),
    }
}

fn preset_read_only(name: &str, what: &str) -> AppError {
    AppError::Conflict {
        code: "preset_read_only",
        field: Some("name".into()),
        message: format!("{name:?} is a preset and cannot be {what}"),
    }
}

/// The settings as the store keeps them: nothing when there are none.
fn upload_json(upload: UploadSettingsDto) -> Option<String> {
    (upload != UploadSettingsDto::default())
        .then(|| serde_json::to_string(&upload).expect("names and markers serialise"))
}

fn stored_plant(row: PlantRow) -> Result<PlantInfo, AppError> {
    let damaged = |e: String| AppError::Internal(format!("stored plant {:?} is damaged: {e}", row.name));
    let dto: ModelDto = serde_json::from_str(&row.model).map_err(|e| damaged(e.to_string()))?;
    let model = dto.into_tf_matrix("model").map_err(|e| damaged(e.to_string()))?;
    let upload = match &row.upload {
        Some(json) => serde_json::from_str::<UploadSettingsDto>(json).map_err(|e| damaged(e.to_string()))?.into(),
        None => UploadSettings::default(),
    };
    Ok(PlantInfo {
        name: row.name,
        preset: false,
        description: row.description,
        model,
        created_at: Some(row.created_at),
        upload,
    })
}
