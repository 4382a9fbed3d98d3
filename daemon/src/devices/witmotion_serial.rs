//! The WT9011DCL accelerometer over a serial port (115200 baud), through tokio-serial.
//!
//! At [`Accelerometer::configure`] the driver unlocks the sensor, writes the rate code (0x0B for
//! 200 Hz) and the bandwidth code (0x00 for 256 Hz), then reads registers 0x03 and 0x1F back.
//! Reads time out after [`STALE_AFTER_S`] with [`ErrorKind::Stale`]; end of file or an I/O error
//! is [`ErrorKind::Disconnected`], after which [`Accelerometer::connect`] reopens the port.

use super::{
    AccelChunk, AccelInfo, AccelSample, AccelSettings, Accelerometer, DeviceError, DeviceResult,
    ErrorKind,
};
use crate::clock::Clock;
use async_trait::async_trait;
use firmware_protocol::witmotion::{
    reg, Bandwidth, Command, Frame, Rate, RegisterReply, StreamDecoder,
};
use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};

/// No data for this long (rig seconds) makes the device stale.
pub const STALE_AFTER_S: f64 = 2.0;
/// How long a register read-back may take, rig seconds.
pub const REPLY_TIMEOUT_S: f64 = 1.0;

/// The typed rate whose nominal value is `rate_hz`, if the sensor has one.
pub fn rate_for_hz(rate_hz: f64) -> Option<Rate> {
    Rate::ALL
        .into_iter()
        .find(|r| (r.nominal_hz() - rate_hz).abs() < 1e-6)
}

/// Rate in Hz of a read-back rate code. `0x0A` reads as the 100 Hz that real units deliver
/// with it (see [`Rate`]).
pub fn rate_hz_of_code(code: i16) -> Option<f64> {
    match u16::try_from(code).ok()? {
        0x0A => Some(100.0),
        c => Rate::from_code(c).map(Rate::nominal_hz),
    }
}

/// The bandwidth setting of `bandwidth_hz`, if the sensor has one.
pub fn bandwidth_for_hz(bandwidth_hz: f64) -> Option<Bandwidth> {
    Bandwidth::ALL
        .into_iter()
        .find(|b| (f64::from(b.hz()) - bandwidth_hz).abs() < 1e-6)
}

/// Bandwidth in Hz of a read-back bandwidth code.
pub fn bandwidth_hz_of_code(code: i16) -> Option<f64> {
    let code = u16::try_from(code).ok()?;
    Bandwidth::from_code(code).map(|b| f64::from(b.hz()))
}

/// The settings a sensor reports in its rate and bandwidth registers, or what is wrong with them.
pub fn settings_from_readback(
    rate_code: i16,
    bandwidth_code: i16,
) -> Result<AccelSettings, String> {
    Ok(AccelSettings {
        rate_hz: rate_hz_of_code(rate_code)
            .ok_or_else(|| format!("rate register reads 0x{rate_code:02X}, not a rate code"))?,
        bandwidth_hz: bandwidth_hz_of_code(bandwidth_code).ok_or_else(|| {
            format!("bandwidth register reads 0x{bandwidth_code:02X}, not a bandwidth code")
        })?,
    })
}

/// Temperature, battery and firmware from the replies to reads of [`reg::TEMPERATURE`],
/// [`reg::BATTERY`] and [`reg::FIRMWARE_0`].
pub fn accel_info(
    temperature: &RegisterReply,
    battery: &RegisterReply,
    firmware: &RegisterReply,
) -> AccelInfo {
    AccelInfo {
        temperature_c: Some(f64::from(temperature.values[0]) / 100.0),
        battery_v: Some(f64::from(battery.values[0]) / 100.0),
        firmware: Some(format!(
            "{:04X}.{:04X}",
            firmware.values[0] as u16, firmware.values[1] as u16
        )),
    }
}

/// A byte link the driver can speak over: a serial port, or one end of a PTY pair in tests.
pub trait Link: AsyncRead + AsyncWrite + Send + Unpin {}
impl<T: AsyncRead + AsyncWrite + Send + Unpin> Link for T {}

/// Opens the link; called at every (re)connect.
pub type Opener = Box<dyn Fn() -> DeviceResult<Box<dyn Link>> + Send + Sync>;

/// WT9011DCL on a serial port.
pub struct Wt9011Serial {
    name: String,
    open: Opener,
    link: Option<Box<dyn Link>>,
    decoder: StreamDecoder,
    clock: Clock,
    nominal_rate_hz: f64,
    next_index: u64,
    replies: Vec<RegisterReply>,
    /// Chunks with samples that arrived while waiting for a register reply.
    held: std::collections::VecDeque<AccelChunk>,
}

impl Wt9011Serial {
    /// A driver for the port at `path` (opened at connect).
    pub fn new(path: &str, baud: u32, clock: Clock) -> Self {
        let p = path.to_string();
        let name = format!("accelerometer wt9011-serial {path}");
        let n2 = name.clone();
        let open: Opener = Box::new(move || {
            let builder = tokio_serial::new(&p, baud);
            let port = tokio_serial::SerialStream::open(&builder).map_err(|e| {
                DeviceError::new(
                    n2.clone(),
                    ErrorKind::NotPresent,
                    format!("cannot open serial port: {e}; check the port path and permissions (dialout group)"),
                )
            })?;
            Ok(Box::new(port) as Box<dyn Link>)
        });
        Self::with_opener(name, open, clock)
    }

    /// A driver over any link (tests: a PTY pair end).
    pub fn with_opener(name: String, open: Opener, clock: Clock) -> Self {
        Self {
            name,
            open,
            link: None,
            decoder: StreamDecoder::new(),
            clock,
            nominal_rate_hz: 200.0,
            next_index: 0,
            replies: Vec::new(),
            held: std::collections::VecDeque::new(),
        }
    }

    fn err(&self, kind: ErrorKind, detail: impl Into<String>) -> DeviceError {
        DeviceError::new(self.name.clone(), kind, detail)
    }

    async fn send(&mut self, bytes: &[u8]) -> DeviceResult<()> {
        let name = self.name.clone();
        let link = self.link.as_mut().ok_or_else(|| {
            DeviceError::new(name.clone(), ErrorKind::Disconnected, "not connected")
        })?;
        link.write_all(bytes).await.map_err(|e| {
            DeviceError::new(name.clone(), ErrorKind::Disconnected, format!("write: {e}"))
        })?;
        link.flush()
            .await
            .map_err(|e| DeviceError::new(name, ErrorKind::Disconnected, format!("write: {e}")))
    }

    /// Read one chunk from the link, decode it; `None` on timeout.
    async fn read_some(&mut self, limit_s: f64) -> DeviceResult<Option<AccelChunk>> {
        let name = self.name.clone();
        let clock = self.clock;
        let link = self.link.as_mut().ok_or_else(|| {
            DeviceError::new(name.clone(), ErrorKind::Disconnected, "not connected")
        })?;
        let mut buf = [0u8; 1024];
        let n = match clock.timeout(limit_s, link.read(&mut buf)).await {
            None => return Ok(None),
            Some(Ok(0)) => {
                self.link = None;
                return Err(DeviceError::new(
                    name,
                    ErrorKind::Disconnected,
                    "link closed (end of file)",
                ));
            }
            Some(Ok(n)) => n,
            Some(Err(e)) => {
                self.link = None;
                return Err(DeviceError::new(
                    name,
                    ErrorKind::Disconnected,
                    format!("read: {e}"),
                ));
            }
        };
        let t_host_s = clock.now_s();
        let bytes = buf[..n].to_vec();
        let mut raws = Vec::new();
        let replies = &mut self.replies;
        self.decoder.push(&bytes, |f| match f {
            Frame::Stream(s) => raws.push(s.acc_raw),
            Frame::Classic(c) => {
                if let Some(r) = c.acc_raw() {
                    raws.push(r)
                }
            }
            Frame::Register(r) => replies.push(r),
        });
        let count = raws.len();
        let period = 1.0 / self.nominal_rate_hz.max(1e-3);
        let first = self.next_index;
        self.next_index += count as u64;
        let samples = raws
            .into_iter()
            .enumerate()
            .map(|(k, acc_raw)| AccelSample {
                index: first + k as u64,
                t_est_s: t_host_s - (count - 1 - k) as f64 * period,
                acc_raw,
            })
            .collect();
        Ok(Some(AccelChunk {
            t_host_s,
            bytes,
            samples,
        }))
    }

    /// Ask for register `reg` and wait for its reply.
    async fn read_register(&mut self, reg: u8) -> DeviceResult<RegisterReply> {
        self.replies.clear();
        self.send(&Command::ReadRegister(reg).encode()).await?;
        let deadline = self.clock.now_s() + REPLY_TIMEOUT_S;
        loop {
            if let Some(pos) = self
                .replies
                .iter()
                .position(|r| r.start_register == u16::from(reg))
            {
                return Ok(self.replies.swap_remove(pos));
            }
            let left = deadline - self.clock.now_s();
            if left <= 0.0 {
                return Err(self.err(
                    ErrorKind::Timeout,
                    format!("no reply to read of register 0x{reg:02X} within {REPLY_TIMEOUT_S} s; is it a WT9011 at 115200 baud?"),
                ));
            }
            if let Some(c) = self.read_some(left).await? {
                if !c.samples.is_empty() {
                    self.held.push_back(c);
                }
            }
        }
    }
}

#[async_trait]
impl Accelerometer for Wt9011Serial {
    fn name(&self) -> String {
        self.name.clone()
    }

    async fn connect(&mut self) -> DeviceResult<()> {
        self.link = Some((self.open)()?);
        self.decoder.reset();
        self.held.clear();
        Ok(())
    }

    async fn configure(&mut self, wanted: AccelSettings) -> DeviceResult<AccelSettings> {
        let rate = rate_for_hz(wanted.rate_hz).ok_or_else(|| {
            self.err(
                ErrorKind::InvalidArgument,
                format!("rate {} Hz: use 10, 50, 100 or 200", wanted.rate_hz),
            )
        })?;
        let bw = bandwidth_for_hz(wanted.bandwidth_hz).ok_or_else(|| {
            self.err(
                ErrorKind::InvalidArgument,
                format!(
                    "bandwidth {} Hz: use 256, 188, 98, 42, 20, 10 or 5",
                    wanted.bandwidth_hz
                ),
            )
        })?;
        self.send(&Command::Unlock.encode()).await?;
        self.clock.sleep_s(0.02).await;
        self.send(&Command::SetRate(rate).encode()).await?;
        self.clock.sleep_s(0.02).await;
        self.send(&Command::SetBandwidth(bw).encode()).await?;
        self.clock.sleep_s(0.02).await;
        let r = self.read_register(reg::RATE).await?;
        let b = self.read_register(reg::BANDWIDTH).await?;
        let got = settings_from_readback(r.values[0], b.values[0])
            .map_err(|why| self.err(ErrorKind::Protocol, why))?;
        self.nominal_rate_hz = got.rate_hz;
        Ok(got)
    }

    async fn next_chunk(&mut self) -> DeviceResult<AccelChunk> {
        if let Some(c) = self.held.pop_front() {
            return Ok(c);
        }
        let deadline = self.clock.now_s() + STALE_AFTER_S;
        loop {
            let left = deadline - self.clock.now_s();
            if left <= 0.0 {
                break;
            }
            match self.read_some(left).await? {
                Some(chunk) if !chunk.samples.is_empty() => return Ok(chunk),
                Some(_) => continue,
                None => break,
            }
        }
        Err(self.err(
            ErrorKind::Stale,
            format!("no samples for {STALE_AFTER_S} s"),
        ))
    }

    async fn info(&mut self) -> DeviceResult<AccelInfo> {
        let t = self.read_register(reg::TEMPERATURE).await?;
        let b = self.read_register(reg::BATTERY).await?;
        let v = self.read_register(reg::FIRMWARE_0).await?;
        Ok(accel_info(&t, &b, &v))
    }

    async fn disconnect(&mut self) -> DeviceResult<()> {
        self.link = None;
        Ok(())
    }
}
