//! The rig-MCU driver against the MCU emulator (which runs the protocol's reference model and
//! so enforces the 500 ms heartbeat watchdog), in process and with a SIGKILLed rigd.

use rig_daemon::clock::{Clock, ClockMode};
use rig_daemon::devices::mcu::McuLink;
use rig_daemon::devices::speed_table::SpeedTable;
use rig_daemon::devices::Motor;
use rig_daemon::emulators::{mcu, pty};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

fn duty_now(log: &Arc<Mutex<mcu::McuLog>>) -> u16 {
    log.lock()
        .unwrap()
        .duty_changes
        .last()
        .map(|d| d.1)
        .unwrap_or(0)
}

async fn wait_for(log: &Arc<Mutex<mcu::McuLog>>, limit: Duration, f: impl Fn(u16) -> bool) -> bool {
    let start = Instant::now();
    while start.elapsed() < limit {
        if f(duty_now(log)) {
            return true;
        }
        tokio::time::sleep(Duration::from_millis(2)).await;
    }
    false
}

#[test]
fn mcu_motor_follows_commands_and_stops_on_every_path() {
    let rt = ClockMode::Real.runtime().unwrap();
    rt.block_on(async {
        let clock = Clock::real();
        let pair = pty::open().unwrap();
        let log = Arc::new(Mutex::new(mcu::McuLog::default()));
        tokio::spawn(mcu::run(pair.master, Arc::clone(&log)));
        let port =
            tokio_serial::SerialStream::open(&tokio_serial::new(&pair.path, 115_200)).unwrap();
        let link = McuLink::open(Box::new(port), "mcu pty".into(), clock)
            .await
            .unwrap();
        let table = SpeedTable::new(vec![(0.0, 0.0), (1.0, 4000.0)]);
        let mut motor = link.motor(0.0, 0.95, 0.5, table);
        // The heartbeat task has sent its first beat at open: duty is accepted.
        motor.set_duty(0.5).await.unwrap();
        assert_eq!(duty_now(&log), 500);
        assert!((motor.duty().await.unwrap() - 0.5).abs() < 1e-9);
        motor.set_duty(2.0).await.unwrap(); // clamped to duty_max
        assert_eq!(duty_now(&log), 950);
        // The synchronous stopper (what guards and signal handlers use).
        motor.stopper().stop();
        assert!(wait_for(&log, Duration::from_millis(200), |d| d == 0).await);
        // The heartbeat keeps a running motor running well past 500 ms.
        motor.set_target_rpm(2000.0, &clock).await.unwrap();
        assert_eq!(duty_now(&log), 500);
        tokio::time::sleep(Duration::from_millis(1200)).await;
        assert_eq!(
            duty_now(&log),
            500,
            "no watchdog trip while heartbeats flow"
        );
        motor.stop().await.unwrap();
        motor.stop().await.unwrap(); // idempotent
        assert_eq!(duty_now(&log), 0);
        // Dropping every handle sends Stop at once (not the watchdog).
        motor.set_duty(0.3).await.unwrap();
        let dropped = Instant::now();
        drop(motor);
        drop(link);
        assert!(wait_for(&log, Duration::from_millis(200), |d| d == 0).await);
        assert!(dropped.elapsed() < Duration::from_millis(200));
        assert_eq!(log.lock().unwrap().watchdog_trips, 0);
        drop(pair.slave_keepalive);
    });
}

#[test]
fn mcu_stops_motor_within_500_ms_of_rigd_sigkill() {
    let rt = ClockMode::Real.runtime().unwrap();
    rt.block_on(async {
        let pair = pty::open().unwrap();
        let log = Arc::new(Mutex::new(mcu::McuLog::default()));
        tokio::spawn(mcu::run(pair.master, Arc::clone(&log)));
        let dir = tempfile::tempdir().unwrap();
        let cfg = dir.path().join("rig.toml");
        std::fs::write(
            &cfg,
            format!("[devices.motor]\nbackend = \"mcu\"\nramp_s = 0.5\n\n[devices.mcu]\nport = \"{}\"\n", pair.path),
        )
        .unwrap();
        let out = dir.path().join("run.jsonl");
        let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_rigd"))
            .args(["record", "--rig", "hardware", "--config", cfg.to_str().unwrap(), "--seconds", "600", "--rpm", "3000"])
            .arg("--out")
            .arg(&out)
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        let running = wait_for(&log, Duration::from_secs(20), |d| d > 500).await;
        if !running {
            let _ = child.kill();
            let o = child.wait_with_output().unwrap();
            panic!("rigd never ran the motor: {}", String::from_utf8_lossy(&o.stderr));
        }
        tokio::time::sleep(Duration::from_millis(300)).await;
        assert!(duty_now(&log) > 0);
        child.kill().unwrap(); // SIGKILL: no destructor, no signal handler runs
        let killed = Instant::now();
        let _ = child.wait();
        assert!(wait_for(&log, Duration::from_secs(2), |d| d == 0).await, "motor never stopped");
        let stopped_at = log.lock().unwrap().duty_changes.last().map(|d| d.0).unwrap();
        let dt = stopped_at.saturating_duration_since(killed);
        // The last heartbeat came at most 100 ms before the kill: the watchdog fires 400–500 ms
        // after it (plus the emulator's 5 ms tick).
        assert!(dt <= Duration::from_millis(520), "stopped {dt:?} after SIGKILL");
        assert!(dt >= Duration::from_millis(300), "stopped {dt:?} after SIGKILL: not the watchdog?");
        assert!(log.lock().unwrap().watchdog_trips >= 1);
        drop(pair.slave_keepalive);
    });
}
