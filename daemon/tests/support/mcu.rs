//! The rig-MCU emulator on a PTY, the driver's link to it, and the RIG.toml of a rig whose
//! motor is on it.

use rig_daemon::clock::Clock;
use rig_daemon::devices::mcu::McuLink;
use rig_emulators::{mcu, pty};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// A running MCU emulator: the PTY path a driver (or a rigd process) opens, its log and its
/// programmable state. Keep it for the test's life (it holds the PTY open).
pub struct McuEmulator {
    /// Path of the PTY's far end.
    pub path: String,
    /// What the emulator did.
    pub log: Arc<Mutex<mcu::McuLog>>,
    /// Its faults and load cell, programmable while it runs.
    pub control: Arc<Mutex<mcu::McuControl>>,
    _keepalive: tokio_serial::SerialStream,
}

/// Start the emulator with `control` on a new PTY (needs a tokio runtime).
pub fn spawn(control: mcu::McuControl) -> McuEmulator {
    let pty::PtyPair {
        master,
        slave_keepalive,
        path,
    } = pty::open().expect("a PTY pair");
    let log = Arc::new(Mutex::new(mcu::McuLog::default()));
    let control = Arc::new(Mutex::new(control));
    tokio::spawn(mcu::run_with(
        master,
        Arc::clone(&log),
        Arc::clone(&control),
    ));
    McuEmulator {
        path,
        log,
        control,
        _keepalive: slave_keepalive,
    }
}

/// The emulator with `control` on a PTY, and the driver's link to it (keep the returned
/// keep-alive end for the test's life).
pub async fn open_link(
    control: mcu::McuControl,
) -> (
    McuLink,
    Arc<Mutex<mcu::McuLog>>,
    Arc<Mutex<mcu::McuControl>>,
    McuEmulator,
) {
    let emulator = spawn(control);
    let port = tokio_serial::SerialStream::open(&tokio_serial::new(&emulator.path, 115_200))
        .expect("the PTY opens");
    let link = McuLink::open(Box::new(port), "mcu pty".into(), Clock::real())
        .await
        .expect("the MCU answers Hello");
    let (log, control) = (Arc::clone(&emulator.log), Arc::clone(&emulator.control));
    (link, log, control, emulator)
}

/// The duty the emulated MCU applies now, permille.
pub fn duty_now(log: &Arc<Mutex<mcu::McuLog>>) -> u16 {
    log.lock().unwrap().duty_now()
}

/// Wait up to `limit` until the applied duty satisfies `f`; whether it did.
pub async fn wait_for_duty(
    log: &Arc<Mutex<mcu::McuLog>>,
    limit: Duration,
    f: impl Fn(u16) -> bool,
) -> bool {
    let start = Instant::now();
    while start.elapsed() < limit {
        if f(duty_now(log)) {
            return true;
        }
        tokio::time::sleep(Duration::from_millis(2)).await;
    }
    f(duty_now(log))
}

/// The RIG.toml of a rig whose motor (0.5 s ramp) is on the MCU at `port`, with `more` after
/// it (other `[devices.*]` tables).
pub fn rig_toml(port: &str, more: &str) -> String {
    format!("[devices.motor]\nbackend = \"mcu\"\nramp_s = 0.5\n\n[devices.mcu]\nport = \"{port}\"\n\n{more}")
}
