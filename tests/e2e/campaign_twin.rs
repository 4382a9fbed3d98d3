//! `rigd campaign --twin` on the simulated rig, with a CI-size twin (a 30 mm slice of the hopper
//! holding 20 g, 0.2 s of metering): the campaign's bench records are the same as without the
//! twin (every exported column; times only shifted together, capture files the same by name and
//! bytes); each treatment gets one prediction stored, with the excitation its first valid run
//! measured (rounded to the cache key's tolerances); the report sets the twin against the bench;
//! `rigd export --series twin` exports the predictions with their rate curves; the arch alarm's
//! discharge model is said on the terminal (never fitted to a CI-size twin); a second campaign
//! of the same design reuses the stored results (`cached_from`); a campaign interrupted with its
//! twin is resumed with it, `--twin` or not; a twin the model refuses is a one-line error before
//! any database exists.

use crate::support::rigd::{rigd, temp_dir, text, CI_TWIN_RIG};
use std::path::Path;

/// `rigd campaign` of the tests' design on the simulated rig at `speed`, with `extra`.
fn campaign_args<'a>(db: &'a Path, speed: &'a str, extra: &[&'a str]) -> Vec<&'a str> {
    let mut args = vec![
        "campaign",
        "--rig",
        "sim",
        "--speed",
        speed,
        "--seed",
        "11",
        "--treatment",
        "58.33Hz/1.2mm",
        "--treatment",
        "no-vibration",
        "--replicates",
        "2",
        "--settle-s",
        "30",
        "--collect-s",
        "10",
        "--db",
        db.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    args
}

fn campaign(db: &Path, extra: &[&str]) -> std::process::Output {
    rigd(&campaign_args(db, "max", extra))
}

fn export(db: &Path, extra: &[&str]) -> Vec<serde_json::Value> {
    let mut args = vec!["export", "--campaign", "1", "--json", "--db"];
    args.push(db.to_str().unwrap());
    args.extend_from_slice(extra);
    let out = rigd(&args);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    v.as_array().unwrap().clone()
}

/// The runs' records with the times made relative to the first run's start and the capture
/// paths cut to their file names, and the captures' bytes.
fn bench_records(db: &Path) -> (Vec<serde_json::Value>, Vec<Vec<u8>>) {
    let mut rows = export(db, &[]);
    let t0 = rows[0]["started_unix_s"].as_f64().unwrap();
    let mut files = Vec::new();
    for r in &mut rows {
        let m = r.as_object_mut().unwrap();
        m.retain(|k, _| !k.ends_with("_utc"));
        for (k, v) in m.iter_mut() {
            if k.ends_with("_unix_s") {
                if let Some(t) = v.as_f64() {
                    // microsecond rounding: the two campaigns' clocks start at different times
                    *v = serde_json::json!(((t - t0) * 1e6).round() / 1e6);
                }
            }
        }
        if let Some(c) = m.get("captures").and_then(|c| c.as_str()).map(String::from) {
            let names: Vec<String> = c
                .split(';')
                .map(|p| {
                    files.push(std::fs::read(p).unwrap());
                    Path::new(p)
                        .file_name()
                        .unwrap()
                        .to_string_lossy()
                        .into_owned()
                })
                .collect();
            m.insert("captures".into(), serde_json::json!(names.join(";")));
        }
    }
    (rows, files)
}

#[test]
fn the_twin_runs_beside_the_campaign_without_changing_its_records() {
    let tmp = temp_dir("e2e-campaign-twin");
    let dir = tmp.path();
    let rig = dir.join("rig.toml");
    std::fs::write(&rig, CI_TWIN_RIG).unwrap();
    let plain = dir.join("plain.sqlite");
    let twin = dir.join("twin.sqlite");

    let out = campaign(&plain, &[]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let out = campaign(&twin, &["--twin", "--rig-config", rig.to_str().unwrap()]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let report = text(&out.stdout);
    // The alarm's model is said as it changes; a CI-size twin is never fitted.
    let log = text(&out.stderr);
    assert!(
        log.contains("rigd: the arch alarm's discharge model: the study's Table 14 ("),
        "{log}"
    );
    assert!(!log.contains("discharge model: fitted"), "{log}");

    // The bench's records are the same with and without the twin.
    let (a, fa) = bench_records(&plain);
    let (b, fb) = bench_records(&twin);
    assert_eq!(a.len(), b.len());
    assert!(a.len() >= 4, "{} runs", a.len());
    for (ra, rb) in a.iter().zip(&b) {
        assert_eq!(ra, rb);
    }
    assert_eq!(fa, fb, "capture files differ");

    // One prediction per treatment, with the excitation of its first valid run.
    let twin_rows = export(&twin, &["--series", "twin"]);
    assert!(!twin_rows.is_empty());
    let mut ids: Vec<i64> = twin_rows
        .iter()
        .map(|r| r["twin_run_id"].as_i64().unwrap())
        .collect();
    ids.dedup();
    assert_eq!(ids.len(), 2, "one twin run per treatment: {twin_rows:?}");
    for treatment in ["58.33Hz/1.2mm", "no-vibration"] {
        let first_valid = b
            .iter()
            .find(|r| {
                r["treatment"] == treatment && r["status"] == "completed" && r["flagged"] == 0
            })
            .unwrap_or_else(|| panic!("no valid run of {treatment}"));
        let rows: Vec<&serde_json::Value> = twin_rows
            .iter()
            .filter(|r| r["treatment"] == treatment)
            .collect();
        let t = rows[0];
        assert_eq!(
            t["excitation_source"],
            format!("measured in run {}", first_valid["run_id"])
        );
        assert_eq!(t["engine"], "rigd");
        assert!(t["cached_from"].is_null());
        assert_eq!(
            t["duration_s"].as_f64().map(|d| (d - 0.2).abs() < 0.01),
            Some(true)
        );
        let mass = t["predicted_mass_g"].as_f64().unwrap();
        let inserted = t["inserted_mass_g"].as_f64().unwrap();
        let retained = t["retained_mass_g"].as_f64().unwrap();
        assert!((mass + retained - inserted).abs() < 1e-9 && (inserted - 20.0).abs() < 0.1);
        // the rate curve is the predicted mass over the metering, bin by bin (1 s bins, one
        // bin of 0.2 s here)
        let rates: Vec<f64> = rows
            .iter()
            .filter_map(|r| r["rate_g_per_s"].as_f64())
            .collect();
        assert_eq!(rates.len(), 1);
        assert!((rates[0] * t["duration_s"].as_f64().unwrap() - mass).abs() < 1e-9);
        if treatment == "no-vibration" {
            assert_eq!(t["frequency_hz"], 0.0);
            assert_eq!(t["amplitude_mm"], 0.0);
        } else {
            let round = |v: f64, step: f64| (v / step).round() * step;
            let f = first_valid["measured_frequency_hz"].as_f64().unwrap();
            let a = first_valid["measured_amplitude_mm"].as_f64().unwrap();
            assert!((t["frequency_hz"].as_f64().unwrap() - round(f, 0.25)).abs() < 1e-9);
            assert!((t["amplitude_mm"].as_f64().unwrap() - round(a, 0.02)).abs() < 1e-9);
            // the simulated rig shakes along z, a few degrees off
            assert!(t["direction_z"].as_f64().unwrap() > 0.9, "{t}");
        }
        assert!(
            report.contains(&format!("  {treatment}: bench ")),
            "{treatment} missing from:\n{report}"
        );
    }
    for needle in [
        "Digital twin, predicted against measured",
        "twin run 1",
        "rate, g/s, twin:",
        "--series twin",
    ] {
        assert!(
            report.contains(needle),
            "{needle:?} missing from:\n{report}"
        );
    }

    // The same design again in the same database: the stored results are reused.
    let out = campaign(&twin, &["--twin", "--rig-config", rig.to_str().unwrap()]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let mut args = vec!["export", "--campaign", "2", "--json", "--series", "twin"];
    args.extend(["--db", twin.to_str().unwrap()]);
    let again = rigd(&args);
    assert!(again.status.success(), "{}", text(&again.stderr));
    let again: serde_json::Value = serde_json::from_slice(&again.stdout).unwrap();
    let again = again.as_array().unwrap();
    assert!(!again.is_empty());
    for r in again {
        let reused = r["cached_from"].as_i64().expect("a reused result");
        let orig = twin_rows
            .iter()
            .find(|o| o["twin_run_id"] == reused)
            .unwrap();
        assert_eq!(orig["treatment"], r["treatment"]);
        assert_eq!(orig["predicted_mass_g"], r["predicted_mass_g"]);
        assert_eq!(orig["cache_key"], r["cache_key"]);
    }
}

#[test]
fn a_twin_the_model_refuses_is_one_line_before_any_database() {
    let tmp = temp_dir("e2e-campaign-twin-bad");
    let dir = tmp.path();
    let db = dir.join("rigd.sqlite");
    for (toml, says) in [
        ("[twin.prediction]\ncoarse_graining = 7.0\n", "Beverloo"),
        (
            "[twin.prediction]\nthreads = 0\n",
            "twin.prediction.threads",
        ),
        (
            "[twin.particle]\nshear_modulus_pa = -1.0\n",
            "twin.particle.shear_modulus_pa",
        ),
    ] {
        let rig = dir.join("rig.toml");
        std::fs::write(&rig, toml).unwrap();
        let out = campaign(&db, &["--twin", "--rig-config", rig.to_str().unwrap()]);
        assert!(!out.status.success());
        let err = text(&out.stderr);
        assert!(err.contains(says), "{says}: {err}");
        assert_eq!(err.trim_end().lines().count(), 1, "one line: {err}");
        assert!(!db.exists(), "nothing stored");
    }
    // --valid is the bench's; the twin series has no such thing
    let out = rigd(&[
        "export",
        "--campaign",
        "1",
        "--json",
        "--valid",
        "--series",
        "twin",
        "--db",
        db.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    assert!(
        text(&out.stderr).contains("--series twin"),
        "{}",
        text(&out.stderr)
    );
}

#[test]
fn a_resumed_campaign_goes_on_with_its_twin() {
    let tmp = temp_dir("e2e-campaign-twin-resume");
    let dir = tmp.path();
    let rig = dir.join("rig.toml");
    std::fs::write(&rig, CI_TWIN_RIG).unwrap();
    let db = dir.join("rigd.sqlite");
    let (rig_s, db_s) = (rig.to_str().unwrap(), db.to_str().unwrap());
    let count = |sql: &str| -> i64 {
        rusqlite::Connection::open_with_flags(&db, rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY)
            .and_then(|c| c.query_row(sql, [], |r| r.get(0)))
            .unwrap_or(0)
    };
    let child = std::process::Command::new(crate::support::rigd::RIGD)
        .args(campaign_args(&db, "20", &["--twin", "--rig-config", rig_s]))
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Interrupted (Ctrl-C) once a run is done.
    let start = std::time::Instant::now();
    while count("SELECT COUNT(*) FROM runs WHERE status = 'completed'") < 1 {
        assert!(start.elapsed().as_secs() < 120, "no run completed");
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    let pid = rustix::process::Pid::from_raw(child.id() as i32).unwrap();
    rustix::process::kill_process(pid, rustix::process::Signal::INT).unwrap();
    let out = child.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(130), "{}", text(&out.stderr));

    // Resumed without --twin: it goes on with its twin.
    let out = rigd(&[
        "campaign",
        "resume",
        "--speed",
        "max",
        "--rig-config",
        rig_s,
        "--db",
        db_s,
    ]);
    let err = text(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(
        err.contains("rigd: campaign 1 ran with the digital twin: it goes on with it"),
        "{err}"
    );
    assert_eq!(
        count("SELECT COUNT(*) FROM campaign_events WHERE event = 'twin-started'"),
        2
    );
    assert_eq!(
        count("SELECT COUNT(DISTINCT treatment) FROM twin_runs WHERE campaign_id = 1"),
        2,
        "{err}"
    );
    assert!(
        text(&out.stdout).contains("Digital twin, predicted against measured"),
        "{}",
        text(&out.stdout)
    );
}
