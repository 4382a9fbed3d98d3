//! The `rig-capture/1` JSON Lines format: reader and streaming writer.
//!
//! Line 1 is a header object, e.g.
//! `{"capture":"rig-capture/1","dev":"imu","sensor":"WT9011DCL-BT50","link":"ble","rate_hz":200}`
//! (`capture` is required; `dev` names the accelerometer's lines and defaults to `"imu"`;
//! `rate_hz` and `bandwidth_hz`, when present, must be positive numbers; every other key is kept
//! as is). Each further line is one object: a chunk of the accelerometer stream as received,
//! `{"t":<s since capture start, host clock>,"dev":"imu","hex":"<bytes>"}`, or a line of another
//! device (e.g. `{"t":1.5,"dev":"balance","text":"S S     100.00 g"}`), which is kept unchanged.
//! A line without `dev` belongs to the accelerometer. Blank lines are skipped.
//!
//! Errors: a header that is not a rig-capture/1 object; a data line that is not a JSON object
//! (garbled, or cut short anywhere but at the very end); an accelerometer line without a usable
//! `t` (a finite number ≥ 0) or `hex` (an even number of hex digits); a second header.
//! Warnings: the last line cut short (it does not end in a newline and is not complete JSON: a
//! capture cut by a crash) is dropped and the rest is read; host times that go backwards.

use super::{Capture, CaptureError, CaptureWarning, Format, Location};
use rig_analysis::accel::ByteStreamRecorder;
use serde_json::{Map, Value};
use std::io::{self, BufRead, Write};

/// The format tag of version 1, the value of the header's `capture` key.
pub const FORMAT_V1: &str = "rig-capture/1";

/// The device name of the accelerometer's lines unless the header says otherwise.
pub const DEFAULT_IMU_DEV: &str = "imu";

/// The header line of a rig-capture/1 file.
#[derive(Debug, Clone, PartialEq)]
pub struct CaptureHeader {
    /// The format tag, [`FORMAT_V1`].
    pub capture: String,
    /// The `dev` value of the accelerometer's chunk lines.
    pub dev: String,
    /// Sensor model, e.g. `WT9011DCL-BT50`.
    pub sensor: Option<String>,
    /// How the sensor was linked, e.g. `ble` or `serial`.
    pub link: Option<String>,
    /// The rate the sensor was set to, Hz.
    pub rate_hz: Option<f64>,
    /// The sensor's low-pass bandwidth setting, Hz.
    pub bandwidth_hz: Option<f64>,
    /// Every other key, kept as written (axis orientation, device address, truth, ...).
    pub extra: Map<String, Value>,
}

impl CaptureHeader {
    /// A version-1 header for accelerometer lines named `dev`.
    pub fn new(dev: impl Into<String>) -> Self {
        Self {
            capture: FORMAT_V1.to_owned(),
            dev: dev.into(),
            sensor: None,
            link: None,
            rate_hz: None,
            bandwidth_hz: None,
            extra: Map::new(),
        }
    }

    /// The header as a JSON object (known keys first, then the others).
    pub fn to_json(&self) -> Map<String, Value> {
        let mut m = Map::new();
        m.insert("capture".into(), Value::from(self.capture.clone()));
        m.insert("dev".into(), Value::from(self.dev.clone()));
        if let Some(s) = &self.sensor {
            m.insert("sensor".into(), Value::from(s.clone()));
        }
        if let Some(s) = &self.link {
            m.insert("link".into(), Value::from(s.clone()));
        }
        if let Some(r) = self.rate_hz {
            m.insert("rate_hz".into(), json_number(r));
        }
        if let Some(b) = self.bandwidth_hz {
            m.insert("bandwidth_hz".into(), json_number(b));
        }
        for (k, v) in &self.extra {
            m.entry(k.clone()).or_insert_with(|| v.clone());
        }
        m
    }

    /// Read a header from a JSON object; the error says what is wrong with it.
    pub fn from_json(mut m: Map<String, Value>) -> Result<Self, String> {
        let capture = match m.remove("capture") {
            Some(Value::String(s)) => s,
            Some(other) => {
                return Err(format!(
                    "not a rig-capture header: \"capture\" is {other}, not a string"
                ))
            }
            None => return Err("not a rig-capture header: no \"capture\" key".into()),
        };
        if capture != FORMAT_V1 {
            return Err(if capture.starts_with("rig-capture/") {
                format!("unsupported capture version \"{capture}\" (this rigd reads {FORMAT_V1})")
            } else {
                format!("not a rig-capture header: \"capture\" is \"{capture}\"")
            });
        }
        let text = |m: &mut Map<String, Value>, key: &str| match m.remove(key) {
            None | Some(Value::Null) => Ok(None),
            Some(Value::String(s)) => Ok(Some(s)),
            Some(other) => Err(format!("header \"{key}\" must be a string, not {other}")),
        };
        let positive = |m: &mut Map<String, Value>, key: &str| match m.remove(key) {
            None | Some(Value::Null) => Ok(None),
            Some(v) => match v.as_f64() {
                Some(x) if x.is_finite() && x > 0.0 => Ok(Some(x)),
                _ => Err(format!(
                    "header \"{key}\" must be a positive number of Hz, not {v}"
                )),
            },
        };
        let dev = text(&mut m, "dev")?.unwrap_or_else(|| DEFAULT_IMU_DEV.to_owned());
        let sensor = text(&mut m, "sensor")?;
        let link = text(&mut m, "link")?;
        let rate_hz = positive(&mut m, "rate_hz")?;
        let bandwidth_hz = positive(&mut m, "bandwidth_hz")?;
        Ok(Self {
            capture,
            dev,
            sensor,
            link,
            rate_hz,
            bandwidth_hz,
            extra: m,
        })
    }
}

fn json_number(x: f64) -> Value {
    serde_json::Number::from_f64(x)
        .map(Value::Number)
        .unwrap_or(Value::Null)
}

/// A line of another device (balance, motor controller, ...), kept as it was.
#[derive(Debug, Clone, PartialEq)]
pub struct OtherDeviceLine {
    /// 1-based line number in the file.
    pub line: usize,
    /// The line's `dev`.
    pub dev: String,
    /// Its `t`, if it has a numeric one.
    pub t_host_s: Option<f64>,
    /// The whole object.
    pub fields: Map<String, Value>,
}

/// One data line of a rig-capture/1 file.
#[derive(Debug, Clone, PartialEq)]
pub enum CaptureLine {
    /// A chunk of the accelerometer stream as received.
    Chunk {
        /// 1-based line number.
        line: usize,
        /// Host arrival time, s since capture start.
        t_host_s: f64,
        /// The bytes received.
        bytes: Vec<u8>,
    },
    /// A line of another device.
    Other(OtherDeviceLine),
}

/// Streaming reader of rig-capture/1: the header on construction, then one line at a time.
#[derive(Debug)]
pub struct RigCaptureReader<R> {
    input: R,
    label: String,
    header: CaptureHeader,
    line_no: usize,
    buf: Vec<u8>,
    last_t: Option<f64>,
    backwards: usize,
    first_backwards_line: usize,
    warnings: Vec<CaptureWarning>,
    done: bool,
}

impl<R: BufRead> RigCaptureReader<R> {
    /// Read the header from `input`; `label` names the file in messages.
    pub fn new(label: &str, mut input: R) -> Result<Self, CaptureError> {
        let mut buf = Vec::new();
        let mut line_no = 0;
        // The header is the first non-blank line.
        loop {
            buf.clear();
            let n = input
                .read_until(b'\n', &mut buf)
                .map_err(|source| CaptureError::Io {
                    path: label.to_owned(),
                    source,
                })?;
            if n == 0 {
                return Err(CaptureError::Empty {
                    path: label.to_owned(),
                });
            }
            line_no += 1;
            let body = if line_no == 1 {
                super::strip_utf8_bom(&buf)
            } else {
                &buf[..]
            };
            if !body.iter().all(|b| b.is_ascii_whitespace()) {
                break;
            }
        }
        let body = if line_no == 1 {
            super::strip_utf8_bom(&buf)
        } else {
            &buf[..]
        };
        let text = std::str::from_utf8(body).map_err(|e| {
            CaptureError::malformed(
                Location::at(label, line_no, e.valid_up_to() + 1),
                "header is not UTF-8 text",
            )
        })?;
        let object = parse_object(text).map_err(|(column, problem)| {
            CaptureError::malformed(
                Location::at(label, line_no, column),
                format!("header is not a JSON object: {problem}"),
            )
        })?;
        let header = CaptureHeader::from_json(object)
            .map_err(|problem| CaptureError::malformed(Location::line(label, line_no), problem))?;
        Ok(Self {
            input,
            label: label.to_owned(),
            header,
            line_no,
            buf,
            last_t: None,
            backwards: 0,
            first_backwards_line: 0,
            warnings: Vec::new(),
            done: false,
        })
    }

    /// The header.
    pub fn header(&self) -> &CaptureHeader {
        &self.header
    }

    /// Lines read so far, header included.
    pub fn lines_read(&self) -> usize {
        self.line_no
    }

    /// The next data line, `Ok(None)` at the end. Warnings collect in [`Self::take_warnings`].
    pub fn next_line(&mut self) -> Result<Option<CaptureLine>, CaptureError> {
        loop {
            if self.done {
                self.finish_warnings();
                return Ok(None);
            }
            self.buf.clear();
            let n = self
                .input
                .read_until(b'\n', &mut self.buf)
                .map_err(|source| CaptureError::Io {
                    path: self.label.clone(),
                    source,
                })?;
            if n == 0 {
                self.done = true;
                continue;
            }
            self.line_no += 1;
            let complete = self.buf.last() == Some(&b'\n');
            if self.buf.iter().all(|b| b.is_ascii_whitespace()) {
                continue;
            }
            match self.parse_line(complete)? {
                Some(line) => return Ok(Some(line)),
                None => continue,
            }
        }
    }

    /// Warnings so far (taking them).
    pub fn take_warnings(&mut self) -> Vec<CaptureWarning> {
        std::mem::take(&mut self.warnings)
    }

    fn finish_warnings(&mut self) {
        if self.backwards > 0 {
            self.warnings.push(CaptureWarning {
                at: Location::line(&self.label, self.first_backwards_line),
                message: format!(
                    "host time \"t\" goes backwards ({} time(s), first here); arrival times \
                     may be unreliable",
                    self.backwards
                ),
            });
            self.backwards = 0;
        }
    }

    fn here(&self) -> Location {
        Location::line(&self.label, self.line_no)
    }

    fn parse_line(&mut self, complete: bool) -> Result<Option<CaptureLine>, CaptureError> {
        let line_no = self.line_no;
        let text = match std::str::from_utf8(&self.buf) {
            Ok(t) => t,
            Err(e) => {
                return Err(CaptureError::malformed(
                    Location::at(&self.label, line_no, e.valid_up_to() + 1),
                    "not UTF-8 text",
                ))
            }
        };
        let object = match parse_object(text) {
            Ok(o) => o,
            Err((column, problem)) => {
                if !complete && is_eof_problem(text) {
                    self.warnings.push(CaptureWarning {
                        at: self.here(),
                        message: "last line is cut short (capture interrupted?); it was \
                                  dropped and the rest analysed"
                            .into(),
                    });
                    self.done = true;
                    return Ok(None);
                }
                return Err(CaptureError::malformed(
                    Location::at(&self.label, line_no, column),
                    format!("not a JSON object: {problem}"),
                ));
            }
        };
        if object.contains_key("capture") {
            return Err(CaptureError::malformed(
                self.here(),
                "a second capture header (two captures joined into one file?)",
            ));
        }
        let dev = match object.get("dev") {
            None => self.header.dev.clone(),
            Some(Value::String(s)) => s.clone(),
            Some(other) => {
                return Err(CaptureError::malformed(
                    self.here(),
                    format!("\"dev\" must be a string, not {other}"),
                ))
            }
        };
        let t = object.get("t").and_then(Value::as_f64);
        if dev != self.header.dev {
            return Ok(Some(CaptureLine::Other(OtherDeviceLine {
                line: line_no,
                dev,
                t_host_s: t.filter(|t| t.is_finite()),
                fields: object,
            })));
        }
        let t_host_s = match (object.get("t"), t) {
            (None, _) => {
                return Err(CaptureError::malformed(
                    self.here(),
                    "accelerometer line has no \"t\" (host time, s)",
                ))
            }
            (Some(_), Some(t)) if t.is_finite() && t >= 0.0 => t,
            (Some(v), _) => {
                return Err(CaptureError::malformed(
                    self.here(),
                    format!("\"t\" must be a number of seconds >= 0, not {v}"),
                ))
            }
        };
        let hex = match object.get("hex") {
            Some(Value::String(s)) => s,
            Some(other) => {
                return Err(CaptureError::malformed(
                    self.here(),
                    format!("\"hex\" must be a string of hex digits, not {other}"),
                ))
            }
            None => {
                return Err(CaptureError::malformed(
                    self.here(),
                    "accelerometer line has no \"hex\" (the bytes received)",
                ))
            }
        };
        let bytes = decode_hex(hex).map_err(|(offset, problem)| {
            let column = hex_value_column(text).map(|c| c + offset);
            let at = match column {
                Some(c) => Location::at(&self.label, line_no, c),
                None => self.here(),
            };
            CaptureError::malformed(at, format!("bad \"hex\": {problem}"))
        })?;
        if let Some(last) = self.last_t {
            if t_host_s < last {
                if self.backwards == 0 {
                    self.first_backwards_line = line_no;
                }
                self.backwards += 1;
            }
        }
        self.last_t = Some(t_host_s);
        Ok(Some(CaptureLine::Chunk {
            line: line_no,
            t_host_s,
            bytes,
        }))
    }
}

/// Parse one line as a JSON object; on failure the 1-based column and the reason.
fn parse_object(text: &str) -> Result<Map<String, Value>, (usize, String)> {
    match serde_json::from_str::<Value>(text) {
        Ok(Value::Object(m)) => Ok(m),
        Ok(other) => Err((
            1 + text.len() - text.trim_start().len(),
            format!("expected an object, found {}", json_kind(&other)),
        )),
        Err(e) => Err((e.column().max(1), strip_position(&e))),
    }
}

fn is_eof_problem(text: &str) -> bool {
    matches!(
        serde_json::from_str::<Value>(text),
        Err(e) if e.classify() == serde_json::error::Category::Eof
    )
}

/// serde_json's message without its " at line L column C" suffix (we give our own).
fn strip_position(e: &serde_json::Error) -> String {
    let msg = e.to_string();
    let suffix = format!(" at line {} column {}", e.line(), e.column());
    msg.strip_suffix(&suffix).unwrap_or(&msg).to_owned()
}

fn json_kind(v: &Value) -> &'static str {
    match v {
        Value::Null => "null",
        Value::Bool(_) => "a boolean",
        Value::Number(_) => "a number",
        Value::String(_) => "a string",
        Value::Array(_) => "an array",
        Value::Object(_) => "an object",
    }
}

/// 1-based column of the first character inside the `"hex"` value's quotes.
fn hex_value_column(line: &str) -> Option<usize> {
    let key = line.find("\"hex\"")?;
    let after_key = key + 5;
    let colon = after_key + line[after_key..].find(':')?;
    let quote = colon + line[colon..].find('"')?;
    Some(line[..=quote].chars().count() + 1)
}

/// Decode hex digits (either case); on failure the 0-based character offset and the reason.
pub fn decode_hex(hex: &str) -> Result<Vec<u8>, (usize, String)> {
    fn nibble(c: u8) -> Option<u8> {
        match c {
            b'0'..=b'9' => Some(c - b'0'),
            b'a'..=b'f' => Some(c - b'a' + 10),
            b'A'..=b'F' => Some(c - b'A' + 10),
            _ => None,
        }
    }
    if let Some((i, c)) = hex.char_indices().find(|(_, c)| !c.is_ascii_hexdigit()) {
        let offset = hex[..i].chars().count();
        return Err((
            offset,
            format!("{c:?} at character {} is not a hex digit", offset + 1),
        ));
    }
    let b = hex.as_bytes();
    if b.len() % 2 == 1 {
        return Err((
            b.len().saturating_sub(1),
            format!(
                "odd number of hex digits ({}): a byte is cut in half",
                b.len()
            ),
        ));
    }
    Ok(b.chunks_exact(2)
        .map(|p| match (nibble(p[0]), nibble(p[1])) {
            (Some(h), Some(l)) => (h << 4) | l,
            // Unreachable: every character was checked above.
            _ => 0,
        })
        .collect())
}

/// Encode bytes as lowercase hex.
pub fn encode_hex(bytes: &[u8]) -> String {
    const DIGITS: &[u8; 16] = b"0123456789abcdef";
    let mut s = String::with_capacity(bytes.len() * 2);
    for &b in bytes {
        s.push(char::from(DIGITS[usize::from(b >> 4)]));
        s.push(char::from(DIGITS[usize::from(b & 0x0f)]));
    }
    s
}

/// Read a whole rig-capture/1 file held in memory.
pub(crate) fn read(
    label: &str,
    bytes: &[u8],
    rate_override_hz: Option<f64>,
) -> Result<Capture, CaptureError> {
    let mut reader = RigCaptureReader::new(label, bytes)?;
    let header = reader.header().clone();
    let mut warnings = Vec::new();
    let nominal = match (rate_override_hz, header.rate_hz) {
        (Some(forced), Some(h)) if forced != h => {
            warnings.push(CaptureWarning {
                at: Location::line(label, 1),
                message: format!("--rate {forced} Hz overrides the header's rate_hz {h}"),
            });
            Some(forced)
        }
        (forced, h) => forced.or(h),
    };
    let mut recorder = ByteStreamRecorder::new(nominal);
    let mut other_lines = Vec::new();
    let mut chunk_lines = 0usize;
    let mut chunk_bytes = 0usize;
    let mut data_lines = 0usize;
    while let Some(line) = reader.next_line()? {
        data_lines += 1;
        match line {
            CaptureLine::Chunk {
                t_host_s, bytes, ..
            } => {
                chunk_lines += 1;
                chunk_bytes += bytes.len();
                recorder.push_chunk(Some(t_host_s), &bytes);
            }
            CaptureLine::Other(o) => other_lines.push(o),
        }
    }
    warnings.extend(reader.take_warnings());
    if data_lines == 0 && warnings.iter().all(|w| !w.message.contains("cut short")) {
        return Err(CaptureError::HeaderOnly {
            path: label.to_owned(),
        });
    }
    let mut record = recorder.finish();
    record.bandwidth_hz = header.bandwidth_hz;
    if record.is_empty() {
        let detail = if chunk_lines == 0 {
            format!(
                "no \"{}\" chunk lines; {} line(s) of other devices",
                header.dev,
                other_lines.len()
            )
        } else {
            format!(
                "{chunk_lines} \"{}\" chunk line(s) with {chunk_bytes} bytes hold no 55 61 or \
                 55 5x frame ({} bytes discarded)",
                header.dev, record.decode.discarded_bytes
            )
        };
        return Err(CaptureError::NoAccelFrames {
            path: label.to_owned(),
            detail,
        });
    }
    Ok(Capture {
        format: Format::RigCapture,
        detected: true,
        record,
        header: Some(header),
        other_lines,
        units_read: chunk_lines,
        warnings,
    })
}

/// Output that can be forced to stable storage.
pub trait Fsync {
    /// Flush any buffer and fsync the underlying file.
    fn fsync(&mut self) -> io::Result<()>;
}

impl Fsync for std::fs::File {
    fn fsync(&mut self) -> io::Result<()> {
        self.sync_data()
    }
}

impl Fsync for io::BufWriter<std::fs::File> {
    fn fsync(&mut self) -> io::Result<()> {
        self.flush()?;
        self.get_ref().sync_data()
    }
}

impl<T: Fsync + ?Sized> Fsync for &mut T {
    fn fsync(&mut self) -> io::Result<()> {
        (**self).fsync()
    }
}

/// Streaming writer of rig-capture/1: the header on construction, then one line per call.
///
/// Lines are written whole with one `write_all` each; wrap a file in a [`io::BufWriter`] and call
/// [`CaptureWriter::flush_and_sync`] at checkpoints (e.g. once a second while recording) so a
/// crash loses at most the last, possibly cut, line, which the reader then drops with a warning.
#[derive(Debug)]
pub struct CaptureWriter<W: Write> {
    out: W,
    imu_dev: String,
    line: String,
    lines_written: u64,
}

impl<W: Write> CaptureWriter<W> {
    /// Write `header` as line 1.
    pub fn new(mut out: W, header: &CaptureHeader) -> io::Result<Self> {
        let mut line =
            serde_json::to_string(&Value::Object(header.to_json())).map_err(io::Error::other)?;
        line.push('\n');
        out.write_all(line.as_bytes())?;
        Ok(Self {
            out,
            imu_dev: serde_json::to_string(&header.dev).map_err(io::Error::other)?,
            line: String::new(),
            lines_written: 1,
        })
    }

    /// Write one accelerometer chunk received at `t_host_s` (s since capture start).
    pub fn write_chunk(&mut self, t_host_s: f64, bytes: &[u8]) -> io::Result<()> {
        check_time(t_host_s)?;
        self.line.clear();
        self.line
            .push_str(&format!("{{\"t\":{t_host_s:.6},\"dev\":"));
        self.line.push_str(&self.imu_dev);
        self.line.push_str(",\"hex\":\"");
        self.line.push_str(&encode_hex(bytes));
        self.line.push_str("\"}\n");
        self.out.write_all(self.line.as_bytes())?;
        self.lines_written += 1;
        Ok(())
    }

    /// Write a text line of another device, e.g. a balance reply.
    pub fn write_text(&mut self, t_host_s: f64, dev: &str, text: &str) -> io::Result<()> {
        let mut fields = Map::new();
        fields.insert("text".into(), Value::from(text));
        self.write_device_line(t_host_s, dev, fields)
    }

    /// Write a line of another device with arbitrary fields (`t` and `dev` are set here).
    pub fn write_device_line(
        &mut self,
        t_host_s: f64,
        dev: &str,
        fields: Map<String, Value>,
    ) -> io::Result<()> {
        check_time(t_host_s)?;
        if dev == serde_json::from_str::<String>(&self.imu_dev).unwrap_or_default() {
            return Err(io::Error::new(
                io::ErrorKind::InvalidInput,
                format!("device \"{dev}\" is the accelerometer's: use write_chunk"),
            ));
        }
        let mut m = Map::new();
        m.insert("t".into(), json_number(t_host_s));
        m.insert("dev".into(), Value::from(dev));
        for (k, v) in fields {
            if k != "t" && k != "dev" && k != "capture" {
                m.insert(k, v);
            }
        }
        let mut line = serde_json::to_string(&Value::Object(m)).map_err(io::Error::other)?;
        line.push('\n');
        self.out.write_all(line.as_bytes())?;
        self.lines_written += 1;
        Ok(())
    }

    /// Lines written, header included.
    pub fn lines_written(&self) -> u64 {
        self.lines_written
    }

    /// Flush buffered lines to the underlying writer.
    pub fn flush(&mut self) -> io::Result<()> {
        self.out.flush()
    }

    /// The underlying writer.
    pub fn get_ref(&self) -> &W {
        &self.out
    }

    /// Give back the underlying writer (not flushed: call [`Self::flush`] first).
    pub fn into_inner(self) -> W {
        self.out
    }
}

impl<W: Write + Fsync> CaptureWriter<W> {
    /// Flush and fsync: everything written so far survives a crash or power loss.
    pub fn flush_and_sync(&mut self) -> io::Result<()> {
        self.out.flush()?;
        self.out.fsync()
    }
}

fn check_time(t: f64) -> io::Result<()> {
    if t.is_finite() && t >= 0.0 {
        Ok(())
    } else {
        Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("host time must be a finite number of seconds >= 0, not {t}"),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::capture::{read_capture_bytes, ReadOptions};
    use firmware_protocol::witmotion::StreamFrame;

    fn frame(z_g: f64) -> [u8; 20] {
        StreamFrame::from_physical([0.0, 0.0, z_g], [0.0; 3], [0.0; 3]).encode()
    }

    fn header() -> CaptureHeader {
        let mut h = CaptureHeader::new("imu");
        h.sensor = Some("WT9011DCL-BT50".into());
        h.link = Some("ble".into());
        h.rate_hz = Some(200.0);
        h.bandwidth_hz = Some(98.0);
        h.extra
            .insert("axes".into(), Value::from("x along hopper length"));
        h
    }

    fn read(text: &str) -> Result<Capture, CaptureError> {
        read_capture_bytes("c.jsonl", text.as_bytes(), &ReadOptions::default())
    }

    fn err(text: &str) -> String {
        let e = read(text).unwrap_err().to_string();
        assert!(!e.contains('\n'), "multi-line error: {e}");
        e
    }

    const HEAD: &str = "{\"capture\":\"rig-capture/1\",\"dev\":\"imu\",\"rate_hz\":200}\n";

    #[test]
    fn writer_reader_round_trip() {
        let mut out = Vec::new();
        let mut w = CaptureWriter::new(&mut out, &header()).unwrap();
        let mut expected = Vec::new();
        for k in 0..50 {
            let two: Vec<u8> = frame(1.0 + 0.01 * f64::from(k))
                .iter()
                .chain(frame(-1.0).iter())
                .copied()
                .collect();
            w.write_chunk(0.01 * f64::from(k), &two).unwrap();
            expected.push(1.0 + 0.01 * f64::from(k));
            expected.push(-1.0);
            if k % 10 == 0 {
                w.write_text(0.01 * f64::from(k) + 0.001, "balance", "S S     100.00 g")
                    .unwrap();
            }
        }
        assert_eq!(w.lines_written(), 1 + 50 + 5);
        drop(w);
        let text = String::from_utf8(out).unwrap();
        let cap = read(&text).unwrap();
        assert_eq!(cap.format, Format::RigCapture);
        assert!(cap.detected);
        assert_eq!(cap.header.as_ref(), Some(&header()));
        assert_eq!(cap.units_read, 50);
        assert_eq!(cap.record.len(), 100);
        for (got, want) in cap.record.acc_g.iter().zip(&expected) {
            assert!((got[2] - want).abs() < 1e-3, "{got:?} vs {want}");
        }
        assert_eq!(cap.record.arrivals.len(), 50);
        assert_eq!(cap.record.arrivals[7].t_host_s, 0.07);
        assert_eq!(cap.record.arrivals[7].first_sample, 14);
        assert_eq!(cap.record.nominal_rate_hz, Some(200.0));
        assert_eq!(cap.record.bandwidth_hz, Some(98.0));
        assert_eq!(cap.other_lines.len(), 5);
        assert_eq!(cap.other_lines[1].dev, "balance");
        assert_eq!(cap.other_lines[1].line, 1 + 11 + 2);
        assert_eq!(
            cap.other_lines[1].fields.get("text"),
            Some(&Value::from("S S     100.00 g"))
        );
        assert!(cap.warnings.is_empty(), "{:?}", cap.warnings);
        assert!(
            cap.summary().contains("5 balance lines kept"),
            "{}",
            cap.summary()
        );
    }

    #[test]
    fn hex_round_trip_and_errors() {
        let all: Vec<u8> = (0..=255).collect();
        assert_eq!(decode_hex(&encode_hex(&all)).unwrap(), all);
        assert_eq!(decode_hex("ABcd").unwrap(), vec![0xab, 0xcd]);
        assert_eq!(decode_hex("").unwrap(), Vec::<u8>::new());
        assert_eq!(decode_hex("abc").unwrap_err().0, 2);
        assert_eq!(decode_hex("a5g1").unwrap_err().0, 2);
        assert!(decode_hex("é1").is_err());
    }

    #[test]
    fn header_only_and_missing_header() {
        assert!(err(HEAD).contains("header only"));
        assert!(err(&format!("{HEAD}\n\n")).contains("header only"));
        let e = err("{\"dev\":\"imu\",\"rate_hz\":200}\n{\"t\":0,\"hex\":\"\"}\n");
        assert!(e.starts_with("c.jsonl:1: not a rig-capture header"), "{e}");
        let e = err("{\"capture\":\"rig-capture/2\"}\n");
        assert!(e.contains("unsupported capture version"), "{e}");
        let e = err("{\"capture\":\"rig-capture/1\",\"rate_hz\":-3}\n");
        assert!(e.contains("rate_hz") && e.starts_with("c.jsonl:1:"), "{e}");
        let e = err("{\"capture\":\"rig-capture/1\",\"rate_hz\":\"fast\"}\n");
        assert!(e.contains("rate_hz"), "{e}");
        let e = err("{\"capture\":\"rig-capture/1\"\n");
        assert!(e.starts_with("c.jsonl:1:"), "{e}");
    }

    #[test]
    fn garbled_line_in_the_middle_is_an_error_with_line_and_column() {
        let f = encode_hex(&frame(1.0));
        let text = format!(
            "{HEAD}{{\"t\":0.01,\"dev\":\"imu\",\"hex\":\"{f}\"}}\n{{\"t\":0.02,\"dev\":\"imu\",\"hex\"\"{f}\"}}\n{{\"t\":0.03,\"dev\":\"imu\",\"hex\":\"{f}\"}}\n"
        );
        let e = err(&text);
        assert!(
            e.starts_with("c.jsonl:3:28: not a JSON object: expected `:`"),
            "{e}"
        );
        // Cut short but followed by a newline (and more lines): an error, not a warning.
        let text = format!(
            "{HEAD}{{\"t\":0.01,\"dev\":\"imu\",\"hex\":\"{f}\"}}\n{{\"t\":0.02,\"dev\":\"im\n{{\"t\":0.03,\"dev\":\"imu\",\"hex\":\"{f}\"}}\n"
        );
        assert!(err(&text).starts_with("c.jsonl:3:"), "{}", err(&text));
        let text = format!("{HEAD}[1,2]\n");
        assert!(err(&text).contains("expected an object, found an array"));
    }

    #[test]
    fn truncated_last_line_is_a_warning() {
        let f = encode_hex(&frame(1.0));
        let text = format!(
            "{HEAD}{{\"t\":0.01,\"dev\":\"imu\",\"hex\":\"{f}\"}}\n{{\"t\":0.02,\"dev\":\"imu\",\"hex\":\"{f}\"}}\n{{\"t\":0.03,\"dev\":\"imu\",\"hex\":\"55610"
        );
        let cap = read(&text).unwrap();
        assert_eq!(cap.record.len(), 2);
        assert_eq!(cap.warnings.len(), 1);
        let w = cap.warnings[0].to_string();
        assert!(w.starts_with("c.jsonl:4: last line is cut short"), "{w}");
    }

    #[test]
    fn bad_hex_names_line_and_column() {
        let text = format!("{HEAD}{{\"t\":0.01,\"dev\":\"imu\",\"hex\":\"5561zz\"}}\n");
        let e = err(&text);
        // `{"t":0.01,"dev":"imu","hex":"` is 29 characters; `z` is the 5th hex digit.
        assert!(e.starts_with("c.jsonl:2:34: bad \"hex\""), "{e}");
        let text = format!("{HEAD}{{\"t\":0.01,\"dev\":\"imu\",\"hex\":\"556\"}}\n");
        let e = err(&text);
        assert!(
            e.starts_with("c.jsonl:2:32: bad \"hex\": odd number"),
            "{e}"
        );
        let text = format!("{HEAD}{{\"t\":0.01,\"dev\":\"imu\",\"hex\":17}}\n");
        assert!(err(&text).contains("\"hex\" must be a string"));
    }

    #[test]
    fn bad_or_missing_time() {
        let f = encode_hex(&frame(1.0));
        for (t, what) in [
            ("", "no \"t\""),
            ("\"t\":-1,", "\"t\" must be"),
            ("\"t\":\"now\",", "\"t\" must be"),
        ] {
            let text = format!("{HEAD}{{{t}\"dev\":\"imu\",\"hex\":\"{f}\"}}\n");
            let e = err(&text);
            assert!(e.starts_with("c.jsonl:2:") && e.contains(what), "{e}");
        }
    }

    #[test]
    fn no_accelerometer_frames() {
        let text = format!("{HEAD}{{\"t\":0.5,\"dev\":\"balance\",\"text\":\"S S 1.00 g\"}}\n");
        let e = err(&text);
        assert!(
            e.contains("no accelerometer frames") && e.contains("no \"imu\" chunk"),
            "{e}"
        );
        let text = format!("{HEAD}{{\"t\":0.5,\"dev\":\"imu\",\"hex\":\"00112233\"}}\n");
        let e = err(&text);
        assert!(e.contains("1 \"imu\" chunk line(s) with 4 bytes"), "{e}");
    }

    #[test]
    fn second_header_and_backwards_time() {
        let f = encode_hex(&frame(1.0));
        let e = err(&format!("{HEAD}{HEAD}"));
        assert!(e.starts_with("c.jsonl:2: a second capture header"), "{e}");
        let text = format!(
            "{HEAD}{{\"t\":0.02,\"hex\":\"{f}\"}}\n{{\"t\":0.01,\"hex\":\"{f}\"}}\n{{\"t\":0.03,\"hex\":\"{f}\"}}\n"
        );
        let cap = read(&text).unwrap();
        assert_eq!(cap.record.len(), 3);
        assert_eq!(cap.warnings.len(), 1);
        assert!(cap.warnings[0]
            .to_string()
            .starts_with("c.jsonl:3: host time"));
    }

    #[test]
    fn rate_override_warns_and_wins() {
        let f = encode_hex(&frame(1.0));
        let text = format!("{HEAD}{{\"t\":0.02,\"hex\":\"{f}\"}}\n");
        let opts = ReadOptions {
            format: Some(Format::RigCapture),
            rate_hz: Some(100.0),
        };
        let cap = read_capture_bytes("c.jsonl", text.as_bytes(), &opts).unwrap();
        assert!(!cap.detected);
        assert_eq!(cap.record.nominal_rate_hz, Some(100.0));
        assert_eq!(cap.warnings.len(), 1);
    }

    #[test]
    fn writer_refuses_bad_time_and_imu_dev_as_other() {
        let mut out = Vec::new();
        let mut w = CaptureWriter::new(&mut out, &header()).unwrap();
        assert!(w.write_chunk(f64::NAN, &[1]).is_err());
        assert!(w.write_chunk(-1.0, &[1]).is_err());
        assert!(w.write_text(0.0, "imu", "x").is_err());
        assert_eq!(w.lines_written(), 1);
    }

    #[test]
    fn flush_and_sync_on_a_file() {
        let path = std::env::temp_dir().join(format!("rigd-writer-{}.jsonl", std::process::id()));
        let file = std::fs::File::create(&path).unwrap();
        let mut w = CaptureWriter::new(io::BufWriter::new(file), &header()).unwrap();
        w.write_chunk(0.0, &frame(1.0)).unwrap();
        w.flush_and_sync().unwrap();
        // Everything is on disk before the writer is dropped.
        let cap = crate::capture::read_capture(&path, &ReadOptions::default()).unwrap();
        assert_eq!(cap.record.len(), 1);
        drop(w);
        std::fs::remove_file(&path).unwrap();
    }

    #[test]
    fn custom_imu_dev_name() {
        let f = encode_hex(&frame(1.0));
        let text = format!(
            "{{\"capture\":\"rig-capture/1\",\"dev\":\"imu0\"}}\n{{\"t\":0.1,\"dev\":\"imu0\",\"hex\":\"{f}\"}}\n{{\"t\":0.2,\"dev\":\"imu\",\"hex\":\"{f}\"}}\n"
        );
        let cap = read(&text).unwrap();
        assert_eq!(cap.record.len(), 1);
        assert_eq!(cap.other_lines.len(), 1);
        assert_eq!(cap.other_lines[0].dev, "imu");
        assert_eq!(cap.other_lines[0].t_host_s, Some(0.2));
    }

    mod round_trip {
        use super::*;
        use proptest::prelude::*;

        proptest! {
            #[test]
            fn any_chunks_come_back(chunks in proptest::collection::vec(
                (0u32..10_000_000, proptest::collection::vec(any::<u8>(), 0..90)), 0..40),
                texts in proptest::collection::vec("[ -~]{0,20}", 0..5)) {
                let mut out = Vec::new();
                let mut w = CaptureWriter::new(&mut out, &header()).unwrap();
                for (i, (t_us, bytes)) in chunks.iter().enumerate() {
                    w.write_chunk(f64::from(*t_us) * 1e-6, bytes).unwrap();
                    if let Some(text) = texts.get(i) {
                        w.write_text(f64::from(*t_us) * 1e-6, "balance", text).unwrap();
                    }
                }
                drop(w);
                let mut r = RigCaptureReader::new("p", &out[..]).unwrap();
                prop_assert_eq!(r.header(), &header());
                let mut got_chunks = Vec::new();
                let mut got_texts = Vec::new();
                while let Some(line) = r.next_line().unwrap() {
                    match line {
                        CaptureLine::Chunk { t_host_s, bytes, .. } => got_chunks.push((t_host_s, bytes)),
                        CaptureLine::Other(o) => {
                            prop_assert_eq!(&o.dev, "balance");
                            got_texts.push(o.fields["text"].as_str().unwrap().to_owned());
                        }
                    }
                }
                prop_assert_eq!(got_chunks.len(), chunks.len());
                for ((t, b), (t_us, bytes)) in got_chunks.iter().zip(&chunks) {
                    prop_assert!((t - f64::from(*t_us) * 1e-6).abs() < 1e-9);
                    prop_assert_eq!(b, bytes);
                }
                let n = texts.len().min(chunks.len());
                prop_assert_eq!(&got_texts[..], &texts[..n]);
            }
        }
    }
}
