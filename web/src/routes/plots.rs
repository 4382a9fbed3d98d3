//! `GET /plots/campaigns/{id}/masses.svg` and `GET /plots/runs/{id}/{accel|spectrum|balance|rate}.svg`:
//! the static plots, drawn from the backend's data at each request.

use axum::extract::rejection::PathRejection;
use axum::extract::{Path, State};
use axum::http::{header, HeaderValue};
use axum::response::{IntoResponse, Response};

use super::campaigns::campaign_id;
use super::{no_such, parse_id, shown};
use crate::error::{ApiError, ErrorKind};
use crate::plots;
use crate::AppState;

fn svg(text: String) -> Response {
    (
        [
            (
                header::CONTENT_TYPE,
                HeaderValue::from_static("image/svg+xml"),
            ),
            (header::CACHE_CONTROL, HeaderValue::from_static("no-store")),
        ],
        text,
    )
        .into_response()
}

pub(crate) async fn masses(
    State(state): State<AppState>,
    path: Result<Path<String>, PathRejection>,
) -> Result<Response, ApiError> {
    let id = campaign_id(path)?;
    let detail = state.backend.campaign(id).await?;
    // Too few runs for statistics is no reason not to plot the points.
    let stats = match state.backend.campaign_stats(id).await {
        Ok(s) => Some(s),
        Err(e) if e.kind() == ErrorKind::Unprocessable => None,
        Err(e) => return Err(e),
    };
    let strips = plots::strips(&detail, stats.as_ref());
    Ok(svg(plots::strip_plot(&strips)?))
}

pub(crate) async fn run(
    State(state): State<AppState>,
    path: Result<Path<(String, String)>, PathRejection>,
) -> Result<Response, ApiError> {
    let Path((raw_id, file)) = path.map_err(|_| no_such("plot"))?;
    let id = parse_id("run", &raw_id)?;
    let text = match file.as_str() {
        "accel.svg" => plots::accel_plot(&state.backend.run_accel(id).await?)?,
        "spectrum.svg" => plots::spectrum_plot(&state.backend.run_spectrum(id).await?)?,
        "balance.svg" => plots::balance_plot(&state.backend.run_balance(id).await?)?,
        "rate.svg" => plots::rate_plot(&state.backend.run_rate_curve(id).await?)?,
        other => {
            return Err(ApiError::not_found(format!(
                "no plot {} (accel.svg, spectrum.svg, balance.svg, rate.svg)",
                shown(other)
            )))
        }
    };
    Ok(svg(text))
}
