//! A Sensirion SHT4x behind the driver's [`I2cBus`] trait: answers the measure command at its
//! address with a CRC-checked 6-byte frame of a programmable temperature and humidity, NACKs
//! other addresses, and can corrupt a CRC or never finish a conversion.

use crate::devices::environment::{sensirion_crc8, I2cBus, SHT4X_MEASURE_HIGH, SHT4X_SOFT_RESET};
use std::sync::{Arc, Mutex};

/// The emulated chip's state; change it while the driver runs.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Sht4xState {
    /// Air temperature, °C.
    pub temperature_c: f64,
    /// Relative humidity, %.
    pub rh_percent: f64,
    /// Flip a bit of the humidity CRC.
    pub corrupt_crc: bool,
    /// NACK every read (the conversion never ends).
    pub never_ready: bool,
    /// Command bytes received.
    pub commands: Vec<u8>,
}

/// The chip at one address on an emulated bus.
#[derive(Debug, Clone)]
pub struct Sht4xChip {
    address: u16,
    state: Arc<Mutex<Sht4xState>>,
    pending: Option<[u8; 6]>,
}

impl Sht4xChip {
    /// A chip at `address` with `state`.
    pub fn new(address: u16, state: Arc<Mutex<Sht4xState>>) -> Self {
        Self {
            address,
            state,
            pending: None,
        }
    }
}

fn ticks(v: f64) -> [u8; 2] {
    (v.clamp(0.0, 65535.0).round() as u16).to_be_bytes()
}

impl I2cBus for Sht4xChip {
    fn write(&mut self, address: u16, bytes: &[u8]) -> Result<(), String> {
        if address != self.address {
            return Err("NACK (no device at the address)".into());
        }
        let mut s = self.state.lock().map_err(|_| "emulator poisoned")?;
        s.commands.extend_from_slice(bytes);
        match bytes {
            [SHT4X_MEASURE_HIGH] => {
                let t = ticks((s.temperature_c + 45.0) * 65535.0 / 175.0);
                let rh = ticks((s.rh_percent + 6.0) * 65535.0 / 125.0);
                let mut f = [
                    t[0],
                    t[1],
                    sensirion_crc8(&t),
                    rh[0],
                    rh[1],
                    sensirion_crc8(&rh),
                ];
                if s.corrupt_crc {
                    f[5] ^= 0x01;
                }
                self.pending = Some(f);
                Ok(())
            }
            [SHT4X_SOFT_RESET] => {
                self.pending = None;
                Ok(())
            }
            _ => Err("NACK (unknown command)".into()),
        }
    }

    fn read(&mut self, address: u16, buf: &mut [u8]) -> Result<(), String> {
        if address != self.address {
            return Err("NACK (no device at the address)".into());
        }
        let never_ready = self
            .state
            .lock()
            .map_err(|_| "emulator poisoned")?
            .never_ready;
        match self.pending {
            Some(f) if !never_ready && buf.len() == 6 => {
                buf.copy_from_slice(&f);
                self.pending = None;
                Ok(())
            }
            _ => Err("NACK (no measurement ready)".into()),
        }
    }
}
