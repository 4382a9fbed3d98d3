//! Vaisala HMP/HMT series probes (HMP155, HMT330, HMP60/110) on a serial line, polled with
//! `SEND`.
//!
//! The probe answers one line of `NAME= value unit` fields in the order its `FORM` setting
//! gives, e.g. the factory format `RH= 45.2 %RH T= 23.1 'C`, ended by CR LF; a quantity it
//! cannot measure is a run of stars (`RH=***.* %RH`). [`parse_send_reply`] reads such a line in
//! any field order (other fields such as `Td=` are skipped) and refuses one without both
//! quantities, with a non-metric unit, stars or a value out of range, with a
//! [`SendReplyError`] naming the field. With `ECHO ON` the probe first echoes the command
//! ([`is_echo`]). [`write_send_reply`] formats the factory line, as an emulator sends it.

use super::EnvironmentReading;
use core::fmt::Write as _;

/// The poll command, as sent.
pub const SEND_COMMAND: &[u8] = b"SEND\r";
/// Longest reply line, bytes (a longer one is garbage).
pub const MAX_LINE: usize = 160;
/// The temperature range the probes measure, °C.
pub const TEMPERATURE_RANGE_C: core::ops::RangeInclusive<f64> = -40.0..=80.0;

/// One of the two quantities of a reply.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Quantity {
    /// `T=`: temperature.
    Temperature,
    /// `RH=`: relative humidity.
    Humidity,
}

impl core::fmt::Display for Quantity {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            Self::Temperature => "T",
            Self::Humidity => "RH",
        })
    }
}

/// Why a `SEND` reply line is refused; the texts borrow from the line.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum SendReplyError<'a> {
    /// The probe sent stars: it cannot measure this quantity.
    #[error("{field}= {text}: the probe reports no value (sensor fault)")]
    NoValue {
        /// Which field.
        field: Quantity,
        /// The stars as sent.
        text: &'a str,
    },
    /// The value is not a finite decimal number.
    #[error("{field}= {text:?}: not a number")]
    NotANumber {
        /// Which field.
        field: Quantity,
        /// The value as sent.
        text: &'a str,
    },
    /// The unit is not the metric one.
    #[error("{field}= {value} {unit}: unit must be {}", match .field { Quantity::Temperature => "'C (set the probe to metric: UNIT M)", Quantity::Humidity => "%RH" })]
    WrongUnit {
        /// Which field.
        field: Quantity,
        /// The value.
        value: f64,
        /// The unit as sent.
        unit: &'a str,
    },
    /// The value is outside what the probe can measure.
    #[error("{field}= {value} {}: outside {}", match .field { Quantity::Temperature => "'C", Quantity::Humidity => "%RH" }, match .field { Quantity::Temperature => "-40..80 'C", Quantity::Humidity => "0..100 %" })]
    OutOfRange {
        /// Which field.
        field: Quantity,
        /// The value.
        value: f64,
    },
    /// A field appears twice.
    #[error("{field}= appears twice")]
    Repeated {
        /// Which field.
        field: Quantity,
    },
    /// A field is missing.
    #[error("no {field}= field (set the probe's FORM to output T and RH)")]
    Missing {
        /// Which field.
        field: Quantity,
    },
}

/// Is `line` the probe's echo of the `SEND` command (not a reply)?
pub fn is_echo(line: &str) -> bool {
    line.trim().eq_ignore_ascii_case("SEND")
}

/// Parse one reply line of `SEND` (without its CR LF).
pub fn parse_send_reply(line: &str) -> Result<EnvironmentReading, SendReplyError<'_>> {
    let mut temperature_c = None;
    let mut rh_percent = None;
    let mut rest = line;
    while let Some(eq) = rest.find('=') {
        let name = rest[..eq]
            .trim_end()
            .rsplit(|c: char| c.is_whitespace())
            .next()
            .unwrap_or("");
        let after = rest[eq + 1..].trim_start();
        let value_end = after.find(char::is_whitespace).unwrap_or(after.len());
        let text = &after[..value_end];
        let after_value = after[value_end..].trim_start();
        let unit_end = after_value
            .find(char::is_whitespace)
            .unwrap_or(after_value.len());
        let unit = &after_value[..unit_end];
        rest = &after_value[unit_end..];
        let (field, slot) = match name {
            "T" => (Quantity::Temperature, &mut temperature_c),
            "RH" => (Quantity::Humidity, &mut rh_percent),
            _ => continue,
        };
        if text.contains('*') {
            return Err(SendReplyError::NoValue { field, text });
        }
        let value: f64 = text
            .parse()
            .ok()
            .filter(|v: &f64| v.is_finite())
            .ok_or(SendReplyError::NotANumber { field, text })?;
        let (unit_ok, range) = match field {
            Quantity::Temperature => (matches!(unit, "'C" | "°C" | "C"), TEMPERATURE_RANGE_C),
            Quantity::Humidity => (matches!(unit, "%RH" | "%"), 0.0..=100.0),
        };
        if !unit_ok {
            return Err(SendReplyError::WrongUnit { field, value, unit });
        }
        if !range.contains(&value) {
            return Err(SendReplyError::OutOfRange { field, value });
        }
        if slot.replace(value).is_some() {
            return Err(SendReplyError::Repeated { field });
        }
    }
    match (temperature_c, rh_percent) {
        (Some(temperature_c), Some(rh_percent)) => Ok(EnvironmentReading {
            temperature_c,
            rh_percent,
        }),
        (None, _) => Err(SendReplyError::Missing {
            field: Quantity::Temperature,
        }),
        (_, None) => Err(SendReplyError::Missing {
            field: Quantity::Humidity,
        }),
    }
}

/// The output buffer is too small for the line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("Vaisala reply does not fit in {capacity} bytes")]
pub struct BufferTooSmall {
    /// The buffer's length.
    pub capacity: usize,
}

struct SliceWriter<'a> {
    buf: &'a mut [u8],
    len: usize,
}

impl core::fmt::Write for SliceWriter<'_> {
    fn write_str(&mut self, s: &str) -> core::fmt::Result {
        let end = self.len + s.len();
        if end > self.buf.len() {
            return Err(core::fmt::Error);
        }
        self.buf[self.len..end].copy_from_slice(s.as_bytes());
        self.len = end;
        Ok(())
    }
}

/// Format the factory reply line `RH= 45.2 %RH T= 23.1 'C` (CR LF included) into `out`, one
/// decimal, each value right-aligned in 5 characters; `None` is the probe's stars (`***.*`).
/// Returns the length.
pub fn write_send_reply(
    temperature_c: Option<f64>,
    rh_percent: Option<f64>,
    out: &mut [u8],
) -> Result<usize, BufferTooSmall> {
    let capacity = out.len();
    let mut w = SliceWriter { buf: out, len: 0 };
    let field = |w: &mut SliceWriter<'_>, v: Option<f64>| match v {
        Some(v) => write!(w, "{v:5.1}"),
        None => w.write_str("***.*"),
    };
    let result = w
        .write_str("RH=")
        .and_then(|()| field(&mut w, rh_percent))
        .and_then(|()| w.write_str(" %RH T="))
        .and_then(|()| field(&mut w, temperature_c))
        .and_then(|()| w.write_str(" 'C\r\n"));
    result.map_err(|_| BufferTooSmall { capacity })?;
    Ok(w.len)
}

#[cfg(test)]
mod tests {
    use super::*;

    extern crate std;
    use std::string::ToString;

    #[test]
    fn factory_format_and_other_orders_parse() {
        let r = parse_send_reply("RH= 45.2 %RH T= 23.1 'C").unwrap();
        assert_eq!((r.temperature_c, r.rh_percent), (23.1, 45.2));
        let r = parse_send_reply("T=-5.25 'C Td= -8.0 'C RH=100.0 %RH").unwrap();
        assert_eq!((r.temperature_c, r.rh_percent), (-5.25, 100.0));
    }

    #[test]
    fn bad_lines_are_refused_naming_the_field() {
        for (line, want) in [
            (
                "RH=***.* %RH T= 23.1 'C",
                "RH= ***.*: the probe reports no value",
            ),
            ("RH= 45.2 %RH T= 73.6 'F", "unit must be 'C"),
            ("RH= 45.2 %RH", "no T= field"),
            ("T= 23.1 'C", "no RH= field"),
            ("RH= 4x.2 %RH T= 23.1 'C", "RH= \"4x.2\": not a number"),
            ("RH= 145.2 %RH T= 23.1 'C", "outside 0..100"),
            ("RH= 45.2 %RH T= 123.1 'C", "outside -40..80"),
            ("RH= 45.2 %RH T= 23.1 'C RH= 40.0 %RH", "RH= appears twice"),
            ("RH= nan %RH T= 23.1 'C", "not a number"),
            ("\u{7f}\u{3}garbage", "no T= field"),
        ] {
            let e = parse_send_reply(line).unwrap_err().to_string();
            assert!(e.contains(want), "{line:?}: {e}");
        }
    }

    #[test]
    fn the_factory_line_is_written_as_the_probe_sends_it() {
        let mut buf = [0u8; 64];
        let n = write_send_reply(Some(23.1), Some(45.2), &mut buf).unwrap();
        assert_eq!(&buf[..n], b"RH= 45.2 %RH T= 23.1 'C\r\n");
        let n = write_send_reply(Some(23.1), None, &mut buf).unwrap();
        assert_eq!(&buf[..n], b"RH=***.* %RH T= 23.1 'C\r\n");
        assert_eq!(
            write_send_reply(Some(1.0), Some(2.0), &mut buf[..10]),
            Err(BufferTooSmall { capacity: 10 })
        );
        assert!(is_echo(" send ") && !is_echo("SENDX"));
    }
}
