//! HTTP: axum routes, wire types, errors and the OpenAPI document.
//!
//! [`app`] builds the whole router from an [`ApiState`] (tested in-process with `oneshot`);
//! [`Server::bind`] opens the store, binds the socket and [`Server::run_until`] serves until a
//! signal, then lets the job runner finish or fail its work. [`serve`] is both for the binary.
//!
//! Routes live under `/api/v1`; `/healthz`, `/openapi.json`, the API reference at `/docs` and
//! the dashboard (static files) at `/` sit beside them. Every failure, including those axum
//! produces itself (unknown route, wrong method), answers
//! `{"error":{"code","message","field"}}`.
//!
//! Two rooms guard the edge: [`guard`] decides which requests a browser may have been made to
//! send (host and origin allow-list, the token, the security headers every answer carries), and
//! [`connections`] serves each connection with hyper under deadlines and a cap, so that slow or
//! idle clients cannot exhaust the process.

pub mod connections;
mod dashboard;
pub mod error;
pub mod guard;
pub use crate::document::report;
pub mod routes;
pub mod wire;

pub use error::ApiError;
pub use routes::ApiState;

use crate::app::{App, AppError, AppSettings, Engine, Numerics, StoragePolicy};
use axum::Router;
use axum::extract::DefaultBodyLimit;
use axum::http::{HeaderValue, StatusCode, header};
use axum::middleware;
use axum::response::{IntoResponse, Response};
use connections::{ConnectionLimits, serve_connections};
use guard::{DOCS_POLICY, HostPolicy, PAGE_POLICY, check_host_and_origin, require_token, security_headers};
use std::future::Future;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;
use tower_http::set_header::SetResponseHeaderLayer;
use tower_http::timeout::TimeoutLayer;
use tower_http::trace::{DefaultOnFailure, TraceLayer};
use utoipa::OpenApi;
use utoipa::openapi::security::{Http, HttpAuthScheme, SecurityScheme};
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;
use utoipa_swagger_ui::SwaggerUi;

/// Everything `mpmscope serve` can be told.
#[derive(Debug, Clone, PartialEq)]
pub struct ServeSettings {
    /// The address to listen on (`--host`, `MPMSCOPE_HOST`).
    pub host: String,
    /// The port to listen on; 0 takes any free port.
    pub port: u16,
    /// Where the store keeps its database (`--data`, `MPMSCOPE_DATA`).
    pub data_dir: PathBuf,
    /// Worker threads running jobs (default: the number of cores).
    pub workers: usize,
    /// Jobs that may wait for a worker; beyond, submissions get 503.
    pub queue_capacity: usize,
    /// Largest request body (a 10^6-row CSV of a 2×2 loop is about 150 MB).
    pub max_body_bytes: usize,
    /// Most samples in a dataset or a simulation.
    pub max_samples: usize,
    /// Most inputs and most outputs of a dataset or model.
    pub max_channels: usize,
    /// Highest ARX/FIR order an analysis may search.
    pub max_order: usize,
    /// Longest MPC prediction horizon a simulation may ask for.
    pub max_horizon: usize,
    /// Most memory one simulation may need, estimated before it is queued.
    pub max_job_bytes: usize,
    /// When set, every write needs `Authorization: Bearer <token>`.
    pub token: Option<String>,
    /// How long a shutdown waits for running jobs.
    pub shutdown_grace: Duration,
    /// Host names the server answers to besides `localhost`, `host` and IP literals, and whose
    /// pages may call it (`*`: any).
    pub allowed_hosts: Vec<String>,
    /// Deadline for a request head, counted from the connection's opening or the end of the
    /// previous response (so it also closes idle keep-alive connections).
    pub header_timeout: Duration,
    /// Longest pause between two chunks of a request body.
    pub body_timeout: Duration,
    /// Deadline for a whole request, body and answer; beyond it, 408.
    pub request_timeout: Duration,
    /// Connections open at once; beyond, 503 `too_many_connections`.
    pub max_connections: usize,
    /// Longest request head, request line and header fields together; beyond, 431
    /// `headers_too_large` (414 `uri_too_long` while still in the request line). Each open
    /// connection may hold this much of a head.
    pub max_head_bytes: usize,
    /// Attempts, size limit and retention of the store.
    pub storage: StoragePolicy,
}

impl Default for ServeSettings {
    fn default() -> Self {
        let app = AppSettings::default();
        Self {
            host: "127.0.0.1".into(),
            port: 8080,
            data_dir: app.data_dir,
            workers: app.workers,
            queue_capacity: app.queue_capacity,
            max_body_bytes: 256 * 1024 * 1024,
            max_samples: app.max_samples,
            max_channels: app.max_channels,
            max_order: app.max_order,
            max_horizon: app.max_horizon,
            max_job_bytes: app.max_job_bytes,
            token: None,
            shutdown_grace: app.shutdown_grace,
            allowed_hosts: Vec::new(),
            header_timeout: Duration::from_secs(10),
            body_timeout: Duration::from_secs(10),
            request_timeout: Duration::from_secs(60),
            max_connections: 512,
            max_head_bytes: connections::head::DEFAULT_MAX_HEAD_BYTES,
            storage: app.storage,
        }
    }
}

impl ServeSettings {
    /// The deadlines and the cap the connections are served under.
    pub fn connection_limits(&self) -> ConnectionLimits {
        ConnectionLimits {
            header_timeout: self.header_timeout,
            body_timeout: self.body_timeout,
            max_connections: self.max_connections,
            max_head_bytes: self.max_head_bytes,
        }
    }

    /// The part of the settings the application itself takes.
    pub fn app_settings(&self) -> AppSettings {
        AppSettings {
            data_dir: self.data_dir.clone(),
            workers: self.workers,
            queue_capacity: self.queue_capacity,
            max_samples: self.max_samples,
            max_channels: self.max_channels,
            max_order: self.max_order,
            max_horizon: self.max_horizon,
            max_job_bytes: self.max_job_bytes,
            shutdown_grace: self.shutdown_grace,
            storage: self.storage.clone(),
        }
    }
}

#[derive(OpenApi)]
#[openapi(
    info(
        title = "mpmscope",
        description = "Finds where the model inside a model predictive controller is wrong, says why, repairs it \
                       and measures the gain.\n\nEvery failure answers `{\"error\":{\"code\",\"message\",\"field\"}}` \
                       with a stable snake_case `code`. When the server has a token, every write (POST, DELETE) \
                       needs `Authorization: Bearer <token>`; reads stay open. Simulations and analyses are jobs: \
                       POST answers 202 with the job's `Location`, whose `status` goes `queued`, `running`, \
                       `succeeded` or `failed`; a full queue answers 503 with `Retry-After`. A request head (request \
                       line and header fields) longer than the server's limit (64 KiB unless set) or with more \
                       than 100 fields gets 431 `headers_too_large`, or 414 `uri_too_long` while still in the \
                       request line, in the same JSON, and its connection is closed.",
        license(name = "MIT"),
    ),
    modifiers(&BearerAuth),
    tags(
        (name = "datasets", description = "Closed-loop data: upload CSV, download CSV or JSON."),
        (name = "jobs", description = "Simulations and analyses, run in the background."),
        (name = "plants", description = "Presets and user-defined plants (models)."),
        (name = "operations", description = "Health and storage."),
    )
)]
struct ApiDoc;

struct BearerAuth;

impl utoipa::Modify for BearerAuth {
    fn modify(&self, openapi: &mut utoipa::openapi::OpenApi) {
        let components = openapi.components.get_or_insert_with(Default::default);
        components.add_security_scheme("bearer", SecurityScheme::Http(Http::new(HttpAuthScheme::Bearer)));
    }
}

fn api_router() -> OpenApiRouter<ApiState> {
    use routes::*;
    let v1 = OpenApiRouter::new()
        .routes(routes!(list_presets))
        .routes(routes!(list_plants, create_plant))
        .routes(routes!(get_plant, delete_plant))
        .routes(routes!(set_plant_upload))
        .routes(routes!(list_datasets, upload_dataset))
        .routes(routes!(get_dataset, delete_dataset))
        .routes(routes!(get_dataset_csv))
        .routes(routes!(get_dataset_json))
        .routes(routes!(get_dataset_preview))
        .routes(routes!(get_dataset_plot))
        .routes(routes!(check_preparation))
        .routes(routes!(pin_dataset, unpin_dataset))
        .routes(routes!(list_simulations, create_simulation))
        .routes(routes!(get_simulation, delete_simulation))
        .routes(routes!(retry_simulation))
        .routes(routes!(list_analyses, create_analysis))
        .routes(routes!(get_analysis, delete_analysis))
        .routes(routes!(retry_analysis))
        .routes(routes!(get_storage));
    OpenApiRouter::with_openapi(ApiDoc::openapi()).routes(routes!(health)).nest("/api/v1", v1)
}

/// The OpenAPI document, generated from the handlers and wire types.
pub fn openapi() -> utoipa::openapi::OpenApi {
    with_refusals(api_router().into_openapi())
}

/// Documents the refusals that every operation may answer besides its own: the guards in front
/// of every route (token, host and origin, content type and encoding, body size, URI length,
/// head size, deadlines) answer any 4xx in the error JSON, so the document says so once for all.
fn with_refusals(mut openapi: utoipa::openapi::OpenApi) -> utoipa::openapi::OpenApi {
    use utoipa::openapi::{ContentBuilder, Ref, ResponseBuilder};
    let refusal = ResponseBuilder::new()
        .description("Refused: the error JSON says why and names the field at fault.")
        .content("application/json", ContentBuilder::new().schema(Some(Ref::from_schema_name("ErrorBody"))).build())
        .build();
    for item in openapi.paths.paths.values_mut() {
        let operations = [&mut item.get, &mut item.put, &mut item.post, &mut item.delete, &mut item.patch];
        for operation in operations.into_iter().flatten() {
            operation.responses.responses.entry("4XX".into()).or_insert_with(|| refusal.clone().into());
        }
    }
    openapi
}

/// The whole HTTP surface for `state`, with `settings`' body limit, request deadline and allowed
/// hosts; the dashboard's files come from the binary itself. Every response carries the
/// security headers; the API reference has a content security policy of its own.
pub fn app(state: ApiState, settings: &ServeSettings) -> Router {
    let (router, openapi) = api_router().split_for_parts();
    let openapi = with_refusals(openapi);
    let hosts = Arc::new(HostPolicy::new(&settings.host, &settings.allowed_hosts));
    let docs = Router::from(SwaggerUi::new("/docs").url("/openapi.json", openapi)).layer(
        SetResponseHeaderLayer::overriding(header::CONTENT_SECURITY_POLICY, HeaderValue::from_static(DOCS_POLICY)),
    );
    let mut app = router
        .route_layer(middleware::from_fn_with_state(state.clone(), require_token))
        .merge(docs)
        .fallback(dashboard::serve)
        .layer(TimeoutLayer::with_status_code(StatusCode::REQUEST_TIMEOUT, settings.request_timeout))
        .layer(middleware::map_response(json_errors))
        .layer(middleware::from_fn_with_state(hosts, check_host_and_origin))
        .layer(middleware::from_fn(check_uri))
        .layer(SetResponseHeaderLayer::if_not_present(
            header::CONTENT_SECURITY_POLICY,
            HeaderValue::from_static(PAGE_POLICY),
        ));
    for (name, value) in security_headers() {
        app = app.layer(SetResponseHeaderLayer::overriding(name, value));
    }
    // A 5xx is a warning here: a 503 is the queue or the connection cap doing its work, and a
    // 500 is logged as an error, with its cause, where it is answered.
    let trace = TraceLayer::new_for_http().on_failure(DefaultOnFailure::new().level(tracing::Level::WARN));
    app.layer(DefaultBodyLimit::max(settings.max_body_bytes)).layer(trace).with_state(state)
}

/// Longest path and query taken. A request line too long for the head limit is refused before
/// it reaches the router, by [`connections::head`], in the same error JSON.
pub const MAX_URI_BYTES: usize = 8 * 1024;

/// Refuses a path and query past [`MAX_URI_BYTES`] (414), and a path whose percent-escapes do
/// not decode to UTF-8 (400 `invalid_path`), which no id or name can be.
async fn check_uri(request: axum::extract::Request, next: middleware::Next) -> Response {
    let length = request.uri().path_and_query().map_or(0, |pq| pq.as_str().len());
    if length > MAX_URI_BYTES {
        let message = format!("the path and query have {length} bytes; at most {MAX_URI_BYTES} are taken");
        return ApiError::new(StatusCode::URI_TOO_LONG, "uri_too_long", message).into_response();
    }
    if std::str::from_utf8(&percent_decoded(request.uri().path())).is_err() {
        let message = "the path's percent-escapes do not decode to UTF-8 text";
        return ApiError::new(StatusCode::BAD_REQUEST, "invalid_path", message).with_field("path").into_response();
    }
    next.run(request).await
}

/// The bytes `%XX` escapes stand for; a `%` without two hex digits stays as it is.
fn percent_decoded(path: &str) -> Vec<u8> {
    let bytes = path.as_bytes();
    let mut decoded = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        let hex = bytes
            .get(i + 1..i + 3)
            .filter(|h| h.iter().all(u8::is_ascii_hexdigit))
            .and_then(|h| u8::from_str_radix(std::str::from_utf8(h).ok()?, 16).ok());
        match (bytes[i], hex) {
            (b'%', Some(byte)) => {
                decoded.push(byte);
                i += 3;
            }
            (byte, _) => {
                decoded.push(byte);
                i += 1;
            }
        }
    }
    decoded
}

/// Turns the bare error responses that axum and tower-http produce themselves (unknown route,
/// wrong method, a missing static file) into the API's error JSON.
async fn json_errors(response: Response) -> Response {
    let status = response.status();
    let is_json = response
        .headers()
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.starts_with("application/json"));
    if !(status.is_client_error() || status.is_server_error()) || is_json {
        return response;
    }
    let mut replaced = ApiError::from_status(status).into_response();
    for name in [header::ALLOW, header::RETRY_AFTER] {
        if let Some(value) = response.headers().get(&name) {
            replaced.headers_mut().insert(name, value.clone());
        }
    }
    replaced
}

/// Failure to start or run the server.
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    /// The store or the job workers could not start.
    #[error("cannot open the application: {0}")]
    App(AppError),
    /// The socket could not be bound.
    #[error("cannot listen on {address}: {source}")]
    Bind {
        /// The `host:port` asked for.
        address: String,
        /// Why binding failed.
        source: std::io::Error,
    },
    /// Serving failed after the start.
    #[error("the server stopped: {0}")]
    Io(#[from] std::io::Error),
}

/// A bound, not yet serving, server.
pub struct Server {
    listener: tokio::net::TcpListener,
    router: Router,
    app: App,
    limits: ConnectionLimits,
}

impl Server {
    /// Opens the store with the real numerics and binds `host:port` (port 0: any free port).
    pub async fn bind(settings: ServeSettings) -> Result<Self, ServeError> {
        Self::bind_with_engine(settings, Arc::new(Numerics)).await
    }

    /// As [`Server::bind`], with the numerical work done by `engine` (tests give a fake one).
    pub async fn bind_with_engine(settings: ServeSettings, engine: Arc<dyn Engine>) -> Result<Self, ServeError> {
        let app_settings = settings.app_settings();
        let app = tokio::task::spawn_blocking(move || App::open(app_settings, engine))
            .await
            .map_err(|e| ServeError::App(AppError::Internal(e.to_string())))?
            .map_err(ServeError::App)?;
        let address = format!("{}:{}", settings.host, settings.port);
        let listener = tokio::net::TcpListener::bind(&address)
            .await
            .map_err(|source| ServeError::Bind { address: address.clone(), source })?;
        let token = settings.token.as_deref().filter(|t| !t.is_empty()).map(Arc::from);
        let router = self::app(ApiState { app: app.clone(), token }, &settings);
        Ok(Self { listener, router, app, limits: settings.connection_limits() })
    }

    /// The address bound, with the port chosen when 0 was asked for.
    pub fn local_addr(&self) -> std::io::Result<SocketAddr> {
        self.listener.local_addr()
    }

    /// Serves until `stop` completes, lets in-flight requests finish, then shuts the job
    /// runner down (running jobs finish within the grace period or are queued for the next
    /// start).
    pub async fn run_until(self, stop: impl Future<Output = ()> + Send + 'static) -> Result<(), ServeError> {
        let Server { listener, router, app, limits } = self;
        if let Ok(address) = listener.local_addr() {
            tracing::info!(%address, "listening");
        }
        serve_connections(listener, router, limits, stop).await;
        tracing::info!("stopped taking requests; finishing jobs");
        let shutdown = tokio::task::spawn_blocking(move || app.shutdown()).await;
        shutdown.map_err(|e| ServeError::Io(std::io::Error::other(e)))?;
        Ok(())
    }
}

/// Runs the service until SIGINT or SIGTERM.
pub async fn serve(settings: ServeSettings) -> Result<(), ServeError> {
    Server::bind(settings).await?.run_until(shutdown_signal()).await
}

/// Completes on Ctrl-C (SIGINT) or, on Unix, SIGTERM (what `docker stop` sends).
pub async fn shutdown_signal() {
    let interrupt = async {
        if tokio::signal::ctrl_c().await.is_err() {
            std::future::pending::<()>().await;
        }
    };
    #[cfg(unix)]
    let terminate = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut signal) => {
                signal.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let terminate = std::future::pending::<()>();
    tokio::select! {
        () = interrupt => tracing::info!("SIGINT received"),
        () = terminate => tracing::info!("SIGTERM received"),
    }
}
