//! Simulations and analyses: jobs that run in the background. Both kinds are listed, shown,
//! retried and deleted alike; they differ in what a submission takes and what a job shows.

use super::{ApiState, MAX_NAME_CHARS, TAG_JOBS, blocking, check_in_range, check_length, created, page_bounds};
use crate::api::error::{ApiError, ApiJson, ApiQuery};
use crate::api::wire::*;
use crate::app::{JobKind, JobRow, JobStatus, store::rfc3339};
use axum::extract::{Path, State};
use axum::http::StatusCode;
use axum::response::Response;
use serde_json::value::RawValue;

/// A stored job's error and request, parsed for its view.
fn stored_error(row: &JobRow) -> Result<Option<ErrorDetail>, ApiError> {
    row.error.as_deref().map(|text| serde_json::from_str(text).map_err(ApiError::internal)).transpose()
}

fn stored_error_and_request(row: &JobRow) -> Result<(Option<ErrorDetail>, Box<RawValue>), ApiError> {
    let error = stored_error(row)?;
    let request = stored_json(Some(&row.request))?
        .unwrap_or_else(|| RawValue::from_string("null".to_owned()).expect("null is JSON"));
    Ok((error, request))
}

/// JSON the store holds, checked but not parsed into a tree.
fn stored_json(text: Option<&str>) -> Result<Option<Box<RawValue>>, ApiError> {
    text.filter(|t| !t.is_empty()).map(|t| RawValue::from_string(t.to_owned()).map_err(ApiError::internal)).transpose()
}

/// What a listed analysis's row holds of its report (see `Store::list_jobs`).
#[derive(serde::Deserialize)]
struct ListedReport {
    flagged: Vec<String>,
    verdicts: std::collections::BTreeMap<String, String>,
}

/// A listed job: its row holds of the result only an analysis report's verdicts.
fn job_summary(row: JobRow) -> Result<JobSummary, ApiError> {
    let listed: Option<ListedReport> =
        row.result.as_deref().map(serde_json::from_str).transpose().map_err(ApiError::internal)?;
    let (flagged, verdicts) = listed.map(|l| (l.flagged, l.verdicts)).unzip();
    Ok(JobSummary {
        error: stored_error(&row)?,
        request: Some(serde_json::from_str(&row.request).map_err(ApiError::internal)?),
        flagged,
        verdicts,
        id: row.id,
        status: row.status,
        progress: row.progress,
        created_at: rfc3339(row.created_at),
        finished_at: row.finished_at.map(rfc3339),
        dataset_id: row.dataset_id,
    })
}

fn simulation_view(row: JobRow) -> Result<SimulationView, ApiError> {
    let (error, request) = stored_error_and_request(&row)?;
    let summary = stored_json(row.result.as_deref())?;
    let dataset_id = if row.status == JobStatus::Succeeded { row.dataset_id.clone() } else { None };
    Ok(SimulationView::new(row, error, request, dataset_id, summary))
}

fn analysis_view(row: JobRow) -> Result<AnalysisView, ApiError> {
    let (error, request) = stored_error_and_request(&row)?;
    let report = stored_json(row.result.as_deref())?;
    let dataset_id = row.dataset_id.clone();
    Ok(AnalysisView::new(row, error, request, dataset_id, report))
}

fn accepted(kind: JobKind, row: &JobRow) -> Response {
    let collection = match kind {
        JobKind::Simulation => "simulations",
        JobKind::Analysis => "analyses",
    };
    let body = JobAccepted { id: row.id.clone(), status: row.status };
    created(StatusCode::ACCEPTED, format!("/api/v1/{collection}/{}", row.id), &body)
}

/// How long a read of one job may wait for it to end.
#[derive(Debug, Clone, Copy, serde::Deserialize, utoipa::IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct JobWait {
    /// Milliseconds (0–30000, default 0) to hold the answer while the job is queued or
    /// running: it comes as soon as the job ends, or with the job as it stands once they have
    /// passed. A client that waits this way hears of the end at once instead of at its next
    /// poll.
    #[serde(default)]
    #[param(minimum = 0, maximum = 30000)]
    pub wait_ms: usize,
}

impl JobWait {
    const MAX_MS: usize = 30_000;
}

/// The job `id` once it has ended or `wait` has passed, whichever is first.
async fn job_when_ended(state: &ApiState, kind: JobKind, id: String, wait: JobWait) -> Result<JobRow, ApiError> {
    check_in_range("wait_ms", wait.wait_ms, 0..=JobWait::MAX_MS)?;
    let deadline = tokio::time::Instant::now() + std::time::Duration::from_millis(wait.wait_ms as u64);
    // Subscribed before the first read: an end between the read and the wait is not missed.
    let mut ends = state.app.job_ends();
    loop {
        let (app, job_id) = (state.app.clone(), id.clone());
        let row = blocking(move || app.job(kind, &job_id)).await?;
        let ended = !matches!(row.status, JobStatus::Queued | JobStatus::Running);
        // A runner that has stopped ends no more jobs: the job is answered as it stands.
        if ended || tokio::time::timeout_at(deadline, ends.changed()).await.map_or(true, |heard| heard.is_err()) {
            return Ok(row);
        }
    }
}

/// The handlers both kinds of job have alike: the listing, one job's view, a retry and a
/// delete, each with its path and the doc comments that become its operation's description.
/// `view` turns a stored row into the kind's view.
macro_rules! job_handlers {
    (
        kind: $kind:expr, view: $view:ident($to_view:ident);
        $(#[$list_doc:meta])* list: $list:ident $list_path:literal;
        $(#[$get_doc:meta])* get: $get:ident $item_path:literal;
        $(#[$retry_doc:meta])* retry: $retry:ident $retry_path:literal;
        $(#[$delete_doc:meta])* delete: $delete:ident;
    ) => {
        $(#[$list_doc])*
        #[utoipa::path(
            get, path = $list_path, tag = TAG_JOBS, params(Page),
            responses((status = 200, body = List<JobSummary>), (status = 400, body = ErrorBody))
        )]
        pub async fn $list(
            State(state): State<ApiState>,
            ApiQuery(page): ApiQuery<Page>,
        ) -> Result<axum::Json<List<JobSummary>>, ApiError> {
            let (limit, offset) = page_bounds(&page)?;
            let (rows, total) = blocking(move || state.app.list_jobs($kind, limit, offset)).await?;
            let items = rows.into_iter().map(job_summary).collect::<Result<_, _>>()?;
            Ok(axum::Json(List { items, total, limit, offset }))
        }

        $(#[$get_doc])*
        #[utoipa::path(
            get, path = $item_path, tag = TAG_JOBS, params(("id" = String, Path), JobWait),
            responses((status = 200, body = $view), (status = 400, body = ErrorBody), (status = 404, body = ErrorBody))
        )]
        pub async fn $get(
            State(state): State<ApiState>,
            Path(id): Path<String>,
            ApiQuery(wait): ApiQuery<JobWait>,
        ) -> Result<axum::Json<$view>, ApiError> {
            Ok(axum::Json($to_view(job_when_ended(&state, $kind, id, wait).await?)?))
        }

        $(#[$retry_doc])*
        #[utoipa::path(
            post, path = $retry_path, tag = TAG_JOBS, params(("id" = String, Path)), security((), ("bearer" = [])),
            responses(
                (status = 202, body = JobAccepted, headers(("Location" = String))),
                (status = 404, body = ErrorBody), (status = 409, body = ErrorBody), (status = 422, body = ErrorBody),
                (status = 503, body = ErrorBody, headers(("Retry-After" = u64))), (status = 507, body = ErrorBody),
            )
        )]
        pub async fn $retry(State(state): State<ApiState>, Path(id): Path<String>) -> Result<Response, ApiError> {
            let row = blocking(move || state.app.retry($kind, &id)).await?;
            Ok(accepted($kind, &row))
        }

        $(#[$delete_doc])*
        #[utoipa::path(
            delete, path = $item_path, tag = TAG_JOBS, params(("id" = String, Path)), security((), ("bearer" = [])),
            responses((status = 204), (status = 404, body = ErrorBody), (status = 409, body = ErrorBody))
        )]
        pub async fn $delete(State(state): State<ApiState>, Path(id): Path<String>) -> Result<StatusCode, ApiError> {
            blocking(move || state.app.delete_job($kind, &id)).await?;
            Ok(StatusCode::NO_CONTENT)
        }
    };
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

job_handlers! {
    kind: JobKind::Simulation, view: SimulationView(simulation_view);
    /// The simulations, newest first: each with its request and error, without its summary.
    list: list_simulations "/simulations";
    /// One simulation: where it stands, its request and, once succeeded, its `dataset_id`.
    get: get_simulation "/simulations/{id}";
    /// Runs a failed simulation again (its attempts counted anew); 409 unless it failed.
    retry: retry_simulation "/simulations/{id}/retry";
    /// Deletes a finished simulation (its dataset stays).
    delete: delete_simulation;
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
    check_length("name", request.name.as_deref(), MAX_NAME_CHARS)?;
    let row = blocking(move || state.app.submit_analysis(&request)).await?;
    Ok(accepted(JobKind::Analysis, &row))
}

job_handlers! {
    kind: JobKind::Analysis, view: AnalysisView(analysis_view);
    /// The analyses, newest first: each with its request, error and the report's `flagged`,
    /// without the rest of the report.
    list: list_analyses "/analyses";
    /// One analysis: where it stands, its request and, once succeeded, its `report`.
    get: get_analysis "/analyses/{id}";
    /// Runs a failed analysis again (its attempts counted anew), checked as when it was
    /// submitted; 409 unless it failed.
    retry: retry_analysis "/analyses/{id}/retry";
    /// Deletes a finished analysis and its report.
    delete: delete_analysis;
}
