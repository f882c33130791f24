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
use tower_http::timeout::TimeoutError;

/// Every failure the API answers: a status, a stable snake_case code, a message for people and
/// the field at fault. Server faults (500) keep their cause for the log and show clients only
/// that something went wrong.
#[derive(Debug, Clone, PartialEq)]
pub struct ApiError {
    /// The HTTP status answered.
    pub status: StatusCode,
    /// The stable snake_case code scripts match on.
    pub code: Cow<'static, str>,
    /// What went wrong, for people; for a 500, the cause, which only the log sees.
    pub message: String,
    /// The request field, CSV column or path parameter at fault, when there is one.
    pub field: Option<String>,
    /// Seconds a 503 tells the client to wait (`Retry-After`).
    pub retry_after_secs: Option<u64>,
}

impl ApiError {
    /// An error with `status`, `code` and `message`, naming no field.
    pub fn new(status: StatusCode, code: impl Into<Cow<'static, str>>, message: impl Into<String>) -> Self {
        Self { status, code: code.into(), message: message.into(), field: None, retry_after_secs: None }
    }

    /// The same error naming `field` as the one at fault.
    pub fn with_field(mut self, field: impl Into<String>) -> Self {
        self.field = Some(field.into());
        self
    }

    /// A fault of the server (500): `cause` is logged, never sent.
    pub fn internal(cause: impl std::fmt::Display) -> Self {
        // The cause stays in the message for the log; `into_response` never sends it.
        Self::new(StatusCode::INTERNAL_SERVER_ERROR, "internal_error", cause.to_string())
    }

    /// A readable request that cannot be accepted (422), naming `field`.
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
            StatusCode::REQUEST_TIMEOUT => ("request_timeout", "the request took longer than the server waits"),
            StatusCode::URI_TOO_LONG => ("uri_too_long", "the request path and query exceed the length limit"),
            StatusCode::REQUEST_HEADER_FIELDS_TOO_LARGE => {
                ("headers_too_large", "the request's header fields exceed the size limit")
            }
            StatusCode::SERVICE_UNAVAILABLE => {
                ("unavailable", "the server cannot take this request now; retry shortly")
            }
            s if s.is_server_error() => ("internal_error", "internal error"),
            _ => ("bad_request", "the request cannot be processed"),
        };
        Self::new(status, code, message)
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        // Only a fault of the server itself hides its cause and is logged as an error; 503 and
        // 507 are states the client is told about, with what it can do.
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

/// 415 for a body whose `Content-Type` this route does not take; `advice` says which it does.
pub fn unsupported_media_type(advice: &str) -> ApiError {
    ApiError::new(StatusCode::UNSUPPORTED_MEDIA_TYPE, "unsupported_media_type", advice).with_field("content-type")
}

/// Reads the whole body under the router's size limit; a compressed one is refused.
pub async fn read_body(request: Request) -> Result<Bytes, ApiError> {
    let encoding = request.headers().get(header::CONTENT_ENCODING).and_then(|v| v.to_str().ok());
    if let Some(encoding) = encoding.filter(|e| !e.trim().eq_ignore_ascii_case("identity")) {
        return Err(compressed(encoding));
    }
    let bytes =
        Bytes::from_request(request, &()).await.map_err(|rejection| body_error(rejection.status(), &rejection))?;
    uncompressed(bytes)
}

/// The bytes, unless they open like a gzip stream (sent without saying so).
pub fn uncompressed(bytes: Bytes) -> Result<Bytes, ApiError> {
    const GZIP_MAGIC: [u8; 2] = [0x1f, 0x8b];
    if bytes.starts_with(&GZIP_MAGIC) {
        return Err(compressed("gzip"));
    }
    Ok(bytes)
}

fn compressed(encoding: &str) -> ApiError {
    ApiError::new(
        StatusCode::UNSUPPORTED_MEDIA_TYPE,
        "unsupported_media_type",
        format!("the body is {encoding}-encoded; this server takes bodies uncompressed"),
    )
    .with_field("content-encoding")
}

/// The error for a body that could not be read: too large (413), too slow (408, the body's
/// chunks came further apart than the server waits) or broken off (400).
pub fn body_error(status: StatusCode, rejection: &(dyn std::error::Error + 'static)) -> ApiError {
    if status == StatusCode::PAYLOAD_TOO_LARGE {
        return ApiError::from_status(status);
    }
    let timed_out = std::iter::successors(Some(rejection), |e| e.source()).any(|e| e.is::<TimeoutError>());
    if timed_out {
        return ApiError::new(
            StatusCode::REQUEST_TIMEOUT,
            "request_timeout",
            "the request body paused longer than the server waits between chunks",
        );
    }
    ApiError::new(
        StatusCode::BAD_REQUEST,
        "body_unreadable",
        format!("the request body could not be read: {rejection}"),
    )
}

/// A JSON body: 415 unless the content type is JSON, 413 past the size limit, 400
/// `malformed_json` for broken syntax, 422 with the JSON path for the rest.
pub struct ApiJson<T>(pub T);

impl<T: DeserializeOwned + serde::Serialize, S: Send + Sync> FromRequest<S> for ApiJson<T> {
    type Rejection = ApiError;

    async fn from_request(request: Request, _state: &S) -> Result<Self, ApiError> {
        if !has_content_type(request.headers(), "application/json") {
            return Err(unsupported_media_type("send the body as application/json"));
        }
        let bytes = read_body(request).await?;
        // serde reads a document from the array of its field values too, and then names the
        // array's items (`[0]`) for what is wrong with them; every request body is an object.
        let value: T = parse_json(&bytes).map_err(|e| {
            let array = e.code != "malformed_json" && bytes.trim_ascii_start().starts_with(b"[");
            if array { array_for_object("") } else { e }
        })?;
        let body: serde_json::Value = serde_json::from_slice(&bytes).map_err(ApiError::internal)?;
        let read = serde_json::to_value(&value).map_err(ApiError::internal)?;
        refuse_arrays_for_objects(&body, &read, "")?;
        Ok(ApiJson(value))
    }
}

/// serde reads an object also from the array of its field values, in order; the API documents
/// objects only, so an array where the parsed request has an object is refused. `read` is the
/// request as parsed, written back: where both have a value, their shapes must agree.
fn refuse_arrays_for_objects(body: &serde_json::Value, read: &serde_json::Value, path: &str) -> Result<(), ApiError> {
    use serde_json::Value;
    match (body, read) {
        (Value::Array(_), Value::Object(_)) => Err(array_for_object(path)),
        (Value::Object(given), Value::Object(parsed)) => given.iter().try_for_each(|(key, value)| {
            parsed.get(key).map_or(Ok(()), |parsed| refuse_arrays_for_objects(value, parsed, &format!("{path}.{key}")))
        }),
        (Value::Array(given), Value::Array(parsed)) if given.len() == parsed.len() => {
            given.iter().zip(parsed).enumerate().try_for_each(|(index, (value, parsed))| {
                refuse_arrays_for_objects(value, parsed, &format!("{path}[{index}]"))
            })
        }
        _ => Ok(()),
    }
}

/// 422 `invalid_type` for an array at `path` (`.a.b`; empty for the document) where an object
/// belongs.
fn array_for_object(path: &str) -> ApiError {
    let field = path.trim_start_matches('.');
    let mut error = ApiError::new(
        StatusCode::UNPROCESSABLE_ENTITY,
        "invalid_type",
        format!(
            "{}expected an object, found an array",
            if field.is_empty() { String::new() } else { format!("{field}: ") }
        ),
    );
    if !field.is_empty() {
        error = error.with_field(field);
    }
    error
}

/// Parses a JSON document into `T` with errors that name the path of the field at fault.
pub fn parse_json<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, ApiError> {
    // JSON is UTF-8 (RFC 8259); serde_json checks it only inside the strings it reads, and
    // then blames the field that held the bytes.
    if let Err(e) = std::str::from_utf8(bytes) {
        return Err(ApiError::new(
            StatusCode::BAD_REQUEST,
            "malformed_json",
            format!("malformed JSON: the body is not UTF-8 (at byte {})", e.valid_up_to()),
        ));
    }
    let mut deserializer = serde_json::Deserializer::from_slice(bytes);
    let value = serde_path_to_error::deserialize(&mut deserializer).map_err(|e| json_error(&e, bytes))?;
    deserializer.end().map_err(|e| malformed_json(&e, None))?;
    Ok(value)
}

fn malformed_json(error: &serde_json::Error, field: Option<String>) -> ApiError {
    ApiError { field, ..ApiError::new(StatusCode::BAD_REQUEST, "malformed_json", format!("malformed JSON: {error}")) }
}

fn json_error(error: &serde_path_to_error::Error<serde_json::Error>, bytes: &[u8]) -> ApiError {
    // A body that is not JSON is malformed whatever the reader met first: cut short, it may
    // still have shown an unknown field before it ended.
    if let Err(syntax) = serde_json::from_slice::<serde::de::IgnoredAny>(bytes) {
        return malformed_json(&syntax, None);
    }
    // `.` is the document itself, `?` a position serde could not name.
    let path = error.path().to_string();
    let path = Some(path.trim_end_matches(".?").to_string()).filter(|p| p != "." && p != "?");
    let message = error.inner().to_string();
    // serde reads an object also from the array of its field values, and a pair from an
    // array; a well-formed array longer than either reads as "trailing characters", one too
    // short for an object as "invalid length … expected struct".
    let shape = if message.starts_with("trailing characters") {
        Some("an array longer than this field takes (an object is written {…}, a pair [low, high])")
    } else if message.starts_with("invalid length") && message.contains("expected struct") {
        Some("expected an object, found an array")
    } else {
        None
    };
    if let Some(shape) = shape {
        let message = path.as_ref().map_or(shape.to_string(), |p| format!("{p}: {shape}"));
        return ApiError { field: path, ..ApiError::new(StatusCode::UNPROCESSABLE_ENTITY, "invalid_type", message) };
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
    } else if message.starts_with("duplicate field") {
        ("invalid_value", named())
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

/// Query parameters, rejected as 400 `invalid_query` JSON naming the parameter at fault.
pub struct ApiQuery<T>(pub T);

impl<T: DeserializeOwned, S: Send + Sync> FromRequestParts<S> for ApiQuery<T> {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, _state: &S) -> Result<Self, ApiError> {
        let query = parts.uri.query().unwrap_or_default();
        let deserializer = serde_urlencoded::Deserializer::new(form_urlencoded::parse(query.as_bytes()));
        serde_path_to_error::deserialize(deserializer).map(ApiQuery).map_err(|e| {
            let message = e.inner().to_string();
            // A value's error has its parameter as the path; an unknown or repeated parameter
            // is the quoted name.
            let path = Some(e.path().to_string()).filter(|p| p != "." && p != "?");
            let field = path.or_else(|| message.split('`').nth(1).map(str::to_string));
            let error = ApiError::new(
                StatusCode::BAD_REQUEST,
                "invalid_query",
                match &field {
                    Some(field) => format!("query parameter {field}: {message}"),
                    None => format!("query string: {message}"),
                },
            );
            match field {
                Some(field) => error.with_field(field),
                None => error,
            }
        })
    }
}
