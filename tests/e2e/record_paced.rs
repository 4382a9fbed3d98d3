//! `rigd record --rig sim --speed N` runs on the paced virtual clock: a full capture at any N
//! (the accelerometer's 10–30 ms chunks never fall behind the clock), the closed loop reaches
//! speed, and the capture is the one `--speed max` records, byte for byte.

use crate::support::rigd::{rigd, temp_dir};
use serde_json::Value;

/// Record 10 s at 3500 r/min at `speed`; the summary and the wall seconds it took.
fn record(out: &std::path::Path, speed: &str) -> (Value, f64) {
    let wall = std::time::Instant::now();
    let o = rigd(&[
        "record",
        "--seconds",
        "10",
        "--rpm",
        "3500",
        "--out",
        out.to_str().unwrap(),
        "--rig",
        "sim",
        "--speed",
        speed,
        "--json",
    ]);
    let wall_s = wall.elapsed().as_secs_f64();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    (serde_json::from_slice(&o.stdout).unwrap(), wall_s)
}

#[test]
fn speed_500_records_the_full_capture_of_speed_max() {
    let tmp = temp_dir("rec-paced");
    let dir = tmp.path();
    let paced = dir.join("paced.jsonl");
    let max = dir.join("max.jsonl");
    let (summary, _) = record(&paced, "500");
    // 200 Hz nominal (the sim's sensor runs at 198.6 Hz) for 10 s, in chunks of 10–30 ms.
    let samples = summary["samples"].as_u64().unwrap();
    let chunks = summary["chunks"].as_u64().unwrap();
    assert!((1950..=2010).contains(&samples), "{summary}");
    assert!((330..=1000).contains(&chunks), "{summary}");
    let rpm = summary["achieved_rpm"].as_f64().unwrap();
    assert!((rpm - 3500.0).abs() <= 35.0, "{summary}");
    // The virtual clock decides everything: the pacing changes nothing in the data.
    record(&max, "max");
    assert_eq!(
        std::fs::read(&paced).unwrap(),
        std::fs::read(&max).unwrap(),
        "speed 500 and max captures differ"
    );
}

#[test]
fn a_paced_recording_is_never_faster_than_asked() {
    let tmp = temp_dir("rec-paced-wall");
    let dir = tmp.path();
    let out = dir.join("run.jsonl");
    // 10 s of capture (plus the ramp before it) at 40×: at least 0.25 s of wall time.
    let (summary, wall_s) = record(&out, "40");
    assert!(wall_s >= 0.25, "took {wall_s} s");
    assert!(summary["samples"].as_u64().unwrap() >= 1950, "{summary}");
}
