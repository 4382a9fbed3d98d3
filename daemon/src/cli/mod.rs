//! The `rigd` command line: one module per subcommand, each with its clap arguments and a `run`;
//! argument groups that several subcommands share ([`DbArgs`]) live here.

use clap::{Parser, Subcommand};
use std::path::PathBuf;

pub mod analyze;
pub mod campaign;
pub mod devices;
pub mod export;
pub mod record;
pub mod runs;
pub mod serve;
pub mod sim;
pub mod stats;
pub mod synth;

/// rigd: controller daemon for the vibrating urea-discharge test rig.
#[derive(Debug, Parser)]
#[command(name = "rigd", version, about, long_about = None)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Estimate vibration frequency and amplitude from a recorded accelerometer capture.
    Analyze(analyze::Args),
    /// Generate a synthetic accelerometer capture with known truth.
    Synth(synth::Args),
    /// Descriptive statistics, Levene, ANOVA, Tukey and friends on discharge masses.
    Stats(stats::Args),
    /// The DEM digital twin.
    Sim(sim::Args),
    /// Run a replicate campaign (default: the study's 3 treatments × 20) and manage stored ones.
    Campaign(Box<campaign::Args>),
    /// List stored runs, or show one.
    Runs(runs::Args),
    /// Export a campaign's runs as tidy CSV or JSON.
    Export(export::Args),
    /// List and probe the configured rig devices.
    Devices(devices::Args),
    /// Run the motor and record the raw streams to a rig-capture/1 file.
    Record(record::Args),
    /// The daemon: own the rig and the database, serve the HTTP API and the dashboard.
    Serve(serve::Args),
}

/// The database option.
#[derive(Debug, Clone, clap::Args)]
pub struct DbArgs {
    /// Database file (default: $XDG_DATA_HOME/rigd/rigd.sqlite).
    #[arg(long, value_name = "PATH")]
    pub db: Option<PathBuf>,
}

impl DbArgs {
    /// The database path to use.
    pub fn path(&self) -> Result<PathBuf, CliError> {
        match &self.db {
            Some(p) => Ok(p.clone()),
            None => crate::store::default_db_path().map_err(CliError::new),
        }
    }
}

/// An error for the user: printed as one line, exit code 1 (2 for usage errors, from clap).
#[derive(Debug)]
pub struct CliError(pub String);

impl std::fmt::Display for CliError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for CliError {}

impl CliError {
    /// An error from anything displayable.
    pub fn new(message: impl std::fmt::Display) -> Self {
        Self(message.to_string())
    }
}

/// Run the parsed command line.
pub fn run(cli: Cli) -> Result<(), CliError> {
    match cli.command {
        Command::Analyze(args) => analyze::run(args),
        Command::Synth(args) => synth::run(args),
        Command::Stats(args) => stats::run(args),
        Command::Sim(args) => sim::run(args),
        Command::Campaign(args) => campaign::run(*args),
        Command::Runs(args) => runs::run(args),
        Command::Export(args) => export::run(args),
        Command::Devices(args) => devices::run(args),
        Command::Record(args) => record::run(args),
        Command::Serve(args) => serve::run(args),
    }
}
