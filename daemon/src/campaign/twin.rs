//! The digital twin alongside a campaign (`rigd campaign --twin`): for each treatment, the
//! scaled hopper of [`sim_twin::twin`] runs with the rig file's `[twin]` materials and
//! `[twin.prediction]` size, and the excitation the bench actually produced, and its prediction
//! is stored in the campaign's database (`twin_runs`) for the report to set against the bench.
//!
//! # What runs when
//! [`start`] opens its own connections to the database and watches the campaign's valid runs
//! (completed, not flagged) as they are stored; it never touches the acquisition, whose records
//! are the same with or without it. A treatment's twin run is queued once its first
//! [`TwinPrediction::first_runs`] valid runs are in, with the mean of their measured excitation:
//! frequency and amplitude as stored (the analysis of each run's capture), the principal
//! direction from the stored analysis reports (sensor axes taken as the hopper's: x along its
//! length, y along the wheel's axis, z up; vertical where a report is missing), the metering
//! speed the bench ran. Every later valid run moves the window to the latest `first_runs` runs;
//! when its excitation has drifted from the one simulated by more than the cache key's
//! tolerance in any figure ([`sim_twin::twin::FREQUENCY_STEP_HZ`],
//! [`sim_twin::twin::AMPLITUDE_STEP_MM`], [`sim_twin::twin::DIRECTION_STEP`],
//! [`sim_twin::twin::METERING_STEP_RPM`]), the treatment is run again (a queued run not yet
//! started is replaced by the newer one). When the campaign ends ([`CampaignTwin::campaign_ended`])
//! a treatment with fewer valid runs than `first_runs`, but at least one, runs on those.
//!
//! Twin runs go on [`TwinPrediction::workers`] background threads, each with a pool of
//! [`TwinPrediction::threads`] threads, all at the lowest CPU priority (nice 19): on the rig's
//! computer they take only the CPU the acquisition leaves. A result already stored under the
//! same cache key (parameters, geometry, excitation rounded to the tolerances; the same engine
//! version), by this campaign, another one or `rigd twin run --db`, is reused instead of
//! simulated again (the new row names it in `cached_from`).
//!
//! A twin run that fails (an excitation outside what the model covers, a cancelled run) stores
//! nothing; the failure is logged as a campaign event (`twin-failed`) and shown by
//! [`CampaignTwin::status`].
//!
//! The API is the one `rigd campaign` uses and a service can: [`start`] with a campaign id and
//! a database path, [`CampaignTwin::campaign_ended`] when the runner returns, then either
//! [`CampaignTwin::wait`] (the terminal: progress shown) or poll [`CampaignTwin::status`] and
//! [`CampaignTwin::is_finished`] (the report fills in as predictions are stored); dropping the
//! handle cancels what is still running. [`comparisons`] reads what the report shows from the
//! database alone.

use std::collections::{BTreeMap, VecDeque};
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::Duration;

use rig_config::treatment::Treatment;
use rig_config::twin::{TwinConfig, TwinPrediction};
use serde::Serialize;
use sim_twin::twin::rom::Rom;
use sim_twin::twin::{
    self, Engine, Excitation, MassPoint, Phase, Prediction, RatePoint, RunControl, TwinCase,
    TwinError, TwinErrorKind,
};

use crate::store::{NewTwinRun, Store, StoreError, TwinRunRow};

/// What the twin of a campaign is run with: materials and contacts (`[twin]`), the prediction's
/// size (`[twin.prediction]`) and the wheel speed to use where a run stored none
/// (`[devices.metering] rpm`).
#[derive(Debug, Clone, PartialEq)]
pub struct TwinSettings {
    /// Materials and contacts.
    pub materials: TwinConfig,
    /// Scale, slice, charge, duration, threads, workers, first runs.
    pub prediction: TwinPrediction,
    /// Metering-wheel speed where a run stored none, r/min.
    pub metering_rpm: f64,
}

impl TwinSettings {
    /// The study's materials at the rig's scale, 30 r/min.
    pub fn study() -> Self {
        Self {
            materials: TwinConfig::STUDY,
            prediction: TwinPrediction::RIG,
            metering_rpm: 30.0,
        }
    }

    /// From a rig file's `[twin]`, `[twin.prediction]` and `[devices.metering] rpm` (the
    /// study's and the rig's defaults without one). Errors name the file and the key.
    pub fn from_rig_file(path: Option<&Path>) -> Result<Self, TwinError> {
        let Some(path) = path else {
            return Ok(Self::study());
        };
        let bad = |e: String| TwinError::new(TwinErrorKind::InvalidCase, e);
        let materials = TwinConfig::load(path).map_err(|e| bad(e.to_string()))?;
        let prediction = TwinPrediction::load(path).map_err(|e| bad(e.to_string()))?;
        let rig = rig_config::RigConfig::load(path).map_err(|e| bad(e.to_string()))?;
        Ok(Self {
            materials,
            prediction,
            metering_rpm: rig.devices.metering.rpm,
        })
    }

    /// The case of `treatment` with `excitation` and `metering_rpm` (None: the treatment's
    /// nominal, vertical, and the configured speed), over `collect_s` unless
    /// `[twin.prediction] duration_s` says otherwise.
    pub fn case(
        &self,
        treatment: &Treatment,
        measured: Option<&MeasuredExcitation>,
        collect_s: f64,
    ) -> TwinCase {
        let mut c = TwinCase::for_treatment(treatment);
        c.materials = self.materials;
        c.metering_rpm = self.metering_rpm;
        c.duration_s = collect_s;
        let mut c = c.with_prediction(&self.prediction);
        if let Some(m) = measured {
            c.excitation = m.excitation;
            c.metering_rpm = m.metering_rpm;
        }
        c
    }

    /// Every treatment's nominal case is one the model covers (the check before a campaign
    /// with `--twin` touches the database): the first that is not, as a one-line error naming
    /// the treatment.
    pub fn check(&self, treatments: &[Treatment], collect_s: f64) -> Result<(), TwinError> {
        for t in treatments {
            self.case(t, None, collect_s)
                .check()
                .map_err(|e| TwinError::new(e.kind(), format!("treatment {}: {e}", t.name)))?;
        }
        Ok(())
    }
}

/// The excitation a treatment's runs measured, as the twin takes it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MeasuredExcitation {
    /// Mean frequency and amplitude, and the mean principal direction.
    pub excitation: Excitation,
    /// Mean metering-wheel speed the bench ran, r/min.
    pub metering_rpm: f64,
    /// The runs it was measured in.
    pub runs: Vec<i64>,
    /// Where the direction came from, in words.
    pub direction_source: String,
}

impl MeasuredExcitation {
    /// Has it drifted from `simulated` (what a twin run simulated) by more than the cache
    /// key's tolerance in any figure?
    pub fn drifted_from(&self, simulated: &Excitation, simulated_rpm: f64) -> bool {
        let m = self.excitation.quantised();
        if m.vibrates() != simulated.vibrates() {
            return true;
        }
        if (self.metering_rpm - simulated_rpm).abs() > twin::METERING_STEP_RPM {
            return true;
        }
        if !m.vibrates() {
            return false;
        }
        let e = &self.excitation;
        let (md, sd) = (
            e.unit_direction().unwrap_or([0.0, 0.0, 1.0]),
            simulated.unit_direction().unwrap_or([0.0, 0.0, 1.0]),
        );
        (e.frequency_hz - simulated.frequency_hz).abs() > twin::FREQUENCY_STEP_HZ
            || (e.amplitude_mm - simulated.amplitude_mm).abs() > twin::AMPLITUDE_STEP_MM
            || (0..3).any(|i| (md[i] - sd[i]).abs() > twin::DIRECTION_STEP)
    }

    fn source(&self) -> String {
        format!(
            "measured in {} {}",
            if self.runs.len() == 1 { "run" } else { "runs" },
            self.runs
                .iter()
                .map(|r| r.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        )
    }
}

/// One valid run's measured excitation (from the export's columns).
#[derive(Debug, Clone, PartialEq)]
pub struct RunExcitation {
    /// Run id.
    pub run_id: i64,
    /// Treatment.
    pub treatment: String,
    /// Measured frequency, Hz (None: not measured, e.g. no vibration).
    pub frequency_hz: Option<f64>,
    /// Measured amplitude, mm.
    pub amplitude_mm: Option<f64>,
    /// Metering-wheel speed, r/min.
    pub metering_rpm: Option<f64>,
    /// Principal direction from the run's stored analysis report, if any.
    pub direction: Option<[f64; 3]>,
}

/// The valid runs of campaign `id` with their measured excitation, oldest first, after the
/// first `skip` of them (whose analysis reports are not read again).
pub fn run_excitations(
    store: &Store,
    id: i64,
    skip: usize,
) -> Result<Vec<RunExcitation>, StoreError> {
    let t = store.export(id, true)?;
    let col = |name: &str| t.columns.iter().position(|c| c == name);
    let (Some(run), Some(tr), Some(f), Some(a), Some(rpm), Some(cap)) = (
        col("run_id"),
        col("treatment"),
        col("measured_frequency_hz"),
        col("measured_amplitude_mm"),
        col("metering_speed_rpm"),
        col("captures"),
    ) else {
        return Ok(Vec::new());
    };
    Ok(t.rows
        .iter()
        .skip(skip)
        .filter_map(|r| {
            Some(RunExcitation {
                run_id: r[run].as_i64()?,
                treatment: r[tr].as_str()?.to_string(),
                frequency_hz: r[f].as_f64(),
                amplitude_mm: r[a].as_f64(),
                metering_rpm: r[rpm].as_f64(),
                direction: r[cap].as_str().and_then(analysis_direction),
            })
        })
        .collect())
}

/// The principal direction in the stored analysis report among a run's capture paths
/// (`;`-separated, the export's `captures` column).
fn analysis_direction(paths: &str) -> Option<[f64; 3]> {
    let file = paths.split(';').find(|p| p.ends_with("-analysis.json"))?;
    let text = std::fs::read_to_string(file).ok()?;
    let v: serde_json::Value = serde_json::from_str(&text).ok()?;
    let d = v.get("direction")?.as_array()?;
    let d: Vec<f64> = d.iter().filter_map(|x| x.as_f64()).collect();
    match d[..] {
        [x, y, z] if [x, y, z].iter().all(|c| c.is_finite()) => Some([x, y, z]),
        _ => None,
    }
}

/// The mean excitation of `runs` (one treatment's): the mean frequency and amplitude of those
/// that measured one (no vibration where none did, or the treatment does not vibrate), the
/// mean of their directions (each with its largest component positive: ±d is the same
/// vibration; vertical where none was stored), the mean metering speed (`fallback_rpm` where
/// none was stored). None for no runs.
pub fn mean_excitation(
    treatment: &Treatment,
    runs: &[&RunExcitation],
    fallback_rpm: f64,
) -> Option<MeasuredExcitation> {
    if runs.is_empty() {
        return None;
    }
    let mean = |v: Vec<f64>| (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64);
    let f = mean(runs.iter().filter_map(|r| r.frequency_hz).collect());
    let a = mean(runs.iter().filter_map(|r| r.amplitude_mm).collect());
    let rpm = mean(runs.iter().filter_map(|r| r.metering_rpm).collect()).unwrap_or(fallback_rpm);
    let dirs: Vec<[f64; 3]> = runs
        .iter()
        .filter_map(|r| r.direction)
        .filter_map(|d| {
            Excitation {
                direction: d,
                ..Excitation::vertical(1.0, 1.0)
            }
            .unit_direction()
        })
        .collect();
    let (direction, direction_source) = if dirs.is_empty() {
        (
            [0.0, 0.0, 1.0],
            "vertical (no analysis report stored)".to_string(),
        )
    } else {
        let n = dirs.len() as f64;
        let s = dirs.iter().fold([0.0; 3], |s, d| {
            [s[0] + d[0] / n, s[1] + d[1] / n, s[2] + d[2] / n]
        });
        (
            s,
            format!(
                "the analysis reports of {} of the {} runs",
                dirs.len(),
                runs.len()
            ),
        )
    };
    let excitation = match (f, a) {
        (Some(f), Some(a)) if treatment.vibrates() && f > 0.0 && a > 0.0 => Excitation {
            frequency_hz: f,
            amplitude_mm: a,
            direction,
        },
        _ => Excitation::none(),
    };
    Some(MeasuredExcitation {
        excitation,
        metering_rpm: rpm,
        runs: runs.iter().map(|r| r.run_id).collect(),
        direction_source,
    })
}

/// Lower the calling thread's CPU priority to the lowest (nice 19). Linux sets niceness per
/// thread (the thread id is a process id to `setpriority`).
pub fn lower_priority() {
    let tid = rustix::thread::gettid();
    // Best effort: a thread that cannot be lowered still runs, at the priority it has.
    let _ = rustix::process::setpriority_process(Some(tid), 19);
}

/// What one twin job is doing.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "state", rename_all = "snake_case")]
pub enum JobState {
    /// Waiting for a worker.
    Queued,
    /// Running: its phase, simulated time in the phase, fraction of the metering done.
    Running {
        /// `settling` or `metering`.
        phase: String,
        /// Simulated time in the phase, s.
        phase_t_s: f64,
        /// Fraction of the metering done.
        fraction: f64,
        /// Discharged so far, g.
        discharged_g: f64,
    },
    /// Stored (its twin_runs id; `cached`: reused a stored result).
    Stored {
        /// The row.
        twin_run_id: i64,
        /// Predicted mass, g.
        predicted_mass_g: f64,
        /// Reused a stored result.
        cached: bool,
    },
    /// Failed (nothing stored): why.
    Failed {
        /// One line.
        error: String,
    },
    /// Replaced by a newer queued run of the same treatment before it started.
    Replaced,
}

/// One twin job as [`CampaignTwin::status`] shows it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct JobStatus {
    /// Treatment.
    pub treatment: String,
    /// The case's cache key.
    pub cache_key: String,
    /// Where its excitation came from, in words.
    pub excitation_source: String,
    /// Its state.
    #[serde(flatten)]
    pub state: JobState,
}

/// The twin's state alongside a campaign.
#[derive(Debug, Clone, PartialEq, Serialize, Default)]
pub struct TwinStatus {
    /// Every job so far, in the order queued.
    pub jobs: Vec<JobStatus>,
    /// Why the watcher stopped early, if it did (the database failed).
    pub error: Option<String>,
    /// Nothing is queued or running, and the campaign has ended (or the twin was cancelled).
    pub finished: bool,
}

impl TwinStatus {
    /// Jobs queued or running.
    pub fn pending(&self) -> usize {
        self.jobs
            .iter()
            .filter(|j| matches!(j.state, JobState::Queued | JobState::Running { .. }))
            .count()
    }

    /// One line: how many are stored, running, queued, failed, and the running ones' progress.
    pub fn line(&self) -> String {
        let n = |f: &dyn Fn(&JobState) -> bool| self.jobs.iter().filter(|j| f(&j.state)).count();
        let stored = n(&|s| matches!(s, JobState::Stored { .. }));
        let queued = n(&|s| matches!(s, JobState::Queued));
        let failed = n(&|s| matches!(s, JobState::Failed { .. }));
        let mut parts = vec![format!("{stored} stored")];
        for j in &self.jobs {
            if let JobState::Running {
                phase,
                phase_t_s,
                fraction,
                ..
            } = &j.state
            {
                parts.push(format!(
                    "{}: {phase} {phase_t_s:.1} s ({:.0} %)",
                    j.treatment,
                    100.0 * fraction
                ));
            }
        }
        if queued > 0 {
            parts.push(format!("{queued} queued"));
        }
        if failed > 0 {
            parts.push(format!("{failed} failed"));
        }
        parts.join(", ")
    }
}

/// A queued job.
struct Job {
    index: usize,
    treatment: Treatment,
    case: TwinCase,
    measured: MeasuredExcitation,
}

/// Shared between the handle, the watcher and the workers.
struct Shared {
    state: Mutex<Inner>,
    wake: Condvar,
    cancel: AtomicBool,
}

struct Inner {
    status: TwinStatus,
    queue: VecDeque<Job>,
    running: usize,
    campaign_ended: bool,
    watcher_done: bool,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, Inner> {
        // A worker that panicked leaves the status as it was; go on with it.
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }
}

/// The campaign event [`start`] logs, with the twin's size in words: the campaign ran with the
/// twin alongside (a service resumes such a campaign with its twin).
pub const TWIN_STARTED: &str = "twin-started";

/// Has campaign `id` ever run with the twin alongside (a [`TWIN_STARTED`] event)?
pub fn ran_with_twin(store: &Store, id: i64) -> Result<bool, StoreError> {
    Ok(!store.twin_events(id, TWIN_STARTED)?.is_empty())
}

/// The twin running alongside campaign `campaign_id` (see the module docs).
pub struct CampaignTwin {
    shared: Arc<Shared>,
    threads: Vec<JoinHandle<()>>,
}

/// How often the watcher looks for new valid runs.
const POLL: Duration = Duration::from_millis(500);

/// Start the twin of campaign `campaign_id` in the database at `db_path`: its watcher and
/// workers, on their own connections (see the module docs), logged as a [`TWIN_STARTED`]
/// campaign event. Refused (nothing started) when the database cannot be opened or lacks the
/// campaign.
pub fn start(
    db_path: &Path,
    campaign_id: i64,
    settings: TwinSettings,
) -> Result<CampaignTwin, StoreError> {
    let mut store = Store::open(db_path)?;
    store.campaign(campaign_id)?;
    let p = &settings.prediction;
    store.log_twin_event(
        campaign_id,
        TWIN_STARTED,
        &format!(
            "coarse graining k {}, shear moduli x {}, {} g{}, {} worker(s) of {} thread(s), after {} valid run(s) a treatment",
            p.coarse_graining,
            p.shear_modulus_factor,
            p.charge_g,
            p.slice_width_mm
                .map(|w| format!(" in a {w} mm slice"))
                .unwrap_or_default(),
            p.workers,
            p.threads,
            p.first_runs
        ),
    )?;
    let shared = Arc::new(Shared {
        state: Mutex::new(Inner {
            status: TwinStatus::default(),
            queue: VecDeque::new(),
            running: 0,
            campaign_ended: false,
            watcher_done: false,
        }),
        wake: Condvar::new(),
        cancel: AtomicBool::new(false),
    });
    let mut threads = Vec::new();
    for _ in 0..settings.prediction.workers.max(1) {
        let shared = Arc::clone(&shared);
        let path = db_path.to_path_buf();
        let threads_per_run = settings.prediction.threads.max(1);
        threads.push(std::thread::spawn(move || {
            worker(&shared, &path, campaign_id, threads_per_run)
        }));
    }
    let watcher_shared = Arc::clone(&shared);
    threads.push(std::thread::spawn(move || {
        lower_priority();
        let r = watch(&watcher_shared, store, campaign_id, &settings);
        let mut g = watcher_shared.lock();
        if let Err(e) = r {
            g.status.error = Some(format!("twin: {e}"));
            g.queue.clear();
        }
        g.watcher_done = true;
        drop(g);
        watcher_shared.wake.notify_all();
    }));
    Ok(CampaignTwin { shared, threads })
}

impl CampaignTwin {
    /// The campaign's runner has returned: run what is still due (a final look at the runs),
    /// then stop once nothing is queued or running.
    pub fn campaign_ended(&self) {
        self.shared.lock().campaign_ended = true;
        self.shared.wake.notify_all();
    }

    /// Stop: running jobs are cancelled at their next sample (nothing stored for them), queued
    /// ones dropped.
    pub fn cancel(&self) {
        self.shared.cancel.store(true, Ordering::Relaxed);
        self.shared.lock().campaign_ended = true;
        self.shared.wake.notify_all();
    }

    /// Where it stands.
    pub fn status(&self) -> TwinStatus {
        self.shared.lock().status.clone()
    }

    /// Has everything finished (after [`CampaignTwin::campaign_ended`] or
    /// [`CampaignTwin::cancel`])?
    pub fn is_finished(&self) -> bool {
        self.shared.lock().status.finished
    }

    /// Wait until everything has finished, calling `progress` about every `every` with the
    /// status, and `stop` to ask whether to cancel instead (e.g. a signal); the final status.
    pub fn wait(
        self,
        every: Duration,
        mut progress: impl FnMut(&TwinStatus),
        mut stop: impl FnMut() -> bool,
    ) -> TwinStatus {
        self.campaign_ended();
        loop {
            let g = self.shared.lock();
            if g.status.finished {
                break;
            }
            let (g, _) = self
                .shared
                .wake
                .wait_timeout(g, every)
                .unwrap_or_else(|p| p.into_inner());
            let s = g.status.clone();
            drop(g);
            if s.finished {
                break;
            }
            progress(&s);
            if stop() {
                self.cancel();
            }
        }
        self.status()
    }
}

impl Drop for CampaignTwin {
    fn drop(&mut self) {
        self.cancel();
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

/// Set `finished` when the watcher is done and nothing is queued or running.
fn update_finished(g: &mut Inner) {
    g.status.finished = g.watcher_done && g.queue.is_empty() && g.running == 0;
}

/// The watcher: scan the campaign's valid runs, queue what is due, until the campaign has
/// ended and a last scan queued what was left.
fn watch(
    shared: &Shared,
    store: Store,
    id: i64,
    settings: &TwinSettings,
) -> Result<(), StoreError> {
    let treatments = store.treatments(id)?;
    let collect_s = collect_time(&store, id)?;
    // What each treatment's latest stored (or queued) twin run simulated.
    let mut simulated: BTreeMap<String, (Excitation, f64)> = BTreeMap::new();
    for r in store.twin_runs(Some(id))? {
        let d = r.direction;
        simulated.insert(
            r.treatment.clone(),
            (
                Excitation {
                    frequency_hz: r.frequency_hz,
                    amplitude_mm: r.amplitude_mm,
                    direction: d,
                },
                r.metering_rpm,
            ),
        );
    }
    let first_runs = settings.prediction.first_runs.max(1);
    // Treatments with a stored twin run (a resumed campaign): their runs so far are not
    // replayed one by one, only their latest window is looked at, once.
    let resumed: Vec<String> = simulated.keys().cloned().collect();
    let mut seen = 0usize;
    let mut first_scan = true;
    let mut runs: Vec<RunExcitation> = Vec::new();
    loop {
        let ended = shared.lock().campaign_ended;
        if shared.cancel.load(Ordering::Relaxed) {
            let mut g = shared.lock();
            for j in g.queue.drain(..).collect::<Vec<_>>() {
                g.status.jobs[j.index].state = JobState::Failed {
                    error: "cancelled before it started".into(),
                };
            }
            return Ok(());
        }
        // Valid runs only ever join at the end (runs complete in id order, one at a time).
        let new = run_excitations(&store, id, runs.len())?;
        runs.extend(new);
        let runs = &runs;
        let of = |name: &str, upto: usize| -> Vec<&RunExcitation> {
            runs[..upto]
                .iter()
                .filter(|r| r.treatment == name)
                .collect()
        };
        // Each new run in order, as if seen one by one.
        for (k, run) in runs.iter().enumerate().skip(seen) {
            let t_name = run.treatment.as_str();
            if first_scan && resumed.iter().any(|r| r == t_name) {
                continue;
            }
            let Some(treatment) = treatments.iter().find(|t| t.name == t_name) else {
                continue;
            };
            let mine = of(t_name, k + 1);
            if mine.len() < first_runs {
                continue;
            }
            let window = if simulated.contains_key(t_name) {
                &mine[mine.len() - first_runs..]
            } else {
                &mine[..first_runs]
            };
            consider(
                shared,
                &mut simulated,
                settings,
                treatment,
                window,
                collect_s,
            );
        }
        if first_scan {
            for t in treatments.iter().filter(|t| resumed.contains(&t.name)) {
                let mine = of(&t.name, runs.len());
                let from = mine.len().saturating_sub(first_runs);
                consider(
                    shared,
                    &mut simulated,
                    settings,
                    t,
                    &mine[from..],
                    collect_s,
                );
            }
            first_scan = false;
        }
        seen = runs.len();
        if ended {
            // A treatment with fewer valid runs than first_runs runs on those it has.
            for t in &treatments {
                let mine = of(&t.name, runs.len());
                if !simulated.contains_key(&t.name) && !mine.is_empty() {
                    consider(shared, &mut simulated, settings, t, &mine, collect_s);
                }
            }
            return Ok(());
        }
        let g = shared.lock();
        if !g.campaign_ended {
            let _ = shared.wake.wait_timeout(g, POLL);
        }
    }
}

/// The campaign's collection time, s (the twin's default duration).
fn collect_time(store: &Store, id: i64) -> Result<f64, StoreError> {
    let row = store.campaign(id)?;
    Ok(
        rig_config::campaign::CampaignSpec::from_toml(&row.spec_toml)
            .ok()
            .and_then(|s| s.validate().ok())
            .map_or(30.0, |c| c.procedure.collect_s),
    )
}

/// Queue a twin run of `treatment` on `window`'s excitation when it has none yet or the
/// excitation has drifted from the last one's.
fn consider(
    shared: &Shared,
    simulated: &mut BTreeMap<String, (Excitation, f64)>,
    settings: &TwinSettings,
    treatment: &Treatment,
    window: &[&RunExcitation],
    collect_s: f64,
) {
    let Some(m) = mean_excitation(treatment, window, settings.metering_rpm) else {
        return;
    };
    if let Some((e, rpm)) = simulated.get(&treatment.name) {
        if !m.drifted_from(e, *rpm) {
            return;
        }
    }
    let case = settings.case(treatment, Some(&m), collect_s).quantised();
    simulated.insert(treatment.name.clone(), (case.excitation, case.metering_rpm));
    let mut g = shared.lock();
    // A queued run of the same treatment is replaced by this newer one.
    let stale: Vec<usize> = g
        .queue
        .iter()
        .filter(|j| j.treatment.name == treatment.name)
        .map(|j| j.index)
        .collect();
    g.queue.retain(|j| j.treatment.name != treatment.name);
    for i in stale {
        g.status.jobs[i].state = JobState::Replaced;
    }
    let index = g.status.jobs.len();
    g.status.jobs.push(JobStatus {
        treatment: treatment.name.clone(),
        cache_key: case.cache_key().to_string(),
        excitation_source: m.source(),
        state: JobState::Queued,
    });
    g.queue.push_back(Job {
        index,
        treatment: treatment.clone(),
        case,
        measured: m,
    });
    drop(g);
    shared.wake.notify_all();
}

/// A worker: take queued jobs until the watcher is done and the queue empty.
fn worker(shared: &Shared, db: &Path, id: i64, threads: usize) {
    lower_priority();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .start_handler(|_| lower_priority())
        .build();
    let mut store: Option<Store> = None;
    loop {
        let job = {
            let mut g = shared.lock();
            loop {
                if shared.cancel.load(Ordering::Relaxed) {
                    g.queue.clear();
                }
                if let Some(j) = g.queue.pop_front() {
                    g.running += 1;
                    break Some(j);
                }
                if g.watcher_done {
                    update_finished(&mut g);
                    break None;
                }
                g = shared
                    .wake
                    .wait_timeout(g, POLL)
                    .unwrap_or_else(|p| p.into_inner())
                    .0;
            }
        };
        let Some(job) = job else {
            shared.wake.notify_all();
            return;
        };
        let result = match &pool {
            Ok(pool) => run_job(shared, &mut store, db, id, &job, pool),
            Err(e) => Err(format!("twin: thread pool: {e}")),
        };
        let mut g = shared.lock();
        g.running -= 1;
        g.status.jobs[job.index].state = match result {
            Ok(state) => state,
            Err(error) => {
                // A cancelled run is the operator's doing, not a failure to remember.
                if !shared.cancel.load(Ordering::Relaxed) {
                    let line = format!("{}: {error}", job.treatment.name);
                    if let Some(s) = store.as_mut() {
                        let _ = s.log_twin_event(id, "twin-failed", &line);
                    }
                }
                JobState::Failed { error }
            }
        };
        update_finished(&mut g);
        drop(g);
        shared.wake.notify_all();
    }
}

/// Run (or reuse) one job and store it.
fn run_job(
    shared: &Shared,
    store: &mut Option<Store>,
    db: &Path,
    id: i64,
    job: &Job,
    pool: &rayon::ThreadPool,
) -> Result<JobState, String> {
    if store.is_none() {
        *store = Some(Store::open(db).map_err(|e| e.to_string())?);
    }
    let Some(s) = store.as_mut() else {
        return Err("no database".into());
    };
    let version = twin::engine_version();
    let key = job.case.cache_key().to_string();
    let measured = serde_json::to_value(&job.measured).ok();
    let now = crate::clock::unix_now_s();
    if let Some(hit) = s
        .cached_twin_run(&key, Engine::Rigd, &version)
        .map_err(|e| e.to_string())?
    {
        let curve = s.twin_rate_curve(hit.id).map_err(|e| e.to_string())?;
        let p = prediction_of(&hit, &curve, &job.treatment.name)?;
        let twin_run_id = s
            .insert_twin_run(&NewTwinRun {
                campaign_id: Some(id),
                prediction: &p,
                parameters: job.case.parameters(),
                excitation_source: job.measured.source(),
                measured,
                cached_from: Some(hit.id),
                created_unix_s: now,
            })
            .map_err(|e| e.to_string())?;
        return Ok(JobState::Stored {
            twin_run_id,
            predicted_mass_g: p.predicted_mass_g,
            cached: true,
        });
    }
    let index = job.index;
    let mut show = |p: &twin::Progress| {
        let mut g = shared.lock();
        g.status.jobs[index].state = JobState::Running {
            phase: match p.phase {
                Phase::Settling => "settling".into(),
                Phase::Metering => "metering".into(),
            },
            phase_t_s: p.phase_t_s,
            fraction: p.fraction,
            discharged_g: p.discharged_g,
        };
    };
    let p = pool
        .install(|| {
            twin::predict(
                &job.case,
                RunControl {
                    threads: 0,
                    cancel: Some(&shared.cancel),
                    progress: Some(&mut show),
                },
            )
        })
        .map_err(|e| e.to_string())?;
    let twin_run_id = s
        .insert_twin_run(&NewTwinRun {
            campaign_id: Some(id),
            prediction: &p,
            parameters: job.case.parameters(),
            excitation_source: job.measured.source(),
            measured,
            cached_from: None,
            created_unix_s: crate::clock::unix_now_s(),
        })
        .map_err(|e| e.to_string())?;
    Ok(JobState::Stored {
        twin_run_id,
        predicted_mass_g: p.predicted_mass_g,
        cached: false,
    })
}

/// The mass curve a stored rate curve integrates to: each bin runs from the end of the one
/// before (0 for the first) to twice its middle less its start (a last, shorter bin included),
/// and the mass at its end is the sum of rate × width so far.
fn mass_curve_of(curve: &[crate::store::StoredRatePoint]) -> Vec<MassPoint> {
    let mut start = 0.0;
    let mut mass = 0.0;
    let mut out = Vec::with_capacity(curve.len());
    for k in curve {
        let end = 2.0 * k.t_s - start;
        if !(end > start && k.rate_g_per_s.is_finite()) {
            continue;
        }
        mass += k.rate_g_per_s * (end - start);
        out.push(MassPoint {
            t_s: end,
            discharged_g: mass,
        });
        start = end;
    }
    out
}

/// What the campaign's twin predictions give the arch alarm's discharge model
/// ([`fit_rom`]).
#[derive(Debug, Clone, PartialEq)]
pub enum TwinFit {
    /// No prediction stored yet.
    Nothing,
    /// Predictions are stored, but the model's shape cannot be taken from them (yet): why.
    Unfit(String),
    /// The model with the shape of the predictions of these twin runs ([`Rom::fit_twin`]).
    Fitted {
        /// The fitted model (the study's level; the bench's runs update it).
        rom: Rom,
        /// The twin runs it was fitted to, one per treatment (each treatment's latest).
        twin_runs: Vec<i64>,
    },
}

impl TwinFit {
    /// The model in words, as the campaign's `discharge-model` event stores it.
    pub fn describe(&self) -> String {
        match self {
            Self::Nothing => "the study's Table 14 (no twin prediction stored yet)".into(),
            Self::Unfit(why) => format!("the study's Table 14 ({why})"),
            Self::Fitted { rom, twin_runs } => format!(
                "fitted to twin runs {}: rate x (1 + {:.4} Γ^{:.4}), cohesion {}, lag {:.2} s",
                twin_runs
                    .iter()
                    .map(|r| r.to_string())
                    .collect::<Vec<_>>()
                    .join(", "),
                rom.vibration_gain,
                rom.vibration_exponent,
                rom.cohesion
                    .iter()
                    .map(|(g, h)| format!("h({g}) {h:.3}"))
                    .collect::<Vec<_>>()
                    .join(" "),
                rom.lag_s
            ),
        }
    }
}

/// The discharge model's shape from campaign `id`'s stored twin predictions: each treatment's
/// latest one, fitted with [`Rom::fit_twin`] once every treatment has one, each over at least
/// 90 % of the collection time `collect_s` (a shorter, smoke-size twin says too little of a
/// run's discharge to judge the bench by), one of them without vibration or cohesion (the
/// reference).
pub fn fit_rom(store: &Store, id: i64, collect_s: f64) -> Result<TwinFit, StoreError> {
    let rows = store.twin_runs(Some(id))?;
    if rows.is_empty() {
        return Ok(TwinFit::Nothing);
    }
    let mut latest: BTreeMap<&str, &TwinRunRow> = BTreeMap::new();
    for r in &rows {
        latest.insert(r.treatment.as_str(), r);
    }
    let treatments = store.treatments(id)?;
    let missing: Vec<&str> = treatments
        .iter()
        .map(|t| t.name.as_str())
        .filter(|t| !latest.contains_key(t))
        .collect();
    if !missing.is_empty() {
        return Ok(TwinFit::Unfit(format!(
            "no twin prediction of {} yet",
            missing.join(", ")
        )));
    }
    let mut predictions = Vec::new();
    let mut ids = Vec::new();
    for t in &treatments {
        let Some(row) = latest.get(t.name.as_str()) else {
            continue;
        };
        if row.duration_s < 0.9 * collect_s {
            return Ok(TwinFit::Unfit(format!(
                "twin run {} of {} covers {} s of the {} s collection",
                row.id, row.treatment, row.duration_s, collect_s
            )));
        }
        let curve = store.twin_rate_curve(row.id)?;
        let mut p = match prediction_of(row, &curve, &row.treatment) {
            Ok(p) => p,
            Err(e) => return Ok(TwinFit::Unfit(e)),
        };
        p.mass_curve = mass_curve_of(&curve);
        predictions.push(p);
        ids.push(row.id);
    }
    Ok(match Rom::fit_twin(&predictions) {
        Ok(rom) => TwinFit::Fitted {
            rom,
            twin_runs: ids,
        },
        Err(e) => TwinFit::Unfit(e.to_string()),
    })
}

/// A stored prediction as a [`Prediction`] again (for a reuse under another treatment name;
/// its mass curve is not stored, its settling time not kept).
fn prediction_of(
    row: &TwinRunRow,
    curve: &[crate::store::StoredRatePoint],
    treatment: &str,
) -> Result<Prediction, String> {
    let scaling = serde_json::from_str(&row.scaling_json)
        .map_err(|e| format!("stored twin run {}: scaling: {e}", row.id))?;
    Ok(Prediction {
        engine: row.engine,
        engine_version: row.engine_version.clone(),
        cache_key: row.cache_key.clone(),
        treatment: treatment.to_string(),
        excitation: Excitation {
            frequency_hz: row.frequency_hz,
            amplitude_mm: row.amplitude_mm,
            direction: row.direction,
        },
        metering_rpm: row.metering_rpm,
        duration_s: row.duration_s,
        predicted_mass_g: row.predicted_mass_g,
        rate_curve: curve
            .iter()
            .map(|k| RatePoint {
                t_s: k.t_s,
                rate_g_per_s: k.rate_g_per_s,
            })
            .collect(),
        mass_curve: Vec::new(),
        inserted_mass_g: row.inserted_mass_g,
        retained_mass_g: row.retained_mass_g,
        scaling,
        particles: usize::try_from(row.particles).unwrap_or(0),
        steps: u64::try_from(row.steps).unwrap_or(0),
        settle_s: 0.0,
        wall_s: row.wall_s,
        threads: usize::try_from(row.threads).unwrap_or(0),
    })
}

/// The bench's figures of one treatment.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BenchFigures {
    /// Valid runs.
    pub n: usize,
    /// Mean discharged mass, g.
    pub mean_g: f64,
    /// Sample standard deviation, g (None below 2 runs).
    pub sd_g: Option<f64>,
    /// 95 % confidence interval of the mean, g (None below 2 runs).
    pub ci95_g: Option<[f64; 2]>,
    /// Collection time, s.
    pub collect_s: f64,
    /// Mean discharge-rate curve of the valid runs (points at the same time averaged).
    pub rate_curve: Vec<RatePoint>,
}

/// Predicted against measured, for one treatment.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TwinComparison {
    /// Treatment.
    pub treatment: String,
    /// The bench (None: no valid run).
    pub bench: Option<BenchFigures>,
    /// The latest twin prediction (None: none stored).
    pub twin: Option<TwinRunRow>,
    /// Its rate curve.
    pub twin_rate_curve: Vec<RatePoint>,
    /// Twin − bench mean, g.
    pub difference_g: Option<f64>,
    /// Is the twin's prediction inside the bench's 95 % CI?
    pub inside_ci: Option<bool>,
    /// Twin runs stored for the treatment (the latest is compared).
    pub twin_runs: usize,
}

/// Predicted against measured for each treatment of campaign `id` that has a twin prediction
/// stored, in the campaign's treatment order (empty when none has).
pub fn comparisons(store: &Store, id: i64) -> Result<Vec<TwinComparison>, StoreError> {
    let twin_rows = store.twin_runs(Some(id))?;
    if twin_rows.is_empty() {
        return Ok(Vec::new());
    }
    let collect_s = collect_time(store, id)?;
    let pairs = super::report::ordered_masses(store, id)?;
    let runs = store.runs(Some(id))?;
    let mut out = Vec::new();
    for t in store.treatments(id)? {
        let mine: Vec<&TwinRunRow> = twin_rows.iter().filter(|r| r.treatment == t.name).collect();
        let latest = mine.last().map(|r| (*r).clone());
        let masses: Vec<f64> = pairs
            .iter()
            .filter(|(n, _)| n == &t.name)
            .map(|(_, m)| *m)
            .collect();
        let bench = if masses.is_empty() {
            None
        } else {
            let summary = rig_stats::descriptive::summarize(&rig_stats::Group {
                name: t.name.clone(),
                values: masses.clone(),
            })
            .ok();
            let valid_ids: Vec<i64> = runs
                .iter()
                .filter(|r| {
                    r.treatment == t.name && r.status == "completed" && r.flagged == Some(false)
                })
                .map(|r| r.id)
                .collect();
            let mut bins: BTreeMap<i64, (f64, f64, usize)> = BTreeMap::new();
            for r in valid_ids {
                for k in store.rate_curve(r)? {
                    let e = bins
                        .entry((k.t_s * 1000.0).round() as i64)
                        .or_insert((k.t_s, 0.0, 0));
                    e.1 += k.rate_g_per_s;
                    e.2 += 1;
                }
            }
            Some(BenchFigures {
                n: masses.len(),
                mean_g: masses.iter().sum::<f64>() / masses.len() as f64,
                sd_g: summary.as_ref().map(|s| s.sd),
                ci95_g: summary.as_ref().map(|s| s.ci95),
                collect_s,
                rate_curve: bins
                    .values()
                    .map(|&(t_s, sum, n)| RatePoint {
                        t_s,
                        rate_g_per_s: sum / n as f64,
                    })
                    .collect(),
            })
        };
        let twin_rate_curve = match &latest {
            Some(r) => store
                .twin_rate_curve(r.id)?
                .iter()
                .map(|k| RatePoint {
                    t_s: k.t_s,
                    rate_g_per_s: k.rate_g_per_s,
                })
                .collect(),
            None => Vec::new(),
        };
        let difference_g = match (&bench, &latest) {
            (Some(b), Some(r)) => Some(r.predicted_mass_g - b.mean_g),
            _ => None,
        };
        let inside_ci = match (&bench, &latest) {
            (
                Some(BenchFigures {
                    ci95_g: Some(ci), ..
                }),
                Some(r),
            ) => Some(ci[0] <= r.predicted_mass_g && r.predicted_mass_g <= ci[1]),
            _ => None,
        };
        out.push(TwinComparison {
            treatment: t.name.clone(),
            bench,
            twin: latest,
            twin_rate_curve,
            difference_g,
            inside_ci,
            twin_runs: mine.len(),
        });
    }
    Ok(out)
}

/// The comparisons as the campaign report's twin section (empty text for none).
pub fn report_text(c: &[TwinComparison], failures: &[String]) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    if c.is_empty() && failures.is_empty() {
        return s;
    }
    let first = c.iter().find_map(|x| x.twin.as_ref());
    let _ = writeln!(
        s,
        "Digital twin, predicted against measured{}:",
        first
            .map(|r| format!(
                " ({}; coarse graining k {}, shear moduli x {})",
                r.engine_version, r.coarse_graining, r.shear_modulus_factor
            ))
            .unwrap_or_default()
    );
    let curve = |points: &[RatePoint]| -> String {
        points
            .iter()
            .map(|p| format!("{:.1}", p.rate_g_per_s))
            .collect::<Vec<_>>()
            .join(" ")
    };
    for x in c {
        let bench = match &x.bench {
            None => "bench: no valid run".to_string(),
            Some(b) => match (b.sd_g, b.ci95_g) {
                (Some(sd), Some(ci)) => format!(
                    "bench {:.2} ± {:.2} g (n {}, 95 % CI {:.2}–{:.2} g, {} s)",
                    b.mean_g, sd, b.n, ci[0], ci[1], b.collect_s
                ),
                _ => format!(
                    "bench {:.2} g (n {}, {} s; no SD or CI from one run)",
                    b.mean_g, b.n, b.collect_s
                ),
            },
        };
        let twin = match &x.twin {
            None => "twin: no prediction stored".to_string(),
            Some(r) => format!("twin {:.2} g ({:.1} s)", r.predicted_mass_g, r.duration_s),
        };
        let diff = match (x.difference_g, &x.bench) {
            (Some(d), Some(b)) if b.mean_g != 0.0 => format!(
                "; twin − bench {d:+.2} g ({:+.1} %){}",
                100.0 * d / b.mean_g,
                match x.inside_ci {
                    Some(true) => ", inside the CI",
                    Some(false) => ", outside the CI",
                    None => "",
                }
            ),
            _ => String::new(),
        };
        let durations = match (&x.bench, &x.twin) {
            (Some(b), Some(r)) if (r.duration_s - b.collect_s).abs() > 0.01 * b.collect_s => {
                " (not over the same time: compare the rates)"
            }
            _ => "",
        };
        let _ = writeln!(s, "  {}: {bench}; {twin}{diff}{durations}", x.treatment);
        if let Some(r) = &x.twin {
            let _ = writeln!(
                s,
                "    twin run {}{}: {} Hz, {} mm along ({:.2}, {:.2}, {:.2}), wheel {} r/min, {}; {} particles, {:.0} s wall{}",
                r.id,
                r.cached_from
                    .map(|c| format!(" (reuses twin run {c})"))
                    .unwrap_or_default(),
                r.frequency_hz,
                r.amplitude_mm,
                r.direction[0],
                r.direction[1],
                r.direction[2],
                r.metering_rpm,
                r.excitation_source,
                r.particles,
                r.wall_s,
                if x.twin_runs > 1 {
                    format!(", the latest of {} (the excitation drifted)", x.twin_runs)
                } else {
                    String::new()
                }
            );
        }
        if let Some(b) = x.bench.as_ref().filter(|b| !b.rate_curve.is_empty()) {
            let _ = writeln!(s, "    rate, g/s, bench: {}", curve(&b.rate_curve));
        }
        if !x.twin_rate_curve.is_empty() {
            let _ = writeln!(s, "    rate, g/s, twin:  {}", curve(&x.twin_rate_curve));
        }
    }
    for f in failures {
        let _ = writeln!(s, "  twin failed: {f}");
    }
    s
}

/// The campaign's twin failures logged so far (`twin-failed` events), oldest first.
pub fn failures(store: &Store, id: i64) -> Result<Vec<String>, StoreError> {
    store.twin_events(id, "twin-failed")
}

/// The comparisons and failures as the campaign report's JSON `twin` member.
pub fn report_json(c: &[TwinComparison], failures: &[String]) -> serde_json::Value {
    serde_json::json!({ "treatments": c, "failures": failures })
}

#[cfg(test)]
mod tests {
    //! The excitation the twin takes from the runs (means, canonical directions, no vibration
    //! where none was measured), the drift rule against the cache key's tolerances, and the
    //! settings' one-line refusal of a treatment the model does not cover.
    use super::*;
    use rig_config::treatment::study_treatments;

    fn run(id: i64, f: Option<f64>, a: Option<f64>, d: Option<[f64; 3]>) -> RunExcitation {
        RunExcitation {
            run_id: id,
            treatment: "58.33Hz/1.2mm".into(),
            frequency_hz: f,
            amplitude_mm: a,
            metering_rpm: Some(30.0),
            direction: d,
        }
    }

    #[test]
    fn the_mean_excitation_of_the_runs() {
        let t = &study_treatments()[0];
        let a = run(3, Some(58.0), Some(1.1), Some([0.0, 0.6, 0.8]));
        // the same vibration with its sign flipped: ±d is one direction
        let b = run(5, Some(58.5), Some(1.3), Some([0.0, -0.6, -0.8]));
        let m = mean_excitation(t, &[&a, &b], 30.0).unwrap();
        assert_eq!(m.excitation.frequency_hz, 58.25);
        assert!((m.excitation.amplitude_mm - 1.2).abs() < 1e-12);
        let d = m.excitation.unit_direction().unwrap();
        assert!(
            (d[1] - 0.6).abs() < 1e-12 && (d[2] - 0.8).abs() < 1e-12,
            "{d:?}"
        );
        assert_eq!(m.runs, [3, 5]);
        assert_eq!(m.source(), "measured in runs 3, 5");
        // no report stored: vertical, said so
        let c = run(7, Some(58.0), Some(1.2), None);
        let m = mean_excitation(t, &[&c], 25.0).unwrap();
        assert_eq!(m.excitation.direction, [0.0, 0.0, 1.0]);
        assert!(
            m.direction_source.contains("vertical"),
            "{}",
            m.direction_source
        );
        assert_eq!(m.metering_rpm, 30.0);
        // the control, or a run that measured nothing: no vibration
        let none = &study_treatments()[2];
        let z = run(9, None, Some(0.0), None);
        assert!(!mean_excitation(none, &[&z], 30.0)
            .unwrap()
            .excitation
            .vibrates());
        assert!(mean_excitation(t, &[], 30.0).is_none());
    }

    #[test]
    fn drift_is_more_than_a_tolerance_step_in_any_figure() {
        let sim = Excitation::vertical(58.25, 1.2);
        let at = |f: f64, a: f64, d: [f64; 3], rpm: f64| MeasuredExcitation {
            excitation: Excitation {
                frequency_hz: f,
                amplitude_mm: a,
                direction: d,
            },
            metering_rpm: rpm,
            runs: vec![1],
            direction_source: String::new(),
        };
        let up = [0.0, 0.0, 1.0];
        assert!(!at(58.25, 1.2, up, 30.0).drifted_from(&sim, 30.0));
        // within one step of each tolerance
        assert!(!at(58.45, 1.215, up, 30.4).drifted_from(&sim, 30.0));
        assert!(at(58.25 + 1.01 * twin::FREQUENCY_STEP_HZ, 1.2, up, 30.0).drifted_from(&sim, 30.0));
        assert!(at(58.25, 1.2 - 1.01 * twin::AMPLITUDE_STEP_MM, up, 30.0).drifted_from(&sim, 30.0));
        assert!(at(58.25, 1.2, up, 31.0).drifted_from(&sim, 30.0));
        // 6° off vertical: sin 6° = 0.105 > 0.05
        let tilt = [0.0, 6f64.to_radians().sin(), 6f64.to_radians().cos()];
        assert!(at(58.25, 1.2, tilt, 30.0).drifted_from(&sim, 30.0));
        // vibrating against not
        assert!(at(0.0, 0.0, up, 30.0).drifted_from(&sim, 30.0));
        assert!(!at(0.0, 0.0, up, 30.0).drifted_from(&Excitation::none(), 30.0));
    }

    #[test]
    fn settings_refuse_a_treatment_the_model_does_not_cover() {
        let mut s = TwinSettings::study();
        assert!(s.check(&study_treatments(), 30.0).is_ok());
        s.prediction.coarse_graining = 7.0;
        let e = s.check(&study_treatments(), 30.0).unwrap_err();
        assert_eq!(e.kind(), TwinErrorKind::ScaleTooCoarse);
        let m = e.to_string();
        assert!(
            m.contains("treatment 58.33Hz/1.2mm") && m.contains("Beverloo"),
            "{m}"
        );
        assert!(!m.contains('\n'));
        // the duration is the campaign's collection time unless [twin.prediction] sets one
        let s = TwinSettings::study();
        assert_eq!(s.case(&study_treatments()[0], None, 12.0).duration_s, 12.0);
        let mut p = TwinSettings::study();
        p.prediction.duration_s = Some(2.0);
        assert_eq!(p.case(&study_treatments()[0], None, 12.0).duration_s, 2.0);
    }

    /// The twin beside a stored campaign on the library's own database: the first two valid
    /// runs give the first prediction; a third within the tolerance gives none; a fourth that
    /// moves the window's amplitude by more than 0.02 mm gives a second one, on the latest two
    /// runs; the comparison reads the latest against the bench.
    #[test]
    fn the_watcher_predicts_on_the_first_runs_and_again_on_drift() {
        use crate::procedure::bench::Excitation as Measured;
        use crate::procedure::driver::RunSink;
        use crate::store::test_support::{begin, campaign, record, store};
        let (dir, mut store) = store();
        let (c, text) =
            campaign("replicates = 4\norder = \"listed\"\ntreatments = [\"58.33Hz/1.2mm\"]\n");
        let id = store
            .create_campaign(&c, &text, 1, "test rig", "sim", &c.plan(1))
            .unwrap();
        let mut settings = TwinSettings::study();
        settings.prediction = TwinPrediction {
            slice_width_mm: Some(30.0),
            charge_g: 20.0,
            duration_s: Some(0.05),
            settle_max_s: 0.05,
            threads: 1,
            ..TwinPrediction::RIG
        };
        let twin = start(store.path(), id, settings).unwrap();
        let t0 = 1_796_900_000.0;
        let add = |store: &mut Store, k: u32, amplitude_mm: f64| {
            let run = begin(store, id, &Default::default(), t0 + 100.0 * f64::from(k));
            let mut r = record(500.0 + f64::from(k), t0, Vec::new());
            r.metering_speed_rpm = Some(30.0);
            r.excitation = Measured {
                frequency_hz: Some(58.3),
                amplitude_mm: Some(amplitude_mm),
                ..Measured::default()
            };
            store.run_sink(run).record(&r).unwrap();
            run
        };
        let wait_stored = |n: usize| {
            for _ in 0..600 {
                let s = twin.status();
                let stored = s
                    .jobs
                    .iter()
                    .filter(|j| matches!(j.state, JobState::Stored { .. }))
                    .count();
                if stored >= n {
                    return s;
                }
                assert!(
                    !s.jobs
                        .iter()
                        .any(|j| matches!(j.state, JobState::Failed { .. })),
                    "{s:?}"
                );
                std::thread::sleep(Duration::from_millis(100));
            }
            panic!("no {n} stored twin runs: {:?}", twin.status());
        };
        let r1 = add(&mut store, 1, 1.20);
        let r2 = add(&mut store, 2, 1.24);
        let s = wait_stored(1);
        assert_eq!(s.jobs.len(), 1);
        assert_eq!(
            s.jobs[0].excitation_source,
            format!("measured in runs {r1}, {r2}")
        );
        let r3 = add(&mut store, 3, 1.23);
        let r4 = add(&mut store, 4, 1.42);
        let s = wait_stored(2);
        assert_eq!(s.jobs.len(), 2, "{s:?}");
        assert_eq!(
            s.jobs[1].excitation_source,
            format!("measured in runs {r3}, {r4}")
        );
        let status = twin.wait(Duration::from_millis(50), |_| {}, || false);
        assert!(status.finished && status.error.is_none(), "{status:?}");
        let rows = store.twin_runs(Some(id)).unwrap();
        let amplitudes: Vec<f64> = rows.iter().map(|r| r.amplitude_mm).collect();
        // the windows' means, 1.22 and 1.325, on the 0.02 mm grid
        assert_eq!(rows.len(), 2);
        assert!((amplitudes[0] - 1.22).abs() < 1e-9, "{amplitudes:?}");
        assert!((amplitudes[1] - 1.32).abs() < 1e-9, "{amplitudes:?}");
        assert!(rows
            .iter()
            .all(|r| r.frequency_hz == 58.25 && r.direction == [0.0, 0.0, 1.0]));
        let measured: serde_json::Value =
            serde_json::from_str(rows[1].measured_json.as_deref().unwrap()).unwrap();
        assert_eq!(measured["runs"], serde_json::json!([r3, r4]));
        // the report compares the latest with the four runs (500 + k g)
        let c = comparisons(&store, id).unwrap();
        assert_eq!(c.len(), 1);
        let b = c[0].bench.as_ref().unwrap();
        assert_eq!((b.n, b.mean_g), (4, 502.5));
        assert_eq!(c[0].twin.as_ref().map(|r| r.id), Some(rows[1].id));
        assert_eq!(c[0].twin_runs, 2);
        assert_eq!(c[0].difference_g, Some(rows[1].predicted_mass_g - 502.5));
        assert_eq!(c[0].inside_ci, Some(false));
        let text = report_text(&c, &[]);
        assert!(text.contains("the latest of 2"), "{text}");
        assert!(text.contains("rate, g/s, bench: 10.2 9.8"), "{text}");
        drop(dir);
    }

    /// A measured excitation the model does not cover: the twin run stores nothing, the failure
    /// is a one-line campaign event and the report lists it.
    #[test]
    fn a_twin_run_that_fails_stores_nothing_and_is_logged() {
        use crate::procedure::bench::Excitation as Measured;
        use crate::procedure::driver::RunSink;
        use crate::store::test_support::{begin, campaign, record, store};
        let (_dir, mut store) = store();
        let (c, text) = campaign("replicates = 1\ntreatments = [\"58.33Hz/1.2mm\"]\n");
        let id = store
            .create_campaign(&c, &text, 1, "test rig", "sim", &c.plan(1))
            .unwrap();
        let run = begin(&mut store, id, &Default::default(), 1_796_900_000.0);
        let mut r = record(500.0, 1_796_900_000.0, Vec::new());
        r.excitation = Measured {
            frequency_hz: Some(58.3),
            amplitude_mm: Some(3.0),
            ..Measured::default()
        };
        store.run_sink(run).record(&r).unwrap();
        let twin = start(store.path(), id, TwinSettings::study()).unwrap();
        // first_runs is 2: the one run is taken when the campaign ends
        let status = twin.wait(Duration::from_millis(50), |_| {}, || false);
        assert_eq!(status.jobs.len(), 1, "{status:?}");
        let JobState::Failed { error } = &status.jobs[0].state else {
            panic!("{status:?}");
        };
        assert!(
            error.contains("3 mm") && error.contains("2.5 mm"),
            "{error}"
        );
        assert!(!error.contains('\n'));
        assert!(store.twin_runs(None).unwrap().is_empty());
        let f = failures(&store, id).unwrap();
        assert_eq!(f.len(), 1);
        assert!(
            f[0].starts_with("58.33Hz/1.2mm: twin: excitation amplitude 3 mm"),
            "{f:?}"
        );
        assert!(comparisons(&store, id).unwrap().is_empty());
        assert!(report_text(&[], &f).contains("twin failed: 58.33Hz/1.2mm"));
    }
}
