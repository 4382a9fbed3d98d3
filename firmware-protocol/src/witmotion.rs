//! WitMotion WT9011DCL-BT50 wire format: frames the sensor sends and the decoder that finds them.
//!
//! Two frame families exist:
//!
//! * the 20-byte family the WT9011DCL-BT50 speaks over BLE and serial: `55 61` stream frames (nine
//!   little-endian `i16`: acceleration, angular rate, angles; no checksum) and `55 71` register
//!   replies (start register, then four `i16`);
//! * the classic 11-byte WIT frames `55 50`..`55 5A` (four `i16`, last byte the low byte of the sum
//!   of the first ten) that other models, and some firmware over UART, send.
//!
//! [`StreamDecoder`] takes byte chunks of any size (a BLE notification of 1–4 frames, a serial
//! read split anywhere), resynchronises after garbage, tells the families apart and counts what
//! it had to discard. It never allocates and consumes every byte it is given.
//!
//! The host's side of the conversation, the `FF AA` commands, is in [`command`] (re-exported
//! here): a typed encoder, and a streaming decoder for emulators. [`RegisterReply`] has helpers
//! that interpret the `55 71` answers to register reads (temperature, battery, rate, bandwidth,
//! firmware, magnetometer).

pub mod command;

pub use command::{reg, Bandwidth, Command, CommandDecoder, CommandStats, Rate};

/// Full scale of the accelerometer, in g (the range is fixed on this sensor).
pub const ACC_FULL_SCALE_G: f64 = 16.0;
/// Full scale of the gyroscope, in degrees per second.
pub const GYRO_FULL_SCALE_DPS: f64 = 2000.0;
/// Full scale of the angle outputs, in degrees.
pub const ANGLE_FULL_SCALE_DEG: f64 = 180.0;
/// Standard gravity used to turn g into m/s².
pub const STANDARD_GRAVITY_MS2: f64 = 9.806_65;

/// First byte of every frame.
pub const HEADER: u8 = 0x55;
/// Second byte of a 20-byte stream frame.
pub const KIND_STREAM: u8 = 0x61;
/// Second byte of a 20-byte register reply.
pub const KIND_REGISTER: u8 = 0x71;
/// Length of the 20-byte family.
pub const LONG_FRAME_LEN: usize = 20;
/// Length of the classic 11-byte family.
pub const CLASSIC_FRAME_LEN: usize = 11;

#[inline]
fn le_i16(bytes: &[u8], at: usize) -> i16 {
    i16::from_le_bytes([bytes[at], bytes[at + 1]])
}

#[inline]
fn scale(raw: i16, full_scale: f64) -> f64 {
    f64::from(raw) / 32768.0 * full_scale
}

/// A `55 61` stream frame: raw counts as sent.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct StreamFrame {
    /// Acceleration x, y, z in counts (32768 counts = 16 g).
    pub acc_raw: [i16; 3],
    /// Angular rate x, y, z in counts (32768 counts = 2000 °/s).
    pub gyro_raw: [i16; 3],
    /// Roll, pitch, yaw in counts (32768 counts = 180°).
    pub angle_raw: [i16; 3],
}

impl StreamFrame {
    /// Acceleration in g.
    pub fn acc_g(&self) -> [f64; 3] {
        self.acc_raw.map(|r| scale(r, ACC_FULL_SCALE_G))
    }
    /// Acceleration in m/s².
    pub fn acc_ms2(&self) -> [f64; 3] {
        self.acc_g().map(|g| g * STANDARD_GRAVITY_MS2)
    }
    /// Angular rate in °/s.
    pub fn gyro_dps(&self) -> [f64; 3] {
        self.gyro_raw.map(|r| scale(r, GYRO_FULL_SCALE_DPS))
    }
    /// Roll, pitch, yaw in degrees.
    pub fn angle_deg(&self) -> [f64; 3] {
        self.angle_raw.map(|r| scale(r, ANGLE_FULL_SCALE_DEG))
    }
    /// Per axis: is the acceleration at the converter's limit (saturated at ±16 g)?
    pub fn acc_clipped(&self) -> [bool; 3] {
        self.acc_raw.map(is_saturated)
    }
    /// Build a frame from physical values, saturating at the i16 limits as the sensor does.
    pub fn from_physical(acc_g: [f64; 3], gyro_dps: [f64; 3], angle_deg: [f64; 3]) -> Self {
        Self {
            acc_raw: acc_g.map(|v| to_counts(v, ACC_FULL_SCALE_G)),
            gyro_raw: gyro_dps.map(|v| to_counts(v, GYRO_FULL_SCALE_DPS)),
            angle_raw: angle_deg.map(|v| to_counts(v, ANGLE_FULL_SCALE_DEG)),
        }
    }
    /// The frame's 20 bytes on the wire.
    pub fn encode(&self) -> [u8; LONG_FRAME_LEN] {
        let mut out = [0u8; LONG_FRAME_LEN];
        out[0] = HEADER;
        out[1] = KIND_STREAM;
        let words = self
            .acc_raw
            .iter()
            .chain(self.gyro_raw.iter())
            .chain(self.angle_raw.iter());
        for (k, w) in words.enumerate() {
            out[2 + 2 * k..4 + 2 * k].copy_from_slice(&w.to_le_bytes());
        }
        out
    }
    fn decode(bytes: &[u8]) -> Self {
        let w = |k: usize| le_i16(bytes, 2 + 2 * k);
        Self {
            acc_raw: [w(0), w(1), w(2)],
            gyro_raw: [w(3), w(4), w(5)],
            angle_raw: [w(6), w(7), w(8)],
        }
    }
}

/// Is a raw count at the converter's limit?
#[inline]
pub fn is_saturated(raw: i16) -> bool {
    raw == i16::MAX || raw == i16::MIN
}

/// Physical value to counts, saturating; NaN maps to 0.
pub fn to_counts(value: f64, full_scale: f64) -> i16 {
    let scaled = value / full_scale * 32768.0;
    if scaled.is_nan() {
        0
    } else if scaled >= f64::from(i16::MAX) {
        i16::MAX
    } else if scaled <= f64::from(i16::MIN) {
        i16::MIN
    } else {
        // Round half away from zero; `as` truncates toward zero (core has no `f64::round`).
        let rounded = if scaled >= 0.0 {
            scaled + 0.5
        } else {
            scaled - 0.5
        };
        rounded as i16
    }
}

/// A `55 71` register reply: four consecutive registers starting at `start_register`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RegisterReply {
    /// The first register reported.
    pub start_register: u16,
    /// Values of registers `start_register`..`start_register + 4`.
    pub values: [i16; 4],
}

impl RegisterReply {
    /// The frame's 20 bytes on the wire (bytes 12–19 are unspecified; sent as zero).
    pub fn encode(&self) -> [u8; LONG_FRAME_LEN] {
        let mut out = [0u8; LONG_FRAME_LEN];
        out[0] = HEADER;
        out[1] = KIND_REGISTER;
        out[2..4].copy_from_slice(&self.start_register.to_le_bytes());
        for (k, v) in self.values.iter().enumerate() {
            out[4 + 2 * k..6 + 2 * k].copy_from_slice(&v.to_le_bytes());
        }
        out
    }
    fn decode(bytes: &[u8]) -> Self {
        Self {
            start_register: u16::from_le_bytes([bytes[2], bytes[3]]),
            values: [
                le_i16(bytes, 4),
                le_i16(bytes, 6),
                le_i16(bytes, 8),
                le_i16(bytes, 10),
            ],
        }
    }
    /// The value of `register`, if this reply covers it.
    pub fn value_of(&self, register: u16) -> Option<i16> {
        let offset = register.checked_sub(self.start_register)?;
        self.values.get(usize::from(offset)).copied()
    }

    /// The unsigned value of `register` (the same 16 bits), if this reply covers it.
    pub fn unsigned_value_of(&self, register: u16) -> Option<u16> {
        self.value_of(register).map(|v| v as u16)
    }

    /// A reply to `ReadRegister(register)` as the sensor would send it: `values` start at
    /// `register`.
    pub fn new(register: u8, values: [i16; 4]) -> Self {
        Self {
            start_register: u16::from(register),
            values,
        }
    }

    /// Temperature in °C ([`reg::TEMPERATURE`], hundredths of a degree), if covered.
    pub fn temperature_c(&self) -> Option<f64> {
        self.value_of(u16::from(reg::TEMPERATURE))
            .map(|v| f64::from(v) / 100.0)
    }

    /// Battery voltage in volts ([`reg::BATTERY`], hundredths of a volt), if covered.
    pub fn battery_v(&self) -> Option<f64> {
        self.unsigned_value_of(u16::from(reg::BATTERY))
            .map(|v| f64::from(v) / 100.0)
    }

    /// The raw output-rate code ([`reg::RATE`]), if covered.
    pub fn rate_code(&self) -> Option<u16> {
        self.unsigned_value_of(u16::from(reg::RATE))
    }

    /// The output rate, if covered and one of the typed codes (see [`Rate`]).
    pub fn rate(&self) -> Option<Rate> {
        self.rate_code().and_then(Rate::from_code)
    }

    /// The raw bandwidth code ([`reg::BANDWIDTH`]), if covered.
    pub fn bandwidth_code(&self) -> Option<u16> {
        self.unsigned_value_of(u16::from(reg::BANDWIDTH))
    }

    /// The low-pass bandwidth, if covered and a known code.
    pub fn bandwidth(&self) -> Option<Bandwidth> {
        self.bandwidth_code().and_then(Bandwidth::from_code)
    }

    /// The two firmware words ([`reg::FIRMWARE_0`], [`reg::FIRMWARE_1`]), if both are covered.
    pub fn firmware_words(&self) -> Option<[u16; 2]> {
        Some([
            self.unsigned_value_of(u16::from(reg::FIRMWARE_0))?,
            self.unsigned_value_of(u16::from(reg::FIRMWARE_1))?,
        ])
    }

    /// The firmware version as one number (second word high, first word low), if covered.
    pub fn firmware_version(&self) -> Option<u32> {
        self.firmware_words()
            .map(|[lo, hi]| u32::from(hi) << 16 | u32::from(lo))
    }

    /// Raw magnetic field x, y, z ([`reg::MAG_X`]..=[`reg::MAG_Z`]), if all three are covered.
    pub fn magnetometer_raw(&self) -> Option<[i16; 3]> {
        Some([
            self.value_of(u16::from(reg::MAG_X))?,
            self.value_of(u16::from(reg::MAG_Y))?,
            self.value_of(u16::from(reg::MAG_Z))?,
        ])
    }
}

/// What a classic 11-byte frame carries (its second byte).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ClassicKind {
    /// `0x50`: date and time.
    Time,
    /// `0x51`: acceleration x, y, z (16 g full scale) and temperature (/100 °C).
    Acceleration,
    /// `0x52`: angular rate x, y, z (2000 °/s) and supply voltage (/100 V).
    AngularRate,
    /// `0x53`: roll, pitch, yaw (180°) and firmware version.
    Angle,
    /// `0x54`: magnetic field x, y, z and temperature.
    Magnetic,
    /// `0x55`..`0x5A`: port status, pressure, GPS, quaternion, satellite accuracy.
    Other(u8),
}

impl ClassicKind {
    /// Kind from the frame's second byte; `None` outside `0x50..=0x5A`.
    pub fn from_byte(byte: u8) -> Option<Self> {
        Some(match byte {
            0x50 => Self::Time,
            0x51 => Self::Acceleration,
            0x52 => Self::AngularRate,
            0x53 => Self::Angle,
            0x54 => Self::Magnetic,
            0x55..=0x5A => Self::Other(byte),
            _ => return None,
        })
    }
    /// The frame's second byte.
    pub fn to_byte(self) -> u8 {
        match self {
            Self::Time => 0x50,
            Self::Acceleration => 0x51,
            Self::AngularRate => 0x52,
            Self::Angle => 0x53,
            Self::Magnetic => 0x54,
            Self::Other(b) => b,
        }
    }
}

/// A classic 11-byte WIT frame with a valid checksum.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ClassicFrame {
    /// What the four words mean.
    pub kind: ClassicKind,
    /// The four little-endian words.
    pub values: [i16; 4],
}

/// Low byte of the sum of `bytes`: the classic frames' checksum.
pub fn checksum(bytes: &[u8]) -> u8 {
    bytes.iter().fold(0u8, |acc, b| acc.wrapping_add(*b))
}

impl ClassicFrame {
    /// For an acceleration frame: acceleration in g.
    pub fn acc_g(&self) -> Option<[f64; 3]> {
        (self.kind == ClassicKind::Acceleration)
            .then(|| [0, 1, 2].map(|k| scale(self.values[k], ACC_FULL_SCALE_G)))
    }
    /// For an acceleration frame: raw acceleration counts.
    pub fn acc_raw(&self) -> Option<[i16; 3]> {
        (self.kind == ClassicKind::Acceleration)
            .then(|| [self.values[0], self.values[1], self.values[2]])
    }
    /// For a `55 50` time frame: the sensor's clock (bytes YY MM DD hh mm ss, then milliseconds
    /// as a little-endian `u16`). The fields are as sent, unchecked: a clock that was never set
    /// reads whatever it counts from.
    pub fn time(&self) -> Option<ClassicTime> {
        if self.kind != ClassicKind::Time {
            return None;
        }
        let [yy, mo] = self.values[0].to_le_bytes();
        let [dd, hh] = self.values[1].to_le_bytes();
        let [mi, ss] = self.values[2].to_le_bytes();
        Some(ClassicTime {
            year: 2000 + u16::from(yy),
            month: mo,
            day: dd,
            hour: hh,
            minute: mi,
            second: ss,
            millisecond: u16::from_le_bytes(self.values[3].to_le_bytes()),
        })
    }
    /// A `55 50` time frame carrying `t`.
    pub fn from_time(t: ClassicTime) -> Self {
        let word = |lo: u8, hi: u8| i16::from_le_bytes([lo, hi]);
        let year = u8::try_from(t.year.saturating_sub(2000)).unwrap_or(u8::MAX);
        Self {
            kind: ClassicKind::Time,
            values: [
                word(year, t.month),
                word(t.day, t.hour),
                word(t.minute, t.second),
                i16::from_le_bytes(t.millisecond.to_le_bytes()),
            ],
        }
    }
    /// The frame's 11 bytes on the wire, checksum included.
    pub fn encode(&self) -> [u8; CLASSIC_FRAME_LEN] {
        let mut out = [0u8; CLASSIC_FRAME_LEN];
        out[0] = HEADER;
        out[1] = self.kind.to_byte();
        for (k, v) in self.values.iter().enumerate() {
            out[2 + 2 * k..4 + 2 * k].copy_from_slice(&v.to_le_bytes());
        }
        out[10] = checksum(&out[..10]);
        out
    }
    fn decode(bytes: &[u8]) -> Option<Self> {
        let kind = ClassicKind::from_byte(bytes[1])?;
        if checksum(&bytes[..10]) != bytes[10] {
            return None;
        }
        Some(Self {
            kind,
            values: [
                le_i16(bytes, 2),
                le_i16(bytes, 4),
                le_i16(bytes, 6),
                le_i16(bytes, 8),
            ],
        })
    }
}

/// The sensor's clock as a `55 50` time frame carries it (the sample clock of classic-frame
/// models that send one with every sample group).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ClassicTime {
    /// Year (2000 + the frame's two-digit year).
    pub year: u16,
    /// Month, 1–12 on a set clock.
    pub month: u8,
    /// Day of the month, 1–31 on a set clock.
    pub day: u8,
    /// Hour, 0–23.
    pub hour: u8,
    /// Minute, 0–59.
    pub minute: u8,
    /// Second, 0–59.
    pub second: u8,
    /// Millisecond, 0–999.
    pub millisecond: u16,
}

/// One decoded frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Frame {
    /// `55 61`: acceleration, angular rate, angles.
    Stream(StreamFrame),
    /// `55 71`: a register read-back.
    Register(RegisterReply),
    /// `55 5x`: a classic 11-byte frame.
    Classic(ClassicFrame),
}

/// Which frame family a stream carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameFamily {
    /// The 20-byte `55 61` / `55 71` family (WT9011DCL-BT50).
    Long20,
    /// The classic 11-byte `55 5x` family.
    Classic11,
}

/// What the decoder has seen so far.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct DecodeStats {
    /// Bytes taken in.
    pub bytes_in: u64,
    /// `55 61` frames decoded.
    pub stream_frames: u64,
    /// `55 71` frames decoded.
    pub register_frames: u64,
    /// Classic 11-byte frames decoded.
    pub classic_frames: u64,
    /// Bytes thrown away while looking for a frame start (garbage, broken frames).
    pub discarded_bytes: u64,
    /// Classic frames whose checksum did not match (their first byte is discarded).
    pub checksum_errors: u64,
}

impl DecodeStats {
    /// All frames decoded.
    pub fn frames(&self) -> u64 {
        self.stream_frames + self.register_frames + self.classic_frames
    }
    /// The family the stream mostly carries, once any frame was seen.
    pub fn family(&self) -> Option<FrameFamily> {
        let long = self.stream_frames + self.register_frames;
        match (long, self.classic_frames) {
            (0, 0) => None,
            (l, c) if l >= c => Some(FrameFamily::Long20),
            _ => Some(FrameFamily::Classic11),
        }
    }
}

const PENDING_CAP: usize = 2 * LONG_FRAME_LEN;

/// Streaming, allocation-free decoder for WitMotion byte streams.
///
/// Feed it chunks with [`StreamDecoder::push`]; each complete frame is handed to the callback in
/// order. At most one incomplete frame (19 bytes) is held between calls.
///
/// `55 61` frames carry no checksum: a stream joined mid-frame (a serial port opened while the
/// sensor streams) can yield one bogus frame where data bytes happen to read `55 61`; the next
/// real header is then found again (one real frame is lost), unless the same two bytes repeat at
/// the same offset of every frame. Frames that start a BLE notification are always aligned.
#[derive(Debug, Clone)]
pub struct StreamDecoder {
    pending: [u8; PENDING_CAP],
    pending_len: usize,
    stats: DecodeStats,
}

impl Default for StreamDecoder {
    fn default() -> Self {
        Self::new()
    }
}

impl StreamDecoder {
    /// A decoder with nothing buffered.
    pub fn new() -> Self {
        Self {
            pending: [0; PENDING_CAP],
            pending_len: 0,
            stats: DecodeStats::default(),
        }
    }

    /// Counters so far.
    pub fn stats(&self) -> DecodeStats {
        self.stats
    }

    /// Bytes held back waiting for the rest of a frame.
    pub fn pending(&self) -> &[u8] {
        &self.pending[..self.pending_len]
    }

    /// Decode `chunk`, calling `on_frame` for each complete frame in stream order.
    pub fn push(&mut self, chunk: &[u8], mut on_frame: impl FnMut(Frame)) {
        self.stats.bytes_in += chunk.len() as u64;
        let mut input = chunk;
        while self.pending_len > 0 && !input.is_empty() {
            // Take only what completes the held candidate frame, so that the rest of the chunk
            // goes through the fast path below instead of through this copy.
            let take = input
                .len()
                .min(
                    self.needed_for_pending()
                        .saturating_sub(self.pending_len)
                        .max(1),
                )
                .min(PENDING_CAP - self.pending_len);
            self.pending[self.pending_len..self.pending_len + take].copy_from_slice(&input[..take]);
            self.pending_len += take;
            input = &input[take..];
            if self.pending_len == LONG_FRAME_LEN {
                // The held 20-byte frame is complete (the kind byte was checked when it was
                // held): hand it out without rescanning.
                let frame = &self.pending[..LONG_FRAME_LEN];
                if frame[1] == KIND_STREAM {
                    self.stats.stream_frames += 1;
                    on_frame(Frame::Stream(StreamFrame::decode(frame)));
                } else {
                    self.stats.register_frames += 1;
                    on_frame(Frame::Register(RegisterReply::decode(frame)));
                }
                self.pending_len = 0;
                continue;
            }
            let window = self.pending;
            let consumed = self.scan(&window[..self.pending_len], &mut on_frame);
            self.pending.copy_within(consumed..self.pending_len, 0);
            self.pending_len -= consumed;
        }
        if self.pending_len == 0 {
            let consumed = self.scan(input, &mut on_frame);
            let tail = &input[consumed..];
            // `scan` leaves at most one incomplete frame, shorter than the longest frame.
            self.pending[..tail.len()].copy_from_slice(tail);
            self.pending_len = tail.len();
        }
    }

    /// Length of the frame that the held bytes start (they always start at a `0x55`): 2 while
    /// the kind byte is unknown.
    fn needed_for_pending(&self) -> usize {
        if self.pending_len < 2 {
            return 2;
        }
        match self.pending[1] {
            KIND_STREAM | KIND_REGISTER => LONG_FRAME_LEN,
            0x50..=0x5A => CLASSIC_FRAME_LEN,
            _ => 2,
        }
    }

    /// Throw away any partial frame (e.g. after a link was lost), counting it as discarded.
    pub fn reset(&mut self) {
        self.stats.discarded_bytes += self.pending_len as u64;
        self.pending_len = 0;
    }

    /// Decode whole frames from `data`; returns the bytes consumed. What is left is the start of
    /// a frame that needs more bytes.
    fn scan(&mut self, data: &[u8], on_frame: &mut impl FnMut(Frame)) -> usize {
        let n = data.len();
        let mut i = 0;
        while i < n {
            if data[i] != HEADER {
                let skip = data[i..].iter().position(|&b| b == HEADER).unwrap_or(n - i);
                self.stats.discarded_bytes += skip as u64;
                i += skip;
                continue;
            }
            let Some(&kind) = data.get(i + 1) else {
                break;
            };
            match kind {
                KIND_STREAM | KIND_REGISTER => {
                    let Some(frame) = data.get(i..i + LONG_FRAME_LEN) else {
                        break;
                    };
                    if kind == KIND_STREAM {
                        self.stats.stream_frames += 1;
                        on_frame(Frame::Stream(StreamFrame::decode(frame)));
                    } else {
                        self.stats.register_frames += 1;
                        on_frame(Frame::Register(RegisterReply::decode(frame)));
                    }
                    i += LONG_FRAME_LEN;
                }
                0x50..=0x5A => {
                    let Some(frame) = data.get(i..i + CLASSIC_FRAME_LEN) else {
                        break;
                    };
                    match ClassicFrame::decode(frame) {
                        Some(classic) => {
                            self.stats.classic_frames += 1;
                            on_frame(Frame::Classic(classic));
                            i += CLASSIC_FRAME_LEN;
                        }
                        None => {
                            self.stats.checksum_errors += 1;
                            self.stats.discarded_bytes += 1;
                            i += 1;
                        }
                    }
                }
                _ => {
                    self.stats.discarded_bytes += 1;
                    i += 1;
                }
            }
        }
        i
    }
}

#[cfg(feature = "alloc")]
impl StreamDecoder {
    /// Decode `chunk` and return its frames (`alloc` feature).
    pub fn push_collect(&mut self, chunk: &[u8]) -> alloc::vec::Vec<Frame> {
        let mut out = alloc::vec::Vec::new();
        self.push(chunk, |f| out.push(f));
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const REAL_REST_FRAME: [u8; 20] = [
        0x55, 0x61, 0xfc, 0xff, 0xef, 0xff, 0x11, 0x08, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x98,
        0xff, 0x0d, 0x00, 0xf8, 0x31,
    ];

    fn decode_all(bytes: &[u8]) -> ([Option<Frame>; 8], usize, DecodeStats) {
        let mut dec = StreamDecoder::new();
        let mut out = [None; 8];
        let mut n = 0;
        dec.push(bytes, |f| {
            if n < out.len() {
                out[n] = Some(f);
            }
            n += 1;
        });
        (out, n, dec.stats())
    }

    #[test]
    fn real_frame_from_facts_decodes_to_the_documented_counts() {
        let (frames, n, stats) = decode_all(&REAL_REST_FRAME);
        assert_eq!(n, 1);
        assert_eq!(stats.discarded_bytes, 0);
        let Some(Frame::Stream(f)) = frames[0] else {
            panic!("expected a stream frame, got {:?}", frames[0]);
        };
        assert_eq!(f.acc_raw, [-4, -17, 2065]);
        assert_eq!(f.gyro_raw, [0, 0, 0]);
        assert_eq!(f.angle_raw, [-104, 13, 12792]);
        let g = f.acc_g();
        assert!(
            (g[2] - 1.008).abs() < 1e-3,
            "z should read about 1 g: {}",
            g[2]
        );
        assert_eq!(f.encode(), REAL_REST_FRAME);
    }

    #[test]
    fn split_anywhere_gives_the_same_frames() {
        let mut stream = [0u8; 60];
        stream[..20].copy_from_slice(&REAL_REST_FRAME);
        stream[20..40].copy_from_slice(&REAL_REST_FRAME);
        stream[40..60].copy_from_slice(&REAL_REST_FRAME);
        for split in 0..=60 {
            let mut dec = StreamDecoder::new();
            let mut n = 0;
            dec.push(&stream[..split], |_| n += 1);
            dec.push(&stream[split..], |_| n += 1);
            assert_eq!(n, 3, "split at {split}");
            assert_eq!(dec.pending_len, 0);
        }
    }

    #[test]
    fn garbage_is_skipped_and_counted() {
        let mut stream = [0u8; 27];
        stream[..4].copy_from_slice(&[0x00, 0x55, 0x13, 0xAA]);
        stream[4..24].copy_from_slice(&REAL_REST_FRAME);
        stream[24..27].copy_from_slice(&[1, 2, 3]);
        let (_, n, stats) = decode_all(&stream);
        assert_eq!(n, 1);
        assert_eq!(stats.discarded_bytes, 7);
    }

    #[test]
    fn classic_frames_need_a_valid_checksum() {
        let frame = ClassicFrame {
            kind: ClassicKind::Acceleration,
            values: [100, -200, 2048, 2500],
        };
        let mut bytes = frame.encode();
        let (frames, n, stats) = decode_all(&bytes);
        assert_eq!(n, 1);
        assert_eq!(frames[0], Some(Frame::Classic(frame)));
        assert_eq!(stats.family(), Some(FrameFamily::Classic11));
        bytes[10] ^= 0xFF;
        let (_, n, stats) = decode_all(&bytes);
        assert_eq!(n, 0);
        assert_eq!(stats.checksum_errors, 1);
    }

    #[test]
    fn a_time_frame_carries_the_sensor_clock_byte_by_byte() {
        // 2025-06-29 21:59:00.246: YY MM DD hh mm ss, then 246 = 0x00F6 little-endian.
        let bytes = [0x55, 0x50, 25, 6, 29, 21, 59, 0, 0xF6, 0x00, 0];
        let mut bytes = bytes;
        bytes[10] = checksum(&bytes[..10]);
        let (frames, n, _) = decode_all(&bytes);
        assert_eq!(n, 1);
        let Some(Frame::Classic(frame)) = frames[0] else {
            panic!("not a classic frame: {:?}", frames[0]);
        };
        let t = frame.time().unwrap();
        assert_eq!(
            (
                t.year,
                t.month,
                t.day,
                t.hour,
                t.minute,
                t.second,
                t.millisecond
            ),
            (2025, 6, 29, 21, 59, 0, 246)
        );
        assert_eq!(ClassicFrame::from_time(t).encode(), bytes);
        assert_eq!(frame.acc_raw(), None);
        let acc = ClassicFrame {
            kind: ClassicKind::Acceleration,
            values: [0; 4],
        };
        assert_eq!(acc.time(), None);
    }

    #[test]
    fn register_reply_round_trips_and_answers_by_register() {
        let reply = RegisterReply {
            start_register: 0x03,
            values: [0x0B, 0, 0, 0],
        };
        let (frames, n, _) = decode_all(&reply.encode());
        assert_eq!(n, 1);
        assert_eq!(frames[0], Some(Frame::Register(reply)));
        assert_eq!(reply.value_of(0x03), Some(0x0B));
        assert_eq!(reply.value_of(0x07), None);
        assert_eq!(reply.value_of(0x02), None);
    }

    #[test]
    fn register_reply_helpers_interpret_the_documented_scales() {
        let temp = RegisterReply::new(reg::TEMPERATURE, [2345, -1, 0, 0]);
        assert_eq!(temp.temperature_c(), Some(23.45));
        assert_eq!(temp.battery_v(), None);
        let cold = RegisterReply::new(reg::TEMPERATURE, [-512, 0, 0, 0]);
        assert_eq!(cold.temperature_c(), Some(-5.12));
        let bat = RegisterReply::new(reg::BATTERY, [398, 0, 0, 0]);
        assert_eq!(bat.battery_v(), Some(3.98));
        let rate = RegisterReply::new(reg::RATE, [0x0B, 0, 0, 0]);
        assert_eq!(rate.rate(), Some(Rate::Hz200));
        let rate_a = RegisterReply::new(reg::RATE, [0x0A, 0, 0, 0]);
        assert_eq!((rate_a.rate_code(), rate_a.rate()), (Some(0x0A), None));
        let bw = RegisterReply::new(reg::BANDWIDTH, [0x04, 0, 0, 0]);
        assert_eq!(bw.bandwidth(), Some(Bandwidth::Hz20));
        let fw = RegisterReply::new(reg::FIRMWARE_0, [0x1234, 0x0001, 0, 0]);
        assert_eq!(fw.firmware_words(), Some([0x1234, 0x0001]));
        assert_eq!(fw.firmware_version(), Some(0x0001_1234));
        // A reply starting at 0x2F does not cover 0x2E.
        let fw_half = RegisterReply::new(reg::FIRMWARE_1, [1, 0, 0, 0]);
        assert_eq!(fw_half.firmware_words(), None);
        let mag = RegisterReply::new(reg::MAG_X, [100, -200, 300, 7]);
        assert_eq!(mag.magnetometer_raw(), Some([100, -200, 300]));
        let mag_late = RegisterReply::new(reg::MAG_Y, [100, -200, 300, 7]);
        assert_eq!(mag_late.magnetometer_raw(), None);
        // Through the decoder, as the sensor sends it.
        let (frames, n, _) = decode_all(&temp.encode());
        assert_eq!(n, 1);
        let Some(Frame::Register(r)) = frames[0] else {
            panic!("expected a register reply, got {:?}", frames[0]);
        };
        assert_eq!(r.temperature_c(), Some(23.45));
    }

    #[test]
    fn joining_mid_frame_on_a_false_header_costs_one_frame_then_realigns() {
        // Frame A's ax reads 55 61; the stream starts at A's third byte.
        let a = StreamFrame {
            acc_raw: [0x6155, 1, 2],
            ..StreamFrame::default()
        }
        .encode();
        let b = StreamFrame {
            acc_raw: [10, 20, 30],
            ..StreamFrame::default()
        }
        .encode();
        let c = StreamFrame {
            acc_raw: [40, 50, 60],
            ..StreamFrame::default()
        }
        .encode();
        let mut stream = [0u8; 58];
        stream[..18].copy_from_slice(&a[2..]);
        stream[18..38].copy_from_slice(&b);
        stream[38..58].copy_from_slice(&c);
        let (frames, n, stats) = decode_all(&stream);
        assert_eq!(n, 2);
        assert_ne!(frames[0], Some(Frame::Stream(StreamFrame::decode(&b))));
        assert_eq!(frames[1], Some(Frame::Stream(StreamFrame::decode(&c))));
        assert_eq!(stats.discarded_bytes, 18);
    }

    #[test]
    fn physical_values_saturate_like_the_sensor() {
        let f = StreamFrame::from_physical([17.0, -16.0, f64::NAN], [0.0; 3], [0.0; 3]);
        assert_eq!(f.acc_raw, [i16::MAX, i16::MIN, 0]);
        assert_eq!(f.acc_clipped(), [true, true, false]);
    }

    #[cfg(feature = "alloc")]
    #[test]
    fn push_collect_returns_the_frames() {
        let mut dec = StreamDecoder::new();
        assert!(dec.push_collect(&REAL_REST_FRAME[..7]).is_empty());
        let frames = dec.push_collect(&REAL_REST_FRAME[7..]);
        assert_eq!(frames.len(), 1);
    }
}
