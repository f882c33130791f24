//! Health and storage.

use super::{ApiState, TAG_OPERATIONS, blocking};
use crate::api::error::ApiError;
use crate::api::wire::{Health, StorageView};
use axum::extract::State;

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
