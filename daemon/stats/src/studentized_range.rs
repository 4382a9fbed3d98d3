//! The studentized range distribution: CDF, upper tail and quantile for any number of means
//! `k ≥ 2` and any degrees of freedom `df > 0`, including `df = ∞`.
//!
//! If `Z₁…Z_k` are independent standard normals and `S² ~ χ²_ν/ν` is independent of them, the
//! studentized range is `Q = (max Z − min Z)/S`. Its CDF is the double integral
//!
//! ```text
//! P(Q ≤ q) = ∫₀^∞ f_ν(s) W(q s) ds,   W(w) = k ∫ φ(z) [Φ(z) − Φ(z − w)]^{k−1} dz
//! ```
//!
//! where `W` is the CDF of the range of `k` standard normals and `f_ν` the density of `S`
//! (Copenhaver & Holland 1988; the formulation R's `ptukey` also integrates). Here the inner
//! integral uses composite 10-point Gauss–Legendre quadrature (16 panels) over a fixed grid on
//! `z ∈ [−8, 8]` (the normal CDFs at the nodes are computed once), and the outer integral,
//! written in `u = ln s` where the mixing density is log-concave, uses adaptive Gauss–Kronrod
//! (7/15) quadrature. The upper tail is integrated directly, as
//! `1 − W(w) = k ∫ φ(z) [Φ(z)^{k−1} − (Φ(z) − Φ(z − w))^{k−1}] dz` evaluated without
//! cancellation, so small p-values keep their relative accuracy (to about 1e-15, where the inner
//! grid ends; below that only the absolute accuracy holds). The quantile is found by a
//! bracketing root-finder (Brent) on whichever tail is smaller.
//!
//! Accuracy: agrees with `scipy.stats.studentized_range` to better than 1e-6 in probability for
//! k = 2…20 and df from 2 to ∞ (see `tests/studentized_range.rs` of this crate).

use std::sync::OnceLock;

use statrs::function::erf::erfc;
use statrs::function::gamma::ln_gamma;
use thiserror::Error;

/// Invalid arguments to the studentized range functions.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum StudentizedRangeError {
    /// `k` (the number of means) must be at least 2.
    #[error("studentized range: need k ≥ 2 means, got {0}")]
    TooFewMeans(usize),
    /// Degrees of freedom must be positive (or infinite), not NaN.
    #[error("studentized range: degrees of freedom must be > 0, got {0}")]
    BadDegreesOfFreedom(f64),
    /// The quantile argument must be finite.
    #[error("studentized range: q must not be NaN")]
    BadQuantile,
    /// The probability must lie strictly between 0 and 1.
    #[error("studentized range: probability must lie in (0, 1), got {0}")]
    BadProbability(f64),
}

/// The studentized range distribution for `k` means and `df` degrees of freedom
/// (`f64::INFINITY` for a known variance).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StudentizedRange {
    k: usize,
    df: f64,
}

impl StudentizedRange {
    /// A distribution for `k ≥ 2` means and `df > 0` degrees of freedom (∞ allowed).
    pub fn new(k: usize, df: f64) -> Result<Self, StudentizedRangeError> {
        if k < 2 {
            return Err(StudentizedRangeError::TooFewMeans(k));
        }
        if df.is_nan() || df <= 0.0 {
            return Err(StudentizedRangeError::BadDegreesOfFreedom(df));
        }
        Ok(Self { k, df })
    }

    /// Number of means.
    pub fn k(&self) -> usize {
        self.k
    }

    /// Degrees of freedom (may be infinite).
    pub fn df(&self) -> f64 {
        self.df
    }

    /// `P(Q ≤ q)`.
    pub fn cdf(&self, q: f64) -> Result<f64, StudentizedRangeError> {
        if q.is_nan() {
            return Err(StudentizedRangeError::BadQuantile);
        }
        if q <= 0.0 {
            return Ok(0.0);
        }
        if q == f64::INFINITY {
            return Ok(1.0);
        }
        Ok(self.integrate(q, Tail::Lower).clamp(0.0, 1.0))
    }

    /// `P(Q > q)`, computed directly (accurate also when tiny).
    pub fn sf(&self, q: f64) -> Result<f64, StudentizedRangeError> {
        if q.is_nan() {
            return Err(StudentizedRangeError::BadQuantile);
        }
        if q <= 0.0 {
            return Ok(1.0);
        }
        if q == f64::INFINITY {
            return Ok(0.0);
        }
        Ok(self.integrate(q, Tail::Upper).clamp(0.0, 1.0))
    }

    /// The `q` with `P(Q ≤ q) = p`, for `0 < p < 1`.
    pub fn quantile(&self, p: f64) -> Result<f64, StudentizedRangeError> {
        if !(p > 0.0 && p < 1.0) {
            return Err(StudentizedRangeError::BadProbability(p));
        }
        // Solve on the smaller tail so that the target keeps its precision.
        let f = |q: f64| -> f64 {
            if p <= 0.5 {
                self.integrate(q, Tail::Lower) - p
            } else {
                (1.0 - p) - self.integrate(q, Tail::Upper)
            }
        };
        // f is increasing in q, negative at q → 0.
        let mut lo = 0.0_f64;
        let mut f_lo = -p.min(1.0 - p);
        let mut hi = 4.0_f64;
        let mut f_hi = f(hi);
        let mut doublings = 0;
        while f_hi < 0.0 {
            lo = hi;
            f_lo = f_hi;
            hi *= 2.0;
            f_hi = f(hi);
            doublings += 1;
            if doublings > 60 {
                // Only reachable for absurd inputs (p within 1e-300 of 1 at tiny df).
                return Ok(hi);
            }
        }
        Ok(brent(f, lo, hi, f_lo, f_hi))
    }

    fn integrate(&self, q: f64, tail: Tail) -> f64 {
        let grid = inner_grid();
        if self.df.is_infinite() {
            return range_probability(grid, self.k, q, tail);
        }
        let nu = self.df;
        // Mixing density of u = ln S, S = sqrt(χ²_ν/ν):
        // g(u) = 2 (ν/2)^{ν/2} / Γ(ν/2) · exp(ν u − ν e^{2u}/2), mode at u = 0, written as
        // g(0) · exp(shape(u)) with shape(u) = ν (u − (e^{2u} − 1)/2) ≤ 0 so that nothing
        // cancels for large ν.
        let log_g0 = std::f64::consts::LN_2 + log_gamma_excess(0.5 * nu);
        let shape = |u: f64| nu * (u - 0.5 * (2.0 * u).exp_m1());
        let (u_lo, u_hi) = mixing_bounds(nu, MIXING_DROP);
        let sigma = 1.0 / (2.0 * nu).sqrt();
        let mut breaks = vec![u_lo];
        for m in [-2.0, 0.0, 2.0] {
            let b = m * sigma;
            if b > u_lo && b < u_hi {
                breaks.push(b);
            }
        }
        breaks.push(u_hi);
        let integrand = |u: f64| {
            let c = shape(u);
            if c < -MIXING_DROP - 5.0 {
                return 0.0;
            }
            (log_g0 + c).exp() * range_probability(grid, self.k, q * u.exp(), tail)
        };
        adaptive_gauss_kronrod(&integrand, &breaks, OUTER_ABS_TOL, OUTER_REL_TOL)
    }
}

/// Convenience: `P(Q ≤ q)` for `k` means and `df` degrees of freedom.
pub fn ptukey(q: f64, k: usize, df: f64) -> Result<f64, StudentizedRangeError> {
    StudentizedRange::new(k, df)?.cdf(q)
}

/// Convenience: the `p` quantile for `k` means and `df` degrees of freedom.
pub fn qtukey(p: f64, k: usize, df: f64) -> Result<f64, StudentizedRangeError> {
    StudentizedRange::new(k, df)?.quantile(p)
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Tail {
    Lower,
    Upper,
}

/// Standard normal CDF.
fn norm_cdf(x: f64) -> f64 {
    0.5 * erfc(-x / std::f64::consts::SQRT_2)
}

/// Nodes of the inner integral with their weights·φ(z) and Φ(z).
struct InnerGrid {
    z: Vec<f64>,
    weight_phi: Vec<f64>,
    cdf: Vec<f64>,
}

const INNER_HALF_WIDTH: f64 = 8.0;
const INNER_PANELS: usize = 16;
const INNER_NODES: usize = 10;
/// The outer integral covers the mixing density down to e^−MIXING_DROP of its mode.
const MIXING_DROP: f64 = 36.0;
const OUTER_ABS_TOL: f64 = 1e-10;
const OUTER_REL_TOL: f64 = 1e-7;

fn inner_grid() -> &'static InnerGrid {
    static GRID: OnceLock<InnerGrid> = OnceLock::new();
    GRID.get_or_init(|| {
        let (x, w) = gauss_legendre(INNER_NODES);
        let h = 2.0 * INNER_HALF_WIDTH / INNER_PANELS as f64;
        let mut grid = InnerGrid {
            z: Vec::new(),
            weight_phi: Vec::new(),
            cdf: Vec::new(),
        };
        for panel in 0..INNER_PANELS {
            let mid = -INNER_HALF_WIDTH + (panel as f64 + 0.5) * h;
            for (xi, wi) in x.iter().zip(&w) {
                let z = mid + 0.5 * h * xi;
                let phi = (-0.5 * z * z).exp() / (2.0 * std::f64::consts::PI).sqrt();
                grid.z.push(z);
                grid.weight_phi.push(0.5 * h * wi * phi);
                grid.cdf.push(norm_cdf(z));
            }
        }
        grid
    })
}

/// CDF (`Tail::Lower`) or upper tail of the range of `k` standard normals at `w`.
fn range_probability(grid: &InnerGrid, k: usize, w: f64, tail: Tail) -> f64 {
    if w <= 0.0 {
        return match tail {
            Tail::Lower => 0.0,
            Tail::Upper => 1.0,
        };
    }
    let m = (k - 1) as i32;
    let mf = m as f64;
    let mut sum = 0.0;
    for i in 0..grid.z.len() {
        let a = grid.cdf[i];
        let b = norm_cdf(grid.z[i] - w);
        let term = match tail {
            Tail::Lower => (a - b).max(0.0).powi(m),
            // a^m − (a − b)^m = −a^m · expm1(m · ln(1 − b/a)), free of cancellation.
            Tail::Upper => {
                let ratio = (b / a).min(1.0);
                -a.powi(m) * (mf * (-ratio).ln_1p()).exp_m1()
            }
        };
        sum += grid.weight_phi[i] * term;
    }
    (k as f64 * sum).clamp(0.0, 1.0)
}

/// `x ln x − x − ln Γ(x)`, by Stirling's series for large x (where the direct form cancels).
fn log_gamma_excess(x: f64) -> f64 {
    if x < 30.0 {
        x * x.ln() - x - ln_gamma(x)
    } else {
        let inv = 1.0 / x;
        let inv2 = inv * inv;
        0.5 * x.ln()
            - 0.5 * (2.0 * std::f64::consts::PI).ln()
            - inv * (1.0 / 12.0 - inv2 * (1.0 / 360.0 - inv2 * (1.0 / 1260.0 - inv2 / 1680.0)))
    }
}

/// `u_lo < 0 < u_hi` where `ν u − ν (e^{2u} − 1)/2 = −drop` (the log mixing density has dropped
/// by `drop` from its mode).
fn mixing_bounds(nu: f64, drop: f64) -> (f64, f64) {
    let c = |u: f64| nu * (u - 0.5 * (2.0 * u).exp_m1()) + drop;
    // c(0) = drop > 0; c decreases on both sides.
    let mut lo = -1.0;
    while c(lo) > 0.0 {
        lo *= 2.0;
    }
    let mut hi = 1.0;
    while c(hi) > 0.0 {
        hi *= 2.0;
    }
    let root = |mut a: f64, mut b: f64| {
        // a: c > 0, b: c ≤ 0
        for _ in 0..200 {
            let mid = 0.5 * (a + b);
            if c(mid) > 0.0 {
                a = mid;
            } else {
                b = mid;
            }
            if (b - a).abs() < 1e-12 * (1.0 + b.abs()) {
                break;
            }
        }
        b
    };
    (root(0.0, lo), root(0.0, hi))
}

/// Nodes and weights of the `n`-point Gauss–Legendre rule on [−1, 1] (Newton on P_n).
pub(crate) fn gauss_legendre(n: usize) -> (Vec<f64>, Vec<f64>) {
    let mut nodes = vec![0.0; n];
    let mut weights = vec![0.0; n];
    let nf = n as f64;
    for i in 0..n {
        let mut x = (std::f64::consts::PI * (i as f64 + 0.75) / (nf + 0.5)).cos();
        let mut dp = 1.0;
        for _ in 0..100 {
            let mut p0 = 1.0;
            let mut p1 = x;
            for j in 2..=n {
                let jf = j as f64;
                let p2 = ((2.0 * jf - 1.0) * x * p1 - (jf - 1.0) * p0) / jf;
                p0 = p1;
                p1 = p2;
            }
            dp = nf * (x * p1 - p0) / (x * x - 1.0);
            let dx = p1 / dp;
            x -= dx;
            if dx.abs() < 1e-16 {
                break;
            }
        }
        nodes[i] = x;
        weights[i] = 2.0 / ((1.0 - x * x) * dp * dp);
    }
    (nodes, weights)
}

/// Kronrod 15-point nodes (non-negative half) and weights, with the embedded 7-point Gauss
/// weights (for nodes 1, 3, 5, 7 of `XGK`), from QUADPACK.
const XGK: [f64; 8] = [
    0.991_455_371_120_812_6,
    0.949_107_912_342_758_5,
    0.864_864_423_359_769_1,
    0.741_531_185_599_394_4,
    0.586_087_235_467_691_1,
    0.405_845_151_377_397_2,
    0.207_784_955_007_898_5,
    0.0,
];
const WGK: [f64; 8] = [
    0.022_935_322_010_529_22,
    0.063_092_092_629_978_55,
    0.104_790_010_322_250_18,
    0.140_653_259_715_525_92,
    0.169_004_726_639_267_9,
    0.190_350_578_064_785_4,
    0.204_432_940_075_298_9,
    0.209_482_141_084_727_83,
];
const WG: [f64; 4] = [
    0.129_484_966_168_869_7,
    0.279_705_391_489_276_7,
    0.381_830_050_505_118_9,
    0.417_959_183_673_469_4,
];

/// Gauss–Kronrod 7/15 on [a, b]: (Kronrod estimate, |Kronrod − Gauss|).
fn gk15(f: &dyn Fn(f64) -> f64, a: f64, b: f64) -> (f64, f64) {
    let c = 0.5 * (a + b);
    let h = 0.5 * (b - a);
    let fc = f(c);
    let mut kronrod = WGK[7] * fc;
    let mut gauss = WG[3] * fc;
    for j in 0..7 {
        let dx = h * XGK[j];
        let s = f(c - dx) + f(c + dx);
        kronrod += WGK[j] * s;
        if j % 2 == 1 {
            gauss += WG[j / 2] * s;
        }
    }
    (kronrod * h, ((kronrod - gauss) * h).abs())
}

/// Adaptive Gauss–Kronrod over the consecutive intervals of `breaks`, bisecting the interval
/// of largest error estimate until the total error is below `abs_tol` or `rel_tol`·|integral|.
pub(crate) fn adaptive_gauss_kronrod(
    f: &dyn Fn(f64) -> f64,
    breaks: &[f64],
    abs_tol: f64,
    rel_tol: f64,
) -> f64 {
    let mut parts: Vec<(f64, f64, f64, f64)> = breaks
        .windows(2)
        .map(|w| {
            let (v, e) = gk15(f, w[0], w[1]);
            (w[0], w[1], v, e)
        })
        .collect();
    for _ in 0..500 {
        let total: f64 = parts.iter().map(|p| p.2).sum();
        let error: f64 = parts.iter().map(|p| p.3).sum();
        if error <= abs_tol.max(rel_tol * total.abs()) {
            break;
        }
        let Some((worst, _)) = parts
            .iter()
            .enumerate()
            .max_by(|x, y| x.1 .3.total_cmp(&y.1 .3))
        else {
            break;
        };
        let (a, b, _, _) = parts[worst];
        let mid = 0.5 * (a + b);
        let (v1, e1) = gk15(f, a, mid);
        let (v2, e2) = gk15(f, mid, b);
        parts[worst] = (a, mid, v1, e1);
        parts.push((mid, b, v2, e2));
    }
    parts.iter().map(|p| p.2).sum()
}

/// Brent's root finder on [a, b] with f(a) < 0 ≤ f(b).
fn brent(f: impl Fn(f64) -> f64, a: f64, b: f64, fa: f64, fb: f64) -> f64 {
    let (mut a, mut b, mut fa, mut fb) = (a, b, fa, fb);
    if fa.abs() < fb.abs() {
        std::mem::swap(&mut a, &mut b);
        std::mem::swap(&mut fa, &mut fb);
    }
    let mut c = a;
    let mut fc = fa;
    let mut d = b - a;
    let mut bisected = true;
    for _ in 0..200 {
        if fb.abs() < 1e-15 || (b - a).abs() <= 1e-11 * b.abs().max(1e-3) {
            return b;
        }
        let mut s = if fa != fc && fb != fc {
            a * fb * fc / ((fa - fb) * (fa - fc))
                + b * fa * fc / ((fb - fa) * (fb - fc))
                + c * fa * fb / ((fc - fa) * (fc - fb))
        } else {
            b - fb * (b - a) / (fb - fa)
        };
        let lo = (3.0 * a + b) / 4.0;
        let (lo, hi) = if lo < b { (lo, b) } else { (b, lo) };
        let tol = 1e-15 * b.abs().max(1e-3);
        if !(s > lo && s < hi)
            || (bisected && (s - b).abs() >= (b - c).abs() / 2.0)
            || (!bisected && (s - b).abs() >= (c - d).abs() / 2.0)
            || (bisected && (b - c).abs() < tol)
            || (!bisected && (c - d).abs() < tol)
        {
            s = 0.5 * (a + b);
            bisected = true;
        } else {
            bisected = false;
        }
        let fs = f(s);
        d = c;
        c = b;
        fc = fb;
        if (fa < 0.0) == (fs < 0.0) {
            a = s;
            fa = fs;
        } else {
            b = s;
            fb = fs;
        }
        if fa.abs() < fb.abs() {
            std::mem::swap(&mut a, &mut b);
            std::mem::swap(&mut fa, &mut fb);
        }
    }
    b
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gauss_legendre_integrates_polynomials_exactly() {
        let (x, w) = gauss_legendre(12);
        // ∫_{-1}^{1} x^22 dx = 2/23 (degree 2n−1 = 23 is exact).
        let v: f64 = x.iter().zip(&w).map(|(x, w)| w * x.powi(22)).sum();
        assert!((v - 2.0 / 23.0).abs() < 1e-14, "{v}");
        let total: f64 = w.iter().sum();
        assert!((total - 2.0).abs() < 1e-14);
    }

    #[test]
    fn kronrod_constants_are_exact_to_their_degree() {
        // K15 is exact to degree 22, G7 to degree 13.
        let (k, _) = gk15(&|x: f64| x.powi(22), -1.0, 1.0);
        assert!((k - 2.0 / 23.0).abs() < 1e-14, "{k}");
        let (k, e) = gk15(&|x: f64| x.powi(12), -1.0, 1.0);
        assert!((k - 2.0 / 13.0).abs() < 1e-14);
        assert!(e < 1e-14, "G7 must be exact for x^12, error {e}");
    }

    #[test]
    fn two_means_infinite_df_is_a_scaled_normal() {
        // For k = 2, the range of two standard normals is |Z₁ − Z₂| = √2·|N(0,1)|.
        let d = StudentizedRange::new(2, f64::INFINITY).unwrap_or_else(|e| panic!("{e}"));
        for q in [0.3, 1.0, 2.5, 4.0, 7.0] {
            let expect = 2.0 * norm_cdf(q / std::f64::consts::SQRT_2) - 1.0;
            let got = d.cdf(q).unwrap_or_else(|e| panic!("{e}"));
            assert!((got - expect).abs() < 1e-10, "q {q}: {got} vs {expect}");
            let upper = d.sf(q).unwrap_or_else(|e| panic!("{e}"));
            let expect_upper = 2.0 * norm_cdf(-q / std::f64::consts::SQRT_2);
            assert!(
                ((upper - expect_upper) / expect_upper).abs() < 1e-7,
                "q {q}: sf {upper} vs {expect_upper}"
            );
        }
    }

    #[test]
    fn two_means_finite_df_is_a_scaled_t() {
        // For k = 2, Q = √2·|T_ν|.
        use statrs::distribution::{ContinuousCDF, StudentsT};
        for nu in [1.0, 3.0, 12.5] {
            let t = StudentsT::new(0.0, 1.0, nu).unwrap_or_else(|e| panic!("{e}"));
            let d = StudentizedRange::new(2, nu).unwrap_or_else(|e| panic!("{e}"));
            for q in [0.5, 2.0, 5.0, 20.0] {
                let expect = 2.0 * t.sf(q / std::f64::consts::SQRT_2);
                let got = d.sf(q).unwrap_or_else(|e| panic!("{e}"));
                assert!(
                    (got - expect).abs() < 1e-9,
                    "ν {nu} q {q}: {got} vs {expect}"
                );
            }
        }
        // Tiny upper tails keep their relative accuracy (Tukey p-values like 1e-17).
        let t = StudentsT::new(0.0, 1.0, 57.0).unwrap_or_else(|e| panic!("{e}"));
        let d = StudentizedRange::new(2, 57.0).unwrap_or_else(|e| panic!("{e}"));
        // The inner grid ends at z = 8, so relative accuracy fades below about 1e-15.
        for (q, rel) in [(8.0, 1e-6), (12.0, 1e-6), (14.0, 1e-5), (17.0, 1e-3)] {
            let expect = 2.0 * t.sf(q / std::f64::consts::SQRT_2);
            let got = d.sf(q).unwrap_or_else(|e| panic!("{e}"));
            assert!(
                ((got - expect) / expect).abs() < rel,
                "q {q}: {got:e} vs {expect:e}"
            );
        }
    }

    #[test]
    fn stirling_branch_is_continuous() {
        let direct = |x: f64| x * x.ln() - x - ln_gamma(x);
        for x in [30.0, 45.5, 80.0] {
            assert!((log_gamma_excess(x) - direct(x)).abs() < 1e-11, "x {x}");
        }
    }

    #[test]
    fn huge_df_approaches_infinite_df() {
        let inf = StudentizedRange::new(4, f64::INFINITY).unwrap_or_else(|e| panic!("{e}"));
        for nu in [1e5, 1e8, 1e12] {
            let d = StudentizedRange::new(4, nu).unwrap_or_else(|e| panic!("{e}"));
            for q in [1.0, 3.6, 6.0] {
                let (a, b) = (d.cdf(q), inf.cdf(q));
                let (a, b) = (a.unwrap_or(f64::NAN), b.unwrap_or(f64::NAN));
                // P differs from the ∞ limit by O(1/ν).
                assert!((a - b).abs() < 1e-9 + 10.0 / nu, "ν {nu} q {q}: {a} vs {b}");
            }
        }
    }

    #[test]
    fn quantile_inverts_cdf() {
        let d = StudentizedRange::new(5, 17.0).unwrap_or_else(|e| panic!("{e}"));
        for p in [0.01, 0.3, 0.5, 0.9, 0.999] {
            let q = d.quantile(p).unwrap_or_else(|e| panic!("{e}"));
            let back = d.cdf(q).unwrap_or_else(|e| panic!("{e}"));
            assert!((back - p).abs() < 1e-10, "p {p}: q {q} gives {back}");
        }
    }

    #[test]
    fn bad_arguments_are_errors() {
        assert_eq!(
            StudentizedRange::new(1, 10.0),
            Err(StudentizedRangeError::TooFewMeans(1))
        );
        assert!(StudentizedRange::new(3, 0.0).is_err());
        assert!(StudentizedRange::new(3, f64::NAN).is_err());
        let d = StudentizedRange::new(3, 10.0).unwrap_or_else(|e| panic!("{e}"));
        assert!(d.quantile(1.0).is_err());
        assert!(d.quantile(0.0).is_err());
        assert!(d.cdf(f64::NAN).is_err());
        assert_eq!(d.cdf(-1.0), Ok(0.0));
        assert_eq!(d.sf(f64::INFINITY), Ok(0.0));
    }
}
