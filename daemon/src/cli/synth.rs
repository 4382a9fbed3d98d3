//! `rigd synth` (not yet implemented).

use super::CliError;

/// Arguments of `rigd synth`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Run `rigd synth`.
pub fn run(_args: Args) -> Result<(), CliError> {
    Err(CliError::new("rigd synth: not implemented yet"))
}
