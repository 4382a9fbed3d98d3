//! Device emulators for rigd's tests: each speaks its device's protocol on one end of a byte
//! link (a PTY pair in the tests) or behind the embedded-hal bus trait its driver takes, so that
//! the *real* drivers of `rig_daemon::devices` are what the tests exercise.
//!
//! A dev-only crate: rig-daemon has it as a dev-dependency, so the production `rigd` does not
//! link it. It speaks through `firmware-protocol`'s codecs, makes its motion with rig-analysis'
//! generator, and never depends on rig-daemon (no cycle): what it needs of the daemon's world is
//! passed in (a clock as a function, say).
//!
//! # Layout
//! - [`wt9011`]: the WT9011DCL on serial: answers `FF AA` commands (rate, bandwidth, register
//!   reads) and streams `55 61` frames of a programmed vibration (from `rig_analysis::synth`'s
//!   stream, the workspace's one generator) at a programmed true rate, with programmable link
//!   drops and stalls.
//! - [`balance`]: MT-SICS and A&D balances with programmable mass, stability, overload and
//!   refusals.
//! - [`mcu`]: the rig microcontroller, running `firmware_protocol::mcu::McuModel` (so enforcing
//!   the 500 ms heartbeat watchdog) on its own wall clock, with load-cell samples of a
//!   programmable mass and injectable faults (no `Ack`, silence, ADC not ready).
//! - [`hx711`]: an HX711 chip as an embedded-hal `SpiBus`, bit by bit.
//! - [`sht4x`]: a Sensirion SHT4x as an embedded-hal `I2c` bus.
//! - [`vaisala`]: a Vaisala HMP/HMT probe answering `SEND` on a byte link.
//! - [`pty`]: PTY pairs whose far end has a path that a driver (or a rigd process) can open.

pub mod balance;
pub mod hx711;
pub mod mcu;
pub mod pty;
pub mod sht4x;
pub mod vaisala;
pub mod wt9011;

/// The emulators' one random generator, the workspace's SplitMix64.
pub(crate) use rig_config::rng::SplitMix64;
