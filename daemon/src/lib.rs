//! rig-daemon: the composition root of rigd, the controller of the vibrating urea-discharge rig.
//!
//! # Layout
//! - [`accel`]: accelerometer samples as received, the one input of the analysis.
//! - [`analysis`]: vibration frequency and amplitude from an [`accel::AccelRecord`].
//! - [`capture`]: recorded captures (rig-capture/1, raw bytes, WitMotion CSV), read and written.
//! - [`campaign`]: the campaign runner (pause, resume, abort, crash recovery, report).
//! - [`cli`]: the `rigd` command line, one module per subcommand.
//! - [`procedure`]: the replicate state machine, its driver, the bench port, a simulated bench.
//! - [`store`]: SQLite storage of campaigns, runs and captures.
//! - [`synth`]: synthetic captures with known truth, for tests and demos.
#![forbid(unsafe_code)]

pub mod accel;
pub mod analysis;
pub mod campaign;
pub mod capture;
pub mod cli;
pub mod procedure;
pub mod store;
pub mod synth;
