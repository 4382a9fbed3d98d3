//! Support for the workspace-level end-to-end tests: finding (and if need be building) the
//! `rigd` binary and running it.
#![forbid(unsafe_code)]

use std::path::PathBuf;
use std::process::{Command, Output};
use std::sync::OnceLock;

/// Path of the `rigd` binary of this workspace, built on first use if missing.
pub fn rigd_path() -> PathBuf {
    static PATH: OnceLock<PathBuf> = OnceLock::new();
    PATH.get_or_init(|| {
        let workspace = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .parent()
            .map(PathBuf::from)
            .unwrap_or_else(|| PathBuf::from("."));
        let target = std::env::var_os("CARGO_TARGET_DIR")
            .map(PathBuf::from)
            .unwrap_or_else(|| workspace.join("target"));
        let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
        let status = Command::new(cargo)
            .args(["build", "--quiet", "-p", "rig-daemon", "--bin", "rigd"])
            .current_dir(&workspace)
            .status()
            .expect("cargo runs");
        assert!(status.success(), "building rigd failed");
        target.join("debug").join("rigd")
    })
    .clone()
}

/// Run `rigd` with `args` and collect its output.
pub fn rigd(args: &[&str]) -> Output {
    Command::new(rigd_path())
        .args(args)
        .output()
        .expect("rigd starts")
}
