//! rig-daemon: the composition root of rigd, the controller of the vibrating urea-discharge rig.
//!
//! # Layout
//! - [`accel`]: accelerometer samples as received, the one input of the analysis.
//! - [`acquisition`]: runs the devices, records rig-capture/1, closed-loop speed control.
//! - [`analysis`]: vibration frequency and amplitude from an [`accel::AccelRecord`].
//! - [`campaign`]: the campaign runner (pause, resume, abort, crash recovery, report).
//! - [`capture`]: recorded captures (rig-capture/1, raw bytes, WitMotion CSV), read and written.
//! - [`cli`]: the `rigd` command line, one module per subcommand.
//! - [`clock`]: real, N× faster and as-fast-as-possible clocks.
//! - [`devices`]: device traits and real drivers.
//! - [`procedure`]: the replicate state machine, its driver, the bench port, a simulated bench.
//! - [`rig`]: the simulated, replay and hardware rigs.
//! - [`rng`]: the seedable PRNG of every simulation (synthetic captures, the simulated rig).
//! - [`stats`]: descriptive statistics, Levene, ANOVA, Tukey, Welch, Games–Howell (`rigd stats`).
//! - [`store`]: SQLite storage of campaigns, runs and captures.
//! - [`synth`]: synthetic captures with known truth, for tests and demos.
#![forbid(unsafe_code)]

pub mod accel;
pub mod acquisition;
pub mod analysis;
pub mod campaign;
pub mod capture;
pub mod cli;
pub mod clock;
pub mod devices;
pub mod procedure;
pub mod rig;
pub mod rng;
pub mod stats;
pub mod store;
pub mod synth;
