//! Thinning live data to what a page can draw: [`Decimator`] turns 200 Hz accelerometer samples
//! into min/max envelopes over fixed time windows (every sample in exactly one window, peaks
//! kept); [`downsample_spectrum`] keeps a spectrum's peaks in fewer bins.

use super::AccelEnvelope;
use crate::api::Spectrum;

/// Envelopes a second for the page: 12.5 windows of 80 ms (16 samples at 200 Hz), each a minimum
/// and a maximum, so 25 points per axis per second.
pub const PAGE_ENVELOPES_PER_S: f64 = 12.5;

/// Min/max envelopes of acceleration over windows `[k·w, (k+1)·w)` of the samples' own time
/// (`w = 1 / envelopes_per_s`), so the output never exceeds `envelopes_per_s` per second of
/// signal, whatever the input rate or its jitter.
#[derive(Debug, Clone)]
pub struct Decimator {
    per_s: f64,
    window_s: f64,
    current: Option<Window>,
    skipped: u64,
}

#[derive(Debug, Clone, Copy)]
struct Window {
    index: i64,
    n: u32,
    min: [f64; 3],
    max: [f64; 3],
}

impl Decimator {
    /// A decimator giving `envelopes_per_s` windows a second; `None` unless it is finite and
    /// positive.
    pub fn new(envelopes_per_s: f64) -> Option<Self> {
        (envelopes_per_s.is_finite() && envelopes_per_s > 0.0).then(|| Self {
            per_s: envelopes_per_s,
            window_s: 1.0 / envelopes_per_s,
            current: None,
            skipped: 0,
        })
    }

    /// The page's decimator ([`PAGE_ENVELOPES_PER_S`]).
    pub fn for_page() -> Self {
        Self {
            per_s: PAGE_ENVELOPES_PER_S,
            window_s: 1.0 / PAGE_ENVELOPES_PER_S,
            current: None,
            skipped: 0,
        }
    }

    /// Width of a window, s.
    pub fn window_s(&self) -> f64 {
        self.window_s
    }

    /// Samples left out because their time or a value was not finite.
    pub fn skipped(&self) -> u64 {
        self.skipped
    }

    /// Add a sample at `t_s` (s). Returns the previous window's envelope when this sample
    /// starts a new window (a later one, or an earlier one if time went back).
    pub fn push(&mut self, t_s: f64, accel_m_s2: [f64; 3]) -> Option<AccelEnvelope> {
        let index = (t_s * self.per_s).floor();
        if !index.is_finite()
            || index.abs() >= i64::MAX as f64
            || accel_m_s2.iter().any(|a| !a.is_finite())
        {
            self.skipped += 1;
            return None;
        }
        let index = index as i64;
        match &mut self.current {
            Some(w) if w.index == index => {
                w.n += 1;
                for (k, &a) in accel_m_s2.iter().enumerate() {
                    w.min[k] = w.min[k].min(a);
                    w.max[k] = w.max[k].max(a);
                }
                None
            }
            _ => {
                let done = self.current.take().map(|w| self.envelope(w));
                self.current = Some(Window {
                    index,
                    n: 1,
                    min: accel_m_s2,
                    max: accel_m_s2,
                });
                done
            }
        }
    }

    /// The open window's envelope, if it holds any sample (at the end of a run).
    pub fn flush(&mut self) -> Option<AccelEnvelope> {
        self.current.take().map(|w| self.envelope(w))
    }

    fn envelope(&self, w: Window) -> AccelEnvelope {
        AccelEnvelope {
            t_s: w.index as f64 / self.per_s,
            dt_s: self.window_s,
            n: w.n,
            min_m_s2: w.min,
            max_m_s2: w.max,
        }
    }
}

/// A spectrum with at most `max_bins` bins: groups of `ceil(len / max_bins)` neighbouring bins
/// become one, holding the group's largest amplitude (so no peak is lost), at the group's first
/// bin's frequency. Returned unchanged when it already fits (or `max_bins` is 0).
pub fn downsample_spectrum(spectrum: &Spectrum, max_bins: usize) -> Spectrum {
    let len = spectrum.amplitude_m_s2.len();
    if max_bins == 0 || len <= max_bins {
        return spectrum.clone();
    }
    let group = len.div_ceil(max_bins);
    let amplitude_m_s2 = spectrum
        .amplitude_m_s2
        .chunks(group)
        .map(|c| c.iter().copied().fold(f64::NEG_INFINITY, f64::max))
        .map(|a| if a.is_finite() { a } else { 0.0 })
        .collect();
    Spectrum {
        t_s: spectrum.t_s,
        resolution_hz: spectrum.resolution_hz * group as f64,
        amplitude_m_s2,
        peak_hz: spectrum.peak_hz,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// 200 Hz samples of a 58.33 Hz sine of peak `a` on x, a cosine on y, 9.81 on z; the
    /// clock is offset by a quarter sample so that no sample sits on a window boundary.
    fn samples(seconds: f64, a: f64) -> Vec<(f64, [f64; 3])> {
        let n = (seconds * 200.0) as usize;
        (0..n)
            .map(|i| {
                let t = (i as f64 + 0.25) / 200.0;
                let w = 2.0 * std::f64::consts::PI * 58.33 * t;
                (t, [a * w.sin(), a * w.cos(), 9.81])
            })
            .collect()
    }

    fn run(d: &mut Decimator, input: &[(f64, [f64; 3])]) -> Vec<AccelEnvelope> {
        let mut out: Vec<_> = input.iter().filter_map(|&(t, a)| d.push(t, a)).collect();
        out.extend(d.flush());
        out
    }

    #[test]
    fn the_page_gets_at_most_25_points_per_axis_per_second() {
        let input = samples(10.0, 161.2);
        let out = run(&mut Decimator::for_page(), &input);
        // 10 s at 12.5 windows/s: exactly 125 windows of 16 samples; min + max = 25 points/s.
        assert_eq!(out.len(), 125);
        assert!(out.iter().all(|e| e.n == 16));
        assert_eq!(out.iter().map(|e| e.n as usize).sum::<usize>(), input.len());
        let points_per_axis_per_s = 2.0 * out.len() as f64 / 10.0;
        assert!(points_per_axis_per_s <= 25.0);
    }

    #[test]
    fn each_envelope_is_the_min_and_max_of_its_window_by_brute_force() {
        let input = samples(3.0, 161.2);
        let mut d = Decimator::new(10.0).unwrap_or_else(Decimator::for_page);
        for e in run(&mut d, &input) {
            let inside: Vec<_> = input
                .iter()
                .filter(|(t, _)| *t >= e.t_s && *t < e.t_s + e.dt_s)
                .collect();
            assert_eq!(inside.len(), e.n as usize, "window at {}", e.t_s);
            for k in 0..3 {
                let lo = inside
                    .iter()
                    .map(|(_, a)| a[k])
                    .fold(f64::INFINITY, f64::min);
                let hi = inside
                    .iter()
                    .map(|(_, a)| a[k])
                    .fold(f64::NEG_INFINITY, f64::max);
                assert_eq!(e.min_m_s2[k], lo);
                assert_eq!(e.max_m_s2[k], hi);
            }
        }
    }

    #[test]
    fn the_envelope_keeps_the_peak_of_the_vibration() {
        // Over one second the 200 Hz samples of a 58.33 Hz tone fall at phases spread round
        // the whole cycle, some within acos(0.98) = 0.2 rad of each crest: the largest max and
        // the smallest min are within 2 % of the 161.2 m/s² peak (an aliased 200 Hz trace
        // drawn at 25 points/s would show nothing of the sort).
        let out = run(&mut Decimator::for_page(), &samples(1.0, 161.2));
        let top = out
            .iter()
            .map(|e| e.max_m_s2[0])
            .fold(f64::NEG_INFINITY, f64::max);
        let bottom = out
            .iter()
            .map(|e| e.min_m_s2[0])
            .fold(f64::INFINITY, f64::min);
        assert!(top > 0.98 * 161.2 && top <= 161.2, "{top}");
        assert!((-161.2..-0.98 * 161.2).contains(&bottom), "{bottom}");
        assert!(out
            .iter()
            .all(|e| e.min_m_s2[2] == 9.81 && e.max_m_s2[2] == 9.81));
    }

    #[test]
    fn jittered_arrivals_and_gaps_still_give_one_envelope_per_occupied_window() {
        // Bursty host arrival: samples at 198.5 Hz with a 240 ms gap. Windows are 0.1 s.
        let mut input = Vec::new();
        let mut t = 0.0;
        for i in 0..400 {
            if i == 150 {
                t += 0.240;
            }
            input.push((t, [i as f64, 0.0, 0.0]));
            t += 1.0 / 198.5;
        }
        let mut d = Decimator::new(10.0).unwrap_or_else(Decimator::for_page);
        let out = run(&mut d, &input);
        let mut windows: Vec<i64> = input
            .iter()
            .map(|(t, _)| (t * 10.0).floor() as i64)
            .collect();
        windows.dedup();
        assert_eq!(out.len(), windows.len());
        assert_eq!(out.iter().map(|e| e.n as usize).sum::<usize>(), 400);
        assert!(out.windows(2).all(|p| p[1].t_s > p[0].t_s));
    }

    #[test]
    fn bad_samples_are_skipped_and_counted() {
        let mut d = Decimator::for_page();
        assert!(d.push(f64::NAN, [0.0; 3]).is_none());
        assert!(d.push(0.0, [f64::INFINITY, 0.0, 0.0]).is_none());
        assert!(d.push(0.01, [1.0, 2.0, 3.0]).is_none());
        assert_eq!(d.skipped(), 2);
        let e = d.flush().unwrap_or_else(|| panic!("no envelope"));
        assert_eq!(
            (e.n, e.min_m_s2, e.max_m_s2),
            (1, [1.0, 2.0, 3.0], [1.0, 2.0, 3.0])
        );
        assert!(Decimator::new(0.0).is_none());
        assert!(Decimator::new(f64::NAN).is_none());
        assert!(Decimator::new(-1.0).is_none());
    }

    #[test]
    fn time_going_back_closes_the_window() {
        let mut d = Decimator::new(1.0).unwrap_or_else(Decimator::for_page);
        assert!(d.push(5.2, [1.0; 3]).is_none());
        let e = d.push(3.1, [2.0; 3]).map(|e| (e.t_s, e.n));
        assert_eq!(e, Some((5.0, 1)));
        assert_eq!(d.flush().map(|e| e.t_s), Some(3.0));
    }

    #[test]
    fn spectra_are_thinned_by_keeping_each_groups_peak() {
        let amplitude: Vec<f64> = (0..1000)
            .map(|i| if i == 583 { 50.0 } else { 0.1 })
            .collect();
        let s = Spectrum {
            t_s: 1.0,
            resolution_hz: 0.1,
            amplitude_m_s2: amplitude,
            peak_hz: Some(58.3),
        };
        let d = downsample_spectrum(&s, 300);
        // ceil(1000 / 300) = 4 bins a group: 250 bins of 0.4 Hz; bin 583 is in group 145.
        assert_eq!(d.amplitude_m_s2.len(), 250);
        assert!((d.resolution_hz - 0.4).abs() < 1e-12);
        assert_eq!(d.amplitude_m_s2[145], 50.0);
        assert_eq!(d.amplitude_m_s2.iter().filter(|&&a| a == 50.0).count(), 1);
        assert_eq!(downsample_spectrum(&s, 1000), s);
        assert_eq!(downsample_spectrum(&s, 0), s);
    }
}
