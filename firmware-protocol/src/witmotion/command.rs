//! WitMotion `FF AA reg lo hi` commands: the typed encoder the host uses and the streaming
//! decoder an emulator uses to read what the host sent.
//!
//! Every command is five bytes: the two-byte header `FF AA`, the register address, then the
//! 16-bit value little-endian. There is no checksum and no reply framing: a register read is
//! answered by a `55 71` frame (see [`super::RegisterReply`]); writes are not answered at all.
//!
//! Writes to configuration registers only take effect after [`Command::Unlock`] and survive a
//! power cycle only after [`Command::Save`]. A typical configure sequence is therefore
//! `Unlock, SetRate(Rate::Hz200), SetBandwidth(Bandwidth::Hz256), Save`, then
//! `ReadRegister(reg::RATE)` and `ReadRegister(reg::BANDWIDTH)` to check.

/// First byte of every command.
pub const COMMAND_HEADER_0: u8 = 0xFF;
/// Second byte of every command.
pub const COMMAND_HEADER_1: u8 = 0xAA;
/// Length of every command on the wire.
pub const COMMAND_LEN: usize = 5;

/// Register addresses of the WT9011DCL-BT50 that rigd uses.
pub mod reg {
    /// Save configuration (write 0 to save, 1 to restore factory settings).
    pub const SAVE: u8 = 0x00;
    /// Calibration mode switch (`CALSW`): 0 normal, 1 accelerometer, 7 magnetometer.
    pub const CALIBRATION: u8 = 0x01;
    /// Output rate code (see [`super::Rate`]).
    pub const RATE: u8 = 0x03;
    /// Digital low-pass bandwidth code (see [`super::Bandwidth`]).
    pub const BANDWIDTH: u8 = 0x1F;
    /// Read-register request: the value is the register to read.
    pub const READ: u8 = 0x27;
    /// Firmware version, first word.
    pub const FIRMWARE_0: u8 = 0x2E;
    /// Firmware version, second word.
    pub const FIRMWARE_1: u8 = 0x2F;
    /// Magnetic field x (raw counts).
    pub const MAG_X: u8 = 0x3A;
    /// Magnetic field y (raw counts).
    pub const MAG_Y: u8 = 0x3B;
    /// Magnetic field z (raw counts).
    pub const MAG_Z: u8 = 0x3C;
    /// Temperature in hundredths of a degree Celsius.
    pub const TEMPERATURE: u8 = 0x40;
    /// Battery voltage in hundredths of a volt (BLE units).
    pub const BATTERY: u8 = 0x64;
    /// Unlock key register: write `0xB588` to allow configuration writes.
    pub const UNLOCK: u8 = 0x69;
}

/// Value written to [`reg::UNLOCK`] to unlock configuration writes (`FF AA 69 88 B5`).
pub const UNLOCK_KEY: u16 = 0xB588;
/// `CALSW` value: normal operation (ends any calibration).
pub const CALSW_NORMAL: u16 = 0x00;
/// `CALSW` value: accelerometer calibration (sensor lying still and level).
pub const CALSW_ACCELEROMETER: u16 = 0x01;
/// `CALSW` value: magnetometer calibration (rotate the sensor about all axes).
pub const CALSW_MAGNETOMETER: u16 = 0x07;

/// Output rate, as written to [`reg::RATE`].
///
/// Only the codes rigd uses are typed; any other code is still reachable with
/// [`Command::Write`]. Note: code `0x0A` is listed as a rate in one datasheet, but real
/// WT9011DCL-BT50 units measured at about 100 Hz with it; use [`Rate::Hz200`] (`0x0B`) for 200 Hz.
/// Real units run 0.5–1 % under the nominal rate, so always measure the true rate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Rate {
    /// `0x06`: 10 Hz, the factory default.
    Hz10,
    /// `0x08`: 50 Hz.
    Hz50,
    /// `0x09`: 100 Hz.
    Hz100,
    /// `0x0B`: 200 Hz.
    Hz200,
}

impl Rate {
    /// Every typed rate, slowest first.
    pub const ALL: [Rate; 4] = [Rate::Hz10, Rate::Hz50, Rate::Hz100, Rate::Hz200];

    /// The register code.
    pub fn code(self) -> u8 {
        match self {
            Rate::Hz10 => 0x06,
            Rate::Hz50 => 0x08,
            Rate::Hz100 => 0x09,
            Rate::Hz200 => 0x0B,
        }
    }

    /// The rate for a register code; `None` for codes not typed here (including `0x0A`).
    pub fn from_code(code: u16) -> Option<Self> {
        Some(match code {
            0x06 => Rate::Hz10,
            0x08 => Rate::Hz50,
            0x09 => Rate::Hz100,
            0x0B => Rate::Hz200,
            _ => return None,
        })
    }

    /// Nominal output rate in hertz.
    pub fn nominal_hz(self) -> f64 {
        match self {
            Rate::Hz10 => 10.0,
            Rate::Hz50 => 50.0,
            Rate::Hz100 => 100.0,
            Rate::Hz200 => 200.0,
        }
    }

    /// The typed rate whose nominal value is exactly `hz`.
    pub fn from_hz(hz: u32) -> Option<Self> {
        Self::ALL
            .into_iter()
            .find(|r| r.nominal_hz() == f64::from(hz))
    }
}

/// Digital low-pass filter bandwidth, as written to [`reg::BANDWIDTH`].
///
/// A 20 Hz bandwidth (often the default) attenuates a 58 Hz vibration heavily: rigd sets
/// [`Bandwidth::Hz256`] and reads it back.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Bandwidth {
    /// `0x00`: 256 Hz.
    Hz256,
    /// `0x01`: 188 Hz.
    Hz188,
    /// `0x02`: 98 Hz.
    Hz98,
    /// `0x03`: 42 Hz.
    Hz42,
    /// `0x04`: 20 Hz (often the default).
    Hz20,
    /// `0x05`: 10 Hz.
    Hz10,
    /// `0x06`: 5 Hz.
    Hz5,
}

impl Bandwidth {
    /// Every bandwidth, widest first (in code order).
    pub const ALL: [Bandwidth; 7] = [
        Bandwidth::Hz256,
        Bandwidth::Hz188,
        Bandwidth::Hz98,
        Bandwidth::Hz42,
        Bandwidth::Hz20,
        Bandwidth::Hz10,
        Bandwidth::Hz5,
    ];

    /// The register code.
    pub fn code(self) -> u8 {
        match self {
            Bandwidth::Hz256 => 0x00,
            Bandwidth::Hz188 => 0x01,
            Bandwidth::Hz98 => 0x02,
            Bandwidth::Hz42 => 0x03,
            Bandwidth::Hz20 => 0x04,
            Bandwidth::Hz10 => 0x05,
            Bandwidth::Hz5 => 0x06,
        }
    }

    /// The bandwidth for a register code; `None` above `0x06`.
    pub fn from_code(code: u16) -> Option<Self> {
        Self::ALL.get(usize::from(code)).copied()
    }

    /// Bandwidth in hertz.
    pub fn hz(self) -> u16 {
        match self {
            Bandwidth::Hz256 => 256,
            Bandwidth::Hz188 => 188,
            Bandwidth::Hz98 => 98,
            Bandwidth::Hz42 => 42,
            Bandwidth::Hz20 => 20,
            Bandwidth::Hz10 => 10,
            Bandwidth::Hz5 => 5,
        }
    }

    /// The bandwidth of exactly `hz` hertz.
    pub fn from_hz(hz: u16) -> Option<Self> {
        Self::ALL.into_iter().find(|b| b.hz() == hz)
    }
}

/// One `FF AA reg lo hi` command.
///
/// [`Command::decode`] returns the most specific variant for the bytes, so
/// `Command::decode(&c.encode()) == Some(c.canonical())` for every command, and
/// `Command::decode(b).map(|c| c.encode()) == Some(*b)` for every 5 bytes starting `FF AA`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Command {
    /// `FF AA 69 88 B5`: allow configuration writes.
    Unlock,
    /// `FF AA 00 00 00`: save the configuration.
    Save,
    /// `FF AA 27 RR 00`: ask for a `55 71` reply starting at register `RR`.
    ReadRegister(u8),
    /// `FF AA 03 RR 00`: set the output rate.
    SetRate(Rate),
    /// `FF AA 1F BB 00`: set the low-pass bandwidth.
    SetBandwidth(Bandwidth),
    /// `FF AA 01 01 00`: start accelerometer calibration (sensor still and level).
    AccelCalibrationStart,
    /// `FF AA 01 07 00`: start magnetometer calibration.
    MagCalibrationStart,
    /// `FF AA 01 00 00`: end either calibration (back to normal operation).
    CalibrationStop,
    /// Any register write not covered above.
    Write {
        /// Register address.
        register: u8,
        /// 16-bit value, sent little-endian.
        value: u16,
    },
}

impl Command {
    /// Stop accelerometer calibration: the same bytes as [`Command::CalibrationStop`].
    pub const ACCEL_CALIBRATION_STOP: Command = Command::CalibrationStop;
    /// Stop magnetometer calibration: the same bytes as [`Command::CalibrationStop`].
    pub const MAG_CALIBRATION_STOP: Command = Command::CalibrationStop;

    /// The register this command writes.
    pub fn register(&self) -> u8 {
        match *self {
            Command::Unlock => reg::UNLOCK,
            Command::Save => reg::SAVE,
            Command::ReadRegister(_) => reg::READ,
            Command::SetRate(_) => reg::RATE,
            Command::SetBandwidth(_) => reg::BANDWIDTH,
            Command::AccelCalibrationStart
            | Command::MagCalibrationStart
            | Command::CalibrationStop => reg::CALIBRATION,
            Command::Write { register, .. } => register,
        }
    }

    /// The 16-bit value this command writes.
    pub fn value(&self) -> u16 {
        match *self {
            Command::Unlock => UNLOCK_KEY,
            Command::Save => 0,
            Command::ReadRegister(r) => u16::from(r),
            Command::SetRate(rate) => u16::from(rate.code()),
            Command::SetBandwidth(bw) => u16::from(bw.code()),
            Command::AccelCalibrationStart => CALSW_ACCELEROMETER,
            Command::MagCalibrationStart => CALSW_MAGNETOMETER,
            Command::CalibrationStop => CALSW_NORMAL,
            Command::Write { value, .. } => value,
        }
    }

    /// The five bytes on the wire.
    pub fn encode(&self) -> [u8; COMMAND_LEN] {
        let [lo, hi] = self.value().to_le_bytes();
        [COMMAND_HEADER_0, COMMAND_HEADER_1, self.register(), lo, hi]
    }

    /// The most specific command for a register and value.
    pub fn from_register_value(register: u8, value: u16) -> Self {
        match (register, value) {
            (reg::UNLOCK, UNLOCK_KEY) => Command::Unlock,
            (reg::SAVE, 0) => Command::Save,
            (reg::READ, v) if v <= 0xFF => Command::ReadRegister(v as u8),
            (reg::RATE, v) => match Rate::from_code(v) {
                Some(rate) => Command::SetRate(rate),
                None => Command::Write { register, value },
            },
            (reg::BANDWIDTH, v) => match Bandwidth::from_code(v) {
                Some(bw) => Command::SetBandwidth(bw),
                None => Command::Write { register, value },
            },
            (reg::CALIBRATION, CALSW_ACCELEROMETER) => Command::AccelCalibrationStart,
            (reg::CALIBRATION, CALSW_MAGNETOMETER) => Command::MagCalibrationStart,
            (reg::CALIBRATION, CALSW_NORMAL) => Command::CalibrationStop,
            _ => Command::Write { register, value },
        }
    }

    /// Decode five bytes; `None` unless they start with `FF AA`.
    pub fn decode(bytes: &[u8; COMMAND_LEN]) -> Option<Self> {
        if bytes[0] != COMMAND_HEADER_0 || bytes[1] != COMMAND_HEADER_1 {
            return None;
        }
        Some(Self::from_register_value(
            bytes[2],
            u16::from_le_bytes([bytes[3], bytes[4]]),
        ))
    }

    /// The variant [`Command::decode`] gives for this command's bytes (e.g. a
    /// `Write { register: 0x03, value: 0x0B }` is `SetRate(Rate::Hz200)`).
    pub fn canonical(&self) -> Self {
        Self::from_register_value(self.register(), self.value())
    }
}

/// Counters of a [`CommandDecoder`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct CommandStats {
    /// Bytes taken in.
    pub bytes_in: u64,
    /// Commands decoded.
    pub commands: u64,
    /// Bytes thrown away while looking for `FF AA`.
    pub discarded_bytes: u64,
}

/// Streaming decoder of `FF AA` commands, for emulators: takes chunks of any size, skips
/// garbage up to the next `FF AA`, never allocates, consumes every byte it is given.
///
/// The result does not depend on how the stream is split into chunks.
#[derive(Debug, Clone, Default)]
pub struct CommandDecoder {
    buf: [u8; COMMAND_LEN],
    len: usize,
    stats: CommandStats,
}

impl CommandDecoder {
    /// A decoder with nothing buffered.
    pub fn new() -> Self {
        Self::default()
    }

    /// Counters so far.
    pub fn stats(&self) -> CommandStats {
        self.stats
    }

    /// Bytes held back waiting for the rest of a command.
    pub fn pending(&self) -> &[u8] {
        &self.buf[..self.len]
    }

    /// Throw away a partial command, counting it as discarded.
    pub fn reset(&mut self) {
        self.stats.discarded_bytes += self.len as u64;
        self.len = 0;
    }

    /// Decode `chunk`, calling `on_command` for each complete command in order.
    pub fn push(&mut self, chunk: &[u8], mut on_command: impl FnMut(Command)) {
        self.stats.bytes_in += chunk.len() as u64;
        for &b in chunk {
            match self.len {
                0 => {
                    if b == COMMAND_HEADER_0 {
                        self.buf[0] = b;
                        self.len = 1;
                    } else {
                        self.stats.discarded_bytes += 1;
                    }
                }
                1 => {
                    if b == COMMAND_HEADER_1 {
                        self.buf[1] = b;
                        self.len = 2;
                    } else if b == COMMAND_HEADER_0 {
                        // The earlier FF was garbage; this one may start a command.
                        self.stats.discarded_bytes += 1;
                    } else {
                        self.stats.discarded_bytes += 2;
                        self.len = 0;
                    }
                }
                n => {
                    self.buf[n] = b;
                    self.len = n + 1;
                    if self.len == COMMAND_LEN {
                        self.len = 0;
                        if let Some(cmd) = Command::decode(&self.buf) {
                            self.stats.commands += 1;
                            on_command(cmd);
                        }
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn documented_byte_sequences() {
        assert_eq!(Command::Unlock.encode(), [0xFF, 0xAA, 0x69, 0x88, 0xB5]);
        assert_eq!(Command::Save.encode(), [0xFF, 0xAA, 0x00, 0x00, 0x00]);
        assert_eq!(
            Command::ReadRegister(reg::TEMPERATURE).encode(),
            [0xFF, 0xAA, 0x27, 0x40, 0x00]
        );
        assert_eq!(
            Command::SetRate(Rate::Hz200).encode(),
            [0xFF, 0xAA, 0x03, 0x0B, 0x00]
        );
        assert_eq!(
            Command::SetRate(Rate::Hz10).encode(),
            [0xFF, 0xAA, 0x03, 0x06, 0x00]
        );
        assert_eq!(
            Command::SetBandwidth(Bandwidth::Hz256).encode(),
            [0xFF, 0xAA, 0x1F, 0x00, 0x00]
        );
        assert_eq!(
            Command::SetBandwidth(Bandwidth::Hz5).encode(),
            [0xFF, 0xAA, 0x1F, 0x06, 0x00]
        );
        assert_eq!(
            Command::AccelCalibrationStart.encode(),
            [0xFF, 0xAA, 0x01, 0x01, 0x00]
        );
        assert_eq!(
            Command::MagCalibrationStart.encode(),
            [0xFF, 0xAA, 0x01, 0x07, 0x00]
        );
        assert_eq!(
            Command::MAG_CALIBRATION_STOP.encode(),
            [0xFF, 0xAA, 0x01, 0x00, 0x00]
        );
        assert_eq!(
            Command::Write {
                register: 0x04,
                value: 0x0102
            }
            .encode(),
            [0xFF, 0xAA, 0x04, 0x02, 0x01]
        );
    }

    #[test]
    fn rate_and_bandwidth_tables() {
        let codes: [u8; 4] = Rate::ALL.map(Rate::code);
        assert_eq!(codes, [0x06, 0x08, 0x09, 0x0B]);
        assert_eq!(
            Rate::from_code(0x0A),
            None,
            "0x0A is not 200 Hz on real units"
        );
        assert_eq!(Rate::from_hz(200), Some(Rate::Hz200));
        assert_eq!(Rate::from_hz(125), None);
        for r in Rate::ALL {
            assert_eq!(Rate::from_code(u16::from(r.code())), Some(r));
        }
        let hz = Bandwidth::ALL.map(Bandwidth::hz);
        assert_eq!(hz, [256, 188, 98, 42, 20, 10, 5]);
        for (k, b) in Bandwidth::ALL.into_iter().enumerate() {
            assert_eq!(usize::from(b.code()), k);
            assert_eq!(Bandwidth::from_hz(b.hz()), Some(b));
        }
        assert_eq!(Bandwidth::from_code(7), None);
    }

    #[test]
    fn non_canonical_writes_decode_to_typed_commands() {
        let w = Command::Write {
            register: reg::RATE,
            value: 0x0B,
        };
        assert_eq!(w.canonical(), Command::SetRate(Rate::Hz200));
        assert_eq!(
            Command::decode(&w.encode()),
            Some(Command::SetRate(Rate::Hz200))
        );
        // Rate 0x0A stays a raw write; a read with a high byte too.
        let odd = [0xFF, 0xAA, 0x03, 0x0A, 0x00];
        assert_eq!(
            Command::decode(&odd),
            Some(Command::Write {
                register: 0x03,
                value: 0x0A
            })
        );
        let read_hi = [0xFF, 0xAA, 0x27, 0x40, 0x01];
        assert_eq!(
            Command::decode(&read_hi),
            Some(Command::Write {
                register: 0x27,
                value: 0x0140
            })
        );
        assert_eq!(Command::decode(&[0xFF, 0xAB, 0, 0, 0]), None);
    }

    #[test]
    fn decoder_resyncs_after_garbage_and_split_reads() {
        let unlock = Command::Unlock.encode();
        let rate = Command::SetRate(Rate::Hz200).encode();
        // garbage: 00 FF FF 12 FF, then unlock, then AA, then rate
        let mut bytes = [0u8; 5 + 5 + 1 + 5];
        bytes[..5].copy_from_slice(&[0x00, 0xFF, 0xFF, 0x12, 0xFF]);
        bytes[5..10].copy_from_slice(&unlock);
        bytes[10] = 0xAA;
        bytes[11..16].copy_from_slice(&rate);
        for split in 0..=bytes.len() {
            let mut dec = CommandDecoder::new();
            let mut got = [None; 4];
            let mut n = 0;
            let mut sink = |c| {
                got[n] = Some(c);
                n += 1;
            };
            dec.push(&bytes[..split], &mut sink);
            dec.push(&bytes[split..], &mut sink);
            assert_eq!(n, 2, "split {split}");
            assert_eq!(got[0], Some(Command::Unlock));
            assert_eq!(got[1], Some(Command::SetRate(Rate::Hz200)));
            assert_eq!(dec.stats().discarded_bytes, 6);
            assert_eq!(dec.stats().commands, 2);
            assert!(dec.pending().is_empty());
        }
    }

    #[test]
    fn ff_ff_aa_starts_at_the_second_ff() {
        let mut dec = CommandDecoder::new();
        let mut got = None;
        dec.push(&[0xFF, 0xFF, 0xAA, 0x00, 0x00, 0x00], |c| got = Some(c));
        assert_eq!(got, Some(Command::Save));
        assert_eq!(dec.stats().discarded_bytes, 1);
    }
}
