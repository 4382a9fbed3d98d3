//! The `rigd` binary: parses the command line and hands it to [`rig_daemon::cli`].

use clap::Parser;
use std::process::ExitCode;

fn main() -> ExitCode {
    let cli = rig_daemon::cli::Cli::parse();
    match rig_daemon::cli::run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("rigd: {e}");
            ExitCode::FAILURE
        }
    }
}
