//! The accept loop: every connection is served by hyper with a deadline for its request head
//! (which also ends a keep-alive connection left idle), a deadline between the chunks of a
//! request body, and a cap on how many connections are open at once. Beyond the cap a
//! connection gets one 503 `too_many_connections` and is closed; beyond a second, equal cap of
//! such refusals in flight, it is closed unanswered, so that a flood cannot run the process
//! out of file descriptors.
//!
//! Every connection's input passes through [`head`]'s guard, which refuses a request head past
//! the head limit (or hyper's own limits) in the API's error JSON, where hyper would answer a
//! bare 414 or 431.

pub mod head;

use super::error::ApiError;
use axum::Router;
use axum::body::Body;
use axum::extract::Request;
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use head::{GuardedStream, answer};
use hyper::body::Incoming;
use hyper::server::conn::http1;
use hyper_util::rt::{TokioIo, TokioTimer};
use hyper_util::server::graceful::GracefulShutdown;
use std::convert::Infallible;
use std::future::Future;
use std::sync::Arc;
use std::time::Duration;
use tokio::net::TcpListener;
use tokio::sync::Semaphore;
use tower::ServiceExt;
use tower_http::timeout::TimeoutBody;

/// How long a client may take, and how many connections it may hold.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ConnectionLimits {
    /// From the connection's opening, or the end of its last response, to the end of the next
    /// request head.
    pub header_timeout: Duration,
    /// Longest pause between two chunks of a request body.
    pub body_timeout: Duration,
    /// Connections open at once.
    pub max_connections: usize,
    /// Longest request head (request line and header fields); hyper's read buffer is sized
    /// from it, so it also bounds what each connection holds of a head.
    pub max_head_bytes: usize,
}

/// How long a refused connection is given to send its request head.
const REFUSAL_HEADER_TIMEOUT: Duration = Duration::from_secs(2);

/// Serves `router` on `listener` until `stop` completes, then waits for the open connections to
/// finish their requests (idle ones are closed at once).
pub async fn serve_connections(
    mut listener: TcpListener,
    router: Router,
    limits: ConnectionLimits,
    stop: impl Future<Output = ()>,
) {
    let slots = Arc::new(Semaphore::new(limits.max_connections));
    let refusals = Arc::new(Semaphore::new(limits.max_connections));
    let graceful = GracefulShutdown::new();
    // The most a connection buffers of what it reads (hyper's default is 400 KiB). Bodies
    // stream through it in pieces, so this bounds the memory held connections take, not what
    // an upload may weigh.
    let buffer = head::hyper_buffer_bytes(limits.max_head_bytes);
    let mut served = http1::Builder::new();
    served.timer(TokioTimer::new()).header_read_timeout(limits.header_timeout).max_buf_size(buffer);
    let mut refused = http1::Builder::new();
    refused.timer(TokioTimer::new()).header_read_timeout(REFUSAL_HEADER_TIMEOUT).max_buf_size(buffer).keep_alive(false);
    tokio::pin!(stop);
    loop {
        let stream = tokio::select! {
            // Accept errors (a full descriptor table among them) are retried inside.
            (stream, _) = axum::serve::Listener::accept(&mut listener) => stream,
            () = &mut stop => break,
        };
        let (guarded, close_afterward, oversized) = GuardedStream::new(stream, limits.max_head_bytes);
        let io = TokioIo::new(guarded);
        // An oversized head's answer may take up to the header deadline to be read.
        let linger = limits.header_timeout;
        if let Ok(slot) = Arc::clone(&slots).try_acquire_owned() {
            let router = router.clone();
            let body_timeout = limits.body_timeout;
            let service = hyper::service::service_fn(move |request: Request<Incoming>| {
                let request = request.map(|body| Body::new(TimeoutBody::new(body_timeout, body)));
                let answered = router.clone().oneshot(request);
                let close_afterward = close_afterward.clone();
                async move {
                    let mut response = answered.await?;
                    if close_afterward.is_set() {
                        response.headers_mut().insert(header::CONNECTION, HeaderValue::from_static("close"));
                    }
                    Ok::<_, Infallible>(response)
                }
            });
            let connection = graceful.watch(served.serve_connection(io, service));
            tokio::spawn(async move {
                // A client that goes away or is too slow ends its connection; nothing to report.
                let _ = connection.await;
                if let Ok(head) = oversized.await {
                    answer(head, linger).await;
                }
                drop(slot);
            });
        } else if let Ok(refusal) = Arc::clone(&refusals).try_acquire_owned() {
            let max = limits.max_connections;
            let service =
                hyper::service::service_fn(move |_: Request<Incoming>| std::future::ready(too_many_connections(max)));
            let connection = refused.serve_connection(io, service);
            tokio::spawn(async move {
                let _ = connection.await;
                if let Ok(head) = oversized.await {
                    answer(head, REFUSAL_HEADER_TIMEOUT).await;
                }
                drop(refusal);
            });
        }
    }
    drop(listener);
    graceful.shutdown().await;
}

fn too_many_connections(max: usize) -> Result<Response, Infallible> {
    let error = ApiError {
        retry_after_secs: Some(1),
        ..ApiError::new(
            StatusCode::SERVICE_UNAVAILABLE,
            "too_many_connections",
            format!("the server holds its limit of {max} open connections (MPMSCOPE_MAX_CONNECTIONS); retry shortly"),
        )
    };
    Ok(error.into_response())
}
