//! The rig microcontroller over a serial port: the motor PWM and the load-cell ADC behind
//! `firmware_protocol::mcu`'s postcard + COBS + CRC frames.
//!
//! [`McuLink::open`] says `Hello` (again every 250 ms until the MCU answers, for boards that
//! reset when the port opens), checks the protocol version and starts one I/O task that writes
//! queued messages, sends a `Heartbeat` every 100 ms (rig clock) and reads replies. The MCU
//! stops the motor when heartbeats stop for 500 ms — so a SIGKILLed rigd, a hung runtime or a
//! pulled cable stops the motor within half a second. Dropping every handle of the link ends the
//! task after sending `Stop`.
//!
//! # MCU lost
//! Once the session is up (the MCU has answered `Version`), the I/O task checks at each
//! heartbeat that at least one of the last [`LOST_AFTER_HEARTBEATS`] (3) heartbeats was
//! acknowledged. When none was — 300 to 400 ms after the last `Ack` — the MCU is **lost**: the
//! task sends `Stop` once and sends no more heartbeats, so that an MCU that still hears the host
//! but cannot answer stops the motor at once, and one that hears nothing stops it by its own
//! watchdog. From then on every call on the link fails with [`ErrorKind::Lost`] (the motor's
//! state is unknown), [`McuLink::health`] reports it and [`McuLink::failed`] resolves, which is
//! how the hardware rig aborts a run (`rig::hardware`). A closed port is lost the same way.
//!
//! # Faults
//! `Fault { seq: Some(q) }` refuses command `q`: that command fails with a typed error
//! (`DutyOutOfRange` → [`ErrorKind::InvalidArgument`], `ProtocolMismatch` →
//! [`ErrorKind::Protocol`], `Overcurrent` → [`ErrorKind::Overload`], others →
//! [`ErrorKind::Refused`]). An unasked fault that means the MCU stopped the motor on its own
//! (`WatchdogExpired` → [`ErrorKind::Timeout`], `Overcurrent` → [`ErrorKind::Overload`],
//! `ProtocolMismatch` → [`ErrorKind::Protocol`], `Other(_)` → [`ErrorKind::Protocol`]) is
//! latched: the motor's `set_duty`/`duty` and [`McuLink::health`] fail with it until the motor
//! is stopped with `stop()`. `LoadCellTimeout` makes the balance's next read fail with
//! [`ErrorKind::Timeout`]; `BadFrames(n)` is logged and counted.

use super::load_cell::CountsSample;
use super::serial::Link;
use super::{Device, DeviceError, DeviceResult, ErrorKind, Motor, MotorStopper};
use crate::clock::Clock;
use async_trait::async_trait;
use firmware_protocol::mcu::{
    encode, FaultKind, FrameDecoder, HostToMcu, McuToHost, HEARTBEAT_INTERVAL_MS,
    HEARTBEAT_TIMEOUT_MS, MAX_DUTY_PERMILLE, PROTOCOL_VERSION,
};
use std::collections::VecDeque;
use std::sync::atomic::{AtomicU32, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::sync::{mpsc, Notify};
use tokio_serial::SerialPort;

/// How long a command may wait for its `Ack`, rig seconds.
pub const ACK_TIMEOUT_S: f64 = 0.5;
/// The MCU is lost when this many heartbeats in a row got no `Ack`.
pub const LOST_AFTER_HEARTBEATS: usize = 3;
/// How long [`McuLink::open`] waits for the MCU's `Version`, rig seconds.
pub const OPEN_TIMEOUT_S: f64 = 2.0;
/// How long the stopper's own write of `Stop` may wait for room in the port's buffer.
pub const STOP_WRITE_TIMEOUT: std::time::Duration = std::time::Duration::from_millis(20);
/// Load-cell samples kept for the balance (about 100 s at 10 samples/s).
pub const SAMPLE_BUFFER: usize = 1024;

#[derive(Debug, Default)]
struct Shared {
    acked: VecDeque<u32>,
    refused: Vec<(u32, FaultKind)>,
    version: Option<u16>,
    duty_permille: Option<u16>,
    watchdog_tripped: bool,
    closed: Option<String>,
    lost: Option<String>,
    motor_fault: Option<FaultKind>,
    load_cell_fault: bool,
    bad_frames_reported: u64,
    samples: VecDeque<CountsSample>,
    samples_total: u64,
    last_sample_seq: Option<u32>,
    lost_samples: u64,
}

/// The typed error for a fault the MCU sent on its own (`None`: not a motor stop).
fn unasked_fault(kind: FaultKind) -> Option<(ErrorKind, String)> {
    match kind {
        FaultKind::WatchdogExpired => Some((
            ErrorKind::Timeout,
            format!("the MCU's watchdog stopped the motor: no heartbeat reached it for {HEARTBEAT_TIMEOUT_MS} ms (rigd stalled or the link lost bytes)"),
        )),
        FaultKind::Overcurrent => Some((
            ErrorKind::Overload,
            "the MCU stopped the motor: motor driver overcurrent (check the motor, its wiring and the supply)".into(),
        )),
        FaultKind::ProtocolMismatch => Some((
            ErrorKind::Protocol,
            format!("the MCU reports a protocol mismatch: it has no session of version {PROTOCOL_VERSION}"),
        )),
        FaultKind::Other(code) => Some((
            ErrorKind::Protocol,
            format!("the MCU stopped the motor: firmware fault code {code}"),
        )),
        FaultKind::LoadCellTimeout | FaultKind::DutyOutOfRange | FaultKind::BadFrames(_) => None,
    }
}

/// The typed error for a refused command.
fn refusal(kind: FaultKind) -> (ErrorKind, String) {
    match kind {
        FaultKind::DutyOutOfRange => (
            ErrorKind::InvalidArgument,
            format!("the MCU refused the duty: above {MAX_DUTY_PERMILLE} permille"),
        ),
        FaultKind::WatchdogExpired => (
            ErrorKind::Refused,
            format!("the MCU refused the command: its watchdog has expired (no heartbeat within {HEARTBEAT_TIMEOUT_MS} ms)"),
        ),
        FaultKind::ProtocolMismatch => (
            ErrorKind::Protocol,
            format!("the MCU refused the command: no session of protocol version {PROTOCOL_VERSION} (Hello)"),
        ),
        FaultKind::Overcurrent => (
            ErrorKind::Overload,
            "the MCU refused the command: motor driver overcurrent".into(),
        ),
        other => (
            ErrorKind::Refused,
            format!("the MCU refused the command: {other:?}"),
        ),
    }
}

/// An open session with the rig MCU; clone it to share.
#[derive(Clone)]
pub struct McuLink {
    name: String,
    tx: mpsc::UnboundedSender<HostToMcu>,
    seq: Arc<AtomicU32>,
    shared: Arc<Mutex<Shared>>,
    notify: Arc<Notify>,
    clock: Clock,
    stop_writer: Arc<Mutex<Option<Box<dyn std::io::Write + Send>>>>,
}

impl std::fmt::Debug for McuLink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("McuLink")
            .field("name", &self.name)
            .finish_non_exhaustive()
    }
}

fn lock(shared: &Mutex<Shared>) -> std::sync::MutexGuard<'_, Shared> {
    shared.lock().unwrap_or_else(|e| e.into_inner())
}

/// Take one decoded MCU message into the shared state.
fn absorb(s: &mut Shared, m: McuToHost, now_s: f64, beats: &mut VecDeque<(u32, bool)>) {
    match m {
        McuToHost::Ack { seq } => {
            if let Some(b) = beats.iter_mut().find(|b| b.0 == seq) {
                b.1 = true;
            }
            s.acked.push_back(seq);
            if s.acked.len() > 64 {
                s.acked.pop_front();
            }
        }
        McuToHost::Fault { kind, seq: Some(q) } => {
            s.refused.push((q, kind));
            if s.refused.len() > 64 {
                s.refused.remove(0);
            }
        }
        McuToHost::Fault { kind, seq: None } => match kind {
            FaultKind::LoadCellTimeout => s.load_cell_fault = true,
            FaultKind::BadFrames(n) => {
                s.bad_frames_reported += u64::from(n);
                tracing::warn!("rig MCU received {n} frames it could not decode");
            }
            other => {
                if other == FaultKind::WatchdogExpired {
                    s.watchdog_tripped = true;
                }
                if unasked_fault(other).is_some() && s.motor_fault.is_none() {
                    s.motor_fault = Some(other);
                }
            }
        },
        McuToHost::Status {
            duty_permille,
            watchdog_tripped,
        } => {
            s.duty_permille = Some(duty_permille);
            s.watchdog_tripped = watchdog_tripped;
        }
        McuToHost::Version {
            protocol_version, ..
        } => s.version = Some(protocol_version),
        McuToHost::LoadCellSample {
            seq,
            raw_counts,
            t_us,
        } => {
            let lost_before = match s.last_sample_seq {
                Some(last) => {
                    let gap = seq.wrapping_sub(last).wrapping_sub(1);
                    // A counter that went back (MCU reset) is not a loss.
                    if gap < 1 << 31 {
                        gap
                    } else {
                        0
                    }
                }
                None => 0,
            };
            s.lost_samples += u64::from(lost_before);
            s.last_sample_seq = Some(seq);
            s.load_cell_fault = false;
            s.samples.push_back(CountsSample {
                t_rig_s: now_s,
                counts: raw_counts,
                seq: Some(seq),
                device_t_us: Some(t_us),
                lost_before,
            });
            if s.samples.len() > SAMPLE_BUFFER {
                s.samples.pop_front();
            }
            s.samples_total += 1;
        }
    }
}

async fn io_task(
    link: Box<dyn Link>,
    mut rx: mpsc::UnboundedReceiver<HostToMcu>,
    seq: Arc<AtomicU32>,
    shared: Arc<Mutex<Shared>>,
    notify: Arc<Notify>,
    clock: Clock,
) {
    let (mut rd, mut wr) = tokio::io::split(link);
    let mut decoder: FrameDecoder<McuToHost> = FrameDecoder::new();
    let mut buf = [0u8; 256];
    let period_s = f64::from(HEARTBEAT_INTERVAL_MS) / 1000.0;
    // The last heartbeats sent since the session is up: (seq, acknowledged).
    let mut beats: VecDeque<(u32, bool)> = VecDeque::new();
    let mut lost = false;
    // First heartbeat at once, so that it precedes any SetDuty on the wire.
    if let Ok(f) = encode(&HostToMcu::Heartbeat {
        seq: seq.fetch_add(1, Ordering::SeqCst),
    }) {
        let _ = wr.write_all(f.as_bytes()).await;
    }
    let mut next_beat = clock.now_s() + period_s;
    let fail = |why: String| {
        lock(&shared).closed = Some(why);
        notify.notify_waiters();
    };
    loop {
        tokio::select! {
            biased;
            // Replies first: after a stall the Acks waiting in the port are read before
            // the next heartbeat checks for them.
            r = rd.read(&mut buf) => {
                let n = match r {
                    Ok(0) => { fail("link closed".into()); return; }
                    Err(e) => { fail(format!("read: {e}")); return; }
                    Ok(n) => n,
                };
                let now_s = clock.now_s();
                let mut s = lock(&shared);
                decoder.push(&buf[..n], |m| {
                    if let Ok(m) = m {
                        absorb(&mut s, m, now_s, &mut beats);
                    }
                });
                drop(s);
                notify.notify_waiters();
            }
            msg = rx.recv() => {
                let Some(msg) = msg else {
                    // Every handle dropped: stop the motor and end.
                    let stop = HostToMcu::Stop { seq: seq.fetch_add(1, Ordering::SeqCst) };
                    if let Ok(f) = encode(&stop) {
                        let _ = wr.write_all(f.as_bytes()).await;
                        let _ = wr.flush().await;
                    }
                    return;
                };
                if let Ok(f) = encode(&msg) {
                    if let Err(e) = wr.write_all(f.as_bytes()).await {
                        fail(format!("write: {e}"));
                        return;
                    }
                }
            }
            _ = clock.sleep_until_s(next_beat), if !lost => {
                // Never catch up after a stall: a burst of heartbeats with no chance to read
                // their Acks would look like a lost MCU.
                next_beat = (next_beat + period_s).max(clock.now_s() + 0.5 * period_s);
                let armed = lock(&shared).version.is_some();
                if !armed {
                    beats.clear();
                } else if beats.len() >= LOST_AFTER_HEARTBEATS && beats.iter().all(|b| !b.1) {
                    lost = true;
                    lock(&shared).lost = Some(format!(
                        "no Ack for {LOST_AFTER_HEARTBEATS} heartbeats in a row"
                    ));
                    notify.notify_waiters();
                    tracing::error!("rig MCU lost: no Ack for {LOST_AFTER_HEARTBEATS} heartbeats; sending Stop and no more heartbeats");
                    let stop = HostToMcu::Stop { seq: seq.fetch_add(1, Ordering::SeqCst) };
                    if let Ok(f) = encode(&stop) {
                        let _ = wr.write_all(f.as_bytes()).await;
                        let _ = wr.flush().await;
                    }
                    continue;
                }
                let q = seq.fetch_add(1, Ordering::SeqCst);
                if armed {
                    beats.push_back((q, false));
                    while beats.len() > LOST_AFTER_HEARTBEATS {
                        beats.pop_front();
                    }
                }
                if let Ok(f) = encode(&HostToMcu::Heartbeat { seq: q }) {
                    if let Err(e) = wr.write_all(f.as_bytes()).await {
                        fail(format!("write: {e}"));
                        return;
                    }
                }
            }
        }
    }
}

impl McuLink {
    /// Open the port at `path`.
    pub async fn open_port(path: &str, baud: u32, clock: Clock) -> DeviceResult<Self> {
        let name = format!("mcu {path}");
        let cannot = |e: tokio_serial::Error| {
            DeviceError::new(
                name.clone(),
                ErrorKind::NotPresent,
                format!("cannot open serial port: {e}; check the port path and permissions"),
            )
        };
        let native = tokio_serial::new(path, baud)
            .open_native()
            .map_err(cannot)?;
        // A second handle on the same port for the motor's stopper: it writes `Stop` itself,
        // from whatever thread, without waiting for the I/O task.
        let mut stop_writer = native.try_clone_native().map_err(cannot)?;
        stop_writer
            .set_timeout(STOP_WRITE_TIMEOUT)
            .map_err(cannot)?;
        let port = tokio_serial::SerialStream::try_from(native).map_err(cannot)?;
        Self::open_with_stop_writer(Box::new(port), Some(Box::new(stop_writer)), name, clock).await
    }

    /// Start a session over `link`: flush, `Hello` (repeated every 250 ms), wait for a
    /// `Version` of this protocol within [`OPEN_TIMEOUT_S`].
    pub async fn open(link: Box<dyn Link>, name: String, clock: Clock) -> DeviceResult<Self> {
        Self::open_with_stop_writer(link, None, name, clock).await
    }

    /// [`McuLink::open`], with a blocking writer on the same port for the motor's stopper (see
    /// [`McuMotor`]'s `stopper`): `Stop` then reaches the wire from the stopping thread itself,
    /// even while the runtime is held up (a panic hook printing a backtrace blocks a worker).
    /// Each frame goes out in one `write`, which a tty does not interleave with the I/O task's.
    pub async fn open_with_stop_writer(
        mut link: Box<dyn Link>,
        stop_writer: Option<Box<dyn std::io::Write + Send>>,
        name: String,
        clock: Clock,
    ) -> DeviceResult<Self> {
        let hello = HostToMcu::Hello {
            protocol_version: PROTOCOL_VERSION,
        };
        let frame = encode(&hello)
            .map_err(|e| DeviceError::new(name.clone(), ErrorKind::Protocol, e.to_string()))?;
        let mut first = vec![0u8];
        first.extend_from_slice(frame.as_bytes());
        link.write_all(&first)
            .await
            .map_err(|e| DeviceError::new(name.clone(), ErrorKind::Io, format!("write: {e}")))?;
        let (tx, rx) = mpsc::unbounded_channel();
        let this = Self {
            name,
            tx,
            seq: Arc::new(AtomicU32::new(1)),
            shared: Arc::new(Mutex::new(Shared::default())),
            notify: Arc::new(Notify::new()),
            clock,
            stop_writer: Arc::new(Mutex::new(stop_writer)),
        };
        tokio::spawn(io_task(
            link,
            rx,
            Arc::clone(&this.seq),
            Arc::clone(&this.shared),
            Arc::clone(&this.notify),
            clock,
        ));
        let deadline = clock.now_s() + OPEN_TIMEOUT_S;
        let mut next_hello = clock.now_s() + 0.25;
        loop {
            let notified = this.notify.notified();
            {
                let s = lock(&this.shared);
                match s.version {
                    Some(v) if v == PROTOCOL_VERSION => return Ok(this.clone()),
                    Some(v) => {
                        return Err(this.err(ErrorKind::Protocol, format!("MCU speaks protocol version {v}, rigd speaks {PROTOCOL_VERSION}: update one of them")))
                    }
                    None => {}
                }
                if let Some(why) = &s.closed {
                    return Err(this.err(ErrorKind::Disconnected, why.clone()));
                }
            }
            let now = clock.now_s();
            if now >= deadline {
                return Err(this.err(ErrorKind::Timeout, format!("no Version reply to Hello within {OPEN_TIMEOUT_S} s; is the MCU firmware running at this baud rate?")));
            }
            if now >= next_hello {
                next_hello = now + 0.25;
                let _ = this.tx.send(hello);
            }
            let _ = clock
                .timeout((deadline.min(next_hello) - now).max(0.0), notified)
                .await;
        }
    }

    fn err(&self, kind: ErrorKind, detail: impl Into<String>) -> DeviceError {
        DeviceError::new(self.name.clone(), kind, detail)
    }

    /// The link's name in errors, e.g. `mcu /dev/ttyACM0`.
    pub fn name(&self) -> &str {
        &self.name
    }

    fn lost_error(&self, s: &Shared) -> Option<DeviceError> {
        if let Some(why) = &s.lost {
            return Some(self.err(
                ErrorKind::Lost,
                format!("MCU lost: {why}; rigd sent Stop and no more heartbeats, so its watchdog stops the motor within {HEARTBEAT_TIMEOUT_MS} ms; the motor's state is unknown"),
            ));
        }
        s.closed.as_ref().map(|why| {
            self.err(
                ErrorKind::Lost,
                format!("MCU lost: {why}; the motor's state is unknown (the MCU's watchdog stops it within {HEARTBEAT_TIMEOUT_MS} ms of the last heartbeat)"),
            )
        })
    }

    fn check(&self, s: &Shared) -> DeviceResult<()> {
        if let Some(e) = self.lost_error(s) {
            return Err(e);
        }
        match s.motor_fault.and_then(unasked_fault) {
            Some((kind, detail)) => Err(self.err(kind, detail)),
            None => Ok(()),
        }
    }

    /// `Ok` while the session is up and no motor fault is latched; otherwise the typed error
    /// ([`ErrorKind::Lost`] for a lost MCU or closed port, the fault's kind otherwise).
    pub fn health(&self) -> DeviceResult<()> {
        self.check(&lock(&self.shared))
    }

    /// Resolves with the error once [`McuLink::health`] fails (at once if it already does).
    pub async fn failed(&self) -> DeviceError {
        loop {
            let notified = self.notify.notified();
            if let Err(e) = self.health() {
                return e;
            }
            notified.await;
        }
    }

    /// Has the MCU been declared lost (or its port closed)?
    pub fn is_lost(&self) -> bool {
        let s = lock(&self.shared);
        s.lost.is_some() || s.closed.is_some()
    }

    /// Send a sequenced message and wait for its `Ack` (or its refusal).
    async fn command(&self, make: impl FnOnce(u32) -> HostToMcu) -> DeviceResult<()> {
        if let Some(e) = self.lost_error(&lock(&self.shared)) {
            return Err(e);
        }
        let seq = self.seq.fetch_add(1, Ordering::SeqCst);
        self.tx
            .send(make(seq))
            .map_err(|_| self.err(ErrorKind::Lost, "MCU link task has ended"))?;
        let deadline = self.clock.now_s() + ACK_TIMEOUT_S;
        loop {
            let notified = self.notify.notified();
            {
                let s = lock(&self.shared);
                if s.acked.contains(&seq) {
                    return Ok(());
                }
                if let Some((_, kind)) = s.refused.iter().find(|(q, _)| *q == seq) {
                    let (k, detail) = refusal(*kind);
                    return Err(self.err(k, detail));
                }
                if let Some(e) = self.lost_error(&s) {
                    return Err(e);
                }
            }
            let left = deadline - self.clock.now_s();
            if left <= 0.0 || self.clock.timeout(left, notified).await.is_none() {
                return Err(self.err(
                    ErrorKind::Timeout,
                    format!("no Ack within {ACK_TIMEOUT_S} s"),
                ));
            }
        }
    }

    /// Has the MCU reported its watchdog stopping the motor?
    pub fn watchdog_tripped(&self) -> bool {
        lock(&self.shared).watchdog_tripped
    }

    /// Load-cell samples received so far, and how many the MCU's counter says were lost.
    pub fn load_cell_counts(&self) -> (u64, u64) {
        let s = lock(&self.shared);
        (s.samples_total, s.lost_samples)
    }

    /// Frames the MCU reported it could not decode (`Fault { BadFrames(n) }`, summed).
    pub fn bad_frames_reported(&self) -> u64 {
        lock(&self.shared).bad_frames_reported
    }

    /// The load-cell samples numbered `from..` (by arrival since open) that are still
    /// buffered, appended to `out`, with the samples dropped from the buffer before them
    /// counted into the first one's `lost_before`. Returns the next number to ask for, and
    /// whether the MCU reported its ADC not ready since the last sample.
    pub(crate) fn samples_since(&self, from: u64, out: &mut Vec<CountsSample>) -> (u64, bool) {
        let s = lock(&self.shared);
        let total = s.samples_total;
        let oldest = total - s.samples.len() as u64;
        if total > from {
            let start = from.max(oldest);
            let overrun = (start - from).min(u64::from(u32::MAX)) as u32;
            for (k, smp) in s.samples.iter().skip((start - oldest) as usize).enumerate() {
                let mut smp = *smp;
                if k == 0 {
                    smp.lost_before = smp.lost_before.saturating_add(overrun);
                }
                out.push(smp);
            }
        }
        (total, s.load_cell_fault)
    }

    /// Notified whenever something arrives from the MCU (or the link fails).
    pub(crate) fn notifier(&self) -> Arc<Notify> {
        Arc::clone(&self.notify)
    }

    /// The rig clock the link runs on.
    pub fn clock(&self) -> Clock {
        self.clock
    }

    /// The motor driver behind this MCU (put it under a [`super::MotorControl`]); the load
    /// cell's balance is [`super::mcu_balance::McuBalance::on_link`].
    pub fn motor(&self) -> McuMotor {
        McuMotor {
            link: self.clone(),
            duty_bits: Arc::new(AtomicU64::new(0f64.to_bits())),
        }
    }
}

/// The vibration motor's driver on the rig MCU.
#[derive(Debug)]
pub struct McuMotor {
    link: McuLink,
    /// The duty last acknowledged (f64 bits), set to 0 by the stopper too.
    duty_bits: Arc<AtomicU64>,
}

impl McuMotor {
    fn record(&self, duty: f64) {
        self.duty_bits.store(duty.to_bits(), Ordering::SeqCst);
    }
}

impl Device for McuMotor {
    fn name(&self) -> String {
        format!("motor backend {}", self.link.name)
    }
}

#[async_trait]
impl Motor for McuMotor {
    async fn set_duty(&mut self, duty: f64) -> DeviceResult<f64> {
        if duty.is_nan() {
            return Err(DeviceError::new(
                self.name(),
                ErrorKind::InvalidArgument,
                "duty is not a number",
            ));
        }
        let d = duty.clamp(0.0, 1.0);
        if d > 0.0 {
            self.link.health()?;
        }
        let permille = (d * f64::from(MAX_DUTY_PERMILLE)).round() as u16;
        self.link
            .command(|seq| HostToMcu::SetDuty {
                seq,
                duty_permille: permille,
            })
            .await?;
        let applied = f64::from(permille) / f64::from(MAX_DUTY_PERMILLE);
        self.record(applied);
        Ok(applied)
    }

    /// The duty last acknowledged; fails once the MCU is lost or stopped the motor itself.
    async fn duty(&mut self) -> DeviceResult<f64> {
        self.link.health()?;
        Ok(f64::from_bits(self.duty_bits.load(Ordering::SeqCst)))
    }

    /// `Stop`, acknowledged: clears a latched motor fault. Once the MCU is lost this sends
    /// `Stop` anyway and fails with [`ErrorKind::Lost`] (the stop cannot be confirmed).
    async fn stop(&mut self) -> DeviceResult<()> {
        self.record(0.0);
        if self.link.is_lost() {
            let _ = self.link.tx.send(HostToMcu::Stop {
                seq: self.link.seq.fetch_add(1, Ordering::SeqCst),
            });
        }
        self.link.command(|seq| HostToMcu::Stop { seq }).await?;
        lock(&self.link.shared).motor_fault = None;
        Ok(())
    }

    /// Writes `Stop` on the port at once where the link has a stop writer
    /// ([`McuLink::open_port`] does), and queues one for the I/O task too (the only way for a
    /// link without one). From the panic hook the writer is only tried, not waited for.
    fn stopper(&self) -> MotorStopper {
        let tx = self.link.tx.clone();
        let seq = Arc::clone(&self.link.seq);
        let writer = Arc::clone(&self.link.stop_writer);
        let duty_bits = Arc::clone(&self.duty_bits);
        MotorStopper::new(move |cx| {
            duty_bits.store(0f64.to_bits(), Ordering::SeqCst);
            let stop = |seq: &AtomicU32| HostToMcu::Stop {
                seq: seq.fetch_add(1, Ordering::SeqCst),
            };
            if let Some(mut held) = cx.lock(&writer) {
                if let (Some(w), Ok(frame)) = (held.as_mut(), encode(&stop(&seq))) {
                    // One write call: a frame is never split around the I/O task's frames.
                    let _ = w.write(frame.as_bytes());
                }
            }
            let _ = tx.send(stop(&seq));
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(seq: u32) -> McuToHost {
        McuToHost::LoadCellSample {
            seq,
            raw_counts: seq as i32,
            t_us: u64::from(seq) * 100_000,
        }
    }

    #[test]
    fn sample_gaps_count_losses_but_wraps_and_resets_do_not() {
        let mut s = Shared::default();
        let mut beats = VecDeque::new();
        for q in [7, 8, 11, 1011, 5, u32::MAX - 1, 0, 1] {
            absorb(&mut s, sample(q), 0.0, &mut beats);
        }
        // 9, 10 and 12..=1010 lost; 5 after 1011 is an MCU reset, u32::MAX − 1 after 5 a reset
        // too (a jump of over 2^31), and 0 after it wraps past u32::MAX, which is lost.
        let lost: Vec<u32> = s.samples.iter().map(|x| x.lost_before).collect();
        assert_eq!(lost, vec![0, 0, 2, 999, 0, 0, 1, 0]);
        assert_eq!(s.lost_samples, 1002);
        assert_eq!(s.samples_total, 8);
    }

    #[test]
    fn acks_mark_heartbeats_and_faults_latch_only_motor_stops() {
        let mut s = Shared::default();
        let mut beats: VecDeque<(u32, bool)> = [(5, false), (6, false)].into_iter().collect();
        absorb(&mut s, McuToHost::Ack { seq: 6 }, 0.0, &mut beats);
        assert_eq!(beats, [(5, false), (6, true)]);
        let unasked = |kind| McuToHost::Fault { kind, seq: None };
        absorb(&mut s, unasked(FaultKind::BadFrames(4)), 0.0, &mut beats);
        absorb(&mut s, unasked(FaultKind::LoadCellTimeout), 0.0, &mut beats);
        assert_eq!(s.motor_fault, None);
        assert!(s.load_cell_fault);
        absorb(&mut s, unasked(FaultKind::Overcurrent), 0.0, &mut beats);
        absorb(&mut s, unasked(FaultKind::WatchdogExpired), 0.0, &mut beats);
        assert_eq!(
            s.motor_fault,
            Some(FaultKind::Overcurrent),
            "the first one is kept"
        );
        assert!(s.watchdog_tripped);
        absorb(&mut s, sample(1), 0.0, &mut beats);
        assert!(!s.load_cell_fault, "a sample clears the ADC fault");
        // A refusal is for its command only.
        let refused = McuToHost::Fault {
            kind: FaultKind::DutyOutOfRange,
            seq: Some(9),
        };
        absorb(&mut s, refused, 0.0, &mut beats);
        assert_eq!(s.refused, vec![(9, FaultKind::DutyOutOfRange)]);
    }

    #[test]
    fn samples_since_reports_an_overrun_as_lost_samples() {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        rt.block_on(async {
            let (tx, _rx) = mpsc::unbounded_channel();
            let link = McuLink {
                name: "mcu test".into(),
                tx,
                seq: Arc::new(AtomicU32::new(1)),
                shared: Arc::new(Mutex::new(Shared::default())),
                notify: Arc::new(Notify::new()),
                clock: Clock::real(),
                stop_writer: Arc::new(Mutex::new(None)),
            };
            {
                let mut s = lock(&link.shared);
                let mut beats = VecDeque::new();
                for q in 1..=(SAMPLE_BUFFER as u32 + 10) {
                    absorb(&mut s, sample(q), 0.0, &mut beats);
                }
            }
            let mut out = Vec::new();
            let (next, fault) = link.samples_since(0, &mut out);
            assert_eq!(next, SAMPLE_BUFFER as u64 + 10);
            assert!(!fault);
            assert_eq!(out.len(), SAMPLE_BUFFER);
            assert_eq!(
                out[0].lost_before, 10,
                "10 samples fell out of the buffer unread"
            );
            assert_eq!(out[0].seq, Some(11));
            out.clear();
            assert_eq!(link.samples_since(next, &mut out).0, next);
            assert!(out.is_empty());
        });
    }
}
