//! Central composite designs: the 2^k factorial at the coded levels ±1, 2k axial points at ±α on
//! each axis, and centre points; coded values map to actual ones through each factor's range
//! (centre ± coded × half-range), an actual value below a factor's physical minimum clamped to
//! it (the study's "constrained" design: its Table 2).

use rig_config::rng::SplitMix64;

use super::RsmError;

/// One factor of a design: its name, the actual values at coded −1 and +1, and the smallest
/// physical value (an axial setting below it is clamped to it).
#[derive(Debug, Clone, PartialEq)]
pub struct FactorRange {
    /// Name (rigd uses rig-config `[twin]` keys, e.g. `particle_particle.restitution`).
    pub name: String,
    /// Actual value at coded −1.
    pub lo: f64,
    /// Actual value at coded +1.
    pub hi: f64,
    /// Smallest allowed actual value, if any.
    pub min: Option<f64>,
}

impl FactorRange {
    /// The actual value at a coded one: centre + coded × half-range, clamped at `min`.
    pub fn actual(&self, coded: f64) -> f64 {
        let v = 0.5 * (self.lo + self.hi) + coded * 0.5 * (self.hi - self.lo);
        match self.min {
            Some(m) if v < m => m,
            _ => v,
        }
    }
}

/// One run of a design.
#[derive(Debug, Clone, PartialEq)]
pub struct DesignRun {
    /// Position in the run order, from 1.
    pub run: usize,
    /// Position in the standard order (factorial in Yates order with the last factor changing
    /// fastest, as the study lists it; then the axial pairs factor by factor; then the centre
    /// points), from 1.
    pub standard: usize,
    /// Coded setting of each factor.
    pub coded: Vec<f64>,
    /// Actual setting of each factor.
    pub actual: Vec<f64>,
}

/// A design: its factors and runs in run order.
#[derive(Debug, Clone, PartialEq)]
pub struct Design {
    /// The factors, in their given order.
    pub factors: Vec<FactorRange>,
    /// The axial distance α.
    pub alpha: f64,
    /// The runs, in run order.
    pub runs: Vec<DesignRun>,
}

/// The coded points of a central composite design for `k` factors, in standard order.
pub fn central_composite_points(k: usize, alpha: f64, centre_points: usize) -> Vec<Vec<f64>> {
    let mut pts = Vec::with_capacity((1 << k) + 2 * k + centre_points);
    for i in 0..(1usize << k) {
        // last factor fastest: bit 0 is the last factor
        pts.push(
            (0..k)
                .map(|f| if i >> (k - 1 - f) & 1 == 1 { 1.0 } else { -1.0 })
                .collect(),
        );
    }
    for f in 0..k {
        for s in [-alpha, alpha] {
            let mut p = vec![0.0; k];
            p[f] = s;
            pts.push(p);
        }
    }
    for _ in 0..centre_points {
        pts.push(vec![0.0; k]);
    }
    pts
}

/// A central composite design of `factors` with axial distance `alpha` and `centre_points`
/// centre runs, in a run order randomised from `seed` (a Fisher–Yates shuffle of the standard
/// order by the workspace's SplitMix64). `seed` `None` keeps the standard order.
///
/// Errors: no factors, more than 10, a range that is not finite or has `lo ≥ hi`, α not finite
/// or below 1, a clamp above the factor's centre.
pub fn central_composite(
    factors: &[FactorRange],
    alpha: f64,
    centre_points: usize,
    seed: Option<u64>,
) -> Result<Design, RsmError> {
    if factors.is_empty() || factors.len() > 10 {
        return Err(RsmError::BadDesign(format!(
            "a central composite design takes 1 to 10 factors, got {}",
            factors.len()
        )));
    }
    if !(alpha.is_finite() && alpha >= 1.0) {
        return Err(RsmError::BadDesign(format!(
            "alpha = {alpha}: must be finite and at least 1"
        )));
    }
    for f in factors {
        if !(f.lo.is_finite() && f.hi.is_finite() && f.lo < f.hi) {
            return Err(RsmError::BadDesign(format!(
                "factor {}: range {}:{} must be finite with LO < HI",
                f.name, f.lo, f.hi
            )));
        }
        if let Some(m) = f.min {
            if !(m.is_finite() && m <= 0.5 * (f.lo + f.hi)) {
                return Err(RsmError::BadDesign(format!(
                    "factor {}: clamp {m} must be finite and below the centre {}",
                    f.name,
                    0.5 * (f.lo + f.hi)
                )));
            }
        }
    }
    let pts = central_composite_points(factors.len(), alpha, centre_points);
    let mut order: Vec<usize> = (0..pts.len()).collect();
    if let Some(seed) = seed {
        let mut rng = SplitMix64::new(seed);
        for i in (1..order.len()).rev() {
            let j = rng.below(i + 1);
            order.swap(i, j);
        }
    }
    let runs = order
        .iter()
        .enumerate()
        .map(|(r, &s)| DesignRun {
            run: r + 1,
            standard: s + 1,
            coded: pts[s].clone(),
            actual: pts[s]
                .iter()
                .zip(factors)
                .map(|(&c, f)| f.actual(c))
                .collect(),
        })
        .collect();
    Ok(Design {
        factors: factors.to_vec(),
        alpha,
        runs,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn three_factors_three_centres_is_the_studys_seventeen_runs() {
        let p = central_composite_points(3, 1.682, 3);
        assert_eq!(p.len(), 17);
        assert_eq!(p[0], vec![-1.0, -1.0, -1.0]);
        assert_eq!(p[1], vec![-1.0, -1.0, 1.0]);
        assert_eq!(p[2], vec![-1.0, 1.0, -1.0]);
        assert_eq!(p[7], vec![1.0, 1.0, 1.0]);
        assert_eq!(p[8], vec![-1.682, 0.0, 0.0]);
        assert_eq!(p[13], vec![0.0, 0.0, 1.682]);
        assert_eq!(p[16], vec![0.0; 3]);
    }

    #[test]
    fn clamped_axial_settings_and_a_shuffled_order() {
        let f = vec![
            FactorRange {
                name: "a".into(),
                lo: 0.05,
                hi: 0.25,
                min: Some(0.01),
            },
            FactorRange {
                name: "b".into(),
                lo: 1.0,
                hi: 3.0,
                min: None,
            },
        ];
        let d = central_composite(&f, 1.682, 2, Some(7)).unwrap();
        assert_eq!(d.runs.len(), 4 + 4 + 2);
        let mut std: Vec<usize> = d.runs.iter().map(|r| r.standard).collect();
        assert_ne!(std, (1..=10).collect::<Vec<_>>(), "shuffled");
        std.sort();
        assert_eq!(std, (1..=10).collect::<Vec<_>>(), "a permutation");
        let low_a = d.runs.iter().find(|r| r.standard == 5).unwrap();
        assert_eq!(low_a.coded, vec![-1.682, 0.0]);
        // 0.15 − 1.682 × 0.1 = −0.0182, clamped
        assert_eq!(low_a.actual, vec![0.01, 2.0]);
        let high_b = d.runs.iter().find(|r| r.standard == 8).unwrap();
        assert!((high_b.actual[1] - 3.682).abs() < 1e-12);
        assert!(central_composite(&f, 0.5, 2, None).is_err());
        let bad = FactorRange {
            lo: 2.0,
            hi: 1.0,
            ..f[1].clone()
        };
        assert!(central_composite(&[bad], 1.682, 2, None).is_err());
    }
}
