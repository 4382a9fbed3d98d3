//! Reading a tidy CSV (one row per observation) into `(group, value)` pairs for [`super::report`].
//!
//! The header row names the columns; any number of other columns, in any order, may be present;
//! fields may be quoted (RFC 4180). Surrounding whitespace of fields is ignored. Every error names
//! the file and, where it applies, the line and column.

use std::io::Read;
use std::path::Path;

use thiserror::Error;

/// Why a tidy CSV could not be read.
#[derive(Debug, Error)]
pub enum InputError {
    /// The file cannot be opened or read.
    #[error("{file}: cannot read: {source}")]
    Io {
        /// The file.
        file: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The header lacks a required column.
    #[error("{file}: no column \"{column}\" in the header (columns: {available})")]
    MissingColumn {
        /// The file.
        file: String,
        /// The missing column.
        column: String,
        /// The columns present, comma-separated.
        available: String,
    },
    /// A column name appears more than once in the header.
    #[error("{file}: column \"{column}\" appears more than once in the header")]
    DuplicateColumn {
        /// The file.
        file: String,
        /// The repeated column.
        column: String,
    },
    /// A required field is empty.
    #[error("{file}: line {line}, column \"{column}\": empty value")]
    Empty {
        /// The file.
        file: String,
        /// 1-based line number in the file (the header is line 1).
        line: u64,
        /// The column.
        column: String,
    },
    /// A value field is not a finite number.
    #[error("{file}: line {line}, column \"{column}\": \"{text}\" is not a finite number")]
    NotANumber {
        /// The file.
        file: String,
        /// 1-based line number in the file.
        line: u64,
        /// The column.
        column: String,
        /// The offending text.
        text: String,
    },
    /// The CSV itself is malformed (e.g. a row with too few fields, bad quoting, not UTF-8).
    #[error("{file}: line {line}: {message}")]
    Malformed {
        /// The file.
        file: String,
        /// 1-based line number in the file.
        line: u64,
        /// What the CSV reader said.
        message: String,
    },
    /// The file has a header but no data rows (or nothing at all).
    #[error("{file}: no data rows")]
    NoRows {
        /// The file.
        file: String,
    },
}

/// Read `(group, value)` pairs from the file at `path`.
pub fn read_tidy_csv_file(
    path: &Path,
    group_column: &str,
    value_column: &str,
) -> Result<Vec<(String, f64)>, InputError> {
    let file = path.display().to_string();
    let reader = std::fs::File::open(path).map_err(|source| InputError::Io {
        file: file.clone(),
        source,
    })?;
    read_tidy_csv(reader, &file, group_column, value_column)
}

/// Read `(group, value)` pairs from CSV text; `file` names the source in errors.
pub fn read_tidy_csv<R: Read>(
    reader: R,
    file: &str,
    group_column: &str,
    value_column: &str,
) -> Result<Vec<(String, f64)>, InputError> {
    let mut csv = csv::ReaderBuilder::new()
        .has_headers(true)
        .trim(csv::Trim::All)
        .from_reader(reader);
    let malformed = |e: csv::Error, fallback_line: u64| {
        let line = e.position().map(|p| p.line()).unwrap_or(fallback_line);
        let message = e.to_string();
        let message = match e.into_kind() {
            csv::ErrorKind::Io(source) => {
                return InputError::Io {
                    file: file.to_string(),
                    source,
                }
            }
            csv::ErrorKind::UnequalLengths {
                expected_len, len, ..
            } => format!("{len} field(s), but the header has {expected_len}"),
            csv::ErrorKind::Utf8 { .. } => "not valid UTF-8".to_string(),
            _ => message,
        };
        InputError::Malformed {
            file: file.to_string(),
            line,
            message,
        }
    };
    let headers = csv.headers().map_err(|e| malformed(e, 1))?.clone();
    if headers.is_empty() || (headers.len() == 1 && headers[0].is_empty()) {
        return Err(InputError::NoRows {
            file: file.to_string(),
        });
    }
    let find = |column: &str| -> Result<usize, InputError> {
        let hits: Vec<usize> = headers
            .iter()
            .enumerate()
            .filter(|(_, h)| *h == column)
            .map(|(i, _)| i)
            .collect();
        match hits.as_slice() {
            [i] => Ok(*i),
            [] => Err(InputError::MissingColumn {
                file: file.to_string(),
                column: column.to_string(),
                available: headers.iter().collect::<Vec<_>>().join(", "),
            }),
            _ => Err(InputError::DuplicateColumn {
                file: file.to_string(),
                column: column.to_string(),
            }),
        }
    };
    let g_idx = find(group_column)?;
    let v_idx = find(value_column)?;
    let mut pairs = Vec::new();
    let mut record = csv::StringRecord::new();
    let mut last_line = 1;
    loop {
        match csv.read_record(&mut record) {
            Ok(false) => break,
            Ok(true) => {}
            Err(e) => return Err(malformed(e, last_line + 1)),
        }
        let line = record.position().map(|p| p.line()).unwrap_or(last_line + 1);
        last_line = line;
        let group = record.get(g_idx).unwrap_or("");
        if group.is_empty() {
            return Err(InputError::Empty {
                file: file.to_string(),
                line,
                column: group_column.to_string(),
            });
        }
        let text = record.get(v_idx).unwrap_or("");
        if text.is_empty() {
            return Err(InputError::Empty {
                file: file.to_string(),
                line,
                column: value_column.to_string(),
            });
        }
        let value = match text.parse::<f64>() {
            Ok(v) if v.is_finite() => v,
            _ => {
                return Err(InputError::NotANumber {
                    file: file.to_string(),
                    line,
                    column: value_column.to_string(),
                    text: text.to_string(),
                })
            }
        };
        pairs.push((group.to_string(), value));
    }
    if pairs.is_empty() {
        return Err(InputError::NoRows {
            file: file.to_string(),
        });
    }
    Ok(pairs)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn read(text: &str) -> Result<Vec<(String, f64)>, InputError> {
        read_tidy_csv(text.as_bytes(), "t.csv", "treatment", "mass_g")
    }

    #[test]
    fn extra_columns_any_order_and_quotes() {
        let p = read("mass_g,note,treatment\n1.5,\"a, b\",\"x \"\"q\"\"\"\n 2 ,,y\n")
            .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(
            p,
            vec![("x \"q\"".to_string(), 1.5), ("y".to_string(), 2.0)]
        );
    }

    #[test]
    fn byte_order_mark_and_crlf_are_accepted() {
        let p =
            read("\u{feff}treatment,mass_g\r\na,1\r\nb,2.5\r\n").unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(p, vec![("a".to_string(), 1.0), ("b".to_string(), 2.5)]);
    }

    #[test]
    fn errors_name_line_and_column() {
        let e = read("treatment,mass_g\na,1\na,abc\n")
            .map(|_| ())
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            "t.csv: line 3, column \"mass_g\": \"abc\" is not a finite number"
        );
        let e = read("treatment,mass_g\na,1\na,\n")
            .map(|_| ())
            .unwrap_err()
            .to_string();
        assert_eq!(e, "t.csv: line 3, column \"mass_g\": empty value");
        let e = read("treatment,mass\na,1\n")
            .map(|_| ())
            .unwrap_err()
            .to_string();
        assert!(e.contains("no column \"mass_g\""), "{e}");
        let e = read("treatment,mass_g\na,1\nb\n")
            .map(|_| ())
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("t.csv: line 3:"), "{e}");
        let e = read("treatment,mass_g\na,inf\n")
            .map(|_| ())
            .unwrap_err()
            .to_string();
        assert!(e.contains("not a finite number"), "{e}");
        let e = read("treatment,mass_g\n")
            .map(|_| ())
            .unwrap_err()
            .to_string();
        assert_eq!(e, "t.csv: no data rows");
        let e = read("").map(|_| ()).unwrap_err().to_string();
        assert_eq!(e, "t.csv: no data rows");
    }
}
