//! What another web site could make a browser do to the service: post CSV as `text/plain` or
//! as a bare form, reach it under a rebound host name, write from a foreign origin, frame its
//! pages or run scripts in them. Each refusal has its status and code; the bearer scheme is
//! read in any case.

mod api_support;

use api_support::*;
use axum::body::Body;
use axum::http::{Method, StatusCode};
use serde_json::json;

const DS: &str = "/api/v1/datasets";
const SMALL_CSV: &str = "r1,u1,y1\n1,2,3\n1,2,4\n1,2,5\n";

fn assert_error(reply: &Reply, status: StatusCode, code: &str, field: &str) {
    assert_eq!(reply.status, status, "{}", reply.text());
    let error = &reply.json()["error"];
    assert_eq!((error["code"].as_str(), error["field"].as_str()), (Some(code), Some(field)), "{}", reply.text());
}

#[tokio::test]
async fn csv_sent_as_text_plain_is_refused_with_415_naming_the_content_type() {
    let app = TestApp::new();
    let reply = app.call(Method::POST, DS, Some("text/plain"), SMALL_CSV).await;
    assert_error(&reply, StatusCode::UNSUPPORTED_MEDIA_TYPE, "unsupported_media_type", "content-type");
    let reply = app.call(Method::POST, DS, Some("application/x-www-form-urlencoded"), SMALL_CSV).await;
    assert_error(&reply, StatusCode::UNSUPPORTED_MEDIA_TYPE, "unsupported_media_type", "content-type");
    assert_eq!(app.upload_csv(SMALL_CSV).await.status, StatusCode::CREATED);
}

#[tokio::test]
async fn a_multipart_upload_needs_the_requested_with_header_when_the_server_has_no_token() {
    let app = TestApp::new();
    let (content_type, form) = multipart(&[("file", Some("a.csv"), SMALL_CSV.as_bytes())]);
    let bare = app.call(Method::POST, DS, Some(&content_type), form.clone()).await;
    assert_error(&bare, StatusCode::UNSUPPORTED_MEDIA_TYPE, "unsupported_media_type", "content-type");
    assert!(bare.json()["error"]["message"].as_str().unwrap().contains("X-Requested-With"));
    assert_eq!(app.post_form(DS, &content_type, form).await.status, StatusCode::CREATED);
    assert_eq!(app.get("/api/v1/datasets").await.json()["total"], 1, "the refused form stored nothing");
}

#[tokio::test]
async fn with_a_token_a_multipart_upload_is_taken_on_the_token_alone() {
    let app = TestApp::with(|s| s.token = Some("s3cret".into()));
    let (content_type, form) = multipart(&[("file", Some("a.csv"), SMALL_CSV.as_bytes())]);
    let headers = [("content-type", content_type.as_str()), ("authorization", "Bearer s3cret")];
    let reply = app.call_with(Method::POST, DS, &headers, form).await;
    assert_eq!(reply.status, StatusCode::CREATED, "{}", reply.text());
}

#[tokio::test]
async fn json_bodies_are_taken_only_as_json() {
    let app = TestApp::new();
    let body = json!({"plant": "wood-berry", "n_samples": 100}).to_string();
    for content_type in ["text/plain", "application/x-www-form-urlencoded", "multipart/form-data; boundary=x"] {
        let reply = app.call(Method::POST, "/api/v1/simulations", Some(content_type), body.clone()).await;
        assert_error(&reply, StatusCode::UNSUPPORTED_MEDIA_TYPE, "unsupported_media_type", "content-type");
    }
    let reply = app.call(Method::POST, "/api/v1/simulations", Some("application/json; charset=utf-8"), body).await;
    assert_eq!(reply.status, StatusCode::ACCEPTED, "{}", reply.text());
}

#[tokio::test]
async fn a_host_name_the_server_was_not_given_gets_421_and_its_own_names_pass() {
    let app = TestApp::with(|s| s.allowed_hosts = vec!["scope.plant.example".into()]);
    for host in ["rebound.attacker.example", "rebound.attacker.example:8080", "localhost.attacker.example"] {
        let reply = app.call_with(Method::GET, "/healthz", &[("host", host)], Body::empty()).await;
        assert_error(&reply, StatusCode::MISDIRECTED_REQUEST, "host_not_allowed", "host");
    }
    let reply = app.call_with(Method::GET, "/", &[("host", "rebound.attacker.example")], Body::empty()).await;
    assert_error(&reply, StatusCode::MISDIRECTED_REQUEST, "host_not_allowed", "host");
    for host in ["localhost:8080", "127.0.0.1:8080", "[::1]:8080", "192.168.10.4", "scope.plant.example"] {
        let reply = app.call_with(Method::GET, "/healthz", &[("host", host)], Body::empty()).await;
        assert_eq!(reply.status, StatusCode::OK, "{host}: {}", reply.text());
    }
}

#[tokio::test]
async fn a_write_from_a_foreign_origin_gets_403_and_one_from_the_server_itself_passes() {
    let app = TestApp::new();
    // Another port of the same machine is another site.
    for origin in
        ["https://attacker.example", "null", "http://localhost.attacker.example:8080", "http://127.0.0.1:3000"]
    {
        let headers = [("content-type", "text/csv"), ("origin", origin), ("host", "127.0.0.1:8080")];
        let reply = app.call_with(Method::POST, DS, &headers, SMALL_CSV).await;
        assert_error(&reply, StatusCode::FORBIDDEN, "origin_not_allowed", "origin");
    }
    assert_eq!(app.get("/api/v1/datasets").await.json()["total"], 0, "no refused write stored anything");
    let headers = [("content-type", "text/csv"), ("origin", "http://127.0.0.1:8080"), ("host", "127.0.0.1:8080")];
    assert_eq!(app.call_with(Method::POST, DS, &headers, SMALL_CSV).await.status, StatusCode::CREATED);
}

#[tokio::test]
async fn every_page_and_answer_carries_the_security_headers() {
    let app = TestApp::new();
    for path in
        ["/", "/index.html", "/js/main.js", "/docs/", "/openapi.json", "/healthz", "/api/v1/datasets", "/nowhere"]
    {
        let reply = app.get(path).await;
        let header = |name: &str| reply.headers.get(name).and_then(|v| v.to_str().ok()).unwrap_or_default().to_string();
        assert_eq!(header("x-content-type-options"), "nosniff", "{path}");
        assert_eq!(header("x-frame-options"), "DENY", "{path}");
        assert_eq!(header("referrer-policy"), "no-referrer", "{path}");
        let policy = header("content-security-policy");
        assert!(policy.contains("frame-ancestors 'none'") && policy.contains("script-src 'self'"), "{path}: {policy}");
        assert!(!policy.contains("unsafe-eval"), "{path}: {policy}");
        // Only Swagger UI, which styles its elements inline, may have inline styles; its router
        // serves the document it shows as well.
        let reference = path.starts_with("/docs") || path == "/openapi.json";
        assert_eq!(policy.contains("'unsafe-inline'"), reference, "{path}: {policy}");
    }
}

/// The dashboard must work under its policy: no inline script, style or event handler in its
/// page, and no script that writes a `style` attribute (setting `element.style` is allowed).
#[test]
fn the_dashboard_needs_nothing_its_content_security_policy_forbids() {
    let dir = std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/static"));
    let page = std::fs::read_to_string(dir.join("index.html")).unwrap().to_ascii_lowercase();
    for tag in page.split("<script").skip(1) {
        let opening = &tag[..tag.find('>').unwrap()];
        let content = &tag[tag.find('>').unwrap() + 1..tag.find("</script>").unwrap()];
        assert!(opening.contains("src=") && content.trim().is_empty(), "an inline script: <script{opening}>");
    }
    assert!(!page.contains("<style"), "an inline style sheet");
    assert!(!page.contains(" style="), "an inline style attribute");
    assert_eq!(page.split_whitespace().find(|word| is_event_handler(word)), None, "an inline event handler");
    let modules: Vec<_> = std::fs::read_dir(dir.join("js")).unwrap().map(|entry| entry.unwrap().path()).collect();
    assert!(modules.iter().any(|path| path.ends_with("main.js")), "no js/main.js among {modules:?}");
    for path in modules {
        let script = std::fs::read_to_string(&path).unwrap();
        for forbidden in ["setAttribute('style'", "setAttribute(\"style\"", "innerHTML", "eval(", "new Function"] {
            assert!(!script.contains(forbidden), "{} uses {forbidden}", path.display());
        }
    }
}

/// `onclick="…"` and the like.
fn is_event_handler(word: &str) -> bool {
    word.strip_prefix("on")
        .and_then(|rest| rest.split_once('='))
        .is_some_and(|(event, _)| !event.is_empty() && event.chars().all(|c| c.is_ascii_lowercase()))
}

#[tokio::test]
async fn the_bearer_scheme_is_accepted_in_lower_case_and_a_wrong_token_is_not() {
    let app = TestApp::with(|s| s.token = Some("s3cret".into()));
    for (authorization, status) in [
        ("bearer s3cret", StatusCode::CREATED),
        ("BEARER s3cret", StatusCode::CREATED),
        ("Bearer s3cret", StatusCode::CREATED),
        ("bearer wrong", StatusCode::UNAUTHORIZED),
        ("Basic s3cret", StatusCode::UNAUTHORIZED),
    ] {
        let headers = [("content-type", "text/csv"), ("authorization", authorization)];
        let reply = app.call_with(Method::POST, DS, &headers, SMALL_CSV).await;
        assert_eq!(reply.status, status, "{authorization}: {}", reply.text());
        if status == StatusCode::UNAUTHORIZED {
            assert_eq!(reply.json()["error"]["code"], "unauthorized");
        }
    }
}
