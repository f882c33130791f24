//! One error type for every failure the API answers, turned into a response in one place, and
//! the extractors whose rejections are that same JSON.

use super::wire::{ErrorBody, ErrorDetail, FieldError};
use crate::app::AppError;
use axum::body::Bytes;
use axum::extract::{FromRequest, FromRequestParts, Request};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header, request::Parts};
use axum::response::{IntoResponse, Response};
use serde::de::DeserializeOwned;
use std::borrow::Cow;

/// Every failure the API answers: a status, a stable snake_case code, a message for people and
/// the field at fault. Server faults (500) keep their cause for the log and show clients only
/// that something went wrong.
#[derive(Debug, Clone, PartialEq)]
pub struct ApiError {
    pub status: StatusCode,
    pub code: Cow<'static, str>,
    pub message: String,
    pub field: Option<String>,
    pub retry_after_secs: Option<u64>,
}

impl ApiError {
    pub fn new(status: StatusCode, code: impl Into<Cow<'static, str>>, message: impl Into<String>) -> Self {
        Self { status, code: code.into(), message: message.into(), field: None, retry_after_secs: None }
    }

    pub fn with_field(mut self, field: impl Into<String>) -> Self {
        self.field = Some(field.into());
        self
    }

    pub fn internal(cause: impl std::fmt::Display) -> Self {
        // The cause stays in the message for the log; `into_response` never sends it.
        Self::new(StatusCode::INTERNAL_SERVER_ERROR, "internal_error", cause.to_string())
    }

    pub fn unprocessable(code: &'static str, field: impl Into<String>, message: impl Into<String>) -> Self {
        Self::new(StatusCode::UNPROCESSABLE_ENTITY, code, message).with_field(field)
    }

    /// The error for a bare status (a route that does not exist, a method it does not take).
    pub fn from_status(status: StatusCode) -> Self {
        let (code, message) = match status {
            StatusCode::NOT_FOUND => ("not_found", "no such resource"),
            StatusCode::METHOD_NOT_ALLOWED => ("method_not_allowed", "this resource does not take that method"),
            StatusCode::PAYLOAD_TOO_LARGE => ("payload_too_large", "the request body exceeds the size limit"),
            StatusCode::UNSUPPORTED_MEDIA_TYPE => ("unsupported_media_type", "this content type is not accepted here"),
            StatusCode::UNAUTHORIZED => ("unauthorized", "a bearer token is required"),
            s if s.is_server_error() => ("internal_error", "internal error"),
            _ => ("bad_request", "the request cannot be processed"),
        };
        Self::new(status, code, message)
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        // Only a fault of the server hides its cause; 503 and 507 say what the client can do.
        let message = if self.status == StatusCode::INTERNAL_SERVER_ERROR {
            tracing::error!(code = %self.code, cause = %self.message, "internal error");
            "internal error; the server logged its cause".to_string()
        } else {
            self.message
        };
        let body = ErrorBody { error: ErrorDetail { code: self.code.into_owned(), message, field: self.field } };
        let mut response = (self.status, axum::Json(body)).into_response();
        if let Some(seconds) = self.retry_after_secs {
            response.headers_mut().insert(header::RETRY_AFTER, HeaderValue::from(seconds));
        }
        if self.status == StatusCode::UNAUTHORIZED {
            response.headers_mut().insert(header::WWW_AUTHENTICATE, HeaderValue::from_static("Bearer"));
        }
        response
    }
}

impl From<AppError> for ApiError {
    fn from(error: AppError) -> Self {
        match error {
            AppError::Malformed { code, field, message } => {
                ApiError { field, ..ApiError::new(StatusCode::BAD_REQUEST, code, message) }
            }
            AppError::Invalid { code, field, message } => {
                ApiError { field, ..ApiError::new(StatusCode::UNPROCESSABLE_ENTITY, code, message) }
            }
            AppError::NotFound { what, ref id, ref field } => {
                let code = format!("{what}_not_found");
                ApiError {
                    field: field.clone(),
                    ..ApiError::new(StatusCode::NOT_FOUND, code, format!("{what} {id:?} does not exist"))
                }
            }
            AppError::Conflict { code, field, message } => {
                ApiError { field, ..ApiError::new(StatusCode::CONFLICT, code, message) }
            }
            AppError::Busy { message, retry_after_secs } => ApiError {
                retry_after_secs: Some(retry_after_secs),
                ..ApiError::new(StatusCode::SERVICE_UNAVAILABLE, "busy", message)
            },
            AppError::InsufficientStorage { message } => {
                ApiError::new(StatusCode::INSUFFICIENT_STORAGE, "insufficient_storage", message)
            }
            AppError::Internal(cause) | AppError::DataDir(cause) => ApiError::internal(cause),
        }
    }
}

impl From<FieldError> for ApiError {
    fn from(error: FieldError) -> Self {
        ApiError::unprocessable(error.code, error.field, error.message)
    }
}

/// Whether the request declares `mime` (`type/subtype`, parameters ignored), or a structured
/// suffix of it (`application/merge-patch+json` for `application/json`).
pub fn has_content_type(headers: &HeaderMap, mime: &str) -> bool {
    let Some(value) = headers.get(header::CONTENT_TYPE).and_then(|v| v.to_str().ok()) else {
        return false;
    };
    let essence = value.split(';').next().unwrap_or("").trim().to_ascii_lowercase();
    let suffix = mime.split('/').nth(1).map(|s| format!("+{s}"));
    essence == mime
        || suffix.is_some_and(|s| essence.starts_with(mime.split('/').next().unwrap_or("")) && essence.ends_with(&s))
}

/// Reads the whole body under the router's size limit.
pub async fn read_body(request: Request) -> Result<Bytes, ApiError> {
    Bytes::from_request(request, &()).await.map_err(|rejection| {
        let status = rejection.status();
        if status == StatusCode::PAYLOAD_TOO_LARGE {
            ApiError::from_status(status)
        } else {
            ApiError::new(StatusCode::BAD_REQUEST, "body_unreadable", rejection.body_text())
        }
    })
}

/// A JSON body: 415 unless the content type is JSON, 413 past the size limit, 400
/// `malformed_json` for broken syntax, 422 with the JSON path for the rest.
pub struct ApiJson<T>(pub T);

impl<T: DeserializeOwned, S: Send + Sync> FromRequest<S> for ApiJson<T> {
    type Rejection = ApiError;

    async fn from_request(request: Request, _state: &S) -> Result<Self, ApiError> {
        if !has_content_type(request.headers(), "application/json") {
            return Err(ApiError::new(
                StatusCode::UNSUPPORTED_MEDIA_TYPE,
                "unsupported_media_type",
                "send the body as application/json",
            ));
        }
        let bytes = read_body(request).await?;
        parse_json(&bytes).map(ApiJson)
    }
}

/// Parses a JSON document into `T` with errors that name the path of the field at fault.
pub fn parse_json<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, ApiError> {
    let mut deserializer = serde_json::Deserializer::from_slice(bytes);
    let value = serde_path_to_error::deserialize(&mut deserializer).map_err(json_error)?;
    deserializer
        .end()
        .map_err(|e| ApiError::new(StatusCode::BAD_REQUEST, "malformed_json", format!("malformed JSON: {e}")))?;
    Ok(value)
}

fn json_error(error: serde_path_to_error::Error<serde_json::Error>) -> ApiError {
    // `.` is the document itself, `?` a position serde could not name.
    let path = Some(error.path().to_string()).filter(|p| p != "." && p != "?");
    let inner = error.inner();
    let message = inner.to_string();
    if matches!(inner.classify(), serde_json::error::Category::Syntax | serde_json::error::Category::Eof) {
        let error = ApiError::new(StatusCode::BAD_REQUEST, "malformed_json", format!("malformed JSON: {message}"));
        return ApiError { field: path, ..error };
    }
    // serde's data errors have stable openings; the quoted name is the field at fault.
    let named = || {
        let name = message.split('`').nth(1).map(str::to_string);
        match (&path, name) {
            (None, name) => name,
            (Some(path), Some(name)) if !path.ends_with(&name) => Some(format!("{path}.{name}")),
            (Some(path), _) => Some(path.clone()),
        }
    };
    let (code, field) = if message.starts_with("unknown field") {
        ("unknown_field", named())
    } else if message.starts_with("missing field") {
        ("missing_field", named())
    } else if message.starts_with("invalid type") {
        ("invalid_type", path)
    } else {
        ("invalid_value", path)
    };
    let message = match &field {
        Some(field) => format!("{field}: {message}"),
        None => message,
    };
    ApiError { field, ..ApiError::new(StatusCode::UNPROCESSABLE_ENTITY, code, message) }
}

/// Query parameters, rejected as 400 `invalid_query` JSON.
pub struct ApiQuery<T>(pub T);

impl<T: DeserializeOwned, S: Send + Sync> FromRequestParts<S> for ApiQuery<T> {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, _state: &S) -> Result<Self, ApiError> {
        axum::extract::Query::<T>::try_from_uri(&parts.uri)
            .map(|query| ApiQuery(query.0))
            .map_err(|e| ApiError::new(StatusCode::BAD_REQUEST, "invalid_query", e.body_text()))
    }
}
