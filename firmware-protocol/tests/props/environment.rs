//! Property tests for the environment sensors' codecs: the Vaisala `SEND` line (the factory
//! format written then parsed gives the values to its one decimal, in any field order; no line
//! makes the parser panic or return an out-of-range value) and the SHT4x frame (CRC-8 catches
//! every single-bit error; encode then decode gives the values back within half a tick).

use firmware_protocol::environment::sht4x;
use firmware_protocol::environment::vaisala::{self, parse_send_reply, write_send_reply};
use proptest::prelude::*;

/// Sensirion's CRC-8 written out as polynomial division, bit by bit over the 16-bit word
/// followed by eight zero bits, with the initial 0xFF folded into the first byte (an
/// independent reference for [`sht4x::crc8`]).
fn crc8_reference(word: u16) -> u8 {
    let mut reg: u32 = (u32::from(word) ^ 0xFF00) << 8;
    for bit in (8..24).rev() {
        if reg & (1 << bit) != 0 {
            reg ^= 0x131 << (bit - 8);
        }
    }
    reg as u8
}

proptest! {
    #[test]
    fn vaisala_factory_lines_round_trip_to_one_decimal(
        t_tenths in -400i32..=800,
        rh_tenths in 0i32..=1000,
    ) {
        let (t, rh) = (f64::from(t_tenths) / 10.0, f64::from(rh_tenths) / 10.0);
        let mut buf = [0u8; 64];
        let n = write_send_reply(Some(t), Some(rh), &mut buf).unwrap();
        prop_assert!(n <= vaisala::MAX_LINE);
        prop_assert_eq!(&buf[n - 2..n], b"\r\n");
        let line = std::str::from_utf8(&buf[..n - 2]).unwrap();
        let r = parse_send_reply(line).unwrap();
        prop_assert!((r.temperature_c - t).abs() < 1e-9, "{} {}", line, t);
        prop_assert!((r.rh_percent - rh).abs() < 1e-9, "{} {}", line, rh);
    }

    #[test]
    fn vaisala_field_order_and_extra_fields_do_not_matter(
        t_tenths in -400i32..=800,
        rh_tenths in 0i32..=1000,
        td_tenths in -600i32..=600,
        order in 0usize..6,
    ) {
        let (t, rh) = (f64::from(t_tenths) / 10.0, f64::from(rh_tenths) / 10.0);
        let fields = [
            format!("T= {t:.1} 'C"),
            format!("RH= {rh:.1} %RH"),
            format!("Td= {:.1} 'C", f64::from(td_tenths) / 10.0),
        ];
        let perms = [[0, 1, 2], [0, 2, 1], [1, 0, 2], [1, 2, 0], [2, 0, 1], [2, 1, 0]];
        let line = perms[order].iter().map(|&i| fields[i].as_str()).collect::<Vec<_>>().join(" ");
        let r = parse_send_reply(&line).unwrap();
        prop_assert!((r.temperature_c - t).abs() < 1e-9);
        prop_assert!((r.rh_percent - rh).abs() < 1e-9);
    }

    #[test]
    fn vaisala_any_line_parses_or_is_refused_never_out_of_range(line in "\\PC{0,80}") {
        if let Ok(r) = parse_send_reply(&line) {
            prop_assert!((-40.0..=80.0).contains(&r.temperature_c), "{}", line);
            prop_assert!((0.0..=100.0).contains(&r.rh_percent), "{}", line);
        }
    }

    #[test]
    fn vaisala_stars_are_a_sensor_fault(t_tenths in -400i32..=800) {
        let mut buf = [0u8; 64];
        let n = write_send_reply(Some(f64::from(t_tenths) / 10.0), None, &mut buf).unwrap();
        let line = std::str::from_utf8(&buf[..n - 2]).unwrap();
        let e = parse_send_reply(line).unwrap_err().to_string();
        prop_assert!(e.starts_with("RH= ***.*: the probe reports no value"), "{}", e);
    }

    #[test]
    fn sht4x_crc_is_the_polynomial_division(word in any::<u16>()) {
        prop_assert_eq!(sht4x::crc8(&word.to_be_bytes()), crc8_reference(word));
    }

    #[test]
    fn sht4x_every_single_bit_error_is_caught(
        t in -45.0f64..130.0,
        rh in 0.0f64..100.0,
        bit in 0usize..48,
    ) {
        let mut f = sht4x::encode(t, rh);
        f[bit / 8] ^= 1 << (bit % 8);
        let e = sht4x::decode(&f).unwrap_err();
        let word = if bit < 24 { sht4x::Word::Temperature } else { sht4x::Word::Humidity };
        prop_assert_eq!(e.word, word);
    }

    #[test]
    fn sht4x_encode_then_decode_is_within_half_a_tick(t in -45.0f64..130.0, rh in 0.0f64..100.0) {
        let r = sht4x::decode(&sht4x::encode(t, rh)).unwrap();
        prop_assert!((r.temperature_c - t).abs() <= 0.5 * 175.0 / 65535.0 + 1e-9);
        prop_assert!((r.rh_percent - rh).abs() <= 0.5 * 125.0 / 65535.0 + 1e-9);
    }

    #[test]
    fn sht4x_decoded_humidity_is_always_in_range(frame in any::<[u8; 6]>()) {
        if let Ok(r) = sht4x::decode(&frame) {
            prop_assert!((0.0..=100.0).contains(&r.rh_percent));
            prop_assert!((-45.0..=130.0).contains(&r.temperature_c));
        }
    }
}
