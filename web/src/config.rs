//! [`WebConfig`]: the token, who may read, CORS and limits; [`ApiToken`]: the secret, compared in
//! constant time and never printed.

use std::fmt;
use std::net::SocketAddr;

use sha2::{Digest, Sha256};
use subtle::ConstantTimeEq;

/// Default request body limit: 64 KiB (a campaign TOML is a few hundred bytes).
pub const DEFAULT_BODY_LIMIT_BYTES: usize = 64 * 1024;

/// Default per-client buffer of the live stream, in events (about 10 s of every stream).
pub const DEFAULT_SSE_CLIENT_BUFFER: usize = 512;

/// The API token. `Debug` and `Display` print only its [`id`](ApiToken::id).
#[derive(Clone)]
pub struct ApiToken {
    digest: [u8; 32],
    id: String,
}

/// Why a token was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum TokenError {
    /// Shorter than [`ApiToken::MIN_LEN`].
    #[error("the API token is {0} characters; it needs at least {min}", min = ApiToken::MIN_LEN)]
    TooShort(usize),
    /// Holds a character that cannot go into an `Authorization` header.
    #[error("the API token may hold only printable ASCII without spaces")]
    BadCharacter,
}

impl ApiToken {
    /// The shortest token accepted.
    pub const MIN_LEN: usize = 16;

    /// A token from its text (surrounding whitespace, such as a file's final newline, is cut).
    pub fn new(text: &str) -> Result<Self, TokenError> {
        let text = text.trim();
        if text.len() < Self::MIN_LEN {
            return Err(TokenError::TooShort(text.chars().count()));
        }
        if !text.bytes().all(|b| b.is_ascii_graphic()) {
            return Err(TokenError::BadCharacter);
        }
        let digest: [u8; 32] = Sha256::digest(text.as_bytes()).into();
        let id = digest[..2].iter().map(|b| format!("{b:02x}")).collect();
        Ok(Self { digest, id })
    }

    /// The token's id for logs: the first 4 hex digits of its SHA-256. It tells tokens apart
    /// without revealing them.
    pub fn id(&self) -> &str {
        &self.id
    }

    /// Whether `candidate` is this token. Compares SHA-256 digests in constant time, so neither
    /// the content nor the length of the token leaks through timing.
    pub fn matches(&self, candidate: &str) -> bool {
        let d: [u8; 32] = Sha256::digest(candidate.as_bytes()).into();
        bool::from(self.digest.ct_eq(&d))
    }
}

impl fmt::Debug for ApiToken {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "ApiToken({})", self.id)
    }
}

impl fmt::Display for ApiToken {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "token {}", self.id)
    }
}

/// A CORS origin that is not `http(s)://host[:port]`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("CORS origin {0:?} is not http(s)://host[:port]")]
pub struct OriginError(pub String);

/// Who may read (`GET /api/…`, `/plots/…`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum ReadAccess {
    /// Anyone who can reach the listen address (loopback only).
    Open,
    /// Only with the token.
    Token,
}

/// How the router guards and limits requests.
#[derive(Debug, Clone)]
pub struct WebConfig {
    token: ApiToken,
    listen_loopback: bool,
    read_token: bool,
    cors_origins: Vec<String>,
    body_limit_bytes: usize,
    sse_client_buffer: usize,
}

impl WebConfig {
    /// The configuration for a server listening on `listen` with `token`: writes need the
    /// token; reads are open on a loopback address and need the token on any other.
    pub fn new(token: ApiToken, listen: SocketAddr) -> Self {
        Self {
            token,
            listen_loopback: listen.ip().is_loopback(),
            read_token: false,
            cors_origins: Vec::new(),
            body_limit_bytes: DEFAULT_BODY_LIMIT_BYTES,
            sse_client_buffer: DEFAULT_SSE_CLIENT_BUFFER,
        }
    }

    /// Make reads need the token on loopback too (`--read-token`). On another address they
    /// always do, whatever this says.
    pub fn read_token(mut self, yes: bool) -> Self {
        self.read_token = yes;
        self
    }

    /// Allow these origins (`https://host:port`, scheme and host only) cross-origin
    /// requests. None by default: no CORS headers at all.
    pub fn cors_origins(mut self, origins: Vec<String>) -> Result<Self, OriginError> {
        for o in &origins {
            let rest = o
                .strip_prefix("https://")
                .or_else(|| o.strip_prefix("http://"));
            let ok = rest.is_some_and(|r| {
                !r.is_empty() && !r.contains('/') && r.bytes().all(|b| b.is_ascii_graphic())
            });
            if !ok {
                return Err(OriginError(o.clone()));
            }
        }
        self.cors_origins = origins;
        Ok(self)
    }

    /// The request body limit (at least 1 KiB).
    pub fn body_limit_bytes(mut self, bytes: usize) -> Self {
        self.body_limit_bytes = bytes.max(1024);
        self
    }

    /// The per-client live-stream buffer, in events (at least 8): a client this far behind
    /// is told so and dropped.
    pub fn sse_client_buffer(mut self, events: usize) -> Self {
        self.sse_client_buffer = events.max(8);
        self
    }

    /// The token.
    pub fn token(&self) -> &ApiToken {
        &self.token
    }

    /// Who may read.
    pub fn reads(&self) -> ReadAccess {
        if self.listen_loopback && !self.read_token {
            ReadAccess::Open
        } else {
            ReadAccess::Token
        }
    }

    /// The CORS origins.
    pub fn cors(&self) -> &[String] {
        &self.cors_origins
    }

    /// The body limit.
    pub fn body_limit(&self) -> usize {
        self.body_limit_bytes
    }

    /// The live-stream client buffer, in events.
    pub fn client_buffer(&self) -> usize {
        self.sse_client_buffer
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn token() -> ApiToken {
        ApiToken::new("0123456789abcdef0123").unwrap_or_else(|e| panic!("{e}"))
    }

    #[test]
    fn the_token_matches_itself_only_and_never_prints() {
        let t = token();
        assert!(t.matches("0123456789abcdef0123"));
        assert!(!t.matches("0123456789abcdef012"));
        assert!(!t.matches("0123456789abcdef01234"));
        assert!(!t.matches(""));
        // The id is the first two bytes of SHA-256("0123456789abcdef0123"), computed by
        // `printf %s 0123456789abcdef0123 | sha256sum`.
        assert_eq!(t.id(), "1bd8");
        let shown = format!("{t:?} {t}");
        assert!(!shown.contains("0123456789"), "{shown}");
    }

    #[test]
    fn short_or_odd_tokens_are_refused() {
        assert_eq!(ApiToken::new("short").err(), Some(TokenError::TooShort(5)));
        assert_eq!(
            ApiToken::new("0123456789 abcdef").err(),
            Some(TokenError::BadCharacter)
        );
        assert!(ApiToken::new("  0123456789abcdef0123\n").is_ok());
    }

    #[test]
    fn cors_origins_are_scheme_and_host_only() {
        let lo: SocketAddr = ([127, 0, 0, 1], 8080).into();
        let ok = WebConfig::new(token(), lo).cors_origins(vec![
            "https://bench.example:8443".into(),
            "http://10.0.0.2".into(),
        ]);
        assert_eq!(ok.map(|c| c.cors().len()).ok(), Some(2));
        for bad in [
            "bench.example",
            "https://",
            "https://a/b",
            "ftp://a",
            "https://a b",
            "*",
        ] {
            let e = WebConfig::new(token(), lo)
                .cors_origins(vec![bad.into()])
                .err();
            assert_eq!(e, Some(OriginError(bad.into())), "{bad}");
        }
    }

    #[test]
    fn reads_need_the_token_off_loopback_always() {
        let lo: SocketAddr = ([127, 0, 0, 1], 8080).into();
        let lan: SocketAddr = ([192, 0, 2, 7], 8080).into();
        let any: SocketAddr = ([0, 0, 0, 0], 8080).into();
        let v6lo: SocketAddr = "[::1]:8080".parse().unwrap_or(lo);
        assert_eq!(WebConfig::new(token(), lo).reads(), ReadAccess::Open);
        assert_eq!(WebConfig::new(token(), v6lo).reads(), ReadAccess::Open);
        assert_eq!(
            WebConfig::new(token(), lo).read_token(true).reads(),
            ReadAccess::Token
        );
        assert_eq!(WebConfig::new(token(), lan).reads(), ReadAccess::Token);
        assert_eq!(WebConfig::new(token(), any).reads(), ReadAccess::Token);
        assert_eq!(
            WebConfig::new(token(), lan).read_token(false).reads(),
            ReadAccess::Token
        );
    }
}
