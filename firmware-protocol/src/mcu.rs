//! The rig-MCU message set: rigd (host) ↔ a bench microcontroller that owns the vibration
//! motor's PWM and the load-cell ADC.
//!
//! This module owns the messages ([`HostToMcu`], [`McuToHost`]), their framing ([`encode`],
//! [`decode_frame`], the streaming [`FrameDecoder`]) and a reference model of the MCU's side of
//! the contract ([`McuModel`]) that emulators and firmware authors can follow or test against.
//!
//! # Framing
//! Each message is serialised with postcard, then a CRC-16 (CRC-16/IBM-3740, also called
//! CCITT-FALSE: poly 0x1021, init 0xFFFF; check value 0x29B1) of those bytes is appended
//! little-endian, then the whole is COBS-encoded and followed by one `0x00` delimiter:
//!
//! ```text
//! COBS( postcard(message) ++ crc16_le(postcard(message)) ) ++ [0x00]
//! ```
//!
//! A frame is at most [`MAX_FRAME_LEN`] bytes with its delimiter. A receiver resynchronises at
//! every `0x00`; frames with bad COBS, a bad CRC, an unknown message or more than
//! [`FRAME_BUFFER_LEN`] bytes are dropped and counted ([`FrameStats`]). Either side may send a
//! lone `0x00` at any time (e.g. at connect) to flush a partial frame at the receiver.
//!
//! # Contract (version [`PROTOCOL_VERSION`])
//! - **Hello.** After opening the port the host sends `Hello { protocol_version }`; the MCU
//!   answers `Version`. If the versions differ the MCU also sends
//!   `Fault { kind: ProtocolMismatch }` and refuses every non-zero `SetDuty` until a matching
//!   `Hello`. The host must refuse to run against an MCU of another version. `GetVersion`
//!   returns `Version` at any time.
//! - **Heartbeat.** The host sends `Heartbeat { seq }` every [`HEARTBEAT_INTERVAL_MS`] (100 ms)
//!   for as long as the motor may run. The MCU stops the motor (duty 0) when no valid heartbeat
//!   frame has arrived for [`HEARTBEAT_TIMEOUT_MS`] (500 ms), latches `watchdog_tripped` and
//!   sends `Fault { kind: WatchdogExpired }`. Only `Heartbeat` feeds the watchdog; other messages
//!   do not. A `SetDuty` with non-zero duty is accepted only while the last heartbeat is at most
//!   500 ms old (so send a `Heartbeat` first); otherwise it is refused with
//!   `Fault { kind: WatchdogExpired, seq }`. This is what stops the motor when rigd is killed
//!   with SIGKILL or the host loses power.
//! - **Sequence numbers.** Every `SetDuty`, `Stop` and `Heartbeat` carries the host's `seq`
//!   (incremented per message, wrapping). The MCU answers each accepted one with `Ack { seq }`
//!   and each refused one with `Fault { kind, seq: Some(seq) }`. A host that sees no `Ack` for
//!   3 heartbeats in a row should treat the MCU as lost.
//! - **Duty.** `duty_permille` is 0..=[`MAX_DUTY_PERMILLE`] (0 = off, 1000 = always on).
//!   Larger values are refused with `Fault { kind: DutyOutOfRange }` and change nothing.
//! - **Stop.** `Stop` sets duty 0 at once, clears the `watchdog_tripped` latch and is always
//!   accepted. It is idempotent.
//! - **Load cell.** The MCU streams `LoadCellSample { seq, raw_counts, t_us }` at the ADC's rate
//!   (HX711: 10 or 80 samples/s) from power-up: `seq` counts samples (gaps mean lost samples),
//!   `raw_counts` is the signed 24-bit reading sign-extended, `t_us` the MCU's monotonic clock
//!   in microseconds. Calibration (factor, tare) is the host's job.
//! - **Status.** `GetStatus` returns `Status { duty_permille, watchdog_tripped }`; the MCU also
//!   sends it once a second unasked.
//! - **Compatibility.** New messages may be added at the end of either enum in a later version;
//!   a receiver counts the ones it does not know as `bad_message` and carries on.

use core::marker::PhantomData;
use serde::{de::DeserializeOwned, Deserialize, Serialize};

/// Version of this message set; sent in `Hello` and `Version`.
pub const PROTOCOL_VERSION: u16 = 1;
/// The MCU stops the motor when no heartbeat arrived for this long.
pub const HEARTBEAT_TIMEOUT_MS: u32 = 500;
/// How often the host sends `Heartbeat`.
pub const HEARTBEAT_INTERVAL_MS: u32 = 100;
/// Full duty, in permille.
pub const MAX_DUTY_PERMILLE: u16 = 1000;
/// Largest postcard encoding of any message in this version.
pub const MAX_MESSAGE_LEN: usize = 32;
/// Length of the CRC appended to each message.
pub const CRC_LEN: usize = 2;
/// Largest COBS-encoded frame body (message + CRC) in this version, without the delimiter.
pub const MAX_ENCODED_LEN: usize = MAX_MESSAGE_LEN + CRC_LEN + 1;
/// Largest frame on the wire, delimiter included.
pub const MAX_FRAME_LEN: usize = MAX_ENCODED_LEN + 1;
/// Frame delimiter.
pub const DELIMITER: u8 = 0x00;
/// Longest frame body a [`FrameDecoder`] buffers (room for later, larger messages); longer
/// frames are counted as overlong and dropped.
pub const FRAME_BUFFER_LEN: usize = 64;

/// The CRC used by the framing: CRC-16/IBM-3740 (CCITT-FALSE).
pub const CRC16: crc::Crc<u16> = crc::Crc::<u16>::new(&crc::CRC_16_IBM_3740);

/// Messages from rigd to the MCU.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum HostToMcu {
    /// Open a session: the host's protocol version. Answered with `Version`.
    Hello {
        /// [`PROTOCOL_VERSION`] of the host.
        protocol_version: u16,
    },
    /// Ask for `Version`.
    GetVersion,
    /// Set the motor PWM duty. Answered with `Ack` or `Fault`.
    SetDuty {
        /// Host sequence number.
        seq: u32,
        /// Duty in permille, 0..=1000.
        duty_permille: u16,
    },
    /// Keep the motor allowed to run (every 100 ms). Answered with `Ack`.
    Heartbeat {
        /// Host sequence number.
        seq: u32,
    },
    /// Stop the motor now and clear the watchdog latch. Answered with `Ack`.
    Stop {
        /// Host sequence number.
        seq: u32,
    },
    /// Ask for `Status`.
    GetStatus,
}

/// What went wrong on the MCU.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum FaultKind {
    /// No heartbeat for 500 ms: the motor was stopped (or a `SetDuty` was refused).
    WatchdogExpired,
    /// `SetDuty` above 1000 permille.
    DutyOutOfRange,
    /// The host's `Hello` named another protocol version, or no `Hello` was received yet.
    ProtocolMismatch,
    /// The load-cell ADC did not become ready in time.
    LoadCellTimeout,
    /// The motor driver reported overcurrent; the motor was stopped.
    Overcurrent,
    /// The MCU received frames it could not decode (count since the last report).
    BadFrames(u16),
    /// A firmware-specific code.
    Other(u8),
}

/// Messages from the MCU to rigd.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum McuToHost {
    /// A host message with this `seq` was accepted.
    Ack {
        /// The host's sequence number.
        seq: u32,
    },
    /// One load-cell conversion.
    LoadCellSample {
        /// Sample counter (gaps are lost samples).
        seq: u32,
        /// Signed ADC reading (24-bit, sign-extended).
        raw_counts: i32,
        /// MCU monotonic time of the conversion, microseconds.
        t_us: u64,
    },
    /// Something went wrong.
    Fault {
        /// What.
        kind: FaultKind,
        /// The host message it refuses, if any.
        seq: Option<u32>,
    },
    /// Current state.
    Status {
        /// Duty now applied, permille.
        duty_permille: u16,
        /// The watchdog stopped the motor since the last `Stop` / `Hello`.
        watchdog_tripped: bool,
    },
    /// Protocol and firmware version.
    Version {
        /// [`PROTOCOL_VERSION`] of the MCU.
        protocol_version: u16,
        /// Firmware version, major.
        firmware_major: u8,
        /// Firmware version, minor.
        firmware_minor: u8,
        /// Firmware version, patch.
        firmware_patch: u8,
    },
}

/// Why a frame could not be built or read.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    /// Serialising the message failed or it exceeds [`MAX_MESSAGE_LEN`].
    #[error("mcu frame: message does not serialise into {MAX_MESSAGE_LEN} bytes")]
    MessageTooLarge,
    /// The frame body is not valid COBS.
    #[error("mcu frame: invalid COBS encoding")]
    BadCobs,
    /// Too short to hold a message and its CRC.
    #[error("mcu frame: {len} bytes after COBS decoding, too short for message and CRC")]
    TooShort {
        /// Decoded length.
        len: usize,
    },
    /// The CRC does not match.
    #[error("mcu frame: CRC mismatch (frame says 0x{received:04X}, computed 0x{computed:04X})")]
    BadCrc {
        /// CRC in the frame.
        received: u16,
        /// CRC of the payload.
        computed: u16,
    },
    /// The CRC is right but the bytes are not a message of this version.
    #[error("mcu frame: CRC correct but not a known message (newer protocol version?)")]
    BadMessage,
    /// The frame exceeded [`FRAME_BUFFER_LEN`] bytes before its delimiter.
    #[error("mcu frame: longer than {FRAME_BUFFER_LEN} bytes before the delimiter")]
    Overlong,
}

/// One encoded frame, delimiter included.
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct Frame {
    bytes: [u8; MAX_FRAME_LEN],
    len: u8,
}

impl Frame {
    /// The bytes to write to the port.
    pub fn as_bytes(&self) -> &[u8] {
        &self.bytes[..usize::from(self.len)]
    }
}

impl core::fmt::Debug for Frame {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "Frame(")?;
        for b in self.as_bytes() {
            write!(f, "{b:02x}")?;
        }
        write!(f, ")")
    }
}

/// Frame a message: postcard, CRC-16 appended, COBS, delimiter.
pub fn encode<T: Serialize>(message: &T) -> Result<Frame, FrameError> {
    let mut raw = [0u8; MAX_MESSAGE_LEN + CRC_LEN];
    let used = postcard::to_slice(message, &mut raw[..MAX_MESSAGE_LEN])
        .map_err(|_| FrameError::MessageTooLarge)?
        .len();
    let crc = CRC16.checksum(&raw[..used]);
    raw[used..used + CRC_LEN].copy_from_slice(&crc.to_le_bytes());
    let mut bytes = [0u8; MAX_FRAME_LEN];
    let n = cobs::try_encode(&raw[..used + CRC_LEN], &mut bytes[..MAX_ENCODED_LEN])
        .map_err(|_| FrameError::MessageTooLarge)?;
    bytes[n] = DELIMITER;
    Ok(Frame {
        bytes,
        len: (n + 1) as u8,
    })
}

/// Decode one frame body (COBS bytes without the delimiter), in place.
pub fn decode_frame<T: DeserializeOwned>(body: &mut [u8]) -> Result<T, FrameError> {
    if body.contains(&DELIMITER) {
        return Err(FrameError::BadCobs);
    }
    let report = cobs::decode_in_place_report(body).map_err(|_| FrameError::BadCobs)?;
    let decoded = body.get(..report.dst_used).ok_or(FrameError::BadCobs)?;
    if decoded.len() < CRC_LEN + 1 {
        return Err(FrameError::TooShort { len: decoded.len() });
    }
    let (payload, crc_bytes) = decoded.split_at(decoded.len() - CRC_LEN);
    let received = u16::from_le_bytes([crc_bytes[0], crc_bytes[1]]);
    let computed = CRC16.checksum(payload);
    if received != computed {
        return Err(FrameError::BadCrc { received, computed });
    }
    match postcard::take_from_bytes::<T>(payload) {
        Ok((msg, [])) => Ok(msg),
        _ => Err(FrameError::BadMessage),
    }
}

/// Counters of a [`FrameDecoder`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct FrameStats {
    /// Bytes taken in.
    pub bytes_in: u64,
    /// Messages decoded.
    pub frames: u64,
    /// Frames with invalid COBS (or too short to hold a CRC).
    pub bad_cobs: u64,
    /// Frames whose CRC did not match.
    pub bad_crc: u64,
    /// Frames with a correct CRC that are not a known message.
    pub bad_message: u64,
    /// Frames longer than [`FRAME_BUFFER_LEN`], dropped.
    pub overlong: u64,
    /// Delimiters with nothing before them (flushes), ignored.
    pub empty: u64,
}

impl FrameStats {
    /// Frames dropped for any reason.
    pub fn dropped(&self) -> u64 {
        self.bad_cobs + self.bad_crc + self.bad_message + self.overlong
    }
}

/// Streaming frame decoder with a fixed buffer: chunks of any size in, one callback per frame
/// out (`Ok(message)` or the reason it was dropped). Resynchronises at every `0x00`; the
/// result does not depend on how the stream is split.
#[derive(Debug, Clone)]
pub struct FrameDecoder<T> {
    buf: [u8; FRAME_BUFFER_LEN],
    len: usize,
    overlong: bool,
    stats: FrameStats,
    _message: PhantomData<fn() -> T>,
}

impl<T: DeserializeOwned> Default for FrameDecoder<T> {
    fn default() -> Self {
        Self::new()
    }
}

impl<T: DeserializeOwned> FrameDecoder<T> {
    /// A decoder with nothing buffered.
    pub fn new() -> Self {
        Self {
            buf: [0; FRAME_BUFFER_LEN],
            len: 0,
            overlong: false,
            stats: FrameStats::default(),
            _message: PhantomData,
        }
    }

    /// Counters so far.
    pub fn stats(&self) -> FrameStats {
        self.stats
    }

    /// Bytes of a frame still waiting for its delimiter.
    pub fn pending_len(&self) -> usize {
        self.len
    }

    /// Drop a partial frame (e.g. after the port was reopened).
    pub fn reset(&mut self) {
        self.len = 0;
        self.overlong = false;
    }

    /// Decode `chunk`, calling `on_frame` for each frame that ends in it.
    pub fn push(&mut self, chunk: &[u8], mut on_frame: impl FnMut(Result<T, FrameError>)) {
        self.stats.bytes_in += chunk.len() as u64;
        let mut rest = chunk;
        while !rest.is_empty() {
            let end = rest.iter().position(|&b| b == DELIMITER);
            let body = match end {
                Some(i) => &rest[..i],
                None => rest,
            };
            rest = match end {
                Some(i) => &rest[i + 1..],
                None => &[],
            };
            if !self.overlong {
                if self.len + body.len() > FRAME_BUFFER_LEN {
                    self.overlong = true;
                    self.len = 0;
                } else {
                    self.buf[self.len..self.len + body.len()].copy_from_slice(body);
                    self.len += body.len();
                }
            }
            if end.is_none() {
                break;
            }
            let result = if self.overlong {
                Some(Err(FrameError::Overlong))
            } else if self.len == 0 {
                self.stats.empty += 1;
                None
            } else {
                Some(decode_frame::<T>(&mut self.buf[..self.len]))
            };
            self.len = 0;
            self.overlong = false;
            if let Some(result) = result {
                match &result {
                    Ok(_) => self.stats.frames += 1,
                    Err(FrameError::BadCobs | FrameError::TooShort { .. }) => {
                        self.stats.bad_cobs += 1
                    }
                    Err(FrameError::BadCrc { .. }) => self.stats.bad_crc += 1,
                    Err(FrameError::BadMessage | FrameError::MessageTooLarge) => {
                        self.stats.bad_message += 1
                    }
                    Err(FrameError::Overlong) => self.stats.overlong += 1,
                }
                on_frame(result);
            }
        }
    }
}

/// A firmware version triple.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct FirmwareVersion {
    /// Major.
    pub major: u8,
    /// Minor.
    pub minor: u8,
    /// Patch.
    pub patch: u8,
}

/// Reference model of the MCU's side of the contract (sans-IO, time passed in).
///
/// Feed it every decoded host message with [`McuModel::handle`] and call [`McuModel::tick`]
/// often (at least every 10 ms); apply [`McuModel::duty_permille`] to the PWM. Replies go to
/// the `out` callback. Streaming `LoadCellSample` and the unasked once-a-second `Status`
/// ([`McuModel::status`]) are left to the firmware's main loop.
#[derive(Debug, Clone)]
pub struct McuModel {
    firmware: FirmwareVersion,
    duty_permille: u16,
    last_heartbeat_us: Option<u64>,
    watchdog_tripped: bool,
    session_ok: bool,
}

impl McuModel {
    /// Power-up state: motor off, no session, no heartbeat yet.
    pub fn new(firmware: FirmwareVersion) -> Self {
        Self {
            firmware,
            duty_permille: 0,
            last_heartbeat_us: None,
            watchdog_tripped: false,
            session_ok: false,
        }
    }

    /// Duty to apply now, permille.
    pub fn duty_permille(&self) -> u16 {
        self.duty_permille
    }

    /// Has the watchdog stopped the motor since the last `Stop` / `Hello`?
    pub fn watchdog_tripped(&self) -> bool {
        self.watchdog_tripped
    }

    /// The `Status` message for the current state.
    pub fn status(&self) -> McuToHost {
        McuToHost::Status {
            duty_permille: self.duty_permille,
            watchdog_tripped: self.watchdog_tripped,
        }
    }

    fn version(&self) -> McuToHost {
        McuToHost::Version {
            protocol_version: PROTOCOL_VERSION,
            firmware_major: self.firmware.major,
            firmware_minor: self.firmware.minor,
            firmware_patch: self.firmware.patch,
        }
    }

    fn heartbeat_fresh(&self, now_us: u64) -> bool {
        self.last_heartbeat_us
            .is_some_and(|t| now_us.saturating_sub(t) <= u64::from(HEARTBEAT_TIMEOUT_MS) * 1000)
    }

    /// Handle one host message received at `now_us` (MCU clock, microseconds).
    pub fn handle(&mut self, message: &HostToMcu, now_us: u64, mut out: impl FnMut(McuToHost)) {
        self.tick(now_us, &mut out);
        match *message {
            HostToMcu::Hello { protocol_version } => {
                self.session_ok = protocol_version == PROTOCOL_VERSION;
                self.watchdog_tripped = false;
                out(self.version());
                if !self.session_ok {
                    self.duty_permille = 0;
                    out(McuToHost::Fault {
                        kind: FaultKind::ProtocolMismatch,
                        seq: None,
                    });
                }
            }
            HostToMcu::GetVersion => out(self.version()),
            HostToMcu::GetStatus => out(self.status()),
            HostToMcu::Heartbeat { seq } => {
                self.last_heartbeat_us = Some(now_us);
                out(McuToHost::Ack { seq });
            }
            HostToMcu::Stop { seq } => {
                self.duty_permille = 0;
                self.watchdog_tripped = false;
                out(McuToHost::Ack { seq });
            }
            HostToMcu::SetDuty { seq, duty_permille } => {
                let refuse = if duty_permille > MAX_DUTY_PERMILLE {
                    Some(FaultKind::DutyOutOfRange)
                } else if duty_permille == 0 {
                    None
                } else if !self.session_ok {
                    Some(FaultKind::ProtocolMismatch)
                } else if !self.heartbeat_fresh(now_us) {
                    Some(FaultKind::WatchdogExpired)
                } else {
                    None
                };
                match refuse {
                    Some(kind) => out(McuToHost::Fault {
                        kind,
                        seq: Some(seq),
                    }),
                    None => {
                        self.duty_permille = duty_permille;
                        out(McuToHost::Ack { seq });
                    }
                }
            }
        }
    }

    /// Advance time: stops the motor when the heartbeat is older than 500 ms.
    pub fn tick(&mut self, now_us: u64, mut out: impl FnMut(McuToHost)) {
        if self.duty_permille > 0 && !self.heartbeat_fresh(now_us) {
            self.duty_permille = 0;
            self.watchdog_tripped = true;
            out(McuToHost::Fault {
                kind: FaultKind::WatchdogExpired,
                seq: None,
            });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn roundtrip<T: Serialize + DeserializeOwned + PartialEq + core::fmt::Debug>(m: T) {
        let frame = encode(&m).unwrap();
        let bytes = frame.as_bytes();
        assert_eq!(bytes.last(), Some(&0));
        assert!(!bytes[..bytes.len() - 1].contains(&0));
        let mut body = [0u8; MAX_FRAME_LEN];
        body[..bytes.len() - 1].copy_from_slice(&bytes[..bytes.len() - 1]);
        assert_eq!(decode_frame::<T>(&mut body[..bytes.len() - 1]), Ok(m));
    }

    #[test]
    fn crc_is_ccitt_false() {
        assert_eq!(CRC16.checksum(b"123456789"), 0x29B1);
    }

    #[test]
    fn largest_messages_fit() {
        roundtrip(McuToHost::LoadCellSample {
            seq: u32::MAX,
            raw_counts: i32::MIN,
            t_us: u64::MAX,
        });
        roundtrip(McuToHost::Fault {
            kind: FaultKind::BadFrames(u16::MAX),
            seq: Some(u32::MAX),
        });
        roundtrip(McuToHost::Version {
            protocol_version: u16::MAX,
            firmware_major: 255,
            firmware_minor: 255,
            firmware_patch: 255,
        });
        roundtrip(HostToMcu::SetDuty {
            seq: u32::MAX,
            duty_permille: u16::MAX,
        });
    }

    #[test]
    fn known_frame_bytes() {
        // Heartbeat{seq: 1}: postcard [03 01], CRC over it, COBS.
        let f = encode(&HostToMcu::Heartbeat { seq: 1 }).unwrap();
        let crc = CRC16.checksum(&[0x03, 0x01]).to_le_bytes();
        let mut raw = [0x03, 0x01, crc[0], crc[1]];
        let mut expect = [0u8; 8];
        let n = cobs::encode(&raw, &mut expect);
        assert_eq!(&f.as_bytes()[..n], &expect[..n]);
        assert_eq!(f.as_bytes().len(), n + 1);
        // Flip one payload bit: CRC error.
        raw[1] ^= 0x04;
        let mut bad = [0u8; 8];
        let n = cobs::encode(&raw, &mut bad);
        assert!(matches!(
            decode_frame::<HostToMcu>(&mut bad[..n]),
            Err(FrameError::BadCrc { .. })
        ));
    }

    #[test]
    fn decoder_counts_every_kind_of_bad_frame() {
        let good = encode(&McuToHost::Ack { seq: 7 }).unwrap();
        let mut stream = [0u8; 256];
        let mut n = 0;
        let mut put = |b: &[u8]| {
            stream[n..n + b.len()].copy_from_slice(b);
            n += b.len();
        };
        put(&[0x00]); // flush
        put(&[0x05, 0x01, 0x00]); // bad COBS (code runs past the end)
        let mut corrupt = good;
        corrupt.bytes[2] ^= 0x10;
        put(corrupt.as_bytes()); // bad CRC (or bad COBS if the flip hit a code byte)
        put(&[0x11; 70]);
        put(&[0x00]); // overlong
        put(good.as_bytes());
        // A valid CRC over bytes that are not a message: discriminant 0x7F.
        let crc = CRC16.checksum(&[0x7F]).to_le_bytes();
        let mut unk = [0u8; 8];
        let k = cobs::encode(&[0x7F, crc[0], crc[1]], &mut unk);
        put(&unk[..k]);
        put(&[0x00]);
        let total = n;
        for split in [0, 1, 5, 17, 60, 90, total] {
            let mut dec = FrameDecoder::<McuToHost>::new();
            let mut oks = 0;
            let mut errs = 0;
            let mut sink = |r: Result<McuToHost, FrameError>| match r {
                Ok(m) => {
                    assert_eq!(m, McuToHost::Ack { seq: 7 });
                    oks += 1
                }
                Err(_) => errs += 1,
            };
            dec.push(&stream[..split], &mut sink);
            dec.push(&stream[split..total], &mut sink);
            let st = dec.stats();
            assert_eq!(oks, 1, "split {split}");
            assert_eq!(errs, 4, "split {split}");
            assert_eq!(st.overlong, 1);
            assert_eq!(st.bad_message, 1);
            assert_eq!(st.bad_cobs + st.bad_crc, 2);
            assert_eq!(st.empty, 1);
            assert_eq!(st.frames, 1);
            assert_eq!(dec.pending_len(), 0);
        }
    }

    #[test]
    fn watchdog_stops_the_motor_after_500_ms() {
        let mut mcu = McuModel::new(FirmwareVersion::default());
        let mut out = [None; 4];
        let mut k = 0;
        let mut sink = |m| {
            out[k % 4] = Some(m);
            k += 1;
        };
        mcu.handle(
            &HostToMcu::Hello {
                protocol_version: PROTOCOL_VERSION,
            },
            0,
            &mut sink,
        );
        // Without a heartbeat, SetDuty is refused.
        mcu.handle(
            &HostToMcu::SetDuty {
                seq: 1,
                duty_permille: 500,
            },
            1_000,
            &mut sink,
        );
        assert_eq!(mcu.duty_permille(), 0);
        mcu.handle(&HostToMcu::Heartbeat { seq: 2 }, 2_000, &mut sink);
        mcu.handle(
            &HostToMcu::SetDuty {
                seq: 3,
                duty_permille: 500,
            },
            3_000,
            &mut sink,
        );
        assert_eq!(mcu.duty_permille(), 500);
        // Heartbeats every 100 ms keep it running.
        for i in 0..10u32 {
            let t = 100_000 * u64::from(i + 1);
            mcu.handle(&HostToMcu::Heartbeat { seq: 4 + i }, t, &mut sink);
        }
        mcu.tick(1_000_000 + 500_000, &mut sink);
        assert_eq!(mcu.duty_permille(), 500, "exactly 500 ms is still fresh");
        assert!(!mcu.watchdog_tripped());
        mcu.tick(1_000_000 + 500_001, &mut sink);
        assert_eq!(mcu.duty_permille(), 0);
        assert!(mcu.watchdog_tripped());
        assert_eq!(
            mcu.status(),
            McuToHost::Status {
                duty_permille: 0,
                watchdog_tripped: true
            }
        );
        mcu.handle(&HostToMcu::Stop { seq: 99 }, 1_600_000, &mut sink);
        assert!(!mcu.watchdog_tripped());
    }

    #[test]
    fn duty_range_and_version_mismatch_are_refused() {
        let mut mcu = McuModel::new(FirmwareVersion::default());
        let mut last = None;
        mcu.handle(
            &HostToMcu::Hello {
                protocol_version: PROTOCOL_VERSION + 1,
            },
            0,
            |m| last = Some(m),
        );
        assert_eq!(
            last,
            Some(McuToHost::Fault {
                kind: FaultKind::ProtocolMismatch,
                seq: None
            })
        );
        mcu.handle(&HostToMcu::Heartbeat { seq: 1 }, 10, |_| {});
        mcu.handle(
            &HostToMcu::SetDuty {
                seq: 2,
                duty_permille: 100,
            },
            20,
            |m| last = Some(m),
        );
        assert_eq!(
            last,
            Some(McuToHost::Fault {
                kind: FaultKind::ProtocolMismatch,
                seq: Some(2)
            })
        );
        mcu.handle(
            &HostToMcu::Hello {
                protocol_version: PROTOCOL_VERSION,
            },
            30,
            |_| {},
        );
        mcu.handle(
            &HostToMcu::SetDuty {
                seq: 3,
                duty_permille: 1001,
            },
            40,
            |m| last = Some(m),
        );
        assert_eq!(
            last,
            Some(McuToHost::Fault {
                kind: FaultKind::DutyOutOfRange,
                seq: Some(3)
            })
        );
        assert_eq!(mcu.duty_permille(), 0);
    }
}
