//! rig-daemon: the composition root of rigd, the controller of the vibrating urea-discharge rig.
//!
//! Two library crates of the workspace hold what needs nothing of the daemon: [`rig_analysis`]
//! (`daemon/analysis/`: accelerometer records, the vibration analysis, synthetic captures) and
//! [`rig_stats`] (`daemon/stats/`: the statistics of `rigd stats` and the campaign reports).
//! The daemon depends on them, never the reverse.
//!
//! # Layout
//! - [`acquisition`]: runs the devices, records rig-capture/1, closed-loop speed control.
//! - [`campaign`]: the campaign runner (pause, resume, abort, crash recovery, report).
//! - [`capture`]: recorded captures (rig-capture/1, raw bytes, WitMotion CSV), read and written,
//!   and analysed with the gaps their events report ([`capture::analyze_capture`]).
//! - [`cli`]: the `rigd` command line, one module per subcommand.
//! - [`clock`]: real, N× faster and as-fast-as-possible clocks.
//! - [`devices`]: device traits and real drivers.
//! - [`procedure`]: the replicate state machine, its driver, the bench port, a simulated bench.
//! - [`rig`]: the simulated, replay and hardware rigs.
//! - [`rng`]: the seedable PRNG of the daemon's simulations (the simulated rigs, emulators).
//! - [`service`]: `rigd serve`, the daemon: the rig and the store owned for its lifetime, one
//!   campaign at a time, the HTTP API and dashboard of [`rig_web`] implemented.
//! - [`shutdown`]: the one shutdown path (SIGINT, SIGTERM) of every process that drives the rig.
//! - [`store`]: SQLite storage of campaigns, runs and captures.
#![forbid(unsafe_code)]

pub mod acquisition;
pub mod campaign;
pub mod capture;
pub mod cli;
pub mod clock;
pub mod devices;
pub mod procedure;
pub mod rig;
pub mod rng;
pub mod service;
pub mod shutdown;
pub mod store;
