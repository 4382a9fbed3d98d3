//! Descriptive statistics: the workspace's one [`mean`] and one [`median`], and per-group n,
//! mean, sample SD, t-based 95 % confidence interval of the mean, and coefficient of variation —
//! the columns of the study's Table 14.
//!
//! # The contract of [`mean`] and [`median`]
//! Both return `None` when the input is empty or holds a value that is not finite (NaN, +∞ or
//! −∞), and `Some` of a finite number otherwise (`None` too in the one case where the result
//! would overflow, sums of values near `f64::MAX`). No NaN ever comes out, and no value is
//! silently skipped: a caller that wants to ignore non-finite values filters them first.

use serde::Serialize;
use statrs::distribution::{ContinuousCDF, StudentsT};

use super::{sum_sq_dev, valid_mean, Group, StatsError};

/// Arithmetic mean, two-pass corrected (a second pass over the deviations from the first mean
/// removes most of its rounding). `None` for empty input or any non-finite value (see the
/// [module contract](self#the-contract-of-mean-and-median)).
pub fn mean(values: &[f64]) -> Option<f64> {
    if values.is_empty() || !values.iter().all(|v| v.is_finite()) {
        return None;
    }
    let n = values.len() as f64;
    let m = values.iter().sum::<f64>() / n;
    let m = m + values.iter().map(|x| x - m).sum::<f64>() / n;
    m.is_finite().then_some(m)
}

/// Median: the middle value, or half the sum of the two middle ones for an even count. `None`
/// for empty input or any non-finite value (see the
/// [module contract](self#the-contract-of-mean-and-median)).
pub fn median(values: &[f64]) -> Option<f64> {
    if values.is_empty() || !values.iter().all(|v| v.is_finite()) {
        return None;
    }
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    let m = if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    };
    m.is_finite().then_some(m)
}

/// Descriptive statistics of one group.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GroupSummary {
    /// The group's name.
    pub name: String,
    /// Number of observations.
    pub n: usize,
    /// Arithmetic mean.
    pub mean: f64,
    /// Sample standard deviation (n − 1 denominator).
    pub sd: f64,
    /// Two-sided 95 % confidence interval of the mean, `mean ± t(0.975, n − 1)·sd/√n`.
    pub ci95: [f64; 2],
    /// Coefficient of variation `100·sd/mean` in percent; `None` (JSON null) when the mean is 0.
    pub cv_percent: Option<f64>,
}

/// Summarise one group (at least 2 finite values).
pub fn summarize(group: &Group) -> Result<GroupSummary, StatsError> {
    let n = group.values.len();
    if n < 2 {
        return Err(StatsError::GroupTooSmall {
            group: group.name.clone(),
            n,
        });
    }
    let m = valid_mean(&group.values)?;
    let sd = (sum_sq_dev(&group.values, m) / (n - 1) as f64).sqrt();
    let t = StudentsT::new(0.0, 1.0, (n - 1) as f64)
        .map_err(|e| StatsError::Distribution(e.to_string()))?
        .inverse_cdf(0.975);
    let half = t * sd / (n as f64).sqrt();
    let cv_percent = if m != 0.0 { Some(100.0 * sd / m) } else { None };
    Ok(GroupSummary {
        name: group.name.clone(),
        n,
        mean: m,
        sd,
        ci95: [m - half, m + half],
        cv_percent,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mean_and_median_by_hand() {
        assert_eq!(mean(&[2.0]), Some(2.0));
        assert_eq!(mean(&[1.0, 2.0, 3.0, 6.0]), Some(3.0));
        assert_eq!(median(&[5.0]), Some(5.0));
        assert_eq!(median(&[3.0, 1.0, 2.0]), Some(2.0));
        assert_eq!(median(&[4.0, 1.0, 3.0, 2.0]), Some(2.5));
        assert_eq!(median(&[-1.0, -3.0]), Some(-2.0));
    }

    #[test]
    fn empty_input_has_no_mean_or_median() {
        assert_eq!(mean(&[]), None);
        assert_eq!(median(&[]), None);
    }

    #[test]
    fn any_non_finite_value_gives_none() {
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            for data in [vec![bad], vec![1.0, bad], vec![bad, 1.0, 2.0]] {
                assert_eq!(mean(&data), None, "{data:?}");
                assert_eq!(median(&data), None, "{data:?}");
            }
        }
    }

    #[test]
    fn overflowing_mean_is_none_not_infinite() {
        // Finite values whose sum exceeds f64::MAX: the mean does not exist in f64 arithmetic.
        assert_eq!(mean(&[f64::MAX, f64::MAX]), None);
        assert_eq!(median(&[f64::MAX, f64::MAX]), None);
        // ...while the median of an odd count is a value of the data, always representable.
        assert_eq!(median(&[f64::MAX, f64::MAX, f64::MAX]), Some(f64::MAX));
    }

    #[test]
    fn corrected_mean_is_exact_where_one_pass_rounds() {
        // 0.1 + 0.2 + 0.3 sums to 0.6000000000000001 in one pass; the correction pass brings the
        // mean of the three back to the double nearest 0.2.
        let one_pass = (0.1 + 0.2 + 0.3) / 3.0;
        assert_ne!(one_pass, 0.2);
        assert_eq!(mean(&[0.1, 0.2, 0.3]), Some(0.2));
    }

    #[test]
    fn small_example_by_hand() {
        // 1, 2, 3, 4: mean 2.5, SD √(5/3), t(0.975, 3) = 3.182446305284263.
        let s =
            summarize(&Group::new("g", vec![1.0, 2.0, 3.0, 4.0])).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(s.n, 4);
        assert!((s.mean - 2.5).abs() < 1e-15);
        assert!((s.sd - (5.0f64 / 3.0).sqrt()).abs() < 1e-15);
        let half = 3.182_446_305_284_263 * (5.0f64 / 3.0).sqrt() / 2.0;
        assert!((s.ci95[0] - (2.5 - half)).abs() < 1e-9);
        assert!((s.ci95[1] - (2.5 + half)).abs() < 1e-9);
        let cv = s.cv_percent.unwrap_or(f64::NAN);
        assert!((cv - 100.0 * (5.0f64 / 3.0).sqrt() / 2.5).abs() < 1e-12);
    }

    #[test]
    fn zero_mean_has_no_cv() {
        let s = summarize(&Group::new("g", vec![-1.0, 1.0])).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(s.cv_percent, None);
    }

    #[test]
    fn one_value_is_an_error() {
        assert!(matches!(
            summarize(&Group::new("g", vec![1.0])),
            Err(StatsError::GroupTooSmall { n: 1, .. })
        ));
    }
}
