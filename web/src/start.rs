//! The body of `POST /api/campaigns`: [`CampaignStart`], read from JSON with every shape and
//! range the web layer can know checked, naming the field. Whether the design makes sense
//! (known treatments, a valid factorial, procedure ranges) is the backend's to say: it hands the
//! keys to the campaign schema (`rig_config`) and answers [`ApiError::invalid`] with its field.

use serde_json::{Map, Value};

use crate::error::ApiError;

/// Most replicates per treatment a request may ask for.
pub const MAX_REPLICATES: u64 = 1000;

/// Longest campaign name, in characters.
pub const MAX_NAME_CHARS: usize = 200;

/// The keys of the campaign TOML that a JSON design may hold (`treatment` is the TOML's
/// `[[treatment]]` array of definitions).
pub const DESIGN_KEYS: [&str; 9] = [
    "name",
    "treatments",
    "treatment",
    "replicates",
    "order",
    "seed",
    "factorial",
    "procedure",
    "metadata",
];

/// A request to start a campaign.
#[derive(Debug, Clone, PartialEq)]
pub struct CampaignStart {
    /// The design.
    pub design: CampaignDesign,
    /// Run it on the DEM twin (`"twin": true`) rather than the rig.
    pub twin: bool,
}

/// The design of a campaign to start.
#[derive(Debug, Clone, PartialEq)]
pub enum CampaignDesign {
    /// Keys of the campaign TOML as a JSON object, shapes checked (see [`CampaignStart::from_json`]).
    /// Empty: the study's three treatments × 20 replicates. The backend reads it with the
    /// campaign schema, e.g. `serde_json::from_value::<rig_config::CampaignSpec>(Value::Object(keys))`.
    Keys(Map<String, Value>),
    /// The campaign TOML text (`{"toml": "..."}`), not parsed here.
    Toml(String),
}

impl CampaignStart {
    /// Read a request body. An empty body is `{}`. Errors are [`ApiError::invalid`] naming the
    /// key (`replicates`, `treatments[2]`, `seed`), or [`ApiError::bad_request`] for a body that is
    /// not a JSON object.
    pub fn from_json(body: &[u8]) -> Result<Self, ApiError> {
        if body.iter().all(u8::is_ascii_whitespace) {
            return Ok(Self {
                design: CampaignDesign::Keys(Map::new()),
                twin: false,
            });
        }
        let value: Value = serde_json::from_slice(body)
            .map_err(|e| ApiError::bad_request(format!("the body is not JSON: {e}")))?;
        let Value::Object(mut map) = value else {
            return Err(ApiError::bad_request(format!(
                "the body must be a JSON object, got {}",
                type_name(&value)
            )));
        };
        let twin = match map.remove("twin") {
            None | Some(Value::Null) => false,
            Some(Value::Bool(b)) => b,
            Some(other) => {
                return Err(ApiError::invalid(
                    "twin",
                    format!("twin must be true or false, got {}", type_name(&other)),
                ))
            }
        };
        if let Some(toml) = map.remove("toml") {
            if let Some(other) = map.keys().next() {
                return Err(ApiError::invalid(
                    other.clone(),
                    format!("`{other}` cannot be given beside `toml`: put it in the TOML"),
                ));
            }
            return match toml {
                Value::String(s) if !s.trim().is_empty() => Ok(Self {
                    design: CampaignDesign::Toml(s),
                    twin,
                }),
                Value::String(_) => Err(ApiError::invalid("toml", "toml is empty")),
                other => Err(ApiError::invalid(
                    "toml",
                    format!(
                        "toml must be the campaign TOML as a string, got {}",
                        type_name(&other)
                    ),
                )),
            };
        }
        for (key, value) in &map {
            check_key(key, value)?;
        }
        Ok(Self {
            design: CampaignDesign::Keys(map),
            twin,
        })
    }
}

fn check_key(key: &str, value: &Value) -> Result<(), ApiError> {
    let want = |what: &str| {
        ApiError::invalid(
            key,
            format!("{key} must be {what}, got {}", type_name(value)),
        )
    };
    match key {
        "name" => {
            let Value::String(s) = value else {
                return Err(want("a string"));
            };
            let n = s.chars().count();
            if s.trim().is_empty() {
                return Err(ApiError::invalid(key, "name is empty"));
            }
            if n > MAX_NAME_CHARS {
                return Err(ApiError::invalid(
                    key,
                    format!("name is {n} characters; at most {MAX_NAME_CHARS}"),
                ));
            }
            if s.chars().any(char::is_control) {
                return Err(ApiError::invalid(key, "name holds a control character"));
            }
        }
        "treatments" => {
            let Value::Array(items) = value else {
                return Err(want("a list of treatment names"));
            };
            if items.is_empty() {
                return Err(ApiError::invalid(
                    key,
                    "treatments is empty: leave it out for the study's three",
                ));
            }
            for (i, item) in items.iter().enumerate() {
                match item {
                    Value::String(s) if !s.trim().is_empty() => {}
                    Value::String(_) => {
                        return Err(ApiError::invalid(
                            format!("treatments[{i}]"),
                            format!("treatments[{i}] is empty"),
                        ))
                    }
                    other => {
                        return Err(ApiError::invalid(
                            format!("treatments[{i}]"),
                            format!(
                                "treatments[{i}] must be a treatment name (a string), got {}",
                                type_name(other)
                            ),
                        ))
                    }
                }
            }
        }
        "treatment" => {
            let Value::Array(items) = value else {
                return Err(want("a list of treatment definitions"));
            };
            for (i, item) in items.iter().enumerate() {
                if !item.is_object() {
                    return Err(ApiError::invalid(
                        format!("treatment[{i}]"),
                        format!(
                            "treatment[{i}] must be a treatment definition (an object), got {}",
                            type_name(item)
                        ),
                    ));
                }
            }
        }
        "replicates" => {
            let ok = value.as_u64().filter(|n| (1..=MAX_REPLICATES).contains(n));
            if ok.is_none() {
                return Err(ApiError::invalid(
                    key,
                    format!(
                        "replicates must be an integer from 1 to {MAX_REPLICATES}, got {}",
                        shown(value)
                    ),
                ));
            }
        }
        "order" => {
            if !value.is_string() {
                return Err(want("a string (randomised, blocked or listed)"));
            }
        }
        "seed" => {
            if value.as_u64().is_none() {
                return Err(ApiError::invalid(
                    key,
                    format!(
                        "seed must be an integer from 0 to {}, got {}",
                        u64::MAX,
                        shown(value)
                    ),
                ));
            }
        }
        "factorial" | "procedure" | "metadata" => {
            if !value.is_object() {
                return Err(want("an object"));
            }
        }
        other => {
            return Err(ApiError::invalid(
                other,
                format!(
                    "unknown key `{other}` (known: {}, twin, toml)",
                    DESIGN_KEYS.join(", ")
                ),
            ))
        }
    }
    Ok(())
}

fn type_name(v: &Value) -> &'static str {
    match v {
        Value::Null => "null",
        Value::Bool(_) => "a boolean",
        Value::Number(_) => "a number",
        Value::String(_) => "a string",
        Value::Array(_) => "a list",
        Value::Object(_) => "an object",
    }
}

/// A value for an error message: numbers as written, anything else by its type.
fn shown(v: &Value) -> String {
    match v {
        Value::Number(n) => n.to_string(),
        other => type_name(other).to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn field_of(body: &str) -> Option<String> {
        match CampaignStart::from_json(body.as_bytes()) {
            Ok(_) => None,
            Err(e) => Some(e.field().unwrap_or("<none>").to_string()),
        }
    }

    #[test]
    fn empty_bodies_are_the_study_design() {
        for body in ["", "  \n", "{}"] {
            let s = CampaignStart::from_json(body.as_bytes()).unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(s.design, CampaignDesign::Keys(Map::new()), "{body:?}");
            assert!(!s.twin);
        }
    }

    #[test]
    fn a_full_design_passes_through_unchanged() {
        let body = r#"{"name": "freq-x-amp", "replicates": 10, "order": "blocked", "seed": 7,
            "treatments": ["58.33Hz/1.2mm", "no-vibration"],
            "factorial": {"speeds_rpm": [1750, 3500], "amplitudes_mm": [0.2, 1.2]},
            "treatment": [{"name": "40Hz/0.5mm", "frequency_hz": 40, "amplitude_mm": 0.5}],
            "procedure": {"settle_s": 120}, "metadata": {"operator": "A. Tech"}, "twin": true}"#;
        let s = CampaignStart::from_json(body.as_bytes()).unwrap_or_else(|e| panic!("{e}"));
        assert!(s.twin);
        let CampaignDesign::Keys(map) = s.design else {
            panic!("not keys")
        };
        assert_eq!(map.len(), 9);
        assert_eq!(map["procedure"]["settle_s"], 120);
        assert!(!map.contains_key("twin"));
    }

    #[test]
    fn toml_bodies_carry_the_text() {
        let s = CampaignStart::from_json(br#"{"toml": "replicates = 3\n", "twin": false}"#)
            .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(s.design, CampaignDesign::Toml("replicates = 3\n".into()));
        assert_eq!(
            field_of(r#"{"toml": "x = 1", "name": "a"}"#).as_deref(),
            Some("name")
        );
        assert_eq!(field_of(r#"{"toml": 3}"#).as_deref(), Some("toml"));
        assert_eq!(field_of(r#"{"toml": " "}"#).as_deref(), Some("toml"));
    }

    #[test]
    fn replicates_must_be_1_to_1000() {
        for ok in ["1", "20", "1000"] {
            assert_eq!(
                field_of(&format!(r#"{{"replicates": {ok}}}"#)),
                None,
                "{ok}"
            );
        }
        for bad in ["0", "1001", "-1", "2.5", "\"20\"", "null", "1e3"] {
            assert_eq!(
                field_of(&format!(r#"{{"replicates": {bad}}}"#)).as_deref(),
                Some("replicates"),
                "{bad}"
            );
        }
    }

    #[test]
    fn each_bad_value_names_its_field() {
        let cases = [
            (r#"{"name": 5}"#, "name"),
            (r#"{"name": ""}"#, "name"),
            (r#"{"name": "a\u0007b"}"#, "name"),
            (r#"{"treatments": "no-vibration"}"#, "treatments"),
            (r#"{"treatments": []}"#, "treatments"),
            (r#"{"treatments": ["a", 3]}"#, "treatments[1]"),
            (r#"{"treatments": ["a", "b", ""]}"#, "treatments[2]"),
            (r#"{"treatment": [{"name": "x"}, 1]}"#, "treatment[1]"),
            (r#"{"order": 1}"#, "order"),
            (r#"{"seed": -3}"#, "seed"),
            (r#"{"seed": 18446744073709551616}"#, "seed"),
            (r#"{"procedure": []}"#, "procedure"),
            (r#"{"metadata": "x"}"#, "metadata"),
            (r#"{"factorial": null}"#, "factorial"),
            (r#"{"twin": "yes"}"#, "twin"),
            (r#"{"replicate": 3}"#, "replicate"),
        ];
        for (body, field) in cases {
            assert_eq!(field_of(body).as_deref(), Some(field), "{body}");
        }
        let long = format!(r#"{{"name": "{}"}}"#, "n".repeat(MAX_NAME_CHARS + 1));
        assert_eq!(field_of(&long).as_deref(), Some("name"));
    }

    #[test]
    fn bodies_that_are_not_objects_are_bad_requests_without_a_field() {
        for body in ["[1]", "3", "\"x\"", "{", "{\"a\":}", "null"] {
            let e = CampaignStart::from_json(body.as_bytes()).err();
            let e = e.unwrap_or_else(|| panic!("{body} accepted"));
            assert_eq!(e.kind(), crate::ErrorKind::Invalid, "{body}");
            assert_eq!(e.field(), None, "{body}");
        }
    }
}
