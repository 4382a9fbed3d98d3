//! Raw byte captures: the sensor's byte stream as received (e.g. `cat /dev/ttyUSB0 > x.bin`),
//! 20-byte `55 61` or classic 11-byte `55 5x` frames, garbage and cut frames included.
//!
//! A hex dump of such a stream (`55 61 fc ff …`, white space anywhere) is read the same way.
//!
//! There are no host times in such a file, so the analysis can only put the samples on the
//! nominal rate's time axis: the rate must be given (`--rate HZ`), and the true rate (real units
//! run 0.5–1 % under nominal) cannot be measured from it.

use super::{Capture, CaptureError, Format};
use rig_analysis::accel::ByteStreamRecorder;

/// Read a raw byte capture; `rate_hz` is the sensor's nominal rate (required).
pub(crate) fn read(
    label: &str,
    bytes: &[u8],
    rate_hz: Option<f64>,
) -> Result<Capture, CaptureError> {
    let Some(rate_hz) = rate_hz else {
        return Err(CaptureError::NoTiming {
            path: label.to_owned(),
            what: "a raw byte capture".into(),
        });
    };
    let decoded = hex_text(bytes);
    let bytes = decoded.as_deref().unwrap_or(bytes);
    let mut recorder = ByteStreamRecorder::new(Some(rate_hz));
    recorder.push_chunk(None, bytes);
    let record = recorder.finish();
    if record.is_empty() {
        return Err(CaptureError::NoAccelFrames {
            path: label.to_owned(),
            detail: format!(
                "{} bytes hold no 55 61 or 55 5x accelerometer frame ({} register replies, {} \
                 bytes discarded, {} checksum errors)",
                bytes.len(),
                record.decode.register_frames,
                record.decode.discarded_bytes,
                record.decode.checksum_errors
            ),
        });
    }
    Ok(Capture {
        format: Format::Raw,
        detected: true,
        record,
        header: None,
        other_lines: Vec::new(),
        units_read: bytes.len(),
        warnings: Vec::new(),
    })
}

/// Is this a hex dump: only hex digits (an even number, at least one) and white space?
pub fn is_hex_text(bytes: &[u8]) -> bool {
    let mut digits = 0usize;
    for &b in bytes {
        if b.is_ascii_hexdigit() {
            digits += 1;
        } else if !b.is_ascii_whitespace() {
            return false;
        }
    }
    digits > 0 && digits & 1 == 0
}

/// A hex dump of the stream (`55 61 fc ff …` or `5561fcff…`, any white space) decoded to
/// bytes; `None` if `bytes` is not such a dump.
pub fn hex_text(bytes: &[u8]) -> Option<Vec<u8>> {
    if !is_hex_text(bytes) {
        return None;
    }
    let digits: Vec<u8> = bytes
        .iter()
        .copied()
        .filter(|b| !b.is_ascii_whitespace())
        .collect();
    let text = std::str::from_utf8(&digits).ok()?;
    super::rig::decode_hex(text).ok()
}

#[cfg(test)]
mod tests {
    use crate::capture::{read_capture_bytes, CaptureError, Format, ReadOptions};
    use firmware_protocol::witmotion::{ClassicFrame, ClassicKind, StreamFrame};

    fn opts(rate: Option<f64>) -> ReadOptions {
        ReadOptions {
            format: None,
            rate_hz: rate,
        }
    }

    #[test]
    fn reads_long_frames_with_garbage_and_a_cut_tail() {
        let mut bytes = vec![0x00, 0x13, 0x55];
        for k in 0..10 {
            let f = StreamFrame::from_physical([0.5, 0.0, f64::from(k)], [0.0; 3], [0.0; 3]);
            bytes.extend_from_slice(&f.encode());
        }
        bytes.extend_from_slice(&[0x55, 0x61, 0x01]);
        let cap = read_capture_bytes("r.bin", &bytes, &opts(Some(200.0))).unwrap();
        assert_eq!(cap.format, Format::Raw);
        assert_eq!(cap.record.len(), 10);
        assert!((cap.record.acc_g[7][2] - 7.0).abs() < 1e-3);
        assert!(cap.record.arrivals.is_empty());
        assert_eq!(cap.record.nominal_rate_hz, Some(200.0));
        assert_eq!(cap.units_read, bytes.len());
        assert!(cap.record.decode.discarded_bytes >= 2);
    }

    #[test]
    fn reads_classic_frames_and_flags_clipping() {
        let mut bytes = Vec::new();
        for raw in [[100i16, -200, 2048], [i16::MAX, 0, i16::MIN]] {
            let f = ClassicFrame {
                kind: ClassicKind::Acceleration,
                values: [raw[0], raw[1], raw[2], 0],
            };
            bytes.extend_from_slice(&f.encode());
        }
        let opts = ReadOptions {
            format: Some(Format::Raw),
            rate_hz: Some(100.0),
        };
        let cap = read_capture_bytes("r.bin", &bytes, &opts).unwrap();
        assert_eq!(cap.record.len(), 2);
        assert_eq!(cap.record.clipped[0], [false; 3]);
        assert_eq!(cap.record.clipped[1], [true, false, true]);
    }

    #[test]
    fn needs_a_rate() {
        let bytes = StreamFrame::from_physical([0.0; 3], [0.0; 3], [0.0; 3]).encode();
        let e = read_capture_bytes("r.bin", &bytes, &opts(None)).unwrap_err();
        assert!(matches!(e, CaptureError::NoTiming { .. }), "{e}");
        assert!(e.to_string().contains("--rate"));
    }

    #[test]
    fn no_frames_is_an_error() {
        let opts = ReadOptions {
            format: Some(Format::Raw),
            rate_hz: Some(200.0),
        };
        let e = read_capture_bytes("r.bin", &[0x12; 100], &opts).unwrap_err();
        assert!(matches!(e, CaptureError::NoAccelFrames { .. }), "{e}");
        assert!(e.to_string().contains("100 bytes"));
    }

    #[test]
    fn hex_dump_text_is_a_raw_capture() {
        let f = StreamFrame::from_physical([0.0, 0.0, 1.0], [0.0; 3], [0.0; 3]).encode();
        let mut text = String::new();
        for _ in 0..5 {
            for b in f {
                text.push_str(&format!("{b:02X} "));
            }
            text.push('\n');
        }
        assert_eq!(
            crate::capture::detect_format(text.as_bytes()),
            Some(Format::Raw)
        );
        let cap = read_capture_bytes("d.txt", text.as_bytes(), &opts(Some(50.0))).unwrap();
        assert_eq!(cap.format, Format::Raw);
        assert_eq!(cap.record.len(), 5);
        assert!((cap.record.acc_g[4][2] - 1.0).abs() < 1e-3);
        assert_eq!(super::hex_text(b"55 6"), None);
        assert_eq!(super::hex_text(b"   "), None);
        assert_eq!(super::hex_text(b"ax,ay"), None);
    }
}
