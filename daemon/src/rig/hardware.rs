//! The hardware rig: builds each device from the `[devices]` configuration. Devices whose
//! backend is `sim` come from one simulated bench, so a half-real bench (say a real balance and
//! a simulated motor) works too.

use super::sim::{SimBench, SimConfig};
use super::Rig;
use crate::clock::Clock;
use crate::devices::balance_serial::{Protocol, SerialBalance};
use crate::devices::hx711::Hx711;
use crate::devices::mcu::McuLink;
use crate::devices::rpi_pwm::RpiPwmMotor;
use crate::devices::speed_table::SpeedTable;
use crate::devices::witmotion_serial::Wt9011Serial;
use crate::devices::{
    Accelerometer, Balance, DeviceError, DeviceResult, ErrorKind, MeteringDrive, Motor,
};
use rig_config::devices::{AccelBackend, BalanceBackend, MeteringBackend, MotorBackend};
use rig_config::DevicesConfig;

fn not_yet(device: &str, what: &str) -> DeviceError {
    DeviceError::new(
        device,
        ErrorKind::Unsupported,
        format!("{what} is not available in this build of rigd yet"),
    )
}

/// Build the rig the configuration describes. Fails with the first device that cannot be opened.
pub async fn build(cfg: &DevicesConfig, clock: Clock, seed: u64) -> DeviceResult<Rig> {
    let mcu = match &cfg.mcu {
        Some(m) if cfg.motor.backend == MotorBackend::Mcu => {
            Some(McuLink::open_port(&m.port, m.baud, clock).await?)
        }
        _ => None,
    };
    let m = &cfg.motor;
    let sim_cfg = SimConfig {
        seed,
        speed_table: m.speed_table.clone(),
        duty_min: m.duty_min,
        duty_max: m.duty_max,
        ramp_s: m.ramp_s,
        nominal_wheel_rpm: cfg.metering.rpm.max(1e-3),
        ..SimConfig::default()
    };
    let bench = SimBench::new(sim_cfg, clock);
    let (sm, sa, sb, sw) = bench.devices();
    let mut uses_sim = false;
    let motor: Box<dyn Motor> = match &m.backend {
        MotorBackend::RpiPwm {
            channel,
            gpio,
            frequency_hz,
        } => Box::new(RpiPwmMotor::open(
            *channel,
            *gpio,
            *frequency_hz,
            m.duty_min,
            m.duty_max,
            m.ramp_s,
            SpeedTable::new(m.speed_table.clone()),
        )?),
        MotorBackend::Mcu => match &mcu {
            Some(link) => Box::new(link.motor(
                m.duty_min,
                m.duty_max,
                m.ramp_s,
                SpeedTable::new(m.speed_table.clone()),
            )),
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
            Box::new(sm)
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
    let balance: Box<dyn Balance> = match &cfg.balance.backend {
        BalanceBackend::MtSics { port, baud } => {
            Box::new(SerialBalance::open(Protocol::MtSics, port, *baud, clock)?)
        }
        BalanceBackend::And { port, baud } => {
            Box::new(SerialBalance::open(Protocol::And, port, *baud, clock)?)
        }
        BalanceBackend::Hx711 {
            spi_bus,
            calibration_g_per_count,
            tare_counts,
        } => Box::new(Hx711::open(
            *spi_bus,
            *calibration_g_per_count,
            *tare_counts,
            clock,
        )?),
        BalanceBackend::Mcu => {
            return Err(not_yet("balance backend mcu", "the MCU load-cell balance"))
        }
        _ => {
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
    Ok(Rig {
        kind: "hardware",
        motor,
        accelerometer,
        balance,
        metering,
        bench: uses_sim.then_some(bench),
    })
}

/// A metering wheel that rigd does not drive (set by hand): it keeps the speed it is told, so the
/// run record still holds it.
#[derive(Debug)]
pub struct ManualMetering {
    rpm: f64,
}

#[async_trait::async_trait]
impl MeteringDrive for ManualMetering {
    fn name(&self) -> String {
        "metering backend none (set by hand)".into()
    }
    async fn set_speed_rpm(&mut self, rpm: f64) -> DeviceResult<()> {
        self.rpm = rpm;
        Ok(())
    }
    async fn speed_rpm(&mut self) -> DeviceResult<f64> {
        Ok(self.rpm)
    }
}
