//! A WT9011DCL emulator on a byte link: answers `FF AA` commands and streams `55 61` frames.
//!
//! The sensor starts at 10 Hz (rate code 0x06) and bandwidth 20 Hz (code 0x04), as shipped, and
//! like a real unit takes configuration writes only after the unlock command. It
//! samples at `rate × true_rate_ratio` (real units run 0.5–1 % slow) and, with `time_scale`
//! above 1, that many times faster in wall time (a 30 s stream in 3 s). Each frame carries the
//! programmed motion on z (1 g plus `A (2πf)² sin 2πft`, clipped at ±16 g by the encoding) and
//! its sample counter in the yaw field (`index mod 32768`), so tests can prove that no frame was
//! lost.

use firmware_protocol::witmotion::{
    reg, Bandwidth, Command, CommandDecoder, Rate, RegisterReply, StreamFrame, STANDARD_GRAVITY_MS2,
};
use std::sync::{Arc, Mutex};
use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};
use tokio::time::{Duration, Instant};

/// What the emulated sensor does.
#[derive(Debug, Clone, PartialEq)]
pub struct Wt9011Program {
    /// Vibration frequency, Hz.
    pub frequency_hz: f64,
    /// Peak displacement, mm.
    pub amplitude_mm: f64,
    /// True rate / nominal rate.
    pub true_rate_ratio: f64,
    /// Wall time runs this many times faster than sensor time.
    pub time_scale: f64,
    /// Keep the bandwidth register at its default whatever is written (a unit that ignores it).
    pub ignore_bandwidth: bool,
    /// Close the link after this many frames (a dropped link).
    pub drop_after_frames: Option<u64>,
    /// Stop sending for this many wall seconds after this many frames (a stall).
    pub stall: Option<(u64, f64)>,
    /// First sample index (to continue a counter across a reconnect).
    pub first_index: u64,
}

impl Default for Wt9011Program {
    fn default() -> Self {
        Self {
            frequency_hz: 58.33,
            amplitude_mm: 0.2,
            true_rate_ratio: 0.993,
            time_scale: 1.0,
            ignore_bandwidth: false,
            drop_after_frames: None,
            stall: None,
            first_index: 0,
        }
    }
}

/// What the emulator saw, for the tests to check.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Wt9011Log {
    /// Commands received, `(reg, lo, hi)`.
    pub commands: Vec<(u8, u8, u8)>,
    /// Frames sent.
    pub frames_sent: u64,
    /// Next sample index.
    pub next_index: u64,
    /// Rate code now.
    pub rate_code: u8,
    /// Bandwidth code now.
    pub bandwidth_code: u8,
}

/// Output rate of a rate code as a real unit delivers it: the typed codes at their nominal
/// rate, `0x0A` at about 100 Hz (measured on real units), anything else at the 10 Hz default.
fn rate_hz(code: u8) -> f64 {
    match Rate::from_code(u16::from(code)) {
        Some(r) => r.nominal_hz(),
        None if code == 0x0A => 100.0,
        None => Rate::Hz10.nominal_hz(),
    }
}

/// The registers the emulated unit holds.
#[derive(Debug, Clone, Copy)]
struct Registers {
    rate_code: u8,
    bandwidth_code: u8,
    /// Configuration writes take effect only after [`Command::Unlock`].
    unlocked: bool,
}

impl Registers {
    /// The value register `r` reads as.
    fn value(&self, r: u8) -> i16 {
        match r {
            reg::RATE => i16::from(self.rate_code),
            reg::BANDWIDTH => i16::from(self.bandwidth_code),
            reg::TEMPERATURE => 2350,
            reg::BATTERY => 395,
            reg::FIRMWARE_0 => 0x1234,
            reg::FIRMWARE_1 => 0x0007,
            _ => 0,
        }
    }

    /// The `55 71` reply to a read starting at `r`.
    fn reply(&self, r: u8) -> RegisterReply {
        RegisterReply::new(r, [0u8, 1, 2, 3].map(|k| self.value(r.wrapping_add(k))))
    }
}

/// Run the emulator until the link closes or the program drops it; returns the log.
pub async fn run<L: AsyncRead + AsyncWrite + Unpin>(
    link: L,
    program: Wt9011Program,
    log: Arc<Mutex<Wt9011Log>>,
) {
    let (mut rx, mut tx) = tokio::io::split(link);
    let mut regs = Registers {
        rate_code: Rate::Hz10.code(),
        bandwidth_code: Bandwidth::Hz20.code(),
        unlocked: false,
    };
    let mut index = program.first_index;
    let mut sent = 0u64;
    let scale = program.time_scale.max(1e-3);
    let mut anchor = (Instant::now(), index);
    let mut commands = CommandDecoder::new();
    let mut tick = tokio::time::interval(Duration::from_millis(5));
    let mut rbuf = [0u8; 256];
    let mut stall_done = false;
    loop {
        tokio::select! {
            r = rx.read(&mut rbuf) => {
                let n = match r { Ok(0) | Err(_) => break, Ok(n) => n };
                let mut received = Vec::new();
                commands.push(&rbuf[..n], |c| received.push(c));
                let mut replies = Vec::new();
                for command in received {
                    let [lo, hi] = command.value().to_le_bytes();
                    if let Ok(mut l) = log.lock() {
                        l.commands.push((command.register(), lo, hi));
                    }
                    match command {
                        Command::Unlock => regs.unlocked = true,
                        Command::Save => {}
                        Command::SetRate(rate) if regs.unlocked => {
                            regs.rate_code = rate.code();
                            anchor = (Instant::now(), index);
                        }
                        Command::Write { register: reg::RATE, value } if regs.unlocked => {
                            regs.rate_code = value as u8;
                            anchor = (Instant::now(), index);
                        }
                        Command::SetBandwidth(bw) if regs.unlocked && !program.ignore_bandwidth => {
                            regs.bandwidth_code = bw.code();
                        }
                        Command::ReadRegister(r) => replies.extend_from_slice(&regs.reply(r).encode()),
                        _ => {}
                    }
                }
                if !replies.is_empty() && tx.write_all(&replies).await.is_err() {
                    return;
                }
            }
            _ = tick.tick() => {
                let true_hz = rate_hz(regs.rate_code) * program.true_rate_ratio;
                let elapsed = anchor.0.elapsed().as_secs_f64() * scale;
                let due = anchor.1 + (elapsed * true_hz).floor() as u64;
                let mut bytes = Vec::new();
                while index < due {
                    let t = index as f64 / true_hz;
                    let w = std::f64::consts::TAU * program.frequency_hz;
                    let peak_g = w * w * program.amplitude_mm / 1000.0 / STANDARD_GRAVITY_MS2;
                    let mut frame = StreamFrame::from_physical([0.0, 0.0, 1.0 + peak_g * (w * t).sin()], [0.0; 3], [0.0; 3]);
                    frame.angle_raw[2] = (index & 0x7FFF) as i16;
                    bytes.extend_from_slice(&frame.encode());
                    index += 1;
                    sent += 1;
                    if program.drop_after_frames.is_some_and(|d| sent >= d) {
                        break;
                    }
                    if !stall_done && program.stall.is_some_and(|(after, _)| sent == after) {
                        break;
                    }
                }
                if !bytes.is_empty() && tx.write_all(&bytes).await.is_err() {
                    break;
                }
                if let Ok(mut l) = log.lock() {
                    l.frames_sent = sent;
                    l.next_index = index;
                    l.rate_code = regs.rate_code;
                    l.bandwidth_code = regs.bandwidth_code;
                }
                if program.drop_after_frames.is_some_and(|d| sent >= d) {
                    break;
                }
                if let Some((after, secs)) = program.stall {
                    if !stall_done && sent == after {
                        stall_done = true;
                        tokio::time::sleep(Duration::from_secs_f64(secs)).await;
                        anchor = (Instant::now(), index);
                    }
                }
            }
        }
    }
    if let Ok(mut l) = log.lock() {
        l.frames_sent = sent;
        l.next_index = index;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use firmware_protocol::witmotion::{Frame, StreamDecoder};

    /// Send `commands`, then read the rate and bandwidth registers back over a duplex pipe.
    async fn read_back(commands: &[Command]) -> (i16, i16) {
        let (host, unit) = tokio::io::duplex(1 << 16);
        let log = Arc::new(Mutex::new(Wt9011Log::default()));
        let emulator = tokio::spawn(run(unit, Wt9011Program::default(), log));
        let (mut rx, mut tx) = tokio::io::split(host);
        for c in commands.iter().chain(&[
            Command::ReadRegister(reg::RATE),
            Command::ReadRegister(reg::BANDWIDTH),
        ]) {
            tx.write_all(&c.encode()).await.unwrap();
        }
        let mut dec = StreamDecoder::new();
        let mut replies = Vec::new();
        let mut buf = [0u8; 512];
        while replies.len() < 2 {
            let n = rx.read(&mut buf).await.unwrap();
            dec.push(&buf[..n], |f| {
                if let Frame::Register(r) = f {
                    replies.push(r)
                }
            });
        }
        emulator.abort();
        (replies[0].values[0], replies[1].values[0])
    }

    #[tokio::test]
    async fn configuration_writes_need_the_unlock() {
        let set = [
            Command::SetRate(Rate::Hz200),
            Command::SetBandwidth(Bandwidth::Hz256),
        ];
        assert_eq!(read_back(&set).await, (0x06, 0x04), "locked: defaults kept");
        let mut unlocked = vec![Command::Unlock];
        unlocked.extend(set);
        assert_eq!(read_back(&unlocked).await, (0x0B, 0x00));
    }
}
