//! A Vaisala HMP/HMT humidity and temperature probe on a byte link, with a programmable state:
//! answers `SEND` with the factory output line (`firmware_protocol::environment::vaisala`) `RH= 45.2 %RH T= 23.1 'C` (CR LF), optionally
//! echoes commands (`ECHO ON`), reports a failed humidity sensor as stars, answers garbage, or
//! stays silent. Other commands get the probe's `Unknown command` line.

use firmware_protocol::environment::vaisala::write_send_reply;
use std::sync::{Arc, Mutex};
use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};

/// The emulated probe's state; change it while the emulator runs.
#[derive(Debug, Clone, PartialEq)]
pub struct VaisalaState {
    /// Air temperature, °C.
    pub temperature_c: f64,
    /// Relative humidity, %.
    pub rh_percent: f64,
    /// Echo each command line before the reply.
    pub echo: bool,
    /// Report the humidity as stars (sensor fault).
    pub rh_fault: bool,
    /// Answer a line that is not the probe's format.
    pub garbage: bool,
    /// Answer nothing.
    pub silent: bool,
    /// Command lines received.
    pub commands: Vec<String>,
}

impl Default for VaisalaState {
    fn default() -> Self {
        Self {
            temperature_c: 23.1,
            rh_percent: 45.2,
            echo: false,
            rh_fault: false,
            garbage: false,
            silent: false,
            commands: Vec::new(),
        }
    }
}

/// The reply to one command line (without its CR).
pub fn reply(state: &mut VaisalaState, command: &str) -> Vec<u8> {
    state.commands.push(command.to_string());
    if state.silent {
        return Vec::new();
    }
    let mut out = String::new();
    if state.echo {
        out.push_str(command);
        out.push_str("\r\n");
    }
    if state.garbage {
        out.push_str("\u{1}#?ERR 0x3F\r\n");
    } else if command.eq_ignore_ascii_case("SEND") {
        // The factory line, as the codec writes it; stars for a failed humidity sensor.
        let rh = (!state.rh_fault).then_some(state.rh_percent);
        let mut line = [0u8; 64];
        match write_send_reply(Some(state.temperature_c), rh, &mut line) {
            Ok(n) => out.push_str(&String::from_utf8_lossy(&line[..n])),
            Err(_) => out.push_str("ERROR\r\n"),
        }
    } else {
        out.push_str("Unknown command\r\n");
    }
    out.into_bytes()
}

/// Run the emulator until the link closes.
pub async fn run<L: AsyncRead + AsyncWrite + Unpin>(link: L, state: Arc<Mutex<VaisalaState>>) {
    let (mut rx, mut tx) = tokio::io::split(link);
    let mut line = Vec::new();
    let mut r = [0u8; 64];
    loop {
        let n = match rx.read(&mut r).await {
            Ok(0) | Err(_) => return,
            Ok(n) => n,
        };
        for &b in &r[..n] {
            if b != b'\r' && b != b'\n' {
                if line.len() < 64 {
                    line.push(b);
                }
                continue;
            }
            if line.is_empty() {
                continue;
            }
            let cmd = String::from_utf8_lossy(&line).trim().to_string();
            line.clear();
            let out = match state.lock() {
                Ok(mut s) => reply(&mut s, &cmd),
                Err(_) => return,
            };
            if !out.is_empty() && tx.write_all(&out).await.is_err() {
                return;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn replies_are_the_factory_format() {
        let mut s = VaisalaState::default();
        assert_eq!(reply(&mut s, "SEND"), b"RH= 45.2 %RH T= 23.1 'C\r\n");
        s.rh_fault = true;
        s.echo = true;
        assert_eq!(
            reply(&mut s, "send"),
            b"send\r\nRH=***.* %RH T= 23.1 'C\r\n"
        );
        assert_eq!(reply(&mut s, "R"), b"R\r\nUnknown command\r\n");
        s.silent = true;
        assert!(reply(&mut s, "SEND").is_empty());
        assert_eq!(s.commands.len(), 4);
    }
}
