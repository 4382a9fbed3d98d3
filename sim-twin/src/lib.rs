//! The discrete-element digital twin of the vibrating urea hopper.
//!
//! # Layout
//! (the DEM engine arrives with its own issue.)
#![forbid(unsafe_code)]
