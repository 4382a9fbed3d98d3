//! The true sample rate and lost samples, from sample counts against host arrival times.
//!
//! Frames carry no timestamps. Each arrival says "by host time t, samples up to index k had come
//! in". Sampling happened at t0 + k/R and the host can only be later, never earlier, so the points
//! (k, t) lie on or above the line t = t0 + k/R: the line is the lower envelope. We take the edge
//! of the lower convex hull above the mean sample index (the linear-programming fit of
//! "arrival ≥ sampling" that minimises the total latency), which is immune to bursty, late arrival.
//!
//! A lost notification shifts every later point up by its samples/R: a step in the envelope.
//! Steps are found on per-block envelope floors (a block is 0.5 s of samples): medians of three
//! blocks either side, so that one block delayed by a host stall is ignored; the rate is first
//! de-biased with the median floor-to-floor difference, so a step is not confused with a slope.
//! The samples after a step are moved along the sampling grid by the lost count, and the hull is
//! fitted again.
//!
//! A link-loss hole (the link dropped and came back seconds later; the sensor sampled on, but
//! what it took in the hole is lost) is a step far too large for the block medians: it would
//! bend the first envelope fit across it. Holes are therefore found first, as silences between
//! arrivals of at least [`HOLE_MIN_S`] (or at the record indices the capture's gap events name),
//! and measured by the envelope floors of the segments either side, with the rate of the longest
//! segment; a silence with no step (a host stall whose samples come in a burst after it) is no
//! hole. The rest of the fit then runs on the samples moved past the holes, so the rate is that
//! of the segments and every hole is one gap.

use crate::accel::{AccelRecord, Arrival};
use rig_stats::descriptive::median;

/// Where the sample rate came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum RateSource {
    /// Estimated from host arrival times.
    ArrivalTimes,
    /// The nominal rate (no usable arrival times).
    Nominal,
    /// Given by the caller.
    Given,
}

/// Shortest silence between arrivals that is examined as a link-loss hole, s.
pub const HOLE_MIN_S: f64 = 0.5;

/// A run of samples lost between two received samples, as the analysis finds it in a record (a
/// step in the arrival-time envelope, or a link-loss hole). What the acquisition saw happen, the
/// stream's outage in host time (the daemon's `acquisition::StreamOutage`, a capture's `gap`
/// event), is the cause of a hole; this is its trace in the samples.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct Gap {
    /// Index (in the record) of the first sample after the gap.
    pub before_sample: usize,
    /// Samples missing there.
    pub lost: usize,
    /// A link-loss hole (a silence of at least [`HOLE_MIN_S`] or a gap the capture's events
    /// name), not a lost notification.
    pub hole: bool,
}

/// Sample rate and the position of every received sample on the sensor's sampling grid.
#[derive(Debug, Clone, PartialEq)]
pub struct Timeline {
    /// Sample rate, Hz.
    pub rate_hz: f64,
    /// Where it came from.
    pub source: RateSource,
    /// Per received sample: its index on the sampling grid (its record index plus the samples
    /// lost before it). Strictly increasing.
    pub grid_index: Vec<usize>,
    /// The gaps found.
    pub gaps: Vec<Gap>,
    /// Median arrival latency above the envelope, s (when from arrival times).
    pub median_latency_s: Option<f64>,
    /// Largest arrival latency above the envelope, s.
    pub max_latency_s: Option<f64>,
}

impl Timeline {
    /// A gap-free timeline at `rate_hz`.
    pub fn uniform(samples: usize, rate_hz: f64, source: RateSource) -> Self {
        Self {
            rate_hz,
            source,
            grid_index: (0..samples).collect(),
            gaps: Vec::new(),
            median_latency_s: None,
            max_latency_s: None,
        }
    }

    /// Total samples lost in gaps.
    pub fn lost_samples(&self) -> usize {
        self.gaps.iter().map(|g| g.lost).sum()
    }

    /// Length of the sampling grid (received + lost).
    pub fn grid_len(&self) -> usize {
        self.grid_index.last().map(|&g| g + 1).unwrap_or(0)
    }
}

/// Line t = offset + slope·x under all points, touching the lower hull above the mean x.
fn lower_envelope(points: &[(f64, f64)]) -> Option<(f64, f64)> {
    if points.len() < 2 {
        return None;
    }
    let cross = |o: (f64, f64), a: (f64, f64), b: (f64, f64)| {
        (a.0 - o.0) * (b.1 - o.1) - (a.1 - o.1) * (b.0 - o.0)
    };
    let mut hull: Vec<(f64, f64)> = Vec::with_capacity(64);
    for &p in points {
        while hull.len() >= 2 && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0.0 {
            hull.pop();
        }
        hull.push(p);
    }
    let mean_x = points.iter().map(|p| p.0).sum::<f64>() / points.len() as f64;
    let j = hull
        .windows(2)
        .position(|w| w[0].0 <= mean_x && mean_x <= w[1].0)
        .unwrap_or(0);
    let (a, b) = (*hull.get(j)?, *hull.get(j + 1)?);
    let slope = (b.1 - a.1) / (b.0 - a.0);
    (slope.is_finite() && slope > 0.0).then_some((a.1 - slope * a.0, slope))
}

/// A step up in the arrival-latency floor.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
struct Step {
    /// Index of the arrival after which the samples were lost.
    after: usize,
    /// Samples lost.
    lost: usize,
    /// A link-loss hole (found before the envelope fit).
    hole: bool,
    /// Arrivals `[lo, hi)` around the step whose side of it is uncertain: left out of the hull.
    uncertain: (usize, usize),
}

/// Steps up in the arrival-latency floor of `points` (sample index, arrival time).
fn find_steps(points: &[(f64, f64)], slope: f64, block_samples: f64) -> Vec<Step> {
    let resid: Vec<f64> = points.iter().map(|&(x, t)| t - slope * x).collect();
    // Blocks of arrivals by sample index.
    let mut blocks: Vec<(usize, usize, f64)> = Vec::new(); // (first arrival, end, floor)
    let mut start = 0;
    while start < points.len() {
        let limit = points[start].0 + block_samples;
        let mut end = start;
        let mut floor = f64::INFINITY;
        while end < points.len() && points[end].0 < limit {
            floor = floor.min(resid[end]);
            end += 1;
        }
        blocks.push((start, end, floor));
        start = end;
    }
    // A short last block has an unreliable floor: fold it into the one before.
    if blocks.len() >= 2 {
        let (s_last, e_last, f_last) = blocks[blocks.len() - 1];
        let span = points[e_last - 1].0 - points[s_last].0;
        if span < 0.5 * block_samples {
            blocks.pop();
            if let Some(prev) = blocks.last_mut() {
                prev.1 = e_last;
                prev.2 = prev.2.min(f_last);
            }
        }
    }
    let nb = blocks.len();
    // Three full blocks each side of a step.
    if nb < 6 {
        return Vec::new();
    }
    let floors: Vec<f64> = blocks.iter().map(|b| b.2).collect();
    let mut jumps = vec![0.0; nb];
    for b in 3..=nb - 3 {
        let left = median(&floors[b.saturating_sub(3)..b]).unwrap_or(0.0);
        let right = median(&floors[b..(b + 3).min(nb)]).unwrap_or(0.0);
        jumps[b] = right - left;
    }
    let threshold = 0.6 * slope;
    let mut steps = Vec::new();
    for b in 3..=nb - 3 {
        let j = jumps[b];
        let lo = b.saturating_sub(2);
        let hi = (b + 3).min(nb);
        let is_max = (lo..hi).all(|o| jumps[o] < j || (jumps[o] == j && o >= b));
        if j > threshold && is_max {
            let right = median(&floors[b..(b + 3).min(nb)]).unwrap_or(0.0);
            // The loss came after the last arrival clearly below the new floor. Placing it late
            // is harmless to the rate (a late point is just late); placing it early would shift
            // old points below the envelope.
            let cut = right - 0.2 * j;
            let search_lo = blocks[b - 1].0;
            let search_hi = blocks[b + 1].1;
            let last_low = (search_lo..search_hi).rev().find(|&i| resid[i] < cut);
            let after = last_low.unwrap_or(blocks[b].0.saturating_sub(1));
            let lost = (j / slope).round().max(1.0) as usize;
            steps.push(Step {
                after,
                lost,
                hole: false,
                uncertain: (search_lo, search_hi),
            });
        }
    }
    steps
}

/// Estimate the timeline from the record's arrivals; `None` when they cannot give a rate.
pub fn from_arrivals(record: &AccelRecord) -> Option<Timeline> {
    from_arrival_list(&record.arrivals, record.len())
}

/// [`from_arrivals`] for arrivals without their samples (e.g. a live rate estimate that keeps
/// only sample counts): `samples` is the number of samples the arrivals cover.
pub fn from_arrival_list(arrivals: &[Arrival], samples: usize) -> Option<Timeline> {
    from_arrival_list_with(arrivals, samples, &[])
}

/// Envelope floor (least `t − slope·x`) of `points[range]`, `None` when it has under 4 points.
fn floor_of(points: &[(f64, f64)], range: std::ops::Range<usize>, slope: f64) -> Option<f64> {
    let pts = points.get(range)?;
    if pts.len() < 4 {
        return None;
    }
    pts.iter().map(|&(x, t)| t - slope * x).reduce(f64::min)
}

/// Link-loss holes of `points` (sample index, arrival time): arrival indices `i` (the first
/// arrival after the hole) that follow a silence of at least [`HOLE_MIN_S`] or are in `known`,
/// with the samples lost there measured on the floors of the segments either side. Returns the
/// holes and the slope of the longest segment.
fn find_holes(points: &[(f64, f64)], known: &[usize]) -> (Vec<Step>, Option<f64>) {
    // A silence is long next to the usual time between arrivals, too (times in the wrong unit
    // make every interval long).
    let dts: Vec<f64> = points.windows(2).map(|w| w[1].1 - w[0].1).collect();
    let min_silence_s = HOLE_MIN_S.max(20.0 * median(&dts).unwrap_or(0.0));
    let mut cand: Vec<usize> = (1..points.len())
        .filter(|&i| points[i].1 - points[i - 1].1 >= min_silence_s || known.contains(&i))
        .collect();
    cand.dedup();
    if cand.is_empty() {
        return (Vec::new(), None);
    }
    // Segments between candidates; the longest gives the rate.
    let mut bounds = vec![0];
    bounds.extend(&cand);
    bounds.push(points.len());
    let slope = bounds
        .windows(2)
        .filter(|w| w[1] - w[0] >= 8)
        .max_by(|a, b| {
            let span = |w: &[usize]| points[w[1] - 1].0 - points[w[0]].0;
            span(a).total_cmp(&span(b))
        })
        .and_then(|w| lower_envelope(&points[w[0]..w[1]]).map(|(_, s)| s));
    let Some(slope) = slope else {
        return (Vec::new(), None);
    };
    let rate = 1.0 / slope;
    let mut holes = Vec::new();
    for (ci, &i) in cand.iter().enumerate() {
        let lo = bounds[ci];
        let hi = bounds[ci + 2];
        // At most 3 s of samples either side: the floors are local.
        let reach = 3.0 * rate;
        let lo = (lo..i)
            .find(|&j| points[j].0 >= points[i - 1].0 - reach)
            .unwrap_or(lo);
        let hi = (i..hi)
            .rev()
            .find(|&j| points[j].0 <= points[i].0 + reach)
            .map_or(hi, |j| j + 1);
        let jump = match (
            floor_of(points, lo..i, slope),
            floor_of(points, i..hi, slope),
        ) {
            (Some(a), Some(b)) => b - a,
            // Too few arrivals to see a floor: the silence less what the arrival brought.
            _ => {
                let brought = points[i].0 - points[i - 1].0;
                (points[i].1 - points[i - 1].1) - brought * slope
            }
        };
        let lost = (jump / slope).round();
        // No more samples lost than the silence could hold.
        let silence = (points[i].1 - points[i - 1].1) / slope;
        if lost >= 1.0 && lost <= 1.2 * silence + 4.0 {
            holes.push(Step {
                after: i - 1,
                lost: lost as usize,
                hole: true,
                uncertain: (i, i),
            });
        }
    }
    (holes, Some(slope))
}

/// Re-measure each hole of `steps` on `shifted` (points already moved past every step): the
/// floor jump left across a hole is its count error.
fn correct_holes(steps: &mut [Step], shifted: &[(f64, f64)], slope: f64, rate: f64) {
    let hole_at: Vec<usize> = steps
        .iter()
        .filter(|s| s.hole)
        .map(|s| s.after + 1)
        .collect();
    for st in steps.iter_mut().filter(|s| s.hole) {
        let i = st.after + 1;
        let prev = hole_at
            .iter()
            .copied()
            .filter(|&h| h < i)
            .max()
            .unwrap_or(0);
        let next = hole_at
            .iter()
            .copied()
            .filter(|&h| h > i)
            .min()
            .unwrap_or(shifted.len());
        let reach = 3.0 * rate;
        let lo = (prev..i)
            .find(|&j| shifted[j].0 >= shifted[i - 1].0 - reach)
            .unwrap_or(prev);
        let hi = (i..next)
            .rev()
            .find(|&j| shifted[j].0 <= shifted[i].0 + reach)
            .map_or(next, |j| j + 1);
        if let (Some(a), Some(b)) = (
            floor_of(shifted, lo..i, slope),
            floor_of(shifted, i..hi, slope),
        ) {
            let fix = ((b - a) / slope).round();
            if fix.is_finite() {
                st.lost = (st.lost as f64 + fix).max(1.0) as usize;
            }
        }
    }
}

/// [`from_arrival_list`] with the record indices `known_gaps` at which the capture says samples
/// went missing (its `gap` events' `next_index`): a hole is looked for there even after a short
/// silence.
pub fn from_arrival_list_with(
    arrivals: &[Arrival],
    samples: usize,
    known_gaps: &[usize],
) -> Option<Timeline> {
    let arrivals: Vec<&Arrival> = arrivals
        .iter()
        .filter(|a| a.samples > 0 && a.t_host_s.is_finite())
        .collect();
    if arrivals.len() < 8 {
        return None;
    }
    let n = samples;
    let last_index = |a: &Arrival| (a.first_sample + a.samples).min(n).saturating_sub(1);
    // Keep arrivals in order of sample index (they are, from any recorder).
    let base: Vec<(f64, f64)> = arrivals
        .iter()
        .map(|a| (last_index(a) as f64, a.t_host_s))
        .collect();
    if base.windows(2).any(|w| w[1].0 <= w[0].0) {
        return None;
    }
    // Arrival indices whose first sample is a known gap's next sample.
    let known: Vec<usize> = known_gaps
        .iter()
        .filter_map(|&k| arrivals.iter().position(|a| a.first_sample == k))
        .filter(|&i| i > 0)
        .collect();
    let (holes, _) = find_holes(&base, &known);
    // The points moved past the holes: the envelope is fitted on the segments.
    let base_h: Vec<(f64, f64)> = {
        let mut lost = 0usize;
        let mut hi = 0;
        base.iter()
            .enumerate()
            .map(|(i, &(x, t))| {
                while hi < holes.len() && holes[hi].after < i {
                    lost += holes[hi].lost;
                    hi += 1;
                }
                (x + lost as f64, t)
            })
            .collect()
    };
    let near_hole = |st: &Step| {
        holes
            .iter()
            .any(|h| st.uncertain.0 <= h.after + 1 && h.after < st.uncertain.1)
    };
    let base = &base;
    let (_, slope0) = lower_envelope(&base_h)?;
    let rate0 = 1.0 / slope0;
    let block = (0.5 * rate0).max(32.0);
    // De-bias the slope with the median floor-to-floor change (robust to a few steps).
    let slope1 = {
        let resid: Vec<(f64, f64)> = base_h.iter().map(|&(x, t)| (x, t - slope0 * x)).collect();
        let mut floors = Vec::new();
        let mut i = 0;
        while i < resid.len() {
            let limit = resid[i].0 + block;
            let mut f = f64::INFINITY;
            while i < resid.len() && resid[i].0 < limit {
                f = f.min(resid[i].1);
                i += 1;
            }
            floors.push(f);
        }
        let diffs: Vec<f64> = floors.windows(2).map(|w| w[1] - w[0]).collect();
        slope0 + median(&diffs).unwrap_or(0.0) / block
    };
    let mut steps: Vec<Step> = find_steps(&base_h, slope1, block)
        .into_iter()
        .filter(|st| !near_hole(st))
        .collect();
    steps.extend(holes.iter().copied());
    let mut shifted = base.clone();
    let mut slope = slope1;
    let mut offset = 0.0;
    for _pass in 0..3 {
        let mut lost_before = 0usize;
        let mut si = 0;
        steps.sort_unstable();
        for (i, p) in shifted.iter_mut().enumerate() {
            while si < steps.len() && steps[si].after < i {
                lost_before += steps[si].lost;
                si += 1;
            }
            p.0 = base[i].0 + lost_before as f64;
        }
        // The hull leaves out the arrivals near a step.
        let certain: Vec<(f64, f64)> = shifted
            .iter()
            .enumerate()
            .filter(|(i, _)| {
                !steps
                    .iter()
                    .any(|st| st.uncertain.0 <= *i && *i < st.uncertain.1)
            })
            .map(|(_, &p)| p)
            .collect();
        let (o, s) = lower_envelope(&certain).or_else(|| lower_envelope(&shifted))?;
        offset = o;
        slope = s;
        let before: Vec<usize> = steps.iter().map(|st| st.lost).collect();
        correct_holes(&mut steps, &shifted, slope, 1.0 / slope);
        let corrected = steps.iter().map(|st| st.lost).ne(before.iter().copied());
        let more: Vec<Step> = find_steps(&shifted, slope, block)
            .into_iter()
            .filter(|st| !near_hole(st))
            .collect();
        if more.is_empty() && !corrected {
            break;
        }
        steps.extend(more);
    }
    // Per sample grid index.
    let mut grid_index = Vec::with_capacity(n);
    let mut gaps = Vec::new();
    let mut lost_before = 0;
    let mut si = 0;
    steps.sort_unstable();
    for (ai, a) in arrivals.iter().enumerate() {
        let first = a.first_sample.min(n);
        let mut lost_here = 0;
        let mut hole = false;
        while si < steps.len() && steps[si].after < ai {
            lost_here += steps[si].lost;
            hole |= steps[si].hole;
            si += 1;
        }
        if lost_here > 0 {
            gaps.push(Gap {
                before_sample: first,
                lost: lost_here,
                hole,
            });
            lost_before += lost_here;
        }
        while grid_index.len() < (first + a.samples).min(n) {
            grid_index.push(grid_index.len() + lost_before);
        }
    }
    while grid_index.len() < n {
        grid_index.push(grid_index.len() + lost_before);
    }
    let lat: Vec<f64> = shifted
        .iter()
        .map(|&(x, t)| t - offset - slope * x)
        .collect();
    Some(Timeline {
        rate_hz: 1.0 / slope,
        source: RateSource::ArrivalTimes,
        grid_index,
        gaps,
        median_latency_s: median(&lat),
        max_latency_s: lat.iter().cloned().reduce(f64::max),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record_with(arrivals: &[(usize, f64)]) -> AccelRecord {
        let mut r = AccelRecord::new(Some(200.0));
        for &(count, t) in arrivals {
            for _ in 0..count {
                r.push_g([0.0, 0.0, 1.0], [false; 3]);
            }
            r.mark_arrival(t);
        }
        r
    }

    #[test]
    fn envelope_recovers_rate_under_late_bursty_arrival() {
        let rate = 198.6;
        let mut arr = Vec::new();
        let mut k = 0usize;
        let mut x = 12345u64;
        let mut rnd = || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            (x >> 11) as f64 / (1u64 << 53) as f64
        };
        while k < 6000 {
            k += 4;
            let late = 0.001 + 0.01 * rnd() + if rnd() < 0.02 { 0.2 * rnd() } else { 0.0 };
            arr.push((4, (k - 1) as f64 / rate + late));
        }
        // Monotone host clock.
        for i in 1..arr.len() {
            if arr[i].1 < arr[i - 1].1 {
                arr[i].1 = arr[i - 1].1;
            }
        }
        let tl = from_arrivals(&record_with(&arr)).unwrap();
        assert!((tl.rate_hz / rate - 1.0).abs() < 2e-4, "{}", tl.rate_hz);
        assert!(tl.gaps.is_empty(), "{:?}", tl.gaps);
    }

    #[test]
    fn a_lost_notification_is_a_step() {
        let rate = 200.0;
        let mut arr = Vec::new();
        for g in 0..2000usize {
            if g == 1000 || g == 1001 {
                continue; // two notifications of two samples lost
            }
            let jitter = 0.001 * ((g * 7919) % 5) as f64;
            arr.push((2, (2 * g + 1) as f64 / rate + 0.002 + jitter));
        }
        let tl = from_arrivals(&record_with(&arr)).unwrap();
        assert_eq!(tl.lost_samples(), 4, "{:?}", tl.gaps);
        assert!((tl.rate_hz / rate - 1.0).abs() < 1e-4, "{}", tl.rate_hz);
        assert_eq!(tl.grid_index.len(), arr.len() * 2);
        assert!(tl.grid_index.windows(2).all(|w| w[1] > w[0]));
    }

    /// Arrivals of 4 samples at 200 Hz for 20 s; in [10 s, 11 s) either nothing is sampled
    /// for the host (a hole) or everything arrives at 11 s in one burst (a host stall).
    fn one_second_silence(hole: bool) -> Vec<(usize, f64)> {
        let rate = 200.0;
        let mut arr = Vec::new();
        let mut backlog = 0;
        for g in 0..1000usize {
            let t = (4 * g + 3) as f64 / rate + 0.002 + 0.001 * ((g * 7919) % 3) as f64;
            if (10.0..11.0).contains(&t) {
                if !hole {
                    backlog += 4;
                }
                continue;
            }
            let t = if backlog > 0 { t.max(11.0) } else { t };
            arr.push((4 + backlog, t));
            backlog = 0;
        }
        arr
    }

    #[test]
    fn a_silence_with_samples_lost_is_one_hole() {
        let tl = from_arrivals(&record_with(&one_second_silence(true))).unwrap();
        assert_eq!(tl.gaps.len(), 1, "{:?}", tl.gaps);
        assert!(tl.gaps[0].hole);
        assert!((tl.gaps[0].lost as i64 - 200).abs() <= 4, "{:?}", tl.gaps);
        assert!((tl.rate_hz / 200.0 - 1.0).abs() < 1e-4, "{}", tl.rate_hz);
    }

    #[test]
    fn a_host_stall_with_its_samples_in_a_burst_is_no_hole() {
        let tl = from_arrivals(&record_with(&one_second_silence(false))).unwrap();
        assert!(tl.gaps.is_empty(), "{:?}", tl.gaps);
        assert!((tl.rate_hz / 200.0 - 1.0).abs() < 1e-4, "{}", tl.rate_hz);
    }
}
