//! `rigd campaign --rig hardware` on the real bench unchanged: the rigd binary opens the WT9011
//! serial, MT-SICS balance and rig-MCU emulators on PTYs (as it would open `/dev/ttyUSB*`), runs
//! one replicate with the operator confirming the load on stdin, stores the run with a
//! discharged mass, and leaves the motor stopped.

use crate::support::bench::{run_rigd, EmulatedBench, LabInstruments};
use crate::support::rigd::RIGD;
use rig_daemon::clock::ClockMode;
use std::io::Write;
use std::process::Command;

#[test]
fn one_replicate_campaign_on_the_hardware_rig_over_emulators() {
    let rt = ClockMode::Real.runtime().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("db.sqlite");
    let (output, stderr, bench) = rt.block_on(async {
        let bench = EmulatedBench::start(dir.path(), LabInstruments::default());
        let mut campaign = Command::new(RIGD);
        campaign
            .args(["campaign", "--rig", "hardware", "--rig-config"])
            .arg(&bench.rig_toml)
            .args([
                "--replicates",
                "1",
                "--treatment",
                "58.33Hz/1.2mm",
                "--settle-s",
                "1",
                "--collect-s",
                "3",
                "--db",
            ])
            .arg(&db);
        // Confirm the load once the prompt is up (a line typed before it is a control line):
        // answer Enter; stdin stays open until rigd exits.
        let (output, stderr) = run_rigd(campaign, |line, stdin| {
            if line.contains("Load 1.0 kg of urea into the hopper") {
                let _ = stdin.write_all(b"\n");
                let _ = stdin.flush();
            }
        })
        .await;
        (output, stderr, bench)
    });
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(
        output.status.success(),
        "rigd campaign failed: {stdout}\n{stderr}"
    );
    let conn = rusqlite::Connection::open(&db).unwrap();
    let (status, mass_g, rig): (String, Option<f64>, String) = conn
        .query_row("SELECT status, mass_g, rig FROM runs", [], |r| {
            Ok((r.get(0)?, r.get(1)?, r.get(2)?))
        })
        .unwrap();
    assert_eq!(status, "completed", "{stderr}");
    assert!(rig.contains("hardware"), "{rig}");
    let mass_g = mass_g.expect("a discharged mass");
    // About 3 s of collection at 20 g/s; the pan only gains while the motor runs.
    assert!(
        mass_g > 10.0 && mass_g < 200.0,
        "discharged {mass_g} g\n{stderr}"
    );
    let log = bench.mcu.lock().unwrap();
    assert!(log.duty_changes.iter().any(|d| d.1 > 0), "motor never ran");
    assert_eq!(
        log.duty_changes.last().map(|d| d.1),
        Some(0),
        "motor left running"
    );
    assert!(!bench.pan.lock().unwrap().commands.is_empty());
}
