//! The studentized range distribution against scipy.stats.studentized_range (fixture written by
//! tests/fixtures/make_expected.py): CDF and upper tail to 1e-6 for k = 2…20 and
//! df = 2…∞, quantiles to 1e-6 relative.

use rig_stats::studentized_range::StudentizedRange;
use serde_json::Value;

fn table() -> Value {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/fixtures/studentized_range.json"
    );
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{path}: {e}"));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{path}: {e}"))
}

fn num(v: &Value, key: &str) -> f64 {
    v[key]
        .as_f64()
        .unwrap_or_else(|| panic!("fixture entry lacks {key}: {v}"))
}

fn dist(v: &Value) -> StudentizedRange {
    let k = v["k"].as_u64().unwrap_or_else(|| panic!("no k: {v}")) as usize;
    let df = v["df"].as_f64().unwrap_or(f64::INFINITY); // null = ∞
    StudentizedRange::new(k, df).unwrap_or_else(|e| panic!("{e}"))
}

#[test]
fn cdf_and_sf_match_scipy_to_1e_6() {
    let t = table();
    let points = t["points"]
        .as_array()
        .unwrap_or_else(|| panic!("no points"));
    assert!(points.len() >= 400);
    let mut worst: f64 = 0.0;
    for p in points {
        let d = dist(p);
        let q = num(p, "q");
        let cdf = d.cdf(q).unwrap_or_else(|e| panic!("{e}"));
        let sf = d.sf(q).unwrap_or_else(|e| panic!("{e}"));
        let (ec, es) = (num(p, "cdf"), num(p, "sf"));
        worst = worst.max((cdf - ec).abs()).max((sf - es).abs());
        assert!((cdf - ec).abs() < 1e-6, "cdf {p}: got {cdf}");
        assert!((sf - es).abs() < 1e-6, "sf {p}: got {sf}");
        // Small upper tails keep relative accuracy.
        if es > 1e-300 && es < 1e-3 {
            assert!(((sf - es) / es).abs() < 1e-4, "relative sf {p}: got {sf}");
        }
    }
    eprintln!("worst absolute difference from scipy: {worst:.2e}");
}

#[test]
fn quantiles_match_scipy() {
    let t = table();
    let quantiles = t["quantiles"]
        .as_array()
        .unwrap_or_else(|| panic!("no quantiles"));
    assert!(quantiles.len() >= 300);
    let mut seen_k = std::collections::BTreeSet::new();
    for e in quantiles {
        let d = dist(e);
        seen_k.insert(d.k());
        let p = num(e, "p");
        let expect = num(e, "q");
        let q = d.quantile(p).unwrap_or_else(|err| panic!("{err}"));
        assert!(
            ((q - expect) / expect).abs() < 1e-6,
            "quantile {e}: got {q}"
        );
    }
    assert_eq!(seen_k.len(), 19, "k = 2..20 all covered");
}
