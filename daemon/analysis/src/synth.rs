//! Synthetic accelerometer captures with known truth, for tests, benchmarks and demos.
//!
//! [`generate`] turns a [`SynthSpec`] into what a host would have received from a WT9011DCL-BT50
//! set to stream `55 61` frames: the sensor shakes with a programmed motion (a sinusoidal
//! displacement along a direction, optionally elliptical in an oblique plane), sits tilted in
//! gravity, has white noise and a slowly drifting bias, may see the motor speed wander slowly,
//! saturates at ±16 g ([`StreamFrame::from_physical`]), samples at a true rate a little under
//! nominal, and its frames reach the host late and in bursts: BLE notifications of 1–4 frames
//! (host gaps from 0.5 ms up to 240 ms, a few notifications lost) or serial reads split anywhere.
//! Everything is deterministic for a seed. [`SynthTruth`] holds what an ideal analysis finds.
//!
//! [`SynthPreset`] names the study's treatments (and the harder variants the analysis is tested
//! on); [`SynthCapture::record`] feeds the chunks through
//! [`ByteStreamRecorder`] into the analysis input.
//!
//! [`stream`] is the open-ended form of the same generator, for simulations that know the motion
//! only up to "now" (the simulated rig's accelerometer): [`SynthStream`] takes the vibration span
//! by span and plans the BLE notifications that carry its frames.
//!
//! Not simulated: the sensor's low-pass filter (`bandwidth_hz` is only recorded), gyro and angle
//! outputs beyond a static attitude, byte corruption.

// Index loops over the three axes read better than iterator chains in this numeric code.
#![allow(clippy::needless_range_loop)]

pub use rig_config::rng::SplitMix64;

pub mod stream;
pub use stream::{Drive, Notification, StreamSample, StreamSpec, SynthStream};

use crate::accel::{AccelRecord, ByteStreamRecorder};
use crate::Axes;
use firmware_protocol::witmotion::StreamFrame;
use serde::{Deserialize, Serialize};
use std::f64::consts::TAU;

/// How the sensor's frames travelled to the host (a spec's `link`): decides chunking and arrival
/// jitter. Not the daemon's byte link (`rig_daemon::devices::serial::Link`) a driver speaks over.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Transport {
    /// BLE notifications of 1–4 frames, bursty arrival.
    #[default]
    Ble,
    /// 115200-baud serial, reads split anywhere.
    Serial,
}

/// What to synthesise. Missing keys (in JSON/TOML) take the values of [`SynthSpec::default`],
/// which is the low-speed treatment ([`SynthPreset::Low`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SynthSpec {
    /// Vibration frequency (mean, when the speed wanders), Hz.
    pub frequency_hz: f64,
    /// Peak displacement amplitude along the principal direction (major semi-axis), mm.
    pub amplitude_mm: f64,
    /// Peak displacement along the minor semi-axis of the motion ellipse, mm (0: straight line).
    pub minor_amplitude_mm: f64,
    /// Direction of the major semi-axis in sensor axes (normalised by the generator).
    pub direction: [f64; 3],
    /// Direction of the minor semi-axis (made orthogonal to `direction` by the generator).
    pub minor_direction: [f64; 3],
    /// What the sensor reads at rest, g per axis: gravity on the tilted sensor.
    pub gravity_g: [f64; 3],
    /// White noise, standard deviation per axis, g.
    pub noise_g: f64,
    /// Largest excursion of the slowly drifting bias per axis over the capture, g.
    pub bias_drift_g: f64,
    /// Slow frequency modulation of the motor speed: peak deviation as a fraction (0.01 = 1 %).
    pub wander_fraction: f64,
    /// Period of the main wander component, s.
    pub wander_period_s: f64,
    /// BLE notifications (serial: runs of 1–4 frames) that never reach the host.
    pub lost_notifications: usize,
    /// Capture length, s.
    pub duration_s: f64,
    /// Rate the sensor is set to, Hz.
    pub nominal_rate_hz: f64,
    /// Rate the sensor really samples at, Hz.
    pub true_rate_hz: f64,
    /// Random seed.
    pub seed: u64,
    /// How the frames reach the host.
    pub link: Transport,
    /// Sensor bandwidth to record in the capture header, Hz (not simulated).
    pub bandwidth_hz: Option<f64>,
    /// Link-loss holes: spans in which no chunk arrives. The sensor keeps sampling (its sample
    /// index runs on), but the samples it takes in a hole never reach the host.
    pub holes: Vec<SynthHole>,
}

/// A link drop in a synthesised capture.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SynthHole {
    /// Start, s after the first sample.
    pub start_s: f64,
    /// Length, s.
    pub duration_s: f64,
}

/// Default tilt of the sensor: about 8° off level.
const DEFAULT_GRAVITY_G: [f64; 3] = [0.119_3, -0.079_5, 0.989_7];
/// Default shaking direction: mostly along sensor z, a few degrees off.
const DEFAULT_DIRECTION: [f64; 3] = [0.10, 0.05, 0.99];

impl Default for SynthSpec {
    fn default() -> Self {
        Self {
            frequency_hz: 29.17,
            amplitude_mm: 0.2,
            minor_amplitude_mm: 0.0,
            direction: DEFAULT_DIRECTION,
            minor_direction: [1.0, 0.0, 0.0],
            gravity_g: DEFAULT_GRAVITY_G,
            noise_g: 0.005,
            bias_drift_g: 0.02,
            wander_fraction: 0.0,
            wander_period_s: 6.0,
            lost_notifications: 0,
            duration_s: 30.0,
            nominal_rate_hz: 200.0,
            true_rate_hz: 198.6,
            seed: 1,
            link: Transport::Ble,
            bandwidth_hz: None,
            holes: Vec::new(),
        }
    }
}

/// What is wrong with a [`SynthSpec`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SynthError {
    /// A field is out of its range.
    #[error("synth spec: {field} = {value} is out of range ({expected})")]
    OutOfRange {
        /// The field.
        field: &'static str,
        /// Its value.
        value: f64,
        /// What it should be.
        expected: &'static str,
    },
    /// A preset name that does not exist.
    #[error("unknown synth preset {0:?} (known: low, high, oblique, wander, still)")]
    UnknownPreset(String),
}

impl SynthSpec {
    /// The spec of a preset with seed 1.
    pub fn preset(preset: SynthPreset) -> Self {
        preset.spec()
    }

    /// Check every field is finite and in range; [`generate`] clamps what this rejects.
    pub fn validate(&self) -> Result<(), SynthError> {
        let check = |field: &'static str, value: f64, lo: f64, hi: f64, expected: &'static str| {
            if value.is_finite() && value >= lo && value <= hi {
                Ok(())
            } else {
                Err(SynthError::OutOfRange {
                    field,
                    value,
                    expected,
                })
            }
        };
        check("frequency_hz", self.frequency_hz, 0.0, 1e4, "0 to 10000")?;
        check("amplitude_mm", self.amplitude_mm, 0.0, 1e3, "0 to 1000")?;
        check(
            "minor_amplitude_mm",
            self.minor_amplitude_mm,
            0.0,
            self.amplitude_mm.max(0.0),
            "0 to amplitude_mm",
        )?;
        check("noise_g", self.noise_g, 0.0, 16.0, "0 to 16")?;
        check("bias_drift_g", self.bias_drift_g, 0.0, 16.0, "0 to 16")?;
        check(
            "wander_fraction",
            self.wander_fraction,
            0.0,
            0.2,
            "0 to 0.2",
        )?;
        check(
            "wander_period_s",
            self.wander_period_s,
            0.1,
            1e4,
            "0.1 to 10000",
        )?;
        check("duration_s", self.duration_s, 0.0, 3600.0, "0 to 3600")?;
        check(
            "nominal_rate_hz",
            self.nominal_rate_hz,
            1.0,
            2000.0,
            "1 to 2000",
        )?;
        check("true_rate_hz", self.true_rate_hz, 1.0, 2000.0, "1 to 2000")?;
        for (field, v) in [
            ("direction", self.direction),
            ("minor_direction", self.minor_direction),
            ("gravity_g", self.gravity_g),
        ] {
            for c in v {
                check(field, c, -16.0, 16.0, "finite, within ±16")?;
            }
        }
        let norm = self.direction.iter().map(|c| c * c).sum::<f64>().sqrt();
        check("direction (length)", norm, 1e-9, f64::INFINITY, "non-zero")?;
        if let Some(bw) = self.bandwidth_hz {
            check("bandwidth_hz", bw, 0.0, 1e4, "0 to 10000")?;
        }
        for h in &self.holes {
            check("holes.start_s", h.start_s, 0.0, 3600.0, "0 to 3600")?;
            check("holes.duration_s", h.duration_s, 0.0, 3600.0, "0 to 3600")?;
        }
        Ok(())
    }
}

/// Named specs: the study's treatments and the harder variants the analysis is tested on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SynthPreset {
    /// Low setting: 1750 r/min = 29.17 Hz, 0.2 mm, along (about) sensor z.
    Low,
    /// High setting: 3500 r/min = 58.33 Hz, 1.2 mm = 16.4 g: with gravity the crest clips at 16 g.
    High,
    /// Oblique elliptical motion at 58.33 Hz: 0.8 mm major, 0.35 mm minor semi-axis.
    Oblique,
    /// High setting with the speed wandering ±1 % and three notifications lost.
    Wander,
    /// The no-vibration treatment: gravity, noise and drift only (the analysis finds no tone).
    Still,
}

impl SynthPreset {
    /// Every preset.
    pub const ALL: [SynthPreset; 5] = [
        SynthPreset::Low,
        SynthPreset::High,
        SynthPreset::Oblique,
        SynthPreset::Wander,
        SynthPreset::Still,
    ];

    /// The preset's name as on the command line.
    pub fn name(self) -> &'static str {
        match self {
            SynthPreset::Low => "low",
            SynthPreset::High => "high",
            SynthPreset::Oblique => "oblique",
            SynthPreset::Wander => "wander",
            SynthPreset::Still => "still",
        }
    }

    /// One line on what it is.
    pub fn description(self) -> &'static str {
        match self {
            SynthPreset::Low => "29.17 Hz (1750 r/min), 0.2 mm peak, near sensor z",
            SynthPreset::High => "58.33 Hz (3500 r/min), 1.2 mm peak, crest clipped at 16 g",
            SynthPreset::Oblique => "58.33 Hz, oblique ellipse 0.8 mm x 0.35 mm",
            SynthPreset::Wander => "58.33 Hz, 1.2 mm, speed wanders ±1 %, 3 notifications lost",
            SynthPreset::Still => "no vibration: gravity, noise and drift only",
        }
    }

    /// Its spec (seed 1, 30 s, nominal 200 Hz, true 198.6 Hz, BLE).
    pub fn spec(self) -> SynthSpec {
        let base = SynthSpec::default();
        match self {
            SynthPreset::Low => base,
            SynthPreset::High => SynthSpec {
                frequency_hz: 58.33,
                amplitude_mm: 1.2,
                ..base
            },
            SynthPreset::Oblique => SynthSpec {
                frequency_hz: 58.33,
                amplitude_mm: 0.8,
                minor_amplitude_mm: 0.35,
                direction: [0.62, 0.30, 0.72],
                minor_direction: [-0.45, 0.89, 0.0],
                ..base
            },
            SynthPreset::Wander => SynthSpec {
                frequency_hz: 58.33,
                amplitude_mm: 1.2,
                wander_fraction: 0.01,
                wander_period_s: 6.0,
                lost_notifications: 3,
                ..base
            },
            SynthPreset::Still => SynthSpec {
                amplitude_mm: 0.0,
                ..base
            },
        }
    }
}

impl std::str::FromStr for SynthPreset {
    type Err = SynthError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        SynthPreset::ALL
            .into_iter()
            .find(|p| p.name().eq_ignore_ascii_case(s.trim()))
            .ok_or_else(|| SynthError::UnknownPreset(s.to_string()))
    }
}

impl std::fmt::Display for SynthPreset {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// One chunk as the host would receive it.
#[derive(Debug, Clone, PartialEq)]
pub struct SynthChunk {
    /// Host arrival time, s since capture start.
    pub t_host_s: f64,
    /// The bytes received.
    pub bytes: Vec<u8>,
}

/// The truth behind a synthetic capture: what an ideal analysis should report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SynthTruth {
    /// Mean vibration frequency over the capture (total phase / time), Hz.
    pub frequency_hz: f64,
    /// Motor speed, r/min (60 × frequency).
    pub speed_rpm: f64,
    /// Peak amplitude along the principal direction (major semi-axis), mm.
    pub amplitude_mm: f64,
    /// Peak amplitude along the minor semi-axis, mm.
    pub minor_amplitude_mm: f64,
    /// Peak-to-peak displacement along the principal direction, mm.
    pub displacement_pp_mm: f64,
    /// RMS displacement along the principal direction, mm.
    pub displacement_rms_mm: f64,
    /// Peak vibration acceleration, (2πf)² × amplitude, m/s².
    pub peak_accel_ms2: f64,
    /// RMS velocity along the principal direction, mm/s.
    pub rms_velocity_mm_s: f64,
    /// Peak displacement amplitude per sensor axis, mm.
    pub axes: Axes,
    /// Unit vector of the principal direction, sensor axes.
    pub direction: [f64; 3],
    /// True sample rate, Hz.
    pub sample_rate_hz: f64,
    /// Rate the sensor was set to, Hz.
    pub nominal_rate_hz: f64,
    /// Samples the sensor took.
    pub samples_generated: usize,
    /// Samples that reached the host.
    pub samples: usize,
    /// Samples lost with dropped notifications.
    pub lost_samples: usize,
    /// Notifications (serial: frame runs) dropped.
    pub lost_notifications: usize,
    /// Fraction of received samples with at least one axis at ±16 g.
    pub clipped_fraction: f64,
    /// Peak speed deviation as a fraction.
    pub wander_fraction: f64,
    /// Sampled span, s.
    pub duration_s: f64,
}

/// A synthetic capture: what the host received, and the truth.
#[derive(Debug, Clone, PartialEq)]
pub struct SynthCapture {
    /// The spec it was made from (after clamping).
    pub spec: SynthSpec,
    /// The received chunks in order.
    pub chunks: Vec<SynthChunk>,
    /// What an ideal analysis should find.
    pub truth: SynthTruth,
}

impl SynthCapture {
    /// The chunks decoded into the analysis input (nominal rate and bandwidth from the spec).
    pub fn record(&self) -> AccelRecord {
        let mut rec = ByteStreamRecorder::new(Some(self.spec.nominal_rate_hz));
        for c in &self.chunks {
            rec.push_chunk(Some(c.t_host_s), &c.bytes);
        }
        let mut record = rec.finish();
        record.bandwidth_hz = self.spec.bandwidth_hz;
        record
    }
}

fn clamp_or(v: f64, lo: f64, hi: f64, fallback: f64) -> f64 {
    if v.is_finite() {
        v.clamp(lo, hi)
    } else {
        fallback
    }
}

fn norm3(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

fn scale3(v: [f64; 3], s: f64) -> [f64; 3] {
    v.map(|c| c * s)
}

fn dot3(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// Unit major and minor directions; the minor made orthogonal to the major.
fn directions(major: [f64; 3], minor: [f64; 3]) -> ([f64; 3], [f64; 3]) {
    let n = norm3(major);
    let u = if n > 1e-9 && n.is_finite() {
        scale3(major, 1.0 / n)
    } else {
        [0.0, 0.0, 1.0]
    };
    let mut candidates = vec![minor, [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
    for c in candidates.drain(..) {
        if !c.iter().all(|x| x.is_finite()) {
            continue;
        }
        let p = dot3(c, u);
        let w = [c[0] - p * u[0], c[1] - p * u[1], c[2] - p * u[2]];
        let wn = norm3(w);
        if wn > 1e-6 {
            return (u, scale3(w, 1.0 / wn));
        }
    }
    (u, [0.0, 0.0, 1.0])
}

/// The spec with every field forced into range (what [`generate`] uses).
fn sanitised(spec: &SynthSpec) -> SynthSpec {
    let d = SynthSpec::default();
    let amplitude_mm = clamp_or(spec.amplitude_mm, 0.0, 1e3, d.amplitude_mm);
    let fix3 = |v: [f64; 3], fb: [f64; 3]| {
        if v.iter().all(|c| c.is_finite()) {
            v.map(|c| c.clamp(-16.0, 16.0))
        } else {
            fb
        }
    };
    SynthSpec {
        frequency_hz: clamp_or(spec.frequency_hz, 0.0, 1e4, d.frequency_hz),
        amplitude_mm,
        minor_amplitude_mm: clamp_or(spec.minor_amplitude_mm, 0.0, amplitude_mm, 0.0),
        direction: fix3(spec.direction, d.direction),
        minor_direction: fix3(spec.minor_direction, d.minor_direction),
        gravity_g: fix3(spec.gravity_g, d.gravity_g),
        noise_g: clamp_or(spec.noise_g, 0.0, 16.0, d.noise_g),
        bias_drift_g: clamp_or(spec.bias_drift_g, 0.0, 16.0, d.bias_drift_g),
        wander_fraction: clamp_or(spec.wander_fraction, 0.0, 0.2, 0.0),
        wander_period_s: clamp_or(spec.wander_period_s, 0.1, 1e4, d.wander_period_s),
        lost_notifications: spec.lost_notifications,
        duration_s: clamp_or(spec.duration_s, 0.0, 3600.0, d.duration_s),
        nominal_rate_hz: clamp_or(spec.nominal_rate_hz, 1.0, 2000.0, d.nominal_rate_hz),
        true_rate_hz: clamp_or(spec.true_rate_hz, 1.0, 2000.0, d.true_rate_hz),
        seed: spec.seed,
        link: spec.link,
        bandwidth_hz: spec.bandwidth_hz.filter(|b| b.is_finite() && *b >= 0.0),
        holes: spec
            .holes
            .iter()
            .filter(|h| {
                h.start_s.is_finite()
                    && h.duration_s.is_finite()
                    && h.start_s >= 0.0
                    && h.duration_s > 0.0
            })
            .copied()
            .collect(),
    }
}

/// The programmed motor phase: constant speed plus a slow two-tone frequency modulation.
struct Phase {
    phi0: f64,
    omega0: f64,
    wander: f64,
    periods: [f64; 2],
    weights: [f64; 2],
    offsets: [f64; 2],
}

impl Phase {
    /// Normalised modulation m(t) (|m| ≤ 1), its integral and its derivative.
    fn modulation(&self, t: f64) -> (f64, f64, f64) {
        let mut m = 0.0;
        let mut int = 0.0;
        let mut dm = 0.0;
        for j in 0..2 {
            let k = TAU / self.periods[j];
            let arg = k * t + self.offsets[j];
            m += self.weights[j] * arg.sin();
            int -= self.weights[j] * arg.cos() / k;
            dm += self.weights[j] * k * arg.cos();
        }
        (m, int, dm)
    }

    /// φ(t), φ'(t), φ''(t).
    fn at(&self, t: f64) -> (f64, f64, f64) {
        let (m, int, dm) = self.modulation(t);
        let (_, int0, _) = self.modulation(0.0);
        let phi = self.phi0 + self.omega0 * (t + self.wander * (int - int0));
        let dphi = self.omega0 * (1.0 + self.wander * m);
        let ddphi = self.omega0 * self.wander * dm;
        (phi, dphi, ddphi)
    }
}

/// Notification group sizes at ≥ 50 Hz: mostly 2 or 4 frames, sometimes 1 or 3.
fn group_size(rng: &mut SplitMix64) -> usize {
    let u = rng.uniform();
    if u < 0.1 {
        1
    } else if u < 0.5 {
        2
    } else if u < 0.6 {
        3
    } else {
        4
    }
}

/// Host stalls: intervals in which nothing is delivered (gaps up to 240 ms).
fn stalls(rng: &mut SplitMix64, end_s: f64) -> Vec<(f64, f64)> {
    let mut out = Vec::new();
    let mut t = rng.exponential(2.5);
    while t < end_s {
        let len = rng.range(0.02, 0.235);
        out.push((t, t + len));
        t += len + rng.exponential(2.5);
    }
    out
}

/// Delay `t` to the end of any stall it falls in.
fn after_stalls(t: f64, stalls: &[(f64, f64)], cursor: &mut usize) -> f64 {
    while *cursor < stalls.len() && stalls[*cursor].1 <= t {
        *cursor += 1;
    }
    match stalls.get(*cursor) {
        Some(&(s, e)) if t >= s && t < e => e,
        _ => t,
    }
}

/// Pick `count` lost groups in the middle 80 % of `n_groups`, spread out.
fn pick_lost(rng: &mut SplitMix64, n_groups: usize, count: usize) -> Vec<usize> {
    if count == 0 || n_groups < 10 {
        return Vec::new();
    }
    let lo = n_groups / 10;
    let span = (n_groups - 2 * lo).max(1);
    let count = count.min(span);
    (0..count)
        .map(|j| {
            let seg_lo = lo + j * span / count;
            let seg_len = (span / count).max(1);
            seg_lo + seg_len / 4 + rng.below((seg_len / 2).max(1))
        })
        .collect()
}

/// Generate a capture. Out-of-range spec fields are clamped (see [`SynthSpec::validate`]).
pub fn generate(spec: &SynthSpec) -> SynthCapture {
    let spec = sanitised(spec);
    let mut rng = SplitMix64::new(spec.seed);
    let rate = spec.true_rate_hz;
    let n = (spec.duration_s * rate).floor() as usize;
    let t_start = rng.range(0.0, 1.0 / rate);
    let (u, v) = directions(spec.direction, spec.minor_direction);
    let a_m = spec.amplitude_mm * 1e-3;
    let b_m = spec.minor_amplitude_mm * 1e-3;
    let phase = Phase {
        phi0: rng.range(0.0, TAU),
        omega0: TAU * spec.frequency_hz,
        wander: spec.wander_fraction,
        periods: [spec.wander_period_s, spec.wander_period_s * 2.37],
        weights: [0.6, 0.4],
        offsets: [rng.range(0.0, TAU), rng.range(0.0, TAU)],
    };
    // Bias drift: a ramp plus a slow sine per axis, at most `bias_drift_g` in size.
    let drift: Vec<(f64, f64, f64, f64)> = (0..3)
        .map(|_| {
            (
                rng.range(-0.5, 0.5),
                rng.range(-0.5, 0.5),
                rng.range(20.0, 60.0),
                rng.range(0.0, TAU),
            )
        })
        .collect();
    let g = spec.gravity_g;
    let (roll, pitch) = stream::attitude_deg(g);
    let duration = spec.duration_s.max(1e-9);

    let sample_t: Vec<f64> = (0..n).map(|k| t_start + k as f64 / rate).collect();
    let mut frames: Vec<StreamFrame> = Vec::with_capacity(n);
    for &t in &sample_t {
        let (phi, dphi, ddphi) = phase.at(t);
        // d = A u sin φ + B v cos φ; d'' by the chain rule (constant amplitudes here).
        let kin = stream::Kinematics {
            phi,
            dphi,
            ddphi,
            a_m,
            da_m: 0.0,
            b_m,
            db_m: 0.0,
        };
        let mut bias = [0.0; 3];
        for i in 0..3 {
            let (r1, r2, pb, th) = drift[i];
            bias[i] = spec.bias_drift_g
                * (r1 * (2.0 * t / duration - 1.0) + r2 * (TAU * t / pb + th).sin());
        }
        let acc = stream::sensed_g(
            kin.accel_coefficients(),
            u,
            v,
            g,
            bias,
            spec.noise_g,
            &mut rng,
        );
        frames.push(StreamFrame::from_physical(
            acc,
            [0.0; 3],
            [roll, pitch, 0.0],
        ));
    }

    let end_s = t_start + n as f64 / rate + 0.5;
    let host_stalls = stalls(&mut rng, end_s);
    let mut kept = vec![true; n];
    // Samples taken while the link is down never arrive.
    let in_hole = |t: f64| {
        spec.holes
            .iter()
            .any(|h| t - t_start >= h.start_s && t - t_start < h.start_s + h.duration_s)
    };
    for (k, &t) in sample_t.iter().enumerate() {
        if in_hole(t) {
            kept[k] = false;
        }
    }
    let lost_groups;
    let chunks = match spec.link {
        Transport::Ble => {
            let mut groups = Vec::new();
            let mut k = 0;
            while k < n {
                let len = group_size(&mut rng).min(n - k);
                groups.push((k, len));
                k += len;
            }
            let lost = pick_lost(&mut rng, groups.len(), spec.lost_notifications);
            lost_groups = lost.len();
            for &gi in &lost {
                let (k0, len) = groups[gi];
                kept[k0..k0 + len].iter_mut().for_each(|x| *x = false);
            }
            let interval = 0.0075;
            let event0 = rng.range(0.0, interval);
            let mut cursor = 0;
            let mut last = 0.0_f64;
            let mut chunks = Vec::with_capacity(groups.len());
            for (gi, &(k0, len)) in groups.iter().enumerate() {
                let ready = sample_t[k0 + len - 1] + 0.0003;
                let event = event0 + ((ready - event0) / interval).ceil().max(0.0) * interval;
                let mut t = event + 0.0002 + rng.exponential(0.0008);
                let stalled = after_stalls(t, &host_stalls, &mut cursor);
                if stalled > t {
                    t = stalled + 0.0005;
                }
                t = t.max(last + 0.0001);
                last = t;
                if lost.contains(&gi) || kept[k0..k0 + len].iter().any(|&k| !k) {
                    kept[k0..k0 + len].iter_mut().for_each(|x| *x = false);
                    continue;
                }
                let mut bytes = Vec::with_capacity(20 * len);
                for f in &frames[k0..k0 + len] {
                    bytes.extend_from_slice(&f.encode());
                }
                chunks.push(SynthChunk { t_host_s: t, bytes });
            }
            chunks
        }
        Transport::Serial => {
            // Overruns: runs of 1–4 frames never sent.
            let runs = pick_lost(&mut rng, n / 3, spec.lost_notifications);
            lost_groups = runs.len();
            for &r in &runs {
                let len = 1 + rng.below(4);
                let k0 = 3 * r;
                kept[k0..(k0 + len).min(n)]
                    .iter_mut()
                    .for_each(|x| *x = false);
            }
            let byte_s = 10.0 / 115_200.0;
            // Time at which each byte of the kept stream has arrived at the host UART.
            let mut bytes = Vec::with_capacity(20 * n);
            let mut byte_t = Vec::with_capacity(20 * n);
            let mut line_free = 0.0_f64;
            for k in 0..n {
                if !kept[k] {
                    continue;
                }
                let start = (sample_t[k] + 0.0001).max(line_free);
                for (j, b) in frames[k].encode().iter().enumerate() {
                    bytes.push(*b);
                    byte_t.push(start + (j + 1) as f64 * byte_s);
                }
                line_free = start + 20.0 * byte_s;
            }
            let mut chunks = Vec::new();
            let mut pos = 0;
            let mut t_read = 0.0;
            let mut cursor = 0;
            while pos < bytes.len() {
                t_read += 0.0002 + rng.exponential(0.002);
                t_read = after_stalls(t_read, &host_stalls, &mut cursor).max(t_read);
                let mut end = pos;
                while end < bytes.len() && byte_t[end] <= t_read {
                    end += 1;
                }
                if end > pos {
                    chunks.push(SynthChunk {
                        t_host_s: t_read,
                        bytes: bytes[pos..end].to_vec(),
                    });
                    pos = end;
                }
            }
            chunks
        }
    };

    let received = kept.iter().filter(|&&k| k).count();
    let clipped = frames
        .iter()
        .zip(&kept)
        .filter(|(f, &k)| k && f.acc_clipped().iter().any(|&c| c))
        .count();
    let (t0, t1) = match (sample_t.first(), sample_t.last()) {
        (Some(&a), Some(&b)) if b > a => (a, b),
        _ => (0.0, 1.0),
    };
    let frequency_hz = if spec.frequency_hz > 0.0 {
        (phase.at(t1).0 - phase.at(t0).0) / (TAU * (t1 - t0))
    } else {
        0.0
    };
    let omega = TAU * frequency_hz;
    let axis = |i: usize| ((a_m * u[i]).powi(2) + (b_m * v[i]).powi(2)).sqrt() * 1e3;
    let truth = SynthTruth {
        frequency_hz,
        speed_rpm: 60.0 * frequency_hz,
        amplitude_mm: spec.amplitude_mm,
        minor_amplitude_mm: spec.minor_amplitude_mm,
        displacement_pp_mm: 2.0 * spec.amplitude_mm,
        displacement_rms_mm: spec.amplitude_mm / 2f64.sqrt(),
        peak_accel_ms2: omega * omega * a_m,
        rms_velocity_mm_s: omega * spec.amplitude_mm / 2f64.sqrt(),
        axes: Axes {
            x: axis(0),
            y: axis(1),
            z: axis(2),
        },
        direction: u,
        sample_rate_hz: rate,
        nominal_rate_hz: spec.nominal_rate_hz,
        samples_generated: n,
        samples: received,
        lost_samples: n - received,
        lost_notifications: lost_groups,
        clipped_fraction: if received > 0 {
            clipped as f64 / received as f64
        } else {
            0.0
        },
        wander_fraction: spec.wander_fraction,
        duration_s: if n > 0 { n as f64 / rate } else { 0.0 },
    };
    SynthCapture {
        spec,
        chunks,
        truth,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_capture_other_seed_other_capture() {
        let spec = SynthSpec {
            duration_s: 3.0,
            ..SynthPreset::Wander.spec()
        };
        let a = generate(&spec);
        let b = generate(&spec);
        assert_eq!(a, b);
        let c = generate(&SynthSpec { seed: 2, ..spec });
        assert_ne!(a.chunks, c.chunks);
    }

    #[test]
    fn ble_chunks_are_1_to_4_frames_with_bursty_monotone_arrival() {
        let cap = generate(&SynthSpec::default());
        let mut gaps = Vec::new();
        for w in cap.chunks.windows(2) {
            assert!(w[1].t_host_s >= w[0].t_host_s);
            gaps.push(w[1].t_host_s - w[0].t_host_s);
        }
        assert!(cap
            .chunks
            .iter()
            .all(|c| c.bytes.len() % 20 == 0 && (20..=80).contains(&c.bytes.len())));
        let max_gap = gaps.iter().cloned().fold(0.0, f64::max);
        assert!(max_gap > 0.05 && max_gap < 0.26, "max gap {max_gap}");
        let record = cap.record();
        assert_eq!(record.len(), cap.truth.samples);
        assert_eq!(cap.truth.samples, cap.truth.samples_generated);
        // Arrival is never earlier than sampling.
        let t0 = 0.0;
        for a in &record.arrivals {
            let last = (a.first_sample + a.samples - 1) as f64;
            assert!(a.t_host_s >= t0 + last / cap.truth.sample_rate_hz);
        }
    }

    #[test]
    fn serial_chunks_split_frames_anywhere() {
        let cap = generate(&SynthSpec {
            link: Transport::Serial,
            duration_s: 5.0,
            ..SynthSpec::default()
        });
        assert!(cap.chunks.iter().any(|c| c.bytes.len() % 20 != 0));
        assert_eq!(cap.record().len(), cap.truth.samples);
    }

    #[test]
    fn high_preset_clips_the_crest_and_wander_loses_samples() {
        let high = generate(&SynthPreset::High.spec());
        assert!(high.truth.clipped_fraction > 0.05 && high.truth.clipped_fraction < 0.25);
        assert!((high.truth.peak_accel_ms2 - 161.2).abs() < 0.5);
        let rec = high.record();
        assert!(rec.clipped.iter().any(|c| c[2]));
        let wander = generate(&SynthPreset::Wander.spec());
        assert_eq!(wander.truth.lost_notifications, 3);
        assert!(wander.truth.lost_samples >= 3 && wander.truth.lost_samples <= 12);
        assert_eq!(wander.record().len(), wander.truth.samples);
    }

    #[test]
    fn validate_rejects_nonsense_and_presets_parse() {
        assert!(SynthSpec::default().validate().is_ok());
        for p in SynthPreset::ALL {
            assert!(p.spec().validate().is_ok(), "{p}");
            assert_eq!(p.name().parse::<SynthPreset>().ok(), Some(p));
        }
        let bad = SynthSpec {
            duration_s: f64::NAN,
            ..SynthSpec::default()
        };
        assert!(matches!(
            bad.validate(),
            Err(SynthError::OutOfRange {
                field: "duration_s",
                ..
            })
        ));
        assert!("fast".parse::<SynthPreset>().is_err());
        // generate never panics on it
        let cap = generate(&bad);
        assert!(!cap.chunks.is_empty());
    }

    #[test]
    fn a_hole_is_a_span_without_chunks_whose_samples_are_lost() {
        for link in [Transport::Ble, Transport::Serial] {
            let spec = SynthSpec {
                link,
                duration_s: 10.0,
                holes: vec![SynthHole {
                    start_s: 4.0,
                    duration_s: 2.0,
                }],
                ..SynthSpec::default()
            };
            let cap = generate(&spec);
            let silence = cap
                .chunks
                .windows(2)
                .map(|w| w[1].t_host_s - w[0].t_host_s)
                .fold(0.0, f64::max);
            assert!((silence - 2.0).abs() < 0.05, "{link:?}: {silence}");
            let want = 2.0 * spec.true_rate_hz;
            let lost = cap.truth.lost_samples as f64;
            assert!((lost - want).abs() <= 8.0, "{link:?}: {lost} vs {want}");
            let bytes: usize = cap.chunks.iter().map(|c| c.bytes.len()).sum();
            assert_eq!(bytes, 20 * cap.truth.samples);
        }
    }

    #[test]
    fn spec_deserialises_with_defaults() {
        let spec: SynthSpec =
            serde_json::from_str(r#"{"frequency_hz": 58.33, "amplitude_mm": 1.2}"#).unwrap();
        assert_eq!(spec.nominal_rate_hz, 200.0);
        assert_eq!(spec.frequency_hz, 58.33);
        assert!(serde_json::from_str::<SynthSpec>(r#"{"frequncy_hz": 1}"#).is_err());
    }
}
