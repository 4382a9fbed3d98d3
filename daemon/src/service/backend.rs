//! The web crate's capability traits over the server: [`StatusRead`] from the status snapshot
//! (never asking the rig), [`CampaignRead`] and [`RunRead`] from the database (ids resolved by
//! the store, files by the run's stored captures, never a path from the request), [`Control`]
//! through the jobs and the database's control requests, exactly as the CLI's, and
//! [`LiveFeed`] from the hub. Database work runs on tokio's blocking pool.

use std::path::Path;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use async_trait::async_trait;
use rig_web::live::AlarmSeverity;
use rig_web::{
    AccelExcerpt, AccelSample, ApiError, BalancePoint, Caller, CampaignDesign, CampaignDetail,
    CampaignRead, CampaignStart, CampaignSummary, Capture, ControlAction, Created, DeviceStatus,
    LiveEvent, LiveFeed, MotorStatus, PlannedRun, RatePoint, RunDetail, RunRead, RunSummary,
    RunTransition, Spectrum, Status, StatusRead, Stopped,
};
use tokio::sync::broadcast;

use super::jobs::{self, api_error, running_of, NewCampaign, Order, OPERATOR_STOP};
use super::live::live_spectrum;
use super::state::{device_state, lock};
use super::Service;
use crate::procedure::measure::{ACCEL_CAPTURE_KIND, ANALYSIS_KIND};
use crate::store::{CampaignStatus, ControlRequest, Store};
use rig_config::campaign::CampaignSpec;

/// How long a STOP waits for the runner to store the run before it answers, s (the router
/// gives up at [`rig_web::STOP_TIMEOUT_S`]).
const STOP_ACK_S: f64 = 3.0;

/// Seconds of acceleration in a run's excerpt.
const EXCERPT_S: f64 = 2.0;

/// Most bins of a run's spectrum.
const RUN_SPECTRUM_BINS: usize = 1024;

/// Run `f` on a store connection on the blocking pool.
async fn with_store<T: Send + 'static>(
    store: &Arc<Mutex<Store>>,
    f: impl FnOnce(&mut Store) -> Result<T, ApiError> + Send + 'static,
) -> Result<T, ApiError> {
    let store = Arc::clone(store);
    tokio::task::spawn_blocking(move || f(&mut lock(&store)))
        .await
        .map_err(|e| ApiError::internal(format!("database task failed: {e}")))?
}

fn store_err(e: crate::store::StoreError) -> ApiError {
    api_error(e)
}

/// The web's summary of a stored run (its `position` from 0, as the plan's: the store's
/// summary counts from 1, as the command line prints it).
fn run_summary(r: crate::store::RunSummary, flag_reasons: Option<&str>) -> RunSummary {
    RunSummary {
        id: r.id,
        campaign_id: r.campaign_id,
        position: r.position.saturating_sub(1),
        treatment: r.treatment,
        replicate: r.replicate,
        attempt: r.attempt,
        status: r.status,
        flagged: r.flagged,
        flag_reasons: flag_reasons
            .filter(|s| !s.is_empty())
            .map(|s| s.split("; ").map(str::to_string).collect())
            .unwrap_or_default(),
        mass_g: r.mass_g,
        started_unix_s: r.started_unix_s,
    }
}

/// Campaign `id`'s runs, with their flag reasons (from the export's table).
fn campaign_runs(store: &Store, id: i64) -> Result<Vec<RunSummary>, ApiError> {
    let table = store.export(id, false).map_err(store_err)?;
    let col = |name: &str| table.columns.iter().position(|c| c == name);
    let (run_col, flags_col) = (col("run_id"), col("flag_reasons"));
    let reasons: std::collections::HashMap<i64, String> = table
        .rows
        .iter()
        .filter_map(|row| {
            let run = row.get(run_col?)?.as_i64()?;
            let flags = row.get(flags_col?)?.as_str()?.to_string();
            Some((run, flags))
        })
        .collect();
    Ok(store
        .runs(Some(id))
        .map_err(store_err)?
        .into_iter()
        .map(|r| {
            let flags = reasons.get(&r.id).cloned();
            run_summary(r, flags.as_deref())
        })
        .collect())
}

/// The summary of campaign `id`: counts from the store; `completed` counts the planned runs
/// with a valid run or no attempts left (those the runner no longer offers).
fn campaign_summary(
    store: &Store,
    id: i64,
    eta_s: Option<f64>,
) -> Result<CampaignSummary, ApiError> {
    let row = store.campaign(id).map_err(store_err)?;
    let progress = store.progress(id).map_err(store_err)?;
    let max_attempts = CampaignSpec::from_toml(&row.spec_toml)
        .map(|s| s.procedure.max_attempts)
        .unwrap_or(1);
    let completed = store.planned_done(id, max_attempts).map_err(store_err)?;
    Ok(CampaignSummary {
        id,
        name: row.name,
        status: row.status,
        planned: progress.planned,
        completed,
        valid: progress.done,
        flagged: progress.flagged,
        eta_s: eta_s.filter(|_| row.status == CampaignStatus::Running),
    })
}

/// The stored file of kind `kind` of run `id`, read whole.
fn capture_file(store: &Store, id: i64, kind: &str) -> Result<Option<(String, Vec<u8>)>, ApiError> {
    let files = store.captures(id).map_err(store_err)?;
    let Some((_, path)) = files.into_iter().find(|(k, _)| k == kind) else {
        return Ok(None);
    };
    let bytes = std::fs::read(&path).map_err(|e| {
        ApiError::internal(format!("run {id}'s {kind} file {}: {e}", path.display()))
    })?;
    let name = Path::new(&path)
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| format!("run-{id}-{kind}"));
    Ok(Some((name, bytes)))
}

/// A run's capture on its uniform sample grid: (rate, x y z in m/s²).
fn run_series(store: &Store, id: i64) -> Result<(f64, Vec<[f64; 3]>), ApiError> {
    store.run_row(id).map_err(store_err)?;
    let Some((name, bytes)) = capture_file(store, id, ACCEL_CAPTURE_KIND)? else {
        return Err(ApiError::not_found(format!("run {id} has no capture")));
    };
    let cap = crate::capture::read_capture_bytes(&name, &bytes, &Default::default())
        .map_err(|e| ApiError::internal(format!("run {id}'s capture: {e}")))?;
    let record = cap.record;
    let rate = record.nominal_rate_hz.unwrap_or(200.0);
    let timeline = rig_analysis::timing::from_arrivals(&record).unwrap_or_else(|| {
        rig_analysis::Timeline::uniform(record.len(), rate, rig_analysis::RateSource::Nominal)
    });
    let series = rig_analysis::spectrum::uniform_series(&record, &timeline);
    let g = firmware_protocol::witmotion::STANDARD_GRAVITY_MS2;
    let samples = (0..series[0].len())
        .map(|i| [series[0][i] * g, series[1][i] * g, series[2][i] * g])
        .collect();
    Ok((timeline.rate_hz, samples))
}

#[async_trait]
impl StatusRead for Service {
    async fn status(&self) -> Result<Status, ApiError> {
        let s = self.live.snapshot();
        let (held, running) = {
            let slot = lock(&self.slot);
            match slot.as_ref() {
                Some(job) => (job.motor.is_some(), Some(running_of(&s, job))),
                None => (false, None),
            }
        };
        let accel_state = match s.accel.settings {
            Some(_) => device_state(true, s.accel.heard),
            None => rig_web::DeviceState::Disconnected,
        };
        let mut devices = vec![
            DeviceStatus {
                name: "accelerometer".into(),
                kind: "accelerometer".into(),
                state: accel_state,
                rate_hz: s.accel.settings.and(s.accel.rate_hz),
                bandwidth_hz: s.accel.settings.map(|x| x.bandwidth_hz),
                battery_v: s.accel.battery_v,
            },
            DeviceStatus {
                name: "balance".into(),
                kind: "balance".into(),
                state: device_state(held, s.balance.heard),
                rate_hz: if held { s.balance.rate_hz } else { None },
                bandwidth_hz: None,
                battery_v: None,
            },
            DeviceStatus {
                name: "motor".into(),
                kind: "motor".into(),
                state: device_state(held, held.then(std::time::Instant::now)),
                rate_hz: None,
                bandwidth_hz: None,
                battery_v: None,
            },
            DeviceStatus {
                name: "metering".into(),
                kind: "metering".into(),
                state: device_state(held, held.then(std::time::Instant::now)),
                rate_hz: None,
                bandwidth_hz: None,
                battery_v: None,
            },
        ];
        if self.rig.has_environment_sensor() {
            devices.push(DeviceStatus {
                name: "lab".into(),
                kind: "environment".into(),
                state: device_state(held, held.then(std::time::Instant::now)),
                rate_hz: None,
                bandwidth_hz: None,
                battery_v: None,
            });
        }
        Ok(Status {
            rig: self.rig.describe(),
            devices,
            motor: MotorStatus {
                target_rpm: s.motor.target_rpm,
                achieved_rpm: s.motor.achieved_rpm,
                duty: s.motor.duty,
            },
            running,
            version: env!("CARGO_PKG_VERSION").to_string(),
        })
    }
}

#[async_trait]
impl CampaignRead for Service {
    async fn campaigns(&self) -> Result<Vec<CampaignSummary>, ApiError> {
        let eta = self.running_eta();
        with_store(&self.reads, move |store| {
            let rows = store.campaigns().map_err(store_err)?;
            rows.iter()
                .map(|c| {
                    campaign_summary(
                        store,
                        c.id,
                        eta.filter(|(id, _)| *id == c.id).and_then(|e| e.1),
                    )
                })
                .collect()
        })
        .await
    }

    async fn campaign(&self, id: i64) -> Result<CampaignDetail, ApiError> {
        let eta = self
            .running_eta()
            .filter(|(c, _)| *c == id)
            .and_then(|e| e.1);
        with_store(&self.reads, move |store| {
            let summary = campaign_summary(store, id, eta)?;
            let order = store
                .planned(id)
                .map_err(store_err)?
                .into_iter()
                .map(|p| PlannedRun {
                    position: p.position,
                    treatment: p.treatment,
                    replicate: p.replicate,
                })
                .collect();
            let runs = campaign_runs(store, id)?;
            Ok(CampaignDetail {
                summary,
                order,
                runs,
            })
        })
        .await
    }

    async fn campaign_stats(&self, id: i64) -> Result<serde_json::Value, ApiError> {
        with_store(&self.reads, move |store| {
            let pairs = crate::campaign::report::ordered_masses(store, id).map_err(store_err)?;
            let report = rig_stats::analyze_pairs(&pairs).map_err(|e| {
                ApiError::unprocessable(format!("campaign {id}: no statistics yet: {e}"))
            })?;
            // The JSON of `rigd stats --campaign ID --json`, verdict line included.
            Ok(crate::campaign::report::report_json(&report))
        })
        .await
    }

    async fn campaign_twin(&self, id: i64) -> Result<serde_json::Value, ApiError> {
        let alongside = self.twins.status(id);
        with_store(&self.reads, move |store| {
            use crate::campaign::twin as campaign_twin;
            store.campaign(id).map_err(store_err)?;
            let c = campaign_twin::comparisons(store, id).map_err(store_err)?;
            let f = campaign_twin::failures(store, id).map_err(store_err)?;
            // The `twin` member of `rigd campaign --json`'s report, and where the twin
            // alongside stands.
            let mut v = campaign_twin::report_json(&c, &f);
            v["alongside"] = serde_json::to_value(alongside)
                .map_err(|e| ApiError::internal(format!("twin status: {e}")))?;
            Ok(v)
        })
        .await
    }

    async fn campaign_csv(&self, id: i64) -> Result<String, ApiError> {
        with_store(&self.reads, move |store| {
            let table = store.export(id, false).map_err(store_err)?;
            let bytes = crate::cli::export::to_csv(&table)
                .map_err(|e| ApiError::internal(format!("CSV: {e}")))?;
            String::from_utf8(bytes).map_err(|e| ApiError::internal(format!("CSV: {e}")))
        })
        .await
    }
}

#[async_trait]
impl RunRead for Service {
    async fn runs(&self, campaign: Option<i64>) -> Result<Vec<RunSummary>, ApiError> {
        with_store(&self.reads, move |store| {
            let ids: Vec<i64> = match campaign {
                Some(id) => {
                    store.campaign(id).map_err(store_err)?;
                    vec![id]
                }
                None => store
                    .campaigns()
                    .map_err(store_err)?
                    .into_iter()
                    .map(|c| c.id)
                    .collect(),
            };
            let mut all = Vec::new();
            for id in ids {
                all.extend(campaign_runs(store, id)?);
            }
            all.sort_by_key(|r| std::cmp::Reverse(r.id));
            Ok(all)
        })
        .await
    }

    async fn run(&self, id: i64) -> Result<RunDetail, ApiError> {
        with_store(&self.reads, move |store| {
            let table = store.run_row(id).map_err(store_err)?;
            let row = table.rows.first().cloned().unwrap_or_default();
            let mut metadata: serde_json::Map<String, serde_json::Value> =
                table.columns.iter().cloned().zip(row).collect();
            // Where the files lie on the server is no reader's business: they are served by id.
            metadata.remove("captures");
            let campaign_id = metadata
                .get("campaign_id")
                .and_then(serde_json::Value::as_i64)
                .ok_or_else(|| ApiError::internal(format!("run {id} has no campaign")))?;
            let summary = campaign_runs(store, campaign_id)?
                .into_iter()
                .find(|r| r.id == id)
                .ok_or_else(|| ApiError::not_found(format!("no run {id}")))?;
            let transitions = store
                .transitions(id)
                .map_err(store_err)?
                .into_iter()
                .map(|t| RunTransition {
                    seq: t.seq,
                    from: t.from,
                    to: t.to,
                    t_unix_s: t.t_unix_s,
                    reason: t.reason,
                })
                .collect();
            let analysis = capture_file(store, id, ANALYSIS_KIND)?
                .and_then(|(_, bytes)| serde_json::from_slice(&bytes).ok());
            let has_capture = store
                .captures(id)
                .map_err(store_err)?
                .iter()
                .any(|(k, _)| k == ACCEL_CAPTURE_KIND);
            Ok(RunDetail {
                summary,
                metadata,
                transitions,
                analysis,
                has_capture,
            })
        })
        .await
    }

    async fn run_capture(&self, id: i64) -> Result<Capture, ApiError> {
        with_store(&self.reads, move |store| {
            store.run_row(id).map_err(store_err)?;
            match capture_file(store, id, ACCEL_CAPTURE_KIND)? {
                Some((file_name, bytes)) => Ok(Capture { file_name, bytes }),
                None => Err(ApiError::not_found(format!("run {id} has no capture"))),
            }
        })
        .await
    }

    async fn run_balance(&self, id: i64) -> Result<Vec<BalancePoint>, ApiError> {
        with_store(&self.reads, move |store| {
            store.run_row(id).map_err(store_err)?;
            Ok(store
                .balance_series(id)
                .map_err(store_err)?
                .into_iter()
                .map(|b| BalancePoint {
                    t_unix_s: b.t_unix_s,
                    mass_g: b.mass_g,
                    stable: b.stable,
                })
                .collect())
        })
        .await
    }

    async fn run_rate_curve(&self, id: i64) -> Result<Vec<RatePoint>, ApiError> {
        with_store(&self.reads, move |store| {
            store.run_row(id).map_err(store_err)?;
            Ok(store
                .rate_curve(id)
                .map_err(store_err)?
                .into_iter()
                .map(|p| RatePoint {
                    t_s: p.t_s,
                    rate_g_per_s: p.rate_g_per_s,
                })
                .collect())
        })
        .await
    }

    async fn run_accel(&self, id: i64) -> Result<AccelExcerpt, ApiError> {
        with_store(&self.reads, move |store| {
            let (rate, samples) = run_series(store, id)?;
            // Two seconds from the middle of the collection.
            let n = ((EXCERPT_S * rate) as usize).min(samples.len());
            let from = (samples.len() - n) / 2;
            Ok(AccelExcerpt {
                rate_hz: Some(rate),
                samples: samples[from..from + n]
                    .iter()
                    .enumerate()
                    .map(|(i, a)| AccelSample {
                        t_s: (from + i) as f64 / rate,
                        accel_m_s2: *a,
                    })
                    .collect(),
            })
        })
        .await
    }

    async fn run_spectrum(&self, id: i64) -> Result<Spectrum, ApiError> {
        with_store(&self.reads, move |store| {
            let (rate, samples) = run_series(store, id)?;
            let sp = live_spectrum(&samples, rate, 0.0).ok_or_else(|| {
                ApiError::unprocessable(format!("run {id}'s capture is too short for a spectrum"))
            })?;
            Ok(rig_web::live::downsample_spectrum(&sp, RUN_SPECTRUM_BINS))
        })
        .await
    }
}

#[async_trait]
impl rig_web::Control for Service {
    async fn start_campaign(
        &self,
        start: CampaignStart,
        caller: &Caller,
    ) -> Result<Created, ApiError> {
        if !self.rig.runs_campaigns() {
            return Err(ApiError::unprocessable(format!(
                "campaigns run on sim, sim-factorial or hardware; this server replays ({})",
                self.rig.describe()
            )));
        }
        let mut new = self.design(start.design)?;
        if start.twin {
            // What the model does not cover is bad input, as a speed the motor cannot run.
            let settings = self.rig.twin_settings().clone();
            settings
                .check(&new.campaign.treatments, new.campaign.procedure.collect_s)
                .map_err(|e| ApiError::invalid("twin", e.to_string()))?;
            new.twin = Some(settings);
        }
        tracing::info!(who = %caller, name = %new.campaign.name, runs = new.plan.len(), seed = new.seed, "starting a campaign");
        let id = jobs::start(&self.jobs(), Order::Start(Box::new(new))).await?;
        tracing::info!(who = %caller, campaign_id = id, "campaign started");
        Ok(Created { id })
    }

    async fn control(
        &self,
        id: i64,
        action: ControlAction,
        caller: &Caller,
    ) -> Result<String, ApiError> {
        if action == ControlAction::Resume {
            with_store(&self.reads, move |store| {
                store.campaign(id).map_err(store_err)
            })
            .await?;
            jobs::start(&self.jobs(), Order::Resume(id)).await?;
            tracing::info!(who = %caller, campaign_id = id, "campaign resumed");
            return Ok(format!("campaign {id} resumed"));
        }
        let request = match action {
            ControlAction::Pause => ControlRequest::PauseAfterRun,
            ControlAction::PauseNow => ControlRequest::PauseNow,
            ControlAction::Abort => ControlRequest::Abort,
            ControlAction::ConfirmLoad => ControlRequest::ConfirmLoad,
            _ => return Err(ApiError::not_found(format!("no campaign action {action}"))),
        };
        let mine = {
            let slot = lock(&self.slot);
            slot.as_ref().is_some_and(|j| j.campaign_id == Some(id))
        };
        if mine && action == ControlAction::ConfirmLoad {
            let prompt = self.live.snapshot().running.is_some_and(|r| r.prompt_open);
            if !prompt {
                return Err(ApiError::unprocessable(format!(
                    "campaign {id} is not waiting for a load"
                )));
            }
        }
        let message = with_store(&self.writes, move |store| {
            let row = store.campaign(id).map_err(store_err)?;
            if mine || row.status == CampaignStatus::Running {
                store.request(id, request).map_err(store_err)?;
                let whose = if mine { "" } else { " (its runner is another process)" };
                return Ok(match request {
                    ControlRequest::PauseAfterRun => {
                        format!("campaign {id} pauses after its current run{whose}")
                    }
                    ControlRequest::PauseNow => format!(
                        "campaign {id}: the current run is aborted (motor first) and repeated on resume; pausing{whose}"
                    ),
                    ControlRequest::Abort => {
                        format!("campaign {id} is being aborted (motor first){whose}")
                    }
                    ControlRequest::ConfirmLoad => format!("campaign {id}: load confirmed{whose}"),
                });
            }
            match (request, row.status) {
                (ControlRequest::Abort, s) if !s.is_finished() => {
                    store
                        .set_status(id, CampaignStatus::Aborted, Some("aborted over the API"))
                        .map_err(store_err)?;
                    Ok(format!("campaign {id} aborted (it was {s})"))
                }
                (_, s) => Err(ApiError::unprocessable(format!(
                    "campaign {id} is {s}: nothing to {action}"
                ))),
            }
        })
        .await?;
        tracing::info!(who = %caller, campaign_id = id, action = %action, %message, "control request done");
        Ok(message)
    }

    async fn stop_motor(&self, caller: &Caller) -> Result<Stopped, ApiError> {
        // Motor first: the stopper is synchronous and the hold keeps a ramp in flight from
        // starting it again. Nothing before this waits (the slot's lock is only ever held for
        // a few instructions).
        let job = {
            let slot = lock(&self.slot);
            slot.as_ref().map(|job| {
                job.stop.set(OPERATOR_STOP);
                if let Some(m) = &job.motor {
                    m.stop_and_hold();
                }
                (job.campaign_id, job.ended.clone())
            })
        };
        self.live.update(|s| {
            s.motor.target_rpm = 0.0;
            s.motor.duty = 0.0;
            s.motor.achieved_rpm = None;
        });
        tracing::warn!(who = %caller, "STOP: motor stopped");
        let Some((campaign_id, mut ended)) = job else {
            return Ok(Stopped {
                run_aborted: None,
                campaign_paused: None,
                message: "motor stopped; nothing was running".into(),
            });
        };
        self.live.alarm(
            AlarmSeverity::Fault,
            "motor",
            &format!("STOP by {caller}: motor stopped"),
        );
        let wait = Duration::from_secs_f64(STOP_ACK_S);
        let end = tokio::time::timeout(wait, ended.wait_for(Option::is_some))
            .await
            .ok()
            .and_then(|r| r.ok().and_then(|e| e.clone()));
        Ok(match end {
            Some(end) => Stopped {
                run_aborted: end.stopped_run,
                campaign_paused: end.campaign_id.filter(|_| end.paused),
                message: match (end.stopped_run, end.campaign_id) {
                    (Some(run), Some(c)) => format!(
                        "motor stopped; run {run} stored aborted ({OPERATOR_STOP}), campaign {c} paused: resume or abort it"
                    ),
                    (None, Some(c)) => format!("motor stopped; campaign {c} {}", end.outcome),
                    _ => format!("motor stopped; {}", end.outcome),
                },
            },
            None => Stopped {
                run_aborted: self.live.snapshot().running.and_then(|r| r.run_id),
                campaign_paused: campaign_id,
                message: "motor stopped; the run is being stored as aborted".into(),
            },
        })
    }
}

impl LiveFeed for Service {
    fn subscribe(&self) -> broadcast::Receiver<Arc<LiveEvent>> {
        self.live.hub().subscribe()
    }
}

impl Service {
    /// The running campaign's id and ETA.
    fn running_eta(&self) -> Option<(i64, Option<f64>)> {
        let r = self.live.snapshot().running?;
        Some((r.campaign_id?, r.eta_s))
    }

    /// A start request's design, read and checked as `rigd campaign` does, planned.
    fn design(&self, design: CampaignDesign) -> Result<NewCampaign, ApiError> {
        let study = matches!(&design, CampaignDesign::Keys(k) if k.is_empty());
        let mut spec: CampaignSpec = match design {
            CampaignDesign::Keys(keys) => {
                serde_path_to_error::deserialize(serde_json::Value::Object(keys)).map_err(|e| {
                    let path = e.path().to_string();
                    let inner = e.into_inner();
                    if path == "." || path.is_empty() {
                        ApiError::bad_request(format!("campaign design: {inner}"))
                    } else {
                        ApiError::invalid(path.clone(), format!("{path}: {inner}"))
                    }
                })?
            }
            CampaignDesign::Toml(text) => CampaignSpec::from_toml(&text)
                .map_err(|e| ApiError::invalid("toml", e.to_string()))?,
        };
        let campaign = spec.validate().map_err(|e| match e.key() {
            Some(key) => ApiError::invalid(key.to_string(), e.to_string()),
            None => ApiError::bad_request(e.to_string()),
        })?;
        self.rig
            .check_speeds(&campaign)
            .map_err(|(field, message)| ApiError::invalid(field, message))?;
        let seed = campaign.seed.unwrap_or_else(clock_seed);
        spec.seed = Some(seed);
        if spec.name.is_none() {
            spec.name = Some(if study { "study-replication" } else { "custom" }.into());
        }
        let campaign = spec
            .validate()
            .map_err(|e| ApiError::bad_request(e.to_string()))?;
        let spec_toml = spec
            .to_toml()
            .map_err(|e| ApiError::internal(format!("campaign TOML: {e}")))?;
        let plan = campaign.plan(seed);
        Ok(NewCampaign {
            campaign,
            spec_toml,
            seed,
            plan,
            twin: None,
        })
    }
}

fn clock_seed() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64 ^ u64::from(std::process::id()).rotate_left(32))
        .unwrap_or(1)
}
