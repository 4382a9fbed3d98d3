//! An HX711 load-cell ADC clocked by SPI on a Raspberry Pi (rppal).
//!
//! Bit-banging PD_SCK from Linux user space is unreliable (a clock high for over 60 µs powers the
//! chip down), so the clock is made by SPI: MOSI drives PD_SCK, each SPI byte `0xAA` gives four
//! clock pulses, and MISO (on DOUT) is sampled on the low half of each pulse. A read is 6 bytes
//! of `0xAA` (24 pulses: the 24-bit two's complement value) and one `0x80` (the 25th pulse:
//! channel A, gain 128 next). DOUT low means a conversion is ready.

use super::{Balance, BalanceReading, DeviceError, DeviceResult, ErrorKind};
use crate::clock::Clock;
use async_trait::async_trait;
use rppal::spi::{Bus, Mode, SlaveSelect, Spi};

/// The bytes sent for one read (24 data pulses + 1 gain pulse).
pub const READ_PATTERN: [u8; 7] = [0xAA, 0xAA, 0xAA, 0xAA, 0xAA, 0xAA, 0x80];

/// Decode the 24-bit value from the MISO bytes received while sending [`READ_PATTERN`]: bit
/// `2i + 1` of the stream (the low half of pulse `i`) is data bit `23 - i`.
pub fn decode(miso: &[u8; 7]) -> i32 {
    let mut v: u32 = 0;
    for i in 0..24 {
        let bit = 2 * i + 1;
        let byte = miso[bit / 8];
        let b = (byte >> (7 - bit % 8)) & 1;
        v = (v << 1) | u32::from(b);
    }
    // Sign-extend 24 → 32 bits.
    ((v << 8) as i32) >> 8
}

/// The HX711 as a balance.
pub struct Hx711 {
    spi: Spi,
    clock: Clock,
    g_per_count: f64,
    tare_counts: i32,
    last: Vec<f64>,
}

impl Hx711 {
    /// Open SPI bus `bus` (0 or 1) at 1 MHz (pulses of 1 µs).
    pub fn open(bus: u8, g_per_count: f64, tare_counts: i32, clock: Clock) -> DeviceResult<Self> {
        let b = if bus == 0 { Bus::Spi0 } else { Bus::Spi1 };
        let spi = Spi::new(b, SlaveSelect::Ss0, 1_000_000, Mode::Mode0).map_err(|e| {
            DeviceError::new(
                "balance backend hx711",
                ErrorKind::NotPresent,
                format!(
                    "cannot open SPI bus {bus}: {e}; is this a Raspberry Pi with dtparam=spi=on?"
                ),
            )
        })?;
        Ok(Self {
            spi,
            clock,
            g_per_count,
            tare_counts,
            last: Vec::new(),
        })
    }

    async fn counts(&mut self) -> DeviceResult<i32> {
        let deadline = self.clock.now_s() + 0.5;
        loop {
            let mut probe = [0u8; 1];
            self.spi.transfer(&mut probe, &[0x00]).map_err(|e| {
                DeviceError::new("balance backend hx711", ErrorKind::Io, format!("SPI: {e}"))
            })?;
            if probe[0] & 0x80 == 0 {
                break;
            }
            if self.clock.now_s() > deadline {
                return Err(DeviceError::new(
                    "balance backend hx711",
                    ErrorKind::Timeout,
                    "DOUT never went low (not ready in 0.5 s): check wiring and power",
                ));
            }
            self.clock.sleep_s(0.01).await;
        }
        let mut miso = [0u8; 7];
        self.spi.transfer(&mut miso, &READ_PATTERN).map_err(|e| {
            DeviceError::new("balance backend hx711", ErrorKind::Io, format!("SPI: {e}"))
        })?;
        Ok(decode(&miso))
    }
}

#[async_trait]
impl Balance for Hx711 {
    fn name(&self) -> String {
        "balance backend hx711".into()
    }

    async fn tare(&mut self) -> DeviceResult<()> {
        let mut sum = 0i64;
        for _ in 0..10 {
            sum += i64::from(self.counts().await?);
        }
        self.tare_counts = (sum / 10) as i32;
        Ok(())
    }

    async fn read_stable(&mut self) -> DeviceResult<BalanceReading> {
        let deadline = self.clock.now_s() + 10.0;
        loop {
            let r = self.read().await?;
            if r.stable {
                return Ok(r);
            }
            if self.clock.now_s() > deadline {
                return Err(DeviceError::new(
                    self.name(),
                    ErrorKind::Unstable,
                    "no stable reading within 10 s",
                ));
            }
        }
    }

    async fn read(&mut self) -> DeviceResult<BalanceReading> {
        let c = self.counts().await?;
        let mass_g = f64::from(c - self.tare_counts) * self.g_per_count;
        self.last.push(mass_g);
        if self.last.len() > 5 {
            self.last.remove(0);
        }
        let spread = self.last.iter().cloned().fold(f64::MIN, f64::max)
            - self.last.iter().cloned().fold(f64::MAX, f64::min);
        let stable = self.last.len() == 5 && spread < 0.05;
        Ok(BalanceReading {
            t_s: self.clock.now_s(),
            mass_g,
            stable,
            raw: format!("hx711 {c}"),
        })
    }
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

    #[test]
    fn off_a_pi_says_so() {
        if std::path::Path::new("/dev/spidev0.0").exists() {
            return; // an SPI bus is there: nothing to assert without an HX711
        }
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        let e = rt.block_on(async { Hx711::open(0, 0.01, 0, Clock::real()).err() });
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
}
