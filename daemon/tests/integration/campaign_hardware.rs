//! `rigd campaign --rig hardware` on the real bench unchanged: the rigd binary opens the WT9011
//! serial, MT-SICS balance and rig-MCU emulators on PTYs (as it would open `/dev/ttyUSB*`), runs
//! one replicate with the operator confirming the load on stdin, stores the run with a
//! discharged mass, and leaves the motor stopped.

use rig_daemon::clock::ClockMode;
use rig_daemon::devices::balance_serial::Dialect;
use rig_emulators::{balance, mcu, pty, wt9011};
use std::io::Write;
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
fn one_replicate_campaign_on_the_hardware_rig_over_emulators() {
    let rt = ClockMode::Real.runtime().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("rig.toml");
    let db = dir.path().join("db.sqlite");
    let (output, stderr, mcu_log, balance_state) = rt.block_on(async {
        let accel_pty = pty::open().unwrap();
        let balance_pty = pty::open().unwrap();
        let mcu_pty = pty::open().unwrap();
        let accel_log = Arc::new(Mutex::new(wt9011::Wt9011Log::default()));
        let program = wt9011::Wt9011Program {
            frequency_hz: 58.33,
            amplitude_mm: 1.2,
            ..Default::default()
        };
        tokio::spawn(wt9011::run(accel_pty.master, program, accel_log));
        let balance_state = Arc::new(Mutex::new(balance::BalanceState {
            gross_g: 150.0,
            ..Default::default()
        }));
        tokio::spawn(balance::run(
            balance_pty.master,
            Dialect::MtSics,
            Arc::clone(&balance_state),
        ));
        let mcu_log = Arc::new(Mutex::new(mcu::McuLog::default()));
        tokio::spawn(mcu::run(mcu_pty.master, Arc::clone(&mcu_log)));
        // The urea that falls on the pan: 20 g/s while the motor runs.
        let (state, log) = (Arc::clone(&balance_state), Arc::clone(&mcu_log));
        tokio::spawn(async move {
            loop {
                tokio::time::sleep(Duration::from_millis(50)).await;
                if duty_now(&log) > 0 {
                    state.lock().unwrap().gross_g += 1.0;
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
                 [devices.metering]\nbackend = \"none\"\n",
                mcu_pty.path, accel_pty.path, balance_pty.path
            ),
        )
        .unwrap();
        let mut child = Command::new(env!("CARGO_BIN_EXE_rigd"))
            .args(["campaign", "--rig", "hardware", "--rig-config"])
            .arg(&cfg)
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
            .arg(&db)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        // Confirm the load once the prompt is up (a line typed before it is a control line):
        // watch stderr for the prompt, answer Enter, keep stdin open until rigd exits.
        let stdin = child.stdin.take().unwrap();
        let stderr_pipe = child.stderr.take().unwrap();
        let stderr_reader = std::thread::spawn(move || {
            use std::io::BufRead;
            let mut stdin = stdin;
            let mut all = String::new();
            for line in std::io::BufReader::new(stderr_pipe).lines() {
                let Ok(line) = line else { break };
                if line.contains("Load 1.0 kg of urea into the hopper") {
                    let _ = stdin.write_all(b"\n");
                    let _ = stdin.flush();
                }
                all.push_str(&line);
                all.push('\n');
            }
            drop(stdin);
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
        drop(mcu_pty.slave_keepalive);
        (output, stderr, mcu_log, balance_state)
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
    let log = mcu_log.lock().unwrap();
    assert!(log.duty_changes.iter().any(|d| d.1 > 0), "motor never ran");
    assert_eq!(
        log.duty_changes.last().map(|d| d.1),
        Some(0),
        "motor left running"
    );
    assert!(!balance_state.lock().unwrap().commands.is_empty());
}
