//! An HX711 load-cell ADC: its bit-level protocol over a tiny bus trait ([`Hx711Bus`]), with
//! SPI on a Raspberry Pi (rppal) as the real bus and an emulated chip
//! (`crate::emulators::hx711`) in the tests.
//!
//! # Wire
//! Bit-banging PD_SCK from Linux user space is unreliable (a clock held high for over 60 µs
//! powers the chip down), so the clock is made by SPI at 1 MHz: MOSI drives PD_SCK, one bit per
//! microsecond (MSB first), and MISO (on DOUT) is sampled once per bit. [`Hx711Bus::transfer`]
//! is exactly that: PD_SCK levels out, DOUT levels back. Each byte `0xAA` gives four clock
//! pulses, high 1 µs, low 1 µs.
//!
//! # Protocol (HX711 datasheet)
//! - **Data ready**: DOUT low means a conversion is ready ([`probe_pattern`]: eight bit-times
//!   with PD_SCK low, DOUT sampled).
//! - **Read**: 24 pulses shift out the conversion MSB first, DOUT valid after each rising edge;
//!   it is sampled on the low half of each pulse (bit `2i + 1` of the stream is data bit
//!   `23 - i`). The value is 24-bit two's complement ([`decode`]); it saturates at `0x7FFFFF` /
//!   `0x800000` outside the input range.
//! - **Gain**: 1–3 more pulses choose the input and gain of the *next* conversion ([`Gain`]):
//!   25 pulses channel A gain 128, 26 channel B gain 32, 27 channel A gain 64
//!   ([`read_pattern`]). After the last pulse DOUT goes high until the next conversion; a DOUT
//!   still low then means a stuck line ([`ErrorKind::Protocol`]). So after a reset or a gain
//!   change the first conversion is read and thrown away.
//! - **Power-down / reset**: PD_SCK high for over 60 µs powers the chip down; back low, it
//!   powers up reset (channel A, gain 128) and gives its first conversion after the settling
//!   time (400 ms at 10 samples/s). On SPI the clock returns low after each transfer, so
//!   [`POWER_DOWN_PATTERN`] (80 µs high) is a reset; [`Hx711Source::reset`] sends it and
//!   re-applies the gain.

use super::load_cell::{Calibration, CountsSample, CountsSource, LoadCellBalance, Stability};
use super::{DeviceError, DeviceResult, ErrorKind};
use crate::clock::Clock;
use async_trait::async_trait;

/// The device name in errors.
pub const NAME: &str = "balance backend hx711";

/// How long to wait for DOUT to go low, rig seconds (covers the 400 ms settling time).
pub const READY_TIMEOUT_S: f64 = 1.0;

/// How often to probe DOUT while waiting, rig seconds.
pub const PROBE_INTERVAL_S: f64 = 0.005;

/// PD_SCK high for 80 µs: power-down (a reset once the clock returns low).
pub const POWER_DOWN_PATTERN: [u8; 10] = [0xFF; 10];

/// The bus under the driver: PD_SCK driven by a bit stream, one bit per microsecond (MSB first
/// in each byte), DOUT sampled once per bit into `dout`, which has the length of `pd_sck`.
/// Between transfers PD_SCK is low. SPI at 1 MHz with MOSI on PD_SCK and MISO on DOUT is this
/// bus; so is the emulated chip.
pub trait Hx711Bus: Send {
    /// Clock `pd_sck` out and read DOUT back; the error is one line saying what failed.
    fn transfer(&mut self, pd_sck: &[u8], dout: &mut [u8]) -> Result<(), String>;
}

/// Input channel and gain of the next conversion, chosen by the number of pulses of a read.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Gain {
    /// Channel A, gain 128 (25 pulses): the power-up default.
    #[default]
    A128,
    /// Channel B, gain 32 (26 pulses).
    B32,
    /// Channel A, gain 64 (27 pulses).
    A64,
}

impl Gain {
    /// The gain for rig-config's `gain` (128, 64 or 32).
    pub fn from_factor(gain: u8) -> Option<Self> {
        match gain {
            128 => Some(Self::A128),
            64 => Some(Self::A64),
            32 => Some(Self::B32),
            _ => None,
        }
    }

    /// Clock pulses of a read that selects this gain (25, 26 or 27).
    pub fn pulses(self) -> u32 {
        match self {
            Self::A128 => 25,
            Self::B32 => 26,
            Self::A64 => 27,
        }
    }
}

/// The bytes sent for one read selecting `gain` next: 24 data pulses (six `0xAA`) and the
/// 1–3 gain pulses in the seventh byte.
pub fn read_pattern(gain: Gain) -> [u8; 7] {
    let tail = match gain {
        Gain::A128 => 0x80,
        Gain::B32 => 0xA0,
        Gain::A64 => 0xA8,
    };
    [0xAA, 0xAA, 0xAA, 0xAA, 0xAA, 0xAA, tail]
}

/// The bytes sent to look at DOUT without clocking (eight bit-times low).
pub fn probe_pattern() -> [u8; 1] {
    [0x00]
}

/// The bytes of a read with gain 128 next (kept for callers of the first version).
pub const READ_PATTERN: [u8; 7] = [0xAA, 0xAA, 0xAA, 0xAA, 0xAA, 0xAA, 0x80];

/// Decode the 24-bit value from the DOUT bytes received during a read: bit `2i + 1` of the
/// stream (the low half of pulse `i`) is data bit `23 - i`; two's complement, sign-extended.
pub fn decode(dout: &[u8; 7]) -> i32 {
    let mut v: u32 = 0;
    for i in 0..24 {
        let bit = 2 * i + 1;
        let byte = dout[bit / 8];
        let b = (byte >> (7 - bit % 8)) & 1;
        v = (v << 1) | u32::from(b);
    }
    ((v << 8) as i32) >> 8
}

/// DOUT on the low half of the 25th pulse (bit 49 of the stream): high on a healthy chip.
pub fn dout_high_after_read(dout: &[u8; 7]) -> bool {
    (dout[6] >> (7 - 49 % 8)) & 1 == 1
}

/// SPI on a Raspberry Pi as the [`Hx711Bus`] (1 MHz, mode 0).
pub struct RppalSpiBus {
    spi: rppal::spi::Spi,
}

impl RppalSpiBus {
    /// Open SPI bus `bus` (0 or 1); off a Pi this is an [`ErrorKind::NotPresent`] error.
    pub fn open(bus: u8) -> DeviceResult<Self> {
        use rppal::spi::{Bus, Mode, SlaveSelect, Spi};
        let b = if bus == 0 { Bus::Spi0 } else { Bus::Spi1 };
        let spi = Spi::new(b, SlaveSelect::Ss0, 1_000_000, Mode::Mode0).map_err(|e| {
            DeviceError::new(
                NAME,
                ErrorKind::NotPresent,
                format!(
                    "cannot open SPI bus {bus}: {e}; is this a Raspberry Pi with dtparam=spi=on?"
                ),
            )
        })?;
        Ok(Self { spi })
    }
}

impl Hx711Bus for RppalSpiBus {
    fn transfer(&mut self, pd_sck: &[u8], dout: &mut [u8]) -> Result<(), String> {
        self.spi
            .transfer(dout, pd_sck)
            .map(|_| ())
            .map_err(|e| format!("SPI: {e}"))
    }
}

/// The HX711 as a source of conversions.
pub struct Hx711Source {
    bus: Box<dyn Hx711Bus>,
    gain: Gain,
    clock: Clock,
    /// The next conversion is at another gain than `gain` (after a reset): throw it away.
    discard_next: bool,
}

impl Hx711Source {
    /// A source on `bus` reading at `gain`; call [`Hx711Source::reset`] before reading.
    pub fn new(bus: Box<dyn Hx711Bus>, gain: Gain, clock: Clock) -> Self {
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

    fn transfer(&mut self, pd_sck: &[u8], dout: &mut [u8]) -> DeviceResult<()> {
        self.bus
            .transfer(pd_sck, dout)
            .map_err(|e| DeviceError::new(NAME, ErrorKind::Io, e))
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
            self.transfer(&probe_pattern(), &mut dout)?;
            if dout[0] & 0x80 == 0 {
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

#[async_trait]
impl CountsSource for Hx711Source {
    fn name(&self) -> String {
        NAME.into()
    }

    async fn next_samples(&mut self, out: &mut Vec<CountsSample>) -> DeviceResult<()> {
        let counts = self.read_counts().await?;
        out.push(CountsSample {
            t_s: self.clock.now_s(),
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

/// The HX711 as a balance.
pub type Hx711 = LoadCellBalance<Hx711Source>;

/// Open the HX711 on SPI bus `bus` of a Raspberry Pi and reset it.
pub fn open(
    bus: u8,
    gain: Gain,
    calibration: Calibration,
    stability: Stability,
    clock: Clock,
) -> DeviceResult<Hx711> {
    let spi = RppalSpiBus::open(bus)?;
    with_bus(Box::new(spi), gain, calibration, stability, clock)
}

/// The HX711 balance on any [`Hx711Bus`] (the emulated chip in tests), reset.
pub fn with_bus(
    bus: Box<dyn Hx711Bus>,
    gain: Gain,
    calibration: Calibration,
    stability: Stability,
    clock: Clock,
) -> DeviceResult<Hx711> {
    let mut source = Hx711Source::new(bus, gain, clock);
    source.reset()?;
    Ok(LoadCellBalance::new(source, calibration, stability, clock))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn encode(value: i32) -> [u8; 7] {
        let v = (value as u32) & 0x00FF_FFFF;
        let mut out = [0u8; 7];
        for i in 0..24 {
            let b = (v >> (23 - i)) & 1;
            let bit = 2 * i + 1;
            out[bit / 8] |= (b as u8) << (7 - bit % 8);
        }
        out
    }

    fn pulses(pattern: &[u8]) -> u32 {
        // Rising edges, PD_SCK low before the transfer.
        let mut prev = false;
        let mut n = 0;
        for byte in pattern {
            for k in (0..8).rev() {
                let level = (byte >> k) & 1 == 1;
                if level && !prev {
                    n += 1;
                }
                prev = level;
            }
        }
        n
    }

    #[test]
    fn off_a_pi_says_so() {
        if std::path::Path::new("/dev/spidev0.0").exists() {
            return; // an SPI bus is there: nothing to assert without an HX711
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

    #[test]
    fn decodes_signed_24_bit() {
        for v in [0, 1, -1, 8_388_607, -8_388_608, 123_456, -654_321] {
            assert_eq!(decode(&encode(v)), v);
        }
    }

    #[test]
    fn read_patterns_give_25_26_27_pulses() {
        for g in [Gain::A128, Gain::B32, Gain::A64] {
            assert_eq!(pulses(&read_pattern(g)), g.pulses(), "{g:?}");
        }
        assert_eq!(READ_PATTERN, read_pattern(Gain::A128));
        assert_eq!(pulses(&probe_pattern()), 0);
        assert_eq!(pulses(&POWER_DOWN_PATTERN), 1);
        assert!(POWER_DOWN_PATTERN.len() * 8 > 60, "high for over 60 µs");
        assert_eq!(Gain::from_factor(64), Some(Gain::A64));
        assert_eq!(Gain::from_factor(100), None);
    }
}
