//! Optimisation over a design region: the range a fitted surface reaches in a box, and
//! Derringer–Suich desirability (target-is-best) maximised from several starts by Nelder–Mead.
//!
//! Derringer & Suich (1980), "Simultaneous optimization of several response variables", J.
//! Quality Technology 12, 214–219: each response y gets d = ((y − L)/(T − L))^s below its
//! target T, ((U − y)/(U − T))^t above, 0 outside [L, U]; the overall desirability is their
//! geometric mean. Here s = t = 1 and [L, U] is what the response's surface reaches in the
//! region, so d = 1 exactly on the target and 0 only at the surface's extremes.

use rig_config::rng::SplitMix64;

/// A target-is-best goal: target T within the limits [low, high].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TargetGoal {
    /// L, where d falls to 0 below the target.
    pub low: f64,
    /// T.
    pub target: f64,
    /// U, where d falls to 0 above the target.
    pub high: f64,
}

impl TargetGoal {
    /// The desirability of `y`: 1 at the target, falling linearly to 0 at the limits.
    pub fn desirability(&self, y: f64) -> f64 {
        if !y.is_finite() || y < self.low || y > self.high {
            0.0
        } else if y <= self.target {
            if self.target > self.low {
                (y - self.low) / (self.target - self.low)
            } else {
                1.0
            }
        } else if self.high > self.target {
            (self.high - y) / (self.high - self.target)
        } else {
            1.0
        }
    }
}

/// A response surface: a function of one coded point.
pub type Surface<'a> = &'a dyn Fn(&[f64]) -> f64;

/// A box: per coordinate (low, high).
pub type Bounds = [(f64, f64)];

fn clamp_to(x: &[f64], b: &Bounds) -> Vec<f64> {
    x.iter()
        .zip(b)
        .map(|(v, (lo, hi))| v.clamp(*lo, *hi))
        .collect()
}

/// `f` inside the box, continued outside it by its value at the nearest point of the box plus
/// a steep penalty on the distance, so that Nelder–Mead stays in the box.
fn boxed(f: &dyn Fn(&[f64]) -> f64, x: &[f64], b: &Bounds) -> f64 {
    let c = clamp_to(x, b);
    let d2: f64 = x.iter().zip(&c).map(|(a, b)| (a - b).powi(2)).sum();
    f(&c) + 1e6 * d2
}

/// Nelder–Mead minimisation of `f` from `start` with initial simplex steps `step`; returns the
/// best point and its value.
pub fn nelder_mead(f: &dyn Fn(&[f64]) -> f64, start: &[f64], step: &[f64]) -> (Vec<f64>, f64) {
    let k = start.len();
    let mut simplex: Vec<(Vec<f64>, f64)> = Vec::with_capacity(k + 1);
    simplex.push((start.to_vec(), f(start)));
    for i in 0..k {
        let mut p = start.to_vec();
        p[i] += step[i];
        let v = f(&p);
        simplex.push((p, v));
    }
    let at = |c: &[f64], d: &[f64], t: f64| -> Vec<f64> {
        c.iter().zip(d).map(|(c, d)| c + t * (d - c)).collect()
    };
    for _ in 0..400 * (k + 1) {
        simplex.sort_by(|a, b| a.1.total_cmp(&b.1));
        let (best, worst) = (simplex[0].1, simplex[k].1);
        let size = simplex[1..]
            .iter()
            .map(|(p, _)| {
                p.iter()
                    .zip(&simplex[0].0)
                    .map(|(a, b)| (a - b).abs())
                    .fold(0.0, f64::max)
            })
            .fold(0.0, f64::max);
        if (worst - best).abs() <= 1e-14 * (1.0 + best.abs()) && size < 1e-9 {
            break;
        }
        let centroid: Vec<f64> = (0..k)
            .map(|j| simplex[..k].iter().map(|(p, _)| p[j]).sum::<f64>() / k as f64)
            .collect();
        let xr = at(&centroid, &simplex[k].0, -1.0);
        let fr = f(&xr);
        if fr < simplex[0].1 {
            let xe = at(&centroid, &simplex[k].0, -2.0);
            let fe = f(&xe);
            simplex[k] = if fe < fr { (xe, fe) } else { (xr, fr) };
        } else if fr < simplex[k - 1].1 {
            simplex[k] = (xr, fr);
        } else {
            let (xc, fc) = if fr < simplex[k].1 {
                let xc = at(&centroid, &xr, 0.5);
                let fc = f(&xc);
                (xc, fc)
            } else {
                let xc = at(&centroid, &simplex[k].0, 0.5);
                let fc = f(&xc);
                (xc, fc)
            };
            if fc < simplex[k].1.min(fr) {
                simplex[k] = (xc, fc);
            } else {
                let x0 = simplex[0].0.clone();
                for s in simplex.iter_mut().skip(1) {
                    s.0 = at(&x0, &s.0, 0.5);
                    s.1 = f(&s.0);
                }
            }
        }
    }
    simplex.sort_by(|a, b| a.1.total_cmp(&b.1));
    simplex.swap_remove(0)
}

/// Start points in a box: its centre, then `starts − 1` points drawn uniformly from `seed`.
pub fn start_points(b: &Bounds, starts: usize, seed: u64) -> Vec<Vec<f64>> {
    let mut rng = SplitMix64::new(seed);
    let mut pts = vec![b.iter().map(|(lo, hi)| 0.5 * (lo + hi)).collect::<Vec<_>>()];
    while pts.len() < starts.max(1) {
        pts.push(b.iter().map(|(lo, hi)| rng.range(*lo, *hi)).collect());
    }
    pts
}

/// The smallest of `f` over the box from several starts: (point, value).
pub fn minimise_in_box(
    f: &dyn Fn(&[f64]) -> f64,
    b: &Bounds,
    starts: usize,
    seed: u64,
) -> (Vec<f64>, f64) {
    let step: Vec<f64> = b.iter().map(|(lo, hi)| 0.25 * (hi - lo)).collect();
    let g = |x: &[f64]| boxed(f, x, b);
    start_points(b, starts, seed)
        .iter()
        .map(|s| {
            let (x, _) = nelder_mead(&g, s, &step);
            let x = clamp_to(&x, b);
            let v = f(&x);
            (x, v)
        })
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .unwrap_or_else(|| (Vec::new(), f64::NAN))
}

/// What a surface reaches in a box.
#[derive(Debug, Clone, PartialEq)]
pub struct SurfaceRange {
    /// Smallest value and where.
    pub min: (Vec<f64>, f64),
    /// Largest value and where.
    pub max: (Vec<f64>, f64),
}

/// The range of `f` over the box, from several starts.
pub fn surface_range(
    f: &dyn Fn(&[f64]) -> f64,
    b: &Bounds,
    starts: usize,
    seed: u64,
) -> SurfaceRange {
    let min = minimise_in_box(f, b, starts, seed);
    let neg = |x: &[f64]| -f(x);
    let (xmax, vmax) = minimise_in_box(&neg, b, starts, seed ^ 0x5eed);
    SurfaceRange {
        min,
        max: (xmax, -vmax),
    }
}

/// A desirability optimum.
#[derive(Debug, Clone, PartialEq)]
pub struct Optimum {
    /// The point.
    pub x: Vec<f64>,
    /// Each response there.
    pub responses: Vec<f64>,
    /// Each response's desirability.
    pub desirabilities: Vec<f64>,
    /// Their geometric mean.
    pub desirability: f64,
    /// How many starts reached (within 1e-6) the best desirability.
    pub starts_at_best: usize,
}

/// The point where `f = target` nearest the box's centre (distance in half-ranges): over
/// directions from the centre, the first crossing of the target along each ray, minimised by
/// Nelder–Mead from the best of many seeded directions. `None` when no ray in the box crosses.
pub fn nearest_on_contour(
    f: &dyn Fn(&[f64]) -> f64,
    target: f64,
    b: &Bounds,
    starts: usize,
    seed: u64,
) -> Option<Vec<f64>> {
    let k = b.len();
    let centre: Vec<f64> = b.iter().map(|(lo, hi)| 0.5 * (lo + hi)).collect();
    let half: Vec<f64> = b.iter().map(|(lo, hi)| 0.5 * (hi - lo)).collect();
    let at = |u: &[f64], t: f64| -> Vec<f64> {
        (0..k).map(|i| centre[i] + t * u[i] * half[i]).collect()
    };
    let g = |x: &[f64]| f(x) - target;
    if g(&centre) == 0.0 {
        return Some(centre);
    }
    // first crossing along the unit direction u (scaled coordinates), if inside the box
    let crossing = |v: &[f64]| -> Option<f64> {
        let n = v.iter().map(|a| a * a).sum::<f64>().sqrt();
        if n.is_nan() || n <= 0.0 {
            return None;
        }
        let u: Vec<f64> = v.iter().map(|a| a / n).collect();
        let t_max = u
            .iter()
            .map(|a| {
                if a.abs() > 0.0 {
                    1.0 / a.abs()
                } else {
                    f64::INFINITY
                }
            })
            .fold(f64::INFINITY, f64::min);
        let steps = 64;
        let g0 = g(&centre);
        let mut prev = (0.0, g0);
        for i in 1..=steps {
            let t = t_max * i as f64 / steps as f64;
            let gi = g(&at(&u, t));
            if gi == 0.0 || gi.signum() != prev.1.signum() {
                let (mut lo, mut hi) = (prev.0, t);
                for _ in 0..60 {
                    let mid = 0.5 * (lo + hi);
                    if g(&at(&u, mid)).signum() == g0.signum() {
                        lo = mid;
                    } else {
                        hi = mid;
                    }
                }
                return Some(hi);
            }
            prev = (t, gi);
        }
        None
    };
    let cost = |v: &[f64]| crossing(v).unwrap_or(1e3);
    let mut rng = SplitMix64::new(seed ^ 0xc0de);
    let mut dirs: Vec<(Vec<f64>, f64)> = (0..(50 * k).max(starts))
        .map(|_| {
            let v: Vec<f64> = (0..k).map(|_| rng.normal()).collect();
            let c = cost(&v);
            (v, c)
        })
        .collect();
    dirs.sort_by(|a, b| a.1.total_cmp(&b.1));
    let best = dirs
        .iter()
        .take(5)
        .filter(|d| d.1 < 1e3)
        .map(|(v, _)| {
            let (v, c) = nelder_mead(&cost, v, &vec![0.3; k]);
            (v, c)
        })
        .min_by(|a, b| a.1.total_cmp(&b.1))?;
    let t = crossing(&best.0)?;
    let n = best.0.iter().map(|a| a * a).sum::<f64>().sqrt();
    let u: Vec<f64> = best.0.iter().map(|a| a / n).collect();
    Some(clamp_to(&at(&u, t), b))
}

/// The overall desirability of `surfaces` against `goals` at `x`.
pub fn overall_desirability(surfaces: &[Surface], goals: &[TargetGoal], x: &[f64]) -> f64 {
    let m = surfaces.len() as f64;
    surfaces
        .iter()
        .zip(goals)
        .map(|(s, g)| g.desirability(s(x)))
        .map(|d| d.powf(1.0 / m))
        .product()
}

/// Maximise the overall desirability of `surfaces` (functions of one coded point) against
/// `goals` over the box, from `starts` starts. Where the best desirability is reached on a
/// whole set of points (one target and several factors: a contour), the optimum reported is
/// the point of that set nearest the box's centre (the best-supported part of a fitted
/// surface), found by a second Nelder–Mead on distance² plus an exact penalty on 1 − D.
pub fn maximise_desirability(
    surfaces: &[Surface],
    goals: &[TargetGoal],
    b: &Bounds,
    starts: usize,
    seed: u64,
) -> Optimum {
    let k = b.len();
    let d = |x: &[f64]| overall_desirability(surfaces, goals, x);
    let step: Vec<f64> = b.iter().map(|(lo, hi)| 0.25 * (hi - lo)).collect();
    let neg = |x: &[f64]| -d(x);
    let g = |x: &[f64]| boxed(&neg, x, b);
    let sols: Vec<(Vec<f64>, f64)> = start_points(b, starts, seed)
        .iter()
        .map(|s| {
            let (x, _) = nelder_mead(&g, s, &step);
            let x = clamp_to(&x, b);
            let v = d(&x);
            (x, v)
        })
        .collect();
    let best = sols.iter().map(|s| s.1).fold(0.0, f64::max);
    let starts_at_best = sols.iter().filter(|s| s.1 >= best - 1e-6).count();
    let centre: Vec<f64> = b.iter().map(|(lo, hi)| 0.5 * (lo + hi)).collect();
    let half: Vec<f64> = b.iter().map(|(lo, hi)| 0.5 * (hi - lo)).collect();
    let dist2 = |x: &[f64]| -> f64 {
        x.iter()
            .zip(&centre)
            .zip(&half)
            .map(|((v, c), h)| ((v - c) / h).powi(2))
            .sum::<f64>()
            / k as f64
    };
    let mut chosen = sols
        .iter()
        .filter(|s| s.1 >= best - 1e-6)
        .min_by(|a, b| dist2(&a.0).total_cmp(&dist2(&b.0)))
        .map(|s| s.0.clone())
        .unwrap_or_else(|| centre.clone());
    if best >= 1.0 - 1e-9 && surfaces.len() == 1 {
        // one target: the point of its contour nearest the centre
        if let Some(x) = nearest_on_contour(surfaces[0], goals[0].target, b, starts, seed) {
            if d(&x) >= best - 1e-6 {
                chosen = x;
            }
        }
    } else if best >= 1.0 - 1e-9 {
        // several targets: nearest the centre among the points that reach them all
        let h = |x: &[f64]| dist2(x) + 1e3 * (1.0 - d(x));
        let hb = |x: &[f64]| boxed(&h, x, b);
        let mut polished: Vec<(Vec<f64>, f64)> = sols
            .iter()
            .filter(|s| s.1 >= best - 1e-6)
            .map(|s| {
                let (x, _) = nelder_mead(&hb, &s.0, &step);
                let x = clamp_to(&x, b);
                let v = h(&x);
                (x, v)
            })
            .collect();
        polished.sort_by(|a, b| a.1.total_cmp(&b.1));
        if let Some((x, _)) = polished.into_iter().next() {
            if d(&x) >= best - 1e-6 {
                chosen = x;
            }
        }
    }
    let responses: Vec<f64> = surfaces.iter().map(|s| s(&chosen)).collect();
    let desirabilities: Vec<f64> = responses
        .iter()
        .zip(goals)
        .map(|(y, g)| g.desirability(*y))
        .collect();
    Optimum {
        desirability: d(&chosen),
        x: chosen,
        responses,
        desirabilities,
        starts_at_best,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn desirability_is_one_at_the_target_and_zero_at_the_limits() {
        let g = TargetGoal {
            low: 10.0,
            target: 15.0,
            high: 30.0,
        };
        assert_eq!(g.desirability(15.0), 1.0);
        assert_eq!(g.desirability(10.0), 0.0);
        assert_eq!(g.desirability(30.0), 0.0);
        assert!((g.desirability(12.5) - 0.5).abs() < 1e-15);
        assert!((g.desirability(22.5) - 0.5).abs() < 1e-15);
        assert_eq!(g.desirability(31.0), 0.0);
        assert_eq!(g.desirability(f64::NAN), 0.0);
    }

    #[test]
    fn nelder_mead_finds_rosenbrocks_minimum() {
        let f = |x: &[f64]| (1.0 - x[0]).powi(2) + 100.0 * (x[1] - x[0] * x[0]).powi(2);
        let (x, v) = nelder_mead(&f, &[-1.2, 1.0], &[0.5, 0.5]);
        assert!(v < 1e-10 && (x[0] - 1.0).abs() < 1e-4, "{x:?} {v}");
    }

    #[test]
    fn a_plane_reaches_its_range_at_opposite_corners() {
        let f = |x: &[f64]| 2.0 * x[0] - x[1];
        let b = [(-1.0, 1.0), (-1.0, 1.0)];
        let r = surface_range(&f, &b, 8, 1);
        assert!(
            (r.min.1 + 3.0).abs() < 1e-9 && (r.max.1 - 3.0).abs() < 1e-9,
            "{r:?}"
        );
    }

    #[test]
    fn a_reachable_target_is_met_nearest_the_centre() {
        // y = x0 + x1: the target 1 is met on the line x0 + x1 = 1, nearest the centre at (½, ½)
        let f = |x: &[f64]| x[0] + x[1];
        let b = [(-1.0, 1.0), (-1.0, 1.0)];
        let goal = TargetGoal {
            low: -2.0,
            target: 1.0,
            high: 2.0,
        };
        let o = maximise_desirability(&[&f], &[goal], &b, 10, 3);
        assert!((o.desirability - 1.0).abs() < 1e-9, "{o:?}");
        assert!(
            (o.x[0] - 0.5).abs() < 1e-3 && (o.x[1] - 0.5).abs() < 1e-3,
            "{o:?}"
        );
    }
}
