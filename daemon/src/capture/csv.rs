//! The CSV / text export of WitMotion's PC software (and look-alikes), read liberally.
//!
//! What is accepted:
//! - Separators: tab, semicolon or comma, taken from the header line (tab wins, then `;`, then
//!   `,`). Cells may be quoted. Decimal commas are accepted where the separator is not a comma,
//!   and in the `a, b` style some locales export (comma-space between fields, comma in numbers).
//! - Encoding: UTF-8 (with or without BOM), UTF-16 with BOM, or anything else read lossily (the
//!   Chinese-locale exports write `°` in GBK; only ASCII matters here).
//! - Lines before the header (e.g. `StartTime:` or `#`/`%` comments) are skipped: the header is
//!   the first line, among the first 64, that names three acceleration axes.
//! - Acceleration columns: `Acceleration X(g)`, `Acc X(g)`, `AccX(g)`, `ax(g)`, `accel_x [m/s²]`,
//!   `acc_x_g`…: case, spaces, `_`, `-` and `.` are ignored; the unit sits in `(…)` or `[…]` or
//!   after a last `_`. Units: `g`, `mg`, `m/s²` (any spelling: `m/s^2`, `m/s2`, `ms2`, `m·s⁻²`).
//!   With no unit the values are taken as g unless their mean (gravity) is near 9.8 (warning).
//! - Time: the column named `Time` (the PC's clock as each row arrived), else `Chip Time`, else
//!   `timestamp`/`t`. Cells may be times of day (`16:44:16.689`, `16:44:16:689` with milliseconds
//!   after a colon), dates with times (`2024-3-19 16:44:16.689`, ISO `T`), or seconds (a unit
//!   `(ms)` in the header means milliseconds). Rows with the same time form one arrival; times
//!   are relative to the first row; a time of day that drops by over 12 h has passed midnight.
//! - A `Device name` column with several devices: the first device's rows are read, the others
//!   skipped (warning).
//! - Clipping: a value within 0.125 % of ±16 g (|a| ≥ 15.98 g, allowing for rounded printing and
//!   exports that convert with g = 9.8 m/s²) is flagged as clipped.
//!
//! Errors name the line and the field (1-based, as `path:line:field`): a row with too few fields,
//! an empty or non-numeric acceleration cell, an unreadable time, a unit not understood. A last
//! row cut short (no final newline) is dropped with a warning.

use super::{Capture, CaptureError, CaptureWarning, Format, Location};
use firmware_protocol::witmotion::{ACC_FULL_SCALE_G, STANDARD_GRAVITY_MS2};
use rig_analysis::accel::AccelRecord;

/// |a| at or above this (in g) counts as clipped.
pub const CLIP_THRESHOLD_G: f64 = ACC_FULL_SCALE_G * (1.0 - 0.00125);

/// Lines searched for the header.
const HEADER_SEARCH_LINES: usize = 64;

/// One data row: acceleration in the file's units and its time, if any.
type Row = ([f64; 3], Option<f64>);

/// Does this look like text (a CSV) rather than binary sensor bytes?
pub fn looks_like_text(bytes: &[u8]) -> bool {
    if bytes.starts_with(&[0xFF, 0xFE]) || bytes.starts_with(&[0xFE, 0xFF]) {
        return true;
    }
    let head = &bytes[..bytes.len().min(8192)];
    if head.is_empty() || head.contains(&0) {
        return false;
    }
    let control = head
        .iter()
        .filter(|&&b| b < 0x20 && !matches!(b, b'\t' | b'\n' | b'\r'))
        .count();
    control * 100 <= head.len()
}

/// Bytes to text: UTF-8 (BOM stripped), UTF-16 by BOM, else lossy UTF-8.
fn decode_text(bytes: &[u8]) -> String {
    let utf16 = |be: bool| {
        let units: Vec<u16> = bytes[2..]
            .chunks_exact(2)
            .map(|p| {
                if be {
                    u16::from_be_bytes([p[0], p[1]])
                } else {
                    u16::from_le_bytes([p[0], p[1]])
                }
            })
            .collect();
        String::from_utf16_lossy(&units)
    };
    if bytes.starts_with(&[0xFF, 0xFE]) {
        return utf16(false);
    }
    if bytes.starts_with(&[0xFE, 0xFF]) {
        return utf16(true);
    }
    let body = super::strip_utf8_bom(bytes);
    String::from_utf8_lossy(body).into_owned()
}

/// One header name taken apart: compact lowercase base and the unit, if any.
#[derive(Debug, Clone, PartialEq)]
struct ColumnName {
    compact: String,
    unit: Option<String>,
}

fn split_name(name: &str) -> ColumnName {
    let name = name.trim().trim_matches('"').trim();
    let mut base = name.to_owned();
    let mut unit = None;
    for (open, close) in [('(', ')'), ('[', ']')] {
        if let (Some(o), Some(c)) = (base.rfind(open), base.rfind(close)) {
            if o < c {
                let u = base[o + 1..c].trim().to_owned();
                base = format!("{}{}", &base[..o], &base[c + 1..]);
                unit = Some(u);
                break;
            }
        }
    }
    if unit.is_none() {
        // `acc_x_g`, `ax_ms2`: a unit after the last underscore.
        if let Some((head, tail)) = base.rsplit_once('_') {
            if unit_to_g(tail).is_some() && compact(head).len() > 1 {
                unit = Some(tail.to_owned());
                base = head.to_owned();
            }
        }
    }
    ColumnName {
        compact: compact(&base),
        unit: unit.filter(|u| !u.is_empty()),
    }
}

fn compact(s: &str) -> String {
    s.chars()
        .filter(|c| !matches!(c, ' ' | '_' | '-' | '.' | ':' | '\t'))
        .flat_map(char::to_lowercase)
        .collect()
}

/// Which acceleration axis a compact name is, if any.
fn accel_axis(compact: &str) -> Option<usize> {
    let last = compact.chars().last()?;
    let axis = match last {
        'x' => 0,
        'y' => 1,
        'z' => 2,
        _ => return None,
    };
    let stem = &compact[..compact.len() - 1];
    matches!(
        stem,
        "acceleration" | "accelerationaxis" | "accel" | "acc" | "accl" | "a" | "accelerometer"
    )
    .then_some(axis)
}

/// The factor from a unit to g; `None` if not an acceleration unit.
fn unit_to_g(unit: &str) -> Option<f64> {
    let u: String = unit
        .chars()
        .filter(|c| !c.is_whitespace())
        .flat_map(char::to_lowercase)
        .collect();
    match u.as_str() {
        "g" | "g0" | "gn" => Some(1.0),
        "mg" => Some(1e-3),
        "m/s²" | "m/s^2" | "m/s2" | "ms2" | "ms^-2" | "ms-2" | "m/s/s" | "m·s⁻²" | "m*s^-2"
        | "m·s^-2" | "ms⁻²" | "mps2" | "m/sec2" | "m/sec^2" => Some(1.0 / STANDARD_GRAVITY_MS2),
        _ => None,
    }
}

/// Time columns, best first.
fn time_rank(compact: &str) -> Option<u8> {
    match compact {
        "time" => Some(0),
        "chiptime" => Some(1),
        "timestamp" | "datetime" => Some(2),
        "t" | "times" | "elapsedtime" => Some(3),
        _ => None,
    }
}

fn choose_delimiter(line: &str) -> char {
    if line.contains('\t') {
        '\t'
    } else if line.contains(';') {
        ';'
    } else {
        ','
    }
}

fn split_fields(line: &str, delimiter: char) -> Vec<String> {
    line.split(delimiter)
        .map(|f| f.trim().trim_matches('"').trim().to_owned())
        .collect()
}

fn is_decimal_comma_number(s: &str) -> bool {
    let s = s.trim();
    let s = s.strip_prefix(['-', '+']).unwrap_or(s);
    match s.split_once(',') {
        Some((a, b)) => {
            !a.is_empty()
                && !b.is_empty()
                && a.chars().all(|c| c.is_ascii_digit())
                && b.chars().all(|c| c.is_ascii_digit())
        }
        None => false,
    }
}

/// Split a data row. With a comma separator and more fields than the header, try the
/// `a, b` style: fields split at comma-space, numbers keep their decimal comma.
fn split_row(line: &str, delimiter: char, header_fields: usize) -> (Vec<String>, bool) {
    let fields = split_fields(line, delimiter);
    if delimiter != ',' || fields.len() <= header_fields || !line.contains(", ") {
        return (fields, false);
    }
    let mut parts: Vec<String> = line
        .split(", ")
        .map(|f| f.trim().trim_matches('"').trim().to_owned())
        .collect();
    // Leading fields joined by a bare comma (e.g. time and date): split those that are not
    // decimal-comma numbers until the count matches.
    while parts.len() < header_fields {
        let Some(i) = parts
            .iter()
            .position(|p| p.contains(',') && !is_decimal_comma_number(p))
        else {
            break;
        };
        let p = parts.remove(i);
        if let Some((a, b)) = p.split_once(',') {
            parts.insert(i, b.trim().to_owned());
            parts.insert(i, a.trim().to_owned());
        }
    }
    if parts.len() == header_fields {
        (parts, true)
    } else {
        (fields, false)
    }
}

/// A number, with a decimal comma allowed when `decimal_comma`; finite only.
fn parse_number(cell: &str, decimal_comma: bool) -> Option<f64> {
    let s = cell.trim();
    if s.is_empty() {
        return None;
    }
    let owned;
    let s = if decimal_comma && s.contains(',') && !s.contains('.') {
        owned = s.replace(',', ".");
        owned.as_str()
    } else {
        s
    };
    s.parse::<f64>().ok().filter(|x| x.is_finite())
}

/// A date (`Y-M-D`, `Y/M/D`, `D-M-Y` or `D/M/Y`, four-digit year) as days since 1970-01-01 of
/// the proleptic Gregorian calendar; `None` unless it is a real date.
fn parse_date(token: &str) -> Option<i64> {
    let parts: Vec<&str> = token.split(['-', '/']).collect();
    if parts.len() != 3 {
        return None;
    }
    let (y, m, d) = if parts[0].len() == 4 {
        (parts[0], parts[1], parts[2])
    } else if parts[2].len() == 4 {
        (parts[2], parts[1], parts[0])
    } else {
        return None;
    };
    let date = jiff::civil::Date::new(y.parse().ok()?, m.parse().ok()?, d.parse().ok()?).ok()?;
    let since_epoch = date.duration_since(jiff::civil::date(1970, 1, 1));
    Some(since_epoch.as_secs().div_euclid(86_400))
}

/// `H:M:S`, `H:M:S.fff`, `H:M:S,fff` or `H:M:S:fff` (milliseconds) to seconds of the day.
fn parse_time_of_day(token: &str) -> Option<f64> {
    let fields: Vec<&str> = token.split(':').collect();
    let (h, m, s, ms) = match fields.as_slice() {
        [h, m, s] => (*h, *m, *s, None),
        [h, m, s, ms] => (*h, *m, *s, Some(*ms)),
        _ => return None,
    };
    let h: u32 = h.parse().ok()?;
    let m: u32 = m.parse().ok()?;
    let s: f64 = s.replace(',', ".").parse().ok()?;
    if h > 24 || m > 59 || !(0.0..61.0).contains(&s) {
        return None;
    }
    let extra = match ms {
        Some(ms) if !ms.is_empty() && ms.chars().all(|c| c.is_ascii_digit()) => {
            ms.parse::<f64>().ok()? / 1000.0
        }
        Some(_) => return None,
        None => 0.0,
    };
    Some(f64::from(h) * 3600.0 + f64::from(m) * 60.0 + s + extra)
}

/// A time cell to seconds: `(seconds, has_date)`; `ms_unit` scales plain numbers.
fn parse_time(cell: &str, decimal_comma: bool, scale_s: f64) -> Option<(f64, bool)> {
    let cell = cell.trim();
    if let Some(x) = parse_number(cell, decimal_comma) {
        return Some((x * scale_s, true));
    }
    let mut day = None;
    let mut tod = None;
    for token in cell.split([' ', 'T']).filter(|t| !t.is_empty()) {
        if token.contains(':') {
            if tod.is_some() {
                return None;
            }
            tod = Some(parse_time_of_day(token)?);
        } else {
            if day.is_some() {
                return None;
            }
            day = Some(parse_date(token)?);
        }
    }
    let tod = tod?;
    Some(match day {
        Some(d) => (d as f64 * 86_400.0 + tod, true),
        None => (tod, false),
    })
}

struct Header {
    line_no: usize,
    fields: Vec<String>,
    delimiter: char,
    acc: [usize; 3],
    /// Factor to g per axis; `None`: no unit given.
    acc_scale: [Option<f64>; 3],
    time: Vec<(u8, usize, f64)>,
    device: Option<usize>,
}

fn find_header(label: &str, lines: &[&str]) -> Result<Header, CaptureError> {
    let mut first_nonblank = None;
    for (i, line) in lines.iter().enumerate().take(HEADER_SEARCH_LINES) {
        if line.trim().is_empty() {
            continue;
        }
        first_nonblank.get_or_insert(i);
        let delimiter = choose_delimiter(line);
        let fields = split_fields(line, delimiter);
        let names: Vec<ColumnName> = fields.iter().map(|f| split_name(f)).collect();
        let mut acc = [None; 3];
        for (k, n) in names.iter().enumerate() {
            if let Some(axis) = accel_axis(&n.compact) {
                acc[axis].get_or_insert(k);
            }
        }
        let found = acc.iter().filter(|a| a.is_some()).count();
        if found == 0 {
            continue;
        }
        if found < 3 {
            let missing: Vec<&str> = ["x", "y", "z"]
                .iter()
                .zip(acc)
                .filter(|(_, a)| a.is_none())
                .map(|(n, _)| *n)
                .collect();
            return Err(CaptureError::malformed(
                Location::line(label, i + 1),
                format!(
                    "header has acceleration columns but none for axis {}",
                    missing.join(", ")
                ),
            ));
        }
        let acc = acc.map(|a| a.unwrap_or(0));
        let mut acc_scale = [None; 3];
        for axis in 0..3 {
            let k = acc[axis];
            if let Some(unit) = &names[k].unit {
                match unit_to_g(unit) {
                    Some(f) => acc_scale[axis] = Some(f),
                    None => {
                        return Err(CaptureError::malformed(
                            Location::at(label, i + 1, k + 1),
                            format!(
                                "column \"{}\": unit \"{unit}\" not understood (expected g, mg \
                                 or m/s²)",
                                fields[k]
                            ),
                        ))
                    }
                }
            }
        }
        let mut time: Vec<(u8, usize, f64)> = names
            .iter()
            .enumerate()
            .filter_map(|(k, n)| {
                let rank = time_rank(&n.compact)?;
                let scale = match n.unit.as_deref().map(str::to_lowercase).as_deref() {
                    Some("ms") => 1e-3,
                    Some("us") | Some("µs") => 1e-6,
                    _ => 1.0,
                };
                Some((rank, k, scale))
            })
            .collect();
        time.sort_by_key(|t| t.0);
        let device = names
            .iter()
            .position(|n| n.compact == "devicename" || n.compact == "device");
        return Ok(Header {
            line_no: i + 1,
            fields,
            delimiter,
            acc,
            acc_scale,
            time,
            device,
        });
    }
    let at = match first_nonblank {
        Some(i) => Location::line(label, i + 1),
        None => Location::file(label),
    };
    Err(CaptureError::malformed(
        at,
        "no acceleration columns in the header (looked for e.g. \"Acceleration X(g)\", \
         \"AccX(g)\", \"ax(g)\")",
    ))
}

/// Read a WitMotion CSV export held in memory.
pub(crate) fn read(
    label: &str,
    bytes: &[u8],
    rate_hz: Option<f64>,
) -> Result<Capture, CaptureError> {
    let text = decode_text(bytes);
    let ends_with_newline = text.ends_with('\n');
    let lines: Vec<&str> = text.lines().collect();
    let header = find_header(label, &lines)?;
    let decimal_comma = header.delimiter != ',';
    let needed = header
        .acc
        .iter()
        .chain(header.time.iter().map(|t| &t.1))
        .chain(header.device.iter())
        .copied()
        .max()
        .unwrap_or(0)
        + 1;

    let mut warnings = Vec::new();
    let mut rows: Vec<([f64; 3], Option<f64>, usize)> = Vec::new();
    let mut time_col: Option<(usize, f64)> = None;
    let mut time_has_date = true;
    let mut first_device: Option<String> = None;
    let mut skipped_device_rows = 0usize;
    let last_index = lines
        .iter()
        .rposition(|l| !l.trim().is_empty())
        .unwrap_or(0);
    for (i, line) in lines.iter().enumerate().skip(header.line_no) {
        if line.trim().is_empty() {
            continue;
        }
        let line_no = i + 1;
        let cut_last = i == last_index && !ends_with_newline;
        let (fields, comma_style) = split_row(line, header.delimiter, header.fields.len());
        let row_decimal_comma = decimal_comma || comma_style;
        let result = (|| -> Result<Option<Row>, CaptureError> {
            if fields.len() < needed {
                return Err(CaptureError::malformed(
                    Location::line(label, line_no),
                    format!(
                        "row has {} fields, the header has {} (\"{}\" is field {needed})",
                        fields.len(),
                        header.fields.len(),
                        header.fields[needed - 1]
                    ),
                ));
            }
            if let Some(d) = header.device {
                let dev = &fields[d];
                match &first_device {
                    None => first_device = Some(dev.clone()),
                    Some(first) if first != dev => {
                        skipped_device_rows += 1;
                        return Ok(None);
                    }
                    Some(_) => {}
                }
            }
            let mut acc = [0.0; 3];
            for (slot, &k) in acc.iter_mut().zip(&header.acc) {
                let cell = &fields[k];
                *slot = parse_number(cell, row_decimal_comma).ok_or_else(|| {
                    CaptureError::malformed(
                        Location::at(label, line_no, k + 1),
                        if cell.is_empty() {
                            format!("field {} (\"{}\") is empty", k + 1, header.fields[k])
                        } else {
                            format!(
                                "field {} (\"{}\"): \"{cell}\" is not a number",
                                k + 1,
                                header.fields[k]
                            )
                        },
                    )
                })?;
            }
            if time_col.is_none() {
                time_col = header.time.iter().find_map(|&(_, k, scale)| {
                    parse_time(&fields[k], row_decimal_comma, scale).map(|_| (k, scale))
                });
            }
            let t = match time_col {
                Some((k, scale)) => {
                    let (t, dated) =
                        parse_time(&fields[k], row_decimal_comma, scale).ok_or_else(|| {
                            CaptureError::malformed(
                                Location::at(label, line_no, k + 1),
                                format!(
                                    "field {} (\"{}\"): \"{}\" is not a time",
                                    k + 1,
                                    header.fields[k],
                                    fields[k]
                                ),
                            )
                        })?;
                    time_has_date &= dated;
                    Some(t)
                }
                None => None,
            };
            Ok(Some((acc, t)))
        })();
        match result {
            Ok(Some((acc, t))) => rows.push((acc, t, line_no)),
            Ok(None) => {}
            Err(_) if cut_last => {
                warnings.push(CaptureWarning {
                    at: Location::line(label, line_no),
                    message: "last row is cut short (export interrupted?); it was dropped and \
                              the rest analysed"
                        .into(),
                });
            }
            Err(e) => return Err(e),
        }
    }
    if skipped_device_rows > 0 {
        warnings.push(CaptureWarning {
            at: Location::file(label),
            message: format!(
                "{skipped_device_rows} rows of other devices skipped; read only \"{}\"",
                first_device.clone().unwrap_or_default()
            ),
        });
    }
    if rows.is_empty() {
        return Err(CaptureError::NoAccelFrames {
            path: label.to_owned(),
            detail: format!(
                "the header (line {}) is followed by no data rows",
                header.line_no
            ),
        });
    }
    if time_col.is_none() && rate_hz.is_none() {
        return Err(CaptureError::NoTiming {
            path: label.to_owned(),
            what: if header.time.is_empty() {
                "a CSV without a time column".to_owned()
            } else {
                "a CSV whose time column cannot be read".to_owned()
            },
        });
    }

    // Units: as the header says, else guessed from gravity (the mean vector's length).
    let mut scale = header.acc_scale;
    if scale.iter().any(Option::is_none) {
        let n = rows.len() as f64;
        let mean = [0, 1, 2].map(|a| rows.iter().map(|r| r.0[a]).sum::<f64>() / n);
        let gravity = mean.iter().map(|m| m * m).sum::<f64>().sqrt();
        let guess = if (4.0..20.0).contains(&gravity) {
            warnings.push(CaptureWarning {
                at: Location::line(label, header.line_no),
                message: format!(
                    "no unit on the acceleration columns; their mean ({gravity:.2}) looks like \
                     m/s², read as m/s²"
                ),
            });
            1.0 / STANDARD_GRAVITY_MS2
        } else {
            if !(0.5..2.0).contains(&gravity) {
                warnings.push(CaptureWarning {
                    at: Location::line(label, header.line_no),
                    message: format!(
                        "no unit on the acceleration columns and their mean ({gravity:.2}) \
                         is not gravity in g or m/s²; read as g"
                    ),
                });
            }
            1.0
        };
        for s in &mut scale {
            s.get_or_insert(guess);
        }
    }
    let scale = scale.map(|s| s.unwrap_or(1.0));

    let mut record = AccelRecord::new(rate_hz);
    let t0 = rows.iter().find_map(|r| r.1);
    let mut day_offset = 0.0;
    let mut prev_t: Option<f64> = None;
    let mut pending_t: Option<f64> = None;
    let mut backwards = 0usize;
    let mut first_backwards = 0usize;
    for (acc, t, line_no) in &rows {
        if let (Some(t), Some(t0)) = (t, t0) {
            let mut rel = t - t0 + day_offset;
            if let Some(p) = prev_t {
                if !time_has_date && rel < p - 43_200.0 {
                    day_offset += 86_400.0;
                    rel += 86_400.0;
                }
                if rel < p {
                    if backwards == 0 {
                        first_backwards = *line_no;
                    }
                    backwards += 1;
                }
            }
            prev_t = Some(rel);
            if pending_t.is_some_and(|p| p != rel) {
                record.mark_arrival(pending_t.unwrap_or(rel));
            }
            pending_t = Some(rel);
        }
        let g = [0, 1, 2].map(|a| acc[a] * scale[a]);
        record.push_g(g, g.map(|v| v.abs() >= CLIP_THRESHOLD_G));
    }
    if let Some(p) = pending_t {
        record.mark_arrival(p);
    }
    if backwards > 0 {
        warnings.push(CaptureWarning {
            at: Location::line(label, first_backwards),
            message: format!(
                "time goes backwards ({backwards} time(s), first here); arrival times may be \
                 unreliable"
            ),
        });
    }
    Ok(Capture {
        format: Format::WitmotionCsv,
        detected: true,
        record,
        header: None,
        other_lines: Vec::new(),
        units_read: rows.len(),
        warnings,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::capture::{read_capture_bytes, ReadOptions};

    fn read(text: &str) -> Result<Capture, CaptureError> {
        read_capture_bytes("w.csv", text.as_bytes(), &ReadOptions::default())
    }

    fn err(text: &str) -> String {
        let e = read(text).unwrap_err().to_string();
        assert!(!e.contains('\n'), "multi-line: {e}");
        e
    }

    #[test]
    fn header_names_and_units() {
        for (name, axis, unit) in [
            ("Acceleration X(g)", Some(0), Some(1.0)),
            ("Acc Y(g)", Some(1), Some(1.0)),
            ("AccZ(g)", Some(2), Some(1.0)),
            ("ax(g)", Some(0), Some(1.0)),
            ("accel_y [m/s²]", Some(1), Some(1.0 / STANDARD_GRAVITY_MS2)),
            ("acc_z_g", Some(2), Some(1.0)),
            ("AX (mg)", Some(0), Some(1e-3)),
            ("Angle X(°)", None, None),
            ("Angular velocity X(°/s)", None, None),
            ("Magnetic field X(uT)", None, None),
            ("ShiftX(mm)", None, None),
            ("x", None, None),
        ] {
            let n = split_name(name);
            assert_eq!(accel_axis(&n.compact), axis, "{name}");
            if axis.is_some() {
                assert_eq!(n.unit.as_deref().and_then(unit_to_g), unit, "{name}");
            }
        }
        assert_eq!(split_name("Chip Time()").compact, "chiptime");
        assert_eq!(split_name("Chip Time()").unit, None);
    }

    #[test]
    fn times() {
        assert_eq!(parse_time_of_day("16:44:16.689"), Some(60256.689));
        assert_eq!(parse_time_of_day("16:44:16:689"), Some(60256.689));
        assert_eq!(parse_time_of_day("16:44:16"), Some(60256.0));
        assert_eq!(parse_time_of_day("16:44"), None);
        assert_eq!(parse_time_of_day("25:00:00"), None);
        // Days since the epoch: 2024-03-19 is 54 years (13 leap days: 1972..=2020) and
        // 31 + 29 + 18 days after 1970-01-01.
        assert_eq!(parse_date("1970-1-1"), Some(0));
        assert_eq!(parse_date("2024-3-19"), Some(54 * 365 + 13 + 31 + 29 + 18));
        assert_eq!(parse_date("19/03/2024"), Some(19_801));
        assert_eq!(parse_date("1969-12-31"), Some(-1));
        assert_eq!(parse_date("2024-02-30"), None);
        assert_eq!(parse_date("2023-02-29"), None);
        assert_eq!(parse_date("24-3-19"), None);
        let (t, dated) = parse_time("2024-3-19 16:44:16:689", false, 1.0).unwrap();
        assert!(dated);
        assert!((t - (19_801.0 * 86_400.0 + 60_256.689)).abs() < 1e-6);
        let (t2, _) = parse_time("2024-03-19T16:44:16.689", false, 1.0).unwrap();
        assert_eq!(t, t2);
        assert_eq!(
            parse_time(" 16:44:16.689", false, 1.0),
            Some((60256.689, false))
        );
        assert_eq!(parse_time("12,5", true, 1.0), Some((12.5, true)));
        assert_eq!(parse_time("1500", false, 1e-3), Some((1.5, true)));
        assert_eq!(parse_time("soon", false, 1.0), None);
        assert_eq!(parse_time("2024-13-01 10:00:00", false, 1.0), None);
    }

    /// The tab-separated export of WitMotion's PC software (header as it writes it).
    const TAB: &str = "Time\tDevice name\tChip Time()\tAcceleration X(g)\tAcceleration Y(g)\tAcceleration Z(g)\tAngular velocity X(°/s)\tAngular velocity Y(°/s)\tAngular velocity Z(°/s)\tAngle X(°)\tAngle Y(°)\tAngle Z(°)\n\
 16:44:16.689\tWT901BLE67(d0:1c:1b:3a:ee:9d)\t2024-3-19 16:44:16:689\t0.0010\t-0.0044\t1.0034\t0.000\t0.000\t0.000\t-0.252\t0.066\t-105.397\n\
 16:44:16.689\tWT901BLE67(d0:1c:1b:3a:ee:9d)\t2024-3-19 16:44:16:694\t0.0020\t-0.0049\t1.0029\t0.000\t0.000\t0.000\t-0.252\t0.066\t-105.397\n\
 16:44:16.699\tWT901BLE67(d0:1c:1b:3a:ee:9d)\t2024-3-19 16:44:16:699\t16.0000\t-0.0049\t-16.0000\t0.000\t0.000\t0.000\t-0.252\t0.066\t-105.397\n";

    #[test]
    fn reads_the_tab_export() {
        let cap = read(TAB).unwrap();
        assert_eq!(cap.format, Format::WitmotionCsv);
        assert_eq!(cap.record.len(), 3);
        assert_eq!(cap.units_read, 3);
        assert!((cap.record.acc_g[0][2] - 1.0034).abs() < 1e-12);
        assert_eq!(cap.record.clipped[0], [false; 3]);
        assert_eq!(cap.record.clipped[2], [true, false, true]);
        // The first two rows share a PC time: one arrival of two samples.
        assert_eq!(cap.record.arrivals.len(), 2);
        assert_eq!(cap.record.arrivals[0].samples, 2);
        assert_eq!(cap.record.arrivals[0].t_host_s, 0.0);
        assert!((cap.record.arrivals[1].t_host_s - 0.010).abs() < 1e-9);
        assert!(cap.warnings.is_empty(), "{:?}", cap.warnings);
    }

    #[test]
    fn semicolon_decimal_comma_ms2_and_preamble() {
        let text = "StartTime: 2024-03-19 16:44:16\n\
                    time(s);AccX(m/s²);AccY(m/s²);AccZ(m/s²)\n\
                    0,000;0,01;0,02;9,80665\n\
                    0,005;0,01;0,02;156,9064\n";
        let cap = read(text).unwrap();
        assert_eq!(cap.record.len(), 2);
        assert!((cap.record.acc_g[0][2] - 1.0).abs() < 1e-9);
        assert!(cap.record.clipped[1][2]);
        assert!((cap.record.arrivals[1].t_host_s - 0.005).abs() < 1e-12);
    }

    #[test]
    fn comma_space_style_with_decimal_commas() {
        let text = "Time,Chip Time(),ax(g),ay(g),az(g)\n\
                    16:44:16.689,2024-3-19 16:44:16.689, 0,0010, -0,0044, 1,0034\n\
                    16:44:16.699,2024-3-19 16:44:16.699, 0,0020, -0,0049, 1,0029\n";
        let cap = read(text).unwrap();
        assert_eq!(cap.record.len(), 2);
        assert!((cap.record.acc_g[1][1] + 0.0049).abs() < 1e-12);
        assert!((cap.record.arrivals[1].t_host_s - 0.010).abs() < 1e-9);
    }

    #[test]
    fn unitless_columns_guess_from_gravity() {
        let text = "t,ax,ay,az\n0,0.1,0.2,9.81\n0.01,0.1,0.2,9.79\n";
        let cap = read(text).unwrap();
        assert!((cap.record.acc_g[0][2] - 9.81 / STANDARD_GRAVITY_MS2).abs() < 1e-12);
        assert_eq!(cap.warnings.len(), 1);
        let text = "t,ax,ay,az\n0,0.01,0.02,1.0\n0.01,0.01,0.02,0.99\n";
        let cap = read(text).unwrap();
        assert_eq!(cap.record.acc_g[0][2], 1.0);
        assert!(cap.warnings.is_empty());
    }

    #[test]
    fn midnight_and_second_device() {
        let text = "Time\tDevice name\tax(g)\tay(g)\taz(g)\n\
                    23:59:59.990\tA\t0\t0\t1\n\
                    23:59:59.995\tB\t0\t0\t1\n\
                    00:00:00.000\tA\t0\t0\t1\n";
        let cap = read(text).unwrap();
        assert_eq!(cap.record.len(), 2);
        assert!((cap.record.arrivals[1].t_host_s - 0.010).abs() < 1e-9);
        assert_eq!(cap.warnings.len(), 1);
        assert!(cap.warnings[0].message.contains("1 rows of other devices"));
    }

    #[test]
    fn no_time_column_needs_rate() {
        let text = "ax(g),ay(g),az(g)\n0,0,1\n0,0,1\n";
        let e = err(text);
        assert!(e.contains("--rate") && e.starts_with("w.csv:"), "{e}");
        let opts = ReadOptions {
            format: None,
            rate_hz: Some(200.0),
        };
        let cap = read_capture_bytes("w.csv", text.as_bytes(), &opts).unwrap();
        assert_eq!(cap.record.len(), 2);
        assert!(cap.record.arrivals.is_empty());
        assert_eq!(cap.record.nominal_rate_hz, Some(200.0));
    }

    #[test]
    fn bad_csv_inputs() {
        let e = err("Time,Angle X(°),Angle Y(°)\n1,2,3\n");
        assert!(e.starts_with("w.csv:1: no acceleration columns"), "{e}");
        let e = err("Time,ax(g),ay(g)\n1,2,3\n");
        assert!(
            e.starts_with("w.csv:1: header has acceleration") && e.contains("z"),
            "{e}"
        );
        let e = err("Time,ax(ft/s²),ay(g),az(g)\n1,2,3,4\n");
        assert!(e.starts_with("w.csv:1:2: column"), "{e}");
        let e = err("t,ax(g),ay(g),az(g)\n0,0,0,1\n0.01,0,abc,1\n0.02,0,0,1\n");
        assert_eq!(e, "w.csv:3:3: field 3 (\"ay(g)\"): \"abc\" is not a number");
        let e = err("t,ax(g),ay(g),az(g)\n0,0,0,1\n0.01,0,,1\n");
        assert!(
            e.starts_with("w.csv:3:3: field 3 (\"ay(g)\") is empty"),
            "{e}"
        );
        let e = err("t,ax(g),ay(g),az(g)\n0,0,0,1\n0.01,0,NaN,1\n");
        assert!(e.starts_with("w.csv:3:3:"), "{e}");
        let e = err("t,ax(g),ay(g),az(g)\n0,0,0,1\n0.01,0\n0.02,0,0,1\n");
        assert!(e.starts_with("w.csv:3: row has 2 fields"), "{e}");
        let e = err("Time,ax(g),ay(g),az(g)\n10:00:00.000,0,0,1\nlater,0,0,1\n");
        assert!(
            e.starts_with("w.csv:3:1:") && e.contains("not a time"),
            "{e}"
        );
        let e = err("t,ax(g),ay(g),az(g)\n\n");
        assert!(e.contains("no data rows"), "{e}");
    }

    #[test]
    fn cut_last_row_is_a_warning() {
        let cap = read("t,ax(g),ay(g),az(g)\n0,0,0,1\n0.01,0,0,1\n0.02,0,0").unwrap();
        assert_eq!(cap.record.len(), 2);
        assert_eq!(cap.warnings.len(), 1);
        assert!(cap.warnings[0]
            .to_string()
            .starts_with("w.csv:4: last row is cut short"));
    }

    #[test]
    fn utf16_and_bom() {
        let text = "\u{feff}t;ax(g);ay(g);az(g)\n0;0;0;1\n0,01;0;0;1\n";
        let mut bytes = vec![0xFF, 0xFE];
        for u in text.trim_start_matches('\u{feff}').encode_utf16() {
            bytes.extend_from_slice(&u.to_le_bytes());
        }
        let cap = read_capture_bytes("w.csv", &bytes, &ReadOptions::default()).unwrap();
        assert_eq!(cap.record.len(), 2);
        let cap = read(text).unwrap();
        assert_eq!(cap.record.len(), 2);
    }

    #[test]
    fn gbk_degree_signs_do_not_matter() {
        let mut bytes =
            b"Time\tAcceleration X(g)\tAcceleration Y(g)\tAcceleration Z(g)\tAngle X(".to_vec();
        bytes.extend_from_slice(&[0xA1, 0xE3]);
        bytes.extend_from_slice(b")\n 10:00:00.000\t0\t0\t1\t5\n");
        let cap = read_capture_bytes("w.txt", &bytes, &ReadOptions::default()).unwrap();
        assert_eq!(cap.format, Format::WitmotionCsv);
        assert_eq!(cap.record.len(), 1);
    }
}
