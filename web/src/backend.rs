//! What the daemon implements for the router: one small trait per capability ([`StatusRead`],
//! [`CampaignRead`], [`RunRead`], [`Control`], [`LiveFeed`]) and [`Backend`], all of them.
//!
//! Every method answers [`ApiError`]: a missing id is [`ApiError::not_found`], a refused design
//! [`ApiError::invalid`] with its field, a second start [`ApiError::conflict`] with what is
//! running. Ids reach the backend only as integers the router has parsed; the backend resolves
//! them through its store (never as paths).

use std::fmt;
use std::net::SocketAddr;
use std::sync::Arc;

use async_trait::async_trait;
use tokio::sync::broadcast;

use crate::api::{
    AccelExcerpt, BalancePoint, CampaignDetail, CampaignSummary, Capture, ControlAction, Created,
    RatePoint, RunDetail, RunSummary, Spectrum, Status, Stopped,
};
use crate::error::ApiError;
use crate::live::LiveEvent;
use crate::start::CampaignStart;

/// Who made a request, for the log and the record: the token's id when the request carried the
/// token, and the peer address where the server was started with connect info
/// (`into_make_service_with_connect_info::<SocketAddr>()`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Caller {
    /// The id of the token the request carried ([`ApiToken::id`](crate::ApiToken::id)); `None`
    /// without one (only `POST /api/motor/stop` is served so).
    pub token_id: Option<String>,
    /// The peer's address, where known.
    pub peer: Option<SocketAddr>,
}

impl fmt::Display for Caller {
    /// `token 1bd8 from 127.0.0.1:50312`, `loopback 127.0.0.1:50312` (no token, from this
    /// machine), `no token from 192.0.2.7:50312`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match (&self.token_id, self.peer) {
            (Some(id), Some(p)) => write!(f, "token {id} from {p}"),
            (Some(id), None) => write!(f, "token {id}"),
            (None, Some(p)) if p.ip().is_loopback() => write!(f, "loopback {p}"),
            (None, Some(p)) => write!(f, "no token from {p}"),
            (None, None) => f.write_str("no token"),
        }
    }
}

/// `GET /api/status`.
#[async_trait]
pub trait StatusRead: Send + Sync {
    /// The rig, its devices, the motor and what is running.
    async fn status(&self) -> Result<Status, ApiError>;
}

/// The stored campaigns.
#[async_trait]
pub trait CampaignRead: Send + Sync {
    /// Every campaign, newest first.
    async fn campaigns(&self) -> Result<Vec<CampaignSummary>, ApiError>;
    /// One campaign with its order and runs.
    async fn campaign(&self, id: i64) -> Result<CampaignDetail, ApiError>;
    /// Its statistics: the same JSON as `rigd stats --campaign ID --json` (served as is; the
    /// campaign page reads `groups`, `anova`, `tukey` and `letters` from it).
    async fn campaign_stats(&self, id: i64) -> Result<serde_json::Value, ApiError>;
    /// Its runs as CSV, the same text as `rigd export --csv`.
    async fn campaign_csv(&self, id: i64) -> Result<String, ApiError>;
    /// Its digital twin, predicted against measured: the `twin` member of `rigd campaign
    /// --json`'s report (`treatments`, `failures`) with `alongside`, where the twin running
    /// beside the campaign stands (`null` when none runs in this server). The campaign page
    /// reads `treatments[].treatment`, `.bench` (`n`, `mean_g`, `sd_g`, `ci95_g`),
    /// `.twin.predicted_mass_g`, `.difference_g`, `.inside_ci`, and `alongside.jobs[].state`.
    async fn campaign_twin(&self, id: i64) -> Result<serde_json::Value, ApiError>;
}

/// The stored runs.
#[async_trait]
pub trait RunRead: Send + Sync {
    /// Every run, or one campaign's (`GET /api/runs?campaign=N`; an unknown campaign is
    /// `not_found`), newest first.
    async fn runs(&self, campaign: Option<i64>) -> Result<Vec<RunSummary>, ApiError>;
    /// One run in full.
    async fn run(&self, id: i64) -> Result<RunDetail, ApiError>;
    /// The run's raw capture file (rig-capture/1), as stored; `not_found` when it has none.
    async fn run_capture(&self, id: i64) -> Result<Capture, ApiError>;
    /// The run's balance series.
    async fn run_balance(&self, id: i64) -> Result<Vec<BalancePoint>, ApiError>;
    /// The run's discharge-rate curve.
    async fn run_rate_curve(&self, id: i64) -> Result<Vec<RatePoint>, ApiError>;
    /// An excerpt of the run's acceleration for its plot (the backend picks it: a second or
    /// two of the collection, a few hundred samples).
    async fn run_accel(&self, id: i64) -> Result<AccelExcerpt, ApiError>;
    /// The amplitude spectrum of the run's capture.
    async fn run_spectrum(&self, id: i64) -> Result<Spectrum, ApiError>;
}

/// What moves hardware or writes data. The router calls these only with the token checked
/// (except [`Control::stop_motor`]) and logs each call with its [`Caller`] first.
#[async_trait]
pub trait Control: Send + Sync {
    /// Start a campaign (validating its design; `invalid` naming the field when it is bad,
    /// `conflict` when something is running). Answers at once with the new id; the campaign
    /// runs on.
    async fn start_campaign(
        &self,
        start: CampaignStart,
        caller: &Caller,
    ) -> Result<Created, ApiError>;

    /// Pause, pause now, resume, abort or confirm the load of campaign `id`, as the CLI's
    /// `rigd campaign ...` does. Answers what will happen, in words. `unprocessable` when the
    /// action does not apply to the campaign's state (resuming a completed campaign),
    /// `conflict` when resuming while another runs.
    async fn control(
        &self,
        id: i64,
        action: ControlAction,
        caller: &Caller,
    ) -> Result<String, ApiError>;

    /// STOP: stop the motor first, then store the running run as `aborted` (reason `operator
    /// stop`) and set its campaign `paused`. Served without the token, so it must be safe
    /// whoever calls it, and must succeed (stopping the motor) even when nothing is running.
    /// The router waits [`STOP_TIMEOUT_S`](crate::STOP_TIMEOUT_S) for the answer and then
    /// replies 503: stop the motor before anything that can wait.
    async fn stop_motor(&self, caller: &Caller) -> Result<Stopped, ApiError>;
}

/// The live data: the SSE endpoint subscribes once per client. [`LiveHub`](crate::LiveHub) is
/// a ready implementation the publisher sends into. A live response ends when its
/// subscription does: for a graceful shutdown close the hub ([`LiveHub::close`](crate::LiveHub::close)),
/// or axum's graceful shutdown waits for every open live client.
pub trait LiveFeed: Send + Sync {
    /// A new subscription to every event published from now on.
    fn subscribe(&self) -> broadcast::Receiver<Arc<LiveEvent>>;
}

/// Everything the router serves: implement the five capability traits and this comes free.
pub trait Backend: StatusRead + CampaignRead + RunRead + Control + LiveFeed + 'static {}

impl<T> Backend for T where T: StatusRead + CampaignRead + RunRead + Control + LiveFeed + 'static {}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn callers_read_as_who_and_where() {
        let lo: SocketAddr = ([127, 0, 0, 1], 50312).into();
        let lan: SocketAddr = ([192, 0, 2, 7], 50312).into();
        let c = |token_id: Option<&str>, peer| Caller {
            token_id: token_id.map(str::to_string),
            peer,
        };
        assert_eq!(
            c(Some("1bd8"), Some(lo)).to_string(),
            "token 1bd8 from 127.0.0.1:50312"
        );
        assert_eq!(c(None, Some(lo)).to_string(), "loopback 127.0.0.1:50312");
        assert_eq!(
            c(None, Some(lan)).to_string(),
            "no token from 192.0.2.7:50312"
        );
        assert_eq!(c(Some("1bd8"), None).to_string(), "token 1bd8");
        assert_eq!(c(None, None).to_string(), "no token");
    }
}
