//! Recorded captures: reading rig-capture/1, raw byte captures and WitMotion CSV exports into an
//! [`AccelRecord`], and writing rig-capture/1.
//!
//! This module owns the file formats of recorded sensor data and everything that can be wrong
//! with such a file. It does no analysis: every reader ends in an [`AccelRecord`] (samples,
//! clipping flags, host arrival times, nominal rate, bandwidth, decoder counters), which is what
//! [`rig_analysis`] takes. [`analyze_capture`] runs that analysis on a read capture, with the
//! gaps its event lines report.
//!
//! - [`rig`]: the `rig-capture/1` JSON Lines format (reader and streaming writer), the format the
//!   daemon records in.
//! - [`raw`]: a raw byte capture of the sensor stream (no host times).
//! - [`csv`]: the CSV/text export of WitMotion's PC software.
//! - [`read_capture`] / [`read_capture_bytes`]: detect the format (or take the forced one) and
//!   read.
//! - [`write_atomically`]: write a file so that a failure leaves nothing half-written.
//!
//! # Errors and warnings
//! Problems that make the data untrustworthy or unreadable are errors ([`CaptureError`], one line
//! naming the file, the line and column where known, and what was wrong). Problems that leave the
//! rest of the data intact are warnings ([`CaptureWarning`], reported beside the analysis):
//! a truncated last line (a capture cut by a crash or power loss), host times that go backwards,
//! rows of a second device in a CSV, a CSV without units in its header.

use rig_analysis::accel::AccelRecord;
use std::fmt;
use std::io::{self, Write};
use std::path::Path;

mod analyze;
pub mod csv;
pub mod raw;
pub mod rig;

pub use analyze::{analyze_capture, known_gaps};

pub use rig::{
    CaptureHeader, CaptureLine, CaptureWriter, Fsync, OtherDeviceLine, RigCaptureReader,
};

/// The capture formats rigd reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Format {
    /// `rig-capture/1` JSON Lines: a header object, then one object per received chunk.
    RigCapture,
    /// The raw bytes of the sensor stream, as received; no host times.
    Raw,
    /// The CSV (or tab-separated text) WitMotion's PC software exports.
    WitmotionCsv,
}

impl Format {
    /// The name used on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            Format::RigCapture => "rig-capture/1",
            Format::Raw => "raw",
            Format::WitmotionCsv => "witmotion-csv",
        }
    }
}

impl fmt::Display for Format {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// How to read a capture.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ReadOptions {
    /// Force a format instead of detecting it.
    pub format: Option<Format>,
    /// The sensor's nominal rate, Hz: needed for raw captures and CSVs without a time column;
    /// overrides a rig-capture header's `rate_hz`.
    pub rate_hz: Option<f64>,
}

/// Where in a file something is.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Location {
    /// The file, as the user named it.
    pub path: String,
    /// 1-based line, if the problem is on one line.
    pub line: Option<usize>,
    /// 1-based column (character on the line, or CSV field where said so), if known.
    pub column: Option<usize>,
}

impl Location {
    /// A whole-file location.
    pub fn file(path: &str) -> Self {
        Self {
            path: path.to_owned(),
            line: None,
            column: None,
        }
    }

    /// A line of a file.
    pub fn line(path: &str, line: usize) -> Self {
        Self {
            path: path.to_owned(),
            line: Some(line),
            column: None,
        }
    }

    /// A line and column of a file.
    pub fn at(path: &str, line: usize, column: usize) -> Self {
        Self {
            path: path.to_owned(),
            line: Some(line),
            column: Some(column),
        }
    }
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.path)?;
        if let Some(line) = self.line {
            write!(f, ":{line}")?;
            if let Some(column) = self.column {
                write!(f, ":{column}")?;
            }
        }
        Ok(())
    }
}

/// Something wrong with a capture that leaves the rest of it usable.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CaptureWarning {
    /// Where.
    pub at: Location,
    /// What, in plain words.
    pub message: String,
}

impl fmt::Display for CaptureWarning {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.at, self.message)
    }
}

/// Why a capture could not be read. Each displays as one line naming the file (and the line and
/// column where known).
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CaptureError {
    /// The file could not be opened or read.
    #[error("{path}: cannot read: {source}")]
    Io {
        /// The file.
        path: String,
        /// The system's reason.
        #[source]
        source: io::Error,
    },
    /// The file has no bytes (or only white space).
    #[error("{path}: empty capture: the file has no data")]
    Empty {
        /// The file.
        path: String,
    },
    /// A rig-capture/1 file with a header and nothing after it.
    #[error("{path}: header only: line 1 is a capture header but no data lines follow")]
    HeaderOnly {
        /// The file.
        path: String,
    },
    /// A line or cell that cannot be read.
    #[error("{at}: {problem}")]
    Malformed {
        /// Where.
        at: Location,
        /// What was wrong.
        problem: String,
    },
    /// The capture was read but holds no accelerometer sample.
    #[error("{path}: no accelerometer frames: {detail}")]
    NoAccelFrames {
        /// The file.
        path: String,
        /// What was found instead.
        detail: String,
    },
    /// Neither host times nor a nominal rate: nothing to put the samples on a time axis.
    #[error("{path}: {what} has no times: give the sensor's sample rate with --rate HZ")]
    NoTiming {
        /// The file.
        path: String,
        /// What kind of capture.
        what: String,
    },
    /// The format could not be told from the content.
    #[error(
        "{path}: cannot tell the capture format (not rig-capture/1 JSON Lines, no WitMotion \
         frames, no CSV header with acceleration columns); force one with --format"
    )]
    UnknownFormat {
        /// The file.
        path: String,
    },
    /// A reading option is unusable.
    #[error("{path}: {problem}")]
    BadOption {
        /// The file.
        path: String,
        /// What was wrong.
        problem: String,
    },
}

impl CaptureError {
    pub(crate) fn malformed(at: Location, problem: impl Into<String>) -> Self {
        Self::Malformed {
            at,
            problem: problem.into(),
        }
    }
}

/// A capture read into memory.
#[derive(Debug, Clone)]
pub struct Capture {
    /// The format it was read as.
    pub format: Format,
    /// Whether the format was detected (`false`: forced with `--format`).
    pub detected: bool,
    /// The accelerometer samples, for the analysis.
    pub record: AccelRecord,
    /// The rig-capture/1 header, for that format.
    pub header: Option<CaptureHeader>,
    /// Lines of other devices (balance, motor, ...) in a rig-capture/1 file, in file order.
    pub other_lines: Vec<OtherDeviceLine>,
    /// Data units read: chunk lines (rig-capture), rows (CSV) or bytes (raw).
    pub units_read: usize,
    /// Problems that left the rest of the capture usable.
    pub warnings: Vec<CaptureWarning>,
}

impl Capture {
    /// One line on where the data came from, e.g.
    /// `rig-capture/1 (detected): 5958 samples in 1490 chunks, 30 balance lines kept`.
    pub fn summary(&self) -> String {
        let how = if self.detected { "detected" } else { "forced" };
        let mut s = format!("{} ({how}): {} samples", self.format, self.record.len());
        match self.format {
            Format::RigCapture => {
                s.push_str(&format!(" in {} chunks", self.units_read));
                let mut devs: Vec<(&str, usize)> = Vec::new();
                for line in &self.other_lines {
                    match devs.iter_mut().find(|(d, _)| *d == line.dev) {
                        Some((_, n)) => *n += 1,
                        None => devs.push((&line.dev, 1)),
                    }
                }
                if devs.is_empty() {
                    s.push_str(", no other-device lines");
                }
                for (dev, n) in devs {
                    s.push_str(&format!(", {n} {dev} lines kept"));
                }
            }
            Format::Raw => s.push_str(&format!(" from {} bytes", self.units_read)),
            Format::WitmotionCsv => s.push_str(&format!(" from {} rows", self.units_read)),
        }
        if let Some(rate) = self.record.nominal_rate_hz {
            s.push_str(&format!(", nominal {rate} Hz"));
        }
        if self.record.arrivals.is_empty() {
            s.push_str(", no host times");
        } else {
            s.push_str(&format!(", {} arrival times", self.record.arrivals.len()));
        }
        let d = &self.record.decode;
        if d.discarded_bytes > 0 || d.checksum_errors > 0 {
            s.push_str(&format!(
                ", {} bytes discarded, {} checksum errors",
                d.discarded_bytes, d.checksum_errors
            ));
        }
        s
    }
}

/// Read the capture at `path`, detecting its format unless `options.format` forces one.
pub fn read_capture(path: &Path, options: &ReadOptions) -> Result<Capture, CaptureError> {
    let label = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|source| CaptureError::Io {
        path: label.clone(),
        source,
    })?;
    read_capture_bytes(&label, &bytes, options)
}

/// Read a capture held in memory; `label` names it in messages.
pub fn read_capture_bytes(
    label: &str,
    bytes: &[u8],
    options: &ReadOptions,
) -> Result<Capture, CaptureError> {
    if let Some(rate) = options.rate_hz {
        if !(rate.is_finite() && rate > 0.0) {
            return Err(CaptureError::BadOption {
                path: label.to_owned(),
                problem: format!("--rate must be a positive number of Hz, not {rate}"),
            });
        }
    }
    if bytes.iter().all(|b| b.is_ascii_whitespace()) {
        return Err(CaptureError::Empty {
            path: label.to_owned(),
        });
    }
    let (format, detected) = match options.format {
        Some(f) => (f, false),
        None => (
            detect_format(bytes).ok_or_else(|| CaptureError::UnknownFormat {
                path: label.to_owned(),
            })?,
            true,
        ),
    };
    let mut capture = match format {
        Format::RigCapture => rig::read(label, bytes, options.rate_hz)?,
        Format::Raw => raw::read(label, bytes, options.rate_hz)?,
        Format::WitmotionCsv => csv::read(label, bytes, options.rate_hz)?,
    };
    capture.detected = detected;
    Ok(capture)
}

/// Tell the format from the content: rig-capture/1 if the first non-blank character opens a
/// JSON object; raw if it is a hex dump; WitMotion CSV if it is other text; raw if the bytes
/// hold WitMotion frames.
pub fn detect_format(bytes: &[u8]) -> Option<Format> {
    let body = strip_utf8_bom(bytes);
    let first = body.iter().copied().find(|b| !b.is_ascii_whitespace())?;
    if first == b'{' {
        return Some(Format::RigCapture);
    }
    if raw::is_hex_text(bytes) {
        return Some(Format::Raw);
    }
    if csv::looks_like_text(bytes) {
        return Some(Format::WitmotionCsv);
    }
    let head = &bytes[..bytes.len().min(64 * 1024)];
    let mut decoder = firmware_protocol::witmotion::StreamDecoder::new();
    decoder.push(head, |_| {});
    (decoder.stats().frames() > 0).then_some(Format::Raw)
}

pub(crate) fn strip_utf8_bom(bytes: &[u8]) -> &[u8] {
    bytes.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(bytes)
}

/// Write `path` atomically: `write` fills a temporary file in the same directory, which is
/// flushed, fsynced and renamed over `path`; the directory is then fsynced. On any error the
/// temporary file is removed and `path` is untouched.
pub fn write_atomically<T>(
    path: &Path,
    write: impl FnOnce(&mut io::BufWriter<std::fs::File>) -> io::Result<T>,
) -> io::Result<T> {
    let file_name = path.file_name().ok_or_else(|| {
        io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("{} does not name a file", path.display()),
        )
    })?;
    let dir = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => std::path::PathBuf::from("."),
    };
    let mut tmp_name = std::ffi::OsString::from(".");
    tmp_name.push(file_name);
    tmp_name.push(format!(".tmp.{}", std::process::id()));
    let tmp = dir.join(tmp_name);
    let file = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&tmp)?;
    let result = (|| {
        let mut out = io::BufWriter::new(file);
        let value = write(&mut out)?;
        out.flush()?;
        let file = out.into_inner().map_err(|e| e.into_error())?;
        file.sync_all()?;
        drop(file);
        std::fs::rename(&tmp, path)?;
        Ok(value)
    })();
    match result {
        Ok(value) => {
            // Make the rename itself durable; not every platform lets a directory be fsynced.
            if let Ok(d) = std::fs::File::open(&dir) {
                let _ = d.sync_all();
            }
            Ok(value)
        }
        Err(e) => {
            let _ = std::fs::remove_file(&tmp);
            Err(e)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use firmware_protocol::witmotion::StreamFrame;

    fn frame_bytes(n: usize) -> Vec<u8> {
        let f = StreamFrame::from_physical([0.0, 0.0, 1.0], [0.0; 3], [0.0; 3]).encode();
        f.iter().copied().cycle().take(20 * n).collect()
    }

    #[test]
    fn detects_each_format() {
        let rig = b"{\"capture\":\"rig-capture/1\",\"dev\":\"imu\",\"rate_hz\":200}\n";
        assert_eq!(detect_format(rig), Some(Format::RigCapture));
        assert_eq!(
            detect_format(b"\xEF\xBB\xBF  \n{\"capture\":1}"),
            Some(Format::RigCapture)
        );
        let csv = "Time\tDevice name\tAcceleration X(g)\tAcceleration Y(g)\tAcceleration Z(g)\n";
        assert_eq!(detect_format(csv.as_bytes()), Some(Format::WitmotionCsv));
        assert_eq!(detect_format(&frame_bytes(10)), Some(Format::Raw));
        assert_eq!(detect_format(&[0u8, 1, 2, 3, 0xff, 0xfe, 7]), None);
        assert_eq!(detect_format(b"   \n"), None);
    }

    #[test]
    fn empty_and_blank_files_are_empty() {
        for bytes in [&b""[..], b"\n\n  \n"] {
            let e = read_capture_bytes("x.jsonl", bytes, &ReadOptions::default()).unwrap_err();
            assert!(matches!(e, CaptureError::Empty { .. }), "{e}");
            assert!(e.to_string().starts_with("x.jsonl: empty capture"));
        }
    }

    #[test]
    fn missing_file_names_the_file() {
        let e = read_capture(
            Path::new("/nonexistent/dir/cap.jsonl"),
            &ReadOptions::default(),
        )
        .unwrap_err();
        let msg = e.to_string();
        assert!(
            msg.starts_with("/nonexistent/dir/cap.jsonl: cannot read:"),
            "{msg}"
        );
        assert!(!msg.contains('\n'));
    }

    #[test]
    fn bad_rate_option_is_refused() {
        for rate in [0.0, -5.0, f64::NAN, f64::INFINITY] {
            let opts = ReadOptions {
                format: Some(Format::Raw),
                rate_hz: Some(rate),
            };
            let e = read_capture_bytes("r.bin", &frame_bytes(3), &opts).unwrap_err();
            assert!(matches!(e, CaptureError::BadOption { .. }), "{e}");
        }
    }

    #[test]
    fn unknown_binary_is_refused() {
        let e = read_capture_bytes("b.bin", &[0u8, 1, 2, 0xff, 0x80], &ReadOptions::default())
            .unwrap_err();
        assert!(matches!(e, CaptureError::UnknownFormat { .. }), "{e}");
    }

    #[test]
    fn location_display() {
        assert_eq!(Location::file("a").to_string(), "a");
        assert_eq!(Location::line("a", 3).to_string(), "a:3");
        assert_eq!(Location::at("a", 3, 7).to_string(), "a:3:7");
    }

    #[test]
    fn atomic_write_leaves_nothing_on_failure() {
        let dir = std::env::temp_dir().join(format!("rigd-atomic-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("out.txt");
        write_atomically(&path, |w| w.write_all(b"first")).unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"first");
        let err = write_atomically(&path, |w| {
            w.write_all(b"second, half")?;
            Err::<(), _>(io::Error::other("boom"))
        })
        .unwrap_err();
        assert_eq!(err.to_string(), "boom");
        assert_eq!(std::fs::read(&path).unwrap(), b"first");
        let left: Vec<_> = std::fs::read_dir(&dir).unwrap().collect();
        assert_eq!(left.len(), 1, "temporary file left behind");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    mod never_panics {
        use super::super::*;
        use proptest::prelude::*;

        fn check(bytes: &[u8]) {
            for format in [
                None,
                Some(Format::RigCapture),
                Some(Format::Raw),
                Some(Format::WitmotionCsv),
            ] {
                for rate_hz in [None, Some(200.0)] {
                    let opts = ReadOptions { format, rate_hz };
                    match read_capture_bytes("p", bytes, &opts) {
                        Ok(cap) => {
                            assert!(!cap.record.is_empty());
                            assert_eq!(cap.record.acc_g.len(), cap.record.clipped.len());
                            assert!(cap.record.acc_g.iter().flatten().all(|x| x.is_finite()));
                            assert!(cap.record.arrivals.iter().all(|a| a.t_host_s.is_finite()));
                        }
                        Err(e) => {
                            let msg = e.to_string();
                            assert!(msg.starts_with('p'), "{msg}");
                            assert!(!msg.contains('\n'), "{msg}");
                        }
                    }
                }
            }
        }

        proptest! {
            #[test]
            fn arbitrary_bytes(bytes in proptest::collection::vec(any::<u8>(), 0..400)) {
                check(&bytes);
            }

            #[test]
            fn rig_capture_with_arbitrary_lines(lines in proptest::collection::vec(
                prop_oneof![
                    Just("{\"t\":0.01,\"dev\":\"imu\",\"hex\":\"5561fcffefff110800000000000098ff0d00f831\"}".to_owned()),
                    Just("{\"t\":0.5,\"dev\":\"balance\",\"text\":\"S S 1 g\"}".to_owned()),
                    "[ -~]{0,60}",
                    "\\{\"t\":[0-9.e-]{0,6},\"hex\":\"[0-9a-fA-Fxz]{0,44}\"\\}",
                ], 0..12), cut in 0usize..8) {
                let mut text = String::from("{\"capture\":\"rig-capture/1\",\"rate_hz\":200}\n");
                for l in &lines {
                    text.push_str(l);
                    text.push('\n');
                }
                let keep = text.len().saturating_sub(cut);
                let text = text.as_bytes()[..keep].to_vec();
                check(&text);
            }

            #[test]
            fn csv_with_arbitrary_rows(rows in proptest::collection::vec(
                "[0-9 .,:;eE+-]{0,30}", 0..10)) {
                let mut text = String::from("Time;AccX(g);AccY(g);AccZ(g)\n");
                for r in &rows {
                    text.push_str(r);
                    text.push('\n');
                }
                check(text.as_bytes());
            }
        }
    }
}
