//! End-to-end: `rigd stats` on the study's bench data (rig-stats' fixture, checked against the
//! study's Tables 11–13) and on bad input, through the built binary.

use crate::support::rigd::{rigd, temp_dir, workspace_file};
use std::path::Path;

use serde_json::Value;

/// A data file of rig-stats' fixtures (`daemon/stats/tests/fixtures`).
fn fixture(name: &str) -> String {
    workspace_file("daemon/stats/tests/fixtures")
        .join(name)
        .display()
        .to_string()
}

/// A CSV named `name` with `content` in `dir`.
fn scratch(dir: &Path, name: &str, content: &str) -> String {
    let path = dir.join(name);
    std::fs::write(&path, content).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    path.display().to_string()
}

fn stdout(out: &std::process::Output) -> String {
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn stderr(out: &std::process::Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn human_report_shows_table_14_anova_levene_and_tukey() {
    let out = rigd(&["stats", &fixture("bench-discharge-masses.csv")]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = stdout(&out);
    for needle in [
        "566.808",
        "20.565",
        "557.183–576.432",
        "3.628",
        "492.435",
        "484.184–500.686",
        "464.305",
        "454.954–473.656",
        "4.303",
        "148.54",
        "F(2, 57)",
        "W(2, 57) = 0.0850, p = 0.919",
        "59.584 to 89.161",
        "102.502",
        "28.130",
        "Welch",
        "Games–Howell",
    ] {
        assert!(text.contains(needle), "missing {needle:?} in\n{text}");
    }
    assert!(!text.contains("NaN"));
    // Letters column of Table 14.
    let letter_of = |name: &str| {
        text.lines()
            .find(|l| l.starts_with(name))
            .and_then(|l| l.split_whitespace().last())
            .map(str::to_string)
    };
    assert_eq!(letter_of("58.33Hz/1.2mm").as_deref(), Some("a"));
    assert_eq!(letter_of("29.17Hz/0.2mm").as_deref(), Some("b"));
    assert_eq!(letter_of("no-vibration").as_deref(), Some("c"));
}

/// The study's Tables 11, 12 and 13: collected mass (g) of replicates 1–20 of each treatment.
const STUDY_TABLES_11_TO_13: [(&str, [f64; 20]); 3] = [
    (
        "58.33Hz/1.2mm",
        [
            534.7, 561.9, 576.65, 581.2, 566.9, 575.2, 536.3, 573.5, 524.5, 574.4, 542.8, 572.5,
            535.3, 586.5, 588.6, 590.1, 589.7, 569.8, 578.7, 576.9,
        ],
    ),
    (
        "29.17Hz/0.2mm",
        [
            475.2, 510.3, 482.5, 505.7, 468.9, 520.1, 478.3, 509.9, 472.8, 515.5, 485.5, 499.2,
            466.5, 521.4, 489.9, 499.7, 472.2, 500.8, 481.1, 493.2,
        ],
    ),
    (
        "no-vibration",
        [
            492.3, 468.77, 429.13, 453.5, 473.2, 477.2, 483.2, 443.3, 424.3, 456.3, 468.2, 471.3,
            466.5, 477.4, 428.3, 465.3, 457.9, 478.2, 488.6, 483.2,
        ],
    ),
];

#[test]
fn fixture_is_the_studys_tables_11_to_13() {
    let text = std::fs::read_to_string(fixture("bench-discharge-masses.csv"))
        .unwrap_or_else(|e| panic!("bench-discharge-masses.csv: {e}"));
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("treatment,replicate,mass_g"));
    let rows: Vec<(String, u32, f64)> = lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            assert_eq!(f.len(), 3, "{l}");
            let n = f[1].parse().unwrap_or_else(|e| panic!("{l}: {e}"));
            let m = f[2].parse().unwrap_or_else(|e| panic!("{l}: {e}"));
            (f[0].to_string(), n, m)
        })
        .collect();
    let want: Vec<(String, u32, f64)> = STUDY_TABLES_11_TO_13
        .iter()
        .flat_map(|(t, masses)| {
            masses
                .iter()
                .zip(1..)
                .map(move |(&m, n)| (t.to_string(), n, m))
        })
        .collect();
    assert_eq!(rows, want);
    // and the tables typed here give the fixture's report, bit for bit
    let mut csv = String::from("treatment,replicate,mass_g\n");
    for (t, n, m) in &want {
        csv.push_str(&format!("{t},{n},{m}\n"));
    }
    let tmp = temp_dir("stats-tables");
    let typed = scratch(tmp.path(), "tables-11-13.csv", &csv);
    let a = rigd(&["stats", &typed, "--json"]);
    let b = rigd(&["stats", &fixture("bench-discharge-masses.csv"), "--json"]);
    assert!(a.status.success() && b.status.success(), "{}", stderr(&a));
    assert_eq!(stdout(&a), stdout(&b));
}

#[test]
fn json_report_has_the_documented_keys() {
    let out = rigd(&["stats", &fixture("bench-discharge-masses.csv"), "--json"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let v: Value = serde_json::from_str(&stdout(&out)).unwrap_or_else(|e| panic!("{e}"));
    let g = &v["groups"][0];
    assert_eq!(g["name"], "58.33Hz/1.2mm");
    assert_eq!(g["n"], 20);
    assert!((g["mean"].as_f64().unwrap_or(0.0) - 566.8075).abs() < 1e-9);
    assert!(g["sd"].is_f64() && g["cv_percent"].is_f64());
    assert_eq!(g["ci95"].as_array().map(Vec::len), Some(2));
    assert_eq!(v["levene"]["center"], "mean");
    assert!((v["levene"]["statistic"].as_f64().unwrap_or(0.0) - 0.0850).abs() < 5e-5);
    assert!(v["brown_forsythe"]["statistic"].is_f64() && v["brown_forsythe"]["p"].is_f64());
    for key in [
        "f",
        "df_between",
        "df_within",
        "p",
        "ss_between",
        "ss_within",
    ] {
        assert!(v["anova"][key].is_number(), "anova.{key}");
    }
    assert_eq!(v["anova"]["df_within"], 57.0);
    for key in ["f", "df1", "df2", "p"] {
        assert!(v["welch"][key].is_number(), "welch.{key}");
    }
    for list in ["tukey", "games_howell"] {
        let pairs = v[list].as_array().unwrap_or_else(|| panic!("{list}"));
        assert_eq!(pairs.len(), 3);
        for key in ["a", "b", "diff", "p", "lower", "upper"] {
            assert!(!pairs[0][key].is_null(), "{list}.{key}");
        }
    }
    assert_eq!(v["tukey"][0]["a"], "58.33Hz/1.2mm");
    assert_eq!(v["tukey"][0]["b"], "29.17Hz/0.2mm");
    assert_eq!(v["letters"]["no-vibration"], "c");
    assert_eq!(v["undefined"].as_array().map(Vec::len), Some(0));
}

#[test]
fn other_columns_are_chosen_with_group_and_value() {
    let file = fixture("warpbreaks-subset.csv");
    let out = rigd(&[
        "stats", &file, "--json", "--group", "tension", "--value", "breaks",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let v: Value = serde_json::from_str(&stdout(&out)).unwrap_or_else(|e| panic!("{e}"));
    let names: Vec<&str> = v["groups"]
        .as_array()
        .map(|g| g.iter().filter_map(|x| x["name"].as_str()).collect())
        .unwrap_or_default();
    assert_eq!(names, vec!["low, tension", "medium \"M\"", "high"]);
    let ns: Vec<u64> = v["groups"]
        .as_array()
        .map(|g| g.iter().filter_map(|x| x["n"].as_u64()).collect())
        .unwrap_or_default();
    assert_eq!(ns, vec![18, 9, 13]);
}

/// Runs `rigd stats` on `args` and returns its one-line error.
fn one_line_error(args: &[&str]) -> String {
    let out = rigd(args);
    assert!(!out.status.success(), "expected failure for {args:?}");
    assert_eq!(out.status.code(), Some(1), "{args:?}");
    let err = stderr(&out);
    assert!(!err.contains("panicked"), "{err}");
    assert_eq!(err.trim_end().lines().count(), 1, "one line: {err}");
    assert!(err.starts_with("rigd: "), "{err}");
    assert!(
        stdout(&out).is_empty(),
        "nothing on stdout: {}",
        stdout(&out)
    );
    err
}

#[test]
fn bad_input_gives_one_line_errors() {
    let tmp = temp_dir("stats-bad");
    let missing = tmp.path().join("does-not-exist.csv");
    let missing = missing.display().to_string();
    let e = one_line_error(&["stats", &missing]);
    assert!(e.contains(&missing) && e.contains("cannot read"), "{e}");

    let f = scratch(
        tmp.path(),
        "nocol.csv",
        "treatment,mass\na,1\na,2\nb,3\nb,4\n",
    );
    let e = one_line_error(&["stats", &f]);
    assert!(e.contains(&f) && e.contains("no column \"mass_g\""), "{e}");

    let f = scratch(
        tmp.path(),
        "nan.csv",
        "treatment,mass_g\na,1\na,2\nb,3\nb,heavy\n",
    );
    let e = one_line_error(&["stats", &f]);
    assert!(
        e.contains("line 5") && e.contains("\"mass_g\"") && e.contains("heavy"),
        "{e}"
    );

    let f = scratch(
        tmp.path(),
        "empty.csv",
        "treatment,mass_g\na,1\na,\nb,3\nb,4\n",
    );
    let e = one_line_error(&["stats", &f]);
    assert!(
        e.contains("line 3") && e.contains("\"mass_g\"") && e.contains("empty"),
        "{e}"
    );

    let f = scratch(tmp.path(), "small.csv", "treatment,mass_g\na,1\na,2\nb,3\n");
    let e = one_line_error(&["stats", &f]);
    assert!(e.contains("\"b\"") && e.contains("at least 2"), "{e}");

    let f = scratch(tmp.path(), "one.csv", "treatment,mass_g\na,1\na,2\na,3\n");
    let e = one_line_error(&["stats", &f]);
    assert!(e.contains("at least 2 groups"), "{e}");

    let f = scratch(tmp.path(), "ragged.csv", "treatment,mass_g\na,1\na\n");
    let e = one_line_error(&["stats", &f]);
    assert!(e.contains("line 3"), "{e}");
}

#[test]
fn constant_data_say_undefined_instead_of_nan() {
    let tmp = temp_dir("stats-const");
    let f = scratch(
        tmp.path(),
        "const.csv",
        "treatment,mass_g\na,5\na,5\nb,5\nb,5\n",
    );
    let out = rigd(&["stats", &f, "--json"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = stdout(&out);
    assert!(!text.contains("NaN") && !text.contains("inf"), "{text}");
    let v: Value = serde_json::from_str(&text).unwrap_or_else(|e| panic!("{e}"));
    assert!(v["anova"].is_null() && v["tukey"].is_null());
    let keys: Vec<&str> = v["undefined"]
        .as_array()
        .map(|u| u.iter().filter_map(|x| x["key"].as_str()).collect())
        .unwrap_or_default();
    assert!(
        keys.contains(&"anova") && keys.contains(&"welch"),
        "{keys:?}"
    );
    let out = rigd(&["stats", &f]);
    assert!(out.status.success());
    assert!(stdout(&out).contains("undefined"));
}
