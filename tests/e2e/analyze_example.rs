//! The example capture the README's main command analyses: it must analyse to the truth
//! recorded in its own header (made by `rigd synth --preset high`).

use crate::support::rigd::{rigd, workspace_file};
use serde_json::Value;

#[test]
fn example_capture_analyses_to_its_truth() {
    let path = workspace_file("examples/capture-58hz-1.2mm.jsonl");
    let text = std::fs::read_to_string(&path).expect("example capture is committed");
    assert!(
        text.len() < 1_000_000,
        "example grew to {} bytes",
        text.len()
    );
    let header: Value = serde_json::from_str(text.lines().next().unwrap()).unwrap();
    let truth = &header["truth"];
    assert_eq!(header["capture"], "rig-capture/1");

    let o = rigd(&["analyze", path.to_str().unwrap(), "--json"]);
    assert!(o.status.success(), "{o:?}");
    let report: Value = serde_json::from_slice(&o.stdout).unwrap();
    let rel = |key: &str| {
        let got = report[key].as_f64().unwrap();
        let want = truth[key].as_f64().unwrap();
        (got - want).abs() / want
    };
    assert!(rel("frequency_hz") <= 0.002, "{report}");
    assert!(rel("amplitude_mm") <= 0.01, "{report}");
    assert!(rel("sample_rate_hz") <= 0.002, "{report}");
    assert!(report["clipped_fraction"].as_f64().unwrap() > 0.0);
    assert_eq!(report["samples"], truth["samples"]);

    // The text form (what the README's main command prints) names the source first.
    let o = rigd(&["analyze", path.to_str().unwrap()]);
    assert!(o.status.success(), "{o:?}");
    let text = String::from_utf8(o.stdout).unwrap();
    assert!(text.starts_with("capture "), "{text}");
    assert!(text.contains("rig-capture/1 (detected)"), "{text}");
}
