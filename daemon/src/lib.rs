//! rig-daemon: the composition root of rigd, the controller of the vibrating urea-discharge rig.
//!
//! # Layout
//! - [`cli`]: the `rigd` command line, one module per subcommand.
#![forbid(unsafe_code)]

pub mod cli;
