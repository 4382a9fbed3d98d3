//! `rigd record`: run the motor at a target speed and record the raw streams as rig-capture/1,
//! on the simulated rig (default), a replay of a capture, or the configured hardware.

use super::CliError;
use crate::acquisition::{record, RecordPlan};
use crate::clock::{Clock, ClockMode};
use crate::rig::sim::{AmplitudeSource, SimRigConfig};
use crate::rig::{Rig, RigChoice};
use std::path::PathBuf;

/// Arguments of `rigd record`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Length of the recording, seconds.
    #[arg(long)]
    pub seconds: f64,
    /// Capture file to write (rig-capture/1 JSON Lines).
    #[arg(long)]
    pub out: PathBuf,
    /// Motor speed, r/min (default: motor off).
    #[arg(long, default_value_t = 0.0)]
    pub rpm: f64,
    /// Metering-wheel speed, r/min (default: wheel off).
    #[arg(long, default_value_t = 0.0)]
    pub metering_rpm: f64,
    /// Which rig: `sim` (default), `replay PATH`, or `hardware` (the devices of --config).
    #[arg(long, num_args = 1..=2, value_names = ["RIG", "PATH"])]
    pub rig: Vec<String>,
    /// Clock: `max` (as fast as possible), 1 (real time) or a factor. Default: max on sim and
    /// replay, real time on hardware.
    #[arg(long)]
    pub speed: Option<String>,
    /// Rig configuration (TOML with a `[devices]` section).
    #[arg(long)]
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

/// Run `rigd record`.
pub fn run(args: Args) -> Result<(), CliError> {
    let which = RigChoice::parse(&args.rig).map_err(CliError::new)?;
    if which == RigChoice::Sim(AmplitudeSource::Treatment) {
        return Err(CliError::new(
            "--rig sim-factorial: its amplitude comes from a campaign's treatments; rigd record runs on sim",
        ));
    }
    let cfg = match &args.config {
        Some(p) => rig_config::RigConfig::load(p).map_err(CliError::new)?,
        None => rig_config::RigConfig::default(),
    };
    let mode = match &args.speed {
        Some(s) => ClockMode::parse(s).map_err(CliError::new)?,
        None if which == RigChoice::Hardware => ClockMode::Real,
        None => ClockMode::AsFastAsPossible,
    };
    if which == RigChoice::Hardware && mode != ClockMode::Real {
        return Err(CliError::new(
            "--speed: real hardware runs in real time only (use --speed 1)",
        ));
    }
    // Simulated and replayed devices run on the paced virtual clock (see `clock`).
    let mode = match which {
        RigChoice::Hardware => mode,
        _ => mode.for_simulation(),
    };
    let rt = mode
        .runtime()
        .map_err(|e| CliError::new(format!("cannot start the runtime: {e}")))?;
    let summary = rt.block_on(async {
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
        let (tx, rx) = tokio::sync::watch::channel(false);
        tokio::spawn(async move {
            wait_for_signal().await;
            let _ = tx.send(true);
        });
        let mut header = serde_json::Map::new();
        if let RigChoice::Replay(p) = &which {
            header.insert(
                "replay_of".into(),
                serde_json::json!(p.display().to_string()),
            );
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
        record(&mut rig, &plan, &args.out, clock, rx)
            .await
            .map_err(CliError::new)
    })?;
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
    Ok(())
}

/// Resolves on Ctrl-C or SIGTERM.
pub async fn wait_for_signal() {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{signal, SignalKind};
        match signal(SignalKind::terminate()) {
            Ok(mut term) => {
                tokio::select! {
                    _ = tokio::signal::ctrl_c() => {}
                    _ = term.recv() => {}
                }
            }
            Err(_) => {
                let _ = tokio::signal::ctrl_c().await;
            }
        }
    }
    #[cfg(not(unix))]
    {
        let _ = tokio::signal::ctrl_c().await;
    }
}
