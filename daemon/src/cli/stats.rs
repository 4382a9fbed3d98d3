//! `rigd stats`: descriptive statistics, tests of equal variances, one-way ANOVA, Tukey HSD with
//! letters, Welch's ANOVA and Games–Howell for a tidy CSV of (group, value) rows.
//!
//! The analysis and its text rendering are [`rig_stats`] ([`rig_stats::StatsReport::to_text`]);
//! this module reads the input and prints the result.

use std::path::PathBuf;

use super::CliError;
use rig_stats::analyze_pairs;
use rig_stats::input::read_tidy_csv_file;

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
        let store = crate::store::Store::open_read(&args.db.path()?).map_err(CliError::new)?;
        let pairs = crate::campaign::report::ordered_masses(&store, id).map_err(CliError::new)?;
        let source = format!("campaign {id}");
        let title = format!("mass_g by treatment (campaign {id}, valid runs)");
        print!("{}", render(&pairs, &source, &title, args.json)?);
        return Ok(());
    }
    let Some(file) = args.file else {
        return Err(CliError::new("give FILE.csv or --campaign ID"));
    };
    let pairs = read_tidy_csv_file(&file, &args.group, &args.value).map_err(CliError::new)?;
    let source = file.display().to_string();
    let title = format!("{} by {} ({source})", args.value, args.group);
    let out = render(&pairs, &source, &title, args.json)?;
    print!("{out}");
    Ok(())
}

/// Analyse `(group, value)` pairs and render the report: JSON (one object and a newline) or the
/// text tables under `title`. `source` names the data in error messages (a file, a campaign).
fn render(
    pairs: &[(String, f64)],
    source: &str,
    title: &str,
    json: bool,
) -> Result<String, CliError> {
    let report = analyze_pairs(pairs).map_err(|e| CliError::new(format!("{source}: {e}")))?;
    if json {
        let mut s = serde_json::to_string_pretty(&report)
            .map_err(|e| CliError::new(format!("{source}: cannot encode JSON: {e}")))?;
        s.push('\n');
        Ok(s)
    } else {
        Ok(report.to_text(title))
    }
}
