//! [`ApiError`]: the one error type of the crate, returned by the backend traits and by the
//! router's own checks, with a [`kind()`](ApiError::kind) that decides the HTTP status. The reply
//! is always JSON [`ErrorBody`](crate::api::ErrorBody): `{"error": "...", "field": ...}`.

use axum::http::{header, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};

use crate::api::{ErrorBody, Running};

/// What kind of failure an [`ApiError`] is; each maps to one HTTP status.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum ErrorKind {
    /// Bad input, naming the field where it is one field's (400).
    Invalid,
    /// No token, or the wrong one (401).
    Unauthorized,
    /// No such thing; also any id that is not an integer (404).
    NotFound,
    /// Something else is running (409): the error says what.
    Conflict,
    /// The path exists, the method does not (405).
    MethodNotAllowed,
    /// The request body is over the limit (413).
    PayloadTooLarge,
    /// Well-formed, but it cannot be done in the current state (422): resuming a completed
    /// campaign, confirming a load nobody asked for, statistics of too few runs.
    Unprocessable,
    /// The rig or the store cannot answer now (503).
    Unavailable,
    /// A fault of the daemon itself, never of the request (500).
    Internal,
}

impl ErrorKind {
    /// The HTTP status of this kind.
    pub fn status(self) -> StatusCode {
        match self {
            ErrorKind::Invalid => StatusCode::BAD_REQUEST,
            ErrorKind::Unauthorized => StatusCode::UNAUTHORIZED,
            ErrorKind::NotFound => StatusCode::NOT_FOUND,
            ErrorKind::Conflict => StatusCode::CONFLICT,
            ErrorKind::MethodNotAllowed => StatusCode::METHOD_NOT_ALLOWED,
            ErrorKind::PayloadTooLarge => StatusCode::PAYLOAD_TOO_LARGE,
            ErrorKind::Unprocessable => StatusCode::UNPROCESSABLE_ENTITY,
            ErrorKind::Unavailable => StatusCode::SERVICE_UNAVAILABLE,
            ErrorKind::Internal => StatusCode::INTERNAL_SERVER_ERROR,
        }
    }
}

/// An error of the API: a kind, a one-line message, and where it applies the field at fault or
/// what is running.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{message}")]
pub struct ApiError {
    kind: ErrorKind,
    message: String,
    field: Option<String>,
    running: Option<Box<Running>>,
}

impl ApiError {
    fn new(kind: ErrorKind, message: impl Into<String>) -> Self {
        Self {
            kind,
            message: message.into(),
            field: None,
            running: None,
        }
    }

    /// Bad input in `field` (`replicates`, `treatments[1]`, `procedure.settle_s` …).
    pub fn invalid(field: impl Into<String>, message: impl Into<String>) -> Self {
        Self {
            field: Some(field.into()),
            ..Self::new(ErrorKind::Invalid, message)
        }
    }

    /// Bad input that is no one field's (a body that is not JSON at all).
    pub fn bad_request(message: impl Into<String>) -> Self {
        Self::new(ErrorKind::Invalid, message)
    }

    /// No token, or the wrong one.
    pub fn unauthorized() -> Self {
        Self::new(
            ErrorKind::Unauthorized,
            "this needs the API token: send Authorization: Bearer <token>",
        )
    }

    /// No such thing (`no campaign 7`).
    pub fn not_found(message: impl Into<String>) -> Self {
        Self::new(ErrorKind::NotFound, message)
    }

    /// Something else is running: `running` says what (it goes into the reply).
    pub fn conflict(message: impl Into<String>, running: Option<Running>) -> Self {
        Self {
            running: running.map(Box::new),
            ..Self::new(ErrorKind::Conflict, message)
        }
    }

    /// A method the path does not serve.
    pub fn method_not_allowed() -> Self {
        Self::new(
            ErrorKind::MethodNotAllowed,
            "this path does not serve that method",
        )
    }

    /// A body over `limit_bytes`.
    pub fn payload_too_large(limit_bytes: usize) -> Self {
        Self::new(
            ErrorKind::PayloadTooLarge,
            format!("request body over the limit of {limit_bytes} bytes"),
        )
    }

    /// Cannot be done in the current state.
    pub fn unprocessable(message: impl Into<String>) -> Self {
        Self::new(ErrorKind::Unprocessable, message)
    }

    /// The rig or the store cannot answer now.
    pub fn unavailable(message: impl Into<String>) -> Self {
        Self::new(ErrorKind::Unavailable, message)
    }

    /// A fault of the daemon (a store failure, a plot that could not be drawn).
    pub fn internal(message: impl Into<String>) -> Self {
        Self::new(ErrorKind::Internal, message)
    }

    /// Its kind.
    pub fn kind(&self) -> ErrorKind {
        self.kind
    }

    /// The message.
    pub fn message(&self) -> &str {
        &self.message
    }

    /// The field at fault, if any.
    pub fn field(&self) -> Option<&str> {
        self.field.as_deref()
    }

    /// On a conflict: what is running.
    pub fn running(&self) -> Option<&Running> {
        self.running.as_deref()
    }

    /// The reply body.
    pub fn body(&self) -> ErrorBody {
        ErrorBody {
            error: self.message.clone(),
            field: self.field.clone(),
            running: self.running.as_deref().cloned(),
        }
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let status = self.kind.status();
        let unauthorized = self.kind == ErrorKind::Unauthorized;
        let mut response = (status, axum::Json(self.body())).into_response();
        let headers = response.headers_mut();
        headers.insert(header::CACHE_CONTROL, HeaderValue::from_static("no-store"));
        if unauthorized {
            headers.insert(
                header::WWW_AUTHENTICATE,
                HeaderValue::from_static("Bearer realm=\"rigd\""),
            );
        }
        response
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_kind_has_the_status_the_api_documents() {
        // The table of docs/api.md, typed here.
        let table = [
            (ErrorKind::Invalid, 400),
            (ErrorKind::Unauthorized, 401),
            (ErrorKind::NotFound, 404),
            (ErrorKind::MethodNotAllowed, 405),
            (ErrorKind::Conflict, 409),
            (ErrorKind::PayloadTooLarge, 413),
            (ErrorKind::Unprocessable, 422),
            (ErrorKind::Internal, 500),
            (ErrorKind::Unavailable, 503),
        ];
        for (kind, code) in table {
            assert_eq!(kind.status().as_u16(), code, "{kind:?}");
        }
    }

    #[test]
    fn the_body_names_the_field_and_what_is_running() {
        let e = ApiError::invalid("replicates", "replicates must be 1..=1000, got 0");
        let json = serde_json::to_value(e.body()).unwrap_or_default();
        assert_eq!(
            json,
            serde_json::json!({"error": "replicates must be 1..=1000, got 0", "field": "replicates"})
        );
        let running = Running {
            campaign_id: Some(3),
            run_id: Some(41),
            state: "collect".into(),
            state_remaining_s: Some(12.5),
        };
        let e = ApiError::conflict("campaign 3 is running", Some(running));
        let json = serde_json::to_value(e.body()).unwrap_or_default();
        assert_eq!(json["field"], serde_json::Value::Null);
        assert_eq!(json["running"]["run_id"], 41);
        assert_eq!(json["running"]["state"], "collect");
    }
}
