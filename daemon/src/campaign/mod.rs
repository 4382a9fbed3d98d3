//! The campaign runner: runs a stored campaign's planned replicates in order, handles pause
//! (after the current run, or now: the current run is aborted and repeated), resume and abort,
//! repeats flagged runs, recovers after a crash, and reports progress.
//!
//! Crash safety comes from the store: every transition is committed before its commands run, and
//! [`Store::claim`] marks a run left `running` by a dead process `interrupted` (its data kept),
//! so the next [`run_campaign`] repeats that replicate.
//!
//! Each run's collection is watched for an arch or stall ([`crate::procedure::arch`]): the
//! runner builds the discharge model ([`RunnerOptions::rom`], the study's Table 14 unless
//! fitted to the twin) updated with the campaign's completed valid runs so far
//! ([`Rom::update`]), evaluates it at the treatment's excitation (the mean measured in its
//! valid runs so far, else its nominal one), the procedure's metering speed and the urea's
//! cohesion, and tells [`CampaignProgress::alarm`] of an alarm as it is raised. With the twin
//! alongside ([`RunnerOptions::twin_refit`]) the model's shape is refitted before each run to
//! the twin's predictions stored so far ([`twin::fit_rom`]): a prediction that arrives
//! mid-campaign judges the runs after it.
//!
//! A shutdown signal ([`crate::shutdown`], seen through [`Control::shutdown_signal`]) ends the
//! campaign as [`CampaignOutcome::Interrupted`]: the drives are stopped (and the stop confirmed
//! by the motor's driver), the run it cut short is stored `interrupted` with reason
//! `signal: SIGINT` (or `SIGTERM`) and repeated on resume, and the campaign is `paused`.
//!
//! The operator's STOP ([`Control::stopped`], the dashboard's button: the motor was already
//! stopped by whoever pressed it) aborts the current run with the stop's reason, not as a fault
//! (its replicate is repeated on resume), and pauses the campaign.

pub mod report;
pub mod twin;

use crate::procedure::arch::{ArchAlarm, ArchRule, ArchWatch};
use crate::procedure::bench::{Bench, Operator};
use crate::procedure::driver::{
    run_replicate_observed, DriverError, ReplicateObserver, ReplicateOutcome, ReplicateProgress,
};
use crate::procedure::machine::Replicate;
use crate::shutdown::{Shutdown, Signal};
use crate::store::{
    config_version, CampaignStatus, ControlRequest, PlannedRow, RunStart, Store, StoreError,
};
use rig_config::campaign::{CampaignError, CampaignSpec, ProcedureSpec};
use rig_config::treatment::Treatment;
use sim_twin::twin::rom::{intensity, BenchDischarge, Rom, RomInput};

/// What went wrong running a campaign.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CampaignRunError {
    /// The database failed.
    #[error(transparent)]
    Store(#[from] StoreError),
    /// Recording a run failed (drives were stopped).
    #[error(transparent)]
    Driver(#[from] DriverError),
    /// The stored campaign's TOML no longer validates.
    #[error("stored campaign: {0}")]
    Spec(#[from] CampaignError),
    /// The campaign is finished.
    #[error("campaign {id} is {status}: nothing to resume")]
    Finished {
        /// Campaign id.
        id: i64,
        /// Its status.
        status: &'static str,
    },
}

/// How a call of [`run_campaign`] ended.
#[derive(Debug, Clone, PartialEq)]
pub enum CampaignOutcome {
    /// Every planned run has a valid run (or used up its attempts).
    Completed,
    /// Paused; `rigd campaign resume` goes on.
    Paused(String),
    /// Aborted.
    Aborted(String),
    /// Stopped by a shutdown signal; the campaign is paused (see the module docs).
    Interrupted(Interruption),
}

/// How a shutdown signal ended a campaign's runner.
#[derive(Debug, Clone, PartialEq)]
pub struct Interruption {
    /// The signal.
    pub signal: Signal,
    /// The run it cut short (stored `interrupted`, repeated on resume); `None` when it came
    /// between runs.
    pub run_id: Option<i64>,
    /// The stop of the drives after the signal, as the drivers confirmed it (`Err`: what
    /// failed; the motor's guard and the rig MCU's watchdog are still there, but nobody
    /// confirmed the stop).
    pub motor_stop: Result<(), String>,
}

impl CampaignOutcome {
    /// The status the campaign is left in.
    pub fn status(&self) -> CampaignStatus {
        match self {
            Self::Completed => CampaignStatus::Completed,
            Self::Paused(_) | Self::Interrupted(_) => CampaignStatus::Paused,
            Self::Aborted(_) => CampaignStatus::Aborted,
        }
    }
}

/// Where control requests come from besides the database (stdin, the web, tests).
pub trait Control {
    /// A pending request, if any.
    fn poll(&mut self) -> Option<ControlRequest>;
    /// The shutdown signal the process got, if any: the runner stops the current run at once
    /// and stores it `interrupted` (see the module docs). None by default.
    fn shutdown_signal(&mut self) -> Option<Signal> {
        None
    }
    /// The operator pressed STOP (the motor is stopped already): `Some(reason)` from then on.
    /// The runner aborts the current run with `reason` (not a fault: it is repeated on resume),
    /// stores it and pauses the campaign. None by default.
    fn stopped(&mut self) -> Option<String> {
        None
    }
}

/// Another control source, with the process's shutdown signal.
#[derive(Debug)]
pub struct WithShutdown<C> {
    /// Where the requests come from.
    pub inner: C,
    /// The process's shutdown.
    pub shutdown: Shutdown,
}

impl<C: Control> Control for WithShutdown<C> {
    fn poll(&mut self) -> Option<ControlRequest> {
        self.inner.poll()
    }
    fn shutdown_signal(&mut self) -> Option<Signal> {
        self.shutdown
            .requested()
            .or_else(|| self.inner.shutdown_signal())
    }
    fn stopped(&mut self) -> Option<String> {
        self.inner.stopped()
    }
}

impl<C: Control + ?Sized> Control for &mut C {
    fn poll(&mut self) -> Option<ControlRequest> {
        (**self).poll()
    }
    fn shutdown_signal(&mut self) -> Option<Signal> {
        (**self).shutdown_signal()
    }
    fn stopped(&mut self) -> Option<String> {
        (**self).stopped()
    }
}

impl<C: Control + ?Sized> Control for Box<C> {
    fn poll(&mut self) -> Option<ControlRequest> {
        (**self).poll()
    }
    fn shutdown_signal(&mut self) -> Option<Signal> {
        (**self).shutdown_signal()
    }
    fn stopped(&mut self) -> Option<String> {
        (**self).stopped()
    }
}

/// Stop the drives, motor first, and say whether the drivers confirmed it.
fn confirm_stop(bench: &mut dyn Bench) -> Result<(), String> {
    let motor = bench.set_vibration_rpm(0.0);
    let wheel = bench.set_metering_rpm(0.0);
    match (motor, wheel) {
        (Ok(()), Ok(())) => Ok(()),
        (Err(m), Ok(())) => Err(format!("motor: {m}")),
        (Ok(()), Err(w)) => Err(format!("metering wheel: {w}")),
        (Err(m), Err(w)) => Err(format!("motor: {m}; metering wheel: {w}")),
    }
}

/// No control source.
#[derive(Debug, Default, Clone, Copy)]
pub struct NoControl;

impl Control for NoControl {
    fn poll(&mut self) -> Option<ControlRequest> {
        None
    }
}

/// Control requests from a channel.
#[derive(Debug)]
pub struct ChannelControl(pub std::sync::mpsc::Receiver<ControlRequest>);

impl Control for ChannelControl {
    fn poll(&mut self) -> Option<ControlRequest> {
        self.0.try_recv().ok()
    }
}

/// Told what the runner is doing.
pub trait CampaignProgress {
    /// Starting: `done` of `planned` runs already valid.
    fn start(&mut self, _planned: u32, _done: u32) {}
    /// A run begins.
    fn run_started(&mut self, _planned: &PlannedRow, _attempt: u32, _run_id: i64) {}
    /// Within a run.
    fn replicate(&mut self, _p: ReplicateProgress) {}
    /// Run `run_id` raised an arch/stall alarm (already stored with the run; the run goes on
    /// to its end and is flagged). [`ArchAlarm::live`] is its live-page `alarm` event.
    fn alarm(&mut self, _run_id: i64, _alarm: &ArchAlarm) {}
    /// The discharge model the alarm judges the runs by changed ([`RunnerOptions::twin_refit`]:
    /// the twin's predictions were fitted, or the fit was refused); `words` says which, as the
    /// `discharge-model` campaign event stores it.
    fn discharge_model(&mut self, _words: &str) {}
    /// A run ended; `line` says how.
    fn run_finished(&mut self, _valid: bool, _line: &str) {}
    /// The runner stops.
    fn finish(&mut self, _outcome: &CampaignOutcome) {}
}

/// Reports nothing.
#[derive(Debug, Default, Clone, Copy)]
pub struct NoProgress;

impl CampaignProgress for NoProgress {}

/// Everything the runner drives.
pub struct RunnerParts<'a> {
    /// The bench.
    pub bench: &'a mut dyn Bench,
    /// The operator.
    pub operator: &'a mut dyn Operator,
    /// Extra control source.
    pub control: &'a mut dyn Control,
    /// Progress reporting.
    pub progress: &'a mut dyn CampaignProgress,
}

/// How the runner judges each run's discharge (see the module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct RunnerOptions {
    /// The discharge model before the campaign's own runs update it: the study's Table 14
    /// ([`Rom::table_14`], the default) or a fit to the twin ([`Rom::fit_twin`]).
    pub rom: Rom,
    /// The urea's particle–particle JKR surface energy, J/m² (the rig file's `[twin]`; 0: no
    /// cohesion, the study's calibration).
    pub surface_energy_j_per_m2: f64,
    /// When to raise the arch/stall alarm; `None` watches nothing.
    pub arch: Option<ArchRule>,
    /// Take the model's shape from the campaign's own twin predictions as they are stored
    /// (`rigd campaign --twin`, `"twin": true`): before each run, [`twin::fit_rom`] on what
    /// the twin has stored so far, [`RunnerOptions::rom`] while it gives no fit. Each change of
    /// the model is logged as a `discharge-model` campaign event.
    pub twin_refit: bool,
}

impl RunnerOptions {
    /// The options of a campaign on a rig whose `[twin]` is `materials` (its urea–urea surface
    /// energy is the cohesion the model is evaluated at), with the twin alongside or not.
    pub fn for_rig(materials: &rig_config::twin::TwinConfig, twin: bool) -> Self {
        Self {
            surface_energy_j_per_m2: materials.particle_particle.surface_energy_j_per_m2,
            twin_refit: twin,
            ..Self::default()
        }
    }
}

impl Default for RunnerOptions {
    fn default() -> Self {
        Self {
            rom: Rom::table_14(),
            surface_energy_j_per_m2: 0.0,
            arch: Some(ArchRule::STANDARD),
            twin_refit: false,
        }
    }
}

/// The campaign's completed valid runs as the discharge model takes them, with their
/// treatments: measured excitation (nominal where unmeasured), measured wheel speed (the
/// procedure's where unrecorded), collection time and mass.
fn bench_discharges(
    store: &Store,
    id: i64,
    treatments: &[Treatment],
    procedure: &ProcedureSpec,
    surface_energy_j_per_m2: f64,
) -> Result<Vec<(String, BenchDischarge)>, StoreError> {
    let table = store.export(id, true)?;
    let col = |name: &str| table.columns.iter().position(|c| c == name);
    let (Some(tr), Some(f), Some(a), Some(n), Some(m), Some(c)) = (
        col("treatment"),
        col("measured_frequency_hz"),
        col("measured_amplitude_mm"),
        col("metering_speed_rpm"),
        col("mass_g"),
        col("collect_s"),
    ) else {
        return Ok(Vec::new());
    };
    let mut out = Vec::new();
    for row in &table.rows {
        let num = |i: usize| row.get(i).and_then(serde_json::Value::as_f64);
        let Some(name) = row.get(tr).and_then(serde_json::Value::as_str) else {
            continue;
        };
        let (Some(mass_g), Some(collect_s)) = (num(m), num(c)) else {
            continue;
        };
        let nominal = treatments.iter().find(|t| t.name == name);
        let gamma = match (num(f), num(a)) {
            (Some(f), Some(a)) => intensity(f, a),
            _ => nominal.map_or(0.0, |t| intensity(t.frequency_hz, t.amplitude_mm)),
        };
        out.push((
            name.to_string(),
            BenchDischarge {
                input: RomInput {
                    metering_rpm: num(n).unwrap_or(procedure.metering_speed_rpm),
                    intensity: gamma,
                    surface_energy_j_per_m2,
                },
                collect_s,
                mass_g,
            },
        ));
    }
    Ok(out)
}

/// What the discharge model is asked of a run of `treatment`: the procedure's wheel speed, the
/// mean intensity its valid runs measured so far (its nominal one before any), the cohesion.
fn run_input(
    treatment: &Treatment,
    procedure: &ProcedureSpec,
    bench: &[(String, BenchDischarge)],
    surface_energy_j_per_m2: f64,
) -> RomInput {
    let measured: Vec<f64> = bench
        .iter()
        .filter(|(name, _)| *name == treatment.name)
        .map(|(_, d)| d.input.intensity)
        .collect();
    let gamma = rig_stats::descriptive::mean(&measured)
        .unwrap_or_else(|| intensity(treatment.frequency_hz, treatment.amplitude_mm));
    RomInput {
        metering_rpm: procedure.metering_speed_rpm,
        intensity: gamma,
        surface_energy_j_per_m2,
    }
}

/// The runner's observer of one replicate: progress and alarms to the campaign's progress.
struct RunObserver<'a> {
    progress: &'a mut dyn CampaignProgress,
    run_id: i64,
}

impl ReplicateObserver for RunObserver<'_> {
    fn progress(&mut self, p: ReplicateProgress) {
        self.progress.replicate(p);
    }
    fn alarm(&mut self, alarm: &ArchAlarm) {
        self.progress.alarm(self.run_id, alarm);
    }
}

/// Run (or resume) campaign `id` in `store` until it completes, pauses or aborts, with the
/// default [`RunnerOptions`] (the study's discharge model, the standard arch alarm).
///
/// `control_db` is a second connection to the same database, used to poll requests made by
/// other processes (`rigd campaign pause`) while `store` records the run.
pub fn run_campaign(
    store: &mut Store,
    control_db: &mut Store,
    id: i64,
    parts: RunnerParts<'_>,
) -> Result<CampaignOutcome, CampaignRunError> {
    run_campaign_with(store, control_db, id, parts, &RunnerOptions::default())
}

/// [`run_campaign`] with `options`.
pub fn run_campaign_with(
    store: &mut Store,
    control_db: &mut Store,
    id: i64,
    parts: RunnerParts<'_>,
    options: &RunnerOptions,
) -> Result<CampaignOutcome, CampaignRunError> {
    let row = store.campaign(id)?;
    match row.status {
        CampaignStatus::Completed => {
            return Err(CampaignRunError::Finished {
                id,
                status: "completed",
            })
        }
        CampaignStatus::Aborted => {
            return Err(CampaignRunError::Finished {
                id,
                status: "aborted",
            })
        }
        _ => {}
    }
    let campaign = CampaignSpec::from_toml(&row.spec_toml)?.validate()?;
    let treatments = store.treatments(id)?;
    store.claim(id)?;
    if let Some(t) = store.latest_bench_time(id)? {
        // A resumed campaign's times go on from where they stopped, never back.
        parts.bench.not_before(t);
    }
    let cfg_version = config_version(&row.spec_toml);
    let rig = parts.bench.describe();
    let max_attempts = campaign.procedure.max_attempts;
    let p0 = store.progress(id)?;
    parts.progress.start(p0.planned, p0.done);
    // The discharge model last logged (twin refits only).
    let mut model_logged: Option<String> = None;

    let outcome = loop {
        if let Some(signal) = parts.control.shutdown_signal() {
            break CampaignOutcome::Interrupted(Interruption {
                signal,
                run_id: None,
                motor_stop: confirm_stop(parts.bench),
            });
        }
        // Requests that arrived between runs.
        let mut pause_after = false;
        if let Some(reason) = parts.control.stopped() {
            break CampaignOutcome::Paused(format!("{reason} between runs"));
        }
        let mut between: Option<ControlRequest> = parts.control.poll();
        if between.is_none() {
            between = control_db.take_request(id)?;
        }
        match between {
            Some(ControlRequest::Abort) => break CampaignOutcome::Aborted("aborted".into()),
            Some(ControlRequest::PauseAfterRun) | Some(ControlRequest::PauseNow) => {
                break CampaignOutcome::Paused("paused between runs".into())
            }
            // Load confirmations answer the load prompt only (the store never hands them here).
            Some(ControlRequest::ConfirmLoad) | None => {}
        }
        let Some((planned, attempt)) = store.next_planned(id, max_attempts)? else {
            break CampaignOutcome::Completed;
        };
        let Some(treatment) = treatments.iter().find(|t| t.name == planned.treatment) else {
            break CampaignOutcome::Aborted(format!(
                "planned run {} names treatment {:?}, which the campaign lacks",
                planned.position + 1,
                planned.treatment
            ));
        };
        let run_id = store.begin_run(&RunStart {
            campaign_id: id,
            planned: &planned,
            attempt,
            treatment,
            metadata: &campaign.metadata,
            charge_kg: campaign.procedure.charge_kg,
            settle_s: campaign.procedure.settle_s,
            collect_s: campaign.procedure.collect_s,
            rig: &rig,
            config_version: &cfg_version,
            t_unix_s: parts.bench.now_s(),
        })?;
        parts.progress.run_started(&planned, attempt, run_id);
        parts.bench.prepare(treatment, run_id as u64);
        let mut machine = Replicate::new(treatment.clone(), campaign.procedure);
        if let Some(rule) = options.arch {
            let cohesion = options.surface_energy_j_per_m2;
            let bench = bench_discharges(store, id, &treatments, &campaign.procedure, cohesion)?;
            let runs: Vec<BenchDischarge> = bench.iter().map(|(_, d)| *d).collect();
            let base = if options.twin_refit {
                let fit = twin::fit_rom(store, id, campaign.procedure.collect_s)?;
                let words = fit.describe();
                if model_logged.as_deref() != Some(words.as_str()) {
                    store.log_twin_event(id, "discharge-model", &words)?;
                    parts.progress.discharge_model(&words);
                    model_logged = Some(words);
                }
                match fit {
                    twin::TwinFit::Fitted { rom, .. } => rom,
                    _ => options.rom.clone(),
                }
            } else {
                options.rom.clone()
            };
            let rom = base.updated(&runs);
            let input = run_input(treatment, &campaign.procedure, &bench, cohesion);
            machine = machine.with_arch_watch(ArchWatch::new(rom, input, rule));
        }
        let mut stop_request: Option<ControlRequest> = None;
        let mut db_error: Option<StoreError> = None;
        let outcome = {
            let control = &mut *parts.control;
            let progress = &mut *parts.progress;
            let mut interrupt = || {
                if let Some(signal) = control.shutdown_signal() {
                    return Some(signal.reason());
                }
                if let Some(reason) = control.stopped() {
                    stop_request = Some(ControlRequest::PauseNow);
                    return Some(reason);
                }
                let req = match control.poll() {
                    Some(r) => Some(r),
                    None => match control_db.take_request(id) {
                        Ok(r) => r,
                        Err(e) => {
                            db_error = Some(e);
                            Some(ControlRequest::PauseNow)
                        }
                    },
                };
                match req {
                    Some(ControlRequest::PauseAfterRun) => {
                        pause_after = true;
                        None
                    }
                    Some(r @ ControlRequest::PauseNow) => {
                        stop_request = Some(r);
                        Some("pause now: run aborted, to be repeated".to_string())
                    }
                    Some(r @ ControlRequest::Abort) => {
                        stop_request = Some(r);
                        Some("campaign aborted".to_string())
                    }
                    Some(ControlRequest::ConfirmLoad) | None => None,
                }
            };
            let mut observer = RunObserver { progress, run_id };
            let mut sink = store.run_sink(run_id);
            run_replicate_observed(
                &mut machine,
                parts.bench,
                parts.operator,
                &mut sink,
                &mut interrupt,
                &mut observer,
            )?
        };
        if let Some(e) = db_error {
            return Err(e.into());
        }
        let label = format!(
            "run {run_id}: #{} {} replicate {} attempt {attempt}",
            planned.position + 1,
            planned.treatment,
            planned.replicate
        );
        match outcome {
            ReplicateOutcome::Recorded(rec) => {
                let valid = !rec.flagged();
                let line = match (rec.mass_g, valid) {
                    (Some(m), true) => format!("{label}: {m:.2} g"),
                    (m, _) => format!(
                        "{label}: FLAGGED ({}){}",
                        rec.flag_reasons().join("; "),
                        m.map(|m| format!(", {m:.2} g kept out of the statistics"))
                            .unwrap_or_default()
                    ),
                };
                parts.progress.run_finished(valid, &line);
            }
            ReplicateOutcome::Aborted { .. } if parts.control.shutdown_signal().is_some() => {
                let signal = parts.control.shutdown_signal().unwrap_or(Signal::Interrupt);
                // The drives first (the shutdown already fired the motor's guard), then the record.
                let motor_stop = confirm_stop(parts.bench);
                store.interrupt_run(run_id, &signal.reason(), parts.bench.now_s())?;
                parts.progress.run_finished(
                    false,
                    &format!("{label}: interrupted ({}; to be repeated)", signal.reason()),
                );
                break CampaignOutcome::Interrupted(Interruption {
                    signal,
                    run_id: Some(run_id),
                    motor_stop,
                });
            }
            ReplicateOutcome::Aborted { .. } if parts.control.stopped().is_some() => {
                // Whatever the driver saw last (a ramp the hold refused is no device fault), the
                // operator stopped this run: repeated on resume.
                let reason = parts.control.stopped().unwrap_or_default();
                store.abort_run(run_id, &reason, false, parts.bench.now_s())?;
                parts
                    .progress
                    .run_finished(false, &format!("{label}: aborted ({reason})"));
                break CampaignOutcome::Paused(format!(
                    "{reason}: run {run_id} ({} replicate {}) will be repeated",
                    planned.treatment, planned.replicate
                ));
            }
            ReplicateOutcome::Aborted { reason, fault } => {
                store.abort_run(run_id, &reason, fault, parts.bench.now_s())?;
                parts
                    .progress
                    .run_finished(false, &format!("{label}: aborted ({reason})"));
                match stop_request {
                    Some(ControlRequest::Abort) => {
                        break CampaignOutcome::Aborted("aborted during a run".into())
                    }
                    Some(_) => {
                        break CampaignOutcome::Paused(format!(
                            "paused now; run {run_id} ({} replicate {}) will be repeated",
                            planned.treatment, planned.replicate
                        ))
                    }
                    None if fault => {
                        break CampaignOutcome::Paused(format!(
                            "run {run_id} aborted: {reason}; fix the bench and resume"
                        ))
                    }
                    None => {}
                }
            }
        }
        if pause_after {
            break CampaignOutcome::Paused("paused after the current run".into());
        }
    };
    let note = match &outcome {
        CampaignOutcome::Completed => None,
        CampaignOutcome::Paused(n) | CampaignOutcome::Aborted(n) => Some(n.clone()),
        CampaignOutcome::Interrupted(i) => Some(match i.run_id {
            Some(run) => format!(
                "interrupted by {}; run {run} will be repeated",
                i.signal.name()
            ),
            None => format!("interrupted by {} between runs", i.signal.name()),
        }),
    };
    store.set_status(id, outcome.status(), note.as_deref())?;
    parts.progress.finish(&outcome);
    Ok(outcome)
}
