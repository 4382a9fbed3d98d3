//! The guards: the body read (up to its limit) before anything else, the token on writes (and on reads where
//! the configuration says), and the [`Caller`] of each request, put in its extensions for the
//! handlers that log and record who asked.

use std::net::SocketAddr;
use std::time::Duration;

use axum::body::{Body, BodyDataStream};
use axum::extract::{ConnectInfo, Request, State};
use axum::http::{header, HeaderMap, HeaderValue};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use futures_util::StreamExt;

use crate::backend::Caller;
use crate::config::ReadAccess;
use crate::error::ApiError;
use crate::AppState;

/// What the request's `Authorization` header says about the token.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Presented {
    /// No `Authorization` header.
    None,
    /// A bearer token that is not ours (or a header that is not a bearer token).
    Wrong,
    /// Our token.
    Valid,
}

pub(crate) fn presented(state: &AppState, headers: &HeaderMap) -> Presented {
    let Some(value) = headers.get(header::AUTHORIZATION) else {
        return Presented::None;
    };
    let Ok(text) = value.to_str() else {
        return Presented::Wrong;
    };
    let mut parts = text.trim().splitn(2, ' ');
    let scheme = parts.next().unwrap_or_default();
    let credential = parts.next().unwrap_or_default().trim();
    if scheme.eq_ignore_ascii_case("bearer") && state.config.token().matches(credential) {
        Presented::Valid
    } else {
        Presented::Wrong
    }
}

/// The caller of a request whose token is `presented`.
pub(crate) fn caller(state: &AppState, req: &Request, presented: Presented) -> Caller {
    Caller {
        token_id: (presented == Presented::Valid).then(|| state.config.token().id().to_string()),
        peer: peer(req),
    }
}

fn peer(req: &Request) -> Option<SocketAddr> {
    req.extensions()
        .get::<ConnectInfo<SocketAddr>>()
        .map(|ConnectInfo(addr)| *addr)
}

/// Most bytes of an over-limit body read and thrown away before the 413, so that the client,
/// still sending, reads the reply instead of a reset connection.
const DRAIN_MAX_BYTES: u64 = 64 * 1024 * 1024;

/// Longest time spent so, s.
const DRAIN_MAX_S: u64 = 5;

/// Bodies are read here, whole, up to the limit (every body this API takes is small), and
/// handed on as bytes. Over the limit, declared or found while reading: 413. Unless the client
/// asked `Expect: 100-continue` (then it sends nothing more), the rest of the body is read and
/// dropped first, within [`DRAIN_MAX_BYTES`] and [`DRAIN_MAX_S`]; past those the connection is
/// closed.
pub(crate) async fn limit_body(
    State(state): State<AppState>,
    req: Request,
    next: Next,
) -> Response {
    let limit = state.config.body_limit();
    let declared = req
        .headers()
        .get(header::CONTENT_LENGTH)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.trim().parse::<u64>().ok());
    let expects_continue = req
        .headers()
        .get(header::EXPECT)
        .is_some_and(|v| v.as_bytes().eq_ignore_ascii_case(b"100-continue"));
    let (parts, body) = req.into_parts();
    let mut stream = body.into_data_stream();
    if declared.is_some_and(|n| n > limit as u64) {
        return too_large(limit, expects_continue, stream).await;
    }
    let mut bytes: Vec<u8> = Vec::new();
    while let Some(chunk) = stream.next().await {
        match chunk {
            Ok(chunk) if bytes.len() + chunk.len() > limit => {
                return too_large(limit, expects_continue, stream).await;
            }
            Ok(chunk) => bytes.extend_from_slice(&chunk),
            Err(e) => {
                return ApiError::bad_request(format!("the body could not be read: {e}"))
                    .into_response()
            }
        }
    }
    next.run(Request::from_parts(parts, Body::from(bytes)))
        .await
}

async fn too_large(limit: usize, expects_continue: bool, mut rest: BodyDataStream) -> Response {
    let mut drained = !expects_continue;
    if drained {
        let drain = async {
            let mut total = 0u64;
            while let Some(chunk) = rest.next().await {
                match chunk {
                    Ok(c) => total += c.len() as u64,
                    Err(_) => return false,
                }
                if total > DRAIN_MAX_BYTES {
                    return false;
                }
            }
            true
        };
        drained = tokio::time::timeout(Duration::from_secs(DRAIN_MAX_S), drain)
            .await
            .unwrap_or(false);
    }
    let mut response = ApiError::payload_too_large(limit).into_response();
    if !drained {
        response
            .headers_mut()
            .insert(header::CONNECTION, HeaderValue::from_static("close"));
    }
    response
}

/// Writes: the token, always. The caller goes into the request's extensions.
pub(crate) async fn require_token(
    State(state): State<AppState>,
    mut req: Request,
    next: Next,
) -> Response {
    let p = presented(&state, req.headers());
    if p != Presented::Valid {
        let who = caller(&state, &req, p);
        tracing::warn!(target: "rig_web::control", who = %who, method = %req.method(),
            path = %req.uri().path(), "refused: no valid token");
        return ApiError::unauthorized().into_response();
    }
    let who = caller(&state, &req, p);
    req.extensions_mut().insert(who);
    next.run(req).await
}

/// Reads: the token where the configuration says (off loopback always, or `--read-token`), and
/// also for a request naming a host that is not this machine's loopback (`Host: evil.example`
/// that resolves to 127.0.0.1 is a page elsewhere reading through DNS rebinding).
pub(crate) async fn require_read(
    State(state): State<AppState>,
    req: Request,
    next: Next,
) -> Response {
    let open = state.config.reads() == ReadAccess::Open && loopback_host(req.headers());
    if !open && presented(&state, req.headers()) != Presented::Valid {
        return ApiError::unauthorized().into_response();
    }
    next.run(req).await
}

/// Whether the `Host` header names the loopback: `localhost`, `127.x.y.z` or `[::1]`, with any
/// port. A request without one (HTTP/1.0) counts as loopback: the socket is.
pub(crate) fn loopback_host(headers: &HeaderMap) -> bool {
    let Some(host) = headers.get(header::HOST) else {
        return true;
    };
    let Ok(host) = host.to_str() else {
        return false;
    };
    let name = match host.strip_prefix('[') {
        Some(v6) => match v6.split_once(']') {
            Some((addr, rest)) if rest.is_empty() || rest.starts_with(':') => addr,
            _ => return false,
        },
        None => host.split(':').next().unwrap_or_default(),
    };
    if name.eq_ignore_ascii_case("localhost") {
        return true;
    }
    name.parse::<std::net::IpAddr>()
        .is_ok_and(|ip| ip.is_loopback())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn host(h: &str) -> bool {
        let mut m = HeaderMap::new();
        m.insert(
            header::HOST,
            HeaderValue::from_str(h).unwrap_or(HeaderValue::from_static("x")),
        );
        loopback_host(&m)
    }

    #[test]
    fn only_loopback_names_are_loopback_hosts() {
        for ok in [
            "localhost",
            "LOCALHOST:8080",
            "127.0.0.1",
            "127.0.0.1:8080",
            "127.1.2.3:1",
            "[::1]",
            "[::1]:8080",
        ] {
            assert!(host(ok), "{ok}");
        }
        for bad in [
            "evil.example",
            "evil.example:8080",
            "localhost.evil.example",
            "10.0.0.2:8080",
            "[::2]:80",
            "[::1]x",
            "0.0.0.0:8080",
        ] {
            assert!(!host(bad), "{bad}");
        }
        assert!(loopback_host(&HeaderMap::new()));
    }
}
