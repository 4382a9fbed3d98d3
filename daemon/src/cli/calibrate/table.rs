//! Design and results files: CSV with a `run` column, per factor `x<i>_<name>` (coded) and,
//! optionally, `<name>` (actual), then the response column once run. The coded ↔ actual map of
//! a factor is its table of levels (each coded value with its actual value, as the study's
//! Table 2), interpolated linearly between them.

use std::path::Path;

use super::super::CliError;

/// A factor's columns.
#[derive(Debug, Clone, PartialEq)]
pub struct FactorColumn {
    /// The label, `x<i>`, which names the model's terms.
    pub label: String,
    /// The name after the label: a `[twin]` key in rigd's designs.
    pub name: String,
    /// The coded column's header, `x<i>_<name>`.
    pub column: String,
    /// Index of the coded column.
    coded_at: usize,
    /// Index of the actual column, if the file has one.
    actual_at: Option<usize>,
}

/// One row.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    /// Line in the file (the header is line 1).
    pub line: usize,
    /// The `run` column.
    pub run: usize,
    /// Coded factor values.
    pub coded: Vec<f64>,
    /// Actual factor values (where the file has them).
    pub actual: Vec<Option<f64>>,
    /// The response, where the file has one.
    pub response: Option<f64>,
}

/// A design or results file.
#[derive(Debug, Clone, PartialEq)]
pub struct Table {
    /// The file, as given.
    pub path: String,
    /// Its header.
    pub headers: Vec<String>,
    /// The factors, in column order.
    pub factors: Vec<FactorColumn>,
    /// The response column's name, if any.
    pub response: Option<String>,
    /// The rows.
    pub rows: Vec<Row>,
}

/// `x<digits>_<name>` → (`x<digits>`, `<name>`).
pub fn factor_label(header: &str) -> Option<(String, String)> {
    let rest = header.strip_prefix('x')?;
    let digits = rest.bytes().take_while(u8::is_ascii_digit).count();
    if digits == 0 {
        return None;
    }
    let name = rest[digits..].strip_prefix('_')?;
    if name.is_empty() {
        return None;
    }
    Some((format!("x{}", &rest[..digits]), name.to_string()))
}

/// How to find the response.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Response<'a> {
    /// The file must have no response column (a design).
    None,
    /// The named column, or the last column that is not a factor or `run`, if any (a design
    /// or a results file).
    Optional(Option<&'a str>),
    /// As `Optional`, but there must be one and every row must have a value (a results file
    /// to fit).
    Required(Option<&'a str>),
}

fn cell_error(path: &str, line: usize, column: &str, text: &str, why: &str) -> CliError {
    CliError::new(format!("{path}:{line}: column {column}: {text:?} {why}"))
}

/// Read a design or results file.
pub fn read_table(path: &Path, response: Response) -> Result<Table, CliError> {
    let shown = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|e| CliError::new(format!("{shown}: {e}")))?;
    let mut reader = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .from_reader(bytes.as_slice());
    let headers: Vec<String> = reader
        .headers()
        .map_err(|e| CliError::new(format!("{shown}: {e}")))?
        .iter()
        .map(str::to_string)
        .collect();
    let run_at = headers
        .iter()
        .position(|h| h == "run")
        .ok_or_else(|| CliError::new(format!("{shown}: no `run` column in the header")))?;
    let mut factors: Vec<FactorColumn> = Vec::new();
    for (i, h) in headers.iter().enumerate() {
        if let Some((label, name)) = factor_label(h) {
            if factors.iter().any(|f| f.label == label) {
                return Err(CliError::new(format!(
                    "{shown}: two factor columns labelled {label}"
                )));
            }
            factors.push(FactorColumn {
                label,
                actual_at: headers.iter().position(|c| c == &name),
                name,
                column: h.clone(),
                coded_at: i,
            });
        }
    }
    if factors.is_empty() {
        return Err(CliError::new(format!(
            "{shown}: no factor columns (headers `x<i>_<name>`)"
        )));
    }
    let is_factor_or_run = |i: usize| {
        i == run_at
            || factors
                .iter()
                .any(|f| f.coded_at == i || f.actual_at == Some(i))
    };
    let (wanted, required) = match response {
        Response::None => (None, false),
        Response::Optional(c) => (c, false),
        Response::Required(c) => (c, true),
    };
    let response_at = match wanted {
        Some(col) => Some(headers.iter().position(|h| h == col).ok_or_else(|| {
            CliError::new(format!("{shown}: no response column {col:?} in the header"))
        })?),
        None => (0..headers.len()).rev().find(|&i| !is_factor_or_run(i)),
    };
    if let (Response::None, Some(i)) = (response, response_at) {
        return Err(CliError::new(format!(
            "{shown}: column {:?} is neither `run` nor a factor: a design has no response yet",
            headers[i]
        )));
    }
    if required && response_at.is_none() {
        return Err(CliError::new(format!(
            "{shown}: no response column (the last column that is not `run` or a factor)"
        )));
    }
    let parse = |rec: &csv::StringRecord, line: usize, i: usize| -> Result<f64, CliError> {
        let text = rec.get(i).unwrap_or("");
        let v: f64 = text
            .parse()
            .map_err(|_| cell_error(&shown, line, &headers[i], text, "is not a number"))?;
        if !v.is_finite() {
            return Err(cell_error(&shown, line, &headers[i], text, "is not finite"));
        }
        Ok(v)
    };
    let mut rows: Vec<Row> = Vec::new();
    for (k, rec) in reader.records().enumerate() {
        let line = k + 2;
        let rec = rec.map_err(|e| CliError::new(format!("{shown}:{line}: {e}")))?;
        if rec.iter().all(str::is_empty) {
            continue;
        }
        let run_text = rec.get(run_at).unwrap_or("");
        let run: usize = run_text.parse().ok().filter(|r| *r >= 1).ok_or_else(|| {
            cell_error(
                &shown,
                line,
                "run",
                run_text,
                "is not a run number (1, 2, …)",
            )
        })?;
        if let Some(prev) = rows.iter().find(|r| r.run == run) {
            return Err(CliError::new(format!(
                "{shown}:{line}: run {run} again (first on line {})",
                prev.line
            )));
        }
        let mut coded = Vec::with_capacity(factors.len());
        let mut actual = Vec::with_capacity(factors.len());
        for f in &factors {
            coded.push(parse(&rec, line, f.coded_at)?);
            actual.push(match f.actual_at {
                Some(i) => Some(parse(&rec, line, i)?),
                None => None,
            });
        }
        let response = match response_at {
            Some(i) if required || !rec.get(i).unwrap_or("").is_empty() => {
                Some(parse(&rec, line, i)?)
            }
            _ => None,
        };
        rows.push(Row {
            line,
            run,
            coded,
            actual,
            response,
        });
    }
    if rows.is_empty() {
        return Err(CliError::new(format!("{shown}: no runs")));
    }
    let table = Table {
        path: shown,
        response: response_at.map(|i| headers[i].clone()),
        headers,
        factors,
        rows,
    };
    // the levels must be a consistent map
    for i in 0..table.factors.len() {
        table.levels(i)?;
    }
    Ok(table)
}

/// A factor's levels: coded value → actual value, interpolated linearly between them.
#[derive(Debug, Clone, PartialEq)]
pub struct Levels {
    /// (coded, actual), by increasing coded value.
    pub points: Vec<(f64, f64)>,
}

impl Levels {
    /// The actual value at a coded one (`None` outside the levels).
    pub fn actual(&self, coded: f64) -> Option<f64> {
        let p = &self.points;
        let (first, last) = (p.first()?, p.last()?);
        if coded < first.0 - 1e-9 || coded > last.0 + 1e-9 {
            return None;
        }
        if p.len() == 1 {
            return Some(first.1);
        }
        let k = p
            .windows(2)
            .position(|w| coded <= w[1].0)
            .unwrap_or(p.len() - 2);
        let (a, b) = (p[k], p[k + 1]);
        Some(a.1 + (coded - a.0) / (b.0 - a.0) * (b.1 - a.1))
    }

    /// The coded value of an actual one (`None` outside the levels, or where the map is not
    /// one-to-one there).
    pub fn coded(&self, actual: f64) -> Option<f64> {
        let p = &self.points;
        for w in p.windows(2) {
            let (a, b) = (w[0], w[1]);
            let (lo, hi) = (a.1.min(b.1), a.1.max(b.1));
            if actual >= lo - 1e-12 && actual <= hi + 1e-12 {
                if hi - lo <= 0.0 {
                    return None;
                }
                return Some(a.0 + (actual - a.1) / (b.1 - a.1) * (b.0 - a.0));
            }
        }
        (p.len() == 1 && (p[0].1 - actual).abs() < 1e-12).then_some(p[0].0)
    }
}

impl Table {
    /// The levels of factor `i` (empty when the file has no actual column for it).
    pub fn levels(&self, i: usize) -> Result<Levels, CliError> {
        let f = &self.factors[i];
        let mut points: Vec<(f64, f64, usize)> = Vec::new();
        for r in &self.rows {
            let Some(a) = r.actual[i] else { continue };
            let c = r.coded[i];
            match points.iter().find(|p| (p.0 - c).abs() <= 1e-9) {
                Some(p) if (p.1 - a).abs() > 1e-9 * p.1.abs().max(1.0) => {
                    return Err(CliError::new(format!(
                        "{}:{}: column {}: coded {c} is {a}, but {} on line {}",
                        self.path, r.line, f.name, p.1, p.2
                    )))
                }
                Some(_) => {}
                None => points.push((c, a, r.line)),
            }
        }
        points.sort_by(|a, b| a.0.total_cmp(&b.0));
        Ok(Levels {
            points: points.into_iter().map(|(c, a, _)| (c, a)).collect(),
        })
    }

    /// The factors' labels.
    pub fn labels(&self) -> Vec<String> {
        self.factors.iter().map(|f| f.label.clone()).collect()
    }

    /// The largest absolute coded value of each factor (its α).
    pub fn coded_extent(&self, i: usize) -> f64 {
        self.rows
            .iter()
            .map(|r| r.coded[i].abs())
            .fold(0.0, f64::max)
    }
}

/// A number for a CSV cell: rounded to 12 significant digits, shortest form (`0.61322`, `-1`).
pub fn fmt_num(v: f64) -> String {
    if v == 0.0 {
        return "0".into();
    }
    let digits = 11 - v.abs().log10().floor() as i32;
    let s = if digits > 0 {
        let t = format!("{v:.*}", digits as usize);
        let t = t.trim_end_matches('0').trim_end_matches('.').to_string();
        t
    } else {
        format!("{v}")
    };
    if s == "-0" {
        "0".into()
    } else {
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn labels_and_numbers() {
        assert_eq!(
            factor_label("x12_particle_wall.restitution"),
            Some(("x12".into(), "particle_wall.restitution".into()))
        );
        assert_eq!(factor_label("x_a"), None);
        assert_eq!(factor_label("x1"), None);
        assert_eq!(factor_label("run"), None);
        assert_eq!(fmt_num(0.26 + 1.682 * 0.21), "0.61322");
        assert_eq!(fmt_num(-1.0), "-1");
        assert_eq!(fmt_num(1.682), "1.682");
        assert_eq!(fmt_num(0.0), "0");
        assert_eq!(fmt_num(2.8e7), "28000000");
    }

    #[test]
    fn levels_interpolate_like_table_2() {
        // Table 2, urea–urea rolling friction
        let l = Levels {
            points: vec![
                (-1.682, 0.01),
                (-1.0, 0.11),
                (0.0, 0.39),
                (1.0, 0.66),
                (1.682, 0.84),
            ],
        };
        // Table 9: coded 0.356 → 0.49
        assert!((l.actual(0.356).unwrap() - 0.48612).abs() < 1e-9);
        assert_eq!(format!("{:.2}", l.actual(0.356).unwrap()), "0.49");
        assert!((l.coded(0.48612).unwrap() - 0.356).abs() < 1e-9);
        assert_eq!(l.actual(1.682), Some(0.84));
        assert_eq!(l.actual(1.8), None);
        assert_eq!(l.coded(0.9), None);
    }
}
