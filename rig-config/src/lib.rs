//! rigd's configuration: the TOML schema, its validation, treatments and campaign designs.
//!
//! # Layout
//! - [`treatment`]: treatments (speed, frequency, amplitude, tolerance); the study's three.
//! - [`campaign`]: campaign designs in TOML, validation, run-order planning.
//! - [`rng`]: the workspace's one seedable PRNG (run orders, simulations).
//! - [`twin`]: the `[twin]` section: the DEM twin's materials and contact coefficients.
#![forbid(unsafe_code)]

pub mod campaign;
pub mod devices;
pub mod rng;
pub mod treatment;
pub mod twin;

pub use devices::DevicesConfig;

/// One line for a TOML error in `text`: where (line and column), which key (its dotted path,
/// from the table it is in) and what is wrong; a duplicate key names both places,
/// ``line 3, column 1: duplicate key `devices.motor.ramp_s` (first set on line 2)``.
pub fn toml_error_line(e: &toml::de::Error, text: &str) -> String {
    let message = e.message().trim().replace('\n', " ");
    let Some(span) = e.span() else {
        return message;
    };
    let at = span.start.min(text.len());
    let before = &text[..at];
    let line = before.matches('\n').count() + 1;
    let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    let line_start = before.rfind('\n').map_or(0, |i| i + 1);
    let whole_line = text[line_start..].split('\n').next().unwrap_or("").trim();
    let header = |l: &str| -> Option<String> {
        let l = l.trim();
        let inner = l
            .strip_prefix("[[")
            .and_then(|r| r.split("]]").next())
            .or_else(|| l.strip_prefix('[').and_then(|r| r.split(']').next()))?;
        Some(inner.trim().to_string())
    };
    let key_of = |l: &str| -> Option<String> {
        let (k, _) = l.split_once('=')?;
        let k = k.trim().trim_matches('"');
        (!k.is_empty() && !k.starts_with('#')).then(|| k.to_string())
    };
    // The table the line is in: the last header above it.
    let table = before[..line_start]
        .lines()
        .rev()
        .find_map(header)
        .unwrap_or_default();
    let dotted = |k: &str| {
        if table.is_empty() {
            k.to_string()
        } else {
            format!("{table}.{k}")
        }
    };
    if message == "duplicate key" {
        // A table header twice, or a key twice in one table: find the first one.
        if let Some(h) = header(whole_line) {
            let first = before[..line_start]
                .lines()
                .position(|l| header(l).as_deref() == Some(h.as_str()));
            return match first {
                Some(i) => format!(
                    "line {line}, column {column}: duplicate table [{h}] (first on line {})",
                    i + 1
                ),
                None => format!("line {line}, column {column}: duplicate table [{h}]"),
            };
        }
        if let Some(k) = key_of(whole_line) {
            let mut current = String::new();
            let mut first = None;
            for (i, l) in before[..line_start].lines().enumerate() {
                if let Some(h) = header(l) {
                    current = h;
                } else if current == table && key_of(l).as_deref() == Some(k.as_str()) {
                    first = Some(i + 1);
                    break;
                }
            }
            return match first {
                Some(n) => format!(
                    "line {line}, column {column}: duplicate key `{}` (first set on line {n})",
                    dotted(&k)
                ),
                None => format!(
                    "line {line}, column {column}: duplicate key `{}`",
                    dotted(&k)
                ),
            };
        }
    }
    match key_of(whole_line) {
        Some(k) => format!(
            "line {line}, column {column}: key `{}`: {message}",
            dotted(&k)
        ),
        None if !table.is_empty() => {
            format!("line {line}, column {column}: in [{table}]: {message}")
        }
        None => format!("line {line}, column {column}: {message}"),
    }
}

/// An error reading the rig configuration: one line naming the file or device.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ConfigError {
    /// The file could not be read.
    #[error("config {path}: {source}")]
    Read {
        /// The file.
        path: String,
        /// Why.
        source: std::io::Error,
    },
    /// The TOML does not parse or has unknown keys.
    #[error("config {path}: {message}")]
    Toml {
        /// The file (or `<text>`).
        path: String,
        /// The parser's message, with line and column.
        message: String,
    },
    /// A device section is wrong.
    #[error("config {path}: {source}")]
    Device {
        /// The file (or `<text>`).
        path: String,
        /// What is wrong.
        source: devices::DeviceConfigError,
    },
}

/// The hardware part of rigd's configuration (the `[devices]` tables; other tables are read by
/// their own parsers and ignored here).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RigConfig {
    /// The devices.
    pub devices: DevicesConfig,
}

#[derive(Debug, Default, serde::Deserialize)]
struct RawRigConfig {
    #[serde(default)]
    devices: devices::RawDevices,
}

impl RigConfig {
    /// Parse TOML text; `origin` names it in errors.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, ConfigError> {
        let raw: RawRigConfig = toml::from_str(text).map_err(|e| ConfigError::Toml {
            path: origin.to_string(),
            message: toml_error_line(&e, text),
        })?;
        let devices = raw.devices.check().map_err(|source| ConfigError::Device {
            path: origin.to_string(),
            source,
        })?;
        Ok(Self { devices })
    }

    /// Read and parse a TOML file.
    pub fn load(path: &std::path::Path) -> Result<Self, ConfigError> {
        let shown = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: shown.clone(),
            source,
        })?;
        Self::from_toml_str(&text, &shown)
    }
}

#[cfg(test)]
mod toml_error_tests {
    use super::*;

    fn error(text: &str) -> String {
        RigConfig::from_toml_str(text, "rig.toml")
            .unwrap_err()
            .to_string()
    }

    #[test]
    fn a_duplicate_key_names_the_file_the_key_and_both_lines() {
        let e = error("[devices.motor]\nramp_s = 1.0\nduty_max = 0.9\nramp_s = 2.0\n");
        assert_eq!(
            e,
            "config rig.toml: line 4, column 1: duplicate key `devices.motor.ramp_s` (first set on line 2)"
        );
        let e = error("[devices.motor]\nramp_s = 1.0\n[devices.balance]\n[devices.motor]\n");
        assert_eq!(
            e,
            "config rig.toml: line 4, column 10: duplicate table [devices.motor] (first on line 1)"
        );
    }

    #[test]
    fn a_wrong_value_names_the_key_and_its_table() {
        let e = error("[devices.motor]\nramp_s = \"fast\"\n");
        assert!(
            e.starts_with("config rig.toml: line 2, column 10: key `devices.motor.ramp_s`: "),
            "{e}"
        );
        assert!(!e.contains('\n'), "{e}");
        let e = error("[devices.motor]\nramp = 1.0\n");
        assert!(
            e.contains("line 2") && e.contains("`devices.motor.ramp`"),
            "{e}"
        );
    }
}

#[cfg(test)]
mod device_config_tests {
    use super::*;
    use devices::*;

    #[test]
    fn empty_config_is_all_sim() {
        let c = RigConfig::from_toml_str("", "t").unwrap();
        assert_eq!(c.devices.motor.backend, MotorBackend::Sim);
        assert_eq!(c.devices.accelerometer.backend, AccelBackend::Sim);
    }

    #[test]
    fn rpi_pwm_pin_maps_to_channel() {
        let c = RigConfig::from_toml_str(
            "[devices.motor]\nbackend = \"rpi-pwm\"\npin = 13\nduty_max = 0.9\n",
            "t",
        )
        .unwrap();
        match c.devices.motor.backend {
            MotorBackend::RpiPwm { channel, gpio, .. } => assert_eq!((channel, gpio), (1, 13)),
            other => panic!("{other:?}"),
        }
        assert_eq!(c.devices.motor.duty_max, 0.9);
    }

    #[test]
    fn bad_backend_and_pin_name_the_device() {
        let e = RigConfig::from_toml_str("[devices.motor]\nbackend = \"pwm\"\n", "rig.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("devices.motor") && e.contains("\"pwm\"") && e.contains("rpi-pwm"),
            "{e}"
        );
        let e = RigConfig::from_toml_str(
            "[devices.motor]\nbackend = \"rpi-pwm\"\npin = 5\n",
            "rig.toml",
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("devices.motor") && e.contains("GPIO 5"), "{e}");
        let e = RigConfig::from_toml_str("[devices.balance]\nbackend = \"mt-sics\"\n", "rig.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("devices.balance") && e.contains("port"), "{e}");
        let e = RigConfig::from_toml_str("[devices.motor]\nbackend = \"mcu\"\n", "rig.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("devices.mcu"), "{e}");
    }

    #[test]
    fn speed_table_must_increase() {
        let e = RigConfig::from_toml_str(
            "[devices.motor]\nbackend = \"sim\"\nspeed_table = [[0.5, 100.0], [0.4, 200.0]]\n",
            "t",
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("speed_table"), "{e}");
    }
}
