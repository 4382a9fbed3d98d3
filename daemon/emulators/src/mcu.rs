//! The rig-MCU emulator: `firmware_protocol::mcu::McuModel` on a byte link, on its own wall
//! clock, ticking every 5 ms — so it enforces the 500 ms heartbeat watchdog as firmware would —
//! streaming a load-cell sample every `sample_period_s` (HX711 at 10 samples/s by default) from
//! a programmable mass, and sending `Status` once a second.
//!
//! [`McuControl`] programs it while it runs: the mass on the load cell (and a discharge rate
//! that adds mass while the motor runs), its calibration and noise, and faults — stop sending
//! `Ack` (an MCU that hears but cannot answer), go silent (a pulled cable: nothing in or out,
//! the watchdog still running), report the ADC not ready, or send a fault of any kind.

use crate::SplitMix64;
use firmware_protocol::mcu::{
    encode, FaultKind, FirmwareVersion, FrameDecoder, HostToMcu, McuModel, McuToHost,
    MAX_DUTY_PERMILLE,
};
use std::sync::{Arc, Mutex};
use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};
use tokio::time::{Duration, Instant};

/// What the emulator did, for the tests.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct McuLog {
    /// Every duty change: (when, permille).
    pub duty_changes: Vec<(std::time::Instant, u16)>,
    /// Host messages received.
    pub received: Vec<HostToMcu>,
    /// Times the watchdog stopped the motor.
    pub watchdog_trips: u32,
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
        self.received
            .iter()
            .filter(|m| matches!(m, HostToMcu::Heartbeat { .. }))
            .count()
    }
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
    let mut model = McuModel::new(FirmwareVersion {
        major: 0,
        minor: 2,
        patch: 0,
    });
    let mut decoder: FrameDecoder<HostToMcu> = FrameDecoder::new();
    let mut tick = tokio::time::interval(Duration::from_millis(5));
    let mut buf = [0u8; 256];
    let mut last_duty = 0u16;
    let mut sample_seq = 0u32;
    let mut next_sample = control.lock().map(|c| c.sample_period_s).unwrap_or(0.1);
    let mut next_status = 1.0;
    let mut next_adc_fault = 0.0;
    let mut last_t = 0.0;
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
                let (mut silent, mut refuse) = (false, None);
                ctl(&mut |c: &mut McuControl| {
                    silent = c.silent;
                    refuse = c.refuse_duty;
                });
                if !silent {
                    let now_us = start.elapsed().as_micros() as u64;
                    let mut msgs = Vec::new();
                    decoder.push(&buf[..n], |m| if let Ok(m) = m { msgs.push(m) });
                    for m in msgs {
                        if let Ok(mut l) = log.lock() { l.received.push(m); }
                        match (m, refuse) {
                            (HostToMcu::SetDuty { seq, .. }, Some(kind)) => {
                                out.push(McuToHost::Fault { kind, seq: Some(seq) });
                            }
                            _ => model.handle(&m, now_us, |r| out.push(r)),
                        }
                    }
                }
            }
            _ = tick.tick() => {
                let now_us = start.elapsed().as_micros() as u64;
                model.tick(now_us, |r| out.push(r));
                let t = start.elapsed().as_secs_f64();
                let dt = t - last_t;
                last_t = t;
                let duty = f64::from(model.duty_permille()) / f64::from(MAX_DUTY_PERMILLE);
                let mut fault = None;
                let mut sample = None;
                ctl(&mut |c: &mut McuControl| {
                    c.mass_g += c.discharge_g_per_s * duty * dt;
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
                    if let Ok(mut l) = log.lock() { l.samples_sent += 1; }
                }
                if let Some(kind) = fault {
                    if matches!(kind, FaultKind::Overcurrent | FaultKind::Other(_) | FaultKind::WatchdogExpired) {
                        // The firmware stops the motor on its own (as Stop would, without the Ack).
                        let mut sink = Vec::new();
                        model.handle(&HostToMcu::Stop { seq: 0 }, now_us, |r| sink.push(r));
                    }
                    out.push(McuToHost::Fault { kind, seq: None });
                }
                if t >= next_status {
                    next_status += 1.0;
                    out.push(model.status());
                }
            }
        }
        let duty = model.duty_permille();
        if duty != last_duty {
            last_duty = duty;
            if let Ok(mut l) = log.lock() {
                l.duty_changes.push((std::time::Instant::now(), duty));
                if duty == 0 && model.watchdog_tripped() {
                    l.watchdog_trips += 1;
                }
            }
        }
        let (mut acks, mut silent) = (true, false);
        ctl(&mut |c: &mut McuControl| {
            acks = c.acks;
            silent = c.silent;
        });
        if silent {
            continue;
        }
        for m in out {
            if !acks && matches!(m, McuToHost::Ack { .. }) {
                continue;
            }
            if let Ok(f) = encode(&m) {
                let _ = tx.write_all(f.as_bytes()).await;
            }
        }
    }
}
