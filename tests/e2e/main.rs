//! The workspace's end-to-end tests, one binary of rig-daemon (its `[[test]] e2e`, so Cargo builds
//! `rigd` first and names it in `CARGO_BIN_EXE_rigd`): the built `rigd` as a user runs it —
//! `analyze`, `synth`, `record`, `devices`, `campaign` (an injected arch too), `stats` — on the
//! simulated rig, the committed example capture and the fixtures in `tests/fixtures/`. Each
//! module opens with what it proves; `support` is the daemon's test support
//! (`daemon/tests/support/`).

#[path = "../../daemon/tests/support/mod.rs"]
mod support;

mod analyze_bad_input;
mod analyze_example;
mod analyze_synth_roundtrip;
mod arch_alarm;
mod campaign;
mod cli_walkthrough;
mod hw_cli;
mod record_analyze;
mod record_paced;
mod stats_cli;
mod synth_cli;
