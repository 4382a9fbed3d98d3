//! The SVG plots: each endpoint answers well-formed SVG (parsed as XML) drawn from the fake's
//! data: the strip plot has one point per valid run (the flagged one left out), the treatments'
//! names and the Tukey letters; the run plots have one line per series. Empty data draws a
//! "no data" plot, not an error.

use rig_web::plots;

use crate::support::*;

/// Parse `text` as SVG: the root is `<svg>`; returns (circles, polylines, texts).
fn parse(text: &str) -> (usize, usize, Vec<String>) {
    let doc = roxmltree::Document::parse(text).unwrap_or_else(|e| panic!("not XML: {e}"));
    assert_eq!(doc.root_element().tag_name().name(), "svg");
    let count = |name: &str| {
        doc.descendants()
            .filter(|n| n.tag_name().name() == name)
            .count()
    };
    let texts = doc
        .descendants()
        .filter(|n| n.tag_name().name() == "text")
        .map(|n| n.text().unwrap_or_default().trim().to_string())
        .collect();
    (count("circle"), count("polyline"), texts)
}

async fn svg(server: &Server, path: &str) -> String {
    let r = client()
        .get(server.url(path))
        .send()
        .await
        .unwrap_or_else(|e| panic!("{path}: {e}"));
    assert_eq!(r.status(), 200, "{path}");
    assert_eq!(
        r.headers().get("content-type").map(|v| v.as_bytes()),
        Some(&b"image/svg+xml"[..])
    );
    r.text().await.unwrap_or_default()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_strip_plot_has_a_point_per_valid_run_names_and_letters() {
    let server = serve().await;
    let (circles, _, texts) = parse(&svg(&server, "/plots/campaigns/1/masses.svg").await);
    // 10 runs in the fixture, one of them flagged.
    let valid = server
        .fake
        .runs
        .iter()
        .filter(|r| r.status == "completed" && r.flagged == Some(false))
        .count();
    assert_eq!(valid, 9);
    assert_eq!(circles, valid);
    for name in [
        "58.33Hz/1.2mm",
        "29.17Hz/0.2mm",
        "no-vibration",
        "a",
        "b",
        "c",
    ] {
        assert!(
            texts.iter().any(|t| t == name),
            "no text {name:?} in {texts:?}"
        );
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn run_plots_draw_their_series() {
    let server = serve().await;
    for (name, lines) in [("accel", 3), ("spectrum", 1), ("balance", 1), ("rate", 1)] {
        let (_, polylines, texts) =
            parse(&svg(&server, &format!("/plots/runs/11/{name}.svg")).await);
        assert!(polylines >= lines, "{name}: {polylines} lines");
        assert!(!texts.is_empty(), "{name}");
    }
    let r = client()
        .get(server.url("/plots/runs/11/secret.svg"))
        .send()
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(r.status(), 404);
    let r = client()
        .get(server.url("/plots/runs/999/rate.svg"))
        .send()
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(r.status(), 404);
}

#[test]
fn empty_or_odd_data_still_draws_valid_svg() {
    let empty = plots::rate_plot(&[]).unwrap_or_else(|e| panic!("{e}"));
    let (_, polylines, texts) = parse(&empty);
    assert_eq!(polylines, 0);
    assert!(texts.iter().any(|t| t.contains("no data")), "{texts:?}");
    let flat = plots::rate_plot(&[
        rig_web::RatePoint {
            t_s: 1.0,
            rate_g_per_s: 5.0,
        },
        rig_web::RatePoint {
            t_s: 1.0,
            rate_g_per_s: f64::NAN,
        },
    ])
    .unwrap_or_else(|e| panic!("{e}"));
    let _ = parse(&flat);
    let strip = plots::strip_plot(&[plots::Strip {
        name: "<&\"odd\">".into(),
        masses_g: vec![500.0],
        mean_ci_g: None,
        letters: Some("a".into()),
    }])
    .unwrap_or_else(|e| panic!("{e}"));
    let (circles, _, texts) = parse(&strip);
    assert_eq!(circles, 1);
    assert!(texts.iter().any(|t| t == "<&\"odd\">"), "{texts:?}");
    let (_, _, texts) = parse(&plots::strip_plot(&[]).unwrap_or_else(|e| panic!("{e}")));
    assert!(texts.iter().any(|t| t.contains("no data")));
}
