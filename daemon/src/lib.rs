//! rig-daemon: the composition root of rigd, the controller of the vibrating urea-discharge rig.
//!
//! # Layout
//! - [`accel`]: accelerometer samples as received, the one input of the analysis.
//! - [`cli`]: the `rigd` command line, one module per subcommand.
#![forbid(unsafe_code)]

pub mod accel;
pub mod cli;
