//! MT-SICS and A&D balance emulators on a byte link, with a programmable state.

use crate::devices::balance_serial::Protocol;
use std::sync::{Arc, Mutex};
use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};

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

fn reply(protocol: Protocol, s: &mut BalanceState, cmd: &str) -> String {
    s.commands.push(cmd.to_string());
    if s.garbage {
        return "\u{1}\u{7f}zz??\r\n".to_string();
    }
    let net = s.gross_g - s.tare_g;
    match protocol {
        Protocol::MtSics => {
            if s.refuse {
                return "EL\r\n".into();
            }
            match cmd {
                "S" | "SI" if s.overload => format!("{cmd} +\r\n"),
                "S" | "SI" => format!("S {} {:>10.2} g\r\n", if s.stable { "S" } else { "D" }, net),
                "T" if s.overload => "T +\r\n".into(),
                "T" => {
                    s.tare_g = s.gross_g;
                    format!("T S {:>10.2} g\r\n", s.tare_g)
                }
                "Z" => {
                    s.tare_g = s.gross_g;
                    "Z A\r\n".into()
                }
                _ => "ES\r\n".into(),
            }
        }
        Protocol::And => {
            if s.refuse {
                return "EC,E11\r\n".into();
            }
            match cmd {
                "S" | "Q" if s.overload => "OL,+9999999  g\r\n".into(),
                "S" | "Q" => format!(
                    "{},{:+09.2}  g\r\n",
                    if s.stable { "ST" } else { "US" },
                    net
                ),
                "T" | "Z" => {
                    s.tare_g = s.gross_g;
                    "\u{6}\r\n".into()
                }
                _ => "EC,E01\r\n".into(),
            }
        }
    }
}

/// Run the emulator until the link closes.
pub async fn run<L: AsyncRead + AsyncWrite + Unpin>(
    link: L,
    protocol: Protocol,
    state: Arc<Mutex<BalanceState>>,
) {
    let (mut rx, mut tx) = tokio::io::split(link);
    let mut buf = Vec::new();
    let mut r = [0u8; 128];
    loop {
        let n = match rx.read(&mut r).await {
            Ok(0) | Err(_) => return,
            Ok(n) => n,
        };
        buf.extend_from_slice(&r[..n]);
        while let Some(p) = buf.iter().position(|&b| b == b'\n') {
            let line: Vec<u8> = buf.drain(..=p).collect();
            let cmd = String::from_utf8_lossy(&line).trim().to_string();
            if cmd.is_empty() {
                continue;
            }
            let out = match state.lock() {
                Ok(mut s) => reply(protocol, &mut s, &cmd),
                Err(_) => return,
            };
            if tx.write_all(out.as_bytes()).await.is_err() {
                return;
            }
        }
    }
}
