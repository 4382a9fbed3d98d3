//! A WT9011DCL emulator on a byte link: answers `FF AA` commands and streams `55 61` frames.
//!
//! The sensor starts at 10 Hz (rate code 0x06) and bandwidth 20 Hz (code 0x04), as shipped. It
//! samples at `rate × true_rate_ratio` (real units run 0.5–1 % slow) and, with `time_scale`
//! above 1, that many times faster in wall time (a 30 s stream in 3 s). Each frame carries the
//! programmed motion on z (1 g plus `A (2πf)² sin 2πft`, clipped at ±16 g by the encoding) and
//! its sample counter in the yaw field (`index mod 32768`), so tests can prove that no frame was
//! lost.

use firmware_protocol::witmotion::{RegisterReply, StreamFrame, STANDARD_GRAVITY_MS2};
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

fn rate_hz(code: u8) -> f64 {
    match code {
        0x08 => 50.0,
        0x09 | 0x0A => 100.0,
        0x0B => 200.0,
        _ => 10.0,
    }
}

/// Run the emulator until the link closes or the program drops it; returns the log.
pub async fn run<L: AsyncRead + AsyncWrite + Unpin>(
    link: L,
    program: Wt9011Program,
    log: Arc<Mutex<Wt9011Log>>,
) {
    let (mut rx, mut tx) = tokio::io::split(link);
    let mut rate_code = 0x06u8;
    let mut bw_code = 0x04u8;
    let mut index = program.first_index;
    let mut sent = 0u64;
    let scale = program.time_scale.max(1e-3);
    let mut anchor = (Instant::now(), index);
    let mut inbuf: Vec<u8> = Vec::new();
    let mut tick = tokio::time::interval(Duration::from_millis(5));
    let mut rbuf = [0u8; 256];
    let mut stall_done = false;
    loop {
        tokio::select! {
            r = rx.read(&mut rbuf) => {
                let n = match r { Ok(0) | Err(_) => break, Ok(n) => n };
                inbuf.extend_from_slice(&rbuf[..n]);
                while let Some(p) = inbuf.windows(2).position(|w| w == [0xFF, 0xAA]) {
                    if inbuf.len() < p + 5 {
                        break;
                    }
                    let (reg, lo, hi) = (inbuf[p + 2], inbuf[p + 3], inbuf[p + 4]);
                    inbuf.drain(..p + 5);
                    if let Ok(mut l) = log.lock() {
                        l.commands.push((reg, lo, hi));
                    }
                    match reg {
                        0x03 => {
                            rate_code = lo;
                            anchor = (Instant::now(), index);
                        }
                        0x1F if !program.ignore_bandwidth => bw_code = lo,
                        0x27 => {
                            let value = |r: u8| -> i16 {
                                match r {
                                    0x03 => i16::from(rate_code),
                                    0x1F => i16::from(bw_code),
                                    0x40 => 2350,
                                    0x64 => 395,
                                    0x2E => 0x1234,
                                    0x2F => 0x0007,
                                    _ => 0,
                                }
                            };
                            let reply = RegisterReply {
                                start_register: u16::from(lo),
                                values: [value(lo), value(lo.wrapping_add(1)), value(lo.wrapping_add(2)), value(lo.wrapping_add(3))],
                            };
                            if tx.write_all(&reply.encode()).await.is_err() {
                                return;
                            }
                        }
                        _ => {}
                    }
                }
                if inbuf.len() > 1024 {
                    inbuf.clear();
                }
            }
            _ = tick.tick() => {
                let true_hz = rate_hz(rate_code) * program.true_rate_ratio;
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
                    l.rate_code = rate_code;
                    l.bandwidth_code = bw_code;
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
