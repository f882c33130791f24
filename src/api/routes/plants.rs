//! Presets and user-defined plants.

use super::{ApiState, MAX_DESCRIPTION_CHARS, TAG_PLANTS, blocking, check_length, created};
use crate::api::error::{ApiError, ApiJson};
use crate::api::wire::*;
use crate::app::{PlantInfo, store::rfc3339};
use axum::extract::{Path, State};
use axum::http::StatusCode;
use axum::response::Response;

fn plant_view(plant: PlantInfo) -> PlantView {
    PlantView {
        n_inputs: plant.model.n_inputs(),
        n_outputs: plant.model.n_outputs(),
        model: ModelDto::from(&plant.model),
        name: plant.name,
        kind: if plant.preset { "preset" } else { "user" }.into(),
        description: plant.description,
        created_at: plant.created_at.map(rfc3339),
        upload: (!plant.upload.is_empty()).then(|| UploadSettingsDto::from(&plant.upload)),
    }
}

/// The built-in plants (Wood-Berry, …).
#[utoipa::path(get, path = "/presets", tag = TAG_PLANTS, responses((status = 200, body = PlantList)))]
pub async fn list_presets(State(state): State<ApiState>) -> Result<axum::Json<PlantList>, ApiError> {
    let plants = blocking(move || state.app.list_plants()).await?;
    let items = plants.into_iter().filter(|p| p.preset).map(plant_view).collect();
    Ok(axum::Json(PlantList { items }))
}

/// Presets and user-defined plants.
#[utoipa::path(get, path = "/plants", tag = TAG_PLANTS, responses((status = 200, body = PlantList)))]
pub async fn list_plants(State(state): State<ApiState>) -> Result<axum::Json<PlantList>, ApiError> {
    let plants = blocking(move || state.app.list_plants()).await?;
    Ok(axum::Json(PlantList { items: plants.into_iter().map(plant_view).collect() }))
}

/// Stores a user-defined plant, validated like any model; simulations and analyses can then
/// name it.
#[utoipa::path(
    post, path = "/plants", tag = TAG_PLANTS, request_body = PlantCreate, security((), ("bearer" = [])),
    responses(
        (status = 201, body = PlantView, headers(("Location" = String))),
        (status = "4XX", body = ErrorBody),
        (status = 507, body = ErrorBody),
    )
)]
pub async fn create_plant(
    State(state): State<ApiState>,
    ApiJson(request): ApiJson<PlantCreate>,
) -> Result<Response, ApiError> {
    check_length("description", request.description.as_deref(), MAX_DESCRIPTION_CHARS)?;
    let model = request.model.into_tf_matrix("model")?;
    let (name, description, upload) = (request.name, request.description, request.upload.unwrap_or_default());
    let plant = blocking(move || state.app.create_plant(name, description, model, upload)).await?;
    let location = format!("/api/v1/plants/{}", plant.name);
    Ok(created(StatusCode::CREATED, location, &plant_view(plant)))
}

/// One preset or user-defined plant.
#[utoipa::path(
    get, path = "/plants/{name}", tag = TAG_PLANTS, params(("name" = String, Path, description = "Preset or plant name")),
    responses((status = 200, body = PlantView), (status = 404, body = ErrorBody))
)]
pub async fn get_plant(
    State(state): State<ApiState>,
    Path(name): Path<String>,
) -> Result<axum::Json<PlantView>, ApiError> {
    Ok(axum::Json(plant_view(blocking(move || state.app.plant(&name)).await?)))
}

/// Replaces how uploads that name the plant are read when they give no column mapping or
/// markers of their own (`{}` forgets both); the mapping must fit the plant's model.
#[utoipa::path(
    put, path = "/plants/{name}/upload", tag = TAG_PLANTS, params(("name" = String, Path)),
    request_body = UploadSettingsDto, security((), ("bearer" = [])),
    responses(
        (status = 200, body = PlantView), (status = 400, body = ErrorBody), (status = 404, body = ErrorBody),
        (status = 409, body = ErrorBody), (status = 415, body = ErrorBody), (status = 422, body = ErrorBody),
        (status = 507, body = ErrorBody),
    )
)]
pub async fn set_plant_upload(
    State(state): State<ApiState>,
    Path(name): Path<String>,
    ApiJson(upload): ApiJson<UploadSettingsDto>,
) -> Result<axum::Json<PlantView>, ApiError> {
    Ok(axum::Json(plant_view(blocking(move || state.app.set_plant_upload(&name, upload)).await?)))
}

/// Deletes a user-defined plant (presets stay).
#[utoipa::path(
    delete, path = "/plants/{name}", tag = TAG_PLANTS, params(("name" = String, Path)), security((), ("bearer" = [])),
    responses((status = 204), (status = 404, body = ErrorBody), (status = 409, body = ErrorBody))
)]
pub async fn delete_plant(State(state): State<ApiState>, Path(name): Path<String>) -> Result<StatusCode, ApiError> {
    blocking(move || state.app.delete_plant(&name)).await?;
    Ok(StatusCode::NO_CONTENT)
}
