//! The tidy tables of `rigd export` and `rigd runs show`: one row per run with all its metadata,
//! or one row per sample of the runs' time series. Columns are named by the SQL that selects
//! them; every `*_unix_s` column gets an ISO 8601 `*_utc` twin, and capture paths are made
//! absolute. `position` is the run's place in the run order from 1, as everywhere rigd prints
//! it.

use super::{iso_utc, Store, StoreError, VALID};

/// A table of rows for export: column names and JSON values.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Table {
    /// Column names.
    pub columns: Vec<String>,
    /// Rows.
    pub rows: Vec<Vec<serde_json::Value>>,
}

/// The time series a campaign export can hold, one row per sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Series {
    /// Every balance reading of every run.
    Balance,
    /// The discharge-rate curve of every completed run.
    RateCurve,
}

/// A column value as JSON (blobs as null, non-finite reals as null).
fn json_value(v: rusqlite::types::ValueRef<'_>) -> serde_json::Value {
    use rusqlite::types::ValueRef;
    match v {
        ValueRef::Null | ValueRef::Blob(_) => serde_json::Value::Null,
        ValueRef::Integer(x) => serde_json::Value::from(x),
        ValueRef::Real(x) => serde_json::Number::from_f64(x)
            .map(serde_json::Value::Number)
            .unwrap_or(serde_json::Value::Null),
        ValueRef::Text(t) => serde_json::Value::from(String::from_utf8_lossy(t).into_owned()),
    }
}

/// The export's columns, one row per run.
const EXPORT_SELECT: &str = "SELECT
    r.campaign_id, c.name AS campaign, r.id AS run_id, p.position + 1 AS position, r.treatment,
    p.replicate,
    p.block, r.attempt, r.status, r.state, r.flagged, r.flag_reasons, r.abort_reason,
    t.frequency_hz AS nominal_frequency_hz, t.speed_rpm AS nominal_speed_rpm,
    t.amplitude_mm AS nominal_amplitude_mm,
    r.achieved_speed_rpm, r.measured_speed_rpm, r.measured_frequency_hz,
    r.measured_amplitude_mm, r.excitation_method, r.live_speed_rpm, r.live_amplitude_mm,
    r.speed_ok, r.amplitude_ok, r.excitation_quality, r.excitation_conditions, r.tare_g, r.final_g, r.mass_g,
    r.discharge_cv_percent,
    (SELECT COUNT(*) FROM balance_samples b WHERE b.run_id = r.id) AS balance_readings,
    (SELECT COUNT(*) FROM rate_curve k WHERE k.run_id = r.id) AS rate_curve_points,
    r.hopper_charge_kg, r.hopper_charge_source, r.metering_speed_rpm, r.settle_s, r.collect_s,
    r.operator, r.urea_lot, r.fresh_urea, r.temperature_c, r.temperature_source, r.rh_percent,
    r.rh_source, r.started_unix_s, r.collect_start_unix_s, r.collect_end_unix_s,
    r.ended_unix_s, r.software_version, r.config_version, r.rig, c.seed, c.run_order, r.notes,
    (SELECT group_concat(path, ';') FROM captures k WHERE k.run_id = r.id) AS captures
  FROM runs r
  JOIN campaigns c ON c.id = r.campaign_id
  JOIN planned_runs p ON p.id = r.planned_run_id
  JOIN treatments t ON t.campaign_id = r.campaign_id AND t.name = r.treatment";

/// The further condition that keeps only the runs that count, when asked to.
fn valid_condition(valid_only: bool) -> String {
    if valid_only {
        format!("AND {VALID}")
    } else {
        String::new()
    }
}

impl Store {
    /// The tidy export: one row per run with all its metadata; `valid_only` keeps the runs
    /// that count (completed, not flagged).
    pub fn export(&self, campaign: i64, valid_only: bool) -> Result<Table, StoreError> {
        self.campaign(campaign)?;
        let sql = format!(
            "{EXPORT_SELECT} WHERE r.campaign_id = ?1 {} ORDER BY r.id",
            valid_condition(valid_only)
        );
        self.table(&sql, rusqlite::params![campaign])
    }

    /// A tidy export of a campaign's time series, one row per sample with the run's identity
    /// (campaign, run, treatment, replicate, attempt, status, flagged) in front; `valid_only`
    /// keeps the runs that count.
    pub fn export_series(
        &self,
        campaign: i64,
        series: Series,
        valid_only: bool,
    ) -> Result<Table, StoreError> {
        self.campaign(campaign)?;
        let (columns, from) = match series {
            Series::Balance => (
                "b.t_unix_s, b.t_unix_s - r.collect_start_unix_s AS t_s, b.mass_g,
                 b.mass_g - r.tare_g AS discharged_g, b.stable",
                "JOIN balance_samples b ON b.run_id = r.id",
            ),
            Series::RateCurve => (
                "k.t_s, k.rate_g_per_s",
                "JOIN rate_curve k ON k.run_id = r.id",
            ),
        };
        let order = match series {
            Series::Balance => "r.id, b.rowid",
            Series::RateCurve => "r.id, k.t_s",
        };
        let sql = format!(
            "SELECT r.campaign_id, r.id AS run_id, r.treatment, p.replicate, r.attempt,
                r.status, r.flagged, {columns}
             FROM runs r JOIN planned_runs p ON p.id = r.planned_run_id {from}
             WHERE r.campaign_id = ?1 {} ORDER BY {order}",
            valid_condition(valid_only)
        );
        self.table(&sql, rusqlite::params![campaign])
    }

    /// One run's full row (the export's columns).
    pub fn run_row(&self, run_id: i64) -> Result<Table, StoreError> {
        let t = self.table(
            &format!("{EXPORT_SELECT} WHERE r.id = ?1"),
            rusqlite::params![run_id],
        )?;
        if t.rows.is_empty() {
            return Err(StoreError::NoRun(run_id));
        }
        Ok(t)
    }

    fn table(&self, sql: &str, params: &[&dyn rusqlite::ToSql]) -> Result<Table, StoreError> {
        let mut st = self.conn.prepare(sql).map_err(|e| self.err(e))?;
        let columns: Vec<String> = st.column_names().map(|c| c.to_string()).collect();
        let n = columns.len();
        let dir = self.db_dir();
        let rows = st
            .query_map(params, |r| {
                (0..n)
                    .map(|i| Ok(json_value(r.get_ref(i)?)))
                    .collect::<rusqlite::Result<Vec<_>>>()
            })
            .map_err(|e| self.err(e))?;
        let mut rows: Vec<Vec<serde_json::Value>> =
            rows.collect::<Result<_, _>>().map_err(|e| self.err(e))?;
        // Derived columns: ISO times and absolute capture paths.
        let mut out_cols = columns.clone();
        let time_cols: Vec<usize> = columns
            .iter()
            .enumerate()
            .filter(|(_, c)| c.ends_with("_unix_s"))
            .map(|(i, _)| i)
            .collect();
        for &i in &time_cols {
            out_cols.push(columns[i].replace("_unix_s", "_utc"));
        }
        let cap = columns.iter().position(|c| c == "captures");
        for row in &mut rows {
            for &i in &time_cols {
                let iso = row[i].as_f64().map(iso_utc).unwrap_or_default();
                row.push(serde_json::Value::from(iso));
            }
            if let Some(c) = cap {
                if let Some(s) = row[c].as_str() {
                    let abs: Vec<String> = s
                        .split(';')
                        .filter(|p| !p.is_empty())
                        .map(|p| dir.join(p).display().to_string())
                        .collect();
                    row[c] = serde_json::Value::from(abs.join(";"));
                }
            }
        }
        Ok(Table {
            columns: out_cols,
            rows,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::devices::BalanceSample;
    use crate::procedure::bench::CaptureFile;
    use crate::procedure::driver::RunSink;
    use crate::store::test_support::{begin, record};
    use crate::store::test_support::{store, stored_campaign};
    use rig_config::campaign::RunMetadata;
    use std::path::Path;

    const T0: f64 = 1_796_900_000.0;

    /// The value of column `name` in row `i`.
    fn cell<'a>(t: &'a Table, i: usize, name: &str) -> &'a serde_json::Value {
        let c = t.columns.iter().position(|c| c == name).expect(name);
        &t.rows[i][c]
    }

    #[test]
    fn export_rows_carry_the_run_its_iso_times_and_absolute_captures() {
        let (dir, mut store) = store();
        let (_, _, id) = stored_campaign(&mut store);
        let meta = RunMetadata {
            operator: Some("Wu, \"J.\"".into()),
            notes: Some("line one\nline two".into()),
            ..RunMetadata::default()
        };
        let done = begin(&mut store, id, &meta, T0);
        let capture = CaptureFile {
            kind: "accel".into(),
            extension: "jsonl".into(),
            bytes: b"{}\n".to_vec(),
        };
        store
            .run_sink(done)
            .record(&record(321.0, T0, vec![capture]))
            .unwrap();
        let aborted = begin(&mut store, id, &meta, T0 + 100.0);
        store
            .abort_run(aborted, "requested", false, T0 + 101.0)
            .unwrap();

        let all = store.export(id, false).unwrap();
        assert_eq!(all.rows.len(), 2);
        assert!(all.rows.iter().all(|r| r.len() == all.columns.len()));
        assert_eq!(cell(&all, 0, "run_id"), &serde_json::json!(done));
        assert_eq!(cell(&all, 0, "operator"), &serde_json::json!("Wu, \"J.\""));
        assert_eq!(
            cell(&all, 0, "notes"),
            &serde_json::json!("line one\nline two")
        );
        assert_eq!(cell(&all, 0, "mass_g"), &serde_json::json!(321.0));
        assert_eq!(cell(&all, 0, "started_unix_s"), &serde_json::json!(T0));
        assert_eq!(
            cell(&all, 0, "started_utc"),
            &serde_json::json!("2026-12-10T10:53:20.000Z")
        );
        let captures = cell(&all, 0, "captures").as_str().unwrap();
        assert!(Path::new(captures).starts_with(dir.path()), "{captures}");
        assert!(Path::new(captures).is_file());
        assert_eq!(cell(&all, 1, "status"), &serde_json::json!("aborted"));
        assert_eq!(
            cell(&all, 1, "abort_reason"),
            &serde_json::json!("requested")
        );
        assert_eq!(cell(&all, 1, "captures"), &serde_json::Value::Null);

        let valid = store.export(id, true).unwrap();
        assert_eq!(valid.columns, all.columns);
        assert_eq!(valid.rows, all.rows[..1].to_vec());
        assert_eq!(store.run_row(aborted).unwrap().rows, all.rows[1..].to_vec());
        assert!(matches!(
            store.run_row(aborted + 1),
            Err(StoreError::NoRun(_))
        ));
        assert!(matches!(
            store.export(id + 1, false),
            Err(StoreError::NoCampaign(_))
        ));
    }

    #[test]
    fn series_exports_one_row_per_sample() {
        let (_dir, mut store) = store();
        let (_, _, id) = stored_campaign(&mut store);
        let run = begin(&mut store, id, &RunMetadata::default(), T0);
        let rec = record(50.0, T0, Vec::new());
        let readings = [
            BalanceSample {
                t_unix_s: T0 + 10.0,
                mass_g: 100.0,
                stable: true,
            },
            BalanceSample {
                t_unix_s: T0 + 25.0,
                mass_g: 125.0,
                stable: false,
            },
        ];
        let mut sink = store.run_sink(run);
        sink.balance_samples(&readings).unwrap();
        sink.record(&rec).unwrap();

        let balance = store.export_series(id, Series::Balance, false).unwrap();
        assert_eq!(
            balance.columns,
            [
                "campaign_id",
                "run_id",
                "treatment",
                "replicate",
                "attempt",
                "status",
                "flagged",
                "t_unix_s",
                "t_s",
                "mass_g",
                "discharged_g",
                "stable",
                "t_utc",
            ]
        );
        assert_eq!(balance.rows.len(), 2);
        // Collection started at T0 + 10 s on a tare of 100 g.
        assert_eq!(cell(&balance, 1, "t_s"), &serde_json::json!(15.0));
        assert_eq!(cell(&balance, 1, "discharged_g"), &serde_json::json!(25.0));
        assert_eq!(cell(&balance, 1, "stable"), &serde_json::json!(0));

        let curve = store.export_series(id, Series::RateCurve, true).unwrap();
        let points: Vec<(f64, f64)> = (0..curve.rows.len())
            .map(|i| {
                (
                    cell(&curve, i, "t_s").as_f64().unwrap(),
                    cell(&curve, i, "rate_g_per_s").as_f64().unwrap(),
                )
            })
            .collect();
        let expected: Vec<(f64, f64)> = rec
            .rate_curve
            .iter()
            .map(|p| (p.t_s, p.rate_g_per_s))
            .collect();
        assert_eq!(points, expected);
    }
}
