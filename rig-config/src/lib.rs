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
            message: e.to_string().trim().replace('\n', " "),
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
