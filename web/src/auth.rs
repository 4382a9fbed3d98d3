//! The guards: a body-size check before anything else, the token on writes (and on reads where
//! the configuration says), and the [`Caller`] of each request, put in its extensions for the
//! handlers that log and record who asked.

use std::net::SocketAddr;

use axum::extract::{ConnectInfo, Request, State};
use axum::http::{header, HeaderMap};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};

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

/// Refuse a body whose declared length is over the limit before reading any of it. Bodies
/// without a length (chunked) are cut at the limit by the extractors.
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
    if declared.is_some_and(|n| n > limit as u64) {
        return ApiError::payload_too_large(limit).into_response();
    }
    next.run(req).await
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

/// Reads: the token where the configuration says (off loopback always, or `--read-token`).
pub(crate) async fn require_read(
    State(state): State<AppState>,
    req: Request,
    next: Next,
) -> Response {
    if state.config.reads() == ReadAccess::Token
        && presented(&state, req.headers()) != Presented::Valid
    {
        return ApiError::unauthorized().into_response();
    }
    next.run(req).await
}
