//! The replicate procedure: one run of the lab's protocol, from loading the hopper to recording
//! the discharged mass.
//!
//! - [`machine`]: the pure state machine (states, events, commands, timestamped transitions).
//! - [`arch`]: the arch/stall alarm, the balance against the discharge model (sans IO).
//! - [`driver`]: the loop that executes it against a [`bench::Bench`], committing each
//!   transition to a [`driver::RunSink`] before its commands take effect.
//! - [`bench`](mod@bench): the port (balance, motors, capture, clock) and operator interfaces.
//! - [`curve`]: the discharge-rate curve and its temporal CV.
//! - [`measure`]: the run's excitation from the full analysis of its recorded capture.
//! - [`rig_bench`]: the port over a `rig::Rig`'s devices (the simulated rig, hardware).
//! - [`tap`]: [`tap::BenchTap`], what a bench tells a live watcher as it happens.

pub mod arch;
pub mod bench;
pub mod curve;
pub mod driver;
pub mod machine;
pub mod measure;
pub mod rig_bench;
pub mod tap;

pub use bench::{AutoOperator, Bench, Operator};
pub use driver::{run_replicate, ReplicateOutcome, RunRecord, RunSink};
pub use machine::{Command, Event, Replicate, State, Transition};
