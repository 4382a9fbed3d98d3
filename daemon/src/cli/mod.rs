//! The `rigd` command line: one module per subcommand, each with its clap arguments and a `run`;
//! argument groups that several subcommands share ([`DbArgs`]) live here, and the exit statuses
//! ([`CliError::code`]: 0 done, 1 an error, 2 usage, 3 completed with a treatment lacking valid
//! runs, 130 / 143 stopped by SIGINT / SIGTERM).

use clap::{Parser, Subcommand};
use std::path::PathBuf;

pub mod analyze;
pub mod calibrate;
pub mod campaign;
pub mod devices;
pub mod export;
pub mod record;
pub mod runs;
pub mod serve;
pub mod sim;
pub mod stats;
pub mod synth;
pub mod twin;

/// What `rigd --help` opens with: the two commands to start with.
const START_HERE: &str = "\
rigd: controller daemon for the vibrating urea-discharge test rig.

Start with:
  rigd campaign --rig sim --seed 42 --db lab.sqlite   the study's 3 x 20 campaign on the simulated rig
  rigd devices --rig-config RIG.toml --probe          check the bench's devices before a real campaign";

/// rigd: controller daemon for the vibrating urea-discharge test rig.
#[derive(Debug, Parser)]
#[command(name = "rigd", version, about, long_about = START_HERE)]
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
    /// Calibrate the twin's contacts: designs, virtual tests, fits, optimisation, checks.
    Calibrate(calibrate::Args),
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
    /// The digital twin of the bench: predictions, the JKR case, LIGGGHTS decks.
    Twin(twin::Args),
}

/// The database option.
#[derive(Debug, Clone, clap::Args)]
pub struct DbArgs {
    /// Database file (default: $XDG_DATA_HOME/rigd/rigd.sqlite).
    #[arg(long, value_name = "PATH")]
    pub db: Option<PathBuf>,
}

impl DbArgs {
    /// The database path to use (it may not exist yet: a new campaign creates it). A path that
    /// is a folder is refused.
    pub fn path(&self) -> Result<PathBuf, CliError> {
        let path = match &self.db {
            Some(p) => p.clone(),
            None => crate::store::default_db_path().map_err(CliError::new)?,
        };
        if path.is_dir() {
            return Err(CliError::new(format!(
                "--db {}: is a folder; give the database file (e.g. --db {})",
                path.display(),
                path.join("rigd.sqlite").display()
            )));
        }
        Ok(path)
    }

    /// The path of a database that must exist already (commands that read one): a missing one
    /// says to run `rigd campaign` first or to give `--db`.
    pub fn existing(&self) -> Result<PathBuf, CliError> {
        let path = self.path()?;
        if !path.exists() {
            let hint = if self.db.is_some() {
                "check the path, or run `rigd campaign --db PATH` first to create it"
            } else {
                "run `rigd campaign` first, or give --db PATH"
            };
            return Err(CliError::new(format!(
                "database {} does not exist: {hint}",
                path.display()
            )));
        }
        Ok(path)
    }
}

/// Check that campaign `id` is in the database: `no campaign 7 in lab.sqlite (campaigns: 1,
/// 2)` otherwise.
pub fn known_campaign(store: &crate::store::Store, id: i64) -> Result<(), CliError> {
    let campaigns = store.campaigns().map_err(CliError::new)?;
    if campaigns.iter().any(|c| c.id == id) {
        return Ok(());
    }
    let mut ids: Vec<i64> = campaigns.iter().map(|c| c.id).collect();
    ids.sort_unstable();
    let known = if ids.is_empty() {
        "none yet: run `rigd campaign` first".to_string()
    } else {
        format!(
            "campaigns: {}",
            ids.iter()
                .map(i64::to_string)
                .collect::<Vec<_>>()
                .join(", ")
        )
    };
    Err(CliError::new(format!(
        "no campaign {id} in {} ({known})",
        store.path().display()
    )))
}

/// Exit status: done.
pub const EXIT_OK: u8 = 0;
/// Exit status: an error (one line on stderr).
pub const EXIT_ERROR: u8 = 1;
/// Exit status: a malformed command line (clap's).
pub const EXIT_USAGE: u8 = 2;
/// Exit status: a campaign completed, but a treatment has no valid run.
pub const EXIT_TREATMENT_WITHOUT_VALID_RUNS: u8 = 3;

/// How a command ends when it does not end well: one line for the user and the exit status
/// ([`EXIT_ERROR`] unless said otherwise).
#[derive(Debug)]
pub struct CliError {
    message: String,
    code: u8,
}

impl std::fmt::Display for CliError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.message)
    }
}

impl std::error::Error for CliError {}

impl CliError {
    /// An error from anything displayable (exit status [`EXIT_ERROR`]).
    pub fn new(message: impl std::fmt::Display) -> Self {
        Self {
            message: message.to_string(),
            code: EXIT_ERROR,
        }
    }

    /// An ending with another exit status (a usage error, an interrupted run, a treatment
    /// without valid runs).
    pub fn with_code(code: u8, message: impl std::fmt::Display) -> Self {
        Self {
            message: message.to_string(),
            code,
        }
    }

    /// A usage error: a value the command line cannot take (exit status [`EXIT_USAGE`]).
    pub fn usage(message: impl std::fmt::Display) -> Self {
        Self::with_code(EXIT_USAGE, message)
    }

    /// The exit status.
    pub fn code(&self) -> u8 {
        self.code
    }
}

/// Say once that a flag is deprecated and what replaces it (`--config` → `--rig-config`).
pub fn deprecated(old: &str, new: &str) {
    eprintln!("rigd: warning: {old} is deprecated and goes in the next release; use {new}");
}

/// The rig file of a command: `--rig-config`, or the deprecated `--config` (with a warning).
pub fn rig_config_path(rig_config: &Option<PathBuf>, config: &Option<PathBuf>) -> Option<PathBuf> {
    match (rig_config, config) {
        (Some(p), _) => Some(p.clone()),
        (None, Some(p)) => {
            deprecated("--config", "--rig-config");
            Some(p.clone())
        }
        (None, None) => None,
    }
}

/// Read a rig file (`--rig-config`): its `[devices]`, with errors naming the file and the key.
pub fn load_rig_config(path: &std::path::Path) -> Result<rig_config::RigConfig, CliError> {
    rig_config::RigConfig::load(path).map_err(CliError::new)
}

/// Does the rig file at `path` have a `[devices]` table?
pub fn declares_devices(path: &std::path::Path) -> Result<bool, CliError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| CliError::new(format!("{}: {e}", path.display())))?;
    let table: toml::Table = toml::from_str(&text).map_err(|e| {
        CliError::new(format!(
            "{}: {}",
            path.display(),
            rig_config::toml_error_line(&e, &text)
        ))
    })?;
    Ok(table.contains_key("devices"))
}

/// Run the parsed command line.
pub fn run(cli: Cli) -> Result<(), CliError> {
    match cli.command {
        Command::Analyze(args) => analyze::run(args),
        Command::Synth(args) => synth::run(args),
        Command::Stats(args) => stats::run(args),
        Command::Sim(args) => sim::run(args),
        Command::Calibrate(args) => calibrate::run(args),
        Command::Campaign(args) => campaign::run(*args),
        Command::Runs(args) => runs::run(args),
        Command::Export(args) => export::run(args),
        Command::Devices(args) => devices::run(args),
        Command::Record(args) => record::run(args),
        Command::Serve(args) => serve::run(args),
        Command::Twin(args) => twin::run(args),
    }
}
