//! The lab environment sensor: temperature (°C) and relative humidity (%) for the run record.
//!
//! [`EnvironmentSensor`] is the capability. The codecs are `firmware_protocol::environment`'s
//! (sans-IO); this module owns the I/O around them:
//! - [`VaisalaSerial`]: a Vaisala HMP/HMT series probe (HMP155, HMT330, HMP60/110 with their
//!   USB or RS-485 cable) on a serial [`Link`], polled with `SEND`; its reply line is parsed by
//!   [`vaisala::parse_send_reply`], and a refused line is an [`ErrorKind::Protocol`] error
//!   naming the field. No reply within [`REPLY_TIMEOUT_S`] is [`ErrorKind::Timeout`]; an echo
//!   of the command (`ECHO ON`) is skipped.
//! - [`Sht4x`]: a Sensirion SHT40/41/45 on any embedded-hal [`I2c`] bus (rppal's on a
//!   Raspberry Pi), its frame decoded by [`sht4x::decode`].
//!
//! The emulators in `rig_emulators::{vaisala, sht4x}` speak the same lines and frames.

use super::serial::{open_port, Link};
use super::{Device, DeviceError, DeviceResult, ErrorKind};
use crate::clock::Clock;
use async_trait::async_trait;
use embedded_hal::i2c::I2c;
pub use firmware_protocol::environment::EnvironmentReading;
use firmware_protocol::environment::{sht4x, vaisala};
use rig_config::devices::SerialFraming;
use tokio::io::{AsyncReadExt, AsyncWriteExt};

/// Reply timeout, rig seconds.
pub const REPLY_TIMEOUT_S: f64 = 2.0;
/// How long a not-ready (NACKed) SHT4x read is retried before [`ErrorKind::Timeout`], s.
pub const SHT4X_READY_TIMEOUT_S: f64 = 0.1;

/// A temperature and humidity sensor.
#[async_trait]
pub trait EnvironmentSensor: Device + Send {
    /// Read the temperature and relative humidity now.
    async fn read(&mut self) -> DeviceResult<EnvironmentReading>;
}

/// A Vaisala HMP/HMT probe on a serial link.
pub struct VaisalaSerial {
    name: String,
    link: Box<dyn Link>,
    clock: Clock,
}

impl std::fmt::Debug for VaisalaSerial {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("VaisalaSerial")
            .field("name", &self.name)
            .finish_non_exhaustive()
    }
}

impl VaisalaSerial {
    /// Open the port at `baud` with `framing` (needs a tokio runtime).
    pub fn open(path: &str, baud: u32, framing: SerialFraming, clock: Clock) -> DeviceResult<Self> {
        use tokio_serial::{DataBits, Parity, StopBits};
        let name = format!("environment backend vaisala {path}");
        let (bits, parity) = match framing {
            SerialFraming::SevenE1 => (DataBits::Seven, Parity::Even),
            SerialFraming::EightN1 => (DataBits::Eight, Parity::None),
        };
        let builder = tokio_serial::new(path, baud)
            .data_bits(bits)
            .parity(parity)
            .stop_bits(StopBits::One);
        let port = open_port(&name, &builder)?;
        Ok(Self::with_link(name, Box::new(port), clock))
    }

    /// A probe over any link (tests: a PTY pair end).
    pub fn with_link(name: String, link: Box<dyn Link>, clock: Clock) -> Self {
        Self { name, link, clock }
    }

    fn err(&self, kind: ErrorKind, detail: impl Into<String>) -> DeviceError {
        DeviceError::new(self.name.clone(), kind, detail)
    }

    /// Read one reply line (not the command's echo), or time out.
    async fn reply_line(&mut self) -> DeviceResult<String> {
        let mut line: Vec<u8> = Vec::new();
        let mut buf = [0u8; 64];
        let deadline = self.clock.now_s() + REPLY_TIMEOUT_S;
        loop {
            let left = deadline - self.clock.now_s();
            if left <= 0.0 {
                return Err(self.timeout_err(&line));
            }
            let n = match self.clock.timeout(left, self.link.read(&mut buf)).await {
                None => return Err(self.timeout_err(&line)),
                Some(Ok(0)) => {
                    return Err(self.err(ErrorKind::Disconnected, "the port closed"));
                }
                Some(Ok(n)) => n,
                Some(Err(e)) => return Err(self.err(ErrorKind::Io, format!("read: {e}"))),
            };
            for &b in &buf[..n] {
                match b {
                    b'\r' | b'\n' => {
                        let text = String::from_utf8_lossy(&line).trim().to_string();
                        line.clear();
                        if !text.is_empty() && !vaisala::is_echo(&text) {
                            return Ok(text);
                        }
                    }
                    _ if line.len() >= vaisala::MAX_LINE => {
                        return Err(self.err(
                            ErrorKind::Protocol,
                            format!(
                                "reply longer than {} bytes without CR LF",
                                vaisala::MAX_LINE
                            ),
                        ))
                    }
                    _ => line.push(b),
                }
            }
        }
    }

    fn timeout_err(&self, partial: &[u8]) -> DeviceError {
        let detail = if partial.is_empty() {
            format!("no reply to SEND in {REPLY_TIMEOUT_S} s (check port, baud rate and framing)")
        } else {
            format!(
                "reply {:?} not ended by CR LF in {REPLY_TIMEOUT_S} s",
                String::from_utf8_lossy(partial)
            )
        };
        self.err(ErrorKind::Timeout, detail)
    }
}

impl Device for VaisalaSerial {
    fn name(&self) -> String {
        self.name.clone()
    }
}

#[async_trait]
impl EnvironmentSensor for VaisalaSerial {
    async fn read(&mut self) -> DeviceResult<EnvironmentReading> {
        // Drop what came before (a late reply to an earlier poll, a RUN-mode line).
        let mut junk = [0u8; 256];
        while let Some(Ok(n)) = self.clock.timeout(0.0, self.link.read(&mut junk)).await {
            if n == 0 {
                break;
            }
        }
        self.link
            .write_all(vaisala::SEND_COMMAND)
            .await
            .map_err(|e| self.err(ErrorKind::Disconnected, format!("write: {e}")))?;
        let line = self.reply_line().await?;
        vaisala::parse_send_reply(&line)
            .map_err(|e| self.err(ErrorKind::Protocol, format!("{line:?}: {e}")))
    }
}

/// A Sensirion SHT40/41/45 on an I2C bus (address 0x44, or 0x45 / 0x46 for those variants).
pub struct Sht4x<B> {
    name: String,
    bus: B,
    address: u8,
    clock: Clock,
}

impl<B> std::fmt::Debug for Sht4x<B> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Sht4x")
            .field("name", &self.name)
            .finish_non_exhaustive()
    }
}

impl<B: I2c + Send> Sht4x<B> {
    /// An SHT4x at `address` on `bus`; `bus_label` names it in messages (`i2c-1`).
    pub fn with_bus(bus: B, bus_label: &str, address: u8, clock: Clock) -> Self {
        Self {
            name: format!("environment backend sht4x {bus_label} {address:#04x}"),
            bus,
            address,
            clock,
        }
    }

    fn err(&self, kind: ErrorKind, detail: impl Into<String>) -> DeviceError {
        DeviceError::new(self.name.clone(), kind, detail)
    }
}

impl Sht4x<rppal::i2c::I2c> {
    /// Open Linux I2C bus `bus` (`/dev/i2c-N`, rppal) and use the SHT4x at `address`; off a
    /// Raspberry Pi (or without `dtparam=i2c_arm=on`) an [`ErrorKind::NotPresent`] error.
    pub fn open(bus: u8, address: u8, clock: Clock) -> DeviceResult<Self> {
        let i2c = rppal::i2c::I2c::with_bus(bus).map_err(|e| {
            DeviceError::new(
                format!("environment backend sht4x i2c-{bus}"),
                ErrorKind::NotPresent,
                format!("cannot open I2C bus {bus}: {e}; is this a Raspberry Pi with dtparam=i2c_arm=on?"),
            )
        })?;
        Ok(Self::with_bus(i2c, &format!("i2c-{bus}"), address, clock))
    }
}

impl<B: I2c + Send> Device for Sht4x<B> {
    fn name(&self) -> String {
        self.name.clone()
    }
}

#[async_trait]
impl<B: I2c + Send> EnvironmentSensor for Sht4x<B> {
    async fn read(&mut self) -> DeviceResult<EnvironmentReading> {
        use embedded_hal::i2c::Error as _;
        if let Err(e) = self.bus.write(self.address, &[sht4x::MEASURE_HIGH]) {
            return Err(self.err(
                ErrorKind::NotPresent,
                format!(
                    "measure command not acknowledged: {} (wiring, address?)",
                    e.kind()
                ),
            ));
        }
        self.clock.sleep_s(sht4x::CONVERSION_S).await;
        let deadline = self.clock.now_s() + SHT4X_READY_TIMEOUT_S;
        let mut frame = [0u8; 6];
        loop {
            // The bus error's kind only: the error itself need not be `Send`.
            let read = self
                .bus
                .read(self.address, &mut frame)
                .map_err(|e| e.kind());
            match read {
                Ok(()) => break,
                Err(kind) if self.clock.now_s() >= deadline => {
                    return Err(self.err(
                        ErrorKind::Timeout,
                        format!("no measurement within {SHT4X_READY_TIMEOUT_S} s: {kind}"),
                    ))
                }
                Err(_) => self.clock.sleep_s(0.002).await,
            }
        }
        sht4x::decode(&frame).map_err(|e| self.err(ErrorKind::Protocol, e.to_string()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::clock::ClockMode;
    use rig_emulators::vaisala::{self as vaisala_emulator, VaisalaState};
    use std::sync::{Arc, Mutex};

    fn sensor_over_emulator(
        state: VaisalaState,
    ) -> (
        tokio::runtime::Runtime,
        VaisalaSerial,
        Arc<Mutex<VaisalaState>>,
    ) {
        let rt = ClockMode::Real.runtime().unwrap();
        let state = Arc::new(Mutex::new(state));
        let sensor = rt.block_on(async {
            let (a, b) = tokio::io::duplex(256);
            tokio::spawn(vaisala_emulator::run(b, Arc::clone(&state)));
            VaisalaSerial::with_link("environment test".into(), Box::new(a), Clock::real())
        });
        (rt, sensor, state)
    }

    #[test]
    fn reads_through_the_emulator_with_echo() {
        let (rt, mut s, state) = sensor_over_emulator(VaisalaState {
            temperature_c: 21.4,
            rh_percent: 38.9,
            echo: true,
            ..Default::default()
        });
        let r = rt.block_on(s.read()).unwrap();
        assert_eq!((r.temperature_c, r.rh_percent), (21.4, 38.9));
        state.lock().unwrap().temperature_c = 22.0;
        let r = rt.block_on(s.read()).unwrap();
        assert_eq!(r.temperature_c, 22.0);
        assert_eq!(state.lock().unwrap().commands, ["SEND", "SEND"]);
    }

    #[test]
    fn silence_times_out_and_faults_are_protocol_errors() {
        let (rt, mut s, state) = sensor_over_emulator(VaisalaState {
            silent: true,
            ..Default::default()
        });
        let t0 = std::time::Instant::now();
        let e = rt.block_on(s.read()).unwrap_err();
        assert_eq!(e.kind(), ErrorKind::Timeout, "{e}");
        assert!(e.to_string().contains("no reply to SEND"), "{e}");
        assert!(t0.elapsed().as_secs_f64() >= REPLY_TIMEOUT_S * 0.9);
        {
            let mut st = state.lock().unwrap();
            st.silent = false;
            st.rh_fault = true;
        }
        let e = rt.block_on(s.read()).unwrap_err();
        assert_eq!(e.kind(), ErrorKind::Protocol, "{e}");
        assert!(e.to_string().contains("no value"), "{e}");
        {
            let mut st = state.lock().unwrap();
            st.rh_fault = false;
            st.garbage = true;
        }
        let e = rt.block_on(s.read()).unwrap_err();
        assert_eq!(e.kind(), ErrorKind::Protocol, "{e}");
        state.lock().unwrap().garbage = false;
        assert!(rt.block_on(s.read()).is_ok());
    }

    #[test]
    fn a_line_without_end_times_out_and_a_closed_port_is_disconnected() {
        let rt = ClockMode::Real.runtime().unwrap();
        rt.block_on(async {
            let (a, mut b) = tokio::io::duplex(256);
            let mut s = VaisalaSerial::with_link("t".into(), Box::new(a), Clock::real());
            let answer = tokio::spawn(async move {
                let mut buf = [0u8; 16];
                let _ = b.read(&mut buf).await;
                let _ = b.write_all(b"RH= 45.2 %RH T= 2").await;
                b
            });
            let e = s.read().await.unwrap_err();
            assert_eq!(e.kind(), ErrorKind::Timeout);
            assert!(e.to_string().contains("not ended by CR LF"), "{e}");
            drop(answer.await.unwrap());
            let e = s.read().await.unwrap_err();
            assert!(
                matches!(e.kind(), ErrorKind::Disconnected | ErrorKind::Io),
                "{e}"
            );
        });
    }

    #[test]
    fn sht4x_reads_the_emulated_chip_and_reports_its_faults() {
        use rig_emulators::sht4x::{Sht4xChip, Sht4xState};
        let rt = ClockMode::Real.runtime().unwrap();
        let state = Arc::new(Mutex::new(Sht4xState {
            temperature_c: 22.5,
            rh_percent: 47.0,
            ..Default::default()
        }));
        let chip = Sht4xChip::new(0x44, Arc::clone(&state));
        let mut s = Sht4x::with_bus(chip, "emulated", 0x44, Clock::real());
        let r = rt.block_on(s.read()).unwrap();
        assert!((r.temperature_c - 22.5).abs() < 0.01, "{r:?}");
        assert!((r.rh_percent - 47.0).abs() < 0.01, "{r:?}");
        assert_eq!(state.lock().unwrap().commands, [sht4x::MEASURE_HIGH]);
        state.lock().unwrap().corrupt_crc = true;
        let e = rt.block_on(s.read()).unwrap_err();
        assert_eq!(e.kind(), ErrorKind::Protocol, "{e}");
        assert!(e.to_string().contains("CRC"), "{e}");
        {
            let mut st = state.lock().unwrap();
            st.corrupt_crc = false;
            st.never_ready = true;
        }
        let e = rt.block_on(s.read()).unwrap_err();
        assert_eq!(e.kind(), ErrorKind::Timeout, "{e}");
        // Nothing at the address: the command is not acknowledged.
        let chip = Sht4xChip::new(0x45, Arc::clone(&state));
        let mut s = Sht4x::with_bus(chip, "emulated", 0x44, Clock::real());
        let e = rt.block_on(s.read()).unwrap_err();
        assert_eq!(e.kind(), ErrorKind::NotPresent, "{e}");
        assert!(e.to_string().contains("0x44"), "{e}");
    }

    #[test]
    fn sht4x_off_a_pi_is_a_clear_error() {
        if std::path::Path::new("/dev/i2c-1").exists() {
            // An I2C bus is there: nothing to assert without an SHT4x on it. CI runs off a Pi,
            // so there the check must run, not pass unseen.
            let why = "the off-a-Pi error needs a machine without /dev/i2c-1";
            assert!(std::env::var_os("CI").is_none(), "CI is set but {why}");
            eprintln!("SKIPPED: {why}");
            return;
        }
        let rt = ClockMode::Real.runtime().unwrap();
        let _g = rt.enter();
        let e = Sht4x::open(1, 0x44, Clock::real()).unwrap_err();
        assert_eq!(e.kind(), ErrorKind::NotPresent);
        assert!(e.to_string().contains("I2C bus 1"), "{e}");
    }
}
