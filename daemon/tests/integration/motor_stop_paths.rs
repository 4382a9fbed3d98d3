//! The motor stops on every exit path — normal end of a run, a device error ending it, a panic
//! unwinding through a `MotorGuard` — for the Pi's PWM backend (on a recording embedded-hal
//! `SetDutyCycle` channel, as there is no Pi in CI) and the rig-MCU backend (over the MCU
//! emulator on a PTY), each under the `MotorControl` every motor runs under. On a panic the stop
//! comes before the unwinding: the channel's stop, and the Stop the MCU took, are timed before a
//! marker dropped as the panic (held up 1 s in its hook) begins to unwind.

use async_trait::async_trait;
use rig_daemon::acquisition::{self, RecordPlan};
use rig_daemon::clock::{Clock, ClockMode};
use rig_daemon::devices::mcu::McuLink;
use rig_daemon::devices::ramp::DutyLimits;
use rig_daemon::devices::rpi_pwm::RpiPwmMotor;
use rig_daemon::devices::speed_table::SpeedTable;
use rig_daemon::devices::{
    AccelChunk, AccelInfo, AccelSettings, Accelerometer, Device, DeviceError, DeviceResult,
    ErrorKind, MotorControl, MotorGuard, MotorSettings,
};
use rig_daemon::rig::{sim, Rig};
use rig_emulators::{mcu, pty};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// What the fake PWM channel saw.
#[derive(Debug, Default)]
struct PwmLog {
    duty: f64,
    max_duty: f64,
    writes: u32,
    /// When the duty was first set to 0 after the motor had run.
    stopped_at: Option<Instant>,
    disabled: bool,
}

/// A PWM channel that records what it is set to, and is disabled when dropped (as rppal's
/// `Pwm` is).
struct FakePwm(Arc<Mutex<PwmLog>>);

/// The log's lock was poisoned.
#[derive(Debug)]
struct Poisoned;

impl embedded_hal::pwm::Error for Poisoned {
    fn kind(&self) -> embedded_hal::pwm::ErrorKind {
        embedded_hal::pwm::ErrorKind::Other
    }
}

impl embedded_hal::pwm::ErrorType for FakePwm {
    type Error = Poisoned;
}

impl embedded_hal::pwm::SetDutyCycle for FakePwm {
    fn max_duty_cycle(&self) -> u16 {
        1000
    }
    fn set_duty_cycle(&mut self, duty: u16) -> Result<(), Poisoned> {
        let mut l = self.0.lock().map_err(|_| Poisoned)?;
        l.duty = f64::from(duty) / 1000.0;
        l.max_duty = l.max_duty.max(l.duty);
        l.writes += 1;
        if duty == 0 && l.max_duty > 0.0 && l.stopped_at.is_none() {
            l.stopped_at = Some(Instant::now());
        }
        Ok(())
    }
}

impl Drop for FakePwm {
    fn drop(&mut self) {
        if let Ok(mut l) = self.0.lock() {
            l.disabled = true;
        }
    }
}

fn table() -> SpeedTable {
    SpeedTable::new(rig_config::devices::default_speed_table())
}

fn pi_motor() -> (MotorControl, Arc<Mutex<PwmLog>>) {
    let log = Arc::new(Mutex::new(PwmLog::default()));
    let driver = RpiPwmMotor::with_output(FakePwm(Arc::clone(&log)), 18);
    let settings = MotorSettings {
        table: table(),
        limits: DutyLimits::new(0.05, 0.95),
        ramp_s: 0.5,
    };
    (MotorControl::new(driver, settings), log)
}

/// The simulated accelerometer, failing with a protocol error after `ok_chunks` chunks.
struct FailingAccel {
    inner: Box<dyn Accelerometer>,
    ok_chunks: u32,
}

impl Device for FailingAccel {
    fn name(&self) -> String {
        "accelerometer that fails".into()
    }
}

#[async_trait]
impl Accelerometer for FailingAccel {
    async fn connect(&mut self) -> DeviceResult<()> {
        self.inner.connect().await
    }
    async fn configure(&mut self, w: AccelSettings) -> DeviceResult<AccelSettings> {
        self.inner.configure(w).await
    }
    async fn next_chunk(&mut self) -> DeviceResult<AccelChunk> {
        if self.ok_chunks == 0 {
            return Err(DeviceError::new(
                self.name(),
                ErrorKind::Protocol,
                "garbage on the line",
            ));
        }
        self.ok_chunks -= 1;
        self.inner.next_chunk().await
    }
    async fn info(&mut self) -> DeviceResult<AccelInfo> {
        self.inner.info().await
    }
    async fn disconnect(&mut self) -> DeviceResult<()> {
        self.inner.disconnect().await
    }
}

fn plan(seconds: f64) -> RecordPlan {
    RecordPlan {
        seconds,
        target_rpm: 3000.0,
        closed_loop: false,
        ..RecordPlan::default()
    }
}

fn sim_rig(clock: Clock, motor: MotorControl, failing_after: Option<u32>) -> Rig {
    let bench = sim::SimBench::new(sim::SimRigConfig::default(), clock);
    let (_motor, accel, balance, metering) = bench.devices();
    let accelerometer: Box<dyn Accelerometer> = match failing_after {
        Some(n) => Box::new(FailingAccel {
            inner: Box::new(accel),
            ok_chunks: n,
        }),
        None => Box::new(accel),
    };
    Rig {
        kind: "sim",
        motor,
        accelerometer,
        balance: Box::new(balance),
        metering: Box::new(metering),
        bench: Some(bench),
    }
}

#[test]
fn pi_motor_stops_at_the_normal_end_of_a_run() {
    let rt = ClockMode::AsFastAsPossible.runtime().unwrap();
    rt.block_on(async {
        let clock = Clock::start(ClockMode::AsFastAsPossible);
        let (motor, log) = pi_motor();
        let mut rig = sim_rig(clock, motor, None);
        let dir = tempfile::tempdir().unwrap();
        let (_tx, stop) = tokio::sync::watch::channel(false);
        acquisition::record(
            &mut rig,
            &plan(3.0),
            &dir.path().join("c.jsonl"),
            clock,
            stop,
        )
        .await
        .unwrap();
        let l = log.lock().unwrap();
        assert!(l.max_duty > 0.6, "the motor ran: {l:?}");
        assert_eq!(l.duty, 0.0);
        drop(l);
        drop(rig);
        assert!(log.lock().unwrap().disabled, "drop disables the channel");
    });
}

#[test]
fn pi_motor_stops_when_a_device_error_ends_the_run() {
    let rt = ClockMode::AsFastAsPossible.runtime().unwrap();
    rt.block_on(async {
        let clock = Clock::start(ClockMode::AsFastAsPossible);
        let (motor, log) = pi_motor();
        let mut rig = sim_rig(clock, motor, Some(300));
        let dir = tempfile::tempdir().unwrap();
        let (_tx, stop) = tokio::sync::watch::channel(false);
        let e = acquisition::record(
            &mut rig,
            &plan(30.0),
            &dir.path().join("c.jsonl"),
            clock,
            stop,
        )
        .await
        .unwrap_err();
        assert!(e.to_string().contains("garbage on the line"), "{e}");
        let l = log.lock().unwrap();
        assert!(l.max_duty > 0.6, "the motor ran: {l:?}");
        assert_eq!(l.duty, 0.0);
    });
}

/// The message of the panics that [`slow_panic_hook`] holds up.
const SLOW_PANIC: &str = "bug in the middle of a run (a slow panic)";

/// Make every panic with the message [`SLOW_PANIC`] block its thread for 1 s after the earlier
/// hooks, as the standard hook does with `RUST_BACKTRACE=1` while it resolves a backtrace from
/// debug info (other panics of this binary go on at once).
fn slow_panic_hook() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            previous(info);
            if info.payload().downcast_ref::<&str>() == Some(&SLOW_PANIC) {
                std::thread::sleep(Duration::from_secs(1));
            }
        }));
    });
}

/// Notes when it is dropped: declared after a `MotorGuard`, it is dropped first as a panic
/// unwinds, so it marks when the unwinding began.
struct UnwindMarker(Arc<Mutex<Option<Instant>>>);

impl Drop for UnwindMarker {
    fn drop(&mut self) {
        if let Ok(mut t) = self.0.lock() {
            *t = Some(Instant::now());
        }
    }
}

#[test]
fn pi_motor_stops_when_a_panic_unwinds_through_its_guard() {
    // The panic is held up for 1 s before it unwinds: the guard's stop must come before that.
    slow_panic_hook();
    let (mut motor, log) = pi_motor();
    let unwound = Arc::new(Mutex::new(None));
    let marker = Arc::clone(&unwound);
    let rt = ClockMode::AsFastAsPossible.runtime().unwrap();
    let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        rt.block_on(async {
            let clock = Clock::start(ClockMode::AsFastAsPossible);
            let _guard = MotorGuard::new(motor.stopper());
            motor.set_target_rpm(3000.0, &clock).await.unwrap();
            let _unwinding = UnwindMarker(marker);
            assert!(log.lock().unwrap().duty > 0.6);
            std::panic::panic_any(SLOW_PANIC);
        })
    }));
    assert!(result.is_err());
    assert_eq!(log.lock().unwrap().duty, 0.0);
    // Stopped by the guard's panic hook, the 1 s hold-up before the unwinding began.
    let stopped = log
        .lock()
        .unwrap()
        .stopped_at
        .expect("the motor was stopped");
    let unwound = unwound.lock().unwrap().expect("the panic unwound");
    assert!(
        unwound.saturating_duration_since(stopped) >= Duration::from_secs(1),
        "stopped {:?} before the unwinding",
        unwound.saturating_duration_since(stopped)
    );
    assert!(
        !log.lock().unwrap().disabled,
        "the stopper stops, drop disables"
    );
    drop(motor);
    assert!(log.lock().unwrap().disabled);
}

/// The MCU emulator on a PTY, on a thread and runtime of its own (as a real MCU is: a blocked
/// or panicking rigd worker must not hold up the emulated firmware's watchdog clock), and the
/// motor on it, opened the way the hardware rig opens the port.
async fn mcu_motor() -> (MotorControl, McuLink, Arc<Mutex<mcu::McuLog>>) {
    let log = Arc::new(Mutex::new(mcu::McuLog::default()));
    let (path_tx, path_rx) = std::sync::mpsc::channel();
    let emulator_log = Arc::clone(&log);
    std::thread::spawn(move || {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        rt.block_on(async move {
            let pty::PtyPair {
                master,
                slave_keepalive,
                path,
            } = pty::open().unwrap();
            path_tx.send(path).unwrap();
            let _keep = slave_keepalive;
            mcu::run(master, emulator_log).await;
        });
    });
    let path = path_rx.recv().unwrap();
    let link = McuLink::open_port(&path, 115_200, Clock::real())
        .await
        .unwrap();
    let settings = MotorSettings {
        table: table(),
        limits: DutyLimits::new(0.0, 1.0),
        ramp_s: 0.3,
    };
    let motor = MotorControl::new(link.motor(), settings);
    (motor, link, log)
}

fn max_duty(log: &Arc<Mutex<mcu::McuLog>>) -> u16 {
    log.lock()
        .unwrap()
        .duty_changes
        .iter()
        .map(|d| d.1)
        .max()
        .unwrap_or(0)
}

#[test]
fn mcu_motor_stops_at_the_normal_end_and_on_an_error() {
    let rt = ClockMode::Real.runtime().unwrap();
    rt.block_on(async {
        let clock = Clock::real();
        for failing in [None, Some(20)] {
            let (motor, _link, log) = mcu_motor().await;
            let mut rig = sim_rig(clock, motor, failing);
            let dir = tempfile::tempdir().unwrap();
            let (_tx, stop) = tokio::sync::watch::channel(false);
            let r = acquisition::record(
                &mut rig,
                &plan(2.0),
                &dir.path().join("c.jsonl"),
                clock,
                stop,
            )
            .await;
            assert_eq!(r.is_ok(), failing.is_none(), "{:?}", r.err());
            assert!(max_duty(&log) > 700, "the motor ran");
            // Stopped by rigd's Stop (not by the watchdog), before record returned.
            let l = log.lock().unwrap();
            assert_eq!(l.duty_now(), 0, "{failing:?}");
            assert!(l.watchdog_trips.is_empty(), "{:?}", l.watchdog_trips);
            assert!(l
                .received
                .iter()
                .any(|m| matches!(m, firmware_protocol::mcu::HostToMcu::Stop { .. })));
        }
    });
}

#[test]
fn mcu_motor_stops_when_a_panic_unwinds_through_its_guard() {
    // The panic blocks a worker of the runtime for twice the MCU's watchdog time before it
    // unwinds: the stop must not wait for the unwinding, nor for the runtime's I/O task.
    slow_panic_hook();
    let rt = ClockMode::Real.runtime().unwrap();
    rt.block_on(async {
        let (mut motor, _link, log) = mcu_motor().await;
        let unwound = Arc::new(Mutex::new(None));
        let marker = Arc::clone(&unwound);
        let task = tokio::spawn(async move {
            let _guard = MotorGuard::new(motor.stopper());
            motor.set_target_rpm(3000.0, &Clock::real()).await.unwrap();
            let _unwinding = UnwindMarker(marker);
            std::panic::panic_any(SLOW_PANIC);
        });
        let joined = task.await;
        let joined_at = Instant::now();
        assert!(joined.unwrap_err().is_panic());
        while log.lock().unwrap().duty_now() != 0 && joined_at.elapsed() < Duration::from_secs(5) {
            tokio::time::sleep(Duration::from_millis(2)).await;
        }
        assert!(max_duty(&log) > 700, "the motor ran");
        let l = log.lock().unwrap();
        assert_eq!(l.duty_now(), 0);
        // Stopped by the guard's Stop, not by the watchdog, and before the panic unwound: the
        // MCU took that Stop (on its own thread and clock) while the panic was still held up.
        assert!(l.watchdog_trips.is_empty(), "{:?}", l.watchdog_trips);
        let started = l
            .duty_changes
            .iter()
            .find(|d| d.1 > 0)
            .map(|d| d.0)
            .expect("the motor ran");
        let stop = *l
            .stops_at
            .iter()
            .find(|&&t| t > started)
            .expect("a Stop after the motor started");
        let unwound = unwound.lock().unwrap().expect("the panic unwound");
        assert!(
            stop < unwound,
            "the Stop came {:?} after the unwinding began",
            stop.saturating_duration_since(unwound)
        );
        assert!(stop < joined_at);
        assert!(l.duty_changes.contains(&(stop, 0)), "that Stop stopped it");
    });
}
