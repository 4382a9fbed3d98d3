//! `GET /api/campaigns`, `POST /api/campaigns`, `GET /api/campaigns/{id}`, its `stats`, its
//! `twin` and its `export.csv`.

use axum::body::Bytes;
use axum::extract::rejection::{BytesRejection, PathRejection};
use axum::extract::{Path, State};
use axum::http::{header, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::{Extension, Json};

use super::{attachment, no_such, parse_id};
use crate::api::{CampaignDetail, CampaignSummary};
use crate::backend::Caller;
use crate::error::{ApiError, ErrorKind};
use crate::start::CampaignStart;
use crate::AppState;

pub(crate) fn campaign_id(path: Result<Path<String>, PathRejection>) -> Result<i64, ApiError> {
    let Path(raw) = path.map_err(|_| no_such("campaign"))?;
    parse_id("campaign", &raw)
}

pub(crate) async fn list(
    State(state): State<AppState>,
) -> Result<Json<Vec<CampaignSummary>>, ApiError> {
    Ok(Json(state.backend.campaigns().await?))
}

pub(crate) async fn detail(
    State(state): State<AppState>,
    path: Result<Path<String>, PathRejection>,
) -> Result<Json<CampaignDetail>, ApiError> {
    let id = campaign_id(path)?;
    Ok(Json(state.backend.campaign(id).await?))
}

pub(crate) async fn stats(
    State(state): State<AppState>,
    path: Result<Path<String>, PathRejection>,
) -> Result<Json<serde_json::Value>, ApiError> {
    let id = campaign_id(path)?;
    Ok(Json(state.backend.campaign_stats(id).await?))
}

pub(crate) async fn twin(
    State(state): State<AppState>,
    path: Result<Path<String>, PathRejection>,
) -> Result<Json<serde_json::Value>, ApiError> {
    let id = campaign_id(path)?;
    Ok(Json(state.backend.campaign_twin(id).await?))
}

pub(crate) async fn export_csv(
    State(state): State<AppState>,
    path: Result<Path<String>, PathRejection>,
) -> Result<Response, ApiError> {
    let id = campaign_id(path)?;
    let csv = state.backend.campaign_csv(id).await?;
    Ok((
        [
            (
                header::CONTENT_TYPE,
                HeaderValue::from_static("text/csv; charset=utf-8"),
            ),
            attachment(&format!("campaign-{id}.csv")),
            (header::CACHE_CONTROL, HeaderValue::from_static("no-store")),
        ],
        csv,
    )
        .into_response())
}

/// A body-reading failure: over the limit is 413, anything else 400.
pub(crate) fn body_error(state: &AppState, e: BytesRejection) -> ApiError {
    if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
        ApiError::payload_too_large(state.config.body_limit())
    } else {
        ApiError::bad_request(format!("the body could not be read: {e}"))
    }
}

pub(crate) async fn create(
    State(state): State<AppState>,
    Extension(who): Extension<Caller>,
    body: Result<Bytes, BytesRejection>,
) -> Result<Response, ApiError> {
    tracing::info!(target: "rig_web::control", who = %who, action = "start campaign", "control request");
    let outcome = async {
        let body = body.map_err(|e| body_error(&state, e))?;
        let start = CampaignStart::from_json(&body)?;
        state.backend.start_campaign(start, &who).await
    }
    .await;
    match outcome {
        Ok(created) => {
            tracing::info!(target: "rig_web::control", who = %who, campaign_id = created.id,
                "campaign started");
            let location = HeaderValue::from_str(&format!("/api/campaigns/{}", created.id))
                .unwrap_or_else(|_| HeaderValue::from_static("/api/campaigns"));
            Ok((
                StatusCode::CREATED,
                [(header::LOCATION, location)],
                Json(created),
            )
                .into_response())
        }
        Err(e) => {
            log_refusal(&who, "start campaign", &e);
            Err(e)
        }
    }
}

/// Log a refused control request: the caller's faults at `info`, the daemon's at `error`.
pub(crate) fn log_refusal(who: &Caller, action: &str, e: &ApiError) {
    match e.kind() {
        ErrorKind::Internal | ErrorKind::Unavailable => {
            tracing::error!(target: "rig_web::control", who = %who, action, error = %e,
                "control request failed")
        }
        _ => tracing::info!(target: "rig_web::control", who = %who, action, error = %e,
            field = e.field(), "control request refused"),
    }
}
