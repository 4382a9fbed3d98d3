//! The arch/stall alarm end to end: `rigd campaign --rig sim --inject-arch RUN:AT_S:DURATION_S`
//! stops that run's discharge for the interval, and rigd raises the alarm in that run — on the
//! terminal, as a `collect → collect` transition of the run and as its flag — within the
//! stated delay (docs/campaigns.md: an arch of 2 s or more that begins 3.5 s or more into the
//! collection is raised within 2 s), and in no other run; the arched run is kept out of the
//! statistics and repeated. Bad `--inject-arch` values, and an arch asked of a rig that is not
//! simulated, are one-line errors that leave no database behind.

use crate::support::rigd::{rigd, temp_dir, text};

/// The stated detection delay.
const DELAY_S: f64 = 2.0;

#[test]
fn an_injected_arch_raises_the_alarm_in_that_run_only_within_the_delay() {
    let tmp = temp_dir("e2e-arch");
    let db = tmp.path().join("rigd.sqlite");
    let dbs = db.to_str().unwrap();
    let out = rigd(&[
        "campaign",
        "--rig",
        "sim",
        "--speed",
        "max",
        "--seed",
        "5",
        "--replicates",
        "2",
        "--settle-s",
        "5",
        "--inject-arch",
        "3:10:6",
        "--db",
        dbs,
    ]);
    let stderr = text(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    // On the terminal: one alarm, run 3's.
    let alarms: Vec<&str> = stderr.lines().filter(|l| l.contains("ALARM")).collect();
    assert_eq!(alarms.len(), 1, "{stderr}");
    assert!(
        alarms[0].starts_with("rigd: run 3: ALARM arch/stall alarm"),
        "{stderr}"
    );
    assert!(stderr.contains("run 3: #3"), "{stderr}");
    assert!(
        stderr
            .lines()
            .any(|l| l.contains("run 3: #3") && l.contains("FLAGGED (arch/stall alarm")),
        "{stderr}"
    );
    // The arched run is repeated: 6 planned, 7 runs, 6 valid.
    let stdout = text(&out.stdout);
    assert!(stdout.contains("6 of 6 planned runs valid"), "{stdout}");

    let runs = rigd(&["runs", "--db", dbs, "--json"]);
    assert!(runs.status.success(), "{}", text(&runs.stderr));
    let runs: serde_json::Value = serde_json::from_slice(&runs.stdout).unwrap();
    let runs = runs.as_array().unwrap();
    assert_eq!(runs.len(), 7);
    for r in runs {
        let id = r["id"].as_i64().unwrap();
        let show = rigd(&["runs", "show", &id.to_string(), "--db", dbs, "--json"]);
        assert!(show.status.success(), "{}", text(&show.stderr));
        let v: serde_json::Value = serde_json::from_slice(&show.stdout).unwrap();
        let events: Vec<&serde_json::Value> = v["transitions"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|t| t["from"] == "collect" && t["to"] == "collect")
            .collect();
        let flag = v["run"]["flag_reasons"].as_str().unwrap_or("");
        if id != 3 {
            assert!(events.is_empty(), "run {id}: {events:?}");
            assert_eq!(r["flagged"], false, "run {id}: {flag}");
            continue;
        }
        assert_eq!(r["flagged"], true);
        assert!(flag.contains("arch/stall alarm"), "{flag}");
        assert_eq!(events.len(), 1, "{events:?}");
        let reason = events[0]["reason"].as_str().unwrap();
        assert!(reason.starts_with("arch/stall alarm"), "{reason}");
        let start = v["run"]["collect_start_unix_s"].as_f64().unwrap();
        let at = events[0]["t_unix_s"].as_f64().unwrap() - start;
        let delay = at - 10.0;
        assert!(
            delay > 0.0 && delay <= DELAY_S,
            "alarm {at:.3} s into the collection: {delay:.3} s after the arch"
        );
        // The 6 s arch cost 6 s of flow: at most 24/30 of the run's mass is in the pan.
        let mass = v["run"]["mass_g"].as_f64().unwrap();
        assert!(mass < 0.85 * 566.8, "{mass}");
    }
}

#[test]
fn bad_inject_arch_values_are_one_line_errors_and_write_nothing() {
    let tmp = temp_dir("e2e-arch-bad");
    let db = tmp.path().join("rigd.sqlite");
    let dbs = db.to_str().unwrap();
    for (value, names) in [
        ("3:x:5", "AT_S \"x\""),
        ("3:10", "three parts"),
        ("0:10:5", "RUN \"0\""),
        ("3:10:-1", "DURATION_S \"-1\""),
    ] {
        let out = rigd(&[
            "campaign",
            "--rig",
            "sim",
            "--replicates",
            "1",
            "--inject-arch",
            "1:5:2",
            "--inject-arch",
            value,
            "--db",
            dbs,
        ]);
        let stderr = text(&out.stderr);
        assert!(!out.status.success(), "{value}: {stderr}");
        assert_eq!(stderr.lines().count(), 1, "{value}: {stderr}");
        assert!(
            stderr.contains("--inject-arch") && stderr.contains(names),
            "{value}: {stderr}"
        );
        assert!(!db.exists(), "{value}: a database was written");
    }
    // A real hopper arches when it will.
    let rig = tmp.path().join("rig.toml");
    std::fs::write(&rig, "[devices.motor]\nbackend = \"sim\"\n").unwrap();
    let out = rigd(&[
        "campaign",
        "--rig",
        "hardware",
        "--rig-config",
        rig.to_str().unwrap(),
        "--inject-arch",
        "1:5:2",
        "--db",
        dbs,
    ]);
    let stderr = text(&out.stderr);
    assert!(!out.status.success(), "{stderr}");
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    assert!(
        stderr.contains("--inject-arch: only the simulated rig"),
        "{stderr}"
    );
    assert!(!db.exists());
}
