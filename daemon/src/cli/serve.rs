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
    /// Hardware rig: the rig file (TOML with the bench's [devices]).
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
