//! What the tests share: a fake backend (probe-rs style: fixed data for the reads, a queue of
//! replies for the control calls, and a record of every call with its caller), a real server
//! on 127.0.0.1 port 0 with connect info, an HTTP client, a capture of the log, and a raw SSE
//! reader for chunked responses.

use std::collections::VecDeque;
use std::net::SocketAddr;
use std::sync::{Arc, Mutex, OnceLock};
use std::time::Duration;

use async_trait::async_trait;
use rig_web::api::*;
use rig_web::live::LiveHub;
use rig_web::{
    router, ApiError, ApiToken, Caller, CampaignRead, CampaignStart, Control, LiveEvent, LiveFeed,
    RunRead, StatusRead, WebConfig,
};
use serde_json::json;
use tokio::sync::broadcast;

/// The token every test server uses.
pub const TOKEN: &str = "test-token-0123456789abcdef";

/// The campaign the fixture holds, and the run with a capture.
pub const CAMPAIGN: i64 = 1;
pub const RUN: i64 = 11;

/// The run whose detail makes the fake panic.
pub const PANICS: i64 = 666;

/// A call the fake saw.
#[derive(Debug, Clone, PartialEq)]
pub enum Call {
    Status,
    Campaigns,
    Campaign(i64),
    Stats(i64),
    Twin(i64),
    Csv(i64),
    Runs(Option<i64>),
    Run(i64),
    Capture(i64),
    Balance(i64),
    RateCurve(i64),
    Accel(i64),
    Spectrum(i64),
    Start(CampaignStart, Caller),
    Control(i64, ControlAction, Caller),
    Stop(Caller),
}

/// What the next control-side call answers (when the queue is empty: success).
#[derive(Debug, Clone)]
pub enum Reply {
    Error(ApiError),
    /// Never answer (for the STOP timeout).
    Hang,
}

pub struct Fake {
    pub hub: LiveHub,
    calls: Mutex<Vec<Call>>,
    replies: Mutex<VecDeque<Reply>>,
    pub detail: CampaignDetail,
    pub stats: serde_json::Value,
    pub runs: Vec<RunSummary>,
}

impl Fake {
    pub fn new() -> Arc<Self> {
        let (detail, runs) = fixture();
        Arc::new(Self {
            hub: LiveHub::new(4096),
            calls: Mutex::new(Vec::new()),
            replies: Mutex::new(VecDeque::new()),
            detail,
            stats: stats_fixture(),
            runs,
        })
    }

    /// Queue the answer of the next control-side call.
    pub fn expect(&self, reply: Reply) {
        self.replies
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .push_back(reply);
    }

    pub fn calls(&self) -> Vec<Call> {
        self.calls.lock().unwrap_or_else(|e| e.into_inner()).clone()
    }

    /// The control-side calls (start, control, stop).
    pub fn control_calls(&self) -> Vec<Call> {
        self.calls()
            .into_iter()
            .filter(|c| matches!(c, Call::Start(..) | Call::Control(..) | Call::Stop(..)))
            .collect()
    }

    fn record(&self, call: Call) {
        self.calls
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .push(call);
    }

    async fn reply(&self) -> Result<(), ApiError> {
        let next = self
            .replies
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .pop_front();
        match next {
            None => Ok(()),
            Some(Reply::Error(e)) => Err(e),
            Some(Reply::Hang) => {
                tokio::time::sleep(Duration::from_secs(3600)).await;
                Ok(())
            }
        }
    }

    fn run_of(&self, id: i64) -> Result<&RunSummary, ApiError> {
        self.runs
            .iter()
            .find(|r| r.id == id)
            .ok_or_else(|| ApiError::not_found(format!("no run {id}")))
    }

    fn campaign_of(&self, id: i64) -> Result<&CampaignDetail, ApiError> {
        if id == self.detail.summary.id {
            Ok(&self.detail)
        } else {
            Err(ApiError::not_found(format!("no campaign {id}")))
        }
    }
}

#[async_trait]
impl StatusRead for Fake {
    async fn status(&self) -> Result<Status, ApiError> {
        self.record(Call::Status);
        Ok(Status {
            rig: "sim".into(),
            devices: vec![
                DeviceStatus {
                    name: "accelerometer".into(),
                    kind: "accelerometer".into(),
                    state: DeviceState::Connected,
                    rate_hz: Some(198.6),
                    bandwidth_hz: Some(256.0),
                    battery_v: Some(3.92),
                },
                DeviceStatus {
                    name: "balance".into(),
                    kind: "balance".into(),
                    state: DeviceState::Stale,
                    rate_hz: Some(10.0),
                    bandwidth_hz: None,
                    battery_v: None,
                },
            ],
            motor: MotorStatus {
                target_rpm: 3500.0,
                achieved_rpm: Some(3497.0),
                duty: 0.82,
            },
            running: Some(Running {
                campaign_id: Some(CAMPAIGN),
                run_id: Some(RUN),
                state: "collect".into(),
                state_remaining_s: Some(12.5),
            }),
            version: "0.1.0".into(),
        })
    }
}

#[async_trait]
impl CampaignRead for Fake {
    async fn campaigns(&self) -> Result<Vec<CampaignSummary>, ApiError> {
        self.record(Call::Campaigns);
        Ok(vec![self.detail.summary.clone()])
    }
    async fn campaign(&self, id: i64) -> Result<CampaignDetail, ApiError> {
        self.record(Call::Campaign(id));
        self.campaign_of(id).cloned()
    }
    async fn campaign_stats(&self, id: i64) -> Result<serde_json::Value, ApiError> {
        self.record(Call::Stats(id));
        self.campaign_of(id)?;
        Ok(self.stats.clone())
    }
    async fn campaign_twin(&self, id: i64) -> Result<serde_json::Value, ApiError> {
        self.record(Call::Twin(id));
        self.campaign_of(id)?;
        Ok(twin_fixture())
    }
    async fn campaign_csv(&self, id: i64) -> Result<String, ApiError> {
        self.record(Call::Csv(id));
        self.campaign_of(id)?;
        let mut csv = String::from("run,treatment,mass_g\n");
        for r in &self.runs {
            csv.push_str(&format!(
                "{},{},{}\n",
                r.id,
                r.treatment,
                r.mass_g.unwrap_or(0.0)
            ));
        }
        Ok(csv)
    }
}

#[async_trait]
impl RunRead for Fake {
    async fn runs(&self, campaign: Option<i64>) -> Result<Vec<RunSummary>, ApiError> {
        self.record(Call::Runs(campaign));
        if let Some(c) = campaign {
            self.campaign_of(c)?;
        }
        Ok(self.runs.clone())
    }
    async fn run(&self, id: i64) -> Result<RunDetail, ApiError> {
        self.record(Call::Run(id));
        if id == PANICS {
            panic!("fake backend: run {PANICS} panics");
        }
        let summary = self.run_of(id)?.clone();
        let mut metadata = serde_json::Map::new();
        metadata.insert("operator".into(), json!("A. Tech"));
        metadata.insert("achieved_speed_rpm".into(), json!(3497.0));
        Ok(RunDetail {
            summary,
            metadata,
            transitions: vec![RunTransition {
                seq: 0,
                from: "prepare".into(),
                to: "await-load".into(),
                t_unix_s: 1_766_000_000.0,
                reason: None,
            }],
            analysis: Some(json!({"frequency_hz": 58.3})),
            has_capture: id == RUN,
        })
    }
    async fn run_capture(&self, id: i64) -> Result<Capture, ApiError> {
        self.record(Call::Capture(id));
        self.run_of(id)?;
        if id != RUN {
            return Err(ApiError::not_found(format!("run {id} has no capture")));
        }
        Ok(Capture {
            file_name: format!("run-{id}-accel.jsonl"),
            bytes: b"{\"format\":\"rig-capture/1\"}\n".to_vec(),
        })
    }
    async fn run_balance(&self, id: i64) -> Result<Vec<BalancePoint>, ApiError> {
        self.record(Call::Balance(id));
        self.run_of(id)?;
        Ok((0..31)
            .map(|i| BalancePoint {
                t_unix_s: 1_766_000_100.0 + i as f64,
                mass_g: 18.9 * i as f64,
                stable: i == 30,
            })
            .collect())
    }
    async fn run_rate_curve(&self, id: i64) -> Result<Vec<RatePoint>, ApiError> {
        self.record(Call::RateCurve(id));
        self.run_of(id)?;
        Ok((1..30)
            .map(|i| RatePoint {
                t_s: i as f64,
                rate_g_per_s: 18.9 + 0.1 * (i % 3) as f64,
            })
            .collect())
    }
    async fn run_accel(&self, id: i64) -> Result<AccelExcerpt, ApiError> {
        self.record(Call::Accel(id));
        self.run_of(id)?;
        Ok(AccelExcerpt {
            rate_hz: Some(200.0),
            samples: (0..200)
                .map(|i| {
                    let t = i as f64 / 200.0;
                    let w = 2.0 * std::f64::consts::PI * 58.33 * t;
                    AccelSample {
                        t_s: t,
                        accel_m_s2: [161.2 * w.sin(), 3.0 * w.cos(), 9.81],
                    }
                })
                .collect(),
        })
    }
    async fn run_spectrum(&self, id: i64) -> Result<Spectrum, ApiError> {
        self.record(Call::Spectrum(id));
        self.run_of(id)?;
        Ok(Spectrum {
            t_s: 0.0,
            resolution_hz: 0.5,
            amplitude_m_s2: (0..200)
                .map(|i| if i == 117 { 160.0 } else { 0.5 })
                .collect(),
            peak_hz: Some(58.5),
        })
    }
}

#[async_trait]
impl Control for Fake {
    async fn start_campaign(
        &self,
        start: CampaignStart,
        caller: &Caller,
    ) -> Result<Created, ApiError> {
        self.record(Call::Start(start, caller.clone()));
        self.reply().await?;
        Ok(Created { id: 2 })
    }
    async fn control(
        &self,
        id: i64,
        action: ControlAction,
        caller: &Caller,
    ) -> Result<String, ApiError> {
        self.record(Call::Control(id, action, caller.clone()));
        self.reply().await?;
        self.campaign_of(id)?;
        Ok(format!("{action} requested"))
    }
    async fn stop_motor(&self, caller: &Caller) -> Result<Stopped, ApiError> {
        self.record(Call::Stop(caller.clone()));
        self.reply().await?;
        Ok(Stopped {
            run_aborted: Some(RUN),
            campaign_paused: Some(CAMPAIGN),
            message: format!("motor stopped; run {RUN} aborted; campaign {CAMPAIGN} paused"),
        })
    }
}

impl LiveFeed for Fake {
    fn subscribe(&self) -> broadcast::Receiver<Arc<LiveEvent>> {
        self.hub.subscribe()
    }
}

/// Three treatments × 3 replicates, all completed, plus one flagged attempt that was repeated.
fn fixture() -> (CampaignDetail, Vec<RunSummary>) {
    let treatments = ["58.33Hz/1.2mm", "29.17Hz/0.2mm", "no-vibration"];
    let means = [566.8, 492.4, 464.3];
    let mut order = Vec::new();
    for (t, name) in treatments.iter().enumerate() {
        for rep in 1..=3u32 {
            order.push(PlannedRun {
                position: (t as u32) * 3 + rep - 1,
                treatment: name.to_string(),
                replicate: rep,
            });
        }
    }
    let mut runs = Vec::new();
    let mut id = 10;
    for p in &order {
        let t = treatments
            .iter()
            .position(|n| *n == p.treatment)
            .unwrap_or(0);
        if p.position == 4 {
            runs.push(RunSummary {
                id,
                campaign_id: CAMPAIGN,
                position: p.position,
                treatment: p.treatment.clone(),
                replicate: p.replicate,
                attempt: 1,
                status: "completed".into(),
                flagged: Some(true),
                flag_reasons: vec!["amplitude 0.31 mm outside 0.2 mm ± 15 %".into()],
                mass_g: Some(501.0),
                started_unix_s: 1_766_000_000.0 + id as f64 * 200.0,
            });
            id += 1;
        }
        runs.push(RunSummary {
            id,
            campaign_id: CAMPAIGN,
            position: p.position,
            treatment: p.treatment.clone(),
            replicate: p.replicate,
            attempt: if p.position == 4 { 2 } else { 1 },
            status: "completed".into(),
            flagged: Some(false),
            flag_reasons: vec![],
            mass_g: Some(means[t] + p.replicate as f64 * 5.0 - 10.0),
            started_unix_s: 1_766_000_000.0 + id as f64 * 200.0,
        });
        id += 1;
    }
    let detail = CampaignDetail {
        summary: CampaignSummary {
            id: CAMPAIGN,
            name: "study <3×3>".into(),
            status: CampaignStatus::Completed,
            planned: 9,
            completed: 9,
            valid: 9,
            flagged: 1,
            eta_s: None,
        },
        order,
        runs: runs.clone(),
    };
    (detail, runs)
}

/// Shaped as the daemon's twin view: one treatment predicted, one without a prediction yet,
/// a twin still running (values typed, not computed: the page only shows them).
pub fn twin_fixture() -> serde_json::Value {
    serde_json::json!({
        "treatments": [
            {"treatment": "58.33Hz/1.2mm",
             "bench": {"n": 3, "mean_g": 566.81, "sd_g": 14.2, "ci95_g": [531.5, 602.1],
                       "collect_s": 30.0, "rate_curve": []},
             "twin": {"id": 4, "predicted_mass_g": 524.08, "duration_s": 30.0},
             "twin_rate_curve": [], "difference_g": -42.73, "inside_ci": false, "twin_runs": 1},
            {"treatment": "no-vibration",
             "bench": {"n": 1, "mean_g": 464.3, "sd_g": null, "ci95_g": null,
                       "collect_s": 30.0, "rate_curve": []},
             "twin": null, "twin_rate_curve": [], "difference_g": null, "inside_ci": null,
             "twin_runs": 0}
        ],
        "failures": [],
        "alongside": {"jobs": [
            {"treatment": "58.33Hz/1.2mm", "state": "stored"},
            {"treatment": "no-vibration", "state": "running", "phase": "metering",
             "phase_t_s": 12.0, "fraction": 0.4}
        ], "error": null, "finished": false}
    })
}

/// Shaped as `rigd stats --json` (values typed, not computed: the plot only draws them).
fn stats_fixture() -> serde_json::Value {
    json!({
        "groups": [
            {"name": "58.33Hz/1.2mm", "n": 3, "mean": 566.8, "sd": 5.0, "ci95": [554.38, 579.22], "cv_percent": 0.88},
            {"name": "29.17Hz/0.2mm", "n": 3, "mean": 492.4, "sd": 5.0, "ci95": [479.98, 504.82], "cv_percent": 1.02},
            {"name": "no-vibration", "n": 3, "mean": 464.3, "sd": 5.0, "ci95": [451.88, 476.72], "cv_percent": 1.08}
        ],
        "anova": {"f": 148.54, "df_between": 2.0, "df_within": 6.0, "df_total": 8.0, "p": 1e-6,
                  "ss_between": 16744.0, "ss_within": 150.0, "ss_total": 16894.0,
                  "ms_between": 8372.0, "ms_within": 25.0},
        "letters": {"58.33Hz/1.2mm": "a", "29.17Hz/0.2mm": "b", "no-vibration": "c"},
        "tukey": [],
        "undefined": []
    })
}

/// A running test server.
pub struct Server {
    pub addr: SocketAddr,
    pub fake: Arc<Fake>,
}

impl Server {
    pub fn url(&self, path: &str) -> String {
        format!("http://{}{}", self.addr, path)
    }
}

pub fn token() -> ApiToken {
    ApiToken::new(TOKEN).unwrap_or_else(|e| panic!("{e}"))
}

/// The default configuration: listening on loopback (reads open).
pub fn loopback_config() -> WebConfig {
    WebConfig::new(token(), ([127, 0, 0, 1], 0).into())
}

/// Start a server for `fake` with `config` on 127.0.0.1, port 0.
pub async fn serve_with(fake: Arc<Fake>, config: WebConfig) -> Server {
    log_capture();
    let listener = tokio::net::TcpListener::bind(("127.0.0.1", 0))
        .await
        .unwrap_or_else(|e| panic!("bind: {e}"));
    let addr = listener
        .local_addr()
        .unwrap_or_else(|e| panic!("local_addr: {e}"));
    let app = router(fake.clone(), config);
    tokio::spawn(async move {
        let _ = axum::serve(
            listener,
            app.into_make_service_with_connect_info::<SocketAddr>(),
        )
        .await;
    });
    Server { addr, fake }
}

pub async fn serve() -> Server {
    serve_with(Fake::new(), loopback_config()).await
}

pub fn client() -> reqwest::Client {
    reqwest::Client::builder()
        .timeout(Duration::from_secs(30))
        .build()
        .unwrap_or_else(|e| panic!("client: {e}"))
}

/// The JSON body of a reply (panics with the text when it is not JSON).
pub async fn json_of(r: reqwest::Response) -> serde_json::Value {
    let text = r.text().await.unwrap_or_default();
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("not JSON ({e}): {text}"))
}

/// Everything logged by every server of this test binary, as text.
pub fn log_text() -> String {
    let buf = log_capture();
    let bytes = buf.lock().unwrap_or_else(|e| e.into_inner()).clone();
    String::from_utf8_lossy(&bytes).into_owned()
}

#[derive(Clone)]
struct LogWriter(Arc<Mutex<Vec<u8>>>);

impl std::io::Write for LogWriter {
    fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
        self.0
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .extend_from_slice(b);
        Ok(b.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

fn log_capture() -> Arc<Mutex<Vec<u8>>> {
    static BUF: OnceLock<Arc<Mutex<Vec<u8>>>> = OnceLock::new();
    BUF.get_or_init(|| {
        let buf = Arc::new(Mutex::new(Vec::new()));
        let writer = LogWriter(buf.clone());
        let subscriber = tracing_subscriber::fmt()
            .with_ansi(false)
            .with_max_level(tracing::Level::DEBUG)
            .with_writer(move || writer.clone())
            .finish();
        let _ = tracing::subscriber::set_global_default(subscriber);
        buf
    })
    .clone()
}

/// Wait (bounded: 10 s) until the hub has `n` subscribers.
pub async fn wait_subscribers(hub: &LiveHub, n: usize) -> bool {
    for _ in 0..2000 {
        if hub.subscribers() == n {
            return true;
        }
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    false
}

/// An SSE event as read off the wire.
#[derive(Debug, Clone, PartialEq)]
pub struct WireEvent {
    pub name: String,
    pub data: String,
}

/// Incremental SSE parser (the `event:` and `data:` fields; comments skipped).
#[derive(Default)]
pub struct SseParser {
    buf: String,
    name: Option<String>,
    data: Vec<String>,
}

impl SseParser {
    pub fn feed(&mut self, text: &str) -> Vec<WireEvent> {
        self.buf.push_str(text);
        let mut out = Vec::new();
        while let Some(i) = self.buf.find('\n') {
            let line: String = self.buf.drain(..=i).collect();
            let line = line.trim_end_matches(['\n', '\r']);
            if line.is_empty() {
                if !self.data.is_empty() {
                    out.push(WireEvent {
                        name: self.name.take().unwrap_or_else(|| "message".into()),
                        data: self.data.join("\n"),
                    });
                }
                self.name = None;
                self.data.clear();
                continue;
            }
            if line.starts_with(':') {
                continue;
            }
            let (field, value) = line.split_once(':').unwrap_or((line, ""));
            let value = value.strip_prefix(' ').unwrap_or(value);
            match field {
                "event" => self.name = Some(value.to_string()),
                "data" => self.data.push(value.to_string()),
                _ => {}
            }
        }
        out
    }
}

/// Send `request` (raw HTTP/1.1, the path exactly as written) and read one response: its
/// status and body (bodies are small here; `Connection: close` is added).
pub async fn raw_request(addr: SocketAddr, method: &str, path: &str) -> (u16, String) {
    raw_request_to(addr, &addr.to_string(), method, path).await
}

/// [`raw_request`] with `host` as the `Host` header.
pub async fn raw_request_to(
    addr: SocketAddr,
    host: &str,
    method: &str,
    path: &str,
) -> (u16, String) {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let mut s = tokio::net::TcpStream::connect(addr)
        .await
        .unwrap_or_else(|e| panic!("connect: {e}"));
    let req = format!(
        "{method} {path} HTTP/1.1\r\nHost: {host}\r\nContent-Length: 0\r\nConnection: close\r\n\r\n"
    );
    s.write_all(req.as_bytes())
        .await
        .unwrap_or_else(|e| panic!("write: {e}"));
    let mut out = Vec::new();
    let _ = tokio::time::timeout(Duration::from_secs(10), s.read_to_end(&mut out)).await;
    let text = String::from_utf8_lossy(&out).into_owned();
    let status = text
        .split(' ')
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or(0);
    let body = text
        .split_once("\r\n\r\n")
        .map(|(_, b)| b.to_string())
        .unwrap_or_default();
    (status, body)
}
