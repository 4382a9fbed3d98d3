//! The main job end to end: `rigd campaign --rig sim --speed max` on a fresh database prints the
//! Table-14-like summary, the ANOVA, the Tukey groups and where the data are, and the stored
//! campaign feeds `rigd stats --campaign` and `rigd export`.

use crate::support::rigd::{rigd, temp_dir, text};

#[test]
fn campaign_on_the_sim_rig_reports_table_anova_tukey_and_data() {
    let tmp = temp_dir("e2e-campaign");
    let dir = tmp.path();
    let db = dir.join("rigd.sqlite");
    let dbs = db.to_str().unwrap();
    // Fewer replicates than the study's 20 keep the debug-build suite quick; the command is the
    // README's main one otherwise.
    let out = rigd(&[
        "campaign",
        "--rig",
        "sim",
        "--speed",
        "max",
        "--seed",
        "7",
        "--replicates",
        "4",
        "--db",
        dbs,
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let stdout = text(&out.stdout);
    for needle in [
        "58.33Hz/1.2mm",
        "29.17Hz/0.2mm",
        "no-vibration",
        "95 % CI",
        "One-way ANOVA",
        "F(2, 9)",
        "Tukey HSD",
        "Data: database",
        "12 of 12 planned runs valid",
    ] {
        assert!(
            stdout.contains(needle),
            "{needle:?} missing from:\n{stdout}"
        );
    }
    assert!(db.exists());

    let stats = rigd(&["stats", "--campaign", "1", "--db", dbs, "--json"]);
    assert!(stats.status.success(), "{}", text(&stats.stderr));
    let v: serde_json::Value = serde_json::from_slice(&stats.stdout).unwrap();
    let groups = v["groups"].as_array().unwrap();
    assert_eq!(groups.len(), 3);
    assert_eq!(groups[0]["name"], "58.33Hz/1.2mm");
    let m0 = groups[0]["mean"].as_f64().unwrap();
    let m2 = groups[2]["mean"].as_f64().unwrap();
    assert!(m0 > m2 + 50.0, "vibration discharges more: {m0} vs {m2}");

    // The export of the valid runs goes straight into `rigd stats FILE.csv`, same answer.
    let csv = dir.join("runs.csv");
    let exp = rigd(&[
        "export",
        "1",
        "--csv",
        "--valid",
        "--db",
        dbs,
        "--out",
        csv.to_str().unwrap(),
    ]);
    assert!(exp.status.success(), "{}", text(&exp.stderr));
    let from_csv = rigd(&["stats", csv.to_str().unwrap(), "--json"]);
    assert!(from_csv.status.success(), "{}", text(&from_csv.stderr));
    let w: serde_json::Value = serde_json::from_slice(&from_csv.stdout).unwrap();
    // The same data in a different order (the export is chronological, the report groups by
    // treatment): the same F up to floating-point summation order.
    let f_csv = w["anova"]["f"].as_f64().expect("anova.f from the CSV");
    let f_db = v["anova"]["f"].as_f64().expect("anova.f from the database");
    assert!(
        (f_csv - f_db).abs() <= 1e-12 * f_db.abs(),
        "F from the export {f_csv} vs from the database {f_db}"
    );

    // The stored excitation of every run is `rigd analyze` of its stored capture.
    let exp = rigd(&["export", "1", "--json", "--db", dbs]);
    assert!(exp.status.success(), "{}", text(&exp.stderr));
    let rows: serde_json::Value = serde_json::from_slice(&exp.stdout).unwrap();
    let rows = rows.as_array().expect("an array of runs");
    let mut analysed = 0;
    for r in rows.iter().filter(|r| r["status"] == "completed") {
        let files = r["captures"].as_str().unwrap_or_default();
        let accel = files
            .split(';')
            .find(|p| p.ends_with("-accel.jsonl"))
            .unwrap_or_else(|| panic!("run {} has no accelerometer capture: {files}", r["run_id"]));
        let out = rigd(&["analyze", accel, "--json"]);
        if r["treatment"] == "no-vibration" {
            // Nothing vibrates: "no vibration", 0 mm at 0 r/min, as stored.
            assert!(out.status.success(), "{}", text(&out.stderr));
            let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
            assert_eq!(report["vibration"], false);
            assert_eq!(r["measured_amplitude_mm"], report["amplitude_mm"]);
            assert_eq!(r["achieved_speed_rpm"], report["speed_rpm"]);
            assert_eq!(r["measured_amplitude_mm"], 0.0);
            assert_eq!(r["achieved_speed_rpm"], 0.0);
            // With --require-tone, the analysis's refusal.
            let strict = rigd(&["analyze", accel, "--require-tone"]);
            assert!(!strict.status.success());
            assert!(
                text(&strict.stderr).contains("no clear vibration tone"),
                "{}",
                text(&strict.stderr)
            );
            continue;
        }
        assert!(out.status.success(), "{accel}: {}", text(&out.stderr));
        let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        assert_eq!(
            r["measured_amplitude_mm"], report["amplitude_mm"],
            "run {}",
            r["run_id"]
        );
        assert_eq!(r["measured_frequency_hz"], report["frequency_hz"]);
        assert_eq!(r["measured_speed_rpm"], report["speed_rpm"]);
        assert_eq!(r["achieved_speed_rpm"], report["speed_rpm"]);
        assert_eq!(report["source"]["format"], "rig-capture/1");
        analysed += 1;
    }
    assert!(analysed >= 8, "{analysed} runs analysed");
}
