//! The JSON shapes of the API: what the backend hands over and the router serves, field for
//! field. Units are in the names (`_s`, `_hz`, `_rpm`, `_g`, `_v`); times called `t_unix_s` are
//! Unix seconds, other `t_s` say in their docs what they count from.
//!
//! Every type derives `Serialize` (the router sends it) and `Deserialize` (clients and tests read
//! it back).

use serde::{Deserialize, Serialize};

/// `GET /api/status`: what the daemon owns and what it is doing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Status {
    /// The rig, in words (`sim`, `hardware: …`, `replay PATH`).
    pub rig: String,
    /// The devices of the rig.
    pub devices: Vec<DeviceStatus>,
    /// The vibration motor.
    pub motor: MotorStatus,
    /// The campaign run or recording in progress; `null` when idle.
    pub running: Option<Running>,
    /// rigd's version.
    pub version: String,
}

/// One device of the rig (accelerometer, balance, lab sensor, MCU …).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DeviceStatus {
    /// The device's name (unique within the rig: the card's `data-device`).
    pub name: String,
    /// What it is (`accelerometer`, `balance`, `environment`, `motor` …).
    pub kind: String,
    /// Whether it is talking.
    pub state: DeviceState,
    /// Measured sample rate, Hz; `null` where the device has none or it is not measured yet.
    pub rate_hz: Option<f64>,
    /// Configured analogue bandwidth (filter), Hz; `null` where not applicable.
    pub bandwidth_hz: Option<f64>,
    /// Battery voltage, V; `null` for mains-powered devices or when not read.
    pub battery_v: Option<f64>,
}

/// Whether a device is talking.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
#[non_exhaustive]
pub enum DeviceState {
    /// Data arriving.
    Connected,
    /// Connected, but nothing heard for longer than expected.
    Stale,
    /// Not connected.
    Disconnected,
}

/// The vibration motor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MotorStatus {
    /// Commanded speed, r/min (0 when stopped).
    pub target_rpm: f64,
    /// Measured speed, r/min; `null` when not measured.
    pub achieved_rpm: Option<f64>,
    /// PWM duty, 0–1.
    pub duty: f64,
}

/// What is running now (a campaign's run, or a recording when `campaign_id` is `null`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Running {
    /// The campaign; `null` for a recording outside any campaign.
    pub campaign_id: Option<i64>,
    /// The run being recorded; `null` between runs.
    pub run_id: Option<i64>,
    /// The replicate procedure's state (`await-load`, `settle`, `collect` …).
    pub state: String,
    /// Time left in this state, s; `null` for states that wait on an event.
    pub state_remaining_s: Option<f64>,
}

impl std::fmt::Display for Running {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.campaign_id {
            Some(c) => write!(f, "campaign {c}")?,
            None => f.write_str("a recording")?,
        }
        if let Some(r) = self.run_id {
            write!(f, ", run {r}")?;
        }
        write!(f, " ({})", self.state)
    }
}

/// The stored status of a campaign: the one type for it, which the daemon's store keeps (as
/// [`CampaignStatus::as_str`]'s word) and the API serves.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
#[non_exhaustive]
pub enum CampaignStatus {
    /// Being run (or was, before a crash not yet noticed).
    Running,
    /// Paused; resume goes on.
    Paused,
    /// Every planned run done.
    Completed,
    /// Aborted for good.
    Aborted,
    /// Found running after a crash.
    Interrupted,
}

impl CampaignStatus {
    /// Every status.
    pub const ALL: [CampaignStatus; 5] = [
        Self::Running,
        Self::Paused,
        Self::Aborted,
        Self::Completed,
        Self::Interrupted,
    ];

    /// The word stored and served: `running`, `paused`, `aborted`, `completed`, `interrupted`.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Running => "running",
            Self::Paused => "paused",
            Self::Aborted => "aborted",
            Self::Completed => "completed",
            Self::Interrupted => "interrupted",
        }
    }

    /// The status a word names (what [`CampaignStatus::as_str`] gives), if any.
    pub fn from_word(word: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|s| s.as_str() == word)
    }

    /// Finished for good (completed or aborted): nothing to resume.
    pub fn is_finished(self) -> bool {
        matches!(self, Self::Completed | Self::Aborted)
    }
}

impl std::fmt::Display for CampaignStatus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A campaign in `GET /api/campaigns`, and the head of its detail.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CampaignSummary {
    /// Campaign id.
    pub id: i64,
    /// Name.
    pub name: String,
    /// Stored status.
    pub status: CampaignStatus,
    /// Planned runs (treatments × replicates).
    pub planned: u32,
    /// Planned runs done (a valid run or attempts exhausted).
    pub completed: u32,
    /// Planned runs with a valid (completed, unflagged) run.
    pub valid: u32,
    /// Flagged runs.
    pub flagged: u32,
    /// Estimated time to finish, s; `null` when not running or not known.
    pub eta_s: Option<f64>,
}

/// `GET /api/campaigns/{id}`: a campaign with its plan and its runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CampaignDetail {
    /// The summary fields (`id`, `name`, `status`, counts, `eta_s`), inline.
    #[serde(flatten)]
    pub summary: CampaignSummary,
    /// The run order.
    pub order: Vec<PlannedRun>,
    /// Every run recorded so far (all attempts), in the order they were started.
    pub runs: Vec<RunSummary>,
}

/// One planned run of a campaign's order.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlannedRun {
    /// Position in the run order, from 0.
    pub position: u32,
    /// Treatment name.
    pub treatment: String,
    /// Replicate, from 1.
    pub replicate: u32,
}

/// A recorded run, in `GET /api/runs`, in a campaign's `runs` and at the head of its detail.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunSummary {
    /// Run id.
    pub id: i64,
    /// Campaign id.
    pub campaign_id: i64,
    /// Position in the campaign's run order, from 0.
    pub position: u32,
    /// Treatment name.
    pub treatment: String,
    /// Replicate, from 1.
    pub replicate: u32,
    /// Attempt at this planned run, from 1.
    pub attempt: u32,
    /// `running`, `completed`, `aborted` or `interrupted`.
    pub status: String,
    /// Whether a completed run was flagged (left out of the statistics); `null` before the end.
    pub flagged: Option<bool>,
    /// Why it was flagged (empty when not).
    pub flag_reasons: Vec<String>,
    /// Discharged mass, g; `null` before it is weighed.
    pub mass_g: Option<f64>,
    /// Start, Unix s.
    pub started_unix_s: f64,
}

/// `GET /api/runs/{id}`: one run in full.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunDetail {
    /// The summary fields, inline.
    #[serde(flatten)]
    pub summary: RunSummary,
    /// Every stored column of the run (treatment settings, achieved speed, amplitude, tare,
    /// operator, lot, temperature, versions …) by name, as the store has them.
    pub metadata: serde_json::Map<String, serde_json::Value>,
    /// The replicate procedure's state changes, in order.
    pub transitions: Vec<RunTransition>,
    /// The vibration analysis of the run's capture (as `rigd analyze --json`); `null` when none.
    pub analysis: Option<serde_json::Value>,
    /// Whether a raw capture can be downloaded (`GET /api/runs/{id}/capture`).
    pub has_capture: bool,
}

/// One state change of a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunTransition {
    /// Sequence number within the run, from 0.
    pub seq: u32,
    /// State left.
    pub from: String,
    /// State entered.
    pub to: String,
    /// When, Unix s.
    pub t_unix_s: f64,
    /// Why, for aborts and timeouts.
    pub reason: Option<String>,
}

/// One balance reading of a run (`GET /api/runs/{id}/balance` is a list of these).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BalancePoint {
    /// When, Unix s.
    pub t_unix_s: f64,
    /// Reading, g.
    pub mass_g: f64,
    /// Whether the balance called it stable.
    pub stable: bool,
}

/// One point of a run's discharge-rate curve (`GET /api/runs/{id}/rate-curve`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RatePoint {
    /// Centre of the window, s since the collection started.
    pub t_s: f64,
    /// Discharge rate, g/s.
    pub rate_g_per_s: f64,
}

/// An excerpt of a run's acceleration (`GET /api/runs/{id}/accel`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AccelExcerpt {
    /// Sample rate of the capture, Hz, where known.
    pub rate_hz: Option<f64>,
    /// The samples, in time order.
    pub samples: Vec<AccelSample>,
}

/// One accelerometer sample.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AccelSample {
    /// When, s since the capture started.
    pub t_s: f64,
    /// Acceleration on x, y, z, m/s².
    pub accel_m_s2: [f64; 3],
}

/// An amplitude spectrum: bin `i` is at `i · resolution_hz`. Used for a run
/// (`GET /api/runs/{id}/spectrum`) and live (the `spectrum` event).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Spectrum {
    /// Live: the end of the analysed window on the publisher's clock, s. A run's: the start of
    /// the analysed window, s since the capture started.
    pub t_s: f64,
    /// Bin spacing, Hz.
    pub resolution_hz: f64,
    /// Peak amplitude per bin, m/s².
    pub amplitude_m_s2: Vec<f64>,
    /// The dominant vibration frequency, Hz, where one was found.
    pub peak_hz: Option<f64>,
}

/// A capture file to download (`GET /api/runs/{id}/capture`).
#[derive(Debug, Clone, PartialEq)]
pub struct Capture {
    /// The file's name as stored (the router keeps only `[A-Za-z0-9._-]` of it).
    pub file_name: String,
    /// The file, as stored.
    pub bytes: Vec<u8>,
}

/// A control action on a campaign: the last segment of `POST /api/campaigns/{id}/{action}`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
#[non_exhaustive]
pub enum ControlAction {
    /// Pause after the current run.
    Pause,
    /// Pause now: the current run is aborted (motor first) and repeated on resume.
    PauseNow,
    /// Go on with a paused or interrupted campaign.
    Resume,
    /// Abort the campaign for good (motor first).
    Abort,
    /// The operator has loaded the hopper (answers the load prompt).
    ConfirmLoad,
}

impl ControlAction {
    /// Every action, in the order the docs list them.
    pub const ALL: [ControlAction; 5] = [
        ControlAction::Pause,
        ControlAction::PauseNow,
        ControlAction::Resume,
        ControlAction::Abort,
        ControlAction::ConfirmLoad,
    ];

    /// The path segment.
    pub fn as_str(self) -> &'static str {
        match self {
            ControlAction::Pause => "pause",
            ControlAction::PauseNow => "pause-now",
            ControlAction::Resume => "resume",
            ControlAction::Abort => "abort",
            ControlAction::ConfirmLoad => "confirm-load",
        }
    }

    /// The action named by a path segment.
    pub fn from_segment(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|a| a.as_str() == s)
    }
}

impl std::fmt::Display for ControlAction {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// `201` reply to `POST /api/campaigns`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Created {
    /// The new campaign's id.
    pub id: i64,
}

/// `202` reply to a control action.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Accepted {
    /// The campaign.
    pub campaign_id: i64,
    /// The action taken.
    pub action: ControlAction,
    /// What will happen, in words (from the backend).
    pub message: String,
}

/// What `POST /api/motor/stop` did (`200`).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Stopped {
    /// The run stored as `aborted` (reason `operator stop`), if one was running.
    pub run_aborted: Option<i64>,
    /// The campaign set `paused`, if one was running.
    pub campaign_paused: Option<i64>,
    /// What happened, in words.
    pub message: String,
}

/// The body of every error reply: `{"error": "...", "field": ...}` (and `running` on a 409).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ErrorBody {
    /// What is wrong, in one line.
    pub error: String,
    /// The request field at fault (`replicates`, `treatments[1]`, `procedure.settle_s` …);
    /// `null` when the fault is not one field's.
    pub field: Option<String>,
    /// On a 409: what is running.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub running: Option<Running>,
}
