//! sim-twin's integration tests, one binary. Each module opens with what it proves:
//! `validation` (contact laws against their analytical results, determinism), `discharge`
//! (outlet removal, Beverloo), `study_parts` (factory, monitored regions, hopper), `calibration`
//! (angle of repose, sliding plate), `twin` (the scaled hopper model, its cache key and errors,
//! the LIGGGHTS deck), `rom` (the reduced-order discharge model fitted to predictions);
//! `support` holds what they share.

mod calibration;
mod discharge;
mod rom;
mod study_parts;
mod support;
mod twin;
mod validation;
