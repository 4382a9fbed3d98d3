//! The end-of-campaign report: what ran, the treatments without a valid run (and why), the
//! statistics of the valid masses (a verdict line, then a table like the study's Table 14, the
//! ANOVA, the Tukey groups) and where the data are, with commands to paste.

use crate::store::{Attempt, Store, StoreError, TreatmentTally};
use rig_stats::StatsReport;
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
        "  {} of {} planned runs valid; {} in all ({} flagged, {} aborted, {} interrupted)",
        p.done,
        p.planned,
        count(p.attempts as usize, "run"),
        p.flagged,
        p.aborted,
        p.interrupted
    );
    let _ = writeln!(
        s,
        "  rig {}; run order {} (seed {}); {} per treatment",
        c.rig,
        c.run_order,
        c.seed,
        count(c.replicates as usize, "replicate")
    );
    if c.status == crate::store::CampaignStatus::Completed {
        for line in lacking_valid_runs(store, id)? {
            let _ = writeln!(s, "  NO VALID RUN: {line}");
        }
    }
    Ok(s)
}

/// `n` and the word, in the plural unless `n` is 1: `1 replicate`, `20 replicates`.
pub fn count(n: usize, word: &str) -> String {
    if n == 1 {
        format!("1 {word}")
    } else {
        format!("{n} {word}s")
    }
}

/// The treatments of campaign `id` without a single valid run, each as one line saying why:
/// `fast-small: 0 of 2 replicates valid, all 6 attempts flagged: amplitude 1.2 mm vs 0.2 ± 0.03 mm`.
pub fn lacking_valid_runs(store: &Store, id: i64) -> Result<Vec<String>, StoreError> {
    Ok(store
        .treatment_tallies(id)?
        .iter()
        .filter(|t| t.valid == 0 && t.planned > 0)
        .map(why_no_valid_run)
        .collect())
}

/// One treatment's account as a line (see [`lacking_valid_runs`]).
pub fn why_no_valid_run(t: &TreatmentTally) -> String {
    let head = format!(
        "{}: {} of {} valid",
        t.treatment,
        t.valid,
        count(t.planned as usize, "replicate")
    );
    if t.attempts.is_empty() {
        return format!("{head}, never run");
    }
    // Each kind of outcome with its most frequent reason.
    let mut kinds: Vec<(&str, Vec<&str>)> = Vec::new();
    for a in &t.attempts {
        let (kind, reason) = match a {
            Attempt::Flagged(r) => ("flagged", r.as_str()),
            Attempt::Aborted(r) => ("aborted", r.as_str()),
            Attempt::Interrupted(r) => ("interrupted", r.as_str()),
            Attempt::Running => ("running", ""),
            Attempt::Valid => ("valid", ""),
        };
        match kinds.iter_mut().find(|(k, _)| *k == kind) {
            Some((_, reasons)) => reasons.push(reason),
            None => kinds.push((kind, vec![reason])),
        }
    }
    let commonest = |reasons: &[&str]| -> String {
        let mut best: Option<(&str, usize)> = None;
        for r in reasons.iter().filter(|r| !r.is_empty()) {
            let n = reasons.iter().filter(|x| *x == r).count();
            if best.is_none_or(|(_, m)| n > m) {
                best = Some((r, n));
            }
        }
        best.map(|(r, _)| format!(": {r}")).unwrap_or_default()
    };
    let n = t.attempts.len();
    if let [(kind, reasons)] = kinds.as_slice() {
        let all = if n == 1 { "its 1 attempt" } else { "all" };
        let attempts = if n == 1 {
            String::new()
        } else {
            format!(" {n} attempts")
        };
        return format!("{head}, {all}{attempts} {kind}{}", commonest(reasons));
    }
    let parts: Vec<String> = kinds
        .iter()
        .map(|(kind, reasons)| format!("{} {kind}{}", reasons.len(), commonest(reasons)))
        .collect();
    format!("{head}, {}: {}", count(n, "attempt"), parts.join("; "))
}

/// The data-location footer, as text: where the data are and commands to paste.
pub fn footer(store: &Store, id: i64) -> String {
    let loc = data_location(store, id);
    let db = shell_quote(&loc.database);
    let mut s = format!(
        "Data: database {} (campaign {id}); raw captures in {}\n  \
         rigd runs --db {db} --campaign {id}\n  \
         rigd export --campaign {id} --csv --valid --db {db} -o campaign-{id}.csv   (the valid runs: for statistics)\n  \
         rigd export --campaign {id} --csv --db {db}   (every attempt, flagged, aborted and interrupted ones too)\n  \
         rigd export --campaign {id} --csv --series balance --db {db}   (or rate-curve)\n  \
         rigd stats --campaign {id} --db {db}\n",
        loc.database, loc.captures
    );
    if let Some(run) = store
        .runs(Some(id))
        .ok()
        .and_then(|runs| runs.into_iter().rev().find(|r| r.status == "completed"))
    {
        let _ = writeln!(
            s,
            "  rigd analyze --run {} --db {db}   (a run's stored excitation, e.g. run {})",
            run.id, run.id
        );
    }
    s
}

/// `s` as one shell word: as it is when it has only safe characters, else single-quoted.
pub fn shell_quote(s: &str) -> String {
    if !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || "/._-+:@".contains(c))
    {
        s.to_string()
    } else {
        format!("'{}'", s.replace('\'', "'\\''"))
    }
}

/// What to conclude, in one line: do the treatments differ, are the variances equal (Levene),
/// and which post-hoc table to read (Tukey when they are, Games–Howell when not).
/// `Treatments differ (ANOVA p < 0.001); variances equal (Levene p = 0.920): read Tukey`.
pub fn verdict(report: &StatsReport) -> String {
    use rig_stats::report::{p_clause, ALPHA};
    let differ = |p: f64| {
        if p < ALPHA {
            "Treatments differ"
        } else {
            "Treatments do not differ"
        }
    };
    match report
        .levene
        .as_ref()
        .map(|l| l.p)
        .filter(|p| p.is_finite())
    {
        Some(lp) if lp < ALPHA => {
            let test = match report.welch.as_ref() {
                Some(w) => format!("{} (Welch's ANOVA {})", differ(w.p), p_clause(w.p)),
                None => "Welch's ANOVA not available".to_string(),
            };
            format!(
                "{test}; variances differ (Levene {}): read Games–Howell",
                p_clause(lp)
            )
        }
        levene => {
            let test = match report.anova.as_ref() {
                Some(a) => format!("{} (ANOVA {})", differ(a.p), p_clause(a.p)),
                None => "ANOVA not available".to_string(),
            };
            match levene {
                Some(lp) => format!(
                    "{test}; variances equal (Levene {}): read Tukey",
                    p_clause(lp)
                ),
                None => format!("{test}; variances not testable (Levene undefined): read Tukey"),
            }
        }
    }
}

/// The verdict line, a blank line, then the report's tables under `title`.
pub fn report_text(report: &StatsReport, title: &str) -> String {
    format!("{}\n\n{}", verdict(report), report.to_text(title))
}

/// The report as a JSON object, with the verdict line under `verdict`.
pub fn report_json(report: &StatsReport) -> serde_json::Value {
    let mut value = serde_json::to_value(report)
        .unwrap_or_else(|e| serde_json::json!({ "error": e.to_string() }));
    if let serde_json::Value::Object(m) = &mut value {
        m.insert("verdict".into(), serde_json::Value::from(verdict(report)));
    }
    value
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
        Ok(report) => report_text(&report, &title),
        Err(e) => {
            // No comparison, but what is valid is still summarised.
            let mut s = format!("No comparison of treatments: campaign {id}: {e}\n");
            for g in rig_stats::groups_from_pairs(pairs) {
                match rig_stats::descriptive::summarize(&g) {
                    Ok(d) => {
                        let _ = writeln!(
                            s,
                            "  {}: n {}, mean {:.3} g, SD {:.3} g, 95 % CI {:.3}–{:.3} g",
                            d.name, d.n, d.mean, d.sd, d.ci95[0], d.ci95[1]
                        );
                    }
                    Err(_) => {
                        let _ = writeln!(
                            s,
                            "  {}: {}: {}",
                            g.name,
                            count(g.values.len(), "valid run"),
                            g.values
                                .iter()
                                .map(|m| format!("{m:.3} g"))
                                .collect::<Vec<_>>()
                                .join(", ")
                        );
                    }
                }
            }
            s
        }
    }
}

/// The statistics of the valid masses as JSON (the `rigd stats --json` object), or
/// `{"error": ...}` when they cannot be computed.
pub fn statistics_json(pairs: &[(String, f64)]) -> serde_json::Value {
    match rig_stats::analyze_pairs(pairs) {
        Ok(report) => report_json(&report),
        Err(e) => serde_json::json!({ "error": e.to_string() }),
    }
}
