//! rig-stats: statistics of discharge masses (or any one-factor data), the analysis behind
//! `rigd stats` and the campaign reports.
//!
//! A library of pure functions that depends on nothing of the daemon; rigd's command line and
//! campaign runner call it.
//!
//! # Layout
//! - [`descriptive`]: the workspace's one [`descriptive::mean`] and [`descriptive::median`]
//!   (`None` for empty input or any non-finite value), and per-group n, mean, sample SD,
//!   t-based 95 % CI, CV %;
//! - [`variance`]: Levene's test (mean-centred) and Brown–Forsythe (median-centred);
//! - [`anova`]: one-way ANOVA with the full table, and Welch's ANOVA;
//! - [`posthoc`]: Tukey HSD (Tukey–Kramer for unequal n) and Games–Howell, with adjusted p and
//!   simultaneous 95 % intervals;
//! - [`letters`]: compact letter display (insert-and-absorb);
//! - [`studentized_range`]: the studentized range distribution (CDF, upper tail, quantile);
//! - [`report`]: everything above for one data set ([`analyze_pairs`], [`analyze_groups`]) and
//!   its text rendering ([`StatsReport::to_text`]); the JSON form is the serde serialisation of
//!   [`StatsReport`];
//! - [`input`]: reading a tidy CSV into `(group, value)` pairs (the only I/O here);
//! - this file: [`Group`], [`validate`] and [`StatsError`], shared by the tests above.
//!
//! Groups keep the order in which they first appear in the data; pairs `(a, b)` run over
//! `a` before `b` in that order, and a pair's difference is `mean(a) − mean(b)`.

pub mod anova;
pub mod descriptive;
pub mod input;
pub mod letters;
pub mod posthoc;
pub mod report;
pub mod studentized_range;
pub mod variance;

pub use report::{analyze_groups, analyze_pairs, StatsReport, Undefined};

use thiserror::Error;

/// Why a data set cannot be analysed, or a statistic is undefined for it.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum StatsError {
    /// Fewer than two groups: nothing to compare.
    #[error("need at least 2 groups to compare, found {found}")]
    TooFewGroups {
        /// Number of groups found.
        found: usize,
    },
    /// A group with fewer than two values has no sample variance.
    #[error("group \"{group}\" has {n} value(s); every group needs at least 2")]
    GroupTooSmall {
        /// The group's name.
        group: String,
        /// Its number of values.
        n: usize,
    },
    /// A value is NaN or infinite.
    #[error("group \"{group}\": value #{index} is not finite ({value})")]
    NonFinite {
        /// The group's name.
        group: String,
        /// 1-based position of the value within its group.
        index: usize,
        /// The value.
        value: f64,
    },
    /// A value so large in magnitude that sums of squares would overflow.
    #[error("group \"{group}\": value #{index} ({value:e}) is too large to analyse (limit {MAX_MAGNITUDE:e})")]
    TooLarge {
        /// The group's name.
        group: String,
        /// 1-based position of the value within its group.
        index: usize,
        /// The value.
        value: f64,
    },
    /// The statistic cannot be computed for these data (e.g. a zero variance in a denominator).
    #[error("{statistic} is undefined: {reason}")]
    Undefined {
        /// Which statistic.
        statistic: &'static str,
        /// Why.
        reason: String,
    },
    /// An internal distribution call failed (should not happen for validated data).
    #[error("{0}")]
    Distribution(String),
}

impl From<studentized_range::StudentizedRangeError> for StatsError {
    fn from(e: studentized_range::StudentizedRangeError) -> Self {
        StatsError::Distribution(e.to_string())
    }
}

/// One group of observations.
#[derive(Debug, Clone, PartialEq)]
pub struct Group {
    /// The group's name (a treatment).
    pub name: String,
    /// Its observations.
    pub values: Vec<f64>,
}

impl Group {
    /// A group from a name and values.
    pub fn new(name: impl Into<String>, values: Vec<f64>) -> Self {
        Self {
            name: name.into(),
            values,
        }
    }
}

/// Groups from `(group, value)` pairs, in order of first appearance.
pub fn groups_from_pairs(pairs: &[(String, f64)]) -> Vec<Group> {
    let mut groups: Vec<Group> = Vec::new();
    for (name, value) in pairs {
        match groups.iter_mut().find(|g| &g.name == name) {
            Some(g) => g.values.push(*value),
            None => groups.push(Group::new(name.clone(), vec![*value])),
        }
    }
    groups
}

/// Largest magnitude of a value accepted (squares and sums of squares stay finite).
pub const MAX_MAGNITUDE: f64 = 1e100;

/// Check the structural requirements shared by every test: at least two groups, each with at
/// least two values, all finite and at most [`MAX_MAGNITUDE`] in magnitude.
pub fn validate(groups: &[Group]) -> Result<(), StatsError> {
    for g in groups {
        for (i, v) in g.values.iter().enumerate() {
            if !v.is_finite() {
                return Err(StatsError::NonFinite {
                    group: g.name.clone(),
                    index: i + 1,
                    value: *v,
                });
            }
            if v.abs() > MAX_MAGNITUDE {
                return Err(StatsError::TooLarge {
                    group: g.name.clone(),
                    index: i + 1,
                    value: *v,
                });
            }
        }
    }
    if groups.len() < 2 {
        return Err(StatsError::TooFewGroups {
            found: groups.len(),
        });
    }
    if let Some(g) = groups.iter().find(|g| g.values.len() < 2) {
        return Err(StatsError::GroupTooSmall {
            group: g.name.clone(),
            n: g.values.len(),
        });
    }
    Ok(())
}

/// The [`descriptive::mean`] of values that passed [`validate`] (for them it always exists).
pub(crate) fn valid_mean(values: &[f64]) -> Result<f64, StatsError> {
    descriptive::mean(values).ok_or_else(|| undefined_centre("a mean"))
}

/// The [`descriptive::median`] of values that passed [`validate`] (for them it always exists).
pub(crate) fn valid_median(values: &[f64]) -> Result<f64, StatsError> {
    descriptive::median(values).ok_or_else(|| undefined_centre("a median"))
}

fn undefined_centre(statistic: &'static str) -> StatsError {
    StatsError::Undefined {
        statistic,
        reason: "no values, or a value that is not finite".into(),
    }
}

/// Sum of squared deviations from `m`.
pub(crate) fn sum_sq_dev(values: &[f64], m: f64) -> f64 {
    values.iter().map(|x| (x - m) * (x - m)).sum()
}

/// Upper tail of F(d1, d2) at `f`.
pub(crate) fn f_sf(f: f64, d1: f64, d2: f64) -> Result<f64, StatsError> {
    use statrs::distribution::{ContinuousCDF, FisherSnedecor};
    let dist = FisherSnedecor::new(d1, d2).map_err(|e| StatsError::Distribution(e.to_string()))?;
    Ok(dist.sf(f).clamp(0.0, 1.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn groups_keep_first_appearance_order() {
        let pairs = vec![
            ("b".to_string(), 1.0),
            ("a".to_string(), 2.0),
            ("b".to_string(), 3.0),
        ];
        let g = groups_from_pairs(&pairs);
        assert_eq!(g.len(), 2);
        assert_eq!(g[0], Group::new("b", vec![1.0, 3.0]));
        assert_eq!(g[1], Group::new("a", vec![2.0]));
    }

    #[test]
    fn validation_names_the_problem() {
        let one = vec![Group::new("x", vec![1.0, 2.0])];
        assert_eq!(validate(&one), Err(StatsError::TooFewGroups { found: 1 }));
        let small = vec![Group::new("x", vec![1.0, 2.0]), Group::new("y", vec![1.0])];
        assert_eq!(
            validate(&small),
            Err(StatsError::GroupTooSmall {
                group: "y".into(),
                n: 1
            })
        );
        let nan = vec![
            Group::new("x", vec![1.0, f64::NAN]),
            Group::new("y", vec![1.0, 2.0]),
        ];
        assert!(matches!(
            validate(&nan),
            Err(StatsError::NonFinite { index: 2, .. })
        ));
        let huge = vec![
            Group::new("x", vec![1.0, 2.0]),
            Group::new("y", vec![1e200, 2.0]),
        ];
        let e = validate(&huge).map(|_| ()).unwrap_err().to_string();
        assert_eq!(
            e,
            "group \"y\": value #1 (1e200) is too large to analyse (limit 1e100)"
        );
    }

    #[test]
    fn valid_centres_are_the_descriptive_ones() {
        assert_eq!(valid_mean(&[1.0, 2.0, 6.0]), Ok(3.0));
        assert_eq!(valid_median(&[4.0, 1.0, 3.0, 2.0]), Ok(2.5));
        assert!(matches!(
            valid_mean(&[]),
            Err(StatsError::Undefined {
                statistic: "a mean",
                ..
            })
        ));
        assert!(matches!(
            valid_median(&[1.0, f64::NAN]),
            Err(StatsError::Undefined {
                statistic: "a median",
                ..
            })
        ));
    }
}
