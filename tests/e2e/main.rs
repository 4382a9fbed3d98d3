//! The workspace's end-to-end tests, one binary of rig-daemon (its `[[test]] e2e`, so Cargo builds
//! `rigd` first and names it in `CARGO_BIN_EXE_rigd`): the built `rigd` as a user runs it —
//! `analyze`, `synth`, `record`, `devices`, `campaign` (with `--twin`, an injected arch too),
//! `stats`, `calibrate`, and `serve` (its API over HTTP, its dashboard in headless Chromium) — on
//! the simulated rig, the committed example capture and the fixtures in `tests/fixtures/`. Each
//! module opens with what it proves; `support` is the daemon's test support
//! (`daemon/tests/support/`).

#[path = "../../daemon/tests/support/mod.rs"]
mod support;

mod analyze_bad_input;
mod analyze_example;
mod analyze_layouts;
mod analyze_synth_roundtrip;
mod arch_alarm;
mod calibrate;
mod campaign;
mod campaign_twin;
mod cli_walkthrough;
mod hw_cli;
mod record_analyze;
mod record_paced;
mod serve_access;
mod serve_api;
mod serve_browser;
mod serve_live;
mod serve_operator;
mod serve_replay;
mod serve_signals;
mod serve_twin;
mod stats_cli;
mod synth_cli;
