//! The [`Bench`] port over a [`Rig`]'s async devices (motor, accelerometer, balance, metering
//! drive) and the shared [`Clock`]: how the replicate procedure runs on the simulated rig
//! ([`RigBench::sim`], [`RigBench::sim_with`]) and, unchanged, on hardware rigs.
//!
//! The driver is synchronous; this adapter owns a tokio runtime from [`ClockMode::runtime`] and
//! blocks on each device call. The accelerometer streams in a background task from each motor
//! start to the end of the capture; the motor speed is measured from the accelerometer's tone
//! over the last second ([`crate::acquisition::tacho`], as `acquisition` does) and the duty
//! trimmed once a second towards the set point (closed loop). The collection's chunks are kept
//! as received, with their arrival times, and written as a rig-capture/1 file; the run's stored
//! excitation is the full analysis of that file ([`super::measure::measure_capture`], the code
//! of `rigd analyze`), its quality flags included.
//!
//! Time on the simulated rig: the devices always run on the paused virtual clock, paced to the
//! asked speed ([`ClockMode::for_simulation`], [`ClockMode::Paced`]: rig time runs as fast as
//! possible but never ahead of N × wall time, so the simulation is never outrun by its own clock
//! however slow the machine). The hardware rig runs on the real clock, unpaced.
//!
//! A [`BenchTap`] ([`RigBench::set_tap`]) is told the clock, the accelerometer's samples, the
//! balance readings, the motor's set point and duty and the closed loop's estimates as they
//! come (the live dashboard of `rigd serve`); [`RigBench::stopper`] and [`RigBench::motor_hold`]
//! let another thread stop the motor and keep it stopped.

use super::bench::{BalanceSample, Bench, BenchError, CaptureResult, Environment, Excitation};
use super::measure::{measure_capture, Expected, Measured, RunCapture};
use super::tap::BenchTap;
use crate::acquisition::tacho::{estimate_tone, RateEstimator};
use crate::capture::rig::DEFAULT_IMU_DEV;
use crate::capture::CaptureHeader;
use crate::clock::{Clock, ClockMode};
use crate::devices::environment::EnvironmentSensor;
use crate::devices::{
    AccelSettings, Accelerometer, Balance, DeviceError, MeteringDrive, MotorControl, MotorGuard,
    MotorHold, MotorStopper,
};
use crate::rig::{sim, Rig};
use rig_config::treatment::Treatment;
use std::sync::{Arc, Mutex};

/// What the accelerometer task has delivered.
#[derive(Debug, Default)]
struct Stream {
    /// (rig s, raw sample) since the stream started.
    samples: Vec<(f64, [i16; 3])>,
    /// Chunks as received: (arrival, rig s; bytes), for captures.
    chunks: Vec<(f64, Vec<u8>)>,
    /// Last error of the stream, if it stopped.
    error: Option<String>,
    /// True sample rate from sample indices and arrival times.
    rate: Option<RateEstimator>,
}

fn bench_err(e: DeviceError) -> BenchError {
    BenchError::new(e.device.clone(), e.detail.clone())
}

/// A [`Bench`] over a [`Rig`].
pub struct RigBench {
    rt: tokio::runtime::Runtime,
    clock: Clock,
    epoch_unix_s: f64,
    describe: String,
    motor: MotorControl,
    stopper: MotorStopper,
    /// Armed for the bench's life: stops the motor on a panic of the thread that made the
    /// bench, and when the process halts its motors ([`crate::devices::guard::halt_all`]).
    _guard: MotorGuard,
    accelerometer: Option<Box<dyn Accelerometer>>,
    task: Option<tokio::task::JoinHandle<Box<dyn Accelerometer>>>,
    active: Arc<std::sync::atomic::AtomicBool>,
    balance: Box<dyn Balance>,
    metering: Box<dyn MeteringDrive>,
    sim: Option<sim::SimBench>,
    operator_loads: bool,
    hopper_load_cell: Option<Box<dyn Balance>>,
    environment_sensor: Option<Box<dyn EnvironmentSensor>>,
    stream: Arc<Mutex<Stream>>,
    settings: AccelSettings,
    target_rpm: f64,
    last_trim_s: f64,
    last_speed: Option<(f64, f64)>,
    /// Capture start: sample index, chunk index, rig s, motor set point.
    capture_from: Option<(usize, usize, f64, f64)>,
    /// Live amplitude estimates made during the capture, mm.
    live_amplitudes_mm: Vec<f64>,
    /// What the current treatment shows by design (set by [`Bench::prepare`]; `None` before
    /// the first: then only the motor's set point says whether anything vibrates).
    expected: Option<Expected>,
    /// Who watches live, if anyone.
    tap: Option<Arc<dyn BenchTap>>,
    /// Arches to inject into the simulated rig's runs ([`RigBench::inject_arches`]).
    arches: Vec<sim::ArchInjection>,
}

impl std::fmt::Debug for RigBench {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RigBench")
            .field("describe", &self.describe)
            .finish_non_exhaustive()
    }
}

impl Drop for RigBench {
    fn drop(&mut self) {
        // Whatever happened, the motor stops.
        self.stopper.stop();
    }
}

impl RigBench {
    /// The simulated rig with `seed`, at the speed of `mode` (see the module docs: the devices
    /// run on the paused virtual clock, paced on the wall clock unless `mode` is
    /// [`ClockMode::AsFastAsPossible`]), its amplitude following the motor speed.
    pub fn sim(seed: u64, mode: ClockMode) -> std::io::Result<Self> {
        Self::sim_with(
            sim::SimRigConfig {
                seed,
                ..sim::SimRigConfig::default()
            },
            mode,
        )
    }

    /// The simulated rig configured by `cfg` (its hopper starts empty: the procedure loads it),
    /// at the speed of `mode`. With [`sim::AmplitudeSource::Treatment`] each replicate's
    /// amplitude is set from its treatment ([`Bench::prepare`]); with
    /// [`sim::SimRigConfig::lab_probe`] the bench's lab probe is its environment sensor.
    pub fn sim_with(cfg: sim::SimRigConfig, mode: ClockMode) -> std::io::Result<Self> {
        let virtual_mode = mode.for_simulation();
        let rt = virtual_mode.runtime()?;
        let clock = rt.block_on(async { Clock::start(virtual_mode) });
        let seed = cfg.seed;
        let name = crate::rig::RigChoice::Sim(cfg.amplitude).name();
        let lab_probe = cfg.lab_probe;
        let cfg = sim::SimRigConfig {
            hopper_g: 0.0,
            ..cfg
        };
        let rig = {
            let _guard = rt.enter();
            Rig::sim(cfg, clock)
        };
        let speed = match mode {
            ClockMode::AsFastAsPossible => "max".to_string(),
            ClockMode::Real => "1".to_string(),
            ClockMode::Faster(f) | ClockMode::Paced(f) => format!("{f}"),
        };
        let mut bench = Self::new(
            rt,
            clock,
            rig,
            format!("{name} (seed {seed}, speed {speed})"),
        );
        if let (true, Some(b)) = (lab_probe, &bench.sim) {
            bench.environment_sensor = Some(Box::new(b.lab_probe()));
        }
        Ok(bench)
    }

    /// A bench over `rig`, whose devices run on `clock` inside `rt`.
    pub fn new(rt: tokio::runtime::Runtime, clock: Clock, rig: Rig, describe: String) -> Self {
        let epoch_unix_s = crate::clock::unix_now_s();
        let stopper = rig.motor.stopper();
        let _guard = MotorGuard::new(stopper.clone());
        Self {
            rt,
            clock,
            epoch_unix_s,
            describe,
            motor: rig.motor,
            stopper,
            _guard,
            accelerometer: Some(rig.accelerometer),
            task: None,
            active: Arc::new(std::sync::atomic::AtomicBool::new(false)),
            balance: rig.balance,
            metering: rig.metering,
            sim: rig.bench,
            operator_loads: false,
            hopper_load_cell: None,
            environment_sensor: None,
            stream: Arc::new(Mutex::new(Stream::default())),
            settings: AccelSettings::RIG_DEFAULT,
            target_rpm: 0.0,
            last_trim_s: f64::NEG_INFINITY,
            last_speed: None,
            capture_from: None,
            live_amplitudes_mm: Vec::new(),
            expected: None,
            tap: None,
            arches: Vec::new(),
        }
    }

    /// Tell `tap` what the bench does from now on (see [`BenchTap`]).
    pub fn set_tap(&mut self, tap: Arc<dyn BenchTap>) {
        self.tap = Some(tap);
    }

    /// The motor's synchronous stop handle: stops it from any thread, at once.
    pub fn stopper(&self) -> MotorStopper {
        self.stopper.clone()
    }

    /// The motor's hold: engaged, the motor refuses to start until released.
    pub fn motor_hold(&self) -> MotorHold {
        self.motor.hold()
    }

    /// The duty the motor's driver reads back now (0 when stopped).
    pub fn motor_duty(&mut self) -> Result<f64, BenchError> {
        self.rt.block_on(self.motor.duty()).map_err(bench_err)
    }

    fn tell_motor(&self, duty: f64) {
        if let Some(tap) = &self.tap {
            tap.motor(self.target_rpm, duty);
        }
    }

    /// Arch the simulated hopper in the runs the injections name (by the run key
    /// [`Bench::prepare`] gets: the run's id in a campaign). Refused on a bench that is not
    /// simulated: a real hopper arches when it will.
    pub fn inject_arches(&mut self, arches: &[sim::ArchInjection]) -> Result<(), String> {
        if self.sim.is_none() && !arches.is_empty() {
            return Err(format!(
                "--inject-arch: rig {} is not simulated (only --rig sim or sim-factorial arches on request)",
                self.describe
            ));
        }
        self.arches = arches.to_vec();
        Ok(())
    }

    /// Fit a hopper load cell (read as a balance, g), so that loading can be detected
    /// (`procedure.load = "load-cell"`). The simulated rig has its own.
    pub fn set_hopper_load_cell(&mut self, cell: Box<dyn Balance>) {
        self.hopper_load_cell = Some(cell);
    }

    /// Fit a lab temperature and humidity sensor: [`Bench::environment`] reads it at each run
    /// (stored with source `sensor`; on a read error the entered values are kept and a warning
    /// is logged).
    pub fn set_environment_sensor(&mut self, sensor: Box<dyn EnvironmentSensor>) {
        self.environment_sensor = Some(sensor);
    }

    /// Have the operator confirm each load even on a simulated bench: the simulated hopper is
    /// still filled, but [`Bench::simulate_loading`] returns false so the procedure prompts.
    pub fn set_operator_confirms_load(&mut self, on: bool) {
        self.operator_loads = on;
    }

    fn rig_now(&self) -> f64 {
        let _guard = self.rt.enter();
        self.clock.now_s()
    }

    fn stream(&self) -> std::sync::MutexGuard<'_, Stream> {
        self.stream.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Start the accelerometer stream (if it is not running); with `read_info`, the stream's
    /// task first reads what the sensor reports of itself (battery, temperature: a few register
    /// reads, before the first sample is taken; for the tap) — done as the motor starts, well
    /// before any capture, never at a capture's start.
    fn ensure_stream(&mut self, read_info: bool) -> Result<(), BenchError> {
        if self.task.is_some() {
            return Ok(());
        }
        let Some(mut accel) = self.accelerometer.take() else {
            return Err(BenchError::new(
                "accelerometer",
                "lost after an earlier failure",
            ));
        };
        {
            let mut s = self.stream();
            s.samples.clear();
            s.chunks.clear();
            s.error = None;
        }
        let got = self.rt.block_on(async {
            accel.connect().await?;
            accel.configure(AccelSettings::RIG_DEFAULT).await
        });
        let got = got.map_err(bench_err)?;
        self.settings = got;
        self.stream().rate = Some(RateEstimator::new(got.rate_hz));
        let stream = Arc::clone(&self.stream);
        let active = Arc::new(std::sync::atomic::AtomicBool::new(true));
        self.active = Arc::clone(&active);
        let tap = self.tap.clone();
        if let Some(tap) = &tap {
            tap.accel_stream(Some(got));
        }
        self.task = Some(self.rt.spawn(async move {
            if read_info {
                match accel.info().await {
                    Ok(info) => {
                        if let Some(tap) = &tap {
                            tap.accel_info(&info);
                        }
                    }
                    Err(e) => tracing::debug!(error = %e, "accelerometer info not read"),
                }
            }
            while active.load(std::sync::atomic::Ordering::Relaxed) {
                match accel.next_chunk().await {
                    Ok(chunk) => {
                        let mut s = stream.lock().unwrap_or_else(|e| e.into_inner());
                        s.chunks.push((chunk.t_host_s, chunk.bytes.clone()));
                        if let (Some(r), Some(last)) = (s.rate.as_mut(), chunk.samples.last()) {
                            r.push(last.index, chunk.t_host_s);
                        }
                        for x in &chunk.samples {
                            s.samples.push((x.t_est_s, x.acc_raw));
                        }
                        drop(s);
                        if let Some(tap) = &tap {
                            tap.accel(&chunk.samples);
                        }
                    }
                    Err(e) => {
                        let mut s = stream.lock().unwrap_or_else(|e| e.into_inner());
                        s.error = Some(e.to_string());
                        break;
                    }
                }
            }
            let _ = accel.disconnect().await;
            accel
        }));
        Ok(())
    }

    /// Stop the accelerometer stream and take the sensor back (the simulated one costs time
    /// while it streams, a real one battery).
    fn stop_stream(&mut self) {
        let Some(task) = self.task.take() else {
            return;
        };
        self.active
            .store(false, std::sync::atomic::Ordering::Relaxed);
        if let Ok(accel) = self.rt.block_on(task) {
            self.accelerometer = Some(accel);
        }
        if let Some(tap) = &self.tap {
            tap.accel_stream(None);
        }
    }

    /// Tone over the last second of the stream.
    fn last_second_tone(&self) -> Option<crate::acquisition::tacho::ToneEstimate> {
        let now = self.rig_now();
        let s = self.stream();
        let window: Vec<[i16; 3]> = s
            .samples
            .iter()
            .rev()
            .take_while(|(t, _)| *t >= now - 1.0)
            .map(|(_, x)| *x)
            .collect::<Vec<_>>()
            .into_iter()
            .rev()
            .collect();
        drop(s);
        let rate = self.true_rate_hz();
        let (lo, hi) = band_hz(self.target_rpm);
        estimate_tone(&window, rate, lo, hi)
    }

    /// The sensor's true sample rate, Hz (estimated; nominal until enough history).
    fn true_rate_hz(&self) -> f64 {
        self.stream()
            .rate
            .as_ref()
            .map(RateEstimator::rate_hz)
            .filter(|r| r.is_finite() && *r > 0.0)
            .unwrap_or(self.settings.rate_hz)
    }

    /// Outside a capture, keep only the last 2 s of the stream.
    fn trim_stream(&mut self) {
        if self.capture_from.is_some() {
            return;
        }
        let now = self.rig_now();
        let mut s = self.stream();
        s.chunks.clear();
        let keep_from = s.samples.partition_point(|(t, _)| *t < now - 2.0);
        if keep_from > 0 {
            s.samples.drain(..keep_from);
        }
    }
}

/// Where to look for the tone: ±25 % around the set point `rpm` (the whole 5–95 Hz band when
/// the motor is off).
fn band_hz(rpm: f64) -> (f64, f64) {
    if rpm > 0.0 {
        let f = rpm / 60.0;
        ((0.75 * f).max(5.0), (1.25 * f).min(95.0))
    } else {
        (5.0, 95.0)
    }
}

/// How long the simulated operator takes to empty the pan and pour a charge in, s.
const SIMULATED_POUR_S: f64 = 40.0;

impl Bench for RigBench {
    fn now_s(&self) -> f64 {
        self.epoch_unix_s + self.rig_now()
    }

    fn not_before(&mut self, t_unix_s: f64) {
        // Only a simulated bench's clock runs ahead of the wall clock.
        let behind = t_unix_s - self.now_s();
        if self.sim.is_some() && behind.is_finite() && behind > 0.0 {
            self.epoch_unix_s += behind;
        }
    }

    fn wait_until(&mut self, t_s: f64) {
        let target = t_s - self.epoch_unix_s;
        let clock = self.clock;
        self.rt.block_on(clock.sleep_until_s(target));
        if let Some(tap) = &self.tap {
            let rig_s = self.rig_now();
            tap.clock(rig_s, self.epoch_unix_s + rig_s);
        }
    }

    fn poll_period_s(&self) -> f64 {
        0.1
    }

    fn real_time_passed(&mut self, wall_s: f64) {
        // The operator's wall time passes on a paced virtual clock too. The paused clock also
        // stood still while the bench did blocking work outside the runtime (store commits), so
        // it catches up with the wall clock since the epoch as well: at factor 1 a state
        // stored after the prompt is never dated before the answer.
        if let ClockMode::Paced(factor) = self.clock.mode() {
            if wall_s.is_finite() && wall_s > 0.0 {
                let since_epoch_s = crate::clock::unix_now_s() - self.epoch_unix_s;
                let target = (self.rig_now() + wall_s * factor).max(since_epoch_s * factor);
                let clock = self.clock;
                self.rt.block_on(clock.sleep_until_s(target));
            }
        }
    }

    fn describe(&self) -> String {
        self.describe.clone()
    }

    fn prepare(&mut self, treatment: &Treatment, run_key: u64) {
        self.expected = Some(Expected::of_treatment(treatment));
        self.stop_stream();
        if let Some(b) = &self.sim {
            let _guard = self.rt.enter();
            b.empty_tray();
            b.set_treatment(treatment.speed_rpm, treatment.amplitude_mm);
            let arches: Vec<(f64, f64)> = self
                .arches
                .iter()
                .filter(|a| u64::try_from(a.run).ok() == Some(run_key))
                .map(|a| (a.at_s, a.duration_s))
                .collect();
            b.set_arches(&arches);
        }
    }

    fn simulated_pour_s(&self) -> Option<f64> {
        // The simulated operator empties the pan and pours the charge in: about 40 s. (With
        // the operator confirming, the confirmation takes the time it takes.)
        (self.sim.is_some() && !self.operator_loads).then_some(SIMULATED_POUR_S)
    }

    fn simulate_loading(&mut self, charge_kg: f64) -> bool {
        let Some(b) = self.sim.clone() else {
            return false;
        };
        let _guard = self.rt.enter();
        b.load_hopper_g(charge_kg * 1000.0);
        !self.operator_loads
    }

    fn read_balance(&mut self) -> Result<BalanceSample, BenchError> {
        let r = self.rt.block_on(self.balance.read()).map_err(bench_err)?;
        let sample = r.sample(self.epoch_unix_s);
        if let Some(tap) = &self.tap {
            tap.balance(&sample);
        }
        Ok(sample)
    }

    fn hopper_mass_kg(&mut self) -> Result<Option<f64>, BenchError> {
        if let Some(cell) = self.hopper_load_cell.as_mut() {
            let r = self.rt.block_on(cell.read()).map_err(bench_err)?;
            return Ok(Some(r.mass_g / 1000.0));
        }
        Ok(self.sim.as_ref().map(|b| {
            let _guard = self.rt.enter();
            b.hopper_g() / 1000.0
        }))
    }

    fn has_hopper_load_cell(&self) -> bool {
        self.hopper_load_cell.is_some() || self.sim.is_some()
    }

    fn set_vibration_rpm(&mut self, rpm: f64) -> Result<(), BenchError> {
        self.target_rpm = rpm;
        self.last_speed = None;
        if rpm > 0.0 {
            self.ensure_stream(true)?;
        }
        let clock = self.clock;
        let result = self
            .rt
            .block_on(self.motor.set_target_rpm(rpm, &clock))
            .map_err(bench_err);
        if result.is_err() {
            self.stopper.stop();
        }
        self.last_trim_s = self.rig_now();
        let duty = if result.is_ok() {
            self.motor.duty_for_rpm(rpm)
        } else {
            0.0
        };
        self.tell_motor(duty);
        result
    }

    fn vibration_speed_rpm(&mut self) -> Result<f64, BenchError> {
        if let Some(e) = self.stream().error.clone() {
            return Err(BenchError::new("accelerometer", e));
        }
        if self.task.is_none() {
            // Not streaming: the motor has not been started.
            return Ok(0.0);
        }
        self.trim_stream();
        let now = self.rig_now();
        // A fresh estimate every 0.5 s is plenty (the tone fit is the costly part).
        let speed = match self.last_speed {
            Some((t, rpm)) if now - t < 0.5 => rpm,
            _ => {
                let tone = self.last_second_tone();
                if let (Some(t), Some(_)) = (&tone, &self.capture_from) {
                    self.live_amplitudes_mm.push(t.amplitude_mm);
                }
                let rpm = tone.map(|t| t.frequency_hz * 60.0).unwrap_or(0.0);
                self.last_speed = Some((now, rpm));
                if let Some(tap) = &self.tap {
                    tap.speed(now, rpm, tone.as_ref());
                }
                rpm
            }
        };
        if self.target_rpm > 0.0
            && now - self.last_trim_s >= 1.0
            && speed > crate::devices::motor::TRIM_MIN_FRACTION * self.target_rpm
        {
            self.last_trim_s = now;
            let trimmed = self
                .rt
                .block_on(self.motor.trim(self.target_rpm, speed))
                .map_err(bench_err)?;
            if let Some(duty) = trimmed {
                self.tell_motor(duty);
            }
        }
        Ok(speed)
    }

    fn set_metering_rpm(&mut self, rpm: f64) -> Result<(), BenchError> {
        self.rt
            .block_on(self.metering.set_speed_rpm(rpm))
            .map_err(bench_err)
    }

    fn metering_speed_rpm(&mut self) -> Result<f64, BenchError> {
        self.rt
            .block_on(self.metering.speed_rpm())
            .map_err(bench_err)
    }

    fn start_capture(&mut self) -> Result<(), BenchError> {
        // Without vibration the motor never started the stream: the capture still records
        // (what the accelerometer sees is the measurement of "no vibration").
        self.ensure_stream(false)?;
        self.trim_stream();
        let now = self.rig_now();
        let s = self.stream();
        let from = (s.samples.len(), s.chunks.len(), now, self.target_rpm);
        drop(s);
        self.capture_from = Some(from);
        self.live_amplitudes_mm.clear();
        Ok(())
    }

    fn stop_capture(&mut self) -> Result<CaptureResult, BenchError> {
        let Some((from_sample, from_chunk, t0, target_rpm)) = self.capture_from.take() else {
            self.stop_stream();
            return Ok(CaptureResult::default());
        };
        let t1 = self.rig_now();
        let s = self.stream();
        let samples = s.samples.len().saturating_sub(from_sample);
        let chunks: Vec<(f64, Vec<u8>)> = s.chunks.get(from_chunk..).unwrap_or(&[]).to_vec();
        drop(s);
        self.stop_stream();
        let mut header = CaptureHeader::new(DEFAULT_IMU_DEV);
        header.sensor = Some("WT9011DCL-BT50".into());
        header.link = Some(if self.sim.is_some() { "sim" } else { "device" }.into());
        header.rate_hz = Some(self.settings.rate_hz);
        header.bandwidth_hz = Some(self.settings.bandwidth_hz);
        header
            .extra
            .insert("rig".into(), serde_json::Value::from(self.describe.clone()));
        header.extra.insert(
            "target_rpm".into(),
            serde_json::Number::from_f64(target_rpm)
                .map(serde_json::Value::Number)
                .unwrap_or(serde_json::Value::Null),
        );
        let mut capture = RunCapture::new(&header);
        for (t, bytes) in &chunks {
            capture.chunk(t - t0, bytes);
        }
        let vibrating = target_rpm > 0.0;
        let expected = match self.expected {
            Some(e) if e.vibrates == vibrating => e,
            // A set point that disagrees with the treatment: nothing is taken as by design.
            _ if vibrating => Expected {
                vibrates: true,
                frequency_hz: target_rpm / 60.0,
                clips: false,
                aliasing: rig_analysis::Risk::Low,
            },
            _ => Expected::of(0.0, 0.0),
        };
        let mut measured = match capture.finish() {
            Ok(bytes) if !chunks.is_empty() => measure_capture("run capture", bytes, expected),
            Ok(_) => Measured {
                excitation: Excitation {
                    quality_flags: vec!["no accelerometer data during the collection".into()],
                    ..Excitation::default()
                },
                files: Vec::new(),
            },
            Err(e) => Measured {
                excitation: Excitation {
                    quality_flags: vec![e],
                    ..Excitation::default()
                },
                files: Vec::new(),
            },
        };
        // The sensor runs up to 1 % under its nominal rate.
        let expected = (t1 - t0) * self.settings.rate_hz * 0.99;
        if vibrating && (samples as f64) < 0.9 * expected {
            measured.excitation.quality_flags.push(format!(
                "{samples} samples, fewer than 90 % of the {expected:.0} expected"
            ));
        }
        measured.excitation.live_amplitude_mm =
            rig_stats::descriptive::median(&std::mem::take(&mut self.live_amplitudes_mm));
        Ok(CaptureResult {
            excitation: measured.excitation,
            files: measured.files,
        })
    }

    fn environment(&mut self) -> Environment {
        let Some(sensor) = self.environment_sensor.as_mut() else {
            return Environment::default();
        };
        match self.rt.block_on(sensor.read()) {
            Ok(r) => Environment {
                temperature_c: Some(r.temperature_c),
                rh_percent: Some(r.rh_percent),
            },
            Err(e) => {
                eprintln!("rigd: warning: {e}; the entered temperature and humidity are kept for this run");
                Environment::default()
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::procedure::bench::AutoOperator;
    use crate::procedure::driver::{
        run_replicate, ReplicateOutcome, RunRecord, RunSink, SinkError,
    };
    use crate::procedure::machine::{Replicate, State, Transition};
    use rig_config::campaign::ProcedureSpec;
    use rig_config::treatment::study_treatments;

    #[derive(Default)]
    struct Memory {
        states: Vec<State>,
        samples: usize,
    }

    impl RunSink for Memory {
        fn transition(&mut self, t: &Transition) -> Result<(), SinkError> {
            self.states.push(t.to);
            Ok(())
        }
        fn balance_samples(&mut self, s: &[BalanceSample]) -> Result<(), SinkError> {
            self.samples += s.len();
            Ok(())
        }
        fn record(&mut self, _r: &RunRecord) -> Result<(), SinkError> {
            Ok(())
        }
    }

    fn one(
        treatment: usize,
        interrupt_after: Option<usize>,
    ) -> (ReplicateOutcome, Memory, RigBench) {
        let mut bench = RigBench::sim(3, ClockMode::AsFastAsPossible).unwrap();
        let t = study_treatments()[treatment].clone();
        bench.prepare(&t, 1);
        let procedure = ProcedureSpec {
            settle_s: 5.0,
            ..ProcedureSpec::default()
        };
        let mut machine = Replicate::new(t, procedure);
        let mut sink = Memory::default();
        let mut polls = 0;
        let mut interrupt = || {
            polls += 1;
            interrupt_after
                .filter(|n| polls == *n)
                .map(|_| "operator".to_string())
        };
        let out = run_replicate(
            &mut machine,
            &mut bench,
            &mut AutoOperator,
            &mut sink,
            &mut interrupt,
            &mut |_| {},
        )
        .unwrap();
        (out, sink, bench)
    }

    #[test]
    fn measures_the_study_excitation_in_closed_loop() {
        for (i, speed, amp) in [(0, 3500.0, 1.2), (1, 1750.0, 0.2)] {
            let (out, sink, _) = one(i, None);
            let ReplicateOutcome::Recorded(rec) = out else {
                panic!("{out:?}");
            };
            assert_eq!(sink.states.last(), Some(&State::Done));
            let s = rec.achieved_speed_rpm.unwrap();
            assert!((s - speed).abs() < 0.01 * speed, "speed {s}");
            let a = rec.excitation.amplitude_mm.unwrap();
            assert!((a - amp).abs() < 0.1 * amp, "amplitude {a}");
            let f = rec.excitation.frequency_hz.unwrap();
            assert!((f * 60.0 - speed).abs() < 0.01 * speed, "frequency {f}");
            assert!(rec.check.ok(), "{:?}", rec.check);
            let m = rec.mass_g.unwrap();
            assert!(m > 400.0 && m < 700.0, "{m}");
            assert!(!rec.captures.is_empty());
            assert!(sink.samples > 300);
        }
        // 1.2 mm at 58.33 Hz is 16.4 g: the crest clips, and the record says so, as a condition
        // of the treatment (by design), not as a warning.
        let (out, _, _) = one(0, None);
        let ReplicateOutcome::Recorded(rec) = out else {
            panic!()
        };
        assert!(rec
            .excitation
            .conditions
            .iter()
            .any(|f| f.contains("clipped")));
        assert!(!rec
            .excitation
            .quality_flags
            .iter()
            .any(|f| f.contains("clipped")));
    }

    #[test]
    fn the_stored_excitation_is_rigd_analyze_of_the_stored_capture() {
        let (out, _, _) = one(1, None);
        let ReplicateOutcome::Recorded(rec) = out else {
            panic!("{out:?}");
        };
        let file = rec
            .captures
            .iter()
            .find(|c| c.kind == crate::procedure::measure::ACCEL_CAPTURE_KIND)
            .expect("the accelerometer capture is kept");
        assert_eq!(file.extension, "jsonl");
        // What `rigd analyze FILE` does, on the stored bytes.
        let cap = crate::capture::read_capture_bytes(
            "stored",
            &file.bytes,
            &crate::capture::ReadOptions::default(),
        )
        .unwrap();
        assert_eq!(cap.format, crate::capture::Format::RigCapture);
        let report =
            rig_analysis::analyze(&cap.record, &rig_analysis::AnalysisOptions::default()).unwrap();
        assert_eq!(rec.excitation.amplitude_mm, Some(report.amplitude_mm));
        assert_eq!(rec.excitation.frequency_hz, Some(report.frequency_hz));
        assert_eq!(rec.excitation.speed_rpm, Some(report.speed_rpm));
        assert_eq!(rec.achieved_speed_rpm, Some(report.speed_rpm));
        assert!(rec.captures.iter().any(|c| c.kind == "analysis"));
        // About 30 s at the sensor's true rate, with arrival times (so the rate is measured).
        assert!(
            (report.duration_s - 30.0).abs() < 0.5,
            "{}",
            report.duration_s
        );
        assert!(
            (report.sample_rate_hz - 198.6).abs() < 0.2,
            "{}",
            report.sample_rate_hz
        );
        // The live per-second estimates agree with the full analysis.
        let live = rec.excitation.live_amplitude_mm.unwrap();
        assert!(
            (live - report.amplitude_mm).abs() < 0.05 * report.amplitude_mm,
            "{live}"
        );
    }

    #[test]
    fn a_paced_clock_runs_no_faster_than_asked() {
        let mut bench = RigBench::sim(4, ClockMode::Faster(40.0)).unwrap();
        let wall = std::time::Instant::now();
        let t = bench.now_s();
        bench.wait_until(t + 4.0);
        let wall_s = wall.elapsed().as_secs_f64();
        assert!(wall_s >= 0.095, "4 rig s at 40x took {wall_s} s");
        assert!((bench.now_s() - t - 4.0).abs() < 1e-6);
    }

    #[test]
    fn no_vibration_reads_no_tone_and_passes() {
        let (out, _, _) = one(2, None);
        let ReplicateOutcome::Recorded(rec) = out else {
            panic!("{out:?}");
        };
        assert_eq!(rec.excitation.amplitude_mm, Some(0.0));
        assert!(rec.check.ok());
    }

    #[test]
    fn abort_during_collection_stops_the_motor() {
        // Settle 5 s at 0.1 s polls, then spin-up and collect: poll 120 is mid-collection.
        let (out, sink, bench) = one(0, Some(120));
        assert!(
            matches!(out, ReplicateOutcome::Aborted { fault: false, .. }),
            "{out:?}"
        );
        assert_eq!(sink.states.last(), Some(&State::Aborted));
        assert!(sink.states.contains(&State::Collect));
        let sim = bench.sim.clone().unwrap();
        let _g = bench.rt.enter();
        assert_eq!(sim.duty(), 0.0);
    }
}
