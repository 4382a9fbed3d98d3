//! Time cells of the text exports: times of day, dates with times, seconds, and the phone app's
//! unpadded milliseconds.
//!
//! A time of day `H:M:S.f` is kept in parts (whole seconds and the digits after the point), so
//! that a column can be read two ways: as a decimal fraction, or, for exports that print the
//! milliseconds without zero padding (`21:59:0.50` for 21:59:00.050, `21:59:1.23` for
//! 21:59:01.023), as a count of milliseconds. [`Interpretation::choose`] picks the reading
//! under which the column runs forwards.

/// One time cell, parsed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct TimeCell {
    /// Whole seconds: days since 1970 × 86 400 (when the cell has a date) plus the time of day,
    /// or a plain number of seconds (with its fraction).
    pub whole_s: f64,
    /// The digits after the seconds' decimal point: their value and how many there are.
    pub frac: Option<(u32, u8)>,
    /// Does the cell carry a date (or is it a plain number, which needs no midnight rule)?
    pub dated: bool,
    /// Days since 1970 of the date, when there is one.
    pub day: Option<i64>,
}

/// How the digits after a time's decimal point are read.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Interpretation {
    /// A decimal fraction of a second: `.5` is 500 ms.
    Decimal,
    /// A count of milliseconds written without zero padding: `.5` is 5 ms, `.50` is 50 ms.
    UnpaddedMs,
}

impl TimeCell {
    /// Seconds under `how`.
    pub fn seconds(&self, how: Interpretation) -> f64 {
        match (self.frac, how) {
            (None, _) => self.whole_s,
            (Some((v, len)), Interpretation::Decimal) => {
                self.whole_s + f64::from(v) / 10f64.powi(i32::from(len))
            }
            (Some((v, _)), Interpretation::UnpaddedMs) => self.whole_s + f64::from(v) / 1000.0,
        }
    }
}

impl Interpretation {
    /// The reading of a column's cells (in row order) under which time runs forwards: the
    /// unpadded-milliseconds one only when the cells' fractions differ in length (a padded
    /// column has the same number of digits in every cell), none has more than three digits,
    /// and it steps backwards less often than the decimal reading.
    pub fn choose(cells: &[TimeCell]) -> Self {
        let lens: Vec<u8> = cells.iter().filter_map(|c| c.frac.map(|f| f.1)).collect();
        let (Some(&lo), Some(&hi)) = (lens.iter().min(), lens.iter().max()) else {
            return Interpretation::Decimal;
        };
        if lo == hi || hi > 3 {
            return Interpretation::Decimal;
        }
        let decimal = backward_steps(cells, Interpretation::Decimal);
        let ms = backward_steps(cells, Interpretation::UnpaddedMs);
        if ms < decimal {
            Interpretation::UnpaddedMs
        } else {
            Interpretation::Decimal
        }
    }
}

/// Steps backwards of a column read as `how` (with the midnight rule for undated times).
pub(crate) fn backward_steps(cells: &[TimeCell], how: Interpretation) -> usize {
    let mut steps = 0;
    let mut prev: Option<f64> = None;
    for c in cells {
        let t = c.seconds(how);
        if let Some(p) = prev {
            let passed_midnight = !c.dated && t < p - 43_200.0;
            if t < p && !passed_midnight {
                steps += 1;
            }
        }
        prev = Some(t);
    }
    steps
}

/// A number, with a decimal comma allowed when `decimal_comma`; finite only.
pub(crate) fn parse_number(cell: &str, decimal_comma: bool) -> Option<f64> {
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
pub(crate) fn parse_date(token: &str) -> Option<i64> {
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

/// `H:M:S`, `H:M:S.f`, `H:M:S,f` or `H:M:S:ms` to (whole seconds of the day, fraction digits).
fn time_of_day_parts(token: &str) -> Option<(f64, Option<(u32, u8)>)> {
    let fields: Vec<&str> = token.split(':').collect();
    let (h, m, s, ms) = match fields.as_slice() {
        [h, m, s] => (*h, *m, *s, None),
        [h, m, s, ms] => (*h, *m, *s, Some(*ms)),
        _ => return None,
    };
    let digits = |t: &str| !t.is_empty() && t.len() <= 9 && t.chars().all(|c| c.is_ascii_digit());
    if !(digits(h) && digits(m)) {
        return None;
    }
    let h: u32 = h.parse().ok()?;
    let m: u32 = m.parse().ok()?;
    let (whole, frac) = match s.split_once(['.', ',']) {
        Some((w, f)) if digits(w) && digits(f) => (w, Some(f)),
        None if digits(s) => (s, None),
        _ => return None,
    };
    let whole: u32 = whole.parse().ok()?;
    if h > 24 || m > 59 || whole > 60 {
        return None;
    }
    let frac = match (frac, ms) {
        (Some(_), Some(_)) => return None,
        (Some(f), None) => Some((f.parse::<u32>().ok()?, u8::try_from(f.len()).ok()?)),
        // Milliseconds after a colon are a count of milliseconds.
        (None, Some(ms)) if digits(ms) => {
            let v: u32 = ms.parse().ok()?;
            if v >= 1000 {
                return None;
            }
            Some((v, 3))
        }
        (None, Some(_)) => return None,
        (None, None) => None,
    };
    let whole_s = f64::from(h) * 3600.0 + f64::from(m) * 60.0 + f64::from(whole);
    Some((whole_s, frac))
}

/// `H:M:S`, `H:M:S.fff`, `H:M:S,fff` or `H:M:S:fff` (milliseconds) to seconds of the day.
#[cfg(test)]
pub(crate) fn parse_time_of_day(token: &str) -> Option<f64> {
    let (whole, frac) = time_of_day_parts(token)?;
    Some(
        TimeCell {
            whole_s: whole,
            frac,
            dated: false,
            day: None,
        }
        .seconds(Interpretation::Decimal),
    )
}

/// A time cell: a plain number of seconds (× `scale_s`), a time of day, or a date and a time.
pub(crate) fn parse_time_cell(cell: &str, decimal_comma: bool, scale_s: f64) -> Option<TimeCell> {
    let cell = cell.trim();
    if let Some(x) = parse_number(cell, decimal_comma) {
        return Some(TimeCell {
            whole_s: x * scale_s,
            frac: None,
            dated: true,
            day: None,
        });
    }
    let mut day = None;
    let mut tod = None;
    for token in cell.split([' ', 'T']).filter(|t| !t.is_empty()) {
        if token.contains(':') {
            if tod.is_some() {
                return None;
            }
            tod = Some(time_of_day_parts(token)?);
        } else {
            if day.is_some() {
                return None;
            }
            day = Some(parse_date(token)?);
        }
    }
    let (whole, frac) = tod?;
    Some(TimeCell {
        whole_s: day.map_or(0.0, |d| d as f64 * 86_400.0) + whole,
        frac,
        dated: day.is_some(),
        day,
    })
}

/// A time cell to seconds, the fraction read as decimal: `(seconds, dated)`.
#[cfg(test)]
pub(crate) fn parse_time(cell: &str, decimal_comma: bool, scale_s: f64) -> Option<(f64, bool)> {
    parse_time_cell(cell, decimal_comma, scale_s)
        .map(|c| (c.seconds(Interpretation::Decimal), c.dated))
}

/// Is the cell empty, or the word `null` some exports write for "no value"?
pub(crate) fn is_blank(cell: &str) -> bool {
    let c = cell.trim();
    c.is_empty() || c.eq_ignore_ascii_case("null")
}

#[cfg(test)]
mod tests {
    use super::*;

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

    #[test]
    fn unpadded_milliseconds_are_read_as_milliseconds_when_that_runs_forwards() {
        // The phone app: 21:59:0.50 is 21:59:00.050, 21:59:0.246 is 21:59:00.246,
        // 21:59:1.23 is 21:59:01.023. Read as decimals, .50 would be 500 ms (after .246) and
        // time would run backwards at 21:59:0.98 -> 21:59:0.246.
        let column: Vec<TimeCell> = [
            "2025-6-29 21:59:0.5",
            "2025-6-29 21:59:0.50",
            "2025-6-29 21:59:0.98",
            "2025-6-29 21:59:0.246",
            "2025-6-29 21:59:0.990",
            "2025-6-29 21:59:1.23",
            "2025-6-29 21:59:1.231",
        ]
        .iter()
        .map(|c| parse_time_cell(c, false, 1.0).unwrap())
        .collect();
        assert_eq!(Interpretation::choose(&column), Interpretation::UnpaddedMs);
        let t0 = column[0].seconds(Interpretation::UnpaddedMs);
        let rel: Vec<f64> = column
            .iter()
            .map(|c| ((c.seconds(Interpretation::UnpaddedMs) - t0) * 1000.0).round())
            .collect();
        assert_eq!(rel, [0.0, 45.0, 93.0, 241.0, 985.0, 1018.0, 1226.0]);
        assert_eq!(backward_steps(&column, Interpretation::UnpaddedMs), 0);
        assert_eq!(backward_steps(&column, Interpretation::Decimal), 1);
        // Padded columns, and decimals that run forwards either way, stay decimal.
        let padded: Vec<TimeCell> = ["10:00:00.050", "10:00:00.500", "10:00:01.023"]
            .iter()
            .map(|c| parse_time_cell(c, false, 1.0).unwrap())
            .collect();
        assert_eq!(Interpretation::choose(&padded), Interpretation::Decimal);
        let tenths: Vec<TimeCell> = ["10:00:00.1", "10:00:00.25", "10:00:00.5"]
            .iter()
            .map(|c| parse_time_cell(c, false, 1.0).unwrap())
            .collect();
        assert_eq!(Interpretation::choose(&tenths), Interpretation::Decimal);
    }

    #[test]
    fn blanks() {
        for c in ["", "  ", "null", "NULL"] {
            assert!(is_blank(c), "{c:?}");
        }
        assert!(!is_blank("0"));
    }
}
