//! The port the replicate driver runs against: one [`Bench`] (clock, balance, motors, capture),
//! one [`Operator`], and the data types they return.
//!
//! [`super::rig_bench::RigBench`] implements [`Bench`] over a rig's devices, simulated or real;
//! nothing in the procedure knows which one it drives.

use serde::Serialize;

pub use crate::devices::BalanceSample;

/// The excitation measured during a collection (from the accelerometer).
///
/// `frequency_hz`, `speed_rpm` and `amplitude_mm` are the full analysis of the run's capture
/// ([`super::measure::measure_capture`], the same code as `rigd analyze`); `live_amplitude_mm`
/// is the median of the closed loop's per-second estimates, kept for comparison.
#[derive(Debug, Clone, PartialEq, Default, Serialize)]
pub struct Excitation {
    /// Measured vibration frequency, Hz.
    pub frequency_hz: Option<f64>,
    /// Measured motor speed (60 × frequency), r/min; 0 when nothing vibrates.
    pub speed_rpm: Option<f64>,
    /// Measured peak displacement amplitude, mm.
    pub amplitude_mm: Option<f64>,
    /// Standard uncertainty of `frequency_hz`, Hz.
    pub frequency_hz_u: Option<f64>,
    /// Standard uncertainty of `speed_rpm`, r/min.
    pub speed_rpm_u: Option<f64>,
    /// Standard uncertainty of `amplitude_mm`, mm.
    pub amplitude_mm_u: Option<f64>,
    /// Warnings on the measurement, plain words: what a technician should act on (clipping
    /// where the treatment should not clip, gaps, a low rate, analysis warnings).
    pub quality_flags: Vec<String>,
    /// Conditions the treatment has by design, recorded as facts (its crest clips the sensor,
    /// its aliasing risk, the control's "no vibration measured"; see
    /// [`super::measure::Expected`]).
    pub conditions: Vec<String>,
    /// How the figures were measured (e.g. `rigd analyze of the run's capture`).
    pub method: Option<String>,
    /// Median of the live per-second amplitude estimates during collection, mm.
    pub live_amplitude_mm: Option<f64>,
}

/// A raw capture to store as a file beside the database.
#[derive(Debug, Clone, PartialEq)]
pub struct CaptureFile {
    /// What it is: `accel`, `balance`, ...
    pub kind: String,
    /// File name extension without the dot.
    pub extension: String,
    /// Contents.
    pub bytes: Vec<u8>,
}

/// What a capture produced.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct CaptureResult {
    /// The measured excitation.
    pub excitation: Excitation,
    /// Raw files to keep.
    pub files: Vec<CaptureFile>,
}

/// Lab conditions at the time of a run, from the bench's sensors (`None`: no such sensor; the
/// values entered for the campaign are kept then).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Environment {
    /// Temperature, °C.
    pub temperature_c: Option<f64>,
    /// Relative humidity, %.
    pub rh_percent: Option<f64>,
}

/// A device failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{device}: {message}")]
pub struct BenchError {
    /// Which device.
    pub device: String,
    /// What happened.
    pub message: String,
}

impl BenchError {
    /// An error of `device`.
    pub fn new(device: impl Into<String>, message: impl Into<String>) -> Self {
        Self {
            device: device.into(),
            message: message.into(),
        }
    }
}

/// The bench: clock, balance, hopper load cell, vibration motor, metering wheel, capture.
pub trait Bench {
    /// Bench clock, Unix seconds: the wall clock on a real bench; on a simulated one the wall
    /// time it started at plus its (virtual) elapsed time.
    fn now_s(&self) -> f64;
    /// Make the bench clock read at least `t_unix_s` from now on (the runner calls it when it
    /// takes a campaign over with the latest time stored for it, so that a resumed campaign's
    /// times never go backwards: a simulated bench's clock may run far ahead of the wall
    /// clock). A real bench's clock is the wall clock and ignores it.
    fn not_before(&mut self, _t_unix_s: f64) {}
    /// Wait until the bench clock reads `t_s` (a simulated bench may jump).
    fn wait_until(&mut self, t_s: f64);
    /// How often to poll the balance and the motor, s.
    fn poll_period_s(&self) -> f64;
    /// A description for the record, e.g. `sim (seed 42, speed max)`.
    fn describe(&self) -> String;
    /// Called before each replicate: `run_key` identifies the attempt (a simulated bench seeds
    /// its randomness with it).
    fn prepare(&mut self, treatment: &rig_config::treatment::Treatment, run_key: u64);
    /// `wall_s` seconds of wall-clock time passed outside the bench (the operator at the load
    /// prompt): a simulated bench paced on the wall clock moves its clock on by as much
    /// (× its speed); real time and as-fast-as-possible benches ignore it.
    fn real_time_passed(&mut self, _wall_s: f64) {}
    /// A simulated bench whose simulated operator loads the hopper: how long the pour takes,
    /// s. The driver waits it out (seeing stops and signals as in any other wait), then calls
    /// [`Bench::simulate_loading`]. `None` (the default): a bench whose operator loads it.
    fn simulated_pour_s(&self) -> Option<f64> {
        None
    }
    /// A simulated bench loads the hopper itself, at once, and returns true when no operator
    /// need confirm it; a real one returns false.
    fn simulate_loading(&mut self, _charge_kg: f64) -> bool {
        false
    }
    /// Read the balance once.
    fn read_balance(&mut self) -> Result<BalanceSample, BenchError>;
    /// Read the hopper load cell, kg; `None` when none is fitted.
    fn hopper_mass_kg(&mut self) -> Result<Option<f64>, BenchError>;
    /// Is a hopper load cell fitted (so that loading can be detected instead of confirmed)?
    fn has_hopper_load_cell(&self) -> bool {
        false
    }
    /// Set the vibration motor's closed-loop speed, r/min (0 stops it).
    fn set_vibration_rpm(&mut self, rpm: f64) -> Result<(), BenchError>;
    /// The vibration motor's measured speed, r/min.
    fn vibration_speed_rpm(&mut self) -> Result<f64, BenchError>;
    /// Set the metering wheel's speed, r/min (0 stops it).
    fn set_metering_rpm(&mut self, rpm: f64) -> Result<(), BenchError>;
    /// The metering wheel's measured speed, r/min.
    fn metering_speed_rpm(&mut self) -> Result<f64, BenchError>;
    /// Start the accelerometer (and any other) capture.
    fn start_capture(&mut self) -> Result<(), BenchError>;
    /// Stop the capture and measure the excitation from it.
    fn stop_capture(&mut self) -> Result<CaptureResult, BenchError>;
    /// Lab conditions from sensors, if fitted.
    fn environment(&mut self) -> Environment;
}

/// What the operator answered.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum OperatorAnswer {
    /// The hopper is loaded.
    Loaded,
    /// Abort the run, with a reason.
    Abort(String),
}

/// The person at the bench (CLI prompt, web button, or a stand-in).
pub trait Operator {
    /// Ask to load `charge_kg` of urea; blocks until answered.
    fn confirm_load(&mut self, charge_kg: f64, what: &str) -> OperatorAnswer;
    /// Tell the operator to load `charge_kg` of urea without waiting for an answer: the hopper
    /// load cell detects the load.
    fn announce_load(&mut self, _charge_kg: f64, _what: &str) {}
}

/// An operator who always confirms at once (for simulated benches and tests).
#[derive(Debug, Clone, Copy, Default)]
pub struct AutoOperator;

impl Operator for AutoOperator {
    fn confirm_load(&mut self, _charge_kg: f64, _what: &str) -> OperatorAnswer {
        OperatorAnswer::Loaded
    }
}
