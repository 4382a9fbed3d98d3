//! The `[devices]` section: which backend drives each device of the rig, and its settings.
//!
//! The TOML is read into loose structs and then checked into [`DevicesConfig`], so that a wrong
//! backend name or pin gives one line naming the device and what is allowed, e.g.
//! `devices.motor: unknown backend "pwm" (expected one of: sim, rpi-pwm, mcu)`.
//!
//! ```toml
//! [devices.motor]
//! backend = "rpi-pwm"      # sim | rpi-pwm | mcu
//! pin = 18                 # GPIO with hardware PWM: 12, 18 (PWM0) or 13, 19 (PWM1)
//! frequency_hz = 20000.0
//! duty_min = 0.0
//! duty_max = 0.95
//! ramp_s = 2.0
//! speed_table = [[0.0, 0.0], [0.5, 1700.0], [0.9, 3500.0]]   # [duty, r/min], increasing
//!
//! [devices.accelerometer]
//! backend = "wt9011-serial" # sim | wt9011-serial | wt9011-ble
//! port = "/dev/ttyUSB0"
//! on_mismatch = "warn"      # warn | refuse
//!
//! [devices.balance]
//! backend = "mt-sics"       # sim | mt-sics | and | hx711 | mcu
//! port = "/dev/ttyUSB1"
//! baud = 9600
//! # hx711 and mcu (load cells) instead:
//! # calibration_g_per_count = 0.0021   # required: g per ADC count
//! # tare_counts = 0                     # ADC counts at zero load (a tare replaces it)
//! # stable_window_s = 1.0               # stability: the samples of the last second ...
//! # stable_band_g = 0.1                 # ... span at most 0.1 g (and are at least 5)
//! # spi_bus = 0                         # hx711 only: SPI bus 0 or 1
//! # gain = 128                          # hx711 only: 128 or 64 (channel A), 32 (channel B)
//!
//! [devices.metering]
//! backend = "sim"           # sim | mcu | none
//! rpm = 30.0
//!
//! [devices.mcu]
//! port = "/dev/ttyACM0"
//!
//! [devices.hopper_load_cell]  # optional: detects each load (procedure.load = "load-cell")
//! backend = "mt-sics"         # mt-sics | and | hx711 | mcu: the keys of [devices.balance]
//! port = "/dev/ttyUSB2"       # (mcu: shares [devices.mcu]; not if the balance is mcu too)
//!
//! [devices.environment]       # optional: lab temperature and RH stored with each run
//! backend = "vaisala"         # a Vaisala HMP/HMT probe polled with SEND
//! port = "/dev/ttyUSB3"
//! baud = 4800                 # factory setting
//! framing = "7E1"             # 7E1 (factory) | 8N1
//! # or a Sensirion SHT4x on Linux I2C:
//! # backend = "sht4x"
//! # i2c_bus = 1               # /dev/i2c-1
//! # address = 0x44            # 0x44 | 0x45 | 0x46
//! ```

use serde::Deserialize;

/// A configuration error: which device, what is wrong.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("devices.{device}: {detail}")]
pub struct DeviceConfigError {
    /// The device's table name (`motor`, `accelerometer`, `balance`, `metering`, `mcu`,
    /// `hopper_load_cell`, `environment`).
    pub device: String,
    /// What is wrong and what is allowed.
    pub detail: String,
}

fn err(device: &str, detail: impl Into<String>) -> DeviceConfigError {
    DeviceConfigError {
        device: device.to_string(),
        detail: detail.into(),
    }
}

/// All devices of the rig (defaults: everything simulated).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct DevicesConfig {
    /// The vibration motor.
    pub motor: MotorConfig,
    /// The accelerometer.
    pub accelerometer: AccelerometerConfig,
    /// The balance under the tray.
    pub balance: BalanceConfig,
    /// The metering-wheel drive.
    pub metering: MeteringConfig,
    /// The rig microcontroller's port, if one is used.
    pub mcu: Option<McuConfig>,
    /// A load cell under the hopper, if fitted: the campaign detects each load with it
    /// (`procedure.load = "load-cell"`). Any balance backend but `sim`.
    pub hopper_load_cell: Option<BalanceConfig>,
    /// A lab temperature and humidity sensor, if fitted: its readings are stored with each run
    /// (source `sensor`) instead of the entered values.
    pub environment: Option<EnvironmentConfig>,
}

/// The lab environment sensor (temperature and relative humidity).
#[derive(Debug, Clone, PartialEq)]
pub struct EnvironmentConfig {
    /// Which backend.
    pub backend: EnvironmentBackend,
}

/// Serial framing of a Vaisala probe.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum SerialFraming {
    /// 7 data bits, even parity, 1 stop bit (the Vaisala factory setting).
    #[default]
    SevenE1,
    /// 8 data bits, no parity, 1 stop bit.
    EightN1,
}

/// The environment sensor's backend.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum EnvironmentBackend {
    /// A Vaisala HMP/HMT series humidity and temperature probe on a serial port (RS-232/RS-485
    /// or its USB cable), polled with the `SEND` command.
    Vaisala {
        /// Port path.
        port: String,
        /// Baud rate (factory setting 4800).
        baud: u32,
        /// Data bits, parity, stop bits.
        framing: SerialFraming,
    },
    /// A Sensirion SHT40/41/45 on Linux I2C (`/dev/i2c-N`, e.g. a Raspberry Pi's bus 1).
    Sht4x {
        /// I2C bus number.
        i2c_bus: u8,
        /// 7-bit address: 0x44 (SHT4x-A), 0x45 (-B) or 0x46 (-C).
        address: u8,
    },
}

/// Motor settings common to all backends plus the backend.
#[derive(Debug, Clone, PartialEq)]
pub struct MotorConfig {
    /// Which backend.
    pub backend: MotorBackend,
    /// Lowest duty sent while running (0..=1).
    pub duty_min: f64,
    /// Highest duty ever sent (0..=1).
    pub duty_max: f64,
    /// Soft-start ramp, seconds from 0 to full duty.
    pub ramp_s: f64,
    /// Duty-to-speed table, `(duty, r/min)` with both increasing.
    pub speed_table: Vec<(f64, f64)>,
}

/// The motor's backend.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum MotorBackend {
    /// The simulated bench.
    Sim,
    /// A Raspberry Pi hardware PWM channel.
    RpiPwm {
        /// PWM channel, 0 or 1.
        channel: u8,
        /// The GPIO the channel is routed to (for messages).
        gpio: u8,
        /// PWM frequency, Hz.
        frequency_hz: f64,
    },
    /// Through the rig microcontroller (see `[devices.mcu]`).
    Mcu,
}

impl Default for MotorConfig {
    fn default() -> Self {
        Self {
            backend: MotorBackend::Sim,
            duty_min: 0.0,
            duty_max: 1.0,
            ramp_s: 2.0,
            speed_table: default_speed_table(),
        }
    }
}

/// The table of the stock 545 motor on the bench's supply: 3500 r/min at duty 0.8875 (dead band below 0.1).
pub fn default_speed_table() -> Vec<(f64, f64)> {
    vec![(0.0, 0.0), (0.1, 0.0), (1.0, 4000.0)]
}

/// What to do when the accelerometer reads back other settings than rigd wrote.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum OnMismatch {
    /// Log a warning, record what it reads, go on.
    #[default]
    Warn,
    /// Refuse to run.
    Refuse,
}

/// The accelerometer.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct AccelerometerConfig {
    /// Which backend.
    pub backend: AccelBackend,
    /// On read-back mismatch.
    pub on_mismatch: OnMismatch,
}

/// The accelerometer's backend.
#[derive(Debug, Clone, PartialEq, Default)]
#[non_exhaustive]
pub enum AccelBackend {
    /// The simulated bench.
    #[default]
    Sim,
    /// WT9011DCL over a serial port.
    Wt9011Serial {
        /// Port path.
        port: String,
        /// Baud rate (115200).
        baud: u32,
    },
    /// WT9011DCL-BT50 over BLE.
    Wt9011Ble {
        /// Advertised name prefix to match (default `WT`).
        name_prefix: String,
        /// Device address to match, if given.
        address: Option<String>,
    },
}

/// The balance.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct BalanceConfig {
    /// Which backend.
    pub backend: BalanceBackend,
}

/// The balance's backend.
#[derive(Debug, Clone, PartialEq, Default)]
#[non_exhaustive]
pub enum BalanceBackend {
    /// The simulated bench.
    #[default]
    Sim,
    /// Mettler Toledo MT-SICS over serial.
    MtSics {
        /// Port path.
        port: String,
        /// Baud rate.
        baud: u32,
    },
    /// A&D over serial.
    And {
        /// Port path.
        port: String,
        /// Baud rate.
        baud: u32,
    },
    /// HX711 load cell clocked by SPI on a Raspberry Pi.
    Hx711 {
        /// SPI bus (0 or 1).
        spi_bus: u8,
        /// Gain and channel: 128 or 64 (channel A), 32 (channel B).
        gain: u8,
        /// Calibration, tare and stability.
        load_cell: LoadCellConfig,
    },
    /// The load-cell ADC of the rig microcontroller (shares `[devices.mcu]` with the motor).
    Mcu {
        /// Calibration, tare and stability.
        load_cell: LoadCellConfig,
    },
}

/// A load cell's calibration, tare and stability criterion (backends `hx711` and `mcu`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoadCellConfig {
    /// Grams per ADC count (finite, non-zero).
    pub calibration_g_per_count: f64,
    /// ADC counts at zero load.
    pub tare_counts: i32,
    /// Stability window, s: a reading is stable when the samples of the last `stable_window_s`
    /// (at least 5) span at most `stable_band_g`.
    pub stable_window_s: f64,
    /// Largest spread of the window's masses for a stable reading, g.
    pub stable_band_g: f64,
}

/// The metering-wheel drive.
#[derive(Debug, Clone, PartialEq)]
pub struct MeteringConfig {
    /// Which backend.
    pub backend: MeteringBackend,
    /// Wheel speed during a run, r/min.
    pub rpm: f64,
}

impl Default for MeteringConfig {
    fn default() -> Self {
        Self {
            backend: MeteringBackend::Sim,
            rpm: 30.0,
        }
    }
}

/// The metering drive's backend.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[non_exhaustive]
pub enum MeteringBackend {
    /// The simulated bench.
    #[default]
    Sim,
    /// Through the rig microcontroller.
    Mcu,
    /// Not driven by rigd (set by hand; its speed is still recorded from the config).
    None,
}

impl MotorBackend {
    /// The backend's word in the TOML (`sim`, `rpi-pwm`, `mcu`).
    pub fn name(&self) -> &'static str {
        match self {
            Self::Sim => "sim",
            Self::RpiPwm { .. } => "rpi-pwm",
            Self::Mcu => "mcu",
        }
    }
}

impl AccelBackend {
    /// The backend's word in the TOML (`sim`, `wt9011-serial`, `wt9011-ble`).
    pub fn name(&self) -> &'static str {
        match self {
            Self::Sim => "sim",
            Self::Wt9011Serial { .. } => "wt9011-serial",
            Self::Wt9011Ble { .. } => "wt9011-ble",
        }
    }
}

impl BalanceBackend {
    /// The backend's word in the TOML (`sim`, `mt-sics`, `and`, `hx711`, `mcu`).
    pub fn name(&self) -> &'static str {
        match self {
            Self::Sim => "sim",
            Self::MtSics { .. } => "mt-sics",
            Self::And { .. } => "and",
            Self::Hx711 { .. } => "hx711",
            Self::Mcu { .. } => "mcu",
        }
    }
}

impl MeteringBackend {
    /// The backend's word in the TOML (`sim`, `mcu`, `none`).
    pub fn name(&self) -> &'static str {
        match self {
            Self::Sim => "sim",
            Self::Mcu => "mcu",
            Self::None => "none",
        }
    }
}

impl EnvironmentBackend {
    /// The backend's word in the TOML (`vaisala`, `sht4x`).
    pub fn name(&self) -> &'static str {
        match self {
            Self::Vaisala { .. } => "vaisala",
            Self::Sht4x { .. } => "sht4x",
        }
    }
}

impl DevicesConfig {
    /// Is every device of the run (motor, accelerometer, balance, metering drive) simulated?
    pub fn all_simulated(&self) -> bool {
        self.motor.backend == MotorBackend::Sim
            && self.accelerometer.backend == AccelBackend::Sim
            && self.balance.backend == BalanceBackend::Sim
            && self.metering.backend == MeteringBackend::Sim
    }
}

/// The rig microcontroller's link.
#[derive(Debug, Clone, PartialEq)]
pub struct McuConfig {
    /// Port path.
    pub port: String,
    /// Baud rate.
    pub baud: u32,
}

// ---- loose TOML form ----

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawDevices {
    motor: Option<RawMotor>,
    accelerometer: Option<RawAccel>,
    balance: Option<RawBalance>,
    metering: Option<RawMetering>,
    mcu: Option<RawMcu>,
    hopper_load_cell: Option<RawBalance>,
    environment: Option<RawEnvironment>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawEnvironment {
    backend: String,
    port: Option<String>,
    baud: Option<u32>,
    framing: Option<String>,
    i2c_bus: Option<i64>,
    address: Option<i64>,
}

fn check_environment(e: RawEnvironment) -> Result<EnvironmentConfig, DeviceConfigError> {
    let d = "environment";
    if e.backend != "sht4x" && (e.i2c_bus.is_some() || e.address.is_some()) {
        return Err(err(
            d,
            format!(
                "backend {}: `i2c_bus` and `address` are for backend sht4x",
                e.backend
            ),
        ));
    }
    if e.backend == "sht4x" && (e.port.is_some() || e.baud.is_some() || e.framing.is_some()) {
        return Err(err(
            d,
            "backend sht4x is on I2C: `port`, `baud` and `framing` are for backend vaisala",
        ));
    }
    let backend = match e.backend.as_str() {
        "sht4x" => {
            let i2c_bus = match e.i2c_bus.unwrap_or(1) {
                v @ 0..=255 => v as u8,
                v => return Err(err(d, format!("i2c_bus = {v}: must be 0 to 255"))),
            };
            let address = match e.address.unwrap_or(0x44) {
                a @ 0x44..=0x46 => a as u8,
                a => {
                    return Err(err(
                        d,
                        format!("address = {a:#x}: an SHT4x is at 0x44, 0x45 or 0x46"),
                    ))
                }
            };
            EnvironmentBackend::Sht4x { i2c_bus, address }
        }
        "vaisala" => {
            let port = need_port(d, &e.backend, e.port)?;
            let baud = e.baud.unwrap_or(4800);
            if !matches!(
                baud,
                300 | 600 | 1200 | 2400 | 4800 | 9600 | 19200 | 38400 | 57600 | 115200
            ) {
                return Err(err(
                    d,
                    format!(
                        "baud = {baud}: a Vaisala probe runs at 300 to 115200 baud (factory 4800)"
                    ),
                ));
            }
            let framing = match e.framing.as_deref() {
                None | Some("7E1") => SerialFraming::SevenE1,
                Some("8N1") => SerialFraming::EightN1,
                Some(other) => {
                    return Err(err(
                        d,
                        format!("framing = {other:?}: expected \"7E1\" (factory) or \"8N1\""),
                    ))
                }
            };
            EnvironmentBackend::Vaisala {
                port,
                baud,
                framing,
            }
        }
        other => return Err(unknown(d, other, &["vaisala", "sht4x"])),
    };
    Ok(EnvironmentConfig { backend })
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMotor {
    backend: String,
    pin: Option<i64>,
    channel: Option<i64>,
    frequency_hz: Option<f64>,
    duty_min: Option<f64>,
    duty_max: Option<f64>,
    ramp_s: Option<f64>,
    speed_table: Option<Vec<(f64, f64)>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawAccel {
    backend: String,
    port: Option<String>,
    baud: Option<u32>,
    name_prefix: Option<String>,
    address: Option<String>,
    on_mismatch: Option<String>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBalance {
    backend: String,
    port: Option<String>,
    baud: Option<u32>,
    spi_bus: Option<i64>,
    gain: Option<i64>,
    calibration_g_per_count: Option<f64>,
    tare_counts: Option<i32>,
    stable_window_s: Option<f64>,
    stable_band_g: Option<f64>,
}

fn check_load_cell(
    d: &str,
    backend: &str,
    b: &RawBalance,
) -> Result<LoadCellConfig, DeviceConfigError> {
    let cal = b.calibration_g_per_count.ok_or_else(|| {
        err(
            d,
            format!("backend {backend} needs `calibration_g_per_count` (g per ADC count)"),
        )
    })?;
    if !cal.is_finite() || cal == 0.0 {
        return Err(err(
            d,
            format!("calibration_g_per_count = {cal}: must be finite and non-zero"),
        ));
    }
    let window = b.stable_window_s.unwrap_or(1.0);
    if !window.is_finite() || !(0.05..=60.0).contains(&window) {
        return Err(err(
            d,
            format!("stable_window_s = {window}: must be between 0.05 and 60 s"),
        ));
    }
    let band = b.stable_band_g.unwrap_or(0.1);
    if !band.is_finite() || band <= 0.0 {
        return Err(err(
            d,
            format!("stable_band_g = {band}: must be a positive number of grams"),
        ));
    }
    Ok(LoadCellConfig {
        calibration_g_per_count: cal,
        tare_counts: b.tare_counts.unwrap_or(0),
        stable_window_s: window,
        stable_band_g: band,
    })
}

/// Check a balance table (`[devices.balance]`, or `[devices.hopper_load_cell]` when `sim_allowed`
/// is false: the simulated rig has its own hopper load cell).
fn check_balance(
    d: &str,
    b: RawBalance,
    sim_allowed: bool,
) -> Result<BalanceBackend, DeviceConfigError> {
    let backend = match b.backend.as_str() {
        "sim" if sim_allowed => BalanceBackend::Sim,
        "mt-sics" => BalanceBackend::MtSics {
            port: need_port(d, &b.backend, b.port)?,
            baud: b.baud.unwrap_or(9600),
        },
        "and" => BalanceBackend::And {
            port: need_port(d, &b.backend, b.port)?,
            baud: b.baud.unwrap_or(2400),
        },
        "hx711" => {
            let spi_bus = match b.spi_bus.unwrap_or(0) {
                v @ 0..=1 => v as u8,
                v => {
                    return Err(err(
                        d,
                        format!("spi_bus = {v}: the Pi has SPI buses 0 and 1"),
                    ))
                }
            };
            let gain = match b.gain.unwrap_or(128) {
                g @ (128 | 64 | 32) => g as u8,
                g => {
                    return Err(err(
                        d,
                        format!(
                        "gain = {g}: the HX711 has gains 128 and 64 (channel A) and 32 (channel B)"
                    ),
                    ))
                }
            };
            BalanceBackend::Hx711 {
                spi_bus,
                gain,
                load_cell: check_load_cell(d, "hx711", &b)?,
            }
        }
        "mcu" => {
            if b.spi_bus.is_some() || b.gain.is_some() {
                return Err(err(
                    d,
                    "backend mcu: `spi_bus` and `gain` belong to the MCU's firmware, not to rigd's configuration",
                ));
            }
            BalanceBackend::Mcu {
                load_cell: check_load_cell(d, "mcu", &b)?,
            }
        }
        other => {
            let allowed: &[&str] = if sim_allowed {
                &["sim", "mt-sics", "and", "hx711", "mcu"]
            } else {
                &["mt-sics", "and", "hx711", "mcu"]
            };
            return Err(unknown(d, other, allowed));
        }
    };
    Ok(backend)
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMetering {
    backend: String,
    rpm: Option<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMcu {
    port: String,
    baud: Option<u32>,
}

fn unknown(device: &str, got: &str, allowed: &[&str]) -> DeviceConfigError {
    err(
        device,
        format!(
            "unknown backend {got:?} (expected one of: {})",
            allowed.join(", ")
        ),
    )
}

fn need_port(
    device: &str,
    backend: &str,
    port: Option<String>,
) -> Result<String, DeviceConfigError> {
    match port {
        Some(p) if !p.trim().is_empty() => Ok(p),
        _ => Err(err(
            device,
            format!("backend {backend} needs `port` (e.g. \"/dev/ttyUSB0\")"),
        )),
    }
}

fn unit_interval(device: &str, key: &str, v: f64) -> Result<f64, DeviceConfigError> {
    if v.is_finite() && (0.0..=1.0).contains(&v) {
        Ok(v)
    } else {
        Err(err(device, format!("{key} = {v}: must be between 0 and 1")))
    }
}

impl RawDevices {
    pub(crate) fn check(self) -> Result<DevicesConfig, DeviceConfigError> {
        let mut out = DevicesConfig::default();
        if let Some(m) = self.motor {
            out.motor = check_motor(m)?;
        }
        if let Some(a) = self.accelerometer {
            let d = "accelerometer";
            let backend = match a.backend.as_str() {
                "sim" => AccelBackend::Sim,
                "wt9011-serial" => AccelBackend::Wt9011Serial {
                    port: need_port(d, &a.backend, a.port)?,
                    baud: a.baud.unwrap_or(115_200),
                },
                "wt9011-ble" => AccelBackend::Wt9011Ble {
                    name_prefix: a.name_prefix.unwrap_or_else(|| "WT".to_string()),
                    address: a.address,
                },
                other => return Err(unknown(d, other, &["sim", "wt9011-serial", "wt9011-ble"])),
            };
            let on_mismatch = match a.on_mismatch.as_deref() {
                None | Some("warn") => OnMismatch::Warn,
                Some("refuse") => OnMismatch::Refuse,
                Some(other) => {
                    return Err(err(
                        d,
                        format!("on_mismatch = {other:?}: expected \"warn\" or \"refuse\""),
                    ))
                }
            };
            out.accelerometer = AccelerometerConfig {
                backend,
                on_mismatch,
            };
        }
        if let Some(b) = self.balance {
            out.balance = BalanceConfig {
                backend: check_balance("balance", b, true)?,
            };
        }
        if let Some(b) = self.hopper_load_cell {
            out.hopper_load_cell = Some(BalanceConfig {
                backend: check_balance("hopper_load_cell", b, false)?,
            });
        }
        if let Some(e) = self.environment {
            out.environment = Some(check_environment(e)?);
        }
        if let Some(m) = self.metering {
            let d = "metering";
            let backend = match m.backend.as_str() {
                "sim" => MeteringBackend::Sim,
                "mcu" => MeteringBackend::Mcu,
                "none" => MeteringBackend::None,
                other => return Err(unknown(d, other, &["sim", "mcu", "none"])),
            };
            let rpm = m.rpm.unwrap_or(30.0);
            if !rpm.is_finite() || rpm < 0.0 {
                return Err(err(d, format!("rpm = {rpm}: must be 0 or positive")));
            }
            out.metering = MeteringConfig { backend, rpm };
        }
        if let Some(m) = self.mcu {
            out.mcu = Some(McuConfig {
                port: need_port("mcu", "mcu", Some(m.port))?,
                baud: m.baud.unwrap_or(115_200),
            });
        }
        let hopper = out.hopper_load_cell.as_ref().map(|h| &h.backend);
        match (&out.balance.backend, hopper) {
            (BalanceBackend::Mcu { .. }, Some(BalanceBackend::Mcu { .. })) => return Err(err(
                "hopper_load_cell",
                "backend mcu: the rig MCU has one load-cell input and [devices.balance] uses it",
            )),
            (
                BalanceBackend::Hx711 { spi_bus: a, .. },
                Some(BalanceBackend::Hx711 { spi_bus: b, .. }),
            ) if a == b => {
                return Err(err(
                    "hopper_load_cell",
                    format!(
                        "spi_bus = {b}: [devices.balance] already reads an HX711 on SPI bus {a}"
                    ),
                ))
            }
            _ => {}
        }
        let mut ports: Vec<(&str, &str)> = Vec::new();
        if let AccelBackend::Wt9011Serial { port, .. } = &out.accelerometer.backend {
            ports.push(("accelerometer", port));
        }
        if let BalanceBackend::MtSics { port, .. } | BalanceBackend::And { port, .. } =
            &out.balance.backend
        {
            ports.push(("balance", port));
        }
        if let Some(BalanceBackend::MtSics { port, .. } | BalanceBackend::And { port, .. }) = hopper
        {
            ports.push(("hopper_load_cell", port));
        }
        if let Some(EnvironmentConfig {
            backend: EnvironmentBackend::Vaisala { port, .. },
        }) = &out.environment
        {
            ports.push(("environment", port));
        }
        if let Some(m) = &out.mcu {
            ports.push(("mcu", &m.port));
        }
        for (k, (dev, port)) in ports.iter().enumerate() {
            if let Some((first, _)) = ports[..k].iter().find(|(_, p)| p == port) {
                return Err(err(
                    dev,
                    format!("port = {port:?} is already the port of devices.{first}"),
                ));
            }
        }
        let needs_mcu = out.motor.backend == MotorBackend::Mcu
            || matches!(out.balance.backend, BalanceBackend::Mcu { .. })
            || matches!(hopper, Some(BalanceBackend::Mcu { .. }))
            || out.metering.backend == MeteringBackend::Mcu;
        if needs_mcu && out.mcu.is_none() {
            return Err(err(
                "mcu",
                "a device uses backend mcu but there is no [devices.mcu] with `port`",
            ));
        }
        Ok(out)
    }
}

fn check_motor(m: RawMotor) -> Result<MotorConfig, DeviceConfigError> {
    let d = "motor";
    let backend = match m.backend.as_str() {
        "sim" => MotorBackend::Sim,
        "mcu" => MotorBackend::Mcu,
        "rpi-pwm" => {
            let (channel, gpio) = match (m.pin, m.channel) {
                (Some(pin), _) => match pin {
                    12 | 18 => (0, pin as u8),
                    13 | 19 => (1, pin as u8),
                    other => {
                        return Err(err(
                            d,
                            format!("pin = {other}: GPIO {other} has no hardware PWM (use 12 or 18 for PWM0, 13 or 19 for PWM1)"),
                        ))
                    }
                },
                (None, Some(0)) | (None, None) => (0, 18),
                (None, Some(1)) => (1, 19),
                (None, Some(c)) => return Err(err(d, format!("channel = {c}: the Pi has PWM channels 0 and 1"))),
            };
            let frequency_hz = m.frequency_hz.unwrap_or(20_000.0);
            if !frequency_hz.is_finite() || !(1.0..=1.0e6).contains(&frequency_hz) {
                return Err(err(
                    d,
                    format!("frequency_hz = {frequency_hz}: must be between 1 Hz and 1 MHz"),
                ));
            }
            MotorBackend::RpiPwm {
                channel,
                gpio,
                frequency_hz,
            }
        }
        other => return Err(unknown(d, other, &["sim", "rpi-pwm", "mcu"])),
    };
    let duty_min = unit_interval(d, "duty_min", m.duty_min.unwrap_or(0.0))?;
    let duty_max = unit_interval(d, "duty_max", m.duty_max.unwrap_or(1.0))?;
    if duty_min >= duty_max {
        return Err(err(
            d,
            format!("duty_min {duty_min} must be below duty_max {duty_max}"),
        ));
    }
    let ramp_s = m.ramp_s.unwrap_or(2.0);
    if !ramp_s.is_finite() || !(0.0..=60.0).contains(&ramp_s) {
        return Err(err(
            d,
            format!("ramp_s = {ramp_s}: must be between 0 and 60 s"),
        ));
    }
    let speed_table = m.speed_table.unwrap_or_else(default_speed_table);
    if speed_table.len() < 2 {
        return Err(err(
            d,
            "speed_table needs at least two [duty, r/min] points",
        ));
    }
    for (k, &(duty, rpm)) in speed_table.iter().enumerate() {
        unit_interval(d, "speed_table duty", duty)?;
        if !rpm.is_finite() || rpm < 0.0 {
            return Err(err(
                d,
                format!("speed_table point {k}: speed {rpm} r/min must be 0 or positive"),
            ));
        }
        if k > 0 {
            let (pd, pr) = speed_table[k - 1];
            if duty <= pd || rpm < pr {
                return Err(err(
                    d,
                    format!("speed_table point {k}: duty must increase and speed must not fall"),
                ));
            }
        }
    }
    Ok(MotorConfig {
        backend,
        duty_min,
        duty_max,
        ramp_s,
        speed_table,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check(toml_text: &str) -> Result<DevicesConfig, DeviceConfigError> {
        #[derive(Deserialize)]
        struct Top {
            devices: RawDevices,
        }
        let top: Top = toml::from_str(toml_text).map_err(|e| err("toml", e.to_string()))?;
        top.devices.check()
    }

    #[test]
    fn mcu_balance_shares_the_mcu_link_with_the_motor() {
        let c = check(
            "[devices.motor]\nbackend = \"mcu\"\n[devices.balance]\nbackend = \"mcu\"\n\
             calibration_g_per_count = 0.01\ntare_counts = 1000\nstable_band_g = 0.2\n\
             [devices.mcu]\nport = \"/dev/ttyACM0\"\n",
        )
        .unwrap();
        assert_eq!(c.motor.backend, MotorBackend::Mcu);
        assert_eq!(
            c.balance.backend,
            BalanceBackend::Mcu {
                load_cell: LoadCellConfig {
                    calibration_g_per_count: 0.01,
                    tare_counts: 1000,
                    stable_window_s: 1.0,
                    stable_band_g: 0.2,
                }
            }
        );
        assert_eq!(c.mcu.map(|m| m.baud), Some(115_200));
    }

    #[test]
    fn mcu_balance_needs_the_mcu_port_and_a_calibration() {
        let e = check("[devices.balance]\nbackend = \"mcu\"\ncalibration_g_per_count = 0.01\n")
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("devices.mcu:") && e.contains("port"), "{e}");
        let e = check("[devices.balance]\nbackend = \"mcu\"\n[devices.mcu]\nport = \"/dev/x\"\n")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("devices.balance") && e.contains("calibration_g_per_count"),
            "{e}"
        );
        let e = check(
            "[devices.balance]\nbackend = \"mcu\"\ncalibration_g_per_count = 0.01\ngain = 64\n\
             [devices.mcu]\nport = \"/dev/x\"\n",
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("gain"), "{e}");
    }

    #[test]
    fn hx711_gain_and_stability_are_checked() {
        let c = check(
            "[devices.balance]\nbackend = \"hx711\"\ncalibration_g_per_count = -0.002\ngain = 32\n\
             spi_bus = 1\nstable_window_s = 0.5\n",
        )
        .unwrap();
        match c.balance.backend {
            BalanceBackend::Hx711 {
                spi_bus,
                gain,
                load_cell,
            } => {
                assert_eq!((spi_bus, gain), (1, 32));
                assert_eq!(load_cell.calibration_g_per_count, -0.002);
                assert_eq!(load_cell.stable_window_s, 0.5);
                assert_eq!(load_cell.stable_band_g, 0.1);
                assert_eq!(load_cell.tare_counts, 0);
            }
            other => panic!("{other:?}"),
        }
        for (bad, what) in [
            ("gain = 100", "gain = 100"),
            ("spi_bus = 2", "spi_bus = 2"),
            ("stable_window_s = 0.0", "stable_window_s"),
            ("stable_band_g = -1.0", "stable_band_g"),
            ("stable_band_g = nan", "stable_band_g"),
        ] {
            let e = check(&format!(
                "[devices.balance]\nbackend = \"hx711\"\ncalibration_g_per_count = 0.01\n{bad}\n"
            ))
            .unwrap_err()
            .to_string();
            assert!(
                e.contains("devices.balance") && e.contains(what),
                "{bad}: {e}"
            );
        }
        let e = check("[devices.balance]\nbackend = \"hx711\"\ncalibration_g_per_count = 0.0\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("non-zero"), "{e}");
    }

    #[test]
    fn hopper_load_cell_takes_the_balance_schema() {
        let c =
            check("[devices.hopper_load_cell]\nbackend = \"mt-sics\"\nport = \"/dev/ttyUSB2\"\n")
                .unwrap();
        assert_eq!(
            c.hopper_load_cell.map(|h| h.backend),
            Some(BalanceBackend::MtSics {
                port: "/dev/ttyUSB2".into(),
                baud: 9600
            })
        );
        assert_eq!(c.balance.backend, BalanceBackend::Sim);
        let c = check(
            "[devices.motor]\nbackend = \"mcu\"\n[devices.hopper_load_cell]\nbackend = \"mcu\"\n\
             calibration_g_per_count = 0.05\n[devices.mcu]\nport = \"/dev/ttyACM0\"\n",
        )
        .unwrap();
        assert!(matches!(
            c.hopper_load_cell.map(|h| h.backend),
            Some(BalanceBackend::Mcu { load_cell }) if load_cell.calibration_g_per_count == 0.05
        ));
        assert!(check("[devices]\n").unwrap().hopper_load_cell.is_none());
        assert!(check("[devices]\n").unwrap().environment.is_none());
    }

    #[test]
    fn hopper_load_cell_errors_name_the_key() {
        for (text, want) in [
            ("[devices.hopper_load_cell]\nbackend = \"sim\"\n", "devices.hopper_load_cell: unknown backend \"sim\""),
            ("[devices.hopper_load_cell]\nbackend = \"and\"\n", "devices.hopper_load_cell: backend and needs `port`"),
            (
                "[devices.hopper_load_cell]\nbackend = \"hx711\"\n",
                "devices.hopper_load_cell: backend hx711 needs `calibration_g_per_count`",
            ),
            (
                "[devices.hopper_load_cell]\nbackend = \"mcu\"\ncalibration_g_per_count = 0.01\n",
                "devices.mcu: a device uses backend mcu",
            ),
            (
                "[devices.balance]\nbackend = \"mcu\"\ncalibration_g_per_count = 0.01\n\
                 [devices.hopper_load_cell]\nbackend = \"mcu\"\ncalibration_g_per_count = 0.01\n\
                 [devices.mcu]\nport = \"/dev/ttyACM0\"\n",
                "devices.hopper_load_cell: backend mcu: the rig MCU has one load-cell input",
            ),
            (
                "[devices.balance]\nbackend = \"hx711\"\ncalibration_g_per_count = 0.01\n\
                 [devices.hopper_load_cell]\nbackend = \"hx711\"\ncalibration_g_per_count = 0.01\n",
                "devices.hopper_load_cell: spi_bus = 0",
            ),
            (
                "[devices.balance]\nbackend = \"mt-sics\"\nport = \"/dev/ttyUSB1\"\n\
                 [devices.hopper_load_cell]\nbackend = \"and\"\nport = \"/dev/ttyUSB1\"\n",
                "devices.hopper_load_cell: port = \"/dev/ttyUSB1\" is already the port of devices.balance",
            ),
            (
                "[devices.hopper_load_cell]\nbackend = \"mt-sics\"\nport = \"/dev/x\"\nrate = 3\n",
                "unknown field `rate`",
            ),
        ] {
            let e = check(text).unwrap_err().to_string();
            assert!(e.contains(want), "{text}: {e}");
        }
    }

    #[test]
    fn environment_sensor_is_checked() {
        let c = check("[devices.environment]\nbackend = \"vaisala\"\nport = \"/dev/ttyUSB3\"\n")
            .unwrap();
        assert_eq!(
            c.environment.map(|e| e.backend),
            Some(EnvironmentBackend::Vaisala {
                port: "/dev/ttyUSB3".into(),
                baud: 4800,
                framing: SerialFraming::SevenE1
            })
        );
        let c = check(
            "[devices.environment]\nbackend = \"vaisala\"\nport = \"/dev/x\"\nbaud = 9600\nframing = \"8N1\"\n",
        )
        .unwrap();
        assert!(matches!(
            c.environment.map(|e| e.backend),
            Some(EnvironmentBackend::Vaisala {
                baud: 9600,
                framing: SerialFraming::EightN1,
                ..
            })
        ));
        let c = check("[devices.environment]\nbackend = \"sht4x\"\naddress = 0x45\n").unwrap();
        assert_eq!(
            c.environment.map(|e| e.backend),
            Some(EnvironmentBackend::Sht4x {
                i2c_bus: 1,
                address: 0x45
            })
        );
        for (extra, want) in [
            ("backend = \"sht4x\"\naddress = 0x40\n", "devices.environment: address = 0x40"),
            ("backend = \"sht4x\"\ni2c_bus = -1\n", "devices.environment: i2c_bus = -1"),
            ("backend = \"sht4x\"\nport = \"/dev/x\"\n", "devices.environment: backend sht4x is on I2C"),
            ("backend = \"vaisala\"\nport = \"/dev/x\"\naddress = 0x44\n", "`i2c_bus` and `address` are for backend sht4x"),
            ("backend = \"sht31\"\n", "devices.environment: unknown backend \"sht31\" (expected one of: vaisala, sht4x)"),
            ("backend = \"vaisala\"\n", "devices.environment: backend vaisala needs `port`"),
            ("backend = \"vaisala\"\nport = \" \"\n", "devices.environment: backend vaisala needs `port`"),
            ("backend = \"vaisala\"\nport = \"/dev/x\"\nbaud = 4801\n", "devices.environment: baud = 4801"),
            ("backend = \"vaisala\"\nport = \"/dev/x\"\nframing = \"8E2\"\n", "devices.environment: framing = \"8E2\""),
            (
                "backend = \"vaisala\"\nport = \"/dev/ttyACM0\"\n[devices.mcu]\nport = \"/dev/ttyACM0\"\n",
                "devices.mcu: port = \"/dev/ttyACM0\" is already the port of devices.environment",
            ),
        ] {
            let e = check(&format!("[devices.environment]\n{extra}")).unwrap_err().to_string();
            assert!(e.contains(want), "{extra}: {e}");
        }
    }
}
