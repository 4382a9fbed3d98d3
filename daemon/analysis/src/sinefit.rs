//! The clipping-aware, windowed least-squares sine fit (IEEE Std 1057 four-parameter fit).
//!
//! The record is cut into windows of a few dozen cycles' worth of samples on the sampling grid
//! (lost samples leave holes, they do not shift later samples). In each window the three axes are
//! fitted jointly: per axis a·cos ωt + b·sin ωt + c (c takes gravity and bias), one shared ω,
//! Gauss–Newton from the best point of a coarse ω grid around the global estimate. Clipped
//! samples are left out of their axis' sums, so a cut-off crest does not bias the fit. Each window
//! has its own frequency and phase, so slow speed wander costs nothing and a lost notification
//! spoils at most the window it falls in (rejected by its residual).

use super::linalg::solve;
use super::timing::Timeline;
use crate::accel::AccelRecord;

/// The fit of one window.
#[derive(Debug, Clone, PartialEq)]
pub struct WindowFit {
    /// Window centre, s from the first sample.
    pub t_center_s: f64,
    /// Fitted angular frequency, rad/s.
    pub omega: f64,
    /// Per axis (cos, sin) amplitudes of acceleration, g.
    pub acc_g: [[f64; 2]; 3],
    /// Per axis constant term (gravity + bias), g.
    pub offset_g: [f64; 3],
    /// RMS residual over the samples used, g.
    pub residual_rms_g: f64,
    /// Axis-samples used (clipped ones left out).
    pub used: usize,
}

struct Window {
    /// Time from the window centre, s.
    t: Vec<f64>,
    /// Grid steps from the window's first sample.
    step: Vec<usize>,
    /// Time of the first sample from the centre, s.
    t_first: f64,
    /// Grid spacing, s.
    dt: f64,
    y: [Vec<f64>; 3],
    ok: [Vec<bool>; 3],
}

impl Window {
    /// (sin ωt, cos ωt) per sample, by complex rotation along the sampling grid (one sin_cos
    /// per window instead of one per sample).
    fn phasors(&self, omega: f64) -> Vec<(f64, f64)> {
        let (mut s, mut c) = (omega * self.t_first).sin_cos();
        let (rs, rc) = (omega * self.dt).sin_cos();
        let mut at = 0usize;
        let mut out = Vec::with_capacity(self.step.len());
        for &g in &self.step {
            while at < g {
                let ns = s * rc + c * rs;
                c = c * rc - s * rs;
                s = ns;
                at += 1;
            }
            out.push((s, c));
        }
        out
    }
}

/// Linear 3-parameter fit per axis at fixed ω: parameters and total squared residual.
fn linear_fit(w: &Window, omega: f64) -> Option<([[f64; 3]; 3], f64)> {
    let mut params = [[0.0; 3]; 3];
    let mut cost = 0.0;
    let cs = w.phasors(omega);
    for axis in 0..3 {
        let mut a = [0.0; 9];
        let mut b = [0.0; 3];
        let mut yy = 0.0;
        for (n, &(s, c)) in cs.iter().enumerate() {
            if !w.ok[axis][n] {
                continue;
            }
            let y = w.y[axis][n];
            let x = [c, s, 1.0];
            for i in 0..3 {
                for j in 0..3 {
                    a[i * 3 + j] += x[i] * x[j];
                }
                b[i] += x[i] * y;
            }
            yy += y * y;
        }
        let rhs = b;
        solve(&mut a, &mut b, 3)?;
        params[axis] = b;
        cost += yy - (b[0] * rhs[0] + b[1] * rhs[1] + b[2] * rhs[2]);
    }
    Some((params, cost.max(0.0)))
}

fn cost_of(w: &Window, p: &[[f64; 3]; 3], omega: f64) -> f64 {
    let mut cost = 0.0;
    for (n, &(s, c)) in w.phasors(omega).iter().enumerate() {
        for axis in 0..3 {
            if w.ok[axis][n] {
                let r = w.y[axis][n] - (p[axis][0] * c + p[axis][1] * s + p[axis][2]);
                cost += r * r;
            }
        }
    }
    cost
}

/// Four-parameter (shared ω) Gauss–Newton fit of one window.
fn fit_window(w: &Window, omega0: f64, search: f64) -> Option<([[f64; 3]; 3], f64, f64)> {
    // Coarse grid of ω for a start inside the basin of convergence: a window of 16 cycles
    // slips a quarter cycle per 1.5 % of frequency error, so 0.75 % steps land well inside it.
    const STEP: f64 = 0.0075;
    let steps = (search / STEP).ceil() as i32;
    let mut best: Option<([[f64; 3]; 3], f64, f64)> = None;
    for j in -steps..=steps {
        let om = omega0 * (1.0 + STEP * f64::from(j));
        if let Some((p, c)) = linear_fit(w, om) {
            if best.as_ref().is_none_or(|b| c < b.2) {
                best = Some((p, om, c));
            }
        }
    }
    let (mut p, mut omega, mut cost) = best?;
    for _iter in 0..12 {
        let mut jtj = [0.0; 100];
        let mut jtr = [0.0; 10];
        let cs = w.phasors(omega);
        for (n, (&t, &(s, c))) in w.t.iter().zip(&cs).enumerate() {
            for axis in 0..3 {
                if !w.ok[axis][n] {
                    continue;
                }
                let pa = &p[axis];
                let r = w.y[axis][n] - (pa[0] * c + pa[1] * s + pa[2]);
                let dw = t * (-pa[0] * s + pa[1] * c);
                let cols = [3 * axis, 3 * axis + 1, 3 * axis + 2, 9];
                let vals = [c, s, 1.0, dw];
                for i in 0..4 {
                    jtr[cols[i]] += vals[i] * r;
                    for j in 0..4 {
                        jtj[cols[i] * 10 + cols[j]] += vals[i] * vals[j];
                    }
                }
            }
        }
        let mut step = jtr;
        solve(&mut jtj, &mut step, 10)?;
        let mut scale = 1.0;
        let mut accepted = false;
        for _halving in 0..6 {
            let mut q = p;
            for axis in 0..3 {
                for k in 0..3 {
                    q[axis][k] += scale * step[3 * axis + k];
                }
            }
            let om = omega + scale * step[9];
            let c = cost_of(w, &q, om);
            if c <= cost {
                let converged = (scale * step[9]).abs() <= 1e-10 * omega.abs();
                p = q;
                omega = om;
                cost = c;
                accepted = true;
                if converged {
                    return Some((p, omega, cost));
                }
                break;
            }
            scale *= 0.5;
        }
        if !accepted {
            break;
        }
    }
    Some((p, omega, cost))
}

/// Fit every window of `window_samples` grid samples; windows whose axes have too few unclipped
/// samples, or whose fit fails, are skipped. Returns the fits and the number of windows tried.
pub fn fit_windows(
    record: &AccelRecord,
    timeline: &Timeline,
    omega0: f64,
    window_samples: usize,
    search: f64,
) -> (Vec<WindowFit>, usize) {
    let m = timeline.grid_len();
    let rate = timeline.rate_hz;
    let nw = (m / window_samples.max(1)).max(1);
    let mut fits = Vec::with_capacity(nw);
    let mut k = 0;
    let n = record.len();
    for wi in 0..nw {
        let g_lo = wi * m / nw;
        let g_hi = (wi + 1) * m / nw;
        let center = 0.5 * (g_lo + g_hi) as f64;
        let mut w = Window {
            t: Vec::with_capacity(g_hi - g_lo),
            step: Vec::with_capacity(g_hi - g_lo),
            t_first: 0.0,
            dt: 1.0 / rate,
            y: [Vec::new(), Vec::new(), Vec::new()],
            ok: [Vec::new(), Vec::new(), Vec::new()],
        };
        let mut first_g = g_lo;
        while k < n && timeline.grid_index[k] < g_hi {
            let g = timeline.grid_index[k];
            if g >= g_lo {
                if w.t.is_empty() {
                    w.t_first = (g as f64 - center) / rate;
                    first_g = g;
                }
                w.t.push((g as f64 - center) / rate);
                w.step.push(g - first_g);
                for axis in 0..3 {
                    w.y[axis].push(record.acc_g[k][axis]);
                    w.ok[axis].push(!record.clipped[k][axis]);
                }
            }
            k += 1;
        }
        let len = w.t.len();
        let used: Vec<usize> = (0..3)
            .map(|a| w.ok[a].iter().filter(|&&o| o).count())
            .collect();
        let min_used = (len / 4).max(6);
        if len < 12 || used.iter().any(|&u| u < min_used) {
            continue;
        }
        if let Some((p, omega, cost)) = fit_window(&w, omega0, search) {
            let total: usize = used.iter().sum();
            let rms = (cost / total as f64).sqrt();
            let fit = WindowFit {
                t_center_s: center / rate,
                omega,
                acc_g: [0, 1, 2].map(|a| [p[a][0], p[a][1]]),
                offset_g: [0, 1, 2].map(|a| p[a][2]),
                residual_rms_g: rms,
                used: total,
            };
            let finite = fit.omega.is_finite()
                && fit.residual_rms_g.is_finite()
                && fit.acc_g.iter().flatten().all(|v| v.is_finite())
                && fit.offset_g.iter().all(|v| v.is_finite());
            if finite && (omega / omega0 - 1.0).abs() < search + 0.02 {
                fits.push(fit);
            }
        }
    }
    (fits, nw)
}
