//! firmware-protocol's integration tests, one binary: property tests (proptest) and test vectors
//! of each sans-IO codec, through the crate's public API only. Each module opens with what it
//! proves.

mod balance;
mod environment;
mod hx711;
mod mcu;
mod witmotion;
