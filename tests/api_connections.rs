//! Slow and idle clients over a real socket: a request head sent a byte a second, a keep-alive
//! connection left idle, a body that pauses or trickles, and hundreds of held connections.
//! Each is cut off at its deadline, or answered 503 beyond the connection cap, while
//! `/healthz` keeps answering.

mod api_support;

use api_support::socket::*;
use reqwest::StatusCode;
use std::time::{Duration, Instant};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;

/// Reads until the server closes the connection (or resets it); what it sent, if anything.
async fn read_until_closed(stream: &mut TcpStream) -> String {
    let mut received = Vec::new();
    let mut buffer = [0u8; 4096];
    loop {
        match stream.read(&mut buffer).await {
            Ok(0) | Err(_) => return String::from_utf8_lossy(&received).into_owned(),
            Ok(n) => received.extend_from_slice(&buffer[..n]),
        }
    }
}

async fn health_status(server: &Running) -> StatusCode {
    // A client of its own, so that no pooled connection is reused.
    let client = reqwest::Client::builder().timeout(Duration::from_secs(5)).build().unwrap();
    client.get(server.url("/healthz")).send().await.map(|r| r.status()).unwrap_or(StatusCode::REQUEST_TIMEOUT)
}

fn assert_cut_off_near(elapsed: Duration, deadline: Duration) {
    assert!(elapsed >= deadline.mul_f64(0.9), "cut off after {elapsed:?}, before the deadline of {deadline:?}");
    assert!(elapsed <= deadline + Duration::from_secs(2), "cut off after {elapsed:?}, long past {deadline:?}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_client_sending_its_request_head_at_one_byte_a_second_is_cut_off_at_the_header_deadline() {
    let dir = tempfile::tempdir().unwrap();
    let deadline = Duration::from_secs(3);
    let server = start(dir.path(), |s| s.header_timeout = deadline).await;
    let mut stream = TcpStream::connect(server.address).await.unwrap();
    let head = b"GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\nUser-Agent: a-very-slow-client\r\n\r\n";
    let began = Instant::now();
    let mut sent = 0;
    for byte in head {
        if stream.write_all(&[*byte]).await.is_err() {
            break;
        }
        sent += 1;
        // The server answers others meanwhile.
        if sent == 2 {
            assert_eq!(health_status(&server).await, StatusCode::OK);
        }
        let mut probe = [0u8; 1];
        match tokio::time::timeout(Duration::from_secs(1), stream.read(&mut probe)).await {
            Ok(_) => break, // closed (or answered): either ends the slow request
            Err(_) => continue,
        }
    }
    let elapsed = began.elapsed();
    assert!(sent < head.len(), "the whole head went through at a byte a second");
    assert_cut_off_near(elapsed, deadline);
    assert_eq!(health_status(&server).await, StatusCode::OK);
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_keep_alive_connection_left_idle_is_closed_at_the_header_deadline() {
    let dir = tempfile::tempdir().unwrap();
    let deadline = Duration::from_secs(2);
    let server = start(dir.path(), |s| s.header_timeout = deadline).await;
    let mut stream = TcpStream::connect(server.address).await.unwrap();
    stream.write_all(b"GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n").await.unwrap();
    let mut buffer = [0u8; 4096];
    let n = stream.read(&mut buffer).await.unwrap();
    assert!(String::from_utf8_lossy(&buffer[..n]).starts_with("HTTP/1.1 200"), "the first request is answered");
    let idle_since = Instant::now();
    let after = read_until_closed(&mut stream).await;
    assert_eq!(after, "", "nothing more is sent on the idle connection");
    assert_cut_off_near(idle_since.elapsed(), deadline);
    server.stop().await;
}

/// The opening of a CSV upload: its own header lines and the first bytes of its body.
const CSV_UPLOAD: (&str, &str) = ("Content-Type: text/csv", "r1,u1,y1\n");
/// The opening of a multipart upload of a CSV file.
const FORM_UPLOAD: (&str, &str) = (
    "Content-Type: multipart/form-data; boundary=b\r\nX-Requested-With: test",
    "--b\r\nContent-Disposition: form-data; name=\"file\"; filename=\"a.csv\"\r\n\r\nr1,u1,y1\n",
);

/// Sends the head of an upload of `length` bytes opening as `upload`, then `chunks` more bytes
/// `every` apart, and returns the server's answer and when it came.
async fn trickle_upload(
    server: &Running,
    (headers, opening): (&str, &str),
    length: usize,
    chunks: usize,
    every: Duration,
) -> (String, Duration) {
    let mut stream = TcpStream::connect(server.address).await.unwrap();
    let head = format!(
        "POST /api/v1/datasets HTTP/1.1\r\nHost: 127.0.0.1\r\n{headers}\r\nContent-Length: {length}\r\n\r\n{opening}"
    );
    stream.write_all(head.as_bytes()).await.unwrap();
    let began = Instant::now();
    let (mut reader, mut writer) = stream.into_split();
    let writing = tokio::spawn(async move {
        for _ in 0..chunks {
            tokio::time::sleep(every).await;
            if writer.write_all(b"1").await.is_err() {
                return;
            }
        }
    });
    let mut answer = Vec::new();
    let _ = reader.read_to_end(&mut answer).await;
    let elapsed = began.elapsed();
    writing.abort();
    (String::from_utf8_lossy(&answer).into_owned(), elapsed)
}

fn assert_request_timeout(answer: &str) {
    assert!(answer.starts_with("HTTP/1.1 408"), "{answer}");
    assert!(answer.contains(r#""code":"request_timeout""#), "{answer}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_request_body_or_form_that_pauses_past_the_body_deadline_gets_408() {
    let dir = tempfile::tempdir().unwrap();
    let deadline = Duration::from_secs(1);
    let server = start(dir.path(), |s| s.body_timeout = deadline).await;
    for upload in [CSV_UPLOAD, FORM_UPLOAD] {
        let (answer, elapsed) = trickle_upload(&server, upload, 1000, 1, Duration::from_secs(30)).await;
        assert_request_timeout(&answer);
        assert_cut_off_near(elapsed, deadline);
    }
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_request_body_trickled_past_the_request_deadline_gets_408() {
    let dir = tempfile::tempdir().unwrap();
    let deadline = Duration::from_secs(2);
    let server = start(dir.path(), |s| {
        s.request_timeout = deadline;
        s.body_timeout = Duration::from_secs(5);
    })
    .await;
    // A byte every 300 ms never pauses long enough for the body deadline.
    let (answer, elapsed) = trickle_upload(&server, CSV_UPLOAD, 1000, 900, Duration::from_millis(300)).await;
    assert_request_timeout(&answer);
    assert_cut_off_near(elapsed, deadline);
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn four_hundred_held_idle_connections_do_not_stop_healthz_answering() {
    let dir = tempfile::tempdir().unwrap();
    let server = start(dir.path(), |_| {}).await;
    let mut held = Vec::new();
    for _ in 0..400 {
        held.push(TcpStream::connect(server.address).await.unwrap());
    }
    let began = Instant::now();
    assert_eq!(health_status(&server).await, StatusCode::OK);
    assert!(began.elapsed() < Duration::from_secs(1), "/healthz took {:?}", began.elapsed());
    drop(held);
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn connections_beyond_the_cap_get_503_until_the_held_ones_time_out() {
    let dir = tempfile::tempdir().unwrap();
    let deadline = Duration::from_secs(3);
    let server = start(dir.path(), |s| {
        s.max_connections = 50;
        s.header_timeout = deadline;
    })
    .await;
    let mut held = Vec::new();
    for _ in 0..50 {
        held.push(TcpStream::connect(server.address).await.unwrap());
    }
    let filled = Instant::now();
    // The accept loop takes them in order; give it a moment to have taken all fifty.
    tokio::time::sleep(Duration::from_millis(200)).await;
    let response = reqwest::Client::new().get(server.url("/healthz")).send().await.unwrap();
    assert_eq!(response.status(), StatusCode::SERVICE_UNAVAILABLE);
    assert_eq!(response.headers().get("retry-after").map(|v| v.to_str().unwrap().to_string()), Some("1".into()));
    let body: serde_json::Value = response.json().await.unwrap();
    assert_eq!(body["error"]["code"], "too_many_connections");
    assert!(body["error"]["message"].as_str().unwrap().contains("50"), "{body}");

    for stream in &mut held {
        assert_eq!(read_until_closed(stream).await, "");
    }
    assert_cut_off_near(filled.elapsed(), deadline);
    assert_eq!(health_status(&server).await, StatusCode::OK, "the freed slots take new connections");
    server.stop().await;
}
