//! What a reader found in a file beside its samples, and `rigd analyze --describe`.
//!
//! Every [`super::Capture`] says which tool's [`Layout`] it was read as, what was [`Skipped`]
//! (preamble lines, repeated rows, unreadable rows, empty columns, rows of other devices), which
//! clocks it has, and, for text layouts, each column and what it means ([`TextLayout`]).
//! [`describe_bytes`] prints all of that without analysing, also for files that fail to read
//! (then with what could be found and the error).

use super::{csv, read_capture_bytes, Capture, Format, ReadOptions};
use serde_json::{json, Value};
use std::fmt::Write as _;

/// Which tool's file layout a capture was read as (finer than [`Format`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum Layout {
    /// rig-capture/1 JSON Lines.
    RigCapture,
    /// Raw 20-byte `55 61` frames (the WT9011DCL-BT50 over BLE or serial), or a hex dump.
    RawStream,
    /// Classic 11-byte `55 5x` frames with `55 50` time frames: a serial stream with the sensor's
    /// clock.
    SerialClassic,
    /// Classic 11-byte frames without time frames, e.g. an SD-card logger's `.TXT` file.
    SdCard,
    /// WitMotion PC software export, English headers (`Time`, `Device name`, `Chip Time()`).
    PcCsv,
    /// WitMotion PC software export, Chinese headers (`时间`, `设备名称`, `片上时间()`).
    PcCsvChinese,
    /// WitMotion phone app export (`time`, `DeviceName`, `AccX(g)`, tab-separated).
    AppTxt,
    /// Legacy MiniIMU PC record (`StartTime:` line, `address Time(s) ChipTime ax(g) …`).
    MiniImu,
    /// Other text with acceleration columns.
    OtherText,
}

impl Layout {
    /// The layout's name (also `rigd synth --layout`'s word for the ones it writes).
    pub fn name(self) -> &'static str {
        match self {
            Layout::RigCapture => "rig-capture",
            Layout::RawStream => "raw-stream",
            Layout::SerialClassic => "serial-classic",
            Layout::SdCard => "sd-card",
            Layout::PcCsv => "pc-csv",
            Layout::PcCsvChinese => "pc-csv-zh",
            Layout::AppTxt => "app-txt",
            Layout::MiniImu => "miniimu",
            Layout::OtherText => "text",
        }
    }

    /// One line on what it is.
    pub fn description(self) -> &'static str {
        match self {
            Layout::RigCapture => "rig-capture/1 JSON Lines (rigd's own recording)",
            Layout::RawStream => "raw 20-byte 55 61 frames (WT9011DCL-BT50 stream)",
            Layout::SerialClassic => {
                "classic 11-byte 55 5x frames with 55 50 time frames (serial stream with the sensor's clock)"
            }
            Layout::SdCard => {
                "classic 11-byte 55 5x frames without time frames (e.g. an SD-card logger file)"
            }
            Layout::PcCsv => "WitMotion PC software export, English headers",
            Layout::PcCsvChinese => "WitMotion PC software export, Chinese headers",
            Layout::AppTxt => "WitMotion phone app export",
            Layout::MiniImu => "legacy MiniIMU PC software record",
            Layout::OtherText => "text with acceleration columns",
        }
    }

    /// The format whose reader reads it.
    pub fn format(self) -> Format {
        match self {
            Layout::RigCapture => Format::RigCapture,
            Layout::RawStream | Layout::SerialClassic | Layout::SdCard => Format::Raw,
            _ => Format::WitmotionCsv,
        }
    }
}

impl std::fmt::Display for Layout {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// How many unreadable rows are named by line.
pub const UNREADABLE_SHOWN: usize = 5;

/// What a reader left out of a file, and why.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Skipped {
    /// Lines before the header (text) or before the first frame (raw), e.g. `StartTime:` or
    /// `ADDR:,HighMode:`.
    pub preamble_lines: usize,
    /// Rows that repeat the reading before them (software writing rows faster than the sensor
    /// samples), collapsed into that reading.
    pub repeated_rows: usize,
    /// Rows that could not be read and were left out.
    pub unreadable_rows: usize,
    /// The first [`UNREADABLE_SHOWN`] of their line numbers.
    pub unreadable_lines: Vec<usize>,
    /// Columns empty (or `null`) in every row, ignored.
    pub empty_columns: Vec<String>,
    /// Rows of devices other than the first one.
    pub other_device_rows: usize,
}

impl Skipped {
    /// Nothing skipped?
    pub fn is_empty(&self) -> bool {
        *self == Skipped::default()
    }

    /// One line, e.g. `1 preamble line, 1341 repeated rows collapsed, 2 unreadable rows (lines
    /// 57, 912), 14 empty columns ignored`; `nothing` when nothing was skipped.
    pub fn summary(&self) -> String {
        let mut parts = Vec::new();
        let plural =
            |n: usize, one: &str, many: &str| format!("{n} {}", if n == 1 { one } else { many });
        if self.preamble_lines > 0 {
            parts.push(plural(
                self.preamble_lines,
                "preamble line",
                "preamble lines",
            ));
        }
        if self.repeated_rows > 0 {
            parts.push(format!(
                "{} collapsed",
                plural(self.repeated_rows, "repeated row", "repeated rows")
            ));
        }
        if self.unreadable_rows > 0 {
            let lines: Vec<String> = self.unreadable_lines.iter().map(usize::to_string).collect();
            let more = if self.unreadable_rows > self.unreadable_lines.len() {
                ", …"
            } else {
                ""
            };
            parts.push(format!(
                "{} (line{} {}{more})",
                plural(self.unreadable_rows, "unreadable row", "unreadable rows"),
                if lines.len() == 1 { "" } else { "s" },
                lines.join(", ")
            ));
        }
        if !self.empty_columns.is_empty() {
            parts.push(format!(
                "{} ignored",
                plural(self.empty_columns.len(), "empty column", "empty columns")
            ));
        }
        if self.other_device_rows > 0 {
            parts.push(plural(
                self.other_device_rows,
                "row of another device",
                "rows of other devices",
            ));
        }
        if parts.is_empty() {
            "nothing".into()
        } else {
            parts.join(", ")
        }
    }

    /// As JSON (`source.skipped` of `rigd analyze --json`).
    pub fn to_json(&self) -> Value {
        json!({
            "preamble_lines": self.preamble_lines,
            "repeated_rows": self.repeated_rows,
            "unreadable_rows": self.unreadable_rows,
            "unreadable_lines": self.unreadable_lines,
            "empty_columns": self.empty_columns,
            "other_device_rows": self.other_device_rows,
        })
    }
}

/// One column of a text layout.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ColumnInfo {
    /// The header's name.
    pub name: String,
    /// What rigd takes it to mean.
    pub meaning: String,
    /// Empty (or `null`) in every row.
    pub empty: bool,
}

/// How a text file is laid out.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TextLayout {
    /// Encoding, e.g. `UTF-8 with BOM`.
    pub encoding: String,
    /// `CRLF` or `LF`.
    pub line_ends: &'static str,
    /// The field separator, in words (`tab`, `comma`, …).
    pub separator: &'static str,
    /// 1-based line of the header.
    pub header_line: usize,
    /// Rows carry one more (empty) field than the header names: a separator after the last
    /// value.
    pub trailing_separator: bool,
    /// The header's columns in order.
    pub columns: Vec<ColumnInfo>,
    /// How the host time column's fractions were read, when it mattered.
    pub time_note: Option<String>,
}

/// The clock a capture's samples are put on, in words, e.g. `sensor clock (column 3
/// "片上时间()")`.
pub fn clock_words(c: &Capture) -> String {
    if c.record.has_sensor_clock() {
        format!(
            "sensor clock ({})",
            c.sensor_clock.as_deref().unwrap_or("per sample")
        )
    } else if !c.record.arrivals.is_empty() {
        format!(
            "host arrival times ({}, {} distinct times)",
            c.host_clock.as_deref().unwrap_or("per chunk"),
            c.record.arrivals.len()
        )
    } else {
        "none: the nominal rate (--rate-hz) is assumed".into()
    }
}

/// What `rigd analyze --describe` prints, as text and as JSON. Reads `bytes` as
/// [`read_capture_bytes`] does, but does not analyse; when reading fails, what could be found
/// (the detected format, a text header's columns) and the error.
pub fn describe_bytes(label: &str, bytes: &[u8], options: &ReadOptions) -> (String, Value) {
    let mut text = String::new();
    let mut j = serde_json::Map::new();
    j.insert("path".into(), Value::from(label));
    let _ = writeln!(text, "file         {label} ({} bytes)", bytes.len());
    match read_capture_bytes(label, bytes, options) {
        Ok(c) => describe_capture(&c, &mut text, &mut j),
        Err(e) => {
            let detected = options.format.or_else(|| super::detect_format(bytes));
            match detected {
                Some(f) => {
                    let _ = writeln!(text, "format       {f}");
                    j.insert("format".into(), Value::from(f.name()));
                }
                None => {
                    let _ = writeln!(text, "format       not recognised");
                    j.insert("format".into(), Value::Null);
                }
            }
            if detected == Some(Format::WitmotionCsv) {
                if let Some(t) = csv::inspect(bytes) {
                    describe_text(&t, &mut text, &mut j);
                }
            }
            let _ = writeln!(text, "error        {e}");
            j.insert("error".into(), Value::from(e.to_string()));
        }
    }
    (text, Value::Object(j))
}

fn describe_text(t: &TextLayout, text: &mut String, j: &mut serde_json::Map<String, Value>) {
    let _ = writeln!(
        text,
        "text         {}, {} line ends, {} separated; header on line {} ({} columns{})",
        t.encoding,
        t.line_ends,
        t.separator,
        t.header_line,
        t.columns.len(),
        if t.trailing_separator {
            "; rows end in a separator, one more empty field"
        } else {
            ""
        }
    );
    for (i, c) in t.columns.iter().enumerate() {
        let head = if i == 0 { "columns" } else { "" };
        let meaning = if c.empty {
            "empty in every row, ignored".to_string()
        } else {
            c.meaning.clone()
        };
        let _ = writeln!(text, "{head:<12} {:>2} {}: {meaning}", i + 1, c.name);
    }
    if let Some(n) = &t.time_note {
        let _ = writeln!(text, "times        {n}");
    }
    j.insert(
        "text".into(),
        json!({
            "encoding": t.encoding,
            "line_ends": t.line_ends,
            "separator": t.separator,
            "header_line": t.header_line,
            "trailing_separator": t.trailing_separator,
            "columns": t.columns.iter().map(|c| json!({
                "name": c.name, "meaning": c.meaning, "empty": c.empty,
            })).collect::<Vec<_>>(),
            "time_note": t.time_note,
        }),
    );
}

fn describe_capture(c: &Capture, text: &mut String, j: &mut serde_json::Map<String, Value>) {
    let how = if c.detected { "detected" } else { "forced" };
    let _ = writeln!(
        text,
        "format       {} ({how}); layout {}: {}",
        c.format,
        c.layout,
        c.layout.description()
    );
    j.insert("format".into(), Value::from(c.format.name()));
    j.insert("detected".into(), Value::from(c.detected));
    j.insert("layout".into(), Value::from(c.layout.name()));
    if let Some(t) = &c.text {
        describe_text(t, text, j);
    }
    let clock = clock_words(c);
    let _ = writeln!(text, "clock        {clock}");
    j.insert("clock".into(), Value::from(clock));
    let r = &c.record;
    let mut timing = serde_json::Map::new();
    if r.has_sensor_clock() {
        if let Some(tl) = rig_analysis::timing::from_sensor_clock(&r.sensor_time_s) {
            let _ = writeln!(
                text,
                "             the sensor clock steps {:.3} ms: {:.3} Hz, {} gap(s), {} sample(s) missing",
                1000.0 / tl.rate_hz,
                tl.rate_hz,
                tl.gaps.len(),
                tl.lost_samples()
            );
            timing.insert("sensor_clock_rate_hz".into(), Value::from(tl.rate_hz));
            timing.insert("sensor_clock_gaps".into(), Value::from(tl.gaps.len()));
        }
    }
    if let Some(h) = &c.host_clock {
        if !r.arrivals.is_empty() {
            let _ = writeln!(
                text,
                "             host times ({h}): {} arrivals{}",
                r.arrivals.len(),
                if r.has_sensor_clock() {
                    " (only show when rows reached the host)"
                } else {
                    ""
                }
            );
        }
    }
    timing.insert("arrivals".into(), Value::from(r.arrivals.len()));
    j.insert("timing".into(), Value::Object(timing));
    let units = match c.format {
        Format::RigCapture => "chunk lines",
        Format::Raw => "bytes",
        Format::WitmotionCsv => "rows",
    };
    let _ = writeln!(
        text,
        "read         {} samples from {} {units}",
        r.len(),
        c.units_read
    );
    j.insert("samples".into(), Value::from(r.len()));
    j.insert(units.replace(' ', "_"), Value::from(c.units_read));
    let _ = writeln!(text, "skipped      {}", c.skipped.summary());
    j.insert("skipped".into(), c.skipped.to_json());
    for n in &c.notes {
        let _ = writeln!(text, "note         {n}");
    }
    j.insert("notes".into(), Value::from(c.notes.clone()));
    for w in &c.warnings {
        let _ = writeln!(text, "warning      {w}");
    }
    j.insert(
        "warnings".into(),
        Value::from(
            c.warnings
                .iter()
                .map(ToString::to_string)
                .collect::<Vec<_>>(),
        ),
    );
}
