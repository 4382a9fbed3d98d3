//! rig-daemon: the composition root of rigd, the controller of the vibrating urea-discharge rig.
//!
//! # Layout
//! - [`accel`]: accelerometer samples as received, the one input of the analysis.
//! - [`analysis`]: vibration frequency and amplitude from an [`accel::AccelRecord`].
//! - [`capture`]: recorded captures (rig-capture/1, raw bytes, WitMotion CSV), read and written.
//! - [`cli`]: the `rigd` command line, one module per subcommand.
//! - [`stats`]: descriptive statistics, Levene, ANOVA, Tukey, Welch, Games–Howell (`rigd stats`).
//! - [`synth`]: synthetic captures with known truth, for tests and demos.
#![forbid(unsafe_code)]

pub mod accel;
pub mod analysis;
pub mod capture;
pub mod cli;
pub mod stats;
pub mod synth;
