//! The text exports of WitMotion's software (PC software in its English and Chinese editions,
//! the phone app, the legacy MiniIMU record) and look-alikes, read liberally.
//!
//! What is accepted:
//! - Separators: tab, semicolon or comma, taken from the header line (tab wins, then `;`, then
//!   `,`), else runs of spaces (a date and a time in two tokens are joined again). Cells may be
//!   quoted and have spaces around them (the Chinese edition writes a space before every
//!   value). Decimal commas are accepted where the separator is not a comma, and in the `a, b`
//!   style some locales export (comma-space between fields, comma in numbers). A separator after
//!   the last value (one more, empty, field per row than the header names) is fine.
//! - Encoding: UTF-8 (with or without BOM), UTF-16 with BOM, or anything else read lossily (the
//!   Chinese-locale exports write `°` in GBK; only ASCII matters there). Line ends LF or CRLF.
//! - Lines before the header (e.g. `StartTime:` or `#`/`%` comments) are skipped and counted:
//!   the header is the first line, among the first 64, that names three acceleration axes.
//! - Column names (`columns`): acceleration `Acceleration X(g)`, `Acc X(g)`, `AccX(g)`, `ax(g)`,
//!   `加速度X(g)`, `accel_x [m/s²]`, `acc_x_g`… in `g`, `mg` or `m/s²` (no unit: g, unless the
//!   mean looks like 9.8 m/s², with a warning); angular rate `Angular velocity X`, `AsX`, `wx`,
//!   `角速度X`; host time `Time`, `time`, `时间`, `Time(s)`, `timestamp`, `t`; the sensor's own
//!   clock `Chip Time()`, `ChipTime`, `片上时间()`; the device `Device name`, `DeviceName`,
//!   `设备名称`, `address`. `null` is an empty cell; columns empty in every row are ignored and
//!   listed.
//! - Times (`times`): times of day (`16:44:16.689`, `16:44:16:689` with milliseconds after a
//!   colon), dates with times (`2024-3-19 16:44:16.689`, ISO `T`), or seconds (a unit `(ms)` in
//!   the header means milliseconds); a time of day that drops by over 12 h has passed midnight.
//!   Milliseconds written without zero padding (the phone app's `21:59:0.50` for 21:59:00.050)
//!   are recognised: a column whose fractions differ in length is read as milliseconds when that
//!   makes it run forwards.
//! - Clocks: the host time gives arrival times (rows with the same time form one arrival); the
//!   chip time is the sensor's own sample clock ([`AccelRecord::sensor_time_s`]), used for
//!   differences only (a clock never set, reading 2000 or years off, is noted and serves).
//! - A device column with several devices: the first device's rows are read, the others skipped
//!   (warning).
//! - Rows faster than samples: a row that repeats the reading before it (every acceleration and
//!   angular-rate value unchanged, and the same chip time if there is one) is software writing
//!   rows at its own pace; it is collapsed into the reading, whose arrival is its first row's
//!   time, and a warning says how many rows carried how many readings. Without a chip time this
//!   needs repeats in at least 10 % of the rows and more than one distinct reading.
//! - Clipping: a value within 0.125 % of ±16 g (|a| ≥ 15.98 g, allowing for rounded printing and
//!   exports that convert with g = 9.8 m/s²) is flagged as clipped.
//!
//! Unreadable rows (too few fields, an empty or non-numeric acceleration cell, an unreadable
//! time) are skipped and listed when they are at most 1 % of the rows; more, and the first is an
//! error naming the line and the field (1-based, as `path:line:field`). A last row cut short (no
//! final newline) is dropped with a warning.

use super::describe::{ColumnInfo, Layout, Skipped, TextLayout, UNREADABLE_SHOWN};
use super::{Capture, CaptureError, CaptureWarning, Format, Location};
use columns::{role_of, split_name, unit_to_g, ColumnName, Role};
use firmware_protocol::witmotion::{ACC_FULL_SCALE_G, STANDARD_GRAVITY_MS2};
use rig_analysis::accel::AccelRecord;
use times::{backward_steps, is_blank, parse_number, parse_time_cell, Interpretation, TimeCell};

pub(crate) mod columns;
pub(crate) mod times;

/// |a| at or above this (in g) counts as clipped.
pub const CLIP_THRESHOLD_G: f64 = ACC_FULL_SCALE_G * (1.0 - 0.00125);

/// Lines searched for the header.
const HEADER_SEARCH_LINES: usize = 64;

/// Unreadable rows tolerated, per row: more and the first one is an error.
const UNREADABLE_SHARE: f64 = 0.01;

/// Share of steps of a chip-time column that may fail to advance for it to be a sample clock.
const STALLED_CLOCK_SHARE: f64 = 0.1;

/// Share of rows repeating the reading before them (without a chip time to tell) from which
/// they are taken for software writing rows faster than the sensor samples. A noisy sensor
/// printed to 0.1–1 mg repeats itself far more rarely.
const REPEATS_SHARE: f64 = 0.1;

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

/// Bytes to text: UTF-8 (BOM stripped), UTF-16 by BOM, else lossy UTF-8; and the encoding in
/// words.
fn decode_text(bytes: &[u8]) -> (String, &'static str) {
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
        return (utf16(false), "UTF-16 LE");
    }
    if bytes.starts_with(&[0xFE, 0xFF]) {
        return (utf16(true), "UTF-16 BE");
    }
    let body = super::strip_utf8_bom(bytes);
    let encoding = match (body.len() < bytes.len(), std::str::from_utf8(body).is_ok()) {
        (true, true) => "UTF-8 with BOM",
        (false, true) => "UTF-8",
        (_, false) => "not UTF-8 (read lossily)",
    };
    (String::from_utf8_lossy(body).into_owned(), encoding)
}

/// The field separator.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Sep {
    Tab,
    Semicolon,
    Comma,
    /// Runs of spaces.
    Spaces,
}

impl Sep {
    fn of(line: &str) -> Self {
        if line.contains('\t') {
            Sep::Tab
        } else if line.contains(';') {
            Sep::Semicolon
        } else if line.contains(',') {
            Sep::Comma
        } else {
            Sep::Spaces
        }
    }

    fn words(self) -> &'static str {
        match self {
            Sep::Tab => "tab",
            Sep::Semicolon => "semicolon",
            Sep::Comma => "comma",
            Sep::Spaces => "space",
        }
    }
}

fn split_fields(line: &str, sep: Sep) -> Vec<String> {
    let clean = |f: &str| f.trim().trim_matches('"').trim().to_owned();
    match sep {
        Sep::Tab => line.split('\t').map(clean).collect(),
        Sep::Semicolon => line.split(';').map(clean).collect(),
        Sep::Comma => line.split(',').map(clean).collect(),
        Sep::Spaces => {
            // A date and a time of day are one cell written in two tokens.
            let tokens: Vec<&str> = line.split_whitespace().collect();
            let mut out: Vec<String> = Vec::with_capacity(tokens.len());
            let mut i = 0;
            while i < tokens.len() {
                let joined = tokens
                    .get(i + 1)
                    .filter(|next| times::parse_date(tokens[i]).is_some() && next.contains(':'))
                    .map(|next| format!("{} {next}", tokens[i]));
                match joined {
                    Some(j) => {
                        out.push(j);
                        i += 2;
                    }
                    None => {
                        out.push(clean(tokens[i]));
                        i += 1;
                    }
                }
            }
            out
        }
    }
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

/// Split a data row. A last empty field beyond the header's is a separator after the last value
/// and is dropped. With a comma separator and still more fields than the header, try the `a, b`
/// style: fields split at comma-space, numbers keep their decimal comma.
fn split_row(line: &str, sep: Sep, header_fields: usize) -> (Vec<String>, bool) {
    let mut fields = split_fields(line, sep);
    if fields.len() == header_fields + 1 && fields.last().is_some_and(String::is_empty) {
        fields.pop();
    }
    if sep != Sep::Comma || fields.len() <= header_fields || !line.contains(", ") {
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

/// The header line and what its columns are.
struct Header {
    line_no: usize,
    fields: Vec<String>,
    names: Vec<ColumnName>,
    roles: Vec<Role>,
    sep: Sep,
    acc: [usize; 3],
    /// Factor to g per axis; `None`: no unit given.
    acc_scale: [Option<f64>; 3],
    gyro: Option<[usize; 3]>,
    /// Host time candidates, best first: (column, scale to s).
    host: Vec<(usize, f64)>,
    /// The chip-time column and its scale to s.
    chip: Option<(usize, f64)>,
    device: Option<usize>,
}

fn time_scale(name: &ColumnName) -> f64 {
    match name.unit.as_deref().map(str::to_lowercase).as_deref() {
        Some("ms") => 1e-3,
        Some("us") | Some("µs") => 1e-6,
        _ => 1.0,
    }
}

fn find_header(label: &str, lines: &[&str]) -> Result<Header, CaptureError> {
    let mut first_nonblank = None;
    for (i, line) in lines.iter().enumerate().take(HEADER_SEARCH_LINES) {
        if line.trim().is_empty() {
            continue;
        }
        first_nonblank.get_or_insert(i);
        let sep = Sep::of(line);
        let mut fields = split_fields(line, sep);
        if fields.len() > 1 && fields.last().is_some_and(String::is_empty) {
            fields.pop();
        }
        let names: Vec<ColumnName> = fields.iter().map(|f| split_name(f)).collect();
        let roles: Vec<Role> = names.iter().map(role_of).collect();
        let mut acc = [None; 3];
        let mut gyro = [None; 3];
        for (k, r) in roles.iter().enumerate() {
            match *r {
                Role::Acc(axis) => {
                    acc[axis].get_or_insert(k);
                }
                Role::Gyro(axis) => {
                    gyro[axis].get_or_insert(k);
                }
                _ => {}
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
        let mut host: Vec<(u8, usize, f64)> = roles
            .iter()
            .enumerate()
            .filter_map(|(k, r)| match r {
                Role::HostTime(rank) => Some((*rank, k, time_scale(&names[k]))),
                _ => None,
            })
            .collect();
        host.sort_by_key(|t| t.0);
        let chip = roles
            .iter()
            .position(|r| *r == Role::ChipTime)
            .map(|k| (k, time_scale(&names[k])));
        let device = roles.iter().position(|r| *r == Role::Device);
        let gyro = match gyro {
            [Some(a), Some(b), Some(c)] => Some([a, b, c]),
            _ => None,
        };
        return Ok(Header {
            line_no: i + 1,
            fields,
            names,
            roles,
            sep,
            acc,
            acc_scale,
            gyro,
            host: host.into_iter().map(|(_, k, s)| (k, s)).collect(),
            chip,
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

/// Which tool wrote the file, from its header (and preamble).
fn layout_of(header: &Header, lines: &[&str]) -> Layout {
    let has = |name: &str| header.fields.iter().any(|f| f == name);
    let preamble = &lines[..header.line_no - 1];
    if header.fields.iter().any(|f| f.contains("加速度")) {
        Layout::PcCsvChinese
    } else if has("address") && header.chip.is_some()
        || preamble
            .iter()
            .any(|l| l.trim_start().starts_with("StartTime"))
            && header.names.iter().any(|n| n.compact == "ax")
    {
        Layout::MiniImu
    } else if has("DeviceName") {
        Layout::AppTxt
    } else if has("Device name") || has("Chip Time()") {
        Layout::PcCsv
    } else {
        Layout::OtherText
    }
}

/// The text layout of a file whose header can be found (for `--describe` of a file that fails
/// later): its columns, which of them are empty in every row, and how it is written.
pub(crate) fn inspect(bytes: &[u8]) -> Option<TextLayout> {
    let (text, encoding) = decode_text(bytes);
    let lines: Vec<&str> = text.lines().collect();
    let header = find_header("", &lines).ok()?;
    let mut filled = vec![false; header.fields.len()];
    let mut trailing = false;
    for line in lines.iter().skip(header.line_no) {
        if line.trim().is_empty() {
            continue;
        }
        let raw = split_fields(line, header.sep);
        trailing |=
            raw.len() == header.fields.len() + 1 && raw.last().is_some_and(String::is_empty);
        let (fields, _) = split_row(line, header.sep, header.fields.len());
        for (k, f) in fields.iter().enumerate().take(filled.len()) {
            filled[k] |= !is_blank(f);
        }
    }
    Some(text_layout(
        &header, &text, encoding, &filled, trailing, None,
    ))
}

fn text_layout(
    header: &Header,
    text: &str,
    encoding: &str,
    filled: &[bool],
    trailing_separator: bool,
    time_note: Option<String>,
) -> TextLayout {
    TextLayout {
        encoding: encoding.to_owned(),
        line_ends: if text.contains("\r\n") { "CRLF" } else { "LF" },
        separator: header.sep.words(),
        header_line: header.line_no,
        trailing_separator,
        columns: header
            .fields
            .iter()
            .enumerate()
            .map(|(k, name)| ColumnInfo {
                name: name.clone(),
                meaning: header.roles[k].meaning(header.names[k].unit.as_deref()),
                empty: !filled.get(k).copied().unwrap_or(false),
            })
            .collect(),
        time_note,
    }
}

/// One data row as read.
struct Row {
    line_no: usize,
    acc: [f64; 3],
    gyro: Option<[f64; 3]>,
    host: Option<TimeCell>,
    chip: Option<TimeCell>,
}

/// A time column's cells relative to its first one, s, with the midnight rule for undated
/// times; also how many times it steps backwards and the line of the first.
fn relative_times(
    rows: &[Row],
    cell: impl Fn(&Row) -> Option<TimeCell>,
    how: Interpretation,
) -> (Vec<Option<f64>>, usize, usize) {
    let mut out = Vec::with_capacity(rows.len());
    let mut t0 = None;
    let mut day_offset = 0.0;
    let mut prev: Option<f64> = None;
    let (mut backwards, mut first_backwards) = (0usize, 0usize);
    for r in rows {
        let Some(c) = cell(r) else {
            out.push(None);
            continue;
        };
        let t = c.seconds(how);
        let t0 = *t0.get_or_insert(t);
        let mut rel = t - t0 + day_offset;
        if let Some(p) = prev {
            if !c.dated && rel < p - 43_200.0 {
                day_offset += 86_400.0;
                rel += 86_400.0;
            }
            if rel < p {
                if backwards == 0 {
                    first_backwards = r.line_no;
                }
                backwards += 1;
            }
        }
        prev = Some(rel);
        out.push(Some(rel));
    }
    (out, backwards, first_backwards)
}

/// A date as `YYYY-MM-DD`.
fn date_words(day: i64) -> String {
    jiff::civil::date(1970, 1, 1)
        .checked_add(jiff::Span::new().days(day))
        .map(|d| d.to_string())
        .unwrap_or_else(|_| format!("day {day}"))
}

/// Read a WitMotion text export held in memory.
pub(crate) fn read(
    label: &str,
    bytes: &[u8],
    rate_hz: Option<f64>,
) -> Result<Capture, CaptureError> {
    let (text, encoding) = decode_text(bytes);
    let ends_with_newline = text.ends_with('\n');
    let lines: Vec<&str> = text.lines().collect();
    let header = find_header(label, &lines)?;
    let layout = layout_of(&header, &lines);
    let decimal_comma = header.sep != Sep::Comma;
    let needed = header
        .acc
        .iter()
        .chain(header.host.iter().map(|t| &t.0))
        .chain(header.chip.iter().map(|t| &t.0))
        .chain(header.device.iter())
        .copied()
        .max()
        .unwrap_or(0)
        + 1;
    let mut skipped = Skipped {
        preamble_lines: lines[..header.line_no - 1]
            .iter()
            .filter(|l| !l.trim().is_empty())
            .count(),
        ..Skipped::default()
    };

    let mut warnings = Vec::new();
    let mut rows: Vec<Row> = Vec::new();
    let mut unreadable: Vec<CaptureError> = Vec::new();
    let mut data_rows = 0usize;
    let mut host_col: Option<(usize, f64)> = None;
    let mut filled = vec![false; header.fields.len()];
    let mut trailing = false;
    let mut first_device: Option<String> = None;
    let last_index = lines
        .iter()
        .rposition(|l| !l.trim().is_empty())
        .unwrap_or(0);
    for (i, line) in lines.iter().enumerate().skip(header.line_no) {
        if line.trim().is_empty() {
            continue;
        }
        data_rows += 1;
        let line_no = i + 1;
        let cut_last = i == last_index && !ends_with_newline;
        let raw_len = split_fields(line, header.sep).len();
        let (fields, comma_style) = split_row(line, header.sep, header.fields.len());
        trailing |= raw_len == header.fields.len() + 1 && fields.len() == header.fields.len();
        for (k, f) in fields.iter().enumerate().take(filled.len()) {
            filled[k] |= !is_blank(f);
        }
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
                        skipped.other_device_rows += 1;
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
                        if is_blank(cell) {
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
            let gyro = header.gyro.and_then(|g| {
                let v = g.map(|k| {
                    fields
                        .get(k)
                        .and_then(|c| parse_number(c, row_decimal_comma))
                });
                match v {
                    [Some(a), Some(b), Some(c)] => Some([a, b, c]),
                    _ => None,
                }
            });
            let time_at = |k: usize, scale: f64| -> Result<Option<TimeCell>, CaptureError> {
                let cell = &fields[k];
                if is_blank(cell) {
                    return Ok(None);
                }
                parse_time_cell(cell, row_decimal_comma, scale)
                    .map(Some)
                    .ok_or_else(|| {
                        CaptureError::malformed(
                            Location::at(label, line_no, k + 1),
                            format!(
                                "field {} (\"{}\"): \"{cell}\" is not a time",
                                k + 1,
                                header.fields[k]
                            ),
                        )
                    })
            };
            if host_col.is_none() {
                host_col = header.host.iter().copied().find(|&(k, scale)| {
                    parse_time_cell(&fields[k], row_decimal_comma, scale).is_some()
                });
            }
            let host = match host_col {
                Some((k, scale)) => time_at(k, scale)?,
                None => None,
            };
            let chip = match header.chip {
                Some((k, scale)) => time_at(k, scale)?,
                None => None,
            };
            Ok(Some(Row {
                line_no,
                acc,
                gyro,
                host,
                chip,
            }))
        })();
        match result {
            Ok(Some(row)) => rows.push(row),
            Ok(None) => {}
            Err(_) if cut_last => {
                warnings.push(CaptureWarning {
                    at: Location::line(label, line_no),
                    message: "last row is cut short (export interrupted?); it was dropped and \
                              the rest analysed"
                        .into(),
                });
            }
            Err(e) => {
                skipped.unreadable_rows += 1;
                if skipped.unreadable_lines.len() < UNREADABLE_SHOWN {
                    skipped.unreadable_lines.push(line_no);
                }
                unreadable.push(e);
            }
        }
    }
    if !unreadable.is_empty() {
        let allowed = (UNREADABLE_SHARE * data_rows as f64).floor() as usize;
        if unreadable.len() > allowed {
            return Err(unreadable.swap_remove(0));
        }
        warnings.push(CaptureWarning {
            at: Location::file(label),
            message: format!(
                "{} unreadable row(s) skipped ({}); the first: {}",
                unreadable.len(),
                Skipped {
                    unreadable_rows: skipped.unreadable_rows,
                    unreadable_lines: skipped.unreadable_lines.clone(),
                    ..Skipped::default()
                }
                .summary(),
                unreadable[0]
            ),
        });
    }
    skipped.empty_columns = header
        .fields
        .iter()
        .zip(&filled)
        .filter(|(name, f)| !**f && !name.is_empty())
        .map(|(name, _)| name.clone())
        .collect();
    if skipped.other_device_rows > 0 {
        warnings.push(CaptureWarning {
            at: Location::file(label),
            message: format!(
                "{} rows of other devices skipped; read only \"{}\"",
                skipped.other_device_rows,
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
    let rows_read = rows.len();

    // Rows faster than samples: a row repeating the reading before it is no new sample. With
    // the same chip time that is certain; without a chip time only when repeats are common
    // (REPEATS_SHARE of the rows) and the readings are not all one value (a constant signal
    // cannot tell a repeat from a sample).
    let same = |p: &Row, r: &Row| p.acc == r.acc && p.gyro == r.gyro;
    let repeats: Vec<bool> = rows
        .iter()
        .enumerate()
        .map(|(i, r)| {
            i > 0
                && same(&rows[i - 1], r)
                && match (rows[i - 1].chip, r.chip) {
                    (Some(a), Some(b)) => a == b,
                    (None, None) => true,
                    _ => false,
                }
        })
        .collect();
    let unclocked = repeats
        .iter()
        .zip(&rows)
        .filter(|(&rep, r)| rep && r.chip.is_none())
        .count();
    let constant = rows.iter().all(|r| same(&rows[0], r));
    let collapse_unclocked = !constant && unclocked as f64 >= REPEATS_SHARE * rows_read as f64;
    let mut readings: Vec<Row> = Vec::with_capacity(rows.len());
    for (r, rep) in rows.into_iter().zip(repeats) {
        if rep && (r.chip.is_some() || collapse_unclocked) {
            skipped.repeated_rows += 1;
        } else {
            readings.push(r);
        }
    }

    let host_cells: Vec<TimeCell> = readings.iter().filter_map(|r| r.host).collect();
    let host_how = Interpretation::choose(&host_cells);
    let chip_cells: Vec<TimeCell> = readings.iter().filter_map(|r| r.chip).collect();
    let chip_how = Interpretation::choose(&chip_cells);
    let mut time_note = None;
    if host_how == Interpretation::UnpaddedMs {
        time_note = Some(format!(
            "the host times' milliseconds are written without zero padding (e.g. 21:59:0.50 \
             for 21:59:00.050): read as milliseconds ({} steps back as decimals, {} so)",
            backward_steps(&host_cells, Interpretation::Decimal),
            backward_steps(&host_cells, Interpretation::UnpaddedMs)
        ));
    }
    let (host_rel, backwards, first_backwards) = relative_times(&readings, |r| r.host, host_how);
    let (chip_rel, _, _) = relative_times(&readings, |r| r.chip, chip_how);
    // A sample clock advances with every sample: a chip-time column that repeats across
    // readings (a copy of the host's clock, stamped per chunk) is none.
    let timed: Vec<f64> = chip_rel.iter().flatten().copied().collect();
    let stalls = timed.windows(2).filter(|w| w[1] <= w[0]).count();
    let chip_is_clock =
        timed.len() >= 2 && (stalls as f64) <= STALLED_CLOCK_SHARE * timed.len() as f64;
    let has_chip = chip_is_clock;
    let has_host = host_rel.iter().any(Option::is_some);

    if !has_host && !has_chip && rate_hz.is_none() {
        return Err(CaptureError::NoTiming {
            path: label.to_owned(),
            what: if header.host.is_empty() && header.chip.is_none() {
                "a CSV without a time column".to_owned()
            } else {
                "a CSV whose time column cannot be read".to_owned()
            },
        });
    }

    // Units: as the header says, else guessed from gravity (the mean vector's length).
    let mut scale = header.acc_scale;
    if scale.iter().any(Option::is_none) {
        let n = readings.len() as f64;
        let mean = [0, 1, 2].map(|a| readings.iter().map(|r| r.acc[a]).sum::<f64>() / n);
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
    let mut pending_t: Option<f64> = None;
    for (r, t) in readings.iter().zip(&host_rel) {
        if let Some(t) = *t {
            if pending_t.is_some_and(|p| p != t) {
                record.mark_arrival(pending_t.unwrap_or(t));
            }
            pending_t = Some(t);
        }
        let g = [0, 1, 2].map(|a| r.acc[a] * scale[a]);
        record.push_g(g, g.map(|v| v.abs() >= CLIP_THRESHOLD_G));
    }
    if let Some(p) = pending_t {
        record.mark_arrival(p);
    }
    if has_chip {
        record.sensor_time_s = chip_rel.iter().map(|t| t.unwrap_or(f64::NAN)).collect();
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
    if skipped.repeated_rows > 0 {
        let span = host_rel.iter().flatten().copied().fold(0.0, f64::max);
        let pace = if span > 0.0 {
            format!(
                ": {:.0} rows/s carry {:.0} new readings/s",
                rows_read as f64 / span,
                readings.len() as f64 / span
            )
        } else {
            String::new()
        };
        warnings.push(CaptureWarning {
            at: Location::file(label),
            message: format!(
                "{} of {rows_read} rows repeat the reading before them (the software wrote rows \
                 faster than the sensor sampled{pace}); they were collapsed into {} readings and \
                 the rate comes from the new readings",
                skipped.repeated_rows,
                readings.len()
            ),
        });
    }

    let column = |k: usize| format!("column {} \"{}\"", k + 1, header.fields[k]);
    let mut notes = Vec::new();
    if timed.len() >= 2 && !chip_is_clock {
        if let Some((k, _)) = header.chip {
            notes.push(format!(
                "{} repeats across samples ({stalls} of {} steps do not advance): it is no \
                 per-sample clock and is not used",
                column(k),
                timed.len() - 1
            ));
        }
    }
    if has_chip {
        // A chip clock far from the host's date was never set: it still counts intervals.
        let chip_day = readings.iter().find_map(|r| r.chip.and_then(|c| c.day));
        let host_day = readings.iter().find_map(|r| r.host.and_then(|c| c.day));
        if let Some(cd) = chip_day {
            let off = host_day.map(|hd| (cd - hd).abs());
            if off.is_some_and(|d| d > 1) || (host_day.is_none() && cd < 10_957 + 3_653) {
                notes.push(format!(
                    "the sensor clock reads {}{}: it was never set, and is used for intervals \
                     only",
                    date_words(cd),
                    host_day
                        .map(|hd| format!(" while the host reads {}", date_words(hd)))
                        .unwrap_or_default()
                ));
            }
        }
    }
    if let Some((k, _)) = host_col.filter(|_| has_host) {
        let clock_times = host_cells.iter().any(|c| c.day.is_some() || !c.dated);
        if clock_times && header.names[k].unit.as_deref() == Some("s") {
            notes.push(format!(
                "{} holds clock times, not seconds: read as times of day",
                column(k)
            ));
        }
    }
    if let Some(n) = &time_note {
        notes.push(n.clone());
    }
    Ok(Capture {
        format: Format::WitmotionCsv,
        detected: true,
        layout,
        record,
        header: None,
        other_lines: Vec::new(),
        units_read: rows_read,
        skipped,
        sensor_clock: header.chip.filter(|_| has_chip).map(|(k, _)| column(k)),
        host_clock: host_col.filter(|_| has_host).map(|(k, _)| column(k)),
        text: Some(text_layout(
            &header, &text, encoding, &filled, trailing, time_note,
        )),
        notes,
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
