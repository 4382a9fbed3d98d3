//! The replay rig (`--rig replay PATH`): plays a recorded rig-capture/1 file back through the
//! same pipeline. The accelerometer delivers each recorded chunk at its recorded time (sleeping
//! on the rig clock until then, so `--speed` works) and stamps it with that time; the balance
//! answers with the last recorded reading; motor and metering drive accept commands and keep
//! them (they cannot change the recording); the motor runs under the [`MotorControl`](crate::devices::MotorControl) of
//! the original run's settings, so its ramp and trims are the original's. Because the acquisition core is driven by the data,
//! a replay reproduces the original run's estimates and control trace exactly.

use crate::capture::rig::{CaptureLine, RigCaptureReader};
use crate::capture::CaptureError;
use crate::clock::Clock;
use crate::devices::witmotion::{ChunkDecoder, STALE_AFTER_S};
use crate::devices::{
    AccelChunk, AccelInfo, AccelSettings, Accelerometer, Balance, BalanceReading, Device,
    DeviceError, DeviceResult, ErrorKind, MeteringDrive, Motor, MotorStopper,
};
use async_trait::async_trait;
use std::io::BufRead;
use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

/// Rate assumed when the header does not say, Hz.
const DEFAULT_RATE_HZ: f64 = 200.0;
/// Bandwidth assumed when the header does not say, Hz.
const DEFAULT_BANDWIDTH_HZ: f64 = 256.0;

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
    /// The capture reader refused the file as a whole (empty, not a capture).
    #[error("replay: {0}")]
    Capture(CaptureError),
}

impl From<CaptureError> for ReplayError {
    fn from(e: CaptureError) -> Self {
        match e {
            CaptureError::Malformed { at, problem } => match at.line {
                Some(line) => ReplayError::Format {
                    path: at.path,
                    line,
                    detail: match at.column {
                        Some(c) => format!("column {c}: {problem}"),
                        None => problem,
                    },
                },
                None => ReplayError::Capture(CaptureError::Malformed { at, problem }),
            },
            other => ReplayError::Capture(other),
        }
    }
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
        let file = std::fs::File::open(path).map_err(|source| ReplayError::Read {
            path: shown.clone(),
            source,
        })?;
        Self::read(std::io::BufReader::new(file), &shown)
    }

    /// Parse capture text; `origin` names it in errors.
    pub fn parse(text: &str, origin: &str) -> Result<Self, ReplayError> {
        Self::read(text.as_bytes(), origin)
    }

    /// Read a capture with [`RigCaptureReader`]: the accelerometer's chunks and the balance
    /// lines (`{"t":..,"dev":"balance","text":..,"mass_g":..,"stable":..}`); other lines
    /// (control, events) are what the replayed run will produce again, and are skipped.
    pub fn read(input: impl BufRead, origin: &str) -> Result<Self, ReplayError> {
        let mut reader = RigCaptureReader::new(origin, input)?;
        let header = reader.header();
        let mut rec = Recording {
            rate_hz: header.rate_hz.unwrap_or(DEFAULT_RATE_HZ),
            bandwidth_hz: header.bandwidth_hz.unwrap_or(DEFAULT_BANDWIDTH_HZ),
            ..Default::default()
        };
        while let Some(line) = reader.next_line()? {
            match line {
                CaptureLine::Chunk {
                    t_host_s, bytes, ..
                } => rec.imu.push((t_host_s, bytes)),
                CaptureLine::Other(o) if o.dev == "balance" => {
                    let t_s = o.t_host_s.ok_or_else(|| ReplayError::Format {
                        path: origin.to_string(),
                        line: o.line,
                        detail: "balance line without a time `t`".into(),
                    })?;
                    let Some(mass_g) = o
                        .fields
                        .get("mass_g")
                        .and_then(|m| m.as_f64())
                        .filter(|m| m.is_finite())
                    else {
                        continue;
                    };
                    let field = |k: &str| o.fields.get(k);
                    rec.balance.push(BalanceReading {
                        t_rig_s: t_s,
                        mass_g,
                        stable: field("stable").and_then(|s| s.as_bool()).unwrap_or(false),
                        raw: field("text")
                            .and_then(|x| x.as_str())
                            .unwrap_or_default()
                            .to_string(),
                    });
                }
                CaptureLine::Other(_) => {}
            }
        }
        for w in reader.take_warnings() {
            tracing::warn!("replay: {w}");
        }
        Ok(rec)
    }
}

/// Replayed motor driver: keeps the duty it is given.
#[derive(Debug, Clone, Default)]
pub struct ReplayMotor {
    duty_bits: Arc<AtomicU64>,
}

impl Device for ReplayMotor {
    fn name(&self) -> String {
        "motor backend replay".into()
    }
}

#[async_trait]
impl Motor for ReplayMotor {
    async fn set_duty(&mut self, duty: f64) -> DeviceResult<f64> {
        if !duty.is_finite() {
            return Err(DeviceError::new(
                self.name(),
                ErrorKind::InvalidArgument,
                "duty is not a number",
            ));
        }
        let d = duty.clamp(0.0, 1.0);
        self.duty_bits.store(d.to_bits(), Ordering::SeqCst);
        Ok(d)
    }
    async fn duty(&mut self) -> DeviceResult<f64> {
        Ok(f64::from_bits(self.duty_bits.load(Ordering::SeqCst)))
    }
    async fn stop(&mut self) -> DeviceResult<()> {
        self.duty_bits.store(0f64.to_bits(), Ordering::SeqCst);
        Ok(())
    }
    fn stopper(&self) -> MotorStopper {
        let d = Arc::clone(&self.duty_bits);
        MotorStopper::new(move |_| d.store(0f64.to_bits(), Ordering::SeqCst))
    }
}

/// Replayed accelerometer.
#[derive(Debug)]
pub struct ReplayAccelerometer {
    rec: Arc<Recording>,
    clock: Clock,
    pos: usize,
    chunks: ChunkDecoder,
    connected: bool,
}

impl Device for ReplayAccelerometer {
    fn name(&self) -> String {
        "accelerometer backend replay".into()
    }
}

#[async_trait]
impl Accelerometer for ReplayAccelerometer {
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
        let Some((t, bytes)) = self.rec.imu.get(self.pos).cloned() else {
            // The recording is over: stay silent like a sensor that stopped.
            self.clock.sleep_s(STALE_AFTER_S).await;
            return Err(DeviceError::new(
                self.name(),
                ErrorKind::Stale,
                "end of recording",
            ));
        };
        self.pos += 1;
        self.clock.sleep_until_s(t).await;
        Ok(self.chunks.decode(t, bytes, |_| {}))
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
        let idx = self.rec.balance.partition_point(|r| r.t_rig_s <= now);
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

impl Device for ReplayBalance {
    fn name(&self) -> String {
        "balance backend replay".into()
    }
}

#[async_trait]
impl Balance for ReplayBalance {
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

impl Device for ReplayMetering {
    fn name(&self) -> String {
        "metering backend replay".into()
    }
}

#[async_trait]
impl MeteringDrive for ReplayMetering {
    async fn set_speed_rpm(&mut self, rpm: f64) -> DeviceResult<()> {
        self.rpm = rpm;
        Ok(())
    }
    async fn speed_rpm(&mut self) -> DeviceResult<f64> {
        Ok(self.rpm)
    }
}

/// The four replay devices for a recording, on `clock` (the motor's driver: put it under the
/// original run's [`MotorControl`](crate::devices::MotorControl) settings).
pub fn devices(
    rec: Recording,
    clock: Clock,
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
        },
        ReplayAccelerometer {
            rec: Arc::clone(&rec),
            clock,
            pos: 0,
            chunks: ChunkDecoder::new(rec.rate_hz),
            connected: false,
        },
        ReplayBalance { rec, clock },
        ReplayMetering::default(),
    )
}
