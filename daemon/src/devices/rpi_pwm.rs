//! The vibration motor on a Raspberry Pi hardware PWM channel, through rppal.
//!
//! Off a Pi (or without `/sys/class/pwm`) opening fails with a [`ErrorKind::NotPresent`] error
//! such as `motor backend rpi-pwm: this machine is not a Raspberry Pi (GPIO18)`. The duty goes
//! to 0 on stop, from the stopper (also through a lock poisoned by a panic), and on drop, which
//! also disables the channel; against SIGKILL the shipped systemd unit's `ExecStopPost`
//! disables it (see `daemon/systemd/`). The channel is behind [`PwmOutput`], so the tests run
//! this driver on a recording fake.

use super::ramp::DutyLimits;
use super::speed_table::SpeedTable;
use super::{DeviceError, DeviceResult, ErrorKind, Motor, MotorStopper, StopContext};
use async_trait::async_trait;
use rppal::pwm::{Channel, Polarity, Pwm};
use std::sync::{Arc, Mutex};

/// The PWM channel under the motor: rppal's [`Pwm`] on a Pi, a recording fake in tests.
/// Errors are one line saying what failed.
pub trait PwmOutput: Send {
    /// Set the duty cycle (0..=1).
    fn set_duty_cycle(&self, duty: f64) -> Result<(), String>;
    /// The duty cycle now set.
    fn duty_cycle(&self) -> Result<f64, String>;
    /// Disable the channel (output low).
    fn disable(&self) -> Result<(), String>;
}

impl PwmOutput for Pwm {
    fn set_duty_cycle(&self, duty: f64) -> Result<(), String> {
        Pwm::set_duty_cycle(self, duty).map_err(|e| e.to_string())
    }
    fn duty_cycle(&self) -> Result<f64, String> {
        Pwm::duty_cycle(self).map_err(|e| e.to_string())
    }
    fn disable(&self) -> Result<(), String> {
        Pwm::disable(self).map_err(|e| e.to_string())
    }
}

/// A motor on PWM0 (GPIO12/18) or PWM1 (GPIO13/19).
pub struct RpiPwmMotor {
    pwm: Arc<Mutex<Box<dyn PwmOutput>>>,
    gpio: u8,
    limits: DutyLimits,
    ramp_s: f64,
    table: SpeedTable,
}

fn name(gpio: u8) -> String {
    format!("motor backend rpi-pwm (GPIO{gpio})")
}

impl RpiPwmMotor {
    /// Open the channel at `frequency_hz`, duty 0, enabled.
    pub fn open(
        channel: u8,
        gpio: u8,
        frequency_hz: f64,
        duty_min: f64,
        duty_max: f64,
        ramp_s: f64,
        table: SpeedTable,
    ) -> DeviceResult<Self> {
        let ch = if channel == 0 {
            Channel::Pwm0
        } else {
            Channel::Pwm1
        };
        let pwm = Pwm::with_frequency(ch, frequency_hz, 0.0, Polarity::Normal, true).map_err(|e| {
            let detail = match e {
                rppal::pwm::Error::UnknownModel => {
                    format!("this machine is not a Raspberry Pi (GPIO{gpio})")
                }
                other => format!("cannot open PWM channel {channel} (GPIO{gpio}): {other}; is dtoverlay=pwm enabled?"),
            };
            DeviceError::new("motor backend rpi-pwm", ErrorKind::NotPresent, detail)
        })?;
        Ok(Self::with_output(
            Box::new(pwm),
            gpio,
            DutyLimits::new(duty_min, duty_max),
            ramp_s,
            table,
        ))
    }

    /// The motor on any [`PwmOutput`] (a fake in tests), routed to `gpio`.
    pub fn with_output(
        output: Box<dyn PwmOutput>,
        gpio: u8,
        limits: DutyLimits,
        ramp_s: f64,
        table: SpeedTable,
    ) -> Self {
        Self {
            pwm: Arc::new(Mutex::new(output)),
            gpio,
            limits,
            ramp_s,
            table,
        }
    }

    fn output(&self) -> DeviceResult<std::sync::MutexGuard<'_, Box<dyn PwmOutput>>> {
        self.pwm
            .lock()
            .map_err(|_| DeviceError::new(name(self.gpio), ErrorKind::Io, "PWM handle poisoned"))
    }

    fn write(&mut self, duty: f64) -> DeviceResult<()> {
        self.output()?
            .set_duty_cycle(duty)
            .map_err(|e| DeviceError::new(name(self.gpio), ErrorKind::Io, format!("set duty: {e}")))
    }
}

/// Stop through a possibly poisoned lock (a panic elsewhere must not keep the motor running);
/// from the panic hook only if the channel is not locked (the panicking code may be inside a
/// write; the guard's drop stops it then).
fn stop_output(pwm: &Mutex<Box<dyn PwmOutput>>, cx: StopContext, disable: bool) {
    if let Some(p) = cx.lock(pwm) {
        let _ = p.set_duty_cycle(0.0);
        if disable {
            let _ = p.disable();
        }
    }
}

#[async_trait]
impl Motor for RpiPwmMotor {
    fn name(&self) -> String {
        name(self.gpio)
    }

    async fn set_duty(&mut self, duty: f64) -> DeviceResult<()> {
        let Some(d) = self.limits.apply(duty) else {
            return Err(DeviceError::new(
                self.name(),
                ErrorKind::InvalidArgument,
                "duty is not a number",
            ));
        };
        self.write(d)
    }

    async fn duty(&mut self) -> DeviceResult<f64> {
        self.output()?.duty_cycle().map_err(|e| {
            DeviceError::new(name(self.gpio), ErrorKind::Io, format!("read duty: {e}"))
        })
    }

    fn duty_for_rpm(&self, rpm: f64) -> f64 {
        self.limits
            .apply(self.table.duty_for_rpm(rpm))
            .unwrap_or(0.0)
    }

    fn ramp_s(&self) -> f64 {
        self.ramp_s
    }

    fn duty_limits(&self) -> DutyLimits {
        self.limits
    }

    async fn stop(&mut self) -> DeviceResult<()> {
        self.write(0.0)
    }

    fn stopper(&self) -> MotorStopper {
        let pwm = Arc::clone(&self.pwm);
        MotorStopper::new(move |cx| stop_output(&pwm, cx, false))
    }
}

impl Drop for RpiPwmMotor {
    fn drop(&mut self) {
        stop_output(&self.pwm, StopContext::Normal, true);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn off_a_pi_says_so() {
        if std::path::Path::new("/sys/firmware/devicetree/base/model").exists() {
            return; // might be a Pi: nothing to assert without hardware
        }
        let table = SpeedTable::new(vec![(0.0, 0.0), (1.0, 4000.0)]);
        let err = RpiPwmMotor::open(0, 18, 20_000.0, 0.0, 1.0, 2.0, table)
            .err()
            .map(|e| (e.kind(), e.to_string()));
        let (kind, text) = err.unwrap_or((ErrorKind::Io, String::new()));
        assert_eq!(kind, ErrorKind::NotPresent);
        assert!(
            text.contains("motor backend rpi-pwm") && text.contains("GPIO18"),
            "{text}"
        );
    }
}
