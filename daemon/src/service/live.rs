//! Live publishing: [`Live`] is the bench's [`BenchTap`] and the job's voice. State flows one
//! way: the acquisition task and the runner hand what happens to `Live` (a short lock, a push
//! into a bounded inbox, the status [`Snapshot`] updated), and a publisher thread of its own
//! turns it into [`LiveEvent`]s on the [`LiveHub`] at a pace the pages can draw, on the wall
//! clock whatever the bench's speed:
//! - `accel`: the 200 Hz samples through the web crate's [`Decimator`] (min/max over 80 ms of
//!   bench time); when the bench runs faster than real time, the envelopes of one tick (80 ms of
//!   wall time) are merged into at most [`MAX_ENVELOPES_PER_TICK`], every sample still in one;
//! - `spectrum`: the amplitude spectrum of the last [`SPECTRUM_WINDOW_S`] s, every
//!   [`SPECTRUM_EVERY`] (the analysis crate's [`spectra`], Hann window);
//! - `displacement`: the closed loop's newest tone estimate (frequency, amplitude);
//! - `balance` and `rate`: the newest reading each tick, and the slope of the readings of the
//!   last [`RATE_WINDOW_S`] s;
//! - `state`, `prompt`, `alarm`: from the job, as they come.
//!
//! Nothing here ever waits on a client (the hub's send never blocks) or on the publisher (the
//! inbox drops its oldest samples past [`INBOX_SAMPLES`], for the live view only: the capture is
//! the bench's own). Live `t_s` is the bench clock, Unix seconds.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use firmware_protocol::witmotion::{ACC_FULL_SCALE_G, STANDARD_GRAVITY_MS2};
use rig_analysis::spectrum::{find_peak, spectra};
use rig_web::live::{
    downsample_spectrum, AccelEnvelope, Alarm, AlarmSeverity, Displacement, LiveBalance, LiveRate,
    Prompt, StateChange,
};
use rig_web::{ControlAction, Decimator, LiveEvent, LiveHub, Spectrum};

use super::state::{lock, MotorNow, RunningNow, Snapshot};
use crate::acquisition::tacho::ToneEstimate;
use crate::devices::{AccelSample, AccelSettings, BalanceSample};
use crate::procedure::tap::BenchTap;

/// The publisher's tick (wall time).
pub const TICK: Duration = Duration::from_millis(80);
/// Most `accel` envelopes published a tick.
pub const MAX_ENVELOPES_PER_TICK: usize = 3;
/// The window the live spectrum is taken over, bench s.
pub const SPECTRUM_WINDOW_S: f64 = 2.0;
/// How often a live spectrum is published (wall time).
pub const SPECTRUM_EVERY: Duration = Duration::from_millis(500);
/// Most bins of a live spectrum.
pub const MAX_SPECTRUM_BINS: usize = 320;
/// The window of the live discharge rate, bench s.
pub const RATE_WINDOW_S: f64 = 2.0;
/// Samples the inbox holds for the publisher before it drops the oldest.
pub const INBOX_SAMPLES: usize = 50_000;

/// m/s² per raw count of the accelerometer (32768 counts = 16 g).
const MS2_PER_COUNT: f64 = ACC_FULL_SCALE_G * STANDARD_GRAVITY_MS2 / 32768.0;

/// What the tap has handed over since the publisher's last tick.
#[derive(Debug, Default)]
struct Inbox {
    /// Bench Unix s minus rig s, from the latest clock reading.
    offset_s: Option<f64>,
    /// Samples not yet published: (rig s, m/s²).
    samples: VecDeque<(f64, [f64; 3])>,
    /// Samples dropped because the publisher fell behind (live view only).
    dropped: u64,
    /// Bumped when the stream starts or stops (the decimator starts afresh).
    generation: u64,
    /// (index, rig s) of each chunk's last sample over the last seconds, for the rate.
    arrivals: VecDeque<(u64, f64)>,
    /// Balance readings not yet published.
    balance: Vec<BalanceSample>,
    /// The newest tone estimate (rig s), not yet published.
    tone: Option<(f64, ToneEstimate)>,
}

impl Inbox {
    /// This tick's share: the new samples, readings and tone (taken), the clock, generation
    /// and arrival history (copied: they outlive the tick).
    fn drain(&mut self) -> Batch {
        Batch {
            offset_s: self.offset_s,
            generation: self.generation,
            samples: std::mem::take(&mut self.samples),
            dropped: self.dropped,
            arrivals: self.arrivals.iter().copied().collect(),
            balance: std::mem::take(&mut self.balance),
            tone: self.tone.take(),
        }
    }
}

/// What the publisher gets each tick (see [`Inbox`]).
#[derive(Debug, Default)]
struct Batch {
    offset_s: Option<f64>,
    generation: u64,
    samples: VecDeque<(f64, [f64; 3])>,
    dropped: u64,
    arrivals: VecDeque<(u64, f64)>,
    balance: Vec<BalanceSample>,
    tone: Option<(f64, ToneEstimate)>,
}

/// The live side of the server (see the module docs).
#[derive(Debug)]
pub struct Live {
    hub: LiveHub,
    snapshot: Mutex<Snapshot>,
    inbox: Mutex<Inbox>,
    closed: AtomicBool,
}

impl Live {
    /// A live side publishing into `hub`; start its publisher with [`Live::spawn_publisher`].
    pub fn new(hub: LiveHub) -> Arc<Self> {
        Arc::new(Self {
            hub,
            snapshot: Mutex::new(Snapshot::default()),
            inbox: Mutex::new(Inbox::default()),
            closed: AtomicBool::new(false),
        })
    }

    /// The hub.
    pub fn hub(&self) -> &LiveHub {
        &self.hub
    }

    /// A copy of the status snapshot.
    pub fn snapshot(&self) -> Snapshot {
        lock(&self.snapshot).clone()
    }

    /// Change the snapshot.
    pub fn update(&self, f: impl FnOnce(&mut Snapshot)) {
        f(&mut lock(&self.snapshot));
    }

    /// The bench clock now, Unix s (its latest reading, else the wall clock).
    pub fn now_s(&self) -> f64 {
        lock(&self.snapshot).bench_now_s()
    }

    /// Stop publishing and end every live subscription (for the shutdown).
    pub fn close(&self) {
        self.closed.store(true, Ordering::SeqCst);
        self.hub.close();
    }

    /// Has [`Live::close`] been called?
    pub fn is_closed(&self) -> bool {
        self.closed.load(Ordering::SeqCst)
    }

    /// Start the publisher thread; it ends after [`Live::close`].
    pub fn spawn_publisher(self: &Arc<Self>) -> std::io::Result<std::thread::JoinHandle<()>> {
        let me = Arc::clone(self);
        std::thread::Builder::new()
            .name("rigd-live".into())
            .spawn(move || me.publish_loop())
    }

    /// The replicate procedure entered `state` (`idle` when nothing runs any more).
    pub fn state(&self, change: StateChange) {
        self.hub.publish(LiveEvent::State(change));
    }

    /// A state change now, on the bench clock, with the snapshot's running entry updated.
    #[allow(clippy::too_many_arguments)]
    pub fn enter_state(
        &self,
        campaign_id: Option<i64>,
        run_id: Option<i64>,
        treatment: Option<&str>,
        from: Option<&str>,
        state: &str,
        remaining_s: Option<f64>,
        reason: Option<&str>,
    ) {
        let t_s = {
            let mut s = lock(&self.snapshot);
            let t_s = s.bench_now_s();
            let deadline = remaining_s.map(|r| t_s + r);
            match s.running.as_mut() {
                Some(r) => {
                    r.campaign_id = campaign_id.or(r.campaign_id);
                    r.run_id = run_id;
                    r.treatment = treatment.map(str::to_string);
                    r.state = state.to_string();
                    r.deadline_unix_s = deadline;
                }
                None if state != "idle" => {
                    s.running = Some(RunningNow {
                        campaign_id,
                        run_id,
                        treatment: treatment.map(str::to_string),
                        state: state.to_string(),
                        deadline_unix_s: deadline,
                        prompt_open: false,
                        eta_s: None,
                    })
                }
                None => {}
            }
            t_s
        };
        self.state(StateChange {
            t_s,
            campaign_id,
            run_id,
            treatment: treatment.map(str::to_string),
            from: from.map(str::to_string),
            state: state.to_string(),
            remaining_s,
            reason: reason.map(str::to_string),
        });
    }

    /// The time left in the current state, s (the countdown goes on without an event).
    pub fn remaining(&self, remaining_s: Option<f64>) {
        let mut s = lock(&self.snapshot);
        let now = s.bench_now_s();
        if let Some(r) = s.running.as_mut() {
            r.deadline_unix_s = remaining_s.map(|x| now + x);
        }
    }

    /// Ask the operator to load the hopper (`open`), or take the question back.
    pub fn prompt(&self, campaign_id: i64, run_id: Option<i64>, charge_kg: f64, open: bool) {
        let t_s = {
            let mut s = lock(&self.snapshot);
            if let Some(r) = s.running.as_mut() {
                r.prompt_open = open;
            }
            s.bench_now_s()
        };
        self.hub.publish(LiveEvent::Prompt(Prompt {
            t_s,
            campaign_id,
            run_id,
            message: format!("Load {charge_kg:.1} kg of urea into the hopper"),
            action: ControlAction::ConfirmLoad,
            label: format!("load {charge_kg:.1} kg — confirm"),
            open,
        }));
    }

    /// Something is wrong.
    pub fn alarm(&self, severity: AlarmSeverity, source: &str, message: &str) {
        let t_s = self.now_s();
        self.hub.publish(LiveEvent::Alarm(Alarm {
            t_s,
            severity,
            source: source.to_string(),
            message: message.to_string(),
        }));
    }

    /// Nothing runs any more: the snapshot says so (motor stopped at `duty`, read back), the
    /// pages are told `idle`.
    pub fn idle(&self, duty: f64) {
        let t_s = {
            let mut s = lock(&self.snapshot);
            s.running = None;
            s.motor = MotorNow {
                target_rpm: 0.0,
                duty,
                achieved_rpm: None,
            };
            s.accel.settings = None;
            s.bench_now_s()
        };
        self.state(StateChange {
            t_s,
            campaign_id: None,
            run_id: None,
            treatment: None,
            from: None,
            state: "idle".into(),
            remaining_s: None,
            reason: None,
        });
    }

    fn publish_loop(&self) {
        let mut p = Publisher::new();
        while !self.closed.load(Ordering::SeqCst) {
            let tick_start = Instant::now();
            let batch = lock(&self.inbox).drain();
            let rate_hz = p.tick(&self.hub, batch);
            if let Some(rate_hz) = rate_hz {
                lock(&self.snapshot).accel.rate_hz = Some(rate_hz);
            }
            if let Some(r) = p.balance_rate_hz {
                lock(&self.snapshot).balance.rate_hz = Some(r);
            }
            std::thread::sleep(TICK.saturating_sub(tick_start.elapsed()));
        }
    }
}

impl BenchTap for Live {
    fn clock(&self, rig_s: f64, unix_s: f64) {
        if rig_s.is_finite() && unix_s.is_finite() {
            lock(&self.inbox).offset_s = Some(unix_s - rig_s);
            lock(&self.snapshot).bench_unix_s = Some(unix_s);
        }
    }

    fn accel_stream(&self, settings: Option<AccelSettings>) {
        {
            let mut inbox = lock(&self.inbox);
            inbox.generation += 1;
            inbox.arrivals.clear();
        }
        let mut s = lock(&self.snapshot);
        s.accel.settings = settings;
        if settings.is_none() {
            s.accel.rate_hz = None;
        }
    }

    fn accel_info(&self, info: &crate::devices::AccelInfo) {
        if info.battery_v.is_some() {
            lock(&self.snapshot).accel.battery_v = info.battery_v.filter(|v| v.is_finite());
        }
    }

    fn accel(&self, samples: &[AccelSample]) {
        let Some(last) = samples.last() else {
            return;
        };
        {
            let mut inbox = lock(&self.inbox);
            for x in samples {
                let a = x.acc_raw.map(|c| f64::from(c) * MS2_PER_COUNT);
                inbox.samples.push_back((x.t_est_s, a));
            }
            let over = inbox.samples.len().saturating_sub(INBOX_SAMPLES);
            if over > 0 {
                inbox.samples.drain(..over);
                inbox.dropped += over as u64;
            }
            inbox.arrivals.push_back((last.index, last.t_est_s));
            while inbox
                .arrivals
                .front()
                .is_some_and(|(_, t)| *t < last.t_est_s - 5.0)
            {
                inbox.arrivals.pop_front();
            }
        }
        lock(&self.snapshot).accel.heard = Some(Instant::now());
    }

    fn balance(&self, sample: &BalanceSample) {
        {
            let mut inbox = lock(&self.inbox);
            inbox.balance.push(*sample);
            let over = inbox.balance.len().saturating_sub(1000);
            if over > 0 {
                inbox.balance.drain(..over);
            }
        }
        lock(&self.snapshot).balance.heard = Some(Instant::now());
    }

    fn motor(&self, target_rpm: f64, duty: f64) {
        let mut s = lock(&self.snapshot);
        s.motor.target_rpm = target_rpm;
        s.motor.duty = duty;
        if target_rpm <= 0.0 {
            s.motor.achieved_rpm = None;
        }
    }

    fn speed(&self, rig_s: f64, rpm: f64, tone: Option<&ToneEstimate>) {
        if let Some(t) = tone {
            lock(&self.inbox).tone = Some((rig_s, *t));
        }
        let mut s = lock(&self.snapshot);
        if s.motor.target_rpm > 0.0 {
            s.motor.achieved_rpm = Some(rpm);
        }
    }
}

/// The publisher thread's own state.
struct Publisher {
    generation: u64,
    decimator: Decimator,
    /// The last [`SPECTRUM_WINDOW_S`] s of samples (bench Unix s, m/s²).
    window: VecDeque<(f64, [f64; 3])>,
    last_spectrum: Instant,
    /// Balance readings of the last [`RATE_WINDOW_S`] s (Unix s, g).
    balance: VecDeque<(f64, f64)>,
    balance_rate_hz: Option<f64>,
    dropped_told: u64,
}

impl Publisher {
    fn new() -> Self {
        Self {
            generation: 0,
            decimator: Decimator::for_page(),
            window: VecDeque::new(),
            last_spectrum: Instant::now(),
            balance: VecDeque::new(),
            balance_rate_hz: None,
            dropped_told: 0,
        }
    }

    /// Publish one tick's worth; returns the accelerometer's measured rate, if known.
    fn tick(&mut self, hub: &LiveHub, batch: Batch) -> Option<f64> {
        if batch.generation != self.generation {
            self.generation = batch.generation;
            if let Some(env) = self.decimator.flush() {
                hub.publish(LiveEvent::Accel(env));
            }
            self.decimator = Decimator::for_page();
            self.window.clear();
        }
        if batch.dropped > self.dropped_told {
            tracing::debug!(
                dropped = batch.dropped,
                "live view: samples dropped (the publisher fell behind)"
            );
            self.dropped_told = batch.dropped;
        }
        let offset = batch.offset_s?;
        // Acceleration.
        let mut envelopes = Vec::new();
        for (rig_s, a) in batch.samples {
            let t = rig_s + offset;
            self.window.push_back((t, a));
            if let Some(env) = self.decimator.push(t, a) {
                envelopes.push(env);
            }
        }
        if let Some(newest) = self.window.back().map(|(t, _)| *t) {
            while self
                .window
                .front()
                .is_some_and(|(t, _)| *t < newest - SPECTRUM_WINDOW_S)
            {
                self.window.pop_front();
            }
        }
        for env in merge_envelopes(&envelopes, MAX_ENVELOPES_PER_TICK) {
            hub.publish(LiveEvent::Accel(env));
        }
        let rate_hz = measured_rate_hz(&batch.arrivals);
        // Spectrum.
        if self.last_spectrum.elapsed() >= SPECTRUM_EVERY {
            if let (Some(rate), true) = (rate_hz, self.window.len() >= 128) {
                let samples: Vec<[f64; 3]> = self.window.iter().map(|(_, a)| *a).collect();
                let t_end = self.window.back().map_or(0.0, |(t, _)| *t);
                if let Some(sp) = live_spectrum(&samples, rate, t_end) {
                    hub.publish(LiveEvent::Spectrum(downsample_spectrum(
                        &sp,
                        MAX_SPECTRUM_BINS,
                    )));
                }
                self.last_spectrum = Instant::now();
            }
        }
        // Displacement.
        if let Some((rig_s, tone)) = batch.tone {
            hub.publish(LiveEvent::Displacement(Displacement {
                t_s: rig_s + offset,
                amplitude_mm: tone.amplitude_mm,
                frequency_hz: Some(tone.frequency_hz).filter(|f| f.is_finite() && *f > 0.0),
            }));
        }
        // Balance and rate.
        for b in &batch.balance {
            self.balance.push_back((b.t_unix_s, b.mass_g));
        }
        if let Some(newest) = batch.balance.last() {
            while self
                .balance
                .front()
                .is_some_and(|(t, _)| *t < newest.t_unix_s - RATE_WINDOW_S)
            {
                self.balance.pop_front();
            }
            hub.publish(LiveEvent::Balance(LiveBalance {
                t_s: newest.t_unix_s,
                mass_g: newest.mass_g,
                stable: newest.stable,
            }));
            let pts: Vec<(f64, f64)> = self.balance.iter().copied().collect();
            if let Some((t_mid, slope)) = slope(&pts) {
                hub.publish(LiveEvent::Rate(LiveRate {
                    t_s: t_mid,
                    rate_g_per_s: slope,
                }));
            }
            let span = pts.last().map_or(0.0, |p| p.0) - pts.first().map_or(0.0, |p| p.0);
            if pts.len() >= 2 && span > 0.0 {
                self.balance_rate_hz = Some((pts.len() - 1) as f64 / span);
            }
        }
        rate_hz
    }
}

/// The accelerometer's rate from (index, rig s) of chunk ends: samples over time.
fn measured_rate_hz(arrivals: &VecDeque<(u64, f64)>) -> Option<f64> {
    let (i0, t0) = *arrivals.front()?;
    let (i1, t1) = *arrivals.back()?;
    let dt = t1 - t0;
    (dt >= 1.0 && i1 > i0).then(|| (i1 - i0) as f64 / dt)
}

/// At most `max` envelopes from `envelopes` (consecutive windows of one stream): neighbours
/// merged into one that spans them, with the smallest minimum, the largest maximum and every
/// sample counted.
pub fn merge_envelopes(envelopes: &[AccelEnvelope], max: usize) -> Vec<AccelEnvelope> {
    if envelopes.len() <= max || max == 0 {
        return envelopes.to_vec();
    }
    let group = envelopes.len().div_ceil(max);
    envelopes
        .chunks(group)
        .filter_map(|c| {
            let first = c.first()?;
            let mut m = *first;
            // The span from the earliest start to the latest end, whatever the windows' order
            // (a replay's windows can arrive a window apart out of order at a pass boundary).
            let start_s = c.iter().map(|e| e.t_s).fold(f64::INFINITY, f64::min);
            let end_s = c
                .iter()
                .map(|e| e.t_s + e.dt_s)
                .fold(f64::NEG_INFINITY, f64::max);
            m.t_s = start_s;
            m.dt_s = end_s - start_s;
            for e in &c[1..] {
                m.n += e.n;
                for k in 0..3 {
                    m.min_m_s2[k] = m.min_m_s2[k].min(e.min_m_s2[k]);
                    m.max_m_s2[k] = m.max_m_s2[k].max(e.max_m_s2[k]);
                }
            }
            Some(m)
        })
        .collect()
}

/// The amplitude spectrum of uniform samples (m/s², x y z) at `rate_hz`: per bin, the peak
/// amplitude of the vibration over the three axes, `4·√(Σ|X|²)/m` for the Hann-windowed DFT of
/// `m` samples (a sine of amplitude A on one axis reads A at its bin); the mean and the slope
/// (gravity, bias drift) are removed first. The peak is the strongest tone of 5–95 Hz.
pub fn live_spectrum(samples: &[[f64; 3]], rate_hz: f64, t_end_s: f64) -> Option<Spectrum> {
    let m = samples.len();
    if m < 8 || !(rate_hz.is_finite() && rate_hz > 0.0) {
        return None;
    }
    let series: [Vec<f64>; 3] = std::array::from_fn(|k| {
        samples
            .iter()
            .map(|a| a[k] / STANDARD_GRAVITY_MS2)
            .collect()
    });
    let sp = spectra(&series, rate_hz);
    let amplitude_m_s2 = sp
        .power
        .iter()
        .map(|p| 4.0 * p.sqrt() / m as f64 * STANDARD_GRAVITY_MS2)
        .map(|a| if a.is_finite() { a } else { 0.0 })
        .collect();
    let peak_hz = find_peak(&sp, 5.0, 95.0_f64.min(0.475 * rate_hz)).map(|p| p.frequency_hz);
    Some(Spectrum {
        t_s: t_end_s,
        resolution_hz: sp.df(),
        amplitude_m_s2,
        peak_hz,
    })
}

/// The least-squares slope of `(t, y)` points and the middle of their time span; `None` for
/// fewer than 3 points or no time span.
pub fn slope(points: &[(f64, f64)]) -> Option<(f64, f64)> {
    if points.len() < 3 {
        return None;
    }
    let n = points.len() as f64;
    let mt = points.iter().map(|p| p.0).sum::<f64>() / n;
    let my = points.iter().map(|p| p.1).sum::<f64>() / n;
    let sxx: f64 = points.iter().map(|p| (p.0 - mt).powi(2)).sum();
    let sxy: f64 = points.iter().map(|p| (p.0 - mt) * (p.1 - my)).sum();
    let span = points.last()?.0 - points.first()?.0;
    (sxx > 0.0 && span > 0.0).then(|| (points.first().map_or(mt, |p| p.0) + span / 2.0, sxy / sxx))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn env(t_s: f64, n: u32, lo: f64, hi: f64) -> AccelEnvelope {
        AccelEnvelope {
            t_s,
            dt_s: 0.08,
            n,
            min_m_s2: [lo, lo, lo],
            max_m_s2: [hi, hi, hi],
        }
    }

    #[test]
    fn merged_envelopes_span_their_windows_and_keep_every_sample_and_peak() {
        let envs: Vec<AccelEnvelope> = (0..10)
            .map(|i| env(0.08 * f64::from(i), 16, -f64::from(i), f64::from(i)))
            .collect();
        let merged = merge_envelopes(&envs, 3);
        assert_eq!(merged.len(), 3);
        assert_eq!(merged.iter().map(|e| e.n).sum::<u32>(), 160);
        // Groups of 4, 4, 2: the first spans 0–0.32 s, the last 0.64–0.80 s.
        assert!((merged[0].t_s - 0.0).abs() < 1e-12 && (merged[0].dt_s - 0.32).abs() < 1e-12);
        assert!((merged[2].t_s - 0.64).abs() < 1e-12 && (merged[2].dt_s - 0.16).abs() < 1e-12);
        assert_eq!(merged[2].max_m_s2, [9.0; 3]);
        assert_eq!(merged[2].min_m_s2, [-9.0; 3]);
        // Few enough: unchanged.
        assert_eq!(merge_envelopes(&envs[..3], 3), envs[..3].to_vec());
    }

    #[test]
    fn merged_envelopes_out_of_order_span_from_the_earliest_start_to_the_latest_end() {
        // A window a window earlier than the one before it (a replay's pass boundary).
        let envs = [env(1.08, 16, -1.0, 1.0), env(1.00, 5, -2.0, 2.0)];
        let merged = merge_envelopes(&envs, 1);
        assert_eq!(merged.len(), 1);
        assert!((merged[0].t_s - 1.00).abs() < 1e-12, "{:?}", merged[0]);
        assert!((merged[0].dt_s - 0.16).abs() < 1e-12, "{:?}", merged[0]);
        assert_eq!((merged[0].n, merged[0].max_m_s2), (21, [2.0; 3]));
    }

    #[test]
    fn a_sine_reads_its_amplitude_at_its_frequency() {
        // 10 m/s² at 50 Hz on x, 512 samples at 200 Hz: exactly bin 128 of the 512-point DFT
        // (no scalloping), so the Hann window's coherent gain gives the amplitude back; 9.81 on
        // z (gravity) is removed as the mean.
        let rate = 200.0;
        let samples: Vec<[f64; 3]> = (0..512)
            .map(|i| {
                let t = f64::from(i) / rate;
                [10.0 * (std::f64::consts::TAU * 50.0 * t).sin(), 0.0, 9.81]
            })
            .collect();
        let sp = live_spectrum(&samples, rate, 2.56).unwrap();
        assert!((sp.resolution_hz - rate / 512.0).abs() < 1e-12);
        let (k, a) = sp
            .amplitude_m_s2
            .iter()
            .enumerate()
            .max_by(|x, y| x.1.total_cmp(y.1))
            .unwrap();
        assert_eq!(k, 128);
        assert!((a - 10.0).abs() < 0.05, "{a}");
        assert!((sp.peak_hz.unwrap() - 50.0).abs() < 0.2);
        assert!(sp.amplitude_m_s2[0] < 0.05, "gravity is removed");
    }

    #[test]
    fn the_rate_is_the_least_squares_slope() {
        // 12.5 g/s from 100 g, read every 0.1 s.
        let pts: Vec<(f64, f64)> = (0..20)
            .map(|i| (f64::from(i) * 0.1, 100.0 + 12.5 * f64::from(i) * 0.1))
            .collect();
        let (mid, s) = slope(&pts).unwrap();
        assert!((s - 12.5).abs() < 1e-9);
        assert!((mid - 0.95).abs() < 1e-9);
        assert_eq!(slope(&pts[..2]), None);
    }

    #[test]
    fn the_publisher_decimates_what_the_tap_got_and_never_outruns_the_clock() {
        let hub = LiveHub::new(4096);
        let mut rx = rig_web::LiveFeed::subscribe(&hub);
        let live = Live::new(hub.clone());
        live.clock(0.0, 1_000.0);
        live.accel_stream(Some(AccelSettings::RIG_DEFAULT));
        // 2 s of 200 Hz samples, delivered 4 a chunk.
        let samples: Vec<AccelSample> = (0..400u64)
            .map(|i| AccelSample {
                index: i,
                t_est_s: i as f64 / 200.0 + 0.001,
                acc_raw: [if i % 2 == 0 { 1000 } else { -1000 }, 0, 2048],
            })
            .collect();
        for c in samples.chunks(4) {
            live.accel(c);
        }
        let batch = lock(&live.inbox).drain();
        let mut p = Publisher::new();
        let rate = p.tick(&hub, batch);
        assert!(rate.is_some_and(|r| (r - 200.0).abs() < 1.0), "{rate:?}");
        let mut n = 0;
        let mut envelopes = 0;
        while let Ok(e) = rx.try_recv() {
            if let LiveEvent::Accel(a) = &*e {
                envelopes += 1;
                n += a.n;
                assert!(a.t_s >= 1_000.0 && a.t_s < 1_002.0, "bench time: {}", a.t_s);
                assert!((a.max_m_s2[0] - 1000.0 * MS2_PER_COUNT).abs() < 1e-9);
                assert!((a.min_m_s2[0] + 1000.0 * MS2_PER_COUNT).abs() < 1e-9);
            }
        }
        // 2 s of bench time in one tick: at most 3 envelopes, every closed window's samples
        // in them (the open window is still in the decimator).
        assert!(envelopes <= MAX_ENVELOPES_PER_TICK && envelopes > 0);
        assert!(n > 380 && n < 400, "{n}");
    }
}
