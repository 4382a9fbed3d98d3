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
//!
//! [devices.metering]
//! backend = "sim"           # sim | mcu | none
//! rpm = 30.0
//!
//! [devices.mcu]
//! port = "/dev/ttyACM0"
//! ```

use serde::Deserialize;

/// A configuration error: which device, what is wrong.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("devices.{device}: {detail}")]
pub struct DeviceConfigError {
    /// The device's table name (`motor`, `accelerometer`, `balance`, `metering`, `mcu`).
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
        /// Grams per ADC count.
        calibration_g_per_count: f64,
        /// ADC counts at zero load.
        tare_counts: i32,
    },
    /// The load-cell ADC of the rig microcontroller.
    Mcu,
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
    calibration_g_per_count: Option<f64>,
    tare_counts: Option<i32>,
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
            let d = "balance";
            let backend = match b.backend.as_str() {
                "sim" => BalanceBackend::Sim,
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
                    let cal = b.calibration_g_per_count.ok_or_else(|| {
                        err(
                            d,
                            "backend hx711 needs `calibration_g_per_count` (g per ADC count)",
                        )
                    })?;
                    if !cal.is_finite() || cal == 0.0 {
                        return Err(err(
                            d,
                            format!("calibration_g_per_count = {cal}: must be finite and non-zero"),
                        ));
                    }
                    BalanceBackend::Hx711 {
                        spi_bus,
                        calibration_g_per_count: cal,
                        tare_counts: b.tare_counts.unwrap_or(0),
                    }
                }
                "mcu" => BalanceBackend::Mcu,
                other => {
                    return Err(unknown(
                        d,
                        other,
                        &["sim", "mt-sics", "and", "hx711", "mcu"],
                    ))
                }
            };
            out.balance = BalanceConfig { backend };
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
        let needs_mcu = out.motor.backend == MotorBackend::Mcu
            || out.balance.backend == BalanceBackend::Mcu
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
