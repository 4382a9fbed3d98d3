//! The driver loop: executes a [`Replicate`] against a [`Bench`], committing every transition to
//! a [`RunSink`] before carrying out its commands.
//!
//! The driver owns the polling (balance, motor speed, hopper), the timing, and the data of the
//! run (balance series, speeds, captures); the machine owns the decisions. Device faults abort
//! the replicate (motor first); a sink failure stops the drives and ends the run with an error,
//! since nothing may happen that is not recorded.

use super::arch::ArchAlarm;
use super::bench::{
    BalanceSample, Bench, BenchError, CaptureFile, Environment, Excitation, Operator,
    OperatorAnswer,
};
use super::curve::{rate_curve, temporal_cv_percent, RatePoint};
use super::machine::{Command, Event, Measurements, Replicate, State, Transition};
use rig_config::treatment::ExcitationCheck;
use serde::Serialize;
use std::collections::VecDeque;

/// Balance readings are handed to the sink in batches of this many.
const SAMPLE_BATCH: usize = 50;

/// Where a run's record goes (the store implements it).
pub trait RunSink {
    /// Commit a state change (before its commands run).
    fn transition(&mut self, transition: &Transition) -> Result<(), SinkError>;
    /// Commit balance readings taken during the run.
    fn balance_samples(&mut self, samples: &[BalanceSample]) -> Result<(), SinkError>;
    /// Commit the finished run's record.
    fn record(&mut self, record: &RunRecord) -> Result<(), SinkError>;
}

/// A sink could not commit.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct SinkError(pub String);

/// What went wrong driving a replicate (device faults are not errors: they abort the run).
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DriverError {
    /// The record could not be committed; the drives were stopped.
    #[error("recording the run failed (drives stopped): {0}")]
    Sink(#[from] SinkError),
}

/// Everything recorded for a finished run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunRecord {
    /// Tare, final, collection times, hopper charge.
    pub measurements: Measurements,
    /// Discharged mass: stable final minus tare, g.
    pub mass_g: Option<f64>,
    /// Achieved vibration-motor speed during collection, r/min: the analysis of the run's
    /// capture (60 × its frequency), else the mean of the live estimates.
    pub achieved_speed_rpm: Option<f64>,
    /// Mean of the closed loop's live speed estimates during collection, r/min.
    pub live_speed_rpm: Option<f64>,
    /// Mean metering-wheel speed during collection, r/min.
    pub metering_speed_rpm: Option<f64>,
    /// Measured excitation.
    pub excitation: Excitation,
    /// Excitation against the treatment's tolerance.
    pub check: ExcitationCheck,
    /// Discharge-rate curve.
    pub rate_curve: Vec<RatePoint>,
    /// Temporal CV of the discharge rate, %.
    pub discharge_cv_percent: Option<f64>,
    /// Raw captures to store.
    #[serde(skip)]
    pub captures: Vec<CaptureFile>,
    /// Lab conditions from sensors.
    pub environment: Environment,
    /// Arch/stall alarms raised during the collection.
    pub alarms: Vec<ArchAlarm>,
}

impl RunRecord {
    /// Flagged: excitation outside tolerance, no mass, or an arch/stall alarm.
    pub fn flagged(&self) -> bool {
        !self.check.ok() || self.mass_g.is_none() || !self.alarms.is_empty()
    }

    /// Why it is flagged, in plain words (empty when it is not).
    pub fn flag_reasons(&self) -> Vec<String> {
        let mut reasons = self.check.reasons.clone();
        if self.mass_g.is_none() {
            reasons.push("no discharged mass".into());
        }
        reasons.extend(self.alarms.iter().map(ArchAlarm::flag_reason));
        reasons
    }
}

/// How a replicate ended.
#[derive(Debug, Clone, PartialEq)]
pub enum ReplicateOutcome {
    /// Recorded (possibly flagged).
    Recorded(Box<RunRecord>),
    /// Aborted.
    Aborted {
        /// Why.
        reason: String,
        /// Because a device failed or timed out (rather than on request)?
        fault: bool,
    },
}

/// Progress of a replicate, reported as it runs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReplicateProgress {
    /// Current state.
    pub state: State,
    /// Seconds left in the state, if it has a deadline (settle countdown, collection).
    pub remaining_s: Option<f64>,
}

/// Told how a replicate goes: its progress and its alarms as they happen.
pub trait ReplicateObserver {
    /// The state and the time left in it.
    fn progress(&mut self, p: ReplicateProgress);
    /// An arch/stall alarm was raised (and committed).
    fn alarm(&mut self, _alarm: &ArchAlarm) {}
}

impl<F: FnMut(ReplicateProgress)> ReplicateObserver for F {
    fn progress(&mut self, p: ReplicateProgress) {
        self(p)
    }
}

struct Ctx<'a, B: ?Sized, S: ?Sized> {
    bench: &'a mut B,
    operator: &'a mut dyn Operator,
    sink: &'a mut S,
    pending: VecDeque<Event>,
    series: Vec<BalanceSample>,
    unsent: usize,
    speeds: Vec<f64>,
    metering: Vec<f64>,
    capture: Option<super::bench::CaptureResult>,
    fault: Option<String>,
    /// Device failures of commands so far.
    faults: u32,
    requested: bool,
    stop_errors: Vec<String>,
    /// A simulated pour under way ([`Bench::simulated_pour_s`]).
    pour: Option<Pour>,
}

/// A simulated operator's pour: when it ends, what it pours, and whether its end confirms the
/// load (`procedure.load = "confirm"`) or the hopper load cell is to see it.
#[derive(Debug, Clone, Copy)]
struct Pour {
    due_s: f64,
    charge_kg: f64,
    confirms: bool,
}

impl<B: Bench + ?Sized, S: RunSink + ?Sized> Ctx<'_, B, S> {
    fn flush(&mut self) -> Result<(), SinkError> {
        if self.unsent > 0 {
            let from = self.series.len() - self.unsent;
            self.sink.balance_samples(&self.series[from..])?;
            self.unsent = 0;
        }
        Ok(())
    }

    fn push_reading(&mut self, r: BalanceSample) -> Result<(), SinkError> {
        self.series.push(r);
        self.unsent += 1;
        if self.unsent >= SAMPLE_BATCH {
            self.flush()?;
        }
        Ok(())
    }

    /// Stop the drives, motor first, ignoring errors (used when the record itself failed).
    fn emergency_stop(&mut self) {
        let _ = self.bench.set_vibration_rpm(0.0);
        let _ = self.bench.set_metering_rpm(0.0);
    }

    /// Read stable balance readings until one is stable or `timeout_s` passes.
    fn stable_reading(
        &mut self,
        timeout_s: f64,
        record: bool,
    ) -> Result<Result<f64, String>, SinkError> {
        let until = self.bench.now_s() + timeout_s;
        loop {
            match self.bench.read_balance() {
                Ok(r) => {
                    if record {
                        self.push_reading(r)?;
                    }
                    if r.stable && r.mass_g.is_finite() {
                        return Ok(Ok(r.mass_g));
                    }
                }
                Err(e) => return Ok(Err(e.to_string())),
            }
            let now = self.bench.now_s();
            if now >= until {
                return Ok(Err(format!("balance not stable within {timeout_s} s")));
            }
            let next = now + self.bench.poll_period_s();
            self.bench.wait_until(next);
        }
    }

    /// Start the simulated operator's pour of `charge_kg`, if the bench has one (waited out in
    /// the await-load state, where stops and signals are seen): whether it did.
    fn start_pour(&mut self, charge_kg: f64, confirms: bool) -> bool {
        let Some(pour_s) = self.bench.simulated_pour_s() else {
            return false;
        };
        self.pour = Some(Pour {
            due_s: self.bench.now_s() + pour_s,
            charge_kg,
            confirms,
        });
        true
    }

    fn execute(&mut self, machine: &Replicate, command: Command) -> Result<(), SinkError> {
        let result: Result<Option<Event>, BenchError> = match command {
            Command::PromptLoad { charge_kg } => {
                if self.start_pour(charge_kg, true) {
                    Ok(None)
                } else if self.bench.simulate_loading(charge_kg) {
                    Ok(Some(Event::LoadConfirmed))
                } else {
                    let what = format!(
                        "load {charge_kg} kg of urea for {}",
                        machine.treatment().name
                    );
                    let asked = std::time::Instant::now();
                    let answer = self.operator.confirm_load(charge_kg, &what);
                    self.bench.real_time_passed(asked.elapsed().as_secs_f64());
                    match answer {
                        OperatorAnswer::Loaded => Ok(Some(Event::LoadConfirmed)),
                        OperatorAnswer::Abort(reason) => {
                            self.requested = true;
                            Ok(Some(Event::Abort { reason }))
                        }
                    }
                }
            }
            Command::WatchHopper { .. } => {
                let charge_kg = machine.procedure().charge_kg;
                if !self.start_pour(charge_kg, false) && !self.bench.simulate_loading(charge_kg) {
                    let what = format!(
                        "load {charge_kg} kg of urea for {} (the hopper load cell detects it)",
                        machine.treatment().name
                    );
                    self.operator.announce_load(charge_kg, &what);
                }
                Ok(None)
            }
            Command::ReadTare => {
                let timeout = machine.procedure().stable_timeout_s;
                match self.stable_reading(timeout, false)? {
                    Ok(mass_g) => Ok(Some(Event::TareRead { mass_g })),
                    Err(m) => Err(BenchError::new("balance", format!("tare: {m}"))),
                }
            }
            Command::StartVibration { rpm } => self.bench.set_vibration_rpm(rpm).map(|_| None),
            Command::StartCapture => self.bench.start_capture().map(|_| None),
            Command::StartMetering { rpm } => self.bench.set_metering_rpm(rpm).map(|_| None),
            Command::StopVibration => self.stop(|b| b.set_vibration_rpm(0.0)),
            Command::StopMetering => self.stop(|b| b.set_metering_rpm(0.0)),
            Command::StopCapture => match self.bench.stop_capture() {
                Ok(c) => {
                    self.capture = Some(c);
                    Ok(None)
                }
                Err(e) => {
                    self.stop_errors.push(e.to_string());
                    Ok(None)
                }
            },
            Command::AwaitStableBalance | Command::Record => Ok(None),
        };
        match result {
            Ok(Some(event)) => self.pending.push_back(event),
            Ok(None) => {}
            Err(e) => {
                let reason = format!("device fault: {e}");
                self.fault = Some(reason.clone());
                self.faults += 1;
                self.pending.push_front(Event::Abort { reason });
            }
        }
        Ok(())
    }

    fn stop(
        &mut self,
        f: impl FnOnce(&mut B) -> Result<(), BenchError>,
    ) -> Result<Option<Event>, BenchError> {
        // A failing stop is recorded but never stops the other stops from running.
        if let Err(e) = f(self.bench) {
            self.stop_errors.push(e.to_string());
        }
        Ok(None)
    }
}

/// Run one replicate to its end.
///
/// `interrupt` is polled between steps: `Some(reason)` aborts the run (pause-now, abort).
/// `progress` is told the state and the time left in it.
pub fn run_replicate<B: Bench + ?Sized, S: RunSink + ?Sized>(
    machine: &mut Replicate,
    bench: &mut B,
    operator: &mut dyn Operator,
    sink: &mut S,
    interrupt: &mut dyn FnMut() -> Option<String>,
    mut progress: &mut dyn FnMut(ReplicateProgress),
) -> Result<ReplicateOutcome, DriverError> {
    run_replicate_observed(machine, bench, operator, sink, interrupt, &mut progress)
}

/// [`run_replicate`] telling `observer` of its alarms as well as its progress.
pub fn run_replicate_observed<B: Bench + ?Sized, S: RunSink + ?Sized>(
    machine: &mut Replicate,
    bench: &mut B,
    operator: &mut dyn Operator,
    sink: &mut S,
    interrupt: &mut dyn FnMut() -> Option<String>,
    observer: &mut dyn ReplicateObserver,
) -> Result<ReplicateOutcome, DriverError> {
    let mut ctx = Ctx {
        bench,
        operator,
        sink,
        pending: VecDeque::from([Event::Start]),
        series: Vec::new(),
        unsent: 0,
        speeds: Vec::new(),
        metering: Vec::new(),
        capture: None,
        fault: None,
        faults: 0,
        requested: false,
        stop_errors: Vec::new(),
        pour: None,
    };
    let result = drive(machine, &mut ctx, interrupt, observer);
    if result.is_err() {
        ctx.emergency_stop();
    }
    result
}

fn drive<B: Bench + ?Sized, S: RunSink + ?Sized>(
    machine: &mut Replicate,
    ctx: &mut Ctx<'_, B, S>,
    interrupt: &mut dyn FnMut() -> Option<String>,
    observer: &mut dyn ReplicateObserver,
) -> Result<ReplicateOutcome, DriverError> {
    let mut alarms_told = 0;
    loop {
        if let Some(event) = ctx.pending.pop_front() {
            let now = ctx.bench.now_s();
            let step = machine.handle(now, event);
            if let Some(tr) = &step.transition {
                ctx.flush()?;
                ctx.sink.transition(tr)?;
                for a in &machine.alarms()[alarms_told..] {
                    observer.alarm(a);
                }
                alarms_told = machine.alarms().len();
                observer.progress(ReplicateProgress {
                    state: tr.to,
                    remaining_s: machine.deadline_s().map(|d| (d - now).max(0.0)),
                });
            }
            for command in step.commands {
                let faults_before = ctx.faults;
                ctx.execute(machine, command)?;
                if ctx.faults != faults_before {
                    // A device failed: the abort (motor first) comes before the step's other
                    // commands, which are dropped (no wheel starts after a failed capture).
                    break;
                }
            }
            continue;
        }
        let state = machine.state();
        if state == State::Done {
            break;
        }
        if state == State::Aborted {
            ctx.flush()?;
            let reason = machine.abort_reason().unwrap_or("aborted").to_string();
            return Ok(ReplicateOutcome::Aborted {
                fault: ctx.fault.is_some() || !ctx.requested,
                reason,
            });
        }
        if let Some(reason) = interrupt() {
            ctx.requested = true;
            ctx.pending.push_back(Event::Abort { reason });
            continue;
        }
        let period = ctx.bench.poll_period_s();
        let now = ctx.bench.now_s();
        let deadline = machine.deadline_s();
        let next = deadline.map_or(now + period, |d| d.min(now + period).max(now));
        match state {
            State::Prepare | State::Tare | State::Done | State::Aborted => {
                // Waiting on a command's event that never came: should not happen.
                ctx.pending.push_back(Event::Abort {
                    reason: format!("internal: no event in state {}", state.as_str()),
                });
            }
            State::AwaitLoad => {
                if let Some(pour) = ctx.pour {
                    if now < pour.due_s {
                        ctx.bench.wait_until(pour.due_s.min(now + 1.0));
                        continue;
                    }
                    ctx.pour = None;
                    ctx.bench.simulate_loading(pour.charge_kg);
                    if pour.confirms {
                        ctx.pending.push_back(Event::LoadConfirmed);
                        continue;
                    }
                }
                ctx.bench.wait_until(now + 1.0);
                match ctx.bench.hopper_mass_kg() {
                    Ok(Some(kg)) => ctx.pending.push_back(Event::HopperMass { kg }),
                    Ok(None) => ctx.pending.push_back(Event::Abort {
                        reason: "no hopper load cell to detect loading".into(),
                    }),
                    Err(e) => ctx.pending.push_back(Event::Abort {
                        reason: format!("device fault: {e}"),
                    }),
                }
            }
            State::Settle => {
                let step_end = deadline.map_or(now + 1.0, |d| d.min(now + 1.0));
                ctx.bench.wait_until(step_end);
                observer.progress(ReplicateProgress {
                    state,
                    remaining_s: deadline.map(|d| (d - step_end).max(0.0)),
                });
                ctx.pending.push_back(Event::Tick);
            }
            State::SpinUp => {
                ctx.bench.wait_until(next);
                let set = machine.treatment().speed_rpm;
                let tol = machine.treatment().tolerance;
                let allowed = (set * tol.speed_percent / 100.0).max(tol.speed_floor_rpm);
                match ctx.bench.vibration_speed_rpm() {
                    Ok(rpm) if (rpm - set).abs() <= allowed => {
                        ctx.pending.push_back(Event::SpeedReached { rpm })
                    }
                    Ok(_) => ctx.pending.push_back(Event::Tick),
                    Err(e) => ctx.pending.push_back(Event::Abort {
                        reason: format!("device fault: {e}"),
                    }),
                }
            }
            State::Collect => {
                ctx.bench.wait_until(next);
                let readings = (
                    ctx.bench.read_balance(),
                    ctx.bench.vibration_speed_rpm(),
                    ctx.bench.metering_speed_rpm(),
                );
                match readings {
                    (Ok(r), Ok(speed), Ok(wheel)) => {
                        ctx.push_reading(r)?;
                        ctx.speeds.push(speed);
                        ctx.metering.push(wheel);
                        let remaining = deadline.map(|d| (d - ctx.bench.now_s()).max(0.0));
                        observer.progress(ReplicateProgress {
                            state,
                            remaining_s: remaining,
                        });
                        ctx.pending.push_back(Event::Weighed {
                            t_s: r.t_unix_s,
                            mass_g: r.mass_g,
                        });
                    }
                    (Err(e), _, _) | (_, Err(e), _) | (_, _, Err(e)) => {
                        ctx.fault = Some(e.to_string());
                        ctx.pending.push_back(Event::Abort {
                            reason: format!("device fault: {e}"),
                        });
                    }
                }
            }
            State::Stopping => {
                ctx.bench.wait_until(now + period);
                let v = ctx.bench.vibration_speed_rpm().unwrap_or(f64::INFINITY);
                let w = ctx.bench.metering_speed_rpm().unwrap_or(f64::INFINITY);
                if v.abs() < 1.0 && w.abs() < 0.1 {
                    ctx.pending.push_back(Event::DrivesStopped);
                } else if now - machine.measurements().collect_end_s.unwrap_or(now)
                    > machine.procedure().stable_timeout_s
                {
                    ctx.pending.push_back(Event::Abort {
                        reason: format!("drives did not stop (motor {v:.0} r/min)"),
                    });
                }
            }
            State::AwaitStable => {
                ctx.bench.wait_until(next);
                match ctx.bench.read_balance() {
                    Ok(r) => {
                        ctx.push_reading(r)?;
                        if r.stable && r.mass_g.is_finite() {
                            ctx.pending
                                .push_back(Event::BalanceStable { mass_g: r.mass_g });
                        } else {
                            ctx.pending.push_back(Event::Tick);
                        }
                    }
                    Err(e) => ctx.pending.push_back(Event::Abort {
                        reason: format!("device fault: {e}"),
                    }),
                }
            }
            State::Record => {
                ctx.flush()?;
                let record = build_record(machine, ctx);
                ctx.sink.record(&record)?;
                let step = machine.handle(ctx.bench.now_s(), Event::Recorded);
                if let Some(tr) = &step.transition {
                    ctx.sink.transition(tr)?;
                    observer.progress(ReplicateProgress {
                        state: tr.to,
                        remaining_s: None,
                    });
                }
                return Ok(ReplicateOutcome::Recorded(Box::new(record)));
            }
        }
    }
    Err(DriverError::Sink(SinkError(
        "replicate ended without a record".into(),
    )))
}

fn build_record<B: Bench + ?Sized, S: RunSink + ?Sized>(
    machine: &Replicate,
    ctx: &mut Ctx<'_, B, S>,
) -> RunRecord {
    let m = *machine.measurements();
    let capture = ctx.capture.take().unwrap_or_default();
    let start = m.collect_start_s.unwrap_or(0.0);
    let collect_s = machine.procedure().collect_s;
    let tare = m.tare_g.unwrap_or(0.0);
    let rel: Vec<(f64, f64)> = ctx
        .series
        .iter()
        .map(|r| (r.t_unix_s - start, r.mass_g - tare))
        .filter(|(t, _)| *t <= collect_s + 1e-9)
        .collect();
    let live_speed_rpm = rig_stats::descriptive::mean(&ctx.speeds);
    let mut excitation = capture.excitation;
    let achieved_speed_rpm = match excitation.speed_rpm {
        Some(rpm) => Some(rpm),
        None if machine.treatment().vibrates() => live_speed_rpm,
        None => live_speed_rpm.or(Some(0.0)),
    };
    for e in &ctx.stop_errors {
        excitation.quality_flags.push(format!("stop: {e}"));
    }
    let check = machine
        .treatment()
        .check(achieved_speed_rpm, excitation.amplitude_mm);
    RunRecord {
        measurements: m,
        mass_g: m.discharged_g(),
        achieved_speed_rpm,
        live_speed_rpm,
        metering_speed_rpm: rig_stats::descriptive::mean(&ctx.metering),
        excitation,
        check,
        rate_curve: rate_curve(&rel, collect_s),
        discharge_cv_percent: temporal_cv_percent(&rel, collect_s),
        captures: capture.files,
        environment: ctx.bench.environment(),
        alarms: machine.alarms().to_vec(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::clock::ClockMode;
    use crate::procedure::bench::AutoOperator;
    use crate::procedure::rig_bench::RigBench;
    use rig_config::campaign::{LoadDetection, ProcedureSpec};
    use rig_config::treatment::study_treatments;

    #[derive(Default)]
    struct Memory {
        transitions: Vec<Transition>,
        samples: usize,
    }

    impl RunSink for Memory {
        fn transition(&mut self, t: &Transition) -> Result<(), SinkError> {
            self.transitions.push(t.clone());
            Ok(())
        }
        fn balance_samples(&mut self, s: &[BalanceSample]) -> Result<(), SinkError> {
            self.samples += s.len();
            Ok(())
        }
        fn record(&mut self, _r: &RunRecord) -> Result<(), SinkError> {
            Ok(())
        }
    }

    /// The simulated rig without its hopper load cell.
    struct NoLoadCell(RigBench);

    impl Bench for NoLoadCell {
        fn now_s(&self) -> f64 {
            self.0.now_s()
        }
        fn wait_until(&mut self, t_s: f64) {
            self.0.wait_until(t_s)
        }
        fn poll_period_s(&self) -> f64 {
            self.0.poll_period_s()
        }
        fn describe(&self) -> String {
            "no load cell".into()
        }
        fn prepare(&mut self, t: &rig_config::treatment::Treatment, key: u64) {
            self.0.prepare(t, key)
        }
        fn read_balance(&mut self) -> Result<BalanceSample, BenchError> {
            self.0.read_balance()
        }
        fn hopper_mass_kg(&mut self) -> Result<Option<f64>, BenchError> {
            Ok(None)
        }
        fn set_vibration_rpm(&mut self, rpm: f64) -> Result<(), BenchError> {
            self.0.set_vibration_rpm(rpm)
        }
        fn vibration_speed_rpm(&mut self) -> Result<f64, BenchError> {
            self.0.vibration_speed_rpm()
        }
        fn set_metering_rpm(&mut self, rpm: f64) -> Result<(), BenchError> {
            self.0.set_metering_rpm(rpm)
        }
        fn metering_speed_rpm(&mut self) -> Result<f64, BenchError> {
            self.0.metering_speed_rpm()
        }
        fn start_capture(&mut self) -> Result<(), BenchError> {
            self.0.start_capture()
        }
        fn stop_capture(&mut self) -> Result<super::super::bench::CaptureResult, BenchError> {
            self.0.stop_capture()
        }
        fn environment(&mut self) -> Environment {
            self.0.environment()
        }
    }

    fn replicate(
        bench: &mut dyn Bench,
        procedure: ProcedureSpec,
        treatment: usize,
    ) -> (ReplicateOutcome, Memory, Vec<ReplicateProgress>) {
        let t = study_treatments()[treatment].clone();
        bench.prepare(&t, 1);
        let mut machine = Replicate::new(t, procedure);
        let mut sink = Memory::default();
        let mut seen = Vec::new();
        let out = run_replicate(
            &mut machine,
            bench,
            &mut AutoOperator,
            &mut sink,
            &mut || None,
            &mut |p| seen.push(p),
        )
        .unwrap();
        (out, sink, seen)
    }

    #[test]
    fn settle_counts_down_every_second() {
        let mut bench = RigBench::sim(2, ClockMode::AsFastAsPossible).unwrap();
        let procedure = ProcedureSpec {
            settle_s: 12.0,
            ..ProcedureSpec::default()
        };
        let (out, _, seen) = replicate(&mut bench, procedure, 2);
        assert!(matches!(out, ReplicateOutcome::Recorded(_)), "{out:?}");
        let left: Vec<f64> = seen
            .iter()
            .filter(|p| p.state == State::Settle)
            .filter_map(|p| p.remaining_s)
            .collect();
        let want: Vec<f64> = (0..=12).rev().map(f64::from).collect();
        assert_eq!(left.len(), want.len(), "{left:?}");
        for (l, w) in left.iter().zip(&want) {
            assert!((l - w).abs() < 1e-6, "{left:?}");
        }
        // The collection counts down too, to 0.
        let collect: Vec<f64> = seen
            .iter()
            .filter(|p| p.state == State::Collect)
            .filter_map(|p| p.remaining_s)
            .collect();
        assert!(collect.first().is_some_and(|&s| (s - 30.0).abs() < 1e-6));
        assert!(collect.windows(2).all(|w| w[1] <= w[0]));
        assert!(collect.last().is_some_and(|&s| s < 0.2), "{collect:?}");
    }

    #[test]
    fn a_hopper_load_cell_detects_the_load() {
        let mut bench = RigBench::sim(3, ClockMode::AsFastAsPossible).unwrap();
        assert!(bench.has_hopper_load_cell());
        let procedure = ProcedureSpec {
            load: LoadDetection::LoadCell,
            settle_s: 5.0,
            ..ProcedureSpec::default()
        };
        let (out, sink, _) = replicate(&mut bench, procedure, 1);
        let ReplicateOutcome::Recorded(rec) = out else {
            panic!("{out:?}");
        };
        let kg = rec.measurements.hopper_charge_kg.expect("charge read");
        assert!((kg - 1.0).abs() < 0.02, "{kg}");
        assert_eq!(sink.transitions[1].from, State::AwaitLoad);
        assert_eq!(sink.transitions[1].to, State::Settle);
        // The load was seen after the pour (30–50 s), not at once.
        let waited = sink.transitions[1].t_s - sink.transitions[0].t_s;
        assert!((30.0..=52.0).contains(&waited), "{waited}");

        // Without a load cell the replicate cannot detect anything: aborted, said why.
        let mut bench = NoLoadCell(RigBench::sim(3, ClockMode::AsFastAsPossible).unwrap());
        assert!(!bench.has_hopper_load_cell());
        let (out, sink, _) = replicate(&mut bench, procedure, 1);
        assert!(
            matches!(&out, ReplicateOutcome::Aborted { reason, .. } if reason.contains("no hopper load cell")),
            "{out:?}"
        );
        assert_eq!(sink.transitions.last().map(|t| t.to), Some(State::Aborted));
    }

    #[test]
    fn a_stop_during_the_simulated_pour_is_seen_at_once() {
        // The simulated operator's 40 s pour is waited out where stops and signals are seen
        // (a second at a time): a stop 5 checks into it aborts the replicate then.
        let mut bench = RigBench::sim(4, ClockMode::AsFastAsPossible).unwrap();
        assert_eq!(bench.simulated_pour_s(), Some(40.0));
        let t = study_treatments()[0].clone();
        bench.prepare(&t, 1);
        let mut machine = Replicate::new(t, ProcedureSpec::default());
        let mut sink = Memory::default();
        let loading = std::cell::Cell::new(false);
        let checks = std::cell::Cell::new(0u32);
        let out = run_replicate(
            &mut machine,
            &mut bench,
            &mut AutoOperator,
            &mut sink,
            &mut || {
                if !loading.get() {
                    return None;
                }
                checks.set(checks.get() + 1);
                (checks.get() >= 5).then(|| "operator stop".to_string())
            },
            &mut |p: ReplicateProgress| {
                if p.state == State::AwaitLoad {
                    loading.set(true);
                }
            },
        )
        .unwrap();
        assert!(
            matches!(&out, ReplicateOutcome::Aborted { reason, .. } if reason == "operator stop"),
            "{out:?}"
        );
        let at = |to: State| sink.transitions.iter().find(|t| t.to == to).map(|t| t.t_s);
        let (Some(load), Some(abort)) = (at(State::AwaitLoad), at(State::Aborted)) else {
            panic!("{:?}", sink.transitions);
        };
        assert!(
            abort - load < 6.0,
            "aborted {} s into the pour",
            abort - load
        );
        assert!(at(State::Settle).is_none(), "{:?}", sink.transitions);
    }
}
