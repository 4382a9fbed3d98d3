//! The simulated bench (`--rig sim`, the default): one shared physical state advanced on the
//! rig clock, seen through a simulated motor, accelerometer, balance and metering drive.
//!
//! Physics, all in rig seconds:
//! - motor: speed follows the table's speed for the duty, less [`SimConfig::slip`], through a
//!   first-order lag of [`SimConfig::motor_tau_s`];
//! - hopper: vertical displacement `A sin φ` with `A = 0.2 mm · (rpm/1750)^log2(6)` (0.2 mm at
//!   1750 r/min, 1.2 mm at 3500), a quarter of that horizontally in quadrature (the eccentric
//!   mass shakes in a plane), φ the integral of the motor speed;
//! - accelerometer: 1 g on z plus the motion's acceleration, white noise, a slow random-walk
//!   bias, sampled at the true rate (198.6 Hz for the 200 Hz setting), clipped at ±16 g by the
//!   real `55 61` frame encoding, delivered in bursts (10–30 ms, now and then 100–240 ms);
//! - discharge: while the metering wheel turns, mass leaves the hopper for the tray at
//!   `m30(rpm)/30 s` scaled by the wheel speed, where `m30` is the quadratic through the study's
//!   means (464.305 g at rest, 492.435 g at 1750 r/min, 566.808 g at 3500 r/min), times
//!   `1 + cv(rpm)·z` with `z` one standard normal drawn per wheel start (a replicate) and `cv`
//!   interpolated between the study's CVs (4.303 %, 3.580 %, 3.628 %);
//! - balance: tray mass less tare, 0.01 g resolution, stable once no mass arrived for 1 s.

use crate::clock::Clock;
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
use firmware_protocol::witmotion::{StreamFrame, STANDARD_GRAVITY_MS2};
use std::sync::{Arc, Mutex, MutexGuard};

/// Knobs of the simulated bench.
#[derive(Debug, Clone, PartialEq)]
pub struct SimConfig {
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
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            seed: 1,
            speed_table: rig_config::devices::default_speed_table(),
            slip: 0.015,
            motor_tau_s: 0.3,
            duty_min: 0.0,
            duty_max: 1.0,
            ramp_s: 2.0,
            rate_ratio: 0.993,
            noise_g: 0.02,
            drift_g_per_sqrt_s: 0.002,
            nominal_wheel_rpm: 30.0,
            hopper_g: 1000.0,
        }
    }
}

/// Hopper displacement amplitude (peak, mm) at a motor speed.
pub fn amplitude_mm(rpm: f64) -> f64 {
    if rpm <= 0.0 {
        0.0
    } else {
        0.2 * (rpm / 1750.0).powf(6f64.log2())
    }
}

/// Mean mass discharged in 30 s at a motor speed (quadratic through the study's three means).
pub fn mean_mass_30s_g(rpm: f64) -> f64 {
    let r = (rpm.max(0.0)) / 1750.0;
    // m = a + b r + c r² through (0, 464.305), (1, 492.435), (2, 566.808).
    let a = 464.305;
    let c = (566.808 - 2.0 * 492.435 + a) / 2.0;
    let b = 492.435 - a - c;
    a + b * r + c * r * r
}

/// Coefficient of variation of the discharged mass at a motor speed (linear between the study's).
pub fn cv_at(rpm: f64) -> f64 {
    let r = (rpm.max(0.0) / 1750.0).min(2.0);
    if r <= 1.0 {
        0.04303 + (0.03580 - 0.04303) * r
    } else {
        0.03580 + (0.03628 - 0.03580) * (r - 1.0)
    }
}

#[derive(Debug)]
struct State {
    cfg: SimConfig,
    table: SpeedTable,
    rng: SplitMix64,
    t_s: f64,
    duty: f64,
    motor_rpm: f64,
    phase_rad: f64,
    bias_g: [f64; 3],
    // accelerometer
    nominal_rate_hz: f64,
    next_sample: u64,
    pending: Vec<(f64, [i16; 3])>,
    // discharge
    wheel_rpm: f64,
    replicate_z: f64,
    hopper_g: f64,
    tray_g: f64,
    tare_g: f64,
    last_mass_in_s: f64,
}

impl State {
    fn advance_to(&mut self, t: f64) {
        while self.t_s < t {
            let t_sample = self.next_sample as f64 / (self.nominal_rate_hz * self.cfg.rate_ratio);
            let step_end = (self.t_s + 1e-3).min(t).min(t_sample.max(self.t_s));
            let dt = step_end - self.t_s;
            if dt > 0.0 {
                let target = self.table.rpm_for_duty(self.duty) * (1.0 - self.cfg.slip);
                let a = (dt / self.cfg.motor_tau_s.max(1e-3)).min(1.0);
                let before = self.motor_rpm;
                self.motor_rpm += (target - self.motor_rpm) * a;
                self.phase_rad +=
                    std::f64::consts::TAU * 0.5 * (before + self.motor_rpm) / 60.0 * dt;
                let walk = self.cfg.drift_g_per_sqrt_s * dt.sqrt();
                for b in &mut self.bias_g {
                    *b += walk * self.rng.normal();
                }
                if self.wheel_rpm > 0.0 && self.hopper_g > 0.0 {
                    let factor = (1.0 + cv_at(self.motor_rpm) * self.replicate_z).max(0.3);
                    let rate = mean_mass_30s_g(self.motor_rpm) / 30.0
                        * factor
                        * (self.wheel_rpm / self.cfg.nominal_wheel_rpm.max(1e-6));
                    let dm = (rate * dt).min(self.hopper_g);
                    self.hopper_g -= dm;
                    self.tray_g += dm;
                    if dm > 0.0 {
                        self.last_mass_in_s = step_end;
                    }
                }
                self.t_s = step_end;
            }
            if self.t_s >= t_sample {
                self.emit_sample(t_sample);
            }
        }
    }

    fn emit_sample(&mut self, t_sample: f64) {
        let rpm = self.motor_rpm.max(0.0);
        let w = std::f64::consts::TAU * rpm / 60.0;
        let a_m = amplitude_mm(rpm) / 1000.0;
        let peak_g = w * w * a_m / STANDARD_GRAVITY_MS2;
        let (s, c) = self.phase_rad.sin_cos();
        let n = self.cfg.noise_g;
        let acc = [
            -0.25 * peak_g * c + self.bias_g[0] + n * self.rng.normal(),
            self.bias_g[1] + n * self.rng.normal(),
            1.0 - peak_g * s + self.bias_g[2] + n * self.rng.normal(),
        ];
        let frame = StreamFrame::from_physical(acc, [0.0; 3], [0.0; 3]);
        self.pending.push((t_sample, frame.acc_raw));
        self.next_sample += 1;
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
    pub fn new(cfg: SimConfig, clock: Clock) -> Self {
        let state = State {
            table: SpeedTable::new(cfg.speed_table.clone()),
            rng: SplitMix64::new(cfg.seed),
            t_s: clock.now_s(),
            duty: 0.0,
            motor_rpm: 0.0,
            phase_rad: 0.0,
            bias_g: [0.0; 3],
            nominal_rate_hz: 200.0,
            next_sample: 0,
            pending: Vec::new(),
            wheel_rpm: 0.0,
            replicate_z: 0.0,
            hopper_g: cfg.hopper_g,
            tray_g: 0.0,
            tare_g: 0.0,
            last_mass_in_s: f64::NEG_INFINITY,
            cfg,
        };
        Self {
            state: Arc::new(Mutex::new(state)),
            clock,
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
                next_delivery_s: 0.0,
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

/// The simulated accelerometer: real `55 61` frames in bursts.
#[derive(Debug)]
pub struct SimAccelerometer {
    bench: SimBench,
    connected: bool,
    next_delivery_s: f64,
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
        s.pending.clear();
        self.next_delivery_s = s.t_s;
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
        s.nominal_rate_hz = rate;
        s.next_sample = (s.t_s * rate * s.cfg.rate_ratio).ceil() as u64;
        s.pending.clear();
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
            let gap = {
                let mut s = self.bench.lock();
                let u = s.rng.uniform();
                let v = s.rng.uniform();
                if u < 0.03 {
                    0.100 + 0.140 * v
                } else {
                    0.010 + 0.020 * v
                }
            };
            self.next_delivery_s += gap;
            let t = self.next_delivery_s;
            self.bench.clock.sleep_until_s(t).await;
            let (samples, rate) = {
                let mut s = self.bench.lock();
                s.advance_to(t);
                (std::mem::take(&mut s.pending), s.nominal_rate_hz)
            };
            if samples.is_empty() {
                continue;
            }
            let raws: Vec<[i16; 3]> = samples.into_iter().map(|(_, acc_raw)| acc_raw).collect();
            let mut bytes = Vec::with_capacity(raws.len() * 20);
            for &acc_raw in &raws {
                let frame = StreamFrame {
                    acc_raw,
                    ..StreamFrame::default()
                };
                bytes.extend_from_slice(&frame.encode());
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
        }
        s.wheel_rpm = rpm;
        Ok(())
    }

    async fn speed_rpm(&mut self) -> DeviceResult<f64> {
        Ok(self.bench.lock().wheel_rpm)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::clock::ClockMode;
    use crate::devices::ramp::DutyLimits;

    #[test]
    fn model_is_anchored_on_the_study() {
        assert!((mean_mass_30s_g(0.0) - 464.305).abs() < 1e-9);
        assert!((mean_mass_30s_g(1750.0) - 492.435).abs() < 1e-9);
        assert!((mean_mass_30s_g(3500.0) - 566.808).abs() < 1e-9);
        assert!((amplitude_mm(1750.0) - 0.2).abs() < 1e-12);
        assert!((amplitude_mm(3500.0) - 1.2).abs() < 1e-9);
        assert!((cv_at(3500.0) - 0.03628).abs() < 1e-12);
    }

    #[test]
    fn motor_lags_and_slips() {
        let rt = ClockMode::AsFastAsPossible.runtime().unwrap();
        rt.block_on(async {
            let clock = Clock::start(ClockMode::AsFastAsPossible);
            let bench = SimBench::new(SimConfig::default(), clock);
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
            let cfg = SimConfig {
                duty_min: 0.2,
                duty_max: 0.8,
                ..SimConfig::default()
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

    #[test]
    fn discharge_matches_study_means_over_replicates() {
        let rt = ClockMode::AsFastAsPossible.runtime().unwrap();
        rt.block_on(async {
            let clock = Clock::start(ClockMode::AsFastAsPossible);
            let mut masses = Vec::new();
            for seed in 0..12 {
                let cfg = SimConfig {
                    seed,
                    noise_g: 0.0,
                    ..SimConfig::default()
                };
                let bench = SimBench::new(cfg, clock);
                let (mut motor, _, mut balance, mut wheel) = bench.devices();
                motor.set_target_rpm(3500.0, &clock).await.unwrap();
                clock.sleep_s(3.0).await; // past the lag
                balance.tare().await.unwrap();
                wheel.set_speed_rpm(30.0).await.unwrap();
                clock.sleep_s(30.0).await;
                wheel.set_speed_rpm(0.0).await.unwrap();
                motor.stop().await.unwrap();
                let r = balance.read_stable().await.unwrap();
                assert!(r.raw.starts_with("S S"), "{}", r.raw);
                masses.push(r.mass_g);
            }
            let n = masses.len() as f64;
            let mean = masses.iter().sum::<f64>() / n;
            let sd = (masses.iter().map(|m| (m - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
            // 566.808 g with slip 1.5 % (the open loop runs at 3447 r/min): about 564 g.
            assert!(
                (mean - mean_mass_30s_g(3500.0 * 0.985)).abs() < 3.0 * 21.0 / n.sqrt(),
                "{mean}"
            );
            assert!(sd > 8.0 && sd < 40.0, "{sd}");
        });
    }
}
