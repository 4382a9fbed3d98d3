//! `rigd devices`: list the configured devices and, with `--probe`, open and question each one.

use super::CliError;
use crate::clock::Clock;
use crate::devices::AccelSettings;
use rig_config::devices::{AccelBackend, BalanceBackend, EnvironmentBackend, MotorBackend};
use std::path::PathBuf;

/// Arguments of `rigd devices`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The rig file (TOML with a `[devices]` section); default: everything simulated.
    #[arg(long, value_name = "RIG.toml")]
    pub rig_config: Option<PathBuf>,
    /// Deprecated spelling of --rig-config.
    #[arg(long, hide = true, value_name = "RIG.toml")]
    pub config: Option<PathBuf>,
    /// Open each device and read from it.
    #[arg(long)]
    pub probe: bool,
}

/// Run `rigd devices`.
pub fn run(args: Args) -> Result<(), CliError> {
    let path = super::rig_config_path(&args.rig_config, &args.config);
    let cfg = match &path {
        Some(p) => {
            let cfg = super::load_rig_config(p)?;
            if !super::declares_devices(p)? {
                println!(
                    "{}: no [devices] section: every device is simulated (add [devices.motor], [devices.accelerometer], … for the bench; see docs/hardware.md)",
                    p.display()
                );
            }
            cfg
        }
        None => {
            println!("no --rig-config: every device is simulated");
            rig_config::RigConfig::default()
        }
    };
    let d = &cfg.devices;
    let m = crate::devices::MotorSettings::from_config(&d.motor);
    println!(
        "motor          {}; 0 to {:.0} r/min (duty {:.2}–{:.2}, ramp {:.1} s)",
        motor(&d.motor.backend),
        m.max_rpm(),
        d.motor.duty_min,
        d.motor.duty_max,
        d.motor.ramp_s
    );
    println!("accelerometer  {}", accelerometer(&d.accelerometer.backend));
    println!("balance        {}", balance(&d.balance.backend));
    println!(
        "metering       {} at {} r/min",
        d.metering.backend.name(),
        d.metering.rpm
    );
    if let Some(m) = &d.mcu {
        println!("mcu            {} at {} baud", m.port, m.baud);
    }
    match &d.hopper_load_cell {
        Some(h) => println!("hopper cell    {}", balance(&h.backend)),
        None => println!("hopper cell    none (loads are confirmed by the operator)"),
    }
    match &d.environment {
        Some(e) => println!("environment    {}", environment(&e.backend)),
        None => println!("environment    none (temperature and RH are entered)"),
    }
    if !args.probe {
        return Ok(());
    }
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| CliError::new(format!("cannot start the runtime: {e}")))?;
    rt.block_on(async {
        let clock = Clock::real();
        let (mut rig, mut lab) = crate::rig::hardware::build_with_lab(d, clock, 1)
            .await
            .map_err(CliError::new)?;
        let mut failures = Vec::new();
        match rig.motor.stop().await {
            Ok(()) => println!("probe motor          ok: {} (stopped)", rig.motor.name()),
            Err(e) => failures.push(e.to_string()),
        }
        let a = &mut rig.accelerometer;
        let accel = async {
            a.connect().await?;
            let s = a.configure(AccelSettings::RIG_DEFAULT).await?;
            let info = a.info().await?;
            let _ = a.disconnect().await;
            Ok::<_, crate::devices::DeviceError>((s, info))
        };
        match accel.await {
            Ok((s, info)) => println!(
                "probe accelerometer  ok: {} Hz, bandwidth {} Hz, battery {}, temperature {}, firmware {}",
                s.rate_hz,
                s.bandwidth_hz,
                info.battery_v.map_or("not reported".into(), |v| format!("{v:.2} V")),
                info.temperature_c.map_or("not reported".into(), |t| format!("{t:.1} °C")),
                info.firmware.unwrap_or_else(|| "not reported".into())
            ),
            Err(e) => failures.push(e.to_string()),
        }
        match rig.balance.read().await {
            Ok(r) => println!("probe balance        ok: {:.2} g ({})", r.mass_g, if r.stable { "stable" } else { "dynamic" }),
            Err(e) => failures.push(e.to_string()),
        }
        match rig.metering.speed_rpm().await {
            Ok(r) => println!("probe metering       ok: {r} r/min"),
            Err(e) => failures.push(e.to_string()),
        }
        if let Some(cell) = lab.hopper_load_cell.as_mut() {
            match cell.read().await {
                Ok(r) => println!(
                    "probe hopper cell    ok: {:.2} g ({}): {}",
                    r.mass_g,
                    if r.stable { "stable" } else { "dynamic" },
                    cell.name()
                ),
                Err(e) => failures.push(e.to_string()),
            }
        }
        if let Some(sensor) = lab.environment.as_mut() {
            match sensor.read().await {
                Ok(r) => println!(
                    "probe environment    ok: {:.1} °C, {:.1} % RH: {}",
                    r.temperature_c,
                    r.rh_percent,
                    sensor.name()
                ),
                Err(e) => failures.push(e.to_string()),
            }
        }
        if failures.is_empty() {
            Ok(())
        } else {
            Err(CliError::new(failures.join("; ")))
        }
    })
}

/// A motor backend in words: `rpi-pwm on GPIO 18 (PWM channel 0) at 20000 Hz`.
fn motor(b: &MotorBackend) -> String {
    match b {
        MotorBackend::RpiPwm {
            channel,
            gpio,
            frequency_hz,
        } => format!("rpi-pwm on GPIO {gpio} (PWM channel {channel}) at {frequency_hz} Hz"),
        MotorBackend::Mcu => "mcu (through the rig microcontroller, [devices.mcu])".into(),
        other => other.name().to_string(),
    }
}

/// An accelerometer backend in words.
fn accelerometer(b: &AccelBackend) -> String {
    match b {
        AccelBackend::Wt9011Serial { port, baud } => {
            format!("wt9011-serial on {port} at {baud} baud")
        }
        AccelBackend::Wt9011Ble {
            name_prefix,
            address,
        } => match address {
            Some(a) => format!("wt9011-ble at address {a}"),
            None => format!("wt9011-ble, the first named {name_prefix}*"),
        },
        other => other.name().to_string(),
    }
}

/// A balance (or hopper load cell) backend in words.
fn balance(b: &BalanceBackend) -> String {
    match b {
        BalanceBackend::MtSics { port, baud } | BalanceBackend::And { port, baud } => {
            format!("{} on {port} at {baud} baud", b.name())
        }
        BalanceBackend::Hx711 {
            spi_bus,
            gain,
            load_cell,
        } => format!(
            "hx711 on SPI bus {spi_bus}, gain {gain}, {} g per count",
            load_cell.calibration_g_per_count
        ),
        BalanceBackend::Mcu { load_cell } => format!(
            "mcu load cell, {} g per count",
            load_cell.calibration_g_per_count
        ),
        other => other.name().to_string(),
    }
}

/// An environment sensor backend in words.
fn environment(b: &EnvironmentBackend) -> String {
    match b {
        EnvironmentBackend::Vaisala { port, baud, .. } => {
            format!("vaisala on {port} at {baud} baud")
        }
        EnvironmentBackend::Sht4x { i2c_bus, address } => {
            format!("sht4x on I2C bus {i2c_bus} at address {address:#04x}")
        }
        other => other.name().to_string(),
    }
}
