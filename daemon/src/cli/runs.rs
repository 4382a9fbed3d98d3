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
    let store = Store::open_read(&args.db.existing()?).map_err(CliError::new)?;
    if let Some(c) = args.campaign {
        super::known_campaign(&store, c)?;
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
            r.position,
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
    let store = Store::open_read(&args.db.existing()?).map_err(CliError::new)?;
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
        let Some(text) = for_people(c, v) else {
            continue;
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
            "discharge rate: {} points, mean {mean:.2} g/s, min {lo:.2} g/s, max {hi:.2} g/s",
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

/// The columns that hold yes/no (stored as 0/1).
const YES_NO: [&str; 4] = ["flagged", "speed_ok", "amplitude_ok", "fresh_urea"];

/// One field of a run as people read it: rounded with its unit (`1.203 mm`, `3498 r/min`),
/// yes/no, lists joined; `None` for what is not shown (empty fields, and the Unix times, whose
/// `*_utc` twins are shown).
fn for_people(column: &str, v: &serde_json::Value) -> Option<String> {
    use serde_json::Value;
    if v.is_null() || column.ends_with("_unix_s") {
        return None;
    }
    if YES_NO.contains(&column) {
        let yes = match v {
            Value::Bool(b) => *b,
            Value::Number(n) => n.as_f64().is_some_and(|x| x != 0.0),
            _ => return Some(v.to_string()),
        };
        return Some(if yes { "yes" } else { "no" }.to_string());
    }
    if let Value::String(s) = v {
        if s.is_empty() {
            return None;
        }
        // A stored JSON list (the excitation's quality flags): its items, or none.
        if let Ok(items) = serde_json::from_str::<Vec<String>>(s) {
            return Some(if items.is_empty() {
                "none".to_string()
            } else {
                items.join("; ")
            });
        }
        return Some(s.clone());
    }
    let Some(x) = v.as_f64() else {
        return Some(v.to_string());
    };
    if v.is_i64() || v.is_u64() {
        return Some(v.to_string());
    }
    // (suffix, decimals, unit) of the measured quantities.
    const UNITS: [(&str, usize, &str); 9] = [
        ("_mm", 3, "mm"),
        ("_rpm", 0, "r/min"),
        ("_hz", 2, "Hz"),
        ("_kg", 3, "kg"),
        ("_g", 2, "g"),
        ("_percent", 1, "%"),
        ("_c", 1, "°C"),
        ("_s", 1, "s"),
        ("_m", 4, "m"),
    ];
    Some(
        match UNITS.iter().find(|(suffix, _, _)| column.ends_with(suffix)) {
            Some((_, decimals, unit)) => format!("{x:.decimals$} {unit}"),
            None => format!("{x:.3}"),
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn fields_read_as_figures_with_units_and_yes_or_no() {
        let cases = [
            ("measured_amplitude_mm", json!(1.2034567), Some("1.203 mm")),
            ("achieved_speed_rpm", json!(3498.61), Some("3499 r/min")),
            ("measured_frequency_hz", json!(58.3123), Some("58.31 Hz")),
            ("mass_g", json!(101.23456), Some("101.23 g")),
            ("hopper_charge_kg", json!(1.0), Some("1.000 kg")),
            ("discharge_cv_percent", json!(12.345), Some("12.3 %")),
            ("temperature_c", json!(21.04), Some("21.0 °C")),
            ("settle_s", json!(150.0), Some("150.0 s")),
            ("flagged", json!(1), Some("yes")),
            ("speed_ok", json!(0), Some("no")),
            ("fresh_urea", json!(true), Some("yes")),
            ("attempt", json!(2), Some("2")),
            ("excitation_quality", json!("[]"), Some("none")),
            ("excitation_quality", json!("[\"a\",\"b\"]"), Some("a; b")),
            ("treatment", json!("58.33Hz/1.2mm"), Some("58.33Hz/1.2mm")),
            ("started_unix_s", json!(1.8e9), None),
            ("notes", serde_json::Value::Null, None),
            ("collect_start_utc", json!(""), None),
        ];
        for (column, value, shown) in cases {
            assert_eq!(
                for_people(column, &value).as_deref(),
                shown,
                "{column} = {value}"
            );
        }
    }
}
