//! Recorded captures: reading and writing rig-capture/1, raw byte captures and WitMotion CSV.
//!
//! (Interface stub: the readers arrive with the capture work.)
