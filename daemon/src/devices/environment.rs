//! The lab environment sensor: temperature (°C) and relative humidity (%) for the run record.
//!
//! [`EnvironmentSensor`] is the capability; [`VaisalaSerial`] is the driver of a Vaisala HMP/HMT
//! series probe (HMP155, HMT330, HMP60/110 with their USB or RS-485 cable) on a serial port,
//! polled with the `SEND` command. The probe answers one line of `NAME= value unit` fields in
//! the order its `FORM` setting gives, e.g. the factory format
//! `RH= 45.2 %RH T= 23.1 'C` ended by CR LF; a quantity it cannot measure is a run of stars
//! (`RH=***.* %RH`). [`parse_send_reply`] reads such a line in any field order (other fields such
//! as `Td=` are skipped) and refuses one without both quantities, a non-metric unit, stars or a
//! value out of range, with a [`ErrorKind::Protocol`] error naming the field. No reply within
//! [`REPLY_TIMEOUT_S`] is [`ErrorKind::Timeout`]; an echo of the command (`ECHO ON`) is skipped.
//!
//! The emulator in [`crate::emulators::vaisala`] speaks the same lines on a PTY.

use super::witmotion_serial::Link;
use super::{DeviceError, DeviceResult, ErrorKind};
use crate::clock::Clock;
use async_trait::async_trait;
use rig_config::devices::SerialFraming;
use tokio::io::{AsyncReadExt, AsyncWriteExt};

/// Reply timeout, rig seconds.
pub const REPLY_TIMEOUT_S: f64 = 2.0;
/// Longest reply line kept, bytes (a longer one is garbage).
pub const MAX_LINE: usize = 160;
/// The poll command, as sent.
pub const SEND_COMMAND: &[u8] = b"SEND\r";

/// One reading of the lab conditions.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EnvironmentReading {
    /// Air temperature, °C.
    pub temperature_c: f64,
    /// Relative humidity, %.
    pub rh_percent: f64,
}

/// A temperature and humidity sensor.
#[async_trait]
pub trait EnvironmentSensor: Send {
    /// The device's name for messages (backend and port).
    fn name(&self) -> String;
    /// Read the temperature and relative humidity now.
    async fn read(&mut self) -> DeviceResult<EnvironmentReading>;
}

/// Parse one reply line of `SEND` (without its CR LF); the error says what is wrong.
pub fn parse_send_reply(line: &str) -> Result<EnvironmentReading, String> {
    let mut temperature_c = None;
    let mut rh_percent = None;
    let mut rest = line;
    while let Some(eq) = rest.find('=') {
        let name = rest[..eq]
            .trim_end()
            .rsplit(|c: char| c.is_whitespace())
            .next()
            .unwrap_or("");
        let after = rest[eq + 1..].trim_start();
        let value_end = after.find(char::is_whitespace).unwrap_or(after.len());
        let value = &after[..value_end];
        let after_value = after[value_end..].trim_start();
        let unit_end = after_value
            .find(char::is_whitespace)
            .unwrap_or(after_value.len());
        let unit = &after_value[..unit_end];
        rest = &after_value[unit_end..];
        let slot = match name {
            "T" => &mut temperature_c,
            "RH" => &mut rh_percent,
            _ => continue,
        };
        if value.contains('*') {
            return Err(format!(
                "{name}= {value}: the probe reports no value (sensor fault)"
            ));
        }
        let v: f64 = value
            .parse()
            .ok()
            .filter(|v: &f64| v.is_finite())
            .ok_or_else(|| format!("{name}= {value:?}: not a number"))?;
        match (name, unit) {
            ("T", "'C" | "°C" | "C") => {
                if !(-40.0..=80.0).contains(&v) {
                    return Err(format!("T= {v} 'C: outside -40..80 'C"));
                }
            }
            ("T", other) => {
                return Err(format!(
                    "T= {v} {other}: unit must be 'C (set the probe to metric: UNIT M)"
                ))
            }
            ("RH", "%RH" | "%") => {
                if !(0.0..=100.0).contains(&v) {
                    return Err(format!("RH= {v} %RH: outside 0..100 %"));
                }
            }
            (_, other) => return Err(format!("RH= {v} {other}: unit must be %RH")),
        }
        if slot.replace(v).is_some() {
            return Err(format!("{name}= appears twice"));
        }
    }
    match (temperature_c, rh_percent) {
        (Some(temperature_c), Some(rh_percent)) => Ok(EnvironmentReading {
            temperature_c,
            rh_percent,
        }),
        (None, _) => Err("no T= field (set the probe's FORM to output T and RH)".into()),
        (_, None) => Err("no RH= field (set the probe's FORM to output T and RH)".into()),
    }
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
        let port = tokio_serial::SerialStream::open(&builder).map_err(|e| {
            DeviceError::new(
                name.clone(),
                ErrorKind::NotPresent,
                format!("cannot open serial port: {e}; check the port path and permissions"),
            )
        })?;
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
                        if !text.is_empty() && !text.eq_ignore_ascii_case("SEND") {
                            return Ok(text);
                        }
                    }
                    _ if line.len() >= MAX_LINE => {
                        return Err(self.err(
                            ErrorKind::Protocol,
                            format!("reply longer than {MAX_LINE} bytes without CR LF"),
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

#[async_trait]
impl EnvironmentSensor for VaisalaSerial {
    fn name(&self) -> String {
        self.name.clone()
    }

    async fn read(&mut self) -> DeviceResult<EnvironmentReading> {
        // Drop what came before (a late reply to an earlier poll, a RUN-mode line).
        let mut junk = [0u8; 256];
        while let Some(Ok(n)) = self.clock.timeout(0.0, self.link.read(&mut junk)).await {
            if n == 0 {
                break;
            }
        }
        self.link
            .write_all(SEND_COMMAND)
            .await
            .map_err(|e| self.err(ErrorKind::Disconnected, format!("write: {e}")))?;
        let line = self.reply_line().await?;
        parse_send_reply(&line).map_err(|e| self.err(ErrorKind::Protocol, format!("{line:?}: {e}")))
    }
}

// ---- Sensirion SHT4x on Linux I2C ----

/// The SHT4x's "measure T and RH, high repeatability" command.
pub const SHT4X_MEASURE_HIGH: u8 = 0xFD;
/// The SHT4x's soft reset command.
pub const SHT4X_SOFT_RESET: u8 = 0x94;
/// Longest high-repeatability conversion, s (datasheet: 8.3 ms).
pub const SHT4X_CONVERSION_S: f64 = 0.01;
/// How long a not-ready (NACKed) read is retried before [`ErrorKind::Timeout`], s.
pub const SHT4X_READY_TIMEOUT_S: f64 = 0.1;

/// Sensirion's CRC-8 of each 16-bit word (polynomial 0x31, init 0xFF, no reflection).
pub fn sensirion_crc8(bytes: &[u8]) -> u8 {
    let mut crc = 0xFFu8;
    for &b in bytes {
        crc ^= b;
        for _ in 0..8 {
            crc = if crc & 0x80 != 0 {
                (crc << 1) ^ 0x31
            } else {
                crc << 1
            };
        }
    }
    crc
}

/// Decode a 6-byte SHT4x measurement (T word, CRC, RH word, CRC); RH is cropped to 0..100 %
/// as the datasheet says. A CRC mismatch names the word.
pub fn decode_sht4x(frame: &[u8; 6]) -> Result<EnvironmentReading, String> {
    for (word, name) in [(0usize, "temperature"), (3, "humidity")] {
        let got = frame[word + 2];
        let want = sensirion_crc8(&frame[word..word + 2]);
        if got != want {
            return Err(format!(
                "{name} word {:02X}{:02X}: CRC {got:#04x}, expected {want:#04x}",
                frame[word],
                frame[word + 1]
            ));
        }
    }
    let t_ticks = f64::from(u16::from_be_bytes([frame[0], frame[1]]));
    let rh_ticks = f64::from(u16::from_be_bytes([frame[3], frame[4]]));
    Ok(EnvironmentReading {
        temperature_c: -45.0 + 175.0 * t_ticks / 65535.0,
        rh_percent: (-6.0 + 125.0 * rh_ticks / 65535.0).clamp(0.0, 100.0),
    })
}

/// An I2C bus as the SHT4x driver needs it: whole-message writes and reads to one address. An
/// `Err` is a NACK or bus error, with its text.
pub trait I2cBus: Send {
    /// Write `bytes` to the device at `address`.
    fn write(&mut self, address: u16, bytes: &[u8]) -> Result<(), String>;
    /// Read `buf.len()` bytes from the device at `address`.
    fn read(&mut self, address: u16, buf: &mut [u8]) -> Result<(), String>;
}

/// Linux I2C (`/dev/i2c-N`) through rppal as the [`I2cBus`].
pub struct RppalI2cBus {
    i2c: rppal::i2c::I2c,
}

impl RppalI2cBus {
    /// Open bus `bus`; off a Raspberry Pi (or without `dtparam=i2c_arm=on`) an
    /// [`ErrorKind::NotPresent`] error.
    pub fn open(bus: u8) -> DeviceResult<Self> {
        let i2c = rppal::i2c::I2c::with_bus(bus).map_err(|e| {
            DeviceError::new(
                format!("environment backend sht4x i2c-{bus}"),
                ErrorKind::NotPresent,
                format!("cannot open I2C bus {bus}: {e}; is this a Raspberry Pi with dtparam=i2c_arm=on?"),
            )
        })?;
        Ok(Self { i2c })
    }
}

impl I2cBus for RppalI2cBus {
    fn write(&mut self, address: u16, bytes: &[u8]) -> Result<(), String> {
        self.i2c
            .set_slave_address(address)
            .map_err(|e| e.to_string())?;
        match self.i2c.write(bytes) {
            Ok(n) if n == bytes.len() => Ok(()),
            Ok(n) => Err(format!("short write: {n} of {} bytes", bytes.len())),
            Err(e) => Err(e.to_string()),
        }
    }
    fn read(&mut self, address: u16, buf: &mut [u8]) -> Result<(), String> {
        self.i2c
            .set_slave_address(address)
            .map_err(|e| e.to_string())?;
        match self.i2c.read(buf) {
            Ok(n) if n == buf.len() => Ok(()),
            Ok(n) => Err(format!("short read: {n} of {} bytes", buf.len())),
            Err(e) => Err(e.to_string()),
        }
    }
}

/// A Sensirion SHT40/41/45 on an I2C bus (address 0x44, or 0x45 / 0x46 for those variants).
pub struct Sht4x {
    name: String,
    bus: Box<dyn I2cBus>,
    address: u16,
    clock: Clock,
}

impl std::fmt::Debug for Sht4x {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Sht4x")
            .field("name", &self.name)
            .finish_non_exhaustive()
    }
}

impl Sht4x {
    /// An SHT4x at `address` on `bus`; `bus_label` names it in messages (`i2c-1`).
    pub fn with_bus(bus: Box<dyn I2cBus>, bus_label: &str, address: u16, clock: Clock) -> Self {
        Self {
            name: format!("environment backend sht4x {bus_label} {address:#04x}"),
            bus,
            address,
            clock,
        }
    }

    /// Open Linux I2C bus `bus` (rppal) and use the SHT4x at `address`.
    pub fn open(bus: u8, address: u16, clock: Clock) -> DeviceResult<Self> {
        let b = RppalI2cBus::open(bus)?;
        Ok(Self::with_bus(
            Box::new(b),
            &format!("i2c-{bus}"),
            address,
            clock,
        ))
    }

    fn err(&self, kind: ErrorKind, detail: impl Into<String>) -> DeviceError {
        DeviceError::new(self.name.clone(), kind, detail)
    }
}

#[async_trait]
impl EnvironmentSensor for Sht4x {
    fn name(&self) -> String {
        self.name.clone()
    }

    async fn read(&mut self) -> DeviceResult<EnvironmentReading> {
        self.bus
            .write(self.address, &[SHT4X_MEASURE_HIGH])
            .map_err(|e| {
                self.err(
                    ErrorKind::NotPresent,
                    format!("measure command not acknowledged: {e} (wiring, address?)"),
                )
            })?;
        self.clock.sleep_s(SHT4X_CONVERSION_S).await;
        let deadline = self.clock.now_s() + SHT4X_READY_TIMEOUT_S;
        let mut frame = [0u8; 6];
        loop {
            match self.bus.read(self.address, &mut frame) {
                Ok(()) => break,
                Err(e) if self.clock.now_s() >= deadline => {
                    return Err(self.err(
                        ErrorKind::Timeout,
                        format!("no measurement within {SHT4X_READY_TIMEOUT_S} s: {e}"),
                    ))
                }
                Err(_) => self.clock.sleep_s(0.002).await,
            }
        }
        decode_sht4x(&frame).map_err(|e| self.err(ErrorKind::Protocol, e))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::clock::ClockMode;
    use crate::emulators::vaisala::{self, VaisalaState};
    use std::sync::{Arc, Mutex};

    #[test]
    fn factory_format_and_other_orders_parse() {
        let r = parse_send_reply("RH= 45.2 %RH T= 23.1 'C").unwrap();
        assert_eq!((r.temperature_c, r.rh_percent), (23.1, 45.2));
        let r = parse_send_reply("T=-5.25 'C Td= -8.0 'C RH=100.0 %RH").unwrap();
        assert_eq!((r.temperature_c, r.rh_percent), (-5.25, 100.0));
    }

    #[test]
    fn bad_lines_are_refused_naming_the_field() {
        for (line, want) in [
            (
                "RH=***.* %RH T= 23.1 'C",
                "RH= ***.*: the probe reports no value",
            ),
            ("RH= 45.2 %RH T= 73.6 'F", "unit must be 'C"),
            ("RH= 45.2 %RH", "no T= field"),
            ("T= 23.1 'C", "no RH= field"),
            ("RH= 4x.2 %RH T= 23.1 'C", "RH= \"4x.2\": not a number"),
            ("RH= 145.2 %RH T= 23.1 'C", "outside 0..100"),
            ("RH= 45.2 %RH T= 123.1 'C", "outside -40..80"),
            ("RH= 45.2 %RH T= 23.1 'C RH= 40.0 %RH", "RH= appears twice"),
            ("RH= nan %RH T= 23.1 'C", "not a number"),
            ("\u{7f}\u{3}garbage", "no T= field"),
        ] {
            let e = parse_send_reply(line).unwrap_err();
            assert!(e.contains(want), "{line:?}: {e}");
        }
    }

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
            tokio::spawn(vaisala::run(b, Arc::clone(&state)));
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
    fn crc8_matches_the_datasheet_example() {
        // Sensirion's example: CRC(0xBEEF) = 0x92.
        assert_eq!(sensirion_crc8(&[0xBE, 0xEF]), 0x92);
        assert_eq!(sensirion_crc8(&[0x00, 0x00]), 0x81);
    }

    #[test]
    fn sht4x_frames_decode_and_bad_crcs_are_named() {
        let t = 0x6666u16.to_be_bytes();
        let rh = 0x8000u16.to_be_bytes();
        let mut f = [
            t[0],
            t[1],
            sensirion_crc8(&t),
            rh[0],
            rh[1],
            sensirion_crc8(&rh),
        ];
        let r = decode_sht4x(&f).unwrap();
        assert!((r.temperature_c - (-45.0 + 175.0 * 26214.0 / 65535.0)).abs() < 1e-9);
        assert!((r.rh_percent - (-6.0 + 125.0 * 32768.0 / 65535.0)).abs() < 1e-9);
        f[5] ^= 1;
        let e = decode_sht4x(&f).unwrap_err();
        assert!(e.starts_with("humidity word 8000: CRC"), "{e}");
        f[5] ^= 1;
        f[0] ^= 0x10;
        assert!(decode_sht4x(&f)
            .unwrap_err()
            .starts_with("temperature word"));
        // Humidity below 0 % from the formula is cropped, never negative.
        let low = 0x0100u16.to_be_bytes();
        let f = [
            t[0],
            t[1],
            sensirion_crc8(&t),
            low[0],
            low[1],
            sensirion_crc8(&low),
        ];
        assert_eq!(decode_sht4x(&f).unwrap().rh_percent, 0.0);
    }

    #[test]
    fn sht4x_reads_the_emulated_chip_and_reports_its_faults() {
        use crate::emulators::sht4x::{Sht4xChip, Sht4xState};
        let rt = ClockMode::Real.runtime().unwrap();
        let state = Arc::new(Mutex::new(Sht4xState {
            temperature_c: 22.5,
            rh_percent: 47.0,
            ..Default::default()
        }));
        let chip = Sht4xChip::new(0x44, Arc::clone(&state));
        let mut s = Sht4x::with_bus(Box::new(chip), "emulated", 0x44, Clock::real());
        let r = rt.block_on(s.read()).unwrap();
        assert!((r.temperature_c - 22.5).abs() < 0.01, "{r:?}");
        assert!((r.rh_percent - 47.0).abs() < 0.01, "{r:?}");
        assert_eq!(state.lock().unwrap().commands, [SHT4X_MEASURE_HIGH]);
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
        let mut s = Sht4x::with_bus(Box::new(chip), "emulated", 0x44, Clock::real());
        let e = rt.block_on(s.read()).unwrap_err();
        assert_eq!(e.kind(), ErrorKind::NotPresent, "{e}");
        assert!(e.to_string().contains("0x44"), "{e}");
    }

    #[test]
    fn sht4x_off_a_pi_is_a_clear_error() {
        if std::path::Path::new("/dev/i2c-1").exists() {
            return;
        }
        let rt = ClockMode::Real.runtime().unwrap();
        let _g = rt.enter();
        let e = Sht4x::open(1, 0x44, Clock::real()).unwrap_err();
        assert_eq!(e.kind(), ErrorKind::NotPresent);
        assert!(e.to_string().contains("I2C bus 1"), "{e}");
    }
}
