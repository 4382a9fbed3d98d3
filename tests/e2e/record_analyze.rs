//! What `rigd record` writes is what `rigd analyze` reads: record on the simulated rig, analyse
//! the capture with the offline analysis, and compare with the rig's truth (3500 r/min makes a
//! 1.2 mm vibration on the simulated hopper).

use crate::support::rigd::{rigd, temp_dir};
use serde_json::Value;

fn record(out: &std::path::Path, extra: &[&str]) -> Value {
    let mut args = vec![
        "record",
        "--seconds",
        "10",
        "--out",
        out.to_str().unwrap(),
        "--rig",
        "sim",
        "--speed",
        "max",
        "--json",
    ];
    args.extend_from_slice(extra);
    let o = rigd(&args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(&o.stdout).unwrap()
}

#[test]
fn recorded_capture_analyses_to_the_rigs_truth() {
    let tmp = temp_dir("rec-analyze");
    let dir = tmp.path();
    let out = dir.join("run.jsonl");
    let summary = record(&out, &["--rpm", "3500"]);
    let o = rigd(&["analyze", out.to_str().unwrap(), "--json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: Value = serde_json::from_slice(&o.stdout).unwrap();
    let rpm = v["speed_rpm"].as_f64().unwrap();
    let amp = v["amplitude_mm"].as_f64().unwrap();
    // The closed loop holds ±1 %; the ramp at the start pulls the whole-capture figure a little.
    assert!((rpm - 3500.0).abs() <= 35.0, "speed {rpm} r/min");
    assert!((amp - 1.2).abs() <= 0.12, "amplitude {amp} mm");
    // The analysis read the header the recorder wrote, and every sample the run counted.
    assert_eq!(v["nominal_rate_hz"].as_f64(), Some(200.0));
    assert_eq!(v["samples"].as_u64(), summary["samples"].as_u64());
    assert_eq!(v["source"]["format"], "rig-capture/1", "{}", v["source"]);
    assert_eq!(v["source"]["chunks"].as_u64(), summary["chunks"].as_u64());
    // The sim's sensor runs slow (198.6 Hz for 200): the analysis finds it from arrival times.
    let rate = v["sample_rate_hz"].as_f64().unwrap();
    assert!((rate - 198.6).abs() < 0.5, "rate {rate}");
}

#[test]
fn motor_off_records_no_tone_and_analyze_says_so() {
    let tmp = temp_dir("rec-off");
    let dir = tmp.path();
    let out = dir.join("off.jsonl");
    let summary = record(&out, &[]);
    let estimates = summary["estimates"].as_array().unwrap();
    assert!(estimates.len() >= 9, "{summary}");
    assert!(
        estimates.iter().all(|e| e["speed_rpm"].is_null()),
        "{summary}"
    );
    assert!(summary["achieved_rpm"].is_null());
    let text = std::fs::read_to_string(&out).unwrap();
    let control: Vec<Value> = text
        .lines()
        .filter_map(|l| serde_json::from_str::<Value>(l).ok())
        .filter(|v| v["dev"] == "control")
        .collect();
    assert!(control.len() >= 9);
    for c in &control {
        let why = c["no_tone"].as_str().unwrap_or_default();
        assert!(why.contains("no clear vibration tone"), "{c}");
    }
    // Motor off: "no vibration", amplitude 0 (exit 0); --require-tone refuses it.
    let o = rigd(&["analyze", out.to_str().unwrap(), "--json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let report: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(report["vibration"], false);
    assert_eq!(report["amplitude_mm"], 0.0);
    assert!(report["no_vibration"]
        .as_str()
        .unwrap_or_default()
        .contains("no clear vibration tone"));
    let o = rigd(&["analyze", out.to_str().unwrap(), "--require-tone"]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("no clear vibration tone"), "{err}");
}
