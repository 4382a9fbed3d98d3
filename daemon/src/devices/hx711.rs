//! An HX711 load-cell ADC on an SPI bus: its bit-level protocol
//! (`firmware_protocol::hx711`: the PD_SCK patterns and the DOUT decoding, with the wire and
//! the datasheet's rules) clocked over any embedded-hal [`SpiBus`], rppal's `Spi` on a
//! Raspberry Pi (1 MHz, mode 0: MOSI on PD_SCK, MISO on DOUT) and the emulated chip
//! (`rig_emulators::hx711`) in the tests. This module owns the I/O around the codec: waiting for
//! data-ready, throwing away the first conversion after a reset or gain change, the stuck-line
//! check, and [`Hx711Source::reset`] (80 µs of PD_SCK high, then the gain re-applied).

use super::load_cell::{Calibration, CountsSample, CountsSource, LoadCellBalance, Stability};
use super::{Device, DeviceError, DeviceResult, ErrorKind};
use crate::clock::Clock;
use async_trait::async_trait;
use embedded_hal::spi::{Error as _, SpiBus};
pub use firmware_protocol::hx711::Gain;
use firmware_protocol::hx711::{
    data_ready, decode, dout_high_after_read, read_pattern, POWER_DOWN_PATTERN, PROBE_PATTERN,
};

/// The device name in errors.
pub const NAME: &str = "balance backend hx711";

/// How long to wait for DOUT to go low, rig seconds (covers the 400 ms settling time).
pub const READY_TIMEOUT_S: f64 = 1.0;

/// How often to probe DOUT while waiting, rig seconds.
pub const PROBE_INTERVAL_S: f64 = 0.005;

/// SPI bus `bus` (0 or 1) of a Raspberry Pi at 1 MHz, mode 0, as the HX711's bus; off a Pi
/// this is an [`ErrorKind::NotPresent`] error.
pub fn open_spi(bus: u8) -> DeviceResult<rppal::spi::Spi> {
    use rppal::spi::{Bus, Mode, SlaveSelect, Spi};
    let b = if bus == 0 { Bus::Spi0 } else { Bus::Spi1 };
    Spi::new(b, SlaveSelect::Ss0, 1_000_000, Mode::Mode0).map_err(|e| {
        DeviceError::new(
            NAME,
            ErrorKind::NotPresent,
            format!("cannot open SPI bus {bus}: {e}; is this a Raspberry Pi with dtparam=spi=on?"),
        )
    })
}

/// The HX711 as a source of conversions, on the SPI bus `B`.
pub struct Hx711Source<B> {
    bus: B,
    gain: Gain,
    clock: Clock,
    /// The next conversion is at another gain than `gain` (after a reset): throw it away.
    discard_next: bool,
}

impl<B: SpiBus + Send> Hx711Source<B> {
    /// A source on `bus` reading at `gain`; call [`Hx711Source::reset`] before reading.
    pub fn new(bus: B, gain: Gain, clock: Clock) -> Self {
        Self {
            bus,
            gain,
            clock,
            discard_next: gain != Gain::A128,
        }
    }

    fn err(&self, kind: ErrorKind, detail: impl Into<String>) -> DeviceError {
        DeviceError::new(NAME, kind, detail)
    }

    /// Clock `pd_sck` out and read DOUT back, one bit per microsecond.
    fn transfer(&mut self, pd_sck: &[u8], dout: &mut [u8]) -> DeviceResult<()> {
        self.bus
            .transfer(dout, pd_sck)
            .and_then(|()| self.bus.flush())
            .map_err(|e| DeviceError::new(NAME, ErrorKind::Io, format!("SPI: {}", e.kind())))
    }

    /// Power the chip down and up again (80 µs of PD_SCK high): it restarts at channel A, gain
    /// 128, so the next conversion is thrown away if another gain is configured.
    pub fn reset(&mut self) -> DeviceResult<()> {
        let mut dout = [0u8; POWER_DOWN_PATTERN.len()];
        self.transfer(&POWER_DOWN_PATTERN, &mut dout)?;
        self.discard_next = self.gain != Gain::A128;
        Ok(())
    }

    async fn wait_ready(&mut self) -> DeviceResult<()> {
        let deadline = self.clock.now_s() + READY_TIMEOUT_S;
        loop {
            let mut dout = [0u8; 1];
            self.transfer(&PROBE_PATTERN, &mut dout)?;
            if data_ready(&dout) {
                return Ok(());
            }
            if self.clock.now_s() > deadline {
                return Err(self.err(
                    ErrorKind::Timeout,
                    format!("DOUT never went low (no conversion ready in {READY_TIMEOUT_S} s): check wiring and power"),
                ));
            }
            self.clock.sleep_s(PROBE_INTERVAL_S).await;
        }
    }

    /// One conversion at the configured gain (waits for data-ready).
    pub async fn read_counts(&mut self) -> DeviceResult<i32> {
        loop {
            self.wait_ready().await?;
            let mut dout = [0u8; 7];
            self.transfer(&read_pattern(self.gain), &mut dout)?;
            if !dout_high_after_read(&dout) {
                return Err(self.err(
                    ErrorKind::Protocol,
                    "DOUT stayed low after the 25th clock pulse: the line is stuck low (check DOUT's wiring)",
                ));
            }
            if std::mem::take(&mut self.discard_next) {
                continue;
            }
            return Ok(decode(&dout));
        }
    }
}

impl<B> Device for Hx711Source<B> {
    fn name(&self) -> String {
        NAME.into()
    }
}

#[async_trait]
impl<B: SpiBus + Send> CountsSource for Hx711Source<B> {
    async fn next_samples(&mut self, out: &mut Vec<CountsSample>) -> DeviceResult<()> {
        let counts = self.read_counts().await?;
        out.push(CountsSample {
            t_rig_s: self.clock.now_s(),
            counts,
            seq: None,
            device_t_us: None,
            lost_before: 0,
        });
        Ok(())
    }

    fn raw_text(&self, s: &CountsSample) -> String {
        format!("hx711 {}", s.counts)
    }
}

/// The HX711 as a balance, on the SPI bus `B` (a Pi's by default).
pub type Hx711<B = rppal::spi::Spi> = LoadCellBalance<Hx711Source<B>>;

/// Open the HX711 on SPI bus `bus` of a Raspberry Pi and reset it.
pub fn open(
    bus: u8,
    gain: Gain,
    calibration: Calibration,
    stability: Stability,
    clock: Clock,
) -> DeviceResult<Hx711> {
    with_bus(open_spi(bus)?, gain, calibration, stability, clock)
}

/// The HX711 balance on any [`SpiBus`] (the emulated chip in tests), reset.
pub fn with_bus<B: SpiBus + Send>(
    bus: B,
    gain: Gain,
    calibration: Calibration,
    stability: Stability,
    clock: Clock,
) -> DeviceResult<Hx711<B>> {
    let mut source = Hx711Source::new(bus, gain, clock);
    source.reset()?;
    Ok(LoadCellBalance::new(source, calibration, stability, clock))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn off_a_pi_says_so() {
        if std::path::Path::new("/dev/spidev0.0").exists() {
            // An SPI bus is there: nothing to assert without an HX711 on it. CI runs off a Pi,
            // so there the check must run, not pass unseen.
            let why = "the off-a-Pi error needs a machine without /dev/spidev0.0";
            assert!(std::env::var_os("CI").is_none(), "CI is set but {why}");
            eprintln!("SKIPPED: {why}");
            return;
        }
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        let cal = Calibration {
            g_per_count: 0.01,
            tare_counts: 0.0,
        };
        let e = rt.block_on(async {
            open(0, Gain::A128, cal, Stability::default(), Clock::real()).err()
        });
        let e = e
            .map(|e| (e.kind(), e.to_string()))
            .unwrap_or((ErrorKind::Io, String::new()));
        assert_eq!(e.0, ErrorKind::NotPresent);
        assert!(
            e.1.contains("balance backend hx711") && e.1.contains("SPI bus 0"),
            "{}",
            e.1
        );
    }
}
