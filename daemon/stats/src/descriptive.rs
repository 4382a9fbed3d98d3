//! Per-group descriptive statistics: n, mean, sample SD, t-based 95 % confidence interval of the
//! mean, and coefficient of variation — the columns of the study's Table 14.

use serde::Serialize;
use statrs::distribution::{ContinuousCDF, StudentsT};

use super::{mean, sum_sq_dev, Group, StatsError};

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
    let m = mean(&group.values);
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
