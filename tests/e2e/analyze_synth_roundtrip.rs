//! `rigd synth` then `rigd analyze --json`: the report's keys, and its values against the truth
//! within the tolerances (frequency 0.2 %, amplitude 1 %; 2 % with speed wander and lost
//! notifications), through every capture format: rig-capture/1 (BLE and serial), with other
//! devices' lines interleaved, cut short by a crash, as raw bytes, and as a WitMotion CSV export.

use crate::support::rigd::{rigd, temp_dir, RIGD};
use serde_json::Value;
use std::path::{Path, PathBuf};

/// `rigd synth --out DIR/NAME.jsonl ARGS`; returns the path and the printed truth.
fn synth(dir: &Path, name: &str, args: &[&str]) -> (PathBuf, Value) {
    let out = dir.join(format!("{name}.jsonl"));
    let mut all = vec!["synth", "--out", out.to_str().unwrap()];
    all.extend_from_slice(args);
    let o = rigd(&all);
    assert!(o.status.success(), "synth {args:?}: {o:?}");
    let stdout = String::from_utf8(o.stdout).unwrap();
    let truth = stdout
        .lines()
        .find_map(|l| l.strip_prefix("truth "))
        .expect("truth printed");
    (out, serde_json::from_str(truth).unwrap())
}

/// `rigd analyze PATH --json ARGS`, expecting success; the parsed report.
fn analyze(path: &Path, args: &[&str]) -> Value {
    let mut all = vec!["analyze", path.to_str().unwrap(), "--json"];
    all.extend_from_slice(args);
    let o = rigd(&all);
    assert!(o.status.success(), "analyze {args:?}: {o:?}");
    let text = String::from_utf8(o.stdout).unwrap();
    assert!(!text.contains("NaN") && !text.contains("inf"), "{text}");
    serde_json::from_str(&text).expect("one JSON object")
}

fn num(v: &Value, key: &str) -> f64 {
    v[key]
        .as_f64()
        .unwrap_or_else(|| panic!("{key} is not a number in {v}"))
}

fn rel_err(got: f64, want: f64) -> f64 {
    (got - want).abs() / want.abs()
}

/// The keys the issue requires, with sane types.
fn check_keys(report: &Value) {
    for key in [
        "sample_rate_hz",
        "frequency_hz",
        "speed_rpm",
        "amplitude_mm",
        "displacement_pp_mm",
        "displacement_rms_mm",
        "peak_accel_ms2",
        "clipped_fraction",
    ] {
        let x = num(report, key);
        assert!(x.is_finite() && x >= 0.0, "{key} = {x}");
    }
    assert!(report["samples"].as_u64().is_some_and(|n| n > 0));
    for axis in ["x", "y", "z"] {
        assert!(report["axes"][axis].as_f64().is_some(), "axes.{axis}");
    }
    let estimators = report["estimators"].as_object().expect("estimators object");
    assert!(!estimators.is_empty());
    for (name, e) in estimators {
        if !e.is_null() {
            assert!(e["amplitude_mm"].as_f64().is_some(), "estimators.{name}");
        }
    }
    assert!(report["warnings"].is_array());
    assert!(report["source"]["format"].is_string());
}

fn check_against_truth(report: &Value, truth: &Value, tol_amp: f64, what: &str) {
    check_keys(report);
    let f = num(report, "frequency_hz");
    let f_true = num(truth, "frequency_hz");
    assert!(
        rel_err(f, f_true) <= 0.002,
        "{what}: frequency {f} vs {f_true}"
    );
    let a = num(report, "amplitude_mm");
    let a_true = num(truth, "amplitude_mm");
    assert!(
        rel_err(a, a_true) <= tol_amp,
        "{what}: amplitude {a} vs {a_true}"
    );
    let rpm = num(report, "speed_rpm");
    assert!(
        (rpm - 60.0 * f).abs() < 1e-6 * rpm.max(1.0),
        "{what}: rpm {rpm}"
    );
    let pp = num(report, "displacement_pp_mm");
    assert!(rel_err(pp, 2.0 * a) < 0.05, "{what}: pp {pp} vs 2 × {a}");
    let rms = num(report, "displacement_rms_mm");
    assert!(rms < a && rms > 0.5 * a, "{what}: rms {rms} vs peak {a}");
}

#[test]
fn presets_within_tolerance() {
    let tmp = temp_dir("presets");
    let dir = tmp.path();
    for (preset, tol) in [
        ("low", 0.01),
        ("high", 0.01),
        ("oblique", 0.01),
        ("wander", 0.02),
    ] {
        let (path, truth) = synth(dir, preset, &["--preset", preset]);
        let report = analyze(&path, &[]);
        check_against_truth(&report, &truth, tol, preset);
        assert_eq!(report["source"]["format"], "rig-capture/1");
        assert_eq!(report["source"]["detected"], true);
        assert_eq!(report["samples"], truth["samples"], "{preset}");
        let sr = num(&report, "sample_rate_hz");
        assert!(
            rel_err(sr, num(&truth, "sample_rate_hz")) < 0.002,
            "{preset}: rate {sr}"
        );
        if preset == "high" {
            let clipped = num(&report, "clipped_fraction");
            assert!(clipped > 0.0, "high preset should clip");
            assert!(
                (clipped - num(&truth, "clipped_fraction")).abs() < 0.01,
                "clipped {clipped} vs {}",
                truth["clipped_fraction"]
            );
        }
    }
}

#[test]
fn serial_link_and_text_output() {
    let tmp = temp_dir("serial");
    let dir = tmp.path();
    let (path, truth) = synth(
        dir,
        "serial",
        &["--preset", "low", "--link", "serial", "--seed", "5"],
    );
    let report = analyze(&path, &[]);
    check_against_truth(&report, &truth, 0.01, "serial");
    // Without --json: the source line first, then the report's text.
    let o = rigd(&["analyze", path.to_str().unwrap()]);
    assert!(o.status.success(), "{o:?}");
    let text = String::from_utf8(o.stdout).unwrap();
    let first = text.lines().next().unwrap();
    assert!(
        first.contains(&path.display().to_string()) && first.contains("rig-capture/1 (detected)"),
        "{first}"
    );
    assert!(text.lines().count() > 3, "{text}");
    assert!(!text.contains("NaN"), "{text}");
}

#[test]
fn other_devices_interleaved_and_a_cut_last_line() {
    let tmp = temp_dir("interleaved");
    let dir = tmp.path();
    let (path, truth) = synth(dir, "low", &["--preset", "low", "--seconds", "30"]);
    let text = std::fs::read_to_string(&path).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    let mut mixed = String::new();
    let mut balance = 0;
    for (i, line) in lines.iter().enumerate() {
        mixed.push_str(line);
        mixed.push('\n');
        if i > 0 && i % 100 == 0 {
            let t = serde_json::from_str::<Value>(line).unwrap()["t"]
                .as_f64()
                .unwrap();
            mixed.push_str(&format!(
                "{{\"t\":{t:.6},\"dev\":\"balance\",\"text\":\"S S     {:>6.2} g\"}}\n",
                0.5 * i as f64
            ));
            balance += 1;
        }
    }
    let mixed_path = dir.join("mixed.jsonl");
    std::fs::write(&mixed_path, &mixed).unwrap();
    let report = analyze(&mixed_path, &[]);
    check_against_truth(&report, &truth, 0.01, "interleaved");
    assert_eq!(report["source"]["other_device_lines"]["balance"], balance);

    // Cut the file in the middle of its last line, as a crash would.
    let cut = &mixed[..mixed.trim_end().len() - 25];
    let cut_path = dir.join("cut.jsonl");
    std::fs::write(&cut_path, cut).unwrap();
    let report = analyze(&cut_path, &[]);
    check_against_truth(&report, &truth, 0.01, "cut");
    let warnings: Vec<&str> = report["warnings"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(Value::as_str)
        .collect();
    let line_no = cut.lines().count();
    assert!(
        warnings
            .iter()
            .any(|w| w.contains(&format!("cut.jsonl:{line_no}:")) && w.contains("cut short")),
        "{warnings:?}"
    );
    assert!(report["samples"].as_u64().unwrap() < truth["samples"].as_u64().unwrap());
}

/// The frames of a rig-capture/1 file: (t, bytes) per chunk line.
fn chunks(path: &Path) -> Vec<(f64, Vec<u8>)> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| {
            let v: Value = serde_json::from_str(l).unwrap();
            let hex = v["hex"].as_str().unwrap();
            let bytes = (0..hex.len() / 2)
                .map(|i| u8::from_str_radix(&hex[2 * i..2 * i + 2], 16).unwrap())
                .collect();
            (v["t"].as_f64().unwrap(), bytes)
        })
        .collect()
}

#[test]
fn raw_byte_capture_with_rate() {
    let tmp = temp_dir("raw");
    let dir = tmp.path();
    // A true rate equal to nominal: a raw capture has no host times to measure the rate with.
    let (path, truth) = synth(
        dir,
        "low",
        &["--preset", "low", "--link", "serial", "--true-rate", "200"],
    );
    let raw: Vec<u8> = chunks(&path).into_iter().flat_map(|c| c.1).collect();
    let raw_path = dir.join("stream.bin");
    std::fs::write(&raw_path, raw).unwrap();
    let report = analyze(&raw_path, &["--rate", "200"]);
    check_against_truth(&report, &truth, 0.01, "raw");
    assert_eq!(report["source"]["format"], "raw");
    assert_eq!(report["source"]["arrivals"], 0);
    let forced = analyze(&raw_path, &["--rate", "200", "--format", "raw"]);
    assert_eq!(forced["source"]["detected"], false);
    assert_eq!(forced["frequency_hz"], report["frequency_hz"]);
    // The bandwidth a raw capture cannot record reaches the analysis from the flag.
    assert_eq!(report["bandwidth_hz"], Value::Null);
    let with_bw = analyze(&raw_path, &["--rate", "200", "--bandwidth", "98"]);
    assert_eq!(with_bw["bandwidth_hz"], 98.0);
    let o = rigd(&[
        "analyze",
        raw_path.to_str().unwrap(),
        "--rate",
        "200",
        "--bandwidth",
        "-5",
    ]);
    assert_eq!(o.status.code(), Some(1), "{o:?}");
    assert!(String::from_utf8_lossy(&o.stderr).contains("--bandwidth-hz must be a positive"));
}

/// A WitMotion-style tab-separated export of a synthetic capture (4 decimals in g, the PC's
/// clock in milliseconds as the Time column).
fn to_witmotion_csv(path: &Path) -> String {
    let mut csv = String::from(
        "Time\tDevice name\tChip Time()\tAcceleration X(g)\tAcceleration Y(g)\tAcceleration Z(g)\tAngular velocity X(°/s)\tAngular velocity Y(°/s)\tAngular velocity Z(°/s)\tAngle X(°)\tAngle Y(°)\tAngle Z(°)\n",
    );
    let base_ms = (10 * 3600 + 15 * 60) * 1000;
    // Frames may straddle chunks (serial reads split anywhere): a frame belongs to the chunk
    // that completes it. Synthetic streams carry no garbage, so frames start at byte 0.
    let mut pending: Vec<u8> = Vec::new();
    for (t, bytes) in chunks(path) {
        pending.extend_from_slice(&bytes);
        let whole = pending.len() / 20 * 20;
        let frames: Vec<u8> = pending.drain(..whole).collect();
        let ms = base_ms + (t * 1000.0).round() as i64;
        let clock = format!(
            "{:02}:{:02}:{:02}.{:03}",
            ms / 3_600_000,
            ms / 60_000 % 60,
            ms / 1000 % 60,
            ms % 1000
        );
        for frame in frames.chunks_exact(20) {
            assert_eq!(&frame[..2], &[0x55, 0x61]);
            let g = |k: usize| {
                f64::from(i16::from_le_bytes([frame[2 + 2 * k], frame[3 + 2 * k]])) / 32768.0 * 16.0
            };
            csv.push_str(&format!(
                " {clock}\tWT901BLE67(d0:1c:1b:3a:ee:9d)\t2026-12-12 {clock}\t{:.4}\t{:.4}\t{:.4}\t0.000\t0.000\t0.000\t-0.252\t0.066\t-105.397\n",
                g(0),
                g(1),
                g(2)
            ));
        }
    }
    csv
}

#[test]
fn witmotion_csv_export() {
    let tmp = temp_dir("csv");
    let dir = tmp.path();
    for preset in ["low", "high"] {
        let (path, truth) = synth(dir, preset, &["--preset", preset, "--link", "serial"]);
        let csv_path = dir.join(format!("{preset}.txt"));
        let csv = to_witmotion_csv(&path);
        let bytes = if preset == "high" {
            // As the Chinese-locale Windows software writes it: CRLF, `°` in GBK (A1 E3).
            let mut out = Vec::new();
            for part in csv.replace('\n', "\r\n").split('°') {
                out.extend_from_slice(part.as_bytes());
                out.extend_from_slice(&[0xA1, 0xE3]);
            }
            out.truncate(out.len() - 2);
            out
        } else {
            csv.into_bytes()
        };
        std::fs::write(&csv_path, bytes).unwrap();
        let report = analyze(&csv_path, &[]);
        check_against_truth(&report, &truth, 0.01, preset);
        assert_eq!(report["source"]["format"], "witmotion-csv");
        assert_eq!(report["samples"], truth["samples"]);
        if preset == "high" {
            assert!(num(&report, "clipped_fraction") > 0.0);
        }
    }
}

#[test]
fn tones_the_rate_cannot_resolve_and_no_tone() {
    let tmp = temp_dir("unresolvable");
    let dir = tmp.path();
    let run = |name: &str, args: &[&str]| {
        let out = dir.join(format!("{name}.jsonl"));
        let mut all = vec!["synth", "--out", out.to_str().unwrap()];
        all.extend_from_slice(args);
        let o = rigd(&all);
        assert!(o.status.success(), "{o:?}");
        (
            out.clone(),
            rigd(&["analyze", out.to_str().unwrap(), "--json"]),
        )
    };
    // Just under Nyquist: 2.01 samples a cycle cannot be resolved. An error naming the file.
    let (out, o) = run(
        "nyquist",
        &[
            "--freq",
            "99.5",
            "--amplitude-mm",
            "0.05",
            "--rate",
            "200",
            "--true-rate",
            "200",
            "--seconds",
            "10",
        ],
    );
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{o:?}");
    assert!(o.stdout.is_empty());
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    assert!(
        stderr.starts_with(&format!("rigd: {}: ", out.display())),
        "{stderr}"
    );

    // No vibration at all: either refused in one line or analysed with a warning; never NaN.
    let (out, o) = run("still", &["--preset", "still", "--seconds", "10"]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!stderr.contains("panicked"), "{stderr}");
    if o.status.success() {
        let text = String::from_utf8(o.stdout).unwrap();
        assert!(!text.contains("NaN"), "{text}");
        let report: Value = serde_json::from_str(&text).unwrap();
        assert!(
            !report["warnings"].as_array().unwrap().is_empty(),
            "{report}"
        );
    } else {
        assert_eq!(o.status.code(), Some(1), "{o:?}");
        assert_eq!(stderr.lines().count(), 1, "{stderr}");
        assert!(
            stderr.starts_with(&format!("rigd: {}: ", out.display())),
            "{stderr}"
        );
    }
}

#[test]
fn capture_on_standard_input() {
    use std::io::Write;
    use std::process::{Command, Stdio};
    let tmp = temp_dir("stdin");
    let dir = tmp.path();
    let (path, truth) = synth(dir, "low", &["--preset", "low", "--seconds", "10"]);
    let mut child = Command::new(RIGD)
        .args(["analyze", "-", "--json"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("rigd starts");
    let bytes = std::fs::read(&path).unwrap();
    child.stdin.take().unwrap().write_all(&bytes).unwrap();
    let o = child.wait_with_output().unwrap();
    assert!(o.status.success(), "{o:?}");
    let report: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(report["source"]["path"], "<stdin>");
    check_against_truth(&report, &truth, 0.01, "stdin");

    // Bad input on stdin is named <stdin>.
    let mut child = Command::new(RIGD)
        .args(["analyze", "-"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("rigd starts");
    child
        .stdin
        .take()
        .unwrap()
        .write_all(b"{\"capture\":\"rig-capture/1\"}\n{\"t\":1,\"hex\":\"55\"\n{}\n")
        .unwrap();
    let o = child.wait_with_output().unwrap();
    assert_eq!(o.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(stderr.starts_with("rigd: <stdin>:2:"), "{stderr}");
}
