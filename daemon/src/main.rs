//! The `rigd` binary: parses the command line and hands it to [`rig_daemon::cli`]; prints an
//! error as one line `rigd: …` and exits with its status (see the README's exit statuses).

use clap::error::ErrorKind;
use clap::Parser;
use std::process::ExitCode;

/// The exit status after a broken pipe (128 + SIGPIPE), what `rigd runs | head` expects.
const EXIT_BROKEN_PIPE: i32 = 141;

/// A closed standard output (`rigd runs | head`) ends the process quietly: the standard
/// library's print macros panic on it, and this hook turns that panic into a plain exit (after
/// the motor guard's own hook, installed later, has stopped any motor; see
/// `rig_daemon::devices::guard`).
fn quiet_broken_pipe() {
    let previous = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let text = info
            .payload()
            .downcast_ref::<String>()
            .map(String::as_str)
            .or_else(|| info.payload().downcast_ref::<&str>().copied())
            .unwrap_or("");
        if text.contains("failed printing to stdout") && text.contains("Broken pipe") {
            std::process::exit(EXIT_BROKEN_PIPE);
        }
        previous(info);
    }));
}

fn main() -> ExitCode {
    quiet_broken_pipe();
    let cli = match rig_daemon::cli::Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => {
            match e.kind() {
                // A value the flag cannot take: one line saying what is allowed.
                ErrorKind::ValueValidation | ErrorKind::InvalidValue => {
                    let rendered = e.to_string();
                    let line = rendered
                        .lines()
                        .next()
                        .unwrap_or("")
                        .trim_start_matches("error: ");
                    eprintln!("rigd: {line}");
                    return ExitCode::from(rig_daemon::cli::EXIT_USAGE);
                }
                _ => e.exit(),
            }
        }
    };
    match rig_daemon::cli::run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("rigd: {e}");
            ExitCode::from(e.code())
        }
    }
}
