//! Campaign jobs: one at a time, each on a thread of its own that builds the bench, owns it and
//! the store's connections, and runs the CLI's runner ([`run_campaign_with`]: the same state machine,
//! the same database, the same crash recovery). [`start`] reserves the slot (a second start is
//! 409, saying what runs), spawns the thread and answers once the campaign is stored (or the
//! resume checked); the campaign then runs on.
//!
//! The runner's parts: control requests come through the database, as from `rigd campaign
//! pause|abort|confirm-load` (so the CLI's commands work on a campaign the server runs, and the
//! API's on one the CLI runs); [`JobControl`] adds the operator's STOP ([`Control::stopped`]);
//! the load prompt ([`WebOperator`]) is a live `prompt` event answered by a `confirm-load`
//! request; [`WebProgress`] publishes each state change and keeps the status snapshot.
//!
//! A campaign started with `"twin": true` (or resumed after one was) gets the twin alongside
//! ([`crate::campaign::twin`]), started once the campaign is stored and held in
//! [`Twins`] beyond the job: the runner then refits the arch alarm's model to the twin's
//! predictions as they arrive ([`crate::campaign::RunnerOptions::twin_refit`]); when the runner
//! returns the twin finishes what is due in the background, except after a shutdown signal,
//! which cancels it (a resume runs it again).

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use rig_config::campaign::{Campaign, LoadDetection, PlannedRun};
use rig_web::live::AlarmSeverity;
use rig_web::{ApiError, Running};
use tokio::sync::{oneshot, watch};

use super::live::Live;
use super::rig::RigSpec;
use super::state::{lock, Job, JobEnd, MotorHandles, RunningNow, StopFlag};
use super::twins::Twins;
use crate::campaign::twin::{self as campaign_twin, TwinSettings};
use crate::campaign::{run_campaign_with, CampaignOutcome, CampaignProgress, Control, RunnerParts};
use crate::procedure::arch::ArchAlarm;
use crate::procedure::bench::{Bench, Operator, OperatorAnswer};
use crate::procedure::driver::ReplicateProgress;
use crate::procedure::machine::State;
use crate::procedure::rig_bench::RigBench;
use crate::shutdown::{Shutdown, Signal};
use crate::store::{ControlRequest, PlannedRow, Store, StoreError};

/// The reason a STOP stores with the run it aborts.
pub const OPERATOR_STOP: &str = "operator stop";

/// What a job needs of the server.
#[derive(Clone)]
pub struct Context {
    /// The rig.
    pub rig: RigSpec,
    /// The database.
    pub db_path: PathBuf,
    /// The live side.
    pub live: Arc<Live>,
    /// The one slot.
    pub slot: Arc<Mutex<Option<Job>>>,
    /// The process's shutdown (SIGTERM, SIGINT).
    pub shutdown: Shutdown,
    /// The twins alongside campaigns.
    pub twins: Arc<Twins>,
}

/// A new campaign, validated and planned.
#[derive(Debug, Clone)]
pub struct NewCampaign {
    /// The design.
    pub campaign: Campaign,
    /// Its TOML as stored (seed included).
    pub spec_toml: String,
    /// The seed of the order and of the simulated rig.
    pub seed: u64,
    /// The run order.
    pub plan: Vec<PlannedRun>,
    /// The twin to run alongside (`"twin": true`), its settings checked against the
    /// treatments.
    pub twin: Option<TwinSettings>,
}

/// What a job does.
#[derive(Debug, Clone)]
pub enum Order {
    /// Store and run a new campaign.
    Start(Box<NewCampaign>),
    /// Go on with a stored one.
    Resume(i64),
}

/// What runs, as a 409 says it.
pub fn running_of(snapshot: &super::state::Snapshot, job: &Job) -> Running {
    match &snapshot.running {
        Some(r) => Running {
            campaign_id: r.campaign_id.or(job.campaign_id),
            run_id: r.run_id,
            state: r.state.clone(),
            state_remaining_s: r
                .deadline_unix_s
                .map(|d| (d - snapshot.bench_now_s()).max(0.0)),
        },
        None => Running {
            campaign_id: job.campaign_id,
            run_id: None,
            state: "starting".into(),
            state_remaining_s: None,
        },
    }
}

/// A store error as the API says it.
pub fn api_error(e: StoreError) -> ApiError {
    match e {
        StoreError::NoCampaign(id) => ApiError::not_found(format!("no campaign {id}")),
        StoreError::NoRun(id) => ApiError::not_found(format!("no run {id}")),
        e @ StoreError::CampaignBusy { .. } => ApiError::conflict(e.to_string(), None),
        e @ StoreError::Locked { .. } => ApiError::unavailable(e.to_string()),
        e => ApiError::internal(e.to_string()),
    }
}

/// How long a start waits for a job that is only stopping its bench (its campaign paused or
/// done) to leave the slot.
const LEAVING: Duration = Duration::from_secs(3);

/// Start a job (see the module docs); answers the campaign's id once it is set up.
pub async fn start(ctx: &Context, order: Order) -> Result<i64, ApiError> {
    // A job whose runner has returned is leaving: wait for it rather than refuse.
    let leaving = lock(&ctx.slot)
        .as_ref()
        .filter(|j| j.finishing.load(Ordering::SeqCst))
        .map(|j| j.ended.clone());
    if let Some(mut ended) = leaving {
        let _ = tokio::time::timeout(LEAVING, ended.wait_for(Option::is_some)).await;
    }
    let (ready_tx, ready_rx) = oneshot::channel();
    let (end_tx, end_rx) = watch::channel(None);
    let stop = StopFlag::default();
    let finishing = Arc::new(AtomicBool::new(false));
    {
        let mut slot = lock(&ctx.slot);
        if let Some(job) = slot.as_ref() {
            let running = running_of(&ctx.live.snapshot(), job);
            return Err(ApiError::conflict(
                format!("{running} is running: one campaign at a time"),
                Some(running),
            ));
        }
        let campaign_id = match &order {
            Order::Resume(id) => Some(*id),
            Order::Start(_) => None,
        };
        *slot = Some(Job {
            campaign_id,
            stop: stop.clone(),
            motor: None,
            ended: end_rx,
            finishing: Arc::clone(&finishing),
            started: Instant::now(),
        });
        ctx.live.update(|s| {
            s.running = Some(RunningNow {
                campaign_id,
                run_id: None,
                treatment: None,
                state: "starting".into(),
                deadline_unix_s: None,
                prompt_open: false,
                eta_s: None,
            })
        });
    }
    let job_ctx = ctx.clone();
    let spawned = std::thread::Builder::new()
        .name("rigd-campaign".into())
        .spawn(move || run_job(job_ctx, order, stop, finishing, ready_tx, end_tx));
    if let Err(e) = spawned {
        *lock(&ctx.slot) = None;
        ctx.live.update(|s| s.running = None);
        return Err(ApiError::internal(format!(
            "cannot start the campaign's thread: {e}"
        )));
    }
    match ready_rx.await {
        Ok(r) => r,
        Err(_) => Err(ApiError::internal(
            "the campaign's thread ended before the campaign was set up (it is logged)",
        )),
    }
}

/// The bench and the connections a set-up job runs with.
struct SetUp {
    id: i64,
    bench: RigBench,
    store: Store,
    control_db: Store,
    operator_db: Store,
    twin: Option<TwinSettings>,
}

fn set_up(ctx: &Context, order: &Order) -> Result<SetUp, ApiError> {
    let open = || Store::open(&ctx.db_path).map_err(api_error);
    let unavailable = |e: String| ApiError::unavailable(format!("the rig cannot start: {e}"));
    match order {
        Order::Start(new) => {
            let bench = ctx.rig.bench(new.seed).map_err(unavailable)?;
            check_load_detection(&bench, &new.campaign)?;
            let mut store = open()?;
            let id = store
                .create_campaign(
                    &new.campaign,
                    &new.spec_toml,
                    new.seed,
                    &bench.describe(),
                    ctx.rig.choice.name(),
                    &new.plan,
                )
                .map_err(api_error)?;
            Ok(SetUp {
                id,
                bench,
                store,
                control_db: open()?,
                operator_db: open()?,
                twin: new.twin.clone(),
            })
        }
        Order::Resume(id) => {
            let id = *id;
            let mut store = open()?;
            let row = store.campaign(id).map_err(api_error)?;
            if row.status.is_finished() {
                return Err(ApiError::unprocessable(format!(
                    "campaign {id} is {}: nothing to resume",
                    row.status
                )));
            }
            if !ctx.rig.same_rig(&row.rig_kind) {
                return Err(ApiError::unprocessable(format!(
                    "campaign {id} ran on rig {}; this server drives {} (resume it there, or with rigd campaign resume)",
                    row.rig_kind,
                    ctx.rig.choice.name()
                )));
            }
            let campaign = rig_config::campaign::CampaignSpec::from_toml(&row.spec_toml)
                .and_then(|s| s.validate())
                .map_err(|e| ApiError::unprocessable(format!("stored campaign {id}: {e}")))?;
            // A campaign that ran with the twin goes on with it.
            let twin = if campaign_twin::ran_with_twin(&store, id).map_err(api_error)? {
                let settings = ctx.rig.twin_settings().clone();
                settings
                    .check(&campaign.treatments, campaign.procedure.collect_s)
                    .map_err(|e| ApiError::unprocessable(format!("campaign {id}'s twin: {e}")))?;
                Some(settings)
            } else {
                None
            };
            let bench = ctx.rig.bench(row.seed).map_err(unavailable)?;
            check_load_detection(&bench, &campaign)?;
            // Take it over now, so that a campaign another process runs is a 409 here.
            store.claim(id).map_err(api_error)?;
            Ok(SetUp {
                id,
                bench,
                store,
                control_db: open()?,
                operator_db: open()?,
                twin,
            })
        }
    }
}

/// `procedure.load = "load-cell"` needs a rig with a hopper load cell.
fn check_load_detection(bench: &RigBench, campaign: &Campaign) -> Result<(), ApiError> {
    if campaign.procedure.load == LoadDetection::LoadCell && !bench.has_hopper_load_cell() {
        return Err(ApiError::invalid(
            "procedure.load",
            format!(
                "procedure.load: \"load-cell\" needs a hopper load cell, and rig {} has none (use load = \"confirm\")",
                bench.describe()
            ),
        ));
    }
    Ok(())
}

fn run_job(
    ctx: Context,
    order: Order,
    stop: StopFlag,
    finishing: Arc<AtomicBool>,
    ready: oneshot::Sender<Result<i64, ApiError>>,
    ended: watch::Sender<Option<JobEnd>>,
) {
    let what = match &order {
        Order::Start(_) => "start",
        Order::Resume(_) => "resume",
    };
    let SetUp {
        id,
        mut bench,
        mut store,
        mut control_db,
        operator_db,
        twin,
    } = match set_up(&ctx, &order) {
        Ok(s) => s,
        Err(e) => {
            tracing::warn!(what, error = %e, "campaign not started");
            *lock(&ctx.slot) = None;
            ctx.live.update(|s| s.running = None);
            let _ = ended.send(Some(JobEnd {
                campaign_id: None,
                outcome: e.to_string(),
                paused: false,
                stopped_run: None,
            }));
            let _ = ready.send(Err(e));
            return;
        }
    };
    bench.set_tap(Arc::clone(&ctx.live) as Arc<dyn crate::procedure::tap::BenchTap>);
    let handles = MotorHandles {
        stopper: bench.stopper(),
        hold: bench.motor_hold(),
    };
    if stop.get().is_some() {
        // STOP came while the bench was being built.
        handles.stop_and_hold();
    }
    {
        let mut slot = lock(&ctx.slot);
        if let Some(job) = slot.as_mut() {
            job.campaign_id = Some(id);
            job.motor = Some(handles);
        }
    }
    ctx.live.update(|s| {
        if let Some(r) = s.running.as_mut() {
            r.campaign_id = Some(id);
        }
    });
    tracing::info!(campaign_id = id, what, rig = %bench.describe(), "campaign running");
    let with_twin = start_twin(&ctx, id, twin);
    let _ = ready.send(Ok(id));

    let mut control = JobControl {
        stop: stop.clone(),
        shutdown: ctx.shutdown.clone(),
    };
    let mut operator = WebOperator {
        db: operator_db,
        campaign_id: id,
        live: Arc::clone(&ctx.live),
        stop: stop.clone(),
        shutdown: ctx.shutdown.clone(),
        run_id: None,
    };
    let mut progress = WebProgress::new(Arc::clone(&ctx.live), id);
    let result = run_campaign_with(
        &mut store,
        &mut control_db,
        id,
        RunnerParts {
            bench: &mut bench,
            operator: &mut operator,
            control: &mut control,
            progress: &mut progress,
        },
        &ctx.rig.runner_options(with_twin),
    );
    finishing.store(true, Ordering::SeqCst);
    // The runner stopped the drives; read the motor back before the bench goes (its drop
    // stops the motor once more).
    let duty = bench.motor_duty();
    drop(bench);
    let (outcome, paused) = match &result {
        Ok(CampaignOutcome::Completed) => ("completed".to_string(), false),
        Ok(CampaignOutcome::Paused(note)) => (format!("paused: {note}"), true),
        Ok(CampaignOutcome::Interrupted(i)) => {
            let run = i
                .run_id
                .map(|r| format!("; run {r} stored interrupted, to be repeated"))
                .unwrap_or_default();
            let stop = match &i.motor_stop {
                Ok(()) => String::new(),
                Err(e) => format!("; the motor's stop was not confirmed: {e}"),
            };
            (format!("paused by {}{run}{stop}", i.signal), true)
        }
        Ok(CampaignOutcome::Aborted(note)) => (format!("aborted: {note}"), false),
        Err(e) => (format!("failed: {e}"), false),
    };
    match &duty {
        Ok(d) => {
            tracing::info!(campaign_id = id, outcome = %outcome, motor_duty = *d, "campaign runner ended; motor stopped, duty read back")
        }
        Err(e) => {
            tracing::error!(campaign_id = id, outcome = %outcome, error = %e, "campaign runner ended; the motor's duty could not be read back")
        }
    }
    if let Err(e) = &result {
        ctx.live.alarm(
            AlarmSeverity::Fault,
            "procedure",
            &format!("campaign {id}: {e}"),
        );
    }
    let stopped_run = stop
        .get()
        .and_then(|reason| stopped_run(&store, id, &reason));
    ctx.live.idle(duty.unwrap_or(0.0));
    if with_twin {
        if matches!(result, Ok(CampaignOutcome::Interrupted(_))) {
            // A shutdown signal: what the twin had not stored is run again by a resume. Not
            // waited for: the shutdown waits for this job.
            ctx.twins.cancel(id);
            tracing::info!(campaign_id = id, "twin cancelled");
        } else {
            ctx.twins.campaign_ended(id);
            tracing::info!(
                campaign_id = id,
                "the twin finishes its predictions in the background"
            );
        }
    }
    *lock(&ctx.slot) = None;
    let _ = ended.send(Some(JobEnd {
        campaign_id: Some(id),
        outcome,
        paused: paused || stopped_run.is_some(),
        stopped_run,
    }));
}

/// Start the twin of campaign `id` (an earlier one of a resumed campaign cancelled first) and
/// hold it in the server's [`Twins`]: whether it started (a database that cannot be opened is
/// a fault on the live stream, and the campaign runs without it).
fn start_twin(ctx: &Context, id: i64, settings: Option<TwinSettings>) -> bool {
    let Some(settings) = settings else {
        return false;
    };
    drop(ctx.twins.take(id));
    match campaign_twin::start(&ctx.db_path, id, settings) {
        Ok(twin) => {
            drop(ctx.twins.hold(id, twin));
            tracing::info!(campaign_id = id, "the twin runs alongside");
            true
        }
        Err(e) => {
            tracing::error!(campaign_id = id, error = %e, "the twin did not start");
            ctx.live.alarm(
                AlarmSeverity::Fault,
                "twin",
                &format!("campaign {id}: the twin did not start: {e}"),
            );
            false
        }
    }
}

/// The run of campaign `id` that a STOP aborted (its last run, if stored aborted with it).
fn stopped_run(store: &Store, id: i64, reason: &str) -> Option<i64> {
    let last = store.runs(Some(id)).ok()?.into_iter().last()?;
    let row = store.run_row(last.id).ok()?;
    let col = row.columns.iter().position(|c| c == "abort_reason")?;
    let stored = row.rows.first()?.get(col)?.as_str()?.to_string();
    (last.status == "aborted" && stored == reason).then_some(last.id)
}

/// The runner's control: requests come through the database; this adds the STOP and the
/// process's shutdown signal.
pub struct JobControl {
    stop: StopFlag,
    shutdown: Shutdown,
}

impl Control for JobControl {
    fn poll(&mut self) -> Option<ControlRequest> {
        None
    }

    fn shutdown_signal(&mut self) -> Option<Signal> {
        self.shutdown.requested()
    }

    fn stopped(&mut self) -> Option<String> {
        self.stop.get()
    }
}

/// The load prompt on the dashboard: a `prompt` event, answered by a `confirm-load` request in
/// the database (`POST .../confirm-load`, or `rigd campaign confirm-load`); a pause or abort
/// request, the STOP or a shutdown signal answers it with an abort of the (not yet started) run, and the
/// request is left for the runner to act on between runs.
pub struct WebOperator {
    db: Store,
    campaign_id: i64,
    live: Arc<Live>,
    stop: StopFlag,
    shutdown: Shutdown,
    run_id: Option<i64>,
}

impl WebOperator {
    fn wait(&mut self, since_unix_s: f64) -> Result<OperatorAnswer, StoreError> {
        let id = self.campaign_id;
        loop {
            if let Some(signal) = self.shutdown.requested() {
                return Ok(OperatorAnswer::Abort(signal.reason()));
            }
            if let Some(reason) = self.stop.get() {
                return Ok(OperatorAnswer::Abort(reason));
            }
            if self.db.take_load_confirmation(id, since_unix_s)? {
                tracing::info!(campaign_id = id, "load confirmed");
                return Ok(OperatorAnswer::Loaded);
            }
            if let Some(r) = self.db.pending_request(id)? {
                return Ok(OperatorAnswer::Abort(format!(
                    "{} at the load prompt (nothing run; the replicate is repeated)",
                    r.as_str()
                )));
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }
}

impl Operator for WebOperator {
    fn confirm_load(&mut self, charge_kg: f64, what: &str) -> OperatorAnswer {
        let since = crate::clock::unix_now_s();
        self.run_id = self.live.snapshot().running.and_then(|r| r.run_id);
        tracing::info!(
            campaign_id = self.campaign_id,
            what,
            "waiting for the operator to load the hopper"
        );
        self.live
            .prompt(self.campaign_id, self.run_id, charge_kg, true);
        let answer = match self.wait(since) {
            Ok(a) => a,
            Err(e) => OperatorAnswer::Abort(format!("load prompt: {e}")),
        };
        self.live
            .prompt(self.campaign_id, self.run_id, charge_kg, false);
        answer
    }

    fn announce_load(&mut self, charge_kg: f64, what: &str) {
        tracing::info!(
            campaign_id = self.campaign_id,
            what,
            charge_kg,
            "load the hopper: its load cell detects the load"
        );
    }
}

/// Publishes the runner's progress and keeps the status snapshot.
pub struct WebProgress {
    live: Arc<Live>,
    campaign_id: i64,
    run_id: Option<i64>,
    treatment: Option<String>,
    state: Option<State>,
    planned: u32,
    done: u32,
    finished_here: u32,
    started: Instant,
}

impl WebProgress {
    fn new(live: Arc<Live>, campaign_id: i64) -> Self {
        Self {
            live,
            campaign_id,
            run_id: None,
            treatment: None,
            state: None,
            planned: 0,
            done: 0,
            finished_here: 0,
            started: Instant::now(),
        }
    }

    /// Wall time per run in this job × the planned runs still to do.
    fn eta_s(&self) -> Option<f64> {
        (self.finished_here > 0).then(|| {
            let per_run = self.started.elapsed().as_secs_f64() / f64::from(self.finished_here);
            per_run * f64::from(self.planned.saturating_sub(self.done))
        })
    }
}

impl CampaignProgress for WebProgress {
    fn start(&mut self, planned: u32, done: u32) {
        self.planned = planned;
        self.done = done;
        self.live.enter_state(
            Some(self.campaign_id),
            None,
            None,
            None,
            "between-runs",
            None,
            None,
        );
    }

    fn run_started(&mut self, planned: &PlannedRow, attempt: u32, run_id: i64) {
        self.run_id = Some(run_id);
        self.treatment = Some(planned.treatment.clone());
        self.state = None;
        tracing::info!(
            campaign_id = self.campaign_id,
            run_id,
            position = planned.position,
            treatment = %planned.treatment,
            replicate = planned.replicate,
            attempt,
            "run started"
        );
    }

    fn replicate(&mut self, p: ReplicateProgress) {
        if self.state == Some(p.state) {
            self.live.remaining(p.remaining_s);
            return;
        }
        let from = self.state.map(State::as_str);
        self.state = Some(p.state);
        self.live.enter_state(
            Some(self.campaign_id),
            self.run_id,
            self.treatment.as_deref(),
            from,
            p.state.as_str(),
            p.remaining_s,
            None,
        );
    }

    fn alarm(&mut self, run_id: i64, alarm: &ArchAlarm) {
        // On the live stream's clock (the alarm's own t_s is the run's).
        let message = alarm.message();
        tracing::warn!(campaign_id = self.campaign_id, run_id, "{message}");
        self.live.alarm(AlarmSeverity::Warning, "hopper", &message);
    }

    fn discharge_model(&mut self, words: &str) {
        tracing::info!(
            campaign_id = self.campaign_id,
            "the arch alarm's discharge model: {words}"
        );
    }

    fn run_finished(&mut self, valid: bool, line: &str) {
        self.finished_here += 1;
        if valid {
            self.done += 1;
            tracing::info!(campaign_id = self.campaign_id, "{line}");
        } else {
            tracing::warn!(campaign_id = self.campaign_id, "{line}");
            self.live.alarm(AlarmSeverity::Warning, "procedure", line);
        }
        let eta_s = self.eta_s();
        let from = self.state.map(State::as_str);
        self.state = None;
        self.live.enter_state(
            Some(self.campaign_id),
            None,
            None,
            from,
            "between-runs",
            None,
            None,
        );
        self.live.update(|s| {
            if let Some(r) = s.running.as_mut() {
                r.eta_s = eta_s;
            }
        });
        self.run_id = None;
    }

    fn finish(&mut self, outcome: &CampaignOutcome) {
        tracing::info!(
            campaign_id = self.campaign_id,
            ?outcome,
            "campaign runner finished"
        );
    }
}
