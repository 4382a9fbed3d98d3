//! `rigd devices`: list the configured devices and, with `--probe`, open and question each one.

use super::CliError;
use crate::clock::Clock;
use crate::devices::AccelSettings;
use std::path::PathBuf;

/// Arguments of `rigd devices`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Rig configuration (TOML with a `[devices]` section); default: everything simulated.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Open each device and read from it.
    #[arg(long)]
    pub probe: bool,
}

/// Run `rigd devices`.
pub fn run(args: Args) -> Result<(), CliError> {
    let cfg = match &args.config {
        Some(p) => rig_config::RigConfig::load(p).map_err(CliError::new)?,
        None => rig_config::RigConfig::default(),
    };
    let d = &cfg.devices;
    println!("motor          {:?}", d.motor.backend);
    println!("accelerometer  {:?}", d.accelerometer.backend);
    println!("balance        {:?}", d.balance.backend);
    println!(
        "metering       {:?} at {} r/min",
        d.metering.backend, d.metering.rpm
    );
    if let Some(m) = &d.mcu {
        println!("mcu            {} at {} baud", m.port, m.baud);
    }
    match &d.hopper_load_cell {
        Some(h) => println!("hopper cell    {:?}", h.backend),
        None => println!("hopper cell    none (loads are confirmed by the operator)"),
    }
    match &d.environment {
        Some(e) => println!("environment    {:?}", e.backend),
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
                "probe accelerometer  ok: {} Hz, bandwidth {} Hz, battery {:?} V, {:?} °C, firmware {}",
                s.rate_hz,
                s.bandwidth_hz,
                info.battery_v,
                info.temperature_c,
                info.firmware.unwrap_or_default()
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
