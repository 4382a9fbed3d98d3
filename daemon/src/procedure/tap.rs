//! [`BenchTap`]: what a [`RigBench`](super::rig_bench::RigBench) tells a live watcher (the
//! `rigd serve` dashboard) as it happens. State flows one way: the bench calls the tap, the tap
//! never calls back, and every method must return at once (hand the data to a bounded buffer,
//! never wait), since it runs on the acquisition's own task or the runner's thread. A bench
//! without a tap behaves the same, to the sample.

use crate::acquisition::tacho::ToneEstimate;
use crate::devices::{AccelInfo, AccelSample, AccelSettings, BalanceSample};

/// A live watcher of a bench. Every method has a default that ignores the call.
pub trait BenchTap: Send + Sync {
    /// The bench clock read `unix_s` (Unix seconds, the time axis of everything the bench
    /// stores) when its rig clock read `rig_s`; called as the bench waits, so often.
    fn clock(&self, _rig_s: f64, _unix_s: f64) {}

    /// The accelerometer stream started with the settings the sensor reported (`Some`), or
    /// stopped (`None`).
    fn accel_stream(&self, _settings: Option<AccelSettings>) {}

    /// What the accelerometer reported of itself (battery, temperature, firmware), read as its
    /// stream starts with the motor.
    fn accel_info(&self, _info: &AccelInfo) {}

    /// Samples as the accelerometer delivered them (`t_est_s` on the rig clock).
    fn accel(&self, _samples: &[AccelSample]) {}

    /// A balance reading (Unix seconds, as stored).
    fn balance(&self, _sample: &BalanceSample) {}

    /// The vibration motor's set point, r/min, and the duty commanded (after a set, a ramp, a
    /// trim, a stop).
    fn motor(&self, _target_rpm: f64, _duty: f64) {}

    /// The closed loop's estimate over the last second, at rig time `rig_s`: the speed, r/min,
    /// and the tone it came from (frequency and displacement amplitude), where one was found.
    fn speed(&self, _rig_s: f64, _rpm: f64, _tone: Option<&ToneEstimate>) {}
}
