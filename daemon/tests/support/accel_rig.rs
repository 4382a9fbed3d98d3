//! Shared by the accelerometer transport tests (hw_serial, hw_ble): a simulated rig around a
//! real accelerometer driver, and readers of what the acquisition wrote to the capture.
#![allow(dead_code)]

use firmware_protocol::witmotion::{Frame, StreamDecoder};
use rig_daemon::clock::Clock;
use rig_daemon::devices::Accelerometer;
use rig_daemon::rig::sim::{SimBench, SimRigConfig};
use rig_daemon::rig::Rig;
use serde_json::Value;

/// The simulated rig with `accel` as its accelerometer.
pub fn sim_rig_with(accel: Box<dyn Accelerometer>, clock: Clock) -> Rig {
    let bench = SimBench::new(SimRigConfig::default(), clock);
    let (m, _, b, w) = bench.devices();
    Rig {
        kind: "hardware",
        motor: m,
        accelerometer: accel,
        balance: Box::new(b),
        metering: Box::new(w),
        bench: Some(bench),
    }
}

/// Every line after the header, parsed.
pub fn lines(text: &str) -> Vec<Value> {
    text.lines()
        .skip(1)
        .map(|l| serde_json::from_str(l).expect("capture line is JSON"))
        .collect()
}

/// Frames per imu line, and the yaw counter of every frame, in capture order.
pub fn imu_frames(text: &str) -> (Vec<usize>, Vec<i16>) {
    let mut dec = StreamDecoder::new();
    let mut sizes = Vec::new();
    let mut counters = Vec::new();
    for v in lines(text) {
        if v["dev"] == "imu" {
            let hex = v["hex"].as_str().expect("imu line has hex");
            let bytes = rig_daemon::capture::rig::decode_hex(hex).expect("hex decodes");
            let before = counters.len();
            dec.push(&bytes, |f| {
                if let Frame::Stream(s) = f {
                    counters.push(s.angle_raw[2])
                }
            });
            sizes.push(counters.len() - before);
        }
    }
    (sizes, counters)
}

/// The event lines named `event`.
pub fn events(text: &str, event: &str) -> Vec<Value> {
    lines(text)
        .into_iter()
        .filter(|v| v["dev"] == "event" && v["event"] == event)
        .collect()
}

/// Runs of consecutive counters (mod 32768): `(position of the first, first, last)` each.
pub fn runs(counters: &[i16]) -> Vec<(usize, i16, i16)> {
    let mut out: Vec<(usize, i16, i16)> = Vec::new();
    for (k, &c) in counters.iter().enumerate() {
        match out.last_mut() {
            Some(r) if (r.2 + 1) & 0x7FFF == c => r.2 = c,
            _ => out.push((k, c, c)),
        }
    }
    out
}
