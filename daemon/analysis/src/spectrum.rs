//! Frequency-domain work: the uniform sample series, its spectrum, the tone's coarse frequency,
//! and displacement by ω-arithmetic (frequency-domain double integration).
//!
//! Double integration in the frequency domain divides each bin of the acceleration spectrum by
//! −ω² of that bin: exact at any sampling ratio below Nyquist, unlike the trapezoid rule, whose
//! gain at 3.4 samples a cycle is about 0.7 per integration. Drift is filtered by keeping only a
//! band around the tone (±10 %, at least ±4 bins): everything below it — the bias drift that
//! double integration would blow up with 1/ω² — and above it is dropped. The per-axis noise floor
//! measured beside the band is subtracted. The displacement covariance of the band gives the
//! per-axis amplitudes and, from its largest eigenvalue, the major semi-axis of the motion.

use super::linalg::sym3_eigen;
use super::timing::Timeline;
use crate::accel::AccelRecord;
use firmware_protocol::witmotion::STANDARD_GRAVITY_MS2;
use rig_stats::descriptive::median;
use rustfft::{num_complex::Complex, FftPlanner};
use std::f64::consts::{LN_2, TAU};

/// The samples on the uniform sampling grid, per axis, in g; lost samples filled by linear
/// interpolation.
pub fn uniform_series(record: &AccelRecord, timeline: &Timeline) -> [Vec<f64>; 3] {
    let m = timeline.grid_len();
    let mut out = [vec![0.0; m], vec![0.0; m], vec![0.0; m]];
    let g = &timeline.grid_index;
    for (k, &gi) in g.iter().enumerate() {
        for axis in 0..3 {
            out[axis][gi] = record.acc_g[k][axis];
        }
        if k > 0 && gi > g[k - 1] + 1 {
            let g0 = g[k - 1];
            for (axis, series) in out.iter_mut().enumerate() {
                let a = record.acc_g[k - 1][axis];
                let b = record.acc_g[k][axis];
                for j in g0 + 1..gi {
                    let f = (j - g0) as f64 / (gi - g0) as f64;
                    series[j] = a + (b - a) * f;
                }
            }
        }
    }
    out
}

/// One-sided spectra of the three axes (detrended, Hann-windowed, zero-padded to a power of 2).
#[derive(Debug, Clone)]
pub struct Spectra {
    /// Bins 0..=L/2 per axis, acceleration in g.
    pub bins: [Vec<Complex<f64>>; 3],
    /// FFT length L.
    pub fft_len: usize,
    /// Σ w² of the window over the real samples.
    pub sum_w2: f64,
    /// Sample rate, Hz.
    pub rate_hz: f64,
    /// |X|² summed over the axes, per bin.
    pub power: Vec<f64>,
}

impl Spectra {
    /// Frequency of bin k, Hz.
    pub fn freq(&self, k: usize) -> f64 {
        k as f64 * self.rate_hz / self.fft_len as f64
    }
    /// Bin width, Hz.
    pub fn df(&self) -> f64 {
        self.rate_hz / self.fft_len as f64
    }
}

/// Spectra of the uniform series.
pub fn spectra(series: &[Vec<f64>; 3], rate_hz: f64) -> Spectra {
    let m = series[0].len();
    let fft_len = m.max(2).next_power_of_two();
    let window: Vec<f64> = (0..m)
        .map(|n| 0.5 - 0.5 * (TAU * (n as f64 + 0.5) / m as f64).cos())
        .collect();
    let sum_w2 = window.iter().map(|w| w * w).sum::<f64>();
    let fft = FftPlanner::<f64>::new().plan_fft_forward(fft_len);
    let half = fft_len / 2 + 1;
    let mut bins: [Vec<Complex<f64>>; 3] = [Vec::new(), Vec::new(), Vec::new()];
    let mut scratch = vec![Complex::new(0.0, 0.0); fft.get_inplace_scratch_len()];
    for (axis, s) in series.iter().enumerate() {
        // Linear detrend (least squares) before windowing.
        let nf = m as f64;
        let mean_x = (nf - 1.0) / 2.0;
        let mean_y = s.iter().sum::<f64>() / nf.max(1.0);
        let mut sxy = 0.0;
        let mut sxx = 0.0;
        for (n, &y) in s.iter().enumerate() {
            let dx = n as f64 - mean_x;
            sxy += dx * (y - mean_y);
            sxx += dx * dx;
        }
        let b = if sxx > 0.0 { sxy / sxx } else { 0.0 };
        let mut buf: Vec<Complex<f64>> = vec![Complex::new(0.0, 0.0); fft_len];
        for (n, &y) in s.iter().enumerate() {
            let v = y - mean_y - b * (n as f64 - mean_x);
            buf[n] = Complex::new(v * window[n], 0.0);
        }
        fft.process_with_scratch(&mut buf, &mut scratch);
        buf.truncate(half);
        bins[axis] = buf;
    }
    let power = (0..half)
        .map(|k| bins.iter().map(|b| b[k].norm_sqr()).sum())
        .collect();
    Spectra {
        bins,
        fft_len,
        sum_w2,
        rate_hz,
        power,
    }
}

/// The strongest spectral peak in a band.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Peak {
    /// Interpolated peak frequency, Hz.
    pub frequency_hz: f64,
    /// Peak power over the band's median power.
    pub peak_to_noise: f64,
    /// Did the peak sit on the band's upper edge?
    pub at_upper_edge: bool,
}

/// Find the strongest peak between `f_lo` and `f_hi` (Gaussian interpolation on log power).
pub fn find_peak(sp: &Spectra, f_lo: f64, f_hi: f64) -> Option<Peak> {
    let nbins = sp.power.len();
    let k_lo = ((f_lo / sp.df()).ceil() as usize).max(1);
    let k_hi = ((f_hi / sp.df()).floor() as usize).min(nbins.saturating_sub(2));
    if k_hi < k_lo + 2 {
        return None;
    }
    let band = &sp.power[k_lo..=k_hi];
    let (off, &p) = band.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1))?;
    let k = k_lo + off;
    let noise = median(band)?.max(f64::MIN_POSITIVE);
    let (a, b, c) = (
        sp.power[k - 1].max(f64::MIN_POSITIVE).ln(),
        p.max(f64::MIN_POSITIVE).ln(),
        sp.power[k + 1].max(f64::MIN_POSITIVE).ln(),
    );
    let denom = a - 2.0 * b + c;
    let delta = if denom < 0.0 {
        (0.5 * (a - c) / denom).clamp(-0.5, 0.5)
    } else {
        0.0
    };
    Some(Peak {
        frequency_hz: (k as f64 + delta) * sp.df(),
        peak_to_noise: p / noise,
        at_upper_edge: k + 1 >= k_hi,
    })
}

/// Displacement of the tone by ω-arithmetic, band-limited around it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BandEstimate {
    /// Major semi-axis (peak along the principal direction), mm.
    pub major_mm: f64,
    /// Minor semi-axis, mm.
    pub minor_mm: f64,
    /// Peak amplitude per axis, mm.
    pub axes_mm: [f64; 3],
    /// Principal direction (unit, sensor axes).
    pub direction: [f64; 3],
}

/// ω-arithmetic double integration of the band f0·(1 ± 10 %) (at least ±4 bins).
pub fn integrate(sp: &Spectra, f0: f64) -> Option<BandEstimate> {
    let nbins = sp.power.len();
    let half = (0.1 * f0).max(4.0 * sp.df());
    let k_of = |f: f64| ((f / sp.df()).round().max(1.0) as usize).min(nbins - 1);
    let (b_lo, b_hi) = (k_of(f0 - half), k_of(f0 + half));
    if b_hi <= b_lo || f0 - half <= 0.0 {
        return None;
    }
    let to_mm = |k: usize| {
        let w = TAU * sp.freq(k);
        STANDARD_GRAVITY_MS2 / (w * w) * 1e3
    };
    // Noise per bin per axis from the side bands (median of |X|², exponential → mean).
    let mut side: [Vec<f64>; 3] = [Vec::new(), Vec::new(), Vec::new()];
    let side_lo = k_of((f0 - 3.0 * half).max(sp.df()));
    let side_hi = k_of(f0 + 3.0 * half);
    for k in (side_lo..b_lo.saturating_sub(1)).chain(b_hi + 2..=side_hi) {
        for (axis, s) in side.iter_mut().enumerate() {
            s.push(sp.bins[axis][k].norm_sqr());
        }
    }
    let noise: [f64; 3] =
        [0, 1, 2].map(|axis| median(&side[axis]).map(|m| m / LN_2).unwrap_or(0.0));
    let mut s = [[0.0; 3]; 3];
    for k in b_lo..=b_hi {
        let d = to_mm(k);
        let d2 = d * d;
        for i in 0..3 {
            for j in i..3 {
                let x = sp.bins[i][k] * sp.bins[j][k].conj();
                s[i][j] += x.re * d2;
            }
            s[i][i] -= noise[i] * d2;
        }
    }
    let norm = 2.0 / (sp.fft_len as f64 * sp.sum_w2);
    let mut cov = [[0.0; 3]; 3];
    for i in 0..3 {
        s[i][i] = s[i][i].max(0.0);
        for j in i..3 {
            cov[i][j] = s[i][j] * norm;
            cov[j][i] = cov[i][j];
        }
    }
    let (vals, vecs) = sym3_eigen(cov);
    let major = (2.0 * vals[0].max(0.0)).sqrt();
    let minor = (2.0 * vals[1].max(0.0)).sqrt();
    let axes = [0, 1, 2].map(|i| (2.0 * cov[i][i]).sqrt());
    let ok = major.is_finite() && minor.is_finite() && axes.iter().all(|a| a.is_finite());
    ok.then(|| BandEstimate {
        major_mm: major,
        minor_mm: minor,
        axes_mm: axes,
        direction: super::linalg::orient(vecs[0]),
    })
}
