//! The `rigd` command line.
