//! A read [`Capture`] analysed: the capture's own gap events joined to the analysis options, then
//! [`rig_analysis::analyze`] on its record.
//!
//! The analysis takes plain data (an [`rig_analysis::accel::AccelRecord`] and
//! [`AnalysisOptions`]); what only a capture knows, the gap events the acquisition core wrote,
//! is read here.

use super::Capture;
use rig_analysis::{analyze, AnalysisError, AnalysisOptions, VibrationReport};

/// Record indices of the first sample after each gap the capture's event lines report: the
/// `next_index` of its `gap` events (written by the acquisition core at each link loss or stale
/// stream). Lines that are not such events are ignored.
pub fn known_gaps(capture: &Capture) -> Vec<usize> {
    let mut v: Vec<usize> = capture
        .other_lines
        .iter()
        .filter(|l| l.fields.get("event").and_then(|e| e.as_str()) == Some("gap"))
        .filter_map(|l| l.fields.get("next_index").and_then(|i| i.as_u64()))
        .filter_map(|i| usize::try_from(i).ok())
        .collect();
    v.sort_unstable();
    v.dedup();
    v
}

/// [`analyze`] a read capture, with the gaps its event lines report ([`known_gaps`]) added to
/// `options.known_gaps`: what `rigd analyze` and the campaigns' stored analyses run.
pub fn analyze_capture(
    capture: &Capture,
    options: &AnalysisOptions,
) -> Result<VibrationReport, AnalysisError> {
    let mut o = options.clone();
    o.known_gaps.extend(known_gaps(capture));
    o.known_gaps.sort_unstable();
    o.known_gaps.dedup();
    analyze(&capture.record, &o)
}
