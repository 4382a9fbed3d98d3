//! `rigd analyze` on bad input: every case exits non-zero with one line on stderr naming the file
//! (and the line and column where there is one); a cut-short last line is only a warning.

use crate::support::rigd::{rigd, temp_dir, workspace_file};
use std::process::Output;

fn fixture(name: &str) -> String {
    workspace_file("tests/fixtures")
        .join(name)
        .display()
        .to_string()
}

fn stderr_line(out: &Output) -> String {
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    let lines: Vec<&str> = stderr.lines().collect();
    assert_eq!(lines.len(), 1, "expected one stderr line, got {stderr:?}");
    lines[0].to_owned()
}

/// Runs `rigd analyze ARGS`, expects failure with exit code 1 and one stderr line, returns it.
fn fails(args: &[&str]) -> String {
    let mut all = vec!["analyze"];
    all.extend_from_slice(args);
    let out = rigd(&all);
    assert_eq!(out.status.code(), Some(1), "args {args:?}: {out:?}");
    assert!(out.stdout.is_empty(), "stdout not empty: {out:?}");
    let line = stderr_line(&out);
    assert!(line.starts_with("rigd: "), "{line}");
    assert!(!line.contains("panicked"), "{line}");
    line
}

#[test]
fn missing_file() {
    let line = fails(&["/no/such/dir/capture.jsonl"]);
    assert!(
        line.starts_with("rigd: /no/such/dir/capture.jsonl: cannot read:"),
        "{line}"
    );
}

#[test]
fn empty_capture() {
    let path = fixture("empty.jsonl");
    let line = fails(&[&path]);
    assert_eq!(
        line,
        format!("rigd: {path}: empty capture: the file has no data")
    );
}

#[test]
fn header_only_capture() {
    let path = fixture("header-only.jsonl");
    let line = fails(&[&path]);
    assert!(
        line.starts_with(&format!("rigd: {path}: header only")),
        "{line}"
    );
}

#[test]
fn capture_without_accelerometer_frames() {
    let path = fixture("no-accel-frames.jsonl");
    let line = fails(&[&path]);
    assert!(
        line.starts_with(&format!("rigd: {path}: no accelerometer frames")),
        "{line}"
    );
    assert!(line.contains("10 bytes"), "{line}");
}

#[test]
fn garbled_line_names_line_and_column() {
    let path = fixture("garbled-line.jsonl");
    let line = fails(&[&path, "--json"]);
    assert!(line.starts_with(&format!("rigd: {path}:4:")), "{line}");
    assert!(line.contains("not a JSON object"), "{line}");
}

#[test]
fn bad_hex_names_line_and_column() {
    let path = fixture("bad-hex.jsonl");
    let line = fails(&[&path]);
    assert!(
        line.starts_with(&format!("rigd: {path}:3:109: bad \"hex\"")),
        "{line}"
    );
}

#[test]
fn csv_without_acceleration_columns() {
    let path = fixture("witmotion-no-accel.txt");
    let line = fails(&[&path]);
    assert!(
        line.starts_with(&format!("rigd: {path}:1: no acceleration columns")),
        "{line}"
    );
}

#[test]
fn csv_with_a_non_numeric_cell() {
    let path = fixture("witmotion-bad-cell.txt");
    let line = fails(&[&path]);
    assert_eq!(
        line,
        format!("rigd: {path}:3:5: field 5 (\"Acceleration Y(g)\"): \"--\" is not a number")
    );
}

#[test]
fn forced_format_that_does_not_fit() {
    let path = fixture("header-only.jsonl");
    let line = fails(&[&path, "--format", "witmotion-csv"]);
    assert!(line.starts_with(&format!("rigd: {path}:1:")), "{line}");
    let line = fails(&[&path, "--format", "raw", "--rate", "200"]);
    assert!(
        line.starts_with(&format!("rigd: {path}: no accelerometer frames")),
        "{line}"
    );
}

#[test]
fn raw_capture_needs_a_rate_and_unknown_bytes_are_refused() {
    let tmp = temp_dir("raw");
    let dir = tmp.path();
    let raw = dir.join("stream.bin");
    let frame: Vec<u8> = (0..20)
        .map(|i| {
            u8::from_str_radix(
                &"5561fcffefff110800000000000098ff0d00f831"[2 * i..2 * i + 2],
                16,
            )
            .unwrap()
        })
        .collect();
    std::fs::write(&raw, frame.repeat(50)).unwrap();
    let raw = raw.display().to_string();
    let line = fails(&[&raw]);
    assert!(
        line.contains("--rate") && line.starts_with(&format!("rigd: {raw}:")),
        "{line}"
    );
    let line = fails(&[&raw, "--rate", "-200"]);
    assert!(line.contains("--rate must be a positive"), "{line}");

    let junk = dir.join("junk.bin");
    std::fs::write(&junk, [0u8, 1, 2, 3, 0xfe, 0xff, 0x80, 0]).unwrap();
    let junk = junk.display().to_string();
    let line = fails(&[&junk]);
    assert!(
        line.starts_with(&format!("rigd: {junk}: cannot tell the capture format")),
        "{line}"
    );
}

#[test]
fn bad_arguments_are_usage_errors() {
    let out = rigd(&["analyze"]);
    assert_eq!(out.status.code(), Some(2), "{out:?}");
    let out = rigd(&["analyze", "x.jsonl", "--format", "xml"]);
    assert_eq!(out.status.code(), Some(2), "{out:?}");
    let out = rigd(&["analyze", "x.jsonl", "--rate", "fast"]);
    assert_eq!(out.status.code(), Some(2), "{out:?}");
}
