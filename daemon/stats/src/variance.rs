//! Homogeneity of variances: Levene's test (deviations from the group means, as the study used)
//! and the Brown–Forsythe variant (deviations from the group medians, scipy's default).
//!
//! Both are a one-way ANOVA F on the absolute deviations `|x − centre(group)|`.

use serde::Serialize;

use super::{f_sf, sum_sq_dev, valid_mean, valid_median, validate, Group, StatsError};

/// Which centre the absolute deviations are taken from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Center {
    /// Group means: Levene's original test.
    Mean,
    /// Group medians: Brown–Forsythe.
    Median,
}

/// Result of a Levene-type test.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LeveneTest {
    /// The W statistic, F-distributed with (k − 1, N − k) degrees of freedom under H₀.
    pub statistic: f64,
    /// Upper-tail p-value.
    pub p: f64,
    /// The centre used.
    pub center: Center,
    /// Numerator degrees of freedom, k − 1.
    pub df1: f64,
    /// Denominator degrees of freedom, N − k.
    pub df2: f64,
}

/// Levene's test with the given centre.
pub fn levene(groups: &[Group], center: Center) -> Result<LeveneTest, StatsError> {
    validate(groups)?;
    let statistic_name = match center {
        Center::Mean => "Levene's test",
        Center::Median => "the Brown–Forsythe test",
    };
    let deviations: Vec<Vec<f64>> = groups
        .iter()
        .map(|g| {
            let c = match center {
                Center::Mean => valid_mean(&g.values)?,
                Center::Median => valid_median(&g.values)?,
            };
            Ok(g.values.iter().map(|x| (x - c).abs()).collect())
        })
        .collect::<Result<_, StatsError>>()?;
    let k = groups.len() as f64;
    let n_total: usize = deviations.iter().map(Vec::len).sum();
    let all: Vec<f64> = deviations.iter().flatten().copied().collect();
    let grand = valid_mean(&all)?;
    let mut between = 0.0;
    let mut within = 0.0;
    for d in &deviations {
        let m = valid_mean(d)?;
        between += d.len() as f64 * (m - grand) * (m - grand);
        within += sum_sq_dev(d, m);
    }
    let df1 = k - 1.0;
    let df2 = n_total as f64 - k;
    let magnitude: f64 = all.iter().map(|d| d * d).sum();
    if within <= 1e-26 * magnitude {
        return Err(StatsError::Undefined {
            statistic: statistic_name,
            reason: format!(
                "the absolute deviations from the group {}s do not vary within any group",
                match center {
                    Center::Mean => "mean",
                    Center::Median => "median",
                }
            ),
        });
    }
    let statistic = (between / df1) / (within / df2);
    Ok(LeveneTest {
        statistic,
        p: f_sf(statistic, df1, df2)?,
        center,
        df1,
        df2,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn brown_forsythe_with_pairs_is_undefined() {
        // With two values per group, both deviations from the median are equal.
        let g = vec![
            Group::new("a", vec![1.0, 2.0]),
            Group::new("b", vec![3.0, 7.0]),
        ];
        assert!(matches!(
            levene(&g, Center::Median),
            Err(StatsError::Undefined { .. })
        ));
    }

    #[test]
    fn identical_spreads_give_zero_statistic() {
        let g = vec![
            Group::new("a", vec![1.0, 2.0, 4.0]),
            Group::new("b", vec![11.0, 12.0, 14.0]),
        ];
        let t = levene(&g, Center::Mean).unwrap_or_else(|e| panic!("{e}"));
        assert!(t.statistic.abs() < 1e-12);
        assert!((t.p - 1.0).abs() < 1e-9);
    }
}
