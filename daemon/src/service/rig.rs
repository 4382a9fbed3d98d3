//! The rig `rigd serve` drives ([`RigSpec`]): which one (`--rig`), its file (`--rig-config`),
//! the simulated clock's speed (`--speed`), and how to build its bench for a campaign, the same
//! bench `rigd campaign` builds ([`RigBench`]: the simulated rig seeded with the campaign's
//! seed, with the rig file's motor and metering speed when one is given, or the devices of the
//! rig file on the real clock). Its motor's speed range is what a campaign's treatments are
//! checked against before anything moves; the rig file's `[twin]` and `[twin.prediction]` are
//! what the twin runs alongside a campaign with ([`RigSpec::twin_settings`]).

use std::path::{Path, PathBuf};

use crate::campaign::twin::TwinSettings;
use crate::clock::ClockMode;
use crate::devices::speed_table::SpeedTable;
use crate::procedure::rig_bench::RigBench;
use crate::rig::sim::SimRigConfig;
use crate::rig::RigChoice;
use rig_config::campaign::Campaign;

/// The rig of a server.
#[derive(Debug, Clone)]
pub struct RigSpec {
    /// Which rig.
    pub choice: RigChoice,
    /// The rig file (a hardware rig's devices; a simulated rig's motor, metering and twin),
    /// loaded.
    rig_file: Option<(PathBuf, rig_config::RigConfig)>,
    /// What the twin alongside a campaign runs with (the study's and the rig's defaults
    /// without a file).
    twin: TwinSettings,
    /// The simulated clock's speed.
    pub speed: ClockMode,
    /// Simulated rig: the operator confirms each load (the dashboard's prompt).
    pub confirm_load: bool,
    /// The motor's duty-to-speed table and top duty.
    table: SpeedTable,
    duty_max: f64,
}

impl RigSpec {
    /// Check the options and load the rig file. Errors are one line naming the option.
    pub fn new(
        choice: RigChoice,
        rig_config: Option<&Path>,
        speed: ClockMode,
        confirm_load: bool,
    ) -> Result<Self, String> {
        let rig_file = match (&choice, rig_config) {
            (RigChoice::Hardware, None) => {
                return Err(
                    "--rig hardware needs --rig-config RIG.toml (the [devices] of the bench)"
                        .into(),
                )
            }
            (RigChoice::Replay(_), Some(_)) => {
                return Err(
                    "--rig-config is for --rig hardware, sim or sim-factorial, not a replay".into(),
                )
            }
            (_, Some(path)) => {
                let cfg = rig_config::RigConfig::load(path).map_err(|e| e.to_string())?;
                Some((path.to_path_buf(), cfg))
            }
            (_, None) => None,
        };
        let twin = TwinSettings::from_rig_file(rig_config).map_err(|e| e.to_string())?;
        let (table, duty_max) = match (&choice, &rig_file) {
            (RigChoice::Hardware, Some((_, cfg))) => {
                let m = &cfg.devices.motor;
                (SpeedTable::new(m.speed_table.clone()), m.duty_max)
            }
            (_, file) => {
                let mut sim = SimRigConfig::default();
                if let Some((_, cfg)) = file {
                    sim = sim.with_rig_file(cfg);
                }
                (SpeedTable::new(sim.speed_table), sim.duty_max)
            }
        };
        if let RigChoice::Replay(path) = &choice {
            if !path.is_file() {
                return Err(format!("--rig replay {}: no such file", path.display()));
            }
        }
        if confirm_load && !matches!(choice, RigChoice::Sim(_)) {
            return Err(
                "--confirm-load is for the simulated rig (the real one always asks)".into(),
            );
        }
        Ok(Self {
            choice,
            rig_file,
            twin,
            speed,
            confirm_load,
            table,
            duty_max,
        })
    }

    /// The rig in words, for `GET /api/status`: `sim (speed max)`, `hardware (rig.toml)`,
    /// `replay run.jsonl`.
    pub fn describe(&self) -> String {
        match (&self.choice, &self.rig_file) {
            (RigChoice::Hardware, Some((path, _))) => format!("hardware ({})", path.display()),
            (RigChoice::Replay(path), _) => format!("replay {}", path.display()),
            (choice, _) => format!("{} (speed {})", choice.name(), speed_word(self.speed)),
        }
    }

    /// Can campaigns run on it? (Not on a replay.)
    pub fn runs_campaigns(&self) -> bool {
        !matches!(self.choice, RigChoice::Replay(_))
    }

    /// Is a lab temperature and humidity sensor fitted (the factorial simulation's probe, or a
    /// hardware rig's `[devices.environment]`)?
    pub fn has_environment_sensor(&self) -> bool {
        match (&self.choice, &self.rig_file) {
            (RigChoice::Hardware, Some((_, cfg))) => cfg.devices.environment.is_some(),
            (choice, _) => choice.sim_config(0).is_some_and(|c| c.lab_probe),
        }
    }

    /// Does the operator confirm each load (the dashboard's prompt)?
    pub fn operator_loads(&self) -> bool {
        self.choice == RigChoice::Hardware || self.confirm_load
    }

    /// The fastest speed its motor is set up for: the speed table's speed at `duty_max`, r/min.
    pub fn max_rpm(&self) -> f64 {
        self.table.rpm_for_duty(self.duty_max)
    }

    /// Check a campaign's treatments against the motor's range; the error names the treatment's
    /// key (`treatments[1]`) and the range.
    pub fn check_speeds(&self, campaign: &Campaign) -> Result<(), (String, String)> {
        let max = self.max_rpm();
        for (i, t) in campaign.treatments.iter().enumerate() {
            let rpm = t.speed_rpm;
            if !(rpm.is_finite() && rpm >= 0.0 && rpm <= max) {
                return Err((
                    format!("treatments[{i}]"),
                    format!(
                        "treatment {:?} runs the motor at {rpm} r/min, outside its range: 0 (off) to {max:.0} r/min (its speed table at duty_max {:.2})",
                        t.name, self.duty_max
                    ),
                ));
            }
        }
        Ok(())
    }

    /// What the twin alongside a campaign runs with: the rig file's `[twin]`,
    /// `[twin.prediction]` and `[devices.metering] rpm` (the study's and the rig's defaults
    /// without one).
    pub fn twin_settings(&self) -> &TwinSettings {
        &self.twin
    }

    /// How the runner judges a campaign's runs: the `[twin]`'s urea cohesion, the model
    /// refitted to the twin's predictions when `twin` runs alongside.
    pub fn runner_options(&self, twin: bool) -> crate::campaign::RunnerOptions {
        crate::campaign::RunnerOptions::for_rig(&self.twin.materials, twin)
    }

    /// Whether a stored campaign's rig (its `rig_kind`) is this one.
    pub fn same_rig(&self, rig_kind: &str) -> bool {
        RigChoice::from_stored(rig_kind).is_ok_and(|c| c == self.choice)
    }

    /// Build the bench for a campaign seeded `seed`, as `rigd campaign` does: call it on the
    /// thread that will run the campaign (the motor's guard belongs to it).
    pub fn bench(&self, seed: u64) -> Result<RigBench, String> {
        match (&self.choice, &self.rig_file) {
            (RigChoice::Sim(_), file) => {
                let mut cfg = self.choice.sim_config(seed).unwrap_or_default();
                if let Some((_, rig)) = file {
                    cfg = cfg.with_rig_file(rig);
                }
                let mut bench = RigBench::sim_with(cfg, self.speed)
                    .map_err(|e| format!("starting the simulated rig: {e}"))?;
                bench.set_operator_confirms_load(self.confirm_load);
                Ok(bench)
            }
            (RigChoice::Hardware, Some((path, cfg))) => hardware_bench(path, cfg, seed),
            (choice, _) => Err(format!(
                "--rig {}: campaigns do not run on it",
                choice.name()
            )),
        }
    }
}

/// `max`, `1`, `60`: a speed as `--speed` takes it.
pub fn speed_word(mode: ClockMode) -> String {
    match mode {
        ClockMode::AsFastAsPossible => "max".into(),
        ClockMode::Real => "1".into(),
        ClockMode::Faster(f) | ClockMode::Paced(f) => format!("{f}"),
    }
}

/// The hardware rig of a rig file on the real clock, with its hopper load cell and lab
/// environment sensor when configured.
fn hardware_bench(path: &Path, cfg: &rig_config::RigConfig, seed: u64) -> Result<RigBench, String> {
    let mode = ClockMode::Real;
    let rt = mode
        .runtime()
        .map_err(|e| format!("cannot start the runtime: {e}"))?;
    let clock = rt.block_on(async { crate::clock::Clock::start(mode) });
    let (rig, lab) = rt
        .block_on(crate::rig::hardware::build_with_lab(
            &cfg.devices,
            clock,
            seed,
        ))
        .map_err(|e| format!("{}: {e}", path.display()))?;
    let mut bench = RigBench::new(rt, clock, rig, format!("hardware ({})", path.display()));
    bench.set_operator_confirms_load(true);
    if let Some(cell) = lab.hopper_load_cell {
        bench.set_hopper_load_cell(cell);
    }
    if let Some(sensor) = lab.environment {
        bench.set_environment_sensor(sensor);
    }
    Ok(bench)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rig::sim::AmplitudeSource;

    #[test]
    fn the_simulated_motor_reaches_its_tables_top_and_no_further() {
        let rig = RigSpec::new(
            RigChoice::Sim(AmplitudeSource::MotorSpeed),
            None,
            ClockMode::AsFastAsPossible,
            false,
        )
        .unwrap();
        // The stock table of the 545 motor: 4000 r/min at full duty (rig-config's default).
        let top = rig_config::devices::default_speed_table()
            .last()
            .map(|p| p.1)
            .unwrap();
        assert_eq!(rig.max_rpm(), top);
        let fast = rig_config::campaign::CampaignSpec::from_toml(&format!(
            "treatments = [\"too-fast\"]\n[[treatment]]\nname = \"too-fast\"\nspeed_rpm = {}\namplitude_mm = 1.0\n",
            top + 1.0
        ))
        .unwrap()
        .validate()
        .unwrap();
        let (field, message) = rig.check_speeds(&fast).unwrap_err();
        assert_eq!(field, "treatments[0]");
        assert!(message.contains("0 (off) to 4000 r/min"), "{message}");
        let study = rig_config::campaign::CampaignSpec::default()
            .validate()
            .unwrap();
        assert_eq!(rig.check_speeds(&study), Ok(()));
    }

    #[test]
    fn options_that_do_not_fit_the_rig_say_which() {
        let sim = RigChoice::Sim(AmplitudeSource::MotorSpeed);
        let e = RigSpec::new(RigChoice::Hardware, None, ClockMode::Real, false).unwrap_err();
        assert!(e.contains("--rig-config"), "{e}");
        let e = RigSpec::new(
            RigChoice::Replay("run.jsonl".into()),
            Some(Path::new("x.toml")),
            ClockMode::Real,
            false,
        )
        .unwrap_err();
        assert!(e.contains("--rig-config is for --rig hardware, sim"), "{e}");
        let e = RigSpec::new(
            sim.clone(),
            Some(Path::new("/nonexistent/rig.toml")),
            ClockMode::Real,
            false,
        )
        .unwrap_err();
        assert!(e.contains("/nonexistent/rig.toml"), "{e}");
        let e = RigSpec::new(
            RigChoice::Replay("/nonexistent/run.jsonl".into()),
            None,
            ClockMode::Real,
            false,
        )
        .unwrap_err();
        assert!(e.contains("no such file"), "{e}");
        let rig = RigSpec::new(sim, None, ClockMode::AsFastAsPossible, true).unwrap();
        assert!(rig.operator_loads() && rig.runs_campaigns());
        assert_eq!(rig.describe(), "sim (speed max)");
        assert!(rig.same_rig("sim") && !rig.same_rig("sim-factorial"));
    }
}
