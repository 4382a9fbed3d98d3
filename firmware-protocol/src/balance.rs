//! Balance replies and commands: Mettler Toledo MT-SICS and A&D, over a CR/LF serial line.
//!
//! This module owns:
//! - [`LineSplitter`]: a streaming CR/LF line splitter with a fixed-capacity buffer (no
//!   allocation); lines longer than the buffer are discarded and counted.
//! - [`parse_mt_sics`], [`parse_and`] and [`parse_line`] (either dialect, detected): one reply
//!   line into a typed [`BalanceReply`]: a [`Weight`] (value, unit, stable or not) or a
//!   [`BalanceStatus`] (overload, underload, not executable, error kind).
//! - [`MtSicsCommand`] and [`AndCommand`]: the commands rigd sends, with their bytes, and parsers
//!   for emulators; [`write_mt_sics`] and [`write_and`] format replies the way the balances do.
//!
//! MT-SICS (Mettler Toledo Standard Interface Command Set): commands upper case, CR LF.
//! A weight reply is `S S     100.00 g`: command id, status (`S` stable, `D` dynamic), the value
//! right-aligned in 10 characters, the unit. `S I` means not executable (busy), `S +` overload,
//! `S -` underload; `ES`, `ET`, `EL` are syntax, transmission and logical errors. `Z A` confirms a
//! zero, `T S  <tare> g` a tare, `I4 A "<serial>"` answers the `@` reset.
//!
//! A&D: `ST,+00123.45  g`: a two-letter header (`ST` stable, `US` unstable, `OL` overload, `QT`
//! count), a comma, a signed 9-character value and a 3-character unit. Errors are `EC,Exx`; an
//! accepted command is acknowledged with a lone `ACK` (0x06). Spaces are accepted liberally.

use core::fmt::Write as _;

/// Carriage return.
pub const CR: u8 = b'\r';
/// Line feed.
pub const LF: u8 = b'\n';
/// A&D acknowledge byte (`<AK>`).
pub const ACK: u8 = 0x06;

/// Counters of a [`LineSplitter`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct LineStats {
    /// Bytes taken in.
    pub bytes_in: u64,
    /// Non-empty lines handed out.
    pub lines: u64,
    /// Lines longer than the buffer, thrown away.
    pub overlong_lines: u64,
    /// Bytes of those overlong lines.
    pub discarded_bytes: u64,
}

/// Streaming CR/LF line splitter with a fixed buffer of `N` bytes.
///
/// CR, LF and CR LF all end a line; empty lines are skipped, so CR LF split over two chunks does
/// not produce an extra line. A line longer than `N` bytes is dropped whole (up to its
/// terminator) and counted. Lines are handed out without their terminator. The result does not
/// depend on how the stream is split into chunks.
#[derive(Debug, Clone)]
pub struct LineSplitter<const N: usize> {
    buf: [u8; N],
    len: usize,
    discarding: bool,
    stats: LineStats,
}

impl<const N: usize> Default for LineSplitter<N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const N: usize> LineSplitter<N> {
    /// A splitter with nothing buffered.
    pub fn new() -> Self {
        Self {
            buf: [0; N],
            len: 0,
            discarding: false,
            stats: LineStats::default(),
        }
    }

    /// Counters so far.
    pub fn stats(&self) -> LineStats {
        self.stats
    }

    /// The start of a line still waiting for its terminator.
    pub fn pending(&self) -> &[u8] {
        &self.buf[..self.len]
    }

    /// Split `chunk`, calling `on_line` with each complete non-empty line in order.
    pub fn push(&mut self, chunk: &[u8], mut on_line: impl FnMut(&[u8])) {
        self.stats.bytes_in += chunk.len() as u64;
        let mut rest = chunk;
        while !rest.is_empty() {
            let end = rest.iter().position(|&b| b == CR || b == LF);
            let (body, terminated) = match end {
                Some(i) => (&rest[..i], true),
                None => (rest, false),
            };
            rest = match end {
                Some(i) => &rest[i + 1..],
                None => &[],
            };
            if self.discarding {
                self.stats.discarded_bytes += body.len() as u64;
            } else if self.len + body.len() > N {
                self.stats.discarded_bytes += (self.len + body.len()) as u64;
                self.stats.overlong_lines += 1;
                self.len = 0;
                self.discarding = true;
            } else if terminated && self.len == 0 {
                // Fast path: the whole line is in this chunk.
                if !body.is_empty() {
                    self.stats.lines += 1;
                    on_line(body);
                }
            } else {
                self.buf[self.len..self.len + body.len()].copy_from_slice(body);
                self.len += body.len();
                if terminated {
                    self.stats.lines += 1;
                    on_line(&self.buf[..self.len]);
                    self.len = 0;
                }
            }
            if terminated {
                self.discarding = false;
            }
        }
    }

    /// Drop a partial line (e.g. after the port was reopened), counting its bytes as discarded.
    pub fn reset(&mut self) {
        self.stats.discarded_bytes += self.len as u64;
        self.len = 0;
        self.discarding = false;
    }
}

/// Up to 24 ASCII bytes, held inline (units and serial numbers).
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct ShortText {
    bytes: [u8; ShortText::CAPACITY],
    len: u8,
}

impl ShortText {
    /// Most bytes a [`ShortText`] holds.
    pub const CAPACITY: usize = 24;

    /// The text, if it is printable ASCII and fits.
    pub fn new(text: &str) -> Option<Self> {
        let b = text.as_bytes();
        if b.len() > Self::CAPACITY || !b.iter().all(|c| (0x20..0x7F).contains(c)) {
            return None;
        }
        let mut bytes = [0u8; Self::CAPACITY];
        bytes[..b.len()].copy_from_slice(b);
        Some(Self {
            bytes,
            len: b.len() as u8,
        })
    }

    /// The text.
    pub fn as_str(&self) -> &str {
        // Only printable ASCII is ever stored, so this cannot fail; fall back to "" regardless.
        core::str::from_utf8(&self.bytes[..usize::from(self.len)]).unwrap_or("")
    }
}

impl core::fmt::Debug for ShortText {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        core::fmt::Debug::fmt(self.as_str(), f)
    }
}

impl core::fmt::Display for ShortText {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A weighing unit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Unit {
    /// `g`
    Gram,
    /// `mg`
    Milligram,
    /// `kg`
    Kilogram,
    /// `ct`: metric carat, 0.2 g.
    Carat,
    /// `lb`: avoirdupois pound.
    Pound,
    /// `oz`: avoirdupois ounce.
    Ounce,
    /// `ozt`: troy ounce.
    TroyOunce,
    /// `PC` / `PCS`: pieces (counting mode).
    Pieces,
    /// `%`: percent weighing.
    Percent,
    /// Any other unit text, as sent.
    Other(ShortText),
}

impl Unit {
    /// The unit for its symbol (case-sensitive for SI prefixes, as balances send them).
    ///
    /// Any other printable symbol of up to 24 bytes is kept as [`Unit::Other`], except one that
    /// starts like a number (digit, sign, point) or holds a space or comma: those would not
    /// read back as a unit.
    pub fn parse(symbol: &str) -> Option<Self> {
        let first = symbol.bytes().next()?;
        if first.is_ascii_digit()
            || matches!(first, b'+' | b'-' | b'.')
            || symbol.bytes().any(|b| b == b' ' || b == b',')
        {
            return None;
        }
        Some(match symbol {
            "g" => Unit::Gram,
            "mg" => Unit::Milligram,
            "kg" => Unit::Kilogram,
            "ct" => Unit::Carat,
            "lb" => Unit::Pound,
            "oz" => Unit::Ounce,
            "ozt" => Unit::TroyOunce,
            "PC" | "PCS" | "pcs" => Unit::Pieces,
            "%" => Unit::Percent,
            "" => return None,
            other => Unit::Other(ShortText::new(other)?),
        })
    }

    /// The symbol as written on the wire.
    pub fn symbol(&self) -> &str {
        match self {
            Unit::Gram => "g",
            Unit::Milligram => "mg",
            Unit::Kilogram => "kg",
            Unit::Carat => "ct",
            Unit::Pound => "lb",
            Unit::Ounce => "oz",
            Unit::TroyOunce => "ozt",
            Unit::Pieces => "PC",
            Unit::Percent => "%",
            Unit::Other(t) => t.as_str(),
        }
    }

    /// Grams per unit, for mass units.
    pub fn grams_per_unit(&self) -> Option<f64> {
        Some(match self {
            Unit::Gram => 1.0,
            Unit::Milligram => 1e-3,
            Unit::Kilogram => 1e3,
            Unit::Carat => 0.2,
            Unit::Pound => 453.592_37,
            Unit::Ounce => 28.349_523_125,
            Unit::TroyOunce => 31.103_476_8,
            Unit::Pieces | Unit::Percent | Unit::Other(_) => return None,
        })
    }
}

/// A weight (or count) the balance reported.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Weight {
    /// The value as sent, in `unit` (always finite).
    pub value: f64,
    /// The unit.
    pub unit: Unit,
    /// `true` when the balance flagged the value stable (MT-SICS `S`, A&D `ST`/`QT`).
    pub stable: bool,
    /// Digits after the decimal point, as sent (to format the value back the same way).
    pub decimals: u8,
}

impl Weight {
    /// The value in grams, for mass units.
    pub fn grams(&self) -> Option<f64> {
        self.unit.grams_per_unit().map(|k| self.value * k)
    }
}

/// Which command a status reply answers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Answers {
    /// A weight request (MT-SICS `S`, `SI`, `SIR`; A&D data lines).
    Weight,
    /// A zero (MT-SICS `Z`, `ZI`).
    Zero,
    /// A tare (MT-SICS `T`, `TI`).
    Tare,
    /// Something else, or unknown (plain `ES`/`ET`/`EL`, A&D `EC` errors).
    Other,
}

/// Why a balance could not give a value.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum BalanceErrorKind {
    /// The command was not understood (MT-SICS `ES`, A&D `E01` undefined command).
    Syntax,
    /// A transmission error: parity, framing (MT-SICS `ET`, A&D `E00`).
    Transmission,
    /// A valid command that cannot be carried out, or a wrong parameter (MT-SICS `EL`, `x L`).
    Logical,
    /// A&D `E02`: the balance is not ready.
    NotReady,
    /// A&D `E03`: timeout.
    Timeout,
    /// A&D `E04`: too many characters.
    TooManyCharacters,
    /// A&D `E06`: format error.
    Format,
    /// A&D `E07`: parameter out of range.
    OutOfRange,
    /// A&D `E11`: the weight did not stabilise.
    Stability,
    /// Another A&D error code `Exx`.
    Other(u8),
}

impl BalanceErrorKind {
    /// The kind for an A&D `Exx` code.
    pub fn from_and_code(code: u8) -> Self {
        match code {
            0 => Self::Transmission,
            1 => Self::Syntax,
            2 => Self::NotReady,
            3 => Self::Timeout,
            4 => Self::TooManyCharacters,
            6 => Self::Format,
            7 => Self::OutOfRange,
            11 => Self::Stability,
            other => Self::Other(other),
        }
    }

    /// The A&D `Exx` code of this kind (the closest one for MT-SICS-only kinds).
    pub fn and_code(&self) -> u8 {
        match *self {
            Self::Transmission => 0,
            Self::Syntax => 1,
            Self::NotReady | Self::Logical => 2,
            Self::Timeout => 3,
            Self::TooManyCharacters => 4,
            Self::Format => 6,
            Self::OutOfRange => 7,
            Self::Stability => 11,
            Self::Other(c) => c,
        }
    }
}

/// A reply that carries no value.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum BalanceStatus {
    /// Above the weighing range (MT-SICS `+`, A&D `OL,+`).
    Overload,
    /// Below the weighing range (MT-SICS `-`, A&D `OL,-`).
    Underload,
    /// Busy or not possible now (MT-SICS `I`).
    NotExecutable,
    /// An error reply.
    Error(BalanceErrorKind),
}

/// One parsed reply line.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum BalanceReply {
    /// A weight or count (MT-SICS `S S`/`S D`, A&D `ST`/`US`/`QT`).
    Reading(Weight),
    /// MT-SICS `T S <value>`: tare done; the value is the tare weight now stored.
    Tared(Weight),
    /// MT-SICS `Z A`: zero done.
    Zeroed,
    /// MT-SICS `I4 A "<serial>"`: the answer to `@` (reset), with the serial number.
    ResetDone {
        /// The balance's serial number.
        serial: ShortText,
    },
    /// A&D `<AK>`: command accepted.
    Acknowledged,
    /// A reply without a value.
    Status {
        /// Which command it answers.
        answers: Answers,
        /// What happened.
        status: BalanceStatus,
    },
}

impl BalanceReply {
    /// The reading, if this reply carries a weight (not a tare).
    pub fn reading(&self) -> Option<&Weight> {
        match self {
            BalanceReply::Reading(r) => Some(r),
            _ => None,
        }
    }
}

/// Why a line is not a balance reply.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum BalanceParseError {
    /// Nothing but spaces.
    #[error("empty balance line")]
    Empty,
    /// A byte outside printable ASCII.
    #[error("balance line: byte 0x{byte:02X} at column {column} is not printable ASCII")]
    NotAscii {
        /// The byte.
        byte: u8,
        /// 1-based column.
        column: usize,
    },
    /// The reply header is not one this module knows.
    #[error("balance line: unknown reply at column {column}")]
    UnknownReply {
        /// 1-based column of the unknown field.
        column: usize,
    },
    /// A status letter that does not fit the command.
    #[error("balance line: unknown status at column {column}")]
    UnknownStatus {
        /// 1-based column.
        column: usize,
    },
    /// A value field that is not a decimal number.
    #[error("balance line: value at column {column} is not a decimal number")]
    BadValue {
        /// 1-based column.
        column: usize,
    },
    /// The value has no unit after it.
    #[error("balance line: missing unit after the value at column {column}")]
    MissingUnit {
        /// 1-based column where the unit was expected.
        column: usize,
    },
    /// A unit that is not a unit symbol (starts like a number, holds a comma).
    #[error("balance line: unit at column {column} is not a unit symbol")]
    BadUnit {
        /// 1-based column.
        column: usize,
    },
    /// A unit or serial number too long to hold.
    #[error("balance line: field at column {column} is too long")]
    FieldTooLong {
        /// 1-based column.
        column: usize,
    },
    /// Fields left over after a complete reply.
    #[error("balance line: unexpected text at column {column}")]
    TrailingText {
        /// 1-based column.
        column: usize,
    },
}

/// Fields of a line split on spaces, each with its 1-based column.
struct Fields<'a> {
    line: &'a str,
    at: usize,
}

impl<'a> Fields<'a> {
    fn new(line: &'a str) -> Self {
        Self { line, at: 0 }
    }
    /// Column (1-based) of the next field, or just past the end.
    fn column(&self) -> usize {
        let rest = &self.line[self.at..];
        self.at + (rest.len() - rest.trim_start_matches(' ').len()) + 1
    }
    /// Everything after the current position, trimmed.
    fn rest(&self) -> &'a str {
        self.line[self.at..].trim_matches(' ')
    }
}

impl<'a> Iterator for Fields<'a> {
    type Item = (usize, &'a str);
    fn next(&mut self) -> Option<(usize, &'a str)> {
        let rest = &self.line[self.at..];
        let skip = rest.len() - rest.trim_start_matches(' ').len();
        let start = self.at + skip;
        if start >= self.line.len() {
            self.at = self.line.len();
            return None;
        }
        let len = self.line[start..]
            .find(' ')
            .unwrap_or(self.line.len() - start);
        self.at = start + len;
        Some((start + 1, &self.line[start..start + len]))
    }
}

/// Check ASCII, strip the line terminator and surrounding spaces.
fn clean(line: &[u8]) -> Result<(&str, usize), BalanceParseError> {
    let mut end = line.len();
    while end > 0 && matches!(line[end - 1], CR | LF) {
        end -= 1;
    }
    let line = &line[..end];
    if let Some(pos) = line.iter().position(|&b| !(0x20..0x7F).contains(&b)) {
        return Err(BalanceParseError::NotAscii {
            byte: line[pos],
            column: pos + 1,
        });
    }
    let text = core::str::from_utf8(line)
        .map_err(|_| BalanceParseError::NotAscii { byte: 0, column: 1 })?;
    let lead = text.len() - text.trim_start_matches(' ').len();
    let text = text.trim_matches(' ');
    if text.is_empty() {
        return Err(BalanceParseError::Empty);
    }
    Ok((text, lead))
}

/// Parse a plain decimal (`-12.50`, `+00123.45`, `100`); returns the value and its decimals.
fn parse_decimal(text: &str, column: usize) -> Result<(f64, u8), BalanceParseError> {
    let bad = BalanceParseError::BadValue { column };
    let digits = text.strip_prefix(['+', '-']).unwrap_or(text);
    let mut dots = 0;
    let mut n_digits = 0;
    for c in digits.bytes() {
        match c {
            b'0'..=b'9' => n_digits += 1,
            b'.' => dots += 1,
            _ => return Err(bad),
        }
    }
    if n_digits == 0 || dots > 1 || n_digits > 30 {
        return Err(bad);
    }
    let decimals = digits.find('.').map_or(0, |p| digits.len() - p - 1) as u8;
    let value: f64 = text.parse().map_err(|_| bad)?;
    if !value.is_finite() {
        return Err(bad);
    }
    Ok((value, decimals))
}

fn unit_field(text: &str, column: usize) -> Result<Unit, BalanceParseError> {
    if text.is_empty() {
        return Err(BalanceParseError::MissingUnit { column });
    }
    if text.len() > ShortText::CAPACITY {
        return Err(BalanceParseError::FieldTooLong { column });
    }
    Unit::parse(text).ok_or(BalanceParseError::BadUnit { column })
}

/// Parse one MT-SICS reply line (terminator optional).
pub fn parse_mt_sics(line: &[u8]) -> Result<BalanceReply, BalanceParseError> {
    let (text, lead) = clean(line)?;
    let mut fields = Fields::new(text);
    let col = |c: usize| c + lead;
    let (c_id, id) = fields.next().ok_or(BalanceParseError::Empty)?;
    let answers = match id {
        "ES" | "ET" | "EL" => {
            if let Some((c, _)) = fields.next() {
                return Err(BalanceParseError::TrailingText { column: col(c) });
            }
            let kind = match id {
                "ES" => BalanceErrorKind::Syntax,
                "ET" => BalanceErrorKind::Transmission,
                _ => BalanceErrorKind::Logical,
            };
            return Ok(BalanceReply::Status {
                answers: Answers::Other,
                status: BalanceStatus::Error(kind),
            });
        }
        "S" | "SI" | "SIR" => Answers::Weight,
        "Z" | "ZI" => Answers::Zero,
        "T" | "TI" => Answers::Tare,
        "I4" => Answers::Other,
        _ => return Err(BalanceParseError::UnknownReply { column: col(c_id) }),
    };
    let column_after_id = col(fields.column());
    let (c_st, status) = fields.next().ok_or(BalanceParseError::UnknownStatus {
        column: column_after_id,
    })?;
    let simple = |status: BalanceStatus| BalanceReply::Status { answers, status };
    let reply = match (answers, status) {
        (_, "I") => simple(BalanceStatus::NotExecutable),
        (_, "L") => simple(BalanceStatus::Error(BalanceErrorKind::Logical)),
        (Answers::Weight | Answers::Zero | Answers::Tare, "+") => simple(BalanceStatus::Overload),
        (Answers::Weight | Answers::Zero | Answers::Tare, "-") => simple(BalanceStatus::Underload),
        (Answers::Zero, "A" | "D") => BalanceReply::Zeroed,
        (Answers::Weight | Answers::Tare, "S" | "D") => {
            let stable = status == "S";
            let value_col = col(fields.column());
            let (c_v, value_text) = fields
                .next()
                .ok_or(BalanceParseError::BadValue { column: value_col })?;
            let (value, decimals) = parse_decimal(value_text, col(c_v))?;
            let unit_col = col(fields.column());
            let unit_text = fields.next().map_or("", |(_, u)| u);
            let unit = unit_field(unit_text, unit_col)?;
            let reading = Weight {
                value,
                unit,
                stable,
                decimals,
            };
            if answers == Answers::Weight {
                BalanceReply::Reading(reading)
            } else {
                BalanceReply::Tared(reading)
            }
        }
        (Answers::Other, "A") => {
            // I4 A "serial"
            let serial_col = col(fields.column());
            let rest = fields.rest();
            let serial = rest
                .strip_prefix('"')
                .and_then(|r| r.strip_suffix('"'))
                .ok_or(BalanceParseError::UnknownReply { column: serial_col })?;
            let serial = ShortText::new(serial)
                .ok_or(BalanceParseError::FieldTooLong { column: serial_col })?;
            return Ok(BalanceReply::ResetDone { serial });
        }
        _ => return Err(BalanceParseError::UnknownStatus { column: col(c_st) }),
    };
    if let Some((c, _)) = fields.next() {
        return Err(BalanceParseError::TrailingText { column: col(c) });
    }
    Ok(reply)
}

/// Parse one A&D reply line (terminator optional). Spaces around fields are accepted.
pub fn parse_and(line: &[u8]) -> Result<BalanceReply, BalanceParseError> {
    let mut end = line.len();
    while end > 0 && matches!(line[end - 1], CR | LF) {
        end -= 1;
    }
    if line[..end] == [ACK] {
        return Ok(BalanceReply::Acknowledged);
    }
    let (text, lead) = clean(line)?;
    let Some(comma) = text.find(',') else {
        return Err(BalanceParseError::UnknownReply { column: lead + 1 });
    };
    let header = text[..comma].trim_end_matches(' ');
    let body_start = comma + 1;
    let body = &text[body_start..];
    let body_lead = body.len() - body.trim_start_matches(' ').len();
    let body = body.trim_matches(' ');
    let body_col = lead + body_start + body_lead + 1;
    let stable = match header {
        "ST" | "QT" => true,
        "US" => false,
        "OL" => {
            let status = if body.starts_with('-') {
                BalanceStatus::Underload
            } else {
                BalanceStatus::Overload
            };
            return Ok(BalanceReply::Status {
                answers: Answers::Weight,
                status,
            });
        }
        "EC" => {
            let code = body
                .strip_prefix('E')
                .filter(|d| !d.is_empty() && d.len() <= 3 && d.bytes().all(|b| b.is_ascii_digit()))
                .and_then(|d| d.parse::<u8>().ok())
                .ok_or(BalanceParseError::BadValue { column: body_col })?;
            return Ok(BalanceReply::Status {
                answers: Answers::Other,
                status: BalanceStatus::Error(BalanceErrorKind::from_and_code(code)),
            });
        }
        _ => return Err(BalanceParseError::UnknownReply { column: lead + 1 }),
    };
    // Value: optional sign (possibly followed by spaces), digits and a point; then the unit.
    let bytes = body.as_bytes();
    let mut i = 0;
    let mut sign_negative = false;
    if let Some(&s) = bytes.first() {
        if s == b'+' || s == b'-' {
            sign_negative = s == b'-';
            i = 1;
            while i < bytes.len() && bytes[i] == b' ' {
                i += 1;
            }
        }
    }
    let digits_start = i;
    while i < bytes.len() && (bytes[i].is_ascii_digit() || bytes[i] == b'.') {
        i += 1;
    }
    let (magnitude, decimals) = parse_decimal(&body[digits_start..i], body_col + digits_start)?;
    let value = if sign_negative { -magnitude } else { magnitude };
    let unit_text = body[i..].trim_matches(' ');
    let unit_col = body_col + i + (body[i..].len() - body[i..].trim_start_matches(' ').len());
    if unit_text.contains(' ') {
        return Err(BalanceParseError::TrailingText { column: unit_col });
    }
    let unit = unit_field(unit_text, unit_col)?;
    Ok(BalanceReply::Reading(Weight {
        value,
        unit,
        stable,
        decimals,
    }))
}

/// Which dialect a balance speaks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Dialect {
    /// Mettler Toledo MT-SICS.
    MtSics,
    /// A&D.
    And,
}

/// The dialect of a reply line: A&D when it is a lone ACK or has a two-letter header and a comma.
pub fn detect_dialect(line: &[u8]) -> Dialect {
    let trimmed: &[u8] = {
        let start = line.iter().position(|&b| b != b' ').unwrap_or(line.len());
        &line[start..]
    };
    if trimmed.first() == Some(&ACK) {
        return Dialect::And;
    }
    match trimmed.iter().position(|&b| b == b',') {
        Some(p)
            if p <= 3
                && trimmed[..p]
                    .iter()
                    .all(|b| b.is_ascii_uppercase() || *b == b' ') =>
        {
            Dialect::And
        }
        _ => Dialect::MtSics,
    }
}

/// Parse a reply of either dialect (see [`detect_dialect`]).
pub fn parse_line(line: &[u8]) -> Result<BalanceReply, BalanceParseError> {
    match detect_dialect(line) {
        Dialect::MtSics => parse_mt_sics(line),
        Dialect::And => parse_and(line),
    }
}

/// MT-SICS commands rigd sends.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum MtSicsCommand {
    /// `S`: send the next stable weight.
    WeighStable,
    /// `SI`: send the weight now, stable or not.
    WeighImmediately,
    /// `SIR`: send the weight now and repeatedly.
    WeighRepeat,
    /// `Z`: zero when stable.
    Zero,
    /// `ZI`: zero now.
    ZeroImmediately,
    /// `T`: tare when stable.
    Tare,
    /// `TI`: tare now.
    TareImmediately,
    /// `@`: reset (cancels `SIR`); answered with `I4 A "<serial>"`.
    Reset,
}

impl MtSicsCommand {
    /// Every command.
    pub const ALL: [MtSicsCommand; 8] = [
        Self::WeighStable,
        Self::WeighImmediately,
        Self::WeighRepeat,
        Self::Zero,
        Self::ZeroImmediately,
        Self::Tare,
        Self::TareImmediately,
        Self::Reset,
    ];

    /// The command word without terminator.
    pub fn word(&self) -> &'static str {
        match self {
            Self::WeighStable => "S",
            Self::WeighImmediately => "SI",
            Self::WeighRepeat => "SIR",
            Self::Zero => "Z",
            Self::ZeroImmediately => "ZI",
            Self::Tare => "T",
            Self::TareImmediately => "TI",
            Self::Reset => "@",
        }
    }

    /// The bytes to send, CR LF included.
    pub fn encode(&self) -> &'static [u8] {
        match self {
            Self::WeighStable => b"S\r\n",
            Self::WeighImmediately => b"SI\r\n",
            Self::WeighRepeat => b"SIR\r\n",
            Self::Zero => b"Z\r\n",
            Self::ZeroImmediately => b"ZI\r\n",
            Self::Tare => b"T\r\n",
            Self::TareImmediately => b"TI\r\n",
            Self::Reset => b"@\r\n",
        }
    }

    /// The command in a received line (for emulators); terminator and spaces optional.
    pub fn parse(line: &[u8]) -> Option<Self> {
        let (text, _) = clean(line).ok()?;
        Self::ALL.into_iter().find(|c| c.word() == text)
    }
}

/// A&D commands rigd sends.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum AndCommand {
    /// `Q`: send the weight now.
    WeighImmediately,
    /// `S`: send the weight when stable.
    WeighStable,
    /// `SI`: send the weight now (same as `Q`).
    WeighImmediatelySi,
    /// `SIR`: send the weight continuously.
    WeighContinuously,
    /// `C`: cancel `S` or `SIR`.
    Cancel,
    /// `Z`: re-zero (same as the RE-ZERO key; `R` is the same).
    ReZero,
    /// `T`: tare.
    Tare,
}

impl AndCommand {
    /// Every command.
    pub const ALL: [AndCommand; 7] = [
        Self::WeighImmediately,
        Self::WeighStable,
        Self::WeighImmediatelySi,
        Self::WeighContinuously,
        Self::Cancel,
        Self::ReZero,
        Self::Tare,
    ];

    /// The command word without terminator.
    pub fn word(&self) -> &'static str {
        match self {
            Self::WeighImmediately => "Q",
            Self::WeighStable => "S",
            Self::WeighImmediatelySi => "SI",
            Self::WeighContinuously => "SIR",
            Self::Cancel => "C",
            Self::ReZero => "Z",
            Self::Tare => "T",
        }
    }

    /// The bytes to send, CR LF included.
    pub fn encode(&self) -> &'static [u8] {
        match self {
            Self::WeighImmediately => b"Q\r\n",
            Self::WeighStable => b"S\r\n",
            Self::WeighImmediatelySi => b"SI\r\n",
            Self::WeighContinuously => b"SIR\r\n",
            Self::Cancel => b"C\r\n",
            Self::ReZero => b"Z\r\n",
            Self::Tare => b"T\r\n",
        }
    }

    /// The command in a received line (for emulators); `R` is read as [`AndCommand::ReZero`].
    pub fn parse(line: &[u8]) -> Option<Self> {
        let (text, _) = clean(line).ok()?;
        if text == "R" {
            return Some(Self::ReZero);
        }
        Self::ALL.into_iter().find(|c| c.word() == text)
    }
}

/// Why a reply could not be formatted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum BalanceEncodeError {
    /// The output buffer is too small.
    #[error("balance reply does not fit the {capacity}-byte buffer")]
    BufferTooSmall {
        /// Size of the buffer given.
        capacity: usize,
    },
    /// The dialect has no way to say this (e.g. `Zeroed` in A&D, a tare value in A&D).
    #[error("balance reply cannot be expressed in this dialect")]
    NotExpressible,
    /// The value is NaN or infinite.
    #[error("balance reading is not a finite number")]
    NotFinite,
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

fn write_with(
    out: &mut [u8],
    f: impl FnOnce(&mut SliceWriter<'_>) -> core::fmt::Result,
) -> Result<usize, BalanceEncodeError> {
    let capacity = out.len();
    let mut w = SliceWriter { buf: out, len: 0 };
    f(&mut w).map_err(|_| BalanceEncodeError::BufferTooSmall { capacity })?;
    Ok(w.len)
}

fn check_finite(r: &Weight) -> Result<(), BalanceEncodeError> {
    if r.value.is_finite() {
        Ok(())
    } else {
        Err(BalanceEncodeError::NotFinite)
    }
}

/// Format `reply` as an MT-SICS line (CR LF included) into `out`; returns the length.
///
/// Readings use the `SI`/`S` form, e.g. `S S     100.00 g`.
pub fn write_mt_sics(reply: &BalanceReply, out: &mut [u8]) -> Result<usize, BalanceEncodeError> {
    let id = |answers: Answers| match answers {
        Answers::Weight => "S",
        Answers::Zero => "Z",
        Answers::Tare => "T",
        Answers::Other => "S",
    };
    let d = |r: &Weight| usize::from(r.decimals);
    match reply {
        BalanceReply::Reading(r) | BalanceReply::Tared(r) => {
            check_finite(r)?;
            let id = if matches!(reply, BalanceReply::Tared(_)) {
                "T"
            } else {
                "S"
            };
            let st = if r.stable { "S" } else { "D" };
            write_with(out, |w| {
                write!(
                    w,
                    "{id} {st} {:>10.*} {}\r\n",
                    d(r),
                    r.value,
                    r.unit.symbol()
                )
            })
        }
        BalanceReply::Zeroed => write_with(out, |w| w.write_str("Z A\r\n")),
        BalanceReply::ResetDone { serial } => {
            write_with(out, |w| write!(w, "I4 A \"{}\"\r\n", serial.as_str()))
        }
        BalanceReply::Acknowledged => Err(BalanceEncodeError::NotExpressible),
        BalanceReply::Status { answers, status } => {
            let text = match (answers, status) {
                (Answers::Other, BalanceStatus::Error(BalanceErrorKind::Syntax)) => "ES",
                (Answers::Other, BalanceStatus::Error(BalanceErrorKind::Transmission)) => "ET",
                (Answers::Other, BalanceStatus::Error(BalanceErrorKind::Logical)) => "EL",
                (Answers::Other, _) => return Err(BalanceEncodeError::NotExpressible),
                (a, BalanceStatus::NotExecutable) => {
                    return write_with(out, |w| write!(w, "{} I\r\n", id(*a)))
                }
                (a, BalanceStatus::Overload) => {
                    return write_with(out, |w| write!(w, "{} +\r\n", id(*a)))
                }
                (a, BalanceStatus::Underload) => {
                    return write_with(out, |w| write!(w, "{} -\r\n", id(*a)))
                }
                (a, BalanceStatus::Error(BalanceErrorKind::Logical)) => {
                    return write_with(out, |w| write!(w, "{} L\r\n", id(*a)))
                }
                _ => return Err(BalanceEncodeError::NotExpressible),
            };
            write_with(out, |w| write!(w, "{text}\r\n"))
        }
    }
}

/// Format `reply` as an A&D line (CR LF included) into `out`; returns the length.
///
/// Readings are `ST,+00123.45  g`: header, comma, sign and 8 more characters (zero padded), the
/// unit right-aligned in 3 characters. Overload is `OL,+9999999E+19`.
pub fn write_and(reply: &BalanceReply, out: &mut [u8]) -> Result<usize, BalanceEncodeError> {
    match reply {
        BalanceReply::Reading(r) => {
            check_finite(r)?;
            let header = match (r.unit, r.stable) {
                (Unit::Pieces, true) => "QT",
                (_, true) => "ST",
                (_, false) => "US",
            };
            let sign = if r.value.is_sign_negative() && r.value != 0.0 {
                '-'
            } else {
                '+'
            };
            let width = 8;
            write_with(out, |w| {
                write!(
                    w,
                    "{header},{sign}{:0>width$.*}{:>3}\r\n",
                    usize::from(r.decimals),
                    r.value.abs(),
                    r.unit.symbol()
                )
            })
        }
        BalanceReply::Acknowledged => write_with(out, |w| w.write_str("\u{6}\r\n")),
        BalanceReply::Status { status, .. } => match status {
            BalanceStatus::Overload => write_with(out, |w| w.write_str("OL,+9999999E+19\r\n")),
            BalanceStatus::Underload => write_with(out, |w| w.write_str("OL,-9999999E+19\r\n")),
            BalanceStatus::Error(kind) => {
                write_with(out, |w| write!(w, "EC,E{:02}\r\n", kind.and_code()))
            }
            BalanceStatus::NotExecutable => write_with(out, |w| w.write_str("EC,E02\r\n")),
        },
        BalanceReply::Tared(_) | BalanceReply::Zeroed | BalanceReply::ResetDone { .. } => {
            Err(BalanceEncodeError::NotExpressible)
        }
    }
}

#[cfg(feature = "alloc")]
impl<const N: usize> LineSplitter<N> {
    /// Split `chunk` and return its complete lines (`alloc` feature).
    pub fn push_collect(&mut self, chunk: &[u8]) -> alloc::vec::Vec<alloc::vec::Vec<u8>> {
        let mut out = alloc::vec::Vec::new();
        self.push(chunk, |l| out.push(l.to_vec()));
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reading(reply: Result<BalanceReply, BalanceParseError>) -> Weight {
        match reply {
            Ok(BalanceReply::Reading(r)) => r,
            other => panic!("expected a reading, got {other:?}"),
        }
    }

    #[test]
    fn mt_sics_weights() {
        let r = reading(parse_mt_sics(b"S S     100.00 g\r\n"));
        assert_eq!(
            (r.value, r.unit, r.stable, r.decimals),
            (100.0, Unit::Gram, true, 2)
        );
        let r = reading(parse_mt_sics(b"S D    -12.345 kg"));
        assert_eq!(
            (r.value, r.unit, r.stable, r.decimals),
            (-12.345, Unit::Kilogram, false, 3)
        );
        assert_eq!(r.grams(), Some(-12_345.0));
        let r = reading(parse_line(b"S S      566.8 g"));
        assert_eq!(r.value, 566.8);
    }

    #[test]
    fn mt_sics_statuses_and_errors() {
        let st = |line: &[u8]| {
            parse_mt_sics(line).map(|r| match r {
                BalanceReply::Status { answers, status } => (answers, status),
                other => panic!("expected status, got {other:?}"),
            })
        };
        assert_eq!(
            st(b"S I"),
            Ok((Answers::Weight, BalanceStatus::NotExecutable))
        );
        assert_eq!(st(b"S +"), Ok((Answers::Weight, BalanceStatus::Overload)));
        assert_eq!(st(b"S -"), Ok((Answers::Weight, BalanceStatus::Underload)));
        assert_eq!(
            st(b"T I"),
            Ok((Answers::Tare, BalanceStatus::NotExecutable))
        );
        assert_eq!(st(b"Z +"), Ok((Answers::Zero, BalanceStatus::Overload)));
        assert_eq!(
            st(b"ES"),
            Ok((
                Answers::Other,
                BalanceStatus::Error(BalanceErrorKind::Syntax)
            ))
        );
        assert_eq!(
            st(b"ET\r\n"),
            Ok((
                Answers::Other,
                BalanceStatus::Error(BalanceErrorKind::Transmission)
            ))
        );
        assert_eq!(
            st(b"EL"),
            Ok((
                Answers::Other,
                BalanceStatus::Error(BalanceErrorKind::Logical)
            ))
        );
    }

    #[test]
    fn mt_sics_zero_tare_reset() {
        assert_eq!(parse_mt_sics(b"Z A"), Ok(BalanceReply::Zeroed));
        match parse_mt_sics(b"T S      12.50 g") {
            Ok(BalanceReply::Tared(r)) => assert_eq!((r.value, r.stable), (12.5, true)),
            other => panic!("{other:?}"),
        }
        match parse_mt_sics(b"I4 A \"B021002593\"") {
            Ok(BalanceReply::ResetDone { serial }) => assert_eq!(serial.as_str(), "B021002593"),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn mt_sics_bad_lines_say_where() {
        assert_eq!(parse_mt_sics(b""), Err(BalanceParseError::Empty));
        assert_eq!(parse_mt_sics(b"   \r\n"), Err(BalanceParseError::Empty));
        assert_eq!(
            parse_mt_sics(b"X S 1 g"),
            Err(BalanceParseError::UnknownReply { column: 1 })
        );
        assert_eq!(
            parse_mt_sics(b"S S   1.2.3 g"),
            Err(BalanceParseError::BadValue { column: 7 })
        );
        assert_eq!(
            parse_mt_sics(b"S S   12.5"),
            Err(BalanceParseError::MissingUnit { column: 11 })
        );
        assert_eq!(
            parse_mt_sics(b"S Q"),
            Err(BalanceParseError::UnknownStatus { column: 3 })
        );
        assert_eq!(
            parse_mt_sics(b"S S 1 g extra"),
            Err(BalanceParseError::TrailingText { column: 9 })
        );
        assert_eq!(
            parse_mt_sics(b"S S \xff g"),
            Err(BalanceParseError::NotAscii {
                byte: 0xFF,
                column: 5
            })
        );
        assert!(matches!(
            parse_mt_sics(b"S S inf g"),
            Err(BalanceParseError::BadValue { .. })
        ));
    }

    #[test]
    fn and_replies() {
        let r = reading(parse_and(b"ST,+00123.45  g\r\n"));
        assert_eq!(
            (r.value, r.unit, r.stable, r.decimals),
            (123.45, Unit::Gram, true, 2)
        );
        let r = reading(parse_line(b"US,-0012.346 lb"));
        assert_eq!((r.value, r.unit, r.stable), (-12.346, Unit::Pound, false));
        let r = reading(parse_line(b"US, -00005678 PC"));
        assert_eq!((r.value, r.unit, r.stable), (-5678.0, Unit::Pieces, false));
        let r = reading(parse_line(b"QT,+00001234 PC"));
        assert_eq!((r.value, r.unit, r.stable), (1234.0, Unit::Pieces, true));
        let r = reading(parse_line(b" ST , + 001.2346 kg "));
        assert_eq!((r.value, r.unit), (1.2346, Unit::Kilogram));
        assert_eq!(
            parse_line(b"OL,+9999999E+19"),
            Ok(BalanceReply::Status {
                answers: Answers::Weight,
                status: BalanceStatus::Overload
            })
        );
        assert_eq!(
            parse_line(b"OL,-9999.999 kg"),
            Ok(BalanceReply::Status {
                answers: Answers::Weight,
                status: BalanceStatus::Underload
            })
        );
        assert_eq!(
            parse_line(b"EC,E11"),
            Ok(BalanceReply::Status {
                answers: Answers::Other,
                status: BalanceStatus::Error(BalanceErrorKind::Stability)
            })
        );
        assert_eq!(parse_line(b"\x06\r\n"), Ok(BalanceReply::Acknowledged));
        assert_eq!(
            parse_and(b"XX,+1 g"),
            Err(BalanceParseError::UnknownReply { column: 1 })
        );
        assert_eq!(
            parse_and(b"ST,+00123.45"),
            Err(BalanceParseError::MissingUnit { column: 13 })
        );
        assert_eq!(
            parse_and(b"ST,+0012x.45 g"),
            Err(BalanceParseError::TrailingText { column: 9 })
        );
        assert!(parse_and(b"ST,+ g").is_err());
    }

    #[test]
    fn units_that_look_like_numbers_are_refused() {
        // Found by the balance_lines fuzz target: "0.0" was taken as a unit, and the line
        // written back from it did not parse.
        assert_eq!(
            parse_and(b"US ,.00 0.0"),
            Err(BalanceParseError::BadUnit { column: 9 })
        );
        assert_eq!(
            parse_mt_sics(b"S S 1.0 -g"),
            Err(BalanceParseError::BadUnit { column: 9 })
        );
        assert_eq!(Unit::parse("a,b"), None);
        assert_eq!(Unit::parse("dwt").map(|u| u.grams_per_unit()), Some(None));
        assert!(matches!(
            parse_mt_sics(b"S S 1 abcdefghijklmnopqrstuvwxyz"),
            Err(BalanceParseError::FieldTooLong { column: 7 })
        ));
    }

    #[test]
    fn dialect_detection() {
        assert_eq!(detect_dialect(b"ST,+00123.45  g"), Dialect::And);
        assert_eq!(detect_dialect(b"S S     100.00 g"), Dialect::MtSics);
        assert_eq!(detect_dialect(b"\x06"), Dialect::And);
        assert_eq!(detect_dialect(b"I4 A \"a,b\""), Dialect::MtSics);
    }

    #[test]
    fn writers_match_the_documented_lines() {
        let mut buf = [0u8; 64];
        let r = Weight {
            value: 100.0,
            unit: Unit::Gram,
            stable: true,
            decimals: 2,
        };
        let n = write_mt_sics(&BalanceReply::Reading(r), &mut buf).unwrap();
        assert_eq!(&buf[..n], b"S S     100.00 g\r\n");
        let a = Weight { value: 123.45, ..r };
        let n = write_and(&BalanceReply::Reading(a), &mut buf).unwrap();
        assert_eq!(&buf[..n], b"ST,+00123.45  g\r\n");
        let neg = Weight {
            value: -1.5,
            unit: Unit::Kilogram,
            stable: false,
            decimals: 3,
        };
        let n = write_and(&BalanceReply::Reading(neg), &mut buf).unwrap();
        assert_eq!(&buf[..n], b"US,-0001.500 kg\r\n");
        let n = write_mt_sics(&BalanceReply::Zeroed, &mut buf).unwrap();
        assert_eq!(&buf[..n], b"Z A\r\n");
        let mut tiny = [0u8; 4];
        assert_eq!(
            write_mt_sics(&BalanceReply::Reading(r), &mut tiny),
            Err(BalanceEncodeError::BufferTooSmall { capacity: 4 })
        );
        let nan = Weight {
            value: f64::NAN,
            ..r
        };
        assert_eq!(
            write_and(&BalanceReply::Reading(nan), &mut buf),
            Err(BalanceEncodeError::NotFinite)
        );
    }

    #[test]
    fn commands() {
        assert_eq!(MtSicsCommand::WeighImmediately.encode(), b"SI\r\n");
        assert_eq!(MtSicsCommand::Reset.encode(), b"@\r\n");
        assert_eq!(AndCommand::WeighImmediately.encode(), b"Q\r\n");
        for c in MtSicsCommand::ALL {
            assert_eq!(MtSicsCommand::parse(c.encode()), Some(c));
        }
        for c in AndCommand::ALL {
            assert_eq!(AndCommand::parse(c.encode()), Some(c));
        }
        assert_eq!(AndCommand::parse(b"R\r\n"), Some(AndCommand::ReZero));
        assert_eq!(MtSicsCommand::parse(b"XYZ"), None);
    }

    #[test]
    fn line_splitter_handles_every_terminator_and_overlong_lines() {
        let stream = b"S S 1 g\r\nS D 2 g\nS S 3 g\rABCDEFGHIJKLMNOPQRSTUVWXYZ\r\nS I\r\n";
        for split in 0..=stream.len() {
            let mut sp = LineSplitter::<16>::new();
            let mut lines = [[0u8; 16]; 8];
            let mut lens = [0usize; 8];
            let mut n = 0;
            let mut sink = |l: &[u8]| {
                lines[n][..l.len()].copy_from_slice(l);
                lens[n] = l.len();
                n += 1;
            };
            sp.push(&stream[..split], &mut sink);
            sp.push(&stream[split..], &mut sink);
            assert_eq!(n, 4, "split {split}");
            assert_eq!(&lines[0][..lens[0]], b"S S 1 g");
            assert_eq!(&lines[1][..lens[1]], b"S D 2 g");
            assert_eq!(&lines[2][..lens[2]], b"S S 3 g");
            assert_eq!(&lines[3][..lens[3]], b"S I");
            let st = sp.stats();
            assert_eq!(st.overlong_lines, 1);
            assert_eq!(st.discarded_bytes, 26);
            assert_eq!(st.lines, 4);
            assert_eq!(st.bytes_in, stream.len() as u64);
        }
    }

    #[test]
    fn line_of_exactly_capacity_is_kept() {
        let mut sp = LineSplitter::<4>::new();
        let mut n = 0;
        sp.push(b"ABCD\r\nABCDE\r\n", |l| {
            assert_eq!(l, b"ABCD");
            n += 1;
        });
        assert_eq!(n, 1);
        assert_eq!(sp.stats().overlong_lines, 1);
    }

    #[cfg(feature = "alloc")]
    #[test]
    fn push_collect_returns_the_lines() {
        let mut sp = LineSplitter::<32>::new();
        let got = sp.push_collect(b"S S 1 g\r\nZ A\r\nS");
        assert_eq!(got, [b"S S 1 g".to_vec(), b"Z A".to_vec()]);
        assert_eq!(sp.pending(), b"S");
    }
}
