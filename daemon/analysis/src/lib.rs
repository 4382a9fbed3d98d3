//! rig-analysis: from accelerometer samples to vibration frequency and displacement amplitude.
//!
//! A library that depends on nothing of the daemon (only on `firmware-protocol` for the sensor's
//! frames, `rig-config` for the workspace's PRNG, and `rig-stats` for the mean and median): it
//! takes plain data, an [`AccelRecord`] and [`AnalysisOptions`], and gives a [`VibrationReport`].
//! Reading captures from files, and their gap events, is the daemon's `capture` module.
//!
//! # Layout
//! - [`accel`]: accelerometer samples as received ([`AccelRecord`]), the one input of the
//!   analysis, and the byte-stream decoder that builds one.
//! - this file: [`analyze`] (the whole record, in named steps), [`analyze_window`] (the last
//!   seconds, for a live tachometer), the options, the report and its errors.
//! - [`timing`]: the true sample rate and the lost samples, from host arrival times.
//! - [`spectrum`]: the uniform series, spectra, the spectral peak and the frequency-domain double
//!   integration.
//! - [`sinefit`]: the windowed, clipping-aware least-squares sine fit.
//! - [`linalg`]: the little linear algebra of the estimators (a dense solver, the axes of the
//!   displacement ellipse, a symmetric 3×3 eigen-decomposition) and quantiles.
//! - [`synth`]: synthetic captures with known truth, for tests, benchmarks and demos.
//!
//! # The analysis
//! [`analyze`] owns everything between an [`AccelRecord`] and a [`VibrationReport`]:
//!
//! 1. **Sample rate** ([`timing`]): frames carry no timestamps, so samples are counted against
//!    host arrival times; the rate is the slope of the lower envelope of (sample index, arrival
//!    time), which bursty, late arrival cannot bias. Steps in that envelope are lost
//!    notifications: later samples move along the sampling grid by the lost count.
//! 2. **Frequency**: the strongest peak of the Hann-windowed spectrum (rustfft, three axes
//!    summed, Gaussian interpolation), refined by the least-squares sine fit.
//! 3. **Amplitude, two ways**: (a) [`spectrum::integrate`], frequency-domain (ω-arithmetic)
//!    double integration band-limited around the tone, which also drops the drift; unbiased at
//!    3–4 samples a cycle, where the trapezoid rule reads about half. (b) [`sinefit`], a
//!    clipping-aware four-parameter least-squares sine fit (IEEE Std 1057) per window of 16
//!    cycles, each window with its own frequency and phase, clipped samples left out, gravity and
//!    bias in the constant term; the windows are combined after rejecting outliers.
//! 4. **Direction**: per-axis complex amplitudes form a 3×2 matrix whose largest singular value
//!    is the major semi-axis of the displacement ellipse, the "principal direction".
//! 5. **Data quality**: clipped fraction, aliasing risk, lost and garbled frames, sensor bandwidth,
//!    plain-word warnings.
//!
//! The headline is the sine fit, unless it failed or the motion is not a steady sine (large fit
//! residual, or window amplitudes that disagree by over 10 %) and nothing is clipped or lost:
//! then the integration. See docs/analysis.md, "The method".
//!
//! For a live tachometer, [`analyze_window`] analyses the last seconds of a growing record; a
//! few seconds at 200 Hz cost well under a millisecond.

// Index loops over the three axes read better than iterator chains in this numeric code.
#![allow(clippy::needless_range_loop)]

pub mod accel;
pub mod linalg;
pub mod sinefit;
pub mod spectrum;
pub mod synth;
pub mod timing;

use accel::{AccelRecord, Arrival};
use firmware_protocol::witmotion::STANDARD_GRAVITY_MS2;
use linalg::{ellipse_axes, orient, quantile};
use rig_stats::descriptive::{mean, median};
use serde::Serialize;
use std::f64::consts::{SQRT_2, TAU};
pub use timing::{Gap, RateSource, Timeline};

/// Fewest samples the analysis accepts.
pub const MIN_SAMPLES: usize = 32;
/// Clipped share above which the integration alone is not trusted (the sine fit must succeed).
pub const HEAVY_CLIPPING: f64 = 0.05;
/// Fewest cycles of the tone the analysis accepts.
pub const MIN_CYCLES: f64 = 4.0;

/// Which amplitude estimator.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Estimator {
    /// Frequency-domain (ω-arithmetic) double integration.
    Integration,
    /// Windowed, clipping-aware least-squares sine fit.
    SineFit,
}

impl Estimator {
    /// The name used in JSON and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Estimator::Integration => "integration",
            Estimator::SineFit => "sine_fit",
        }
    }
}

impl std::fmt::Display for Estimator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Estimator {
    type Err = AnalysisError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim().to_ascii_lowercase().replace('-', "_").as_str() {
            "integration" => Ok(Estimator::Integration),
            "sine_fit" | "sinefit" | "fit" => Ok(Estimator::SineFit),
            other => Err(AnalysisError::InvalidOption {
                option: "estimator",
                reason: format!("{other:?} is not integration or sine_fit"),
            }),
        }
    }
}

/// Knobs of the analysis. `AnalysisOptions::default()` is what `rigd analyze` uses.
#[derive(Debug, Clone, PartialEq)]
pub struct AnalysisOptions {
    /// Use this sample rate instead of estimating it, Hz.
    pub sample_rate_hz: Option<f64>,
    /// Lowest vibration frequency searched, Hz (below it: drift). Default 3 Hz.
    pub min_frequency_hz: f64,
    /// Highest vibration frequency searched, Hz (default: 95 % of Nyquist).
    pub max_frequency_hz: Option<f64>,
    /// Sine-fit window length in cycles of the tone (default 16; at least 48 samples, at most
    /// 2 s).
    pub window_cycles: f64,
    /// Force the headline estimator instead of choosing by data quality.
    pub headline: Option<Estimator>,
    /// Smallest spectral peak-to-median power ratio accepted as a tone (default 100 = 20 dB).
    pub min_peak_to_noise: f64,
    /// Record indices of the first sample after each gap the capture itself reports (the
    /// acquisition core's `gap` events, `next_index`): holes are looked for there even after a
    /// short silence. Empty: holes are found from arrival times alone. The daemon's
    /// `capture::analyze_capture` fills it from a capture's event lines.
    pub known_gaps: Vec<usize>,
}

impl Default for AnalysisOptions {
    fn default() -> Self {
        Self {
            sample_rate_hz: None,
            min_frequency_hz: 3.0,
            max_frequency_hz: None,
            window_cycles: 16.0,
            headline: None,
            min_peak_to_noise: 100.0,
            known_gaps: Vec::new(),
        }
    }
}

/// What went wrong analysing a record.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum AnalysisError {
    /// The record has no samples.
    #[error("no accelerometer samples")]
    NoSamples,
    /// Too few samples to analyse.
    #[error("only {samples} accelerometer samples; at least {needed} needed")]
    TooFewSamples {
        /// Samples present.
        samples: usize,
        /// Samples needed.
        needed: usize,
    },
    /// A sample is NaN or infinite.
    #[error("sample {index} is not a finite number")]
    NonFiniteSample {
        /// Its index in the record.
        index: usize,
    },
    /// The record's per-sample vectors disagree in length.
    #[error("record has {samples} samples but {clipped} clipping flags")]
    InconsistentRecord {
        /// Samples.
        samples: usize,
        /// Clipping flags.
        clipped: usize,
    },
    /// No host arrival times and no nominal rate: the rate is unknown.
    #[error(
        "sample rate unknown: the capture has no arrival times and no nominal rate (give --rate)"
    )]
    NoRate,
    /// An option is out of range.
    #[error("option {option}: {reason}")]
    InvalidOption {
        /// The option.
        option: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// The sample rate is too low for any vibration above the lowest searched frequency.
    #[error("sample rate {rate_hz:.3} Hz is too low to measure vibration above {min_frequency_hz:.1} Hz")]
    RateTooLow {
        /// Sample rate, Hz.
        rate_hz: f64,
        /// Lowest frequency searched, Hz.
        min_frequency_hz: f64,
    },
    /// Every sample is clipped.
    #[error("every sample is clipped at ±16 g: the amplitude cannot be measured")]
    AllClipped,
    /// Too much clipping for the sine fit, and the integration is unreliable with clipping.
    #[error("{percent:.0} % of samples are clipped at ±16 g: too few unclipped samples to fit")]
    TooMuchClipping {
        /// Clipped share, %.
        percent: f64,
    },
    /// No clear spectral peak: no vibration, or it is drowned in noise.
    #[error("no clear vibration tone between {lo_hz:.1} and {hi_hz:.1} Hz (peak only {peak_to_noise_db:.1} dB above the noise; need {needed_db:.0} dB)")]
    NoTone {
        /// Band searched, Hz.
        lo_hz: f64,
        /// Band searched, Hz.
        hi_hz: f64,
        /// Peak over median power, dB.
        peak_to_noise_db: f64,
        /// Threshold, dB.
        needed_db: f64,
    },
    /// The tone sits at or next to the Nyquist frequency: the rate cannot resolve it.
    #[error("tone at {frequency_hz:.2} Hz is too close to the Nyquist frequency {nyquist_hz:.2} Hz of the {rate_hz:.2} Hz sample rate: it cannot be resolved (raise the sensor rate)")]
    ToneNearNyquist {
        /// Apparent tone, Hz.
        frequency_hz: f64,
        /// Nyquist frequency, Hz.
        nyquist_hz: f64,
        /// Sample rate, Hz.
        rate_hz: f64,
    },
    /// The capture is too short for the tone.
    #[error("capture of {duration_s:.2} s holds only {cycles:.1} cycles of the {frequency_hz:.2} Hz tone; at least {needed} needed")]
    TooFewCycles {
        /// Capture length, s.
        duration_s: f64,
        /// Tone, Hz.
        frequency_hz: f64,
        /// Cycles present.
        cycles: f64,
        /// Cycles needed.
        needed: f64,
    },
    /// Neither estimator produced a result.
    #[error("amplitude estimation failed: {0}")]
    EstimationFailed(String),
}

/// A value per sensor axis.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Default)]
pub struct Axes {
    /// Sensor x.
    pub x: f64,
    /// Sensor y.
    pub y: f64,
    /// Sensor z.
    pub z: f64,
}

impl Axes {
    /// From an array x, y, z.
    pub fn from_array(v: [f64; 3]) -> Self {
        Self {
            x: v[0],
            y: v[1],
            z: v[2],
        }
    }
    /// As an array x, y, z.
    pub fn to_array(self) -> [f64; 3] {
        [self.x, self.y, self.z]
    }
}

/// Displacement from one estimator.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EstimatorResult {
    /// Peak displacement along the principal direction (major semi-axis), mm.
    pub amplitude_mm: f64,
    /// Minor semi-axis of the displacement ellipse, mm.
    pub minor_amplitude_mm: f64,
    /// Peak-to-peak displacement along the principal direction, mm.
    pub displacement_pp_mm: f64,
    /// RMS displacement along the principal direction, mm.
    pub displacement_rms_mm: f64,
    /// Peak displacement per sensor axis, mm.
    pub axes: Axes,
    /// Principal direction, unit vector in sensor axes (largest component positive).
    pub direction: [f64; 3],
    /// The frequency this estimator used, Hz.
    pub frequency_hz: f64,
    /// Sine fit only: windows combined.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub windows_used: Option<usize>,
    /// Sine fit only: windows tried.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub windows_total: Option<usize>,
    /// Sine fit only: median RMS residual of the windows, g.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub residual_rms_g: Option<f64>,
    /// Sine fit only: standard deviation of the window amplitudes, % of their mean.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub window_spread_percent: Option<f64>,
}

impl EstimatorResult {
    fn new(major: f64, minor: f64, axes: [f64; 3], direction: [f64; 3], f_hz: f64) -> Self {
        Self {
            amplitude_mm: major,
            minor_amplitude_mm: minor,
            displacement_pp_mm: 2.0 * major,
            displacement_rms_mm: major / SQRT_2,
            axes: Axes::from_array(axes),
            direction,
            frequency_hz: f_hz,
            windows_used: None,
            windows_total: None,
            residual_rms_g: None,
            window_spread_percent: None,
        }
    }
}

/// Both estimators' results (`null` when one failed).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Estimators {
    /// Frequency-domain double integration.
    pub integration: Option<EstimatorResult>,
    /// Windowed least-squares sine fit.
    pub sine_fit: Option<EstimatorResult>,
}

/// How likely aliasing is to corrupt the result.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Risk {
    /// Nothing suspicious.
    Low,
    /// Worth knowing.
    Moderate,
    /// The result may be wrong.
    High,
}

/// Aliasing assessment.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Aliasing {
    /// Overall risk.
    pub risk: Risk,
    /// Samples per cycle of the tone.
    pub samples_per_cycle: f64,
    /// Nyquist frequency, Hz.
    pub nyquist_hz: f64,
    /// Why, in plain words.
    pub reasons: Vec<String>,
}

/// One place where samples went missing, as reported.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GapReport {
    /// Index (in the record) of the first sample after the gap.
    pub before_sample: usize,
    /// Time of that sample on the sampling grid, s from the first sample.
    pub at_s: f64,
    /// Samples the sensor took in the gap that never arrived (estimated from the envelope).
    pub lost_samples: usize,
    /// Length of the gap, lost samples / rate, s.
    pub duration_s: f64,
    /// A link-loss hole (a silence of at least 0.5 s, or a gap the capture's events report),
    /// rather than a lost notification.
    pub hole: bool,
}

/// The result of analysing one record; serialised as `rigd analyze --json` prints it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct VibrationReport {
    /// Sample rate used, Hz (estimated from arrival times unless `sample_rate_source` says not).
    pub sample_rate_hz: f64,
    /// Where the rate came from.
    pub sample_rate_source: RateSource,
    /// The rate the sensor was set to, Hz.
    pub nominal_rate_hz: Option<f64>,
    /// (rate / nominal − 1) × 100.
    pub rate_offset_percent: Option<f64>,
    /// Vibration frequency, Hz.
    pub frequency_hz: f64,
    /// Motor speed, r/min (60 × frequency).
    pub speed_rpm: f64,
    /// Peak displacement along the principal direction (major semi-axis), mm: the headline.
    pub amplitude_mm: f64,
    /// Minor semi-axis of the displacement ellipse, mm.
    pub minor_amplitude_mm: f64,
    /// Peak-to-peak displacement along the principal direction, mm.
    pub displacement_pp_mm: f64,
    /// RMS displacement along the principal direction, mm.
    pub displacement_rms_mm: f64,
    /// Peak vibration acceleration (2πf)²·A, gravity excluded, m/s².
    pub peak_accel_ms2: f64,
    /// RMS velocity along the principal direction, 2πf·A/√2, mm/s.
    pub rms_velocity_mm_s: f64,
    /// Principal direction, unit vector in sensor axes.
    pub direction: [f64; 3],
    /// Peak displacement per sensor axis, mm.
    pub axes: Axes,
    /// Which estimator the headline figures come from.
    pub headline: Estimator,
    /// Each estimator's figures.
    pub estimators: Estimators,
    /// Half the 5–95 % range of the sine-fit window frequencies, % of the mean.
    pub speed_wander_percent: Option<f64>,
    /// Fraction of samples with at least one axis at ±16 g.
    pub clipped_fraction: f64,
    /// Samples received.
    pub samples: usize,
    /// Time spanned by the samples, s.
    pub duration_s: f64,
    /// Samples missing, from steps in the arrival-time envelope.
    pub lost_samples: usize,
    /// Places where samples went missing.
    pub gaps: usize,
    /// Of those, link-loss holes (the record is in segments; rate, frequency and amplitude come
    /// from the segments).
    pub holes: usize,
    /// Every gap: where, how many samples, how long.
    pub gap_list: Vec<GapReport>,
    /// Frames the decoder could not use (discarded bytes / 20, plus checksum errors).
    pub garbled_frames: u64,
    /// The sensor's bandwidth, Hz, when the record says.
    pub bandwidth_hz: Option<f64>,
    /// Aliasing risk.
    pub aliasing: Aliasing,
    /// Mean acceleration per axis (gravity on the tilted sensor plus bias), g.
    pub mean_acc_g: Axes,
    /// Tone's spectral peak over the median noise power, dB.
    pub peak_to_noise_db: f64,
    /// Plain-word warnings about data quality.
    pub warnings: Vec<String>,
}

impl std::fmt::Display for VibrationReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let d = self.direction;
        writeln!(
            f,
            "vibration     {:.3} Hz = {:.0} r/min",
            self.frequency_hz, self.speed_rpm
        )?;
        writeln!(
            f,
            "amplitude     {:.4} mm peak, {:.4} mm peak-to-peak, {:.4} mm RMS ({})",
            self.amplitude_mm, self.displacement_pp_mm, self.displacement_rms_mm, self.headline
        )?;
        writeln!(
            f,
            "direction     ({:.2}, {:.2}, {:.2}); minor semi-axis {:.4} mm",
            d[0], d[1], d[2], self.minor_amplitude_mm
        )?;
        writeln!(
            f,
            "per axis      x {:.4}  y {:.4}  z {:.4} mm peak",
            self.axes.x, self.axes.y, self.axes.z
        )?;
        writeln!(
            f,
            "acceleration  {:.2} m/s² peak; velocity {:.2} mm/s RMS",
            self.peak_accel_ms2, self.rms_velocity_mm_s
        )?;
        let est = |e: &Option<EstimatorResult>| {
            e.as_ref()
                .map(|r| format!("{:.4} mm", r.amplitude_mm))
                .unwrap_or_else(|| "failed".to_string())
        };
        writeln!(
            f,
            "estimators    sine fit {}, integration {}",
            est(&self.estimators.sine_fit),
            est(&self.estimators.integration)
        )?;
        let src = match self.sample_rate_source {
            RateSource::ArrivalTimes => "from arrival times",
            RateSource::Nominal => "nominal, assumed",
            RateSource::Given => "given",
        };
        write!(f, "sample rate   {:.3} Hz ({src}", self.sample_rate_hz)?;
        if let (Some(n), Some(o)) = (self.nominal_rate_hz, self.rate_offset_percent) {
            write!(f, "; nominal {n} Hz, {o:+.2} %")?;
        }
        writeln!(
            f,
            "), {} samples over {:.2} s",
            self.samples, self.duration_s
        )?;
        writeln!(
            f,
            "quality       {:.1} % clipped, {} lost, {} garbled, aliasing risk {:?} ({:.2} samples a cycle)",
            100.0 * self.clipped_fraction,
            self.lost_samples,
            self.garbled_frames,
            self.aliasing.risk,
            self.aliasing.samples_per_cycle
        )?;
        for g in &self.gap_list {
            writeln!(
                f,
                "gap           at {:.3} s, before sample {}: {} samples ({:.3} s) lost{}",
                g.at_s,
                g.before_sample,
                g.lost_samples,
                g.duration_s,
                if g.hole { ", link-loss hole" } else { "" }
            )?;
        }
        for w in &self.warnings {
            writeln!(f, "warning: {w}")?;
        }
        Ok(())
    }
}

fn check_options(o: &AnalysisOptions) -> Result<(), AnalysisError> {
    let bad = |option, reason: String| Err(AnalysisError::InvalidOption { option, reason });
    if let Some(r) = o.sample_rate_hz {
        if !(r.is_finite() && r > 0.0) {
            return bad("sample_rate_hz", format!("{r} is not a positive rate"));
        }
    }
    if !(o.min_frequency_hz.is_finite() && o.min_frequency_hz >= 0.0) {
        return bad(
            "min_frequency_hz",
            format!("{} is not a frequency", o.min_frequency_hz),
        );
    }
    if let Some(m) = o.max_frequency_hz {
        if !(m.is_finite() && m > o.min_frequency_hz) {
            return bad(
                "max_frequency_hz",
                format!("{m} is not above min_frequency_hz"),
            );
        }
    }
    if !(o.window_cycles.is_finite() && o.window_cycles >= 2.0) {
        return bad(
            "window_cycles",
            format!("{} (need at least 2)", o.window_cycles),
        );
    }
    if !(o.min_peak_to_noise.is_finite() && o.min_peak_to_noise >= 1.0) {
        return bad(
            "min_peak_to_noise",
            format!("{} (need at least 1)", o.min_peak_to_noise),
        );
    }
    Ok(())
}

fn fmt_db(ratio: f64) -> f64 {
    10.0 * ratio.max(1e-30).log10()
}

/// The sine fit combined over windows.
fn combine_windows(
    fits: &[sinefit::WindowFit],
    total: usize,
    duration_s: f64,
) -> Option<(EstimatorResult, Vec<f64>, usize)> {
    if fits.is_empty() {
        return None;
    }
    let to_mm = |omega: f64| STANDARD_GRAVITY_MS2 / (omega * omega) * 1e3;
    struct W {
        major: f64,
        minor: f64,
        dir: [f64; 3],
        axes: [f64; 3],
        f_hz: f64,
        t_s: f64,
        resid: f64,
        acc_major: f64,
    }
    let ws: Vec<W> = fits
        .iter()
        .map(|w| {
            let k = to_mm(w.omega);
            let m = w.acc_g.map(|r| [r[0] * k, r[1] * k]);
            let (s1, s2, dir) = ellipse_axes(m);
            let (acc1, _, _) = ellipse_axes(w.acc_g);
            W {
                major: s1,
                minor: s2,
                dir,
                axes: m.map(|r| (r[0] * r[0] + r[1] * r[1]).sqrt()),
                f_hz: w.omega / TAU,
                t_s: w.t_center_s,
                resid: w.residual_rms_g,
                acc_major: acc1,
            }
        })
        .collect();
    let resid: Vec<f64> = ws.iter().map(|w| w.resid).collect();
    let acc: Vec<f64> = ws.iter().map(|w| w.acc_major).collect();
    let med_r = median(&resid)?;
    let med_acc = median(&acc)?;
    let r_limit = 3.0 * med_r + 2e-3 * med_acc + 1e-9;
    let after_r: Vec<&W> = ws.iter().filter(|w| w.resid <= r_limit).collect();
    let majors: Vec<f64> = after_r.iter().map(|w| w.major).collect();
    let med_a = median(&majors)?;
    let dev: Vec<f64> = majors.iter().map(|a| (a - med_a).abs()).collect();
    let mad = median(&dev)?;
    let a_limit = (5.0 * 1.4826 * mad).max(3e-3 * med_a);
    let kept: Vec<&&W> = after_r
        .iter()
        .filter(|w| (w.major - med_a).abs() <= a_limit)
        .collect();
    if kept.is_empty() || kept.len() * 3 < fits.len() {
        return None;
    }
    let major = mean(&kept.iter().map(|w| w.major).collect::<Vec<_>>())?;
    let minor = mean(&kept.iter().map(|w| w.minor).collect::<Vec<_>>())?;
    let axes = [0, 1, 2].map(|i| mean(&kept.iter().map(|w| w.axes[i]).collect::<Vec<_>>()));
    let axes = [axes[0]?, axes[1]?, axes[2]?];
    let mut dir = [0.0; 3];
    let ref_dir = kept[0].dir;
    for w in &kept {
        let sign = if w.dir.iter().zip(ref_dir).map(|(a, b)| a * b).sum::<f64>() < 0.0 {
            -1.0
        } else {
            1.0
        };
        for i in 0..3 {
            dir[i] += sign * w.dir[i];
        }
    }
    let dn = dir.iter().map(|c| c * c).sum::<f64>().sqrt();
    let dir = if dn > 0.0 {
        orient(dir.map(|c| c / dn))
    } else {
        ref_dir
    };
    let freqs: Vec<f64> = kept.iter().map(|w| w.f_hz).collect();
    // Mean frequency over time (total phase / time): the window frequencies integrated along
    // time, rejected windows bridged linearly, so that a rejected window under speed wander does
    // not bias the mean.
    let f_hz = {
        let (first, last) = (kept[0], kept[kept.len() - 1]);
        let span = duration_s.max(last.t_s);
        let mut area = first.f_hz * first.t_s + last.f_hz * (span - last.t_s);
        for pair in kept.windows(2) {
            area += 0.5 * (pair[0].f_hz + pair[1].f_hz) * (pair[1].t_s - pair[0].t_s);
        }
        if span > 0.0 && area.is_finite() && area > 0.0 {
            area / span
        } else {
            mean(&freqs)?
        }
    };
    let sd = {
        let m = major;
        let v = kept.iter().map(|w| (w.major - m).powi(2)).sum::<f64>() / kept.len() as f64;
        v.sqrt()
    };
    let mut r = EstimatorResult::new(major, minor, axes, dir, f_hz);
    r.windows_used = Some(kept.len());
    r.windows_total = Some(total);
    r.residual_rms_g = median(&kept.iter().map(|w| w.resid).collect::<Vec<_>>());
    r.window_spread_percent = Some(if major > 0.0 { 100.0 * sd / major } else { 0.0 });
    Some((r, freqs, kept.len()))
}

/// Analyse a whole record: the method of the crate doc in seven steps, each a function of its
/// own, after checks of the options and the record (the steps' warnings collect in this order):
///
/// 1. `estimate_rate`: the sample rate and the lost samples ([`timing`]);
/// 2. `count_clipping`: the samples at ±16 g;
/// 3. `find_tone`: the spectrum and the coarse frequency of the tone;
/// 4. `fit_sine`: the windowed sine fit at that frequency;
/// 5. `integrate_tone`: the double integration around the (refined) tone;
/// 6. `choose_headline`: which estimator's figures are the headline;
/// 7. `assess_quality`: data quality and its warnings;
///
/// then the report, checked to hold only finite numbers.
pub fn analyze(
    record: &AccelRecord,
    options: &AnalysisOptions,
) -> Result<VibrationReport, AnalysisError> {
    check_options(options)?;
    check_record(record)?;
    let mut warnings = Vec::new();
    let rate = estimate_rate(record, options, &mut warnings)?;
    let clipping = count_clipping(record)?;
    let (spectra, peak) = find_tone(record, &rate, options)?;
    let sine = fit_sine(record, &rate, &peak, options, &mut warnings);
    let integration = integrate_tone(&spectra, sine.as_ref(), &peak);
    let found = Findings {
        rate,
        clipping,
        peak,
        sine,
        integration,
    };
    let headline = choose_headline(&found, options, &mut warnings)?;
    let quality = assess_quality(record, &found, &headline, options, &mut warnings);
    finite_or_error(build_report(record, found, headline, quality, warnings))
}

/// What steps 1–5 found, the input of the headline choice and the quality checks.
struct Findings {
    /// Step 1.
    rate: Rate,
    /// Step 2.
    clipping: Clipping,
    /// Step 3: the coarse tone.
    peak: spectrum::Peak,
    /// Step 4 (`None`: the fit failed or its windows disagree).
    sine: Option<SineFit>,
    /// Step 5 (`None`: no band estimate).
    integration: Option<EstimatorResult>,
}

/// The record is analysable at all: enough samples, one clipping flag per sample, all finite.
fn check_record(record: &AccelRecord) -> Result<(), AnalysisError> {
    let n = record.len();
    if n == 0 {
        return Err(AnalysisError::NoSamples);
    }
    if n < MIN_SAMPLES {
        return Err(AnalysisError::TooFewSamples {
            samples: n,
            needed: MIN_SAMPLES,
        });
    }
    if record.clipped.len() != n {
        return Err(AnalysisError::InconsistentRecord {
            samples: n,
            clipped: record.clipped.len(),
        });
    }
    if let Some(index) = record
        .acc_g
        .iter()
        .position(|s| s.iter().any(|v| !v.is_finite()))
    {
        return Err(AnalysisError::NonFiniteSample { index });
    }
    Ok(())
}

/// Step 1's result: the sampling grid and what follows from it.
struct Rate {
    /// Rate, source, grid position of every sample, gaps.
    timeline: Timeline,
    /// The record's nominal rate, when it is a usable one, Hz.
    nominal_hz: Option<f64>,
    /// The rate used, Hz.
    rate_hz: f64,
    /// Half of it, Hz.
    nyquist_hz: f64,
    /// (rate / nominal − 1) × 100.
    offset_percent: Option<f64>,
    /// Length of the sampling grid (received + lost samples).
    grid_len: usize,
    /// Time the grid spans, s.
    duration_s: f64,
}

/// Step 1, the sample rate and the lost samples: the rate given in the options, else the one
/// [`timing`] finds in the arrival times, else (no usable arrival times, or ones far off the
/// nominal rate) the nominal rate, with a warning.
fn estimate_rate(
    record: &AccelRecord,
    options: &AnalysisOptions,
    warnings: &mut Vec<String>,
) -> Result<Rate, AnalysisError> {
    let n = record.len();
    let nominal = record.nominal_rate_hz.filter(|r| r.is_finite() && *r > 0.0);
    let timeline = if let Some(rate) = options.sample_rate_hz {
        Timeline::uniform(n, rate, RateSource::Given)
    } else {
        match timing::from_arrival_list_with(&record.arrivals, n, &options.known_gaps)
            .filter(|t| t.rate_hz.is_finite() && t.rate_hz > 0.0)
        {
            // Arrival times far off the nominal rate are not to be trusted (wrong time unit,
            // times of a logger rather than of arrival): the nominal rate is the better guess.
            Some(t) if nominal.is_some_and(|nom| (t.rate_hz / nom - 1.0).abs() > 0.25) => {
                let nom = nominal.unwrap_or(t.rate_hz);
                warnings.push(format!(
                    "the arrival times give {:.2} Hz, far from the nominal {nom} Hz: they are not used and the nominal rate is assumed",
                    t.rate_hz
                ));
                Timeline::uniform(n, nom, RateSource::Nominal)
            }
            Some(t) => t,
            None => {
                let rate = nominal.ok_or(AnalysisError::NoRate)?;
                warnings.push(format!(
                    "no usable arrival times: the nominal {rate} Hz rate is assumed; real sensors run 0.5–1 % slow, so frequency may read up to 1 % high and amplitude up to 2 % low"
                ));
                Timeline::uniform(n, rate, RateSource::Nominal)
            }
        }
    };
    let rate = timeline.rate_hz;
    let offset_percent = nominal.map(|nom| 100.0 * (rate / nom - 1.0));
    if let Some(off) = offset_percent {
        if timeline.source == RateSource::ArrivalTimes && off.abs() > 3.0 {
            warnings.push(format!(
                "the sample rate from arrival times ({rate:.2} Hz) is {off:+.1} % off the nominal rate: check the sensor's rate setting"
            ));
        }
    }
    let grid_len = timeline.grid_len();
    Ok(Rate {
        nominal_hz: nominal,
        rate_hz: rate,
        nyquist_hz: 0.5 * rate,
        offset_percent,
        grid_len,
        duration_s: grid_len as f64 / rate,
        timeline,
    })
}

/// Step 2's result.
struct Clipping {
    /// Samples with at least one axis at ±16 g.
    samples: usize,
    /// Their share of all samples.
    fraction: f64,
}

/// Step 2, clipping: the samples with an axis at the converter's limit; an error when every
/// sample is clipped.
fn count_clipping(record: &AccelRecord) -> Result<Clipping, AnalysisError> {
    let n = record.len();
    let samples = record
        .clipped
        .iter()
        .filter(|c| c.iter().any(|&x| x))
        .count();
    if samples == n {
        return Err(AnalysisError::AllClipped);
    }
    Ok(Clipping {
        samples,
        fraction: samples as f64 / n as f64,
    })
}

/// Step 3, the spectrum and the coarse frequency: the strongest peak of the summed spectra
/// between the lowest searched frequency and Nyquist; an error when there is no clear tone, it
/// sits at Nyquist, or the record holds too few of its cycles.
fn find_tone(
    record: &AccelRecord,
    rate: &Rate,
    options: &AnalysisOptions,
) -> Result<(spectrum::Spectra, spectrum::Peak), AnalysisError> {
    let nyquist = rate.nyquist_hz;
    let series = spectrum::uniform_series(record, &rate.timeline);
    let sp = spectrum::spectra(&series, rate.rate_hz);
    let f_lo = options.min_frequency_hz.max(3.0 * sp.df());
    if nyquist < 1.5 * f_lo {
        return Err(AnalysisError::RateTooLow {
            rate_hz: rate.rate_hz,
            min_frequency_hz: f_lo,
        });
    }
    // Search up to Nyquist, so that a tone there is seen (and refused) rather than missed.
    let f_hi = options
        .max_frequency_hz
        .unwrap_or(f64::INFINITY)
        .min(nyquist - 2.0 * sp.df());
    let peak = spectrum::find_peak(&sp, f_lo, f_hi).ok_or(AnalysisError::NoTone {
        lo_hz: f_lo,
        hi_hz: f_hi.max(f_lo),
        peak_to_noise_db: 0.0,
        needed_db: fmt_db(options.min_peak_to_noise),
    })?;
    if peak.peak_to_noise < options.min_peak_to_noise {
        return Err(AnalysisError::NoTone {
            lo_hz: f_lo,
            hi_hz: f_hi,
            peak_to_noise_db: fmt_db(peak.peak_to_noise),
            needed_db: fmt_db(options.min_peak_to_noise),
        });
    }
    if peak.frequency_hz > 0.95 * nyquist {
        return Err(AnalysisError::ToneNearNyquist {
            frequency_hz: peak.frequency_hz,
            nyquist_hz: nyquist,
            rate_hz: rate.rate_hz,
        });
    }
    let cycles = rate.duration_s * peak.frequency_hz;
    if cycles < MIN_CYCLES {
        return Err(AnalysisError::TooFewCycles {
            duration_s: rate.duration_s,
            frequency_hz: peak.frequency_hz,
            cycles,
            needed: MIN_CYCLES,
        });
    }
    Ok((sp, peak))
}

/// Step 4's result: the sine fit combined over its windows.
struct SineFit {
    /// The combined figures.
    result: EstimatorResult,
    /// Half the 5–95 % range of the kept windows' frequencies, % of the mean.
    speed_wander_percent: f64,
}

/// Step 4, the windowed sine fit at the coarse frequency: windows of `options.window_cycles`
/// cycles (at least 48 samples, at most 2 s), combined after rejecting outliers; `None`, with a
/// warning when windows were fitted, when they disagree too much to combine.
fn fit_sine(
    record: &AccelRecord,
    rate: &Rate,
    peak: &spectrum::Peak,
    options: &AnalysisOptions,
    warnings: &mut Vec<String>,
) -> Option<SineFit> {
    let per_cycle = rate.rate_hz / peak.frequency_hz;
    let window = ((options.window_cycles * per_cycle).round() as usize)
        .max(48)
        .min((2.0 * rate.rate_hz).round().max(48.0) as usize)
        .min(rate.grid_len);
    let (fits, total) = sinefit::fit_windows(
        record,
        &rate.timeline,
        TAU * peak.frequency_hz,
        window,
        0.03,
    );
    let sine = combine_windows(&fits, total, rate.duration_s);
    if sine.is_none() && !fits.is_empty() {
        warnings.push(format!(
            "the sine fit is unreliable: its {} windows disagree too much",
            fits.len()
        ));
    }
    sine.map(|(result, freqs, _)| {
        let lo = quantile(&freqs, 0.05).unwrap_or(result.frequency_hz);
        let hi = quantile(&freqs, 0.95).unwrap_or(result.frequency_hz);
        SineFit {
            speed_wander_percent: 50.0 * (hi - lo) / result.frequency_hz,
            result,
        }
    })
}

/// Step 5, the frequency-domain double integration around the tone: at the sine fit's
/// frequency when it succeeded, else at the spectral peak.
fn integrate_tone(
    sp: &spectrum::Spectra,
    sine: Option<&SineFit>,
    peak: &spectrum::Peak,
) -> Option<EstimatorResult> {
    let f_ref = sine
        .map(|s| s.result.frequency_hz)
        .unwrap_or(peak.frequency_hz);
    spectrum::integrate(sp, f_ref)
        .map(|b| EstimatorResult::new(b.major_mm, b.minor_mm, b.axes_mm, b.direction, f_ref))
}

/// Step 6's result.
struct Headline {
    /// The estimator the headline figures come from.
    estimator: Estimator,
    /// Its figures.
    result: EstimatorResult,
    /// The vibration frequency: the sine fit's, else the spectral peak's, Hz.
    frequency_hz: f64,
}

/// Step 6, the headline by data quality: the sine fit when it is a steady sine (small residual,
/// window amplitudes within 10 %) or when samples are clipped or lost, else the integration;
/// `options.headline` overrides, falling back (with a warning) when the requested one failed.
/// An error when only the integration of a heavily clipped wave is left, or nothing is.
fn choose_headline(
    found: &Findings,
    options: &AnalysisOptions,
    warnings: &mut Vec<String>,
) -> Result<Headline, AnalysisError> {
    let clipping = &found.clipping;
    let integration = found.integration.as_ref();
    let sine_result = found.sine.as_ref().map(|s| &s.result);
    let steady_sine = sine_result.is_some_and(|r| {
        // Residual small next to the signal's RMS acceleration (major axis).
        let acc_rms_g =
            r.amplitude_mm * 1e-3 * (TAU * r.frequency_hz).powi(2) / STANDARD_GRAVITY_MS2 / SQRT_2;
        // ...and the window amplitudes agree (no beating or amplitude modulation).
        r.residual_rms_g.unwrap_or(0.0) < 0.3 * acc_rms_g
            && r.window_spread_percent.unwrap_or(0.0) < 10.0
    });
    let lost = found.rate.timeline.lost_samples();
    let auto = if sine_result.is_some() && (steady_sine || clipping.samples > 0 || lost > 0) {
        Estimator::SineFit
    } else if integration.is_some() {
        Estimator::Integration
    } else {
        Estimator::SineFit
    };
    let requested = options.headline.unwrap_or(auto);
    // The integration of a heavily clipped wave is no measurement: refuse rather than mislead.
    if sine_result.is_none() && clipping.fraction > HEAVY_CLIPPING {
        return Err(AnalysisError::TooMuchClipping {
            percent: 100.0 * clipping.fraction,
        });
    }
    let head = match requested {
        Estimator::SineFit => sine_result.or(integration),
        Estimator::Integration => integration.or(sine_result),
    };
    let head = match head {
        Some(h) => h.clone(),
        None if clipping.samples > 0 => {
            return Err(AnalysisError::TooMuchClipping {
                percent: 100.0 * clipping.fraction,
            })
        }
        None => {
            return Err(AnalysisError::EstimationFailed(
                "neither the sine fit nor the integration gave an amplitude".into(),
            ))
        }
    };
    let estimator = if Some(&head) == sine_result {
        Estimator::SineFit
    } else {
        Estimator::Integration
    };
    if options.headline.is_some_and(|h| h != estimator) {
        warnings.push(format!(
            "the requested {} estimator failed; the headline is the {}",
            options.headline.map(|h| h.name()).unwrap_or(""),
            estimator
        ));
    }
    Ok(Headline {
        estimator,
        result: head,
        frequency_hz: sine_result
            .map(|r| r.frequency_hz)
            .unwrap_or(found.peak.frequency_hz),
    })
}

/// Step 7's result: what the data-quality checks found, beside their warnings.
struct Quality {
    /// Every gap, as reported.
    gap_list: Vec<GapReport>,
    /// How many of them are link-loss holes.
    holes: usize,
    /// Frames the decoder could not use.
    garbled_frames: u64,
    /// The aliasing assessment.
    aliasing: Aliasing,
}

/// Step 7, data quality: clipping, holes and lost samples ([`report_losses`]), garbled frames,
/// aliasing and the sensor's bandwidth ([`assess_aliasing`]), and whether the result hangs
/// together ([`warn_inconsistencies`]); each adds its warnings in that order.
fn assess_quality(
    record: &AccelRecord,
    found: &Findings,
    headline: &Headline,
    options: &AnalysisOptions,
    warnings: &mut Vec<String>,
) -> Quality {
    let (gap_list, holes) = report_losses(&found.rate, &found.clipping, warnings);
    let garbled_frames = count_garbled(record, warnings);
    let aliasing = assess_aliasing(record, found, headline.frequency_hz, warnings);
    warn_inconsistencies(found, options, warnings);
    Quality {
        gap_list,
        holes,
        garbled_frames,
        aliasing,
    }
}

/// Step 7a: warnings on clipping, link-loss holes and lost notifications, and the list of gaps
/// with their times on the sampling grid; also the number of holes.
fn report_losses(
    rate: &Rate,
    clipping: &Clipping,
    warnings: &mut Vec<String>,
) -> (Vec<GapReport>, usize) {
    let timeline = &rate.timeline;
    let rate_hz = rate.rate_hz;
    if clipping.samples > 0 {
        warnings.push(format!(
            "{:.1} % of samples are clipped at ±16 g (the crest is cut off): the sine fit leaves them out; the integration reads low and clipping harmonics alias",
            100.0 * clipping.fraction
        ));
    }
    let holes: Vec<&Gap> = timeline.gaps.iter().filter(|g| g.hole).collect();
    if !holes.is_empty() {
        let lost_h: usize = holes.iter().map(|g| g.lost).sum();
        warnings.push(format!(
            "the record has {} link-loss hole(s), {:.2} s and {lost_h} samples in all: rate, frequency and amplitude come from the {} segments around them",
            holes.len(),
            lost_h as f64 / rate_hz,
            holes.len() + 1
        ));
    }
    let lost_n = timeline.lost_samples() - holes.iter().map(|g| g.lost).sum::<usize>();
    if lost_n > 0 {
        warnings.push(format!(
            "{lost_n} samples lost in {} gaps (steps in the arrival-time envelope): the sine fit skips the windows they spoil",
            timeline.gaps.len() - holes.len()
        ));
    }
    let gap_list = timeline
        .gaps
        .iter()
        .map(|g| GapReport {
            before_sample: g.before_sample,
            at_s: timeline
                .grid_index
                .get(g.before_sample)
                .map_or(0.0, |&gi| (gi - g.lost) as f64 / rate_hz),
            lost_samples: g.lost,
            duration_s: g.lost as f64 / rate_hz,
            hole: g.hole,
        })
        .collect();
    (gap_list, holes.len())
}

/// Step 7b: frames the decoder could not use (discarded bytes / 20, plus checksum errors), with
/// a warning when there are any.
fn count_garbled(record: &AccelRecord, warnings: &mut Vec<String>) -> u64 {
    let d = record.decode;
    let garbled_frames = d.discarded_bytes.div_ceil(20) + d.checksum_errors;
    if garbled_frames > 0 {
        warnings.push(format!(
            "the decoder discarded {} bytes and {} checksum errors (about {garbled_frames} garbled frames)",
            d.discarded_bytes, d.checksum_errors
        ));
    }
    garbled_frames
}

/// Step 7c: the aliasing risk from the samples per cycle, clipping and the sensor's bandwidth;
/// warnings on a bandwidth that attenuates the tone (or is unknown) and on a high risk.
fn assess_aliasing(
    record: &AccelRecord,
    found: &Findings,
    frequency_hz: f64,
    warnings: &mut Vec<String>,
) -> Aliasing {
    let nyquist = found.rate.nyquist_hz;
    let spc = found.rate.rate_hz / frequency_hz;
    let mut reasons = Vec::new();
    let mut risk = Risk::Low;
    if spc < 2.5 {
        risk = Risk::High;
        reasons.push(format!(
            "only {spc:.2} samples a cycle: a tone above Nyquist would look the same"
        ));
    } else if spc < 4.0 {
        risk = Risk::Moderate;
        reasons.push(format!(
            "{spc:.2} samples a cycle: harmonics fold back below Nyquist"
        ));
    }
    if found.clipping.samples > 0 {
        risk = risk.max(Risk::Moderate);
        reasons.push("clipping makes harmonics that alias".to_string());
    }
    match record.bandwidth_hz.filter(|b| b.is_finite() && *b > 0.0) {
        Some(bw) if bw > nyquist => {
            risk = risk.max(Risk::Moderate);
            reasons.push(format!(
                "sensor bandwidth {bw} Hz is above Nyquist {nyquist:.1} Hz: content above Nyquist folds back"
            ));
        }
        Some(bw) if bw < frequency_hz => warnings.push(format!(
            "the sensor bandwidth {bw} Hz is below the {frequency_hz:.1} Hz tone: its filter attenuates the vibration heavily and every amplitude here reads low (not corrected); set the bandwidth to at least 98 Hz"
        )),
        Some(bw) if bw < 2.5 * frequency_hz => warnings.push(format!(
            "the sensor bandwidth {bw} Hz is less than 2.5 × the {frequency_hz:.1} Hz tone: its filter may attenuate the amplitude by a few % (not corrected)"
        )),
        Some(_) => {}
        None => warnings.push(format!(
            "sensor bandwidth unknown: a low setting (20 Hz is common) attenuates the {frequency_hz:.1} Hz vibration measured here heavily; record it in the capture header"
        )),
    }
    if risk == Risk::High {
        warnings.push(format!("aliasing risk is high: {}", reasons.join("; ")));
    }
    Aliasing {
        risk,
        samples_per_cycle: spc,
        nyquist_hz: nyquist,
        reasons,
    }
}

/// Step 7d: warnings on what makes the result less certain: speed wander, estimators that
/// disagree on clean data, a weak tone, a capture too short for a good rate estimate.
fn warn_inconsistencies(found: &Findings, options: &AnalysisOptions, warnings: &mut Vec<String>) {
    let sine = found.sine.as_ref();
    if let Some(w) = sine.map(|s| s.speed_wander_percent) {
        if w > 0.5 {
            warnings.push(format!(
                "the motor speed wanders by about ±{w:.1} % over the capture"
            ));
        }
    }
    if let (Some(s), Some(i)) = (sine.map(|s| &s.result), &found.integration) {
        let diff = 100.0 * (i.amplitude_mm / s.amplitude_mm - 1.0);
        let clean = found.clipping.samples == 0 && found.rate.timeline.lost_samples() == 0;
        if clean && diff.abs() > 3.0 {
            warnings.push(format!(
                "the estimators disagree: integration {:.4} mm vs sine fit {:.4} mm ({diff:+.1} %)",
                i.amplitude_mm, s.amplitude_mm
            ));
        }
    }
    let peak_to_noise_db = fmt_db(found.peak.peak_to_noise);
    if peak_to_noise_db < 30.0 {
        warnings.push(format!(
            "weak tone: only {peak_to_noise_db:.0} dB above the noise"
        ));
    }
    let duration_s = found.rate.duration_s;
    if duration_s < 5.0 && options.sample_rate_hz.is_none() {
        warnings.push(format!(
            "short capture ({duration_s:.1} s): the rate estimate is rough"
        ));
    }
}

/// The report from the steps' results: the headline figures with the derived ones (peak-to-peak,
/// RMS, acceleration, velocity), both estimators, and the data quality.
fn build_report(
    record: &AccelRecord,
    found: Findings,
    headline: Headline,
    quality: Quality,
    warnings: Vec<String>,
) -> VibrationReport {
    let Findings {
        rate,
        clipping,
        peak,
        sine,
        integration,
    } = found;
    let frequency_hz = headline.frequency_hz;
    let omega = TAU * frequency_hz;
    let head = headline.result;
    let a_mm = head.amplitude_mm;
    // A checked record (non-empty, finite) has a mean per axis unless its sum overflows; that
    // one case becomes NaN here and an error in the finite guard, like any other bad figure.
    let mean_acc = [0, 1, 2]
        .map(|i| mean(&record.acc_g.iter().map(|s| s[i]).collect::<Vec<_>>()).unwrap_or(f64::NAN));
    let (sine_result, wander) = match sine {
        Some(s) => (Some(s.result), Some(s.speed_wander_percent)),
        None => (None, None),
    };
    VibrationReport {
        sample_rate_hz: rate.rate_hz,
        sample_rate_source: rate.timeline.source,
        nominal_rate_hz: rate.nominal_hz,
        rate_offset_percent: rate.offset_percent,
        frequency_hz,
        speed_rpm: 60.0 * frequency_hz,
        amplitude_mm: a_mm,
        minor_amplitude_mm: head.minor_amplitude_mm,
        displacement_pp_mm: 2.0 * a_mm,
        displacement_rms_mm: a_mm / SQRT_2,
        peak_accel_ms2: omega * omega * a_mm * 1e-3,
        rms_velocity_mm_s: omega * a_mm / SQRT_2,
        direction: head.direction,
        axes: head.axes,
        headline: headline.estimator,
        estimators: Estimators {
            integration,
            sine_fit: sine_result,
        },
        speed_wander_percent: wander,
        clipped_fraction: clipping.fraction,
        samples: record.len(),
        duration_s: rate.duration_s,
        lost_samples: rate.timeline.lost_samples(),
        gaps: rate.timeline.gaps.len(),
        holes: quality.holes,
        gap_list: quality.gap_list,
        garbled_frames: quality.garbled_frames,
        bandwidth_hz: record.bandwidth_hz,
        aliasing: quality.aliasing,
        mean_acc_g: Axes::from_array(mean_acc),
        peak_to_noise_db: fmt_db(peak.peak_to_noise),
        warnings,
    }
}

/// Every number of an estimator result.
fn estimator_numbers(r: &EstimatorResult) -> Vec<f64> {
    let mut v = vec![
        r.amplitude_mm,
        r.minor_amplitude_mm,
        r.displacement_pp_mm,
        r.displacement_rms_mm,
        r.frequency_hz,
    ];
    v.extend(r.axes.to_array());
    v.extend(r.direction);
    v.extend(r.residual_rms_g);
    v.extend(r.window_spread_percent);
    v
}

impl VibrationReport {
    /// Every number in the report (for the never-NaN guard).
    fn numbers(&self) -> Vec<f64> {
        let mut v = vec![
            self.sample_rate_hz,
            self.frequency_hz,
            self.speed_rpm,
            self.amplitude_mm,
            self.minor_amplitude_mm,
            self.displacement_pp_mm,
            self.displacement_rms_mm,
            self.peak_accel_ms2,
            self.rms_velocity_mm_s,
            self.clipped_fraction,
            self.duration_s,
            self.peak_to_noise_db,
            self.aliasing.samples_per_cycle,
            self.aliasing.nyquist_hz,
        ];
        v.extend(self.nominal_rate_hz);
        v.extend(self.rate_offset_percent);
        v.extend(self.speed_wander_percent);
        v.extend(self.bandwidth_hz);
        v.extend(self.direction);
        v.extend(self.axes.to_array());
        v.extend(self.mean_acc_g.to_array());
        for g in &self.gap_list {
            v.extend([g.at_s, g.duration_s]);
        }
        for e in [&self.estimators.integration, &self.estimators.sine_fit]
            .into_iter()
            .flatten()
        {
            v.extend(estimator_numbers(e));
        }
        v
    }
}

/// Last guard: every number in the report is finite (never NaN in the output).
fn finite_or_error(report: VibrationReport) -> Result<VibrationReport, AnalysisError> {
    if report.numbers().iter().all(|v| v.is_finite()) {
        Ok(report)
    } else {
        Err(AnalysisError::EstimationFailed(
            "a figure came out as NaN or infinite".into(),
        ))
    }
}

/// The samples `range` of a record as a record of their own (arrivals inside the range kept,
/// re-indexed; decoder counters not carried over).
pub fn slice_record(record: &AccelRecord, range: std::ops::Range<usize>) -> AccelRecord {
    let end = range.end.min(record.len());
    let start = range.start.min(end);
    let arrivals = record
        .arrivals
        .iter()
        .filter(|a| a.first_sample >= start && a.first_sample + a.samples <= end)
        .map(|a| Arrival {
            first_sample: a.first_sample - start,
            samples: a.samples,
            t_host_s: a.t_host_s,
        })
        .collect();
    AccelRecord {
        acc_g: record.acc_g[start..end].to_vec(),
        clipped: record
            .clipped
            .get(start..end)
            .map(<[_]>::to_vec)
            .unwrap_or_default(),
        arrivals,
        nominal_rate_hz: record.nominal_rate_hz,
        bandwidth_hz: record.bandwidth_hz,
        decode: Default::default(),
    }
}

/// Analyse the last `window_s` seconds of a (growing) record: the live estimate, e.g. once a
/// second for a tachometer (speed_rpm). The window is cut by host arrival time when the record
/// has arrivals, else by `options.sample_rate_hz` or the nominal rate. Pass the rate of a longer
/// analysis in `options.sample_rate_hz` for the best accuracy on short windows.
pub fn analyze_window(
    record: &AccelRecord,
    window_s: f64,
    options: &AnalysisOptions,
) -> Result<VibrationReport, AnalysisError> {
    if !(window_s.is_finite() && window_s > 0.0) {
        return Err(AnalysisError::InvalidOption {
            option: "window_s",
            reason: format!("{window_s} is not a positive duration"),
        });
    }
    let n = record.len();
    let start = match record.arrivals.last() {
        Some(last) if options.sample_rate_hz.is_none() => {
            let t_from = last.t_host_s - window_s;
            record
                .arrivals
                .iter()
                .find(|a| a.t_host_s >= t_from)
                .map(|a| a.first_sample)
                .unwrap_or(0)
        }
        _ => {
            let rate = options
                .sample_rate_hz
                .or(record.nominal_rate_hz)
                .filter(|r| r.is_finite() && *r > 0.0)
                .ok_or(AnalysisError::NoRate)?;
            n.saturating_sub((window_s * rate).round() as usize)
        }
    };
    analyze(&slice_record(record, start..n), options)
}
