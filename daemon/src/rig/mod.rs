//! Rigs: the set of four devices a run uses, built from the configuration (`hardware`), the
//! simulated bench ([`sim`], the default) or a recorded capture ([`replay`]); [`RigChoice`] is
//! which of them a command runs on.

use crate::clock::Clock;
use crate::devices::{Accelerometer, Balance, MeteringDrive, MotorControl, MotorSettings};

pub mod hardware;
pub mod replay;
pub mod sim;

/// Which rig a command runs on (`--rig`): what `rigd campaign` and `rigd record` accept and
/// what a stored campaign names to be resumed on ([`RigChoice::name`]).
#[derive(Debug, Clone, PartialEq, Eq)]
#[non_exhaustive]
pub enum RigChoice {
    /// The simulated bench ([`sim`]): `sim` (amplitude following the motor speed) or
    /// `sim-factorial` (amplitude set from each treatment).
    Sim(sim::AmplitudeSource),
    /// Play a recorded rig-capture/1 file back: `replay PATH`.
    Replay(std::path::PathBuf),
    /// The devices of the rig configuration: `hardware`.
    Hardware,
}

impl RigChoice {
    /// The names `--rig` takes (`replay` with its file).
    pub const NAMES: &'static str = "sim, sim-factorial, replay PATH, hardware";

    /// Parse `--rig`'s words: `sim`, `sim-factorial`, `hardware` or `replay PATH`; no words is
    /// `sim`. The error is one line naming what was given and what is known.
    pub fn parse<S: AsRef<str>>(words: &[S]) -> Result<Self, String> {
        let words: Vec<&str> = words.iter().map(AsRef::as_ref).collect();
        match words.as_slice() {
            [] | ["sim"] => Ok(Self::Sim(sim::AmplitudeSource::MotorSpeed)),
            ["sim-factorial"] => Ok(Self::Sim(sim::AmplitudeSource::Treatment)),
            ["hardware"] => Ok(Self::Hardware),
            ["replay", path] => Ok(Self::Replay(std::path::PathBuf::from(path))),
            ["replay"] => Err("--rig replay needs the capture: --rig replay PATH".into()),
            ["simple-sim"] => Err(
                "--rig \"simple-sim\": unknown rig; the simulated rig with the amplitude set from the treatment is --rig sim-factorial".into(),
            ),
            other => Err(format!(
                "--rig {:?}: unknown rig (available: {})",
                other.join(" "),
                Self::NAMES
            )),
        }
    }

    /// Parse the rig kind stored with a campaign (what [`RigChoice::name`] gave when it was
    /// created). `simple-sim`, the name of the factorial configuration in earlier databases,
    /// resumes on `sim-factorial`.
    pub fn from_stored(kind: &str) -> Result<Self, String> {
        match kind {
            "simple-sim" => Ok(Self::Sim(sim::AmplitudeSource::Treatment)),
            other => Self::parse(&[other]),
        }
    }

    /// The simulated rig's configuration for this choice with `seed` (`None` for the others):
    /// `sim` is [`sim::SimRigConfig::default`]; `sim-factorial` sets the amplitude from the
    /// treatment and fits the lab probe.
    pub fn sim_config(&self, seed: u64) -> Option<sim::SimRigConfig> {
        match self {
            Self::Sim(amplitude) => Some(sim::SimRigConfig {
                seed,
                amplitude: *amplitude,
                lab_probe: *amplitude == sim::AmplitudeSource::Treatment,
                ..sim::SimRigConfig::default()
            }),
            Self::Replay(_) | Self::Hardware => None,
        }
    }

    /// The rig's name as `--rig` takes it (`replay` without its file).
    pub fn name(&self) -> &'static str {
        match self {
            Self::Sim(sim::AmplitudeSource::MotorSpeed) => "sim",
            Self::Sim(sim::AmplitudeSource::Treatment) => "sim-factorial",
            Self::Replay(_) => "replay",
            Self::Hardware => "hardware",
        }
    }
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
    pub fn sim(cfg: sim::SimRigConfig, clock: Clock) -> Self {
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

#[cfg(test)]
mod tests {
    use super::sim::AmplitudeSource;
    use super::*;

    #[test]
    fn every_choice_parses_back_from_its_name_and_nonsense_says_what_is_known() {
        for choice in [
            RigChoice::Sim(AmplitudeSource::MotorSpeed),
            RigChoice::Sim(AmplitudeSource::Treatment),
            RigChoice::Hardware,
        ] {
            assert_eq!(RigChoice::parse(&[choice.name()]), Ok(choice.clone()));
            assert_eq!(RigChoice::from_stored(choice.name()), Ok(choice));
        }
        assert_eq!(
            RigChoice::parse(&["replay", "run.jsonl"]),
            Ok(RigChoice::Replay("run.jsonl".into()))
        );
        assert_eq!(
            RigChoice::parse::<&str>(&[]),
            Ok(RigChoice::Sim(AmplitudeSource::MotorSpeed))
        );
        let e = RigChoice::parse(&["bench9"]).unwrap_err();
        assert!(
            e.contains("\"bench9\"") && e.contains(RigChoice::NAMES),
            "{e}"
        );
        assert!(RigChoice::parse(&["replay"]).unwrap_err().contains("PATH"));
        // Databases from before the factorial configuration had its name resume on it.
        assert_eq!(
            RigChoice::from_stored("simple-sim"),
            Ok(RigChoice::Sim(AmplitudeSource::Treatment))
        );
        assert!(RigChoice::parse(&["simple-sim"])
            .unwrap_err()
            .contains("sim-factorial"));
    }

    #[test]
    fn the_factorial_configuration_sets_amplitude_from_the_treatment_and_fits_the_probe() {
        let sim = RigChoice::Sim(AmplitudeSource::MotorSpeed)
            .sim_config(4)
            .unwrap();
        assert_eq!(
            (sim.seed, sim.amplitude, sim.lab_probe),
            (4, AmplitudeSource::MotorSpeed, false)
        );
        let f = RigChoice::Sim(AmplitudeSource::Treatment)
            .sim_config(4)
            .unwrap();
        assert_eq!(
            (f.seed, f.amplitude, f.lab_probe),
            (4, AmplitudeSource::Treatment, true)
        );
        assert_eq!(RigChoice::Hardware.sim_config(4), None);
    }
}
