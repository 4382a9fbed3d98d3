//! The real serial drivers against the emulators on PTY pairs.

use crate::support::accel_rig::{self, sim_rig_with};
use crate::support::serial::opener;
use rig_daemon::acquisition::{record, RecordPlan};
use rig_daemon::clock::{Clock, ClockMode};
use rig_daemon::devices::balance_serial::{Dialect, SerialBalance};
use rig_daemon::devices::witmotion_serial::Wt9011Serial;
use rig_daemon::devices::{AccelSettings, Accelerometer, Balance, ErrorKind};
use rig_emulators::{balance, pty, wt9011};
use std::sync::{Arc, Mutex};

/// Yaw counters of every frame in the capture's imu lines.
fn counters_in_capture(text: &str) -> Vec<i16> {
    accel_rig::imu_frames(text).1
}

#[test]
fn serial_stream_200_hz_for_30_s_loses_no_frame() {
    // 4× real time, as in the stale test below: a host stall past the 2 rig-s stale limit
    // (0.2 wall s at 10×, seen on the 2-core CI box) would be recorded as a gap
    let mode = ClockMode::Faster(4.0);
    let rt = mode.runtime().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("serial.jsonl");
    let (summary, log) = rt.block_on(async {
        let clock = Clock::start(mode);
        let pair = pty::open().unwrap();
        let path = Arc::new(Mutex::new(pair.path.clone()));
        let log = Arc::new(Mutex::new(wt9011::Wt9011Log::default()));
        let program = wt9011::Wt9011Program {
            time_scale: 4.0,
            ..Default::default()
        };
        tokio::spawn(wt9011::run(pair.master, program, Arc::clone(&log)));
        let accel = Wt9011Serial::with_opener("accelerometer pty".into(), opener(path), clock);
        let mut rig = sim_rig_with(Box::new(accel), clock);
        let (_tx, rx) = tokio::sync::watch::channel(false);
        let plan = RecordPlan {
            seconds: 30.0,
            ..RecordPlan::default()
        };
        let s = record(&mut rig, &plan, &out, clock, rx).await.unwrap();
        drop(pair.slave_keepalive);
        let l = log.lock().unwrap().clone();
        (s, l)
    });
    assert_eq!((summary.rate_hz, summary.bandwidth_hz), (200.0, 256.0));
    assert!(
        log.commands.contains(&(0x03, 0x0B, 0x00)),
        "{:?}",
        log.commands
    );
    assert!(log.commands.contains(&(0x1F, 0x00, 0x00)));
    assert!(log.commands.contains(&(0x69, 0x88, 0xB5)), "unlock first");
    let text = std::fs::read_to_string(&out).unwrap();
    let c = counters_in_capture(&text);
    assert!(c.len() as f64 > 29.0 * 198.6, "{} frames", c.len());
    for w in c.windows(2) {
        assert_eq!(
            w[1],
            (w[0] + 1) & 0x7FFF,
            "frame lost between {} and {}",
            w[0],
            w[1]
        );
    }
    assert_eq!(summary.samples as usize, c.len());
    assert!(summary.gaps.is_empty());
}

#[test]
fn link_dropped_and_restored_reports_the_gap() {
    // 4× real time: a host stall past the stale limit would add a second gap (see above)
    const SCALE: f64 = 4.0;
    let mode = ClockMode::Faster(SCALE);
    let rt = mode.runtime().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("drop.jsonl");
    let summary = rt.block_on(async {
        let clock = Clock::start(mode);
        let first = pty::open().unwrap();
        let path = Arc::new(Mutex::new(first.path.clone()));
        let harness_path = Arc::clone(&path);
        tokio::spawn(async move {
            let log = Arc::new(Mutex::new(wt9011::Wt9011Log::default()));
            // 1000 frames (≈ 5 rig s at 200 Hz), then the link drops.
            let p1 = wt9011::Wt9011Program {
                time_scale: SCALE,
                drop_after_frames: Some(1000),
                ..Default::default()
            };
            wt9011::run(first.master, p1, Arc::clone(&log)).await;
            drop(first.slave_keepalive);
            // Down for 1 rig s, then a new port (as a re-plugged USB adapter would be).
            tokio::time::sleep(std::time::Duration::from_secs_f64(1.0 / SCALE)).await;
            let second = pty::open().unwrap();
            *harness_path.lock().unwrap() = second.path.clone();
            // The same unit re-plugged: its counter and its motion go on.
            let (next, t_s) = {
                let l = log.lock().unwrap();
                (l.next_index, l.t_s)
            };
            let p2 = wt9011::Wt9011Program {
                time_scale: SCALE,
                first_index: next,
                start_s: t_s,
                ..Default::default()
            };
            let _keep = second.slave_keepalive;
            wt9011::run(second.master, p2, log).await;
        });
        let accel = Wt9011Serial::with_opener("accelerometer pty".into(), opener(path), clock);
        let mut rig = sim_rig_with(Box::new(accel), clock);
        let (_tx, rx) = tokio::sync::watch::channel(false);
        let plan = RecordPlan {
            seconds: 12.0,
            ..RecordPlan::default()
        };
        record(&mut rig, &plan, &out, clock, rx).await.unwrap()
    });
    assert_eq!(summary.gaps.len(), 1, "{:?}", summary.gaps);
    let g = &summary.gaps[0];
    assert!(g.to_s - g.from_s >= 0.9 && g.to_s - g.from_s < 5.0, "{g:?}");
    assert!(g.reason.contains("link lost: link closed"), "{g:?}");
    assert!(g.reconnect_attempts >= 1, "{g:?}");
    // The sensor is estimated to have taken about 200 samples a second while the link was down.
    let span_samples = (g.to_s - g.from_s) * 200.0;
    assert!(
        (g.missing_samples_est as f64 - span_samples).abs() < 0.2 * span_samples,
        "{g:?}"
    );
    let text = std::fs::read_to_string(&out).unwrap();
    let gap_events = accel_rig::events(&text, "gap");
    assert_eq!(gap_events.len(), 1);
    assert_eq!(gap_events[0]["next_index"], g.next_index);
    assert_eq!(accel_rig::events(&text, "link lost").len(), 1);
    assert_eq!(accel_rig::events(&text, "reconnected").len(), 1);
    // The gap's position is the number of samples recorded before it.
    let (sizes, _) = accel_rig::imu_frames(&text);
    let times: Vec<f64> = accel_rig::lines(&text)
        .iter()
        .filter(|v| v["dev"] == "imu")
        .filter_map(|v| v["t"].as_f64())
        .collect();
    let before: usize = sizes
        .iter()
        .zip(&times)
        .filter(|(_, t)| **t < g.to_s)
        .map(|(n, _)| n)
        .sum();
    assert_eq!(before as u64, g.next_index, "{g:?}");
    // After the reconnect the sensor was configured again and streams at 200 Hz. This emulator
    // keeps its count across the re-plug (the first port sent frames 0..=999, the new one goes
    // on from 1000 at its factory 10 Hz until configured): missing are the last few frames
    // written into the first port as it hung up and the 10 Hz ones before the configuration;
    // from the gap's position on, every frame is there.
    let c = counters_in_capture(&text);
    assert!(c.len() as f64 > 9.0 * 198.6, "{}", c.len());
    let r = accel_rig::runs(&c);
    assert_eq!(r.len(), 2, "{r:?}");
    assert_eq!(r[1].0 as u64, g.next_index, "{r:?} {g:?}");
    assert!(r[1].1 >= 1000 && r[1].1 < 1100, "{r:?}");
    assert!(999 - r[0].2 < 20, "{r:?}");
    assert_eq!(summary.samples as usize, c.len());
}

#[test]
fn no_data_for_2_s_is_stale_and_mismatch_is_reported() {
    // 4× real time: the 2 rig-s stale limit is 0.5 wall s, which a loaded CI box does not
    // reach by a scheduling delay alone (at 10× it was 0.2 s, and it did: 204 samples seen
    // before a premature stale, with the other tests of this file running beside it).
    let mode = ClockMode::Faster(4.0);
    let rt = mode.runtime().unwrap();
    rt.block_on(async {
        let clock = Clock::start(mode);
        let pair = pty::open().unwrap();
        let log = Arc::new(Mutex::new(wt9011::Wt9011Log::default()));
        // A unit that ignores the bandwidth command and stalls for 5 rig s after 300 frames.
        let program = wt9011::Wt9011Program {
            time_scale: 4.0,
            ignore_bandwidth: true,
            stall: Some((300, 1.25)),
            ..Default::default()
        };
        tokio::spawn(wt9011::run(pair.master, program, log));
        let mut accel = Wt9011Serial::new(&pair.path, 115_200, clock);
        accel.connect().await.unwrap();
        let got = accel.configure(AccelSettings::RIG_DEFAULT).await.unwrap();
        assert_eq!(got.rate_hz, 200.0);
        assert_eq!(
            got.bandwidth_hz, 20.0,
            "the read-back shows the unit kept 20 Hz"
        );
        let info = accel.info().await.unwrap();
        assert_eq!(info.temperature_c, Some(23.5));
        assert_eq!(info.battery_v, Some(3.95));
        let mut samples = 0;
        let err = loop {
            match accel.next_chunk().await {
                Ok(c) => samples += c.samples.len(),
                Err(e) => break e,
            }
        };
        assert_eq!(err.kind(), ErrorKind::Stale, "{err}");
        // The unit stalls after 300 frames; the few that came at 10 Hz while configuring are
        // dropped, all the others arrive.
        assert!((270..=300).contains(&samples), "{samples}");
        // The stall lasts 5 rig s: stale once more at most, then the stream resumes.
        let mut resumed = None;
        for _ in 0..3 {
            match accel.next_chunk().await {
                Ok(c) => {
                    resumed = Some(c);
                    break;
                }
                Err(e) => assert_eq!(e.kind(), ErrorKind::Stale),
            }
        }
        let c = resumed.expect("stream resumes after the stall");
        assert!(!c.samples.is_empty());
        drop(pair.slave_keepalive);
    });
}

#[test]
fn wrong_port_names_the_device() {
    let rt = ClockMode::Real.runtime().unwrap();
    rt.block_on(async {
        let mut a = Wt9011Serial::new("/dev/does-not-exist-rigd", 115_200, Clock::real());
        let e = a.connect().await.unwrap_err();
        assert_eq!(e.kind(), ErrorKind::NotPresent);
        assert!(e.to_string().contains("/dev/does-not-exist-rigd"), "{e}");
    });
}

fn balance_case(protocol: Dialect) {
    let mode = ClockMode::Faster(20.0);
    let rt = mode.runtime().unwrap();
    rt.block_on(async {
        let clock = Clock::start(mode);
        let pair = pty::open().unwrap();
        let state = Arc::new(Mutex::new(balance::BalanceState {
            gross_g: 212.5,
            ..Default::default()
        }));
        tokio::spawn(balance::run(pair.master, protocol, Arc::clone(&state)));
        let mut b = SerialBalance::open(protocol, &pair.path, 9600, clock).unwrap();
        b.tare().await.unwrap();
        state.lock().unwrap().gross_g = 779.31;
        let r = b.read_stable().await.unwrap();
        assert!((r.mass_g - 566.81).abs() < 1e-9 && r.stable, "{r:?}");
        state.lock().unwrap().stable = false;
        let r = b.read().await.unwrap();
        assert!(!r.stable);
        let e = b.read_stable().await.unwrap_err();
        assert_eq!(e.kind(), ErrorKind::Unstable, "{e}");
        {
            let mut s = state.lock().unwrap();
            s.stable = true;
            s.overload = true;
        }
        let e = b.read().await.unwrap_err();
        assert_eq!(e.kind(), ErrorKind::Overload, "{e}");
        assert!(e.to_string().contains("overload"));
        {
            let mut s = state.lock().unwrap();
            s.overload = false;
            s.refuse = true;
        }
        let e = b.tare().await.unwrap_err();
        assert_eq!(e.kind(), ErrorKind::Refused, "{e}");
        {
            let mut s = state.lock().unwrap();
            s.refuse = false;
            s.garbage = true;
        }
        let e = b.read().await.unwrap_err();
        assert_eq!(e.kind(), ErrorKind::Protocol, "{e}");
        drop(pair.slave_keepalive);
    });
}

#[test]
fn mt_sics_balance_over_pty() {
    balance_case(Dialect::MtSics);
}

#[test]
fn and_balance_over_pty() {
    balance_case(Dialect::And);
}

#[test]
fn silent_balance_times_out() {
    let mode = ClockMode::Faster(20.0);
    let rt = mode.runtime().unwrap();
    rt.block_on(async {
        let clock = Clock::start(mode);
        let pair = pty::open().unwrap();
        let mut b = SerialBalance::open(Dialect::MtSics, &pair.path, 9600, clock).unwrap();
        let e = b.read().await.unwrap_err();
        assert_eq!(e.kind(), ErrorKind::Timeout, "{e}");
        assert!(e.to_string().contains(&pair.path));
        drop(pair);
    });
}

#[test]
fn stale_stream_is_recorded_as_an_event() {
    let mode = ClockMode::Faster(10.0);
    let rt = mode.runtime().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("stale.jsonl");
    let summary = rt.block_on(async {
        let clock = Clock::start(mode);
        let pair = pty::open().unwrap();
        let log = Arc::new(Mutex::new(wt9011::Wt9011Log::default()));
        // 5 rig s of silence after 600 frames (≈ 3 s at 200 Hz).
        let program = wt9011::Wt9011Program {
            time_scale: 10.0,
            stall: Some((600, 0.5)),
            ..Default::default()
        };
        tokio::spawn(wt9011::run(pair.master, program, log));
        let accel = Wt9011Serial::new(&pair.path, 115_200, clock);
        let mut rig = sim_rig_with(Box::new(accel), clock);
        let (_tx, rx) = tokio::sync::watch::channel(false);
        let plan = RecordPlan {
            seconds: 12.0,
            ..RecordPlan::default()
        };
        let s = record(&mut rig, &plan, &out, clock, rx).await.unwrap();
        drop(pair.slave_keepalive);
        s
    });
    assert!(
        summary.warnings.iter().any(|w| w.contains("stale")),
        "{:?}",
        summary.warnings
    );
    let text = std::fs::read_to_string(&out).unwrap();
    assert!(text.contains("\"event\":\"stale\""));
    // Data resumed after the stall and was recorded.
    let last_imu_t = text
        .lines()
        .filter(|l| l.contains("\"dev\":\"imu\"") && !l.contains("capture"))
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok()?["t"].as_f64())
        .fold(0.0, f64::max);
    assert!(last_imu_t > 10.0, "{last_imu_t}");
}
