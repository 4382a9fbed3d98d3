//! The rig microcontroller over a serial port: the motor PWM (and, in the message set, the
//! load-cell ADC) behind `firmware_protocol::mcu`'s postcard + COBS + CRC frames.
//!
//! [`McuLink::open`] says `Hello`, checks the protocol version and starts one I/O task that
//! writes queued messages, sends a `Heartbeat` every 100 ms (rig clock) and reads replies.
//! The MCU stops the motor when heartbeats stop for 500 ms — so a SIGKILLed rigd, a hung
//! runtime or a pulled cable stops the motor within half a second. Dropping every handle of the
//! link ends the task after sending `Stop`.

use super::speed_table::SpeedTable;
use super::witmotion_serial::Link;
use super::{DeviceError, DeviceResult, ErrorKind, Motor, MotorStopper};
use crate::clock::Clock;
use async_trait::async_trait;
use firmware_protocol::mcu::{
    encode, FaultKind, FrameDecoder, HostToMcu, McuToHost, HEARTBEAT_INTERVAL_MS,
    MAX_DUTY_PERMILLE, PROTOCOL_VERSION,
};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::{Arc, Mutex};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::sync::{mpsc, Notify};

/// How long a command may wait for its `Ack`, rig seconds.
pub const ACK_TIMEOUT_S: f64 = 0.5;

#[derive(Debug, Default)]
struct Shared {
    acked: Vec<u32>,
    refused: Vec<(u32, FaultKind)>,
    faults: Vec<FaultKind>,
    version: Option<u16>,
    duty_permille: Option<u16>,
    watchdog_tripped: bool,
    closed: Option<String>,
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
            _ = clock.sleep_until_s(next_beat) => {
                next_beat += period_s;
                let hb = HostToMcu::Heartbeat { seq: seq.fetch_add(1, Ordering::SeqCst) };
                if let Ok(f) = encode(&hb) {
                    if let Err(e) = wr.write_all(f.as_bytes()).await {
                        fail(format!("write: {e}"));
                        return;
                    }
                }
            }
            r = rd.read(&mut buf) => {
                let n = match r {
                    Ok(0) => { fail("link closed".into()); return; }
                    Err(e) => { fail(format!("read: {e}")); return; }
                    Ok(n) => n,
                };
                let mut s = lock(&shared);
                decoder.push(&buf[..n], |m| match m {
                    Ok(McuToHost::Ack { seq }) => {
                        s.acked.push(seq);
                        if s.acked.len() > 64 { s.acked.remove(0); }
                    }
                    Ok(McuToHost::Fault { kind, seq: Some(q) }) => s.refused.push((q, kind)),
                    Ok(McuToHost::Fault { kind, seq: None }) => {
                        if kind == FaultKind::WatchdogExpired { s.watchdog_tripped = true; }
                        s.faults.push(kind);
                    }
                    Ok(McuToHost::Status { duty_permille, watchdog_tripped }) => {
                        s.duty_permille = Some(duty_permille);
                        s.watchdog_tripped = watchdog_tripped;
                    }
                    Ok(McuToHost::Version { protocol_version, .. }) => s.version = Some(protocol_version),
                    Ok(McuToHost::LoadCellSample { .. }) | Err(_) => {}
                });
                drop(s);
                notify.notify_waiters();
            }
        }
    }
}

impl McuLink {
    /// Open the port at `path`.
    pub async fn open_port(path: &str, baud: u32, clock: Clock) -> DeviceResult<Self> {
        let name = format!("mcu {path}");
        let port =
            tokio_serial::SerialStream::open(&tokio_serial::new(path, baud)).map_err(|e| {
                DeviceError::new(
                    name.clone(),
                    ErrorKind::NotPresent,
                    format!("cannot open serial port: {e}; check the port path and permissions"),
                )
            })?;
        Self::open(Box::new(port), name, clock).await
    }

    /// Start a session over `link`: flush, `Hello`, wait for a `Version` of this protocol.
    pub async fn open(mut link: Box<dyn Link>, name: String, clock: Clock) -> DeviceResult<Self> {
        let hello = encode(&HostToMcu::Hello {
            protocol_version: PROTOCOL_VERSION,
        })
        .map_err(|e| DeviceError::new(name.clone(), ErrorKind::Protocol, e.to_string()))?;
        let mut first = vec![0u8];
        first.extend_from_slice(hello.as_bytes());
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
        };
        tokio::spawn(io_task(
            link,
            rx,
            Arc::clone(&this.seq),
            Arc::clone(&this.shared),
            Arc::clone(&this.notify),
            clock,
        ));
        let deadline = clock.now_s() + 1.0;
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
            let left = deadline - clock.now_s();
            if left <= 0.0 || clock.timeout(left, notified).await.is_none() {
                return Err(this.err(ErrorKind::Timeout, "no Version reply to Hello within 1 s; is the MCU firmware running at this baud rate?"));
            }
        }
    }

    fn err(&self, kind: ErrorKind, detail: impl Into<String>) -> DeviceError {
        DeviceError::new(self.name.clone(), kind, detail)
    }

    /// Send a sequenced message and wait for its `Ack` (or its refusal).
    async fn command(&self, make: impl FnOnce(u32) -> HostToMcu) -> DeviceResult<()> {
        let seq = self.seq.fetch_add(1, Ordering::SeqCst);
        self.tx
            .send(make(seq))
            .map_err(|_| self.err(ErrorKind::Disconnected, "MCU link task has ended"))?;
        let deadline = self.clock.now_s() + ACK_TIMEOUT_S;
        loop {
            let notified = self.notify.notified();
            {
                let s = lock(&self.shared);
                if s.acked.contains(&seq) {
                    return Ok(());
                }
                if let Some((_, kind)) = s.refused.iter().find(|(q, _)| *q == seq) {
                    return Err(self.err(
                        ErrorKind::Refused,
                        format!("MCU refused the command: {kind:?}"),
                    ));
                }
                if let Some(why) = &s.closed {
                    return Err(self.err(ErrorKind::Disconnected, why.clone()));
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

    /// The motor behind this MCU.
    pub fn motor(&self, duty_min: f64, duty_max: f64, ramp_s: f64, table: SpeedTable) -> McuMotor {
        McuMotor {
            link: self.clone(),
            duty: 0.0,
            duty_min,
            duty_max,
            ramp_s,
            table,
        }
    }
}

/// The vibration motor on the rig MCU.
#[derive(Debug)]
pub struct McuMotor {
    link: McuLink,
    duty: f64,
    duty_min: f64,
    duty_max: f64,
    ramp_s: f64,
    table: SpeedTable,
}

#[async_trait]
impl Motor for McuMotor {
    fn name(&self) -> String {
        format!("motor backend {}", self.link.name)
    }

    async fn set_duty(&mut self, duty: f64) -> DeviceResult<()> {
        if !duty.is_finite() {
            return Err(DeviceError::new(
                self.name(),
                ErrorKind::InvalidArgument,
                "duty is not a number",
            ));
        }
        let d = if duty <= 0.0 {
            0.0
        } else {
            duty.clamp(self.duty_min, self.duty_max)
        };
        let permille = (d * f64::from(MAX_DUTY_PERMILLE)).round() as u16;
        self.link
            .command(|seq| HostToMcu::SetDuty {
                seq,
                duty_permille: permille,
            })
            .await?;
        self.duty = f64::from(permille) / f64::from(MAX_DUTY_PERMILLE);
        Ok(())
    }

    async fn duty(&mut self) -> DeviceResult<f64> {
        Ok(self.duty)
    }

    fn duty_for_rpm(&self, rpm: f64) -> f64 {
        let d = self.table.duty_for_rpm(rpm);
        if d <= 0.0 {
            0.0
        } else {
            d.clamp(self.duty_min, self.duty_max)
        }
    }

    fn ramp_s(&self) -> f64 {
        self.ramp_s
    }

    async fn stop(&mut self) -> DeviceResult<()> {
        self.duty = 0.0;
        self.link.command(|seq| HostToMcu::Stop { seq }).await
    }

    fn stopper(&self) -> MotorStopper {
        let tx = self.link.tx.clone();
        let seq = Arc::clone(&self.link.seq);
        MotorStopper::new(move || {
            let _ = tx.send(HostToMcu::Stop {
                seq: seq.fetch_add(1, Ordering::SeqCst),
            });
        })
    }
}
