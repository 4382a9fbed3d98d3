//! The Shapiro–Wilk test of normality, by Royston's algorithm (Royston 1992, "Approximating the
//! Shapiro–Wilk W-test for non-normality", Statistics and Computing 2, 117–119; Royston 1995,
//! Applied Statistics algorithm AS R94): the coefficients from normal scores with Royston's
//! polynomial corrections of the two most extreme ones, W as the squared correlation between the
//! coefficients and the ordered sample, and the p-value from Royston's normalising
//! transformation of W (exact for n = 3). Valid for 3 ≤ n ≤ 5000.

use statrs::distribution::{ContinuousCDF, Normal};

use crate::StatsError;

/// The test's statistic and p-value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShapiroWilk {
    /// W, in (0, 1]; near 1 for normal samples.
    pub w: f64,
    /// Probability of a W this small or smaller under normality.
    pub p: f64,
}

/// Horner evaluation of `c[0] + c[1] x + c[2] x² + …`.
fn poly(c: &[f64], x: f64) -> f64 {
    c.iter().rev().fold(0.0, |acc, &k| acc * x + k)
}

/// The Shapiro–Wilk test of the sample `x` (any order).
///
/// Errors: fewer than 3 or more than 5000 values, a value that is not finite, or a sample with
/// no spread (W is undefined).
pub fn shapiro_wilk(x: &[f64]) -> Result<ShapiroWilk, StatsError> {
    let n = x.len();
    if !(3..=5000).contains(&n) {
        return Err(StatsError::Undefined {
            statistic: "the Shapiro-Wilk test",
            reason: format!("needs 3 to 5000 values, got {n}"),
        });
    }
    if let Some(v) = x.iter().find(|v| !v.is_finite()) {
        return Err(StatsError::Undefined {
            statistic: "the Shapiro-Wilk test",
            reason: format!("value {v} is not finite"),
        });
    }
    let mut s = x.to_vec();
    s.sort_by(f64::total_cmp);
    let range = s[n - 1] - s[0];
    if range.is_nan() || range <= 0.0 || !range.is_finite() {
        return Err(StatsError::Undefined {
            statistic: "the Shapiro-Wilk test",
            reason: "the values have no spread".into(),
        });
    }
    let a = coefficients(n)?;
    // W: squared correlation of the ordered sample with the (antisymmetric, unit) coefficients
    let m = s.iter().sum::<f64>() / n as f64;
    let (mut num, mut ss) = (0.0, 0.0);
    for (i, v) in s.iter().enumerate() {
        let d = (v - m) / range;
        ss += d * d;
        let ai = if i < n / 2 {
            -a[i]
        } else if n % 2 == 1 && i == n / 2 {
            0.0
        } else {
            a[n - 1 - i]
        };
        num += ai * d;
    }
    let w = (num * num / ss).min(1.0);
    Ok(ShapiroWilk {
        w,
        p: p_value(w, n)?,
    })
}

/// The coefficients a₁ … a_{n/2} of the largest differences (Royston 1992), positive.
fn coefficients(n: usize) -> Result<Vec<f64>, StatsError> {
    let half = n / 2;
    if n == 3 {
        return Ok(vec![std::f64::consts::FRAC_1_SQRT_2]);
    }
    let norm = standard_normal()?;
    let an = n as f64;
    // normal scores m_i of the lower half (negative)
    let m: Vec<f64> = (1..=half)
        .map(|i| norm.inverse_cdf((i as f64 - 0.375) / (an + 0.25)))
        .collect();
    let summ2 = 2.0 * m.iter().map(|v| v * v).sum::<f64>();
    let ssumm2 = summ2.sqrt();
    let rsn = 1.0 / an.sqrt();
    const C1: [f64; 6] = [0.0, 0.221157, -0.147981, -2.071190, 4.434685, -2.706056];
    const C2: [f64; 6] = [0.0, 0.042981, -0.293762, -1.752461, 5.682633, -3.582633];
    let a1 = poly(&C1, rsn) - m[0] / ssumm2;
    let mut a = vec![0.0; half];
    let (first, fac) = if n > 5 {
        let a2 = -m[1] / ssumm2 + poly(&C2, rsn);
        let fac = ((summ2 - 2.0 * m[0] * m[0] - 2.0 * m[1] * m[1])
            / (1.0 - 2.0 * a1 * a1 - 2.0 * a2 * a2))
            .sqrt();
        a[1] = a2;
        (2, fac)
    } else {
        let fac = ((summ2 - 2.0 * m[0] * m[0]) / (1.0 - 2.0 * a1 * a1)).sqrt();
        (1, fac)
    };
    a[0] = a1;
    for i in first..half {
        a[i] = -m[i] / fac;
    }
    Ok(a)
}

/// Royston's p-value of W for a sample of `n`.
fn p_value(w: f64, n: usize) -> Result<f64, StatsError> {
    if n == 3 {
        // exact: 6/π (asin √W − asin √(3/4))
        let p = 6.0 / std::f64::consts::PI * (w.sqrt().asin() - 0.75f64.sqrt().asin());
        return Ok(p.clamp(0.0, 1.0));
    }
    let w1 = 1.0 - w;
    if w1 <= 0.0 {
        return Ok(1.0);
    }
    let an = n as f64;
    let mut y = w1.ln();
    let (m, s) = if n <= 11 {
        const G: [f64; 2] = [-2.273, 0.459];
        let gamma = poly(&G, an);
        if y >= gamma {
            return Ok(0.0);
        }
        y = -(gamma - y).ln();
        const C3: [f64; 4] = [0.5440, -0.39978, 0.025054, -6.714e-4];
        const C4: [f64; 4] = [1.3822, -0.77857, 0.062767, -0.0020322];
        (poly(&C3, an), poly(&C4, an).exp())
    } else {
        let xx = an.ln();
        const C5: [f64; 4] = [-1.5861, -0.31082, -0.083751, 0.0038915];
        const C6: [f64; 3] = [-0.4803, -0.082676, 0.0030302];
        (poly(&C5, xx), poly(&C6, xx).exp())
    };
    let z = (y - m) / s;
    Ok(standard_normal()?.sf(z).clamp(0.0, 1.0))
}

fn standard_normal() -> Result<Normal, StatsError> {
    Normal::new(0.0, 1.0).map_err(|e| StatsError::Distribution(e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn coefficients_are_a_unit_antisymmetric_vector() {
        for n in [4, 5, 6, 11, 12, 17, 50, 400] {
            let a = coefficients(n).unwrap();
            let ss: f64 = 2.0 * a.iter().map(|v| v * v).sum::<f64>();
            assert!((ss - 1.0).abs() < 1e-9, "n {n}: Σa² = {ss}");
            assert!(a.windows(2).all(|p| p[0] > p[1]), "n {n}: {a:?}");
        }
    }

    #[test]
    fn bad_samples_are_refused() {
        assert!(shapiro_wilk(&[1.0, 2.0]).is_err());
        assert!(shapiro_wilk(&[1.0, 1.0, 1.0, 1.0]).is_err());
        assert!(shapiro_wilk(&[1.0, f64::NAN, 2.0, 3.0]).is_err());
    }
}
