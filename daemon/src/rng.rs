//! The seedable PRNG of the daemon's simulations (synthetic captures, the simulated rigs): the
//! workspace's one generator, [`rig_config::rng::SplitMix64`], re-exported here so that the
//! daemon's modules name it `crate::rng::SplitMix64`.

pub use rig_config::rng::SplitMix64;
