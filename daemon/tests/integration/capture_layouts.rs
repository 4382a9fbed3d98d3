//! Real sensor files as labs have them: fixtures of every layout WitMotion's tools write (the
//! Chinese PC software CSV, the phone app TXT, the legacy MiniIMU record, rows written faster
//! than samples, a classic serial stream with `55 50` time frames, an SD-card logger file),
//! made from synthetic captures of known truth by `rig_daemon::capture::layouts` and committed
//! under `tests/fixtures/witmotion/`. Proved here: the committed bytes are what the writer
//! makes of that truth; each is detected by content and read with the right sample count, clock
//! and rate and no spurious gap; the vibration figures of every text layout (and the serial
//! stream) agree with the rig-capture/1 of the same data to 0.1 % (rows written faster than
//! samples, whose arrival the rows' pace blurs: 0.5 %); a sensor clock never set still counts
//! intervals; a few unreadable rows are skipped and named by line. (`rigd analyze --describe` and
//! `rigd synth --layout` on these layouts: the e2e module `analyze_layouts`.)
//!
//! `RIGD_WRITE_FIXTURES=1 cargo test -p rig-daemon --test integration capture_layouts::`
//! rewrites the fixtures (after a deliberate change of the writer or the generator).

use crate::support::rigd::workspace_file;
use rig_analysis::synth::{generate, SynthCapture, SynthPreset, SynthSpec};
use rig_analysis::{AnalysisOptions, RateSource, VibrationReport};
use rig_daemon::capture::layouts::{self, LayoutOptions};
use rig_daemon::capture::{analyze_capture, read_capture_bytes, Capture, Layout, ReadOptions};
use std::path::PathBuf;

/// The synthetic truth of the fixtures: the low treatment (29.17 Hz, 0.2 mm) from a sensor set
/// to 100 Hz that samples at 99.3 Hz, 4 s.
fn spec() -> SynthSpec {
    SynthSpec {
        duration_s: 4.0,
        nominal_rate_hz: 100.0,
        true_rate_hz: 99.3,
        seed: 16,
        ..SynthPreset::Low.spec()
    }
}

/// Rows faster than samples: the same sensor, 2.5 s, rows written 300 times a second.
fn repeats_spec() -> SynthSpec {
    SynthSpec {
        duration_s: 2.5,
        seed: 17,
        ..spec()
    }
}

struct Fixture {
    file: &'static str,
    layout: Layout,
    repeats: bool,
    sensor_clock_set: bool,
}

const FIXTURES: [Fixture; 7] = [
    Fixture {
        file: "reference.jsonl",
        layout: Layout::RigCapture,
        repeats: false,
        sensor_clock_set: true,
    },
    Fixture {
        file: "pc-software-zh.csv",
        layout: Layout::PcCsvChinese,
        repeats: false,
        sensor_clock_set: true,
    },
    Fixture {
        file: "app-export.txt",
        layout: Layout::AppTxt,
        repeats: false,
        sensor_clock_set: true,
    },
    Fixture {
        file: "miniimu-record.txt",
        layout: Layout::MiniImu,
        repeats: false,
        sensor_clock_set: false,
    },
    Fixture {
        file: "app-export-repeated-rows.txt",
        layout: Layout::AppTxt,
        repeats: true,
        sensor_clock_set: true,
    },
    Fixture {
        file: "serial-classic.bin",
        layout: Layout::SerialClassic,
        repeats: false,
        sensor_clock_set: false,
    },
    Fixture {
        file: "SDCARD01.TXT",
        layout: Layout::SdCard,
        repeats: false,
        sensor_clock_set: true,
    },
];

fn synth_of(f: &Fixture) -> SynthCapture {
    generate(&if f.repeats { repeats_spec() } else { spec() })
}

fn bytes_of(f: &Fixture, cap: &SynthCapture) -> Vec<u8> {
    let options = LayoutOptions {
        rows_per_s: f.repeats.then_some(300.0),
        sensor_start: if f.sensor_clock_set {
            LayoutOptions::default().sensor_start
        } else {
            None
        },
        ..LayoutOptions::default()
    };
    layouts::write(f.layout, cap, &options, None).expect("writable layout")
}

fn path(file: &str) -> PathBuf {
    workspace_file("tests/fixtures/witmotion").join(file)
}

fn read(f: &Fixture, rate_hz: Option<f64>) -> Capture {
    let bytes = std::fs::read(path(f.file)).expect("fixture");
    let options = ReadOptions {
        format: None,
        rate_hz,
    };
    match read_capture_bytes(f.file, &bytes, &options) {
        Ok(c) => c,
        Err(e) => panic!("{}: {e}", f.file),
    }
}

fn analyse(c: &Capture) -> VibrationReport {
    analyze_capture(c, &AnalysisOptions::default()).expect("analysable")
}

#[test]
fn the_fixtures_are_the_writer_s_bytes_of_known_truth() {
    let write = std::env::var_os("RIGD_WRITE_FIXTURES").is_some();
    for f in &FIXTURES {
        let want = bytes_of(f, &synth_of(f));
        if write {
            std::fs::create_dir_all(path("")).expect("dir");
            std::fs::write(path(f.file), &want).expect("write");
        }
        let got = std::fs::read(path(f.file)).expect("fixture");
        assert!(
            got == want,
            "{}: the committed fixture is not what the writer makes (rewrite with \
             RIGD_WRITE_FIXTURES=1 after a deliberate change)",
            f.file
        );
    }
}

#[test]
fn the_fixtures_are_byte_exact_to_the_tools() {
    let text = |f: &str| std::fs::read(path(f)).expect("fixture");
    let zh = text("pc-software-zh.csv");
    assert!(zh.starts_with("\u{feff}时间,设备名称,片上时间(),加速度X(g)".as_bytes()));
    let zh = String::from_utf8(zh).expect("UTF-8");
    let header_fields = zh.split("\r\n").next().map(|h| h.split(',').count());
    let row = zh.split("\r\n").nth(1).expect("a row");
    assert!(
        row.starts_with(" 21:59:00.") && row.contains(", WT901BLE68("),
        "{row}"
    );
    // One more field than the header names (the comma after the last value), empty columns.
    assert_eq!(Some(row.split(',').count() - 1), header_fields);
    assert!(row.ends_with(",,,,,,,,,,"), "{row}");

    let app = String::from_utf8(text("app-export.txt")).expect("UTF-8");
    assert!(app.starts_with("time\tDeviceName\tChipTime()\tAccX(g)"));
    assert_eq!(app.matches("\r\n").count(), app.matches('\n').count());
    // Unpadded seconds and milliseconds: a row in the first 100 ms of 21:59:00 and one of the
    // first 100 ms of 21:59:01 are written 21:59:0.NN and 21:59:1.NN.
    let times: Vec<&str> = app
        .lines()
        .skip(1)
        .filter_map(|l| l.split('\t').next())
        .collect();
    assert!(times.iter().any(|t| {
        t.strip_prefix("2025-6-29 21:59:0.")
            .is_some_and(|ms| ms.len() == 2)
    }));
    assert!(times.iter().any(|t| t.starts_with("2025-6-29 21:59:1.")));
    assert!(app.contains("\tWT901BLE68(109FC1F26429)\tnull\t"));

    let mini = String::from_utf8(text("miniimu-record.txt")).expect("UTF-8");
    let mut lines = mini.split("\r\n");
    assert!(lines.next().is_some_and(|l| l.starts_with("StartTime:")));
    let header: Vec<&str> = lines.next().expect("header").split('\t').collect();
    assert_eq!(header.len(), 35);
    assert_eq!(header[..4], ["address", "Time(s)", "ChipTime", "ax(g)"]);

    let serial = text("serial-classic.bin");
    assert!(serial.starts_with(b"ADDR:,HighMode:\r\n\x55\x50"));
    let sd = text("SDCARD01.TXT");
    assert!(sd.starts_with(b"\x55\x51") && sd.len() % 33 == 0);
}

#[test]
fn each_layout_is_read_with_the_right_samples_clock_and_rate_and_no_spurious_gap() {
    for f in &FIXTURES {
        let truth = synth_of(f).truth;
        // The SD-card file has no times: it needs the rate, and says so.
        let rate_hz = (f.layout == Layout::SdCard).then_some(100.0);
        if rate_hz.is_some() {
            let bytes = std::fs::read(path(f.file)).expect("fixture");
            let e =
                read_capture_bytes(f.file, &bytes, &ReadOptions::default()).expect_err("no times");
            let msg = e.to_string();
            assert!(
                msg.contains("--rate") && msg.contains("SD-card"),
                "{}: {msg}",
                f.file
            );
        }
        let c = read(f, rate_hz);
        assert!(c.detected, "{}", f.file);
        assert_eq!(c.layout, f.layout, "{}", f.file);
        assert_eq!(c.format, f.layout.format(), "{}", f.file);
        assert_eq!(c.record.len(), truth.samples, "{}: samples", f.file);
        let r = analyse(&c);
        let want_source = match f.layout {
            Layout::PcCsvChinese | Layout::MiniImu | Layout::SerialClassic => {
                RateSource::SensorClock
            }
            Layout::SdCard => RateSource::Nominal,
            _ => RateSource::ArrivalTimes,
        };
        assert_eq!(r.sample_rate_source, want_source, "{}", f.file);
        if want_source != RateSource::Nominal {
            // Rows written at the software's pace tell a reading's arrival only to a row
            // (3.3 ms) over this short fixture: 0.5 % there (counting rows reads 3× the rate);
            // 0.1 % elsewhere.
            let tol = if f.repeats { 5e-3 } else { 1e-3 };
            let off = r.sample_rate_hz / truth.sample_rate_hz - 1.0;
            assert!(off.abs() < tol, "{}: rate {} Hz", f.file, r.sample_rate_hz);
        }
        assert_eq!(
            (r.gaps, r.lost_samples),
            (0, 0),
            "{}: {:?}",
            f.file,
            r.gap_list
        );
        assert!(
            !r.warnings.iter().any(|w| w.contains("backwards")),
            "{}: {:?}",
            f.file,
            r.warnings
        );
        if f.repeats {
            let rows = c.units_read;
            assert_eq!(c.skipped.repeated_rows, rows - truth.samples, "{}", f.file);
            assert!(rows > 5 * truth.samples / 2, "{}: {rows} rows", f.file);
            assert!(
                c.warnings.iter().any(|w| w.message.contains("rows repeat")),
                "{:?}",
                c.warnings
            );
        } else {
            assert_eq!(c.skipped.repeated_rows, 0, "{}", f.file);
        }
    }
}

#[test]
fn vibration_figures_agree_with_the_rig_capture_of_the_same_data() {
    let reference = analyse(&read(&FIXTURES[0], None));
    let repeats_reference = {
        let f = &FIXTURES[4];
        let cap = synth_of(f);
        let bytes = layouts::write(Layout::RigCapture, &cap, &LayoutOptions::default(), None)
            .expect("rig-capture");
        let c =
            read_capture_bytes("repeats.jsonl", &bytes, &ReadOptions::default()).expect("reads");
        analyse(&c)
    };
    for f in FIXTURES
        .iter()
        .skip(1)
        .filter(|f| f.layout != Layout::SdCard)
    {
        let r = analyse(&read(f, None));
        let want = if f.repeats {
            &repeats_reference
        } else {
            &reference
        };
        // The repeated rows' rate is good to 0.5 % (see above); every layout's own rows to 0.1 %.
        let tol = if f.repeats { 5e-3 } else { 1e-3 };
        for (what, got, exp) in [
            ("frequency", r.frequency_hz, want.frequency_hz),
            ("speed", r.speed_rpm, want.speed_rpm),
            ("amplitude", r.amplitude_mm, want.amplitude_mm),
            (
                "peak-to-peak",
                r.displacement_pp_mm,
                want.displacement_pp_mm,
            ),
        ] {
            assert!(
                (got / exp - 1.0).abs() < tol,
                "{}: {what} {got} vs rig-capture/1 {exp}",
                f.file
            );
        }
        // And the truth, to the analysis' accuracy.
        let truth = synth_of(f).truth;
        assert!(
            (r.amplitude_mm / truth.amplitude_mm - 1.0).abs() < 0.01,
            "{}",
            f.file
        );
        assert!(r.amplitude_mm_u > 0.0 && r.frequency_hz_u > 0.0);
    }
}

#[test]
fn a_sensor_clock_never_set_is_noted_and_still_counts_intervals() {
    let c = read(&FIXTURES[3], None);
    assert!(c.record.has_sensor_clock());
    assert!(
        c.notes
            .iter()
            .any(|n| n.contains("2000-01-01") && n.contains("never set")),
        "{:?}",
        c.notes
    );
    assert!(
        c.notes
            .iter()
            .any(|n| n.contains("\"Time(s)\" holds clock times")),
        "{:?}",
        c.notes
    );
    let serial = read(&FIXTURES[5], None);
    assert_eq!(serial.skipped.preamble_lines, 1);
    assert!(
        serial.notes.iter().any(|n| n.contains("never set")),
        "{:?}",
        serial.notes
    );
    // The Chinese export's clock was set: no such note; its empty columns are listed.
    let zh = read(&FIXTURES[1], None);
    assert!(zh.notes.is_empty(), "{:?}", zh.notes);
    assert_eq!(
        zh.skipped.empty_columns,
        [
            "气压(Pa)",
            "高度(m)",
            "经度()",
            "纬度()",
            "四元数0()",
            "四元数1()",
            "四元数2()",
            "四元数3()",
            "版本号()"
        ]
    );
    let app = read(&FIXTURES[2], None);
    assert!(app.skipped.empty_columns.iter().any(|c| c == "ChipTime()"));
    assert!(!app.record.has_sensor_clock());
}

#[test]
fn a_few_unreadable_rows_are_skipped_and_named() {
    let bytes = std::fs::read(path("pc-software-zh.csv")).expect("fixture");
    let text = String::from_utf8(bytes).expect("UTF-8");
    let mut lines: Vec<String> = text.split("\r\n").map(str::to_owned).collect();
    // Line 101 (a row): its acceleration x garbled.
    let fields: Vec<String> = lines[100].split(',').map(str::to_owned).collect();
    let mut fields = fields;
    fields[3] = " 0.0x12".into();
    lines[100] = fields.join(",");
    let bytes = lines.join("\r\n").into_bytes();
    let c = read_capture_bytes("zh.csv", &bytes, &ReadOptions::default()).expect("reads");
    assert_eq!(c.skipped.unreadable_rows, 1);
    assert_eq!(c.skipped.unreadable_lines, [101]);
    assert!(c.skipped.summary().contains("1 unreadable row (line 101)"));
    assert!(
        c.warnings
            .iter()
            .any(|w| w.message.contains("zh.csv:101:4: field 4")),
        "{:?}",
        c.warnings
    );
    // The sample is lost, and the sensor clock says so: one gap of one sample.
    let r = analyse(&c);
    assert_eq!((r.gaps, r.lost_samples), (1, 1), "{:?}", r.gap_list);
}

/// The case of rows far faster than samples: 222 rows/s carrying 28 readings/s (a
/// sensor set to 30 Hz that samples at 28 Hz, shaken at 5 Hz, 0.5 mm). Counting rows would read
/// the rate 222/28 ≈ 8× too high; collapsed, the readings are the samples, their rate is the
/// sensor's, and the motion is the truth's. With and without a chip time to tell the repeats.
#[test]
fn rows_eight_times_faster_than_samples_collapse_to_the_sensor_s_readings() {
    let truth_rate_hz = 28.0;
    let cap = generate(&SynthSpec {
        frequency_hz: 5.0,
        amplitude_mm: 0.5,
        minor_amplitude_mm: 0.0,
        duration_s: 20.0,
        nominal_rate_hz: 30.0,
        true_rate_hz: truth_rate_hz,
        seed: 28,
        ..SynthPreset::Low.spec()
    });
    let options = LayoutOptions {
        rows_per_s: Some(222.0),
        ..LayoutOptions::default()
    };
    for layout in [Layout::AppTxt, Layout::PcCsvChinese] {
        let bytes = layouts::write(layout, &cap, &options, None).expect("writable");
        let label = layout.name();
        let c = read_capture_bytes(label, &bytes, &ReadOptions::default()).expect("reads");
        let rows = c.units_read;
        // 20 s of rows at 222/s, the readings 28/s.
        assert!(
            (rows as f64 / (222.0 * 20.0) - 1.0).abs() < 0.01,
            "{label}: {rows} rows"
        );
        assert_eq!(c.record.len(), cap.truth.samples, "{label}: readings");
        assert_eq!(c.skipped.repeated_rows, rows - cap.truth.samples, "{label}");
        assert!(
            c.warnings.iter().any(|w| w.message.contains("rows repeat")),
            "{label}: {:?}",
            c.warnings
        );
        let r = analyse(&c);
        let off = r.sample_rate_hz / truth_rate_hz - 1.0;
        assert!(off.abs() < 2e-3, "{label}: rate {} Hz", r.sample_rate_hz);
        assert_eq!(
            (r.gaps, r.lost_samples),
            (0, 0),
            "{label}: {:?}",
            r.gap_list
        );
        assert!(
            (r.frequency_hz / 5.0 - 1.0).abs() < 2e-3,
            "{label}: {} Hz",
            r.frequency_hz
        );
        assert!(
            (r.amplitude_mm / 0.5 - 1.0).abs() < 0.01,
            "{label}: {} mm",
            r.amplitude_mm
        );
    }
}
