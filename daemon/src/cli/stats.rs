//! `rigd stats`: descriptive statistics, tests of equal variances, one-way ANOVA, Tukey HSD with
//! letters, Welch's ANOVA and Games–Howell for a tidy CSV of (group, value) rows, or for a
//! stored campaign's valid runs; a verdict line says what to conclude before the tables.
//!
//! The analysis and its text rendering are [`rig_stats`] ([`rig_stats::StatsReport::to_text`]);
//! this module reads the input and prints the result. A CSV exported by `rigd export` without
//! `--valid` also holds the runs that do not count (flagged, aborted, interrupted): they are left
//! out, with a warning saying how many.

use std::path::{Path, PathBuf};

use super::CliError;
use crate::campaign::report::{report_json, report_text};
use rig_stats::analyze_pairs;
use rig_stats::input::{read_tidy_csv, InputError};

/// Arguments of `rigd stats`.
#[derive(Debug, clap::Args)]
#[command(group(clap::ArgGroup::new("source").required(true).args(["file", "campaign"])))]
pub struct Args {
    /// Tidy CSV, one row per observation (e.g. one row per run), with a header row.
    pub file: Option<PathBuf>,
    /// A stored campaign instead of a CSV: its valid runs (completed, not flagged).
    #[arg(long, value_name = "ID")]
    pub campaign: Option<i64>,
    /// The database of `--campaign`.
    #[command(flatten)]
    pub db: super::DbArgs,
    /// Print one JSON object instead of the tables.
    #[arg(long)]
    pub json: bool,
    /// Column holding the group (treatment) names.
    #[arg(long, default_value = "treatment", value_name = "COL")]
    pub group: String,
    /// Column holding the numeric values (discharged mass).
    #[arg(long, default_value = "mass_g", value_name = "COL")]
    pub value: String,
}

/// Run `rigd stats`.
pub fn run(args: Args) -> Result<(), CliError> {
    if let Some(id) = args.campaign {
        let path = args.db.existing()?;
        let store = crate::store::Store::open_read(&path).map_err(CliError::new)?;
        super::known_campaign(&store, id)?;
        let pairs = crate::campaign::report::ordered_masses(&store, id).map_err(CliError::new)?;
        let source = format!("campaign {id}");
        let title = format!("mass_g by treatment (campaign {id}, valid runs)");
        print!("{}", render(&pairs, &source, &title, args.json)?);
        return Ok(());
    }
    let Some(file) = args.file else {
        return Err(CliError::new("give FILE.csv or --campaign ID"));
    };
    let label = file.display().to_string();
    let pairs = read_valid_rows(&file, &args.group, &args.value)?;
    let title = format!("{} by {} ({label})", args.value, args.group);
    let out = render(&pairs, &label, &title, args.json)?;
    print!("{out}");
    Ok(())
}

/// The `(group, value)` pairs of a tidy CSV. A `rigd export` table (columns `status` and
/// `flagged`) keeps only its valid runs (completed, not flagged); the others are left out with a
/// warning that says how many and why. Errors name the file and its real line.
fn read_valid_rows(path: &Path, group: &str, value: &str) -> Result<Vec<(String, f64)>, CliError> {
    let label = path.display().to_string();
    let bytes =
        std::fs::read(path).map_err(|e| CliError::new(format!("{label}: cannot read: {e}")))?;
    let Some(kept) = valid_runs_only(&bytes).map_err(|e| CliError::new(format!("{label}: {e}")))?
    else {
        return read_tidy_csv(bytes.as_slice(), &label, group, value).map_err(CliError::new);
    };
    if kept.left_out > 0 {
        eprintln!(
            "rigd: warning: {label}: left out {} of {} that are not valid runs ({}); the statistics use the {} valid ones (`rigd export --campaign ID --csv --valid` exports only those)",
            kept.left_out,
            crate::campaign::report::count(kept.left_out + kept.lines.len(), "row"),
            kept.why.join(", "),
            kept.lines.len()
        );
    }
    read_tidy_csv(kept.csv.as_slice(), &label, group, value).map_err(|e| {
        // Line numbers of the filtered text, back to the file's.
        let real = |line: u64| {
            usize::try_from(line)
                .ok()
                .and_then(|l| l.checked_sub(2))
                .and_then(|i| kept.lines.get(i).copied())
                .unwrap_or(line)
        };
        CliError::new(match e {
            InputError::Empty { file, line, column } => InputError::Empty {
                file,
                line: real(line),
                column,
            },
            InputError::NotANumber {
                file,
                line,
                column,
                text,
            } => InputError::NotANumber {
                file,
                line: real(line),
                column,
                text,
            },
            other => other,
        })
    })
}

/// The valid rows of an export.
struct KeptRows {
    /// The header and the kept rows, as CSV (one line per row: the export's fields have no
    /// line breaks but in `notes`, which is quoted and rewritten on one record).
    csv: Vec<u8>,
    /// The file's line of each kept row, in order.
    lines: Vec<u64>,
    /// Rows left out.
    left_out: usize,
    /// How many of each kind: `2 flagged`, `1 aborted`.
    why: Vec<String>,
}

/// If `bytes` is a `rigd export` table (columns `status` and `flagged`), its valid rows;
/// `None` for any other CSV (read as it is).
fn valid_runs_only(bytes: &[u8]) -> Result<Option<KeptRows>, String> {
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(true)
        .trim(csv::Trim::All)
        .from_reader(bytes);
    let Ok(headers) = reader.headers().cloned() else {
        return Ok(None);
    };
    let col = |name: &str| headers.iter().position(|h| h == name);
    let (Some(status), Some(flagged)) = (col("status"), col("flagged")) else {
        return Ok(None);
    };
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record(&headers).map_err(|e| e.to_string())?;
    let mut lines = Vec::new();
    let mut counts: Vec<(String, usize)> = Vec::new();
    let mut left_out = 0;
    for record in reader.records() {
        // A malformed row is the reader's to report (with its line): keep it as it is.
        let Ok(r) = record else {
            return Ok(None);
        };
        let s = r.get(status).unwrap_or("");
        let f = r.get(flagged).unwrap_or("");
        let flagged_run = matches!(f, "true" | "1" | "yes");
        let kind = match (s, flagged_run) {
            ("completed", false) => None,
            ("completed", true) => Some("flagged".to_string()),
            ("", _) => Some("without status".to_string()),
            (other, _) => Some(other.to_string()),
        };
        match kind {
            None => {
                lines.push(r.position().map_or(0, |p| p.line()));
                w.write_record(&r).map_err(|e| e.to_string())?;
            }
            Some(k) => {
                left_out += 1;
                match counts.iter_mut().find(|(n, _)| *n == k) {
                    Some((_, c)) => *c += 1,
                    None => counts.push((k, 1)),
                }
            }
        }
    }
    let csv = w.into_inner().map_err(|e| e.to_string())?;
    Ok(Some(KeptRows {
        csv,
        lines,
        left_out,
        why: counts.iter().map(|(k, n)| format!("{n} {k}")).collect(),
    }))
}

/// Analyse `(group, value)` pairs and render the report: JSON (one object and a newline) or the
/// verdict line and the text tables under `title`. `source` names the data in error messages
/// (a file, a campaign).
fn render(
    pairs: &[(String, f64)],
    source: &str,
    title: &str,
    json: bool,
) -> Result<String, CliError> {
    let report = analyze_pairs(pairs).map_err(|e| CliError::new(format!("{source}: {e}")))?;
    if json {
        let mut s = serde_json::to_string_pretty(&report_json(&report))
            .map_err(|e| CliError::new(format!("{source}: cannot encode JSON: {e}")))?;
        s.push('\n');
        Ok(s)
    } else {
        Ok(report_text(&report, title))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_export_keeps_its_valid_runs_and_counts_the_others() {
        let csv = "run_id,treatment,status,flagged,mass_g\n\
                   1,a,completed,false,10.5\n\
                   2,a,completed,true,11.0\n\
                   3,b,aborted,,\n\
                   4,b,interrupted,,\n\
                   5,b,completed,false,9.5\n\
                   6,a,completed,true,12.0\n";
        let kept = valid_runs_only(csv.as_bytes()).unwrap().unwrap();
        assert_eq!(kept.left_out, 4);
        assert_eq!(kept.why, ["2 flagged", "1 aborted", "1 interrupted"]);
        assert_eq!(kept.lines, [2, 6]);
        let pairs = read_tidy_csv(kept.csv.as_slice(), "x", "treatment", "mass_g").unwrap();
        assert_eq!(pairs, [("a".to_string(), 10.5), ("b".to_string(), 9.5)]);
        // Any other CSV is read as it is.
        assert!(valid_runs_only(b"treatment,mass_g\na,1\n")
            .unwrap()
            .is_none());
    }
}
