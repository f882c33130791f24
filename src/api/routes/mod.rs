//! The handlers. Each one parses its input into domain values (wire DTOs → `TryFrom`), hands
//! the blocking work to [`App`] on the blocking pool and serialises the answer.
//!
//! One file per collection: `operations` (health, storage), `plants`, `datasets` and `jobs`
//! (simulations and analyses); what they share is here.

mod datasets;
mod jobs;
mod operations;
mod plants;

pub use datasets::*;
pub use jobs::*;
pub use operations::*;
pub use plants::*;

use super::error::ApiError;
use super::wire::{ModelRef, Page};
use crate::app::{App, AppError, ModelSource};
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use std::sync::Arc;

/// What every handler can reach.
#[derive(Clone)]
pub struct ApiState {
    /// The use cases the handlers call.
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

/// A 400 `invalid_query` naming the query parameter at fault.
fn invalid_query(field: &str, message: String) -> ApiError {
    ApiError::new(StatusCode::BAD_REQUEST, "invalid_query", message).with_field(field)
}

/// Query parameter `field`'s `value` within `range`, or a 400 naming it and the range.
fn check_in_range(field: &str, value: usize, range: std::ops::RangeInclusive<usize>) -> Result<(), ApiError> {
    if range.contains(&value) {
        return Ok(());
    }
    Err(invalid_query(field, format!("{field} must be between {} and {}, got {value}", range.start(), range.end())))
}

fn page_bounds(page: &Page) -> Result<(usize, usize), ApiError> {
    if page.limit == 0 || page.limit > Page::MAX_LIMIT {
        return Err(invalid_query("limit", format!("limit must be between 1 and {}", Page::MAX_LIMIT)));
    }
    if page.offset > Page::MAX_OFFSET {
        return Err(invalid_query("offset", format!("offset must be at most {}", Page::MAX_OFFSET)));
    }
    Ok((page.limit, page.offset))
}

fn model_source(reference: ModelRef, field: &str) -> Result<ModelSource, ApiError> {
    Ok(ModelSource::from_ref(reference, field)?)
}
