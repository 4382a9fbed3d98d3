//! The WitMotion WT9011DCL session that both transports share: the configure sequence, register
//! reads, the stale timeout, and the conversion of received bytes into [`AccelChunk`]s.
//!
//! A transport ([`ByteTransport`]) only moves bytes: it opens the link, writes command bytes,
//! hands over received chunks with their arrival time, says whether the link is still up and
//! closes it. The serial port ([`super::witmotion_serial`]) and BLE
//! (`super::witmotion_ble`, feature `ble`) are the two; everything the sensor *means* is here, in
//! [`WitMotionSession`], which implements [`Accelerometer`] over any of them.
//!
//! # Configure
//! [`Accelerometer::configure`] sends `Unlock` (`FF AA 69 88 B5`), the rate code (`0x0B` for
//! 200 Hz) and the bandwidth code (`0x00` for 256 Hz), [`WRITE_GAP_S`] apart, then reads
//! registers [`reg::RATE`] and [`reg::BANDWIDTH`] back and returns what the sensor reports.
//! Samples that arrive while it configures were taken at the settings before (after a power
//! cycle: 10 Hz, 20 Hz bandwidth) and are dropped, so that a stream is at one rate throughout.
//! It does not `Save`: rigd configures at every (re)connect, so writing the sensor's flash each
//! time would only wear it. Deciding what a mismatch means (warn or refuse) is the caller's job:
//! the acquisition core does it (`RecordPlan::refuse_mismatch`).
//!
//! # Stale and lost links
//! [`Accelerometer::next_chunk`] waits up to [`STALE_AFTER_S`] for samples. When none came, it
//! asks the transport whether the link is still up ([`ByteTransport::check_link`]): a link that
//! is gone is [`ErrorKind::Disconnected`] (the caller reconnects), one that is up but silent is
//! [`ErrorKind::Stale`].
//!
//! # Sample indices and times
//! [`ChunkDecoder`] numbers the samples from 0 when the driver is created and keeps counting
//! across reconnects (lost frames are not counted), and estimates each sample's time from the
//! chunk's arrival ([`chunk_samples`]). The replay rig uses the same decoder, and the simulated
//! rig the same timing, so a replay sees what the original run saw.

use super::{
    AccelChunk, AccelInfo, AccelSample, AccelSettings, Accelerometer, DeviceError, DeviceResult,
    ErrorKind,
};
use crate::clock::Clock;
use async_trait::async_trait;
use firmware_protocol::witmotion::{
    reg, Bandwidth, Command, Frame, Rate, RegisterReply, StreamDecoder,
};
use std::collections::VecDeque;

/// No samples for this long (rig seconds) makes the device stale.
pub const STALE_AFTER_S: f64 = 2.0;
/// How long a register read-back may take, rig seconds.
pub const REPLY_TIMEOUT_S: f64 = 1.0;
/// Pause after each configuration write, rig seconds (the sensor applies writes one by one).
pub const WRITE_GAP_S: f64 = 0.02;

/// The typed rate whose nominal value is `rate_hz`, if the sensor has one.
pub fn rate_for_hz(rate_hz: f64) -> Option<Rate> {
    Rate::ALL
        .into_iter()
        .find(|r| (r.nominal_hz() - rate_hz).abs() < 1e-6)
}

/// Rate in Hz of a read-back rate code. `0x0A` reads as the 100 Hz that real units deliver
/// with it (see [`Rate`]).
pub fn rate_hz_of_code(code: i16) -> Option<f64> {
    match u16::try_from(code).ok()? {
        0x0A => Some(100.0),
        c => Rate::from_code(c).map(Rate::nominal_hz),
    }
}

/// The bandwidth setting of `bandwidth_hz`, if the sensor has one.
pub fn bandwidth_for_hz(bandwidth_hz: f64) -> Option<Bandwidth> {
    Bandwidth::ALL
        .into_iter()
        .find(|b| (f64::from(b.hz()) - bandwidth_hz).abs() < 1e-6)
}

/// Bandwidth in Hz of a read-back bandwidth code.
pub fn bandwidth_hz_of_code(code: i16) -> Option<f64> {
    let code = u16::try_from(code).ok()?;
    Bandwidth::from_code(code).map(|b| f64::from(b.hz()))
}

/// The settings a sensor reports in its rate and bandwidth registers, or what is wrong with them.
pub fn settings_from_readback(
    rate_code: i16,
    bandwidth_code: i16,
) -> Result<AccelSettings, String> {
    Ok(AccelSettings {
        rate_hz: rate_hz_of_code(rate_code)
            .ok_or_else(|| format!("rate register reads 0x{rate_code:02X}, not a rate code"))?,
        bandwidth_hz: bandwidth_hz_of_code(bandwidth_code).ok_or_else(|| {
            format!("bandwidth register reads 0x{bandwidth_code:02X}, not a bandwidth code")
        })?,
    })
}

/// Temperature, battery and firmware from the replies to reads of [`reg::TEMPERATURE`],
/// [`reg::BATTERY`] and [`reg::FIRMWARE_0`].
pub fn accel_info(
    temperature: &RegisterReply,
    battery: &RegisterReply,
    firmware: &RegisterReply,
) -> AccelInfo {
    AccelInfo {
        temperature_c: Some(f64::from(temperature.values[0]) / 100.0),
        battery_v: Some(f64::from(battery.values[0]) / 100.0),
        firmware: Some(format!(
            "{:04X}.{:04X}",
            firmware.values[0] as u16, firmware.values[1] as u16
        )),
    }
}

/// The samples of one chunk that arrived at `t_host_s`: indices from `first_index` on, times
/// estimated back from the arrival at the nominal rate (the last sample arrived with the chunk,
/// each earlier one a nominal period before the next).
pub fn chunk_samples(
    t_host_s: f64,
    first_index: u64,
    nominal_rate_hz: f64,
    acc_raw: &[[i16; 3]],
) -> Vec<AccelSample> {
    let period_s = 1.0 / nominal_rate_hz.max(1e-3);
    let count = acc_raw.len();
    acc_raw
        .iter()
        .enumerate()
        .map(|(k, &acc_raw)| AccelSample {
            index: first_index + k as u64,
            t_est_s: t_host_s - (count - 1 - k) as f64 * period_s,
            acc_raw,
        })
        .collect()
}

/// Received bytes to [`AccelChunk`]s: the frame decoder, the running sample index and the
/// nominal rate the sample times are estimated with.
#[derive(Debug, Clone)]
pub struct ChunkDecoder {
    decoder: StreamDecoder,
    next_index: u64,
    nominal_rate_hz: f64,
}

impl ChunkDecoder {
    /// A decoder at `nominal_rate_hz`, numbering from 0.
    pub fn new(nominal_rate_hz: f64) -> Self {
        Self {
            decoder: StreamDecoder::new(),
            next_index: 0,
            nominal_rate_hz,
        }
    }

    /// The rate sample times are estimated with, Hz.
    pub fn nominal_rate_hz(&self) -> f64 {
        self.nominal_rate_hz
    }

    /// Estimate sample times at `rate_hz` from now on (after a configure).
    pub fn set_nominal_rate_hz(&mut self, rate_hz: f64) {
        self.nominal_rate_hz = rate_hz;
    }

    /// The index the next sample will get (= samples decoded so far).
    pub fn next_index(&self) -> u64 {
        self.next_index
    }

    /// Take back the numbers of the last `samples` samples decoded (they were discarded), so that
    /// indices stay those of the samples handed on.
    pub fn forget_last(&mut self, samples: u64) {
        self.next_index = self.next_index.saturating_sub(samples);
    }

    /// Forget a partial frame (a new link starts on a frame boundary); the index keeps counting.
    pub fn new_link(&mut self) {
        self.decoder.reset();
    }

    /// Decode `bytes` that arrived at `t_host_s`. Accelerometer samples of `55 61` and classic
    /// `55 51` frames go into the chunk; register replies (`55 71`) go to `on_reply`.
    pub fn decode(
        &mut self,
        t_host_s: f64,
        bytes: Vec<u8>,
        mut on_reply: impl FnMut(RegisterReply),
    ) -> AccelChunk {
        let mut raws = Vec::new();
        self.decoder.push(&bytes, |f| match f {
            Frame::Stream(s) => raws.push(s.acc_raw),
            Frame::Classic(c) => {
                if let Some(r) = c.acc_raw() {
                    raws.push(r)
                }
            }
            Frame::Register(r) => on_reply(r),
        });
        let samples = chunk_samples(t_host_s, self.next_index, self.nominal_rate_hz, &raws);
        self.next_index += raws.len() as u64;
        AccelChunk {
            t_host_s,
            bytes,
            samples,
        }
    }
}

/// Bytes as a transport received them.
#[derive(Debug, Clone, PartialEq)]
pub struct Received {
    /// Arrival time, rig seconds.
    pub t_host_s: f64,
    /// The bytes (a serial read, a BLE notification).
    pub bytes: Vec<u8>,
}

/// A byte link to a WitMotion sensor: what a transport must do for [`WitMotionSession`].
///
/// Errors name the device; a link that is gone is [`ErrorKind::Disconnected`].
#[async_trait]
pub trait ByteTransport: Send {
    /// The device name used in errors and listings.
    fn name(&self) -> String;

    /// Open (or reopen) the link.
    async fn open(&mut self) -> DeviceResult<()>;

    /// Write command bytes.
    async fn write(&mut self, bytes: &[u8]) -> DeviceResult<()>;

    /// The next bytes, waiting at most `limit_s` rig seconds; `Ok(None)` when none came.
    async fn receive(&mut self, limit_s: f64) -> DeviceResult<Option<Received>>;

    /// Called after [`STALE_AFTER_S`] without samples: `Ok` when the link is still up (the
    /// sensor is just silent), the [`ErrorKind::Disconnected`] error when it is gone.
    async fn check_link(&mut self) -> DeviceResult<()> {
        Ok(())
    }

    /// Close the link; harmless when not open.
    async fn close(&mut self);
}

/// A WT9011DCL over any [`ByteTransport`]: implements [`Accelerometer`].
pub struct WitMotionSession<T> {
    transport: T,
    clock: Clock,
    chunks: ChunkDecoder,
    replies: Vec<RegisterReply>,
    /// Chunks with samples that arrived while waiting for a register reply.
    held: VecDeque<AccelChunk>,
}

impl<T: ByteTransport> WitMotionSession<T> {
    /// A session over `transport` (not opened yet), timing on `clock`.
    pub fn over(transport: T, clock: Clock) -> Self {
        Self {
            transport,
            clock,
            chunks: ChunkDecoder::new(AccelSettings::RIG_DEFAULT.rate_hz),
            replies: Vec::new(),
            held: VecDeque::new(),
        }
    }

    /// The transport.
    pub fn transport(&self) -> &T {
        &self.transport
    }

    /// The transport, to adjust it.
    pub fn transport_mut(&mut self) -> &mut T {
        &mut self.transport
    }

    /// The index the next sample will get (= samples received since the driver was created).
    pub fn next_index(&self) -> u64 {
        self.chunks.next_index()
    }

    fn err(&self, kind: ErrorKind, detail: impl Into<String>) -> DeviceError {
        DeviceError::new(self.transport.name(), kind, detail)
    }

    async fn send(&mut self, command: Command) -> DeviceResult<()> {
        self.transport.write(&command.encode()).await
    }

    /// One received chunk, decoded (replies kept aside); `None` when nothing came in `limit_s`.
    async fn receive(&mut self, limit_s: f64) -> DeviceResult<Option<AccelChunk>> {
        let Some(r) = self.transport.receive(limit_s).await? else {
            return Ok(None);
        };
        let replies = &mut self.replies;
        Ok(Some(
            self.chunks
                .decode(r.t_host_s, r.bytes, |reply| replies.push(reply)),
        ))
    }

    /// Ask for register `register` and wait for its reply; samples arriving meanwhile are held
    /// for [`Accelerometer::next_chunk`].
    pub async fn read_register(&mut self, register: u8) -> DeviceResult<RegisterReply> {
        self.replies.clear();
        self.send(Command::ReadRegister(register)).await?;
        let deadline = self.clock.now_s() + REPLY_TIMEOUT_S;
        loop {
            if let Some(pos) = self
                .replies
                .iter()
                .position(|r| r.start_register == u16::from(register))
            {
                return Ok(self.replies.swap_remove(pos));
            }
            let left = deadline - self.clock.now_s();
            if left <= 0.0 {
                return Err(self.err(
                    ErrorKind::Timeout,
                    format!(
                        "no reply to the read of register 0x{register:02X} within \
                         {REPLY_TIMEOUT_S} s: is it a WT9011 (serial: at 115200 baud)?"
                    ),
                ));
            }
            if let Some(c) = self.receive(left).await? {
                if !c.samples.is_empty() {
                    self.held.push_back(c);
                }
            }
        }
    }
}

impl<T: ByteTransport> super::Device for WitMotionSession<T> {
    fn name(&self) -> String {
        self.transport.name()
    }
}

#[async_trait]
impl<T: ByteTransport> Accelerometer for WitMotionSession<T> {
    async fn connect(&mut self) -> DeviceResult<()> {
        self.transport.open().await?;
        self.chunks.new_link();
        self.held.clear();
        self.replies.clear();
        Ok(())
    }

    async fn configure(&mut self, wanted: AccelSettings) -> DeviceResult<AccelSettings> {
        let rate = rate_for_hz(wanted.rate_hz).ok_or_else(|| {
            self.err(
                ErrorKind::InvalidArgument,
                format!("rate {} Hz: use 10, 50, 100 or 200", wanted.rate_hz),
            )
        })?;
        let bw = bandwidth_for_hz(wanted.bandwidth_hz).ok_or_else(|| {
            self.err(
                ErrorKind::InvalidArgument,
                format!(
                    "bandwidth {} Hz: use 256, 188, 98, 42, 20, 10 or 5",
                    wanted.bandwidth_hz
                ),
            )
        })?;
        for command in [
            Command::Unlock,
            Command::SetRate(rate),
            Command::SetBandwidth(bw),
        ] {
            self.send(command).await?;
            self.clock.sleep_s(WRITE_GAP_S).await;
        }
        let r = self.read_register(reg::RATE).await?;
        let b = self.read_register(reg::BANDWIDTH).await?;
        let got = settings_from_readback(r.values[0], b.values[0])
            .map_err(|why| self.err(ErrorKind::Protocol, why))?;
        self.chunks.set_nominal_rate_hz(got.rate_hz);
        // Samples that came while configuring were taken at the old settings (the factory 10 Hz
        // after a power cycle): a stream at the read-back settings starts after them.
        let dropped: usize = self.held.drain(..).map(|c| c.samples.len()).sum();
        self.chunks.forget_last(dropped as u64);
        Ok(got)
    }

    async fn next_chunk(&mut self) -> DeviceResult<AccelChunk> {
        if let Some(c) = self.held.pop_front() {
            return Ok(c);
        }
        let deadline = self.clock.now_s() + STALE_AFTER_S;
        loop {
            let left = deadline - self.clock.now_s();
            if left <= 0.0 {
                break;
            }
            match self.receive(left).await? {
                Some(chunk) if !chunk.samples.is_empty() => return Ok(chunk),
                Some(_) => continue,
                None => break,
            }
        }
        self.transport.check_link().await?;
        Err(self.err(
            ErrorKind::Stale,
            format!("no samples for {STALE_AFTER_S} s"),
        ))
    }

    async fn info(&mut self) -> DeviceResult<AccelInfo> {
        let t = self.read_register(reg::TEMPERATURE).await?;
        let b = self.read_register(reg::BATTERY).await?;
        let v = self.read_register(reg::FIRMWARE_0).await?;
        Ok(accel_info(&t, &b, &v))
    }

    async fn disconnect(&mut self) -> DeviceResult<()> {
        self.transport.close().await;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use firmware_protocol::witmotion::StreamFrame;
    use std::sync::{Arc, Mutex};

    #[test]
    fn chunk_samples_end_at_the_arrival_one_period_apart() {
        let s = chunk_samples(10.0, 7, 200.0, &[[1, 2, 3], [4, 5, 6], [7, 8, 9]]);
        let idx: Vec<u64> = s.iter().map(|x| x.index).collect();
        assert_eq!(idx, [7, 8, 9]);
        assert!((s[2].t_est_s - 10.0).abs() < 1e-12);
        assert!((s[0].t_est_s - 9.99).abs() < 1e-12);
        assert_eq!(s[1].acc_raw, [4, 5, 6]);
        assert!(chunk_samples(1.0, 0, 200.0, &[]).is_empty());
    }

    #[test]
    fn decoder_counts_across_split_frames_and_links() {
        let frame = |z: i16| {
            StreamFrame {
                acc_raw: [0, 0, z],
                ..StreamFrame::default()
            }
            .encode()
        };
        let mut d = ChunkDecoder::new(200.0);
        let mut bytes = frame(1).to_vec();
        bytes.extend_from_slice(&frame(2)[..7]);
        let c = d.decode(1.0, bytes, |_| {});
        assert_eq!(c.samples.len(), 1);
        let c = d.decode(1.01, frame(2)[7..].to_vec(), |_| {});
        assert_eq!((c.samples[0].index, c.samples[0].acc_raw[2]), (1, 2));
        // A new link drops the partial frame but keeps the count.
        d.decode(1.02, frame(3)[..5].to_vec(), |_| {});
        d.new_link();
        let mut replies = Vec::new();
        let mut bytes = RegisterReply::new(reg::RATE, [0x0B, 0, 0, 0])
            .encode()
            .to_vec();
        bytes.extend_from_slice(&frame(4));
        let c = d.decode(2.0, bytes, |r| replies.push(r));
        assert_eq!((c.samples[0].index, c.samples[0].acc_raw[2]), (2, 4));
        assert_eq!(replies.len(), 1);
        assert_eq!(d.next_index(), 3);
    }

    #[test]
    fn readback_interpretation() {
        assert_eq!(
            settings_from_readback(0x0B, 0x00),
            Ok(AccelSettings::RIG_DEFAULT)
        );
        assert_eq!(rate_hz_of_code(0x0A), Some(100.0));
        assert!(settings_from_readback(0x42, 0)
            .unwrap_err()
            .contains("0x42"));
        assert!(settings_from_readback(0x0B, 9)
            .unwrap_err()
            .contains("bandwidth"));
        assert_eq!(rate_for_hz(200.0), Some(Rate::Hz200));
        assert_eq!(rate_for_hz(125.0), None);
        assert_eq!(bandwidth_for_hz(256.0), Some(Bandwidth::Hz256));
    }

    /// A transport that answers like a sensor from a script, for the session's own logic.
    #[derive(Clone, Default)]
    struct Scripted {
        /// What was written.
        written: Arc<Mutex<Vec<Vec<u8>>>>,
        /// Bytes to deliver, one per receive.
        inbox: Arc<Mutex<VecDeque<Vec<u8>>>>,
        /// Rate and bandwidth codes the "sensor" holds.
        codes: Arc<Mutex<(i16, i16)>>,
        /// What check_link says.
        link_up: bool,
    }

    #[async_trait]
    impl ByteTransport for Scripted {
        fn name(&self) -> String {
            "accelerometer scripted".into()
        }
        async fn open(&mut self) -> DeviceResult<()> {
            Ok(())
        }
        async fn write(&mut self, bytes: &[u8]) -> DeviceResult<()> {
            self.written.lock().unwrap().push(bytes.to_vec());
            let mut codes = self.codes.lock().unwrap();
            match (bytes[2], bytes[3]) {
                (reg::RATE, c) => codes.0 = i16::from(c),
                (reg::BANDWIDTH, c) => codes.1 = i16::from(c),
                (reg::READ, r) if r == reg::RATE || r == reg::BANDWIDTH => {
                    let v = if r == reg::RATE { codes.0 } else { codes.1 };
                    let mut reply = StreamFrame::default().encode().to_vec();
                    reply.extend_from_slice(&RegisterReply::new(r, [v, 0, 0, 0]).encode());
                    self.inbox.lock().unwrap().push_back(reply);
                }
                _ => {}
            }
            Ok(())
        }
        async fn receive(&mut self, limit_s: f64) -> DeviceResult<Option<Received>> {
            let next = self.inbox.lock().unwrap().pop_front();
            match next {
                Some(bytes) => Ok(Some(Received {
                    t_host_s: 0.0,
                    bytes,
                })),
                None => {
                    tokio::time::sleep(std::time::Duration::from_secs_f64(limit_s)).await;
                    Ok(None)
                }
            }
        }
        async fn check_link(&mut self) -> DeviceResult<()> {
            if self.link_up {
                Ok(())
            } else {
                Err(DeviceError::new(
                    self.name(),
                    ErrorKind::Disconnected,
                    "gone",
                ))
            }
        }
        async fn close(&mut self) {}
    }

    #[test]
    fn session_configures_drops_what_came_meanwhile_and_tells_stale_from_lost() {
        let rt = crate::clock::ClockMode::AsFastAsPossible.runtime().unwrap();
        rt.block_on(async {
            let clock = Clock::start(crate::clock::ClockMode::AsFastAsPossible);
            let t = Scripted {
                link_up: true,
                ..Default::default()
            };
            let written = Arc::clone(&t.written);
            let mut s = WitMotionSession::over(t.clone(), clock);
            s.connect().await.unwrap();
            let got = s.configure(AccelSettings::RIG_DEFAULT).await.unwrap();
            assert_eq!(got, AccelSettings::RIG_DEFAULT);
            let w = written.lock().unwrap().clone();
            assert_eq!(w[0], Command::Unlock.encode());
            assert_eq!(w[1], Command::SetRate(Rate::Hz200).encode());
            assert_eq!(w[2], Command::SetBandwidth(Bandwidth::Hz256).encode());
            assert_eq!(w[3], Command::ReadRegister(reg::RATE).encode());
            assert_eq!(w[4], Command::ReadRegister(reg::BANDWIDTH).encode());
            // The two samples that came with the replies were taken while configuring: dropped,
            // and their numbers taken back.
            assert_eq!(s.next_index(), 0);
            let e = s.next_chunk().await.unwrap_err();
            assert_eq!(e.kind(), ErrorKind::Stale, "{e}");
            assert!(e.to_string().starts_with("accelerometer scripted: "), "{e}");
            let bad = s
                .configure(AccelSettings {
                    rate_hz: 125.0,
                    bandwidth_hz: 256.0,
                })
                .await
                .unwrap_err();
            assert_eq!(bad.kind(), ErrorKind::InvalidArgument);

            let mut gone = WitMotionSession::over(
                Scripted {
                    link_up: false,
                    ..Default::default()
                },
                clock,
            );
            let e = gone.next_chunk().await.unwrap_err();
            assert_eq!(e.kind(), ErrorKind::Disconnected, "{e}");
            // No reply at all: a timeout naming the register.
            let e = gone.read_register(reg::TEMPERATURE).await.unwrap_err();
            assert_eq!(e.kind(), ErrorKind::Timeout);
            assert!(e.to_string().contains("0x40"), "{e}");
        });
    }
}
