//! Open-ended synthesis for simulations: the sensor of [`generate`](super::generate), fed span by
//! span with the motion a simulation computes, and the timing of the BLE notifications that carry
//! its frames.
//!
//! [`generate`](super::generate) knows the whole motion in advance (a [`SynthSpec`](super::SynthSpec)).
//! A simulation does not: the simulated rig's motor speed follows its duty through a lag, so the
//! hopper's motion is known only up to "now". [`SynthStream`] takes it span by span:
//! [`SynthStream::advance`] is told the [`Drive`] (vibration frequency and displacement
//! amplitude) at the end of each span, interpolates both linearly across it, integrates the phase
//! exactly for that ramp, and takes every sample whose time falls in the span (sample `k` at
//! `k / true_rate`, on the caller's clock). Each sample is the same sensor reading as
//! [`generate`](super::generate)'s: the second derivative of `d = A u sin φ + B v cos φ` (chain
//! rule, the amplitude ramp included), gravity on the tilted sensor, a bias, white noise, encoded
//! as a `55 61` frame (clipped at ±16 g). An open-ended stream cannot use the bounded drift of a
//! capture of known length; its bias is a random walk ([`StreamSpec::drift_g_per_sqrt_s`]).
//!
//! [`SynthStream::next_notification`] plans the link: notifications of 1–4 frames (at ≥ 50 Hz;
//! one frame below) sent at the next 7.5 ms connection event after their last frame was sampled,
//! received after a short exponential latency, and held back by host stalls (20–235 ms, one every
//! 2.5 s on average) — the rules of [`generate`](super::generate)'s BLE link, drawn lazily.
//! The caller waits until [`Notification::t_host_s`], advances the motion that far and
//! [`SynthStream::take`]s the notification's samples; a serial link takes every sample as it is
//! sampled ([`SynthStream::take_sampled`]). Motion, sensor and link draw from separate
//! generators seeded from [`StreamSpec::seed`], so the samples do not depend on how the caller
//! slices time into spans or when it asks for notifications.
//!
//! Not simulated here: lost notifications, holes, the way serial reads split the bytes (see
//! [`generate`](super::generate)).

use super::{directions, group_size, SplitMix64};
use firmware_protocol::witmotion::{StreamFrame, STANDARD_GRAVITY_MS2};
use std::collections::VecDeque;
use std::f64::consts::TAU;

/// The motion at one instant: `d(t) = A(t) u sin φ(t) + B(t) v cos φ(t)` and the derivatives the
/// acceleration needs (amplitudes ramp linearly, so their second derivatives are zero).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Kinematics {
    /// φ, rad.
    pub phi: f64,
    /// φ', rad/s.
    pub dphi: f64,
    /// φ'', rad/s².
    pub ddphi: f64,
    /// Major semi-axis A, m.
    pub a_m: f64,
    /// A', m/s.
    pub da_m: f64,
    /// Minor semi-axis B, m.
    pub b_m: f64,
    /// B', m/s.
    pub db_m: f64,
}

impl Kinematics {
    /// The coefficients of `u` and `v` in `d''`, m/s².
    pub(crate) fn accel_coefficients(&self) -> (f64, f64) {
        let (s, c) = self.phi.sin_cos();
        let ka = self.a_m * (-s * self.dphi * self.dphi + c * self.ddphi)
            + 2.0 * self.da_m * c * self.dphi;
        let kb = self.b_m * (-c * self.dphi * self.dphi - s * self.ddphi)
            - 2.0 * self.db_m * s * self.dphi;
        (ka, kb)
    }
}

/// What the sensor reads, g per axis: the motion's acceleration `ka u + kb v` (m/s²), gravity,
/// the bias, and white noise (one standard normal per axis, x then y then z).
pub(crate) fn sensed_g(
    (ka, kb): (f64, f64),
    u: [f64; 3],
    v: [f64; 3],
    gravity_g: [f64; 3],
    bias_g: [f64; 3],
    noise_g: f64,
    rng: &mut SplitMix64,
) -> [f64; 3] {
    let mut acc = [0.0; 3];
    for (i, a) in acc.iter_mut().enumerate() {
        *a = (ka * u[i] + kb * v[i]) / STANDARD_GRAVITY_MS2
            + gravity_g[i]
            + bias_g[i]
            + noise_g * rng.normal();
    }
    acc
}

/// Roll and pitch, degrees, of a sensor that reads `gravity_g` at rest (what its angle outputs
/// show).
pub(crate) fn attitude_deg(g: [f64; 3]) -> (f64, f64) {
    let roll = g[1].atan2(g[2]).to_degrees();
    let pitch = (-g[0])
        .atan2((g[1] * g[1] + g[2] * g[2]).sqrt())
        .to_degrees();
    (roll, pitch)
}

/// What to stream: how the sensor sits on the hopper, how the hopper moves relative to it, and
/// what the sensor adds.
#[derive(Debug, Clone, PartialEq)]
pub struct StreamSpec {
    /// Direction of the motion's major semi-axis in sensor axes (normalised by the stream).
    pub direction: [f64; 3],
    /// Direction of the minor semi-axis (made orthogonal to `direction` by the stream).
    pub minor_direction: [f64; 3],
    /// Minor semi-axis as a fraction of the major one (0: motion along a line).
    pub minor_ratio: f64,
    /// What the sensor reads at rest, g per axis: gravity on the (tilted) sensor.
    pub gravity_g: [f64; 3],
    /// White noise, standard deviation per axis, g.
    pub noise_g: f64,
    /// Bias random walk per axis, g per √s.
    pub drift_g_per_sqrt_s: f64,
    /// Rate the sensor is set to, Hz.
    pub nominal_rate_hz: f64,
    /// True sample rate over nominal (0.993: 198.6 Hz at the 200 Hz setting).
    pub rate_ratio: f64,
    /// Random seed.
    pub seed: u64,
}

impl Default for StreamSpec {
    fn default() -> Self {
        Self {
            direction: [0.0, 0.0, 1.0],
            minor_direction: [1.0, 0.0, 0.0],
            minor_ratio: 0.0,
            gravity_g: [0.0, 0.0, 1.0],
            noise_g: 0.005,
            drift_g_per_sqrt_s: 0.002,
            nominal_rate_hz: 200.0,
            rate_ratio: 0.993,
            seed: 1,
        }
    }
}

/// The vibration at the end of a span.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Drive {
    /// Vibration frequency (motor speed / 60), Hz.
    pub frequency_hz: f64,
    /// Peak displacement along the major semi-axis, mm.
    pub amplitude_mm: f64,
}

/// One sample as the sensor took it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StreamSample {
    /// Index on the sample grid: the sample was taken at `index / true_rate`.
    pub index: u64,
    /// When it was taken, s on the caller's clock.
    pub t_s: f64,
    /// The frame the sensor sent.
    pub frame: StreamFrame,
}

/// One BLE notification: which samples it carries and when it reaches the host.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Notification {
    /// Grid index of its first sample.
    pub first_index: u64,
    /// Frames it carries.
    pub frames: usize,
    /// Host arrival time, s on the caller's clock.
    pub t_host_s: f64,
}

/// BLE connection interval, s.
const CONNECTION_INTERVAL_S: f64 = 0.0075;

/// The incremental generator (see the module docs).
#[derive(Debug, Clone)]
pub struct SynthStream {
    spec: StreamSpec,
    u: [f64; 3],
    v: [f64; 3],
    roll_deg: f64,
    pitch_deg: f64,
    sensor_rng: SplitMix64,
    link_rng: SplitMix64,
    true_rate_hz: f64,
    /// Time reached, s.
    t_s: f64,
    /// Drive and phase at `t_s`.
    drive: Drive,
    phase_rad: f64,
    bias_g: [f64; 3],
    /// Grid index of the next sample to take.
    next_k: u64,
    /// Taken, not yet handed out.
    pending: VecDeque<StreamSample>,
    // link
    next_notified_k: u64,
    event0_s: f64,
    last_arrival_s: f64,
    stall: (f64, f64),
}

impl SynthStream {
    /// A stream whose sensor starts sampling at `t0_s` with the hopper at rest. Out-of-range
    /// fields are forced into range (rates 1–2000 Hz, ratio 0.5–1.5, noise and drift 0–16 g).
    pub fn new(spec: StreamSpec, t0_s: f64) -> Self {
        let spec = sanitised(spec);
        let (u, v) = directions(spec.direction, spec.minor_direction);
        let (roll_deg, pitch_deg) = attitude_deg(spec.gravity_g);
        let mut link_rng = SplitMix64::new(spec.seed ^ 0xB1E0_11AC_5EED_0001);
        let event0_s = link_rng.range(0.0, CONNECTION_INTERVAL_S);
        let first_stall = link_rng.exponential(2.5);
        let stall_len = link_rng.range(0.02, 0.235);
        let t0_s = if t0_s.is_finite() { t0_s } else { 0.0 };
        let mut stream = Self {
            sensor_rng: SplitMix64::new(spec.seed),
            link_rng,
            u,
            v,
            roll_deg,
            pitch_deg,
            true_rate_hz: spec.nominal_rate_hz * spec.rate_ratio,
            t_s: t0_s,
            drive: Drive::default(),
            phase_rad: 0.0,
            bias_g: [0.0; 3],
            next_k: 0,
            pending: VecDeque::new(),
            next_notified_k: 0,
            event0_s,
            last_arrival_s: f64::NEG_INFINITY,
            stall: (t0_s + first_stall, t0_s + first_stall + stall_len),
            spec,
        };
        stream.restart(t0_s);
        stream
    }

    /// The spec (after forcing into range).
    pub fn spec(&self) -> &StreamSpec {
        &self.spec
    }

    /// The rate the sensor is set to, Hz.
    pub fn nominal_rate_hz(&self) -> f64 {
        self.spec.nominal_rate_hz
    }

    /// The rate it really samples at, Hz.
    pub fn true_rate_hz(&self) -> f64 {
        self.true_rate_hz
    }

    /// Time reached, s.
    pub fn t_s(&self) -> f64 {
        self.t_s
    }

    /// Phase of the motion at [`Self::t_s`], rad.
    pub fn phase_rad(&self) -> f64 {
        self.phase_rad
    }

    /// Set the sensor's rate (as its rate command does): sampling goes on from `now_s` on the
    /// new grid; samples not yet taken out are dropped and the link starts afresh.
    pub fn set_nominal_rate_hz(&mut self, nominal_rate_hz: f64, now_s: f64) {
        self.spec.nominal_rate_hz = clamp_or(nominal_rate_hz, 1.0, 2000.0, 200.0);
        self.true_rate_hz = self.spec.nominal_rate_hz * self.spec.rate_ratio;
        self.restart(now_s);
    }

    /// Drop every sample not yet taken out and plan notifications afresh from the first sample
    /// after `now_s` (a new connection). The motion goes on unchanged.
    pub fn restart(&mut self, now_s: f64) {
        let drive = self.drive;
        self.skip(now_s, drive);
        self.pending.clear();
        let from = if self.t_s.is_finite() { self.t_s } else { 0.0 };
        self.next_k = self
            .next_k
            .max((from * self.true_rate_hz).ceil().max(0.0) as u64);
        self.next_notified_k = self.next_k;
        self.last_arrival_s = from;
    }

    /// The time of grid sample `k`, s.
    fn sample_time(&self, k: u64) -> f64 {
        k as f64 / self.true_rate_hz
    }

    /// Move the motion on to `to_s`, where the vibration is `drive` (frequency and amplitude are
    /// interpolated linearly from the previous span's end), taking every sample that falls in the
    /// span. A `to_s` at or before the time reached does nothing; non-finite or negative drive
    /// values count as 0.
    pub fn advance(&mut self, to_s: f64, drive: Drive) {
        if !to_s.is_finite() || to_s <= self.t_s {
            return;
        }
        let end = sane_drive(drive);
        let span = to_s - self.t_s;
        let (f0, f1) = (self.drive.frequency_hz, end.frequency_hz);
        let (a0, a1) = (self.drive.amplitude_mm * 1e-3, end.amplitude_mm * 1e-3);
        let df_dt = (f1 - f0) / span;
        let da_dt = (a1 - a0) / span;
        let ratio = self.spec.minor_ratio;
        loop {
            let t = self.sample_time(self.next_k);
            if t > to_s {
                break;
            }
            let tau = (t - self.t_s).max(0.0);
            let kin = Kinematics {
                phi: self.phase_rad + TAU * (f0 * tau + 0.5 * df_dt * tau * tau),
                dphi: TAU * (f0 + df_dt * tau),
                ddphi: TAU * df_dt,
                a_m: a0 + da_dt * tau,
                da_m: da_dt,
                b_m: ratio * (a0 + da_dt * tau),
                db_m: ratio * da_dt,
            };
            let walk = self.spec.drift_g_per_sqrt_s * (1.0 / self.true_rate_hz).sqrt();
            for b in &mut self.bias_g {
                *b += walk * self.sensor_rng.normal();
            }
            let acc = sensed_g(
                kin.accel_coefficients(),
                self.u,
                self.v,
                self.spec.gravity_g,
                self.bias_g,
                self.spec.noise_g,
                &mut self.sensor_rng,
            );
            let frame =
                StreamFrame::from_physical(acc, [0.0; 3], [self.roll_deg, self.pitch_deg, 0.0]);
            self.pending.push_back(StreamSample {
                index: self.next_k,
                t_s: t,
                frame,
            });
            self.next_k += 1;
        }
        self.end_span(to_s, end);
    }

    /// Move the motion on to `to_s` as [`Self::advance`] does, without taking samples (nobody
    /// listens: the sensor is not connected). The phase goes on, the bias holds, and the sample
    /// grid moves past `to_s`.
    pub fn skip(&mut self, to_s: f64, drive: Drive) {
        if !to_s.is_finite() || to_s <= self.t_s {
            return;
        }
        let mut k = ((to_s * self.true_rate_hz).floor().max(0.0) as u64).max(self.next_k);
        while k > self.next_k && self.sample_time(k - 1) > to_s {
            k -= 1;
        }
        while self.sample_time(k) <= to_s {
            k += 1;
        }
        self.next_k = k;
        self.end_span(to_s, sane_drive(drive));
    }

    /// Close a span at `to_s` where the drive is `end`: phase, drive and time move on.
    fn end_span(&mut self, to_s: f64, end: Drive) {
        let span = to_s - self.t_s;
        let (f0, f1) = (self.drive.frequency_hz, end.frequency_hz);
        self.phase_rad = (self.phase_rad + TAU * (f0 * span + 0.5 * (f1 - f0) * span)) % TAU;
        self.drive = end;
        self.t_s = to_s;
    }

    /// Plan the next notification: how many frames, and when the host receives it.
    pub fn next_notification(&mut self) -> Notification {
        let frames = if self.spec.nominal_rate_hz >= 50.0 {
            group_size(&mut self.link_rng)
        } else {
            1
        };
        let first_index = self.next_notified_k;
        let ready = self.sample_time(first_index + frames as u64 - 1) + 0.0003;
        let event = self.event0_s
            + ((ready - self.event0_s) / CONNECTION_INTERVAL_S)
                .ceil()
                .max(0.0)
                * CONNECTION_INTERVAL_S;
        let mut t = event + 0.0002 + self.link_rng.exponential(0.0008);
        while self.stall.1 <= t {
            let start = self.stall.1 + self.link_rng.exponential(2.5);
            self.stall = (start, start + self.link_rng.range(0.02, 0.235));
        }
        if t >= self.stall.0 {
            t = self.stall.1 + 0.0005;
        }
        t = t.max(self.last_arrival_s + 0.0001);
        self.last_arrival_s = t;
        self.next_notified_k += frames as u64;
        Notification {
            first_index,
            frames,
            t_host_s: t,
        }
    }

    /// Hand out every sample taken and not yet handed out, in order (a serial link sends each
    /// frame as it is sampled, with no notifications to plan).
    pub fn take_sampled(&mut self) -> Vec<StreamSample> {
        self.pending.drain(..).collect()
    }

    /// Hand out the samples of `n` that have been taken (all of them once the motion was advanced
    /// to its arrival time); samples taken before it and never handed out are dropped.
    pub fn take(&mut self, n: &Notification) -> Vec<StreamSample> {
        let end = n.first_index + n.frames as u64;
        while self
            .pending
            .front()
            .is_some_and(|s| s.index < n.first_index)
        {
            self.pending.pop_front();
        }
        let mut out = Vec::with_capacity(n.frames);
        while let Some(s) = self.pending.front() {
            if s.index >= end {
                break;
            }
            out.extend(self.pending.pop_front());
        }
        out
    }
}

fn clamp_or(v: f64, lo: f64, hi: f64, fallback: f64) -> f64 {
    if v.is_finite() {
        v.clamp(lo, hi)
    } else {
        fallback
    }
}

fn sane_drive(drive: Drive) -> Drive {
    Drive {
        frequency_hz: clamp_or(drive.frequency_hz, 0.0, 1e4, 0.0),
        amplitude_mm: clamp_or(drive.amplitude_mm, 0.0, 1e3, 0.0),
    }
}

fn sanitised(spec: StreamSpec) -> StreamSpec {
    let d = StreamSpec::default();
    let fix3 = |v: [f64; 3], fb: [f64; 3]| {
        if v.iter().all(|c| c.is_finite()) {
            v.map(|c| c.clamp(-16.0, 16.0))
        } else {
            fb
        }
    };
    StreamSpec {
        direction: fix3(spec.direction, d.direction),
        minor_direction: fix3(spec.minor_direction, d.minor_direction),
        minor_ratio: clamp_or(spec.minor_ratio, 0.0, 1.0, 0.0),
        gravity_g: fix3(spec.gravity_g, d.gravity_g),
        noise_g: clamp_or(spec.noise_g, 0.0, 16.0, d.noise_g),
        drift_g_per_sqrt_s: clamp_or(spec.drift_g_per_sqrt_s, 0.0, 16.0, d.drift_g_per_sqrt_s),
        nominal_rate_hz: clamp_or(spec.nominal_rate_hz, 1.0, 2000.0, d.nominal_rate_hz),
        rate_ratio: clamp_or(spec.rate_ratio, 0.5, 1.5, d.rate_ratio),
        seed: spec.seed,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::accel::ByteStreamRecorder;
    use crate::{analyze, AnalysisOptions};

    /// Stream `seconds` of a constant drive, advancing in spans of `span_s`, and collect every
    /// notification with its samples.
    fn stream(
        spec: StreamSpec,
        drive: Drive,
        seconds: f64,
        span_s: f64,
    ) -> Vec<(Notification, Vec<StreamSample>)> {
        let mut s = SynthStream::new(spec, 0.0);
        // The drive is reached over the first 10 ms, then held.
        s.advance(0.01, drive);
        let mut out = Vec::new();
        loop {
            let n = s.next_notification();
            if n.t_host_s > seconds {
                return out;
            }
            while s.t_s() < n.t_host_s {
                let to = (s.t_s() + span_s).min(n.t_host_s);
                s.advance(to, drive);
            }
            out.push((n, s.take(&n)));
        }
    }

    #[test]
    fn a_streamed_vibration_analyses_to_the_drive() {
        // Independent reference: the drive given, and (2πf)²A for the clipping: 1.2 mm at
        // 58.33 Hz is 16.4 g, over the ±16 g range with gravity on the axis.
        for (f, a_mm, clips) in [(29.17, 0.2, false), (58.33, 1.2, true)] {
            let drive = Drive {
                frequency_hz: f,
                amplitude_mm: a_mm,
            };
            let got = stream(StreamSpec::default(), drive, 20.0, 0.001);
            let mut rec = ByteStreamRecorder::new(Some(200.0));
            for (n, samples) in &got {
                let mut bytes = Vec::new();
                for s in samples {
                    bytes.extend_from_slice(&s.frame.encode());
                }
                rec.push_chunk(Some(n.t_host_s), &bytes);
            }
            let report = analyze(&rec.finish(), &AnalysisOptions::default()).unwrap();
            assert!(
                (report.frequency_hz - f).abs() < 0.002 * f,
                "{f} Hz: {}",
                report.frequency_hz
            );
            assert!(
                (report.amplitude_mm - a_mm).abs() < 0.02 * a_mm,
                "{a_mm} mm: {}",
                report.amplitude_mm
            );
            let peak_g = (TAU * f).powi(2) * a_mm * 1e-3 / STANDARD_GRAVITY_MS2;
            assert_eq!(peak_g + 1.0 > 16.0, clips);
            assert_eq!(report.clipped_fraction > 0.0, clips, "{f} Hz");
            // 0.993 × 200 Hz, measured from the arrival times.
            assert!(
                (report.sample_rate_hz - 198.6).abs() < 0.3,
                "{}",
                report.sample_rate_hz
            );
        }
    }

    #[test]
    fn samples_do_not_depend_on_how_time_is_sliced() {
        let drive = Drive {
            frequency_hz: 58.33,
            amplitude_mm: 0.8,
        };
        let spec = StreamSpec {
            minor_ratio: 0.25,
            ..StreamSpec::default()
        };
        let fine = stream(spec.clone(), drive, 3.0, 0.0007);
        let coarse = stream(spec, drive, 3.0, 0.05);
        assert_eq!(fine.len(), coarse.len());
        let (mut n, mut differ) = (0, 0);
        for ((na, sa), (nb, sb)) in fine.iter().zip(&coarse) {
            assert_eq!(na, nb, "the link's plan is the same");
            assert_eq!(sa.len(), na.frames);
            for (a, b) in sa.iter().zip(sb) {
                assert_eq!((a.index, a.t_s), (b.index, b.t_s));
                for i in 0..3 {
                    // The phase sums in a different order: at most one count apart.
                    let d = (i32::from(a.frame.acc_raw[i]) - i32::from(b.frame.acc_raw[i])).abs();
                    assert!(d <= 1, "sample {}: {d} counts", a.index);
                    differ += usize::from(d > 0);
                }
                n += 1;
            }
        }
        assert!(n > 500 && differ * 100 < n, "{differ} of {n}");
    }

    #[test]
    fn notifications_carry_1_to_4_frames_in_order_and_arrive_after_sampling() {
        let got = stream(StreamSpec::default(), Drive::default(), 30.0, 0.01);
        let mut next = got[0].0.first_index;
        let mut longest_gap: f64 = 0.0;
        for w in got.windows(2) {
            longest_gap = longest_gap.max(w[1].0.t_host_s - w[0].0.t_host_s);
            assert!(w[1].0.t_host_s > w[0].0.t_host_s);
        }
        for (n, samples) in &got {
            assert!((1..=4).contains(&n.frames));
            assert_eq!(n.first_index, next, "no sample skipped");
            next += n.frames as u64;
            let last = samples.last().unwrap();
            assert!(n.t_host_s > last.t_s);
            assert!(n.t_host_s - last.t_s < 0.25, "{}", n.t_host_s - last.t_s);
        }
        // Host stalls: gaps up to 240 ms, as seen on real links.
        assert!(
            longest_gap > 0.05 && longest_gap < 0.26,
            "longest gap {longest_gap}"
        );
        // At 10 Hz one frame per notification.
        let mut s = SynthStream::new(
            StreamSpec {
                nominal_rate_hz: 10.0,
                ..StreamSpec::default()
            },
            0.0,
        );
        assert!((0..50).all(|_| s.next_notification().frames == 1));
    }

    #[test]
    fn a_ramp_in_speed_is_integrated_into_a_continuous_phase() {
        // Linear ramp 0 → 50 Hz over 2 s: the phase is π·25·t² (closed form), in any slicing.
        let mut s = SynthStream::new(StreamSpec::default(), 0.0);
        let mut t: f64 = 0.0;
        while t < 2.0 - 1e-12 {
            t += 0.013;
            let t_end = t.min(2.0);
            s.advance(
                t_end,
                Drive {
                    frequency_hz: 25.0 * t_end,
                    amplitude_mm: 0.1,
                },
            );
        }
        let want = (std::f64::consts::PI * 25.0 * 4.0) % TAU;
        let d = (s.phase_rad() - want).rem_euclid(TAU);
        assert!(d.min(TAU - d) < 1e-6, "{} vs {want}", s.phase_rad());
    }

    #[test]
    fn skipping_keeps_the_phase_and_takes_nothing() {
        let drive = Drive {
            frequency_hz: 40.0,
            amplitude_mm: 0.5,
        };
        let mut listened = SynthStream::new(StreamSpec::default(), 0.0);
        let mut skipped = SynthStream::new(StreamSpec::default(), 0.0);
        for i in 1..=300 {
            let t = f64::from(i) * 0.01;
            listened.advance(t, drive);
            skipped.skip(t, drive);
        }
        let d = (listened.phase_rad() - skipped.phase_rad()).abs();
        assert!(d < 1e-9 || (TAU - d) < 1e-9, "{d}");
        // On reconnection the next notification starts after the skipped span.
        skipped.restart(3.0);
        let n = skipped.next_notification();
        assert!(n.first_index as f64 / skipped.true_rate_hz() > 3.0);
        skipped.advance(n.t_host_s, drive);
        let got = skipped.take(&n);
        assert_eq!(got.len(), n.frames);
        assert!(got.iter().all(|x| x.t_s > 3.0 && x.t_s < n.t_host_s));
    }

    #[test]
    fn take_sampled_hands_out_every_sample_once_on_the_grid() {
        // Independent reference: sample k at k / (200 Hz × 0.993); 1 s holds samples 0..=198.
        let mut s = SynthStream::new(StreamSpec::default(), 0.0);
        let drive = Drive {
            frequency_hz: 29.17,
            amplitude_mm: 0.2,
        };
        s.advance(0.5, drive);
        let mut got = s.take_sampled();
        s.advance(1.0, drive);
        got.extend(s.take_sampled());
        assert!(s.take_sampled().is_empty(), "each sample once");
        let indices: Vec<u64> = got.iter().map(|x| x.index).collect();
        assert_eq!(indices, (0..=198).collect::<Vec<u64>>());
        for x in &got {
            assert!((x.t_s - x.index as f64 / 198.6).abs() < 1e-12, "{x:?}");
        }
    }

    #[test]
    fn nonsense_is_forced_into_range_without_panic_or_nan() {
        let mut s = SynthStream::new(
            StreamSpec {
                nominal_rate_hz: f64::NAN,
                noise_g: -1.0,
                direction: [0.0; 3],
                ..StreamSpec::default()
            },
            f64::INFINITY,
        );
        s.advance(
            1.0,
            Drive {
                frequency_hz: f64::NAN,
                amplitude_mm: -3.0,
            },
        );
        s.advance(f64::NAN, Drive::default());
        let n = s.next_notification();
        assert!(n.t_host_s.is_finite());
        let taken = s.take(&n);
        assert!(!taken.is_empty());
        assert!(taken.iter().all(|x| x.t_s.is_finite()));
    }
}
