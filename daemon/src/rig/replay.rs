//! The replay rig (`--rig replay PATH`): plays a recorded rig-capture/1 file back through the
//! same pipeline. The accelerometer delivers each recorded chunk at its recorded time (sleeping
//! on the rig clock until then, so `--speed` works) and stamps it with that time; the balance
//! answers with the last recorded reading; motor and metering drive accept commands and keep
//! them (they cannot change the recording). Because the acquisition core is driven by the data,
//! a replay reproduces the original run's estimates and control trace exactly.

use crate::acquisition::recorder::from_hex;
use crate::clock::Clock;
use crate::devices::{
    AccelChunk, AccelInfo, AccelSample, AccelSettings, Accelerometer, Balance, BalanceReading,
    DeviceError, DeviceResult, ErrorKind, MeteringDrive, Motor, MotorStopper,
};
use async_trait::async_trait;
use firmware_protocol::witmotion::{Frame, StreamDecoder};
use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

/// Why a capture cannot be replayed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ReplayError {
    /// The file could not be read.
    #[error("replay {path}: {source}")]
    Read {
        /// The file.
        path: String,
        /// Why.
        source: std::io::Error,
    },
    /// A line is not what rig-capture/1 allows.
    #[error("replay {path} line {line}: {detail}")]
    Format {
        /// The file.
        path: String,
        /// 1-based line.
        line: usize,
        /// What is wrong.
        detail: String,
    },
}

/// A recorded capture in memory.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Recording {
    /// Nominal rate from the header.
    pub rate_hz: f64,
    /// Bandwidth from the header.
    pub bandwidth_hz: f64,
    /// Accelerometer chunks `(t, bytes)`.
    pub imu: Vec<(f64, Vec<u8>)>,
    /// Balance readings.
    pub balance: Vec<BalanceReading>,
}

impl Recording {
    /// Read a capture file.
    pub fn load(path: &Path) -> Result<Self, ReplayError> {
        let shown = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| ReplayError::Read {
            path: shown.clone(),
            source,
        })?;
        Self::parse(&text, &shown)
    }

    /// Parse capture text; `origin` names it in errors.
    pub fn parse(text: &str, origin: &str) -> Result<Self, ReplayError> {
        let fail = |line: usize, detail: String| ReplayError::Format {
            path: origin.to_string(),
            line,
            detail,
        };
        let mut rec = Recording {
            rate_hz: 200.0,
            bandwidth_hz: 256.0,
            ..Default::default()
        };
        let mut saw_header = false;
        for (k, line) in text.lines().enumerate() {
            let n = k + 1;
            if line.trim().is_empty() {
                continue;
            }
            let v: serde_json::Value =
                serde_json::from_str(line).map_err(|e| fail(n, format!("not JSON: {e}")))?;
            if let Some(c) = v.get("capture") {
                if c != "rig-capture/1" {
                    return Err(fail(
                        n,
                        format!("capture {c}: only rig-capture/1 can be replayed"),
                    ));
                }
                rec.rate_hz = v.get("rate_hz").and_then(|r| r.as_f64()).unwrap_or(200.0);
                rec.bandwidth_hz = v
                    .get("bandwidth_hz")
                    .and_then(|r| r.as_f64())
                    .unwrap_or(256.0);
                saw_header = true;
                continue;
            }
            if !saw_header {
                return Err(fail(n, "no rig-capture/1 header before the data".into()));
            }
            let t = v
                .get("t")
                .and_then(|t| t.as_f64())
                .filter(|t| t.is_finite());
            match v.get("dev").and_then(|d| d.as_str()) {
                Some("imu") => {
                    let t = t.ok_or_else(|| fail(n, "imu line without a time `t`".into()))?;
                    let hex = v
                        .get("hex")
                        .and_then(|h| h.as_str())
                        .ok_or_else(|| fail(n, "imu line without `hex`".into()))?;
                    let bytes = from_hex(hex).ok_or_else(|| fail(n, "`hex` is not hex".into()))?;
                    rec.imu.push((t, bytes));
                }
                Some("balance") => {
                    let t = t.ok_or_else(|| fail(n, "balance line without a time `t`".into()))?;
                    let raw = v
                        .get("text")
                        .and_then(|x| x.as_str())
                        .unwrap_or_default()
                        .to_string();
                    let mass_g = v.get("mass_g").and_then(|m| m.as_f64()).unwrap_or(f64::NAN);
                    if !mass_g.is_finite() {
                        continue;
                    }
                    let stable = v.get("stable").and_then(|s| s.as_bool()).unwrap_or(false);
                    rec.balance.push(BalanceReading {
                        t_s: t,
                        mass_g,
                        stable,
                        raw,
                    });
                }
                _ => {}
            }
        }
        if !saw_header {
            return Err(fail(1, "no rig-capture/1 header".into()));
        }
        Ok(rec)
    }
}

/// Replayed motor: keeps the duty it is given.
#[derive(Debug, Clone, Default)]
pub struct ReplayMotor {
    duty_bits: Arc<AtomicU64>,
    table: Arc<Mutex<crate::devices::speed_table::SpeedTable>>,
}

#[async_trait]
impl Motor for ReplayMotor {
    fn name(&self) -> String {
        "motor backend replay".into()
    }
    async fn set_duty(&mut self, duty: f64) -> DeviceResult<()> {
        if !duty.is_finite() {
            return Err(DeviceError::new(
                self.name(),
                ErrorKind::InvalidArgument,
                "duty is not a number",
            ));
        }
        self.duty_bits
            .store(duty.clamp(0.0, 1.0).to_bits(), Ordering::SeqCst);
        Ok(())
    }
    async fn duty(&mut self) -> DeviceResult<f64> {
        Ok(f64::from_bits(self.duty_bits.load(Ordering::SeqCst)))
    }
    fn duty_for_rpm(&self, rpm: f64) -> f64 {
        self.table
            .lock()
            .map(|t| t.duty_for_rpm(rpm))
            .unwrap_or(0.0)
    }
    async fn stop(&mut self) -> DeviceResult<()> {
        self.duty_bits.store(0f64.to_bits(), Ordering::SeqCst);
        Ok(())
    }
    fn stopper(&self) -> MotorStopper {
        let d = Arc::clone(&self.duty_bits);
        MotorStopper::new(move || d.store(0f64.to_bits(), Ordering::SeqCst))
    }
}

/// Replayed accelerometer.
#[derive(Debug)]
pub struct ReplayAccelerometer {
    rec: Arc<Recording>,
    clock: Clock,
    pos: usize,
    decoder: StreamDecoder,
    next_index: u64,
    connected: bool,
}

#[async_trait]
impl Accelerometer for ReplayAccelerometer {
    fn name(&self) -> String {
        "accelerometer backend replay".into()
    }
    async fn connect(&mut self) -> DeviceResult<()> {
        self.connected = true;
        Ok(())
    }
    async fn configure(&mut self, _wanted: AccelSettings) -> DeviceResult<AccelSettings> {
        Ok(AccelSettings {
            rate_hz: self.rec.rate_hz,
            bandwidth_hz: self.rec.bandwidth_hz,
        })
    }
    async fn next_chunk(&mut self) -> DeviceResult<AccelChunk> {
        {
            let Some((t, bytes)) = self.rec.imu.get(self.pos).cloned() else {
                // The recording is over: stay silent like a sensor that stopped.
                self.clock
                    .sleep_s(crate::devices::witmotion_serial::STALE_AFTER_S)
                    .await;
                return Err(DeviceError::new(
                    self.name(),
                    ErrorKind::Stale,
                    "end of recording",
                ));
            };
            self.pos += 1;
            self.clock.sleep_until_s(t).await;
            let mut raws = Vec::new();
            self.decoder.push(&bytes, |f| {
                if let Frame::Stream(s) = f {
                    raws.push(s.acc_raw)
                } else if let Frame::Classic(c) = f {
                    if let Some(r) = c.acc_raw() {
                        raws.push(r)
                    }
                }
            });
            let n = raws.len();
            let period = 1.0 / self.rec.rate_hz.max(1e-3);
            let first = self.next_index;
            self.next_index += n as u64;
            let samples = raws
                .into_iter()
                .enumerate()
                .map(|(k, acc_raw)| AccelSample {
                    index: first + k as u64,
                    t_est_s: t - (n - 1 - k) as f64 * period,
                    acc_raw,
                })
                .collect();
            return Ok(AccelChunk {
                t_host_s: t,
                bytes,
                samples,
            });
        }
    }
    async fn info(&mut self) -> DeviceResult<AccelInfo> {
        Ok(AccelInfo::default())
    }
    async fn disconnect(&mut self) -> DeviceResult<()> {
        self.connected = false;
        Ok(())
    }
}

/// Replayed balance: the last recorded reading at or before now.
#[derive(Debug)]
pub struct ReplayBalance {
    rec: Arc<Recording>,
    clock: Clock,
}

impl ReplayBalance {
    fn at_now(&self) -> DeviceResult<BalanceReading> {
        let now = self.clock.now_s();
        let idx = self.rec.balance.partition_point(|r| r.t_s <= now);
        match idx.checked_sub(1).and_then(|i| self.rec.balance.get(i)) {
            Some(r) => Ok(r.clone()),
            None => Err(DeviceError::new(
                "balance backend replay",
                ErrorKind::Timeout,
                "no reading recorded yet",
            )),
        }
    }
}

#[async_trait]
impl Balance for ReplayBalance {
    fn name(&self) -> String {
        "balance backend replay".into()
    }
    async fn tare(&mut self) -> DeviceResult<()> {
        Ok(())
    }
    async fn read_stable(&mut self) -> DeviceResult<BalanceReading> {
        self.at_now()
    }
    async fn read(&mut self) -> DeviceResult<BalanceReading> {
        self.at_now()
    }
}

/// Replayed metering drive.
#[derive(Debug, Default)]
pub struct ReplayMetering {
    rpm: f64,
}

#[async_trait]
impl MeteringDrive for ReplayMetering {
    fn name(&self) -> String {
        "metering backend replay".into()
    }
    async fn set_speed_rpm(&mut self, rpm: f64) -> DeviceResult<()> {
        self.rpm = rpm;
        Ok(())
    }
    async fn speed_rpm(&mut self) -> DeviceResult<f64> {
        Ok(self.rpm)
    }
}

/// The four replay devices for a recording, on `clock`; `speed_table` is the motor table the
/// original run used (the closed loop's trims depend on it).
pub fn devices(
    rec: Recording,
    clock: Clock,
    speed_table: Vec<(f64, f64)>,
) -> (
    ReplayMotor,
    ReplayAccelerometer,
    ReplayBalance,
    ReplayMetering,
) {
    let rec = Arc::new(rec);
    (
        ReplayMotor {
            duty_bits: Arc::new(AtomicU64::new(0)),
            table: Arc::new(Mutex::new(crate::devices::speed_table::SpeedTable::new(
                speed_table,
            ))),
        },
        ReplayAccelerometer {
            rec: Arc::clone(&rec),
            clock,
            pos: 0,
            decoder: StreamDecoder::new(),
            next_index: 0,
            connected: false,
        },
        ReplayBalance { rec, clock },
        ReplayMetering::default(),
    )
}
