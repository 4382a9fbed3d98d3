//! Device traits of the rig, one small trait per capability (as embedded-hal does), the shared
//! error type with its [`ErrorKind`], and the real drivers.
//!
//! Every device is a [`Device`] (its name); the capabilities are [`Motor`] (a duty, a stop),
//! [`Accelerometer`], [`Balance`], [`MeteringDrive`] and
//! [`environment::EnvironmentSensor`]. A motor driver runs under [`MotorControl`], which owns
//! the speed table, duty limits, soft-start ramp and closed loop for every backend. The buses
//! under the Pi's drivers are embedded-hal 1.0's (`I2c`, `SpiBus`, `SetDutyCycle`: rppal on a
//! Pi, any successor HAL, or an emulated chip in the tests); the wire formats are
//! `firmware_protocol`'s sans-IO codecs, and the drivers here own only the I/O around them.
//!
//! # Async, deliberately
//! The traits are `async` (through `async_trait`, so they can be boxed as `dyn Trait` and chosen
//! at run time from the configuration). The acquisition core and the web dashboard run on tokio,
//! the BLE stack (btleplug) is async only, and every device must be waited on together with a
//! timeout, a stop signal and the other devices: sync traits would need a thread per device and
//! could not be cancelled. Everything that takes time sleeps on a [`Clock`](crate::clock::Clock), so the simulated and
//! replay rigs run faster than real time through the same code.
//!
//! # Safety of the motor
//! [`Motor::stop`] is always safe and idempotent. [`Motor::stopper`] gives a synchronous
//! [`MotorStopper`] that works from `Drop`, a panic hook or a signal handler; [`MotorGuard`]
//! calls it when dropped and, through a panic hook, as soon as the task holding it panics (before
//! the standard hook spends its time on a backtrace), so holding a guard for the life of a run
//! stops the motor on every exit path short of SIGKILL (for that: the rig MCU's heartbeat
//! watchdog, or the systemd unit's `ExecStopPost` for the Pi backend).
//!
//! # Layout
//! - [`motor`]: [`MotorControl`], the wrapper every motor driver runs under (speed table, duty
//!   limits, ramp, closed-loop trim).
//! - [`ramp`]: duty limits and the soft-start ramp.
//! - [`speed_table`]: the duty-to-speed table of the motor.
//! - [`guard`]: [`MotorStopper`] and [`MotorGuard`], with the panic hook that fires guards early.
//! - [`rpi_pwm`]: the motor driver on a PWM channel (embedded-hal `SetDutyCycle`; rppal's
//!   hardware PWM on a Pi).
//! - [`mcu`]: the rig microcontroller (motor PWM behind a heartbeat watchdog, load-cell samples).
//! - [`mcu_balance`]: the balance on the rig MCU's load-cell samples (uses `mcu`).
//! - [`serial`]: the byte [`serial::Link`] the serial drivers speak over, and the port opener.
//! - [`witmotion`]: the WitMotion session (configure, read back, stale/lost detection, bytes to
//!   chunks) shared by both transports.
//! - [`witmotion_serial`]: the WT9011DCL over a serial port (tokio-serial).
//! - `witmotion_ble` (feature `ble`, on by default): the WT9011DCL-BT50 over BLE (btleplug).
//! - [`balance_serial`]: MT-SICS and A&D balances over a serial port.
//! - [`hx711`]: an HX711 load cell clocked by SPI (embedded-hal `SpiBus`).
//! - [`load_cell`]: calibration, tare and stability shared by the load-cell balances.
//! - [`environment`]: the lab's temperature and humidity sensor (Vaisala on serial, SHT4x on
//!   embedded-hal `I2c`).

use async_trait::async_trait;

pub mod balance_serial;
pub mod environment;
pub mod guard;
pub mod hx711;
pub mod load_cell;
pub mod mcu;
pub mod mcu_balance;
pub mod motor;
pub mod ramp;
pub mod rpi_pwm;
pub mod serial;
pub mod speed_table;
pub mod witmotion;
#[cfg(feature = "ble")]
pub mod witmotion_ble;
pub mod witmotion_serial;

pub use guard::{MotorGuard, MotorStopper, StopContext};
pub use motor::{MotorControl, MotorHold, MotorSettings};

/// What kind of failure a device reported; match on this, not on the message.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum ErrorKind {
    /// The device or its bus is not there (wrong port, not a Raspberry Pi, no adapter).
    NotPresent,
    /// An I/O error on the port or bus.
    Io,
    /// The device did not answer in time.
    Timeout,
    /// The device answered something that is not its protocol (garbage, wrong frame).
    Protocol,
    /// A setting read back differs from what was written.
    ConfigMismatch,
    /// The link dropped.
    Disconnected,
    /// No data for longer than the stale limit.
    Stale,
    /// The balance or load cell is over its range (or the motor driver reported overcurrent).
    Overload,
    /// The balance is under its range (pan removed).
    Underload,
    /// The device refused the command (MT-SICS `I`, `ES`, `ET`, `EL`).
    Refused,
    /// No stable reading came in time.
    Unstable,
    /// A value out of range was asked for (negative speed, NaN).
    InvalidArgument,
    /// The device or backend cannot do this.
    Unsupported,
    /// The device is gone for this session and is not reconnected: it stopped acknowledging
    /// (the rig MCU: no `Ack` for 3 heartbeats in a row) or its link closed. What it drives is
    /// in an unknown state (the MCU's own watchdog stops the motor); the run must abort.
    Lost,
}

/// An error from a device: which device, what kind, and a one-line detail.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{device}: {detail}")]
pub struct DeviceError {
    /// The device's name as configured, e.g. `motor backend rpi-pwm`.
    pub device: String,
    /// The kind of failure.
    pub kind: ErrorKind,
    /// What happened and what to check.
    pub detail: String,
}

impl DeviceError {
    /// A new error.
    pub fn new(device: impl Into<String>, kind: ErrorKind, detail: impl Into<String>) -> Self {
        Self {
            device: device.into(),
            kind,
            detail: detail.into(),
        }
    }

    /// The kind of failure.
    pub fn kind(&self) -> ErrorKind {
        self.kind
    }
}

/// Result of a device call.
pub type DeviceResult<T> = Result<T, DeviceError>;

/// What every device has: a name for errors and listings.
pub trait Device {
    /// The device name used in errors and listings, e.g. `motor backend mcu /dev/ttyACM0`.
    fn name(&self) -> String;
}

/// A motor driver: as small as embedded-hal's `SetDutyCycle` (set a duty, stop), plus the
/// read-back that a soft start ramps from and the synchronous stop that safety needs. The speed
/// table, duty limits, ramp and closed loop are [`MotorControl`]'s, the same for every driver.
#[async_trait]
pub trait Motor: Device + Send {
    /// Apply `duty` (0..=1) at once; a driver refuses NaN and keeps anything else inside
    /// 0..=1 (the duty limits are applied before, by [`MotorControl`]). Returns the duty now
    /// applied (the hardware's resolution may round it).
    async fn set_duty(&mut self, duty: f64) -> DeviceResult<f64>;

    /// The duty now applied (read back from the hardware, or the driver's record of it, which
    /// the stopper updates too); fails where the hardware is in an unknown state.
    async fn duty(&mut self) -> DeviceResult<f64>;

    /// Stop the motor: duty 0. Always safe, idempotent, also when never started.
    async fn stop(&mut self) -> DeviceResult<()>;

    /// A synchronous stop handle for guards, the panic hook and signal handlers.
    fn stopper(&self) -> MotorStopper;
}

/// Rate and bandwidth the accelerometer is set to, as read back from it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AccelSettings {
    /// Output rate, Hz (200 for rate code 0x0B).
    pub rate_hz: f64,
    /// Low-pass bandwidth, Hz (256 for code 0x00).
    pub bandwidth_hz: f64,
}

impl AccelSettings {
    /// What rigd asks for: 200 Hz, 256 Hz bandwidth.
    pub const RIG_DEFAULT: Self = Self {
        rate_hz: 200.0,
        bandwidth_hz: 256.0,
    };
}

/// One accelerometer sample with its index in the stream and estimated sampling time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AccelSample {
    /// Index in the stream since the first connect of the session (0, 1, 2, …); it continues
    /// across reconnects, and frames lost on the link are not counted.
    pub index: u64,
    /// Estimated sampling time, rig seconds (arrival time less the later samples of the chunk at
    /// the nominal rate).
    pub t_est_s: f64,
    /// Raw accelerometer counts, x y z (32768 = 16 g).
    pub acc_raw: [i16; 3],
}

/// One chunk as received (a notification, a serial read) with the samples decoded from it.
#[derive(Debug, Clone, PartialEq)]
pub struct AccelChunk {
    /// Arrival time, rig seconds.
    pub t_host_s: f64,
    /// The bytes as received (what the recorder writes).
    pub bytes: Vec<u8>,
    /// Samples completed by this chunk.
    pub samples: Vec<AccelSample>,
}

/// Battery, temperature and firmware of the accelerometer; `None` where the unit does not say.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct AccelInfo {
    /// Battery voltage, V.
    pub battery_v: Option<f64>,
    /// Sensor temperature, °C.
    pub temperature_c: Option<f64>,
    /// Firmware version registers, as the unit reports them.
    pub firmware: Option<String>,
}

/// The accelerometer on the hopper.
#[async_trait]
pub trait Accelerometer: Device + Send {
    /// Open the link (BLE connect, serial open).
    async fn connect(&mut self) -> DeviceResult<()>;

    /// Set rate and bandwidth, then read both back; returns what the sensor reports.
    async fn configure(&mut self, wanted: AccelSettings) -> DeviceResult<AccelSettings>;

    /// The next received chunk (waits for it).
    async fn next_chunk(&mut self) -> DeviceResult<AccelChunk>;

    /// Battery, temperature, firmware.
    async fn info(&mut self) -> DeviceResult<AccelInfo>;

    /// Close the link; harmless when not connected.
    async fn disconnect(&mut self) -> DeviceResult<()>;
}

/// One balance reading, as a balance device answers it.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct BalanceReading {
    /// When it was read, rig seconds (the [`Clock`](crate::clock::Clock) the device runs on).
    pub t_rig_s: f64,
    /// Net mass, g.
    pub mass_g: f64,
    /// Did the balance call it stable?
    pub stable: bool,
    /// The reply as received (recorded verbatim), e.g. `S S     100.00 g`.
    pub raw: String,
}

impl BalanceReading {
    /// The reading as a sample of the run record, for a rig clock whose 0 was at
    /// `epoch_unix_s`.
    pub fn sample(&self, epoch_unix_s: f64) -> BalanceSample {
        BalanceSample {
            t_unix_s: epoch_unix_s + self.t_rig_s,
            mass_g: self.mass_g,
            stable: self.stable,
        }
    }
}

/// A balance reading as the run record keeps it (the store's `balance_samples`): its time in
/// Unix seconds, mass and stability, without the reply text.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct BalanceSample {
    /// When it was read, Unix seconds (on the bench clock of the campaign).
    pub t_unix_s: f64,
    /// Mass, g.
    pub mass_g: f64,
    /// Did the balance report the reading stable?
    pub stable: bool,
}

/// The balance (or load cell) under the collection tray.
#[async_trait]
pub trait Balance: Device + Send {
    /// Zero the balance with what is on it.
    async fn tare(&mut self) -> DeviceResult<()>;

    /// A reading the balance calls stable (waits for one, within the driver's timeout).
    async fn read_stable(&mut self) -> DeviceResult<BalanceReading>;

    /// The reading now, stable or not (poll this to stream).
    async fn read(&mut self) -> DeviceResult<BalanceReading>;
}

/// The metering-wheel drive.
#[async_trait]
pub trait MeteringDrive: Device + Send {
    /// Set the wheel speed, r/min (0 = stop).
    async fn set_speed_rpm(&mut self, rpm: f64) -> DeviceResult<()>;

    /// The wheel speed now, r/min.
    async fn speed_rpm(&mut self) -> DeviceResult<f64>;
}
