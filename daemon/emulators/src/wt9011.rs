//! A WT9011DCL emulator on a byte link: answers `FF AA` commands and streams `55 61` frames.
//!
//! The sensor starts at 10 Hz (rate code 0x06) and bandwidth 20 Hz (code 0x04), as shipped, and
//! like a real unit takes configuration writes only after the unlock command. It
//! samples at `rate × true_rate_ratio` (real units run 0.5–1 % slow) and, with `time_scale`
//! above 1, that many times faster in wall time (a 30 s stream in 3 s). The frames are those of
//! the workspace's one generator, `rig_analysis::synth::stream`: the programmed vibration along
//! z, in gravity on z, without noise or drift (clipped at ±16 g by the encoding); each carries
//! the emulator's frame counter in the yaw field (`index mod 32768`), so tests can prove that no
//! frame was lost. The sensor's time stands still while it stalls or is gone, so a reconnected
//! unit (`first_index`, `start_s` from the last one's log) goes on with the same motion.

use firmware_protocol::witmotion::{reg, Bandwidth, Command, CommandDecoder, Rate, RegisterReply};
use rig_analysis::synth::{Drive, StreamSample, StreamSpec, SynthStream};
use std::collections::VecDeque;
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
    /// First sample index (to continue a counter across a reconnect: the last log's
    /// `next_index`).
    pub first_index: u64,
    /// Sensor time at the start, s (to continue the motion across a reconnect: the last log's
    /// `t_s`).
    pub start_s: f64,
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
            start_s: 0.0,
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
    /// Sensor time of the last frame sent, s.
    pub t_s: f64,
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

/// The sensor's motion: the programmed vibration from the first sample on, at `rate_code`.
fn sensor(program: &Wt9011Program, rate_code: u8) -> (SynthStream, Drive) {
    let spec = StreamSpec {
        noise_g: 0.0,
        drift_g_per_sqrt_s: 0.0,
        nominal_rate_hz: rate_hz(rate_code),
        rate_ratio: program.true_rate_ratio,
        ..StreamSpec::default()
    };
    let drive = Drive {
        frequency_hz: program.frequency_hz,
        amplitude_mm: program.amplitude_mm,
    };
    let t0 = if program.start_s.is_finite() {
        program.start_s.max(0.0)
    } else {
        0.0
    };
    let mut stream = SynthStream::new(spec, t0);
    // Vibrating already: the drive holds from the start (no run-up), and a sample exactly at
    // `start_s` is the last unit's last frame.
    stream.skip(t0 + 1e-9, drive);
    (stream, drive)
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
    let (mut stream, drive) = sensor(&program, regs.rate_code);
    let mut index = program.first_index;
    let mut sent = 0u64;
    let mut t_sent = stream.t_s();
    let scale = program.time_scale.max(1e-3);
    // Wall instant and sensor time of the last re-anchoring (start, rate change, stall).
    let mut anchor = (Instant::now(), stream.t_s());
    let sensor_now = |anchor: (Instant, f64)| anchor.1 + anchor.0.elapsed().as_secs_f64() * scale;
    // Sampled, not sent yet (what was left when a stall began).
    let mut backlog: VecDeque<StreamSample> = VecDeque::new();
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
                    let new_rate = match command {
                        Command::Unlock => {
                            regs.unlocked = true;
                            None
                        }
                        Command::SetRate(rate) if regs.unlocked => Some(rate.code()),
                        Command::Write { register: reg::RATE, value } if regs.unlocked => Some(value as u8),
                        Command::SetBandwidth(bw) if regs.unlocked && !program.ignore_bandwidth => {
                            regs.bandwidth_code = bw.code();
                            None
                        }
                        Command::ReadRegister(r) => {
                            replies.extend_from_slice(&regs.reply(r).encode());
                            None
                        }
                        _ => None,
                    };
                    if let Some(code) = new_rate {
                        regs.rate_code = code;
                        let now_s = sensor_now(anchor);
                        stream.advance(now_s, drive);
                        backlog.extend(stream.take_sampled());
                        stream.set_nominal_rate_hz(rate_hz(code), now_s);
                        anchor = (Instant::now(), stream.t_s());
                    }
                }
                if !replies.is_empty() && tx.write_all(&replies).await.is_err() {
                    return;
                }
            }
            _ = tick.tick() => {
                stream.advance(sensor_now(anchor), drive);
                backlog.extend(stream.take_sampled());
                let mut bytes = Vec::new();
                let mut stall_now = false;
                while let Some(sample) = backlog.pop_front() {
                    let mut frame = sample.frame;
                    frame.angle_raw[2] = (index & 0x7FFF) as i16;
                    bytes.extend_from_slice(&frame.encode());
                    t_sent = sample.t_s;
                    index += 1;
                    sent += 1;
                    if program.drop_after_frames.is_some_and(|d| sent >= d) {
                        break;
                    }
                    if !stall_done && program.stall.is_some_and(|(after, _)| sent == after) {
                        stall_now = true;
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
                    l.t_s = t_sent;
                }
                if program.drop_after_frames.is_some_and(|d| sent >= d) {
                    break;
                }
                if let (true, Some((_, secs))) = (stall_now, program.stall) {
                    stall_done = true;
                    tokio::time::sleep(Duration::from_secs_f64(secs)).await;
                    // The sensor's time stood still: it goes on from where it was.
                    anchor = (Instant::now(), stream.t_s());
                }
            }
        }
    }
    if let Ok(mut l) = log.lock() {
        l.frames_sent = sent;
        l.next_index = index;
        l.t_s = t_sent;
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
