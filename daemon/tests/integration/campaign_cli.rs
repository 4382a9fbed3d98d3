//! `rigd campaign`, `rigd runs`, `rigd export` as a user runs them: crash (SIGKILL) and resume,
//! pause from another process, bad input, locked, read-only and newer-schema databases.

use crate::support::rigd::{rigd, temp_dir, text, RIGD};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn count(db: &Path, sql: &str) -> i64 {
    let conn =
        rusqlite::Connection::open_with_flags(db, rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY)
            .unwrap();
    conn.query_row(sql, [], |r| r.get(0)).unwrap_or(-1)
}

/// Wait until `sql` counts at least 1, or panic after 60 s.
fn wait_for(db: &Path, sql: &str) {
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(60) {
        if db.exists() {
            if let Ok(conn) = rusqlite::Connection::open_with_flags(
                db,
                rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY,
            ) {
                let n: i64 = conn.query_row(sql, [], |r| r.get(0)).unwrap_or(0);
                if n > 0 {
                    return;
                }
            }
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    panic!("timed out waiting for: {sql}");
}

/// A completed run as stored: its row (id, planned run, attempt, masses, times, outcome), its
/// balance samples and state changes, and its capture files with their bytes.
#[derive(Debug, PartialEq)]
struct StoredRun {
    row: Vec<String>,
    samples: Vec<String>,
    transitions: Vec<String>,
    captures: Vec<(String, Vec<u8>)>,
}

/// Every row of `sql` (one `?1` parameter), each column as text.
fn rows(conn: &rusqlite::Connection, sql: &str, id: i64) -> Vec<String> {
    let mut st = conn.prepare(sql).unwrap();
    let n = st.column_count();
    st.query_map([id], |r| {
        (0..n)
            .map(|i| {
                r.get::<_, rusqlite::types::Value>(i)
                    .map(|v| format!("{v:?}"))
            })
            .collect::<rusqlite::Result<Vec<_>>>()
            .map(|cols| cols.join(" | "))
    })
    .unwrap()
    .collect::<rusqlite::Result<Vec<_>>>()
    .unwrap()
}

/// Every completed run of `db`, by id.
fn completed_runs(db: &Path) -> Vec<(i64, StoredRun)> {
    let conn =
        rusqlite::Connection::open_with_flags(db, rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY)
            .unwrap();
    let ids: Vec<i64> = conn
        .prepare("SELECT id FROM runs WHERE status = 'completed' ORDER BY id")
        .unwrap()
        .query_map([], |r| r.get(0))
        .unwrap()
        .collect::<rusqlite::Result<_>>()
        .unwrap();
    let folder = db.parent().unwrap();
    ids.into_iter()
        .map(|id| {
            let paths: Vec<String> = conn
                .prepare("SELECT path FROM captures WHERE run_id = ?1 ORDER BY id")
                .unwrap()
                .query_map([id], |r| r.get(0))
                .unwrap()
                .collect::<rusqlite::Result<_>>()
                .unwrap();
            let captures = paths
                .into_iter()
                .map(|path| {
                    let bytes = std::fs::read(folder.join(&path))
                        .unwrap_or_else(|e| panic!("run {id}'s capture {path}: {e}"));
                    (path, bytes)
                })
                .collect();
            let run = StoredRun {
                row: rows(&conn, "SELECT * FROM runs WHERE id = ?1", id),
                samples: rows(
                    &conn,
                    "SELECT * FROM balance_samples WHERE run_id = ?1 ORDER BY rowid",
                    id,
                ),
                transitions: rows(
                    &conn,
                    "SELECT * FROM transitions WHERE run_id = ?1 ORDER BY seq",
                    id,
                ),
                captures,
            };
            (id, run)
        })
        .collect()
}

/// Start a campaign, SIGKILL it while a run is collecting (after `completed` finished runs),
/// resume, and check the interrupted replicate was kept, marked, and repeated, every run
/// completed before the crash is unchanged (row, samples, state changes, capture bytes), and
/// the campaign ends with exactly one completed run per planned run.
fn crash_and_resume(rig: &str, speed: &str, replicates: u32, completed: u32) {
    let tmp = temp_dir(&format!("crash-{rig}"));
    let dir = tmp.path();
    let db = dir.join("rigd.sqlite");
    let dbs = db.to_str().unwrap();
    let mut child = Command::new(RIGD)
        .args([
            "campaign",
            "--rig",
            rig,
            "--speed",
            speed,
            "--replicates",
            &replicates.to_string(),
            "--settle-s",
            "20",
            "--seed",
            "11",
            "--db",
            dbs,
        ])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    wait_for(
        &db,
        &format!(
            "SELECT (SELECT COUNT(*) FROM runs WHERE status = 'completed') >= {completed}
                AND EXISTS (SELECT 1 FROM runs r WHERE status = 'running'
                    AND (SELECT COUNT(*) FROM transitions t WHERE t.run_id = r.id) >= 2)"
        ),
    );
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    let running = count(&db, "SELECT id FROM runs WHERE status = 'running'");
    assert!(running > 0, "a run was left running");
    let samples_before = count(
        &db,
        &format!("SELECT COUNT(*) FROM balance_samples WHERE run_id = {running}"),
    );
    let transitions_before = count(
        &db,
        &format!("SELECT COUNT(*) FROM transitions WHERE run_id = {running}"),
    );
    assert!(transitions_before >= 2);
    let planned_of_running = count(
        &db,
        &format!("SELECT planned_run_id FROM runs WHERE id = {running}"),
    );
    let before = completed_runs(&db);
    assert!(
        before.len() >= completed as usize,
        "{} completed",
        before.len()
    );
    assert!(before
        .iter()
        .all(|(_, r)| !r.captures.is_empty() && !r.samples.is_empty()));

    let out = rigd(&["campaign", "resume", "--db", dbs]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let stdout = text(&out.stdout);
    assert!(stdout.contains("completed"), "{stdout}");
    assert!(stdout.contains("1 interrupted"), "{stdout}");

    // The interrupted run stays, marked, with its data; its replicate was repeated.
    assert_eq!(
        count(
            &db,
            &format!("SELECT status = 'interrupted' FROM runs WHERE id = {running}")
        ),
        1
    );
    assert_eq!(
        count(
            &db,
            &format!("SELECT COUNT(*) FROM balance_samples WHERE run_id = {running}")
        ),
        samples_before
    );
    assert_eq!(
        count(
            &db,
            &format!("SELECT COUNT(*) FROM transitions WHERE run_id = {running}")
        ),
        transitions_before
    );
    assert_eq!(
        count(
            &db,
            &format!(
                "SELECT COUNT(*) FROM runs WHERE planned_run_id = {planned_of_running}
                 AND status = 'completed' AND id > {running}"
            )
        ),
        1
    );
    // Every planned replicate has a valid run; nothing committed was lost.
    assert_eq!(
        count(
            &db,
            "SELECT COUNT(*) FROM planned_runs p WHERE NOT EXISTS (SELECT 1 FROM runs r
             WHERE r.planned_run_id = p.id AND r.status = 'completed' AND r.flagged = 0)"
        ),
        0
    );
    assert_eq!(
        count(&db, "SELECT COUNT(*) FROM planned_runs"),
        3 * i64::from(replicates)
    );
    // What was completed before the crash is as it was; one completed run per planned run.
    let after = completed_runs(&db);
    for (id, run) in &before {
        let now = after.iter().find(|(a, _)| a == id).map(|(_, r)| r);
        assert_eq!(now, Some(run), "completed run {id} changed by the resume");
    }
    assert_eq!(
        after.len() as i64,
        count(&db, "SELECT COUNT(*) FROM planned_runs"),
        "completed runs = planned runs"
    );
    assert_eq!(
        count(
            &db,
            "SELECT COUNT(*) FROM planned_runs p WHERE (SELECT COUNT(*) FROM runs r
             WHERE r.planned_run_id = p.id AND r.status = 'completed') != 1"
        ),
        0,
        "one completed run per planned run"
    );
    let again = rigd(&["campaign", "resume", "--db", dbs]);
    assert!(!again.status.success());
    assert!(text(&again.stderr).contains("no paused or interrupted campaign"));
}

#[test]
fn sigkill_mid_campaign_then_resume_repeats_the_interrupted_replicate() {
    crash_and_resume("sim-factorial", "400", 3, 2);
}

#[test]
fn sigkill_on_the_device_level_sim_rig_then_resume() {
    crash_and_resume("sim", "400", 1, 1);
}

/// `--speed N` runs the virtual clock N times faster than real time whatever N, in debug builds
/// too (the rig's time waits for the simulation; the wall clock only holds it back).
#[test]
fn any_speed_factor_runs_the_device_level_sim_rig() {
    for speed in ["5000", "max"] {
        let tmp = temp_dir(&format!("speed-{speed}"));
        let dir = tmp.path();
        let db = dir.join("rigd.sqlite");
        let dbs = db.to_str().unwrap();
        let out = rigd(&[
            "campaign",
            "--rig",
            "sim",
            "--speed",
            speed,
            "--treatment",
            "58.33Hz/1.2mm",
            "--replicates",
            "1",
            "--settle-s",
            "2",
            "--seed",
            "21",
            "--db",
            dbs,
        ]);
        assert!(
            out.status.success(),
            "--speed {speed}: {}",
            text(&out.stderr)
        );
        assert!(
            text(&out.stdout).contains("1 of 1 planned runs valid"),
            "--speed {speed}: {}",
            text(&out.stdout)
        );
        assert_eq!(
            count(&db, "SELECT COUNT(*) FROM runs"),
            1,
            "--speed {speed}"
        );
        let rpm = count(
            &db,
            "SELECT CAST(ROUND(achieved_speed_rpm) AS INTEGER) FROM runs",
        );
        assert!((rpm - 3500).abs() <= 35, "--speed {speed}: {rpm} r/min");
    }
}

/// A treatment the rig cannot give (the sim rig's amplitude follows its speed: 1.2 mm at
/// 3500 r/min) is measured by the analysis of the run's capture, flagged with the reason, kept
/// with its mass, left out of the statistics and repeated up to `max_attempts`.
#[test]
fn a_run_outside_the_treatments_excitation_is_flagged_kept_and_repeated() {
    let tmp = temp_dir("off-curve");
    let dir = tmp.path();
    let db = dir.join("rigd.sqlite");
    let dbs = db.to_str().unwrap();
    let toml = dir.join("c.toml");
    std::fs::write(
        &toml,
        "replicates = 1\n[[treatment]]\nname = \"3500rpm/0.2mm\"\nspeed_rpm = 3500\namplitude_mm = 0.2\n\
         [procedure]\nsettle_s = 1\nmax_attempts = 2\n",
    )
    .unwrap();
    let out = rigd(&[
        "campaign",
        "--rig",
        "sim",
        "--config",
        toml.to_str().unwrap(),
        "--seed",
        "4",
        "--db",
        dbs,
    ]);
    let stdout = text(&out.stdout);
    assert!(
        stdout.contains("0 of 1 planned runs valid"),
        "{stdout}\n{}",
        text(&out.stderr)
    );
    let json = rigd(&["export", "1", "--json", "--db", dbs]);
    let v: serde_json::Value = serde_json::from_slice(&json.stdout).unwrap();
    let rows = v.as_array().unwrap();
    assert_eq!(rows.len(), 2, "repeated once, then given up");
    for r in rows {
        assert_eq!(r["status"], "completed");
        assert_eq!(r["flagged"], 1);
        assert_eq!(r["amplitude_ok"], 0);
        assert_eq!(r["speed_ok"], 1);
        let a = r["measured_amplitude_mm"].as_f64().unwrap();
        assert!((a - 1.2).abs() < 0.1, "measured {a} mm");
        let reasons = r["flag_reasons"].as_str().unwrap();
        assert!(
            reasons.contains("amplitude") && reasons.contains("outside 0.200"),
            "{reasons}"
        );
        assert!(r["mass_g"].as_f64().unwrap() > 400.0, "kept with its mass");
        assert!(r["excitation_quality"]
            .as_str()
            .unwrap()
            .contains("clipped"));
    }
}

#[test]
fn pause_from_another_process_then_resume() {
    let tmp = temp_dir("pause");
    let dir = tmp.path();
    let db = dir.join("rigd.sqlite");
    let dbs = db.to_str().unwrap();
    let mut child = Command::new(RIGD)
        .args([
            "campaign",
            "--rig",
            "sim-factorial",
            "--speed",
            "400",
            "--replicates",
            "2",
            "--settle-s",
            "20",
            "--seed",
            "12",
            "--db",
            dbs,
        ])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    wait_for(&db, "SELECT COUNT(*) FROM runs WHERE state = 'settle'");
    let out = rigd(&["campaign", "pause", "--now", "--db", dbs]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let status = child.wait().unwrap();
    assert!(status.success());
    assert_eq!(count(&db, "SELECT status = 'paused' FROM campaigns"), 1);
    assert_eq!(
        count(
            &db,
            "SELECT COUNT(*) FROM runs WHERE status = 'aborted' AND abort_reason LIKE 'pause now%'"
        ),
        1
    );
    let out = rigd(&["campaign", "resume", "--db", dbs]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert_eq!(count(&db, "SELECT status = 'completed' FROM campaigns"), 1);
    assert_eq!(
        count(&db, "SELECT COUNT(DISTINCT planned_run_id) FROM runs WHERE status = 'completed' AND flagged = 0"),
        6
    );
}

#[test]
fn runs_and_export_show_what_was_recorded() {
    let tmp = temp_dir("export");
    let dir = tmp.path();
    let db = dir.join("r.sqlite");
    let dbs = db.to_str().unwrap();
    let out = rigd(&[
        "campaign",
        "--replicates",
        "2",
        "--seed",
        "5",
        "--db",
        dbs,
        "--operator",
        "Ann, B.",
        "--urea-lot",
        "L7",
        "--fresh",
        "--notes",
        "first \"try\"",
        "--temperature-c",
        "22.5",
        "--rh-percent",
        "41",
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let stdout = text(&out.stdout);
    for needle in [
        "58.33Hz/1.2mm",
        "29.17Hz/0.2mm",
        "no-vibration",
        "Data: database",
        "seed 5",
    ] {
        assert!(stdout.contains(needle), "{needle} missing from:\n{stdout}");
    }

    let list = rigd(&["runs", "--db", dbs]);
    assert!(list.status.success());
    let runs_n = count(&db, "SELECT COUNT(*) FROM runs") as usize;
    assert_eq!(text(&list.stdout).lines().count(), runs_n + 1);

    let csv = rigd(&["export", "1", "--csv", "--db", dbs]);
    assert!(csv.status.success(), "{}", text(&csv.stderr));
    let csv = text(&csv.stdout);
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    for col in [
        "treatment",
        "mass_g",
        "replicate",
        "achieved_speed_rpm",
        "measured_amplitude_mm",
        "flagged",
        "operator",
        "urea_lot",
        "fresh_urea",
        "temperature_c",
        "rh_percent",
        "hopper_charge_kg",
        "metering_speed_rpm",
        "software_version",
        "config_version",
        "discharge_cv_percent",
        "captures",
        "started_utc",
        "notes",
        "excitation_quality",
    ] {
        assert!(header.contains(&col), "no column {col}");
    }
    assert_eq!(csv.lines().count(), runs_n + 1);
    assert!(csv.contains("\"Ann, B.\""));
    assert!(csv.contains("\"first \"\"try\"\"\""));

    let json = rigd(&["export", "1", "--json", "--valid", "--db", dbs]);
    let v: serde_json::Value = serde_json::from_slice(&json.stdout).unwrap();
    let rows = v.as_array().unwrap();
    assert_eq!(rows.len(), 6);
    assert!(rows
        .iter()
        .all(|r| r["flagged"] == 0 && r["mass_g"].as_f64().is_some()));

    // Every run carries its metadata, with where it came from.
    for r in rows {
        assert_eq!(r["operator"], "Ann, B.", "{r}");
        assert_eq!(r["urea_lot"], "L7");
        assert_eq!(r["fresh_urea"], 1);
        assert_eq!(r["notes"], "first \"try\"");
        assert_eq!(r["temperature_c"], 22.5);
        assert_eq!(r["temperature_source"], "entered");
        assert_eq!(r["rh_percent"], 41.0);
        assert_eq!(r["rh_source"], "entered");
        assert_eq!(r["hopper_charge_kg"], 1.0);
        assert_eq!(r["hopper_charge_source"], "nominal");
        let wheel = r["metering_speed_rpm"].as_f64().unwrap();
        assert!((wheel - 30.0).abs() < 1.0, "{wheel}");
        assert!(r["software_version"].as_str().unwrap().starts_with("rigd "));
        assert!(r["config_version"].as_str().unwrap().starts_with("fnv1a:"));
        assert_eq!(r["excitation_method"], "rigd analyze of the run's capture");
        assert!(r["balance_readings"].as_i64().unwrap() > 300);
        assert!(r["rate_curve_points"].as_i64().unwrap() >= 25);
        assert!(r["discharge_cv_percent"].as_f64().unwrap() > 0.0);
    }

    // The time series, long format: one row per balance reading / rate-curve point.
    let series = rigd(&["export", "1", "--csv", "--series", "balance", "--db", dbs]);
    assert!(series.status.success(), "{}", text(&series.stderr));
    let series = text(&series.stdout);
    let header: Vec<&str> = series.lines().next().unwrap().split(',').collect();
    for col in [
        "run_id",
        "treatment",
        "replicate",
        "t_unix_s",
        "t_s",
        "mass_g",
        "discharged_g",
        "stable",
        "t_utc",
    ] {
        assert!(header.contains(&col), "no column {col} in {header:?}");
    }
    assert_eq!(
        series.lines().count() as i64 - 1,
        count(&db, "SELECT COUNT(*) FROM balance_samples")
    );
    let curve = rigd(&[
        "export",
        "1",
        "--json",
        "--valid",
        "--series",
        "rate-curve",
        "--db",
        dbs,
    ]);
    assert!(curve.status.success(), "{}", text(&curve.stderr));
    let curve: serde_json::Value = serde_json::from_slice(&curve.stdout).unwrap();
    let curve = curve.as_array().unwrap();
    let points: i64 = rows
        .iter()
        .map(|r| r["rate_curve_points"].as_i64().unwrap())
        .sum();
    assert_eq!(curve.len() as i64, points);
    // The stored temporal CV is SD / mean of the non-overlapping 2 s windows after the first
    // 2 s: the curve's points at 3, 5, …, 29 s.
    for r in rows {
        let run = r["run_id"].as_i64().unwrap();
        let rates: Vec<f64> = curve
            .iter()
            .filter(|p| p["run_id"] == run)
            .filter(|p| {
                let t = p["t_s"].as_f64().unwrap();
                t > 2.0 && (t - 1.0) % 2.0 == 0.0
            })
            .map(|p| p["rate_g_per_s"].as_f64().unwrap())
            .collect();
        assert_eq!(rates.len(), 14, "run {run}");
        let n = rates.len() as f64;
        let mean = rates.iter().sum::<f64>() / n;
        let sd = (rates.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
        let cv = r["discharge_cv_percent"].as_f64().unwrap();
        assert!(
            (100.0 * sd / mean - cv).abs() < 1e-9,
            "run {run}: {cv} vs {}",
            100.0 * sd / mean
        );
    }

    let id = rows[0]["run_id"].as_i64().unwrap().to_string();
    let show = rigd(&["runs", "show", &id, "--json", "--db", dbs]);
    let v: serde_json::Value = serde_json::from_slice(&show.stdout).unwrap();
    assert_eq!(v["transitions"].as_array().unwrap().len(), 9);
    assert!(v["balance"].as_array().unwrap().len() > 300);
    assert_eq!(v["run"]["operator"], "Ann, B.");
    let text_show = rigd(&["runs", "show", &id, "--db", dbs]);
    assert!(text(&text_show.stdout).contains("collect → stopping"));

    let missing = rigd(&["runs", "show", "999", "--db", dbs]);
    assert!(!missing.status.success());
    assert_eq!(
        text(&missing.stderr).trim(),
        "rigd: no run 999 in the database"
    );
    let missing = rigd(&["export", "42", "--csv", "--db", dbs]);
    assert_eq!(
        text(&missing.stderr).trim(),
        format!("rigd: no campaign 42 in {dbs} (campaigns: 1)")
    );
}

#[test]
fn bad_input_is_refused_before_anything_is_written() {
    let tmp = temp_dir("bad");
    let dir = tmp.path();
    let db = dir.join("r.sqlite");
    let dbs = db.to_str().unwrap();
    let cases: &[(&[&str], &str)] = &[
        (
            &["--treatment", "fast"],
            "treatments[0]: unknown treatment \"fast\"",
        ),
        (
            &["--replicates", "0"],
            "replicates: replicates must be at least 1, got 0",
        ),
        (
            &["--treatment", "no-vibration", "--treatment", "no-vibration"],
            "treatments[1]: duplicate treatment \"no-vibration\"",
        ),
        (&["--settle-s=-1"], "procedure.settle_s"),
        (&["--rig", "bench9"], "--rig \"bench9\": unknown rig"),
        (&["--rig", "simple-sim"], "is --rig sim-factorial"),
        (&["--rig", "replay"], "replay is for rigd record"),
    ];
    for (extra, message) in cases {
        let mut args = vec!["campaign", "--db", dbs];
        args.extend_from_slice(extra);
        let out = rigd(&args);
        assert_eq!(out.status.code(), Some(1), "{extra:?}");
        let err = text(&out.stderr);
        assert!(err.starts_with("rigd: "), "{err}");
        assert!(err.contains(message), "{extra:?}: {err}");
        assert_eq!(err.lines().count(), 1, "{err}");
        assert!(!db.exists(), "{extra:?} created the database");
    }
    let toml = dir.join("c.toml");
    std::fs::write(
        &toml,
        "replicates = 2\ntreatments = [\"58.33Hz/1.2mm\", \"x\"]\n",
    )
    .unwrap();
    let out = rigd(&["campaign", "--db", dbs, "--config", toml.to_str().unwrap()]);
    assert!(text(&out.stderr).contains("treatments[1]: unknown treatment \"x\""));
    assert!(!db.exists());
    let out = rigd(&["campaign", "--speed", "fast", "--db", dbs]);
    assert_eq!(out.status.code(), Some(2));
}

#[test]
fn newer_schema_is_refused() {
    let tmp = temp_dir("newer");
    let dir = tmp.path();
    let db = dir.join("r.sqlite");
    {
        let conn = rusqlite::Connection::open(&db).unwrap();
        conn.pragma_update(None, "user_version", 99).unwrap();
    }
    let out = rigd(&[
        "campaign",
        "--replicates",
        "1",
        "--db",
        db.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(1));
    let err = text(&out.stderr);
    assert!(
        err.contains("schema version 99 is newer than this rigd supports"),
        "{err}"
    );
    let conn = rusqlite::Connection::open(&db).unwrap();
    let tables: i64 = conn
        .query_row("SELECT COUNT(*) FROM sqlite_master", [], |r| r.get(0))
        .unwrap();
    assert_eq!(tables, 0, "nothing written");
    let out = rigd(&["runs", "--db", db.to_str().unwrap()]);
    assert!(text(&out.stderr).contains("newer"));
}

#[test]
fn locked_database_gives_a_clear_error_and_writes_nothing() {
    let tmp = temp_dir("locked");
    let dir = tmp.path();
    let db = dir.join("r.sqlite");
    let dbs = db.to_str().unwrap();
    // A first campaign creates the schema.
    assert!(rigd(&["campaign", "--replicates", "1", "--db", dbs])
        .status
        .success());
    let conn = rusqlite::Connection::open(&db).unwrap();
    conn.execute_batch("BEGIN EXCLUSIVE").unwrap();
    let out = rigd(&["campaign", "--replicates", "1", "--db", dbs]);
    assert_eq!(out.status.code(), Some(1));
    let err = text(&out.stderr);
    assert!(err.contains("locked by another process"), "{err}");
    conn.execute_batch("ROLLBACK").unwrap();
    assert_eq!(count(&db, "SELECT COUNT(*) FROM campaigns"), 1);
}

/// Is this process root (the owner of /proc/self is the effective uid)?
fn running_as_root() -> bool {
    use std::os::unix::fs::MetadataExt;
    std::fs::metadata("/proc/self").is_ok_and(|m| m.uid() == 0)
}

/// `nobody` on Debian and most Linux systems.
const NOBODY: u32 = 65534;

/// A `rigd` command that runs as a user who cannot write `db`: this user when the file is
/// read-only (mode 0444) to us, `nobody` when we are root (root ignores file modes). The binary
/// is copied beside the database when `nobody` cannot reach the build's.
fn rigd_without_write_access(dir: &Path) -> Command {
    use std::os::unix::process::CommandExt;
    if !running_as_root() {
        return Command::new(RIGD);
    }
    let as_nobody = |bin: &Path| {
        let mut c = Command::new(bin);
        c.uid(NOBODY).gid(NOBODY).current_dir(dir);
        c
    };
    let reachable = as_nobody(Path::new(RIGD))
        .arg("--version")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    if reachable {
        return as_nobody(Path::new(RIGD));
    }
    use std::os::unix::fs::PermissionsExt;
    let copy = dir.join("rigd");
    std::fs::copy(RIGD, &copy).unwrap();
    std::fs::set_permissions(&copy, std::fs::Permissions::from_mode(0o755)).unwrap();
    as_nobody(&copy)
}

#[test]
fn read_only_database_gives_a_clear_error_and_writes_nothing() {
    use std::os::unix::fs::PermissionsExt;
    let tmp = temp_dir("ro");
    let dir = tmp.path();
    let db = dir.join("r.sqlite");
    let dbs = db.to_str().unwrap();
    assert!(rigd(&[
        "campaign",
        "--rig",
        "sim-factorial",
        "--replicates",
        "1",
        "--db",
        dbs
    ])
    .status
    .success());
    // Everyone may read the folder and the file; nobody but root may write them.
    std::fs::set_permissions(dir, std::fs::Permissions::from_mode(0o755)).unwrap();
    std::fs::set_permissions(&db, std::fs::Permissions::from_mode(0o444)).unwrap();
    let before = std::fs::read(&db).unwrap();
    let files_before: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();

    let out = rigd_without_write_access(dir)
        .args([
            "campaign",
            "--rig",
            "sim-factorial",
            "--replicates",
            "1",
            "--db",
            dbs,
        ])
        .stdin(Stdio::null())
        .output()
        .unwrap();
    let err = text(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert_eq!(err.lines().count(), 1, "one line: {err}");
    assert_eq!(
        err.trim_end(),
        format!("rigd: database {dbs}: read-only (the file is not writable); nothing was written")
    );
    // Nothing written half-way: the file is byte for byte what it was, no file was added.
    assert_eq!(std::fs::read(&db).unwrap(), before);
    let mut files_after: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .filter(|n| n != "rigd")
        .collect();
    let mut files_before = files_before;
    files_before.sort();
    files_after.sort();
    assert_eq!(files_after, files_before);
    assert_eq!(count(&db, "SELECT COUNT(*) FROM campaigns"), 1);

    // Pausing (a write) is refused the same way; reading still works.
    let out = rigd_without_write_access(dir)
        .args(["campaign", "pause", "--db", dbs, "--campaign", "1"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(
        text(&out.stderr).contains("read-only"),
        "{}",
        text(&out.stderr)
    );
    let out = rigd_without_write_access(dir)
        .args(["runs", "--db", dbs])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out.stderr));
    let runs = count(&db, "SELECT COUNT(*) FROM runs") as usize;
    assert_eq!(text(&out.stdout).lines().count(), 1 + runs);
    assert_eq!(std::fs::read(&db).unwrap(), before);

    std::fs::set_permissions(&db, std::fs::Permissions::from_mode(0o644)).unwrap();
}

#[test]
fn json_report_list_and_status() {
    let tmp = temp_dir("json");
    let dir = tmp.path();
    let db = dir.join("r.sqlite");
    let dbs = db.to_str().unwrap();
    let out = rigd(&[
        "campaign",
        "--rig",
        "sim-factorial",
        "--replicates",
        "3",
        "--order",
        "blocked",
        "--seed",
        "3",
        "--json",
        "--temperature-c",
        "30",
        "--db",
        dbs,
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    // sim-factorial has a lab probe: its readings replace the entered 30 °C, and say so.
    assert_eq!(
        count(
            &db,
            "SELECT COUNT(*) FROM runs WHERE status = 'completed' AND (temperature_source != 'sensor'
             OR rh_source != 'sensor' OR ABS(temperature_c - 21) > 3)"
        ),
        0
    );
    assert!(
        count(
            &db,
            "SELECT COUNT(*) FROM runs WHERE temperature_source = 'sensor'"
        ) >= 9
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["campaign"]["status"], "completed");
    assert_eq!(v["campaign"]["run_order"], "blocked");
    assert_eq!(v["campaign"]["seed"], 3);
    assert_eq!(v["progress"]["planned"], 9);
    assert_eq!(v["statistics"]["groups"].as_array().unwrap().len(), 3);
    assert!(v["statistics"]["anova"]["f"].as_f64().unwrap() > 1.0);
    assert!(v["data"]["database"]
        .as_str()
        .unwrap()
        .ends_with("r.sqlite"));
    // Blocked: each block of three runs holds each treatment once.
    let conn = rusqlite::Connection::open(&db).unwrap();
    let blocks: i64 = conn
        .query_row(
            "SELECT COUNT(*) FROM (SELECT block FROM planned_runs GROUP BY block
             HAVING COUNT(DISTINCT treatment) = 3)",
            [],
            |r| r.get(0),
        )
        .unwrap();
    assert_eq!(blocks, 3);

    let list = rigd(&["campaign", "list", "--db", dbs]);
    assert!(text(&list.stdout).contains("completed"));
    let status = rigd(&["campaign", "status", "--db", dbs, "--campaign", "1"]);
    assert!(text(&status.stdout).contains("9 of 9 planned runs valid"));
    let resume = rigd(&["campaign", "resume", "--db", dbs, "--campaign", "1"]);
    assert!(text(&resume.stderr).contains("campaign 1 is completed: nothing to resume"));
    let missing = rigd(&["runs", "--db", dir.join("none.sqlite").to_str().unwrap()]);
    assert!(text(&missing.stderr).contains("does not exist"));
    assert!(!dir.join("none.sqlite").exists());
}

/// On a terminal, `rigd campaign` draws its indicatif progress: runs done of planned, the ETA,
/// and the current run's state with its countdown.
#[test]
fn progress_on_a_terminal_shows_runs_eta_and_the_countdown() {
    use tokio::io::AsyncReadExt;
    let tmp = temp_dir("progress");
    let dir = tmp.path();
    let db = dir.join("rigd.sqlite");
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let _guard = rt.enter();
    let mut pty = rig_emulators::pty::open().unwrap();
    let stderr = std::fs::OpenOptions::new()
        .write(true)
        .open(&pty.path)
        .unwrap();
    let mut child = Command::new(RIGD)
        .args([
            "campaign",
            "--rig",
            "sim-factorial",
            "--speed",
            "100",
            "--replicates",
            "1",
            "--settle-s",
            "20",
            "--seed",
            "2",
            "--db",
            db.to_str().unwrap(),
        ])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::from(stderr))
        .spawn()
        .unwrap();
    let mut seen = Vec::new();
    rt.block_on(async {
        let mut buf = [0u8; 4096];
        let deadline = tokio::time::Instant::now() + Duration::from_secs(120);
        loop {
            if child.try_wait().unwrap().is_some() {
                break;
            }
            match tokio::time::timeout(Duration::from_millis(100), pty.master.read(&mut buf)).await
            {
                Ok(Ok(n)) if n > 0 => seen.extend_from_slice(&buf[..n]),
                Ok(_) => break,
                Err(_) => {}
            }
            assert!(
                tokio::time::Instant::now() < deadline,
                "rigd did not finish"
            );
        }
    });
    assert!(child.wait().unwrap().success());
    let shown = text(&seen);
    for needle in ["/3 runs", "ETA", ": settle", "s left", ": collect"] {
        assert!(shown.contains(needle), "{needle:?} not drawn in:\n{shown}");
    }
}

/// Without `--db` the database is `$XDG_DATA_HOME/rigd/rigd.sqlite`, for writing and reading
/// commands alike; captures go beside it.
#[test]
fn the_default_database_is_in_the_users_data_directory() {
    let tmp = temp_dir("xdg");
    let dir = tmp.path();
    let run = |args: &[&str]| {
        Command::new(RIGD)
            .args(args)
            .env("XDG_DATA_HOME", dir)
            .stdin(Stdio::null())
            .output()
            .unwrap()
    };
    let out = run(&[
        "campaign",
        "--rig",
        "sim-factorial",
        "--replicates",
        "1",
        "--seed",
        "8",
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let db = dir.join("rigd").join("rigd.sqlite");
    assert!(db.exists());
    assert!(dir
        .join("rigd")
        .join("rigd-captures")
        .join("campaign-1")
        .is_dir());
    let runs = run(&["runs"]);
    assert!(runs.status.success(), "{}", text(&runs.stderr));
    assert_eq!(
        text(&runs.stdout).lines().count() as i64,
        1 + count(&db, "SELECT COUNT(*) FROM runs")
    );
}
