//! The handlers, one file per resource; shared here: reading ids from the path (anything but a
//! plain integer is a 404, so a path never reaches the backend) and download headers.

pub(crate) mod assets;
pub(crate) mod campaigns;
pub(crate) mod control;
pub(crate) mod live;
pub(crate) mod motor;
pub(crate) mod pages;
pub(crate) mod plots;
pub(crate) mod runs;
pub(crate) mod status;

use axum::http::{header, HeaderName, HeaderValue};

use crate::error::ApiError;

/// The id in a path segment: digits only (no sign, no spaces, at most 18 of them, so it fits
/// an `i64`). Anything else, `..%2F..%2Fetc%2Fpasswd` included, is "no such `what`".
pub(crate) fn parse_id(what: &str, raw: &str) -> Result<i64, ApiError> {
    let digits = !raw.is_empty() && raw.len() <= 18 && raw.bytes().all(|b| b.is_ascii_digit());
    match digits.then(|| raw.parse::<i64>().ok()).flatten() {
        Some(id) => Ok(id),
        None => Err(ApiError::not_found(format!(
            "no {what} {}: ids are integers",
            shown(raw)
        ))),
    }
}

/// A request-supplied string for a message: quoted, escaped, cut to 40 characters.
pub(crate) fn shown(raw: &str) -> String {
    let cut: String = raw.chars().take(40).collect();
    if cut.len() < raw.len() {
        format!("{cut:?}…")
    } else {
        format!("{cut:?}")
    }
}

/// `Content-Disposition: attachment` for a file name the server made or cleaned.
pub(crate) fn attachment(file_name: &str) -> (HeaderName, HeaderValue) {
    let clean: String = file_name
        .chars()
        .filter(|c| c.is_ascii_alphanumeric() || matches!(c, '.' | '_' | '-'))
        .collect();
    let clean = clean.trim_start_matches('.');
    let clean = if clean.is_empty() { "download" } else { clean };
    let value = HeaderValue::from_str(&format!("attachment; filename=\"{clean}\""))
        .unwrap_or_else(|_| HeaderValue::from_static("attachment"));
    (header::CONTENT_DISPOSITION, value)
}

/// Turn a path-extraction failure (a segment that is not UTF-8 once decoded) into a 404.
pub(crate) fn no_such(what: &str) -> ApiError {
    ApiError::not_found(format!("no such {what}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_plain_integers_are_ids() {
        assert_eq!(parse_id("run", "0").ok(), Some(0));
        assert_eq!(parse_id("run", "42").ok(), Some(42));
        assert_eq!(
            parse_id("run", "999999999999999999").ok(),
            Some(999_999_999_999_999_999)
        );
        for bad in [
            "",
            "-1",
            "+1",
            " 1",
            "1 ",
            "1.0",
            "1e3",
            "0x10",
            "abc",
            "../../etc/passwd",
            "..",
            "1/2",
            "9999999999999999999",
            "١٢",
        ] {
            let e = parse_id("run", bad).err();
            assert_eq!(
                e.map(|e| e.kind()),
                Some(crate::ErrorKind::NotFound),
                "{bad:?}"
            );
        }
    }

    #[test]
    fn downloads_get_clean_file_names() {
        let (_, v) = attachment("run-7-accel.jsonl");
        assert_eq!(v, "attachment; filename=\"run-7-accel.jsonl\"");
        let (_, v) = attachment("../../etc/pass\"wd\r\n");
        assert_eq!(v, "attachment; filename=\"etcpasswd\"");
        let (_, v) = attachment("...");
        assert_eq!(v, "attachment; filename=\"download\"");
    }

    #[test]
    fn echoed_input_is_quoted_and_cut() {
        assert_eq!(shown("ab\"c"), "\"ab\\\"c\"");
        let long = "x".repeat(100);
        assert!(shown(&long).ends_with('…'));
        assert!(shown(&long).len() < 50);
    }
}
