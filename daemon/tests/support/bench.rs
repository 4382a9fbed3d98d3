//! The hardware rig on emulators, as `rigd campaign --rig hardware` opens it: the WT9011 serial,
//! the MT-SICS pan balance and the rig MCU — and, if asked, an MT-SICS load cell under the hopper
//! and a Vaisala probe — each on a PTY (the paths a real rig would have as `/dev/ttyUSB*`), with
//! urea falling from the hopper onto the pan at 20 g/s while the motor runs, and the RIG.toml that
//! names their ports. [`run_rigd`] runs a rigd process against it, answering its stderr.

use rig_daemon::devices::balance_serial::Dialect;
use rig_emulators::{balance, mcu, pty, vaisala, wt9011};
use std::io::BufRead;
use std::path::{Path, PathBuf};
use std::process::{ChildStdin, Command, Output, Stdio};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// What the pan balance reads before anything falls on it, g.
pub const PAN_START_G: f64 = 150.0;

/// The lab instruments beyond the motor, accelerometer and pan balance.
#[derive(Debug, Clone, Default)]
pub struct LabInstruments {
    /// A load cell under the hopper (`[devices.hopper_load_cell]`), tared with the hopper empty.
    pub hopper_cell: bool,
    /// A Vaisala probe (`[devices.environment]`) in this state.
    pub probe: Option<vaisala::VaisalaState>,
}

/// The running emulators and the RIG.toml naming their ports; dropping it closes the PTYs.
pub struct EmulatedBench {
    /// The RIG.toml.
    pub rig_toml: PathBuf,
    /// The MCU's log (the motor's duty).
    pub mcu: Arc<Mutex<mcu::McuLog>>,
    /// The pan balance.
    pub pan: Arc<Mutex<balance::BalanceState>>,
    /// The hopper's load cell, if asked for.
    pub hopper: Option<Arc<Mutex<balance::BalanceState>>>,
    /// The Vaisala probe, if asked for.
    pub probe: Option<Arc<Mutex<vaisala::VaisalaState>>>,
    _keepalive: Vec<tokio_serial::SerialStream>,
}

impl EmulatedBench {
    /// Start the emulators (needs a tokio runtime) and write the RIG.toml into `dir`; the
    /// accelerometer vibrates at 58.33 Hz, 1.2 mm (the study's high treatment).
    pub fn start(dir: &Path, lab: LabInstruments) -> Self {
        let open = || pty::open().expect("a PTY pair");
        let (accel_pty, pan_pty, mcu_pty) = (open(), open(), open());
        let mut keepalive = Vec::new();
        let program = wt9011::Wt9011Program {
            frequency_hz: 58.33,
            amplitude_mm: 1.2,
            ..Default::default()
        };
        let accel_log = Arc::new(Mutex::new(wt9011::Wt9011Log::default()));
        tokio::spawn(wt9011::run(accel_pty.master, program, accel_log));
        let pan = Arc::new(Mutex::new(balance::BalanceState {
            gross_g: PAN_START_G,
            ..Default::default()
        }));
        tokio::spawn(balance::run(
            pan_pty.master,
            Dialect::MtSics,
            Arc::clone(&pan),
        ));
        let mcu_log = Arc::new(Mutex::new(mcu::McuLog::default()));
        tokio::spawn(mcu::run(mcu_pty.master, Arc::clone(&mcu_log)));
        let mut toml = super::mcu::rig_toml(
            &mcu_pty.path,
            &format!(
                "[devices.accelerometer]\nbackend = \"wt9011-serial\"\nport = \"{}\"\n\n\
                 [devices.balance]\nbackend = \"mt-sics\"\nport = \"{}\"\n\n\
                 [devices.metering]\nbackend = \"none\"\n",
                accel_pty.path, pan_pty.path
            ),
        );
        keepalive.extend([
            accel_pty.slave_keepalive,
            pan_pty.slave_keepalive,
            mcu_pty.slave_keepalive,
        ]);
        let hopper = lab.hopper_cell.then(|| {
            let p = open();
            // Tared with the hopper empty: it reads 0 g until the charge is in.
            let state = Arc::new(Mutex::new(balance::BalanceState::default()));
            tokio::spawn(balance::run(p.master, Dialect::MtSics, Arc::clone(&state)));
            toml.push_str(&format!(
                "\n[devices.hopper_load_cell]\nbackend = \"mt-sics\"\nport = \"{}\"\n",
                p.path
            ));
            keepalive.push(p.slave_keepalive);
            state
        });
        let probe = lab.probe.map(|initial| {
            let p = open();
            let state = Arc::new(Mutex::new(initial));
            tokio::spawn(vaisala::run(p.master, Arc::clone(&state)));
            toml.push_str(&format!(
                "\n[devices.environment]\nbackend = \"vaisala\"\nport = \"{}\"\n",
                p.path
            ));
            keepalive.push(p.slave_keepalive);
            state
        });
        // The urea that falls from the hopper onto the pan: 1 g every 50 ms while the motor runs.
        let (p, h, log) = (Arc::clone(&pan), hopper.clone(), Arc::clone(&mcu_log));
        tokio::spawn(async move {
            loop {
                tokio::time::sleep(Duration::from_millis(50)).await;
                if log.lock().unwrap().duty_now() > 0 {
                    p.lock().unwrap().gross_g += 1.0;
                    if let Some(h) = &h {
                        h.lock().unwrap().gross_g -= 1.0;
                    }
                }
            }
        });
        let rig_toml = dir.join("rig.toml");
        std::fs::write(&rig_toml, toml).expect("RIG.toml written");
        Self {
            rig_toml,
            mcu: mcu_log,
            pan,
            hopper,
            probe,
            _keepalive: keepalive,
        }
    }
}

/// Run `command` (a rigd process) with stdin, stdout and stderr piped, calling `on_line` with
/// each stderr line and rigd's stdin (kept open until rigd exits); its output and all of
/// stderr. Kills it and fails the test after 60 s.
pub async fn run_rigd(
    mut command: Command,
    mut on_line: impl FnMut(&str, &mut ChildStdin) + Send + 'static,
) -> (Output, String) {
    let mut child = command
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("rigd starts");
    let mut stdin = child.stdin.take().expect("stdin piped");
    let stderr_pipe = child.stderr.take().expect("stderr piped");
    let stderr_reader = std::thread::spawn(move || {
        let mut all = String::new();
        for line in std::io::BufReader::new(stderr_pipe).lines() {
            let Ok(line) = line else { break };
            on_line(&line, &mut stdin);
            all.push_str(&line);
            all.push('\n');
        }
        drop(stdin);
        all
    });
    let pid = child.id().to_string();
    let mut waiter = tokio::task::spawn_blocking(move || child.wait_with_output());
    match tokio::time::timeout(Duration::from_secs(60), &mut waiter).await {
        Ok(done) => {
            let output = done.expect("waiter").expect("rigd's output");
            (output, stderr_reader.join().unwrap_or_default())
        }
        Err(_) => {
            let _ = Command::new("kill").args(["-9", &pid]).status();
            let o = waiter.await.expect("waiter").expect("rigd's output");
            let err = stderr_reader.join().unwrap_or_default();
            panic!(
                "rigd hung for 60 s: {}\n{err}",
                String::from_utf8_lossy(&o.stdout)
            );
        }
    }
}
