//! The simulated bench (`--rig sim`, the default): one shared physical state advanced on the
//! rig clock, seen through a simulated motor, accelerometer, balance, metering drive and lab
//! probe. It is the one simulated bench: every simulated source (the `sim` rig and its factorial
//! configuration, the sim backends of a hardware rig, `rigd record --rig sim`) is a [`SimBench`].
//!
//! Physics, all in rig seconds:
//! - motor: speed follows the table's speed for the duty, less [`SimRigConfig::slip`], through a
//!   first-order lag of [`SimRigConfig::motor_tau_s`];
//! - hopper: vertical displacement `A sin φ`, a quarter of that horizontally in quadrature (the
//!   eccentric mass shakes in a plane), φ the integral of the motor speed. The amplitude follows
//!   the speed as `A = A_ref · (n / n_ref)^log2(6)` ([`amplitude_mm`]): through 0.2 mm at
//!   1750 r/min and 1.2 mm at 3500 r/min (the study's motor, [`AmplitudeSource::MotorSpeed`]),
//!   or through each treatment's amplitude at its speed ([`AmplitudeSource::Treatment`], for
//!   factorial designs that vary amplitude and frequency separately: the eccentric is set for
//!   each treatment, [`SimBench::set_treatment`]);
//! - accelerometer: the [`rig_analysis::synth::stream`] generator — 1 g on z plus the motion's
//!   acceleration, white noise, a random-walk bias, sampled at the true rate (198.6 Hz for the
//!   200 Hz setting), clipped at ±16 g by the real `55 61` frame encoding, delivered in BLE
//!   notifications of 1–4 frames with host stalls up to 240 ms;
//! - discharge: while the metering wheel turns, mass leaves the hopper for the tray at the
//!   [`discharge`] model's rate for the vibration intensity `Γ = (2πf)²A/g` of the moment, scaled
//!   by the wheel speed, with one standard-normal draw per wheel start (a replicate); an
//!   injected arch ([`ArchInjection`], `--inject-arch RUN:AT_S:DURATION_S`) stops it for its
//!   interval ([`SimBench::set_arches`]);
//! - balance: tray mass less tare, 0.01 g resolution, stable once no mass arrived for 1 s;
//! - lab probe: 21 ± 0.5 °C, 45 ± 3 % RH ([`SimBench::lab_probe`]).

pub mod discharge;

use crate::clock::Clock;
use crate::devices::environment::{EnvironmentReading, EnvironmentSensor};
use crate::devices::speed_table::SpeedTable;
use crate::devices::witmotion::chunk_samples;
use crate::devices::{
    AccelChunk, AccelInfo, AccelSettings, Accelerometer, Balance, BalanceReading, Device,
    DeviceError, DeviceResult, ErrorKind, MeteringDrive, Motor, MotorControl, MotorSettings,
    MotorStopper, StopContext,
};
use crate::rng::SplitMix64;
use async_trait::async_trait;
use firmware_protocol::balance::{write_mt_sics, BalanceReply, Unit};
use rig_analysis::synth::stream::{Drive, StreamSpec, SynthStream};
use std::sync::{Arc, Mutex, MutexGuard};

/// How the simulated hopper's vibration amplitude is set.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum AmplitudeSource {
    /// By the motor speed alone, as the study's eccentric-mass motor gives it: 0.2 mm at
    /// 1750 r/min, 1.2 mm at 3500 r/min.
    #[default]
    MotorSpeed,
    /// From each treatment: the eccentric is set so that the treatment's amplitude is reached at
    /// its speed ([`SimBench::set_treatment`]), for factorial designs.
    Treatment,
}

/// An arch injected into one run of the simulated rig (`--inject-arch RUN:AT_S:DURATION_S`):
/// in run `run` (its id, as `rigd campaign` and `rigd runs` print it), from `at_s` seconds
/// after the metering wheel starts, for `duration_s`, nothing leaves the hopper.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArchInjection {
    /// The run's id.
    pub run: i64,
    /// Start, s after the metering wheel started (the collection's start).
    pub at_s: f64,
    /// How long the arch holds, s.
    pub duration_s: f64,
}

impl ArchInjection {
    /// The form `--inject-arch` takes.
    pub const FORM: &'static str = "RUN:AT_S:DURATION_S, e.g. 3:10:5";
}

impl std::str::FromStr for ArchInjection {
    type Err = String;

    /// `RUN:AT_S:DURATION_S`: a run id ≥ 1, a start ≥ 0 s and a duration > 0 s; the error is
    /// one line naming the part that is wrong.
    fn from_str(text: &str) -> Result<Self, String> {
        let parts: Vec<&str> = text.split(':').map(str::trim).collect();
        let [run, at, duration] = parts.as_slice() else {
            return Err(format!(
                "{text:?}: three parts separated by colons wanted ({})",
                Self::FORM
            ));
        };
        let run = run.parse::<i64>().ok().filter(|r| *r >= 1).ok_or_else(|| {
            format!(
                "{text:?}: RUN {run:?} is not a run id (1, 2, …; {})",
                Self::FORM
            )
        })?;
        let seconds = |what: &str, v: &str, zero_ok: bool| {
            v.parse::<f64>()
                .ok()
                .filter(|x| x.is_finite() && (*x > 0.0 || (zero_ok && *x == 0.0)))
                .ok_or_else(|| {
                    let want = if zero_ok { "0 or more" } else { "more than 0" };
                    format!(
                        "{text:?}: {what} {v:?} is not a number of seconds, {want} ({})",
                        Self::FORM
                    )
                })
        };
        Ok(Self {
            run,
            at_s: seconds("AT_S", at, true)?,
            duration_s: seconds("DURATION_S", duration, false)?,
        })
    }
}

impl std::fmt::Display for ArchInjection {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}:{}:{}", self.run, self.at_s, self.duration_s)
    }
}

/// Knobs of the simulated bench.
#[derive(Debug, Clone, PartialEq)]
pub struct SimRigConfig {
    /// Seed of all randomness.
    pub seed: u64,
    /// The motor's duty-to-speed table (what the driver believes).
    pub speed_table: Vec<(f64, f64)>,
    /// Fraction by which the real motor runs under the table.
    pub slip: f64,
    /// First-order lag of the motor speed, s.
    pub motor_tau_s: f64,
    /// Duty limits.
    pub duty_min: f64,
    /// Duty limits.
    pub duty_max: f64,
    /// Soft-start ramp, s.
    pub ramp_s: f64,
    /// How the vibration amplitude is set.
    pub amplitude: AmplitudeSource,
    /// True sample rate relative to the nominal one (0.993 ⇒ 198.6 Hz at 200 Hz).
    pub rate_ratio: f64,
    /// Accelerometer white noise, g RMS per axis.
    pub noise_g: f64,
    /// Bias random walk, g per √s.
    pub drift_g_per_sqrt_s: f64,
    /// Metering-wheel speed at which the study's masses hold, r/min.
    pub nominal_wheel_rpm: f64,
    /// Urea in the hopper at start, g.
    pub hopper_g: f64,
    /// Is the lab temperature/RH probe ([`SimBench::lab_probe`]) fitted? Procedures that
    /// build on a bench read it when it is (`procedure::rig_bench::RigBench::sim_with`).
    pub lab_probe: bool,
}

impl Default for SimRigConfig {
    fn default() -> Self {
        Self {
            seed: 1,
            speed_table: rig_config::devices::default_speed_table(),
            slip: 0.015,
            motor_tau_s: 0.3,
            duty_min: 0.0,
            duty_max: 1.0,
            ramp_s: 2.0,
            amplitude: AmplitudeSource::MotorSpeed,
            rate_ratio: 0.993,
            noise_g: 0.02,
            drift_g_per_sqrt_s: 0.002,
            nominal_wheel_rpm: 30.0,
            hopper_g: 1000.0,
            lab_probe: false,
        }
    }
}

impl SimRigConfig {
    /// This simulated rig with a rig file's motor (`[devices.motor]`: speed table, duty range,
    /// ramp) and metering speed (`[devices.metering] rpm`): `--rig sim --rig-config RIG.toml`.
    pub fn with_rig_file(mut self, rig: &rig_config::RigConfig) -> Self {
        let m = &rig.devices.motor;
        self.speed_table = m.speed_table.clone();
        self.duty_min = m.duty_min;
        self.duty_max = m.duty_max;
        self.ramp_s = m.ramp_s;
        self.nominal_wheel_rpm = rig.devices.metering.rpm.max(1e-3);
        self
    }
}

/// The study's motor: 0.2 mm at 1750 r/min (and so 1.2 mm at 3500 r/min), as `(r/min, mm)`.
pub const STUDY_AMPLITUDE_REFERENCE: (f64, f64) = (1750.0, 0.2);

/// Hopper displacement amplitude (peak, mm) at a motor speed, for a motor that gives
/// `reference.1` mm at `reference.0` r/min: `A = A_ref (n/n_ref)^log2 6` (6 times the amplitude
/// at twice the speed, as the study's 0.2 mm at 1750 and 1.2 mm at 3500 r/min). 0 when either
/// is not positive.
pub fn amplitude_mm(rpm: f64, reference: (f64, f64)) -> f64 {
    let (ref_rpm, ref_mm) = reference;
    if rpm > 0.0 && ref_rpm > 0.0 && ref_mm > 0.0 && rpm.is_finite() {
        ref_mm * (rpm / ref_rpm).powf(6f64.log2())
    } else {
        0.0
    }
}

#[derive(Debug)]
struct State {
    cfg: SimRigConfig,
    table: SpeedTable,
    rng: SplitMix64,
    t_s: f64,
    // motor
    duty: f64,
    motor_rpm: f64,
    /// (r/min, mm) the amplitude law passes through.
    amplitude_reference: (f64, f64),
    // accelerometer
    accel: SynthStream,
    streaming: bool,
    // discharge
    wheel_rpm: f64,
    replicate_z: f64,
    /// When the metering wheel last started, rig s.
    wheel_started_s: f64,
    /// Injected arches of the replicate: (from, to) s after the wheel starts.
    arches: Vec<(f64, f64)>,
    hopper_g: f64,
    tray_g: f64,
    tare_g: f64,
    last_mass_in_s: f64,
    // lab probe
    lab_rng: SplitMix64,
}

impl State {
    fn amplitude_now_mm(&self) -> f64 {
        amplitude_mm(self.motor_rpm, self.amplitude_reference)
    }

    /// How long of `[a, b]` (rig s) an injected arch holds the discharge up.
    fn arched_s(&self, a: f64, b: f64) -> f64 {
        let t0 = self.wheel_started_s;
        self.arches
            .iter()
            .map(|&(from, to)| ((t0 + to).min(b) - (t0 + from).max(a)).max(0.0))
            .sum::<f64>()
            .min(b - a)
    }

    fn advance_to(&mut self, t: f64) {
        while self.t_s < t {
            let step_end = (self.t_s + 1e-3).min(t);
            let dt = step_end - self.t_s;
            // The simulated motor: first-order lag towards the table's speed less the slip.
            let target = self.table.rpm_for_duty(self.duty) * (1.0 - self.cfg.slip);
            let a = (dt / self.cfg.motor_tau_s.max(1e-3)).min(1.0);
            self.motor_rpm += (target - self.motor_rpm) * a;
            // The hopper's vibration, as the accelerometer sees it.
            let drive = Drive {
                frequency_hz: self.motor_rpm.max(0.0) / 60.0,
                amplitude_mm: self.amplitude_now_mm(),
            };
            if self.streaming {
                self.accel.advance(step_end, drive);
            } else {
                self.accel.skip(step_end, drive);
            }
            // Discharge at the intensity of the moment.
            if self.wheel_rpm > 0.0 && self.hopper_g > 0.0 {
                let gamma = discharge::intensity(drive.frequency_hz, drive.amplitude_mm);
                let rate = discharge::replicate_mass_g(gamma, self.replicate_z) / 30.0
                    * (self.wheel_rpm / self.cfg.nominal_wheel_rpm.max(1e-6));
                let flowing = dt - self.arched_s(self.t_s, step_end);
                let dm = (rate * flowing).min(self.hopper_g);
                self.hopper_g -= dm;
                self.tray_g += dm;
                if dm > 0.0 {
                    self.last_mass_in_s = step_end;
                }
            }
            self.t_s = step_end;
        }
    }
}

/// The shared simulated bench; clone it to hand to the devices and to tests.
#[derive(Debug, Clone)]
pub struct SimBench {
    state: Arc<Mutex<State>>,
    clock: Clock,
}

impl SimBench {
    /// A bench at rest on `clock`.
    pub fn new(cfg: SimRigConfig, clock: Clock) -> Self {
        let t_s = clock.now_s();
        let accel = SynthStream::new(
            StreamSpec {
                direction: [0.0, 0.0, 1.0],
                minor_direction: [1.0, 0.0, 0.0],
                minor_ratio: 0.25,
                gravity_g: [0.0, 0.0, 1.0],
                noise_g: cfg.noise_g,
                drift_g_per_sqrt_s: cfg.drift_g_per_sqrt_s,
                nominal_rate_hz: 200.0,
                rate_ratio: cfg.rate_ratio,
                seed: cfg.seed ^ 0xACCE_1E50_0000_0001,
            },
            t_s,
        );
        let state = State {
            table: SpeedTable::new(cfg.speed_table.clone()),
            rng: SplitMix64::new(cfg.seed),
            t_s,
            duty: 0.0,
            motor_rpm: 0.0,
            amplitude_reference: STUDY_AMPLITUDE_REFERENCE,
            accel,
            streaming: false,
            wheel_rpm: 0.0,
            replicate_z: 0.0,
            wheel_started_s: f64::NEG_INFINITY,
            arches: Vec::new(),
            hopper_g: cfg.hopper_g,
            tray_g: 0.0,
            tare_g: 0.0,
            last_mass_in_s: f64::NEG_INFINITY,
            lab_rng: SplitMix64::new(cfg.seed ^ 0x1AB0_9E0B_E000_0001),
            cfg,
        };
        Self {
            state: Arc::new(Mutex::new(state)),
            clock,
        }
    }

    /// Set the bench up for a treatment at `speed_rpm` and `amplitude_mm`: with
    /// [`AmplitudeSource::Treatment`] the eccentric is set so that the amplitude law passes
    /// through the treatment's amplitude at its speed; with [`AmplitudeSource::MotorSpeed`] the
    /// motor is what it is and nothing changes.
    pub fn set_treatment(&self, speed_rpm: f64, amplitude_mm: f64) {
        let mut s = self.advanced();
        if s.cfg.amplitude == AmplitudeSource::Treatment {
            s.amplitude_reference = (speed_rpm, amplitude_mm);
        }
    }

    /// Arch the hopper in the replicates to come: from each `(at_s, duration_s)` after the
    /// metering wheel starts, for that long, nothing leaves the hopper (the wheel turns empty
    /// flutes under the arch). An empty list clears them.
    pub fn set_arches(&self, arches: &[(f64, f64)]) {
        let mut s = self.advanced();
        s.arches = arches
            .iter()
            .filter(|(at, d)| at.is_finite() && d.is_finite() && *at >= 0.0 && *d > 0.0)
            .map(|&(at, d)| (at, at + d))
            .collect();
    }

    /// Hopper displacement amplitude now, mm (truth).
    pub fn amplitude_now_mm(&self) -> f64 {
        self.advanced().amplitude_now_mm()
    }

    /// Vibration intensity Γ = (2πf)²A/g now (truth): the [`discharge`] model's variable.
    pub fn intensity_now(&self) -> f64 {
        let s = self.advanced();
        discharge::intensity(s.motor_rpm / 60.0, s.amplitude_now_mm())
    }

    /// The standard-normal draw of the replicate under way or last run (drawn when the metering
    /// wheel starts; truth, for tests): the replicate discharges
    /// [`discharge::replicate_mass_g`]`(Γ, z)` per 30 s at nominal wheel speed.
    pub fn replicate_z(&self) -> f64 {
        self.lock().replicate_z
    }

    /// The bench's lab temperature and humidity probe.
    pub fn lab_probe(&self) -> SimLabProbe {
        SimLabProbe {
            bench: self.clone(),
        }
    }

    fn lock(&self) -> MutexGuard<'_, State> {
        // A panic elsewhere must not stop the motor from being stopped: ignore poisoning.
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// The motor's stopper: from the panic hook only if the bench is not locked (the panicking
    /// code may hold it; the guard's drop stops it then).
    fn stop_motor(&self, cx: StopContext) {
        if let Some(mut s) = cx.lock(&self.state) {
            s.duty = 0.0;
        }
    }

    fn advanced(&self) -> MutexGuard<'_, State> {
        let now = self.clock.now_s();
        let mut s = self.lock();
        s.advance_to(now);
        s
    }

    /// True motor speed now, r/min.
    pub fn motor_rpm(&self) -> f64 {
        self.advanced().motor_rpm
    }

    /// Duty now applied.
    pub fn duty(&self) -> f64 {
        self.lock().duty
    }

    /// Put `mass_g` of urea into the hopper (the procedure's "load" step).
    pub fn load_hopper_g(&self, mass_g: f64) {
        self.advanced().hopper_g += mass_g.max(0.0);
    }

    /// Urea left in the hopper, g.
    pub fn hopper_g(&self) -> f64 {
        self.advanced().hopper_g
    }

    /// Empty the collection tray (between replicates).
    pub fn empty_tray(&self) {
        self.advanced().tray_g = 0.0;
    }

    /// Mass in the tray, g (truth, before tare and rounding).
    pub fn tray_g(&self) -> f64 {
        self.advanced().tray_g
    }

    /// The four simulated devices on this bench, the motor under the configured speed table,
    /// duty limits and ramp.
    pub fn devices(&self) -> (MotorControl, SimAccelerometer, SimBalance, SimMeteringDrive) {
        let settings = {
            let c = &self.lock().cfg;
            MotorSettings::new(c.speed_table.clone(), c.duty_min, c.duty_max, c.ramp_s)
        };
        let motor = SimMotor {
            bench: self.clone(),
        };
        (
            MotorControl::new(motor, settings),
            SimAccelerometer {
                bench: self.clone(),
                connected: false,
                next_index: 0,
            },
            SimBalance {
                bench: self.clone(),
            },
            SimMeteringDrive {
                bench: self.clone(),
            },
        )
    }
}

/// The simulated motor's driver.
#[derive(Debug, Clone)]
pub struct SimMotor {
    bench: SimBench,
}

impl Device for SimMotor {
    fn name(&self) -> String {
        "motor backend sim".to_string()
    }
}

#[async_trait]
impl Motor for SimMotor {
    async fn set_duty(&mut self, duty: f64) -> DeviceResult<f64> {
        if !duty.is_finite() {
            return Err(DeviceError::new(
                self.name(),
                ErrorKind::InvalidArgument,
                "duty is not a number",
            ));
        }
        let d = duty.clamp(0.0, 1.0);
        self.bench.advanced().duty = d;
        Ok(d)
    }

    async fn duty(&mut self) -> DeviceResult<f64> {
        Ok(self.bench.duty())
    }

    async fn stop(&mut self) -> DeviceResult<()> {
        self.bench.advanced().duty = 0.0;
        Ok(())
    }

    fn stopper(&self) -> MotorStopper {
        let bench = self.bench.clone();
        MotorStopper::new(move |cx| bench.stop_motor(cx))
    }
}

/// The simulated accelerometer: real `55 61` frames from the [`rig_analysis::synth::stream`]
/// generator, one BLE notification per chunk.
#[derive(Debug)]
pub struct SimAccelerometer {
    bench: SimBench,
    connected: bool,
    next_index: u64,
}

impl Device for SimAccelerometer {
    fn name(&self) -> String {
        "accelerometer backend sim".to_string()
    }
}

#[async_trait]
impl Accelerometer for SimAccelerometer {
    async fn connect(&mut self) -> DeviceResult<()> {
        self.connected = true;
        let mut s = self.bench.advanced();
        s.streaming = true;
        let now = s.t_s;
        s.accel.restart(now);
        Ok(())
    }

    async fn configure(&mut self, wanted: AccelSettings) -> DeviceResult<AccelSettings> {
        if !self.connected {
            return Err(DeviceError::new(
                self.name(),
                ErrorKind::Disconnected,
                "not connected",
            ));
        }
        let rate = if [10.0, 50.0, 100.0, 200.0].contains(&wanted.rate_hz) {
            wanted.rate_hz
        } else {
            10.0
        };
        let mut s = self.bench.advanced();
        let now = s.t_s;
        s.accel.set_nominal_rate_hz(rate, now);
        Ok(AccelSettings {
            rate_hz: rate,
            bandwidth_hz: wanted.bandwidth_hz,
        })
    }

    async fn next_chunk(&mut self) -> DeviceResult<AccelChunk> {
        if !self.connected {
            return Err(DeviceError::new(
                self.name(),
                ErrorKind::Disconnected,
                "not connected",
            ));
        }
        loop {
            let notification = self.bench.lock().accel.next_notification();
            let t = notification.t_host_s;
            self.bench.clock.sleep_until_s(t).await;
            let (samples, rate) = {
                let mut s = self.bench.lock();
                s.advance_to(t);
                (s.accel.take(&notification), s.accel.nominal_rate_hz())
            };
            if samples.is_empty() {
                continue;
            }
            let raws: Vec<[i16; 3]> = samples.iter().map(|x| x.frame.acc_raw).collect();
            let mut bytes = Vec::with_capacity(raws.len() * 20);
            for x in &samples {
                bytes.extend_from_slice(&x.frame.encode());
            }
            let samples = chunk_samples(t, self.next_index, rate, &raws);
            self.next_index += raws.len() as u64;
            return Ok(AccelChunk {
                t_host_s: t,
                bytes,
                samples,
            });
        }
    }

    async fn info(&mut self) -> DeviceResult<AccelInfo> {
        Ok(AccelInfo {
            battery_v: Some(3.95),
            temperature_c: Some(22.5),
            firmware: Some("sim".to_string()),
        })
    }

    async fn disconnect(&mut self) -> DeviceResult<()> {
        self.connected = false;
        self.bench.advanced().streaming = false;
        Ok(())
    }
}

/// The simulated balance.
#[derive(Debug, Clone)]
pub struct SimBalance {
    bench: SimBench,
}

impl SimBalance {
    fn reading(&self) -> BalanceReading {
        let s = self.bench.advanced();
        let mass_g = ((s.tray_g - s.tare_g) * 100.0).round() / 100.0;
        let stable = s.t_s - s.last_mass_in_s >= 1.0;
        // The reply an MT-SICS balance would give, as its codec writes it.
        let reply = BalanceReply::Reading(firmware_protocol::balance::Weight {
            value: mass_g,
            unit: Unit::Gram,
            stable,
            decimals: 2,
        });
        let mut buf = [0u8; 64];
        let raw = write_mt_sics(&reply, &mut buf)
            .ok()
            .and_then(|n| std::str::from_utf8(&buf[..n]).ok())
            .map(|t| t.trim_end().to_string())
            .unwrap_or_default();
        BalanceReading {
            t_rig_s: s.t_s,
            mass_g,
            stable,
            raw,
        }
    }
}

impl Device for SimBalance {
    fn name(&self) -> String {
        "balance backend sim".to_string()
    }
}

#[async_trait]
impl Balance for SimBalance {
    async fn tare(&mut self) -> DeviceResult<()> {
        let mut s = self.bench.advanced();
        s.tare_g = s.tray_g;
        Ok(())
    }

    async fn read_stable(&mut self) -> DeviceResult<BalanceReading> {
        let deadline = self.bench.clock.now_s() + 10.0;
        loop {
            let r = self.reading();
            if r.stable {
                return Ok(r);
            }
            if self.bench.clock.now_s() >= deadline {
                return Err(DeviceError::new(
                    self.name(),
                    ErrorKind::Unstable,
                    "no stable reading within 10 s; is the metering wheel still turning?",
                ));
            }
            self.bench.clock.sleep_s(0.1).await;
        }
    }

    async fn read(&mut self) -> DeviceResult<BalanceReading> {
        Ok(self.reading())
    }
}

/// The simulated metering-wheel drive.
#[derive(Debug, Clone)]
pub struct SimMeteringDrive {
    bench: SimBench,
}

impl Device for SimMeteringDrive {
    fn name(&self) -> String {
        "metering backend sim".to_string()
    }
}

#[async_trait]
impl MeteringDrive for SimMeteringDrive {
    async fn set_speed_rpm(&mut self, rpm: f64) -> DeviceResult<()> {
        if !rpm.is_finite() || rpm < 0.0 {
            return Err(DeviceError::new(
                self.name(),
                ErrorKind::InvalidArgument,
                format!("wheel speed {rpm} r/min: must be 0 or positive"),
            ));
        }
        let mut s = self.bench.advanced();
        if s.wheel_rpm == 0.0 && rpm > 0.0 {
            s.replicate_z = s.rng.normal();
            s.wheel_started_s = s.t_s;
        }
        s.wheel_rpm = rpm;
        Ok(())
    }

    async fn speed_rpm(&mut self) -> DeviceResult<f64> {
        Ok(self.bench.lock().wheel_rpm)
    }
}

/// The simulated lab temperature and humidity probe: 21 °C and 45 % RH with a little scatter.
#[derive(Debug, Clone)]
pub struct SimLabProbe {
    bench: SimBench,
}

impl Device for SimLabProbe {
    fn name(&self) -> String {
        "environment backend sim".to_string()
    }
}

#[async_trait]
impl EnvironmentSensor for SimLabProbe {
    async fn read(&mut self) -> DeviceResult<EnvironmentReading> {
        let mut s = self.bench.lock();
        Ok(EnvironmentReading {
            temperature_c: 21.0 + 0.5 * s.lab_rng.normal(),
            rh_percent: 45.0 + 3.0 * s.lab_rng.normal(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::clock::ClockMode;
    use crate::devices::ramp::DutyLimits;

    #[test]
    fn amplitude_follows_the_speed_or_the_treatment() {
        // The study's motor: 0.2 mm at 1750 r/min, 1.2 mm at 3500 r/min.
        let study = STUDY_AMPLITUDE_REFERENCE;
        assert!((amplitude_mm(1750.0, study) - 0.2).abs() < 1e-12);
        assert!((amplitude_mm(3500.0, study) - 1.2).abs() < 1e-9);
        assert_eq!(amplitude_mm(0.0, study), 0.0);
        assert_eq!(amplitude_mm(f64::NAN, study), 0.0);
        // A treatment's own amplitude at its own speed (58.33 Hz at 0.2 mm).
        assert!((amplitude_mm(3500.0, (3500.0, 0.2)) - 0.2).abs() < 1e-12);
        assert_eq!(amplitude_mm(3500.0, (0.0, 0.0)), 0.0);
    }

    #[test]
    fn motor_lags_and_slips() {
        let rt = ClockMode::AsFastAsPossible.runtime().unwrap();
        rt.block_on(async {
            let clock = Clock::start(ClockMode::AsFastAsPossible);
            let bench = SimBench::new(SimRigConfig::default(), clock);
            let (mut motor, ..) = bench.devices();
            let duty = motor.duty_for_rpm(3500.0);
            motor.set_duty(duty).await.unwrap();
            clock.sleep_s(0.3).await;
            let early = bench.motor_rpm();
            assert!(early > 1800.0 && early < 2700.0, "{early}");
            clock.sleep_s(3.0).await;
            let late = bench.motor_rpm();
            assert!((late - 3500.0 * 0.985).abs() < 5.0, "{late}");
            motor.stopper().stop();
            clock.sleep_s(3.0).await;
            assert!(bench.motor_rpm() < 10.0);
        });
    }

    #[test]
    fn motor_keeps_the_configured_duty_limits_and_its_ramp_stays_inside() {
        let rt = ClockMode::AsFastAsPossible.runtime().unwrap();
        rt.block_on(async {
            let clock = Clock::start(ClockMode::AsFastAsPossible);
            let cfg = SimRigConfig {
                duty_min: 0.2,
                duty_max: 0.8,
                ..SimRigConfig::default()
            };
            let bench = SimBench::new(cfg, clock);
            let (mut motor, ..) = bench.devices();
            assert_eq!(motor.duty_limits(), DutyLimits::new(0.2, 0.8));
            motor.set_duty(0.05).await.unwrap();
            assert_eq!(motor.duty().await.unwrap(), 0.2);
            motor.set_duty(0.95).await.unwrap();
            assert_eq!(motor.duty().await.unwrap(), 0.8);
            motor.set_duty(-1.0).await.unwrap();
            assert_eq!(motor.duty().await.unwrap(), 0.0);
            assert!(motor.set_duty(f64::NAN).await.is_err());
            assert_eq!(motor.duty_for_rpm(1e6), 0.8);
            // A ramp to full speed ends at the limit, not above it.
            motor.set_target_rpm(1e6, &clock).await.unwrap();
            assert_eq!(motor.duty().await.unwrap(), 0.8);
            motor.stop().await.unwrap();
        });
    }

    /// One 30 s replicate at `rpm` (motor settled, wheel at 30 r/min), weighed.
    async fn replicate_g(bench: &SimBench, clock: Clock, rpm: f64) -> f64 {
        let (mut motor, _, mut balance, mut wheel) = bench.devices();
        if rpm > 0.0 {
            motor.set_target_rpm(rpm, &clock).await.unwrap();
        }
        clock.sleep_s(3.0).await; // past the lag
        balance.tare().await.unwrap();
        wheel.set_speed_rpm(30.0).await.unwrap();
        clock.sleep_s(30.0).await;
        wheel.set_speed_rpm(0.0).await.unwrap();
        motor.stop().await.unwrap();
        let r = balance.read_stable().await.unwrap();
        assert!(r.raw.starts_with("S S"), "{}", r.raw);
        r.mass_g
    }

    /// Sample mean and SD.
    fn mean_sd(x: &[f64]) -> (f64, f64) {
        let n = x.len() as f64;
        let mean = x.iter().sum::<f64>() / n;
        let var = x.iter().map(|m| (m - mean).powi(2)).sum::<f64>() / (n - 1.0);
        (mean, var.sqrt())
    }

    #[test]
    fn discharge_matches_the_study_over_replicates() {
        let rt = ClockMode::AsFastAsPossible.runtime().unwrap();
        rt.block_on(async {
            let clock = Clock::start(ClockMode::AsFastAsPossible);
            // Table 14 at 3500 r/min (1.2 mm): 566.808 g, SD 20.565 g; a motor without slip
            // runs at the setting itself.
            let mut masses = Vec::new();
            for seed in 0..16 {
                let cfg = SimRigConfig {
                    seed,
                    slip: 0.0,
                    noise_g: 0.0,
                    ..SimRigConfig::default()
                };
                let bench = SimBench::new(cfg, clock);
                masses.push(replicate_g(&bench, clock, 3500.0).await);
                let gamma = bench.intensity_now();
                assert!(gamma < 1e-3, "motor stopped after the run: Γ {gamma}");
            }
            let (mean, sd) = mean_sd(&masses);
            let n = masses.len() as f64;
            assert!((mean - 566.808).abs() < 3.5 * 20.565 / n.sqrt(), "{mean}");
            // SD: ±3.5 standard errors of a normal sample's SD, σ/√(2(n−1)).
            assert!(
                (sd - 20.565).abs() < 3.5 * 20.565 / (2.0 * (n - 1.0)).sqrt(),
                "{sd}"
            );
        });
    }

    #[test]
    fn treatment_amplitude_is_set_for_each_treatment_and_drives_the_discharge() {
        let rt = ClockMode::AsFastAsPossible.runtime().unwrap();
        rt.block_on(async {
            let clock = Clock::start(ClockMode::AsFastAsPossible);
            let cfg = SimRigConfig {
                slip: 0.0,
                amplitude: AmplitudeSource::Treatment,
                ..SimRigConfig::default()
            };
            let bench = SimBench::new(cfg, clock);
            let (mut motor, ..) = bench.devices();
            bench.set_treatment(3500.0, 0.2);
            motor.set_target_rpm(3500.0, &clock).await.unwrap();
            clock.sleep_s(3.0).await;
            assert!((bench.amplitude_now_mm() - 0.2).abs() < 1e-3);
            // Γ = (2π · 3500/60)² · 0.2 mm / g = 2.74.
            let want = (std::f64::consts::TAU * 3500.0 / 60.0).powi(2) * 0.2e-3 / 9.80665;
            assert!(
                (bench.intensity_now() - want).abs() < 0.01,
                "{}",
                bench.intensity_now()
            );
            motor.stop().await.unwrap();
            // The study's motor ignores the treatment's amplitude.
            let bench = SimBench::new(SimRigConfig::default(), clock);
            bench.set_treatment(3500.0, 0.2);
            let (mut motor, ..) = bench.devices();
            motor.set_target_rpm(3500.0, &clock).await.unwrap();
            clock.sleep_s(3.0).await;
            let a = bench.amplitude_now_mm();
            // 1.5 % slip: 1.2 mm × 0.985^log2(6).
            assert!((a - 1.2 * 0.985f64.powf(6f64.log2())).abs() < 0.01, "{a}");
            motor.stop().await.unwrap();
        });
    }

    #[test]
    fn an_injected_arch_stops_the_discharge_for_exactly_its_interval() {
        let rt = ClockMode::AsFastAsPossible.runtime().unwrap();
        rt.block_on(async {
            let clock = Clock::start(ClockMode::AsFastAsPossible);
            let bench = SimBench::new(SimRigConfig::default(), clock);
            // Two arches: 10–15 s and 20.5–22 s of the 30 s collection, without vibration.
            bench.set_arches(&[(10.0, 5.0), (20.5, 1.5)]);
            let (_, _, mut balance, mut wheel) = bench.devices();
            balance.tare().await.unwrap();
            wheel.set_speed_rpm(30.0).await.unwrap();
            let rate = discharge::replicate_mass_g(0.0, bench.replicate_z()) / 30.0;
            clock.sleep_s(12.0).await;
            let at_12 = balance.read().await.unwrap().mass_g;
            clock.sleep_s(2.0).await;
            let at_14 = balance.read().await.unwrap().mass_g;
            assert!((at_12 - 10.0 * rate).abs() < 0.02, "{at_12} {rate}");
            assert_eq!(at_12, at_14, "nothing falls under the arch");
            clock.sleep_s(16.0).await;
            wheel.set_speed_rpm(0.0).await.unwrap();
            let r = balance.read_stable().await.unwrap();
            // 30 s less the 6.5 s arched.
            assert!((r.mass_g - 23.5 * rate).abs() < 0.02, "{} {rate}", r.mass_g);
            // Cleared: the next replicate flows throughout.
            bench.set_arches(&[]);
            bench.empty_tray();
            balance.tare().await.unwrap();
            wheel.set_speed_rpm(30.0).await.unwrap();
            let rate = discharge::replicate_mass_g(0.0, bench.replicate_z()) / 30.0;
            clock.sleep_s(30.0).await;
            wheel.set_speed_rpm(0.0).await.unwrap();
            let r = balance.read_stable().await.unwrap();
            assert!((r.mass_g - 30.0 * rate).abs() < 0.02, "{} {rate}", r.mass_g);
        });
    }

    #[test]
    fn inject_arch_parses_its_three_parts_and_names_what_is_wrong() {
        let a: ArchInjection = "3:10:5".parse().unwrap();
        assert_eq!(
            a,
            ArchInjection {
                run: 3,
                at_s: 10.0,
                duration_s: 5.0
            }
        );
        assert_eq!(a.to_string().parse::<ArchInjection>(), Ok(a));
        assert_eq!("1:0:0.5".parse::<ArchInjection>().map(|a| a.at_s), Ok(0.0));
        for (bad, names) in [
            ("3:10", "three parts"),
            ("3:10:5:1", "three parts"),
            ("x:10:5", "RUN \"x\""),
            ("0:10:5", "RUN \"0\""),
            ("-2:10:5", "RUN \"-2\""),
            ("3:soon:5", "AT_S \"soon\""),
            ("3:-1:5", "AT_S \"-1\""),
            ("3:nan:5", "AT_S \"nan\""),
            ("3:10:0", "DURATION_S \"0\""),
            ("3:10:inf", "DURATION_S \"inf\""),
        ] {
            let e = bad.parse::<ArchInjection>().unwrap_err();
            assert!(
                e.contains(names) && e.contains(ArchInjection::FORM),
                "{bad}: {e}"
            );
            assert!(!e.contains('\n'), "{e}");
        }
    }

    #[test]
    fn the_lab_probe_reads_about_21_c_and_45_percent() {
        let rt = ClockMode::AsFastAsPossible.runtime().unwrap();
        rt.block_on(async {
            let bench = SimBench::new(
                SimRigConfig::default(),
                Clock::start(ClockMode::AsFastAsPossible),
            );
            let mut probe = bench.lab_probe();
            for _ in 0..20 {
                let r = probe.read().await.unwrap();
                assert!((r.temperature_c - 21.0).abs() < 3.0, "{r:?}");
                assert!((r.rh_percent - 45.0).abs() < 15.0, "{r:?}");
            }
        });
    }
}
