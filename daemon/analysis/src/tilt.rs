//! The sliding angle from an accelerometer on the tilting plate (the study's physical sliding
//! test, section 2.3.2: urea on a PP plate raised slowly until it starts to slide).
//!
//! The sensor rides on the plate, so the plate's tilt is the angle between the gravity vector
//! it measures now and the one it measured while the plate lay level: θ(t) = ∠(g(t), g₀). Each
//! is the mean acceleration over a short window (vibration and sensor noise average out; the
//! plate's own slow motion adds a centripetal term far below 1 mg). The onset of sliding is the
//! time the operator marks, or detected from the tilt's own rate: the plate rises steadily while
//! the sample holds, and the operator stops raising it when the sample starts to move, so the
//! onset is where the tilt rate, after the rise, first falls below a fraction of the rise's rate
//! and stays there. The sliding angle is θ at the onset.

use crate::accel::AccelRecord;
use crate::timing;

/// Knobs of the tilt analysis.
#[derive(Debug, Clone, PartialEq)]
pub struct TiltOptions {
    /// Sample rate, Hz (default: from the arrival times, else the record's nominal rate).
    pub sample_rate_hz: Option<f64>,
    /// The level reference: the mean gravity vector over this first span, s (default 1).
    pub level_s: f64,
    /// Averaging window of the gravity vector, s (default 0.2).
    pub window_s: f64,
    /// The onset, s from the first sample, as the operator marked it (default: detected).
    pub onset_s: Option<f64>,
    /// Detection: the rise counts from the first tilt above this, degrees (default 2).
    pub rise_deg: f64,
    /// Detection: the tilt rate at the onset falls below this fraction of the rise's median
    /// rate (default 0.25) …
    pub stop_fraction: f64,
    /// … and stays below it for this long, s (default 0.5).
    pub stop_hold_s: f64,
}

impl Default for TiltOptions {
    fn default() -> Self {
        Self {
            sample_rate_hz: None,
            level_s: 1.0,
            window_s: 0.2,
            onset_s: None,
            rise_deg: 2.0,
            stop_fraction: 0.25,
            stop_hold_s: 0.5,
        }
    }
}

/// How the onset was found.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Onset {
    /// Marked by the operator.
    Marked,
    /// Detected from the tilt rate.
    Detected,
}

/// The tilt analysis of a capture.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct TiltReport {
    /// The plate's tilt at the onset of sliding, degrees.
    pub sliding_angle_deg: f64,
    /// The onset, s from the first sample.
    pub onset_s: f64,
    /// Marked or detected.
    pub onset: Onset,
    /// The largest tilt in the capture, degrees.
    pub max_tilt_deg: f64,
    /// The rise's median tilt rate, degrees/s.
    pub rise_rate_deg_per_s: f64,
    /// Sample rate used, Hz.
    pub sample_rate_hz: f64,
    /// Gravity's magnitude while level, g (near 1 for a sound sensor).
    pub level_g: f64,
    /// The tilt series: (time s, tilt degrees), one row per averaging window.
    pub series: Vec<(f64, f64)>,
}

/// Why a capture gives no sliding angle.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum TiltError {
    /// No sample rate: neither arrival times, a nominal rate nor an option.
    #[error("no sample rate: the capture has no arrival times or nominal rate; give one")]
    NoRate,
    /// An option is out of range.
    #[error("{option}: {reason}")]
    InvalidOption {
        /// Which.
        option: &'static str,
        /// Why.
        reason: String,
    },
    /// Too short for the level reference and a rise.
    #[error("the capture is {duration_s:.2} s long: too short for the {level_s} s level reference and a tilt")]
    TooShort {
        /// Its length, s.
        duration_s: f64,
        /// The level span, s.
        level_s: f64,
    },
    /// The gravity vector while level is not about 1 g.
    #[error("the level reference reads {g:.3} g, not about 1 g: not a resting sensor")]
    NotLevel {
        /// Its magnitude, g.
        g: f64,
    },
    /// The marked onset lies outside the capture.
    #[error("onset {onset_s} s is outside the capture (0 to {duration_s:.2} s)")]
    OnsetOutside {
        /// The mark.
        onset_s: f64,
        /// The capture's length.
        duration_s: f64,
    },
    /// No rise, or a rise that never stops.
    #[error("{0}")]
    NoOnset(String),
}

/// The sliding angle of a tilt capture.
pub fn sliding_angle(record: &AccelRecord, o: &TiltOptions) -> Result<TiltReport, TiltError> {
    for (option, v) in [
        ("level_s", o.level_s),
        ("window_s", o.window_s),
        ("stop_hold_s", o.stop_hold_s),
        ("rise_deg", o.rise_deg),
    ] {
        if !(v.is_finite() && v > 0.0) {
            return Err(TiltError::InvalidOption {
                option,
                reason: format!("{v} must be finite and > 0"),
            });
        }
    }
    if !(o.stop_fraction > 0.0 && o.stop_fraction < 1.0) {
        return Err(TiltError::InvalidOption {
            option: "stop_fraction",
            reason: format!("{} must be in (0, 1)", o.stop_fraction),
        });
    }
    // sample times
    let (rate, grid): (f64, Vec<usize>) = match o.sample_rate_hz {
        Some(r) if r.is_finite() && r > 0.0 => (r, (0..record.len()).collect()),
        Some(r) => {
            return Err(TiltError::InvalidOption {
                option: "sample_rate_hz",
                reason: format!("{r} must be finite and > 0"),
            })
        }
        None => match timing::from_arrivals(record) {
            Some(t) => (t.rate_hz, t.grid_index),
            None => match record.nominal_rate_hz {
                Some(r) if r > 0.0 => (r, (0..record.len()).collect()),
                _ => return Err(TiltError::NoRate),
            },
        },
    };
    let times: Vec<f64> = grid.iter().map(|&g| g as f64 / rate).collect();
    let duration_s = times.last().copied().unwrap_or(0.0);
    if duration_s < o.level_s + 2.0 * o.window_s {
        return Err(TiltError::TooShort {
            duration_s,
            level_s: o.level_s,
        });
    }
    // level reference
    let level: Vec<[f64; 3]> = times
        .iter()
        .zip(&record.acc_g)
        .filter(|(t, _)| **t <= o.level_s)
        .map(|(_, a)| *a)
        .collect();
    let g0 = mean_vector(&level);
    let level_g = norm(g0);
    if !(0.8..=1.2).contains(&level_g) {
        return Err(TiltError::NotLevel { g: level_g });
    }
    // tilt per window
    let mut series: Vec<(f64, f64)> = Vec::new();
    let mut start = 0usize;
    while start < times.len() {
        let t0 = times[start];
        let end = times[start..]
            .iter()
            .position(|t| *t >= t0 + o.window_s)
            .map_or(times.len(), |k| start + k);
        let a = mean_vector(&record.acc_g[start..end]);
        let tm = 0.5 * (t0 + times[end - 1]);
        if norm(a) > 0.0 {
            let c = (dot(a, g0) / (norm(a) * level_g)).clamp(-1.0, 1.0);
            series.push((tm, c.acos().to_degrees()));
        }
        start = end;
    }
    let max_tilt_deg = series.iter().map(|s| s.1).fold(0.0, f64::max);
    let angle_at = |t: f64| -> f64 {
        match series.iter().position(|s| s.0 >= t) {
            Some(0) => series[0].1,
            Some(k) => {
                let (a, b) = (series[k - 1], series[k]);
                a.1 + (t - a.0) / (b.0 - a.0) * (b.1 - a.1)
            }
            None => series.last().map_or(0.0, |s| s.1),
        }
    };
    // the rise: from the first window above rise_deg
    let rise_start = series.iter().position(|s| s.1 > o.rise_deg);
    let rates: Vec<(f64, f64)> = series
        .windows(2)
        .map(|w| (w[1].0, (w[1].1 - w[0].1) / (w[1].0 - w[0].0)))
        .collect();
    // the rise's rate: the median over the windows from the rise's start until the tilt first
    // reaches 90 % of its largest value (all within the rise, before any stop)
    let rise_rate = rise_start.and_then(|k| {
        let t_rise = series[k].0;
        let t_top = series[k..]
            .iter()
            .find(|s| s.1 >= 0.9 * max_tilt_deg)
            .map_or(t_rise, |s| s.0);
        let mut r: Vec<f64> = rates
            .iter()
            .filter(|(t, _)| *t > t_rise && *t <= t_top)
            .map(|(_, v)| *v)
            .collect();
        r.sort_by(f64::total_cmp);
        r.get(r.len() / 2).copied()
    });
    if let Some(onset_s) = o.onset_s {
        if !(onset_s.is_finite() && onset_s >= 0.0 && onset_s <= duration_s) {
            return Err(TiltError::OnsetOutside {
                onset_s,
                duration_s,
            });
        }
        return Ok(TiltReport {
            sliding_angle_deg: angle_at(onset_s),
            onset_s,
            onset: Onset::Marked,
            max_tilt_deg,
            rise_rate_deg_per_s: rise_rate.unwrap_or(0.0),
            sample_rate_hz: rate,
            level_g,
            series,
        });
    }
    let k0 = rise_start.ok_or_else(|| {
        TiltError::NoOnset(format!(
            "the plate never tilts above {} degrees (largest {max_tilt_deg:.2}): no rise to detect an onset in",
            o.rise_deg
        ))
    })?;
    let rise_rate = rise_rate
        .filter(|r| *r > 0.0)
        .ok_or_else(|| TiltError::NoOnset("the tilt does not rise".into()))?;
    let slow = o.stop_fraction * rise_rate;
    let t_rise = series[k0].0;
    // the first window of a stop (rate below `slow`) lasting stop_hold_s
    let mut since: Option<usize> = None;
    for (k, (t, v)) in rates.iter().enumerate() {
        if *t < t_rise {
            continue;
        }
        if *v < slow {
            let first = *since.get_or_insert(k);
            if t - rates[first].0 >= o.stop_hold_s {
                // the stop begins between the last rising window and the first slow one
                let onset_s = if first > 0 {
                    rates[first - 1].0
                } else {
                    rates[first].0
                };
                return Ok(TiltReport {
                    sliding_angle_deg: angle_at(onset_s),
                    onset_s,
                    onset: Onset::Detected,
                    max_tilt_deg,
                    rise_rate_deg_per_s: rise_rate,
                    sample_rate_hz: rate,
                    level_g,
                    series,
                });
            }
        } else {
            since = None;
        }
    }
    Err(TiltError::NoOnset(format!(
        "the tilt rises (at {rise_rate:.2} deg/s) but never stops for {} s: mark the onset",
        o.stop_hold_s
    )))
}

fn mean_vector(v: &[[f64; 3]]) -> [f64; 3] {
    let n = v.len().max(1) as f64;
    let mut m = [0.0; 3];
    for a in v {
        for i in 0..3 {
            m[i] += a[i] / n;
        }
    }
    m
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn norm(a: [f64; 3]) -> f64 {
    dot(a, a).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A plate level for 2 s, raised at `rate` deg/s to `stop` degrees, held 3 s, at 100 Hz,
    /// rotating about the sensor's y axis, with a little noise.
    fn capture(rate: f64, stop: f64) -> AccelRecord {
        let mut r = AccelRecord::new(Some(100.0));
        let mut rng = rig_config::rng::SplitMix64::new(4);
        let rise_s = stop / rate;
        let n = ((2.0 + rise_s + 3.0) * 100.0) as usize;
        for i in 0..n {
            let t = i as f64 / 100.0;
            let th = (rate * (t - 2.0)).clamp(0.0, stop).to_radians();
            let a = [
                th.sin() + 0.003 * rng.normal(),
                0.003 * rng.normal(),
                th.cos() + 0.003 * rng.normal(),
            ];
            r.push_g(a, [false; 3]);
        }
        r
    }

    #[test]
    fn detects_the_stop_of_the_rise() {
        let rep = sliding_angle(&capture(2.0, 15.32), &TiltOptions::default()).unwrap();
        assert_eq!(rep.onset, Onset::Detected);
        assert!((rep.sliding_angle_deg - 15.32).abs() < 0.3, "{rep:?}");
        assert!((rep.rise_rate_deg_per_s - 2.0).abs() < 0.1, "{rep:?}");
        assert!((rep.onset_s - (2.0 + 15.32 / 2.0)).abs() < 0.3, "{rep:?}");
    }

    #[test]
    fn a_marked_onset_reads_the_tilt_there() {
        let o = TiltOptions {
            onset_s: Some(6.0),
            ..TiltOptions::default()
        };
        let rep = sliding_angle(&capture(2.0, 15.32), &o).unwrap();
        assert_eq!(rep.onset, Onset::Marked);
        assert!((rep.sliding_angle_deg - 8.0).abs() < 0.2, "{rep:?}");
    }

    #[test]
    fn bad_input_is_named() {
        let flat = capture(2.0, 1.0);
        let e = sliding_angle(&flat, &TiltOptions::default()).unwrap_err();
        assert!(matches!(e, TiltError::NoOnset(_)), "{e}");
        let mut short = AccelRecord::new(Some(100.0));
        for _ in 0..50 {
            short.push_g([0.0, 0.0, 1.0], [false; 3]);
        }
        assert!(matches!(
            sliding_angle(&short, &TiltOptions::default()),
            Err(TiltError::TooShort { .. })
        ));
        let mut none = capture(2.0, 15.0);
        none.nominal_rate_hz = None;
        assert_eq!(
            sliding_angle(&none, &TiltOptions::default()),
            Err(TiltError::NoRate)
        );
        let o = TiltOptions {
            onset_s: Some(99.0),
            ..TiltOptions::default()
        };
        assert!(matches!(
            sliding_angle(&capture(2.0, 15.0), &o),
            Err(TiltError::OnsetOutside { .. })
        ));
    }
}
