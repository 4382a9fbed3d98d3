//! sim-twin's integration tests, one binary. Each module opens with what it proves:
//! `validation` (contact laws against their analytical results, determinism), `discharge`
//! (outlet removal, Beverloo), `study_parts` (factory, monitored regions, hopper), `calibration`
//! (angle of repose, sliding plate); `support` holds what they share.

mod calibration;
mod discharge;
mod study_parts;
mod support;
mod validation;
