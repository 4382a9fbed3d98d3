//! The full analysis of one data set, as one value: what `rigd stats` prints (as text) or emits
//! (as JSON, the serde serialisation of [`StatsReport`]).

use std::collections::BTreeMap;
use std::fmt::Write as _;

use serde::Serialize;

use super::anova::{one_way_anova, welch_anova, AnovaTable, WelchAnova};
use super::descriptive::{summarize, GroupSummary};
use super::letters::compact_letters;
use super::posthoc::{games_howell, tukey_hsd, PairComparison};
use super::variance::{levene, Center, LeveneTest};
use super::{groups_from_pairs, validate, Group, StatsError};

/// Family-wise significance level of the letters and the simultaneous intervals.
pub const ALPHA: f64 = 0.05;

/// A statistic that is undefined for these data, and why.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Undefined {
    /// The JSON key of the statistic (`levene`, `anova`, …).
    pub key: &'static str,
    /// The reason, in words.
    pub reason: String,
}

/// Everything `rigd stats` reports for one data set. A statistic undefined for the data is
/// `None` (JSON `null`) and listed, with its reason, in `undefined`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StatsReport {
    /// Per-group descriptive statistics, in data order.
    pub groups: Vec<GroupSummary>,
    /// Levene's test, mean-centred.
    pub levene: Option<LeveneTest>,
    /// Brown–Forsythe (Levene, median-centred).
    pub brown_forsythe: Option<LeveneTest>,
    /// One-way ANOVA table.
    pub anova: Option<AnovaTable>,
    /// Welch's ANOVA.
    pub welch: Option<WelchAnova>,
    /// Tukey HSD (Tukey–Kramer) for every pair.
    pub tukey: Option<Vec<PairComparison>>,
    /// Games–Howell for every pair.
    pub games_howell: Option<Vec<PairComparison>>,
    /// Compact letter display from Tukey at [`ALPHA`]: group name → letters.
    pub letters: Option<BTreeMap<String, String>>,
    /// Statistics that could not be computed, with reasons.
    pub undefined: Vec<Undefined>,
}

/// Analyse `(group, value)` pairs (groups in order of first appearance).
pub fn analyze_pairs(pairs: &[(String, f64)]) -> Result<StatsReport, StatsError> {
    analyze_groups(&groups_from_pairs(pairs))
}

/// Analyse groups. Fails only for structural problems (fewer than 2 groups, a group with fewer
/// than 2 values, a non-finite value); a statistic undefined for the data is reported as such.
pub fn analyze_groups(groups: &[Group]) -> Result<StatsReport, StatsError> {
    validate(groups)?;
    let summaries = groups
        .iter()
        .map(summarize)
        .collect::<Result<Vec<_>, _>>()?;
    let mut undefined = Vec::new();
    let levene_mean = settle("levene", levene(groups, Center::Mean), &mut undefined)?;
    let brown_forsythe = settle(
        "brown_forsythe",
        levene(groups, Center::Median),
        &mut undefined,
    )?;
    let anova = settle("anova", one_way_anova(groups), &mut undefined)?;
    let welch = settle("welch", welch_anova(groups), &mut undefined)?;
    let tukey = settle("tukey", tukey_hsd(groups), &mut undefined)?;
    let games_howell = settle("games_howell", games_howell(groups), &mut undefined)?;
    let letters = tukey.as_ref().map(|pairs| {
        let k = groups.len();
        let index = |i: usize, j: usize| i * k - i * (i + 1) / 2 + (j - i - 1);
        let means: Vec<f64> = summaries.iter().map(|s| s.mean).collect();
        let l = compact_letters(&means, |i, j| pairs[index(i, j)].significant(ALPHA));
        summaries
            .iter()
            .map(|s| s.name.clone())
            .zip(l)
            .collect::<BTreeMap<_, _>>()
    });
    Ok(StatsReport {
        groups: summaries,
        levene: levene_mean,
        brown_forsythe,
        anova,
        welch,
        tukey,
        games_howell,
        letters,
        undefined,
    })
}

/// An `Undefined` error becomes `None` plus a note; any other error propagates.
fn settle<T>(
    key: &'static str,
    r: Result<T, StatsError>,
    undefined: &mut Vec<Undefined>,
) -> Result<Option<T>, StatsError> {
    match r {
        Ok(v) => Ok(Some(v)),
        Err(e @ StatsError::Undefined { .. }) => {
            undefined.push(Undefined {
                key,
                reason: e.to_string(),
            });
            Ok(None)
        }
        Err(e) => Err(e),
    }
}

/// A p-value as printed in a table: three decimals, or `< 0.001`.
pub fn format_p(p: f64) -> String {
    if p < 0.001 {
        "< 0.001".to_string()
    } else {
        format!("{p:.3}")
    }
}

/// A p-value in running text: `p = 0.919` or `p < 0.001`.
pub fn p_clause(p: f64) -> String {
    if p < 0.001 {
        "p < 0.001".to_string()
    } else {
        format!("p = {p:.3}")
    }
}

impl StatsReport {
    /// The human-readable report: a table like the study's Table 14, the ANOVA table, the tests
    /// of equal variances, Tukey pairs with letters, Welch's ANOVA and Games–Howell.
    /// `title` names the data (e.g. the file and column).
    pub fn to_text(&self, title: &str) -> String {
        let mut s = String::new();
        let name_w = self
            .groups
            .iter()
            .map(|g| g.name.chars().count())
            .max()
            .unwrap_or(0)
            .max("Treatment".len());
        let letters_of = |name: &str| {
            self.letters
                .as_ref()
                .and_then(|l| l.get(name).cloned())
                .unwrap_or_default()
        };
        let _ = writeln!(s, "{title}");
        let _ = writeln!(s);
        let _ = writeln!(
            s,
            "{:<name_w$}  {:>4}  {:>10}  {:>9}  {:>23}  {:>7}  Group",
            "Treatment", "n", "Mean", "SD", "95 % CI of mean", "CV %"
        );
        for g in &self.groups {
            let ci = format!("{:.3}–{:.3}", g.ci95[0], g.ci95[1]);
            let cv = g
                .cv_percent
                .map(|c| format!("{c:.3}"))
                .unwrap_or_else(|| "–".into());
            let _ = writeln!(
                s,
                "{:<name_w$}  {:>4}  {:>10.3}  {:>9.3}  {:>23}  {:>7}  {}",
                g.name,
                g.n,
                g.mean,
                g.sd,
                ci,
                cv,
                letters_of(&g.name)
            );
        }
        let _ = writeln!(
            s,
            "Groups sharing a letter do not differ (Tukey HSD, family-wise α = {ALPHA})."
        );
        let _ = writeln!(s);

        let _ = writeln!(s, "One-way ANOVA");
        match &self.anova {
            Some(a) => {
                let _ = writeln!(
                    s,
                    "{:<8}  {:>14}  {:>5}  {:>14}  {:>10}  {:>9}",
                    "Source", "SS", "df", "MS", "F", "p"
                );
                let _ = writeln!(
                    s,
                    "{:<8}  {:>14.3}  {:>5}  {:>14.3}  {:>10.2}  {:>9}",
                    "Between",
                    a.ss_between,
                    a.df_between,
                    a.ms_between,
                    a.f,
                    format_p(a.p)
                );
                let _ = writeln!(
                    s,
                    "{:<8}  {:>14.3}  {:>5}  {:>14.3}",
                    "Within", a.ss_within, a.df_within, a.ms_within
                );
                let _ = writeln!(s, "{:<8}  {:>14.3}  {:>5}", "Total", a.ss_total, a.df_total);
                let _ = writeln!(
                    s,
                    "F({}, {}) = {:.2}, {} ({:.3e})",
                    a.df_between,
                    a.df_within,
                    a.f,
                    p_clause(a.p),
                    a.p
                );
            }
            None => self.write_undefined(&mut s, "anova"),
        }
        let _ = writeln!(s);

        let _ = writeln!(s, "Equal variances");
        for (label, key, test) in [
            ("Levene (mean-centred)", "levene", &self.levene),
            (
                "Brown–Forsythe (median-centred)",
                "brown_forsythe",
                &self.brown_forsythe,
            ),
        ] {
            match test {
                Some(t) => {
                    let _ = writeln!(
                        s,
                        "  {label}: W({}, {}) = {:.4}, {}",
                        t.df1,
                        t.df2,
                        t.statistic,
                        p_clause(t.p)
                    );
                }
                None => {
                    let _ = write!(s, "  {label}: ");
                    self.write_undefined(&mut s, key);
                }
            }
        }
        let _ = writeln!(s);

        let _ = writeln!(
            s,
            "Tukey HSD (Tukey–Kramer), simultaneous 95 % intervals of mean(A) − mean(B)"
        );
        self.write_pairs(&mut s, "tukey", self.tukey.as_deref(), name_w);
        let _ = writeln!(s);

        let _ = writeln!(s, "Welch's ANOVA (unequal variances)");
        match &self.welch {
            Some(w) => {
                let _ = writeln!(
                    s,
                    "  F({}, {:.3}) = {:.3}, {} ({:.3e})",
                    w.df1,
                    w.df2,
                    w.f,
                    p_clause(w.p),
                    w.p
                );
            }
            None => {
                let _ = write!(s, "  ");
                self.write_undefined(&mut s, "welch");
            }
        }
        let _ = writeln!(s);
        let _ = writeln!(
            s,
            "Games–Howell (unequal variances), simultaneous 95 % intervals"
        );
        self.write_pairs(&mut s, "games_howell", self.games_howell.as_deref(), name_w);
        s
    }

    fn write_undefined(&self, s: &mut String, key: &str) {
        let reason = self
            .undefined
            .iter()
            .find(|u| u.key == key)
            .map(|u| u.reason.as_str())
            .unwrap_or("undefined for these data");
        let _ = writeln!(s, "{reason}");
    }

    fn write_pairs(&self, s: &mut String, key: &str, pairs: Option<&[PairComparison]>, w: usize) {
        let Some(pairs) = pairs else {
            let _ = write!(s, "  ");
            self.write_undefined(s, key);
            return;
        };
        let _ = writeln!(
            s,
            "{:<w$}  {:<w$}  {:>10}  {:>23}  {:>8}  {:>9}",
            "A", "B", "Diff", "95 % interval", "df", "p adj"
        );
        for c in pairs {
            let _ = writeln!(
                s,
                "{:<w$}  {:<w$}  {:>10.3}  {:>23}  {:>8.2}  {:>9}",
                c.a,
                c.b,
                c.diff,
                format!("{:.3} to {:.3}", c.lower, c.upper),
                c.df,
                format_p(c.p)
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn undefined_statistics_are_reported_not_nan() {
        // Two values per group: both deviations from the centre are equal within each group, so
        // Levene and Brown–Forsythe are undefined; everything else is fine.
        let pairs: Vec<(String, f64)> = [("a", 1.0), ("a", 2.0), ("b", 5.0), ("b", 7.0)]
            .iter()
            .map(|(g, v)| (g.to_string(), *v))
            .collect();
        let r = analyze_pairs(&pairs).unwrap_or_else(|e| panic!("{e}"));
        assert!(r.levene.is_none() && r.brown_forsythe.is_none());
        assert!(r.anova.is_some() && r.tukey.is_some() && r.welch.is_some());
        let keys: Vec<&str> = r.undefined.iter().map(|u| u.key).collect();
        assert_eq!(keys, vec!["levene", "brown_forsythe"]);
        let json = serde_json::to_string(&r).unwrap_or_default();
        assert!(!json.contains("NaN") && json.contains("\"brown_forsythe\":null"));
        let text = r.to_text("t");
        assert!(text.contains("Brown–Forsythe test is undefined"), "{text}");
        assert!(text.contains("Levene's test is undefined"), "{text}");
    }

    #[test]
    fn all_equal_values_are_undefined_everywhere_but_descriptives() {
        let pairs: Vec<(String, f64)> = [("a", 3.0), ("a", 3.0), ("b", 3.0), ("b", 3.0)]
            .iter()
            .map(|(g, v)| (g.to_string(), *v))
            .collect();
        let r = analyze_pairs(&pairs).unwrap_or_else(|e| panic!("{e}"));
        assert!(r.anova.is_none() && r.tukey.is_none() && r.letters.is_none());
        assert!(r.levene.is_none() && r.welch.is_none() && r.games_howell.is_none());
        assert_eq!(r.groups[0].sd, 0.0);
        let text = r.to_text("t");
        assert!(!text.contains("NaN"), "{text}");
    }
}
