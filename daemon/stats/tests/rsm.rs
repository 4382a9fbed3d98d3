//! `rig_stats::rsm` and `rig_stats::normality` against independent results: the study's
//! Equations (8) and (9), Tables 7 and 8 to their printed precision (from its two published
//! design tables, `fixtures/rsm/`), the same fits by numpy/scipy to six digits, scipy's
//! Shapiro–Wilk on samples of 3 to 200 values, and the optimiser on the study's surfaces
//! (Table 9's points, a target that is reachable and one that is not). The reference numbers
//! were made by `fixtures/rsm/make_reference.py` (numpy 2.4.6, scipy 1.17.1); its output is
//! `fixtures/rsm/reference-output.txt`.

use std::path::PathBuf;

use rig_stats::normality::shapiro_wilk;
use rig_stats::rsm::{
    central_composite, fit_quadratic, maximise_desirability, surface_range, FactorRange, LackOfFit,
    QuadraticFit, RsmError, TargetGoal,
};

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/rsm")
        .join(name)
}

/// The coded factors and the response of one of the study's tables.
fn study_table(name: &str) -> (Vec<String>, Vec<Vec<f64>>, Vec<f64>) {
    let mut r = csv::Reader::from_path(fixture(name)).unwrap();
    let labels: Vec<String> = r
        .headers()
        .unwrap()
        .iter()
        .skip(1)
        .take(3)
        .map(|h| h.split('_').next().unwrap().to_string())
        .collect();
    let (mut x, mut y) = (Vec::new(), Vec::new());
    for rec in r.records() {
        let v: Vec<f64> = rec.unwrap().iter().map(|s| s.parse().unwrap()).collect();
        x.push(v[1..4].to_vec());
        y.push(v[4]);
    }
    (labels, x, y)
}

fn fit(name: &str) -> QuadraticFit {
    let (labels, x, y) = study_table(name);
    fit_quadratic(&labels, &x, &y).unwrap()
}

/// `value` agrees with `printed` to its printed precision (half a unit in the last place).
fn printed(value: f64, printed: &str, what: &str) {
    let decimals = printed.split('.').nth(1).map_or(0, str::len) as i32;
    let expect: f64 = printed.parse().unwrap();
    let half = 0.5 * 10f64.powi(-decimals);
    assert!(
        (value - expect).abs() <= half * (1.0 + 1e-9),
        "{what}: {value} does not round to the printed {printed}"
    );
}

/// `value` rounds to `printed`, or lies within `rel` of it.
fn near_printed(value: f64, printed: &str, rel: f64, what: &str) {
    let decimals = printed.split('.').nth(1).map_or(0, str::len) as i32;
    let expect: f64 = printed.parse().unwrap();
    let tol = (0.5 * 10f64.powi(-decimals)).max(rel * expect.abs());
    assert!(
        (value - expect).abs() <= tol * (1.0 + 1e-9),
        "{what}: {value} vs the printed {printed}"
    );
}

fn close(value: f64, expect: f64, rel: f64, what: &str) {
    assert!(
        (value - expect).abs() <= rel * expect.abs().max(1e-300),
        "{what}: {value} vs {expect}"
    );
}

fn tested(f: &QuadraticFit) -> (rig_stats::rsm::AnovaRow, rig_stats::rsm::SumOfSquares) {
    match &f.lack_of_fit {
        LackOfFit::Tested {
            lack_of_fit,
            pure_error,
        } => (*lack_of_fit, *pure_error),
        LackOfFit::NotTestable(why) => panic!("lack of fit not tested: {why}"),
    }
}

#[test]
fn repose_fit_reproduces_equation_8_and_tables_7_and_8() {
    let f = fit("rsm-angle-of-repose.csv");
    let names: Vec<String> = f.terms.iter().map(|t| t.name(&f.labels)).collect();
    assert_eq!(
        names,
        [
            "intercept",
            "x1",
            "x2",
            "x3",
            "x1*x2",
            "x1*x3",
            "x2*x3",
            "x1^2",
            "x2^2",
            "x3^2"
        ]
    );
    // Equation (8)
    let eq8 = [
        "41.38", "-1.46", "9.06", "7.02", "-1.23", "-0.70", "3.67", "-1.99", "-3.34", "-2.84",
    ];
    for ((b, p), n) in f.coefficients.iter().zip(eq8).zip(&names) {
        // Table 5 prints the responses to 0.1°, and Design-Expert fitted the unrounded ones:
        // from the printed table x1*x2 and x2*x3 come out on the rounding point (−1.2250,
        // 3.6750, printed −1.23 and 3.67) and x2² at −3.3345 (printed −3.34), so Equation (8)
        // is met to half a unit in its last place plus 0.001
        let expect: f64 = p.parse().unwrap();
        assert!((b - expect).abs() <= 0.006, "Eq. (8) {n}: {b} vs {p}");
    }
    // Table 7
    printed(f.model.f, "14.20", "model F");
    printed(f.model.p, "0.001", "model p");
    assert_eq!(f.model.df, 9);
    let (lof, pe) = tested(&f);
    printed(lof.f, "3.57", "lack-of-fit F");
    printed(lof.p, "0.2333", "lack-of-fit p");
    assert_eq!((lof.df, pe.df), (5, 2));
    // Table 8
    printed(f.r2, "0.9481", "R²");
    printed(f.adj_r2, "0.8813", "adjusted R²");
    printed(f.residual_sd, "4.07", "residual SD");
    printed(f.mean, "34.82", "mean");
    printed(f.cv_percent.unwrap(), "11.70", "CV %");
    printed(f.shapiro_wilk.unwrap().p, "0.609", "Shapiro–Wilk p");
    printed(
        f.max_abs_studentized().unwrap(),
        "1.99",
        "max |studentised residual|",
    );
    // per-term rows of Table 7. Design-Expert fitted the unrounded simulated angles, Table 5
    // prints them to 0.1°: from the printed table the SS agree within 0.05 %, F within 0.1 %
    // and p within 0.3 % (x2's F is 67.60 for the printed 67.61, x3²'s p 0.05176 for 0.0517)
    let table7 = [
        // SS, F, p
        ("28.97", "1.75", "0.2279"),
        ("1121.58", "67.61", ""),
        ("673.28", "40.59", "0.0004"),
        ("12.00", "0.7237", "0.4231"),
        ("3.92", "0.2363", "0.6417"),
        ("108.04", "6.51", "0.0380"),
        ("44.72", "2.70", "0.1446"),
        ("125.41", "7.56", "0.0285"),
        ("90.95", "5.48", "0.0517"),
    ];
    for ((row, (ss, fv, p)), n) in f.term_anova.iter().zip(table7).zip(&names[1..]) {
        near_printed(row.ss, ss, 5e-4, &format!("Table 7 SS {n}"));
        near_printed(row.f, fv, 1e-3, &format!("Table 7 F {n}"));
        if p.is_empty() {
            assert!(row.p < 0.0001, "{n} p {}", row.p); // printed < 0.0001
        } else {
            near_printed(row.p, p, 3e-3, &format!("Table 7 p {n}"));
        }
    }
    close(lof.ss, 104.41, 5e-4, "lack-of-fit SS");
    close(f.model.ss, 2120.14, 3e-5, "model SS");
}

#[test]
fn sliding_fit_reproduces_equation_9_and_tables_7_and_8() {
    let f = fit("rsm-sliding-angle.csv");
    let names: Vec<String> = f.terms.iter().map(|t| t.name(&f.labels)).collect();
    assert_eq!(
        names,
        [
            "intercept",
            "x4",
            "x5",
            "x6",
            "x4*x5",
            "x4*x6",
            "x5*x6",
            "x4^2",
            "x5^2",
            "x6^2"
        ]
    );
    let eq9 = [
        "11.272", "-0.108", "4.683", "0.269", "0.901", "0.029", "1.046", "1.027", "1.656", "1.596",
    ];
    for ((b, p), n) in f.coefficients.iter().zip(eq9).zip(&names) {
        printed(*b, p, &format!("Eq. (9) {n}"));
    }
    printed(f.model.f, "14.83", "model F");
    printed(f.model.p, "0.0009", "model p");
    let (lof, pe) = tested(&f);
    printed(lof.f, "0.345", "lack-of-fit F");
    printed(lof.p, "0.8543", "lack-of-fit p");
    printed(lof.ss, "8.811", "lack-of-fit SS");
    printed(lof.ms, "1.762", "lack-of-fit MS");
    assert_eq!((lof.df, pe.df), (5, 2));
    printed(f.model.ss, "362.98", "model SS");
    printed(f.model.ms, "40.33", "model MS");
    printed(f.r2, "0.9502", "R²");
    printed(f.adj_r2, "0.8861", "adjusted R²");
    printed(f.residual_sd, "1.65", "residual SD");
    printed(f.mean, "14.71", "mean");
    printed(f.cv_percent.unwrap(), "11.21", "CV %");
    printed(f.shapiro_wilk.unwrap().p, "0.973", "Shapiro–Wilk p");
    printed(
        f.max_abs_studentized().unwrap(),
        "1.71",
        "max |studentised residual|",
    );
    // every per-term row of Table 7 (the sliding responses are printed to 0.01°)
    let table7 = [
        ("0.161", "0.059", "0.8149"),
        ("299.47", "110.09", ""),
        ("0.990", "0.364", "0.5654"),
        ("6.498", "2.389", "0.1661"),
        ("0.007", "0.002", "0.9621"),
        ("8.757", "3.219", "0.1159"),
        ("11.886", "4.370", "0.0749"),
        ("30.919", "11.366", "0.0119"),
        ("28.716", "10.556", "0.0141"),
    ];
    for ((row, (ss, fv, p)), n) in f.term_anova.iter().zip(table7).zip(&names[1..]) {
        printed(row.ss, ss, &format!("Table 7 SS {n}"));
        printed(row.f, fv, &format!("Table 7 F {n}"));
        if p.is_empty() {
            assert!(row.p < 0.0001, "{n} p {}", row.p);
        } else {
            printed(row.p, p, &format!("Table 7 p {n}"));
        }
    }
}

#[test]
fn fits_agree_with_numpy_and_scipy() {
    // fixtures/rsm/reference-output.txt
    let cases = [
        (
            "rsm-angle-of-repose.csv",
            [
                41.378065, -1.456351, 9.061894, 7.021105, -1.225, -0.7, 3.675, -1.991353,
                -3.334525, -2.839672,
            ],
            // model F, p; lack-of-fit SS, F, p; R², adj, pred; SD; W, p; max |r|
            [
                14.197881, 0.00102988, 104.436270, 3.568437, 0.233263, 0.948064, 0.881289,
                0.606295, 4.073309, 0.95878461, 0.60875958, 1.993280,
            ],
            [
                28.968564,
                1121.587035,
                673.295932,
                12.005,
                3.92,
                108.045,
                44.71883,
                125.389699,
                90.934842,
            ],
        ),
        (
            "rsm-sliding-angle.csv",
            [
                11.271586, -0.108497, 4.68251, 0.269197, 0.90125, 0.02875, 1.04625, 1.026658,
                1.655828, 1.595739,
            ],
            [
                14.826501,
                0.000897107,
                8.811426,
                0.344526,
                0.854335,
                0.950156,
                0.886071,
                0.764041,
                1.649313,
                0.98205911,
                0.97348496,
                1.705102,
            ],
            [
                0.16078, 299.469352, 0.989773, 6.498012, 0.006612, 8.757113, 11.886262, 30.918914,
                28.715564,
            ],
        ),
    ];
    for (file, coef, stats, ss) in cases {
        let f = fit(file);
        for (b, e) in f.coefficients.iter().zip(coef) {
            assert!((b - e).abs() < 2e-6, "{file}: {b} vs {e}");
        }
        let (lof, _) = tested(&f);
        let sw = f.shapiro_wilk.unwrap();
        let got = [
            f.model.f,
            f.model.p,
            lof.ss,
            lof.f,
            lof.p,
            f.r2,
            f.adj_r2,
            f.pred_r2.unwrap(),
            f.residual_sd,
            sw.w,
            sw.p,
            f.max_abs_studentized().unwrap(),
        ];
        for (i, (g, e)) in got.iter().zip(stats).enumerate() {
            // the reference is printed to 6 significant digits
            close(*g, e, 1e-5, &format!("{file} statistic #{i}"));
        }
        for (row, e) in f.term_anova.iter().zip(ss) {
            assert!((row.ss - e).abs() < 2e-6, "{file}: SS {} vs {e}", row.ss);
        }
    }
}

#[test]
fn shapiro_wilk_agrees_with_scipy() {
    // make_reference.py: x_i = sin(1.7 i² + 0.3 i) + 0.1 i, i = 0..n; and exp(0.15 i), n 30
    let cases = [
        (3, 0.8105966576, 0.1400554855),
        (4, 0.8223906226, 0.1488139652),
        (5, 0.8749939577, 0.2872383471),
        (6, 0.9266252598, 0.5543039671),
        (7, 0.9447626081, 0.6819183320),
        (11, 0.9447895536, 0.5783243135),
        (12, 0.9319987453, 0.4017800912),
        (20, 0.9479374882, 0.3368647413),
        (50, 0.9618343778, 0.1061093593),
        (200, 0.9609542423, 0.0000251215),
    ];
    for (n, w, p) in cases {
        let x: Vec<f64> = (0..n)
            .map(|i| {
                let i = i as f64;
                (1.7 * i * i + 0.3 * i).sin() + 0.1 * i
            })
            .collect();
        let r = shapiro_wilk(&x).unwrap();
        assert!((r.w - w).abs() < 1e-8, "n {n}: W {} vs {w}", r.w);
        assert!(
            (r.p - p).abs() < 1e-7 * p.max(1e-3),
            "n {n}: p {} vs {p}",
            r.p
        );
    }
    let x: Vec<f64> = (0..30).map(|i| (0.15 * i as f64).exp()).collect();
    let r = shapiro_wilk(&x).unwrap();
    assert!((r.w - 0.7912791376).abs() < 1e-8, "{r:?}");
    close(r.p, 4.565448037e-05, 1e-5, "exp p");
}

#[test]
fn table_9_points_and_the_optimiser() {
    let repose = fit("rsm-angle-of-repose.csv");
    let sliding = fit("rsm-sliding-angle.csv");
    // Table 9's coded optima through the fits: 33.22° (target 33.23°) and 15.05° (target
    // 15.32°: Table 9's sliding point does not reach its target on Equation (9))
    printed(
        repose.predict(&[0.660, 0.356, -0.858]),
        "33.22",
        "Eq. (8) at Table 9",
    );
    printed(
        sliding.predict(&[-0.389, 0.552, 0.445]),
        "15.05",
        "Eq. (9) at Table 9",
    );
    let cube = [(-1.0, 1.0); 3];
    for (f, target) in [(&sliding, 15.32), (&repose, 33.23)] {
        let s = |x: &[f64]| f.predict(x);
        let range = surface_range(&s, &cube, 12, 1);
        let goal = TargetGoal {
            low: range.min.1,
            target,
            high: range.max.1,
        };
        let o = maximise_desirability(&[&s], &[goal], &cube, 12, 1);
        assert!(o.desirability > 1.0 - 1e-6, "{o:?}");
        assert!((f.predict(&o.x) - target).abs() < 1e-3, "{o:?}");
        assert!(o.x.iter().all(|v| v.abs() <= 1.0), "{o:?}");
        // no point of the target's contour that the starts found is nearer the centre
        let r2: f64 = o.x.iter().map(|v| v * v).sum();
        for probe in rig_stats::rsm::optimize::start_points(&cube, 200, 9) {
            // move the probe onto the contour along the line through the centre, if it meets it
            let along = |t: f64| f.predict(&probe.iter().map(|v| v * t).collect::<Vec<_>>());
            let (mut lo, mut hi) = (0.0, 1.0);
            if (along(lo) - target).signum() == (along(hi) - target).signum() {
                continue;
            }
            for _ in 0..60 {
                let mid = 0.5 * (lo + hi);
                if (along(lo) - target).signum() == (along(mid) - target).signum() {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            let p2: f64 = probe.iter().map(|v| (v * lo).powi(2)).sum();
            assert!(p2 >= r2 - 1e-4, "{probe:?} at {lo} is nearer: {p2} < {r2}");
        }
    }
    // the repose surface over the cube does not reach 70°: the largest value is where it peaks
    let s = |x: &[f64]| repose.predict(x);
    let r = surface_range(&s, &cube, 12, 1);
    assert!(r.max.1 < 70.0 && r.max.1 > 52.0, "{r:?}");
    // the corner (−1, 1, 1) gave 52.1° in the study; the fit's maximum is near it
    assert!(r.max.0[1] > 0.5 && r.max.0[2] > 0.5, "{r:?}");
}

/// Combined desirability of responses that share factors, against closed forms: two planes whose
/// targets meet at one point of the box (D = 1 there and only there), and two targets on one
/// line that cannot both be met, whose best compromise is the middle of the limits.
#[test]
fn combined_desirability_of_shared_factors() {
    let cube = [(-1.0, 1.0); 2];
    // y1 = x1 + x2 and y2 = x1 − x2 both range over [−2, 2] on the square; y1 = 0.5 and
    // y2 = 0.1 together only at x1 = 0.3, x2 = 0.2
    let y1 = |x: &[f64]| x[0] + x[1];
    let y2 = |x: &[f64]| x[0] - x[1];
    let goals = [
        TargetGoal {
            low: -2.0,
            target: 0.5,
            high: 2.0,
        },
        TargetGoal {
            low: -2.0,
            target: 0.1,
            high: 2.0,
        },
    ];
    let o = maximise_desirability(&[&y1, &y2], &goals, &cube, 12, 1);
    assert!(o.desirability > 1.0 - 1e-6, "{o:?}");
    assert!(
        (o.x[0] - 0.3).abs() < 1e-4 && (o.x[1] - 0.2).abs() < 1e-4,
        "{o:?}"
    );
    // y = x on [−1, 1], targets 0.5 (limits −1, 1) and −0.5 (limits −1, 1): between the targets
    // d1 = (x + 1)/1.5, d2 = (1 − x)/1.5, so D = √(1 − x²)/1.5, largest at x = 0: D = 2/3
    let line = [(-1.0, 1.0)];
    let y = |x: &[f64]| x[0];
    let goals = [0.5, -0.5].map(|target| TargetGoal {
        low: -1.0,
        target,
        high: 1.0,
    });
    let o = maximise_desirability(&[&y, &y], &goals, &line, 12, 1);
    assert!((o.desirability - 2.0 / 3.0).abs() < 1e-6, "{o:?}");
    assert!(o.x[0].abs() < 1e-3, "{o:?}");
    assert!((o.desirabilities[0] - 1.0 / 1.5).abs() < 1e-3, "{o:?}");
}

#[test]
fn bad_designs_are_refused_and_missing_replicates_reported() {
    let labels: Vec<String> = ["x1", "x2", "x3"].map(String::from).to_vec();
    let (_, x, y) = study_table("rsm-angle-of-repose.csv");
    // fewer runs than the model's 10 terms + 1
    let e = fit_quadratic(&labels, &x[..10], &y[..10]).unwrap_err();
    assert_eq!(
        e,
        RsmError::TooFewRuns {
            runs: 10,
            terms: 10
        }
    );
    assert!(e.to_string().contains("at least 11"), "{e}");
    // the factorial points alone with copies: x1² is a constant column, aliased with the
    // intercept
    let mut fx = x[..8].to_vec();
    fx.extend_from_slice(&x[..8]);
    let mut fy = y[..8].to_vec();
    fy.extend(y[..8].iter().map(|v| v + 1.0));
    let e = fit_quadratic(&labels, &fx, &fy).unwrap_err();
    assert!(
        matches!(&e, RsmError::Singular { term } if term == "x1^2"),
        "{e}"
    );
    // no centre replicates: the fit goes on, lack of fit is not testable
    let f = fit_quadratic(&labels, &x[..15], &y[..15]).unwrap();
    assert!(
        matches!(&f.lack_of_fit, LackOfFit::NotTestable(why) if why.contains("no replicated")),
        "{:?}",
        f.lack_of_fit
    );
    assert!(f.r2 > 0.9);
    // a non-finite response names the run
    let mut bad = y.clone();
    bad[4] = f64::NAN;
    let e = fit_quadratic(&labels, &x, &bad).unwrap_err().to_string();
    assert!(e.contains("run 5"), "{e}");
}

#[test]
fn the_studys_design_is_a_constrained_central_composite() {
    // Table 2's repose factors (the centre and ±1 levels), axial settings clamped at 0.01
    let f = [
        ("particle_particle.restitution", 0.05, 0.47),
        ("particle_particle.rolling_friction", 0.11, 0.66),
        ("particle_particle.static_friction", 0.27, 0.80),
    ]
    .map(|(n, lo, hi)| FactorRange {
        name: n.into(),
        lo,
        hi,
        min: Some(0.01),
    });
    let d = central_composite(&f, 1.682, 3, Some(1)).unwrap();
    assert_eq!(d.runs.len(), 17);
    let (_, x, _) = study_table("rsm-angle-of-repose.csv");
    // the same coded points as the study's table (in another order)
    let mut ours: Vec<Vec<f64>> = d.runs.iter().map(|r| r.coded.clone()).collect();
    let mut theirs = x.clone();
    let key = |p: &Vec<f64>| p.iter().map(|v| format!("{v:+.3}")).collect::<String>();
    ours.sort_by_key(key);
    theirs.sort_by_key(key);
    assert_eq!(ours, theirs);
    // Table 2's axial actual values: 0.26 − 1.682 × 0.21 < 0 → 0.01; 0.26 + 1.682 × 0.21 = 0.61
    let at = |coded: &[f64]| {
        d.runs
            .iter()
            .find(|r| r.coded == coded)
            .unwrap()
            .actual
            .clone()
    };
    assert_eq!(at(&[-1.682, 0.0, 0.0])[0], 0.01);
    assert!((at(&[1.682, 0.0, 0.0])[0] - 0.61322).abs() < 1e-5);
    // the rolling friction's −α setting, 0.385 − 0.4626 < 0, is clamped as Table 2's 0.01
    assert_eq!(at(&[0.0, -1.682, 0.0])[1], 0.01);
}
