//! rigd's web dashboard: axum router, pages and plots. Depends on nothing of the daemon; the
//! daemon hands it the state it serves.
//!
//! # Layout
//! (arrives with the dashboard issue.)
#![forbid(unsafe_code)]
