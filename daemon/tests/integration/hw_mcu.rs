//! The rig-MCU driver against the MCU emulator (which runs the protocol's reference model and
//! so enforces the 500 ms heartbeat watchdog), in process and with a SIGKILLed rigd. When the
//! motor stopped, and why (a Stop, the watchdog), is read from the emulator's log: the instants
//! at which it took each heartbeat and Stop and made each change, on its own clock. So a loaded
//! machine can neither fail a watchdog that fires on time nor pass a slow one.

use crate::support::mcu::{duty_now, open_link, rig_toml, spawn, wait_for_duty as wait_for};
use crate::support::rigd::RIGD;
use firmware_protocol::mcu::{FaultKind, HostToMcu, HEARTBEAT_TIMEOUT_MS};
use rig_daemon::clock::{Clock, ClockMode};
use rig_daemon::devices::mcu::McuLink;
use rig_daemon::devices::ramp::DutyLimits;
use rig_daemon::devices::speed_table::SpeedTable;
use rig_daemon::devices::{ErrorKind, MotorControl, MotorSettings};
use rig_emulators::{mcu, pty};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// The watchdog's deadline after a heartbeat.
const WATCHDOG: Duration = Duration::from_millis(HEARTBEAT_TIMEOUT_MS as u64);

/// The one watchdog trip in `log`: it came at the emulator's first look at the time past the
/// deadline (last heartbeat + 500 ms) — not before it, and with no look in between that let
/// the motor run on — so it is the watchdog's 500 ms, whatever the machine's load. Measured on
/// the emulator's clock, from the heartbeat it last took.
fn the_watchdog_trip(log: &Arc<Mutex<mcu::McuLog>>) -> mcu::WatchdogTrip {
    let l = log.lock().unwrap();
    assert_eq!(l.watchdog_trips.len(), 1, "{:?}", l.watchdog_trips);
    let trip = l.watchdog_trips[0];
    let beat = trip.last_heartbeat_at.expect("a heartbeat before the trip");
    let previous = trip.previous_check_at.expect("a look before the trip");
    assert!(
        trip.at.duration_since(beat) > WATCHDOG,
        "tripped {:?} after the last heartbeat",
        trip.at.duration_since(beat)
    );
    // (The model counts whole microseconds.)
    assert!(
        previous.saturating_duration_since(beat) < WATCHDOG + Duration::from_micros(1),
        "a look {:?} after the last heartbeat let the motor run on",
        previous.saturating_duration_since(beat)
    );
    assert_eq!(
        l.duty_changes.last(),
        Some(&(trip.at, 0)),
        "the trip stopped it"
    );
    trip
}

#[test]
fn mcu_motor_follows_commands_and_stops_on_every_path() {
    let rt = ClockMode::Real.runtime().unwrap();
    rt.block_on(async {
        let clock = Clock::real();
        let (link, log, _ctl, _emulator) = open_link(mcu::McuControl::default()).await;
        let table = SpeedTable::new(vec![(0.0, 0.0), (1.0, 4000.0)]);
        let mut motor = mcu_motor(&link, 0.0, 0.95, 0.5, table);
        // The heartbeat task has sent its first beat at open: duty is accepted.
        motor.set_duty(0.5).await.unwrap();
        assert_eq!(duty_now(&log), 500);
        assert!((motor.duty().await.unwrap() - 0.5).abs() < 1e-9);
        motor.set_duty(2.0).await.unwrap(); // clamped to duty_max
        assert_eq!(duty_now(&log), 950);
        // The synchronous stopper (what guards and signal handlers use): its own Stop.
        let stops = log.lock().unwrap().stops_at.len();
        motor.stopper().stop();
        assert!(wait_for(&log, Duration::from_secs(2), |d| d == 0).await);
        assert_eq!(log.lock().unwrap().stops_at.len(), stops + 1);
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
        // Dropping every handle sends Stop at once: the MCU takes it and stops the motor before
        // its watchdog's deadline (no trip), on its own clock.
        motor.set_duty(0.3).await.unwrap();
        let dropped = Instant::now();
        drop(motor);
        drop(link);
        assert!(wait_for(&log, Duration::from_secs(2), |d| d == 0).await);
        let l = log.lock().unwrap();
        let stop = *l.stops_at.last().expect("a Stop");
        assert!(stop >= dropped, "the Stop came with the drop");
        assert_eq!(
            l.duty_changes.last(),
            Some(&(stop, 0)),
            "the Stop stopped it"
        );
        assert!(l.watchdog_trips.is_empty(), "{:?}", l.watchdog_trips);
    });
}

#[test]
fn mcu_stops_motor_within_500_ms_of_rigd_sigkill() {
    let rt = ClockMode::Real.runtime().unwrap();
    rt.block_on(async {
        let emulator = spawn(mcu::McuControl::default());
        let log = Arc::clone(&emulator.log);
        let dir = tempfile::tempdir().unwrap();
        let cfg = dir.path().join("rig.toml");
        std::fs::write(&cfg, rig_toml(&emulator.path, "")).unwrap();
        let out = dir.path().join("run.jsonl");
        let mut child = std::process::Command::new(RIGD)
            .args([
                "record",
                "--rig",
                "hardware",
                "--config",
                cfg.to_str().unwrap(),
                "--seconds",
                "600",
                "--rpm",
                "3000",
            ])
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
            panic!(
                "rigd never ran the motor: {}",
                String::from_utf8_lossy(&o.stderr)
            );
        }
        tokio::time::sleep(Duration::from_millis(300)).await;
        assert!(duty_now(&log) > 0);
        child.kill().unwrap(); // SIGKILL: no destructor, no signal handler runs
        let killed = Instant::now();
        let _ = child.wait();
        assert!(
            wait_for(&log, Duration::from_secs(2), |d| d == 0).await,
            "motor never stopped"
        );
        // The MCU's watchdog stopped it, 500 ms after the last heartbeat rigd sent before it
        // died (so within 500 ms of the kill), at its first look past that deadline: on the
        // emulator's clock, whatever the load on this machine.
        let trip = the_watchdog_trip(&log);
        assert!(trip.at > killed, "the motor ran until the kill");
        let beat = trip.last_heartbeat_at.unwrap();
        let l = log.lock().unwrap();
        assert!(
            l.stops_at.iter().all(|&t| t < beat),
            "a dead rigd sends no Stop"
        );
    });
}

/// The MCU's motor driver under `duty_min..=duty_max`, a ramp of `ramp_s` and `table`.
fn mcu_motor(
    link: &McuLink,
    duty_min: f64,
    duty_max: f64,
    ramp_s: f64,
    table: SpeedTable,
) -> MotorControl {
    let settings = MotorSettings {
        table,
        limits: DutyLimits::new(duty_min, duty_max),
        ramp_s,
    };
    MotorControl::new(link.motor(), settings)
}

fn table() -> SpeedTable {
    SpeedTable::new(vec![(0.0, 0.0), (1.0, 4000.0)])
}

#[test]
fn mcu_is_lost_after_3_unacked_heartbeats_and_the_motor_stops() {
    let rt = ClockMode::Real.runtime().unwrap();
    rt.block_on(async {
        let (link, log, ctl, _pair) = open_link(mcu::McuControl::default()).await;
        let mut motor = mcu_motor(&link, 0.0, 1.0, 0.5, table());
        motor.set_duty(0.5).await.unwrap();
        assert!(link.health().is_ok());
        // The MCU keeps hearing the host and obeying, but sends no Ack any more.
        ctl.lock().unwrap().acks = false;
        let muted = Instant::now();
        while !link.is_lost() && muted.elapsed() < Duration::from_secs(5) {
            tokio::time::sleep(Duration::from_millis(2)).await;
        }
        assert!(link.is_lost(), "never declared lost");
        let e = link.health().unwrap_err();
        assert_eq!(e.kind(), ErrorKind::Lost);
        assert!(e.to_string().contains("no Ack for 3 heartbeats"), "{e}");
        // The host sent Stop when it declared the MCU lost: the motor is off at once.
        assert!(wait_for(&log, Duration::from_secs(2), |d| d == 0).await);
        {
            // On the MCU's side: the three heartbeats after the last Ack went unanswered, the
            // host gave up instead of sending a fourth, and its Stop (not the watchdog)
            // stopped the motor.
            let l = log.lock().unwrap();
            let unanswered = &l.unanswered_heartbeats_at;
            assert_eq!(unanswered.len(), 3, "{unanswered:?}");
            assert_eq!(
                l.heartbeats_at.last(),
                unanswered.last(),
                "no fourth heartbeat"
            );
            let stop = *l.stops_at.last().expect("the host's Stop");
            assert!(stop > unanswered[2]);
            assert_eq!(
                l.duty_changes.last(),
                Some(&(stop, 0)),
                "the Stop stopped it"
            );
            assert!(
                l.watchdog_trips.is_empty(),
                "stopped by Stop, not the watchdog: {:?}",
                l.watchdog_trips
            );
        }
        // No more heartbeats: an MCU that hears only part of the traffic trips its watchdog.
        let beats = log.lock().unwrap().heartbeats();
        tokio::time::sleep(Duration::from_millis(350)).await;
        assert_eq!(log.lock().unwrap().heartbeats(), beats);
        // Every motor call says so, with the same kind.
        assert_eq!(
            motor.set_duty(0.4).await.unwrap_err().kind(),
            ErrorKind::Lost
        );
        assert_eq!(motor.duty().await.unwrap_err().kind(), ErrorKind::Lost);
        assert_eq!(motor.stop().await.unwrap_err().kind(), ErrorKind::Lost);
        assert_eq!(
            tokio::time::timeout(Duration::from_millis(50), link.failed())
                .await
                .map(|e| e.kind()),
            Ok(ErrorKind::Lost)
        );
        assert_eq!(duty_now(&log), 0);
    });
}

#[test]
fn a_silent_mcu_is_lost_and_its_watchdog_stops_the_motor() {
    let rt = ClockMode::Real.runtime().unwrap();
    rt.block_on(async {
        let (link, log, ctl, _pair) = open_link(mcu::McuControl::default()).await;
        let mut motor = mcu_motor(&link, 0.0, 1.0, 0.5, table());
        motor.set_duty(0.6).await.unwrap();
        // A pulled cable: nothing in, nothing out; the MCU's watchdog runs on.
        ctl.lock().unwrap().silent = true;
        let e = tokio::time::timeout(Duration::from_secs(5), link.failed())
            .await
            .unwrap();
        assert_eq!(e.kind(), ErrorKind::Lost);
        // Its watchdog stopped the motor at its deadline after the last heartbeat it heard.
        assert!(wait_for(&log, Duration::from_secs(2), |d| d == 0).await);
        the_watchdog_trip(&log);
        // What reached the deaf MCU: the three heartbeats the host got no Ack for, the Stop it
        // sent when it gave up, and nothing after.
        tokio::time::sleep(Duration::from_millis(350)).await;
        let heard: Vec<&str> = log
            .lock()
            .unwrap()
            .ignored
            .iter()
            .filter_map(|(_, m)| match m {
                HostToMcu::Heartbeat { .. } => Some("heartbeat"),
                HostToMcu::Stop { .. } => Some("stop"),
                _ => None,
            })
            .collect();
        assert_eq!(heard, ["heartbeat", "heartbeat", "heartbeat", "stop"]);
    });
}

#[test]
fn mcu_faults_give_typed_errors_until_stop() {
    let rt = ClockMode::Real.runtime().unwrap();
    rt.block_on(async {
        let (link, log, ctl, _pair) = open_link(mcu::McuControl::default()).await;
        let mut motor = mcu_motor(&link, 0.0, 1.0, 0.5, table());
        for (fault, kind) in [
            (FaultKind::Overcurrent, ErrorKind::Overload),
            (FaultKind::WatchdogExpired, ErrorKind::Timeout),
            (FaultKind::Other(7), ErrorKind::Protocol),
        ] {
            motor.set_duty(0.5).await.unwrap();
            ctl.lock().unwrap().inject_fault = Some(fault);
            let e = tokio::time::timeout(Duration::from_secs(1), link.failed())
                .await
                .unwrap();
            assert_eq!(e.kind(), kind, "{fault:?}: {e}");
            assert!(wait_for(&log, Duration::from_secs(1), |d| d == 0).await);
            // Latched: the motor cannot be restarted behind the operator's back.
            assert_eq!(motor.set_duty(0.5).await.unwrap_err().kind(), kind);
            assert_eq!(motor.duty().await.unwrap_err().kind(), kind);
            // Stop clears it.
            motor.stop().await.unwrap();
            assert!(link.health().is_ok());
        }
        // Faults that are not motor stops do not latch.
        ctl.lock().unwrap().inject_fault = Some(FaultKind::BadFrames(3));
        tokio::time::sleep(Duration::from_millis(100)).await;
        assert_eq!(link.bad_frames_reported(), 3);
        assert!(link.health().is_ok());
        motor.set_duty(0.2).await.unwrap();
        assert_eq!(duty_now(&log), 200);
    });
}

#[test]
fn refused_commands_are_typed_errors_and_change_nothing() {
    let rt = ClockMode::Real.runtime().unwrap();
    rt.block_on(async {
        let (link, log, ctl, _pair) = open_link(mcu::McuControl::default()).await;
        let mut motor = mcu_motor(&link, 0.0, 1.0, 0.5, table());
        motor.set_duty(0.3).await.unwrap();
        for (fault, kind) in [
            (FaultKind::DutyOutOfRange, ErrorKind::InvalidArgument),
            (FaultKind::WatchdogExpired, ErrorKind::Refused),
            (FaultKind::ProtocolMismatch, ErrorKind::Protocol),
            (FaultKind::Overcurrent, ErrorKind::Overload),
        ] {
            ctl.lock().unwrap().refuse_duty = Some(fault);
            let e = motor.set_duty(0.8).await.unwrap_err();
            assert_eq!(e.kind(), kind, "{fault:?}: {e}");
            assert!(e.to_string().starts_with("mcu pty: the MCU refused"), "{e}");
            assert_eq!(duty_now(&log), 300);
            assert!((motor.duty().await.unwrap() - 0.3).abs() < 1e-9);
        }
        ctl.lock().unwrap().refuse_duty = None;
        motor.set_duty(0.8).await.unwrap();
        assert_eq!(duty_now(&log), 800);
        // Stop is never refused.
        ctl.lock().unwrap().refuse_duty = Some(FaultKind::DutyOutOfRange);
        motor.stop().await.unwrap();
        assert_eq!(duty_now(&log), 0);
    });
}

/// `rigd record` on the hardware rig (MCU motor, simulated accelerometer): after the motor is
/// up, `fault` happens on the MCU; rigd must end with exit 1, an error containing every one of
/// `expect`, the motor off and the capture kept with the reason.
fn rigd_record_aborts_on(fault: fn(&mut mcu::McuControl), expect: &[&str]) {
    let rt = ClockMode::Real.runtime().unwrap();
    rt.block_on(async {
        let emulator = spawn(mcu::McuControl::default());
        let (log, ctl) = (Arc::clone(&emulator.log), Arc::clone(&emulator.control));
        let dir = tempfile::tempdir().unwrap();
        let cfg = dir.path().join("rig.toml");
        std::fs::write(&cfg, rig_toml(&emulator.path, "")).unwrap();
        let out = dir.path().join("run.jsonl");
        let child = std::process::Command::new(RIGD)
            .args([
                "record",
                "--rig",
                "hardware",
                "--config",
                cfg.to_str().unwrap(),
                "--seconds",
                "60",
                "--rpm",
                "3000",
                "--open-loop",
            ])
            .arg("--out")
            .arg(&out)
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        let running = wait_for(&log, Duration::from_secs(20), |d| d >= 700).await;
        assert!(running, "rigd never ran the motor");
        fault(&mut ctl.lock().unwrap());
        let at = Instant::now();
        let o = tokio::task::spawn_blocking(move || child.wait_with_output())
            .await
            .unwrap()
            .unwrap();
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{stderr}");
        assert!(
            at.elapsed() < Duration::from_secs(5),
            "took {:?}",
            at.elapsed()
        );
        for e in expect {
            assert!(stderr.contains(e), "{e:?} not in {stderr}");
        }
        assert_eq!(duty_now(&log), 0);
        // The capture up to the abort is kept and says why it ended.
        let text = std::fs::read_to_string(&out).unwrap();
        assert!(text.contains(expect[0]), "{text}");
    });
}

#[test]
fn rigd_record_aborts_with_the_mcu_error_when_the_mcu_is_lost() {
    rigd_record_aborts_on(
        |c| c.acks = false,
        &[
            "MCU lost",
            "no Ack for 3 heartbeats",
            "motor's state is unknown",
        ],
    );
}

#[test]
fn rigd_record_aborts_when_the_mcu_stops_the_motor_on_a_fault() {
    rigd_record_aborts_on(
        |c| c.inject_fault = Some(FaultKind::Overcurrent),
        &["the MCU stopped the motor: motor driver overcurrent"],
    );
}

#[test]
fn open_repeats_hello_for_an_mcu_that_boots_late_and_is_not_lost_meanwhile() {
    let rt = ClockMode::Real.runtime().unwrap();
    rt.block_on(async {
        let pty::PtyPair {
            master,
            slave_keepalive: _keep,
            path,
        } = pty::open().unwrap();
        let log = Arc::new(Mutex::new(mcu::McuLog::default()));
        // Deaf for 0.6 s, as a board that resets when its port opens.
        let ctl = Arc::new(Mutex::new(mcu::McuControl {
            silent: true,
            ..mcu::McuControl::default()
        }));
        tokio::spawn(mcu::run_with(master, Arc::clone(&log), Arc::clone(&ctl)));
        let wake = {
            let ctl = Arc::clone(&ctl);
            tokio::spawn(async move {
                tokio::time::sleep(Duration::from_millis(600)).await;
                ctl.lock().unwrap().silent = false;
            })
        };
        let port = tokio_serial::SerialStream::open(&tokio_serial::new(&path, 115_200)).unwrap();
        let t = Instant::now();
        let link = McuLink::open(Box::new(port), "mcu pty".into(), Clock::real())
            .await
            .unwrap();
        assert!(
            t.elapsed() >= Duration::from_millis(550),
            "{:?}",
            t.elapsed()
        );
        wake.await.unwrap();
        // Six unanswered heartbeats went by before the session: they do not count.
        assert!(link.health().is_ok());
        let mut motor = mcu_motor(&link, 0.0, 1.0, 0.5, table());
        motor.set_duty(0.4).await.unwrap();
        tokio::time::sleep(Duration::from_millis(500)).await;
        assert!(link.health().is_ok());
        assert_eq!(duty_now(&log), 400);
        let hellos = log
            .lock()
            .unwrap()
            .received
            .iter()
            .filter(|m| matches!(m, HostToMcu::Hello { .. }))
            .count();
        assert!(hellos >= 1);
    });
}

#[test]
fn open_times_out_on_a_port_with_no_mcu() {
    let rt = ClockMode::Real.runtime().unwrap();
    rt.block_on(async {
        let pair = pty::open().unwrap();
        // Nobody answers on the master end.
        let port =
            tokio_serial::SerialStream::open(&tokio_serial::new(&pair.path, 115_200)).unwrap();
        let e = McuLink::open(Box::new(port), "mcu pty".into(), Clock::real())
            .await
            .unwrap_err();
        assert_eq!(e.kind(), ErrorKind::Timeout, "{e}");
        assert!(
            e.to_string()
                .contains("no Version reply to Hello within 2 s"),
            "{e}"
        );
        drop(pair);
    });
}
