//! rig-analysis' integration tests, one binary: accuracy against synthetic captures with known
//! truth, bad input, and data-quality reporting. Each module opens with what it proves. Tests
//! that need the daemon's parts (captures on disk, rigs, serial links) live in the daemon.

mod accuracy;
mod bad_input;
mod quality;
