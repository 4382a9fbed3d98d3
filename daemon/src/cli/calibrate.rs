//! `rigd calibrate`: contact-parameter calibration as the study did it (sections 2.3, 3.1, 3.2):
//! a central composite design over `[twin]` keys (`design`), the engine's virtual tests at every
//! design point (`run`), the full quadratic fit with its ANOVA (`fit`), predictions (`predict`),
//! desirability optimisation to the physical targets with a `[twin]` fragment as the result
//! (`optimize`), the virtual tests at the calibrated set against the targets (`check`), and the
//! physical tests from the lab's instruments: the angle of repose from a photo (`photo`) and the
//! sliding angle from the accelerometer on the tilting plate (`tilt`).
//!
//! The statistics are `rig_stats::rsm`; the virtual tests `sim_twin::calibration`; factor names
//! are rig-config `[twin]` keys (`rig_config::twin::TwinConfig::set`).
//!
//! # Layout
//! - [`table`]: design and results files (CSV), each factor's levels (coded ↔ actual);
//! - [`design`], [`run`](mod@run), [`fit`] (also `predict` and the fit's JSON), [`optimize`], [`check`],
//!   [`photo`], [`tilt`]: one file per subcommand.

use super::CliError;

pub mod check;
pub mod design;
pub mod fit;
pub mod optimize;
pub mod photo;
pub mod run;
pub mod table;
pub mod tilt;

/// Arguments of `rigd calibrate`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// What to do.
    #[command(subcommand)]
    pub command: CalibrateCommand,
}

/// The `rigd calibrate` subcommands.
#[derive(Debug, clap::Subcommand)]
pub enum CalibrateCommand {
    /// Write a central composite design over `[twin]` keys, in a randomised run order.
    Design(design::Args),
    /// Run a virtual test (repose pile or tilting plate) at every point of a design.
    Run(run::Args),
    /// Fit the full quadratic model to a results file: ANOVA, lack of fit, diagnostics.
    Fit(fit::Args),
    /// The fitted model's prediction at a point (coded or actual values).
    Predict(fit::PredictArgs),
    /// Desirability optimisation of one or more fits to their targets; a `[twin]` fragment.
    Optimize(optimize::Args),
    /// Run the virtual tests at a calibrated set against the physical targets.
    Check(check::Args),
    /// The angle of repose from photos of a pile (PNG or JPEG).
    Photo(photo::Args),
    /// The sliding angle from an accelerometer capture of the tilting plate.
    Tilt(tilt::Args),
}

/// Run `rigd calibrate`.
pub fn run(args: Args) -> Result<(), CliError> {
    match args.command {
        CalibrateCommand::Design(a) => design::run(a),
        CalibrateCommand::Run(a) => run::run(a),
        CalibrateCommand::Fit(a) => fit::run(a),
        CalibrateCommand::Predict(a) => fit::predict(a),
        CalibrateCommand::Optimize(a) => optimize::run(a),
        CalibrateCommand::Check(a) => check::run(a),
        CalibrateCommand::Photo(a) => photo::run(a),
        CalibrateCommand::Tilt(a) => tilt::run(a),
    }
}

/// The virtual tests on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum TestArg {
    /// The angle-of-repose pile.
    Repose,
    /// The tilting plate.
    Sliding,
}

impl From<TestArg> for sim_twin::calibration::VirtualTest {
    fn from(t: TestArg) -> Self {
        match t {
            TestArg::Repose => Self::Repose,
            TestArg::Sliding => Self::Sliding,
        }
    }
}

/// The size of the virtual tests.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum SizeArg {
    /// The study's: 1000 spheres poured, 50 on the plate, the urea's shear modulus.
    Study,
    /// CI's small, softer versions (1000 spheres at G 5e6 Pa; 20 spheres at G 1e6 Pa, tilted
    /// from 0.4 s).
    Ci,
}

impl SizeArg {
    /// The name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            SizeArg::Study => "study",
            SizeArg::Ci => "ci",
        }
    }
}

/// The test set up at `size` with the contacts of `twin`.
pub fn test_spec(
    test: sim_twin::calibration::VirtualTest,
    size: SizeArg,
    twin: &rig_config::twin::TwinConfig,
) -> sim_twin::calibration::TestSpec {
    use sim_twin::calibration::{CalibrationModel, ReposeSpec, SlidingSpec, TestSpec, VirtualTest};
    match size {
        SizeArg::Study => test.study_size(twin),
        SizeArg::Ci => {
            let mut spec = match test {
                VirtualTest::Sliding => TestSpec::Sliding(SlidingSpec::ci()),
                _ => TestSpec::Repose(ReposeSpec::ci(1000)),
            };
            let m = spec.model_mut();
            let g = m.shear_modulus_pa;
            *m = CalibrationModel {
                shear_modulus_pa: g,
                ..CalibrationModel::from_twin(twin)
            };
            spec
        }
    }
}

/// The base `[twin]`: the file's, or the default.
pub fn base_twin(path: Option<&std::path::Path>) -> Result<rig_config::twin::TwinConfig, CliError> {
    match path {
        Some(p) => rig_config::twin::TwinConfig::load(p).map_err(CliError::new),
        None => Ok(rig_config::twin::TwinConfig::default()),
    }
}

/// A rayon pool of `threads` workers.
pub fn pool(threads: usize) -> Result<rayon::ThreadPool, CliError> {
    if threads == 0 {
        return Err(CliError::new("--threads must be at least 1"));
    }
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| CliError::new(format!("thread pool: {e}")))
}

/// `NAME=VALUE` → (NAME, VALUE as a finite number); `flag` names the option in errors.
pub fn key_number(item: &str, flag: &str) -> Result<(String, f64), CliError> {
    let (k, v) = item
        .split_once('=')
        .ok_or_else(|| CliError::new(format!("{flag} {item:?}: expected NAME=VALUE")))?;
    let value: f64 = v
        .trim()
        .parse()
        .ok()
        .filter(|x: &f64| x.is_finite())
        .ok_or_else(|| CliError::new(format!("{flag} {item:?}: {v:?} is not a finite number")))?;
    Ok((k.trim().to_string(), value))
}
