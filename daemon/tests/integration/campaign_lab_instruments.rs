//! The lab instruments of the hardware rig, end to end: `rigd campaign --rig hardware` with a
//! `[devices.hopper_load_cell]` (an MT-SICS balance emulator under the hopper) and a
//! `[devices.environment]` (the Vaisala probe emulator), besides the WT9011 serial, MT-SICS pan
//! balance and rig-MCU emulators, all on PTYs. One replicate with `procedure.load =
//! "load-cell"`: nobody answers a prompt; the load is detected when the hopper cell reads the
//! 1.0 kg charge, and the run stores the probe's temperature and RH with source `sensor` (not the
//! entered values). `rigd devices --probe` reads both instruments too.

use crate::support::bench::{run_rigd, EmulatedBench, LabInstruments};
use crate::support::rigd::RIGD;
use rig_daemon::clock::ClockMode;
use rig_emulators::vaisala;
use std::process::Command;
use std::sync::Arc;

#[test]
fn load_detected_by_the_hopper_cell_and_lab_conditions_from_the_probe() {
    let rt = ClockMode::Real.runtime().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let campaign = dir.path().join("campaign.toml");
    let db = dir.path().join("db.sqlite");
    std::fs::write(&campaign, "[procedure]\nload = \"load-cell\"\n").unwrap();
    let (output, stderr, bench, probe_out) = rt.block_on(async {
        let lab = LabInstruments {
            hopper_cell: true,
            probe: Some(vaisala::VaisalaState {
                temperature_c: 18.4,
                rh_percent: 61.7,
                echo: true,
                ..Default::default()
            }),
        };
        let bench = EmulatedBench::start(dir.path(), lab);
        // rigd devices: lists and probes both instruments.
        let cfg = bench.rig_toml.clone();
        let probe_out = tokio::task::spawn_blocking(move || {
            Command::new(RIGD)
                .args(["devices", "--probe", "--config"])
                .arg(&cfg)
                .output()
                .unwrap()
        })
        .await
        .unwrap();
        let mut run = Command::new(RIGD);
        run.args(["campaign", "--rig", "hardware", "--rig-config"])
            .arg(&bench.rig_toml)
            .arg("--config")
            .arg(&campaign)
            .args([
                "--replicates",
                "1",
                "--treatment",
                "58.33Hz/1.2mm",
                "--settle-s",
                "1",
                "--collect-s",
                "3",
                "--temperature-c",
                "30",
                "--rh-percent",
                "10",
                "--db",
            ])
            .arg(&db);
        // Nobody types anything: once the load announcement is up, pour the charge into the
        // hopper (the hopper cell then reads 1000 g). stdin stays open and silent.
        let hopper = Arc::clone(bench.hopper.as_ref().expect("a hopper cell"));
        let (output, stderr) = run_rigd(run, move |line, _stdin| {
            if line.contains("the hopper load cell detects it") {
                hopper.lock().unwrap().gross_g = 1000.0;
            }
        })
        .await;
        (output, stderr, bench, probe_out)
    });
    let (mcu_log, hopper_state) = (&bench.mcu, bench.hopper.as_ref().expect("a hopper cell"));
    let probe_state = bench.probe.as_ref().expect("a probe");
    let listing = String::from_utf8_lossy(&probe_out.stdout);
    assert!(
        probe_out.status.success(),
        "rigd devices --probe: {listing}\n{}",
        String::from_utf8_lossy(&probe_out.stderr)
    );
    assert!(
        listing.contains("probe hopper cell    ok: 0.00 g"),
        "{listing}"
    );
    assert!(
        listing.contains("probe environment    ok: 18.4 °C, 61.7 % RH"),
        "{listing}"
    );
    assert!(listing.contains("environment    vaisala on "), "{listing}");

    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(
        output.status.success(),
        "rigd campaign failed: {stdout}\n{stderr}"
    );
    assert!(
        !stderr.contains("load confirmed"),
        "the load was confirmed, not detected:\n{stderr}"
    );
    let conn = rusqlite::Connection::open(&db).unwrap();
    type Row = (
        String,
        Option<f64>,
        Option<f64>,
        String,
        Option<f64>,
        String,
        Option<f64>,
        Option<String>,
    );
    let (status, mass_g, charge_kg, t_src, t_c, rh_src, rh, charge_src): Row = conn
        .query_row(
            "SELECT status, mass_g, hopper_charge_kg, temperature_source, temperature_c,
                    rh_source, rh_percent, hopper_charge_source FROM runs",
            [],
            |r| {
                Ok((
                    r.get(0)?,
                    r.get(1)?,
                    r.get(2)?,
                    r.get(3)?,
                    r.get(4)?,
                    r.get(5)?,
                    r.get(6)?,
                    r.get(7)?,
                ))
            },
        )
        .unwrap();
    assert_eq!(status, "completed", "{stderr}");
    // The charge the hopper cell saw (1000 g, less nothing: the motor was off then).
    let charge_kg = charge_kg.expect("the hopper cell's charge");
    assert!((charge_kg - 1.0).abs() < 1e-6, "charge {charge_kg} kg");
    assert_ne!(charge_src.as_deref(), Some("nominal"), "{charge_src:?}");
    assert_eq!((t_src.as_str(), rh_src.as_str()), ("sensor", "sensor"));
    assert_eq!((t_c, rh), (Some(18.4), Some(61.7)));
    let mass_g = mass_g.expect("a discharged mass");
    assert!(
        mass_g > 10.0 && mass_g < 200.0,
        "discharged {mass_g} g\n{stderr}"
    );
    assert!(
        probe_state
            .lock()
            .unwrap()
            .commands
            .iter()
            .all(|c| c == "SEND"),
        "probe commands"
    );
    assert!(!hopper_state.lock().unwrap().commands.is_empty());
    let log = mcu_log.lock().unwrap();
    assert!(log.duty_changes.iter().any(|d| d.1 > 0), "motor never ran");
    assert_eq!(
        log.duty_changes.last().map(|d| d.1),
        Some(0),
        "motor left running"
    );
}
