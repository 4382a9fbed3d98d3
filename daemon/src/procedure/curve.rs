//! The discharge-rate curve of a run and its temporal CV, from the balance time series.
//!
//! The rate at a point is the least-squares slope of the balance readings in a window of
//! [`WINDOW_S`] centred on it, evaluated every [`STEP_S`] over the collection. The temporal CV
//! (the within-run uniformity the study could not measure) is SD / mean of the rates of the
//! non-overlapping windows after the first [`STARTUP_S`] of collection (the flow's start-up).

use serde::Serialize;

/// Width of the slope window, s.
pub const WINDOW_S: f64 = 2.0;
/// Spacing of the curve's points, s.
pub const STEP_S: f64 = 1.0;
/// Start-up excluded from the temporal CV, s.
pub const STARTUP_S: f64 = 2.0;

/// One point of the discharge-rate curve.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RatePoint {
    /// Centre of the window, s since collection start.
    pub t_s: f64,
    /// Discharge rate, g/s.
    pub rate_g_per_s: f64,
}

/// Least-squares slope of (t, m) in [lo, hi); None with fewer than 3 points.
fn slope(samples: &[(f64, f64)], lo: f64, hi: f64) -> Option<f64> {
    let pts: Vec<_> = samples
        .iter()
        .filter(|(t, _)| *t >= lo && *t < hi)
        .collect();
    if pts.len() < 3 {
        return None;
    }
    let n = pts.len() as f64;
    let mt = pts.iter().map(|p| p.0).sum::<f64>() / n;
    let mm = pts.iter().map(|p| p.1).sum::<f64>() / n;
    let sxx: f64 = pts.iter().map(|p| (p.0 - mt).powi(2)).sum();
    let sxy: f64 = pts.iter().map(|p| (p.0 - mt) * (p.1 - mm)).sum();
    (sxx > 0.0).then(|| sxy / sxx).filter(|s| s.is_finite())
}

/// The rate curve over [0, collect_s] from readings `(t since collection start s, mass g)`.
pub fn rate_curve(samples: &[(f64, f64)], collect_s: f64) -> Vec<RatePoint> {
    let mut out = Vec::new();
    let mut t = WINDOW_S / 2.0;
    while t <= collect_s - WINDOW_S / 2.0 + 1e-9 {
        if let Some(rate) = slope(samples, t - WINDOW_S / 2.0, t + WINDOW_S / 2.0) {
            out.push(RatePoint {
                t_s: t,
                rate_g_per_s: rate,
            });
        }
        t += STEP_S;
    }
    out
}

/// Temporal CV of the discharge rate, percent; None with fewer than 3 windows or no flow.
pub fn temporal_cv_percent(samples: &[(f64, f64)], collect_s: f64) -> Option<f64> {
    let mut rates = Vec::new();
    let mut lo = STARTUP_S;
    while lo + WINDOW_S <= collect_s + 1e-9 {
        if let Some(r) = slope(samples, lo, lo + WINDOW_S) {
            rates.push(r);
        }
        lo += WINDOW_S;
    }
    if rates.len() < 3 {
        return None;
    }
    let n = rates.len() as f64;
    let mean = rates.iter().sum::<f64>() / n;
    if mean <= 1e-9 {
        return None;
    }
    let var = rates.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / (n - 1.0);
    Some(100.0 * var.sqrt() / mean).filter(|v| v.is_finite())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn steady_flow_has_flat_curve_and_zero_cv() {
        let s: Vec<_> = (0..=300)
            .map(|i| (i as f64 * 0.1, 5.0 + 18.0 * i as f64 * 0.1))
            .collect();
        let c = rate_curve(&s, 30.0);
        assert_eq!(c.len(), 29);
        assert!(c.iter().all(|p| (p.rate_g_per_s - 18.0).abs() < 1e-9));
        assert!(temporal_cv_percent(&s, 30.0).unwrap() < 1e-6);
    }

    #[test]
    fn alternating_flow_has_the_expected_cv() {
        // Rate alternates 10 and 30 g/s in 2 s windows: mean 20, sample SD over 14 windows.
        let mut m = 0.0;
        let mut s = vec![(0.0, 0.0)];
        for i in 1..=300 {
            let t = i as f64 * 0.1;
            let rate = if ((t - 0.05) / 2.0).floor() as i64 % 2 == 0 {
                10.0
            } else {
                30.0
            };
            m += rate * 0.1;
            s.push((t, m));
        }
        let cv = temporal_cv_percent(&s, 30.0).unwrap();
        assert!(cv > 40.0 && cv < 60.0, "{cv}");
    }

    #[test]
    fn no_flow_or_no_data_gives_none() {
        let s: Vec<_> = (0..300).map(|i| (i as f64 * 0.1, 3.0)).collect();
        assert_eq!(temporal_cv_percent(&s, 30.0), None);
        assert_eq!(temporal_cv_percent(&[], 30.0), None);
        assert!(rate_curve(&[], 30.0).is_empty());
    }
}
