//! `GET /api/live`: Server-Sent Events, one event type per stream (see
//! [`LiveEvent`](crate::LiveEvent)), each client with its own bounded buffer.

use std::convert::Infallible;
use std::time::Duration;

use axum::extract::State;
use axum::http::{header, HeaderName, HeaderValue};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use futures_util::StreamExt;

use crate::live::sse::client_stream;
use crate::AppState;

/// Keep-alive comment interval, s (proxies and browsers close idle streams).
const KEEP_ALIVE_S: u64 = 15;

pub(crate) async fn stream(State(state): State<AppState>) -> Response {
    let frames = client_stream(state.backend.subscribe(), state.config.client_buffer());
    let events =
        frames.map(|f| Ok::<_, Infallible>(Event::default().event(f.name()).data(f.data_json())));
    let mut response = Sse::new(events)
        .keep_alive(KeepAlive::new().interval(Duration::from_secs(KEEP_ALIVE_S)))
        .into_response();
    let headers = response.headers_mut();
    headers.insert(header::CACHE_CONTROL, HeaderValue::from_static("no-store"));
    headers.insert(
        HeaderName::from_static("x-accel-buffering"),
        HeaderValue::from_static("no"),
    );
    response
}
