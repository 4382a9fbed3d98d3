//! Property tests for the HX711 bit streams: a DOUT stream built bit by bit as the datasheet
//! describes it (data bit `23 - i` on the low half of pulse `i`) decodes to the 24-bit two's
//! complement value it carries, whatever the levels of the other bit-times; the read patterns
//! clock exactly 25, 26 or 27 pulses and end low.

use firmware_protocol::hx711::{decode, dout_high_after_read, read_pattern, Gain};
use proptest::prelude::*;

/// The DOUT bytes a chip holding `value` gives during a read, with `filler` on the bit-times
/// the host does not sample, and DOUT high after the 24th pulse.
fn dout_stream(value: i32, filler: [u8; 7]) -> [u8; 7] {
    let v = (value as u32) & 0x00FF_FFFF;
    let mut out = filler;
    for i in 0..24 {
        let bit = 2 * i + 1;
        let mask = 1u8 << (7 - bit % 8);
        if (v >> (23 - i)) & 1 == 1 {
            out[bit / 8] |= mask;
        } else {
            out[bit / 8] &= !mask;
        }
    }
    out[6] |= 1 << (7 - 49 % 8);
    out
}

proptest! {
    #[test]
    fn decode_reads_any_24_bit_value(value in -8_388_608i32..=8_388_607, filler in any::<[u8; 7]>()) {
        let d = dout_stream(value, filler);
        prop_assert_eq!(decode(&d), value);
        prop_assert!(dout_high_after_read(&d));
    }

    #[test]
    fn read_patterns_clock_the_gain_pulses_and_end_low(g in prop::sample::select(vec![Gain::A128, Gain::B32, Gain::A64])) {
        let p = read_pattern(g);
        let bits: Vec<bool> = p.iter().flat_map(|b| (0..8).rev().map(move |k| (b >> k) & 1 == 1)).collect();
        let rising = bits.windows(2).filter(|w| !w[0] && w[1]).count() + usize::from(bits[0]);
        prop_assert_eq!(rising as u32, g.pulses());
        prop_assert!(!bits[bits.len() - 1], "the clock ends low");
        // No high level lasts over 60 µs (one bit-time each): no power-down inside a read.
        prop_assert!(bits.split(|b| !b).all(|run| run.len() < 60));
    }
}
