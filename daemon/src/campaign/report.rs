//! The end-of-campaign report: what ran, the statistics of the valid masses (a table like the
//! study's Table 14, the ANOVA, the Tukey groups) and where the data are.

use crate::store::{Store, StoreError};
use serde::Serialize;
use std::fmt::Write as _;

/// The valid masses of a campaign as (treatment, g), grouped in the campaign's treatment order
/// (so that tables list treatments as the campaign does, not in random run order).
pub fn ordered_masses(store: &Store, id: i64) -> Result<Vec<(String, f64)>, StoreError> {
    let order: Vec<String> = store.treatments(id)?.into_iter().map(|t| t.name).collect();
    let mut pairs = store.valid_masses(id)?;
    pairs.sort_by_key(|(t, _)| order.iter().position(|o| o == t).unwrap_or(usize::MAX));
    Ok(pairs)
}

/// Where a campaign's data are.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DataLocation {
    /// The database file.
    pub database: String,
    /// The raw-capture folder of the campaign.
    pub captures: String,
    /// Campaign id.
    pub campaign_id: i64,
}

/// Where campaign `id`'s data are.
pub fn data_location(store: &Store, id: i64) -> DataLocation {
    let db = std::fs::canonicalize(store.path()).unwrap_or_else(|_| store.path().to_path_buf());
    let captures = store.captures_dir().join(format!("campaign-{id}"));
    let captures = std::fs::canonicalize(&captures).unwrap_or(captures);
    DataLocation {
        database: db.display().to_string(),
        captures: captures.display().to_string(),
        campaign_id: id,
    }
}

/// The campaign's header and progress, as text.
pub fn header(store: &Store, id: i64) -> Result<String, StoreError> {
    let c = store.campaign(id)?;
    let p = store.progress(id)?;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "Campaign {} \"{}\": {}{}",
        c.id,
        c.name,
        c.status.as_str(),
        c.status_note
            .as_deref()
            .map(|n| format!(" ({n})"))
            .unwrap_or_default()
    );
    let _ = writeln!(
        s,
        "  {} of {} planned runs valid; {} runs in all ({} flagged, {} aborted, {} interrupted)",
        p.done, p.planned, p.attempts, p.flagged, p.aborted, p.interrupted
    );
    let _ = writeln!(
        s,
        "  rig {}; run order {} (seed {}); {} replicates per treatment",
        c.rig, c.run_order, c.seed, c.replicates
    );
    Ok(s)
}

/// The data-location footer, as text.
pub fn footer(store: &Store, id: i64) -> String {
    let loc = data_location(store, id);
    let db = shell_quote(&loc.database);
    format!(
        "Data: database {} (campaign {id}); raw captures in {}\n  \
         rigd runs --db {db} --campaign {id}\n  \
         rigd export {id} --csv --db {db}\n  \
         rigd export {id} --csv --series balance --db {db}   (or rate-curve)\n  \
         rigd analyze <raw captures>/run-<run>-accel.jsonl   (a run's stored excitation)\n  \
         rigd stats --campaign {id} --db {db}\n",
        loc.database, loc.captures
    )
}

fn shell_quote(s: &str) -> String {
    if s.chars()
        .all(|c| c.is_ascii_alphanumeric() || "/._-+:@".contains(c))
    {
        s.to_string()
    } else {
        format!("'{}'", s.replace('\'', "'\\''"))
    }
}

/// The statistics of the valid masses as text ([`rig_stats::StatsReport::to_text`]: per-treatment
/// summary like the study's Table 14, Levene, ANOVA, Tukey with letter groups, Welch,
/// Games–Howell); a one-line note when they cannot be computed yet.
pub fn statistics_text(pairs: &[(String, f64)], id: i64) -> String {
    if pairs.is_empty() {
        return "No valid runs yet: no statistics.\n".to_string();
    }
    let title = format!("Discharged mass in campaign {id}'s valid runs, g");
    match rig_stats::analyze_pairs(pairs) {
        Ok(report) => report.to_text(&title),
        Err(e) => format!("Statistics not available: campaign {id}: {e}\n"),
    }
}

/// The statistics of the valid masses as JSON (the `rigd stats --json` object), or
/// `{"error": ...}` when they cannot be computed.
pub fn statistics_json(pairs: &[(String, f64)]) -> serde_json::Value {
    match rig_stats::analyze_pairs(pairs) {
        Ok(report) => serde_json::to_value(&report)
            .unwrap_or_else(|e| serde_json::json!({ "error": e.to_string() })),
        Err(e) => serde_json::json!({ "error": e.to_string() }),
    }
}
