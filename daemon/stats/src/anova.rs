//! One-way analysis of variance: the classical F test with its full table, and Welch's
//! heteroscedastic F test.

use serde::Serialize;

use super::{f_sf, sum_sq_dev, valid_mean, validate, Group, StatsError};

/// The one-way ANOVA table.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AnovaTable {
    /// F = MS_between / MS_within.
    pub f: f64,
    /// Between-groups degrees of freedom, k − 1.
    pub df_between: f64,
    /// Within-groups (error) degrees of freedom, N − k.
    pub df_within: f64,
    /// Total degrees of freedom, N − 1.
    pub df_total: f64,
    /// Upper-tail p-value of F.
    pub p: f64,
    /// Between-groups sum of squares, Σ nᵢ (x̄ᵢ − x̄)².
    pub ss_between: f64,
    /// Within-groups sum of squares, Σ Σ (x − x̄ᵢ)².
    pub ss_within: f64,
    /// Total sum of squares, Σ Σ (x − x̄)².
    pub ss_total: f64,
    /// Between-groups mean square.
    pub ms_between: f64,
    /// Within-groups mean square (the pooled variance, MSE).
    pub ms_within: f64,
}

/// Classical one-way ANOVA.
pub fn one_way_anova(groups: &[Group]) -> Result<AnovaTable, StatsError> {
    validate(groups)?;
    let all: Vec<f64> = groups
        .iter()
        .flat_map(|g| g.values.iter().copied())
        .collect();
    let n_total = all.len() as f64;
    let k = groups.len() as f64;
    let grand = valid_mean(&all)?;
    let mut ss_between = 0.0;
    let mut ss_within = 0.0;
    for g in groups {
        let m = valid_mean(&g.values)?;
        ss_between += g.values.len() as f64 * (m - grand) * (m - grand);
        ss_within += sum_sq_dev(&g.values, m);
    }
    let ss_total = sum_sq_dev(&all, grand);
    if ss_within <= 1e-26 * all.iter().map(|x| x * x).sum::<f64>() {
        return Err(StatsError::Undefined {
            statistic: "the ANOVA F",
            reason: "the values do not vary within any group".into(),
        });
    }
    let df_between = k - 1.0;
    let df_within = n_total - k;
    let ms_between = ss_between / df_between;
    let ms_within = ss_within / df_within;
    let f = ms_between / ms_within;
    Ok(AnovaTable {
        f,
        df_between,
        df_within,
        df_total: n_total - 1.0,
        p: f_sf(f, df_between, df_within)?,
        ss_between,
        ss_within,
        ss_total,
        ms_between,
        ms_within,
    })
}

/// Welch's ANOVA (unequal variances).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct WelchAnova {
    /// Welch's F statistic.
    pub f: f64,
    /// Numerator degrees of freedom, k − 1.
    pub df1: f64,
    /// Denominator degrees of freedom (Welch–Satterthwaite, generally not an integer).
    pub df2: f64,
    /// Upper-tail p-value.
    pub p: f64,
}

/// Welch's one-way ANOVA: weights nᵢ/sᵢ²; needs every group's variance to be positive.
pub fn welch_anova(groups: &[Group]) -> Result<WelchAnova, StatsError> {
    validate(groups)?;
    let k = groups.len() as f64;
    let mut weights = Vec::with_capacity(groups.len());
    let mut means = Vec::with_capacity(groups.len());
    for g in groups {
        let n = g.values.len() as f64;
        let m = valid_mean(&g.values)?;
        let var = sum_sq_dev(&g.values, m) / (n - 1.0);
        if var <= 1e-26 * m * m || var == 0.0 {
            return Err(StatsError::Undefined {
                statistic: "Welch's ANOVA",
                reason: format!("group \"{}\" has zero variance", g.name),
            });
        }
        weights.push(n / var);
        means.push(m);
    }
    let w_sum: f64 = weights.iter().sum();
    let m_w: f64 = weights.iter().zip(&means).map(|(w, m)| w * m).sum::<f64>() / w_sum;
    let a: f64 = weights
        .iter()
        .zip(&means)
        .map(|(w, m)| w * (m - m_w) * (m - m_w))
        .sum::<f64>()
        / (k - 1.0);
    let lambda: f64 = weights
        .iter()
        .zip(groups)
        .map(|(w, g)| {
            let r = 1.0 - w / w_sum;
            r * r / (g.values.len() as f64 - 1.0)
        })
        .sum();
    let b = 1.0 + 2.0 * (k - 2.0) / (k * k - 1.0) * lambda;
    let f = a / b;
    let df1 = k - 1.0;
    let df2 = (k * k - 1.0) / (3.0 * lambda);
    Ok(WelchAnova {
        f,
        df1,
        df2,
        p: f_sf(f, df1, df2)?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_adds_up() {
        let g = vec![
            Group::new("a", vec![1.0, 2.0, 3.0]),
            Group::new("b", vec![2.0, 4.0, 6.0, 8.0]),
            Group::new("c", vec![0.5, 0.7]),
        ];
        let t = one_way_anova(&g).unwrap_or_else(|e| panic!("{e}"));
        assert!((t.ss_between + t.ss_within - t.ss_total).abs() < 1e-9);
        assert_eq!(t.df_between, 2.0);
        assert_eq!(t.df_within, 6.0);
        assert_eq!(t.df_total, 8.0);
        assert!(t.p > 0.0 && t.p < 1.0);
    }

    #[test]
    fn no_within_variation_is_undefined() {
        let g = vec![
            Group::new("a", vec![1.0, 1.0]),
            Group::new("b", vec![2.0, 2.0]),
        ];
        assert!(matches!(
            one_way_anova(&g),
            Err(StatsError::Undefined { .. })
        ));
        assert!(matches!(welch_anova(&g), Err(StatsError::Undefined { .. })));
    }

    #[test]
    fn welch_two_groups_is_welch_t_squared() {
        // For k = 2 Welch's F equals the square of Welch's t, with the Satterthwaite df.
        let a = [3.1, 4.2, 5.0, 4.4, 3.9];
        let b = [6.0, 9.5, 7.7, 12.0, 8.1, 5.5];
        let g = vec![Group::new("a", a.to_vec()), Group::new("b", b.to_vec())];
        let w = welch_anova(&g).unwrap_or_else(|e| panic!("{e}"));
        let mean = |v: &[f64]| valid_mean(v).unwrap_or_else(|e| panic!("{e}"));
        let (ma, mb) = (mean(&a), mean(&b));
        let va = sum_sq_dev(&a, ma) / 4.0 / 5.0;
        let vb = sum_sq_dev(&b, mb) / 5.0 / 6.0;
        let t2 = (ma - mb).powi(2) / (va + vb);
        let df = (va + vb).powi(2) / (va * va / 4.0 + vb * vb / 5.0);
        assert!((w.f - t2).abs() < 1e-10 * t2);
        assert!((w.df2 - df).abs() < 1e-10 * df);
    }
}
