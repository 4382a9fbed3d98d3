//! Raw byte captures: the sensor's byte stream as received (e.g. `cat /dev/ttyUSB0 > x.bin`),
//! 20-byte `55 61` or classic 11-byte `55 5x` frames, garbage and cut frames included.
//!
//! A hex dump of such a stream (`55 61 fc ff …`, white space anywhere) is read the same way.
//! Text lines before the first frame (some serial tools start their file with a line such as
//! `ADDR:,HighMode:`) are skipped and counted ([`after_preamble`]).
//!
//! Classic streams may carry a `55 50` time frame with every sample group: the sensor's own
//! clock, which is then the sample clock (rate and gaps without `--rate-hz`). Otherwise there are no
//! times in such a file (a stream of `55 61` frames, an SD-card logger's `.TXT` file of classic
//! frames), so the analysis can only put the samples on the nominal rate's time axis: the rate
//! must be given (`--rate-hz HZ`), and the true rate (real units run 0.5–1 % under nominal) cannot
//! be measured from it.

use super::describe::{Layout, Skipped};
use super::{Capture, CaptureError, Format};
use firmware_protocol::witmotion::FrameFamily;
use rig_analysis::accel::ByteStreamRecorder;

/// Longest text line taken for a preamble, bytes.
const PREAMBLE_LINE_MAX: usize = 256;
/// Most preamble lines skipped.
const PREAMBLE_LINES_MAX: usize = 8;

/// The text lines a binary capture starts with, and the bytes after them: each line is
/// printable text (UTF-8, tabs) of at most 256 bytes ending in `\n`, followed by more bytes
/// that are not such a line. A file of text only has no preamble (it is no binary capture).
pub fn after_preamble(bytes: &[u8]) -> (usize, &[u8]) {
    let mut rest = bytes;
    let mut lines = 0;
    while lines < PREAMBLE_LINES_MAX {
        let Some(end) = rest
            .iter()
            .take(PREAMBLE_LINE_MAX)
            .position(|&b| b == b'\n')
        else {
            break;
        };
        let line = &rest[..end];
        let text = std::str::from_utf8(line).is_ok_and(|t| {
            !t.trim().is_empty() && t.chars().all(|c| !c.is_control() || c == '\t' || c == '\r')
        });
        if !text {
            break;
        }
        rest = &rest[end + 1..];
        lines += 1;
    }
    if lines > 0 && (rest.is_empty() || super::csv::looks_like_text(rest)) {
        return (0, bytes);
    }
    (lines, rest)
}

/// Read a raw byte capture; `rate_hz` is the sensor's nominal rate (required unless the stream
/// carries the sensor's clock).
pub(crate) fn read(
    label: &str,
    bytes: &[u8],
    rate_hz: Option<f64>,
) -> Result<Capture, CaptureError> {
    let decoded = hex_text(bytes);
    let (preamble_lines, body) = match decoded.as_deref() {
        Some(d) => (0, d),
        None => after_preamble(bytes),
    };
    let mut recorder = ByteStreamRecorder::new(rate_hz);
    recorder.push_chunk(None, body);
    let time_frames = recorder.time_frames();
    let record = recorder.finish();
    let layout = match record.decode.family() {
        Some(FrameFamily::Classic11) if time_frames > 0 => Layout::SerialClassic,
        Some(FrameFamily::Classic11) => Layout::SdCard,
        _ => Layout::RawStream,
    };
    if !record.has_sensor_clock() && rate_hz.is_none() {
        return Err(CaptureError::NoTiming {
            path: label.to_owned(),
            what: match layout {
                Layout::SdCard if !record.is_empty() => "a raw capture of classic 11-byte frames \
                    without 55 50 time frames (an SD-card logger file?)"
                    .into(),
                _ => "a raw byte capture".into(),
            },
        });
    }
    if record.is_empty() {
        return Err(CaptureError::NoAccelFrames {
            path: label.to_owned(),
            detail: format!(
                "{} bytes hold no 55 61 or 55 5x accelerometer frame ({} register replies, {} \
                 bytes discarded, {} checksum errors)",
                body.len(),
                record.decode.register_frames,
                record.decode.discarded_bytes,
                record.decode.checksum_errors
            ),
        });
    }
    let sensor_clock = record
        .has_sensor_clock()
        .then(|| format!("{time_frames} 55 50 time frames"));
    let mut notes = Vec::new();
    if let Some(start) = first_time(body) {
        if record.has_sensor_clock() {
            let set = start.year >= 2010;
            notes.push(format!(
                "the sensor clock starts at {:04}-{:02}-{:02} {:02}:{:02}:{:02}.{:03}{}",
                start.year,
                start.month,
                start.day,
                start.hour,
                start.minute,
                start.second,
                start.millisecond,
                if set {
                    ""
                } else {
                    ": it was never set, and is used for intervals only"
                }
            ));
        }
    }
    Ok(Capture {
        format: Format::Raw,
        detected: true,
        layout,
        record,
        header: None,
        other_lines: Vec::new(),
        units_read: bytes.len(),
        skipped: Skipped {
            preamble_lines,
            ..Skipped::default()
        },
        sensor_clock,
        host_clock: None,
        text: None,
        notes,
        warnings: Vec::new(),
    })
}

/// The first `55 50` time frame's clock.
fn first_time(bytes: &[u8]) -> Option<firmware_protocol::witmotion::ClassicTime> {
    let mut decoder = firmware_protocol::witmotion::StreamDecoder::new();
    let mut first = None;
    for chunk in bytes.chunks(4096) {
        decoder.push(chunk, |f| {
            if let firmware_protocol::witmotion::Frame::Classic(c) = f {
                if first.is_none() {
                    first = c.time();
                }
            }
        });
        if first.is_some() {
            break;
        }
    }
    first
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
