//! `rigd runs`: list stored runs; `rigd runs show ID`: one run in full (metadata, transitions,
//! balance series, rate curve, stored files: the capture and its analysis).

use super::CliError;
use super::DbArgs;
use crate::store::{iso_utc, Store};

/// Arguments of `rigd runs`.
#[derive(Debug, clap::Args)]
#[command(args_conflicts_with_subcommands = true)]
pub struct Args {
    /// Show one run.
    #[command(subcommand)]
    pub action: Option<Action>,
    /// The database.
    #[command(flatten)]
    pub db: DbArgs,
    /// Only this campaign's runs.
    #[arg(long, value_name = "ID")]
    pub campaign: Option<i64>,
    /// JSON instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// `rigd runs` subcommands.
#[derive(Debug, clap::Subcommand)]
pub enum Action {
    /// Show one run in full.
    Show(ShowArgs),
}

/// Arguments of `rigd runs show`.
#[derive(Debug, clap::Args)]
pub struct ShowArgs {
    /// Run id.
    pub id: i64,
    /// The database.
    #[command(flatten)]
    pub db: DbArgs,
    /// JSON instead of text.
    #[arg(long)]
    pub json: bool,
}

/// Run `rigd runs`.
pub fn run(args: Args) -> Result<(), CliError> {
    match args.action {
        Some(Action::Show(s)) => show(s),
        None => list(args),
    }
}

fn list(args: Args) -> Result<(), CliError> {
    let store = Store::open_read(&args.db.path()?).map_err(CliError::new)?;
    if let Some(c) = args.campaign {
        store.campaign(c).map_err(CliError::new)?;
    }
    let runs = store.runs(args.campaign).map_err(CliError::new)?;
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&runs).map_err(CliError::new)?
        );
        return Ok(());
    }
    println!(
        "{:>5} {:>4} {:>4}  {:<16} {:>4} {:>3}  {:<11} {:<12} {:>9}  started",
        "run", "camp", "pos", "treatment", "rep", "try", "status", "state", "mass/g"
    );
    for r in runs {
        let status = match (r.status.as_str(), r.flagged) {
            ("completed", Some(true)) => "FLAGGED".to_string(),
            (s, _) => s.to_string(),
        };
        println!(
            "{:>5} {:>4} {:>4}  {:<16} {:>4} {:>3}  {:<11} {:<12} {:>9}  {}",
            r.id,
            r.campaign_id,
            r.position + 1,
            r.treatment,
            r.replicate,
            r.attempt,
            status,
            r.state,
            r.mass_g.map(|m| format!("{m:.2}")).unwrap_or_default(),
            iso_utc(r.started_unix_s)
        );
    }
    Ok(())
}

fn show(args: ShowArgs) -> Result<(), CliError> {
    let store = Store::open_read(&args.db.path()?).map_err(CliError::new)?;
    let table = store.run_row(args.id).map_err(CliError::new)?;
    let transitions = store.transitions(args.id).map_err(CliError::new)?;
    let balance = store.balance_series(args.id).map_err(CliError::new)?;
    let curve = store.rate_curve(args.id).map_err(CliError::new)?;
    let files = store.captures(args.id).map_err(CliError::new)?;
    let row = &table.rows[0];
    if args.json {
        let run: serde_json::Map<String, serde_json::Value> = table
            .columns
            .iter()
            .cloned()
            .zip(row.iter().cloned())
            .collect();
        let value = serde_json::json!({
            "run": run,
            "transitions": transitions.iter().map(|t| serde_json::json!({
                "seq": t.seq, "from": t.from, "to": t.to, "t_unix_s": t.t_unix_s,
                "t_utc": iso_utc(t.t_unix_s), "reason": t.reason,
            })).collect::<Vec<_>>(),
            "balance": balance.iter().map(|b| serde_json::json!([b.t_unix_s, b.mass_g, b.stable])).collect::<Vec<_>>(),
            "rate_curve": curve,
            "files": files.iter().map(|(kind, path)| serde_json::json!({"kind": kind, "path": path.display().to_string()})).collect::<Vec<_>>(),
        });
        println!(
            "{}",
            serde_json::to_string_pretty(&value).map_err(CliError::new)?
        );
        return Ok(());
    }
    for (c, v) in table.columns.iter().zip(row) {
        let text = match v {
            serde_json::Value::Null => continue,
            serde_json::Value::String(s) => s.clone(),
            other => other.to_string(),
        };
        println!("{c:<24} {text}");
    }
    println!("\ntransitions:");
    let t0 = transitions.first().map(|t| t.t_unix_s).unwrap_or(0.0);
    for t in &transitions {
        println!(
            "  {:>2}  {}  +{:>8.2} s  {} → {}{}",
            t.seq,
            iso_utc(t.t_unix_s),
            t.t_unix_s - t0,
            t.from,
            t.to,
            t.reason
                .as_deref()
                .map(|r| format!("  ({r})"))
                .unwrap_or_default()
        );
    }
    println!("\nbalance series: {} readings", balance.len());
    if let (Some(first), Some(last)) = (balance.first(), balance.last()) {
        println!(
            "  {:.2} g at {} … {:.2} g at {}",
            first.mass_g,
            iso_utc(first.t_unix_s),
            last.mass_g,
            iso_utc(last.t_unix_s)
        );
    }
    if !curve.is_empty() {
        let rates: Vec<f64> = curve.iter().map(|c| c.rate_g_per_s).collect();
        let mean = rates.iter().sum::<f64>() / rates.len() as f64;
        let (lo, hi) = rates
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &r| {
                (a.min(r), b.max(r))
            });
        println!(
            "discharge rate: {} points, mean {mean:.2} g/s, min {lo:.2}, max {hi:.2}",
            curve.len()
        );
    }
    if !files.is_empty() {
        println!("\nfiles:");
        for (kind, path) in &files {
            println!("  {kind:<10} {}", path.display());
        }
    }
    Ok(())
}
