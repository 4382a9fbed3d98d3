//! rigd's web layer: the HTTP API, the live stream and the dashboard pages of `rigd serve`.
//! It depends on nothing of the daemon: it defines the types it serves ([`api`], [`live`]) and
//! the traits the daemon implements ([`backend`]); [`router`] turns an implementation into an
//! `axum::Router`.
//!
//! ```no_run
//! # use std::sync::Arc;
//! # async fn serve<B: rig_web::Backend>(backend: Arc<B>, token_text: &str) -> std::io::Result<()> {
//! use std::net::SocketAddr;
//! let listen: SocketAddr = ([127, 0, 0, 1], 8080).into();
//! let token = rig_web::ApiToken::new(token_text).map_err(std::io::Error::other)?;
//! let app = rig_web::router(backend, rig_web::WebConfig::new(token, listen));
//! let listener = tokio::net::TcpListener::bind(listen).await?;
//! // Connect info lets the log say where each control request came from.
//! axum::serve(listener, app.into_make_service_with_connect_info::<SocketAddr>()).await
//! # }
//! ```
//!
//! # Layout
//! - `api.rs`: the JSON shapes (status, campaigns, runs, series, control replies, errors).
//! - `start.rs`: the `POST /api/campaigns` body, shapes and ranges checked ([`CampaignStart`]).
//! - `backend.rs`: the capability traits ([`StatusRead`], [`CampaignRead`], [`RunRead`],
//!   [`Control`], [`LiveFeed`]; [`Backend`] is all five) and [`Caller`].
//! - `error.rs`: [`ApiError`] and its [`ErrorKind`] → HTTP status; the JSON error body.
//! - `config.rs`: [`WebConfig`] (token, who may read, CORS, limits) and [`ApiToken`].
//! - `auth.rs`: body-size check, token guards, who asked.
//! - `live/`: [`LiveEvent`] types, [`LiveHub`] (broadcast), [`Decimator`], the per-client SSE
//!   stream with its bounded buffer (`live/sse.rs`).
//! - `routes/`: one file per resource (`status`, `campaigns`, `control`, `runs`, `motor`,
//!   `live`, `plots`, `pages`, `assets`).
//! - `plots.rs`: the server-side SVG plots (plotters, SVG backend only).
//! - `assets.rs` and `../assets/`: the pages' CSS and scripts and the vendored uPlot, embedded.
//!
//! # Endpoints
//! Auth: *write* needs `Authorization: Bearer <token>`; *read* needs it where
//! [`WebConfig::reads`] is [`ReadAccess::Token`] (any non-loopback listen address, or
//! `read_token(true)`), and for a request whose `Host` is not a loopback name (DNS rebinding);
//! *open* never does. `docs/api.md` has every body and curl examples.
//!
//! | method | path | auth | reply |
//! | --- | --- | --- | --- |
//! | GET | `/api/status` | read | [`Status`] |
//! | GET | `/api/campaigns` | read | `[`[`CampaignSummary`]`]` |
//! | POST | `/api/campaigns` | write | 201 [`Created`] (body: [`CampaignStart`]) |
//! | GET | `/api/campaigns/{id}` | read | [`CampaignDetail`] |
//! | POST | `/api/campaigns/{id}/{pause,pause-now,resume,abort,confirm-load}` | write | 202 [`Accepted`] |
//! | GET | `/api/campaigns/{id}/stats` | read | the JSON of `rigd stats --json` |
//! | GET | `/api/campaigns/{id}/twin` | read | the twin against the bench (`rigd campaign --json`'s `twin`, and `alongside`) |
//! | GET | `/api/campaigns/{id}/export.csv` | read | CSV (`rigd export --csv`) |
//! | GET | `/api/runs[?campaign=N]` | read | `[`[`RunSummary`]`]` |
//! | GET | `/api/runs/{id}` | read | [`RunDetail`] |
//! | GET | `/api/runs/{id}/capture` | read | the rig-capture/1 file |
//! | GET | `/api/runs/{id}/balance` | read | `[`[`BalancePoint`]`]` |
//! | GET | `/api/runs/{id}/rate-curve` | read | `[`[`RatePoint`]`]` |
//! | GET | `/api/runs/{id}/accel` | read | [`AccelExcerpt`] |
//! | GET | `/api/runs/{id}/spectrum` | read | [`Spectrum`] |
//! | POST | `/api/motor/stop` | open | [`Stopped`] |
//! | GET | `/api/live` | read | SSE: [`LiveEvent`] types and `lagged` |
//! | GET | `/plots/campaigns/{id}/masses.svg` | read | SVG strip plot |
//! | GET | `/plots/runs/{id}/{accel,spectrum,balance,rate}.svg` | read | SVG |
//! | GET | `/`, `/campaigns`, `/campaigns/{id}`, `/runs`, `/runs/{id}` | open | HTML page |
//! | GET | `/assets/{path}` | open | embedded CSS, JS, uPlot |
//!
//! Ids are digits only: anything else (`abc`, `-1`, `..%2F..%2Fetc%2Fpasswd`) is 404 before the
//! backend is asked. Errors are JSON [`ErrorBody`]. Bodies over [`WebConfig::body_limit`]
//! (64 KiB) are 413.
//!
//! # Page elements (stable, for browser tests)
//! Every page: `#stop` (STOP, `data-action="stop"`), `#message` (last result or error;
//! `data-kind` `ok`/`error`), `#connection` (`data-state` `open`/`closed`/`unknown` of the
//! live stream), `#token-input`, `#token-save`, `#token-clear`, `#token-status`
//! (`data-token` `none`/`set`), `nav a[data-nav]`.
//!
//! Live (`/`, `main#live-page`): `#run-state` (`data-state`: the procedure state or `idle`),
//! `#run-countdown` (`data-remaining-s`), `#run-campaign`, `#run-run`, `#run-treatment`,
//! `#prompts` holding `button[data-action="confirm-load"][data-campaign-id]` while a load is
//! awaited, `#btn-pause`, `#btn-pause-now`, `#btn-abort`; `#motor-gauge` (`<meter>`, value the
//! achieved r/min), `#motor-target-rpm`, `#motor-achieved-rpm`, `#motor-duty`; `#rig-name`,
//! `#rig-version`, `#devices` with `.device[data-device][data-state]`; plots
//! `#plot-accel`, `#plot-spectrum`, `#plot-displacement`, `#plot-balance`, `#plot-rate`
//! (`figure[data-plot]`, `data-points` = points now drawn, the uPlot canvas inside);
//! `#alarm-list` with `li[data-severity]`.
//!
//! Campaigns (`/campaigns`): `#campaigns-table` rows `tr[data-campaign-id][data-status]`
//! linking to the campaign; the form `#new-campaign` with `#nc-name`, `#nc-treatments`
//! (comma-separated), `#nc-replicates`, `#nc-order`, `#nc-seed`, `#nc-twin`, `#nc-toml`,
//! `#nc-start`; a started campaign opens its page.
//!
//! Campaign (`/campaigns/{id}`, `main#campaign[data-campaign-id]`): `#campaign-name`,
//! `#campaign-status` (`data-status`), `#campaign-progress`, `#campaign-counts`,
//! `#campaign-eta` (`data-eta-s`), `button[data-action]` for pause, pause-now, resume, abort,
//! confirm-load (enabled as the status allows), `#export-csv`; `#stats` (`data-state`
//! `loading`/`ready`/`unavailable`), `#plot-masses` (`img` once loaded, `data-loaded`),
//! `#stats-groups` rows `tr[data-treatment]` with `td.letters`, `#stats-anova`,
//! `#stats-tukey`; `#twin` (`data-state` `loading`/`none`/`running`/`ready`), `#twin-status`,
//! `#twin-table` rows `tr[data-treatment]` with `td.twin-predicted`, `td.twin-difference`;
//! `#runs-table` rows `tr[data-run-id][data-status][data-flagged]`;
//! `#order-table` rows `tr[data-position]`.
//!
//! Runs (`/runs`): `#runs-table` rows `tr[data-run-id][data-status]`. Run (`/runs/{id}`,
//! `main#run[data-run-id]`): `#run-summary`, `#run-campaign-link`, `#capture-download`,
//! `#export-csv`, plots `#plot-accel`, `#plot-spectrum`, `#plot-balance`, `#plot-rate`
//! (`data-loaded` `true` once the SVG is shown), `#run-meta`, `#run-transitions`.
#![forbid(unsafe_code)]
#![warn(missing_docs)]

pub mod api;
pub(crate) mod assets;
mod auth;
pub mod backend;
mod config;
mod error;
pub mod live;
pub mod plots;
mod routes;
mod start;

use std::sync::Arc;

use axum::extract::DefaultBodyLimit;
use axum::http::{header, HeaderName, HeaderValue, Method};
use axum::middleware::{from_fn_with_state, map_response};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::Router;
use tower_http::catch_panic::CatchPanicLayer;
use tower_http::cors::{AllowOrigin, CorsLayer};

pub use api::{
    AccelExcerpt, AccelSample, Accepted, BalancePoint, CampaignDetail, CampaignStatus,
    CampaignSummary, Capture, ControlAction, Created, DeviceState, DeviceStatus, ErrorBody,
    MotorStatus, PlannedRun, RatePoint, RunDetail, RunSummary, RunTransition, Running, Spectrum,
    Status, Stopped,
};
pub use assets::UPLOT_VERSION;
pub use backend::{Backend, Caller, CampaignRead, Control, LiveFeed, RunRead, StatusRead};
pub use config::{
    ApiToken, OriginError, ReadAccess, TokenError, WebConfig, DEFAULT_BODY_LIMIT_BYTES,
    DEFAULT_SSE_CLIENT_BUFFER,
};
pub use error::{ApiError, ErrorKind};
pub use live::{Decimator, LiveEvent, LiveHub};
pub use start::{CampaignDesign, CampaignStart, DESIGN_KEYS, MAX_REPLICATES};

/// How long `POST /api/motor/stop` waits for the backend's answer before replying 503, s.
pub const STOP_TIMEOUT_S: f64 = 5.0;

/// What every handler gets.
#[derive(Clone)]
pub(crate) struct AppState {
    pub(crate) backend: Arc<dyn Backend>,
    pub(crate) config: Arc<WebConfig>,
}

/// The whole web layer for `backend`: the API under `/api`, the plots under `/plots`, the
/// pages and their assets; guarded and limited as `config` says.
pub fn router<B: Backend>(backend: Arc<B>, config: WebConfig) -> Router {
    let state = AppState {
        backend,
        config: Arc::new(config),
    };
    let reads = Router::new()
        .route("/api/status", get(routes::status::get))
        .route("/api/campaigns", get(routes::campaigns::list))
        .route("/api/campaigns/{id}", get(routes::campaigns::detail))
        .route("/api/campaigns/{id}/stats", get(routes::campaigns::stats))
        .route("/api/campaigns/{id}/twin", get(routes::campaigns::twin))
        .route(
            "/api/campaigns/{id}/export.csv",
            get(routes::campaigns::export_csv),
        )
        .route("/api/runs", get(routes::runs::list))
        .route("/api/runs/{id}", get(routes::runs::detail))
        .route("/api/runs/{id}/capture", get(routes::runs::capture))
        .route("/api/runs/{id}/balance", get(routes::runs::balance))
        .route("/api/runs/{id}/rate-curve", get(routes::runs::rate_curve))
        .route("/api/runs/{id}/accel", get(routes::runs::accel))
        .route("/api/runs/{id}/spectrum", get(routes::runs::spectrum))
        .route("/api/live", get(routes::live::stream))
        .route(
            "/plots/campaigns/{id}/masses.svg",
            get(routes::plots::masses),
        )
        .route("/plots/runs/{id}/{plot}", get(routes::plots::run))
        .route_layer(from_fn_with_state(state.clone(), auth::require_read));
    let writes = Router::new()
        .route("/api/campaigns", post(routes::campaigns::create))
        .route("/api/campaigns/{id}/{action}", post(routes::control::post))
        .route_layer(from_fn_with_state(state.clone(), auth::require_token));
    let open = Router::new()
        .route("/api/motor/stop", post(routes::motor::stop))
        .route("/", get(routes::pages::live))
        .route("/campaigns", get(routes::pages::campaigns))
        .route("/campaigns/{id}", get(routes::pages::campaign))
        .route("/runs", get(routes::pages::runs))
        .route("/runs/{id}", get(routes::pages::run))
        .route("/assets/{*path}", get(routes::assets::get));
    let mut app = reads
        .merge(writes)
        .merge(open)
        .fallback(|| async { ApiError::not_found("no such endpoint or page") })
        .method_not_allowed_fallback(|| async { ApiError::method_not_allowed() })
        .layer(DefaultBodyLimit::max(state.config.body_limit()))
        .layer(map_response(security_headers));
    if let Some(cors) = cors_layer(&state.config) {
        app = app.layer(cors);
    }
    app.layer(from_fn_with_state(state.clone(), auth::limit_body))
        .layer(CatchPanicLayer::custom(panic_response))
        .with_state(state)
}

/// A handler or the backend panicked: log it, answer 500 JSON, keep serving.
fn panic_response(panic: Box<dyn std::any::Any + Send + 'static>) -> Response {
    let what = panic
        .downcast_ref::<String>()
        .map(String::as_str)
        .or_else(|| panic.downcast_ref::<&str>().copied())
        .unwrap_or("(no message)");
    tracing::error!(panic = what, "a request handler panicked");
    ApiError::internal("internal error: the daemon failed on this request (it is logged)")
        .into_response()
}

async fn security_headers(mut response: Response) -> Response {
    let h = response.headers_mut();
    h.insert(
        header::X_CONTENT_TYPE_OPTIONS,
        HeaderValue::from_static("nosniff"),
    );
    h.insert(
        header::REFERRER_POLICY,
        HeaderValue::from_static("no-referrer"),
    );
    h.insert(header::X_FRAME_OPTIONS, HeaderValue::from_static("DENY"));
    response.into_response()
}

fn cors_layer(config: &WebConfig) -> Option<CorsLayer> {
    let origins: Vec<HeaderValue> = config
        .cors()
        .iter()
        .filter_map(|o| HeaderValue::from_str(o).ok())
        .collect();
    if origins.is_empty() {
        return None;
    }
    Some(
        CorsLayer::new()
            .allow_origin(AllowOrigin::list(origins))
            .allow_methods([Method::GET, Method::POST])
            .allow_headers([header::AUTHORIZATION, header::CONTENT_TYPE])
            .expose_headers([HeaderName::from_static("location")]),
    )
}
