//! `GET /api/runs[?campaign=N]`, `GET /api/runs/{id}` and its `capture`, `balance`,
//! `rate-curve`, `accel` and `spectrum`.

use axum::extract::rejection::PathRejection;
use axum::extract::{Path, RawQuery, State};
use axum::http::{header, HeaderValue};
use axum::response::{IntoResponse, Response};
use axum::Json;

use super::{attachment, no_such, parse_id, shown};
use crate::api::{AccelExcerpt, BalancePoint, RatePoint, RunDetail, RunSummary, Spectrum};
use crate::error::ApiError;
use crate::AppState;

pub(crate) fn run_id(path: Result<Path<String>, PathRejection>) -> Result<i64, ApiError> {
    let Path(raw) = path.map_err(|_| no_such("run"))?;
    parse_id("run", &raw)
}

/// The `campaign` parameter of `?campaign=N`; any other parameter is an error naming it.
pub(crate) fn campaign_filter(query: Option<&str>) -> Result<Option<i64>, ApiError> {
    let mut campaign = None;
    for pair in query
        .unwrap_or_default()
        .split('&')
        .filter(|p| !p.is_empty())
    {
        let (key, value) = pair.split_once('=').unwrap_or((pair, ""));
        if key != "campaign" {
            return Err(ApiError::invalid(
                "query",
                format!("unknown query parameter {} (known: campaign)", shown(key)),
            ));
        }
        let digits =
            !value.is_empty() && value.len() <= 18 && value.bytes().all(|b| b.is_ascii_digit());
        match digits.then(|| value.parse::<i64>().ok()).flatten() {
            Some(id) => campaign = Some(id),
            None => {
                return Err(ApiError::invalid(
                    "campaign",
                    format!(
                        "campaign must be a campaign id (an integer), got {}",
                        shown(value)
                    ),
                ))
            }
        }
    }
    Ok(campaign)
}

pub(crate) async fn list(
    State(state): State<AppState>,
    RawQuery(query): RawQuery,
) -> Result<Json<Vec<RunSummary>>, ApiError> {
    let campaign = campaign_filter(query.as_deref())?;
    Ok(Json(state.backend.runs(campaign).await?))
}

pub(crate) async fn detail(
    State(state): State<AppState>,
    path: Result<Path<String>, PathRejection>,
) -> Result<Json<RunDetail>, ApiError> {
    let id = run_id(path)?;
    Ok(Json(state.backend.run(id).await?))
}

pub(crate) async fn capture(
    State(state): State<AppState>,
    path: Result<Path<String>, PathRejection>,
) -> Result<Response, ApiError> {
    let id = run_id(path)?;
    let capture = state.backend.run_capture(id).await?;
    Ok((
        [
            (
                header::CONTENT_TYPE,
                HeaderValue::from_static("application/octet-stream"),
            ),
            attachment(&capture.file_name),
            (header::CACHE_CONTROL, HeaderValue::from_static("no-store")),
        ],
        capture.bytes,
    )
        .into_response())
}

pub(crate) async fn balance(
    State(state): State<AppState>,
    path: Result<Path<String>, PathRejection>,
) -> Result<Json<Vec<BalancePoint>>, ApiError> {
    let id = run_id(path)?;
    Ok(Json(state.backend.run_balance(id).await?))
}

pub(crate) async fn rate_curve(
    State(state): State<AppState>,
    path: Result<Path<String>, PathRejection>,
) -> Result<Json<Vec<RatePoint>>, ApiError> {
    let id = run_id(path)?;
    Ok(Json(state.backend.run_rate_curve(id).await?))
}

pub(crate) async fn accel(
    State(state): State<AppState>,
    path: Result<Path<String>, PathRejection>,
) -> Result<Json<AccelExcerpt>, ApiError> {
    let id = run_id(path)?;
    Ok(Json(state.backend.run_accel(id).await?))
}

pub(crate) async fn spectrum(
    State(state): State<AppState>,
    path: Result<Path<String>, PathRejection>,
) -> Result<Json<Spectrum>, ApiError> {
    let id = run_id(path)?;
    Ok(Json(state.backend.run_spectrum(id).await?))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_campaign_filter_takes_one_integer_and_names_what_is_wrong() {
        assert_eq!(campaign_filter(None).ok(), Some(None));
        assert_eq!(campaign_filter(Some("")).ok(), Some(None));
        assert_eq!(campaign_filter(Some("campaign=7")).ok(), Some(Some(7)));
        let field = |q| {
            campaign_filter(Some(q))
                .err()
                .and_then(|e| e.field().map(String::from))
        };
        assert_eq!(field("campaign=x").as_deref(), Some("campaign"));
        assert_eq!(field("campaign=").as_deref(), Some("campaign"));
        assert_eq!(field("campaign=-1").as_deref(), Some("campaign"));
        assert_eq!(field("limit=3").as_deref(), Some("query"));
    }
}
