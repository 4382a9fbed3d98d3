//! The vibration motor on a Raspberry Pi hardware PWM channel, through rppal.
//!
//! Off a Pi (or without `/sys/class/pwm`) opening fails with a [`ErrorKind::NotPresent`] error
//! such as `motor backend rpi-pwm: this machine is not a Raspberry Pi (GPIO18)`. The channel is
//! disabled on stop and on drop; against SIGKILL the shipped systemd unit's `ExecStopPost`
//! disables it (see `daemon/systemd/`).

use super::speed_table::SpeedTable;
use super::{DeviceError, DeviceResult, ErrorKind, Motor, MotorStopper};
use async_trait::async_trait;
use rppal::pwm::{Channel, Polarity, Pwm};
use std::sync::{Arc, Mutex};

/// A motor on PWM0 (GPIO12/18) or PWM1 (GPIO13/19).
pub struct RpiPwmMotor {
    pwm: Arc<Mutex<Pwm>>,
    gpio: u8,
    duty_min: f64,
    duty_max: f64,
    ramp_s: f64,
    table: SpeedTable,
    duty: f64,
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
        Ok(Self {
            pwm: Arc::new(Mutex::new(pwm)),
            gpio,
            duty_min,
            duty_max,
            ramp_s,
            table,
            duty: 0.0,
        })
    }

    fn write(&mut self, duty: f64) -> DeviceResult<()> {
        let pwm = self
            .pwm
            .lock()
            .map_err(|_| DeviceError::new(name(self.gpio), ErrorKind::Io, "PWM handle poisoned"))?;
        pwm.set_duty_cycle(duty).map_err(|e| {
            DeviceError::new(name(self.gpio), ErrorKind::Io, format!("set duty: {e}"))
        })?;
        self.duty = duty;
        Ok(())
    }
}

#[async_trait]
impl Motor for RpiPwmMotor {
    fn name(&self) -> String {
        name(self.gpio)
    }

    async fn set_duty(&mut self, duty: f64) -> DeviceResult<()> {
        if !duty.is_finite() {
            return Err(DeviceError::new(
                self.name(),
                ErrorKind::InvalidArgument,
                "duty is not a number",
            ));
        }
        let d = if duty <= 0.0 {
            0.0
        } else {
            duty.clamp(self.duty_min, self.duty_max)
        };
        self.write(d)
    }

    async fn duty(&mut self) -> DeviceResult<f64> {
        let pwm = self
            .pwm
            .lock()
            .map_err(|_| DeviceError::new(name(self.gpio), ErrorKind::Io, "PWM handle poisoned"))?;
        pwm.duty_cycle().map_err(|e| {
            DeviceError::new(name(self.gpio), ErrorKind::Io, format!("read duty: {e}"))
        })
    }

    fn duty_for_rpm(&self, rpm: f64) -> f64 {
        let d = self.table.duty_for_rpm(rpm);
        if d <= 0.0 {
            0.0
        } else {
            d.clamp(self.duty_min, self.duty_max)
        }
    }

    fn ramp_s(&self) -> f64 {
        self.ramp_s
    }

    async fn stop(&mut self) -> DeviceResult<()> {
        self.write(0.0)
    }

    fn stopper(&self) -> MotorStopper {
        let pwm = Arc::clone(&self.pwm);
        MotorStopper::new(move || {
            if let Ok(p) = pwm.lock() {
                let _ = p.set_duty_cycle(0.0);
            }
        })
    }
}

impl Drop for RpiPwmMotor {
    fn drop(&mut self) {
        if let Ok(p) = self.pwm.lock() {
            let _ = p.set_duty_cycle(0.0);
            let _ = p.disable();
        }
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
