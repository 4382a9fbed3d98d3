//! The recorder: writes a run as rig-capture/1 JSON Lines (header, then one object per received
//! chunk or event), flushed and fsynced at the end.
//!
//! Line kinds: `{"t":..,"dev":"imu","hex":".."}` (bytes as received), `{"t":..,"dev":"balance",
//! "text":"S S     12.34 g","mass_g":12.34,"stable":true}`, `{"t":..,"dev":"control",
//! "target_rpm":..,"measured_rpm":..,"amplitude_mm":..,"duty":..}` and `{"t":..,"dev":"event",
//! "event":"gap"|"stale"|..,"detail":".."}`. This is a minimal writer of the format that
//! `rig_daemon::capture` reads; it moves there once that module has a streaming writer.

use serde_json::{json, Value};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// A recorder error names the file.
#[derive(Debug, thiserror::Error)]
#[error("capture {path}: {source}")]
pub struct RecorderError {
    /// The file.
    pub path: PathBuf,
    /// Why.
    pub source: std::io::Error,
}

/// Hex of bytes, lower case.
pub fn to_hex(bytes: &[u8]) -> String {
    const D: &[u8; 16] = b"0123456789abcdef";
    let mut s = String::with_capacity(bytes.len() * 2);
    for b in bytes {
        s.push(char::from(D[usize::from(b >> 4)]));
        s.push(char::from(D[usize::from(b & 15)]));
    }
    s
}

/// Bytes of a hex string; `None` if it is not hex.
pub fn from_hex(text: &str) -> Option<Vec<u8>> {
    let t = text.as_bytes();
    if !t.len().is_multiple_of(2) {
        return None;
    }
    let nib = |c: u8| -> Option<u8> {
        match c {
            b'0'..=b'9' => Some(c - b'0'),
            b'a'..=b'f' => Some(c - b'a' + 10),
            b'A'..=b'F' => Some(c - b'A' + 10),
            _ => None,
        }
    };
    t.chunks(2)
        .map(|p| Some(nib(p[0])? << 4 | nib(p[1])?))
        .collect()
}

/// Streaming writer of one capture file.
#[derive(Debug)]
pub struct Recorder {
    path: PathBuf,
    out: BufWriter<File>,
}

/// Round a time to microseconds so that written and re-read times compare equal.
pub fn round_t(t: f64) -> f64 {
    (t * 1e6).round() / 1e6
}

impl Recorder {
    /// Create the file and write the header object (it gets `"capture":"rig-capture/1"`).
    pub fn create(
        path: &Path,
        mut header: serde_json::Map<String, Value>,
    ) -> Result<Self, RecorderError> {
        let file = File::create(path).map_err(|source| RecorderError {
            path: path.to_path_buf(),
            source,
        })?;
        let mut r = Self {
            path: path.to_path_buf(),
            out: BufWriter::new(file),
        };
        header.insert("capture".into(), json!("rig-capture/1"));
        header.entry("dev").or_insert(json!("imu"));
        r.line(&Value::Object(header))?;
        Ok(r)
    }

    fn line(&mut self, v: &Value) -> Result<(), RecorderError> {
        let path = &self.path;
        serde_json::to_writer(&mut self.out, v).map_err(|e| RecorderError {
            path: path.clone(),
            source: std::io::Error::other(e),
        })?;
        self.out.write_all(b"\n").map_err(|source| RecorderError {
            path: path.clone(),
            source,
        })
    }

    /// One received accelerometer chunk.
    pub fn imu(&mut self, t_s: f64, bytes: &[u8]) -> Result<(), RecorderError> {
        self.line(&json!({"t": round_t(t_s), "dev": "imu", "hex": to_hex(bytes)}))
    }

    /// Any other line: `{"t":..,"dev":dev, ..fields}`.
    pub fn other(&mut self, t_s: f64, dev: &str, fields: Value) -> Result<(), RecorderError> {
        let mut obj = serde_json::Map::new();
        obj.insert("t".into(), json!(round_t(t_s)));
        obj.insert("dev".into(), json!(dev));
        if let Value::Object(m) = fields {
            obj.extend(m);
        }
        self.line(&Value::Object(obj))
    }

    /// Flush and fsync; the file is complete on disk when this returns.
    pub fn finish(mut self) -> Result<(), RecorderError> {
        let path = self.path.clone();
        self.out.flush().map_err(|source| RecorderError {
            path: path.clone(),
            source,
        })?;
        self.out
            .get_ref()
            .sync_all()
            .map_err(|source| RecorderError { path, source })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hex_round_trips() {
        let b = [0x55u8, 0x61, 0x00, 0xff, 0x7a];
        assert_eq!(to_hex(&b), "556100ff7a");
        assert_eq!(from_hex("556100FF7a").unwrap(), b.to_vec());
        assert!(from_hex("5g").is_none());
        assert!(from_hex("556").is_none());
    }
}
