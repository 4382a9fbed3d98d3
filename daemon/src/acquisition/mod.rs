//! The acquisition core: runs the devices of a [`Rig`] for a fixed time, records every stream
//! as rig-capture/1, estimates frequency and amplitude every second and holds the motor speed in
//! closed loop.
//!
//! One tokio task per streaming device (accelerometer, balance) feeds a bounded channel; the run
//! loop owns the motor and the recorder. Control and live estimates are driven by the *data*:
//! the second-`k` estimate is made when the first chunk stamped at or after `k` s arrives, from
//! the samples before it. So a run is a pure function of what the devices delivered, and a
//! replay of its capture reproduces its control trace exactly, on any clock.
//!
//! The motor is stopped on every exit path: the run holds a [`MotorGuard`] (drop stops the
//! motor: normal end, error, panic, task cancellation) and watches a stop signal (Ctrl-C and
//! SIGTERM in `rigd record`).

use crate::clock::Clock;
use crate::devices::{
    AccelChunk, AccelSettings, Accelerometer, Balance, BalanceReading, DeviceError, DeviceResult,
    ErrorKind, MotorGuard,
};
use crate::rig::Rig;
use serde::Serialize;
use serde_json::json;
use std::path::Path;
use tokio::sync::{mpsc, watch};

pub mod recorder;
pub mod tacho;

use recorder::{Recorder, RecorderError};
use tacho::{estimate_tone, RateEstimator};

/// What a recording run does.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordPlan {
    /// Length of the recording, rig seconds.
    pub seconds: f64,
    /// Motor target, r/min (0 = motor off).
    pub target_rpm: f64,
    /// Metering-wheel speed during the run, r/min (0 = wheel off).
    pub metering_rpm: f64,
    /// Trim the duty on the measured speed after the ramp.
    pub closed_loop: bool,
    /// Balance polling interval, rig seconds.
    pub balance_period_s: f64,
    /// What to do when the accelerometer reads back other settings.
    pub refuse_mismatch: bool,
    /// Extra header fields (rig, treatment, operator, …).
    pub header: serde_json::Map<String, serde_json::Value>,
}

impl Default for RecordPlan {
    fn default() -> Self {
        Self {
            seconds: 30.0,
            target_rpm: 0.0,
            metering_rpm: 0.0,
            closed_loop: true,
            balance_period_s: 0.2,
            refuse_mismatch: false,
            header: serde_json::Map::new(),
        }
    }
}

/// The estimate made at one whole second of the run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LiveEstimate {
    /// Rig seconds.
    pub t_s: f64,
    /// Measured vibration frequency, Hz (`None`: no tone).
    pub frequency_hz: Option<f64>,
    /// Measured motor speed = frequency × 60, r/min.
    pub speed_rpm: Option<f64>,
    /// Peak displacement, mm.
    pub amplitude_mm: Option<f64>,
    /// Duty after this second's trim.
    pub duty: f64,
    /// True sample rate estimate, Hz.
    pub sample_rate_hz: f64,
}

/// A hole in the accelerometer stream.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Gap {
    /// Last data before the gap, rig seconds.
    pub from_s: f64,
    /// First data after it.
    pub to_s: f64,
    /// Why (`link lost`, `stale`).
    pub reason: String,
}

/// What a run did.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RecordSummary {
    /// Accelerometer samples recorded.
    pub samples: u64,
    /// Chunks recorded.
    pub chunks: u64,
    /// Settings the accelerometer read back.
    pub rate_hz: f64,
    /// Bandwidth read back.
    pub bandwidth_hz: f64,
    /// One estimate per second.
    pub estimates: Vec<LiveEstimate>,
    /// Mean measured speed after the ramp and the first trims (the last half of the run).
    pub achieved_rpm: Option<f64>,
    /// Worst deviation from the target over that span, r/min.
    pub max_error_rpm: Option<f64>,
    /// Holes in the stream.
    pub gaps: Vec<Gap>,
    /// Last balance reading.
    pub last_balance: Option<BalanceReading>,
    /// The run was cut short by the stop signal.
    pub interrupted: bool,
    /// Plain-word warnings.
    pub warnings: Vec<String>,
}

/// Why a run failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum AcquisitionError {
    /// A device failed and the run could not go on.
    #[error(transparent)]
    Device(#[from] DeviceError),
    /// Writing the capture failed.
    #[error(transparent)]
    Recorder(#[from] RecorderError),
    /// A plan value is out of range.
    #[error("record plan: {0}")]
    Plan(String),
}

enum AccelEvent {
    Chunk(AccelChunk),
    Gap(Gap),
    Stale(f64),
    Fatal(DeviceError),
}

/// Placeholder left in the rig while a task owns a device.
struct InUse;

#[async_trait::async_trait]
impl Accelerometer for InUse {
    fn name(&self) -> String {
        "accelerometer (in use by acquisition)".into()
    }
    async fn connect(&mut self) -> DeviceResult<()> {
        Err(DeviceError::new(
            "accelerometer",
            ErrorKind::Unsupported,
            "in use",
        ))
    }
    async fn configure(&mut self, _w: AccelSettings) -> DeviceResult<AccelSettings> {
        Err(DeviceError::new(
            "accelerometer",
            ErrorKind::Unsupported,
            "in use",
        ))
    }
    async fn next_chunk(&mut self) -> DeviceResult<AccelChunk> {
        Err(DeviceError::new(
            "accelerometer",
            ErrorKind::Unsupported,
            "in use",
        ))
    }
    async fn info(&mut self) -> DeviceResult<crate::devices::AccelInfo> {
        Err(DeviceError::new(
            "accelerometer",
            ErrorKind::Unsupported,
            "in use",
        ))
    }
    async fn disconnect(&mut self) -> DeviceResult<()> {
        Ok(())
    }
}

#[async_trait::async_trait]
impl Balance for InUse {
    fn name(&self) -> String {
        "balance (in use by acquisition)".into()
    }
    async fn tare(&mut self) -> DeviceResult<()> {
        Err(DeviceError::new(
            "balance",
            ErrorKind::Unsupported,
            "in use",
        ))
    }
    async fn read_stable(&mut self) -> DeviceResult<BalanceReading> {
        Err(DeviceError::new(
            "balance",
            ErrorKind::Unsupported,
            "in use",
        ))
    }
    async fn read(&mut self) -> DeviceResult<BalanceReading> {
        Err(DeviceError::new(
            "balance",
            ErrorKind::Unsupported,
            "in use",
        ))
    }
}

/// Backoff between reconnect attempts, rig seconds: 0.1, 0.2, 0.4 … capped at 2.
pub fn backoff_s(attempt: u32) -> f64 {
    (0.1 * 2f64.powi(attempt.min(10) as i32)).min(2.0)
}

async fn accel_task(
    mut dev: Box<dyn Accelerometer>,
    settings: AccelSettings,
    clock: Clock,
    tx: mpsc::Sender<AccelEvent>,
    mut quit: watch::Receiver<bool>,
) -> Box<dyn Accelerometer> {
    let mut last_t = clock.now_s();
    loop {
        let next = tokio::select! {
            biased;
            _ = quit.changed() => break,
            r = dev.next_chunk() => r,
        };
        match next {
            Ok(c) => {
                last_t = c.t_host_s;
                if tx.send(AccelEvent::Chunk(c)).await.is_err() {
                    break;
                }
            }
            Err(e) if e.kind() == ErrorKind::Stale => {
                if tx.send(AccelEvent::Stale(clock.now_s())).await.is_err() {
                    break;
                }
            }
            Err(e) if e.kind() == ErrorKind::Disconnected => {
                let _ = dev.disconnect().await;
                let mut attempt = 0;
                loop {
                    if tx.is_closed() || *quit.borrow() {
                        return dev;
                    }
                    clock.sleep_s(backoff_s(attempt)).await;
                    attempt += 1;
                    if dev.connect().await.is_ok() && dev.configure(settings).await.is_ok() {
                        break;
                    }
                    let _ = dev.disconnect().await;
                }
                let gap = Gap {
                    from_s: last_t,
                    to_s: clock.now_s(),
                    reason: format!("link lost: {}", e.detail),
                };
                if tx.send(AccelEvent::Gap(gap)).await.is_err() {
                    break;
                }
            }
            Err(e) => {
                let _ = tx.send(AccelEvent::Fatal(e)).await;
                break;
            }
        }
    }
    dev
}

async fn balance_task(
    mut dev: Box<dyn Balance>,
    period_s: f64,
    clock: Clock,
    tx: mpsc::Sender<DeviceResult<BalanceReading>>,
    mut quit: watch::Receiver<bool>,
) -> Box<dyn Balance> {
    let mut next = clock.now_s();
    loop {
        next += period_s;
        let r = tokio::select! {
            biased;
            _ = quit.changed() => break,
            r = async {
                clock.sleep_until_s(next).await;
                dev.read().await
            } => r,
        };
        if tx.send(r).await.is_err() {
            break;
        }
    }
    dev
}

/// Run `plan` on `rig`, recording to `out`. The motor is stopped when this returns, however it
/// returns; setting `stop` to `true` ends the run early (the capture is still completed).
pub async fn record(
    rig: &mut Rig,
    plan: &RecordPlan,
    out: &Path,
    clock: Clock,
    mut stop: watch::Receiver<bool>,
) -> Result<RecordSummary, AcquisitionError> {
    if !(plan.seconds > 0.0 && plan.seconds.is_finite()) {
        return Err(AcquisitionError::Plan(format!(
            "seconds = {}: must be positive",
            plan.seconds
        )));
    }
    if !(plan.target_rpm >= 0.0 && plan.target_rpm.is_finite()) {
        return Err(AcquisitionError::Plan(format!(
            "rpm = {}: must be 0 or positive",
            plan.target_rpm
        )));
    }
    let _guard = MotorGuard::new(rig.motor.stopper());
    let result = run(rig, plan, out, clock, &mut stop).await;
    let stopped = rig.motor.stop().await;
    let _ = rig.metering.set_speed_rpm(0.0).await;
    let summary = result?;
    stopped?;
    Ok(summary)
}

async fn run(
    rig: &mut Rig,
    plan: &RecordPlan,
    out: &Path,
    clock: Clock,
    stop: &mut watch::Receiver<bool>,
) -> Result<RecordSummary, AcquisitionError> {
    let mut warnings = Vec::new();
    rig.accelerometer.connect().await?;
    let got = rig
        .accelerometer
        .configure(AccelSettings::RIG_DEFAULT)
        .await?;
    if got != AccelSettings::RIG_DEFAULT {
        let msg = format!(
            "{}: asked for {} Hz / {} Hz bandwidth, reads back {} Hz / {} Hz",
            rig.accelerometer.name(),
            AccelSettings::RIG_DEFAULT.rate_hz,
            AccelSettings::RIG_DEFAULT.bandwidth_hz,
            got.rate_hz,
            got.bandwidth_hz
        );
        if plan.refuse_mismatch {
            return Err(
                DeviceError::new(rig.accelerometer.name(), ErrorKind::ConfigMismatch, msg).into(),
            );
        }
        tracing::warn!("{msg}");
        warnings.push(msg);
    }
    let mut header = plan.header.clone();
    header.insert("rig".into(), json!(rig.kind));
    header.insert("sensor".into(), json!("WT9011DCL-BT50"));
    header.insert("rate_hz".into(), json!(got.rate_hz));
    header.insert("bandwidth_hz".into(), json!(got.bandwidth_hz));
    header.insert("target_rpm".into(), json!(plan.target_rpm));
    header.insert("metering_rpm".into(), json!(plan.metering_rpm));
    header.insert("seconds".into(), json!(plan.seconds));
    header.insert("closed_loop".into(), json!(plan.closed_loop));
    let mut rec = Recorder::create(out, header)?;

    // Replayed chunks carry the original run's times (its start is 0): keep them as they are.
    let t0 = if rig.kind == "replay" {
        0.0
    } else {
        clock.now_s()
    };
    let end_t = t0 + plan.seconds;
    let (atx, mut arx) = mpsc::channel(256);
    let (btx, mut brx) = mpsc::channel(64);
    let accel = std::mem::replace(&mut rig.accelerometer, Box::new(InUse));
    let balance = std::mem::replace(&mut rig.balance, Box::new(InUse));
    let (quit_tx, quit_rx) = watch::channel(false);
    let a_task = tokio::spawn(accel_task(accel, got, clock, atx, quit_rx.clone()));
    let b_task = tokio::spawn(balance_task(
        balance,
        plan.balance_period_s.max(0.01),
        clock,
        btx,
        quit_rx,
    ));

    let loop_result = run_loop(
        rig,
        plan,
        &mut rec,
        clock,
        stop,
        got,
        t0,
        end_t,
        &mut arx,
        &mut brx,
        &mut warnings,
    )
    .await;
    // Give the devices back: the tasks end at their next await point and return them.
    let _ = quit_tx.send(true);
    drop(arx);
    drop(brx);
    let _ = rig.metering.set_speed_rpm(0.0).await;
    let _ = rig.motor.stop().await;
    if let Ok(a) = a_task.await {
        rig.accelerometer = a;
    }
    if let Ok(b) = b_task.await {
        rig.balance = b;
    }
    let _ = rig.accelerometer.disconnect().await;
    let mut summary = loop_result?;
    rec.other(
        clock.now_s() - t0,
        "event",
        json!({"event": "end", "interrupted": summary.interrupted}),
    )?;
    rec.finish()?;
    summary.warnings.extend(warnings);
    Ok(summary)
}

#[allow(clippy::too_many_arguments)]
async fn run_loop(
    rig: &mut Rig,
    plan: &RecordPlan,
    rec: &mut Recorder,
    clock: Clock,
    stop: &mut watch::Receiver<bool>,
    got: AccelSettings,
    t0: f64,
    end_t: f64,
    arx: &mut mpsc::Receiver<AccelEvent>,
    brx: &mut mpsc::Receiver<DeviceResult<BalanceReading>>,
    warnings: &mut Vec<String>,
) -> Result<RecordSummary, AcquisitionError> {
    let mut summary = RecordSummary {
        samples: 0,
        chunks: 0,
        rate_hz: got.rate_hz,
        bandwidth_hz: got.bandwidth_hz,
        estimates: Vec::new(),
        achieved_rpm: None,
        max_error_rpm: None,
        gaps: Vec::new(),
        last_balance: None,
        interrupted: false,
        warnings: Vec::new(),
    };
    if plan.metering_rpm > 0.0 {
        rig.metering.set_speed_rpm(plan.metering_rpm).await?;
    }
    let mut ramp_end = 0.0;
    let mut duty = 0.0;
    if plan.target_rpm > 0.0 {
        // The ramp's end in data terms: it starts at 0 s of the run and takes its nominal
        // length, whatever the clock did, so that a replay on another clock trims at the same
        // seconds.
        let from = rig.motor.duty().await?;
        let to = rig.motor.duty_for_rpm(plan.target_rpm);
        let step = 0.05 / rig.motor.ramp_s().max(0.05);
        rig.motor.set_target_rpm(plan.target_rpm, &clock).await?;
        duty = rig.motor.duty().await?;
        ramp_end = ((to - from).abs() / step).ceil() * 0.05;
    }
    rec.other(
        ramp_end,
        "motor",
        json!({"event": "ramp done", "duty": duty, "target_rpm": plan.target_rpm}),
    )?;
    let mut rate = RateEstimator::new(got.rate_hz);
    let mut window: Vec<(f64, [i16; 3])> = Vec::new();
    let mut next_tick = 1.0;
    let run_s = end_t - t0;
    let hard_stop = end_t + 3.0;
    loop {
        tokio::select! {
            biased;
            changed = stop.changed() => {
                if changed.is_err() || *stop.borrow() {
                    summary.interrupted = true;
                    break;
                }
            }
            ev = arx.recv() => {
                let Some(ev) = ev else { break };
                match ev {
                    AccelEvent::Chunk(c) => {
                        // Rounded as the recorder writes it, so that a replay sees the same times.
                        let t = recorder::round_t(c.t_host_s - t0);
                        while t >= next_tick && next_tick < run_s {
                            let est = tick(rig, plan, &clock, next_tick, ramp_end, &rate, &window, &mut duty).await?;
                            rec.other(next_tick, "control", json!({
                                "target_rpm": plan.target_rpm,
                                "measured_rpm": est.speed_rpm,
                                "frequency_hz": est.frequency_hz,
                                "amplitude_mm": est.amplitude_mm,
                                "duty": est.duty,
                                "sample_rate_hz": est.sample_rate_hz,
                            }))?;
                            summary.estimates.push(est);
                            next_tick += 1.0;
                        }
                        if t >= run_s {
                            break;
                        }
                        if t < 0.0 {
                            // Arrived while the sensor was being configured, before the capture.
                            continue;
                        }
                        rec.imu(t, &c.bytes)?;
                        summary.chunks += 1;
                        summary.samples += c.samples.len() as u64;
                        if let Some(last) = c.samples.last() {
                            rate.push(last.index, t);
                        }
                        let n = c.samples.len();
                        for (k, s) in c.samples.iter().enumerate() {
                            window.push((t - (n - 1 - k) as f64 / got.rate_hz, s.acc_raw));
                        }
                        let keep_from = t - 1.5;
                        if window.first().is_some_and(|w| w.0 < keep_from - 1.0) {
                            window.retain(|w| w.0 >= keep_from);
                        }
                    }
                    AccelEvent::Gap(g) => {
                        let g = Gap { from_s: g.from_s - t0, to_s: g.to_s - t0, reason: g.reason };
                        rec.other(g.to_s, "event", json!({"event": "gap", "from_s": g.from_s, "to_s": g.to_s, "detail": g.reason}))?;
                        warnings.push(format!("accelerometer gap {:.3}–{:.3} s ({})", g.from_s, g.to_s, g.reason));
                        summary.gaps.push(g);
                    }
                    AccelEvent::Stale(t) => {
                        let t = t - t0;
                        rec.other(t, "event", json!({"event": "stale", "detail": "no accelerometer data for 2 s"}))?;
                        warnings.push(format!("accelerometer stale at {t:.3} s (no data for 2 s)"));
                        if t >= run_s {
                            break;
                        }
                    }
                    AccelEvent::Fatal(e) => return Err(e.into()),
                }
            }
            r = brx.recv() => {
                match r {
                    Some(Ok(r)) => {
                        let t = r.t_s - t0;
                        if t < run_s {
                            rec.other(t, "balance", json!({"text": r.raw, "mass_g": r.mass_g, "stable": r.stable}))?;
                            summary.last_balance = Some(BalanceReading { t_s: t, ..r });
                        }
                    }
                    Some(Err(e)) => {
                        rec.other(clock.now_s() - t0, "event", json!({"event": "balance error", "kind": format!("{:?}", e.kind()), "detail": e.to_string()}))?;
                        warnings.push(e.to_string());
                    }
                    None => {}
                }
            }
            _ = clock.sleep_until_s(hard_stop) => break,
        }
    }
    let settled: Vec<f64> = summary
        .estimates
        .iter()
        .filter(|e| e.t_s >= (ramp_end + 3.0).max(run_s / 2.0))
        .filter_map(|e| e.speed_rpm)
        .collect();
    if plan.target_rpm > 0.0 && !settled.is_empty() {
        summary.achieved_rpm = Some(settled.iter().sum::<f64>() / settled.len() as f64);
        summary.max_error_rpm = settled
            .iter()
            .map(|s| (s - plan.target_rpm).abs())
            .reduce(f64::max);
    }
    Ok(summary)
}

#[allow(clippy::too_many_arguments)]
async fn tick(
    rig: &mut Rig,
    plan: &RecordPlan,
    _clock: &Clock,
    t_s: f64,
    ramp_end: f64,
    rate: &RateEstimator,
    window: &[(f64, [i16; 3])],
    duty: &mut f64,
) -> Result<LiveEstimate, AcquisitionError> {
    let fs = rate.rate_hz();
    let samples: Vec<[i16; 3]> = window
        .iter()
        .filter(|w| w.0 >= t_s - 1.0 && w.0 < t_s)
        .map(|w| w.1)
        .collect();
    let tone = estimate_tone(&samples, fs, 5.0, 95.0);
    let speed = tone.map(|t| t.frequency_hz * 60.0);
    if plan.closed_loop && plan.target_rpm > 0.0 && t_s >= ramp_end + 1.0 {
        if let Some(meas) = speed.filter(|s| *s > 0.2 * plan.target_rpm) {
            let m = &rig.motor;
            let correction = m.duty_for_rpm(plan.target_rpm) - m.duty_for_rpm(meas);
            let new = (*duty + 0.7 * correction).clamp(0.0, 1.0);
            rig.motor.set_duty(new).await?;
            *duty = rig.motor.duty().await?;
        }
    }
    Ok(LiveEstimate {
        t_s,
        frequency_hz: tone.map(|t| t.frequency_hz),
        speed_rpm: speed,
        amplitude_mm: tone.map(|t| t.amplitude_mm),
        duty: *duty,
        sample_rate_hz: fs,
    })
}
