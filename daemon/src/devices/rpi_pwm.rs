//! The vibration motor on a PWM channel: any embedded-hal [`SetDutyCycle`], rppal's hardware
//! PWM on a Raspberry Pi ([`RppalPwm`]) in production.
//!
//! Off a Pi (or without `/sys/class/pwm`) opening fails with a [`ErrorKind::NotPresent`] error
//! such as `motor backend rpi-pwm: this machine is not a Raspberry Pi (GPIO18)`. The duty goes
//! to 0 on stop, from the stopper (also through a lock poisoned by a panic), and on drop; then
//! the channel itself is dropped, which disables it (rppal's `Pwm` does on drop). Against
//! SIGKILL the shipped systemd unit's `ExecStopPost` disables it (see `daemon/systemd/`). The
//! tests run this driver on a recording [`SetDutyCycle`] fake.
//!
//! # rppal and embedded-hal
//! rppal 0.22 implements embedded-hal 1.0's `I2c` and `SpiBus` (feature `embedded-hal`), but
//! for PWM only embedded-hal 0.2's `PwmPin`; [`RppalPwm`] is the `SetDutyCycle` over its
//! `Pwm`, in steps of 1/[`RppalPwm::MAX_DUTY`].

use super::{Device, DeviceError, DeviceResult, ErrorKind, Motor, MotorStopper, StopContext};
use async_trait::async_trait;
use embedded_hal::pwm::{Error as _, ErrorType, SetDutyCycle};
use rppal::pwm::{Channel, Polarity, Pwm};
use std::sync::{Arc, Mutex};

/// rppal's hardware PWM channel as an embedded-hal [`SetDutyCycle`].
#[derive(Debug)]
pub struct RppalPwm(pub Pwm);

/// An error of rppal's PWM, with embedded-hal's kind.
#[derive(Debug)]
pub struct RppalPwmError(pub rppal::pwm::Error);

impl std::fmt::Display for RppalPwmError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        self.0.fmt(f)
    }
}

impl embedded_hal::pwm::Error for RppalPwmError {
    fn kind(&self) -> embedded_hal::pwm::ErrorKind {
        embedded_hal::pwm::ErrorKind::Other
    }
}

impl RppalPwm {
    /// Duty steps of the channel as a [`SetDutyCycle`].
    pub const MAX_DUTY: u16 = 10_000;
}

impl ErrorType for RppalPwm {
    type Error = RppalPwmError;
}

impl SetDutyCycle for RppalPwm {
    fn max_duty_cycle(&self) -> u16 {
        Self::MAX_DUTY
    }

    fn set_duty_cycle(&mut self, duty: u16) -> Result<(), Self::Error> {
        let d = f64::from(duty.min(Self::MAX_DUTY)) / f64::from(Self::MAX_DUTY);
        self.0.set_duty_cycle(d).map_err(RppalPwmError)
    }
}

/// The channel and the duty last written to it (what [`Motor::duty`] reads back).
struct Output<P> {
    pwm: P,
    duty: f64,
}

/// A motor on a PWM channel: PWM0 (GPIO12/18) or PWM1 (GPIO13/19) of a Pi by default.
pub struct RpiPwmMotor<P: SetDutyCycle + Send + 'static = RppalPwm> {
    out: Arc<Mutex<Output<P>>>,
    gpio: u8,
}

fn name(gpio: u8) -> String {
    format!("motor backend rpi-pwm (GPIO{gpio})")
}

impl RpiPwmMotor<RppalPwm> {
    /// Open the Pi's channel at `frequency_hz`, duty 0, enabled.
    pub fn open(channel: u8, gpio: u8, frequency_hz: f64) -> DeviceResult<Self> {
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
        Ok(Self::with_output(RppalPwm(pwm), gpio))
    }
}

impl<P: SetDutyCycle + Send + 'static> RpiPwmMotor<P> {
    /// The motor on any PWM channel (a fake in tests), routed to `gpio`.
    pub fn with_output(pwm: P, gpio: u8) -> Self {
        Self {
            out: Arc::new(Mutex::new(Output { pwm, duty: 0.0 })),
            gpio,
        }
    }

    fn write(&mut self, duty: f64) -> DeviceResult<f64> {
        let mut out = self
            .out
            .lock()
            .map_err(|_| DeviceError::new(name(self.gpio), ErrorKind::Io, "PWM handle poisoned"))?;
        let max = out.pwm.max_duty_cycle();
        let steps = (duty * f64::from(max)).round() as u16;
        out.pwm.set_duty_cycle(steps).map_err(|e| {
            DeviceError::new(
                name(self.gpio),
                ErrorKind::Io,
                format!("set duty: {e:?} ({})", e.kind()),
            )
        })?;
        out.duty = f64::from(steps) / f64::from(max.max(1));
        Ok(out.duty)
    }
}

/// Stop through a possibly poisoned lock (a panic elsewhere must not keep the motor running);
/// from the panic hook only if the channel is not locked (the panicking code may be inside a
/// write; the guard's drop stops it then).
fn stop_output<P: SetDutyCycle>(out: &Mutex<Output<P>>, cx: StopContext) {
    if let Some(mut o) = cx.lock(out) {
        let _ = o.pwm.set_duty_cycle_fully_off();
        o.duty = 0.0;
    }
}

impl<P: SetDutyCycle + Send + 'static> Device for RpiPwmMotor<P> {
    fn name(&self) -> String {
        name(self.gpio)
    }
}

#[async_trait]
impl<P: SetDutyCycle + Send + 'static> Motor for RpiPwmMotor<P> {
    async fn set_duty(&mut self, duty: f64) -> DeviceResult<f64> {
        if duty.is_nan() {
            return Err(DeviceError::new(
                self.name(),
                ErrorKind::InvalidArgument,
                "duty is not a number",
            ));
        }
        self.write(duty.clamp(0.0, 1.0))
    }

    /// The duty last written (the stopper's 0 included).
    async fn duty(&mut self) -> DeviceResult<f64> {
        let out = StopContext::Normal.lock(&self.out);
        Ok(out.map(|o| o.duty).unwrap_or(0.0))
    }

    async fn stop(&mut self) -> DeviceResult<()> {
        self.write(0.0).map(|_| ())
    }

    fn stopper(&self) -> MotorStopper {
        let out = Arc::clone(&self.out);
        MotorStopper::new(move |cx| stop_output(&out, cx))
    }
}

impl<P: SetDutyCycle + Send + 'static> Drop for RpiPwmMotor<P> {
    fn drop(&mut self) {
        stop_output(&self.out, StopContext::Normal);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn off_a_pi_says_so() {
        if std::path::Path::new("/sys/firmware/devicetree/base/model").exists() {
            // Perhaps a Pi, where the PWM may open: nothing to assert without the hardware. CI
            // runs off a Pi, so there the check must run, not pass unseen.
            let why = "the off-a-Pi error needs a machine without a device tree";
            assert!(std::env::var_os("CI").is_none(), "CI is set but {why}");
            eprintln!("SKIPPED: {why}");
            return;
        }
        let err = RpiPwmMotor::open(0, 18, 20_000.0)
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
