//! Balances over a serial port: Mettler Toledo MT-SICS and A&D.
//!
//! MT-SICS: `S` (stable), `SI` (immediate), `T` (tare), `Z` (zero), CR LF; replies
//! `S S     100.00 g` (status S stable, D dynamic), `S I` not executable, `S +` overload,
//! `S -` underload, `ES`/`ET`/`EL` errors. A&D: `S`, `Q`, `T`, CR LF; replies
//! `ST,+00123.45  g` (ST stable, US unstable, OL overload, QT count), `EC,Exx` errors.
//! Every reply becomes a reading or a typed [`DeviceError`] (overload, refused, protocol).
//! (The reply parsing here is small and local; it moves onto `firmware_protocol`'s balance
//! parsers once those land.)

use super::witmotion_serial::Link;
use super::{Balance, BalanceReading, DeviceError, DeviceResult, ErrorKind};
use crate::clock::Clock;
use async_trait::async_trait;
use tokio::io::{AsyncReadExt, AsyncWriteExt};

/// Reply timeout, rig seconds.
pub const REPLY_TIMEOUT_S: f64 = 2.0;
/// How long [`Balance::read_stable`] waits for stability, rig seconds.
pub const STABLE_TIMEOUT_S: f64 = 10.0;

/// The balance's protocol.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Protocol {
    /// Mettler Toledo MT-SICS level 0/1.
    MtSics,
    /// A&D (GX/GF/FX series).
    And,
}

/// A parsed reply.
#[derive(Debug, Clone, PartialEq)]
pub enum Reply {
    /// A weight.
    Weight {
        /// Mass, g.
        mass_g: f64,
        /// Stable?
        stable: bool,
    },
    /// Command done (tare, zero).
    Ack,
    /// The balance says overload.
    Overload,
    /// The balance says underload.
    Underload,
    /// The balance refused the command (with its code).
    Refused(String),
}

fn to_grams(value: f64, unit: &str) -> Option<f64> {
    match unit {
        "g" => Some(value),
        "kg" => Some(value * 1000.0),
        "mg" => Some(value / 1000.0),
        _ => None,
    }
}

/// Parse one MT-SICS reply line (without CR LF); `Err` says why it is not MT-SICS.
pub fn parse_mt_sics(line: &str) -> Result<Reply, String> {
    let t: Vec<&str> = line.split_whitespace().collect();
    match t.as_slice() {
        ["ES"] | ["ET"] | ["EL"] => Ok(Reply::Refused(t[0].to_string())),
        [_, "I"] => Ok(Reply::Refused(format!("{} I (not executable now)", t[0]))),
        [_, "+"] => Ok(Reply::Overload),
        [_, "-"] => Ok(Reply::Underload),
        ["Z", "A"] | ["T", "A"] => Ok(Reply::Ack),
        [id, status @ ("S" | "D"), value, unit] if matches!(*id, "S" | "SI" | "T") => {
            let v: f64 = value
                .parse()
                .map_err(|_| format!("value {value:?} is not a number"))?;
            let g = to_grams(v, unit).ok_or_else(|| format!("unit {unit:?} is not a mass unit"))?;
            if *id == "T" {
                return Ok(Reply::Ack);
            }
            Ok(Reply::Weight {
                mass_g: g,
                stable: *status == "S",
            })
        }
        _ => Err(format!("{line:?} is not an MT-SICS reply")),
    }
}

/// Parse one A&D reply line.
pub fn parse_and(line: &str) -> Result<Reply, String> {
    let l = line.trim();
    if l == "\u{6}" || l.is_empty() {
        return Ok(Reply::Ack);
    }
    if let Some(code) = l.strip_prefix("EC,") {
        return Ok(Reply::Refused(code.to_string()));
    }
    let (head, rest) = l
        .split_once(',')
        .ok_or_else(|| format!("{line:?} is not an A&D reply"))?;
    match head {
        "OL" => {
            if rest.trim_start().starts_with('-') {
                Ok(Reply::Underload)
            } else {
                Ok(Reply::Overload)
            }
        }
        "ST" | "US" | "QT" => {
            let rest = rest.trim();
            let split = rest
                .find(|c: char| !(c.is_ascii_digit() || c == '.' || c == '+' || c == '-'))
                .unwrap_or(rest.len());
            let (num, unit) = rest.split_at(split);
            let v: f64 = num
                .parse()
                .map_err(|_| format!("value {num:?} is not a number"))?;
            let unit = unit.trim();
            if head == "QT" {
                return Err(format!(
                    "{line:?}: the balance is in counting mode (PC), set it to grams"
                ));
            }
            let g = to_grams(v, unit).ok_or_else(|| format!("unit {unit:?} is not a mass unit"))?;
            Ok(Reply::Weight {
                mass_g: g,
                stable: head == "ST",
            })
        }
        _ => Err(format!("{line:?} is not an A&D reply")),
    }
}

/// A balance on a serial link.
pub struct SerialBalance {
    name: String,
    protocol: Protocol,
    link: Box<dyn Link>,
    clock: Clock,
    buf: Vec<u8>,
}

impl SerialBalance {
    /// Open the port.
    pub fn open(protocol: Protocol, path: &str, baud: u32, clock: Clock) -> DeviceResult<Self> {
        let name = format!(
            "balance backend {} {path}",
            if protocol == Protocol::MtSics {
                "mt-sics"
            } else {
                "and"
            }
        );
        let port =
            tokio_serial::SerialStream::open(&tokio_serial::new(path, baud)).map_err(|e| {
                DeviceError::new(
                    name.clone(),
                    ErrorKind::NotPresent,
                    format!("cannot open serial port: {e}; check the port path and permissions"),
                )
            })?;
        Ok(Self::with_link(protocol, name, Box::new(port), clock))
    }

    /// A balance over any link (tests: a PTY pair end).
    pub fn with_link(protocol: Protocol, name: String, link: Box<dyn Link>, clock: Clock) -> Self {
        Self {
            name,
            protocol,
            link,
            clock,
            buf: Vec::new(),
        }
    }

    fn err(&self, kind: ErrorKind, detail: impl Into<String>) -> DeviceError {
        DeviceError::new(self.name.clone(), kind, detail)
    }

    async fn command(&mut self, cmd: &str) -> DeviceResult<Reply> {
        self.buf.clear();
        let bytes = format!("{cmd}\r\n");
        let name = self.name.clone();
        self.link.write_all(bytes.as_bytes()).await.map_err(|e| {
            DeviceError::new(name.clone(), ErrorKind::Disconnected, format!("write: {e}"))
        })?;
        let _ = self.link.flush().await;
        let deadline = self.clock.now_s() + REPLY_TIMEOUT_S;
        loop {
            if let Some(pos) = self.buf.iter().position(|&b| b == b'\n' || b == 0x06) {
                let line: Vec<u8> = self.buf.drain(..=pos).collect();
                let text = String::from_utf8_lossy(&line);
                let text = text.trim_end_matches(['\r', '\n']);
                if text.trim().is_empty() && line != [0x06] {
                    continue;
                }
                let parsed = match self.protocol {
                    Protocol::MtSics => parse_mt_sics(text),
                    Protocol::And => parse_and(text),
                };
                return parsed.map_err(|why| {
                    self.err(
                        ErrorKind::Protocol,
                        format!("{why}; is it the right protocol and baud rate?"),
                    )
                });
            }
            let left = deadline - self.clock.now_s();
            let mut chunk = [0u8; 256];
            match self.clock.timeout(left.max(0.0), self.link.read(&mut chunk)).await {
                None => return Err(self.err(ErrorKind::Timeout, format!("no reply to {cmd:?} within {REPLY_TIMEOUT_S} s; check cable, port and baud rate"))),
                Some(Ok(0)) => return Err(self.err(ErrorKind::Disconnected, "link closed")),
                Some(Ok(n)) => {
                    self.buf.extend_from_slice(&chunk[..n]);
                    if self.buf.len() > 4096 {
                        return Err(self.err(ErrorKind::Protocol, "more than 4 KiB without a line end: garbage on the line?"));
                    }
                }
                Some(Err(e)) => return Err(self.err(ErrorKind::Disconnected, format!("read: {e}"))),
            }
        }
    }

    fn reading(&self, reply: Reply, raw_cmd: &str) -> DeviceResult<BalanceReading> {
        match reply {
            Reply::Weight { mass_g, stable } => Ok(BalanceReading {
                t_s: self.clock.now_s(),
                mass_g,
                stable,
                raw: match self.protocol {
                    Protocol::MtSics => {
                        format!("S {} {:>10.2} g", if stable { "S" } else { "D" }, mass_g)
                    }
                    Protocol::And => {
                        format!("{},{:+09.2}  g", if stable { "ST" } else { "US" }, mass_g)
                    }
                },
            }),
            other => Err(self.reply_error(other, raw_cmd)),
        }
    }

    fn reply_error(&self, reply: Reply, cmd: &str) -> DeviceError {
        match reply {
            Reply::Overload => self.err(ErrorKind::Overload, "overload: take mass off the pan"),
            Reply::Underload => self.err(ErrorKind::Underload, "underload: is the pan in place?"),
            Reply::Refused(code) => self.err(
                ErrorKind::Refused,
                format!("command {cmd:?} refused ({code})"),
            ),
            Reply::Ack => self.err(
                ErrorKind::Protocol,
                format!("acknowledgement where a weight was expected for {cmd:?}"),
            ),
            Reply::Weight { .. } => self.err(
                ErrorKind::Protocol,
                format!("weight where an acknowledgement was expected for {cmd:?}"),
            ),
        }
    }
}

#[async_trait]
impl Balance for SerialBalance {
    fn name(&self) -> String {
        self.name.clone()
    }

    async fn tare(&mut self) -> DeviceResult<()> {
        match self.command("T").await? {
            Reply::Ack => Ok(()),
            other => Err(self.reply_error(other, "T")),
        }
    }

    async fn read_stable(&mut self) -> DeviceResult<BalanceReading> {
        let deadline = self.clock.now_s() + STABLE_TIMEOUT_S;
        loop {
            let r = self.command("S").await?;
            let reading = self.reading(r, "S")?;
            if reading.stable {
                return Ok(reading);
            }
            if self.clock.now_s() >= deadline {
                return Err(self.err(
                    ErrorKind::Unstable,
                    format!("no stable reading within {STABLE_TIMEOUT_S} s (draught, vibration?)"),
                ));
            }
            self.clock.sleep_s(0.2).await;
        }
    }

    async fn read(&mut self) -> DeviceResult<BalanceReading> {
        let cmd = if self.protocol == Protocol::MtSics {
            "SI"
        } else {
            "Q"
        };
        let r = self.command(cmd).await?;
        self.reading(r, cmd)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mt_sics_replies() {
        assert_eq!(
            parse_mt_sics("S S     100.00 g"),
            Ok(Reply::Weight {
                mass_g: 100.0,
                stable: true
            })
        );
        assert_eq!(
            parse_mt_sics("S D      0.566 kg"),
            Ok(Reply::Weight {
                mass_g: 566.0,
                stable: false
            })
        );
        assert_eq!(parse_mt_sics("S +"), Ok(Reply::Overload));
        assert_eq!(parse_mt_sics("S -"), Ok(Reply::Underload));
        assert!(matches!(parse_mt_sics("S I"), Ok(Reply::Refused(_))));
        assert!(matches!(parse_mt_sics("EL"), Ok(Reply::Refused(_))));
        assert_eq!(parse_mt_sics("T S      12.00 g"), Ok(Reply::Ack));
        assert!(parse_mt_sics("hello").is_err());
    }

    #[test]
    fn and_replies() {
        assert_eq!(
            parse_and("ST,+00123.45  g"),
            Ok(Reply::Weight {
                mass_g: 123.45,
                stable: true
            })
        );
        assert_eq!(
            parse_and("US,-00001.20  g"),
            Ok(Reply::Weight {
                mass_g: -1.2,
                stable: false
            })
        );
        assert_eq!(parse_and("OL,+9999999  g"), Ok(Reply::Overload));
        assert!(matches!(parse_and("EC,E11"), Ok(Reply::Refused(_))));
        assert!(parse_and("QT,+00000123 PC").is_err());
        assert!(parse_and("garbage").is_err());
    }
}
