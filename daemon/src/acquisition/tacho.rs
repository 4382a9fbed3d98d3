//! The live tachometer: the sensor's true sample rate from arrival times, and the vibration
//! frequency and amplitude of the last second, every second while a run records. It is the speed
//! feedback of the closed loop (frequency × 60 = r/min).
//!
//! It computes nothing itself: the rate is [`rig_analysis::timing`]'s lower envelope of
//! (sample index, arrival time), and the tone is [`rig_analysis::analyze_window`] on a short
//! window of an [`AccelRecord`] with the long-run rate given, so the live figures and those of
//! `rigd analyze` on the recorded capture come from the same code. This module only keeps the
//! history bounded and turns a [`VibrationReport`] into the few numbers the loop needs.

use crate::devices::AccelSample;
use firmware_protocol::witmotion::STANDARD_GRAVITY_MS2;
use rig_analysis::accel::{AccelRecord, Arrival};
use rig_analysis::{timing, AnalysisError, AnalysisOptions, VibrationReport};

/// Band searched for the motor's tone, Hz (the motor runs 300–5700 r/min).
pub const TONE_BAND_HZ: (f64, f64) = (5.0, 95.0);
/// Arrival history the rate estimate uses, s.
pub const RATE_HISTORY_S: f64 = 60.0;
/// Samples of history the [`Tachometer`] keeps for its windows, s.
pub const WINDOW_HISTORY_S: f64 = 3.0;
/// Arrival times further than this from the nominal rate are not trusted (as in the analysis).
const RATE_TRUST: f64 = 0.25;

/// Estimates the true sample rate from `(sample index, arrival time)` of each chunk's last
/// sample, with [`timing::from_arrival_list`] (robust to bursty, late arrival and to lost
/// notifications) over the last [`RATE_HISTORY_S`] seconds.
#[derive(Debug, Clone, Default)]
pub struct RateEstimator {
    /// Arrivals with sample positions relative to the first index pushed.
    arrivals: Vec<Arrival>,
    base_index: Option<u64>,
    last_index: u64,
    nominal_hz: f64,
}

impl RateEstimator {
    /// A new estimator for a sensor set to `nominal_hz`.
    pub fn new(nominal_hz: f64) -> Self {
        Self {
            nominal_hz,
            ..Self::default()
        }
    }

    /// A chunk whose last sample has stream index `index` arrived at `t_s`. Indices that do not
    /// increase are ignored.
    pub fn push(&mut self, index: u64, t_s: f64) {
        if !t_s.is_finite() {
            return;
        }
        let Some(base) = self.base_index else {
            self.base_index = Some(index);
            self.last_index = index;
            self.arrivals.push(Arrival {
                first_sample: 0,
                samples: 1,
                t_host_s: t_s,
            });
            return;
        };
        if index <= self.last_index {
            return;
        }
        self.arrivals.push(Arrival {
            first_sample: (self.last_index + 1 - base) as usize,
            samples: (index - self.last_index) as usize,
            t_host_s: t_s,
        });
        self.last_index = index;
        // Drop what is older than the history, in batches (amortised O(1) per push).
        let oldest_kept = t_s - RATE_HISTORY_S;
        if self
            .arrivals
            .first()
            .is_some_and(|a| a.t_host_s < oldest_kept - 0.5 * RATE_HISTORY_S)
        {
            let cut = self.arrivals.partition_point(|a| a.t_host_s < oldest_kept);
            self.arrivals.drain(..cut);
        }
    }

    /// The estimate, Hz: the nominal rate until 0.5 s of history exist, or when the arrival
    /// times give no rate or one more than 25 % off the nominal.
    pub fn rate_hz(&self) -> f64 {
        let (Some(first), Some(last), Some(base)) =
            (self.arrivals.first(), self.arrivals.last(), self.base_index)
        else {
            return self.nominal_hz;
        };
        if last.t_host_s - first.t_host_s < 0.5 {
            return self.nominal_hz;
        }
        let samples = (self.last_index - base + 1) as usize;
        match timing::from_arrival_list(&self.arrivals, samples) {
            Some(t)
                if t.rate_hz.is_finite()
                    && t.rate_hz > 0.0
                    && (t.rate_hz / self.nominal_hz - 1.0).abs() <= RATE_TRUST =>
            {
                t.rate_hz
            }
            _ => self.nominal_hz,
        }
    }
}

/// The tone found in a window.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ToneEstimate {
    /// Frequency, Hz.
    pub frequency_hz: f64,
    /// Peak vibration acceleration (gravity excluded), g.
    pub peak_g: f64,
    /// Peak displacement along the principal direction, mm.
    pub amplitude_mm: f64,
}

impl From<&VibrationReport> for ToneEstimate {
    fn from(r: &VibrationReport) -> Self {
        Self {
            frequency_hz: r.frequency_hz,
            peak_g: r.peak_accel_ms2 / STANDARD_GRAVITY_MS2,
            amplitude_mm: r.amplitude_mm,
        }
    }
}

/// The analysis options of a live window: the rate given (a short window cannot estimate it as
/// well as the long run), the tone searched between `f_lo_hz` and `f_hi_hz`.
pub fn live_options(rate_hz: f64, f_lo_hz: f64, f_hi_hz: f64) -> AnalysisOptions {
    AnalysisOptions {
        sample_rate_hz: Some(rate_hz),
        min_frequency_hz: f_lo_hz,
        max_frequency_hz: Some(f_hi_hz),
        ..AnalysisOptions::default()
    }
}

/// Is this analysis error the plain "nothing vibrates" case (motor off, sensor at rest)?
pub fn is_no_tone(e: &AnalysisError) -> bool {
    matches!(e, AnalysisError::NoTone { .. })
}

/// The tone of a window of raw samples (stream order, at `rate_hz`) between `f_lo_hz` and
/// `f_hi_hz`, by the full analysis; `None` when there is no tone or the window cannot be
/// analysed (too short, no clear peak, every sample clipped).
pub fn estimate_tone(
    samples: &[[i16; 3]],
    rate_hz: f64,
    f_lo_hz: f64,
    f_hi_hz: f64,
) -> Option<ToneEstimate> {
    if !(rate_hz.is_finite() && rate_hz > 0.0) {
        return None;
    }
    let mut record = AccelRecord::new(Some(rate_hz));
    for s in samples {
        record.push_raw(*s);
    }
    rig_analysis::analyze(&record, &live_options(rate_hz, f_lo_hz, f_hi_hz))
        .ok()
        .map(|r| ToneEstimate::from(&r))
}

/// The live tachometer of a run: the samples of the last few seconds as an [`AccelRecord`] and
/// a [`RateEstimator`] over the last minute.
#[derive(Debug, Clone)]
pub struct Tachometer {
    record: AccelRecord,
    rate: RateEstimator,
    nominal_hz: f64,
}

impl Tachometer {
    /// A tachometer for a sensor set to `nominal_hz`.
    pub fn new(nominal_hz: f64) -> Self {
        Self {
            record: AccelRecord::new(Some(nominal_hz)),
            rate: RateEstimator::new(nominal_hz),
            nominal_hz,
        }
    }

    /// The samples of one chunk that arrived at `t_s`.
    pub fn push(&mut self, t_s: f64, samples: &[AccelSample]) {
        for s in samples {
            self.record.push_raw(s.acc_raw);
        }
        self.record.mark_arrival(t_s);
        if let Some(last) = samples.last() {
            self.rate.push(last.index, t_s);
        }
        let keep = (WINDOW_HISTORY_S * self.nominal_hz.max(1.0)).ceil() as usize;
        let n = self.record.len();
        if n > 2 * keep {
            self.record = rig_analysis::slice_record(&self.record, n - keep..n);
        }
    }

    /// The true sample rate estimate, Hz.
    pub fn rate_hz(&self) -> f64 {
        self.rate.rate_hz()
    }

    /// Analyse the last `window_s` seconds of samples at the estimated rate, tone searched in
    /// [`TONE_BAND_HZ`]. [`AnalysisError::NoTone`] (see [`is_no_tone`]) means nothing vibrates.
    pub fn estimate(&self, window_s: f64) -> Result<ToneEstimate, AnalysisError> {
        let options = live_options(self.rate_hz(), TONE_BAND_HZ.0, TONE_BAND_HZ.1);
        rig_analysis::analyze_window(&self.record, window_s, &options)
            .map(|r| ToneEstimate::from(&r))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use firmware_protocol::witmotion::to_counts;
    use std::f64::consts::TAU;

    fn tone(fs: f64, f: f64, peak_g: f64, n: usize) -> Vec<[i16; 3]> {
        (0..n)
            .map(|k| {
                let t = k as f64 / fs;
                let z = 1.0 + peak_g * (TAU * f * t).sin();
                [0, 0, to_counts(z, 16.0)]
            })
            .collect()
    }

    #[test]
    fn finds_a_clipped_tone() {
        let (fs, f, peak) = (198.6, 57.5, 16.0);
        let s = tone(fs, f, peak, 200);
        assert!(s.iter().any(|x| x[2] == i16::MAX), "the test tone clips");
        let e = estimate_tone(&s, fs, 5.0, 90.0).unwrap();
        assert!((e.frequency_hz - f).abs() < 0.05, "{e:?}");
        assert!((e.peak_g - peak).abs() / peak < 0.02, "{e:?}");
        let a_mm = peak * STANDARD_GRAVITY_MS2 / (TAU * f).powi(2) * 1000.0;
        assert!((e.amplitude_mm - a_mm).abs() / a_mm < 0.02, "{e:?}");
    }

    #[test]
    fn no_vibration_is_no_tone() {
        // A sensor at rest: 1 g on z and white noise of a few counts on every axis.
        let mut rng = crate::rng::SplitMix64::new(5);
        let mut noise = || (3.0 * rng.normal()).round() as i16;
        let s: Vec<[i16; 3]> = (0..200)
            .map(|_| [noise(), noise(), to_counts(1.0, 16.0) + noise()])
            .collect();
        assert_eq!(estimate_tone(&s, 200.0, 5.0, 95.0), None);
        let mut tach = Tachometer::new(200.0);
        for (k, c) in s.chunks(4).enumerate() {
            let samples: Vec<AccelSample> = c
                .iter()
                .enumerate()
                .map(|(j, &acc_raw)| AccelSample {
                    index: (4 * k + j) as u64,
                    t_est_s: 0.0,
                    acc_raw,
                })
                .collect();
            tach.push(0.02 * (k + 1) as f64, &samples);
        }
        let e = tach.estimate(1.0).unwrap_err();
        assert!(is_no_tone(&e), "{e}");
    }

    #[test]
    fn rate_from_least_latency() {
        let mut r = RateEstimator::new(200.0);
        let true_hz = 198.6;
        let mut k = 0u64;
        let mut t = 0.0f64;
        for i in 0..200 {
            t += if i % 17 == 0 { 0.2 } else { 0.02 };
            let last = (t * true_hz).floor() as u64;
            k = k.max(last);
            r.push(k, t + 0.0005 * ((i * 7) % 5) as f64);
        }
        assert!((r.rate_hz() - true_hz).abs() < 0.3, "{}", r.rate_hz());
    }

    #[test]
    fn rate_is_nominal_without_history_and_history_is_bounded() {
        let mut r = RateEstimator::new(200.0);
        assert_eq!(r.rate_hz(), 200.0);
        r.push(10, 0.05);
        r.push(20, 0.10);
        assert_eq!(r.rate_hz(), 200.0, "0.05 s of history");
        let true_hz = 199.0;
        for i in 3..40_000u64 {
            let t = i as f64 * 0.05;
            r.push((t * true_hz) as u64, t + 0.003 * (i % 3) as f64);
        }
        assert!(r.arrivals.len() as f64 <= 1.5 * RATE_HISTORY_S / 0.05 + 2.0);
        assert!((r.rate_hz() - true_hz).abs() < 0.05, "{}", r.rate_hz());
    }

    #[test]
    fn tachometer_follows_a_running_motor() {
        let (fs, f) = (198.6, 58.0);
        let s = tone(fs, f, 6.0, 2000);
        let mut tach = Tachometer::new(200.0);
        let mut t_s = 0.0;
        for (k, c) in s.chunks(4).enumerate() {
            t_s = (4 * k + c.len()) as f64 / fs + 0.004 * (k % 3) as f64;
            let samples: Vec<AccelSample> = c
                .iter()
                .enumerate()
                .map(|(j, &acc_raw)| AccelSample {
                    index: (4 * k + j) as u64,
                    t_est_s: t_s,
                    acc_raw,
                })
                .collect();
            tach.push(t_s, &samples);
        }
        assert!(t_s > 9.0);
        assert!(tach.record.len() <= (2.0 * WINDOW_HISTORY_S * 200.0) as usize);
        assert!((tach.rate_hz() - fs).abs() < 0.1, "{}", tach.rate_hz());
        let e = tach.estimate(1.0).unwrap();
        assert!((e.frequency_hz - f).abs() < 0.05, "{e:?}");
        assert!((e.peak_g - 6.0).abs() < 0.1, "{e:?}");
    }
}
