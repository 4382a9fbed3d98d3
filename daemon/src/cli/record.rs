//! `rigd record`: run the motor at a target speed and record the raw streams as rig-capture/1,
//! on the simulated rig (default), a replay of a capture, or the configured hardware.

use super::CliError;
use crate::acquisition::{record, RecordPlan};
use crate::clock::{Clock, ClockMode};
use crate::rig::sim::{AmplitudeSource, SimRigConfig};
use crate::rig::{Rig, RigChoice};
use crate::shutdown::Shutdown;
use std::path::{Path, PathBuf};

/// Arguments of `rigd record`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Length of the recording, seconds.
    #[arg(long, value_name = "S")]
    pub seconds: f64,
    /// Capture file to write (rig-capture/1 JSON Lines).
    #[arg(long)]
    pub out: PathBuf,
    /// Motor speed, r/min (default: motor off); refused outside the motor's range (its speed
    /// table at `duty_max`).
    #[arg(
        long,
        default_value_t = 0.0,
        value_name = "R/MIN",
        allow_negative_numbers = true
    )]
    pub rpm: f64,
    /// Metering-wheel speed, r/min (default: wheel off).
    #[arg(long, default_value_t = 0.0, value_name = "R/MIN")]
    pub metering_rpm: f64,
    /// Which rig: `sim` (default), `replay PATH`, or `hardware` (the devices of --rig-config).
    #[arg(long, num_args = 1..=2, value_names = ["RIG", "PATH"])]
    pub rig: Vec<String>,
    /// Clock: `max` (as fast as possible), 1 (real time) or a factor. Default: max on sim and
    /// replay, real time on hardware.
    #[arg(long, allow_hyphen_values = true)]
    pub speed: Option<String>,
    /// The rig file (TOML with a `[devices]` section; needed by --rig hardware).
    #[arg(long, value_name = "RIG.toml")]
    pub rig_config: Option<PathBuf>,
    /// Deprecated spelling of --rig-config.
    #[arg(long, hide = true, value_name = "RIG.toml")]
    pub config: Option<PathBuf>,
    /// Seed of the simulated rig.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Hold the target open loop (no trimming on the measured speed).
    #[arg(long)]
    pub open_loop: bool,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
}

/// The rig file of `--rig hardware`: given, with a `[devices]` table that drives something.
fn hardware_config(path: Option<&Path>) -> Result<rig_config::RigConfig, CliError> {
    let Some(path) = path else {
        return Err(CliError::new(
            "--rig hardware needs --rig-config RIG.toml (the [devices] of the bench); to record the simulated rig use --rig sim",
        ));
    };
    let cfg = super::load_rig_config(path)?;
    if !super::declares_devices(path)? {
        return Err(CliError::new(format!(
            "{}: no [devices] section: --rig hardware has nothing real to drive (see `rigd devices --rig-config FILE`)",
            path.display()
        )));
    }
    if cfg.devices.all_simulated() {
        return Err(CliError::new(format!(
            "{}: every device in [devices] is simulated (backend sim): use --rig sim, or name the bench's backends",
            path.display()
        )));
    }
    Ok(cfg)
}

/// Which backend produced each stream, for the capture's header (`devices`).
pub fn device_backends(d: &rig_config::DevicesConfig) -> serde_json::Value {
    serde_json::json!({
        "motor": d.motor.backend.name(),
        "accelerometer": d.accelerometer.backend.name(),
        "balance": d.balance.backend.name(),
        "metering": d.metering.backend.name(),
    })
}

/// Run `rigd record`.
pub fn run(args: Args) -> Result<(), CliError> {
    let which = RigChoice::parse(&args.rig).map_err(CliError::usage)?;
    if which == RigChoice::Sim(AmplitudeSource::Treatment) {
        return Err(CliError::usage(
            "--rig sim-factorial: its amplitude comes from a campaign's treatments; rigd record runs on sim",
        ));
    }
    let rig_path = super::rig_config_path(&args.rig_config, &args.config);
    let cfg = match (&which, &rig_path) {
        (RigChoice::Hardware, p) => hardware_config(p.as_deref())?,
        (_, Some(p)) => super::load_rig_config(p)?,
        (_, None) => rig_config::RigConfig::default(),
    };
    if !(args.seconds.is_finite() && args.seconds > 0.0) {
        return Err(CliError::usage(format!(
            "--seconds {}: the recording's length must be a positive number of seconds",
            args.seconds
        )));
    }
    // Before anything opens or moves.
    crate::devices::MotorSettings::from_config(&cfg.devices.motor)
        .check_rpm(args.rpm)
        .map_err(|e| CliError::usage(format!("--rpm {e}")))?;
    let mode = match &args.speed {
        Some(s) => ClockMode::parse(s).map_err(|e| CliError::usage(format!("--{e}")))?,
        None if which == RigChoice::Hardware => ClockMode::Real,
        None => ClockMode::AsFastAsPossible,
    };
    if which == RigChoice::Hardware && mode != ClockMode::Real {
        return Err(CliError::usage(
            "--speed: real hardware runs in real time only (use --speed 1)",
        ));
    }
    let shutdown = Shutdown::listen()
        .map_err(|e| CliError::new(format!("cannot listen for SIGINT and SIGTERM: {e}")))?;
    // Simulated and replayed devices run on the paced virtual clock (see `clock`).
    let mode = match which {
        RigChoice::Hardware => mode,
        _ => mode.for_simulation(),
    };
    let rt = mode
        .runtime()
        .map_err(|e| CliError::new(format!("cannot start the runtime: {e}")))?;
    let result = rt.block_on(async {
        let clock = Clock::start(mode);
        let table = cfg.devices.motor.speed_table.clone();
        let mut rig = match &which {
            RigChoice::Sim(amplitude) => {
                let m = &cfg.devices.motor;
                let sim = SimRigConfig {
                    seed: args.seed,
                    speed_table: table,
                    duty_min: m.duty_min,
                    duty_max: m.duty_max,
                    ramp_s: m.ramp_s,
                    nominal_wheel_rpm: cfg.devices.metering.rpm.max(1e-3),
                    amplitude: *amplitude,
                    ..SimRigConfig::default()
                };
                Rig::sim(sim, clock)
            }
            RigChoice::Replay(p) => Rig::replay(
                p,
                clock,
                crate::devices::MotorSettings::from_config(&cfg.devices.motor),
            )
            .map_err(CliError::new)?,
            RigChoice::Hardware => crate::rig::hardware::build(&cfg.devices, clock, args.seed)
                .await
                .map_err(CliError::new)?,
        };
        let stop = shutdown.stop_flag();
        let mut header = serde_json::Map::new();
        if let RigChoice::Replay(p) = &which {
            header.insert(
                "replay_of".into(),
                serde_json::json!(p.display().to_string()),
            );
        }
        if which == RigChoice::Hardware {
            // The rig is the bench's; say which device of it is real.
            header.insert("devices".into(), device_backends(&cfg.devices));
        }
        let plan = RecordPlan {
            seconds: args.seconds,
            target_rpm: args.rpm,
            metering_rpm: args.metering_rpm,
            closed_loop: !args.open_loop,
            refuse_mismatch: cfg.devices.accelerometer.on_mismatch
                == rig_config::devices::OnMismatch::Refuse,
            header,
            ..RecordPlan::default()
        };
        Ok::<_, CliError>(record(&mut rig, &plan, &args.out, clock, stop).await)
    })?;
    let signal = shutdown.requested();
    let summary = match result {
        Ok(summary) => summary,
        Err(e) => {
            let stopped = if e.motor_stop_confirmed() {
                "; motor stopped"
            } else {
                ""
            };
            let message = match signal {
                Some(s) => format!("recording interrupted by {}: {e}{stopped}", s.spoken()),
                None => format!("{e}{stopped}"),
            };
            let code = signal.map_or(super::EXIT_ERROR, |s| s.exit_code());
            return Err(CliError::with_code(code, message));
        }
    };
    // `record` returned Ok: the motor's driver confirmed the stop.
    eprintln!("rigd record: motor stopped");
    if args.json {
        let text = serde_json::to_string(&summary).map_err(CliError::new)?;
        println!("{text}");
    } else {
        println!(
            "recorded     {} samples in {} chunks to {}",
            summary.samples,
            summary.chunks,
            args.out.display()
        );
        println!(
            "sensor       {} Hz, bandwidth {} Hz",
            summary.rate_hz, summary.bandwidth_hz
        );
        if let Some(a) = summary.achieved_rpm {
            println!(
                "speed        {a:.1} r/min achieved (target {}; worst {:.1} off)",
                args.rpm,
                summary.max_error_rpm.unwrap_or(0.0)
            );
        }
        if let Some(e) = summary.estimates.last() {
            if let Some(amp) = e.amplitude_mm {
                println!("amplitude    {amp:.3} mm peak (live estimate, last second)");
            }
        }
        if let Some(b) = &summary.last_balance {
            println!(
                "balance      {:.2} g ({})",
                b.mass_g,
                if b.stable { "stable" } else { "dynamic" }
            );
        }
        for g in &summary.gaps {
            println!(
                "gap          {:.3}–{:.3} s: about {} samples missing before sample {}, {} reconnect attempts: {}",
                g.from_s, g.to_s, g.missing_samples_est, g.next_index, g.reconnect_attempts, g.reason
            );
        }
        for w in &summary.warnings {
            println!("warning      {w}");
        }
        if summary.interrupted {
            println!("interrupted  by signal; capture completed up to then");
        }
    }
    match signal {
        Some(s) if summary.interrupted => Err(CliError::with_code(
            s.exit_code(),
            format!(
                "recording interrupted by {}; motor stopped; capture kept up to then in {}",
                s.spoken(),
                args.out.display()
            ),
        )),
        _ => Ok(()),
    }
}
