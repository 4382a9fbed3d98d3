//! The lab instruments of the hardware rig, end to end: `rigd campaign --rig hardware` with a
//! `[devices.hopper_load_cell]` (an MT-SICS balance emulator under the hopper) and a
//! `[devices.environment]` (the Vaisala probe emulator), besides the WT9011 serial, MT-SICS pan
//! balance and rig-MCU emulators, all on PTYs. One replicate with `procedure.load =
//! "load-cell"`: nobody answers a prompt; the load is detected when the hopper cell reads the
//! 1.0 kg charge, and the run stores the probe's temperature and RH with source `sensor` (not the
//! entered values). `rigd devices --probe` reads both instruments too.

use rig_daemon::clock::ClockMode;
use rig_daemon::devices::balance_serial::Dialect;
use rig_emulators::{balance, mcu, pty, vaisala, wt9011};
use std::process::{Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::Duration;

fn duty_now(log: &Arc<Mutex<mcu::McuLog>>) -> u16 {
    log.lock()
        .unwrap()
        .duty_changes
        .last()
        .map(|d| d.1)
        .unwrap_or(0)
}

#[test]
fn load_detected_by_the_hopper_cell_and_lab_conditions_from_the_probe() {
    let rt = ClockMode::Real.runtime().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("rig.toml");
    let campaign = dir.path().join("campaign.toml");
    let db = dir.path().join("db.sqlite");
    std::fs::write(&campaign, "[procedure]\nload = \"load-cell\"\n").unwrap();
    let (output, stderr, mcu_log, hopper_state, probe_state, probe_out) = rt.block_on(async {
        let accel_pty = pty::open().unwrap();
        let balance_pty = pty::open().unwrap();
        let hopper_pty = pty::open().unwrap();
        let probe_pty = pty::open().unwrap();
        let mcu_pty = pty::open().unwrap();
        let program = wt9011::Wt9011Program {
            frequency_hz: 58.33,
            amplitude_mm: 1.2,
            ..Default::default()
        };
        let accel_log = Arc::new(Mutex::new(wt9011::Wt9011Log::default()));
        tokio::spawn(wt9011::run(accel_pty.master, program, accel_log));
        let pan = Arc::new(Mutex::new(balance::BalanceState {
            gross_g: 150.0,
            ..Default::default()
        }));
        tokio::spawn(balance::run(
            balance_pty.master,
            Dialect::MtSics,
            Arc::clone(&pan),
        ));
        // The hopper cell is tared with the hopper empty: it reads 0 g until the charge is in.
        let hopper = Arc::new(Mutex::new(balance::BalanceState::default()));
        tokio::spawn(balance::run(
            hopper_pty.master,
            Dialect::MtSics,
            Arc::clone(&hopper),
        ));
        let probe = Arc::new(Mutex::new(vaisala::VaisalaState {
            temperature_c: 18.4,
            rh_percent: 61.7,
            echo: true,
            ..Default::default()
        }));
        tokio::spawn(vaisala::run(probe_pty.master, Arc::clone(&probe)));
        let mcu_log = Arc::new(Mutex::new(mcu::McuLog::default()));
        tokio::spawn(mcu::run(mcu_pty.master, Arc::clone(&mcu_log)));
        // 20 g/s falls from the hopper onto the pan while the motor runs.
        let (p, h, log) = (Arc::clone(&pan), Arc::clone(&hopper), Arc::clone(&mcu_log));
        tokio::spawn(async move {
            loop {
                tokio::time::sleep(Duration::from_millis(50)).await;
                if duty_now(&log) > 0 {
                    p.lock().unwrap().gross_g += 1.0;
                    h.lock().unwrap().gross_g -= 1.0;
                }
            }
        });
        std::fs::write(
            &cfg,
            format!(
                "[devices.motor]\nbackend = \"mcu\"\nramp_s = 0.5\n\n\
                 [devices.mcu]\nport = \"{}\"\n\n\
                 [devices.accelerometer]\nbackend = \"wt9011-serial\"\nport = \"{}\"\n\n\
                 [devices.balance]\nbackend = \"mt-sics\"\nport = \"{}\"\n\n\
                 [devices.metering]\nbackend = \"none\"\n\n\
                 [devices.hopper_load_cell]\nbackend = \"mt-sics\"\nport = \"{}\"\n\n\
                 [devices.environment]\nbackend = \"vaisala\"\nport = \"{}\"\n",
                mcu_pty.path, accel_pty.path, balance_pty.path, hopper_pty.path, probe_pty.path
            ),
        )
        .unwrap();
        // rigd devices: lists and probes both instruments.
        let cfg2 = cfg.clone();
        let probe_out = tokio::task::spawn_blocking(move || {
            Command::new(env!("CARGO_BIN_EXE_rigd"))
                .args(["devices", "--probe", "--config"])
                .arg(&cfg2)
                .output()
                .unwrap()
        })
        .await
        .unwrap();
        let mut child = Command::new(env!("CARGO_BIN_EXE_rigd"))
            .args(["campaign", "--rig", "hardware", "--rig-config"])
            .arg(&cfg)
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
            .arg(&db)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        // Nobody types anything: once the load announcement is up, pour the charge into the
        // hopper (the hopper cell then reads 1000 g). stdin stays open and silent.
        let stdin = child.stdin.take().unwrap();
        let stderr_pipe = child.stderr.take().unwrap();
        let h = Arc::clone(&hopper);
        let stderr_reader = std::thread::spawn(move || {
            use std::io::BufRead;
            let _stdin = stdin;
            let mut all = String::new();
            for line in std::io::BufReader::new(stderr_pipe).lines() {
                let Ok(line) = line else { break };
                if line.contains("the hopper load cell detects it") {
                    h.lock().unwrap().gross_g = 1000.0;
                }
                all.push_str(&line);
                all.push('\n');
            }
            all
        });
        let pid = child.id().to_string();
        let mut waiter = tokio::task::spawn_blocking(move || child.wait_with_output());
        let output = match tokio::time::timeout(Duration::from_secs(60), &mut waiter).await {
            Ok(done) => done.unwrap().unwrap(),
            Err(_) => {
                let _ = Command::new("kill").args(["-9", &pid]).status();
                let o = waiter.await.unwrap().unwrap();
                let err = stderr_reader.join().unwrap_or_default();
                panic!(
                    "rigd campaign hung for 60 s: {}\n{err}",
                    String::from_utf8_lossy(&o.stdout)
                );
            }
        };
        let stderr = stderr_reader.join().unwrap_or_default();
        drop((accel_pty.slave_keepalive, balance_pty.slave_keepalive));
        drop((hopper_pty.slave_keepalive, probe_pty.slave_keepalive));
        drop(mcu_pty.slave_keepalive);
        (output, stderr, mcu_log, hopper, probe, probe_out)
    });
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
