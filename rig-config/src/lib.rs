//! rigd's configuration: the TOML schema, its validation, treatments and campaign designs.
//!
//! # Layout
//! (grows with the hardware and campaign work; for now the crate only owns the treatments of the
//! study.)
#![forbid(unsafe_code)]
