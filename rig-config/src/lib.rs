//! rigd's configuration: the TOML schema, its validation, treatments and campaign designs.
//!
//! # Layout
//! - [`treatment`]: treatments (speed, frequency, amplitude, tolerance); the study's three.
//! - [`campaign`]: campaign designs in TOML, validation, run-order planning.
#![forbid(unsafe_code)]

pub mod campaign;
pub mod treatment;
