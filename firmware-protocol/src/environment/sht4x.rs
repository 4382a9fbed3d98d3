//! The Sensirion SHT40/41/45 on I2C: one-byte commands and the 6-byte measurement frame
//! (temperature word, its CRC, humidity word, its CRC), each word checked with Sensirion's
//! CRC-8 (polynomial 0x31, init 0xFF, no reflection). Conversions follow the datasheet:
//! `T = -45 + 175 · ticks / 65535` °C and `RH = -6 + 125 · ticks / 65535` %, the latter cropped
//! to 0..100 %.

use super::EnvironmentReading;

/// The "measure T and RH, high repeatability" command.
pub const MEASURE_HIGH: u8 = 0xFD;
/// The soft reset command.
pub const SOFT_RESET: u8 = 0x94;
/// Longest high-repeatability conversion, s (datasheet: 8.3 ms).
pub const CONVERSION_S: f64 = 0.01;
/// The default I2C address (SHT40-A); the B and C variants answer at 0x45 and 0x46.
pub const DEFAULT_ADDRESS: u8 = 0x44;

/// Sensirion's CRC-8 of a word (polynomial 0x31, init 0xFF, no reflection, no final XOR).
pub fn crc8(bytes: &[u8]) -> u8 {
    let mut crc = 0xFFu8;
    for &b in bytes {
        crc ^= b;
        for _ in 0..8 {
            crc = if crc & 0x80 != 0 {
                (crc << 1) ^ 0x31
            } else {
                crc << 1
            };
        }
    }
    crc
}

/// Which word of a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Word {
    /// The temperature word (bytes 0–2).
    Temperature,
    /// The humidity word (bytes 3–5).
    Humidity,
}

impl Word {
    /// `temperature` or `humidity`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Temperature => "temperature",
            Self::Humidity => "humidity",
        }
    }
}

/// A frame whose CRC does not match its word.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("{} word {:04X}: CRC {got:#04x}, expected {expected:#04x}", .word.name(), .value)]
pub struct CrcError {
    /// Which word.
    pub word: Word,
    /// The word as received.
    pub value: u16,
    /// The CRC received.
    pub got: u8,
    /// The CRC of the word.
    pub expected: u8,
}

/// Decode a 6-byte measurement frame; a CRC mismatch names the word.
pub fn decode(frame: &[u8; 6]) -> Result<EnvironmentReading, CrcError> {
    for (at, word) in [(0usize, Word::Temperature), (3, Word::Humidity)] {
        let got = frame[at + 2];
        let expected = crc8(&frame[at..at + 2]);
        if got != expected {
            return Err(CrcError {
                word,
                value: u16::from_be_bytes([frame[at], frame[at + 1]]),
                got,
                expected,
            });
        }
    }
    let t_ticks = f64::from(u16::from_be_bytes([frame[0], frame[1]]));
    let rh_ticks = f64::from(u16::from_be_bytes([frame[3], frame[4]]));
    Ok(EnvironmentReading {
        temperature_c: -45.0 + 175.0 * t_ticks / 65535.0,
        rh_percent: (-6.0 + 125.0 * rh_ticks / 65535.0).clamp(0.0, 100.0),
    })
}

/// The frame a chip sends for `temperature_c` and `rh_percent` (each rounded to the nearest
/// tick and held inside the word's range; NaN gives tick 0), as an emulator needs it.
pub fn encode(temperature_c: f64, rh_percent: f64) -> [u8; 6] {
    let ticks = |v: f64| {
        if v.is_nan() {
            0u16
        } else {
            // Rounded by hand: `f64::round` is not in core.
            let v = v.clamp(0.0, 65535.0) + 0.5;
            v as u16
        }
    };
    let t = ticks((temperature_c + 45.0) * 65535.0 / 175.0).to_be_bytes();
    let rh = ticks((rh_percent + 6.0) * 65535.0 / 125.0).to_be_bytes();
    [t[0], t[1], crc8(&t), rh[0], rh[1], crc8(&rh)]
}

#[cfg(test)]
mod tests {
    use super::*;

    extern crate std;
    use std::string::ToString;

    #[test]
    fn crc8_matches_the_datasheet_example() {
        // Sensirion's example: CRC(0xBEEF) = 0x92.
        assert_eq!(crc8(&[0xBE, 0xEF]), 0x92);
        assert_eq!(crc8(&[0x00, 0x00]), 0x81);
    }

    #[test]
    fn frames_decode_and_bad_crcs_are_named() {
        let t = 0x6666u16.to_be_bytes();
        let rh = 0x8000u16.to_be_bytes();
        let mut f = [t[0], t[1], crc8(&t), rh[0], rh[1], crc8(&rh)];
        let r = decode(&f).unwrap();
        assert!((r.temperature_c - (-45.0 + 175.0 * 26214.0 / 65535.0)).abs() < 1e-9);
        assert!((r.rh_percent - (-6.0 + 125.0 * 32768.0 / 65535.0)).abs() < 1e-9);
        f[5] ^= 1;
        let e = decode(&f).unwrap_err().to_string();
        assert!(e.starts_with("humidity word 8000: CRC"), "{e}");
        f[5] ^= 1;
        f[0] ^= 0x10;
        assert!(decode(&f)
            .unwrap_err()
            .to_string()
            .starts_with("temperature word"));
        // Humidity below 0 % from the formula is cropped, never negative.
        let low = 0x0100u16.to_be_bytes();
        let f = [t[0], t[1], crc8(&t), low[0], low[1], crc8(&low)];
        assert_eq!(decode(&f).unwrap().rh_percent, 0.0);
    }

    #[test]
    fn encode_rounds_to_the_nearest_tick() {
        // 22.5 °C: (22.5 + 45) · 65535 / 175 = 25277.785… → tick 25278 = 0x62BE.
        let f = encode(22.5, 47.0);
        assert_eq!(u16::from_be_bytes([f[0], f[1]]), 25278);
        // 47 %: (47 + 6) · 65535 / 125 = 27786.84 → 27787.
        assert_eq!(u16::from_be_bytes([f[3], f[4]]), 27787);
        assert_eq!(f[2], crc8(&f[0..2]));
        assert_eq!(f[5], crc8(&f[3..5]));
    }
}
