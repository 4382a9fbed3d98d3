//! `rigd calibrate` as a user runs it. `fit` on the study's two published design tables
//! reproduces its Equations (8) and (9), Table 7's model and lack-of-fit F and p, and Table 8, to
//! their printed precision; `predict` at Table 9's points gives 33.22° and 15.05° and maps coded
//! to actual values through Table 2's levels (coded 0.356 rolling friction → 0.49); `optimize`
//! reaches 15.32° and writes a `[twin]` fragment that reads back; `design` makes the study's
//! constrained 17-run design; `run` simulates a design point by point, resumes, caches, and
//! refuses a results file of another design; `optimize` optimises fits that share factors
//! together (closed forms from the printed Equation (8)); `check` reports the virtual tests
//! against their targets; bad input gives one line and writes nothing;
//! `photo` measures drawn piles of known angle (PNG and JPEG) and a rendered image of the
//! engine's own pile; `tilt` measures synthetic tilting-plate captures.

use std::path::Path;

use serde_json::Value;

use crate::support::rigd::{rigd, temp_dir, text, workspace_file};

fn ok(args: &[&str]) -> String {
    let o = rigd(args);
    assert!(
        o.status.success(),
        "rigd {args:?} failed: {}{}",
        text(&o.stdout),
        text(&o.stderr)
    );
    text(&o.stdout)
}

/// The one-line error of a failing command (exit 1).
fn fails(args: &[&str]) -> String {
    let o = rigd(args);
    assert_eq!(
        o.status.code(),
        Some(1),
        "rigd {args:?}: {}",
        text(&o.stdout)
    );
    let e = text(&o.stderr);
    assert_eq!(e.trim_end().lines().count(), 1, "one line: {e}");
    assert!(e.starts_with("rigd: "), "{e}");
    e
}

/// The study's tables and the designs of Table 2, kept with rig-stats' tests.
fn fixture(name: &str) -> String {
    workspace_file("daemon/stats/tests/fixtures/rsm")
        .join(name)
        .display()
        .to_string()
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// `value` agrees with the printed figure to its precision.
fn printed(value: f64, printed: &str, what: &str) {
    let decimals = printed.split('.').nth(1).map_or(0, str::len) as i32;
    let expect: f64 = printed.parse().unwrap();
    assert!(
        (value - expect).abs() <= 0.5 * 10f64.powi(-decimals) * (1.0 + 1e-9),
        "{what}: {value} does not round to the printed {printed}"
    );
}

fn fit_json(file: &str) -> Value {
    serde_json::from_str(&ok(&["calibrate", "fit", &fixture(file), "--json"])).unwrap()
}

fn num(v: &Value, path: &[&str]) -> f64 {
    let mut x = v;
    for p in path {
        x = &x[*p];
    }
    x.as_f64()
        .unwrap_or_else(|| panic!("{path:?} is not a number: {x}"))
}

/// A key=value line of the text output.
fn value_of(out: &str, key: &str) -> f64 {
    let line = out
        .lines()
        .find(|l| l.starts_with(&format!("{key}=")))
        .unwrap_or_else(|| panic!("no {key}= in {out}"));
    line[key.len() + 1..]
        .split_whitespace()
        .next()
        .unwrap()
        .parse()
        .unwrap()
}

#[test]
fn fit_reproduces_the_studys_equations_and_tables() {
    let cases = [
        (
            "rsm-angle-of-repose.csv",
            ["x1", "x2", "x3"],
            // Equation (8). Table 5 prints the responses to 0.1° and Design-Expert fitted the
            // unrounded ones: from the table, x1*x2 and x2*x3 fall on the rounding point
            // (−1.2250, 3.6750: printed −1.23, 3.67) and x2² is −3.3345 (printed −3.34), so
            // the printed equation holds to half a unit plus 0.001 (0.006)
            0.006,
            vec![
                ("intercept", "41.38"),
                ("x1", "-1.46"),
                ("x2", "9.06"),
                ("x3", "7.02"),
                ("x1*x2", "-1.23"),
                ("x1*x3", "-0.70"),
                ("x2*x3", "3.67"),
                ("x1^2", "-1.99"),
                ("x2^2", "-3.34"),
                ("x3^2", "-2.84"),
            ],
            // Table 7: model F, p; lack of fit F, p. Table 8: R², adj, SD, CV, SW p, max |r|
            [
                "14.20", "0.001", "3.57", "0.2333", "0.9481", "0.8813", "4.07", "11.70", "0.609",
                "1.99",
            ],
        ),
        (
            "rsm-sliding-angle.csv",
            ["x4", "x5", "x6"],
            // Equation (9) to its printed precision
            0.0005,
            vec![
                ("intercept", "11.272"),
                ("x4", "-0.108"),
                ("x5", "4.683"),
                ("x6", "0.269"),
                ("x4*x5", "0.901"),
                ("x4*x6", "0.029"),
                ("x5*x6", "1.046"),
                ("x4^2", "1.027"),
                ("x5^2", "1.656"),
                ("x6^2", "1.596"),
            ],
            [
                "14.83", "0.0009", "0.345", "0.8543", "0.9502", "0.8861", "1.65", "11.21", "0.973",
                "1.71",
            ],
        ),
    ];
    for (file, labels, eq_tolerance, eq, table) in cases {
        let j = fit_json(file);
        assert_eq!(j["n"], 17);
        let got: Vec<&str> = j["factors"]
            .as_array()
            .unwrap()
            .iter()
            .map(|f| f["label"].as_str().unwrap())
            .collect();
        assert_eq!(got, labels);
        assert_eq!(j["coefficients"].as_object().unwrap().len(), 10);
        for (term, p) in eq {
            let b = num(&j, &["coefficients", term]);
            let expect: f64 = p.parse().unwrap();
            assert!(
                (b - expect).abs() <= eq_tolerance * (1.0 + 1e-9),
                "{file} {term}: {b} vs the printed {p}"
            );
        }
        let got = [
            num(&j, &["anova", "model", "f"]),
            num(&j, &["anova", "model", "p"]),
            num(&j, &["lack_of_fit", "f"]),
            num(&j, &["lack_of_fit", "p"]),
            num(&j, &["r2"]),
            num(&j, &["adj_r2"]),
            num(&j, &["residual_sd"]),
            num(&j, &["cv_percent"]),
            num(&j, &["shapiro_wilk_p"]),
            num(&j, &["max_abs_studentized_residual"]),
        ];
        for (k, (g, p)) in got.iter().zip(table).enumerate() {
            printed(*g, p, &format!("{file} figure #{k}"));
        }
        assert_eq!(j["lack_of_fit"]["df"], 5);
        assert_eq!(j["pure_error"]["df"], 2);
        assert_eq!(j["anova"]["model"]["df"], 9);
        for key in ["pred_r2", "mean"] {
            assert!(j[key].is_number(), "{key}");
        }
        // the text form prints the coded equation and the ANOVA
        let t = ok(&["calibrate", "fit", &fixture(file)]);
        assert!(t.contains("lack of fit") && t.contains("pure error"), "{t}");
        printed(value_of(&t, "r2"), table[4], "text r2");
    }
    let t = ok(&["calibrate", "fit", &fixture("rsm-angle-of-repose.csv")]);
    assert!(
        t.contains("angle_of_repose_deg = 41.378 - 1.456 x1 + 9.062 x2 + 7.021 x3"),
        "{t}"
    );
}

#[test]
fn predict_at_table_9_and_coded_to_actual_through_table_2() {
    let out = ok(&[
        "calibrate",
        "predict",
        &fixture("rsm-sliding-angle.csv"),
        "--at",
        "x4=-0.389,x5=0.552,x6=0.445",
    ]);
    printed(
        value_of(&out, "sliding_angle_deg"),
        "15.05",
        "Eq. (9) at Table 9",
    );
    // a fit's JSON is read as well as a results file
    let scratch = temp_dir("calibrate-predict");
    let dir = scratch.path();
    let fit = dir.join("repose.json");
    std::fs::write(
        &fit,
        ok(&[
            "calibrate",
            "fit",
            &fixture("study-repose-design.csv"),
            "--json",
        ]),
    )
    .unwrap();
    let out = ok(&[
        "calibrate",
        "predict",
        s(&fit),
        "--at",
        "x1=0.660,x2=0.356,x3=-0.858",
    ]);
    printed(
        value_of(&out, "angle_of_repose_deg"),
        "33.22",
        "Eq. (8) at Table 9",
    );
    // Table 2's levels: coded 0.356 is rolling friction 0.39 + 0.356 × 0.27 = 0.486 → 0.49
    let line = out.lines().find(|l| l.starts_with("x2=")).unwrap();
    let rf: f64 = line
        .split("particle_particle.rolling_friction=")
        .nth(1)
        .unwrap()
        .parse()
        .unwrap();
    printed(rf, "0.49", "Table 9 rolling friction");
    // and by actual values: the same point
    let out2 = ok(&[
        "calibrate",
        "predict",
        s(&fit),
        "--at",
        &format!("x1=0.660,particle_particle.rolling_friction={rf},x3=-0.858"),
    ]);
    assert!(
        (value_of(&out2, "angle_of_repose_deg") - value_of(&out, "angle_of_repose_deg")).abs()
            < 1e-4
    );
    // the sliding test's Table 9 values: −0.389 → 0.24, 0.552 → 0.21, 0.445 → 0.57
    let out = ok(&[
        "calibrate",
        "predict",
        &fixture("study-sliding-design.csv"),
        "--at",
        "x4=-0.389,x5=0.552,x6=0.445",
    ]);
    for (label, name, expect) in [
        ("x4", "particle_wall.restitution", "0.24"),
        ("x5", "particle_wall.rolling_friction", "0.21"),
        ("x6", "particle_wall.static_friction", "0.57"),
    ] {
        let line = out
            .lines()
            .find(|l| l.starts_with(&format!("{label}=")))
            .unwrap();
        let v: f64 = line
            .split(&format!("{name}="))
            .nth(1)
            .unwrap()
            .parse()
            .unwrap();
        printed(v, expect, name);
    }
    // unknown factors and values outside the levels are named
    let e = fails(&["calibrate", "predict", s(&fit), "--at", "x9=1"]);
    assert!(
        e.contains("x9") && e.contains("x1 (particle_particle.restitution)"),
        "{e}"
    );
    let e = fails(&[
        "calibrate",
        "predict",
        s(&fit),
        "--at",
        "x1=0,x2=0,particle_particle.static_friction=2",
    ]);
    assert!(e.contains("outside the design's levels"), "{e}");
}

#[test]
fn optimize_reaches_the_targets_and_writes_a_twin_fragment() {
    let scratch = temp_dir("calibrate-optimize");
    let dir = scratch.path();
    let out_toml = dir.join("calibrated.toml");
    let out = ok(&[
        "calibrate",
        "optimize",
        "--fit",
        &fixture("study-repose-design.csv"),
        "--target",
        "33.23",
        "--fit",
        &fixture("study-sliding-design.csv"),
        "--target",
        "15.32",
        "--out",
        s(&out_toml),
    ]);
    printed(
        value_of(&out, "predicted angle_of_repose_deg"),
        "33.230",
        "repose optimum",
    );
    printed(
        value_of(&out, "predicted sliding_angle_deg"),
        "15.320",
        "sliding optimum",
    );
    // two groups (no shared factor), each at desirability 1
    let ds: Vec<f64> = out
        .lines()
        .filter(|l| l.starts_with("desirability="))
        .map(|l| l["desirability=".len()..].parse().unwrap())
        .collect();
    assert_eq!(ds.len(), 2, "{out}");
    assert!(ds.iter().all(|d| *d > 0.9999), "{out}");
    // the fragment reads back as a [twin] with the six calibrated keys in the design's range
    let text = std::fs::read_to_string(&out_toml).unwrap();
    let cfg = rig_config::twin::TwinConfig::from_toml_str(&text, "calibrated.toml").unwrap();
    for key in [
        "particle_particle.restitution",
        "particle_particle.rolling_friction",
        "particle_particle.static_friction",
    ] {
        let v = cfg.get(key).unwrap();
        assert!(text.contains(key.split('.').nth(1).unwrap()), "{text}");
        assert!((0.01..=0.99).contains(&v), "{key} = {v}");
    }
    // and `predict` there gives the target back
    let coded: Vec<String> = out
        .lines()
        .filter(|l| {
            l.starts_with("coded x1_") || l.starts_with("coded x2_") || l.starts_with("coded x3_")
        })
        .map(|l| {
            let kv = l["coded ".len()..].split_whitespace().next().unwrap();
            let (k, v) = kv.split_once('=').unwrap();
            format!("{}={v}", k.split('_').next().unwrap())
        })
        .collect();
    assert_eq!(coded.len(), 3, "{out}");
    let p = ok(&[
        "calibrate",
        "predict",
        &fixture("study-repose-design.csv"),
        "--at",
        &coded.join(","),
    ]);
    assert!(
        (value_of(&p, "angle_of_repose_deg") - 33.23).abs() < 2e-3,
        "{p}"
    );
    // an unreachable target names the nearest reachable value and writes nothing
    let none = dir.join("none.toml");
    let e = fails(&[
        "calibrate",
        "optimize",
        "--fit",
        &fixture("rsm-sliding-angle.csv"),
        "--target",
        "40",
        "--out",
        s(&none),
    ]);
    assert!(e.contains("nearest reachable value"), "{e}");
    assert!(!none.exists());
    // the study's own files have no actual values: no [twin] to write
    let e = fails(&[
        "calibrate",
        "optimize",
        "--fit",
        &fixture("rsm-sliding-angle.csv"),
        "--target",
        "15.32",
        "--out",
        s(&none),
    ]);
    assert!(e.contains("no actual values"), "{e}");
    assert!(!none.exists());
}

/// Equation (8) as the study printed it, at a coded point.
fn equation_8(x: [f64; 3]) -> f64 {
    let [a, b, c] = x;
    41.38 - 1.46 * a + 9.06 * b + 7.02 * c - 1.23 * a * b - 0.70 * a * c + 3.67 * b * c
        - 1.99 * a * a
        - 3.34 * b * b
        - 2.84 * c * c
}

/// The `desirability=` lines of an `optimize` output.
fn desirabilities(out: &str) -> Vec<f64> {
    out.lines()
        .filter(|l| l.starts_with("desirability="))
        .map(|l| l["desirability=".len()..].parse().unwrap())
        .collect()
}

#[test]
fn optimize_fits_that_share_factors_together() {
    let repose = fixture("study-repose-design.csv");
    let opt = |targets: [&str; 2], second: &str| {
        ok(&[
            "calibrate",
            "optimize",
            "--fit",
            &repose,
            "--target",
            targets[0],
            "--fit",
            second,
            "--target",
            targets[1],
        ])
    };
    // one surface twice, one target: one group, met
    let out = opt(["33.23", "33.23"], &repose);
    let d = desirabilities(&out);
    assert_eq!(d.len(), 1, "one group: {out}");
    assert!(d[0] > 0.9999, "{out}");
    // two targets 30° and 36° on one surface cannot both be met. Between them
    // d1 = (U − y)/(U − 30) and d2 = (y − L)/(36 − L) with [L, U] the surface's range over the
    // cube, so D² = (U − y)(y − L)/((U − 30)(36 − L)) is largest at y = (L + U)/2. L and U from
    // the printed Equation (8) on a 41³ grid of the cube
    let grid: Vec<f64> = (0..=40).map(|i| -1.0 + i as f64 / 20.0).collect();
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for &a in &grid {
        for &b in &grid {
            for &c in &grid {
                let y = equation_8([a, b, c]);
                lo = lo.min(y);
                hi = hi.max(y);
            }
        }
    }
    let y_best = (0.5 * (lo + hi)).clamp(30.0, 36.0);
    let d_best = ((hi - y_best) * (y_best - lo) / ((hi - 30.0) * (36.0 - lo))).sqrt();
    let out = opt(["30", "36"], &repose);
    let d = desirabilities(&out);
    assert_eq!(d.len(), 1, "one group: {out}");
    assert!(
        (d[0] - d_best).abs() < 0.01,
        "D {} vs {d_best:.4}: {out}",
        d[0]
    );
    let predicted: Vec<f64> = out
        .lines()
        .filter(|l| l.starts_with("predicted angle_of_repose_deg="))
        .map(|l| {
            l["predicted angle_of_repose_deg=".len()..]
                .split_whitespace()
                .next()
                .unwrap()
                .parse()
                .unwrap()
        })
        .collect();
    assert_eq!(predicted.len(), 2, "{out}");
    assert!(
        predicted.iter().all(|y| (y - y_best).abs() < 0.1),
        "{predicted:?} vs {y_best:.3}: {out}"
    );
    // a shared column with other levels has no one setting for a coded value
    let scratch = temp_dir("calibrate-shared");
    let dir = scratch.path();
    let text = std::fs::read_to_string(&repose).unwrap();
    let mut shifted = String::new();
    for (i, line) in text.lines().enumerate() {
        let mut c: Vec<String> = line.split(',').map(String::from).collect();
        if i > 0 {
            c[2] = format!("{:.4}", c[2].parse::<f64>().unwrap() + 0.01);
        }
        shifted.push_str(&c.join(","));
        shifted.push('\n');
    }
    let other = dir.join("shifted.csv");
    std::fs::write(&other, shifted).unwrap();
    let e = fails(&[
        "calibrate",
        "optimize",
        "--fit",
        &repose,
        "--target",
        "33.23",
        "--fit",
        s(&other),
        "--target",
        "33.23",
    ]);
    assert!(
        e.contains("x1_particle_particle.restitution") && e.contains("different levels"),
        "{e}"
    );
    // one [twin] key under two columns is optimised apart: --out refuses to write it twice
    let renamed = dir.join("renamed.csv");
    std::fs::write(
        &renamed,
        text.replacen("x1_", "x7_", 1)
            .replacen("x2_", "x8_", 1)
            .replacen("x3_", "x9_", 1),
    )
    .unwrap();
    let toml = dir.join("twice.toml");
    let e = fails(&[
        "calibrate",
        "optimize",
        "--fit",
        &repose,
        "--target",
        "33.23",
        "--fit",
        s(&renamed),
        "--target",
        "30",
        "--out",
        s(&toml),
    ]);
    assert!(
        e.contains("particle_particle.restitution") && e.contains("x7_"),
        "{e}"
    );
    assert!(!toml.exists());
}

/// Equation (9) as the study printed it, at a coded point.
fn equation_9(x: [f64; 3]) -> f64 {
    let [a, b, c] = x;
    11.272 - 0.108 * a
        + 4.683 * b
        + 0.269 * c
        + 0.901 * a * b
        + 0.029 * a * c
        + 1.046 * b * c
        + 1.027 * a * a
        + 1.656 * b * b
        + 1.596 * c * c
}

/// The largest value of `f` on a 41³ grid of the box ±`h`.
fn grid_max(f: fn([f64; 3]) -> f64, h: f64) -> f64 {
    let g: Vec<f64> = (0..=40).map(|i| h * (-1.0 + i as f64 / 20.0)).collect();
    let mut m = f64::NEG_INFINITY;
    for &a in &g {
        for &b in &g {
            for &c in &g {
                m = m.max(f([a, b, c]));
            }
        }
    }
    m
}

/// `--bounds axial` searches out to the axial points: a target between the largest sliding angle
/// of Equation (9) over the cube and over ±α is refused in the cube and met outside it.
#[test]
fn optimize_axial_region_reaches_past_the_cube() {
    let (cube, axial) = (grid_max(equation_9, 1.0), grid_max(equation_9, 1.682));
    assert!(axial > cube + 5.0, "{cube} {axial}");
    let target = format!("{:.2}", 0.5 * (cube + axial));
    let file = fixture("rsm-sliding-angle.csv");
    let e = fails(&["calibrate", "optimize", "--fit", &file, "--target", &target]);
    assert!(
        e.contains("cube") && e.contains("nearest reachable value"),
        "{e}"
    );
    // the nearest reachable value is the cube's largest, within the grid's and the fit's rounding
    let nearest: f64 = e
        .rsplit("nearest reachable value is ")
        .next()
        .unwrap()
        .trim()
        .parse()
        .unwrap();
    assert!((nearest - cube).abs() < 0.05, "{nearest} vs {cube:.3}: {e}");
    let out = ok(&[
        "calibrate",
        "optimize",
        "--fit",
        &file,
        "--target",
        &target,
        "--bounds",
        "axial",
    ]);
    assert!(desirabilities(&out)[0] > 0.9999, "{out}");
    let coded: Vec<f64> = out
        .lines()
        .filter(|l| l.starts_with("coded "))
        .map(|l| {
            l.split('=')
                .nth(1)
                .unwrap()
                .split_whitespace()
                .next()
                .unwrap()
                .parse()
                .unwrap()
        })
        .collect();
    assert_eq!(coded.len(), 3, "{out}");
    assert!(
        coded.iter().any(|c| c.abs() > 1.0),
        "outside the cube: {out}"
    );
    assert!(coded.iter().all(|c| c.abs() <= 1.682 + 1e-9), "{out}");
}

/// `--response` picks the response column; without it the last column is the response.
#[test]
fn fit_response_column_by_name() {
    let scratch = temp_dir("calibrate-response");
    let dir = scratch.path();
    let text = std::fs::read_to_string(fixture("rsm-sliding-angle.csv")).unwrap();
    let mut with_extra = String::new();
    for (i, line) in text.lines().enumerate() {
        let extra = if i == 0 {
            "plate_mass_g".to_string()
        } else {
            format!("{}", 100 + i * i % 7)
        };
        with_extra.push_str(&format!("{line},{extra}\n"));
    }
    let f = dir.join("extra.csv");
    std::fs::write(&f, with_extra).unwrap();
    let j: Value = serde_json::from_str(&ok(&[
        "calibrate",
        "fit",
        s(&f),
        "--response",
        "sliding_angle_deg",
        "--json",
    ]))
    .unwrap();
    // Table 8's sliding R² and residual SD
    printed(num(&j, &["r2"]), "0.9502", "r2 by --response");
    printed(
        num(&j, &["residual_sd"]),
        "1.65",
        "residual SD by --response",
    );
    let t = ok(&["calibrate", "fit", s(&f)]);
    assert!(t.contains("plate_mass_g"), "the last column: {t}");
    let e = fails(&["calibrate", "fit", s(&f), "--response", "angle"]);
    assert!(e.contains("angle") && e.contains("extra.csv"), "{e}");
}

#[test]
fn design_makes_the_studys_constrained_seventeen_runs() {
    let scratch = temp_dir("calibrate-design");
    let dir = scratch.path();
    let d = dir.join("design.csv");
    ok(&[
        "calibrate",
        "design",
        "--factors",
        "particle_wall.restitution=0.15:0.45,particle_wall.rolling_friction=0.05:0.25,particle_wall.static_friction=0.35:0.65",
        "--clamp",
        "particle_wall.rolling_friction=0.01",
        "--first-index",
        "4",
        "--seed",
        "3",
        "--out",
        s(&d),
    ]);
    let text = std::fs::read_to_string(&d).unwrap();
    let mut lines = text.lines();
    assert_eq!(
        lines.next().unwrap(),
        "run,x4_particle_wall.restitution,particle_wall.restitution,x5_particle_wall.rolling_friction,particle_wall.rolling_friction,x6_particle_wall.static_friction,particle_wall.static_friction"
    );
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|c| c.parse().unwrap()).collect())
        .collect();
    assert_eq!(rows.len(), 17);
    // Table 2's sliding levels: 0.05 0.15 0.30 0.45 0.55 / 0.01 0.05 0.15 0.25 0.32 / 0.25 0.35
    // 0.50 0.65 0.75 (printed to 0.01)
    let table2 = [
        [0.05, 0.15, 0.30, 0.45, 0.55],
        [0.01, 0.05, 0.15, 0.25, 0.32],
        [0.25, 0.35, 0.50, 0.65, 0.75],
    ];
    let codes = [-1.682, -1.0, 0.0, 1.0, 1.682];
    for r in &rows {
        for f in 0..3 {
            let k = codes
                .iter()
                .position(|c| (c - r[1 + 2 * f]).abs() < 1e-9)
                .unwrap();
            printed(
                r[2 + 2 * f],
                &format!("{:.2}", table2[f][k]),
                "Table 2 level",
            );
        }
    }
    assert_eq!(
        rows.iter()
            .filter(|r| r[1] == 0.0 && r[3] == 0.0 && r[5] == 0.0)
            .count(),
        3
    );
    // --alpha: the axial points at ±1.5 half-ranges from the centre, 0.5 ± 1.5 × 0.1
    let a = dir.join("alpha.csv");
    ok(&[
        "calibrate",
        "design",
        "--factors",
        "particle_wall.static_friction=0.4:0.6",
        "--alpha",
        "1.5",
        "--centre-points",
        "1",
        "--out",
        s(&a),
    ]);
    let mut got: Vec<(f64, f64)> = std::fs::read_to_string(&a)
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| {
            let c: Vec<f64> = l.split(',').map(|c| c.parse().unwrap()).collect();
            (c[1], c[2])
        })
        .collect();
    got.sort_by(|p, q| p.0.total_cmp(&q.0));
    let want = [
        (-1.5, 0.35),
        (-1.0, 0.4),
        (0.0, 0.5),
        (1.0, 0.6),
        (1.5, 0.65),
    ];
    assert_eq!(got.len(), want.len(), "{got:?}");
    for (g, w) in got.iter().zip(want) {
        assert!(
            (g.0 - w.0).abs() < 1e-12 && (g.1 - w.1).abs() < 1e-9,
            "{got:?}"
        );
    }
    // unknown factor names and settings outside the schema: nothing written
    let bad = dir.join("bad.csv");
    let e = fails(&[
        "calibrate",
        "design",
        "--factors",
        "particle_wall.friction=0.1:0.2",
        "--out",
        s(&bad),
    ]);
    assert!(
        e.contains("particle_wall.friction") && e.contains("known keys"),
        "{e}"
    );
    let e = fails(&[
        "calibrate",
        "design",
        "--factors",
        "particle_wall.restitution=0.5:0.9",
        "--out",
        s(&bad),
    ]);
    assert!(
        e.contains("twin.particle_wall.restitution") && e.contains("run"),
        "{e}"
    );
    assert!(!bad.exists());
}

#[test]
fn fit_bad_input_is_one_line_and_missing_replicates_are_reported() {
    let scratch = temp_dir("calibrate-fitbad");
    let dir = scratch.path();
    let full = std::fs::read_to_string(fixture("rsm-angle-of-repose.csv")).unwrap();
    let lines: Vec<&str> = full.lines().collect();
    // fewer runs than terms + 1
    let few = dir.join("few.csv");
    std::fs::write(&few, lines[..11].join("\n")).unwrap();
    let e = fails(&["calibrate", "fit", s(&few)]);
    assert!(
        e.contains("10 runs are too few") && e.contains("few.csv"),
        "{e}"
    );
    // no replicated points: the fit goes on and says lack of fit is not testable
    let norep = dir.join("norep.csv");
    std::fs::write(&norep, lines[..16].join("\n")).unwrap();
    let t = ok(&["calibrate", "fit", s(&norep)]);
    assert!(
        t.contains("lack of fit not testable: no replicated points"),
        "{t}"
    );
    let j: Value = serde_json::from_str(&ok(&["calibrate", "fit", s(&norep), "--json"])).unwrap();
    assert!(
        j["lack_of_fit"].is_null() && j["lack_of_fit_note"].is_string(),
        "{j}"
    );
    // a singular design: x3 a copy of x1 everywhere
    let sing = dir.join("singular.csv");
    let mut text = String::from(lines[0]);
    for l in &lines[1..] {
        let c: Vec<&str> = l.split(',').collect();
        text.push_str(&format!("\n{},{},{},{},{}", c[0], c[1], c[2], c[1], c[4]));
    }
    std::fs::write(&sing, text).unwrap();
    let e = fails(&["calibrate", "fit", s(&sing)]);
    assert!(e.contains("singular") && e.contains("x3"), "{e}");
    // a cell that is not a number names file, line and column
    let cell = dir.join("cell.csv");
    std::fs::write(&cell, full.replace("39.3", "n/a")).unwrap();
    let e = fails(&["calibrate", "fit", s(&cell)]);
    assert!(
        e.contains("cell.csv:16") && e.contains("angle_of_repose_deg"),
        "{e}"
    );
    let e = fails(&["calibrate", "fit", s(&dir.join("missing.csv"))]);
    assert!(e.contains("missing.csv"), "{e}");
}

/// A one-factor design of the CI sliding test (5 runs): `run` simulates, resumes, caches.
#[test]
fn run_simulates_resumes_caches_and_refuses_another_design() {
    let scratch = temp_dir("calibrate-run");
    let dir = scratch.path();
    let design = dir.join("design.csv");
    ok(&[
        "calibrate",
        "design",
        "--factors",
        "particle_wall.static_friction=0.3:0.7",
        "--centre-points",
        "1",
        "--out",
        s(&design),
    ]);
    let cache = dir.join("cache");
    let results = dir.join("results.csv");
    let base = [
        "calibrate",
        "run",
        s(&design),
        "--test",
        "sliding",
        "--size",
        "ci",
        "--threads",
        "2",
        "--cache",
        s(&cache),
        "--out",
    ];
    let mut args = base.to_vec();
    args.push(s(&results));
    let out = ok(&args);
    assert!(out.contains("0 done, 5 to run"), "{out}");
    let first = std::fs::read_to_string(&results).unwrap();
    let rows: Vec<&str> = first.lines().collect();
    assert_eq!(rows.len(), 6, "{first}");
    assert!(rows[0].ends_with(",sliding_angle_deg"), "{first}");
    // more static friction, a later slide: the run with coded +1.682 slides after −1.682
    let angle_at = |coded: &str| -> f64 {
        rows[1..]
            .iter()
            .find(|r| r.split(',').nth(1) == Some(coded))
            .unwrap()
            .rsplit(',')
            .next()
            .unwrap()
            .parse()
            .unwrap()
    };
    assert!(angle_at("1.682") > angle_at("-1.682") + 2.0, "{first}");
    // a rerun of a finished file runs nothing
    let out = ok(&args);
    assert!(out.contains("5 done, 0 to run"), "{out}");
    // a file cut after two runs (as a kill leaves it) is continued, and the cache serves the rest
    std::fs::write(&results, rows[..3].join("\n") + "\n").unwrap();
    let out = ok(&args);
    assert!(
        out.contains("2 done, 3 to run") && out.contains("(cached)"),
        "{out}"
    );
    assert_eq!(std::fs::read_to_string(&results).unwrap(), first);
    // without the cache, the same numbers again: the engine is deterministic
    let fresh = dir.join("fresh.csv");
    let mut no_cache: Vec<&str> = base[..base.len() - 3].to_vec();
    no_cache.extend(["--no-cache", "--out", s(&fresh)]);
    let _ = ok(&no_cache);
    assert_eq!(std::fs::read_to_string(&fresh).unwrap(), first);
    // a results file of another design is refused and left as it was
    let other = dir.join("other.csv");
    ok(&[
        "calibrate",
        "design",
        "--factors",
        "particle_wall.static_friction=0.2:0.7",
        "--centre-points",
        "1",
        "--out",
        s(&other),
    ]);
    let mut a2 = base.to_vec();
    a2[2] = s(&other);
    a2.push(s(&results));
    let e = fails(&a2);
    assert!(
        e.contains("another design") && e.contains("results.csv"),
        "{e}"
    );
    assert_eq!(std::fs::read_to_string(&results).unwrap(), first);
    // a design whose names are not [twin] keys
    let bad = dir.join("bad.csv");
    std::fs::write(&bad, "run,x1_friction,friction\n1,0,0.5\n").unwrap();
    let mut a3 = base.to_vec();
    a3[2] = s(&bad);
    let nowhere = dir.join("nowhere.csv");
    a3.push(s(&nowhere));
    let e = fails(&a3);
    assert!(
        e.contains("\"friction\"") && e.contains("x1_friction"),
        "{e}"
    );
    assert!(!nowhere.exists());
    // the fit of this one-factor design has 3 terms and 5 runs: fitted, lack of fit testable
    // only with the replicate — here none, so it says so
    let t = ok(&["calibrate", "fit", s(&results)]);
    assert!(t.contains("lack of fit not testable"), "{t}");
}

/// `check` at CI's size on the tilting plate: the default `[twin]` within the band measured over
/// seeds (sim-twin's calibration tests: 13.80° ± 3 × 0.18°), a `[twin]` with a slippery plate
/// slides earlier, and the report's mean and relative difference are those of its own lines.
#[test]
fn check_reports_the_virtual_tests_against_the_targets() {
    let scratch = temp_dir("calibrate-check");
    let dir = scratch.path();
    let seeds = |out: &str| -> Vec<f64> {
        out.lines()
            .filter(|l| l.starts_with("sliding seed "))
            .map(|l| l.rsplit('=').next().unwrap().parse().unwrap())
            .collect()
    };
    let out = ok(&[
        "calibrate",
        "check",
        "--size",
        "ci",
        "--tests",
        "sliding",
        "--seeds",
        "2",
        "--threads",
        "2",
    ]);
    let v = seeds(&out);
    assert_eq!(v.len(), 2, "{out}");
    for a in &v {
        assert!((a - 13.80).abs() <= 3.0 * 0.18, "{a}: {out}");
    }
    let mean = 0.5 * (v[0] + v[1]);
    let rel = 100.0 * (mean - 15.32) / 15.32;
    let line = out
        .lines()
        .find(|l| l.starts_with("sliding_angle_deg: simulated"))
        .unwrap();
    // the seeds' lines are rounded to 0.001°: the summary agrees with them to that
    let after = |key: &str| -> f64 {
        line.split(key)
            .nth(1)
            .unwrap()
            .split_whitespace()
            .next()
            .unwrap()
            .parse()
            .unwrap()
    };
    assert!((after("simulated ") - mean).abs() <= 0.006, "{line}");
    assert!(
        (after("relative difference ") - rel).abs() <= 0.006 + 0.01,
        "{line}"
    );
    // |rel| against the study's 3.98 %
    let verdict = if rel.abs() <= 3.98 {
        "within"
    } else {
        "outside"
    };
    assert!(line.contains(verdict), "{line}");
    // a slippery plate (urea-PP static friction 0.1) from a rig file's [twin]
    let rig = dir.join("rig.toml");
    std::fs::write(&rig, "[twin.particle_wall]\nstatic_friction = 0.1\n").unwrap();
    let out = ok(&[
        "calibrate",
        "check",
        "--rig-config",
        s(&rig),
        "--size",
        "ci",
        "--tests",
        "sliding",
        "--seeds",
        "1",
        "--targets",
        "9",
    ]);
    let low = seeds(&out);
    assert_eq!(low.len(), 1, "{out}");
    assert!(low[0] < v[0].min(v[1]) - 3.0, "{low:?} vs {v:?}");
    assert!(out.contains("target 9.00"), "{out}");
    let e = fails(&[
        "calibrate",
        "check",
        "--tests",
        "sliding",
        "--targets",
        "1,2",
    ]);
    assert!(e.contains("--targets"), "{e}");
}

/// Draw a pile of `left` and `right` flank angles, dark grains on a light, noisy background.
fn drawn_pile(w: u32, h: u32, left_deg: f64, right_deg: f64) -> image::GrayImage {
    let (cx, base) = (w as f64 * 0.5, h as f64 * 0.85);
    let height = 0.5 * h as f64;
    let (tl, tr) = (left_deg.to_radians().tan(), right_deg.to_radians().tan());
    let mut rng = rig_config::rng::SplitMix64::new(11);
    image::GrayImage::from_fn(w, h, |x, y| {
        let (xf, yf) = (x as f64 + 0.5, y as f64 + 0.5);
        let z = base - yf;
        let d = xf - cx;
        let top = if d < 0.0 {
            height + d * tl
        } else {
            height - d * tr
        };
        let inside = z >= 0.0 && z <= top.min(height);
        let v = if inside { 60.0 } else { 200.0 } + 12.0 * rng.normal();
        image::Luma([v.clamp(0.0, 255.0) as u8])
    })
}

#[test]
fn photo_measures_drawn_piles_of_known_angle() {
    let scratch = temp_dir("calibrate-photo");
    let dir = scratch.path();
    for (k, (l, r)) in [(33.23, 33.23), (28.0, 36.0), (40.0, 40.0)]
        .iter()
        .enumerate()
    {
        let img = drawn_pile(800, 600, *l, *r);
        let png = dir.join(format!("pile{k}.png"));
        img.save(&png).unwrap();
        let jpg = dir.join(format!("pile{k}.jpg"));
        img.save(&jpg).unwrap();
        for f in [&png, &jpg] {
            let out = ok(&["calibrate", "photo", s(f), "--base-width-mm", "150"]);
            let a = value_of(&out, "angle_of_repose_deg");
            assert!(
                (a - 0.5 * (l + r)).abs() < 0.4,
                "{}: {a} vs {l}/{r}: {out}",
                f.display()
            );
        }
    }
    // the scale from the base width: a whole cone of 40° flanks on a 150 mm base stands
    // 75 × tan 40° = 62.93 mm high (piles 0 and 1 run past the image's edges)
    let out = ok(&[
        "calibrate",
        "photo",
        s(&dir.join("pile2.png")),
        "--base-width-mm",
        "150",
    ]);
    let height_mm: f64 = out
        .split(", height ")
        .nth(1)
        .and_then(|t| t.split_whitespace().next())
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("no height in mm: {out}"));
    let expect = 75.0 * 40f64.to_radians().tan();
    assert!(
        (height_mm - expect).abs() < 0.02 * expect,
        "{height_mm} mm vs {expect:.2} mm: {out}"
    );
    // three directions of one pile: the mean
    let out = ok(&[
        "calibrate",
        "photo",
        s(&dir.join("pile0.png")),
        s(&dir.join("pile1.png")),
        s(&dir.join("pile2.png")),
    ]);
    let mean = (33.23 + 32.0 + 40.0) / 3.0;
    assert!(
        (value_of(&out, "angle_of_repose_deg") - mean).abs() < 0.4,
        "{out}"
    );
    // not an image, an image of nothing
    let junk = dir.join("junk.png");
    std::fs::write(&junk, b"not a png").unwrap();
    let e = fails(&["calibrate", "photo", s(&junk)]);
    assert!(e.contains("junk.png"), "{e}");
    let blank = dir.join("blank.png");
    image::GrayImage::from_pixel(100, 100, image::Luma([128]))
        .save(&blank)
        .unwrap();
    let e = fails(&["calibrate", "photo", s(&blank)]);
    assert!(e.contains("blank.png") && e.contains("contrast"), "{e}");
}

/// Render spheres (x, y, z, r), m, seen along the horizontal direction at `phi` (orthographic),
/// dark on light at `px_per_m`.
fn render_pile(pile: &[[f64; 4]], phi: f64, px_per_m: f64) -> image::GrayImage {
    let (s, c) = phi.sin_cos();
    let n = pile.len() as f64;
    let cx = pile.iter().map(|p| p[0]).sum::<f64>() / n;
    let cy = pile.iter().map(|p| p[1]).sum::<f64>() / n;
    let proj: Vec<(f64, f64, f64)> = pile
        .iter()
        .map(|p| (-(p[0] - cx) * s + (p[1] - cy) * c, p[2], p[3]))
        .collect();
    let umax = proj.iter().map(|p| p.0.abs() + p.2).fold(0.0, f64::max);
    let zmax = proj.iter().map(|p| p.1 + p.2).fold(0.0, f64::max);
    let w = (2.4 * umax * px_per_m) as u32;
    let h = (1.6 * zmax * px_per_m) as u32 + 20;
    let mut img = image::GrayImage::from_pixel(w, h, image::Luma([220]));
    let floor = h as f64 - 10.0; // the plate, z = 0
    for (u, z, r) in proj {
        let (px, pz, pr) = (
            w as f64 / 2.0 + u * px_per_m,
            floor - z * px_per_m,
            r * px_per_m,
        );
        let (x0, x1) = ((px - pr).floor().max(0.0) as u32, (px + pr).ceil() as u32);
        let (y0, y1) = ((pz - pr).floor().max(0.0) as u32, (pz + pr).ceil() as u32);
        for y in y0..y1.min(h) {
            for x in x0..x1.min(w) {
                if (x as f64 + 0.5 - px).powi(2) + (y as f64 + 0.5 - pz).powi(2) <= pr * pr {
                    img.put_pixel(x, y, image::Luma([50]));
                }
            }
        }
    }
    img
}

#[test]
fn photo_of_the_engines_own_pile_agrees_with_its_silhouette_angle() {
    use sim_twin::calibration::{angle_of_repose_pile, ReposeSpec};
    let scratch = temp_dir("calibrate-render");
    let dir = scratch.path();
    let (r, pile) = angle_of_repose_pile(&ReposeSpec::ci(1000)).unwrap();
    let mut files = Vec::new();
    for view in 0..3 {
        let img = render_pile(&pile, view as f64 * std::f64::consts::PI / 3.0, 20_000.0);
        let f = dir.join(format!("view{view}.png"));
        img.save(&f).unwrap();
        files.push(f.display().to_string());
    }
    let mut args = vec!["calibrate", "photo"];
    args.extend(files.iter().map(String::as_str));
    let out = ok(&args);
    let photo = value_of(&out, "angle_of_repose_deg");
    eprintln!("photo {photo:.2}° engine {:.2}°", r.angle_deg);
    // the engine fits the flanks between 20 % and 80 % of the height above its base layer
    // (2 R), the photo between 20 % and 80 % of the height above the plate: a band 0.4 R
    // lower, on a pile about 14 R high
    assert!(
        (photo - r.angle_deg).abs() < 2.0,
        "photo {photo}° vs engine silhouette {}°: {out}",
        r.angle_deg
    );
}

/// A tilting-plate capture in rig-capture/1: level for 2 s, raised at `rate` deg/s to `stop`
/// degrees (where the sample slides and the operator stops), held 3 s; a 100 Hz sensor whose
/// frames arrive 4 at a time, the plate turning about the sensor's x axis.
fn tilt_capture(path: &Path, rate: f64, stop: f64) {
    use firmware_protocol::witmotion::StreamFrame;
    use rig_daemon::capture::{CaptureHeader, CaptureWriter};
    let mut header = CaptureHeader::new("imu");
    header.sensor = Some("WT9011DCL-BT50".into());
    header.rate_hz = Some(100.0);
    let file = std::fs::File::create(path).unwrap();
    let mut w = CaptureWriter::new(file, &header).unwrap();
    let mut rng = rig_config::rng::SplitMix64::new(2);
    let n = ((2.0 + stop / rate + 3.0) * 100.0) as usize;
    let mut chunk = Vec::new();
    for i in 0..n {
        let t = i as f64 / 100.0;
        let th = (rate * (t - 2.0)).clamp(0.0, stop).to_radians();
        let g = [
            0.004 * rng.normal(),
            -th.sin() + 0.004 * rng.normal(),
            th.cos() + 0.004 * rng.normal(),
        ];
        let angle = [-th.to_degrees(), 0.0, 0.0];
        chunk.extend_from_slice(&StreamFrame::from_physical(g, [0.0; 3], angle).encode());
        if i % 4 == 3 {
            w.write_chunk(t + 0.003 + 0.01 * rng.next_f64(), &chunk)
                .unwrap();
            chunk.clear();
        }
    }
}

#[test]
fn tilt_measures_synthetic_captures() {
    let scratch = temp_dir("calibrate-tilt");
    let dir = scratch.path();
    for (rate, stop) in [(1.5, 15.32), (3.0, 22.0)] {
        let f = dir.join(format!("tilt-{stop}.jsonl"));
        tilt_capture(&f, rate, stop);
        let out = ok(&["calibrate", "tilt", s(&f)]);
        let a = value_of(&out, "sliding_angle_deg");
        assert!((a - stop).abs() < 0.3, "{stop}: {out}");
        assert!(out.contains("detected"), "{out}");
        // the operator's mark half-way up the rise
        let mark = 2.0 + 0.5 * stop / rate;
        let out = ok(&["calibrate", "tilt", s(&f), "--onset-s", &mark.to_string()]);
        let a = value_of(&out, "sliding_angle_deg");
        assert!((a - 0.5 * stop).abs() < 0.3, "{stop}: {out}");
    }
    let f = dir.join("flat.jsonl");
    tilt_capture(&f, 1.0, 0.5);
    let e = fails(&["calibrate", "tilt", s(&f)]);
    assert!(e.contains("flat.jsonl") && e.contains("never tilts"), "{e}");
}
