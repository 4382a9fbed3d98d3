//! `POST /api/campaigns/{id}/{pause|pause-now|resume|abort|confirm-load}`.

use axum::extract::rejection::PathRejection;
use axum::extract::{Path, State};
use axum::http::StatusCode;
use axum::{Extension, Json};

use super::campaigns::log_refusal;
use super::{no_such, parse_id, shown};
use crate::api::{Accepted, ControlAction};
use crate::backend::Caller;
use crate::error::ApiError;
use crate::AppState;

pub(crate) async fn post(
    State(state): State<AppState>,
    Extension(who): Extension<Caller>,
    path: Result<Path<(String, String)>, PathRejection>,
) -> Result<(StatusCode, Json<Accepted>), ApiError> {
    let Path((raw_id, raw_action)) = path.map_err(|_| no_such("campaign action"))?;
    let id = parse_id("campaign", &raw_id)?;
    let Some(action) = ControlAction::from_segment(&raw_action) else {
        let names: Vec<&str> = ControlAction::ALL.iter().map(|a| a.as_str()).collect();
        return Err(ApiError::not_found(format!(
            "no campaign action {} (actions: {})",
            shown(&raw_action),
            names.join(", ")
        )));
    };
    tracing::info!(target: "rig_web::control", who = %who, action = action.as_str(),
        campaign_id = id, "control request");
    match state.backend.control(id, action, &who).await {
        Ok(message) => {
            tracing::info!(target: "rig_web::control", who = %who, action = action.as_str(),
                campaign_id = id, %message, "control request accepted");
            Ok((
                StatusCode::ACCEPTED,
                Json(Accepted {
                    campaign_id: id,
                    action,
                    message,
                }),
            ))
        }
        Err(e) => {
            log_refusal(&who, action.as_str(), &e);
            Err(e)
        }
    }
}
