//! [`MotorControl`]: the one wrapper every motor driver runs under. It owns what is the same
//! for every vibration motor, whatever drives it: the duty-to-speed table ([`SpeedTable`]),
//! the duty limits ([`DutyLimits`]), the soft-start ramp ([`Ramp`]) and the closed loop's trim
//! on the measured speed; the driver ([`Motor`]) only applies a duty and stops.
//!
//! # Closed loop
//! [`MotorControl::trim`] is one step of the speed control: with the speed measured from the
//! accelerometer's tone, the duty moves by [`TRIM_GAIN`] (0.7) of the difference between the
//! table's duties for the target and for the measured speed, `duty += 0.7 · (table(target) −
//! table(measured))`, inside the duty limits. A measurement under a fifth of the target
//! ([`TRIM_MIN_FRACTION`]) is no speed to trim on (the motor is still starting, or the tone is
//! something else) and changes nothing. When to trim (once a second, after the ramp and the
//! motor's lag) is the caller's: the acquisition core trims on the data's seconds, so that a
//! replay trims the same.
//!
//! # Hold
//! [`MotorControl::hold`] hands out the motor's [`MotorHold`], a latch another thread can engage
//! (the dashboard's STOP does, after firing the stopper): while it is engaged every non-zero
//! duty is refused, so a ramp or a trim in flight on the runner's thread cannot start the motor
//! again; stopping is always allowed. It stays engaged until released.

use super::ramp::{self, DutyLimits, Ramp};
use super::speed_table::SpeedTable;
use super::{DeviceError, DeviceResult, ErrorKind, Motor, MotorStopper};
use crate::clock::Clock;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// Fraction of the duty difference a trim applies.
pub const TRIM_GAIN: f64 = 0.7;

/// A measured speed under this fraction of the target is not trimmed on.
pub const TRIM_MIN_FRACTION: f64 = 0.2;

/// The motor's settings, from `[devices.motor]`: speed table, duty limits, ramp time.
#[derive(Debug, Clone, PartialEq)]
pub struct MotorSettings {
    /// The duty-to-speed table.
    pub table: SpeedTable,
    /// The duty range the running motor stays in.
    pub limits: DutyLimits,
    /// Seconds the soft-start ramp takes from standstill to full duty.
    pub ramp_s: f64,
}

impl MotorSettings {
    /// Settings from the table's points, the duty limits and the ramp time.
    pub fn new(table: Vec<(f64, f64)>, duty_min: f64, duty_max: f64, ramp_s: f64) -> Self {
        Self {
            table: SpeedTable::new(table),
            limits: DutyLimits::new(duty_min, duty_max),
            ramp_s,
        }
    }

    /// The settings of a `[devices.motor]` section.
    pub fn from_config(m: &rig_config::devices::MotorConfig) -> Self {
        Self::new(m.speed_table.clone(), m.duty_min, m.duty_max, m.ramp_s)
    }

    /// The fastest speed the motor is set up for: the speed table's speed at `duty_max`, r/min
    /// (the default table of the stock 545 motor: 4000 r/min at full duty).
    pub fn max_rpm(&self) -> f64 {
        self.table.rpm_for_duty(self.limits.duty_max)
    }

    /// Check a target speed before anything moves: 0 (motor off) or a positive speed up to
    /// [`MotorSettings::max_rpm`]. The error is one line naming the range.
    pub fn check_rpm(&self, rpm: f64) -> Result<(), String> {
        let max = self.max_rpm();
        if rpm.is_finite() && rpm >= 0.0 && rpm <= max {
            return Ok(());
        }
        Err(format!(
            "{rpm} r/min is outside the motor's range: 0 (off) to {max:.0} r/min (its speed table at duty_max {:.2})",
            self.limits.duty_max
        ))
    }
}

/// The latch that keeps one motor stopped (see the module docs); clones share it.
#[derive(Debug, Clone, Default)]
pub struct MotorHold(Arc<AtomicBool>);

impl MotorHold {
    /// Keep the motor stopped from now on (non-zero duties are refused until [`release`](Self::release)).
    pub fn engage(&self) {
        self.0.store(true, Ordering::SeqCst);
    }

    /// Let the motor run again.
    pub fn release(&self) {
        self.0.store(false, Ordering::SeqCst);
    }

    /// Is the motor held stopped?
    pub fn engaged(&self) -> bool {
        self.0.load(Ordering::SeqCst)
    }
}

/// A motor driver under its speed table, duty limits, soft-start ramp and closed loop.
pub struct MotorControl {
    motor: Box<dyn Motor>,
    settings: MotorSettings,
    hold: MotorHold,
}

impl std::fmt::Debug for MotorControl {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MotorControl")
            .field("motor", &self.motor.name())
            .field("settings", &self.settings)
            .finish()
    }
}

impl MotorControl {
    /// `motor` under `settings`.
    pub fn new(motor: impl Motor + 'static, settings: MotorSettings) -> Self {
        Self::boxed(Box::new(motor), settings)
    }

    /// A boxed `motor` under `settings`.
    pub fn boxed(motor: Box<dyn Motor>, settings: MotorSettings) -> Self {
        Self {
            motor,
            settings,
            hold: MotorHold::default(),
        }
    }

    /// The motor's hold (see the module docs).
    pub fn hold(&self) -> MotorHold {
        self.hold.clone()
    }

    /// The driver's name.
    pub fn name(&self) -> String {
        self.motor.name()
    }

    /// The settings in force.
    pub fn settings(&self) -> &MotorSettings {
        &self.settings
    }

    /// The duty range the motor runs in (the ramp's steps stay inside it).
    pub fn duty_limits(&self) -> DutyLimits {
        self.settings.limits
    }

    /// Seconds the soft-start ramp takes from standstill to full duty.
    pub fn ramp_s(&self) -> f64 {
        self.settings.ramp_s
    }

    /// Set the duty at once, inside the duty limits (0 or less stops; NaN is refused; a
    /// non-zero duty is refused once the process halted its motors, see
    /// [`super::guard::halt_all`], and while the [`MotorHold`] is engaged).
    pub async fn set_duty(&mut self, duty: f64) -> DeviceResult<()> {
        let Some(d) = self.settings.limits.apply(duty) else {
            return Err(DeviceError::new(
                self.name(),
                ErrorKind::InvalidArgument,
                "duty is not a number",
            ));
        };
        if d > 0.0 && super::guard::halted() {
            return Err(DeviceError::new(
                self.name(),
                ErrorKind::Refused,
                "rigd is shutting down: the motor stays stopped",
            ));
        }
        if d > 0.0 && self.hold.engaged() {
            return Err(DeviceError::new(
                self.name(),
                ErrorKind::Refused,
                "held stopped by the operator's STOP (resume the campaign to run it again)",
            ));
        }
        self.motor.set_duty(d).await.map(|_| ())
    }

    /// The duty now applied, as the driver reads it back.
    pub async fn duty(&mut self) -> DeviceResult<f64> {
        self.motor.duty().await
    }

    /// Stop the motor: duty 0. Always safe, idempotent.
    pub async fn stop(&mut self) -> DeviceResult<()> {
        self.motor.stop().await
    }

    /// The driver's synchronous stop handle, for a [`super::MotorGuard`].
    pub fn stopper(&self) -> MotorStopper {
        self.motor.stopper()
    }

    /// The open-loop duty expected to give `rpm` (the table's, inside the limits).
    pub fn duty_for_rpm(&self, rpm: f64) -> f64 {
        self.settings
            .limits
            .apply(self.settings.table.duty_for_rpm(rpm))
            .unwrap_or(0.0)
    }

    /// The ramp [`MotorControl::set_target_rpm`] runs from duty `from` to the duty for `rpm`.
    pub fn ramp(&self, from: f64, rpm: f64) -> Ramp {
        Ramp::new(
            from,
            self.duty_for_rpm(rpm),
            self.settings.ramp_s,
            self.settings.limits,
        )
    }

    /// Set the target speed in r/min (0 = stop) with the soft-start ramp: the duty moves in
    /// steps of [`ramp::RAMP_STEP_S`] from where it is to the table's duty for `rpm`, at a rate
    /// of full scale per [`MotorControl::ramp_s`], inside the duty limits. Returns when the
    /// ramp is done. Stopping (`rpm == 0`) is immediate.
    pub async fn set_target_rpm(&mut self, rpm: f64, clock: &Clock) -> DeviceResult<()> {
        if !rpm.is_finite() || rpm < 0.0 {
            return Err(DeviceError::new(
                self.name(),
                ErrorKind::InvalidArgument,
                format!("target speed {rpm} r/min: must be 0 or positive"),
            ));
        }
        if rpm == 0.0 {
            return self.stop().await;
        }
        let from = self.duty().await?;
        for duty in self.ramp(from, rpm) {
            self.set_duty(duty).await?;
            clock.sleep_s(ramp::RAMP_STEP_S).await;
        }
        Ok(())
    }

    /// One step of the closed loop (see the module docs): trim the duty towards `target_rpm`
    /// from the `measured_rpm`. Returns the duty after the trim, or `None` when there was
    /// nothing to trim on (no target, or a measurement under a fifth of it).
    pub async fn trim(&mut self, target_rpm: f64, measured_rpm: f64) -> DeviceResult<Option<f64>> {
        if !(target_rpm > 0.0 && measured_rpm > TRIM_MIN_FRACTION * target_rpm) {
            return Ok(None);
        }
        let correction = self.duty_for_rpm(target_rpm) - self.duty_for_rpm(measured_rpm);
        let duty = self.duty().await?;
        self.set_duty((duty + TRIM_GAIN * correction).clamp(0.0, 1.0))
            .await?;
        self.duty().await.map(Some)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::clock::ClockMode;
    use std::sync::{Arc, Mutex};

    /// A driver that records each duty it is given.
    #[derive(Default, Clone)]
    struct Recorder(Arc<Mutex<Vec<f64>>>);

    impl Recorder {
        fn last(&self) -> f64 {
            self.0.lock().unwrap().last().copied().unwrap_or(0.0)
        }
    }

    impl crate::devices::Device for Recorder {
        fn name(&self) -> String {
            "motor recorder".into()
        }
    }

    #[async_trait::async_trait]
    impl Motor for Recorder {
        async fn set_duty(&mut self, duty: f64) -> DeviceResult<f64> {
            self.0.lock().unwrap().push(duty);
            Ok(duty)
        }
        async fn duty(&mut self) -> DeviceResult<f64> {
            Ok(self.last())
        }
        async fn stop(&mut self) -> DeviceResult<()> {
            self.0.lock().unwrap().push(0.0);
            Ok(())
        }
        fn stopper(&self) -> MotorStopper {
            let log = Arc::clone(&self.0);
            MotorStopper::new(move |_| log.lock().unwrap().push(0.0))
        }
    }

    fn settings(min: f64, max: f64) -> MotorSettings {
        // 0 r/min at duty 0.1, 4000 r/min at full duty.
        MotorSettings::new(vec![(0.0, 0.0), (0.1, 0.0), (1.0, 4000.0)], min, max, 2.0)
    }

    #[test]
    fn limits_and_nan_are_the_wrappers_for_every_driver() {
        let rt = ClockMode::AsFastAsPossible.runtime().unwrap();
        rt.block_on(async {
            let rec = Recorder::default();
            let mut m = MotorControl::new(rec.clone(), settings(0.2, 0.8));
            m.set_duty(0.05).await.unwrap();
            assert_eq!(rec.last(), 0.2, "a running motor holds duty_min");
            m.set_duty(0.95).await.unwrap();
            assert_eq!(rec.last(), 0.8);
            m.set_duty(-1.0).await.unwrap();
            assert_eq!(rec.last(), 0.0, "0 or less stops");
            let e = m.set_duty(f64::NAN).await.unwrap_err();
            assert_eq!(e.kind(), ErrorKind::InvalidArgument);
            assert_eq!(m.duty_for_rpm(1e6), 0.8);
        });
    }

    #[test]
    fn set_target_rpm_ramps_softly_to_the_tables_duty() {
        let rt = ClockMode::AsFastAsPossible.runtime().unwrap();
        rt.block_on(async {
            let clock = Clock::start(ClockMode::AsFastAsPossible);
            let rec = Recorder::default();
            let mut m = MotorControl::new(rec.clone(), settings(0.0, 1.0));
            let t0 = clock.now_s();
            m.set_target_rpm(3500.0, &clock).await.unwrap();
            // 3500 r/min: duty 0.1 + 0.9 · 3500/4000 = 0.8875, at 0.025 per 50 ms step: 36
            // steps, 1.8 s.
            let steps = rec.0.lock().unwrap().clone();
            assert_eq!(steps.len(), 36);
            assert!(steps.windows(2).all(|w| w[1] >= w[0]));
            assert_eq!(rec.last(), 0.8875);
            assert!((clock.now_s() - t0 - 1.8).abs() < 1e-6);
            m.set_target_rpm(0.0, &clock).await.unwrap();
            assert_eq!(rec.last(), 0.0, "a stop is one step");
            let e = m.set_target_rpm(-5.0, &clock).await.unwrap_err();
            assert_eq!(e.kind(), ErrorKind::InvalidArgument);
        });
    }

    #[test]
    fn an_engaged_hold_refuses_every_duty_but_stop_until_released() {
        let rt = ClockMode::AsFastAsPossible.runtime().unwrap();
        rt.block_on(async {
            let clock = Clock::start(ClockMode::AsFastAsPossible);
            let rec = Recorder::default();
            let mut m = MotorControl::new(rec.clone(), settings(0.0, 1.0));
            m.set_duty(0.5).await.unwrap();
            let hold = m.hold();
            hold.engage();
            assert_eq!(
                m.set_duty(0.6).await.unwrap_err().kind(),
                ErrorKind::Refused
            );
            assert_eq!(rec.last(), 0.5, "the refused duty never reached the driver");
            // A ramp and a trim in flight are refused too; stopping is not.
            assert!(m.set_target_rpm(3500.0, &clock).await.is_err());
            assert!(m.trim(3500.0, 3400.0).await.is_err());
            m.set_duty(0.0).await.unwrap();
            assert_eq!(rec.last(), 0.0);
            hold.release();
            m.set_duty(0.3).await.unwrap();
            assert_eq!(rec.last(), 0.3);
        });
    }

    #[test]
    fn a_trim_moves_seven_tenths_of_the_tables_difference() {
        let rt = ClockMode::AsFastAsPossible.runtime().unwrap();
        rt.block_on(async {
            let rec = Recorder::default();
            let mut m = MotorControl::new(rec.clone(), settings(0.0, 1.0));
            m.set_duty(0.8875).await.unwrap();
            // Measured 3400 for 3500: the table's duties differ by 0.9 · 100/4000 = 0.0225.
            let d = m.trim(3500.0, 3400.0).await.unwrap().unwrap();
            assert!((d - (0.8875 + 0.7 * 0.0225)).abs() < 1e-12, "{d}");
            // Under a fifth of the target, or no target: nothing to trim on.
            assert_eq!(m.trim(3500.0, 600.0).await.unwrap(), None);
            assert_eq!(m.trim(0.0, 3000.0).await.unwrap(), None);
            assert_eq!(rec.last(), d);
        });
    }

    #[test]
    fn speeds_beyond_the_table_at_duty_max_are_refused_naming_the_range() {
        // The stock table reaches 4000 r/min at full duty; capped at duty 0.8875 it is
        // 0.1 + (3500/4000)·0.9 = 0.8875, i.e. 3500 r/min, the 545's rating.
        let full = MotorSettings::new(rig_config::devices::default_speed_table(), 0.0, 1.0, 2.0);
        assert_eq!(full.max_rpm(), 4000.0);
        for ok in [0.0, 1750.0, 3500.0, 4000.0] {
            assert_eq!(full.check_rpm(ok), Ok(()), "{ok}");
        }
        for bad in [99999.0, 4000.5, -5.0, f64::NAN, f64::INFINITY] {
            let e = full.check_rpm(bad).unwrap_err();
            assert!(e.contains("0 (off) to 4000 r/min"), "{bad}: {e}");
        }
        let capped =
            MotorSettings::new(rig_config::devices::default_speed_table(), 0.0, 0.8875, 2.0);
        assert!((capped.max_rpm() - 3500.0).abs() < 1e-9);
        assert!(capped.check_rpm(3600.0).unwrap_err().contains("3500 r/min"));
    }
}
