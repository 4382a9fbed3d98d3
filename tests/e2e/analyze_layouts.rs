//! `rigd analyze --describe` and `rigd synth --layout` on real sensor files' layouts: describe
//! says what the reader found in a committed WitMotion fixture (`tests/fixtures/witmotion/`:
//! layout, encoding, columns and their meaning, clock, what was skipped) without analysing, also
//! for a file that fails (its columns, then the error, exit 1); synth writes every layout with
//! link-loss holes and a filtered vibration, and the reader reads each back with the one hole
//! on any clock; synth's filter at a narrow bandwidth shows in the analysis by its closed-form
//! gain and is warned of; the text report says what the reader skipped and noticed.

use crate::support::rigd::{rigd, temp_dir, workspace_file};
use rig_analysis::AnalysisOptions;
use rig_daemon::capture::{analyze_capture, read_capture_bytes, Format, Layout, ReadOptions};
use std::path::PathBuf;

fn path(file: &str) -> PathBuf {
    workspace_file("tests/fixtures/witmotion").join(file)
}

#[test]
fn describe_says_what_the_reader_found() {
    let zh = path("pc-software-zh.csv");
    let o = rigd(&["analyze", "--describe", zh.to_str().expect("path")]);
    assert!(o.status.success(), "{o:?}");
    let text = String::from_utf8(o.stdout).expect("UTF-8");
    for want in [
        "layout pc-csv-zh",
        "UTF-8 with BOM, CRLF line ends, comma separated",
        "rows end in a separator",
        " 3 片上时间(): sensor clock (chip time)",
        " 4 加速度X(g): acceleration x, g",
        "17 气压(Pa): empty in every row, ignored",
        "clock        sensor clock (column 3 \"片上时间()\")",
        "9 empty columns ignored",
    ] {
        assert!(text.contains(want), "{want:?} not in\n{text}");
    }
    assert!(!text.contains("vibration"), "no analysis: {text}");

    let rep = path("app-export-repeated-rows.txt");
    let o = rigd(&[
        "analyze",
        "--describe",
        "--json",
        rep.to_str().expect("path"),
    ]);
    assert!(o.status.success(), "{o:?}");
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("json");
    assert_eq!(v["layout"], "app-txt");
    assert!(v["skipped"]["repeated_rows"]
        .as_u64()
        .is_some_and(|n| n > 400));

    // A file that fails: its header's columns, then the error; exit status 1.
    let dir = temp_dir("layouts");
    let bad = dir.path().join("no-accel.txt");
    std::fs::write(
        &bad,
        "time\tDeviceName\tAngleX(°)\r\n2025-6-29 21:59:0.5\tWT\t1.0\r\n",
    )
    .expect("write");
    let o = rigd(&["analyze", "--describe", bad.to_str().expect("path")]);
    assert_eq!(o.status.code(), Some(1), "{o:?}");
    let text = String::from_utf8(o.stdout).expect("UTF-8");
    assert!(text.contains("format       witmotion-csv"), "{text}");
    assert!(text.contains("error        ") && text.contains("no acceleration columns"));
    let err = String::from_utf8(o.stderr).expect("UTF-8");
    assert!(err.contains("no acceleration columns"), "{err}");
}

/// The analysis' text report says what the reader skipped and noticed, per file: the MiniIMU
/// record's preamble line, its sensor clock never set and its `Time(s)` of clock times; the
/// sensor clock as the rate's source.
#[test]
fn the_report_says_what_was_skipped_and_noticed() {
    let mini = path("miniimu-record.txt");
    let o = rigd(&["analyze", mini.to_str().expect("path")]);
    assert!(o.status.success(), "{o:?}");
    let text = String::from_utf8(o.stdout).expect("UTF-8");
    for want in [
        "(detected, miniimu): 397 samples from 397 rows, sensor clock",
        "skipped      1 preamble line\n",
        "note         the sensor clock reads 2000-01-01: it was never set",
        "note         column 2 \"Time(s)\" holds clock times, not seconds",
        "(from the sensor clock; host times ",
    ] {
        assert!(text.contains(want), "{want:?} not in\n{text}");
    }
    let o = rigd(&["analyze", "--json", mini.to_str().expect("path")]);
    assert!(o.status.success(), "{o:?}");
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("json");
    assert_eq!(v["sample_rate_source"], "sensor_clock");
    assert_eq!(v["source"]["skipped"]["preamble_lines"], 1);
    assert_eq!(v["source"]["layout"], "miniimu");
}

#[test]
fn synth_writes_every_layout_and_the_reader_reads_it_back() {
    let dir = temp_dir("layouts");
    for layout in [
        "pc-csv-zh",
        "app-txt",
        "miniimu",
        "serial-classic",
        "sd-card",
    ] {
        let out = dir.path().join(format!("x.{layout}"));
        let o = rigd(&[
            "synth",
            "--out",
            out.to_str().expect("path"),
            "--preset",
            "low",
            "--seconds",
            "3",
            "--layout",
            layout,
            "--holes",
            "1:0.6",
            "--bandwidth-hz",
            "98",
        ]);
        assert!(o.status.success(), "{layout}: {o:?}");
        let bytes = std::fs::read(&out).expect("written");
        let options = ReadOptions {
            format: None,
            rate_hz: (layout == "sd-card").then_some(200.0),
        };
        let c = read_capture_bytes(layout, &bytes, &options).expect("reads back");
        assert_eq!(c.layout.name(), layout);
        if layout != "sd-card" {
            // The hole is one gap of about 0.6 s on any clock.
            let r = analyze_capture(&c, &AnalysisOptions::default()).expect("analysable");
            assert_eq!(r.holes, 1, "{layout}: {:?}", r.gap_list);
            let d = r.gap_list[0].duration_s;
            assert!((d - 0.6).abs() < 0.03, "{layout}: {d}");
        }
    }
    assert_eq!(
        Format::WitmotionCsv,
        Layout::AppTxt.format(),
        "the app export is read by the CSV reader"
    );
}

/// `rigd synth --bandwidth-hz` filters the vibration as the sensor does and records the setting:
/// `rigd analyze` of the low treatment (29.17 Hz, 0.2 mm) behind a 42 Hz setting reads the
/// amplitude low by the second-order Butterworth gain 1/√(1 + (f/f_c)⁴) = 0.9008 and warns,
/// naming the 98 Hz setting that loses under 1 %; behind 256 Hz it reads the truth, no warning.
#[test]
fn synth_s_bandwidth_filter_shows_in_the_analysis_and_is_warned_of() {
    let dir = temp_dir("bandwidth");
    for (bandwidth_hz, warned) in [("42", true), ("256", false)] {
        let out = dir.path().join(format!("bw{bandwidth_hz}.jsonl"));
        let out_s = out.to_str().expect("path");
        let o = rigd(&[
            "synth",
            "--out",
            out_s,
            "--preset",
            "low",
            "--seconds",
            "10",
            "--bandwidth-hz",
            bandwidth_hz,
        ]);
        assert!(o.status.success(), "{o:?}");
        let o = rigd(&["analyze", "--json", out_s]);
        assert!(o.status.success(), "{o:?}");
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("json");
        let f_c: f64 = bandwidth_hz.parse().expect("number");
        let f = v["frequency_hz"].as_f64().expect("frequency");
        let gain = 1.0 / (1.0 + (f / f_c).powi(4)).sqrt();
        let a = v["amplitude_mm"].as_f64().expect("amplitude");
        assert!(
            (a / (0.2 * gain) - 1.0).abs() < 3e-3,
            "{bandwidth_hz} Hz: {a} mm"
        );
        let warnings = v["warnings"].to_string();
        assert_eq!(
            warnings.contains("its filter attenuates"),
            warned,
            "{bandwidth_hz} Hz: {warnings}"
        );
        if warned {
            assert!(warnings.contains("at least 98 Hz"), "{warnings}");
        }
    }
}
