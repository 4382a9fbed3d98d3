//! The motor's duty limits and soft-start ramp, applied for every motor backend by
//! [`super::MotorControl`] (its `set_duty` and [`super::MotorControl::set_target_rpm`]).
//!
//! # Shape
//! A ramp moves the duty from where it is to the target in steps of [`RAMP_STEP_S`] (50 ms), at
//! a rate of full scale (duty 0 → 1) per `ramp_s` seconds, up or down alike. Each step is passed
//! through the [`DutyLimits`]: a running motor never gets a duty below `duty_min` or above
//! `duty_max` (so a start from standstill holds `duty_min` until the nominal ramp passes it, and
//! the ramp's length in time depends only on the distance, never on the limits). A target of 0 is
//! no ramp at all: stopping is one step, at once.

/// Time between two duty steps of a ramp, s.
pub const RAMP_STEP_S: f64 = 0.05;

/// The duty range a running motor is allowed (`duty_min..=duty_max`); duty 0 (stopped) is
/// always allowed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DutyLimits {
    /// Lowest duty while running (0..=1).
    pub duty_min: f64,
    /// Highest duty ever applied (0..=1).
    pub duty_max: f64,
}

impl DutyLimits {
    /// Limits `duty_min..=duty_max` (rig-config has checked `0 <= min < max <= 1`; anything
    /// else is repaired into that range so that [`DutyLimits::apply`] never leaves `0..=1`).
    pub fn new(duty_min: f64, duty_max: f64) -> Self {
        let max = if duty_max.is_finite() {
            duty_max.clamp(0.0, 1.0)
        } else {
            1.0
        };
        let min = if duty_min.is_finite() {
            duty_min.clamp(0.0, max)
        } else {
            0.0
        };
        Self {
            duty_min: min,
            duty_max: max,
        }
    }

    /// The duty actually applied for a requested `duty`: 0 (stop) for anything at or below 0,
    /// otherwise clamped into `duty_min..=duty_max`; `None` for NaN (the caller reports it).
    pub fn apply(&self, duty: f64) -> Option<f64> {
        if duty.is_nan() {
            None
        } else if duty <= 0.0 {
            Some(0.0)
        } else {
            Some(duty.clamp(self.duty_min, self.duty_max))
        }
    }
}

/// One soft-start ramp: the duties to apply, one every [`RAMP_STEP_S`].
///
/// Iterating yields the steps in order; the last one is exactly the (limited) target.
#[derive(Debug, Clone, PartialEq)]
pub struct Ramp {
    from: f64,
    to: f64,
    step: f64,
    steps: u32,
    next: u32,
    raw: f64,
    limits: DutyLimits,
}

impl Ramp {
    /// A ramp from duty `from` to `to` taking `ramp_s` seconds for full scale, within `limits`.
    /// `to <= 0` gives a one-step ramp to 0 (stop at once). Non-finite inputs are treated as 0.
    pub fn new(from: f64, to: f64, ramp_s: f64, limits: DutyLimits) -> Self {
        let finite = |v: f64| if v.is_finite() { v } else { 0.0 };
        let from = finite(from).clamp(0.0, 1.0);
        let to = limits.apply(finite(to)).unwrap_or(0.0);
        let step = RAMP_STEP_S / finite(ramp_s).max(RAMP_STEP_S);
        let steps = if to == 0.0 {
            1
        } else {
            let d = (to - from).abs();
            // The tolerance absorbs rounding: a distance of exactly k steps takes k steps.
            ((d / step) - 1e-9).ceil().max(0.0) as u32
        };
        Self {
            from,
            to,
            step,
            steps,
            next: 0,
            raw: from,
            limits,
        }
    }

    /// Number of steps (0 when already at the target).
    pub fn steps(&self) -> u32 {
        self.steps
    }

    /// How long the ramp takes, s (steps × [`RAMP_STEP_S`]; 0 for a stop).
    pub fn duration_s(&self) -> f64 {
        if self.to == 0.0 {
            0.0
        } else {
            f64::from(self.steps) * RAMP_STEP_S
        }
    }

    /// The duty the ramp ends on.
    pub fn target(&self) -> f64 {
        self.to
    }
}

impl Iterator for Ramp {
    type Item = f64;

    fn next(&mut self) -> Option<f64> {
        if self.next >= self.steps {
            return None;
        }
        self.next += 1;
        if self.next == self.steps || self.to == 0.0 {
            return Some(self.to);
        }
        // Accumulated step by step, as the duty moves on the motor.
        self.raw = if self.to > self.from {
            (self.raw + self.step).min(self.to)
        } else {
            (self.raw - self.step).max(self.to)
        };
        Some(self.limits.apply(self.raw).unwrap_or(0.0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn limits(min: f64, max: f64) -> DutyLimits {
        DutyLimits::new(min, max)
    }

    #[test]
    fn ramp_up_is_monotone_reaches_target_and_takes_its_nominal_time() {
        let r = Ramp::new(0.0, 0.8875, 2.0, limits(0.0, 1.0));
        // 0.8875 at 0.025 per step = 35.5 → 36 steps, 1.8 s.
        assert_eq!(r.steps(), 36);
        assert!((r.duration_s() - 1.8).abs() < 1e-12);
        let v: Vec<f64> = r.collect();
        assert_eq!(v.len(), 36);
        assert!(v.windows(2).all(|w| w[1] >= w[0]), "{v:?}");
        assert_eq!(*v.last().unwrap_or(&-1.0), 0.8875);
        assert!((v[0] - 0.025).abs() < 1e-12);
    }

    #[test]
    fn ramp_down_is_monotone_and_soft() {
        let v: Vec<f64> = Ramp::new(0.9, 0.5, 1.0, limits(0.0, 1.0)).collect();
        assert_eq!(v.len(), 8); // 0.4 at 0.05 per step
        assert!(v.windows(2).all(|w| w[1] <= w[0]));
        assert_eq!(v.last().copied(), Some(0.5));
        assert!((0.9 - v[0] - 0.05).abs() < 1e-12);
    }

    #[test]
    fn every_step_respects_the_duty_limits() {
        let l = limits(0.2, 0.7);
        let r = Ramp::new(0.0, 0.95, 2.0, l);
        assert_eq!(r.target(), 0.7, "target clamped to duty_max");
        // The time is that of the nominal ramp from 0 to 0.7.
        assert_eq!(r.steps(), 28);
        let v: Vec<f64> = r.collect();
        assert!(v.iter().all(|d| (0.2..=0.7).contains(d)), "{v:?}");
        assert_eq!(v[0], 0.2, "a start holds duty_min");
        assert!(v.windows(2).all(|w| w[1] >= w[0]));
        assert_eq!(v.last().copied(), Some(0.7));
    }

    #[test]
    fn stop_is_one_immediate_step() {
        for target in [0.0, -0.3, f64::NAN] {
            let r = Ramp::new(0.9, target, 5.0, limits(0.1, 1.0));
            assert_eq!(r.duration_s(), 0.0);
            assert_eq!(r.collect::<Vec<_>>(), vec![0.0]);
        }
    }

    #[test]
    fn already_there_is_no_step_and_zero_ramp_time_is_one_step() {
        assert_eq!(Ramp::new(0.5, 0.5, 2.0, limits(0.0, 1.0)).count(), 0);
        let v: Vec<f64> = Ramp::new(0.0, 0.6, 0.0, limits(0.0, 1.0)).collect();
        assert_eq!(v, vec![0.6]);
    }

    #[test]
    fn limits_map_stop_nan_and_out_of_range() {
        let l = limits(0.1, 0.9);
        assert_eq!(l.apply(0.0), Some(0.0));
        assert_eq!(l.apply(-1.0), Some(0.0));
        assert_eq!(l.apply(0.05), Some(0.1));
        assert_eq!(l.apply(2.0), Some(0.9));
        assert_eq!(l.apply(f64::NAN), None);
        let odd = DutyLimits::new(0.95, 0.5);
        assert!(odd.duty_min <= odd.duty_max);
        assert_eq!(DutyLimits::new(f64::NAN, f64::INFINITY), limits(0.0, 1.0));
    }
}
