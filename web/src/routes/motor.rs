//! `POST /api/motor/stop`: STOP, served without the token (a STOP must always work), logged
//! with who asked like every control request.

use std::time::Duration;

use axum::extract::{Request, State};
use axum::Json;

use crate::api::Stopped;
use crate::auth::{caller, presented, Presented};
use crate::error::ApiError;
use crate::{AppState, STOP_TIMEOUT_S};

pub(crate) async fn stop(
    State(state): State<AppState>,
    req: Request,
) -> Result<Json<Stopped>, ApiError> {
    let p = presented(&state, req.headers());
    let who = caller(&state, &req, p);
    drop(req);
    if p == Presented::Wrong {
        tracing::warn!(target: "rig_web::control", who = %who,
            "STOP with a token that is not ours: stopping all the same");
    }
    tracing::warn!(target: "rig_web::control", who = %who, action = "stop", "control request: STOP");
    let wait = Duration::from_secs_f64(STOP_TIMEOUT_S);
    match tokio::time::timeout(wait, state.backend.stop_motor(&who)).await {
        Ok(Ok(stopped)) => {
            tracing::warn!(target: "rig_web::control", who = %who, run_aborted = stopped.run_aborted,
                campaign_paused = stopped.campaign_paused, "STOP done");
            Ok(Json(stopped))
        }
        Ok(Err(e)) => {
            tracing::error!(target: "rig_web::control", who = %who, error = %e, "STOP failed");
            Err(e)
        }
        Err(_) => {
            tracing::error!(target: "rig_web::control", who = %who,
                "STOP not confirmed within {STOP_TIMEOUT_S} s");
            Err(ApiError::unavailable(format!(
                "the daemon did not confirm the stop within {STOP_TIMEOUT_S} s"
            )))
        }
    }
}
