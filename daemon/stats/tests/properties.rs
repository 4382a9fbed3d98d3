//! Properties of `rig_stats` that hold for any data: letters agree with the pairwise
//! decisions, the ANOVA table adds up, location/scale invariance, and the two-group special
//! cases (Tukey = pooled t-test, Games–Howell = Welch's t-test, ANOVA F = t²).

use proptest::prelude::*;
use rig_stats::letters::compact_letters;
use rig_stats::{analyze_groups, Group};
use statrs::distribution::{ContinuousCDF, StudentsT};

fn shares(a: &str, b: &str) -> bool {
    a.chars().any(|c| b.contains(c))
}

/// 2–5 groups of 2–8 values each, with distinct spreads so nothing is degenerate.
fn data() -> impl Strategy<Value = Vec<Group>> {
    prop::collection::vec(
        (-50.0f64..50.0, prop::collection::vec(-10.0f64..10.0, 3..8)),
        2..5,
    )
    .prop_map(|gs| {
        gs.into_iter()
            .enumerate()
            .map(|(i, (shift, mut v))| {
                v.push(v[0] + 1.0); // never all equal
                Group::new(format!("g{i}"), v.into_iter().map(|x| x + shift).collect())
            })
            .collect()
    })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]

    #[test]
    fn letters_share_exactly_for_non_significant_pairs(
        means in prop::collection::vec(-5.0f64..5.0, 2..9),
        bits in prop::collection::vec(any::<bool>(), 36),
    ) {
        let k = means.len();
        let sig = |i: usize, j: usize| bits[i * k + j - (i + 1) * (i + 2) / 2];
        let letters = compact_letters(&means, sig);
        prop_assert_eq!(letters.len(), k);
        let top = (0..k).fold(0, |best, i| if means[i] > means[best] { i } else { best });
        prop_assert!(letters[top].contains('a'), "highest mean carries a: {:?}", letters);
        for i in 0..k {
            prop_assert!(!letters[i].is_empty());
            for j in i + 1..k {
                prop_assert_eq!(shares(&letters[i], &letters[j]), !sig(i, j), "{} {} {:?}", i, j, letters);
            }
        }
    }

    #[test]
    fn anova_adds_up_and_is_location_scale_invariant(groups in data(), shift in -1e3f64..1e3, scale in 0.01f64..100.0) {
        let r = analyze_groups(&groups).map_err(|e| TestCaseError::fail(e.to_string()))?;
        let a = r.anova.clone().ok_or_else(|| TestCaseError::fail("anova undefined"))?;
        prop_assert!((a.ss_between + a.ss_within - a.ss_total).abs() <= 1e-9 * a.ss_total);
        prop_assert!((0.0..=1.0).contains(&a.p));
        let moved: Vec<Group> = groups
            .iter()
            .map(|g| Group::new(g.name.clone(), g.values.iter().map(|x| x * scale + shift).collect()))
            .collect();
        let m = analyze_groups(&moved).map_err(|e| TestCaseError::fail(e.to_string()))?;
        let ma = m.anova.clone().ok_or_else(|| TestCaseError::fail("anova undefined"))?;
        prop_assert!((ma.f - a.f).abs() <= 1e-6 * a.f.max(1.0), "F {} vs {}", ma.f, a.f);
        let (t, mt) = (r.tukey.unwrap_or_default(), m.tukey.unwrap_or_default());
        for (x, y) in t.iter().zip(&mt) {
            prop_assert!((x.p - y.p).abs() < 1e-6);
            prop_assert!((y.diff - scale * x.diff).abs() <= 1e-7 * (1.0 + scale * x.diff.abs()));
            prop_assert!((y.lower - scale * x.lower).abs() <= 1e-6 * (1.0 + scale * x.lower.abs()));
        }
        let (l, ml) = (r.levene.map(|x| x.p), m.levene.map(|x| x.p));
        if let (Some(l), Some(ml)) = (l, ml) {
            prop_assert!((l - ml).abs() < 1e-6);
        }
    }
}

fn t_two_sided(t: f64, df: f64) -> f64 {
    let dist = StudentsT::new(0.0, 1.0, df).unwrap_or_else(|e| panic!("{e}"));
    2.0 * dist.sf(t.abs())
}

#[test]
fn two_groups_reduce_to_t_tests() {
    let a = vec![12.1, 14.3, 11.8, 13.0, 12.7, 15.2];
    let b = vec![10.2, 9.1, 13.5, 8.8, 12.0, 7.4, 11.1, 9.9];
    let groups = vec![Group::new("a", a.clone()), Group::new("b", b.clone())];
    let r = analyze_groups(&groups).unwrap_or_else(|e| panic!("{e}"));
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let var = |v: &[f64]| {
        let m = mean(v);
        v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (v.len() as f64 - 1.0)
    };
    let (na, nb) = (a.len() as f64, b.len() as f64);
    let diff = mean(&a) - mean(&b);
    // Pooled t-test.
    let sp2 = ((na - 1.0) * var(&a) + (nb - 1.0) * var(&b)) / (na + nb - 2.0);
    let t = diff / (sp2 * (1.0 / na + 1.0 / nb)).sqrt();
    let p_pooled = t_two_sided(t, na + nb - 2.0);
    let tukey = &r.tukey.clone().unwrap_or_default()[0];
    assert!(
        (tukey.p - p_pooled).abs() < 1e-8,
        "{} vs {p_pooled}",
        tukey.p
    );
    let anova = r.anova.clone().unwrap_or_else(|| panic!("anova"));
    assert!((anova.f - t * t).abs() < 1e-9 * t * t);
    assert!((anova.p - p_pooled).abs() < 1e-10);
    // Welch's t-test.
    let (va, vb) = (var(&a) / na, var(&b) / nb);
    let tw = diff / (va + vb).sqrt();
    let dfw = (va + vb).powi(2) / (va * va / (na - 1.0) + vb * vb / (nb - 1.0));
    let p_welch = t_two_sided(tw, dfw);
    let gh = &r.games_howell.clone().unwrap_or_default()[0];
    assert!((gh.p - p_welch).abs() < 1e-8, "{} vs {p_welch}", gh.p);
    assert!((gh.df - dfw).abs() < 1e-9 * dfw);
    let welch = r.welch.clone().unwrap_or_else(|| panic!("welch"));
    assert!((welch.p - p_welch).abs() < 1e-10);
    // The 95 % intervals are the t intervals.
    let tq = StudentsT::new(0.0, 1.0, na + nb - 2.0)
        .unwrap_or_else(|e| panic!("{e}"))
        .inverse_cdf(0.975);
    let half = tq * (sp2 * (1.0 / na + 1.0 / nb)).sqrt();
    assert!(
        (tukey.upper - (diff + half)).abs() < 1e-7,
        "{} vs {}",
        tukey.upper,
        diff + half
    );
}

/// No nulls (serde_json's rendering of NaN/∞) anywhere except where documented.
fn assert_no_hidden_nan(v: &serde_json::Value, path: &str) -> Result<(), TestCaseError> {
    match v {
        serde_json::Value::Null => {
            prop_assert!(path.ends_with(".cv_percent"), "null at {}", path);
        }
        serde_json::Value::Array(a) => {
            for (i, x) in a.iter().enumerate() {
                assert_no_hidden_nan(x, &format!("{path}[{i}]"))?;
            }
        }
        serde_json::Value::Object(o) => {
            for (k, x) in o {
                assert_no_hidden_nan(x, &format!("{path}.{k}"))?;
            }
        }
        serde_json::Value::Number(n) => {
            prop_assert!(n.as_f64().is_some_and(f64::is_finite), "{} at {}", n, path);
        }
        _ => {}
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 32, ..ProptestConfig::default() })]

    /// Ties, constant groups, n = 2 groups, zero means, large and small scales: the report is
    /// either a structural error or a JSON object whose nulls are all explained.
    #[test]
    fn never_nan_in_the_report(
        raw in prop::collection::vec(prop::collection::vec(-2i32..3, 2..6), 2..5),
        scale_exp in -30i32..60,
    ) {
        let scale = 10f64.powi(scale_exp);
        let groups: Vec<Group> = raw
            .iter()
            .enumerate()
            .map(|(i, v)| Group::new(format!("g{i}"), v.iter().map(|&x| f64::from(x) * scale).collect()))
            .collect();
        let r = analyze_groups(&groups).map_err(|e| TestCaseError::fail(e.to_string()))?;
        let json = serde_json::to_value(&r).map_err(|e| TestCaseError::fail(e.to_string()))?;
        let undefined: Vec<String> = r.undefined.iter().map(|u| u.key.to_string()).collect();
        if let serde_json::Value::Object(o) = &json {
            for (k, x) in o {
                if x.is_null() {
                    prop_assert!(undefined.contains(k) || k == "letters", "{} null but not listed", k);
                } else {
                    assert_no_hidden_nan(x, k)?;
                }
            }
        }
        let text = r.to_text("t");
        prop_assert!(!text.contains("NaN") && !text.contains("inf"), "{}", text);
    }
}
