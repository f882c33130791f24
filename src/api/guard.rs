//! What a browser must not be able to do to the service on another site's behalf: reach it
//! under a foreign host name (DNS rebinding), write to it from another origin, frame it, or
//! run injected scripts in its pages; and the bearer token of writes.

use super::error::ApiError;
use super::routes::ApiState;
use axum::extract::{Request, State};
use axum::http::{HeaderMap, HeaderName, HeaderValue, Method, StatusCode, Uri, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use std::net::IpAddr;
use std::sync::Arc;

/// The host names the service answers to. A rebinding attack needs a name the attacker
/// controls that resolves to this machine, so an IP literal is always allowed (it is what a
/// server bound to 0.0.0.0 is reached by); names are allowed when they are `localhost`, the
/// host the server is bound to, or listed. `*` allows every name.
#[derive(Debug, Clone, PartialEq)]
pub struct HostPolicy {
    /// `localhost` and the bound host.
    own: Vec<String>,
    /// The names the operator listed.
    listed: Vec<String>,
    any: bool,
}

impl HostPolicy {
    /// `bound` is the `--host` the server listens on; `listed` the extra allowed names.
    pub fn new(bound: &str, listed: &[String]) -> Self {
        let normal = |name: &str| name.trim().trim_end_matches('.').to_ascii_lowercase();
        let listed: Vec<String> = listed.iter().map(|name| normal(name)).filter(|name| !name.is_empty()).collect();
        let any = listed.iter().any(|name| name == "*");
        Self { own: vec!["localhost".into(), normal(bound)], listed, any }
    }

    /// Whether `authority` (`host[:port]`, as in a `Host` header) is one of ours.
    pub fn allows(&self, authority: &str) -> bool {
        let host = host_of(authority);
        if host.trim_matches(['[', ']']).parse::<IpAddr>().is_ok() {
            return true;
        }
        let host = host.trim_end_matches('.').to_ascii_lowercase();
        let local = host.ends_with(".localhost") && self.own.iter().any(|name| name == "localhost");
        local || self.lists(&host) || self.own.contains(&host)
    }

    /// Whether the operator trusts `host` by name (or trusts every name).
    fn lists(&self, host: &str) -> bool {
        self.any || self.listed.iter().any(|name| name == host)
    }

    /// Whether a page of `origin` may send requests that arrived for `host`: the page is this
    /// server's own (same authority), or the operator listed its host. Another site on the
    /// same machine (another port of localhost) is another origin.
    pub fn allows_origin(&self, origin: &str, host: Option<&str>) -> bool {
        let Some(authority) =
            origin.parse::<Uri>().ok().and_then(|uri| uri.authority().map(|a| a.as_str().to_string()))
        else {
            return false;
        };
        let same = host.is_some_and(|host| host.eq_ignore_ascii_case(&authority));
        same || self.lists(&host_of(&authority).trim_end_matches('.').to_ascii_lowercase())
    }
}

/// The host of `host[:port]`; an IPv6 literal keeps its brackets.
fn host_of(authority: &str) -> &str {
    if authority.starts_with('[') {
        return authority.find(']').map_or(authority, |end| &authority[..=end]);
    }
    match authority.split_once(':') {
        Some((host, port)) if !port.contains(':') => host,
        _ => authority,
    }
}

/// Refuses a `Host` outside the policy (421) and an `Origin` that is not one of ours (403).
/// Requests without either come from tools, not browsers, and pass.
pub async fn check_host_and_origin(State(policy): State<Arc<HostPolicy>>, request: Request, next: Next) -> Response {
    if let Err(error) = host_and_origin(&policy, request.headers()) {
        return error.into_response();
    }
    next.run(request).await
}

fn host_and_origin(policy: &HostPolicy, headers: &HeaderMap) -> Result<(), ApiError> {
    if let Some(host) = headers.get(header::HOST) {
        let host = host.to_str().unwrap_or_default();
        if !policy.allows(host) {
            return Err(ApiError::new(
                StatusCode::MISDIRECTED_REQUEST,
                "host_not_allowed",
                format!("this server does not answer to the host {host:?}; list it in MPMSCOPE_ALLOWED_HOSTS"),
            )
            .with_field("host"));
        }
    }
    if let Some(origin) = headers.get(header::ORIGIN) {
        let origin = origin.to_str().unwrap_or_default();
        let host = headers.get(header::HOST).and_then(|v| v.to_str().ok());
        if !policy.allows_origin(origin, host) {
            return Err(ApiError::new(
                StatusCode::FORBIDDEN,
                "origin_not_allowed",
                format!(
                    "requests from the origin {origin:?} are not accepted; list its host in MPMSCOPE_ALLOWED_HOSTS"
                ),
            )
            .with_field("origin"));
        }
    }
    Ok(())
}

/// Writes need the bearer token when one is set; reads stay open. The scheme is matched
/// without regard to case (RFC 7235).
pub async fn require_token(State(state): State<ApiState>, request: Request, next: Next) -> Response {
    let read = matches!(*request.method(), Method::GET | Method::HEAD | Method::OPTIONS);
    if let (Some(token), false) = (&state.token, read)
        && !bearer_token(request.headers()).is_some_and(|given| constant_time_eq(given.as_bytes(), token.as_bytes()))
    {
        return ApiError::new(
            StatusCode::UNAUTHORIZED,
            "unauthorized",
            "this server requires Authorization: Bearer <token> for writes",
        )
        .into_response();
    }
    next.run(request).await
}

/// The credentials of `Authorization: Bearer <token>`, whatever the case of `Bearer`.
pub fn bearer_token(headers: &HeaderMap) -> Option<&str> {
    let value = headers.get(header::AUTHORIZATION)?.to_str().ok()?;
    let (scheme, credentials) = value.trim().split_once(' ')?;
    scheme.eq_ignore_ascii_case("bearer").then(|| credentials.trim())
}

/// Compares without stopping at the first difference, so response times do not leak how
/// much of a guessed token was right.
fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

/// The dashboard's policy: its scripts, styles and images are its own files, and it talks only
/// to this server.
pub const PAGE_POLICY: &str = "default-src 'self'; script-src 'self'; style-src 'self'; img-src 'self' data:; \
                               connect-src 'self'; object-src 'none'; base-uri 'none'; form-action 'self'; \
                               frame-ancestors 'none'";

/// The API reference's policy: Swagger UI sets inline styles on the elements it renders and
/// draws its icons from `data:` images, so its styles may be inline; its scripts stay its own
/// files.
pub const DOCS_POLICY: &str = "default-src 'self'; script-src 'self'; style-src 'self' 'unsafe-inline'; \
                               img-src 'self' data:; connect-src 'self'; object-src 'none'; base-uri 'none'; \
                               form-action 'self'; frame-ancestors 'none'";

/// The headers every response carries, the content security policy aside.
pub fn security_headers() -> [(HeaderName, HeaderValue); 3] {
    [
        (header::X_CONTENT_TYPE_OPTIONS, HeaderValue::from_static("nosniff")),
        (header::X_FRAME_OPTIONS, HeaderValue::from_static("DENY")),
        (header::REFERRER_POLICY, HeaderValue::from_static("no-referrer")),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ip_literals_localhost_and_the_bound_name_are_allowed_and_other_names_are_not() {
        let policy = HostPolicy::new("0.0.0.0", &["Scope.Plant.Example".to_string()]);
        for allowed in [
            "127.0.0.1:8080",
            "[::1]:8080",
            "[::1]",
            "10.1.2.3",
            "localhost:8080",
            "app.localhost",
            "scope.plant.example.",
            "SCOPE.plant.example:80",
        ] {
            assert!(policy.allows(allowed), "{allowed}");
        }
        for refused in ["evil.example:8080", "localhost.evil.example", "", "plant.example"] {
            assert!(!policy.allows(refused), "{refused}");
        }
        assert!(HostPolicy::new("127.0.0.1", &["*".to_string()]).allows("evil.example"));
    }

    #[test]
    fn an_origin_passes_when_it_is_the_server_itself_or_a_listed_name() {
        let policy = HostPolicy::new("127.0.0.1", &["front.plant.example".to_string()]);
        assert!(policy.allows_origin("http://127.0.0.1:8080", Some("127.0.0.1:8080")));
        assert!(policy.allows_origin("https://front.plant.example", Some("127.0.0.1:8080")));
        for (origin, host) in [
            ("http://127.0.0.1:3000", Some("127.0.0.1:8080")),
            ("http://localhost:5173", Some("localhost:8080")),
            ("http://127.0.0.1:8080", None),
            ("null", Some("127.0.0.1:8080")),
        ] {
            assert!(!policy.allows_origin(origin, host), "{origin} for {host:?}");
        }
    }

    #[test]
    fn the_bearer_scheme_is_read_in_any_case() {
        for value in ["Bearer t0k", "bearer t0k", "BEARER  t0k "] {
            let mut headers = HeaderMap::new();
            headers.insert(header::AUTHORIZATION, HeaderValue::from_str(value).unwrap());
            assert_eq!(bearer_token(&headers), Some("t0k"), "{value}");
        }
        let mut basic = HeaderMap::new();
        basic.insert(header::AUTHORIZATION, HeaderValue::from_static("Basic t0k"));
        assert_eq!(bearer_token(&basic), None);
    }
}
