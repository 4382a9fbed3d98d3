//! `rig_stats` against independent results: the study's Table 14 and its Levene, ANOVA
//! and Tukey figures (to the printed precision), and scipy/statsmodels on classic data sets with
//! equal and unequal n (fixtures written by tests/fixtures/make_expected.py).

use std::path::PathBuf;

use rig_stats::input::read_tidy_csv_file;
use rig_stats::posthoc::PairComparison;
use rig_stats::{analyze_pairs, StatsReport};
use serde_json::Value;

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

fn report_for(file: &str, group: &str, value: &str) -> StatsReport {
    let pairs = read_tidy_csv_file(&fixture(file), group, value).unwrap_or_else(|e| panic!("{e}"));
    analyze_pairs(&pairs).unwrap_or_else(|e| panic!("{e}"))
}

/// `value` agrees with a figure printed as `printed` (its decimals give the precision): the
/// difference is at most half a unit in the last printed place.
fn assert_printed(value: f64, printed: &str, what: &str) {
    let decimals = printed.split('.').nth(1).map_or(0, str::len) as i32;
    let expect: f64 = printed.parse().unwrap_or_else(|e| panic!("{printed}: {e}"));
    let half_unit = 0.5 * 10f64.powi(-decimals);
    assert!(
        (value - expect).abs() <= half_unit * (1.0 + 1e-9),
        "{what}: {value} does not round to the printed {printed}"
    );
}

#[test]
fn reproduces_the_study_table_14() {
    let r = report_for("bench-discharge-masses.csv", "treatment", "mass_g");
    let table = [
        // name, mean, SD, CI low, CI high, CV %, Tukey group
        (
            "58.33Hz/1.2mm",
            "566.808",
            "20.565",
            "557.183",
            "576.432",
            "3.628",
            "a",
        ),
        (
            "29.17Hz/0.2mm",
            "492.435",
            "17.630",
            "484.184",
            "500.686",
            "3.580",
            "b",
        ),
        (
            "no-vibration",
            "464.305",
            "19.980",
            "454.954",
            "473.656",
            "4.303",
            "c",
        ),
    ];
    assert_eq!(r.groups.len(), 3);
    let letters = r.letters.clone().unwrap_or_default();
    for (g, (name, mean, sd, lo, hi, cv, letter)) in r.groups.iter().zip(table) {
        assert_eq!(g.name, name);
        assert_eq!(g.n, 20);
        assert_printed(g.mean, mean, "mean");
        assert_printed(g.sd, sd, "SD");
        assert_printed(g.ci95[0], lo, "CI low");
        assert_printed(g.ci95[1], hi, "CI high");
        assert_printed(g.cv_percent.unwrap_or(f64::NAN), cv, "CV");
        assert_eq!(
            letters.get(name).map(String::as_str),
            Some(letter),
            "{name}"
        );
    }
    // "Relative to the control, the 58.33 Hz/1.2 mm setting increased the mean … by ≈ 22.1 %."
    assert_printed(
        100.0 * (r.groups[0].mean / r.groups[2].mean - 1.0),
        "22.1",
        "increase",
    );

    let lev = r
        .levene
        .clone()
        .unwrap_or_else(|| panic!("Levene undefined"));
    assert_printed(lev.statistic, "0.0850", "Levene statistic");
    assert_printed(lev.p, "0.919", "Levene p");

    let a = r.anova.clone().unwrap_or_else(|| panic!("ANOVA undefined"));
    assert_eq!((a.df_between, a.df_within), (2.0, 57.0));
    assert_printed(a.f, "148.54", "F");
    assert!(a.p < 0.001);

    let t = r.tukey.clone().unwrap_or_default();
    assert_eq!(t.len(), 3);
    for (c, diff) in t.iter().zip(["74.372", "102.502", "28.130"]) {
        assert_printed(c.diff, diff, "Tukey difference");
        assert!(c.p < 0.001, "{c:?}");
    }
    assert_printed(t[0].lower, "59.584", "Tukey lower");
    assert_printed(t[0].upper, "89.161", "Tukey upper");
}

fn close(got: f64, want: f64, rel: f64, what: &str) {
    let tol = rel * want.abs().max(1e-300) + 1e-12;
    assert!(
        (got - want).abs() <= tol,
        "{what}: got {got}, scipy/statsmodels {want}"
    );
}

fn num(v: &Value, key: &str) -> f64 {
    v[key]
        .as_f64()
        .unwrap_or_else(|| panic!("fixture lacks {key}: {v}"))
}

fn check_pairs(got: &[PairComparison], want: &Value, what: &str) {
    let want = want
        .as_array()
        .unwrap_or_else(|| panic!("{what}: not a list"));
    assert_eq!(got.len(), want.len(), "{what}: number of pairs");
    for (g, w) in got.iter().zip(want) {
        assert_eq!(g.a, w["a"].as_str().unwrap_or(""), "{what}");
        assert_eq!(g.b, w["b"].as_str().unwrap_or(""), "{what}");
        close(g.diff, num(w, "diff"), 1e-10, what);
        // Adjusted p: 1e-6 absolute (scipy rounds tiny p to 0).
        assert!((g.p - num(w, "p")).abs() < 1e-6, "{what} p: {g:?} vs {w}");
        close(g.lower, num(w, "lower"), 1e-7, what);
        close(g.upper, num(w, "upper"), 1e-7, what);
        if let Some(df) = w["df"].as_f64() {
            close(g.df, df, 1e-10, what);
        }
    }
}

#[test]
fn agrees_with_scipy_and_statsmodels_on_classic_data() {
    let path = fixture("expected.json");
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let expected: Value = serde_json::from_str(&text).unwrap_or_else(|e| panic!("{e}"));
    let sets = expected["data_sets"]
        .as_object()
        .unwrap_or_else(|| panic!("no data_sets"));
    assert!(sets.len() >= 5);
    let mut unequal = 0;
    for (name, e) in sets {
        let file = e["file"].as_str().unwrap_or("");
        let r = report_for(
            file,
            e["group"].as_str().unwrap_or(""),
            e["value"].as_str().unwrap_or(""),
        );
        let groups = e["groups"]
            .as_array()
            .unwrap_or_else(|| panic!("{name}: groups"));
        assert_eq!(r.groups.len(), groups.len(), "{name}");
        let ns: Vec<usize> = r.groups.iter().map(|g| g.n).collect();
        if ns.iter().any(|&n| n != ns[0]) {
            unequal += 1;
        }
        for (g, w) in r.groups.iter().zip(groups) {
            assert_eq!(g.name, w["name"].as_str().unwrap_or(""), "{name}");
            assert_eq!(g.n as u64, w["n"].as_u64().unwrap_or(0), "{name}");
            close(g.mean, num(w, "mean"), 1e-12, name);
            close(g.sd, num(w, "sd"), 1e-10, name);
            close(
                g.ci95[0],
                w["ci95"][0].as_f64().unwrap_or(f64::NAN),
                1e-10,
                name,
            );
            close(
                g.ci95[1],
                w["ci95"][1].as_f64().unwrap_or(f64::NAN),
                1e-10,
                name,
            );
            close(
                g.cv_percent.unwrap_or(f64::NAN),
                num(w, "cv_percent"),
                1e-10,
                name,
            );
        }
        let lev = r
            .levene
            .clone()
            .unwrap_or_else(|| panic!("{name}: Levene undefined"));
        close(lev.statistic, num(&e["levene"], "statistic"), 1e-9, name);
        close(lev.p, num(&e["levene"], "p"), 1e-8, name);
        let bf = r
            .brown_forsythe
            .clone()
            .unwrap_or_else(|| panic!("{name}: BF undefined"));
        close(
            bf.statistic,
            num(&e["brown_forsythe"], "statistic"),
            1e-9,
            name,
        );
        close(bf.p, num(&e["brown_forsythe"], "p"), 1e-8, name);

        let a = r
            .anova
            .clone()
            .unwrap_or_else(|| panic!("{name}: ANOVA undefined"));
        let ea = &e["anova"];
        close(a.f, num(ea, "f"), 1e-9, name);
        close(a.p, num(ea, "p"), 1e-7, name);
        close(a.df_between, num(ea, "df_between"), 0.0, name);
        close(a.df_within, num(ea, "df_within"), 0.0, name);
        close(a.ss_between, num(ea, "ss_between"), 1e-9, name);
        close(a.ss_within, num(ea, "ss_within"), 1e-9, name);
        close(a.ms_between, num(ea, "ms_between"), 1e-9, name);
        close(a.ms_within, num(ea, "ms_within"), 1e-9, name);

        let w = r
            .welch
            .clone()
            .unwrap_or_else(|| panic!("{name}: Welch undefined"));
        close(w.f, num(&e["welch"], "f"), 1e-9, name);
        close(w.df1, num(&e["welch"], "df1"), 1e-12, name);
        close(w.df2, num(&e["welch"], "df2"), 1e-9, name);
        close(w.p, num(&e["welch"], "p"), 1e-7, name);

        check_pairs(
            r.tukey.as_deref().unwrap_or(&[]),
            &e["tukey"],
            &format!("{name} Tukey"),
        );
        check_pairs(
            r.games_howell.as_deref().unwrap_or(&[]),
            &e["games_howell"],
            &format!("{name} Games–Howell"),
        );

        // Letters: a pair shares a letter exactly when Tukey does not separate it.
        let letters = r.letters.clone().unwrap_or_default();
        for c in r.tukey.as_deref().unwrap_or(&[]) {
            let (la, lb) = (&letters[&c.a], &letters[&c.b]);
            let share = la.chars().any(|ch| lb.contains(ch));
            assert_eq!(
                share,
                c.p >= 0.05,
                "{name}: {} {la} / {} {lb}, p {}",
                c.a,
                c.b,
                c.p
            );
        }
    }
    assert!(unequal >= 2, "need unequal-n data sets too");
}

#[test]
fn plant_growth_letters_match_the_textbook() {
    // R: TukeyHSD(aov(weight ~ group, PlantGrowth)) separates only trt1 and trt2
    // (p 0.012); the usual display is trt2 a, ctrl ab, trt1 b.
    let r = report_for("plantgrowth.csv", "group", "weight");
    let l = r.letters.unwrap_or_default();
    assert_eq!(l["trt2"], "a");
    assert_eq!(l["ctrl"], "ab");
    assert_eq!(l["trt1"], "b");
}
