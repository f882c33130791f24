use super::*;

const LIMIT: usize = 1024;

/// Feeds `input` to a fresh scanner in pieces of `piece` bytes.
fn admit_in_pieces(input: &[u8], piece: usize) -> (HeadScanner, Result<(), (usize, Oversize)>) {
    let mut scanner = HeadScanner::new(LIMIT);
    let mut offset = 0;
    for chunk in input.chunks(piece) {
        if let Err((admitted, oversize)) = scanner.admit(chunk) {
            return (scanner, Err((offset + admitted, oversize)));
        }
        offset += chunk.len();
    }
    (scanner, Ok(()))
}

fn every_piece_size(input: &[u8]) -> Vec<Result<(), (usize, Oversize)>> {
    [1, 2, 7, 64, input.len().max(1)].iter().map(|&piece| admit_in_pieces(input, piece).1).collect()
}

#[test]
fn heads_within_the_limit_and_their_bodies_pass_however_they_are_split() {
    let body = "x".repeat(3 * LIMIT);
    let input = format!(
        "\r\nPOST /a HTTP/1.1\r\nHost: h\r\nContent-Length: {n}\r\n\r\n{body}GET /b HTTP/1.1\nHost: h\n\nGET /c HTTP/1.1\r\n\r\n",
        n = body.len()
    );
    for outcome in every_piece_size(input.as_bytes()) {
        assert_eq!(outcome, Ok(()));
    }
    let (scanner, _) = admit_in_pieces(input.as_bytes(), 5);
    assert_eq!(scanner.state, State::Head(Head::default()), "back at the start of a head");
}

#[test]
fn a_head_of_exactly_the_limit_passes_and_one_byte_more_is_refused_before_that_byte() {
    let head = |length: usize| {
        let opening = "GET / HTTP/1.1\r\nX: ";
        format!("{opening}{}\r\n\r\n", "v".repeat(length - opening.len() - 4))
    };
    for outcome in every_piece_size(head(LIMIT).as_bytes()) {
        assert_eq!(outcome, Ok(()));
    }
    for outcome in every_piece_size(head(LIMIT + 1).as_bytes()) {
        assert_eq!(outcome, Err((LIMIT, Oversize::Head(LIMIT))));
    }
}

#[test]
fn a_head_outgrown_in_its_request_line_is_a_target_too_long() {
    let input = format!("GET /{} HTTP/1.1\r\n\r\n", "a".repeat(LIMIT));
    for outcome in every_piece_size(input.as_bytes()) {
        assert_eq!(outcome, Err((LIMIT, Oversize::RequestLine(LIMIT))));
    }
    let mut roomy = HeadScanner::new(1 << 20);
    let target = format!("GET /{} HTTP/1.1\r\n\r\n", "a".repeat(MAX_REQUEST_LINE_BYTES));
    assert_eq!(
        roomy.admit(target.as_bytes()),
        Err((MAX_REQUEST_LINE_BYTES, Oversize::RequestLine(MAX_REQUEST_LINE_BYTES)))
    );
}

#[test]
fn the_field_past_the_hundredth_is_refused_at_its_first_byte() {
    let mut scanner = HeadScanner::new(1 << 20);
    let mut head = String::from("GET / HTTP/1.1\r\n");
    head.extend((0..MAX_HEADER_FIELDS).map(|i| format!("X-{i}: v\r\n")));
    let within = head.len();
    assert_eq!(scanner.clone().admit(format!("{head}\r\n").as_bytes()), Ok(()));
    head.push_str("X-last: v\r\n\r\n");
    assert_eq!(scanner.admit(head.as_bytes()), Err((within, Oversize::Fields)));
}

#[test]
fn a_refused_scanner_admits_nothing_more() {
    let mut scanner = HeadScanner::new(LIMIT);
    let input = format!("GET /{} HTTP/1.1\r\n\r\n", "a".repeat(LIMIT));
    assert!(scanner.admit(input.as_bytes()).is_err());
    assert_eq!(scanner.admit(b"GET / HTTP/1.1\r\n\r\n"), Err((0, Oversize::RequestLine(LIMIT))));
    assert_eq!(scanner.refused(), Some(Oversize::RequestLine(LIMIT)));
}

#[test]
fn a_body_larger_than_the_limit_is_never_taken_for_a_head() {
    let body = "no line ends here ".repeat(LIMIT);
    let input = format!("POST / HTTP/1.1\r\ncontent-length: {}\r\n\r\n{body}", body.len());
    for outcome in every_piece_size(input.as_bytes()) {
        assert_eq!(outcome, Ok(()));
    }
}

#[test]
fn content_lengths_are_read_as_hyper_reads_them_and_anything_else_steps_aside() {
    let framing = |fields: &str| {
        let mut scanner = HeadScanner::new(LIMIT);
        scanner.admit(format!("POST / HTTP/1.1\r\n{fields}\r\n").as_bytes()).unwrap();
        scanner.state
    };
    assert_eq!(framing("Content-Length: 5\r\n"), State::Body(5));
    assert_eq!(framing("CONTENT-LENGTH:5\r\n"), State::Body(5));
    assert_eq!(framing("Content-Length: 5, 5\r\nContent-Length: 5\r\n"), State::Body(5));
    assert_eq!(framing("Content-Length: 0\r\n"), State::Head(Head::default()));
    assert_eq!(framing("Host: h\r\n"), State::Head(Head::default()));
    for unfollowed in [
        "Transfer-Encoding: chunked\r\n",
        "Content-Length: 5\r\nTransfer-Encoding: chunked\r\n",
        "Content-Length: 5\r\nContent-Length: 6\r\n",
        "Content-Length: 5, 6\r\n",
        "Content-Length: +5\r\n",
        "Content-Length:\r\n",
    ] {
        assert_eq!(framing(unfollowed), State::Unfollowed, "{unfollowed:?}");
    }
    let padded = format!("Content-Length: {}5\r\n", " ".repeat(FIELD_PREFIX_BYTES));
    assert_eq!(framing(&padded), State::Unfollowed, "a field longer than its kept start");
}

#[test]
fn after_stepping_aside_the_scanner_refuses_nothing() {
    let mut scanner = HeadScanner::new(LIMIT);
    scanner.admit(b"POST / HTTP/1.1\r\nTransfer-Encoding: chunked\r\n\r\n").unwrap();
    assert!(scanner.stepped_aside());
    assert_eq!(scanner.admit("x".repeat(4 * LIMIT).as_bytes()), Ok(()));
}

#[tokio::test]
async fn the_answer_is_an_http_response_carrying_the_error_json() {
    let response = String::from_utf8(response_bytes(Oversize::Fields.error()).await).unwrap();
    let (head, body) = response.split_once("\r\n\r\n").unwrap();
    assert!(head.starts_with("HTTP/1.1 431 Request Header Fields Too Large\r\n"), "{head}");
    assert!(head.contains("content-type: application/json"), "{head}");
    assert!(head.contains("connection: close"), "{head}");
    assert!(head.contains(&format!("content-length: {}", body.len())), "{head}");
    let json: serde_json::Value = serde_json::from_str(body).unwrap();
    assert_eq!(json["error"]["code"], "headers_too_large");
}
