//! `rigd export CAMPAIGN --csv|--json`: a tidy table, one row per run with all its metadata;
//! `--series balance|rate-curve`: the runs' time series instead, one row per sample (balance
//! readings, or points of the discharge-rate curve) with the run's identity in front.

use super::CliError;
use super::DbArgs;
use crate::store::{Series, Store, Table};
use std::io::Write;
use std::path::PathBuf;

/// Arguments of `rigd export`.
#[derive(Debug, clap::Args)]
#[command(group(clap::ArgGroup::new("format").required(true).args(["csv", "json"])))]
pub struct Args {
    /// Campaign id.
    pub campaign: i64,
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
    pub series: Option<Series>,
    /// Write to this file (atomically) instead of standard output.
    #[arg(long, short, value_name = "FILE")]
    pub out: Option<PathBuf>,
    /// The database.
    #[command(flatten)]
    pub db: DbArgs,
}

/// Quote a CSV field when it needs it.
fn csv_field(v: &serde_json::Value) -> String {
    let s = match v {
        serde_json::Value::Null => return String::new(),
        serde_json::Value::String(s) => s.clone(),
        other => other.to_string(),
    };
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s
    }
}

/// The table as CSV.
pub fn to_csv(t: &Table) -> String {
    let mut out = t.columns.join(",");
    out.push('\n');
    for row in &t.rows {
        let fields: Vec<String> = row.iter().map(csv_field).collect();
        out.push_str(&fields.join(","));
        out.push('\n');
    }
    out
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
    let store = Store::open_read(&args.db.path()?).map_err(CliError::new)?;
    let table = match args.series {
        None => store.export(args.campaign, args.valid),
        Some(series) => store.export_series(args.campaign, series, args.valid),
    }
    .map_err(CliError::new)?;
    let text = if args.csv {
        to_csv(&table)
    } else {
        let mut s = to_json(&table).map_err(CliError::new)?;
        s.push('\n');
        s
    };
    match args.out {
        None => {
            let mut out = std::io::stdout().lock();
            out.write_all(text.as_bytes())
                .and_then(|_| out.flush())
                .map_err(|e| CliError::new(format!("standard output: {e}")))
        }
        Some(path) => crate::capture::write_atomically(&path, |out| out.write_all(text.as_bytes()))
            .map_err(|e| CliError::new(format!("{}: {e}", path.display()))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_quotes_what_needs_it() {
        let t = Table {
            columns: vec!["a".into(), "b".into()],
            rows: vec![vec![serde_json::json!("x, \"y\""), serde_json::Value::Null]],
        };
        assert_eq!(to_csv(&t), "a,b\n\"x, \"\"y\"\"\",\n");
    }
}
