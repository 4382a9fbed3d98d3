//! The acquisition core: runs the devices of a [`Rig`] for a fixed time, records every stream
//! as rig-capture/1 (with [`crate::capture::CaptureWriter`], the format `rigd analyze` reads),
//! estimates frequency and amplitude every second ([`tacho`], on [`rig_analysis`]) and holds
//! the motor speed in closed loop.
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

use crate::capture::{CaptureHeader, CaptureWriter};
use crate::clock::Clock;
use crate::devices::{
    AccelChunk, AccelSample, AccelSettings, Accelerometer, Balance, BalanceReading, Device,
    DeviceError, DeviceResult, ErrorKind, MotorGuard,
};
use crate::rig::Rig;
use serde::Serialize;
use serde_json::{json, Map, Value};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use tokio::sync::{mpsc, watch};

pub mod tacho;

use tacho::Tachometer;

/// Length of the window of each live estimate, s.
pub const LIVE_WINDOW_S: f64 = 1.0;

/// Round a time to the microseconds the capture keeps, so that a replay of the capture sees
/// exactly the times the run used.
fn round_us(t_s: f64) -> f64 {
    (t_s * 1e6).round() / 1e6
}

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

/// An outage of the accelerometer stream as the acquisition saw it happen: the link was lost
/// (and restored with backoff), or the sensor went silent for
/// [`crate::devices::witmotion::STALE_AFTER_S`] or more. Host times, reason and reconnects; it is
/// written to the capture as a `gap` event, whose `next_index` tells the analysis where the
/// record has the [`rig_analysis::timing::Gap`] (the run of lost samples) it left.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StreamOutage {
    /// Arrival of the last data before the outage, rig seconds of the run (0 when none came).
    pub from_s: f64,
    /// Arrival of the first data after it (the run's end when none came).
    pub to_s: f64,
    /// Why (`link lost: …`, `stale: …`).
    pub reason: String,
    /// Position of the first sample after the outage among the run's recorded samples
    /// (= samples recorded before it; the capture's samples are numbered the same way).
    pub next_index: u64,
    /// Samples the sensor took in the outage that never arrived, estimated from the sample times
    /// on either side at the nominal rate.
    pub missing_samples_est: u64,
    /// Reconnect attempts it took (0 when the stream resumed by itself).
    pub reconnect_attempts: u32,
}

/// Opens a [`StreamOutage`] when the link is lost or the stream goes stale and closes it at the
/// next data, from what came before and after (times relative to the run start).
#[derive(Debug, Clone)]
struct OutageTracker {
    rate_hz: f64,
    /// Driver index of the run's first recorded sample.
    base_index: Option<u64>,
    /// Arrival and estimated time of the last sample, and the run position after it.
    last: Option<(f64, f64, u64)>,
    /// Reason and reconnect attempts of the outage in progress.
    open: Option<(String, u32)>,
}

impl OutageTracker {
    fn new(rate_hz: f64) -> Self {
        Self {
            rate_hz,
            base_index: None,
            last: None,
            open: None,
        }
    }

    fn stale(&mut self) {
        if self.open.is_none() {
            self.open = Some((
                format!(
                    "stale: no data for {} s",
                    crate::devices::witmotion::STALE_AFTER_S
                ),
                0,
            ));
        }
    }

    fn lost(&mut self, detail: &str) {
        let attempts = self.open.as_ref().map_or(0, |o| o.1);
        self.open = Some((format!("link lost: {detail}"), attempts));
    }

    fn attempts(&mut self, attempts: u32) {
        if let Some(o) = self.open.as_mut() {
            o.1 = attempts;
        }
    }

    /// `samples` arrived at `t_s` (relative to the run start `t0_s`, which their times are not).
    fn data(&mut self, t_s: f64, samples: &[AccelSample], t0_s: f64) -> Option<StreamOutage> {
        let (Some(first), Some(last)) = (samples.first(), samples.last()) else {
            return None;
        };
        let base = *self.base_index.get_or_insert(first.index);
        let at = first.index.saturating_sub(base);
        let outage = self.open.take().map(|(reason, attempts)| {
            self.close(t_s, Some(first.t_est_s - t0_s), at, reason, attempts)
        });
        self.last = Some((t_s, last.t_est_s - t0_s, last.index + 1 - base));
        outage
    }

    /// The run ended at `end_s`: an outage still open ends there.
    fn finish(&mut self, end_s: f64) -> Option<StreamOutage> {
        let next = self.last.map_or(0, |l| l.2);
        self.open.take().map(|(reason, attempts)| {
            self.close(
                end_s,
                None,
                next,
                format!("{reason} (not restored before the end of the run)"),
                attempts,
            )
        })
    }

    fn close(
        &self,
        to_s: f64,
        first_t_est_s: Option<f64>,
        next_index: u64,
        reason: String,
        reconnect_attempts: u32,
    ) -> StreamOutage {
        let (from_s, last_t_est) = self.last.map_or((0.0, None), |l| (l.0, Some(l.1)));
        let span_s = match (last_t_est, first_t_est_s) {
            (Some(a), Some(b)) => b - a,
            (Some(a), None) => to_s - a,
            (None, Some(b)) => b,
            (None, None) => to_s,
        };
        let missing = (span_s * self.rate_hz).round() - 1.0;
        StreamOutage {
            from_s,
            to_s,
            reason,
            next_index,
            missing_samples_est: if missing.is_finite() && missing > 0.0 {
                missing as u64
            } else {
                0
            },
            reconnect_attempts,
        }
    }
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
    /// Outages of the stream, in order (each also a `gap` event in the capture).
    pub gaps: Vec<StreamOutage>,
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
    #[error("capture {path}: {source}")]
    Capture {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// A plan value is out of range.
    #[error("record plan: {0}")]
    Plan(String),
    /// The motor's driver did not confirm the stop at the end of the run (after `run`, the
    /// run's own failure, if it failed too). The guard fired its stopper, but nobody confirmed.
    #[error("{}motor stop not confirmed: {stop}", run.as_ref().map(|r| format!("{r}; ")).unwrap_or_default())]
    StopUnconfirmed {
        /// The run's own failure.
        run: Option<Box<AcquisitionError>>,
        /// Why the stop failed.
        stop: DeviceError,
    },
}

impl AcquisitionError {
    /// Did the motor's driver confirm the stop at the end of the run? (Every error but
    /// [`AcquisitionError::StopUnconfirmed`]: [`record`] stops the motor however it ends.)
    pub fn motor_stop_confirmed(&self) -> bool {
        !matches!(self, Self::StopUnconfirmed { .. })
    }
}

/// The capture being written: [`CaptureWriter`] on a buffered file, errors naming the file.
struct Recorder {
    path: PathBuf,
    out: CaptureWriter<BufWriter<File>>,
}

impl Recorder {
    fn create(path: &Path, header: &CaptureHeader) -> Result<Self, AcquisitionError> {
        let fail = |source| AcquisitionError::Capture {
            path: path.to_path_buf(),
            source,
        };
        let file = File::create(path).map_err(fail)?;
        let out = CaptureWriter::new(BufWriter::new(file), header).map_err(fail)?;
        Ok(Self {
            path: path.to_path_buf(),
            out,
        })
    }

    fn fail(&self, source: std::io::Error) -> AcquisitionError {
        AcquisitionError::Capture {
            path: self.path.clone(),
            source,
        }
    }

    /// One accelerometer chunk as received, at `t_s` (already rounded with [`round_us`]).
    fn imu(&mut self, t_s: f64, bytes: &[u8]) -> Result<(), AcquisitionError> {
        self.out.write_chunk(t_s, bytes).map_err(|e| self.fail(e))
    }

    /// A line of another device (`balance`, `control`, `motor`, `event`).
    fn other(&mut self, t_s: f64, dev: &str, fields: Value) -> Result<(), AcquisitionError> {
        let fields = match fields {
            Value::Object(m) => m,
            _ => Map::new(),
        };
        self.out
            .write_device_line(t_s.max(0.0), dev, fields)
            .map_err(|e| self.fail(e))
    }

    /// Flush and fsync: a checkpoint (once a second) and the end of the run.
    fn sync(&mut self) -> Result<(), AcquisitionError> {
        self.out.flush_and_sync().map_err(|e| self.fail(e))
    }
}

/// What the accelerometer task reports to the run loop (times: rig clock, not yet relative).
enum AccelEvent {
    Chunk(AccelChunk),
    /// No samples for the stale limit.
    Stale(f64),
    /// The link dropped; reconnecting.
    LinkLost {
        at_s: f64,
        detail: String,
    },
    /// A reconnect attempt failed; the next comes after [`backoff_s`].
    ReconnectFailed {
        at_s: f64,
        attempt: u32,
        detail: String,
    },
    /// Connected and configured again after `attempts` attempts.
    Reconnected {
        at_s: f64,
        attempts: u32,
        settings: AccelSettings,
    },
    Fatal(DeviceError),
}

/// Placeholder left in the rig while a task owns a device.
struct InUse;

impl Device for InUse {
    fn name(&self) -> String {
        "device (in use by acquisition)".into()
    }
}

#[async_trait::async_trait]
impl Accelerometer for InUse {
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

/// Owns the accelerometer for the run: forwards chunks, and on a lost link disconnects,
/// reconnects with [`backoff_s`] and configures `wanted` again, reporting each step.
async fn accel_task(
    mut dev: Box<dyn Accelerometer>,
    wanted: AccelSettings,
    clock: Clock,
    tx: mpsc::Sender<AccelEvent>,
    mut quit: watch::Receiver<bool>,
) -> Box<dyn Accelerometer> {
    loop {
        let next = tokio::select! {
            biased;
            _ = quit.changed() => break,
            r = dev.next_chunk() => r,
        };
        let event = match next {
            Ok(c) => AccelEvent::Chunk(c),
            Err(e) if e.kind() == ErrorKind::Stale => AccelEvent::Stale(clock.now_s()),
            Err(e) if e.kind() == ErrorKind::Disconnected => {
                let lost = AccelEvent::LinkLost {
                    at_s: clock.now_s(),
                    detail: e.detail.clone(),
                };
                if tx.send(lost).await.is_err() {
                    break;
                }
                let _ = dev.disconnect().await;
                let mut attempt = 0u32;
                let settings = loop {
                    if tx.is_closed() || *quit.borrow() {
                        return dev;
                    }
                    tokio::select! {
                        biased;
                        _ = quit.changed() => return dev,
                        _ = clock.sleep_s(backoff_s(attempt)) => {}
                    }
                    attempt += 1;
                    let tried = {
                        let tried = async {
                            dev.connect().await?;
                            dev.configure(wanted).await
                        };
                        tokio::select! {
                            biased;
                            _ = quit.changed() => None,
                            r = tried => Some(r),
                        }
                    };
                    let Some(tried) = tried else { return dev };
                    match tried {
                        Ok(s) => break s,
                        Err(e) => {
                            let _ = dev.disconnect().await;
                            let failed = AccelEvent::ReconnectFailed {
                                at_s: clock.now_s(),
                                attempt,
                                detail: e.to_string(),
                            };
                            if tx.send(failed).await.is_err() {
                                return dev;
                            }
                        }
                    }
                };
                AccelEvent::Reconnected {
                    at_s: clock.now_s(),
                    attempts: attempt,
                    settings,
                }
            }
            Err(e) => {
                let _ = tx.send(AccelEvent::Fatal(e)).await;
                break;
            }
        };
        if tx.send(event).await.is_err() {
            break;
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
    rig.motor
        .settings()
        .check_rpm(plan.target_rpm)
        .map_err(|e| AcquisitionError::Plan(format!("rpm: {e}")))?;
    let _guard = MotorGuard::new(rig.motor.stopper());
    let result = run(rig, plan, out, clock, &mut stop).await;
    let stopped = rig.motor.stop().await;
    let _ = rig.metering.set_speed_rpm(0.0).await;
    match (result, stopped) {
        (Ok(summary), Ok(())) => Ok(summary),
        (Err(run), Ok(())) => Err(run),
        (result, Err(stop)) => Err(AcquisitionError::StopUnconfirmed {
            run: result.err().map(Box::new),
            stop,
        }),
    }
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
    let mut header = CaptureHeader::new(crate::capture::rig::DEFAULT_IMU_DEV);
    header.sensor = Some("WT9011DCL-BT50".into());
    header.rate_hz = Some(got.rate_hz);
    header.bandwidth_hz = Some(got.bandwidth_hz);
    header.extra = plan.header.clone();
    header.extra.insert("rig".into(), json!(rig.kind));
    header
        .extra
        .insert("target_rpm".into(), json!(plan.target_rpm));
    header
        .extra
        .insert("metering_rpm".into(), json!(plan.metering_rpm));
    header.extra.insert("seconds".into(), json!(plan.seconds));
    header
        .extra
        .insert("closed_loop".into(), json!(plan.closed_loop));
    let mut rec = Recorder::create(out, &header)?;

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
    let a_task = tokio::spawn(accel_task(
        accel,
        AccelSettings::RIG_DEFAULT,
        clock,
        atx,
        quit_rx.clone(),
    ));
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
    let mut summary = match loop_result {
        Ok(s) => s,
        Err(e) => {
            // Keep what was recorded up to the failure, then report the failure.
            let _ = rec.other(
                clock.now_s() - t0,
                "event",
                json!({"event": "end", "error": e.to_string()}),
            );
            let _ = rec.sync();
            return Err(e);
        }
    };
    rec.other(
        clock.now_s() - t0,
        "event",
        json!({"event": "end", "interrupted": summary.interrupted}),
    )?;
    rec.sync()?;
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
        ramp_end = rig.motor.ramp(from, plan.target_rpm).duration_s();
        // The ramp gives way to the stop signal at once (the motor is stopped after the run).
        let stopped = tokio::select! {
            biased;
            _ = stop.wait_for(|s| *s) => true,
            ramped = rig.motor.set_target_rpm(plan.target_rpm, &clock) => match ramped {
                Ok(()) => false,
                // The process is shutting down (its motors halted): the run ends here.
                Err(_) if crate::devices::guard::halted() => true,
                Err(e) => return Err(e.into()),
            }
        };
        if stopped {
            summary.interrupted = true;
            return Ok(summary);
        }
        duty = rig.motor.duty().await?;
    }
    rec.other(
        ramp_end,
        "motor",
        json!({"event": "ramp done", "duty": duty, "target_rpm": plan.target_rpm}),
    )?;
    let mut tacho = Tachometer::new(got.rate_hz);
    let mut outages = OutageTracker::new(got.rate_hz);
    let mut next_tick = 1.0;
    let run_s = end_t - t0;
    let hard_stop = end_t + 3.0;
    'run: loop {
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
                        // Rounded as the capture keeps it, so that a replay sees the same times.
                        let t = round_us(c.t_host_s - t0);
                        while t >= next_tick && next_tick < run_s {
                            let (est, no_tone) = match tick(rig, plan, next_tick, ramp_end, &tacho, &mut duty).await {
                                Ok(x) => x,
                                // Shutting down (the motors halted, a trim refused): as the stop.
                                Err(_) if crate::devices::guard::halted() => {
                                    summary.interrupted = true;
                                    break 'run;
                                }
                                Err(e) => return Err(e),
                            };
                            let mut line = json!({
                                "target_rpm": plan.target_rpm,
                                "measured_rpm": est.speed_rpm,
                                "frequency_hz": est.frequency_hz,
                                "amplitude_mm": est.amplitude_mm,
                                "duty": est.duty,
                                "sample_rate_hz": est.sample_rate_hz,
                            });
                            if let (Some(why), Value::Object(m)) = (no_tone, &mut line) {
                                m.insert("no_tone".into(), json!(why));
                            }
                            rec.other(next_tick, "control", line)?;
                            rec.sync()?;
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
                        if let Some(g) = outages.data(t, &c.samples, t0) {
                            report_outage(rec, &mut summary, warnings, g)?;
                        }
                        rec.imu(t, &c.bytes)?;
                        summary.chunks += 1;
                        summary.samples += c.samples.len() as u64;
                        tacho.push(t, &c.samples);
                    }
                    AccelEvent::Stale(t) => {
                        let t = t - t0;
                        if t >= run_s {
                            break;
                        }
                        rec.other(t, "event", json!({"event": "stale", "detail": "no accelerometer data for 2 s"}))?;
                        warnings.push(format!("accelerometer stale at {t:.3} s (no data for 2 s)"));
                        outages.stale();
                    }
                    AccelEvent::LinkLost { at_s, detail } => {
                        let t = at_s - t0;
                        rec.other(t, "event", json!({"event": "link lost", "detail": detail}))?;
                        outages.lost(&detail);
                    }
                    AccelEvent::ReconnectFailed { at_s, attempt, detail } => {
                        rec.other(at_s - t0, "event", json!({"event": "reconnect failed", "attempt": attempt, "detail": detail, "next_backoff_s": backoff_s(attempt)}))?;
                        outages.attempts(attempt);
                    }
                    AccelEvent::Reconnected { at_s, attempts, settings } => {
                        rec.other(at_s - t0, "event", json!({"event": "reconnected", "attempts": attempts, "rate_hz": settings.rate_hz, "bandwidth_hz": settings.bandwidth_hz}))?;
                        outages.attempts(attempts);
                        if settings != got {
                            warnings.push(format!(
                                "accelerometer reads back {} Hz / {} Hz bandwidth after the reconnect at {:.3} s, {} Hz / {} Hz before",
                                settings.rate_hz, settings.bandwidth_hz, at_s - t0, got.rate_hz, got.bandwidth_hz
                            ));
                        }
                    }
                    AccelEvent::Fatal(e) => return Err(e.into()),
                }
            }
            r = brx.recv() => {
                match r {
                    Some(Ok(r)) => {
                        let t = r.t_rig_s - t0;
                        if (0.0..run_s).contains(&t) {
                            rec.other(t, "balance", json!({"text": r.raw, "mass_g": r.mass_g, "stable": r.stable}))?;
                            summary.last_balance = Some(BalanceReading { t_rig_s: t, ..r });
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
    if let Some(g) = outages.finish(run_s) {
        report_outage(rec, &mut summary, warnings, g)?;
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

/// Record a closed outage: a `gap` event line, a warning, and the summary's list.
fn report_outage(
    rec: &mut Recorder,
    summary: &mut RecordSummary,
    warnings: &mut Vec<String>,
    g: StreamOutage,
) -> Result<(), AcquisitionError> {
    rec.other(
        g.to_s,
        "event",
        json!({
            "event": "gap",
            "from_s": g.from_s,
            "to_s": g.to_s,
            "detail": g.reason,
            "next_index": g.next_index,
            "missing_samples_est": g.missing_samples_est,
            "reconnect_attempts": g.reconnect_attempts,
        }),
    )?;
    warnings.push(format!(
        "accelerometer gap {:.3}–{:.3} s, about {} samples missing before sample {}, {} reconnect attempts ({})",
        g.from_s, g.to_s, g.missing_samples_est, g.next_index, g.reconnect_attempts, g.reason
    ));
    summary.gaps.push(g);
    Ok(())
}

/// The second-`t_s` estimate and trim. The estimate is `None` when the analysis finds no tone
/// (motor off: "no clear vibration tone") or cannot analyse the window (too few samples after a
/// gap, the ramp's sweep); the reason comes back beside it for the control line. Neither stops
/// the run: the loop just does not trim that second.
async fn tick(
    rig: &mut Rig,
    plan: &RecordPlan,
    t_s: f64,
    ramp_end: f64,
    tacho: &Tachometer,
    duty: &mut f64,
) -> Result<(LiveEstimate, Option<String>), AcquisitionError> {
    let fs = tacho.rate_hz();
    let (tone, no_tone) = match tacho.estimate(LIVE_WINDOW_S) {
        Ok(t) => (Some(t), None),
        Err(e) => (None, Some(e.to_string())),
    };
    let speed = tone.map(|t| t.frequency_hz * 60.0);
    // Trim only on a window that starts 1 s after the ramp (the motor's lag has settled): a
    // window over the end of the ramp reads low and the trim would overshoot.
    if plan.closed_loop && plan.target_rpm > 0.0 && t_s - LIVE_WINDOW_S >= ramp_end + 1.0 {
        if let Some(meas) = speed {
            if let Some(trimmed) = rig.motor.trim(plan.target_rpm, meas).await? {
                *duty = trimmed;
            }
        }
    }
    let estimate = LiveEstimate {
        t_s,
        frequency_hz: tone.map(|t| t.frequency_hz),
        speed_rpm: speed,
        amplitude_mm: tone.map(|t| t.amplitude_mm),
        duty: *duty,
        sample_rate_hz: fs,
    };
    Ok((estimate, no_tone))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::devices::witmotion::chunk_samples;

    /// `n` samples from driver index `first`, the last arriving at `t_s` (200 Hz).
    fn chunk(t_s: f64, first: u64, n: usize) -> Vec<AccelSample> {
        chunk_samples(t_s, first, 200.0, &vec![[0, 0, 2048]; n])
    }

    #[test]
    fn backoff_doubles_up_to_2_s() {
        let b: Vec<f64> = (0..8).map(backoff_s).collect();
        assert_eq!(b[..5], [0.1, 0.2, 0.4, 0.8, 1.6]);
        assert!(b[5..].iter().all(|&x| x == 2.0));
        assert_eq!(backoff_s(u32::MAX), 2.0);
    }

    #[test]
    fn a_lost_link_is_one_gap_from_the_last_to_the_next_data() {
        // The run starts at rig time 100 s; the driver had counted 7 samples before it.
        let t0 = 100.0;
        let mut g = OutageTracker::new(200.0);
        assert!(g.data(0.5, &chunk(100.5, 7, 4), t0).is_none());
        assert!(g.data(0.52, &chunk(100.52, 11, 4), t0).is_none());
        g.lost("link closed");
        g.attempts(1);
        g.attempts(3);
        // Back about 1.5 s later: 300 samples at 200 Hz never came.
        let gap = g.data(2.04, &chunk(102.04, 15, 4), t0).unwrap();
        assert_eq!(gap.reason, "link lost: link closed");
        assert_eq!((gap.from_s, gap.to_s), (0.52, 2.04));
        assert_eq!(gap.next_index, 8, "8 samples recorded before it");
        assert_eq!(gap.missing_samples_est, 300);
        assert_eq!(gap.reconnect_attempts, 3);
        assert!(g.data(2.06, &chunk(102.06, 19, 4), t0).is_none(), "closed");
    }

    #[test]
    fn stale_then_lost_keeps_one_gap_and_an_open_one_ends_with_the_run() {
        let mut g = OutageTracker::new(200.0);
        assert!(g.data(1.0, &chunk(1.0, 0, 2), 0.0).is_none());
        g.stale();
        g.stale();
        g.lost("silent, and the device is gone from BlueZ");
        g.attempts(2);
        let gap = g.finish(10.0).unwrap();
        assert_eq!(gap.next_index, 2);
        assert!(
            gap.reason.starts_with("link lost: silent"),
            "{}",
            gap.reason
        );
        assert!(gap
            .reason
            .ends_with("(not restored before the end of the run)"));
        assert_eq!(gap.missing_samples_est, 1799);
        assert!(g.finish(10.0).is_none());
        // A stale stream that resumes by itself: no reconnect.
        g.stale();
        let gap = g.data(12.0, &chunk(12.0, 2, 1), 0.0).unwrap();
        assert!(gap.reason.starts_with("stale: no data for 2 s"));
        assert_eq!(gap.reconnect_attempts, 0);
        // Empty chunks change nothing.
        assert!(g.data(13.0, &[], 0.0).is_none());
    }
}
