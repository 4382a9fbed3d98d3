//! Device emulators: each speaks its device's protocol on one end of a byte link (a PTY pair in
//! the tests), so that the *real* drivers in [`crate::devices`] are what the tests exercise.
//!
//! - [`wt9011`]: the WT9011DCL on serial: answers `FF AA` commands (rate, bandwidth, register
//!   reads) and streams `55 61` frames of a programmed motion at a programmed true rate, with
//!   programmable link drops and stalls.
//! - [`balance`]: MT-SICS and A&D balances with programmable mass, stability, overload and
//!   refusals.
//! - [`mcu`]: the rig microcontroller, running `firmware_protocol::mcu::McuModel` (so enforcing
//!   the 500 ms heartbeat watchdog) on its own wall clock, with load-cell samples of a
//!   programmable mass and injectable faults (no `Ack`, silence, ADC not ready).
//! - [`hx711`]: an HX711 chip behind the driver's bus trait, bit by bit.
//! - [`pty`]: PTY pairs whose far end has a path that a driver (or a rigd process) can open.

pub mod balance;
pub mod hx711;
pub mod mcu;
pub mod pty;
pub mod sht4x;
pub mod vaisala;
pub mod wt9011;
