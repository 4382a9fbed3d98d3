//! `rigd analyze`: read a recorded capture (any format [`crate::capture`] knows), or a stored
//! run's (`--run ID`), run the vibration analysis, print the report (text, or one JSON object
//! with `--json`). A capture in which nothing vibrates (motor off) is reported as "no
//! vibration", amplitude 0, as the campaign stores it; `--require-tone` makes that an error.

use super::CliError;
use crate::capture::{self, Capture, Format, ReadOptions};
use rig_analysis::{AnalysisError, AnalysisOptions};
use serde_json::{Map, Value};
use std::io::Read;
use std::path::PathBuf;

/// How standard input is named in messages.
pub const STDIN_LABEL: &str = "<stdin>";

/// Arguments of `rigd analyze`.
#[derive(Debug, clap::Args)]
#[command(group(clap::ArgGroup::new("input").required(true).args(["capture", "run"])))]
pub struct Args {
    /// The capture: rig-capture/1 JSON Lines, a raw byte capture or a WitMotion CSV export
    /// (`-` reads standard input).
    pub capture: Option<PathBuf>,
    /// A stored run instead of a file: its accelerometer capture (from `--db`).
    #[arg(long, value_name = "ID")]
    pub run: Option<i64>,
    /// The database of `--run`.
    #[command(flatten)]
    pub db: super::DbArgs,
    /// Fail (exit 1) when the capture has no vibration tone, instead of reporting "no
    /// vibration" with amplitude 0.
    #[arg(long)]
    pub require_tone: bool,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
    /// Read the capture as this format instead of detecting it.
    #[arg(long, value_enum)]
    pub format: Option<FormatArg>,
    /// The sensor's nominal sample rate, Hz (needed for raw captures and CSVs without times;
    /// overrides a rig-capture header's rate_hz).
    #[arg(
        long = "rate-hz",
        alias = "rate",
        value_name = "HZ",
        allow_negative_numbers = true
    )]
    pub rate: Option<f64>,
    /// The sensor's low-pass bandwidth setting, Hz, for captures whose header does not say
    /// (raw, CSV); overrides a rig-capture header's bandwidth_hz.
    #[arg(
        long = "bandwidth-hz",
        alias = "bandwidth",
        value_name = "HZ",
        allow_negative_numbers = true
    )]
    pub bandwidth: Option<f64>,
}

/// The formats `--format` names (the command line's words for [`Format`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum FormatArg {
    /// `rig-capture/1` JSON Lines: a header object, then one object per received chunk.
    #[value(name = "rig-capture")]
    RigCapture,
    /// The raw bytes of the sensor stream, as received; no host times.
    #[value(name = "raw")]
    Raw,
    /// The CSV (or tab-separated text) WitMotion's PC software exports.
    #[value(name = "witmotion-csv")]
    WitmotionCsv,
}

impl From<FormatArg> for Format {
    fn from(f: FormatArg) -> Self {
        match f {
            FormatArg::RigCapture => Format::RigCapture,
            FormatArg::Raw => Format::Raw,
            FormatArg::WitmotionCsv => Format::WitmotionCsv,
        }
    }
}

/// Run `rigd analyze`.
pub fn run(args: Args) -> Result<(), CliError> {
    let output = analyze_to_string(&args)?;
    print!("{output}");
    Ok(())
}

/// What `rigd analyze` prints, built without printing (for tests and embedding).
pub fn analyze_to_string(args: &Args) -> Result<String, CliError> {
    let options = ReadOptions {
        format: args.format.map(Format::from),
        rate_hz: args.rate,
    };
    let path = match (&args.capture, args.run) {
        (Some(p), _) => p.clone(),
        (None, Some(run)) => stored_capture(&args.db, run)?,
        (None, None) => return Err(CliError::usage("give a CAPTURE file or --run ID")),
    };
    let from_stdin = path.as_os_str() == "-";
    let label = if from_stdin {
        STDIN_LABEL.to_owned()
    } else {
        path.display().to_string()
    };
    let bandwidth_hz = match args.bandwidth {
        Some(bw) if !(bw.is_finite() && bw > 0.0) => {
            return Err(CliError::new(format!(
                "{label}: --bandwidth-hz must be a positive number of Hz, not {bw}"
            )))
        }
        other => other,
    };
    let mut capture = if from_stdin {
        let mut bytes = Vec::new();
        std::io::stdin()
            .lock()
            .read_to_end(&mut bytes)
            .map_err(|e| CliError::new(format!("{label}: cannot read: {e}")))?;
        capture::read_capture_bytes(&label, &bytes, &options)
    } else {
        capture::read_capture(&path, &options)
    }
    .map_err(CliError::new)?;
    if bandwidth_hz.is_some() {
        capture.record.bandwidth_hz = bandwidth_hz;
    }
    let mut report = match capture::analyze_capture(&capture, &AnalysisOptions::default()) {
        Ok(r) => r,
        Err(e @ AnalysisError::NoTone { .. }) if !args.require_tone => {
            return no_vibration(&label, &capture, &e.to_string(), args.json);
        }
        Err(e) => return Err(CliError::new(format!("{label}: {e}"))),
    };
    let capture_warnings: Vec<String> = capture
        .warnings
        .iter()
        .map(|w| format!("capture {w}"))
        .collect();
    report.warnings.splice(0..0, capture_warnings);
    if args.json {
        let mut value = serde_json::to_value(&report)
            .map_err(|e| CliError::new(format!("{label}: cannot serialise the report: {e}")))?;
        if let Value::Object(map) = &mut value {
            map.insert("source".into(), source_json(&label, &capture));
        }
        let mut text = serde_json::to_string_pretty(&value)
            .map_err(|e| CliError::new(format!("{label}: cannot serialise the report: {e}")))?;
        text.push('\n');
        Ok(text)
    } else {
        let mut text = format!("capture      {label}: {}\n", capture.summary());
        text.push_str(&report.to_string());
        if !text.ends_with('\n') {
            text.push('\n');
        }
        Ok(text)
    }
}

/// The accelerometer capture stored for run `run` in the database of `db`.
fn stored_capture(db: &super::DbArgs, run: i64) -> Result<PathBuf, CliError> {
    let store = crate::store::Store::open_read(&db.existing()?).map_err(CliError::new)?;
    let files = store.captures(run).map_err(CliError::new)?;
    if files.is_empty() {
        // Say whether the run is there at all.
        store.run_row(run).map_err(CliError::new)?;
    }
    files
        .into_iter()
        .find(|(kind, _)| kind == crate::procedure::measure::ACCEL_CAPTURE_KIND)
        .map(|(_, path)| path)
        .ok_or_else(|| {
            CliError::new(format!(
                "run {run} has no stored accelerometer capture (it ended before its collection)"
            ))
        })
}

/// The report of a capture in which nothing vibrates: amplitude 0, speed 0, no frequency, and
/// why (what the campaign stores for such a run).
fn no_vibration(label: &str, capture: &Capture, why: &str, json: bool) -> Result<String, CliError> {
    if json {
        let mut m = Map::new();
        m.insert("vibration".into(), Value::Bool(false));
        m.insert("frequency_hz".into(), Value::Null);
        m.insert("speed_rpm".into(), Value::from(0.0));
        m.insert("amplitude_mm".into(), Value::from(0.0));
        m.insert("no_vibration".into(), Value::from(why));
        let mut warnings: Vec<Value> = capture
            .warnings
            .iter()
            .map(|w| Value::from(format!("capture {w}")))
            .collect();
        warnings.push(Value::from(format!(
            "no vibration: {why} (use --require-tone to make this an error)"
        )));
        m.insert("warnings".into(), Value::Array(warnings));
        m.insert("source".into(), source_json(label, capture));
        let mut text = serde_json::to_string_pretty(&Value::Object(m))
            .map_err(|e| CliError::new(format!("{label}: cannot serialise the report: {e}")))?;
        text.push('\n');
        return Ok(text);
    }
    let mut text = format!("capture      {label}: {}\n", capture.summary());
    text.push_str(&format!(
        "no vibration amplitude 0 mm, speed 0 r/min: {why}\n"
    ));
    for w in &capture.warnings {
        text.push_str(&format!("warning      capture {w}\n"));
    }
    Ok(text)
}

/// The `source` object of the JSON output: where the data came from.
fn source_json(label: &str, capture: &Capture) -> Value {
    let mut m = Map::new();
    m.insert("path".into(), Value::from(label));
    m.insert("format".into(), Value::from(capture.format.name()));
    m.insert("detected".into(), Value::from(capture.detected));
    m.insert("samples".into(), Value::from(capture.record.len()));
    let unit = match capture.format {
        Format::RigCapture => "chunks",
        Format::Raw => "bytes",
        Format::WitmotionCsv => "rows",
    };
    m.insert(unit.into(), Value::from(capture.units_read));
    m.insert(
        "arrivals".into(),
        Value::from(capture.record.arrivals.len()),
    );
    let mut other = Map::new();
    for line in &capture.other_lines {
        let n = other.get(&line.dev).and_then(Value::as_u64).unwrap_or(0);
        other.insert(line.dev.clone(), Value::from(n + 1));
    }
    m.insert("other_device_lines".into(), Value::Object(other));
    if let Some(header) = &capture.header {
        m.insert("header".into(), Value::Object(header.to_json()));
    }
    Value::Object(m)
}
