//! Pairwise comparisons with family-wise error control from the studentized range: Tukey's HSD
//! (pooled variance; the Tukey–Kramer form for unequal n) and Games–Howell (separate variances,
//! Welch–Satterthwaite df per pair).

use serde::Serialize;

use super::studentized_range::StudentizedRange;
use super::{sum_sq_dev, valid_mean, validate, Group, StatsError};

/// One pairwise comparison `a − b`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PairComparison {
    /// First group (earlier in data order).
    pub a: String,
    /// Second group.
    pub b: String,
    /// `mean(a) − mean(b)`.
    pub diff: f64,
    /// Adjusted p-value, `P(Q > |diff|/se)` for the studentized range with k means.
    pub p: f64,
    /// Lower end of the simultaneous 95 % interval of `diff`.
    pub lower: f64,
    /// Upper end of the simultaneous 95 % interval of `diff`.
    pub upper: f64,
    /// Standard error on the studentized-range scale, so `q = |diff| / se`.
    pub se: f64,
    /// The studentized range statistic `|diff| / se`.
    pub q: f64,
    /// Degrees of freedom used (N − k for Tukey; Welch–Satterthwaite for Games–Howell).
    pub df: f64,
}

impl PairComparison {
    /// Whether the pair differs at family-wise level `alpha`.
    pub fn significant(&self, alpha: f64) -> bool {
        self.p < alpha
    }
}

struct Moments {
    n: f64,
    mean: f64,
    var: f64,
}

fn moments(groups: &[Group]) -> Result<Vec<Moments>, StatsError> {
    groups
        .iter()
        .map(|g| {
            let n = g.values.len() as f64;
            let m = valid_mean(&g.values)?;
            Ok(Moments {
                n,
                mean: m,
                var: sum_sq_dev(&g.values, m) / (n - 1.0),
            })
        })
        .collect()
}

fn comparison(
    a: &Group,
    b: &Group,
    diff: f64,
    se: f64,
    dist: &StudentizedRange,
    q_crit: f64,
) -> Result<PairComparison, StatsError> {
    let q = diff.abs() / se;
    Ok(PairComparison {
        a: a.name.clone(),
        b: b.name.clone(),
        diff,
        p: dist.sf(q)?,
        lower: diff - q_crit * se,
        upper: diff + q_crit * se,
        se,
        q,
        df: dist.df(),
    })
}

/// Tukey's HSD (Tukey–Kramer): `se = √(MSE/2 · (1/nₐ + 1/n_b))`, df = N − k.
pub fn tukey_hsd(groups: &[Group]) -> Result<Vec<PairComparison>, StatsError> {
    validate(groups)?;
    let mo = moments(groups)?;
    let k = groups.len();
    let n_total: f64 = mo.iter().map(|m| m.n).sum();
    let df = n_total - k as f64;
    let ss_within: f64 = mo.iter().map(|m| m.var * (m.n - 1.0)).sum();
    let mse = ss_within / df;
    let magnitude: f64 = groups.iter().flat_map(|g| &g.values).map(|x| x * x).sum();
    if ss_within <= 1e-26 * magnitude {
        return Err(StatsError::Undefined {
            statistic: "Tukey's HSD",
            reason: "the values do not vary within any group".into(),
        });
    }
    let dist = StudentizedRange::new(k, df)?;
    let q_crit = dist.quantile(0.95)?;
    let mut out = Vec::new();
    for i in 0..k {
        for j in i + 1..k {
            let se = (0.5 * mse * (1.0 / mo[i].n + 1.0 / mo[j].n)).sqrt();
            out.push(comparison(
                &groups[i],
                &groups[j],
                mo[i].mean - mo[j].mean,
                se,
                &dist,
                q_crit,
            )?);
        }
    }
    Ok(out)
}

/// Games–Howell: `se = √((sₐ²/nₐ + s_b²/n_b)/2)`, df by Welch–Satterthwaite for each pair.
pub fn games_howell(groups: &[Group]) -> Result<Vec<PairComparison>, StatsError> {
    validate(groups)?;
    let mo = moments(groups)?;
    let k = groups.len();
    let mut out = Vec::new();
    for i in 0..k {
        for j in i + 1..k {
            let vi = mo[i].var / mo[i].n;
            let vj = mo[j].var / mo[j].n;
            let scale = mo[i].mean * mo[i].mean + mo[j].mean * mo[j].mean;
            if vi + vj <= 1e-26 * scale || vi + vj == 0.0 {
                return Err(StatsError::Undefined {
                    statistic: "Games–Howell",
                    reason: format!(
                        "groups \"{}\" and \"{}\" both have zero variance",
                        groups[i].name, groups[j].name
                    ),
                });
            }
            let df = (vi + vj).powi(2) / (vi * vi / (mo[i].n - 1.0) + vj * vj / (mo[j].n - 1.0));
            let dist = StudentizedRange::new(k, df)?;
            let q_crit = dist.quantile(0.95)?;
            let se = (0.5 * (vi + vj)).sqrt();
            out.push(comparison(
                &groups[i],
                &groups[j],
                mo[i].mean - mo[j].mean,
                se,
                &dist,
                q_crit,
            )?);
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pairs_in_data_order_with_signed_differences() {
        let g = vec![
            Group::new("hi", vec![10.0, 11.0, 12.0]),
            Group::new("lo", vec![1.0, 2.0, 3.0]),
            Group::new("mid", vec![5.0, 6.0, 7.5]),
        ];
        let t = tukey_hsd(&g).unwrap_or_else(|e| panic!("{e}"));
        let names: Vec<(&str, &str)> = t.iter().map(|c| (c.a.as_str(), c.b.as_str())).collect();
        assert_eq!(names, vec![("hi", "lo"), ("hi", "mid"), ("lo", "mid")]);
        assert!((t[0].diff - 9.0).abs() < 1e-12);
        assert!(t[2].diff < 0.0);
        for c in &t {
            assert!(c.lower < c.diff && c.diff < c.upper);
            // The interval excludes 0 exactly when p < 0.05.
            assert_eq!(c.lower > 0.0 || c.upper < 0.0, c.p < 0.05, "{c:?}");
        }
    }

    #[test]
    fn games_howell_needs_some_variance_per_pair() {
        let g = vec![
            Group::new("a", vec![1.0, 1.0]),
            Group::new("b", vec![2.0, 2.0]),
            Group::new("c", vec![2.0, 3.0]),
        ];
        assert!(matches!(
            games_howell(&g),
            Err(StatsError::Undefined { .. })
        ));
    }
}
