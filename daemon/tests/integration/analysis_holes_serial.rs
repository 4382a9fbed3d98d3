//! A serial link drop recorded through the acquisition core (emulated WT9011 on PTY pairs, clock
//! 4× faster), then the written rig-capture/1 analysed: the true rate within 0.5 %, the tone
//! within 0.2 %, and exactly one gap, a hole, for the one drop.

use crate::support::accel_rig::sim_rig_with;
use crate::support::serial::opener;
use rig_analysis::AnalysisOptions;
use rig_daemon::acquisition::{record, RecordPlan};
use rig_daemon::capture::{analyze_capture, read_capture, ReadOptions};
use rig_daemon::clock::{Clock, ClockMode};
use rig_daemon::devices::witmotion_serial::Wt9011Serial;
use rig_emulators::{pty, wt9011};
use std::sync::{Arc, Mutex};

#[test]
fn serial_drop_through_the_acquisition_core_analyses_as_one_hole() {
    // 4× real time: a block of the arrival envelope (0.5 rig s) is 125 wall ms, so a host stall
    // on a loaded CI box does not lift a whole block and read as a lost-samples step (at 10×
    // it was 50 ms, and it did: eleven false 0.1–0.3 s gaps on the 2-core CI machine).
    let mode = ClockMode::Faster(4.0);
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
            let p1 = wt9011::Wt9011Program {
                time_scale: 4.0,
                drop_after_frames: Some(1600),
                ..Default::default()
            };
            wt9011::run(first.master, p1, Arc::clone(&log)).await;
            drop(first.slave_keepalive);
            tokio::time::sleep(std::time::Duration::from_millis(150)).await;
            let second = pty::open().unwrap();
            *harness_path.lock().unwrap() = second.path.clone();
            // The same unit re-plugged: its counter and its motion go on.
            let (next, t_s) = {
                let l = log.lock().unwrap();
                (l.next_index, l.t_s)
            };
            let p2 = wt9011::Wt9011Program {
                time_scale: 4.0,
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
            seconds: 20.0,
            ..RecordPlan::default()
        };
        record(&mut rig, &plan, &out, clock, rx).await.unwrap()
    });
    assert_eq!(summary.gaps.len(), 1, "{:?}", summary.gaps);
    let cap = read_capture(&out, &ReadOptions::default()).unwrap();
    let r = analyze_capture(&cap, &AnalysisOptions::default()).unwrap();
    let true_rate = 200.0 * wt9011::Wt9011Program::default().true_rate_ratio;
    let f = wt9011::Wt9011Program::default().frequency_hz;
    assert!(
        (r.sample_rate_hz / true_rate - 1.0).abs() < 0.005,
        "rate {} vs {true_rate}; {:?}",
        r.sample_rate_hz,
        r.gap_list
    );
    assert!(
        (r.frequency_hz / f - 1.0).abs() < 0.002,
        "frequency {} vs {f}",
        r.frequency_hz
    );
    assert_eq!(r.gaps, 1, "{:?}", r.gap_list);
    assert_eq!(r.holes, 1, "{:?}", r.gap_list);
    assert_eq!(
        r.gap_list[0].before_sample as u64,
        summary.gaps[0].next_index
    );
    assert!(
        r.warnings.iter().any(|w| w.contains("hole")),
        "{:?}",
        r.warnings
    );
}
