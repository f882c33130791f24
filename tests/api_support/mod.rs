//! Shared helpers of the API test binaries: an in-process app on a temporary data directory,
//! requests through `oneshot`, and a test engine.
#![allow(dead_code)] // each test binary uses its own subset

pub mod socket;

use axum::Router;
use axum::body::{Body, Bytes};
use axum::http::{HeaderMap, Method, Request, StatusCode};
use http_body_util::BodyExt;
use mpmscope::api::wire::ModelDto;
use mpmscope::api::{ApiState, ServeSettings};
use mpmscope::app::{AnalysisOptions, App, Engine, JobFailure, Numerics, Progress, SimulationOutput};
use mpmscope::data::Dataset;
use mpmscope::plant::TfMatrix;
use mpmscope::sim::ClosedLoopSpec;
use serde_json::{Value, json};
use std::sync::Arc;
use std::time::Duration;
use tower::ServiceExt;

pub const FIXTURE_CSV: &str = include_str!("../fixtures/baseline_no_mismatch.csv");
/// The paper's case: the model overestimates the G11 gain by 30 %.
pub const G11_GAIN_CSV: &str = include_str!("../fixtures/paper_case_g11_gain.csv");

/// An input name that makes [`TestEngine`] panic inside the analysis job.
pub const PANIC_INPUT: &str = "panic";
/// An input name that makes [`TestEngine`] hold the analysis until [`release_held`].
pub const HOLD_INPUT: &str = "hold";

static HELD: std::sync::Mutex<bool> = std::sync::Mutex::new(false);
static RELEASE: std::sync::Condvar = std::sync::Condvar::new();

/// Lets every held analysis (and every later one) finish.
pub fn release_held() {
    *HELD.lock().unwrap() = true;
    RELEASE.notify_all();
}

fn wait_for_release() {
    let mut released = HELD.lock().unwrap();
    while !*released {
        released = RELEASE.wait(released).unwrap();
    }
}

/// Simulates with the real numerics; analyses with a small stand-in whose report has the
/// contract's shape (the analysis itself is the numerics team's), so that the service's
/// plumbing can be tested on its own. Panics on a model whose first input is `PANIC_INPUT`.
pub struct TestEngine;

impl Engine for TestEngine {
    fn simulate(&self, spec: &ClosedLoopSpec, progress: &Progress) -> Result<SimulationOutput, JobFailure> {
        Numerics.simulate(spec, progress)
    }

    fn analyze(
        &self,
        dataset: Dataset,
        model: &TfMatrix,
        _options: &AnalysisOptions,
        _origin: Option<&ClosedLoopSpec>,
        progress: &Progress,
    ) -> Result<Box<serde_json::value::RawValue>, JobFailure> {
        if model.inputs().first().map(String::as_str) == Some(PANIC_INPUT) {
            panic!("the test engine panics on request");
        }
        if model.inputs().first().map(String::as_str) == Some(HOLD_INPUT) {
            wait_for_release();
        }
        progress.set(0.5);
        let outputs: Vec<Value> = (0..dataset.n_outputs())
            .map(|i| {
                let y = dataset.y.channel(i);
                let mean = y.iter().sum::<f64>() / y.len() as f64;
                let variance = y.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / y.len() as f64;
                json!({"output": i + 1, "residual_variance_before": variance, "residual_variance_after": variance,
                       "reduction_pct": 0.0})
            })
            .collect();
        let report = json!({
            "flagged": [],
            "findings": [],
            "extended_model": ModelDto::from(model),
            "improvement": {"outputs": outputs},
            "n_samples": dataset.n_samples(),
        });
        Ok(serde_json::value::to_raw_value(&report).expect("a JSON value is JSON"))
    }
}

/// The header a multipart upload needs when the server has no token.
pub const FORM_HEADER: (&str, &str) = ("x-requested-with", "mpmscope-test");

pub struct TestApp {
    pub dir: tempfile::TempDir,
    pub router: Router,
    pub app: App,
}

pub fn settings_for(dir: &std::path::Path) -> ServeSettings {
    ServeSettings { data_dir: dir.to_path_buf(), workers: 2, port: 0, ..ServeSettings::default() }
}

impl TestApp {
    pub fn new() -> Self {
        Self::with(|_| {})
    }

    pub fn with(adjust: impl FnOnce(&mut ServeSettings)) -> Self {
        Self::with_engine(Arc::new(TestEngine), adjust)
    }

    pub fn with_engine(engine: Arc<dyn Engine>, adjust: impl FnOnce(&mut ServeSettings)) -> Self {
        let dir = tempfile::tempdir().expect("a temporary directory can be created");
        let mut settings = settings_for(dir.path());
        adjust(&mut settings);
        let app = App::open(settings.app_settings(), engine).expect("the store opens");
        let token = settings.token.as_deref().map(Arc::from);
        let router = mpmscope::api::app(ApiState { app: app.clone(), token }, &settings);
        Self { dir, router, app }
    }

    pub async fn send(&self, request: Request<Body>) -> (StatusCode, HeaderMap, Bytes) {
        let response = self.router.clone().oneshot(request).await.expect("the router is infallible");
        let (parts, body) = response.into_parts();
        let bytes = body.collect().await.expect("the body streams").to_bytes();
        (parts.status, parts.headers, bytes)
    }

    pub async fn call(&self, method: Method, uri: &str, content_type: Option<&str>, body: impl Into<Body>) -> Reply {
        let headers: Vec<(&str, &str)> = content_type.map(|c| ("content-type", c)).into_iter().collect();
        self.call_with(method, uri, &headers, body).await
    }

    pub async fn call_with(&self, method: Method, uri: &str, headers: &[(&str, &str)], body: impl Into<Body>) -> Reply {
        let mut builder = Request::builder().method(method).uri(uri);
        for (name, value) in headers {
            builder = builder.header(*name, *value);
        }
        let (status, headers, body) = self.send(builder.body(body.into()).expect("a valid request")).await;
        Reply { status, headers, body }
    }

    /// Posts a multipart form as the dashboard does, with the header that only a script of
    /// this origin can add.
    pub async fn post_form(&self, uri: &str, content_type: &str, body: impl Into<Body>) -> Reply {
        self.call_with(Method::POST, uri, &[("content-type", content_type), FORM_HEADER], body).await
    }

    pub async fn get(&self, uri: &str) -> Reply {
        self.call(Method::GET, uri, None, Body::empty()).await
    }

    pub async fn post_json(&self, uri: &str, body: &Value) -> Reply {
        self.call(Method::POST, uri, Some("application/json"), body.to_string()).await
    }

    pub async fn upload_csv(&self, csv: &str) -> Reply {
        self.call(Method::POST, "/api/v1/datasets", Some("text/csv"), csv.to_string()).await
    }

    /// Polls a job until it is finished.
    pub async fn finished(&self, location: &str) -> Value {
        for _ in 0..6000 {
            let reply = self.get(location).await;
            assert_eq!(reply.status, StatusCode::OK, "{}", reply.text());
            let job = reply.json();
            if job["status"] == "succeeded" || job["status"] == "failed" {
                return job;
            }
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
        panic!("job {location} did not finish within a minute");
    }
}

pub struct Reply {
    pub status: StatusCode,
    pub headers: HeaderMap,
    pub body: Bytes,
}

impl Reply {
    pub fn json(&self) -> Value {
        serde_json::from_slice(&self.body).unwrap_or_else(|e| panic!("not JSON ({e}): {}", self.text()))
    }

    pub fn text(&self) -> String {
        String::from_utf8_lossy(&self.body).into_owned()
    }

    pub fn location(&self) -> String {
        self.headers.get("location").expect("a Location header").to_str().expect("ASCII").to_string()
    }
}

/// A multipart body with the given `(name, filename, content)` parts.
pub fn multipart(parts: &[(&str, Option<&str>, &[u8])]) -> (String, Vec<u8>) {
    let boundary = "mpmscope-test-boundary";
    let mut body = Vec::new();
    for (name, filename, content) in parts {
        body.extend_from_slice(format!("--{boundary}\r\n").as_bytes());
        let disposition = match filename {
            Some(f) => format!("Content-Disposition: form-data; name=\"{name}\"; filename=\"{f}\"\r\n\r\n"),
            None => format!("Content-Disposition: form-data; name=\"{name}\"\r\n\r\n"),
        };
        body.extend_from_slice(disposition.as_bytes());
        body.extend_from_slice(content);
        body.extend_from_slice(b"\r\n");
    }
    body.extend_from_slice(format!("--{boundary}--\r\n").as_bytes());
    (format!("multipart/form-data; boundary={boundary}"), body)
}
