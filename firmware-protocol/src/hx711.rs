//! The HX711 load-cell ADC's bit-level protocol, as SPI bit streams: the PD_SCK patterns a host
//! clocks out and the decoding of the DOUT levels it reads back.
//!
//! # Wire
//! Bit-banging PD_SCK from Linux user space is unreliable (a clock held high for over 60 µs
//! powers the chip down), so the clock is made by SPI at 1 MHz: MOSI drives PD_SCK, one bit per
//! microsecond (MSB first), and MISO (on DOUT) is sampled once per bit. Each byte `0xAA` gives
//! four clock pulses, high 1 µs, low 1 µs; between transfers the clock is low.
//!
//! # Protocol (HX711 datasheet)
//! - **Data ready**: DOUT low means a conversion is ready ([`PROBE_PATTERN`]: eight bit-times
//!   with PD_SCK low, DOUT sampled; [`data_ready`]).
//! - **Read**: 24 pulses shift out the conversion MSB first, DOUT valid after each rising edge;
//!   it is sampled on the low half of each pulse (bit `2i + 1` of the stream is data bit
//!   `23 - i`). The value is 24-bit two's complement ([`decode`]); it saturates at `0x7FFFFF` /
//!   `0x800000` outside the input range.
//! - **Gain**: 1–3 more pulses choose the input and gain of the *next* conversion ([`Gain`]):
//!   25 pulses channel A gain 128, 26 channel B gain 32, 27 channel A gain 64
//!   ([`read_pattern`]). After the last pulse DOUT goes high until the next conversion
//!   ([`dout_high_after_read`]; still low means a stuck line). So after a reset or a gain change
//!   the first conversion is read and thrown away.
//! - **Power-down / reset**: PD_SCK high for over 60 µs powers the chip down; back low, it
//!   powers up reset (channel A, gain 128) and gives its first conversion after the settling
//!   time (400 ms at 10 samples/s). As the clock returns low after each transfer,
//!   [`POWER_DOWN_PATTERN`] (80 µs high) is a reset.

/// Input channel and gain of the next conversion, chosen by the number of pulses of a read.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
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
    /// The gain for a gain factor (128, 64 or 32).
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

    /// The gain a read of `pulses` clock pulses selects (`None` unless 25, 26 or 27).
    pub fn from_pulses(pulses: u32) -> Option<Self> {
        match pulses {
            25 => Some(Self::A128),
            26 => Some(Self::B32),
            27 => Some(Self::A64),
            _ => None,
        }
    }
}

/// The PD_SCK bytes of one read selecting `gain` next: 24 data pulses (six `0xAA`) and the
/// 1–3 gain pulses in the seventh byte.
pub fn read_pattern(gain: Gain) -> [u8; 7] {
    let tail = match gain {
        Gain::A128 => 0x80,
        Gain::B32 => 0xA0,
        Gain::A64 => 0xA8,
    };
    [0xAA, 0xAA, 0xAA, 0xAA, 0xAA, 0xAA, tail]
}

/// The PD_SCK bytes of a read with gain 128 next.
pub const READ_PATTERN: [u8; 7] = [0xAA, 0xAA, 0xAA, 0xAA, 0xAA, 0xAA, 0x80];

/// The PD_SCK byte that looks at DOUT without clocking (eight bit-times low).
pub const PROBE_PATTERN: [u8; 1] = [0x00];

/// PD_SCK high for 80 µs: power-down (a reset once the clock returns low).
pub const POWER_DOWN_PATTERN: [u8; 10] = [0xFF; 10];

/// Is a conversion ready, from the DOUT byte read during [`PROBE_PATTERN`] (DOUT low on its
/// first bit-time)?
pub fn data_ready(dout: &[u8; 1]) -> bool {
    dout[0] & 0x80 == 0
}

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

#[cfg(test)]
mod tests {
    use super::*;

    /// Rising edges of a PD_SCK stream, the clock low before it.
    fn pulses(pattern: &[u8]) -> u32 {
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
    fn read_patterns_give_25_26_27_pulses() {
        for g in [Gain::A128, Gain::B32, Gain::A64] {
            assert_eq!(pulses(&read_pattern(g)), g.pulses(), "{g:?}");
            assert_eq!(Gain::from_pulses(g.pulses()), Some(g));
        }
        assert_eq!(READ_PATTERN, read_pattern(Gain::A128));
        assert_eq!(pulses(&PROBE_PATTERN), 0);
        assert_eq!(pulses(&POWER_DOWN_PATTERN), 1);
        assert!(POWER_DOWN_PATTERN.len() * 8 > 60, "high for over 60 µs");
        assert_eq!(Gain::from_factor(64), Some(Gain::A64));
        assert_eq!(Gain::from_factor(100), None);
        assert_eq!(Gain::from_pulses(24), None);
    }

    /// The DOUT bytes of a read of `value`: data bit `23 - i` on bit `2i + 1` of the stream.
    fn dout_of(value: i32) -> [u8; 7] {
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
    fn decodes_signed_24_bit_including_both_saturation_codes() {
        for v in [0, 1, -1, 8_388_607, -8_388_608, 123_456, -654_321] {
            assert_eq!(decode(&dout_of(v)), v);
        }
    }

    #[test]
    fn data_ready_is_dout_low() {
        assert!(data_ready(&[0x00]));
        assert!(data_ready(&[0x7F]));
        assert!(!data_ready(&[0x80]));
    }
}
