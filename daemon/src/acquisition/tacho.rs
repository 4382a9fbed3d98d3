//! The live estimate: true sample rate from arrival times, and vibration frequency and amplitude
//! from a window of samples (least-squares sine fit refined around the FFT-free coarse peak),
//! fast enough to run every second. It is the tachometer of the closed loop.
//!
//! (The full analysis of `rig_daemon::analysis` runs offline on the recorded capture; this one is
//! deliberately small: one axis, one tone, clipped samples left out.)

use firmware_protocol::witmotion::{is_saturated, ACC_FULL_SCALE_G, STANDARD_GRAVITY_MS2};

/// Estimates the true sample rate from `(sample index, arrival time)` of each chunk's last
/// sample: over each half of the history it takes the chunk that arrived soonest after its
/// samples (least latency) and divides samples by seconds between the two.
#[derive(Debug, Clone, Default)]
pub struct RateEstimator {
    points: Vec<(u64, f64)>,
    nominal_hz: f64,
}

impl RateEstimator {
    /// A new estimator for a sensor set to `nominal_hz`.
    pub fn new(nominal_hz: f64) -> Self {
        Self {
            points: Vec::new(),
            nominal_hz,
        }
    }

    /// A chunk whose last sample has `index` arrived at `t_s`.
    pub fn push(&mut self, index: u64, t_s: f64) {
        self.points.push((index, t_s));
    }

    /// The estimate, Hz (the nominal rate until 0.5 s of history exist).
    pub fn rate_hz(&self) -> f64 {
        let n = self.points.len();
        if n < 4 {
            return self.nominal_hz;
        }
        let (first, last) = (self.points[0], self.points[n - 1]);
        if last.1 - first.1 < 0.5 {
            return self.nominal_hz;
        }
        let p = 1.0 / self.nominal_hz.max(1e-3);
        let best = |s: &[(u64, f64)]| {
            s.iter()
                .copied()
                .min_by(|a, b| (a.1 - a.0 as f64 * p).total_cmp(&(b.1 - b.0 as f64 * p)))
        };
        match (best(&self.points[..n / 2]), best(&self.points[n / 2..])) {
            (Some(a), Some(b)) if b.1 > a.1 && b.0 > a.0 => (b.0 - a.0) as f64 / (b.1 - a.1),
            _ => self.nominal_hz,
        }
    }
}

/// A tone found in a window.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ToneEstimate {
    /// Frequency, Hz.
    pub frequency_hz: f64,
    /// Peak acceleration of the tone, g.
    pub peak_g: f64,
    /// Peak displacement `a / (2πf)²`, mm.
    pub amplitude_mm: f64,
}

/// Least-squares fit of `a sin ωt + b cos ωt + c` to the unclipped samples: returns the fitted
/// energy `a² + b²`.
fn fit_energy(x: &[(f64, f64)], f_hz: f64) -> f64 {
    let w = std::f64::consts::TAU * f_hz;
    // Normal equations 3×3.
    let mut m = [[0.0f64; 3]; 3];
    let mut v = [0.0f64; 3];
    for &(t, y) in x {
        let (s, c) = (w * t).sin_cos();
        let r = [s, c, 1.0];
        for (i, ri) in r.iter().enumerate() {
            v[i] += ri * y;
            for (j, rj) in r.iter().enumerate() {
                m[i][j] += ri * rj;
            }
        }
    }
    match solve3(m, v) {
        Some(p) => p[0] * p[0] + p[1] * p[1],
        None => 0.0,
    }
}

fn solve3(mut m: [[f64; 3]; 3], mut v: [f64; 3]) -> Option<[f64; 3]> {
    for col in 0..3 {
        let piv = (col..3).max_by(|&a, &b| m[a][col].abs().total_cmp(&m[b][col].abs()))?;
        if m[piv][col].abs() < 1e-12 {
            return None;
        }
        m.swap(col, piv);
        v.swap(col, piv);
        for row in 0..3 {
            if row != col {
                let f = m[row][col] / m[col][col];
                let pivot_row = m[col];
                for (x, p) in m[row].iter_mut().zip(pivot_row) {
                    *x -= f * p;
                }
                v[row] -= f * v[col];
            }
        }
    }
    Some([v[0] / m[0][0], v[1] / m[1][1], v[2] / m[2][2]])
}

/// Find the strongest tone between `f_lo_hz` and `f_hi_hz` (below Nyquist) on the axis with the
/// most variance. `samples` are raw counts in stream order at `rate_hz`. `None` when the window
/// is too short or there is no tone above the noise.
pub fn estimate_tone(
    samples: &[[i16; 3]],
    rate_hz: f64,
    f_lo_hz: f64,
    f_hi_hz: f64,
) -> Option<ToneEstimate> {
    if samples.len() < 32 || rate_hz.is_nan() || rate_hz <= 0.0 {
        return None;
    }
    let g = |r: i16| f64::from(r) / 32768.0 * ACC_FULL_SCALE_G;
    let var = |axis: usize| {
        let n = samples.len() as f64;
        let m = samples.iter().map(|s| g(s[axis])).sum::<f64>() / n;
        samples
            .iter()
            .map(|s| (g(s[axis]) - m).powi(2))
            .sum::<f64>()
            / n
    };
    let axis = (0..3).max_by(|&a, &b| var(a).total_cmp(&var(b)))?;
    let x: Vec<(f64, f64)> = samples
        .iter()
        .enumerate()
        .filter(|(_, s)| !is_saturated(s[axis]))
        .map(|(k, s)| (k as f64 / rate_hz, g(s[axis])))
        .collect();
    if x.len() < 16 {
        return None;
    }
    let hi = f_hi_hz.min(rate_hz * 0.49);
    let span_s = samples.len() as f64 / rate_hz;
    let step = 0.25 / span_s;
    let mut best = (f_lo_hz, 0.0);
    let mut f = f_lo_hz;
    while f <= hi {
        let e = fit_energy(&x, f);
        if e > best.1 {
            best = (f, e);
        }
        f += step;
    }
    // Golden-section refinement on ±step.
    let (mut a, mut b) = (best.0 - step, best.0 + step);
    let phi = 0.618_033_988_75;
    for _ in 0..40 {
        let c = b - phi * (b - a);
        let d = a + phi * (b - a);
        if fit_energy(&x, c) > fit_energy(&x, d) {
            b = d;
        } else {
            a = c;
        }
    }
    let f_hz = 0.5 * (a + b);
    let peak_g = fit_energy(&x, f_hz).sqrt();
    if peak_g.is_nan() || peak_g <= 0.05 || !f_hz.is_finite() {
        return None;
    }
    let w = std::f64::consts::TAU * f_hz;
    Some(ToneEstimate {
        frequency_hz: f_hz,
        peak_g,
        amplitude_mm: peak_g * STANDARD_GRAVITY_MS2 / (w * w) * 1000.0,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use firmware_protocol::witmotion::to_counts;

    #[test]
    fn finds_a_clipped_tone() {
        let fs = 198.6;
        let f = 57.5;
        let peak = 16.0;
        let s: Vec<[i16; 3]> = (0..200)
            .map(|k| {
                let t = k as f64 / fs;
                let z = 1.0 + peak * (std::f64::consts::TAU * f * t).sin();
                [0, 0, to_counts(z, 16.0)]
            })
            .collect();
        let e = estimate_tone(&s, fs, 5.0, 90.0).unwrap();
        assert!((e.frequency_hz - f).abs() < 0.05, "{e:?}");
        assert!((e.peak_g - peak).abs() / peak < 0.02, "{e:?}");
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
}
