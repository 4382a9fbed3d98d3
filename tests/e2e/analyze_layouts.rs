//! `rigd analyze --describe` and `rigd synth --layout` on real sensor files' layouts: describe
//! says what the reader found in a committed WitMotion fixture (`tests/fixtures/witmotion/`:
//! layout, encoding, columns and their meaning, clock, what was skipped) without analysing, also
//! for a file that fails (its columns, then the error, exit 1); synth writes every layout with
//! link-loss holes and a filtered vibration, and the reader reads each back with the one hole
//! on any clock.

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
