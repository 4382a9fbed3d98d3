//! `rigd export --campaign ID --csv|--json`: a tidy table, one row per run with all its
//! metadata (`--valid`: only the runs that count, ready for `rigd stats`); `--series
//! balance|rate-curve`: the runs' time series instead, one row per sample (balance readings, or
//! points of the discharge-rate curve) with the run's identity in front. The CSV keeps machine
//! values (`true`/`false`, full precision, Unix seconds beside ISO times); `position` counts
//! from 1, as everywhere.

use super::CliError;
use super::DbArgs;
use crate::store::{Series, Store, Table};
use std::io::Write;
use std::path::PathBuf;

/// Arguments of `rigd export`.
#[derive(Debug, clap::Args)]
#[command(group(clap::ArgGroup::new("format").required(true).args(["csv", "json"])))]
#[command(group(clap::ArgGroup::new("which").required(true).args(["campaign", "campaign_id"])))]
pub struct Args {
    /// Campaign id.
    #[arg(long, value_name = "ID")]
    pub campaign: Option<i64>,
    /// The campaign id as a positional argument (the older spelling of --campaign).
    #[arg(hide = true, value_name = "ID")]
    pub campaign_id: Option<i64>,
    /// Tidy CSV (one row per run).
    #[arg(long)]
    pub csv: bool,
    /// JSON: an array of one object per run.
    #[arg(long)]
    pub json: bool,
    /// Only the runs that count (completed, not flagged): ready for `rigd stats`.
    #[arg(long)]
    pub valid: bool,
    /// Export a time series instead of one row per run: every balance reading, or every point
    /// of the discharge-rate curves (long format, one row per sample).
    #[arg(long, value_enum, value_name = "SERIES")]
    pub series: Option<SeriesArg>,
    /// Write to this file (atomically) instead of standard output.
    #[arg(long, short, value_name = "FILE")]
    pub out: Option<PathBuf>,
    /// The database.
    #[command(flatten)]
    pub db: DbArgs,
}

/// The series `--series` names (the command line's words for [`Series`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum SeriesArg {
    /// Every balance reading of every run.
    Balance,
    /// The discharge-rate curve of every completed run.
    RateCurve,
}

impl From<SeriesArg> for Series {
    fn from(s: SeriesArg) -> Self {
        match s {
            SeriesArg::Balance => Series::Balance,
            SeriesArg::RateCurve => Series::RateCurve,
        }
    }
}

/// One cell's CSV text: empty for null, strings as they are, numbers as JSON writes them.
fn csv_field(v: &serde_json::Value) -> String {
    match v {
        serde_json::Value::Null => String::new(),
        serde_json::Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

/// The table as CSV (RFC 4180 quoting, `\n` line ends), header first.
pub fn to_csv(t: &Table) -> Result<Vec<u8>, csv::Error> {
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record(&t.columns)?;
    for row in &t.rows {
        w.write_record(row.iter().map(csv_field))?;
    }
    w.into_inner().map_err(|e| e.into_error().into())
}

/// The table as a JSON array of objects.
pub fn to_json(t: &Table) -> Result<String, serde_json::Error> {
    let rows: Vec<serde_json::Map<String, serde_json::Value>> = t
        .rows
        .iter()
        .map(|r| t.columns.iter().cloned().zip(r.iter().cloned()).collect())
        .collect();
    serde_json::to_string_pretty(&rows)
}

/// Run `rigd export`.
pub fn run(args: Args) -> Result<(), CliError> {
    let Some(id) = args.campaign.or(args.campaign_id) else {
        return Err(CliError::usage("give the campaign: --campaign ID"));
    };
    let store = Store::open_read(&args.db.existing()?).map_err(CliError::new)?;
    super::known_campaign(&store, id)?;
    let table = match args.series {
        None => store.export(id, args.valid),
        Some(series) => store.export_series(id, series.into(), args.valid),
    }
    .map_err(CliError::new)?;
    let text = if args.csv {
        to_csv(&table).map_err(|e| CliError::new(format!("CSV: {e}")))?
    } else {
        let mut s = to_json(&table).map_err(CliError::new)?;
        s.push('\n');
        s.into_bytes()
    };
    match args.out {
        None => {
            let mut out = std::io::stdout().lock();
            match out.write_all(&text).and_then(|_| out.flush()) {
                // `rigd export … | head`: the reader has what it wanted.
                Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
                other => other.map_err(|e| CliError::new(format!("standard output: {e}"))),
            }
        }
        Some(path) => crate::capture::write_atomically(&path, |out| out.write_all(&text))
            .map_err(|e| CliError::new(format!("{}: {e}", path.display()))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::procedure::driver::RunSink;
    use crate::store::test_support::{begin, record, store, stored_campaign};
    use rig_config::campaign::RunMetadata;

    #[test]
    fn csv_quotes_what_needs_it() {
        let t = Table {
            columns: vec!["a".into(), "b".into()],
            rows: vec![vec![serde_json::json!("x, \"y\""), serde_json::Value::Null]],
        };
        assert_eq!(to_csv(&t).unwrap(), b"a,b\n\"x, \"\"y\"\"\",\n");
    }

    #[test]
    fn header_is_quoted_too() {
        let t = Table {
            columns: vec!["t, s".into(), "say \"g\"".into()],
            rows: vec![vec![serde_json::json!(1.5), serde_json::json!(true)]],
        };
        assert_eq!(
            to_csv(&t).unwrap(),
            b"\"t, s\",\"say \"\"g\"\"\"\n1.5,true\n"
        );
    }

    /// The export's columns, in order: the runs' fields, then an ISO twin of each Unix time.
    const HEADER: [&str; 60] = [
        "campaign_id",
        "campaign",
        "run_id",
        "position",
        "treatment",
        "replicate",
        "block",
        "attempt",
        "status",
        "state",
        "flagged",
        "flag_reasons",
        "abort_reason",
        "nominal_frequency_hz",
        "nominal_speed_rpm",
        "nominal_amplitude_mm",
        "achieved_speed_rpm",
        "measured_speed_rpm",
        "measured_frequency_hz",
        "measured_amplitude_mm",
        "excitation_method",
        "live_speed_rpm",
        "live_amplitude_mm",
        "speed_ok",
        "amplitude_ok",
        "excitation_quality",
        "excitation_conditions",
        "tare_g",
        "final_g",
        "mass_g",
        "discharge_cv_percent",
        "balance_readings",
        "rate_curve_points",
        "hopper_charge_kg",
        "hopper_charge_source",
        "metering_speed_rpm",
        "settle_s",
        "collect_s",
        "operator",
        "urea_lot",
        "fresh_urea",
        "temperature_c",
        "temperature_source",
        "rh_percent",
        "rh_source",
        "started_unix_s",
        "collect_start_unix_s",
        "collect_end_unix_s",
        "ended_unix_s",
        "software_version",
        "config_version",
        "rig",
        "seed",
        "run_order",
        "notes",
        "captures",
        "started_utc",
        "collect_start_utc",
        "collect_end_utc",
        "ended_utc",
    ];

    #[test]
    fn commas_quotes_and_newlines_round_trip_through_a_csv_reader() {
        let (_dir, mut store) = store();
        // Treatments `no-vibration` and `fast, "odd"`, two replicates each.
        let (c, plan, id) = stored_campaign(&mut store);
        let operator = "Wu, \"J.\"";
        let notes = "line one\nline two, \"quoted\"\r\nend";
        let meta = RunMetadata {
            operator: Some(operator.into()),
            notes: Some(notes.into()),
            ..RunMetadata::default()
        };
        for i in 0..plan.len() {
            let t0 = 1_796_900_000.0 + 100.0 * i as f64;
            let run = begin(&mut store, id, &meta, t0);
            store
                .run_sink(run)
                .record(&record(100.0 + i as f64, t0, Vec::new()))
                .unwrap();
        }
        let table = store.export(id, false).unwrap();
        let bytes = to_csv(&table).unwrap();

        let mut reader = csv::Reader::from_reader(bytes.as_slice());
        let header: Vec<String> = reader.headers().unwrap().iter().map(String::from).collect();
        assert_eq!(header, HEADER);
        let col = |name: &str| HEADER.iter().position(|h| *h == name).unwrap();
        let records: Vec<csv::StringRecord> = reader.records().map(Result::unwrap).collect();
        assert_eq!(records.len(), plan.len());
        for r in &records {
            assert_eq!(r.len(), HEADER.len());
            assert_eq!(&r[col("operator")], operator);
            assert_eq!(&r[col("notes")], notes);
            assert_eq!(&r[col("campaign")], c.name);
            assert_eq!(&r[col("status")], "completed");
            assert_eq!(&r[col("abort_reason")], "");
        }
        let mut treatments: Vec<&str> = records.iter().map(|r| &r[col("treatment")]).collect();
        treatments.sort_unstable();
        treatments.dedup();
        assert_eq!(treatments, ["fast, \"odd\"", "no-vibration"]);
        let masses: Vec<f64> = records
            .iter()
            .map(|r| r[col("mass_g")].parse().unwrap())
            .collect();
        assert_eq!(masses, [100.0, 101.0, 102.0, 103.0]);
    }
}
