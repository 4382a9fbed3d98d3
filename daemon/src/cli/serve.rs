//! `rigd serve`: the daemon. Owns the rig and the database for its lifetime, runs one campaign
//! at a time, and serves the HTTP API, the live stream and the dashboard (see
//! [`crate::service`] and `docs/api.md`).

use std::net::SocketAddr;
use std::path::PathBuf;

use super::{CliError, DbArgs};
use crate::clock::ClockMode;
use crate::rig::RigChoice;
use crate::service::{self, LogFormat, RigSpec, ServeConfig};

/// Arguments of `rigd serve`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The rig: `sim` (the simulated rig, default), `sim-factorial` (its amplitude set from
    /// each treatment), `hardware` (the devices of --rig-config, real clock) or `replay PATH`
    /// (a recorded capture: no campaigns).
    #[arg(long, num_args = 1..=2, value_names = ["RIG", "PATH"])]
    pub rig: Vec<String>,
    /// The rig file: a hardware rig's `[devices]`; on the simulated rig its `[devices.motor]`,
    /// metering speed and `[twin]` (what the twin alongside a campaign runs with).
    #[arg(long, value_name = "RIG.toml")]
    pub rig_config: Option<PathBuf>,
    /// The database.
    #[command(flatten)]
    pub db: DbArgs,
    /// Address to listen on; port 0 picks a free port. Off loopback, reads need the token too.
    #[arg(long, default_value = "127.0.0.1:8080", value_name = "ADDR:PORT")]
    pub listen: SocketAddr,
    /// The API token file (made at the first start, mode 0600; default `<db stem>.token`
    /// beside the database).
    #[arg(long, value_name = "PATH")]
    pub token_file: Option<PathBuf>,
    /// Reads need the token on loopback too.
    #[arg(long)]
    pub read_token: bool,
    /// Simulated rig: virtual clock speed, `max` or a factor (N × real time).
    #[arg(long, default_value = "1", value_parser = ClockMode::parse)]
    pub speed: ClockMode,
    /// Simulated rig: the operator confirms each load on the dashboard (as on the real bench)
    /// instead of the simulation loading the hopper itself.
    #[arg(long)]
    pub confirm_load: bool,
    /// Log lines on standard error: `human` or `json` (filter with RUST_LOG).
    #[arg(long, value_enum, default_value_t = LogFormat::Human)]
    pub log_format: LogFormat,
}

/// Run `rigd serve`.
pub fn run(args: Args) -> Result<(), CliError> {
    service::logging::init(args.log_format);
    let choice = RigChoice::parse(&args.rig).map_err(CliError::new)?;
    if choice == RigChoice::Hardware && args.speed != ClockMode::Real {
        return Err(CliError::new(
            "--speed: real hardware runs in real time only (leave --speed out)",
        ));
    }
    let speed = match choice {
        RigChoice::Hardware => ClockMode::Real,
        _ => args.speed,
    };
    let rig = RigSpec::new(choice, args.rig_config.as_deref(), speed, args.confirm_load)
        .map_err(CliError::new)?;
    service::run(ServeConfig {
        rig,
        db: args.db.path()?,
        listen: args.listen,
        token_file: args.token_file,
        read_token: args.read_token,
    })
    .map_err(CliError::new)
}

#[cfg(test)]
mod tests {
    use clap::Parser;

    use crate::cli::{Cli, Command};

    /// The systemd unit shipped beside the daemon.
    const UNIT: &str = include_str!("../../systemd/rigd.service");

    /// The value of `key=` in the unit (the last one, as systemd reads it).
    fn setting(key: &str) -> Option<&'static str> {
        UNIT.lines()
            .filter_map(|l| l.strip_prefix(key)?.strip_prefix('='))
            .next_back()
    }

    #[test]
    fn the_systemd_unit_runs_rigd_serve_with_arguments_it_accepts_and_keeps_its_safety_nets() {
        let exec = setting("ExecStart").expect("ExecStart");
        let words: Vec<&str> = exec.split_whitespace().collect();
        assert!(words[0].ends_with("/rigd"), "{exec}");
        let cli = Cli::try_parse_from(words).unwrap_or_else(|e| panic!("{exec}: {e}"));
        let Command::Serve(args) = cli.command else {
            panic!("the unit runs {exec}, not rigd serve");
        };
        assert_eq!(args.rig, ["hardware"]);
        assert!(args.rig_config.is_some());
        assert!(
            args.listen.ip().is_loopback(),
            "loopback unless the operator opens it"
        );
        // The PWM is disabled after the process, whatever ended it.
        let post = setting("ExecStopPost").expect("ExecStopPost");
        assert!(
            post.contains("duty_cycle") && post.contains("enable"),
            "{post}"
        );
        // SIGTERM, with more time than rigd takes to stop.
        assert_eq!(setting("KillSignal"), Some("SIGTERM"));
        let timeout_s: f64 = setting("TimeoutStopSec")
            .and_then(|s| s.parse().ok())
            .unwrap();
        assert!(timeout_s <= 5.0);
        assert!(crate::service::EXIT_WITHIN.as_secs_f64() < timeout_s);
        // Restarts on failure only, and limited.
        assert_eq!(setting("Restart"), Some("on-failure"));
        assert!(setting("StartLimitBurst").is_some());
    }
}
