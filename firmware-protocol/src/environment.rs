//! Lab environment sensors: air temperature and relative humidity for the run record.
//!
//! # Layout
//! - [`vaisala`]: the `SEND` reply lines of a Vaisala HMP/HMT probe on a serial line.
//! - [`sht4x`]: the Sensirion SHT4x's I2C commands and its CRC-checked measurement frame.

pub mod sht4x;
pub mod vaisala;

/// One reading of the lab conditions.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EnvironmentReading {
    /// Air temperature, °C.
    pub temperature_c: f64,
    /// Relative humidity, %.
    pub rh_percent: f64,
}
