//! The discrete-element (DEM) digital twin of the vibrating urea hopper.
//!
//! # Layout
//! - [`material`]: materials, per-pair interactions, derived Hertz–Mindlin constants, Rayleigh step.
//! - [`contact`]: the contact laws (Hertz–Mindlin no-slip, JKR, rolling friction) as one kernel.
//! - [`lanes`]: the same plain Hertz–Mindlin law for four contacts at once (vector instructions).
//! - [`geometry`]: walls (planes, boxes, cylinders, STL meshes) and their kinematic motion.
//! - [`engine`]: the simulation: state, neighbour list, time loop, checks.
//! - [`io`]: LAMMPS data files, VTK and CSV output, checkpoints.
//! - [`bench`](mod@bench): the LIGGGHTS peer benchmark case.
//! - [`study`]: the study's set-up (factory, regions, hopper); [`validate`]: bulk validation cases.
//! - [`twin`]: the scaled hopper model of the bench (prediction, cache key, JKR case, LIGGGHTS deck).
// one `unsafe` block in all: the call of the AVX2 build of the batched force pass, after the
// run-time check that the processor has AVX2 (engine/force.rs, `LaneCtx::chunk_dispatch`)
#![deny(unsafe_code)]

pub mod bench;
pub mod calibration;
pub mod contact;
pub mod engine;
pub mod error;
pub mod geometry;
pub mod io;
pub mod lanes;
pub mod material;
pub mod math;
mod par;
pub mod study;
pub mod twin;
pub mod validate;

pub use contact::{History, RollingModel};
pub use engine::{
    Counters, LeavePolicy, Load, ParticleInit, Particles, SimConfig, Simulation, TimeStep,
};
pub use error::SimError;
pub use geometry::{Motion, Rotation, Shape, Sinusoid, TriMesh, Wall};
pub use material::{Interaction, Material, MaterialTable, PairCoeffs};
