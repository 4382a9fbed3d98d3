//! `rigd stats` (not yet implemented).

use super::CliError;

/// Arguments of `rigd stats`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Run `rigd stats`.
pub fn run(_args: Args) -> Result<(), CliError> {
    Err(CliError::new("rigd stats: not implemented yet"))
}
