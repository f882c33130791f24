//! The handlers. Each one parses its input into domain values (wire DTOs → `TryFrom`), hands
//! the blocking work to [`App`] on the blocking pool and serialises the answer.

use super::error::{
    ApiError, ApiJson, ApiQuery, body_error, has_content_type, parse_json, read_body, uncompressed,
    unsupported_media_type,
};
use super::wire::*;
use crate::app::{App, AppError, DatasetRow, JobKind, JobRow, JobStatus, ModelSource, PlantInfo, store::rfc3339};
use crate::data::{ColumnMapping, Dataset, MissingMarkers, to_csv_string};
use axum::extract::{FromRequest, Multipart, Path, Request, State};
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::Deserialize;
use serde_json::value::RawValue;
use std::sync::Arc;
use utoipa::{IntoParams, ToSchema};

/// What every handler can reach.
#[derive(Clone)]
pub struct ApiState {
    pub app: App,
    /// When set, writes need `Authorization: Bearer <token>`.
    pub token: Option<Arc<str>>,
}

/// The header a multipart upload must carry when the server has no token.
pub const UPLOAD_HEADER: &str = "x-requested-with";

pub(crate) const TAG_DATASETS: &str = "datasets";
pub(crate) const TAG_JOBS: &str = "jobs";
pub(crate) const TAG_PLANTS: &str = "plants";
pub(crate) const TAG_OPERATIONS: &str = "operations";

/// Runs `work` on the blocking pool: SQLite, CSV parsing and serialising large datasets must
/// not stall the async workers.
async fn blocking<T: Send + 'static>(
    work: impl FnOnce() -> Result<T, AppError> + Send + 'static,
) -> Result<T, ApiError> {
    tokio::task::spawn_blocking(work).await.map_err(ApiError::internal)?.map_err(ApiError::from)
}

fn created<T: serde::Serialize>(status: StatusCode, location: String, body: &T) -> Response {
    let mut response = (status, axum::Json(body)).into_response();
    if let Ok(value) = HeaderValue::from_str(&location) {
        response.headers_mut().insert(header::LOCATION, value);
    }
    response
}

/// Longest name of a dataset or simulation, in characters.
pub const MAX_NAME_CHARS: usize = 200;
/// Longest description of a plant, in characters.
pub const MAX_DESCRIPTION_CHARS: usize = 2000;

/// 422 `too_long` when `text` has more than `max` characters.
fn check_length(field: &str, text: Option<&str>, max: usize) -> Result<(), ApiError> {
    let length = text.map_or(0, |t| t.chars().count());
    if length > max {
        return Err(ApiError::unprocessable(
            "too_long",
            field,
            format!("{field} has {length} characters; at most {max} are kept"),
        ));
    }
    Ok(())
}

fn page_bounds(page: &Page) -> Result<(usize, usize), ApiError> {
    if page.limit == 0 || page.limit > Page::MAX_LIMIT {
        return Err(ApiError::new(
            StatusCode::BAD_REQUEST,
            "invalid_query",
            format!("limit must be between 1 and {}", Page::MAX_LIMIT),
        )
        .with_field("limit"));
    }
    if page.offset > Page::MAX_OFFSET {
        let message = format!("offset must be at most {}", Page::MAX_OFFSET);
        return Err(ApiError::new(StatusCode::BAD_REQUEST, "invalid_query", message).with_field("offset"));
    }
    Ok((page.limit, page.offset))
}

// ---- operations ----

/// Liveness and load; `degraded` with the `reason` while the store cannot take more data.
#[utoipa::path(get, path = "/healthz", tag = TAG_OPERATIONS, responses((status = 200, body = Health)))]
pub async fn health(State(state): State<ApiState>) -> axum::Json<Health> {
    let counts = state.app.counts();
    let reason = state.app.storage_problem();
    axum::Json(Health {
        status: if reason.is_some() { "degraded" } else { "ok" }.into(),
        reason,
        version: env!("CARGO_PKG_VERSION").into(),
        workers: counts.workers,
        queue_capacity: counts.queue_capacity,
        queued: counts.queued,
        running: counts.running,
    })
}

/// The store's size: what the datasets and jobs hold, the free pages, the size and retention
/// limits.
#[utoipa::path(get, path = "/storage", tag = TAG_OPERATIONS, responses((status = 200, body = StorageView)))]
pub async fn get_storage(State(state): State<ApiState>) -> Result<axum::Json<StorageView>, ApiError> {
    let policy = state.app.settings().storage.clone();
    let usage = blocking(move || state.app.storage_usage()).await?;
    Ok(axum::Json(StorageView {
        retain_seconds: policy.retain_for.map(|age| age.as_secs()),
        retain_bytes: policy.retain_bytes,
        database_bytes: usage.database_bytes,
        free_bytes: usage.free_bytes,
        wal_bytes: usage.wal_bytes,
        max_bytes: usage.max_bytes,
        datasets: usage.datasets,
        dataset_bytes: usage.dataset_bytes,
        jobs: usage.jobs,
        job_bytes: usage.job_bytes,
    }))
}

// ---- plants ----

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

// ---- datasets ----

fn dataset_meta(row: DatasetRow) -> Result<DatasetMeta, ApiError> {
    let reading = row.reading.as_deref().map(serde_json::from_str).transpose().map_err(ApiError::internal)?;
    Ok(DatasetMeta {
        id: row.id,
        name: row.name,
        n_samples: row.n_samples,
        n_inputs: row.n_inputs,
        n_outputs: row.n_outputs,
        has_model_predictions: row.has_ym,
        source: row.source,
        simulation_id: row.simulation_id,
        created_at: rfc3339(row.created_at),
        reading,
        pinned: row.pinned,
    })
}

/// Options of a CSV upload. The column lists are comma-separated header names, for files whose
/// columns are not named `r1.., u1.., y1.., ym1.., k|t`; give `r`, `u` and `y` together. What
/// the upload does not give comes from the settings saved with `plant`, if it names one.
#[derive(Debug, Default, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct UploadQuery {
    /// A name to remember the dataset by.
    #[param(max_length = 200)]
    pub name: Option<String>,
    /// Setpoint columns, e.g. `SP1,SP2`.
    pub r: Option<String>,
    /// Input columns.
    pub u: Option<String>,
    /// Output columns.
    pub y: Option<String>,
    /// Model-prediction columns.
    pub ym: Option<String>,
    /// Time or sample-index column.
    pub time: Option<String>,
    /// Cell texts that mark a missing (bad-quality) sample, comma-separated, in place of the
    /// default `NA,N/A,#N/A,null,Bad,Bad Input,I/O Timeout,Shutdown,Comm Fail`; empty cells and
    /// `NaN` always mark one.
    pub missing: Option<String>,
    /// A preset or stored plant whose saved column mapping and markers read the file when the
    /// upload gives none of its own.
    pub plant: Option<String>,
}

impl UploadQuery {
    fn markers(&self) -> Option<MissingMarkers> {
        self.missing.as_deref().map(|list| MissingMarkers(list.split(',').map(|m| m.trim().to_string()).collect()))
    }

    fn mapping(&self) -> Result<Option<ColumnMapping>, ApiError> {
        let split = |list: &Option<String>| -> Vec<String> {
            list.as_deref().map_or_else(Vec::new, |l| l.split(',').map(|s| s.trim().to_string()).collect())
        };
        if [&self.r, &self.u, &self.y, &self.ym, &self.time].iter().all(|v| v.is_none()) {
            return Ok(None);
        }
        for (field, value) in [("r", &self.r), ("u", &self.u), ("y", &self.y)] {
            if value.is_none() {
                return Err(ApiError::new(
                    StatusCode::BAD_REQUEST,
                    "invalid_query",
                    format!("a column mapping needs r, u and y; {field} is missing"),
                )
                .with_field(field));
            }
        }
        Ok(Some(ColumnMapping {
            r: split(&self.r),
            u: split(&self.u),
            y: split(&self.y),
            ym: split(&self.ym),
            time: self.time.clone(),
        }))
    }
}

/// The multipart form of an upload.
#[derive(ToSchema)]
#[allow(dead_code)] // documents the form; the handler reads the parts one by one
pub struct UploadForm {
    /// The CSV file.
    #[schema(format = Binary, content_media_type = "text/csv")]
    file: String,
    /// Optional column mapping as JSON (see `ColumnMappingDto`).
    columns: Option<String>,
    /// Optional dataset name.
    #[schema(max_length = 200)]
    name: Option<String>,
    /// Optional plant whose saved mapping and markers read the file (as the `plant` query
    /// parameter).
    plant: Option<String>,
}

/// Uploads closed-loop data as CSV: a `text/csv` body, or a multipart form with a `file` part.
/// Columns `r1..rn, u1..um, y1..yp`, optional `ym1..ymp`, optional `k` (sample index) or `t`
/// (times in the model's time unit, or ISO 8601 timestamps); other names through a mapping
/// (query parameters, or a `columns` part with JSON), or the mapping saved with the plant
/// that `plant` names. Values may be in absolute units; empty cells and bad-quality markers
/// are missing samples, kept as recorded (`null` in the JSON view) until an analysis fills and
/// excludes them. The answer's `reading` says which mapping and markers were used and where
/// they came from; the dataset keeps it.
#[utoipa::path(
    post, path = "/datasets", tag = TAG_DATASETS, security((), ("bearer" = [])),
    params(
        UploadQuery,
        ("X-Requested-With" = Option<String>, Header,
         description = "Any value; a multipart upload needs it when the server has no token, so that other \
                        web sites cannot post one."),
    ),
    request_body(content(
        (String = "text/csv", example = "k,r1,r2,u1,u2,y1,y2\n0,3,-0.3,3.9,0.22,0.0,0.0\n1,3,-0.3,3.9,0.22,0.73,-0.09\n2,3,-0.3,3.1,0.35,1.4,-0.17\n"),
        (UploadForm = "multipart/form-data"),
    )),
    responses(
        (status = 201, body = DatasetMeta, headers(("Location" = String))),
        (status = 400, body = ErrorBody), (status = 413, body = ErrorBody),
        (status = 415, body = ErrorBody), (status = 422, body = ErrorBody),
        (status = 507, body = ErrorBody),
    )
)]
pub async fn upload_dataset(
    State(state): State<ApiState>,
    ApiQuery(query): ApiQuery<UploadQuery>,
    request: Request,
) -> Result<Response, ApiError> {
    let mut mapping = query.mapping()?;
    let markers = query.markers();
    let mut name = query.name.clone();
    let mut plant = query.plant.clone();
    let bytes = if has_content_type(request.headers(), "multipart/form-data") {
        // Any web page can make a browser send a form; only a script of this origin can add a
        // header, and a token is never sent by a form either.
        if state.token.is_none() && !request.headers().contains_key(UPLOAD_HEADER) {
            return Err(unsupported_media_type(
                "a multipart upload needs the X-Requested-With header (any value), or a server token, so that \
                 other web sites cannot post one; or send the CSV as text/csv",
            ));
        }
        let form = read_form(request).await?;
        if form.columns.is_some() && mapping.is_some() {
            return Err(ApiError::new(
                StatusCode::BAD_REQUEST,
                "invalid_query",
                "give the column mapping once: as query parameters or as the columns part",
            )
            .with_field("columns"));
        }
        mapping = form.columns.map(ColumnMapping::from).or(mapping);
        name = form.name.or(name);
        plant = form.plant.or(plant);
        form.file
    } else if ["text/csv", "application/csv"].iter().any(|m| has_content_type(request.headers(), m)) {
        read_body(request).await?
    } else {
        // text/plain is refused: a page on any site may send it without asking.
        return Err(unsupported_media_type(
            "send the CSV as text/csv, or as the file part of multipart/form-data with an X-Requested-With header",
        ));
    };
    check_length("name", name.as_deref(), MAX_NAME_CHARS)?;
    let row = blocking(move || state.app.upload_dataset(&bytes, mapping, markers, name, plant.as_deref())).await?;
    let location = format!("/api/v1/datasets/{}", row.id);
    Ok(created(StatusCode::CREATED, location, &dataset_meta(row)?))
}

struct Form {
    file: axum::body::Bytes,
    columns: Option<ColumnMappingDto>,
    name: Option<String>,
    plant: Option<String>,
}

async fn read_form(request: Request) -> Result<Form, ApiError> {
    // Too large and too slow are what they are; anything else is a broken form.
    let multipart_error = |status: StatusCode, error: &(dyn std::error::Error + 'static), text: String| {
        let error = body_error(status, error);
        if error.code == "body_unreadable" {
            ApiError::new(StatusCode::BAD_REQUEST, "malformed_multipart", text)
        } else {
            error
        }
    };
    let mut multipart =
        Multipart::from_request(request, &()).await.map_err(|e| multipart_error(e.status(), &e, e.body_text()))?;
    let (mut file, mut columns, mut name, mut plant) = (None, None, None, None);
    while let Some(field) = multipart.next_field().await.map_err(|e| multipart_error(e.status(), &e, e.body_text()))? {
        let part = field.name().unwrap_or("").to_string();
        let bytes = field.bytes().await.map_err(|e| multipart_error(e.status(), &e, e.body_text()))?;
        match part.as_str() {
            "file" => file = Some(uncompressed(bytes)?),
            // A form's field left empty sends an empty part: no mapping.
            "columns" if bytes.trim_ascii().is_empty() => {}
            "columns" => {
                let dto: ColumnMappingDto = parse_json(&bytes).map_err(|e| {
                    let field =
                        e.field.as_deref().filter(|f| *f != ".").map_or("columns".into(), |f| format!("columns.{f}"));
                    e.with_field(field)
                })?;
                columns = Some(dto);
            }
            "name" => name = Some(text_part("name", &bytes)?),
            "plant" => plant = Some(text_part("plant", &bytes)?),
            other => {
                return Err(ApiError::unprocessable(
                    "unknown_field",
                    other,
                    format!("unknown form part {other:?}: expected file, columns, name or plant"),
                ));
            }
        }
    }
    let file =
        file.ok_or_else(|| ApiError::unprocessable("missing_field", "file", "the form has no file part with the CSV"))?;
    Ok(Form { file, columns, name, plant })
}

fn text_part(part: &str, bytes: &[u8]) -> Result<String, ApiError> {
    String::from_utf8(bytes.to_vec()).map_err(|_| {
        ApiError::new(StatusCode::BAD_REQUEST, "malformed_multipart", format!("the {part} part is not UTF-8"))
            .with_field(part)
    })
}

#[utoipa::path(
    get, path = "/datasets", tag = TAG_DATASETS, params(Page),
    responses((status = 200, body = List<DatasetMeta>), (status = 400, body = ErrorBody))
)]
pub async fn list_datasets(
    State(state): State<ApiState>,
    ApiQuery(page): ApiQuery<Page>,
) -> Result<axum::Json<List<DatasetMeta>>, ApiError> {
    let (limit, offset) = page_bounds(&page)?;
    let (rows, total) = blocking(move || state.app.list_datasets(limit, offset)).await?;
    let items = rows.into_iter().map(dataset_meta).collect::<Result<_, _>>()?;
    Ok(axum::Json(List { items, total, limit, offset }))
}

#[utoipa::path(
    get, path = "/datasets/{id}", tag = TAG_DATASETS, params(("id" = String, Path)),
    responses((status = 200, body = DatasetMeta), (status = 404, body = ErrorBody))
)]
pub async fn get_dataset(
    State(state): State<ApiState>,
    Path(id): Path<String>,
) -> Result<axum::Json<DatasetMeta>, ApiError> {
    Ok(axum::Json(dataset_meta(blocking(move || state.app.dataset_meta(&id)).await?)?))
}

/// The data as CSV: `k,r1..,u1..,y1..,ym1..`, numbers in their shortest exact form.
#[utoipa::path(
    get, path = "/datasets/{id}/csv", tag = TAG_DATASETS, params(("id" = String, Path)),
    responses((status = 200, content_type = "text/csv", body = String), (status = 404, body = ErrorBody))
)]
pub async fn get_dataset_csv(State(state): State<ApiState>, Path(id): Path<String>) -> Result<Response, ApiError> {
    let (text, id) = blocking(move || state.app.dataset(&id).map(|d| (to_csv_string(&d), id))).await?;
    let disposition = format!("inline; filename=\"{id}.csv\"");
    let mut response = ([(header::CONTENT_TYPE, "text/csv; charset=utf-8")], text).into_response();
    if let Ok(value) = HeaderValue::from_str(&disposition) {
        response.headers_mut().insert(header::CONTENT_DISPOSITION, value);
    }
    Ok(response)
}

/// The data as JSON arrays, channels × samples.
#[utoipa::path(
    get, path = "/datasets/{id}/json", tag = TAG_DATASETS, params(("id" = String, Path)),
    responses((status = 200, body = DatasetJson), (status = 404, body = ErrorBody))
)]
pub async fn get_dataset_json(
    State(state): State<ApiState>,
    Path(id): Path<String>,
) -> Result<axum::Json<DatasetJson>, ApiError> {
    let (dataset, id) = blocking(move || state.app.dataset(&id).map(|d| (d, id))).await?;
    Ok(axum::Json(dataset_json(id, dataset)))
}

fn dataset_json(id: String, dataset: Dataset) -> DatasetJson {
    DatasetJson {
        id,
        n_samples: dataset.n_samples(),
        time: dataset.time,
        r: dataset.r.into_channels(),
        u: dataset.u.into_channels(),
        y: dataset.y.into_channels(),
        ym: dataset.ym.map(|s| s.into_channels()),
    }
}

/// How an analysis against `model` would read the stored data, before it runs: the sample
/// time found and whether the model is sampled anew, the units and the operating point used,
/// the missing samples it would exclude. Nothing is stored.
#[utoipa::path(
    post, path = "/datasets/{id}/preparation", tag = TAG_DATASETS, params(("id" = String, Path)),
    request_body = PreparationCheck,
    responses(
        (status = 200, body = PreparationDto), (status = 400, body = ErrorBody),
        (status = 404, body = ErrorBody), (status = 422, body = ErrorBody),
    )
)]
pub async fn check_preparation(
    State(state): State<ApiState>,
    Path(id): Path<String>,
    ApiJson(request): ApiJson<PreparationCheck>,
) -> Result<axum::Json<PreparationDto>, ApiError> {
    let model = model_source(request.model, "model")?;
    let preparation = request.preparation.unwrap_or_default();
    let dto = blocking(move || {
        let model = state.app.resolve_model(model, "model")?;
        preparation.check(&model).map_err(|e| AppError::invalid(e.code, e.field, e.message))?;
        let prepared = state.app.prepare_dataset(&id, &model, &preparation.settings())?;
        Ok(PreparationDto::new(&prepared.preparation, &prepared.model))
    })
    .await?;
    Ok(axum::Json(dto))
}

/// Deletes the dataset with its analyses and gives its space back; the simulation that made
/// it keeps its record without a `dataset_id`. 409 while an analysis of it is queued or running.
#[utoipa::path(
    delete, path = "/datasets/{id}", tag = TAG_DATASETS, params(("id" = String, Path)), security((), ("bearer" = [])),
    responses((status = 204), (status = 404, body = ErrorBody), (status = 409, body = ErrorBody))
)]
pub async fn delete_dataset(State(state): State<ApiState>, Path(id): Path<String>) -> Result<StatusCode, ApiError> {
    blocking(move || state.app.delete_dataset(&id)).await?;
    Ok(StatusCode::NO_CONTENT)
}

/// Pins the dataset: the retention limits (`MPMSCOPE_RETAIN_HOURS`, `MPMSCOPE_RETAIN_BYTES`)
/// keep it and its analyses; a DELETE still removes it.
#[utoipa::path(
    put, path = "/datasets/{id}/pin", tag = TAG_DATASETS, params(("id" = String, Path)), security((), ("bearer" = [])),
    responses((status = 200, body = DatasetMeta), (status = 404, body = ErrorBody), (status = 507, body = ErrorBody))
)]
pub async fn pin_dataset(
    State(state): State<ApiState>,
    Path(id): Path<String>,
) -> Result<axum::Json<DatasetMeta>, ApiError> {
    Ok(axum::Json(dataset_meta(blocking(move || state.app.pin_dataset(&id, true)).await?)?))
}

/// Unpins the dataset: retention may delete it again, oldest first.
#[utoipa::path(
    delete, path = "/datasets/{id}/pin", tag = TAG_DATASETS, params(("id" = String, Path)), security((), ("bearer" = [])),
    responses((status = 200, body = DatasetMeta), (status = 404, body = ErrorBody), (status = 507, body = ErrorBody))
)]
pub async fn unpin_dataset(
    State(state): State<ApiState>,
    Path(id): Path<String>,
) -> Result<axum::Json<DatasetMeta>, ApiError> {
    Ok(axum::Json(dataset_meta(blocking(move || state.app.pin_dataset(&id, false)).await?)?))
}

// ---- jobs ----

fn job_error(row: &JobRow) -> Result<Option<ErrorDetail>, ApiError> {
    row.error.as_deref().map(|text| serde_json::from_str(text).map_err(ApiError::internal)).transpose()
}

/// JSON the store holds, checked but not parsed into a tree.
fn job_json(text: Option<&str>) -> Result<Option<Box<RawValue>>, ApiError> {
    text.filter(|t| !t.is_empty()).map(|t| RawValue::from_string(t.to_owned()).map_err(ApiError::internal)).transpose()
}

fn null_json() -> Box<RawValue> {
    RawValue::from_string("null".to_owned()).expect("null is JSON")
}

/// A listed job: its row holds of the result only an analysis report's `flagged`.
fn job_summary(row: JobRow) -> Result<JobSummary, ApiError> {
    Ok(JobSummary {
        error: job_error(&row)?,
        request: Some(serde_json::from_str(&row.request).map_err(ApiError::internal)?),
        flagged: row.result.as_deref().map(serde_json::from_str).transpose().map_err(ApiError::internal)?,
        id: row.id,
        status: row.status,
        progress: row.progress,
        created_at: rfc3339(row.created_at),
        finished_at: row.finished_at.map(rfc3339),
        dataset_id: row.dataset_id,
    })
}

fn simulation_view(row: JobRow) -> Result<SimulationView, ApiError> {
    Ok(SimulationView {
        error: job_error(&row)?,
        summary: job_json(row.result.as_deref())?,
        request: job_json(Some(&row.request))?.unwrap_or_else(null_json),
        dataset_id: if row.status == JobStatus::Succeeded { row.dataset_id } else { None },
        id: row.id,
        status: row.status,
        progress: row.progress,
        attempts: row.attempts,
        created_at: rfc3339(row.created_at),
        started_at: row.started_at.map(rfc3339),
        finished_at: row.finished_at.map(rfc3339),
    })
}

fn analysis_view(row: JobRow) -> Result<AnalysisView, ApiError> {
    Ok(AnalysisView {
        error: job_error(&row)?,
        report: job_json(row.result.as_deref())?,
        request: job_json(Some(&row.request))?.unwrap_or_else(null_json),
        dataset_id: row.dataset_id,
        id: row.id,
        status: row.status,
        progress: row.progress,
        attempts: row.attempts,
        created_at: rfc3339(row.created_at),
        started_at: row.started_at.map(rfc3339),
        finished_at: row.finished_at.map(rfc3339),
    })
}

fn accepted(kind: JobKind, row: &JobRow) -> Response {
    let collection = match kind {
        JobKind::Simulation => "simulations",
        JobKind::Analysis => "analyses",
    };
    let body = JobAccepted { id: row.id.clone(), status: row.status };
    created(StatusCode::ACCEPTED, format!("/api/v1/{collection}/{}", row.id), &body)
}

fn model_source(reference: ModelRef, field: &str) -> Result<ModelSource, ApiError> {
    Ok(ModelSource::from_ref(reference, field)?)
}

/// Queues a closed-loop simulation: `plant` under an MPC built on `model` (the plant itself
/// when absent) with `mismatches` injected into the plant. Answers at once; poll the
/// `Location` for the status and, once succeeded, the `dataset_id`.
#[utoipa::path(
    post, path = "/simulations", tag = TAG_JOBS, request_body = SimulationRequest, security((), ("bearer" = [])),
    responses(
        (status = 202, body = JobAccepted, headers(("Location" = String))),
        (status = 400, body = ErrorBody), (status = 415, body = ErrorBody), (status = 422, body = ErrorBody),
        (status = 503, body = ErrorBody, headers(("Retry-After" = u64))), (status = 507, body = ErrorBody),
    )
)]
pub async fn create_simulation(
    State(state): State<ApiState>,
    ApiJson(request): ApiJson<SimulationRequest>,
) -> Result<Response, ApiError> {
    check_length("name", request.name.as_deref(), MAX_NAME_CHARS)?;
    let row = blocking(move || state.app.submit_simulation(&request)).await?;
    Ok(accepted(JobKind::Simulation, &row))
}

/// Runs a failed simulation again (its attempts counted anew); 409 unless it failed.
#[utoipa::path(
    post, path = "/simulations/{id}/retry", tag = TAG_JOBS, params(("id" = String, Path)), security((), ("bearer" = [])),
    responses(
        (status = 202, body = JobAccepted, headers(("Location" = String))),
        (status = 404, body = ErrorBody), (status = 409, body = ErrorBody), (status = 422, body = ErrorBody),
        (status = 503, body = ErrorBody, headers(("Retry-After" = u64))), (status = 507, body = ErrorBody),
    )
)]
pub async fn retry_simulation(State(state): State<ApiState>, Path(id): Path<String>) -> Result<Response, ApiError> {
    retry_job(state, JobKind::Simulation, id).await
}

async fn retry_job(state: ApiState, kind: JobKind, id: String) -> Result<Response, ApiError> {
    let row = blocking(move || state.app.retry(kind, &id)).await?;
    Ok(accepted(kind, &row))
}

#[utoipa::path(
    get, path = "/simulations", tag = TAG_JOBS, params(Page),
    responses((status = 200, body = List<JobSummary>), (status = 400, body = ErrorBody))
)]
pub async fn list_simulations(
    State(state): State<ApiState>,
    ApiQuery(page): ApiQuery<Page>,
) -> Result<axum::Json<List<JobSummary>>, ApiError> {
    list_jobs(state, JobKind::Simulation, page).await
}

async fn list_jobs(state: ApiState, kind: JobKind, page: Page) -> Result<axum::Json<List<JobSummary>>, ApiError> {
    let (limit, offset) = page_bounds(&page)?;
    let (rows, total) = blocking(move || state.app.list_jobs(kind, limit, offset)).await?;
    let items = rows.into_iter().map(job_summary).collect::<Result<_, _>>()?;
    Ok(axum::Json(List { items, total, limit, offset }))
}

#[utoipa::path(
    get, path = "/simulations/{id}", tag = TAG_JOBS, params(("id" = String, Path)),
    responses((status = 200, body = SimulationView), (status = 404, body = ErrorBody))
)]
pub async fn get_simulation(
    State(state): State<ApiState>,
    Path(id): Path<String>,
) -> Result<axum::Json<SimulationView>, ApiError> {
    let row = blocking(move || state.app.job(JobKind::Simulation, &id)).await?;
    Ok(axum::Json(simulation_view(row)?))
}

/// Deletes a finished simulation (its dataset stays).
#[utoipa::path(
    delete, path = "/simulations/{id}", tag = TAG_JOBS, params(("id" = String, Path)), security((), ("bearer" = [])),
    responses((status = 204), (status = 404, body = ErrorBody), (status = 409, body = ErrorBody))
)]
pub async fn delete_simulation(State(state): State<ApiState>, Path(id): Path<String>) -> Result<StatusCode, ApiError> {
    blocking(move || state.app.delete_job(JobKind::Simulation, &id)).await?;
    Ok(StatusCode::NO_CONTENT)
}

/// Queues an analysis of a stored dataset against the controller's model: detection of the
/// mismatched submodels, their causes, the extended model and its improvement on held-out
/// data. Answers at once; poll the `Location` for the `report`.
#[utoipa::path(
    post, path = "/analyses", tag = TAG_JOBS, request_body = AnalysisRequest, security((), ("bearer" = [])),
    responses(
        (status = 202, body = JobAccepted, headers(("Location" = String))),
        (status = 400, body = ErrorBody), (status = 404, body = ErrorBody),
        (status = 415, body = ErrorBody), (status = 422, body = ErrorBody),
        (status = 503, body = ErrorBody, headers(("Retry-After" = u64))), (status = 507, body = ErrorBody),
    )
)]
pub async fn create_analysis(
    State(state): State<ApiState>,
    ApiJson(request): ApiJson<AnalysisRequest>,
) -> Result<Response, ApiError> {
    let row = blocking(move || state.app.submit_analysis(&request)).await?;
    Ok(accepted(JobKind::Analysis, &row))
}

/// Runs a failed analysis again (its attempts counted anew), checked as when it was
/// submitted; 409 unless it failed.
#[utoipa::path(
    post, path = "/analyses/{id}/retry", tag = TAG_JOBS, params(("id" = String, Path)), security((), ("bearer" = [])),
    responses(
        (status = 202, body = JobAccepted, headers(("Location" = String))),
        (status = 404, body = ErrorBody), (status = 409, body = ErrorBody), (status = 422, body = ErrorBody),
        (status = 503, body = ErrorBody, headers(("Retry-After" = u64))), (status = 507, body = ErrorBody),
    )
)]
pub async fn retry_analysis(State(state): State<ApiState>, Path(id): Path<String>) -> Result<Response, ApiError> {
    retry_job(state, JobKind::Analysis, id).await
}

#[utoipa::path(
    get, path = "/analyses", tag = TAG_JOBS, params(Page),
    responses((status = 200, body = List<JobSummary>), (status = 400, body = ErrorBody))
)]
pub async fn list_analyses(
    State(state): State<ApiState>,
    ApiQuery(page): ApiQuery<Page>,
) -> Result<axum::Json<List<JobSummary>>, ApiError> {
    list_jobs(state, JobKind::Analysis, page).await
}

#[utoipa::path(
    get, path = "/analyses/{id}", tag = TAG_JOBS, params(("id" = String, Path)),
    responses((status = 200, body = AnalysisView), (status = 404, body = ErrorBody))
)]
pub async fn get_analysis(
    State(state): State<ApiState>,
    Path(id): Path<String>,
) -> Result<axum::Json<AnalysisView>, ApiError> {
    let row = blocking(move || state.app.job(JobKind::Analysis, &id)).await?;
    Ok(axum::Json(analysis_view(row)?))
}

/// Deletes a finished analysis and its report.
#[utoipa::path(
    delete, path = "/analyses/{id}", tag = TAG_JOBS, params(("id" = String, Path)), security((), ("bearer" = [])),
    responses((status = 204), (status = 404, body = ErrorBody), (status = 409, body = ErrorBody))
)]
pub async fn delete_analysis(State(state): State<ApiState>, Path(id): Path<String>) -> Result<StatusCode, ApiError> {
    blocking(move || state.app.delete_job(JobKind::Analysis, &id)).await?;
    Ok(StatusCode::NO_CONTENT)
}
