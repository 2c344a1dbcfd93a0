//! The little HTTP/1.1 the console speaks: one request per connection (`Connection: close`),
//! a bounded head and body, answers written whole. Pure over `Read`/`Write`: no sockets here.

use std::io::{BufRead, BufReader, Read, Write};

/// The longest request head (request line and headers), bytes.
pub const MAX_HEAD: usize = 8 * 1024;
/// The longest request body, bytes (a setting is a few hundred).
pub const MAX_BODY: usize = 16 * 1024;

/// A request as read.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Request {
    /// `GET`, `POST`, …
    pub method: String,
    /// The path, without the query.
    pub path: String,
    /// Headers, names lower-cased, in order.
    pub headers: Vec<(String, String)>,
    /// The body (`Content-Length` bytes).
    pub body: Vec<u8>,
}

impl Request {
    /// The first header named `name` (lower case).
    pub fn header(&self, name: &str) -> Option<&str> {
        self.headers
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, v)| v.as_str())
    }

    /// Whether it asks to become a WebSocket (RFC 6455 §4.2.1).
    pub fn is_websocket(&self) -> bool {
        self.method == "GET"
            && self
                .header("upgrade")
                .is_some_and(|v| v.eq_ignore_ascii_case("websocket"))
            && self.header("connection").is_some_and(|v| {
                v.split(',')
                    .any(|p| p.trim().eq_ignore_ascii_case("upgrade"))
            })
            && self.header("sec-websocket-key").is_some()
    }

    /// The bearer token of `Authorization: Bearer …`, if any.
    pub fn bearer(&self) -> Option<&str> {
        self.header("authorization")
            .and_then(|v| v.strip_prefix("Bearer "))
            .map(str::trim)
    }
}

/// Why a request was not read.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum HttpError {
    /// The connection closed before a whole request.
    #[error("the connection closed mid-request")]
    Closed,
    /// The request line or a header is not HTTP/1.x.
    #[error("malformed request: {0}")]
    Malformed(&'static str),
    /// The head or the body is over its limit.
    #[error("request too large")]
    TooLarge,
    /// A read failed (a timeout included).
    #[error("read failed: {0}")]
    Io(String),
}

impl HttpError {
    /// The status to answer with, if an answer still makes sense.
    pub fn status(&self) -> Option<u16> {
        match self {
            HttpError::Malformed(_) => Some(400),
            HttpError::TooLarge => Some(413),
            HttpError::Closed | HttpError::Io(_) => None,
        }
    }
}

fn read_line(r: &mut impl BufRead, budget: &mut usize) -> Result<String, HttpError> {
    let mut line = Vec::new();
    let n = r
        .take(*budget as u64 + 1)
        .read_until(b'\n', &mut line)
        .map_err(|e| HttpError::Io(e.to_string()))?;
    if n == 0 {
        return Err(HttpError::Closed);
    }
    if n > *budget {
        return Err(HttpError::TooLarge);
    }
    *budget -= n;
    if line.last() != Some(&b'\n') {
        return Err(HttpError::Closed);
    }
    line.pop();
    if line.last() == Some(&b'\r') {
        line.pop();
    }
    String::from_utf8(line).map_err(|_| HttpError::Malformed("not UTF-8"))
}

/// Reads one request from `r`; what follows it stays in the returned reader's buffer (a
/// WebSocket's first frame).
pub fn read_request<R: Read>(r: R) -> Result<(Request, BufReader<R>), HttpError> {
    let mut r = BufReader::new(r);
    let mut budget = MAX_HEAD;
    let line = read_line(&mut r, &mut budget)?;
    let mut parts = line.split(' ');
    let (Some(method), Some(target), Some(version), None) =
        (parts.next(), parts.next(), parts.next(), parts.next())
    else {
        return Err(HttpError::Malformed("request line"));
    };
    if !version.starts_with("HTTP/1.") {
        return Err(HttpError::Malformed("not HTTP/1.x"));
    }
    if method.is_empty() || !method.bytes().all(|b| b.is_ascii_uppercase()) {
        return Err(HttpError::Malformed("method"));
    }
    if !target.starts_with('/') {
        return Err(HttpError::Malformed("target"));
    }
    let path = target.split(['?', '#']).next().unwrap_or("/").to_string();
    let mut headers = Vec::new();
    loop {
        let h = read_line(&mut r, &mut budget)?;
        if h.is_empty() {
            break;
        }
        let Some((name, value)) = h.split_once(':') else {
            return Err(HttpError::Malformed("header"));
        };
        if name.is_empty() || name.contains(' ') {
            return Err(HttpError::Malformed("header name"));
        }
        headers.push((name.to_ascii_lowercase(), value.trim().to_string()));
    }
    let mut req = Request {
        method: method.to_string(),
        path,
        headers,
        body: Vec::new(),
    };
    if req.header("transfer-encoding").is_some() {
        return Err(HttpError::Malformed("chunked bodies are not taken"));
    }
    let len = match req.header("content-length") {
        None => 0,
        Some(v) => v
            .parse::<usize>()
            .map_err(|_| HttpError::Malformed("content-length"))?,
    };
    if len > MAX_BODY {
        return Err(HttpError::TooLarge);
    }
    req.body = vec![0; len];
    r.read_exact(&mut req.body).map_err(|e| match e.kind() {
        std::io::ErrorKind::UnexpectedEof => HttpError::Closed,
        _ => HttpError::Io(e.to_string()),
    })?;
    Ok((req, r))
}

fn reason(status: u16) -> &'static str {
    match status {
        200 => "OK",
        400 => "Bad Request",
        401 => "Unauthorized",
        404 => "Not Found",
        405 => "Method Not Allowed",
        409 => "Conflict",
        413 => "Payload Too Large",
        415 => "Unsupported Media Type",
        503 => "Service Unavailable",
        504 => "Gateway Timeout",
        _ => "Error",
    }
}

/// Writes a whole answer and closes the exchange (`Connection: close`).
pub fn respond(
    w: &mut impl Write,
    status: u16,
    content_type: &str,
    body: &[u8],
) -> std::io::Result<()> {
    write!(
        w,
        "HTTP/1.1 {status} {}\r\nContent-Type: {content_type}\r\nContent-Length: {}\r\nCache-Control: no-store\r\nX-Content-Type-Options: nosniff\r\nConnection: close\r\n\r\n",
        reason(status),
        body.len()
    )?;
    w.write_all(body)?;
    w.flush()
}

/// [`respond`] with a JSON body.
pub fn respond_json(
    w: &mut impl Write,
    status: u16,
    body: &serde_json::Value,
) -> std::io::Result<()> {
    respond(w, status, "application/json", body.to_string().as_bytes())
}

/// The answer that makes the connection a WebSocket (RFC 6455 §4.2.2).
pub fn accept_websocket(w: &mut impl Write, key: &str) -> std::io::Result<()> {
    let accept = tungstenite::handshake::derive_accept_key(key.as_bytes());
    write!(
        w,
        "HTTP/1.1 101 Switching Protocols\r\nUpgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Accept: {accept}\r\n\r\n"
    )?;
    w.flush()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &[u8]) -> Result<Request, HttpError> {
        read_request(text).map(|(r, _)| r)
    }

    #[test]
    fn a_request_with_a_body_is_read_whole_and_the_rest_is_left() {
        let raw = b"POST /api/set?x=1 HTTP/1.1\r\nHost: a\r\nContent-Length: 11\r\nAuthorization: Bearer s3cret \r\n\r\n{\"beta\":1}\nNEXT";
        let (r, mut rest) = read_request(&raw[..]).unwrap();
        assert_eq!((r.method.as_str(), r.path.as_str()), ("POST", "/api/set"));
        assert_eq!(r.body, b"{\"beta\":1}\n");
        assert_eq!(r.header("host"), Some("a"));
        assert_eq!(r.bearer(), Some("s3cret"));
        let mut tail = String::new();
        rest.read_to_string(&mut tail).unwrap();
        assert_eq!(tail, "NEXT");
    }

    #[test]
    fn the_websocket_handshake_is_rfc_6455s_example() {
        let raw = b"GET /ws HTTP/1.1\r\nHost: server.example.com\r\nUpgrade: websocket\r\nConnection: keep-alive, Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n";
        let r = parse(raw).unwrap();
        assert!(r.is_websocket());
        let mut out = Vec::new();
        accept_websocket(&mut out, r.header("sec-websocket-key").unwrap()).unwrap();
        // RFC 6455 §1.3's worked example.
        assert!(
            String::from_utf8(out)
                .unwrap()
                .contains("Sec-WebSocket-Accept: s3pPLMBiTxaQ9kYGzzhZRbK+xOo=\r\n")
        );
        let plain = parse(b"GET /ws HTTP/1.1\r\nHost: a\r\n\r\n").unwrap();
        assert!(!plain.is_websocket());
    }

    #[test]
    fn bad_requests_are_refused_with_their_reason_never_a_panic() {
        let cases: &[(&[u8], HttpError)] = &[
            (b"", HttpError::Closed),
            (b"GET / HTTP/1.1\r\nHost: a\r\n", HttpError::Closed),
            (b"GET /\r\n\r\n", HttpError::Malformed("request line")),
            (
                b"GET / SPDY/3\r\n\r\n",
                HttpError::Malformed("not HTTP/1.x"),
            ),
            (b"get / HTTP/1.1\r\n\r\n", HttpError::Malformed("method")),
            (
                b"GET http://x/ HTTP/1.1\r\n\r\n",
                HttpError::Malformed("target"),
            ),
            (
                b"GET / HTTP/1.1\r\nnocolon\r\n\r\n",
                HttpError::Malformed("header"),
            ),
            (
                b"POST / HTTP/1.1\r\nContent-Length: -1\r\n\r\n",
                HttpError::Malformed("content-length"),
            ),
            (
                b"POST / HTTP/1.1\r\nContent-Length: 99999999\r\n\r\n",
                HttpError::TooLarge,
            ),
            (
                b"POST / HTTP/1.1\r\nContent-Length: 10\r\n\r\nshort",
                HttpError::Closed,
            ),
            (
                b"POST / HTTP/1.1\r\nTransfer-Encoding: chunked\r\n\r\n",
                HttpError::Malformed("chunked bodies are not taken"),
            ),
            (
                b"GET / HTTP/1.1\r\nX: \xff\r\n\r\n",
                HttpError::Malformed("not UTF-8"),
            ),
        ];
        for (raw, want) in cases {
            assert_eq!(
                parse(raw).unwrap_err(),
                *want,
                "{:?}",
                String::from_utf8_lossy(raw)
            );
        }
        let mut huge = b"GET / HTTP/1.1\r\n".to_vec();
        while huge.len() <= MAX_HEAD {
            huge.extend_from_slice(b"X-Filler: aaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaa\r\n");
        }
        huge.extend_from_slice(b"\r\n");
        assert_eq!(parse(&huge).unwrap_err(), HttpError::TooLarge);
        // Arbitrary bytes: an error or a request, never a panic.
        let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
        for _ in 0..2000 {
            let mut b = b"POST /api/set HTTP/1.1\r\nContent-Length: 4\r\n\r\nabcd".to_vec();
            for _ in 0..4 {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                let i = (x % b.len() as u64) as usize;
                b[i] = (x >> 32) as u8;
            }
            let _ = parse(&b);
        }
    }
}
