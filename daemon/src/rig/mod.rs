//! Rigs: the set of four devices a run uses, built from the configuration (`hardware`), the
//! simulated bench ([`sim`], the default) or a recorded capture ([`replay`]).

use crate::clock::Clock;
use crate::devices::{Accelerometer, Balance, MeteringDrive, MotorControl, MotorSettings};

pub mod hardware;
pub mod replay;
pub mod sim;

/// Which rig a run is on.
#[derive(Debug, Clone, PartialEq)]
pub enum RigChoice {
    /// The simulated bench.
    Sim(sim::SimConfig),
    /// Play a recorded rig-capture/1 file back.
    Replay(std::path::PathBuf),
    /// The devices of the configuration.
    Hardware(rig_config::DevicesConfig),
}

/// The four devices of a run.
pub struct Rig {
    /// `sim`, `replay` or `hardware`.
    pub kind: &'static str,
    /// The vibration motor, under its speed table, duty limits, ramp and closed loop.
    pub motor: MotorControl,
    /// The accelerometer.
    pub accelerometer: Box<dyn Accelerometer>,
    /// The balance.
    pub balance: Box<dyn Balance>,
    /// The metering drive.
    pub metering: Box<dyn MeteringDrive>,
    /// The simulated bench behind the devices (sim rig only): load the hopper, read the truth.
    pub bench: Option<sim::SimBench>,
}

impl std::fmt::Debug for Rig {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Rig")
            .field("kind", &self.kind)
            .finish_non_exhaustive()
    }
}

impl Rig {
    /// The simulated rig on `clock`.
    pub fn sim(cfg: sim::SimConfig, clock: Clock) -> Self {
        let bench = sim::SimBench::new(cfg, clock);
        let (m, a, b, w) = bench.devices();
        Self {
            kind: "sim",
            motor: m,
            accelerometer: Box::new(a),
            balance: Box::new(b),
            metering: Box::new(w),
            bench: Some(bench),
        }
    }

    /// The replay rig for a capture file, on `clock`; `motor` is the motor's settings of the
    /// original run (the closed loop's trims depend on them).
    pub fn replay(
        path: &std::path::Path,
        clock: Clock,
        motor: MotorSettings,
    ) -> Result<Self, replay::ReplayError> {
        let rec = replay::Recording::load(path)?;
        let (m, a, b, w) = replay::devices(rec, clock);
        Ok(Self {
            kind: "replay",
            motor: MotorControl::new(m, motor),
            accelerometer: Box::new(a),
            balance: Box::new(b),
            metering: Box::new(w),
            bench: None,
        })
    }
}
