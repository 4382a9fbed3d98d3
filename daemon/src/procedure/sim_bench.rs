//! A small simulated bench behind the [`Bench`] port, so that campaigns run end to end without
//! hardware: a virtual clock (N× real time or as fast as possible), a balance under the chute, a
//! hopper load cell, a closed-loop vibration motor, a metering wheel, an accelerometer capture and
//! a discharge model anchored on the study's bench means.
//!
//! # Discharge model
//! The mean mass discharged in the 30 s collection is
//! `464.305 g + 12.95 g · a^0.407` with `a = (2πf)²A` the achieved peak acceleration in m/s²
//! (the power law through the study's three means: 464.305 g at rest, 492.435 g at 6.72 m/s²,
//! 566.808 g at 161.2 m/s²), scaled by collection time / 30 s and by metering-wheel speed /
//! 30 r/min (an assumed nominal wheel speed: the study did not record it). Run-to-run scatter is
//! normal with SD 19.4 g (the study's pooled SD). Within a run the rate ramps up over ~0.4 s,
//! pulses with the wheel's flutes and wanders slowly (arching), less so the harder the hopper is
//! shaken; material reaches the pan 0.35 s after leaving the wheel.
//!
//! # Excitation
//! The motor follows its set point with a 0.4 s time constant and settles within ±0.4 % of it;
//! the amplitude scales with (speed/set)² and scatters 3 %; one run in 30 has a loose mount that
//! drops the amplitude to 75 % (so that flagging is exercised). The accelerometer capture is a
//! WitMotion 0x61 stream at 200 Hz nominal (198.6 Hz true), clipped at ±16 g as the sensor does,
//! delivered in chunks of four frames a few milliseconds after the last was sampled, and
//! recorded as rig-capture/1; the measured frequency, speed and amplitude are the full analysis
//! of that capture ([`super::measure::measure_capture`], the code of `rigd analyze`), as on the
//! device-level rigs.

use super::bench::{BalanceSample, Bench, BenchError, CaptureResult, Environment};
use super::measure::{measure_capture, RunCapture};
use crate::capture::rig::DEFAULT_IMU_DEV;
use crate::capture::CaptureHeader;
use crate::rng::SplitMix64;
use firmware_protocol::witmotion::{StreamFrame, STANDARD_GRAVITY_MS2};
use rig_config::treatment::Treatment;
use std::time::Duration;

/// How fast the virtual clock runs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SimSpeed {
    /// As fast as possible: waits return at once.
    Max,
    /// This many times real time.
    Factor(f64),
}

impl std::str::FromStr for SimSpeed {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        if s == "max" {
            return Ok(SimSpeed::Max);
        }
        match s.parse::<f64>() {
            Ok(f) if f.is_finite() && f > 0.0 => Ok(SimSpeed::Factor(f)),
            _ => Err(format!(
                "--speed: {s:?} is neither \"max\" nor a positive number"
            )),
        }
    }
}

impl std::fmt::Display for SimSpeed {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            SimSpeed::Max => f.write_str("max"),
            SimSpeed::Factor(x) => write!(f, "{x}"),
        }
    }
}

const DT_S: f64 = 0.01;
const FALL_DELAY_S: f64 = 0.35;
const SETTLE_AFTER_FLOW_S: f64 = 1.5;
const MOTOR_TAU_S: f64 = 0.4;
const NOMINAL_WHEEL_RPM: f64 = 30.0;
const POOLED_SD_G: f64 = 19.4;
const ACCEL_NOMINAL_HZ: f64 = 200.0;
const ACCEL_TRUE_HZ: f64 = 198.6;

/// Mean 30 s discharge at nominal wheel speed for a peak acceleration, g.
pub fn model_mean_mass_g(peak_acceleration_m_per_s2: f64) -> f64 {
    464.305 + 12.95 * peak_acceleration_m_per_s2.max(0.0).powf(0.407)
}

#[derive(Debug, Clone, Copy)]
struct FirstOrder {
    t0: f64,
    from: f64,
    to: f64,
}

impl FirstOrder {
    fn at(&self, t: f64) -> f64 {
        let k = (-(t - self.t0).max(0.0) / MOTOR_TAU_S).exp();
        self.to + (self.from - self.to) * k
    }
    fn set(&mut self, t: f64, to: f64) {
        self.from = self.at(t);
        self.t0 = t;
        self.to = to;
    }
}

/// The simulated bench.
#[derive(Debug)]
pub struct SimBench {
    speed: SimSpeed,
    seed: u64,
    epoch_unix_s: f64,
    virtual_s: f64,
    rng: SplitMix64,
    treatment: Option<Treatment>,
    container_g: f64,
    hopper_kg: f64,
    motor: FirstOrder,
    motor_offset: f64,
    amplitude_factor: f64,
    wheel_rpm: f64,
    wheel_start_s: Option<f64>,
    wheel_stop_s: Option<f64>,
    /// Mass that has left the wheel after i DT steps from wheel start, g.
    cum_g: Vec<f64>,
    run_mass_g: f64,
    collect_s: f64,
    capture_start_s: Option<f64>,
    balance_offset_g: f64,
}

impl SimBench {
    /// A bench whose virtual clock starts now; `seed` drives all its randomness;
    /// `collect_s` is the campaign's collection time (scales the discharge model).
    pub fn new(seed: u64, speed: SimSpeed, collect_s: f64) -> Self {
        let epoch_unix_s = crate::clock::unix_now_s();
        Self {
            speed,
            seed,
            epoch_unix_s,
            virtual_s: 0.0,
            rng: SplitMix64::new(seed),
            treatment: None,
            container_g: 152.37,
            hopper_kg: 0.0,
            motor: FirstOrder {
                t0: 0.0,
                from: 0.0,
                to: 0.0,
            },
            motor_offset: 0.0,
            amplitude_factor: 1.0,
            wheel_rpm: 0.0,
            wheel_start_s: None,
            wheel_stop_s: None,
            cum_g: vec![0.0],
            run_mass_g: 0.0,
            collect_s,
            capture_start_s: None,
            balance_offset_g: 0.0,
        }
    }

    fn t(&self) -> f64 {
        self.virtual_s
    }

    /// Achieved steady speed for a set point.
    fn steady_rpm(&self, set: f64) -> f64 {
        set * (1.0 + self.motor_offset)
    }

    fn amplitude_at(&self, rpm: f64) -> f64 {
        let Some(tr) = &self.treatment else {
            return 0.0;
        };
        if tr.speed_rpm <= 0.0 || rpm <= 0.0 {
            return 0.0;
        }
        tr.amplitude_mm * self.amplitude_factor * (rpm / tr.speed_rpm).powi(2)
    }

    /// Mass that has reached the pan by virtual time `t`, g.
    fn arrived_g(&self, t: f64) -> f64 {
        let Some(start) = self.wheel_start_s else {
            return 0.0;
        };
        let left_until = match self.wheel_stop_s {
            Some(stop) => (t - FALL_DELAY_S).min(stop),
            None => t - FALL_DELAY_S,
        };
        let steps = ((left_until - start) / DT_S).floor();
        if steps <= 0.0 {
            return 0.0;
        }
        let n = (steps as usize).min(self.cum_g.len() - 1);
        self.cum_g[n]
    }

    fn flowing(&self, t: f64) -> bool {
        match (self.wheel_start_s, self.wheel_stop_s) {
            (None, _) => false,
            (Some(_), None) => true,
            (Some(_), Some(stop)) => t < stop + FALL_DELAY_S + SETTLE_AFTER_FLOW_S,
        }
    }

    fn build_profile(&mut self, peak_acc: f64) {
        let wheel_factor = self.wheel_rpm / NOMINAL_WHEEL_RPM;
        let n = ((self.collect_s + 10.0) / DT_S).ceil() as usize;
        let flute_hz = self.wheel_rpm / 60.0 * 6.0;
        let slow_sd = 0.04 + 0.08 * (-peak_acc / 20.0).exp();
        let mut slow = 0.0;
        let mut shape = Vec::with_capacity(n);
        for i in 0..n {
            let tau = i as f64 * DT_S;
            if i % 10 == 0 {
                // AR(1) at 0.1 s, correlation 0.9, stationary SD slow_sd.
                slow = 0.9 * slow + slow_sd * (1.0f64 - 0.81).sqrt() * self.rng.normal();
            }
            let ramp = 1.0 - (-tau / 0.4).exp();
            let pulse = 0.06 * (2.0 * std::f64::consts::PI * flute_hz * tau).sin();
            shape.push((ramp * (1.0 + pulse + slow)).max(0.0));
        }
        let collect_steps = ((self.collect_s / DT_S).round() as usize).min(n);
        let area: f64 = shape[..collect_steps].iter().sum::<f64>() * DT_S;
        let scale = if area > 0.0 {
            self.run_mass_g * wheel_factor / area
        } else {
            0.0
        };
        let mut cum = Vec::with_capacity(n + 1);
        cum.push(0.0);
        let mut total = 0.0;
        for s in shape {
            total += s * scale * DT_S;
            cum.push(total);
        }
        self.cum_g = cum;
    }

    /// The accelerometer capture of a collection from `from_s` to `to_s` as rig-capture/1.
    fn accel_capture(&self, from_s: f64, to_s: f64) -> Vec<u8> {
        let mut header = CaptureHeader::new(DEFAULT_IMU_DEV);
        header.sensor = Some("WT9011DCL-BT50 (simple-sim)".into());
        header.link = Some("simple-sim".into());
        header.rate_hz = Some(ACCEL_NOMINAL_HZ);
        let mut capture = RunCapture::new(&header);
        let Some(tr) = &self.treatment else {
            return capture.finish().unwrap_or_default();
        };
        let n = ((to_s - from_s).max(0.0) * ACCEL_TRUE_HZ) as usize;
        let mut rng = SplitMix64::new(self.seed ^ 0xACCE_1000 ^ n as u64);
        let phase = rng.next_f64() * std::f64::consts::TAU;
        let mut chunk = Vec::with_capacity(4 * 20);
        for i in 0..n {
            let t = from_s + i as f64 / ACCEL_TRUE_HZ;
            let rpm = self.motor.at(t);
            let f = rpm / 60.0;
            let a_mm = if tr.vibrates() {
                self.amplitude_at(rpm)
            } else {
                0.0
            };
            let omega = std::f64::consts::TAU * f;
            let acc_g = -omega * omega * a_mm / 1000.0 / STANDARD_GRAVITY_MS2
                * (omega * (t - from_s) + phase).sin();
            let noise = |r: &mut SplitMix64| 0.01 * r.normal();
            let frame = StreamFrame::from_physical(
                [
                    noise(&mut rng),
                    noise(&mut rng),
                    1.0 + acc_g + noise(&mut rng),
                ],
                [0.0; 3],
                [0.0; 3],
            );
            chunk.extend_from_slice(&frame.encode());
            if chunk.len() == 4 * 20 || i + 1 == n {
                let arrival = t - from_s + 0.002 + 0.006 * rng.next_f64();
                capture.chunk(arrival, &chunk);
                chunk.clear();
            }
        }
        capture.finish().unwrap_or_default()
    }
}

impl Bench for SimBench {
    fn now_s(&self) -> f64 {
        self.epoch_unix_s + self.virtual_s
    }

    fn wait_until(&mut self, t_s: f64) {
        let target = t_s - self.epoch_unix_s;
        if target <= self.virtual_s {
            return;
        }
        if let SimSpeed::Factor(k) = self.speed {
            let real = (target - self.virtual_s) / k;
            std::thread::sleep(Duration::from_secs_f64(real.min(3600.0)));
        }
        self.virtual_s = target;
    }

    fn poll_period_s(&self) -> f64 {
        0.1
    }

    fn describe(&self) -> String {
        format!("sim (seed {}, speed {})", self.seed, self.speed)
    }

    fn prepare(&mut self, treatment: &Treatment, run_key: u64) {
        self.rng = SplitMix64::new(self.seed ^ run_key.wrapping_mul(0x9E37_79B9_7F4A_7C15));
        self.treatment = Some(treatment.clone());
        self.motor_offset = 0.004 * self.rng.normal();
        self.amplitude_factor = 1.0 + 0.03 * self.rng.normal();
        if self.rng.below(30) == 0 && treatment.vibrates() {
            self.amplitude_factor = 0.75;
        }
        self.wheel_start_s = None;
        self.wheel_stop_s = None;
        self.capture_start_s = None;
        self.balance_offset_g = 0.0;
        let a = {
            let rpm = self.steady_rpm(treatment.speed_rpm);
            let omega = std::f64::consts::TAU * rpm / 60.0;
            omega * omega * self.amplitude_at(rpm) / 1000.0
        };
        let mean = model_mean_mass_g(a) * self.collect_s / 30.0;
        self.run_mass_g = (mean + POOLED_SD_G * self.rng.normal()).max(0.0);
        self.hopper_kg = 0.0;
    }

    fn simulate_loading(&mut self, charge_kg: f64) -> bool {
        // The operator empties the pan and pours the charge in: about 40 s.
        self.virtual_s += 30.0 + 20.0 * self.rng.next_f64();
        self.hopper_kg = charge_kg * (1.0 + 0.002 * self.rng.normal());
        true
    }

    fn read_balance(&mut self) -> Result<BalanceSample, BenchError> {
        let t = self.t();
        let flowing = self.flowing(t);
        let noise = if flowing { 0.3 } else { 0.02 };
        let mass = self.container_g + self.arrived_g(t) + noise * self.rng.normal();
        Ok(BalanceSample {
            t_unix_s: self.now_s(),
            mass_g: (mass * 100.0).round() / 100.0 + self.balance_offset_g,
            stable: !flowing,
        })
    }

    fn hopper_mass_kg(&mut self) -> Result<Option<f64>, BenchError> {
        let left = self.hopper_kg - self.arrived_g(self.t()) / 1000.0;
        Ok(Some(left.max(0.0) + 0.001 * self.rng.normal()))
    }

    fn has_hopper_load_cell(&self) -> bool {
        true
    }

    fn set_vibration_rpm(&mut self, rpm: f64) -> Result<(), BenchError> {
        if !rpm.is_finite() || rpm < 0.0 {
            return Err(BenchError::new(
                "vibration motor",
                format!("bad set point {rpm}"),
            ));
        }
        let t = self.t();
        let target = self.steady_rpm(rpm);
        self.motor.set(t, target);
        Ok(())
    }

    fn vibration_speed_rpm(&mut self) -> Result<f64, BenchError> {
        let rpm = self.motor.at(self.t());
        let noisy = rpm * (1.0 + 0.002 * self.rng.normal());
        Ok(if rpm < 1.0 { 0.0 } else { noisy })
    }

    fn set_metering_rpm(&mut self, rpm: f64) -> Result<(), BenchError> {
        let t = self.t();
        if rpm > 0.0 {
            self.wheel_rpm = rpm;
            self.wheel_start_s = Some(t);
            self.wheel_stop_s = None;
            let live_rpm = self.motor.to;
            let omega = std::f64::consts::TAU * live_rpm / 60.0;
            let a = omega * omega * self.amplitude_at(live_rpm) / 1000.0;
            self.build_profile(a);
        } else if self.wheel_start_s.is_some() && self.wheel_stop_s.is_none() {
            self.wheel_stop_s = Some(t);
        }
        Ok(())
    }

    fn metering_speed_rpm(&mut self) -> Result<f64, BenchError> {
        let running = self.wheel_start_s.is_some() && self.wheel_stop_s.is_none();
        Ok(if running {
            self.wheel_rpm * (1.0 + 0.001 * self.rng.normal())
        } else {
            0.0
        })
    }

    fn start_capture(&mut self) -> Result<(), BenchError> {
        self.capture_start_s = Some(self.t());
        Ok(())
    }

    fn stop_capture(&mut self) -> Result<CaptureResult, BenchError> {
        let Some(start) = self.capture_start_s.take() else {
            return Ok(CaptureResult::default());
        };
        let Some(tr) = self.treatment.clone() else {
            return Ok(CaptureResult::default());
        };
        let end = self.t();
        let bytes = self.accel_capture(start, end);
        let measured = measure_capture("simple-sim capture", bytes, tr.vibrates());
        Ok(CaptureResult {
            excitation: measured.excitation,
            files: measured.files,
        })
    }

    fn environment(&mut self) -> Environment {
        Environment {
            temperature_c: Some(21.0 + 0.5 * self.rng.normal()),
            rh_percent: Some(45.0 + 3.0 * self.rng.normal()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rig_config::treatment::study_treatments;

    #[test]
    fn model_reproduces_the_study_means() {
        assert!((model_mean_mass_g(0.0) - 464.305).abs() < 1e-9);
        assert!((model_mean_mass_g(6.72) - 492.435).abs() < 0.3);
        assert!((model_mean_mass_g(161.2) - 566.808).abs() < 0.5);
    }

    #[test]
    fn speed_parses() {
        assert_eq!("max".parse::<SimSpeed>(), Ok(SimSpeed::Max));
        assert_eq!("50".parse::<SimSpeed>(), Ok(SimSpeed::Factor(50.0)));
        assert!("0".parse::<SimSpeed>().is_err());
        assert!("fast".parse::<SimSpeed>().is_err());
    }

    #[test]
    fn pan_collects_the_run_mass_over_the_collection() {
        let mut b = SimBench::new(5, SimSpeed::Max, 30.0);
        let tr = study_treatments()[1].clone();
        b.prepare(&tr, 1);
        let tare = b.read_balance().unwrap();
        assert!(tare.stable);
        b.set_vibration_rpm(tr.speed_rpm).unwrap();
        let t0 = b.now_s();
        b.wait_until(t0 + 3.0);
        let rpm = b.vibration_speed_rpm().unwrap();
        assert!((rpm - 1750.0).abs() < 30.0, "{rpm}");
        b.set_metering_rpm(30.0).unwrap();
        let t1 = b.now_s();
        b.wait_until(t1 + 10.0);
        assert!(!b.read_balance().unwrap().stable);
        b.wait_until(t1 + 30.0);
        b.set_metering_rpm(0.0).unwrap();
        b.set_vibration_rpm(0.0).unwrap();
        b.wait_until(t1 + 33.0);
        let fin = b.read_balance().unwrap();
        assert!(fin.stable);
        let got = fin.mass_g - tare.mass_g;
        assert!(
            (got - b.run_mass_g).abs() < 3.0,
            "{got} vs {}",
            b.run_mass_g
        );
        assert!(b.vibration_speed_rpm().unwrap() < 1.0);
    }
}
