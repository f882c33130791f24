//! Request heads past the head limit, over a real socket: a request target or header fields
//! of 64 KiB and more (up to 16 MiB), more than a hundred fields, and an oversized head later
//! on a kept-alive connection. Each gets the API's error JSON, 414 `uri_too_long` or 431
//! `headers_too_large`, even from a client that writes its whole request before it reads.
//! (Issue 13: hyper answered these itself, with an empty 414 or 431, or a reset.)

mod api_support;

use api_support::FIXTURE_CSV;
use api_support::socket::*;
use mpmscope::api::connections::head::{DEFAULT_MAX_HEAD_BYTES, MAX_HEADER_FIELDS};
use reqwest::StatusCode;
use serde_json::Value;
use std::time::Duration;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;

const MIB: usize = 1024 * 1024;

/// One response read off the stream: its status, its header fields (names in lower case) and
/// its body, by its `Content-Length`.
struct Answer {
    status: u16,
    fields: Vec<(String, String)>,
    body: Vec<u8>,
}

impl Answer {
    fn field(&self, name: &str) -> Option<&str> {
        self.fields.iter().find(|(n, _)| n == name).map(|(_, v)| v.as_str())
    }

    fn json(&self) -> Value {
        serde_json::from_slice(&self.body).unwrap_or_else(|e| panic!("not JSON ({e}): {:?}", self.body))
    }

    fn assert_error(&self, status: u16, code: &str) -> Value {
        assert_eq!(self.status, status, "{:?}", String::from_utf8_lossy(&self.body));
        assert_eq!(self.field("content-type"), Some("application/json"));
        let json = self.json();
        assert_eq!(json["error"]["code"], code, "{json}");
        assert!(!json["error"]["message"].as_str().unwrap_or_default().is_empty(), "{json}");
        json
    }
}

/// Reads one response from `stream`, after `buffered` (bytes already read past the last one);
/// returns it and what was read past it.
async fn read_answer(stream: &mut TcpStream, mut buffered: Vec<u8>) -> (Answer, Vec<u8>) {
    let mut chunk = [0u8; 8192];
    let head_end = loop {
        if let Some(at) = buffered.windows(4).position(|w| w == b"\r\n\r\n") {
            break at;
        }
        let n = stream.read(&mut chunk).await.expect("the answer is readable");
        assert!(n > 0, "the connection closed before an answer: {:?}", String::from_utf8_lossy(&buffered));
        buffered.extend_from_slice(&chunk[..n]);
    };
    let head = String::from_utf8(buffered[..head_end].to_vec()).unwrap();
    let mut lines = head.split("\r\n");
    let status = lines.next().unwrap().split(' ').nth(1).unwrap().parse().unwrap();
    let fields: Vec<(String, String)> = lines
        .map(|line| {
            let (name, value) = line.split_once(':').unwrap();
            (name.trim().to_ascii_lowercase(), value.trim().to_string())
        })
        .collect();
    let length: usize = fields.iter().find(|(n, _)| n == "content-length").map_or(0, |(_, v)| v.parse().unwrap());
    let mut rest = buffered.split_off(head_end + 4);
    while rest.len() < length {
        let n = stream.read(&mut chunk).await.expect("the body is readable");
        assert!(n > 0, "the connection closed inside a body");
        rest.extend_from_slice(&chunk[..n]);
    }
    let after = rest.split_off(length);
    (Answer { status, fields, body: rest }, after)
}

/// Writes the whole of `request` and only then reads, as a simple client does, and returns
/// the answer and whether the server closed the connection after it.
async fn send_whole_then_read(server: &Running, request: &[u8]) -> (Answer, bool) {
    let exchange = async {
        let mut stream = TcpStream::connect(server.address).await.unwrap();
        stream.write_all(request).await.expect("the server reads the whole request");
        let (answer, after) = read_answer(&mut stream, Vec::new()).await;
        let mut rest = Vec::new();
        let closed = after.is_empty() && stream.read_to_end(&mut rest).await.is_ok() && rest.is_empty();
        (answer, closed)
    };
    // Not a timing assertion: a server that stops reading would leave the write hanging.
    tokio::time::timeout(Duration::from_secs(120), exchange).await.expect("the exchange ends")
}

fn get_with_target(length: usize) -> Vec<u8> {
    format!("GET /healthz?pad={} HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n", "a".repeat(length)).into_bytes()
}

fn get_with_field(length: usize) -> Vec<u8> {
    format!("GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Pad: {}\r\n\r\n", "v".repeat(length)).into_bytes()
}

/// A `GET /healthz` whose head is exactly `length` bytes long.
fn get_of_head_length(length: usize) -> Vec<u8> {
    let request = get_with_field(0);
    get_with_field(length - request.len())
}

async fn health_answers(server: &Running) {
    let client = reqwest::Client::builder().timeout(Duration::from_secs(5)).build().unwrap();
    let status = client.get(server.url("/healthz")).send().await.map(|r| r.status()).ok();
    assert_eq!(status, Some(StatusCode::OK));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn request_targets_of_64_kib_to_16_mib_get_414_uri_too_long_in_the_error_json() {
    let dir = tempfile::tempdir().unwrap();
    let server = start(dir.path(), |_| {}).await;
    for length in [DEFAULT_MAX_HEAD_BYTES, MIB, 16 * MIB] {
        let (answer, closed) = send_whole_then_read(&server, &get_with_target(length)).await;
        let json = answer.assert_error(414, "uri_too_long");
        assert!(json["error"]["message"].as_str().unwrap().contains("8192"), "names the path limit: {json}");
        assert_eq!(answer.field("connection"), Some("close"));
        assert_eq!(answer.field("x-content-type-options"), Some("nosniff"), "the security headers as on every answer");
        assert!(closed, "the connection closes after the answer");
    }
    health_answers(&server).await;
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn header_fields_of_64_kib_to_16_mib_get_431_headers_too_large_in_the_error_json() {
    let dir = tempfile::tempdir().unwrap();
    let server = start(dir.path(), |_| {}).await;
    let many_fields: String = (0..80).map(|i| format!("X-Pad-{i}: {}\r\n", "v".repeat(1000))).collect();
    let spread = format!("GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\n{many_fields}\r\n").into_bytes();
    for request in [get_with_field(DEFAULT_MAX_HEAD_BYTES), get_with_field(MIB), get_with_field(16 * MIB), spread] {
        let (answer, closed) = send_whole_then_read(&server, &request).await;
        let json = answer.assert_error(431, "headers_too_large");
        let message = json["error"]["message"].as_str().unwrap();
        assert!(message.contains("65536") && message.contains("MPMSCOPE_MAX_HEAD_BYTES"), "{json}");
        assert!(closed);
    }
    health_answers(&server).await;
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn more_than_a_hundred_header_fields_get_431_headers_too_large() {
    let dir = tempfile::tempdir().unwrap();
    let server = start(dir.path(), |_| {}).await;
    let fields = |count: usize| -> String { (1..count).map(|i| format!("X-Field-{i}: v\r\n")).collect() };
    let request = |count: usize| format!("GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\n{}\r\n", fields(count));
    let (answer, _) = send_whole_then_read(&server, request(MAX_HEADER_FIELDS).as_bytes()).await;
    assert_eq!(answer.status, 200, "a hundred fields, Host among them, are taken");
    let (answer, _) = send_whole_then_read(&server, request(MAX_HEADER_FIELDS + 1).as_bytes()).await;
    let json = answer.assert_error(431, "headers_too_large");
    assert!(json["error"]["message"].as_str().unwrap().contains("100 header fields"), "{json}");
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_head_of_exactly_the_limit_is_served_and_one_byte_more_gets_431() {
    let dir = tempfile::tempdir().unwrap();
    let server = start(dir.path(), |_| {}).await;
    let (answer, _) = send_whole_then_read(&server, &get_of_head_length(DEFAULT_MAX_HEAD_BYTES)).await;
    assert_eq!(answer.status, 200, "{:?}", String::from_utf8_lossy(&answer.body));
    assert_eq!(answer.json()["status"], "ok");
    let (answer, _) = send_whole_then_read(&server, &get_of_head_length(DEFAULT_MAX_HEAD_BYTES + 1)).await;
    answer.assert_error(431, "headers_too_large");
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_head_limit_is_a_setting_and_bodies_larger_than_it_pass_on_a_kept_alive_connection() {
    let dir = tempfile::tempdir().unwrap();
    let limit = 8 * 1024;
    let server = start(dir.path(), |s| s.max_head_bytes = limit).await;
    assert!(FIXTURE_CSV.len() > 10 * limit, "the upload is larger than a head may be");
    let mut stream = TcpStream::connect(server.address).await.unwrap();
    let upload = format!(
        "POST /api/v1/datasets HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: text/csv\r\nContent-Length: {}\r\n\r\n{FIXTURE_CSV}",
        FIXTURE_CSV.len()
    );
    // Pipelined: the upload, a small request and an oversized head in one write.
    let pipelined = [upload.as_bytes(), &get_with_field(0), &get_of_head_length(limit + 1)].concat();
    stream.write_all(&pipelined).await.unwrap();
    let (uploaded, after) = read_answer(&mut stream, Vec::new()).await;
    assert_eq!(uploaded.status, 201, "{:?}", String::from_utf8_lossy(&uploaded.body));
    assert_eq!(uploaded.json()["n_samples"], FIXTURE_CSV.lines().count() - 1);
    let (health, after) = read_answer(&mut stream, after).await;
    assert_eq!(health.status, 200);
    let (refused, _) = read_answer(&mut stream, after).await;
    let json = refused.assert_error(431, "headers_too_large");
    assert!(json["error"]["message"].as_str().unwrap().contains(&limit.to_string()), "{json}");
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_chunked_upload_is_answered_and_its_connection_closed_after_the_answer() {
    let dir = tempfile::tempdir().unwrap();
    let server = start(dir.path(), |_| {}).await;
    let chunked: String = FIXTURE_CSV
        .as_bytes()
        .chunks(50_000)
        .map(|chunk| format!("{:x}\r\n{}\r\n", chunk.len(), std::str::from_utf8(chunk).unwrap()))
        .collect();
    let request = format!(
        "POST /api/v1/datasets HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: text/csv\r\nTransfer-Encoding: chunked\r\n\r\n{chunked}0\r\n\r\n"
    );
    let (answer, closed) = send_whole_then_read(&server, request.as_bytes()).await;
    assert_eq!(answer.status, 201, "{:?}", String::from_utf8_lossy(&answer.body));
    assert_eq!(answer.field("connection"), Some("close"), "the next head would not be followed");
    assert!(closed);
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_oversized_head_beyond_the_connection_cap_gets_the_error_json_too() {
    let dir = tempfile::tempdir().unwrap();
    // As many refusals may be in flight as connections are served: two, so that the second
    // refusal finds a place while the first may still be closing.
    let server = start(dir.path(), |s| s.max_connections = 2).await;
    let _held = [TcpStream::connect(server.address).await.unwrap(), TcpStream::connect(server.address).await.unwrap()];
    // The accept loop takes connections in order; let it take the held ones first.
    tokio::time::sleep(Duration::from_millis(200)).await;
    let (answer, closed) = send_whole_then_read(&server, &get_with_field(MIB)).await;
    answer.assert_error(431, "headers_too_large");
    assert!(closed);
    let (answer, _) = send_whole_then_read(&server, &get_with_field(0)).await;
    answer.assert_error(503, "too_many_connections");
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn fifty_clients_sending_1_mib_heads_at_once_all_get_the_error_json_while_healthz_answers() {
    let dir = tempfile::tempdir().unwrap();
    let server = std::sync::Arc::new(start(dir.path(), |_| {}).await);
    let clients: Vec<_> = (0..50)
        .map(|i| {
            let server = std::sync::Arc::clone(&server);
            tokio::spawn(async move {
                let request = if i % 2 == 0 { get_with_target(MIB) } else { get_with_field(MIB) };
                let (answer, closed) = send_whole_then_read(&server, &request).await;
                assert!(closed);
                (answer.status, answer.json()["error"]["code"].as_str().unwrap().to_string())
            })
        })
        .collect();
    health_answers(&server).await;
    for (i, client) in clients.into_iter().enumerate() {
        let expected = if i % 2 == 0 { (414, "uri_too_long") } else { (431, "headers_too_large") };
        let (status, code) = client.await.unwrap();
        assert_eq!((status, code.as_str()), expected, "client {i}");
    }
    health_answers(&server).await;
    std::sync::Arc::try_unwrap(server).ok().expect("every client is done").stop().await;
}
