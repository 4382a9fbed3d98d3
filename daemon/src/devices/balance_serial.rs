//! Balances over a serial port: Mettler Toledo MT-SICS and A&D.
//!
//! The wire format is `firmware_protocol::balance`'s: commands are [`MtSicsCommand`] /
//! [`AndCommand`] bytes, replies are split by its [`LineSplitter`] and parsed by
//! [`parse_mt_sics`] / [`parse_and`] into a [`BalanceReply`]. This module owns the I/O around
//! them (port, reply timeout, waiting for stability) and turns every reply into a reading or a
//! typed [`DeviceError`]: overload, underload, refused (an error or "not executable" reply), or
//! protocol (a line that is not a reply of the configured dialect, a count instead of a mass).
//!
//! Commands used: MT-SICS `SI` (read now), `S` (stable), `T` (tare); A&D `Q`, `S`, `T`.

use super::serial::{open_port, Link};
use super::{Balance, BalanceReading, Device, DeviceError, DeviceResult, ErrorKind};
use crate::clock::Clock;
use async_trait::async_trait;
pub use firmware_protocol::balance::Dialect;
use firmware_protocol::balance::{
    parse_and, parse_mt_sics, AndCommand, BalanceReply, BalanceStatus, LineSplitter, MtSicsCommand,
    ACK,
};
use std::collections::VecDeque;
use tokio::io::{AsyncReadExt, AsyncWriteExt};

/// Reply timeout, rig seconds.
pub const REPLY_TIMEOUT_S: f64 = 2.0;
/// How long [`Balance::read_stable`] waits for stability, rig seconds.
pub const STABLE_TIMEOUT_S: f64 = 10.0;
/// Longest reply line kept, bytes (longer ones are garbage).
pub const MAX_LINE: usize = 128;

/// What a command asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Ask {
    /// The weight now.
    Read,
    /// The next stable weight.
    ReadStable,
    /// Tare.
    Tare,
}

impl Ask {
    fn bytes(self, dialect: Dialect) -> &'static [u8] {
        match (dialect, self) {
            (Dialect::MtSics, Ask::Read) => MtSicsCommand::WeighImmediately.encode(),
            (Dialect::MtSics, Ask::ReadStable) => MtSicsCommand::WeighStable.encode(),
            (Dialect::MtSics, Ask::Tare) => MtSicsCommand::Tare.encode(),
            (Dialect::And, Ask::Read) => AndCommand::WeighImmediately.encode(),
            (Dialect::And, Ask::ReadStable) => AndCommand::WeighStable.encode(),
            (Dialect::And, Ask::Tare) => AndCommand::Tare.encode(),
        }
    }

    /// The command word, as sent without its CR LF.
    fn word(self, dialect: Dialect) -> &'static str {
        std::str::from_utf8(self.bytes(dialect))
            .unwrap_or("?")
            .trim_end()
    }
}

/// The backend name of a dialect in rig-config and messages.
pub fn backend_name(dialect: Dialect) -> &'static str {
    match dialect {
        Dialect::MtSics => "mt-sics",
        Dialect::And => "and",
    }
}

/// A balance on a serial link.
pub struct SerialBalance {
    name: String,
    dialect: Dialect,
    link: Box<dyn Link>,
    clock: Clock,
    splitter: LineSplitter<MAX_LINE>,
    lines: VecDeque<Vec<u8>>,
}

impl SerialBalance {
    /// Open the port.
    pub fn open(dialect: Dialect, path: &str, baud: u32, clock: Clock) -> DeviceResult<Self> {
        let name = format!("balance backend {} {path}", backend_name(dialect));
        let port = open_port(&name, &tokio_serial::new(path, baud))?;
        Ok(Self::with_link(dialect, name, Box::new(port), clock))
    }

    /// A balance over any link (tests: a PTY pair end).
    pub fn with_link(dialect: Dialect, name: String, link: Box<dyn Link>, clock: Clock) -> Self {
        Self {
            name,
            dialect,
            link,
            clock,
            splitter: LineSplitter::new(),
            lines: VecDeque::new(),
        }
    }

    fn err(&self, kind: ErrorKind, detail: impl Into<String>) -> DeviceError {
        DeviceError::new(self.name.clone(), kind, detail)
    }

    /// Send `ask` and wait for one reply line; the reply and the line as received.
    async fn command(&mut self, ask: Ask) -> DeviceResult<(BalanceReply, String)> {
        // Whatever came in before this command answers an earlier one (or nothing).
        self.lines.clear();
        self.splitter.reset();
        let word = ask.word(self.dialect);
        self.link
            .write_all(ask.bytes(self.dialect))
            .await
            .map_err(|e| self.err(ErrorKind::Disconnected, format!("write: {e}")))?;
        let _ = self.link.flush().await;
        let deadline = self.clock.now_s() + REPLY_TIMEOUT_S;
        loop {
            if let Some(line) = self.lines.pop_front() {
                let parsed = match self.dialect {
                    Dialect::MtSics => parse_mt_sics(&line),
                    Dialect::And => parse_and(&line),
                };
                let text = String::from_utf8_lossy(&line).trim().to_string();
                return match parsed {
                    Ok(reply) => Ok((reply, text)),
                    Err(why) => Err(self.err(
                        ErrorKind::Protocol,
                        format!(
                            "reply {text:?} to {word:?}: {why}; is it the right protocol ({}) and baud rate?",
                            backend_name(self.dialect)
                        ),
                    )),
                };
            }
            // A&D may send its acknowledge byte alone, without CR LF.
            if self.dialect == Dialect::And && self.splitter.pending() == [ACK] {
                self.splitter.reset();
                return Ok((BalanceReply::Acknowledged, "<ACK>".into()));
            }
            let left = deadline - self.clock.now_s();
            let mut chunk = [0u8; 256];
            match self
                .clock
                .timeout(left.max(0.0), self.link.read(&mut chunk))
                .await
            {
                None => {
                    return Err(self.err(
                        ErrorKind::Timeout,
                        format!(
                            "no reply to {word:?} within {REPLY_TIMEOUT_S} s; check cable, port and baud rate"
                        ),
                    ))
                }
                Some(Ok(0)) => return Err(self.err(ErrorKind::Disconnected, "link closed")),
                Some(Ok(n)) => {
                    let lines = &mut self.lines;
                    let before = self.splitter.stats().overlong_lines;
                    self.splitter
                        .push(&chunk[..n], |l| lines.push_back(l.to_vec()));
                    if self.splitter.stats().overlong_lines > before && self.lines.is_empty() {
                        return Err(self.err(
                            ErrorKind::Protocol,
                            format!(
                                "a line longer than {MAX_LINE} bytes in reply to {word:?}: garbage on the line?"
                            ),
                        ));
                    }
                }
                Some(Err(e)) => {
                    return Err(self.err(ErrorKind::Disconnected, format!("read: {e}")))
                }
            }
        }
    }

    /// A weight reply as a reading; anything else as the error it means.
    fn reading(&self, reply: BalanceReply, raw: String, ask: Ask) -> DeviceResult<BalanceReading> {
        match reply {
            BalanceReply::Reading(r) => match r.grams() {
                Some(mass_g) => Ok(BalanceReading {
                    t_rig_s: self.clock.now_s(),
                    mass_g,
                    stable: r.stable,
                    raw,
                }),
                None => Err(self.err(
                    ErrorKind::Protocol,
                    format!(
                        "{raw:?}: the balance reports in {:?}, not a mass; set it to grams",
                        r.unit.symbol()
                    ),
                )),
            },
            other => Err(self.reply_error(other, &raw, ask)),
        }
    }

    fn reply_error(&self, reply: BalanceReply, raw: &str, ask: Ask) -> DeviceError {
        let word = ask.word(self.dialect);
        match reply {
            BalanceReply::Status { status, .. } => match status {
                BalanceStatus::Overload => {
                    self.err(ErrorKind::Overload, "overload: take mass off the pan")
                }
                BalanceStatus::Underload => {
                    self.err(ErrorKind::Underload, "underload: is the pan in place?")
                }
                BalanceStatus::NotExecutable => self.err(
                    ErrorKind::Refused,
                    format!("command {word:?} not executable now ({raw})"),
                ),
                BalanceStatus::Error(kind) => self.err(
                    ErrorKind::Refused,
                    format!("command {word:?} refused ({raw}: {kind:?})"),
                ),
            },
            BalanceReply::Reading(_) => self.err(
                ErrorKind::Protocol,
                format!("weight {raw:?} where an acknowledgement was expected for {word:?}"),
            ),
            _ => self.err(
                ErrorKind::Protocol,
                format!("{raw:?} where a weight was expected for {word:?}"),
            ),
        }
    }
}

impl Device for SerialBalance {
    fn name(&self) -> String {
        self.name.clone()
    }
}

#[async_trait]
impl Balance for SerialBalance {
    async fn tare(&mut self) -> DeviceResult<()> {
        let (reply, raw) = self.command(Ask::Tare).await?;
        match reply {
            BalanceReply::Tared(_) | BalanceReply::Zeroed | BalanceReply::Acknowledged => Ok(()),
            other => Err(self.reply_error(other, &raw, Ask::Tare)),
        }
    }

    async fn read_stable(&mut self) -> DeviceResult<BalanceReading> {
        let deadline = self.clock.now_s() + STABLE_TIMEOUT_S;
        loop {
            let (reply, raw) = self.command(Ask::ReadStable).await?;
            let reading = self.reading(reply, raw, Ask::ReadStable)?;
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
        let (reply, raw) = self.command(Ask::Read).await?;
        self.reading(reply, raw, Ask::Read)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::clock::ClockMode;

    /// One command against canned reply bytes on an in-memory link.
    fn ask(dialect: Dialect, reply: &[u8], what: Ask) -> (DeviceResult<BalanceReading>, Vec<u8>) {
        let rt = ClockMode::Faster(50.0).runtime().unwrap();
        rt.block_on(async {
            let clock = Clock::start(ClockMode::Faster(50.0));
            let (ours, mut theirs) = tokio::io::duplex(1024);
            theirs.write_all(reply).await.unwrap();
            let mut b =
                SerialBalance::with_link(dialect, "balance test".into(), Box::new(ours), clock);
            let r = match what {
                Ask::Tare => b.tare().await.map(|()| BalanceReading {
                    t_rig_s: 0.0,
                    mass_g: 0.0,
                    stable: true,
                    raw: "tared".into(),
                }),
                Ask::Read => b.read().await,
                Ask::ReadStable => b.read_stable().await,
            };
            drop(b);
            let mut sent = Vec::new();
            let _ = theirs.read_to_end(&mut sent).await;
            (r, sent)
        })
    }

    #[test]
    fn mt_sics_replies_become_readings_and_typed_errors() {
        let (r, sent) = ask(Dialect::MtSics, b"S D      0.566 kg\r\n", Ask::Read);
        let r = r.unwrap();
        assert_eq!(sent, b"SI\r\n");
        assert!((r.mass_g - 566.0).abs() < 1e-9 && !r.stable, "{r:?}");
        assert_eq!(r.raw, "S D      0.566 kg");
        let (e, _) = ask(Dialect::MtSics, b"S +\r\n", Ask::Read);
        assert_eq!(e.unwrap_err().kind(), ErrorKind::Overload);
        let (e, _) = ask(Dialect::MtSics, b"S -\r\n", Ask::Read);
        assert_eq!(e.unwrap_err().kind(), ErrorKind::Underload);
        let (e, _) = ask(Dialect::MtSics, b"S I\r\n", Ask::Read);
        assert_eq!(e.unwrap_err().kind(), ErrorKind::Refused);
        let (e, _) = ask(Dialect::MtSics, b"EL\r\n", Ask::Tare);
        assert_eq!(e.unwrap_err().kind(), ErrorKind::Refused);
        let (ok, sent) = ask(Dialect::MtSics, b"T S      12.00 g\r\n", Ask::Tare);
        assert!(ok.is_ok() && sent == b"T\r\n");
        let (e, _) = ask(Dialect::MtSics, b"hello\r\n", Ask::Read);
        let e = e.unwrap_err();
        assert_eq!(e.kind(), ErrorKind::Protocol);
        assert!(e.to_string().contains("hello"), "{e}");
    }

    #[test]
    fn and_replies_become_readings_and_typed_errors() {
        let (r, sent) = ask(Dialect::And, b"ST,+00123.45  g\r\n", Ask::ReadStable);
        let r = r.unwrap();
        assert_eq!(sent, b"S\r\n");
        assert!((r.mass_g - 123.45).abs() < 1e-9 && r.stable, "{r:?}");
        let (e, _) = ask(Dialect::And, b"OL,+9999999E+19\r\n", Ask::Read);
        assert_eq!(e.unwrap_err().kind(), ErrorKind::Overload);
        let (e, _) = ask(Dialect::And, b"EC,E11\r\n", Ask::Tare);
        assert_eq!(e.unwrap_err().kind(), ErrorKind::Refused);
        // Counting mode is not a mass.
        let (e, _) = ask(Dialect::And, b"QT,+00000123 PC\r\n", Ask::Read);
        let e = e.unwrap_err();
        assert_eq!(e.kind(), ErrorKind::Protocol);
        assert!(e.to_string().contains("grams"), "{e}");
        // The acknowledge byte, with or without CR LF.
        let (ok, sent) = ask(Dialect::And, &[ACK], Ask::Tare);
        assert!(ok.is_ok() && sent == b"T\r\n", "{ok:?}");
        let (ok, _) = ask(Dialect::And, b"\x06\r\n", Ask::Tare);
        assert!(ok.is_ok(), "{ok:?}");
        // An MT-SICS reply to an A&D driver: wrong dialect configured.
        let (e, _) = ask(Dialect::And, b"S S     100.00 g\r\n", Ask::Read);
        let e = e.unwrap_err();
        assert_eq!(e.kind(), ErrorKind::Protocol);
        assert!(e.to_string().contains("right protocol (and)"), "{e}");
    }

    #[test]
    fn a_line_that_never_ends_is_garbage() {
        let (e, _) = ask(Dialect::MtSics, &[b'x'; 400], Ask::Read);
        let e = e.unwrap_err();
        assert_eq!(e.kind(), ErrorKind::Protocol, "{e}");
        assert!(e.to_string().contains("longer than"), "{e}");
    }
}
