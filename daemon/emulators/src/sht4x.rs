//! A Sensirion SHT4x on an emulated embedded-hal [`I2c`] bus: answers the measure command at its
//! address with a CRC-checked 6-byte frame (`firmware_protocol::environment::sht4x`) of a
//! programmable temperature and humidity, NACKs other addresses, and can corrupt a CRC or never
//! finish a conversion (NACKing the read, as the chip does while it converts).

use embedded_hal::i2c::{ErrorKind, ErrorType, I2c, NoAcknowledgeSource, Operation};
use firmware_protocol::environment::sht4x;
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
    address: u8,
    state: Arc<Mutex<Sht4xState>>,
    pending: Option<[u8; 6]>,
}

impl Sht4xChip {
    /// A chip at `address` with `state`.
    pub fn new(address: u8, state: Arc<Mutex<Sht4xState>>) -> Self {
        Self {
            address,
            state,
            pending: None,
        }
    }
}

/// A bus error with embedded-hal's kind.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BusError(pub ErrorKind);

impl embedded_hal::i2c::Error for BusError {
    fn kind(&self) -> ErrorKind {
        self.0
    }
}

impl ErrorType for Sht4xChip {
    type Error = BusError;
}

impl Sht4xChip {
    fn write(&mut self, s: &mut Sht4xState, bytes: &[u8]) -> Result<(), BusError> {
        s.commands.extend_from_slice(bytes);
        match bytes {
            [sht4x::MEASURE_HIGH] => {
                let mut f = sht4x::encode(s.temperature_c, s.rh_percent);
                if s.corrupt_crc {
                    f[5] ^= 0x01;
                }
                self.pending = Some(f);
                Ok(())
            }
            [sht4x::SOFT_RESET] => {
                self.pending = None;
                Ok(())
            }
            _ => Err(BusError(ErrorKind::NoAcknowledge(
                NoAcknowledgeSource::Data,
            ))),
        }
    }

    fn read(&mut self, s: &Sht4xState, buf: &mut [u8]) -> Result<(), BusError> {
        match self.pending {
            Some(f) if !s.never_ready && buf.len() == 6 => {
                buf.copy_from_slice(&f);
                self.pending = None;
                Ok(())
            }
            // Converting (or nothing asked): the chip NACKs its address on a read.
            _ => Err(BusError(ErrorKind::NoAcknowledge(
                NoAcknowledgeSource::Address,
            ))),
        }
    }
}

impl I2c for Sht4xChip {
    fn transaction(
        &mut self,
        address: u8,
        operations: &mut [Operation<'_>],
    ) -> Result<(), BusError> {
        if address != self.address {
            return Err(BusError(ErrorKind::NoAcknowledge(
                NoAcknowledgeSource::Address,
            )));
        }
        let state = Arc::clone(&self.state);
        let mut s = state.lock().map_err(|_| BusError(ErrorKind::Other))?;
        for op in operations {
            match op {
                Operation::Write(bytes) => self.write(&mut s, bytes)?,
                Operation::Read(buf) => self.read(&s, buf)?,
            }
        }
        Ok(())
    }
}
