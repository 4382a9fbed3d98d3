//! The built `rigd` (Cargo builds it for this package's integration tests and names it in
//! `CARGO_BIN_EXE_rigd`), scratch folders, and the workspace's fixtures.

use std::path::PathBuf;
use std::process::{Command, Output};

/// Path of the `rigd` binary under test.
pub const RIGD: &str = env!("CARGO_BIN_EXE_rigd");

/// A rig file with a CI-size twin: a 30 mm slice of the hopper holding 20 g, 0.2 s of metering
/// on one thread, each treatment's prediction after its first valid run.
pub const CI_TWIN_RIG: &str = "\
[twin.prediction]
slice_width_mm = 30.0
charge_g = 20.0
duration_s = 0.2
settle_max_s = 0.2
threads = 1
first_runs = 1
";

/// Run `rigd` with `args` (stdin closed) and collect its output.
pub fn rigd(args: &[&str]) -> Output {
    Command::new(RIGD)
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("{RIGD} does not start: {e}"))
}

/// Output bytes as text.
pub fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// A fresh scratch folder named after `tag`, removed when dropped.
pub fn temp_dir(tag: &str) -> tempfile::TempDir {
    tempfile::Builder::new()
        .prefix(&format!("rigd-{tag}-"))
        .tempdir()
        .unwrap_or_else(|e| panic!("no scratch folder for {tag}: {e}"))
}

/// A file of the workspace, by its path from the workspace's root (`tests/fixtures/...`).
pub fn workspace_file(path: &str) -> PathBuf {
    // This package is `daemon/`, one below the root.
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/..")).join(path)
}
