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
}
