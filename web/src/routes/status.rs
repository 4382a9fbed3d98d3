//! `GET /api/status`.

use axum::extract::State;
use axum::Json;

use crate::api::Status;
use crate::error::ApiError;
use crate::AppState;

pub(crate) async fn get(State(state): State<AppState>) -> Result<Json<Status>, ApiError> {
    Ok(Json(state.backend.status().await?))
}
