//! MT-SICS and A&D balance emulators on a byte link, with a programmable state.
//!
//! Commands are read with `firmware_protocol::balance`'s [`LineSplitter`] and
//! [`MtSicsCommand::parse`] / [`AndCommand::parse`]; replies are [`BalanceReply`] values written
//! by [`write_mt_sics`] / [`write_and`], so the emulator speaks exactly the format the codecs
//! (and the driver) read.

use firmware_protocol::balance::{
    write_and, write_mt_sics, AndCommand, Answers, BalanceErrorKind, BalanceReply, BalanceStatus,
    Dialect, LineSplitter, MtSicsCommand, ShortText, Unit, Weight,
};
use std::sync::{Arc, Mutex};
use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};

/// The serial number the MT-SICS emulator answers `@` with.
pub const SERIAL: &str = "RIGD-EMU-0001";

/// The emulated balance's state; change it while the emulator runs.
#[derive(Debug, Clone, PartialEq)]
pub struct BalanceState {
    /// Gross mass on the pan, g.
    pub gross_g: f64,
    /// Tare, g.
    pub tare_g: f64,
    /// Is it stable?
    pub stable: bool,
    /// Over range (replies overload).
    pub overload: bool,
    /// Refuse every command (MT-SICS `EL`, A&D `EC,E11`).
    pub refuse: bool,
    /// Answer garbage instead.
    pub garbage: bool,
    /// Commands received.
    pub commands: Vec<String>,
}

impl Default for BalanceState {
    fn default() -> Self {
        Self {
            gross_g: 0.0,
            tare_g: 0.0,
            stable: true,
            overload: false,
            refuse: false,
            garbage: false,
            commands: Vec::new(),
        }
    }
}

fn grams(value_g: f64, stable: bool) -> Weight {
    Weight {
        value: value_g,
        unit: Unit::Gram,
        stable,
        decimals: 2,
    }
}

fn status(answers: Answers, status: BalanceStatus) -> BalanceReply {
    BalanceReply::Status { answers, status }
}

/// The MT-SICS reply to one command line.
fn mt_sics_reply(s: &mut BalanceState, line: &[u8]) -> BalanceReply {
    use MtSicsCommand as C;
    if s.refuse {
        return status(
            Answers::Other,
            BalanceStatus::Error(BalanceErrorKind::Logical),
        );
    }
    let net = s.gross_g - s.tare_g;
    match MtSicsCommand::parse(line) {
        Some(C::WeighStable | C::WeighImmediately | C::WeighRepeat) if s.overload => {
            status(Answers::Weight, BalanceStatus::Overload)
        }
        Some(C::WeighStable | C::WeighImmediately | C::WeighRepeat) => {
            BalanceReply::Reading(grams(net, s.stable))
        }
        Some(C::Tare | C::TareImmediately) if s.overload => {
            status(Answers::Tare, BalanceStatus::Overload)
        }
        Some(C::Tare | C::TareImmediately) => {
            s.tare_g = s.gross_g;
            BalanceReply::Tared(grams(s.tare_g, true))
        }
        Some(C::Zero | C::ZeroImmediately) => {
            s.tare_g = s.gross_g;
            BalanceReply::Zeroed
        }
        Some(C::Reset) => match ShortText::new(SERIAL) {
            Some(serial) => BalanceReply::ResetDone { serial },
            None => status(
                Answers::Other,
                BalanceStatus::Error(BalanceErrorKind::Syntax),
            ),
        },
        None => status(
            Answers::Other,
            BalanceStatus::Error(BalanceErrorKind::Syntax),
        ),
    }
}

/// The A&D reply to one command line (`None`: no reply, e.g. to `C`).
fn and_reply(s: &mut BalanceState, line: &[u8]) -> Option<BalanceReply> {
    use AndCommand as C;
    if s.refuse {
        return Some(status(
            Answers::Other,
            BalanceStatus::Error(BalanceErrorKind::Stability),
        ));
    }
    let net = s.gross_g - s.tare_g;
    Some(match AndCommand::parse(line) {
        Some(
            C::WeighImmediately | C::WeighImmediatelySi | C::WeighStable | C::WeighContinuously,
        ) if s.overload => status(Answers::Weight, BalanceStatus::Overload),
        Some(
            C::WeighImmediately | C::WeighImmediatelySi | C::WeighStable | C::WeighContinuously,
        ) => BalanceReply::Reading(grams(net, s.stable)),
        Some(C::Tare | C::ReZero) => {
            s.tare_g = s.gross_g;
            BalanceReply::Acknowledged
        }
        Some(C::Cancel) => return None,
        None => status(
            Answers::Other,
            BalanceStatus::Error(BalanceErrorKind::Syntax),
        ),
    })
}

/// The bytes answering one command line.
fn reply(dialect: Dialect, s: &mut BalanceState, line: &[u8]) -> Vec<u8> {
    s.commands
        .push(String::from_utf8_lossy(line).trim().to_string());
    if s.garbage {
        return b"\x01\x7fzz??\r\n".to_vec();
    }
    let reply = match dialect {
        Dialect::MtSics => Some(mt_sics_reply(s, line)),
        Dialect::And => and_reply(s, line),
    };
    let Some(reply) = reply else {
        return Vec::new();
    };
    let mut out = [0u8; 64];
    let written = match dialect {
        Dialect::MtSics => write_mt_sics(&reply, &mut out),
        Dialect::And => write_and(&reply, &mut out),
    };
    match written {
        Ok(n) => out[..n].to_vec(),
        // Not expressible (a value out of range): what a confused balance would say.
        Err(_) => match dialect {
            Dialect::MtSics => b"ES\r\n".to_vec(),
            Dialect::And => b"EC,E06\r\n".to_vec(),
        },
    }
}

/// Run the emulator until the link closes.
pub async fn run<L: AsyncRead + AsyncWrite + Unpin>(
    link: L,
    dialect: Dialect,
    state: Arc<Mutex<BalanceState>>,
) {
    let (mut rx, mut tx) = tokio::io::split(link);
    let mut splitter = LineSplitter::<64>::new();
    let mut r = [0u8; 128];
    loop {
        let n = match rx.read(&mut r).await {
            Ok(0) | Err(_) => return,
            Ok(n) => n,
        };
        let mut lines = Vec::new();
        splitter.push(&r[..n], |l| lines.push(l.to_vec()));
        for line in lines {
            let out = match state.lock() {
                Ok(mut s) => reply(dialect, &mut s, &line),
                Err(_) => return,
            };
            if tx.write_all(&out).await.is_err() {
                return;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use firmware_protocol::balance::parse_line;

    fn answer(dialect: Dialect, s: &mut BalanceState, cmd: &str) -> String {
        String::from_utf8(reply(dialect, s, cmd.as_bytes())).unwrap()
    }

    #[test]
    fn replies_read_back_through_the_codecs() {
        let mut s = BalanceState {
            gross_g: 212.5,
            ..Default::default()
        };
        assert_eq!(
            answer(Dialect::MtSics, &mut s, "SI"),
            "S S     212.50 g\r\n"
        );
        assert_eq!(answer(Dialect::MtSics, &mut s, "T"), "T S     212.50 g\r\n");
        s.gross_g = 779.31;
        s.stable = false;
        assert_eq!(answer(Dialect::And, &mut s, "Q"), "US,+00566.81  g\r\n");
        assert_eq!(answer(Dialect::And, &mut s, "T"), "\u{6}\r\n");
        assert_eq!(answer(Dialect::And, &mut s, "C"), "");
        assert_eq!(answer(Dialect::MtSics, &mut s, "XYZ"), "ES\r\n");
        assert_eq!(answer(Dialect::And, &mut s, "XYZ"), "EC,E01\r\n");
        assert_eq!(
            answer(Dialect::MtSics, &mut s, "@"),
            format!("I4 A \"{SERIAL}\"\r\n")
        );
        s.overload = true;
        for (d, cmd) in [(Dialect::MtSics, "S"), (Dialect::And, "S")] {
            let text = answer(d, &mut s, cmd);
            let parsed = parse_line(text.as_bytes()).unwrap();
            assert!(
                matches!(
                    parsed,
                    BalanceReply::Status {
                        status: BalanceStatus::Overload,
                        ..
                    }
                ),
                "{text:?}"
            );
        }
        assert_eq!(s.commands.len(), 10);
    }
}
