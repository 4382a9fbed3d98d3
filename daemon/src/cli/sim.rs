//! `rigd sim` (not yet implemented).

use super::CliError;

/// Arguments of `rigd sim`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Run `rigd sim`.
pub fn run(_args: Args) -> Result<(), CliError> {
    Err(CliError::new("rigd sim: not implemented yet"))
}
