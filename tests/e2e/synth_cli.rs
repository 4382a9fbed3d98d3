//! `rigd synth`: what it writes (a rig-capture/1 file with the truth in its header), what it
//! prints, determinism, and that bad arguments leave nothing behind.

use crate::support::rigd::{rigd, temp_dir};
use serde_json::Value;
use std::path::Path;

fn synth(args: &[&str]) -> std::process::Output {
    let mut all = vec!["synth"];
    all.extend_from_slice(args);
    rigd(&all)
}

fn header_of(path: &Path) -> serde_json::Map<String, Value> {
    let text = std::fs::read_to_string(path).expect("capture written");
    let first = text.lines().next().expect("a header line");
    match serde_json::from_str::<Value>(first).expect("header is JSON") {
        Value::Object(m) => m,
        other => panic!("header is not an object: {other}"),
    }
}

#[test]
fn writes_a_capture_with_the_truth_in_header_and_stdout() {
    let tmp = temp_dir("writes");
    let dir = tmp.path();
    let out = dir.join("low.jsonl");
    let o = synth(&[
        "--out",
        out.to_str().unwrap(),
        "--preset",
        "low",
        "--seconds",
        "5",
        "--seed",
        "7",
    ]);
    assert!(o.status.success(), "{o:?}");
    let stdout = String::from_utf8(o.stdout).unwrap();
    assert!(
        stdout.starts_with(&format!("wrote {}:", out.display())),
        "{stdout}"
    );
    let truth_line = stdout
        .lines()
        .find_map(|l| l.strip_prefix("truth "))
        .expect("truth printed");
    let printed: Value = serde_json::from_str(truth_line).expect("truth is JSON");

    let header = header_of(&out);
    assert_eq!(header["capture"], "rig-capture/1");
    assert_eq!(header["dev"], "imu");
    assert_eq!(header["sensor"], "WT9011DCL-BT50");
    assert_eq!(header["link"], "ble");
    assert_eq!(header["rate_hz"], 200.0);
    assert_eq!(header["synthetic"], true);
    assert_eq!(header["preset"], "low");
    assert_eq!(header["truth"], printed);
    assert_eq!(header["spec"]["seed"], 7);
    assert_eq!(header["spec"]["duration_s"], 5.0);
    let f = printed["frequency_hz"].as_f64().unwrap();
    assert!((f - 29.17).abs() < 0.01, "{f}");
    assert_eq!(printed["amplitude_mm"], 0.2);

    // Every further line is an imu chunk with a time and an even number of hex digits.
    let text = std::fs::read_to_string(&out).unwrap();
    let mut last_t = 0.0;
    let mut lines = 0;
    for line in text.lines().skip(1) {
        let v: Value = serde_json::from_str(line).unwrap();
        assert_eq!(v["dev"], "imu");
        let t = v["t"].as_f64().unwrap();
        assert!(t >= last_t, "time goes back at {line}");
        last_t = t;
        let hex = v["hex"].as_str().unwrap();
        assert!(hex.len() & 1 == 0 && hex.chars().all(|c| c.is_ascii_hexdigit()));
        lines += 1;
    }
    assert!(lines > 100, "{lines} chunks");
    assert!((4.5..5.6).contains(&last_t), "last t {last_t}");
    // No temporary file left beside it.
    assert_eq!(std::fs::read_dir(dir).unwrap().count(), 1);
}

#[test]
fn truth_to_a_file_and_flags_override_the_preset() {
    let tmp = temp_dir("truthfile");
    let dir = tmp.path();
    let out = dir.join("c.jsonl");
    let truth = dir.join("c.truth.json");
    let o = synth(&[
        "--out",
        out.to_str().unwrap(),
        "--freq",
        "40",
        "--amplitude-mm",
        "0.5",
        "--seconds",
        "3",
        "--rate",
        "100",
        "--link",
        "serial",
        "--truth",
        truth.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{o:?}");
    let stdout = String::from_utf8(o.stdout).unwrap();
    assert!(!stdout.contains("truth {"), "{stdout}");
    let t: Value = serde_json::from_str(&std::fs::read_to_string(&truth).unwrap()).unwrap();
    assert_eq!(t["amplitude_mm"], 0.5);
    assert!((t["frequency_hz"].as_f64().unwrap() - 40.0).abs() < 0.01);
    let header = header_of(&out);
    assert_eq!(header["truth"], t);
    assert_eq!(header["link"], "serial");
    assert_eq!(header["rate_hz"], 100.0);
    assert_eq!(header["preset"], Value::Null);
    let true_rate = header["spec"]["true_rate_hz"].as_f64().unwrap();
    assert!(true_rate < 100.0 && true_rate > 98.0, "{true_rate}");
}

#[test]
fn same_seed_same_file_other_seed_other_file() {
    let tmp = temp_dir("seed");
    let dir = tmp.path();
    let run = |name: &str, seed: &str| {
        let p = dir.join(name);
        let o = synth(&[
            "--out",
            p.to_str().unwrap(),
            "--preset",
            "high",
            "--seconds",
            "2",
            "--seed",
            seed,
        ]);
        assert!(o.status.success(), "{o:?}");
        std::fs::read(p).unwrap()
    };
    let a = run("a.jsonl", "3");
    let b = run("b.jsonl", "3");
    let c = run("c.jsonl", "4");
    assert_eq!(a, b);
    assert_ne!(a, c);
}

#[test]
fn bad_arguments_leave_nothing_written() {
    let tmp = temp_dir("bad");
    let dir = tmp.path();
    let out = dir.join("x.jsonl");
    let out_s = out.to_str().unwrap();
    for args in [
        vec!["--out", out_s, "--preset", "loud"],
        vec!["--out", out_s, "--seconds", "0"],
        vec!["--out", out_s, "--seconds", "-3"],
        vec!["--out", out_s, "--freq", "NaN"],
        vec!["--out", out_s, "--amplitude-mm", "-1"],
        vec!["--out", out_s, "--rate", "0"],
    ] {
        let o = synth(&args);
        assert_eq!(o.status.code(), Some(1), "{args:?}: {o:?}");
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(stderr.lines().count(), 1, "{args:?}: {stderr}");
        assert!(stderr.starts_with("rigd: "), "{stderr}");
        assert!(!out.exists(), "{args:?} wrote a file");
    }
    // A directory that does not exist: one line naming the path, nothing created.
    let missing = dir.join("no").join("such").join("x.jsonl");
    let o = synth(&["--out", missing.to_str().unwrap(), "--seconds", "1"]);
    assert_eq!(o.status.code(), Some(1), "{o:?}");
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        stderr.starts_with(&format!("rigd: {}: cannot write", missing.display())),
        "{stderr}"
    );
    // The output path is a directory: refused, the directory untouched.
    let o = synth(&["--out", dir.to_str().unwrap(), "--seconds", "1"]);
    assert_eq!(o.status.code(), Some(1), "{o:?}");
    assert_eq!(std::fs::read_dir(dir).unwrap().count(), 0);
    // Missing --out is a usage error.
    assert_eq!(synth(&[]).status.code(), Some(2));
}
