//! The rig-MCU emulator: `firmware_protocol::mcu::McuModel` on a byte link, on its own wall
//! clock, ticking every 5 ms — so it enforces the 500 ms heartbeat watchdog as firmware would —
//! streaming a load-cell sample every `sample_period_s` (HX711 at 10 samples/s by default) from
//! a programmable mass, and sending `Status` once a second.
//!
//! [`McuControl`] programs it while it runs: the mass on the load cell (and a discharge rate
//! that adds mass while the motor runs), its calibration and noise, and faults — stop sending
//! `Ack` (an MCU that hears but cannot answer), go silent (a pulled cable: nothing in or out,
//! the watchdog still running), report the ADC not ready, or send a fault of any kind.
//!
//! [`McuLog`] records what it did on its own clock, the instants at which the model took each
//! message and made each change (the same instant the model was given), so that tests measure
//! real-time behaviour — the watchdog's 500 ms, a stop before a panic unwinds — from what the
//! MCU saw, not from when a loaded test machine got round to looking.

use crate::SplitMix64;
use firmware_protocol::mcu::{
    encode, FaultKind, FirmwareVersion, FrameDecoder, HostToMcu, McuModel, McuToHost,
    MAX_DUTY_PERMILLE,
};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};

/// What the emulator did, for the tests. Every instant is on the emulator's clock: the moment
/// it handed the event to the model (or the model acted on its own, at a tick).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct McuLog {
    /// The emulator's clock origin: `t_us` 0 of its load-cell samples (set when it starts).
    pub started_at: Option<Instant>,
    /// Every duty change: (when, permille).
    pub duty_changes: Vec<(Instant, u16)>,
    /// Host messages received (and handled; see `ignored` for those a silent MCU dropped).
    pub received: Vec<HostToMcu>,
    /// When the model took each `Heartbeat`.
    pub heartbeats_at: Vec<Instant>,
    /// When the model took each `Heartbeat` whose `Ack` was withheld (`acks` off).
    pub unanswered_heartbeats_at: Vec<Instant>,
    /// When the model took each `Stop`.
    pub stops_at: Vec<Instant>,
    /// Messages that reached a silent MCU and were dropped unheard: (when, message).
    pub ignored: Vec<(Instant, HostToMcu)>,
    /// Every time the watchdog stopped the motor.
    pub watchdog_trips: Vec<WatchdogTrip>,
    /// Load-cell samples sent.
    pub samples_sent: u32,
}

impl McuLog {
    /// The duty now applied, permille.
    pub fn duty_now(&self) -> u16 {
        self.duty_changes.last().map(|d| d.1).unwrap_or(0)
    }

    /// Heartbeats received.
    pub fn heartbeats(&self) -> usize {
        self.heartbeats_at.len()
    }

    /// The instant of a load-cell sample's `t_us` (None before the emulator started).
    pub fn instant_of(&self, t_us: u64) -> Option<Instant> {
        self.started_at.map(|t0| t0 + Duration::from_micros(t_us))
    }
}

/// One watchdog trip: when the model stopped the motor, and the instants that bracket its
/// deadline (the last heartbeat + 500 ms).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WatchdogTrip {
    /// When the model stopped the motor.
    pub at: Instant,
    /// The last heartbeat the model had taken (None: it never had one).
    pub last_heartbeat_at: Option<Instant>,
    /// The model's look at the time just before (a tick or a message), when it let the motor
    /// run on.
    pub previous_check_at: Option<Instant>,
}

/// The emulated MCU's programmable state.
#[derive(Debug, Clone, PartialEq)]
pub struct McuControl {
    /// Mass on the load cell, g.
    pub mass_g: f64,
    /// Mass added per second while the motor runs at full duty (scaled by the duty), g/s.
    pub discharge_g_per_s: f64,
    /// ADC counts with nothing on the load cell.
    pub zero_counts: i32,
    /// ADC counts per gram.
    pub counts_per_g: f64,
    /// Standard deviation of the ADC noise, counts.
    pub noise_counts: f64,
    /// Seconds between load-cell samples.
    pub sample_period_s: f64,
    /// Answer accepted commands with `Ack` (false: process them, answer nothing).
    pub acks: bool,
    /// Receive and send nothing (the watchdog keeps running).
    pub silent: bool,
    /// Stop sampling and send `Fault { LoadCellTimeout }` instead, once a second.
    pub adc_not_ready: bool,
    /// Skip this many sample numbers before the next sample (a lost-sample gap), then 0.
    pub skip_samples: u32,
    /// Send this fault (unasked) at the next tick; a motor fault also stops the motor.
    pub inject_fault: Option<FaultKind>,
    /// Refuse every `SetDuty` with `Fault { kind, seq }` (duty unchanged).
    pub refuse_duty: Option<FaultKind>,
}

impl Default for McuControl {
    fn default() -> Self {
        Self {
            mass_g: 0.0,
            discharge_g_per_s: 0.0,
            zero_counts: 1000,
            counts_per_g: 100.0,
            noise_counts: 0.0,
            sample_period_s: 0.1,
            acks: true,
            silent: false,
            adc_not_ready: false,
            skip_samples: 0,
            inject_fault: None,
            refuse_duty: None,
        }
    }
}

impl McuControl {
    /// The counts a mass gives, saturating at the 24-bit limits.
    pub fn counts_for(&self, mass_g: f64) -> i32 {
        let c = f64::from(self.zero_counts) + mass_g * self.counts_per_g;
        if c.is_nan() {
            0
        } else {
            c.round().clamp(-8_388_608.0, 8_388_607.0) as i32
        }
    }
}

/// Run until the link closes (or forever, if the host end stays open and silent), with the
/// default [`McuControl`].
pub async fn run<L: AsyncRead + AsyncWrite + Unpin>(link: L, log: Arc<Mutex<McuLog>>) {
    run_with(link, log, Arc::new(Mutex::new(McuControl::default()))).await
}

/// Run with a programmable [`McuControl`].
pub async fn run_with<L: AsyncRead + AsyncWrite + Unpin>(
    link: L,
    log: Arc<Mutex<McuLog>>,
    control: Arc<Mutex<McuControl>>,
) {
    let (mut rx, mut tx) = tokio::io::split(link);
    let start = Instant::now();
    if let Ok(mut l) = log.lock() {
        l.started_at = Some(start);
    }
    let mut mcu = Recorded::new(start, log.clone());
    let mut decoder: FrameDecoder<HostToMcu> = FrameDecoder::new();
    let mut tick = tokio::time::interval(Duration::from_millis(5));
    let mut buf = [0u8; 256];
    let mut sample_seq = 0u32;
    let mut next_sample = control.lock().map(|c| c.sample_period_s).unwrap_or(0.1);
    let mut next_status = 1.0;
    let mut next_adc_fault = 0.0;
    let mut rng = SplitMix64::new(0x004D_4355);
    let ctl = |f: &mut dyn FnMut(&mut McuControl)| {
        if let Ok(mut c) = control.lock() {
            f(&mut c)
        }
    };
    loop {
        let mut out: Vec<McuToHost> = Vec::new();
        tokio::select! {
            r = rx.read(&mut buf) => {
                let n = match r { Ok(n) if n > 0 => n, _ => 0 };
                if n == 0 {
                    // Host end closed: the MCU keeps running its watchdog; poll again shortly.
                    tokio::time::sleep(Duration::from_millis(5)).await;
                }
                // One look at the faults per chunk: what is heard is answered as it was heard.
                let (mut silent, mut refuse, mut acks) = (false, None, true);
                ctl(&mut |c: &mut McuControl| {
                    silent = c.silent;
                    refuse = c.refuse_duty;
                    acks = c.acks;
                });
                let now = Instant::now();
                let mut msgs = Vec::new();
                decoder.push(&buf[..n], |m| if let Ok(m) = m { msgs.push(m) });
                for m in msgs {
                    if silent {
                        if let Ok(mut l) = log.lock() { l.ignored.push((now, m)); }
                        continue;
                    }
                    if let Ok(mut l) = log.lock() {
                        l.received.push(m);
                        match m {
                            HostToMcu::Heartbeat { .. } => {
                                l.heartbeats_at.push(now);
                                if !acks { l.unanswered_heartbeats_at.push(now); }
                            }
                            HostToMcu::Stop { .. } => l.stops_at.push(now),
                            _ => {}
                        }
                    }
                    match (m, refuse) {
                        (HostToMcu::SetDuty { seq, .. }, Some(kind)) => {
                            out.push(McuToHost::Fault { kind, seq: Some(seq) });
                        }
                        _ => mcu.handle(&m, now, &control, &mut out),
                    }
                }
                if !acks {
                    out.retain(|m| !matches!(m, McuToHost::Ack { .. }));
                }
                if silent {
                    continue;
                }
            }
            _ = tick.tick() => {
                let now = Instant::now();
                mcu.tick(now, &control, &mut out);
                let t = now.duration_since(start).as_secs_f64();
                let now_us = mcu.us(now);
                let mut fault = None;
                let mut sample = None;
                let mut silent = false;
                ctl(&mut |c: &mut McuControl| {
                    silent = c.silent;
                    fault = c.inject_fault.take();
                    if c.adc_not_ready {
                        if t >= next_adc_fault {
                            next_adc_fault = t + 1.0;
                            out.push(McuToHost::Fault { kind: FaultKind::LoadCellTimeout, seq: None });
                        }
                        next_sample = t + c.sample_period_s;
                    } else if t >= next_sample {
                        next_sample += c.sample_period_s.max(0.001);
                        sample_seq = sample_seq.wrapping_add(1 + std::mem::take(&mut c.skip_samples));
                        let noise = c.noise_counts * rng.normal();
                        sample = Some(c.counts_for(c.mass_g + noise / c.counts_per_g));
                    }
                });
                if let Some(raw_counts) = sample {
                    out.push(McuToHost::LoadCellSample { seq: sample_seq, raw_counts, t_us: now_us });
                    if !silent {
                        if let Ok(mut l) = log.lock() { l.samples_sent += 1; }
                    }
                }
                if let Some(kind) = fault {
                    if matches!(kind, FaultKind::Overcurrent | FaultKind::Other(_) | FaultKind::WatchdogExpired) {
                        // The firmware stops the motor on its own (as Stop would, without the Ack).
                        let mut sink = Vec::new();
                        mcu.handle(&HostToMcu::Stop { seq: 0 }, now, &control, &mut sink);
                    }
                    out.push(McuToHost::Fault { kind, seq: None });
                }
                if t >= next_status {
                    next_status += 1.0;
                    out.push(mcu.model.status());
                }
                if silent {
                    continue;
                }
            }
        }
        for m in out {
            if let Ok(f) = encode(&m) {
                let _ = tx.write_all(f.as_bytes()).await;
            }
        }
    }
}

/// The model with what the log records around it: every call given one instant, the duty
/// changes and watchdog trips it makes at that instant, and the discharge onto the load cell
/// integrated exactly over the duty the model applied between calls.
struct Recorded {
    model: McuModel,
    start: Instant,
    log: Arc<Mutex<McuLog>>,
    last_duty: u16,
    last_heartbeat_at: Option<Instant>,
    last_check_at: Option<Instant>,
}

impl Recorded {
    fn new(start: Instant, log: Arc<Mutex<McuLog>>) -> Self {
        Self {
            model: McuModel::new(FirmwareVersion {
                major: 0,
                minor: 2,
                patch: 0,
            }),
            start,
            log,
            last_duty: 0,
            last_heartbeat_at: None,
            last_check_at: None,
        }
    }

    /// `now` on the model's clock, microseconds since the emulator started.
    fn us(&self, now: Instant) -> u64 {
        now.duration_since(self.start).as_micros() as u64
    }

    /// Add the discharge since the last call, at the duty applied since then.
    fn discharge_until(&mut self, now: Instant, control: &Mutex<McuControl>) {
        let dt = self
            .last_check_at
            .map_or(0.0, |t| now.saturating_duration_since(t).as_secs_f64());
        let duty = f64::from(self.model.duty_permille()) / f64::from(MAX_DUTY_PERMILLE);
        if let Ok(mut c) = control.lock() {
            c.mass_g += c.discharge_g_per_s * duty * dt;
        }
    }

    /// Let the model look at the time (its watchdog), then record what changed.
    fn tick(&mut self, now: Instant, control: &Mutex<McuControl>, out: &mut Vec<McuToHost>) {
        self.discharge_until(now, control);
        let now_us = self.us(now);
        self.model.tick(now_us, |r| out.push(r));
        self.note(now);
    }

    /// Hand `message` to the model at `now` (after a tick at the same instant, so that a trip
    /// is recorded as the watchdog's even when a message clears the latch at once).
    fn handle(
        &mut self,
        message: &HostToMcu,
        now: Instant,
        control: &Mutex<McuControl>,
        out: &mut Vec<McuToHost>,
    ) {
        self.tick(now, control, out);
        self.model.handle(message, self.us(now), |r| out.push(r));
        if matches!(message, HostToMcu::Heartbeat { .. }) {
            self.last_heartbeat_at = Some(now);
        }
        self.note(now);
    }

    fn note(&mut self, now: Instant) {
        let duty = self.model.duty_permille();
        if duty != self.last_duty {
            if let Ok(mut l) = self.log.lock() {
                l.duty_changes.push((now, duty));
                if duty == 0 && self.model.watchdog_tripped() {
                    l.watchdog_trips.push(WatchdogTrip {
                        at: now,
                        last_heartbeat_at: self.last_heartbeat_at,
                        previous_check_at: self.last_check_at,
                    });
                }
            }
            self.last_duty = duty;
        }
        self.last_check_at = Some(now);
    }
}
