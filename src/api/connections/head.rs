//! The request heads hyper would refuse on its own, refused first, in the API's error JSON.
//!
//! hyper answers a head that outgrows its read buffer, a request target of more than 65 534
//! bytes or more than 100 header fields with a bare 431 or 414 that has no body, and it has no
//! hook to answer otherwise. It then closes the connection while the client may still be
//! sending, so that the client often reads a reset instead of even that. So each connection's
//! bytes pass through a [`GuardedStream`] on their way to hyper. Its [`HeadScanner`] follows
//! the messages as they arrive (heads, and bodies by their `Content-Length`), counts each
//! head's bytes and fields, and stops a head just before hyper's limits would: hyper is given
//! the end of the input, answers nothing and lets the connection go. The connection then gets
//! the error JSON, and what the client still sends is read and thrown away for at most the
//! header deadline, so that a client that writes its whole request before it reads gets the
//! answer. Nothing is buffered besides hyper's own buffer, which the head limit bounds.
//!
//! A body in another framing (chunked) is not followed: the scanner steps aside for the rest
//! of the connection and [`CloseAfterward`] has the connection closed after that answer, so
//! that every head a connection carries is a head the scanner saw.

use crate::api::error::ApiError;
use crate::api::guard::{PAGE_POLICY, security_headers};
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::IntoResponse;
use std::io;
use std::pin::Pin;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::task::{Context, Poll, ready};
use std::time::Duration;
use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt, ReadBuf};
use tokio::net::TcpStream;
use tokio::sync::oneshot;

/// hyper's bound on a request target, which it answers with a bodiless 414. A request line
/// (method, target and version) of this length holds a shorter target.
pub const MAX_REQUEST_LINE_BYTES: usize = 65_534;

/// hyper's bound on the header fields of a request (its default `max_headers`), which it
/// answers with a bodiless 431.
pub const MAX_HEADER_FIELDS: usize = 100;

/// The head limit of `mpmscope serve` when none is given: hyper's buffer of 64 KiB, which was
/// the effective limit before the guard.
pub const DEFAULT_MAX_HEAD_BYTES: usize = 64 * 1024;

/// The buffer hyper needs so that its own check never fires first: hyper refuses a head once
/// it holds `max_buf_size` bytes of it, and the scanner lets at most `max_head_bytes` through.
pub fn hyper_buffer_bytes(max_head_bytes: usize) -> usize {
    max_head_bytes + 1
}

/// What was too large about a refused head.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Oversize {
    /// The request line had not ended after this many bytes.
    RequestLine(usize),
    /// The head had not ended after this many bytes.
    Head(usize),
    /// The head went on past [`MAX_HEADER_FIELDS`] fields.
    Fields,
}

impl Oversize {
    /// The answer: 414 `uri_too_long` for a request line, 431 `headers_too_large` otherwise.
    pub fn error(self) -> ApiError {
        let max_uri = crate::api::MAX_URI_BYTES;
        match self {
            Oversize::RequestLine(limit) => ApiError::new(
                StatusCode::URI_TOO_LONG,
                "uri_too_long",
                format!(
                    "the request line had not ended after {limit} bytes; at most {max_uri} bytes of path and query are taken"
                ),
            ),
            Oversize::Head(limit) => ApiError::new(
                StatusCode::REQUEST_HEADER_FIELDS_TOO_LARGE,
                "headers_too_large",
                format!(
                    "the request head had not ended after {limit} bytes; at most {limit} are taken (MPMSCOPE_MAX_HEAD_BYTES)"
                ),
            ),
            Oversize::Fields => ApiError::new(
                StatusCode::REQUEST_HEADER_FIELDS_TOO_LARGE,
                "headers_too_large",
                format!(
                    "the request has more than {MAX_HEADER_FIELDS} header fields; at most {MAX_HEADER_FIELDS} are taken"
                ),
            ),
        }
    }
}

/// Where in the stream of requests the scanner is.
#[derive(Debug, Clone, PartialEq)]
enum State {
    Head(Head),
    /// In a body of known length, with this many bytes still to come.
    Body(u64),
    /// Past a body the scanner does not follow; hyper alone reads the rest.
    Unfollowed,
    Refused(Oversize),
}

/// Longest start of a field line kept to recognise its name and read a `Content-Length`.
const FIELD_PREFIX_BYTES: usize = 64;

/// A head read so far.
#[derive(Debug, Clone, PartialEq, Default)]
struct Head {
    /// Bytes of this head, the blank lines before its request line included (hyper holds
    /// those too until the head is parsed).
    bytes: usize,
    line: Line,
    /// Field lines begun.
    fields: usize,
    /// How the head frames its body, from its fields so far.
    framing: Framing,
}

/// Where in its current line a head is.
#[derive(Debug, Clone, PartialEq, Default)]
enum Line {
    /// Blank lines before the request line, which HTTP lets a server skip.
    #[default]
    Leading,
    /// In the request line, this many bytes of it read.
    Request(usize),
    /// At the start of a line after the request line.
    FieldStart,
    /// After a carriage return at the start of a line: the head ends with the line feed.
    Blank,
    /// In a field line: its first bytes in lower case, and its length so far.
    Field { prefix: [u8; FIELD_PREFIX_BYTES], length: usize },
}

/// How a head frames the body after it.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
enum Framing {
    #[default]
    None,
    Length(u64),
    /// A `Transfer-Encoding`, or a `Content-Length` the scanner cannot read as hyper would;
    /// hyper either follows it or refuses the request.
    Other,
}

/// Follows the requests on one connection and says how much of what arrives hyper may read.
#[derive(Debug, Clone, PartialEq)]
pub struct HeadScanner {
    max_head_bytes: usize,
    state: State,
}

impl HeadScanner {
    /// A scanner at the start of a connection, refusing heads past `max_head_bytes`.
    pub fn new(max_head_bytes: usize) -> Self {
        Self { max_head_bytes, state: State::Head(Head::default()) }
    }

    /// Takes the next bytes of the connection. `Ok` when hyper may read them all; otherwise
    /// how many of them it may read (those before the head outgrew a limit) and why the head
    /// is refused. Once refused, nothing more is taken.
    pub fn admit(&mut self, bytes: &[u8]) -> Result<(), (usize, Oversize)> {
        let mut at = 0;
        while at < bytes.len() {
            match &mut self.state {
                State::Body(left) => {
                    let taken = (bytes.len() - at).min(usize::try_from(*left).unwrap_or(usize::MAX));
                    *left -= taken as u64;
                    at += taken;
                    if *left == 0 {
                        self.state = State::Head(Head::default());
                    }
                }
                State::Unfollowed => return Ok(()),
                State::Refused(oversize) => return Err((at, *oversize)),
                State::Head(head) => match head.take(bytes[at], self.max_head_bytes) {
                    Step::More => at += 1,
                    Step::End(framing) => {
                        at += 1;
                        self.state = match framing {
                            Framing::None | Framing::Length(0) => State::Head(Head::default()),
                            Framing::Length(length) => State::Body(length),
                            Framing::Other => State::Unfollowed,
                        };
                    }
                    Step::Refuse(oversize) => {
                        self.state = State::Refused(oversize);
                        return Err((at, oversize));
                    }
                },
            }
        }
        Ok(())
    }

    /// Whether the scanner has stepped aside, so that the connection must close after the
    /// answer it is giving.
    pub fn stepped_aside(&self) -> bool {
        self.state == State::Unfollowed
    }

    /// Why the head was refused, once it has been.
    pub fn refused(&self) -> Option<Oversize> {
        match self.state {
            State::Refused(oversize) => Some(oversize),
            _ => None,
        }
    }
}

/// What one byte of a head does.
enum Step {
    More,
    End(Framing),
    Refuse(Oversize),
}

impl Head {
    fn take(&mut self, byte: u8, max_head_bytes: usize) -> Step {
        if self.bytes == max_head_bytes {
            return Step::Refuse(match self.line {
                Line::Request(_) => Oversize::RequestLine(max_head_bytes),
                _ => Oversize::Head(max_head_bytes),
            });
        }
        self.bytes += 1;
        match &mut self.line {
            Line::Leading if byte == b'\r' || byte == b'\n' => {}
            Line::Leading => self.line = Line::Request(1),
            Line::Request(_) if byte == b'\n' => self.line = Line::FieldStart,
            Line::Request(length) => {
                if *length == MAX_REQUEST_LINE_BYTES {
                    return Step::Refuse(Oversize::RequestLine(MAX_REQUEST_LINE_BYTES));
                }
                *length += 1;
            }
            Line::FieldStart | Line::Blank if byte == b'\n' => return Step::End(self.framing),
            Line::FieldStart if byte == b'\r' => self.line = Line::Blank,
            // A carriage return not followed by a line feed: hyper refuses the head, and
            // reading it as a field line until then refuses nothing it would take.
            Line::FieldStart | Line::Blank => {
                if self.fields == MAX_HEADER_FIELDS {
                    return Step::Refuse(Oversize::Fields);
                }
                self.fields += 1;
                let mut prefix = [0; FIELD_PREFIX_BYTES];
                prefix[0] = byte.to_ascii_lowercase();
                self.line = Line::Field { prefix, length: 1 };
            }
            Line::Field { prefix, length } if byte == b'\n' => {
                self.framing = framed_by(self.framing, &prefix[..(*length).min(FIELD_PREFIX_BYTES)], *length);
                self.line = Line::FieldStart;
            }
            Line::Field { prefix, length } => {
                if let Some(slot) = prefix.get_mut(*length) {
                    *slot = byte.to_ascii_lowercase();
                }
                *length += 1;
            }
        }
        Step::More
    }
}

/// The framing after one more field line, `start` being its first bytes in lower case and
/// `length` its whole length (its carriage return included).
fn framed_by(framing: Framing, start: &[u8], length: usize) -> Framing {
    if start.starts_with(b"transfer-encoding:") {
        return Framing::Other;
    }
    let Some(value) = start.strip_prefix(b"content-length:") else {
        return framing;
    };
    if length > start.len() {
        return Framing::Other;
    }
    // hyper takes a list of equal values, in one field or in several.
    value.split(|&b| b == b',').fold(framing, |framing, item| match (framing, decimal(item.trim_ascii())) {
        (Framing::None, Some(n)) => Framing::Length(n),
        (Framing::Length(m), Some(n)) if m == n => framing,
        _ => Framing::Other,
    })
}

/// Digits only, as hyper reads a length: no sign, no space inside.
fn decimal(digits: &[u8]) -> Option<u64> {
    if digits.is_empty() {
        return None;
    }
    digits.iter().try_fold(0u64, |n, &b| {
        if !b.is_ascii_digit() {
            return None;
        }
        n.checked_mul(10)?.checked_add(u64::from(b - b'0'))
    })
}

/// Set on a connection whose scanner stepped aside: its current answer closes it.
#[derive(Debug, Clone, Default)]
pub struct CloseAfterward(Arc<AtomicBool>);

impl CloseAfterward {
    /// Whether the answer being given must close the connection.
    pub fn is_set(&self) -> bool {
        // Set and read in the connection's own task, on either side of hyper parsing the head.
        self.0.load(Ordering::Relaxed)
    }
}

/// A refused head's connection, handed over once hyper has let it go.
#[derive(Debug)]
pub struct Refused {
    stream: TcpStream,
    oversize: Oversize,
}

/// A connection's socket as hyper sees it: what the client sends goes through a
/// [`HeadScanner`], and once a head is refused, hyper reads the end of the input, its writes
/// go nowhere, and the socket is handed over when hyper drops it.
#[derive(Debug)]
pub struct GuardedStream {
    /// Always present until the guard is dropped, when a refused connection hands it over.
    stream: Option<TcpStream>,
    scanner: HeadScanner,
    close_afterward: CloseAfterward,
    handover: Option<oneshot::Sender<Refused>>,
}

impl GuardedStream {
    /// Guards `stream` with heads of at most `max_head_bytes`; the receiver gets the
    /// connection if a head is refused, once hyper has let it go.
    pub fn new(stream: TcpStream, max_head_bytes: usize) -> (Self, CloseAfterward, oneshot::Receiver<Refused>) {
        let (handover, refused) = oneshot::channel();
        let close_afterward = CloseAfterward::default();
        let guarded = Self {
            stream: Some(stream),
            scanner: HeadScanner::new(max_head_bytes),
            close_afterward: close_afterward.clone(),
            handover: Some(handover),
        };
        (guarded, close_afterward, refused)
    }

    fn stream(&mut self) -> Pin<&mut TcpStream> {
        Pin::new(self.stream.as_mut().expect("the stream is taken only when the guard is dropped"))
    }
}

impl AsyncRead for GuardedStream {
    fn poll_read(mut self: Pin<&mut Self>, cx: &mut Context<'_>, buf: &mut ReadBuf<'_>) -> Poll<io::Result<()>> {
        if self.scanner.refused().is_some() {
            return Poll::Ready(Ok(()));
        }
        let before = buf.filled().len();
        ready!(self.stream().poll_read(cx, buf))?;
        if let Err((admitted, _)) = self.scanner.admit(&buf.filled()[before..]) {
            buf.set_filled(before + admitted);
        }
        if self.scanner.stepped_aside() {
            self.close_afterward.0.store(true, Ordering::Relaxed);
        }
        Poll::Ready(Ok(()))
    }
}

impl AsyncWrite for GuardedStream {
    fn poll_write(mut self: Pin<&mut Self>, cx: &mut Context<'_>, buf: &[u8]) -> Poll<io::Result<usize>> {
        if self.scanner.refused().is_some() {
            return Poll::Ready(Ok(buf.len()));
        }
        self.stream().poll_write(cx, buf)
    }

    fn poll_write_vectored(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        bufs: &[io::IoSlice<'_>],
    ) -> Poll<io::Result<usize>> {
        if self.scanner.refused().is_some() {
            return Poll::Ready(Ok(bufs.iter().map(|b| b.len()).sum()));
        }
        self.stream().poll_write_vectored(cx, bufs)
    }

    fn is_write_vectored(&self) -> bool {
        self.stream.as_ref().is_some_and(TcpStream::is_write_vectored)
    }

    fn poll_flush(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        if self.scanner.refused().is_some() {
            return Poll::Ready(Ok(()));
        }
        self.stream().poll_flush(cx)
    }

    fn poll_shutdown(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        // A refused connection is still to be answered.
        if self.scanner.refused().is_some() {
            return Poll::Ready(Ok(()));
        }
        self.stream().poll_shutdown(cx)
    }
}

impl Drop for GuardedStream {
    fn drop(&mut self) {
        if let (Some(oversize), Some(stream), Some(handover)) =
            (self.scanner.refused(), self.stream.take(), self.handover.take())
        {
            // The receiver is gone only when its task was, with the server.
            let _ = handover.send(Refused { stream, oversize });
        }
    }
}

/// Answers a refused head with the error JSON and closes the connection, after reading and
/// throwing away what the client still sends, for at most `linger`.
pub async fn answer(refused: Refused, linger: Duration) {
    let Refused { mut stream, oversize } = refused;
    let response = response_bytes(oversize.error()).await;
    let answered = async {
        stream.write_all(&response).await?;
        stream.shutdown().await?;
        // Closing with unread input would reset the connection, and the client, still
        // writing, would lose the answer.
        let mut discarded = [0u8; 8192];
        while stream.read(&mut discarded).await? > 0 {}
        io::Result::Ok(())
    };
    // A client that goes away, or keeps sending past the deadline, ends it; nothing to report.
    let _ = tokio::time::timeout(linger, answered).await;
}

/// The whole HTTP/1.1 response for `error`, as the router would send it, closing the
/// connection.
async fn response_bytes(error: ApiError) -> Vec<u8> {
    let (mut parts, body) = error.into_response().into_parts();
    // An error's body is one JSON document in memory; reading it cannot fail.
    let body = axum::body::to_bytes(body, usize::MAX).await.unwrap_or_default();
    for (name, value) in security_headers() {
        parts.headers.insert(name, value);
    }
    parts.headers.insert(header::CONTENT_SECURITY_POLICY, HeaderValue::from_static(PAGE_POLICY));
    parts.headers.insert(header::CONTENT_LENGTH, HeaderValue::from(body.len()));
    parts.headers.insert(header::CONNECTION, HeaderValue::from_static("close"));
    let now = jiff::fmt::rfc2822::DateTimePrinter::new().timestamp_to_rfc9110_string(&jiff::Timestamp::now());
    if let Some(date) = now.ok().and_then(|d| HeaderValue::from_str(&d).ok()) {
        parts.headers.insert(header::DATE, date);
    }
    let status = parts.status;
    let mut response =
        format!("HTTP/1.1 {} {}\r\n", status.as_u16(), status.canonical_reason().unwrap_or("")).into_bytes();
    for (name, value) in &parts.headers {
        response.extend_from_slice(name.as_str().as_bytes());
        response.extend_from_slice(b": ");
        response.extend_from_slice(value.as_bytes());
        response.extend_from_slice(b"\r\n");
    }
    response.extend_from_slice(b"\r\n");
    response.extend_from_slice(&body);
    response
}

#[cfg(test)]
mod tests;
