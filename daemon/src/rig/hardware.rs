//! The hardware rig: builds each device from the `[devices]` configuration. Devices whose
//! backend is `sim` come from one simulated bench, so a half-real bench (say a real balance and
//! a simulated motor) works too.
//!
//! [`build_with_lab`] opens the lab instruments too ([`LabDevices`]: the hopper load cell, any
//! balance backend but `sim`, and the temperature/humidity sensor), for the campaign bench and
//! `rigd devices`.
//!
//! # The MCU interlock
//! The motor and the balance may share one rig-MCU link (backend `mcu`). When any device uses
//! it, the accelerometer is wrapped in [`McuInterlock`]: its stream fails, with the MCU's own
//! typed error, as soon as the MCU is lost ([`ErrorKind::Lost`]: no `Ack` for 3 heartbeats, port
//! closed) or reports that it stopped the motor itself (watchdog, overcurrent). The accelerometer
//! stream is what every run (`acquisition`, the campaign bench) waits on, and a stream error of
//! these kinds is fatal there, so the run aborts, stops the motor and reports it, whatever the
//! motor was doing.

use super::sim::{SimBench, SimRigConfig};
use super::Rig;
use crate::clock::Clock;
use crate::devices::balance_serial::{Dialect, SerialBalance};
use crate::devices::environment::{EnvironmentSensor, Sht4x, VaisalaSerial};
use crate::devices::hx711::{self, Gain};
use crate::devices::load_cell::{Calibration, Stability};
use crate::devices::mcu::McuLink;
use crate::devices::mcu_balance::McuBalance;
use crate::devices::rpi_pwm::RpiPwmMotor;
use crate::devices::witmotion_serial::Wt9011Serial;
use crate::devices::{
    AccelChunk, AccelInfo, AccelSettings, Accelerometer, Balance, Device, DeviceError,
    DeviceResult, ErrorKind, MeteringDrive, MotorControl, MotorSettings,
};
use rig_config::devices::{
    AccelBackend, BalanceBackend, EnvironmentBackend, EnvironmentConfig, LoadCellConfig,
    MeteringBackend, MotorBackend,
};
use rig_config::DevicesConfig;

fn not_yet(device: &str, what: &str) -> DeviceError {
    DeviceError::new(
        device,
        ErrorKind::Unsupported,
        format!("{what} is not available in this build of rigd yet"),
    )
}

/// The lab's extra instruments of a hardware rig (`[devices.hopper_load_cell]`,
/// `[devices.environment]`), which the campaign bench uses and `rigd record` does not.
#[derive(Default)]
pub struct LabDevices {
    /// The hopper load cell, read as a balance (g), if configured.
    pub hopper_load_cell: Option<Box<dyn Balance>>,
    /// The lab temperature and humidity sensor, if configured.
    pub environment: Option<Box<dyn EnvironmentSensor>>,
}

impl std::fmt::Debug for LabDevices {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LabDevices")
            .field(
                "hopper_load_cell",
                &self.hopper_load_cell.as_ref().map(|b| b.name()),
            )
            .field("environment", &self.environment.as_ref().map(|e| e.name()))
            .finish()
    }
}

/// Build the rig the configuration describes. Fails with the first device that cannot be opened.
pub async fn build(cfg: &DevicesConfig, clock: Clock, seed: u64) -> DeviceResult<Rig> {
    Ok(build_inner(cfg, clock, seed, false).await?.0)
}

/// Build the rig and open its lab instruments too (the hopper load cell shares the MCU link
/// with the motor when both use backend `mcu`). Fails with the first device that cannot be
/// opened.
pub async fn build_with_lab(
    cfg: &DevicesConfig,
    clock: Clock,
    seed: u64,
) -> DeviceResult<(Rig, LabDevices)> {
    build_inner(cfg, clock, seed, true).await
}

/// Open a balance backend; `None` for `sim`.
fn open_balance(
    what: &str,
    backend: &BalanceBackend,
    mcu: &Option<McuLink>,
    clock: Clock,
) -> DeviceResult<Option<Box<dyn Balance>>> {
    let b: Box<dyn Balance> = match backend {
        BalanceBackend::MtSics { port, baud } => {
            Box::new(SerialBalance::open(Dialect::MtSics, port, *baud, clock)?)
        }
        BalanceBackend::And { port, baud } => {
            Box::new(SerialBalance::open(Dialect::And, port, *baud, clock)?)
        }
        BalanceBackend::Hx711 {
            spi_bus,
            gain,
            load_cell,
        } => {
            let gain = Gain::from_factor(*gain).ok_or_else(|| {
                DeviceError::new(
                    hx711::NAME,
                    ErrorKind::InvalidArgument,
                    format!("{what}: gain {gain}: expected 128, 64 or 32"),
                )
            })?;
            let (cal, stab) = load_cell_settings(load_cell);
            Box::new(hx711::open(*spi_bus, gain, cal, stab, clock)?)
        }
        BalanceBackend::Mcu { load_cell } => match mcu {
            Some(link) => {
                let (cal, stab) = load_cell_settings(load_cell);
                Box::new(McuBalance::on_link(link.clone(), cal, stab))
            }
            None => {
                return Err(DeviceError::new(
                    format!("{what} backend mcu"),
                    ErrorKind::NotPresent,
                    "no [devices.mcu] port configured",
                ))
            }
        },
        _ => return Ok(None),
    };
    Ok(Some(b))
}

/// Open the environment sensor's backend.
fn open_environment(
    cfg: &EnvironmentConfig,
    clock: Clock,
) -> DeviceResult<Box<dyn EnvironmentSensor>> {
    match &cfg.backend {
        EnvironmentBackend::Vaisala {
            port,
            baud,
            framing,
        } => Ok(Box::new(VaisalaSerial::open(port, *baud, *framing, clock)?)),
        EnvironmentBackend::Sht4x { i2c_bus, address } => {
            Ok(Box::new(Sht4x::open(*i2c_bus, *address, clock)?))
        }
        _ => Err(not_yet("environment", "this environment backend")),
    }
}

async fn build_inner(
    cfg: &DevicesConfig,
    clock: Clock,
    seed: u64,
    with_lab: bool,
) -> DeviceResult<(Rig, LabDevices)> {
    let hopper = cfg
        .hopper_load_cell
        .as_ref()
        .filter(|_| with_lab)
        .map(|h| &h.backend);
    let uses_mcu = cfg.motor.backend == MotorBackend::Mcu
        || matches!(cfg.balance.backend, BalanceBackend::Mcu { .. })
        || matches!(hopper, Some(BalanceBackend::Mcu { .. }));
    let mcu = match &cfg.mcu {
        Some(m) if uses_mcu => Some(McuLink::open_port(&m.port, m.baud, clock).await?),
        _ => None,
    };
    let m = &cfg.motor;
    let sim_cfg = SimRigConfig {
        seed,
        speed_table: m.speed_table.clone(),
        duty_min: m.duty_min,
        duty_max: m.duty_max,
        ramp_s: m.ramp_s,
        nominal_wheel_rpm: cfg.metering.rpm.max(1e-3),
        ..SimRigConfig::default()
    };
    let bench = SimBench::new(sim_cfg, clock);
    let (sm, sa, sb, sw) = bench.devices();
    let mut uses_sim = false;
    let settings = MotorSettings::from_config(m);
    let motor = match &m.backend {
        MotorBackend::RpiPwm {
            channel,
            gpio,
            frequency_hz,
        } => MotorControl::new(RpiPwmMotor::open(*channel, *gpio, *frequency_hz)?, settings),
        MotorBackend::Mcu => match &mcu {
            Some(link) => MotorControl::new(link.motor(), settings),
            None => {
                return Err(DeviceError::new(
                    "motor backend mcu",
                    ErrorKind::NotPresent,
                    "no [devices.mcu] port configured",
                ))
            }
        },
        _ => {
            uses_sim = true;
            sm
        }
    };
    let accelerometer: Box<dyn Accelerometer> = match &cfg.accelerometer.backend {
        AccelBackend::Wt9011Serial { port, baud } => {
            Box::new(Wt9011Serial::new(port, *baud, clock))
        }
        #[cfg(feature = "ble")]
        AccelBackend::Wt9011Ble {
            name_prefix,
            address,
        } => Box::new(crate::devices::witmotion_ble::Wt9011Ble::new(
            name_prefix,
            address.as_deref(),
            clock,
        )),
        #[cfg(not(feature = "ble"))]
        AccelBackend::Wt9011Ble { .. } => {
            return Err(not_yet(
                "accelerometer backend wt9011-ble",
                "BLE (build with feature `ble`)",
            ))
        }
        _ => {
            uses_sim = true;
            Box::new(sa)
        }
    };
    let balance: Box<dyn Balance> =
        match open_balance("balance", &cfg.balance.backend, &mcu, clock)? {
            Some(b) => b,
            None => {
                uses_sim = true;
                Box::new(sb)
            }
        };
    let metering: Box<dyn MeteringDrive> = match cfg.metering.backend {
        MeteringBackend::Mcu => {
            return Err(not_yet(
                "metering backend mcu",
                "metering through the MCU (not in MCU protocol version 1)",
            ))
        }
        MeteringBackend::None => Box::new(ManualMetering { rpm: 0.0 }),
        _ => {
            uses_sim = true;
            Box::new(sw)
        }
    };
    let accelerometer: Box<dyn Accelerometer> = match &mcu {
        Some(link) => Box::new(McuInterlock {
            inner: accelerometer,
            link: link.clone(),
        }),
        None => accelerometer,
    };
    let mut lab = LabDevices::default();
    if let Some(h) = hopper {
        lab.hopper_load_cell = open_balance("hopper_load_cell", h, &mcu, clock)?;
    }
    if let Some(e) = cfg.environment.as_ref().filter(|_| with_lab) {
        lab.environment = Some(open_environment(e, clock)?);
    }
    let rig = Rig {
        kind: "hardware",
        motor,
        accelerometer,
        balance,
        metering,
        bench: uses_sim.then_some(bench),
    };
    Ok((rig, lab))
}

/// rig-config's load-cell settings as the driver's.
fn load_cell_settings(c: &LoadCellConfig) -> (Calibration, Stability) {
    (
        Calibration {
            g_per_count: c.calibration_g_per_count,
            tare_counts: f64::from(c.tare_counts),
        },
        Stability {
            window_s: c.stable_window_s,
            band_g: c.stable_band_g,
            ..Stability::default()
        },
    )
}

/// The accelerometer of a rig with an MCU: each call fails with the MCU's error once the MCU is
/// lost or has stopped the motor on its own (see the module docs).
pub struct McuInterlock {
    /// The accelerometer.
    pub inner: Box<dyn Accelerometer>,
    /// The MCU link to watch.
    pub link: McuLink,
}

impl Device for McuInterlock {
    fn name(&self) -> String {
        self.inner.name()
    }
}

#[async_trait::async_trait]
impl Accelerometer for McuInterlock {
    async fn connect(&mut self) -> DeviceResult<()> {
        self.link.health()?;
        self.inner.connect().await
    }
    async fn configure(&mut self, wanted: AccelSettings) -> DeviceResult<AccelSettings> {
        self.link.health()?;
        self.inner.configure(wanted).await
    }
    async fn next_chunk(&mut self) -> DeviceResult<AccelChunk> {
        self.link.health()?;
        tokio::select! {
            biased;
            e = self.link.failed() => Err(e),
            r = self.inner.next_chunk() => r,
        }
    }
    async fn info(&mut self) -> DeviceResult<AccelInfo> {
        self.inner.info().await
    }
    async fn disconnect(&mut self) -> DeviceResult<()> {
        self.inner.disconnect().await
    }
}

/// A metering wheel that rigd does not drive (set by hand): it keeps the speed it is told, so the
/// run record still holds it.
#[derive(Debug)]
pub struct ManualMetering {
    rpm: f64,
}

impl Device for ManualMetering {
    fn name(&self) -> String {
        "metering backend none (set by hand)".into()
    }
}

#[async_trait::async_trait]
impl MeteringDrive for ManualMetering {
    async fn set_speed_rpm(&mut self, rpm: f64) -> DeviceResult<()> {
        self.rpm = rpm;
        Ok(())
    }
    async fn speed_rpm(&mut self) -> DeviceResult<f64> {
        Ok(self.rpm)
    }
}
