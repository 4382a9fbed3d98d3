//! Captures with link-loss holes: a span with no chunks, after which the sensor's sample index
//! runs on but the samples taken in the hole are lost. Synthesised, written as rig-capture/1
//! (with and without the acquisition core's `link lost` / `reconnected` / `gap` event lines), read
//! back and analysed: the rate is the true one, each hole is exactly one gap with its length, and
//! frequency and amplitude come from the segments.

use rig_analysis::synth::{generate, SynthCapture, SynthHole, SynthSpec, Transport};
use rig_analysis::{analyze, AnalysisOptions, VibrationReport};
use rig_daemon::capture::{
    analyze_capture, read_capture_bytes, CaptureHeader, CaptureWriter, ReadOptions,
};
use serde_json::{json, Map, Value};

/// The capture as rig-capture/1 bytes; with `events`, the acquisition core's event lines around
/// each hole.
fn rig_capture(cap: &SynthCapture, events: bool) -> Vec<u8> {
    let mut header = CaptureHeader::new("imu");
    header.rate_hz = Some(cap.spec.nominal_rate_hz);
    let mut out = Vec::new();
    let mut w = CaptureWriter::new(&mut out, &header).expect("header");
    let mut samples = 0u64;
    let mut last_t = 0.0;
    let mut hole_i = 0;
    let rate = cap.spec.true_rate_hz;
    for c in &cap.chunks {
        if events {
            // A chunk after a silence of over a second closes a hole.
            if c.t_host_s - last_t > 1.0 && samples > 0 {
                let obj = |v: Value| -> Map<String, Value> {
                    match v {
                        Value::Object(m) => m,
                        _ => Map::new(),
                    }
                };
                let missing = ((c.t_host_s - last_t) * rate).round() as u64;
                w.write_device_line(
                    last_t + 0.5,
                    "event",
                    obj(json!({"event": "link lost", "detail": "link closed"})),
                )
                .expect("line");
                w.write_device_line(
                    c.t_host_s - 0.01,
                    "event",
                    obj(json!({"event": "reconnected", "attempts": 2})),
                )
                .expect("line");
                w.write_device_line(
                    c.t_host_s,
                    "event",
                    obj(json!({"event": "gap", "from_s": last_t, "to_s": c.t_host_s,
                        "detail": "link lost: link closed", "next_index": samples,
                        "missing_samples_est": missing, "reconnect_attempts": 2})),
                )
                .expect("line");
                hole_i += 1;
            }
        }
        w.write_chunk(c.t_host_s, &c.bytes).expect("chunk");
        samples += (c.bytes.len() / 20) as u64;
        last_t = c.t_host_s;
    }
    let _ = hole_i;
    w.flush().expect("flush");
    drop(w);
    out
}

fn analyse(cap: &SynthCapture, events: bool) -> VibrationReport {
    let bytes = rig_capture(cap, events);
    let read = read_capture_bytes("hole.jsonl", &bytes, &ReadOptions::default()).expect("read");
    let r = analyze_capture(&read, &AnalysisOptions::default());
    match r {
        Ok(r) => r,
        Err(e) => panic!("analysis failed: {e}"),
    }
}

fn rel(a: f64, b: f64) -> f64 {
    (a / b - 1.0).abs()
}

fn check(name: &str, cap: &SynthCapture, r: &VibrationReport, holes: &[SynthHole]) {
    let t = &cap.truth;
    assert!(
        rel(r.sample_rate_hz, t.sample_rate_hz) < 0.002,
        "{name}: rate {} vs {}",
        r.sample_rate_hz,
        t.sample_rate_hz
    );
    assert!(
        rel(r.frequency_hz, t.frequency_hz) < 0.002,
        "{name}: frequency {} vs {}",
        r.frequency_hz,
        t.frequency_hz
    );
    assert!(
        rel(r.amplitude_mm, t.amplitude_mm) < 0.02,
        "{name}: amplitude {} vs {}",
        r.amplitude_mm,
        t.amplitude_mm
    );
    assert_eq!(r.gaps, holes.len(), "{name}: gaps {:?}", r.gap_list);
    assert_eq!(r.holes, holes.len(), "{name}: holes {:?}", r.gap_list);
    for (g, h) in r.gap_list.iter().zip(holes) {
        let want = h.duration_s * t.sample_rate_hz;
        // Whole BLE notifications at the edges go with the hole: a few samples either way.
        assert!(
            (g.lost_samples as f64 - want).abs() <= 6.0,
            "{name}: gap {g:?} vs hole {h:?} ({want:.0} samples)"
        );
        assert!(
            (g.duration_s - h.duration_s).abs() <= 0.03,
            "{name}: gap {g:?} vs hole {h:?}"
        );
    }
    assert_eq!(r.lost_samples, t.lost_samples, "{name}: lost samples");
    assert!(
        r.warnings.iter().any(|w| w.contains("hole")),
        "{name}: no hole warning in {:?}",
        r.warnings
    );
}

/// The BLE drop test: a 3 s hole in a 30 s capture of the 29.17 Hz motion.
#[test]
fn ble_capture_with_one_3_s_hole() {
    let holes = vec![SynthHole {
        start_s: 12.0,
        duration_s: 3.0,
    }];
    let spec = SynthSpec {
        holes: holes.clone(),
        ..SynthSpec::default()
    };
    let cap = generate(&spec);
    for events in [false, true] {
        let r = analyse(&cap, events);
        check(&format!("ble events={events}"), &cap, &r, &holes);
    }
}

/// The serial drop test: one hole at 198.6 Hz true rate.
#[test]
fn serial_capture_with_one_hole() {
    let holes = vec![SynthHole {
        start_s: 9.3,
        duration_s: 2.2,
    }];
    let spec = SynthSpec {
        holes: holes.clone(),
        link: Transport::Serial,
        seed: 7,
        ..SynthSpec::default()
    };
    let cap = generate(&spec);
    for events in [false, true] {
        let r = analyse(&cap, events);
        check(&format!("serial events={events}"), &cap, &r, &holes);
    }
}

/// Several holes of different lengths, plus lost notifications between them.
#[test]
fn several_holes_and_lost_notifications() {
    let holes = vec![
        SynthHole {
            start_s: 5.0,
            duration_s: 0.8,
        },
        SynthHole {
            start_s: 14.0,
            duration_s: 4.0,
        },
        SynthHole {
            start_s: 24.0,
            duration_s: 1.5,
        },
    ];
    let spec = SynthSpec {
        holes: holes.clone(),
        duration_s: 40.0,
        seed: 11,
        ..SynthSpec::default()
    };
    let cap = generate(&spec);
    let r = analyse(&cap, false);
    check("three holes", &cap, &r, &holes);
}

/// Without holes, nothing changes: no gap, no hole warning.
#[test]
fn no_hole_no_gap() {
    let cap = generate(&SynthSpec::default());
    let r = analyze(&cap.record(), &AnalysisOptions::default()).expect("analysis");
    assert_eq!(r.gaps, 0);
    assert_eq!(r.holes, 0);
    assert!(r.gap_list.is_empty());
    assert!(!r.warnings.iter().any(|w| w.contains("hole")));
    assert!(rel(r.sample_rate_hz, cap.truth.sample_rate_hz) < 2e-4);
}
