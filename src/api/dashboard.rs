//! The dashboard: the files of `static/`, compiled into the binary so that a copied or
//! installed executable serves the same page as the checkout it was built from.
//!
//! Each file is answered with the type its extension names (a module script must come as
//! JavaScript or the browser refuses it), an entity tag from its content hash, and
//! `no-cache`, so that a browser revalidates and never runs modules of two versions side by
//! side. A directory path answers its `index.html`.
//!
//! Cargo rebuilds the crate when an embedded file changes, since each is an `include_bytes!`;
//! a file added to `static/` is found only by a rebuild of this module (touch it).

use axum::body::Body;
use axum::http::{HeaderMap, HeaderValue, Method, StatusCode, Uri, header};
use axum::response::{IntoResponse, Response};
use rust_embed::Embed;

use super::ApiError;

// `debug-embed` (Cargo.toml) makes debug builds embed too: every build serves what it carries.
#[derive(Embed)]
#[folder = "static/"]
struct Files;

/// Answers a GET or HEAD of a dashboard file (hyper leaves out the body of a HEAD's answer);
/// 404 for any other path, 405 for other methods.
pub async fn serve(method: Method, uri: Uri, headers: HeaderMap) -> Response {
    if method != Method::GET && method != Method::HEAD {
        let mut refused = ApiError::from_status(StatusCode::METHOD_NOT_ALLOWED).into_response();
        refused.headers_mut().insert(header::ALLOW, HeaderValue::from_static("GET, HEAD"));
        return refused;
    }
    let path = uri.path().trim_start_matches('/');
    let path = if path.is_empty() || path.ends_with('/') { format!("{path}index.html") } else { path.to_string() };
    let Some(file) = Files::get(&path) else {
        return ApiError::from_status(StatusCode::NOT_FOUND).into_response();
    };
    let tag = entity_tag(&file.metadata.sha256_hash());
    let mut response = if revalidates(&headers, &tag) {
        StatusCode::NOT_MODIFIED.into_response()
    } else {
        Response::new(Body::from(file.data))
    };
    let headers = response.headers_mut();
    headers.insert(header::CONTENT_TYPE, content_type(file.metadata.mimetype()));
    headers.insert(header::CACHE_CONTROL, HeaderValue::from_static("no-cache"));
    // The tag is hexadecimal in quotes: always a valid header value.
    headers.insert(header::ETAG, HeaderValue::from_str(&tag).expect("a quoted hex string is a header value"));
    response
}

/// Whether the browser already holds this version: `If-None-Match` lists its tag (weak or not).
fn revalidates(headers: &HeaderMap, tag: &str) -> bool {
    let listed = headers.get(header::IF_NONE_MATCH).and_then(|v| v.to_str().ok()).unwrap_or_default();
    listed.split(',').map(|t| t.trim()).any(|t| t == "*" || t.trim_start_matches("W/") == tag)
}

fn entity_tag(hash: &[u8; 32]) -> String {
    let hex: String = hash[..16].iter().map(|b| format!("{b:02x}")).collect();
    format!("\"{hex}\"")
}

/// The file's media type, with the character set for text (the files are UTF-8).
fn content_type(mime: &str) -> HeaderValue {
    let value = if mime.starts_with("text/") || mime == "image/svg+xml" {
        format!("{mime}; charset=utf-8")
    } else {
        mime.to_string()
    };
    HeaderValue::from_str(&value).unwrap_or(HeaderValue::from_static("application/octet-stream"))
}
