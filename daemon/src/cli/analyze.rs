//! `rigd analyze` (not yet implemented).

use super::CliError;

/// Arguments of `rigd analyze`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Run `rigd analyze`.
pub fn run(_args: Args) -> Result<(), CliError> {
    Err(CliError::new("rigd analyze: not implemented yet"))
}
