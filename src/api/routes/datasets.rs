//! Datasets: uploads (CSV or a multipart form), their views, a dry run of an analysis's
//! preparation, pins and deletes.

use super::{
    ApiState, MAX_NAME_CHARS, TAG_DATASETS, UPLOAD_HEADER, blocking, check_in_range, check_length, created,
    invalid_query, model_source, page_bounds,
};
use crate::api::error::{
    ApiError, ApiJson, ApiQuery, body_error, has_content_type, parse_json, read_body, uncompressed,
    unsupported_media_type,
};
use crate::api::wire::*;
use crate::app::{AppError, DatasetRow, store::rfc3339};
use crate::data::{ColumnMapping, Dataset, MissingMarkers, envelope, to_csv_string, window};
use crate::signal::Signals;
use axum::extract::{FromRequest, Multipart, Path, Request, State};
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::Deserialize;
use std::ops::Range;
use utoipa::{IntoParams, ToSchema};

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

/// The stored datasets, newest first, without their samples.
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

/// One dataset's metadata, without its samples.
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

/// How much of a dataset its preview carries.
#[derive(Debug, Clone, Copy, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct PreviewQuery {
    /// First rows to show (1–100, default 10).
    #[serde(default = "PreviewQuery::default_rows")]
    #[param(minimum = 1, maximum = 100)]
    pub rows: usize,
    /// Most samples per plotted channel (10–5000, default 600).
    #[serde(default = "PreviewQuery::default_points")]
    #[param(minimum = 10, maximum = 5000)]
    pub points: usize,
}

impl PreviewQuery {
    const ROWS: std::ops::RangeInclusive<usize> = 1..=100;
    const POINTS: std::ops::RangeInclusive<usize> = 10..=5000;

    fn default_rows() -> usize {
        10
    }

    fn default_points() -> usize {
        600
    }

    fn check(self) -> Result<Self, ApiError> {
        check_in_range("rows", self.rows, Self::ROWS)?;
        check_in_range("points", self.points, Self::POINTS)?;
        Ok(self)
    }
}

/// A first look at the data before an analysis: the first rows, each column's recorded
/// samples, minimum, maximum and mean, and the inputs and outputs thinned for a small plot.
/// Its size does not grow with the record's, unlike `…/json`.
#[utoipa::path(
    get, path = "/datasets/{id}/preview", tag = TAG_DATASETS, params(("id" = String, Path), PreviewQuery),
    responses((status = 200, body = DatasetPreview), (status = 400, body = ErrorBody), (status = 404, body = ErrorBody))
)]
pub async fn get_dataset_preview(
    State(state): State<ApiState>,
    Path(id): Path<String>,
    ApiQuery(query): ApiQuery<PreviewQuery>,
) -> Result<axum::Json<DatasetPreview>, ApiError> {
    let query = query.check()?;
    let (dataset, id) = blocking(move || state.app.dataset(&id).map(|d| (d, id))).await?;
    Ok(axum::Json(dataset_preview(id, &dataset, query)))
}

fn dataset_preview(id: String, dataset: &Dataset, query: PreviewQuery) -> DatasetPreview {
    let recorded = |v: f64| v.is_finite().then_some(v);
    let columns = dataset.named_columns();
    let n = dataset.n_samples();
    let rows =
        (0..n.min(query.rows)).map(|k| columns.iter().map(|(_, values)| recorded(values[k])).collect()).collect();
    let stride = n.div_ceil(query.points).max(1);
    let thin = |values: &[f64]| values.iter().step_by(stride).map(|&v| recorded(v)).collect::<Vec<_>>();
    let plot = PreviewPlot {
        stride,
        time: dataset.time.iter().step_by(stride).copied().collect(),
        u: dataset.u.channels().iter().map(|c| thin(c)).collect(),
        y: dataset.y.channels().iter().map(|c| thin(c)).collect(),
    };
    DatasetPreview {
        id,
        n_samples: n,
        columns: columns.iter().map(|(name, _)| name.clone()).collect(),
        rows,
        summary: dataset.column_summaries().into_iter().map(Into::into).collect(),
        plot,
    }
}

/// How much of a dataset a chart is sent.
#[derive(Debug, Clone, Copy, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct PlotQuery {
    /// Most points per channel (10–20000, default 2000): twice the pixel columns of the chart.
    #[serde(default = "PlotQuery::default_points")]
    #[param(minimum = 10, maximum = 20000)]
    pub points: usize,
    /// The window's first time (index or time, as the data's `time`); the record's start when
    /// absent.
    pub from: Option<f64>,
    /// The window's last time; the record's end when absent.
    pub to: Option<f64>,
}

impl PlotQuery {
    const POINTS: std::ops::RangeInclusive<usize> = 10..=20_000;

    fn default_points() -> usize {
        2000
    }

    fn check(self) -> Result<Self, ApiError> {
        check_in_range("points", self.points, Self::POINTS)?;
        for (field, value) in [("from", self.from), ("to", self.to)] {
            if let Some(value) = value.filter(|v| !v.is_finite()) {
                return Err(invalid_query(field, format!("{field} must be a finite number, got {value}")));
            }
        }
        if let (Some(from), Some(to)) = (self.from, self.to)
            && from > to
        {
            return Err(invalid_query("to", format!("to ({to}) must not be before from ({from})")));
        }
        Ok(self)
    }
}

/// The data thinned for a chart of `points` points per channel, over the whole record or the
/// window `from..=to`: what a page draws instead of the whole record, whose `…/json` grows
/// with it. Zoomed in far enough, every sample.
#[utoipa::path(
    get, path = "/datasets/{id}/plot", tag = TAG_DATASETS, params(("id" = String, Path), PlotQuery),
    responses((status = 200, body = DatasetPlot), (status = 400, body = ErrorBody), (status = 404, body = ErrorBody))
)]
pub async fn get_dataset_plot(
    State(state): State<ApiState>,
    Path(id): Path<String>,
    ApiQuery(query): ApiQuery<PlotQuery>,
) -> Result<axum::Json<DatasetPlot>, ApiError> {
    let query = query.check()?;
    let plot = blocking(move || state.app.dataset(&id).map(|dataset| dataset_plot(id, &dataset, query))).await?;
    Ok(axum::Json(plot))
}

fn dataset_plot(id: String, dataset: &Dataset, query: PlotQuery) -> DatasetPlot {
    let samples = window(&dataset.time, query.from, query.to);
    let thin =
        |time: &[f64], channels: &[&[f64]], samples: Range<usize>| envelope(time, channels, samples, query.points);
    let signal = |signals: &Signals| {
        let channels: Vec<&[f64]> = signals.channels().iter().map(Vec::as_slice).collect();
        thin(&dataset.time, &channels, samples.clone())
    };
    let y = signal(&dataset.y);
    // Over the window alone, as a signal of its own.
    let residual = dataset.ym.as_ref().map(|ym| {
        let time = &dataset.time[samples.clone()];
        let differences: Vec<Vec<f64>> = (dataset.y.channels().iter().zip(ym.channels()))
            .map(|(y, m)| y[samples.clone()].iter().zip(&m[samples.clone()]).map(|(y, m)| y - m).collect())
            .collect();
        let channels: Vec<&[f64]> = differences.iter().map(Vec::as_slice).collect();
        thin(time, &channels, 0..time.len()).columns
    });
    DatasetPlot {
        id,
        n_samples: dataset.n_samples(),
        start: y.samples.start,
        end: y.samples.end,
        group: y.group,
        r: signal(&dataset.r).columns,
        u: signal(&dataset.u).columns,
        ym: dataset.ym.as_ref().map(|ym| signal(ym).columns),
        residual,
        time: y.time,
        y: y.columns,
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
