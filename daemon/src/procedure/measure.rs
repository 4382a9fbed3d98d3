//! The run's excitation measurement: the full vibration analysis of the run's recorded
//! accelerometer capture, by the same code as `rigd analyze`.
//!
//! Every bench records its collection as a rig-capture/1 file ([`RunCapture`]: one line per
//! chunk as received, with its arrival time) and hands it to [`measure_capture`], which reads it
//! back with [`crate::capture::read_capture_bytes`] and runs [`rig_analysis::analyze`] with
//! the default options, exactly what `rigd analyze FILE --json` does with the stored file. So the
//! stored frequency, speed and amplitude are what anyone gets by analysing the stored capture
//! again, and the quality flags are the analysis's (clipping, lost samples, garbled frames,
//! aliasing risk, rate source, its warnings). The per-second live estimates of the closed loop
//! stay what they are for: the speed feedback.

use super::bench::{CaptureFile, Excitation};
use crate::capture::{self, CaptureHeader, CaptureWriter, ReadOptions};
use rig_analysis::{AnalysisError, AnalysisOptions, RateSource, Risk, VibrationReport};

/// The capture kind of the accelerometer file of a run (stored in the `captures` table).
pub const ACCEL_CAPTURE_KIND: &str = "accel";
/// The capture kind of the stored analysis report (the `rigd analyze --json` object).
pub const ANALYSIS_KIND: &str = "analysis";

/// A run's accelerometer capture being recorded in memory as rig-capture/1.
#[derive(Debug)]
pub struct RunCapture {
    writer: Result<CaptureWriter<Vec<u8>>, String>,
    chunks: usize,
}

impl RunCapture {
    /// A capture with `header` (its `rate_hz` should be the sensor's nominal rate).
    pub fn new(header: &CaptureHeader) -> Self {
        Self {
            writer: CaptureWriter::new(Vec::new(), header)
                .map_err(|e| format!("capture header: {e}")),
            chunks: 0,
        }
    }

    /// One chunk received at `t_s` seconds after the capture started (earlier times are
    /// written as 0).
    pub fn chunk(&mut self, t_s: f64, bytes: &[u8]) {
        if bytes.is_empty() {
            return;
        }
        let line = self.chunks + 2;
        if let Ok(w) = &mut self.writer {
            match w.write_chunk(t_s.max(0.0), bytes) {
                Ok(()) => self.chunks += 1,
                Err(e) => self.writer = Err(format!("capture line {line}: {e}")),
            }
        }
    }

    /// Chunks recorded.
    pub fn chunks(&self) -> usize {
        self.chunks
    }

    /// The file's bytes, or why recording failed.
    pub fn finish(self) -> Result<Vec<u8>, String> {
        self.writer.map(CaptureWriter::into_inner)
    }
}

/// What the analysis of a run's capture gave: the excitation and the files to keep.
#[derive(Debug, Clone, PartialEq)]
pub struct Measured {
    /// Frequency, speed, amplitude and quality flags.
    pub excitation: Excitation,
    /// The capture (kind [`ACCEL_CAPTURE_KIND`], `.jsonl`) and, when the analysis ran, its
    /// report (kind [`ANALYSIS_KIND`], `.json`).
    pub files: Vec<CaptureFile>,
}

/// Analyse a run's rig-capture/1 `capture` as `rigd analyze` does. `vibrates`: does the
/// treatment shake the hopper? Without vibration "no tone" is the expected result and reads as
/// 0 mm at 0 r/min; with vibration any failure leaves the amplitude unmeasured (so the run is
/// flagged) and says why in the quality flags.
pub fn measure_capture(label: &str, capture: Vec<u8>, vibrates: bool) -> Measured {
    let mut excitation = Excitation {
        method: Some(METHOD.to_string()),
        ..Excitation::default()
    };
    let mut files = Vec::new();
    let read = capture::read_capture_bytes(label, &capture, &ReadOptions::default());
    files.push(CaptureFile {
        kind: ACCEL_CAPTURE_KIND.into(),
        extension: "jsonl".into(),
        bytes: capture,
    });
    let (record, known_gaps) = match read {
        Ok(c) => {
            for w in &c.warnings {
                excitation.quality_flags.push(format!("capture {w}"));
            }
            let known = crate::capture::known_gaps(&c);
            (c.record, known)
        }
        Err(e) => {
            excitation
                .quality_flags
                .push(format!("capture unreadable: {e}"));
            return Measured { excitation, files };
        }
    };
    let options = AnalysisOptions {
        known_gaps,
        ..AnalysisOptions::default()
    };
    match rig_analysis::analyze(&record, &options) {
        Ok(report) => {
            excitation.frequency_hz = Some(report.frequency_hz);
            excitation.speed_rpm = Some(report.speed_rpm);
            excitation.amplitude_mm = Some(report.amplitude_mm);
            excitation.frequency_hz_u = Some(report.frequency_hz_u);
            excitation.speed_rpm_u = Some(report.speed_rpm_u);
            excitation.amplitude_mm_u = Some(report.amplitude_mm_u);
            excitation.quality_flags.extend(quality_flags(&report));
            if let Ok(mut json) = serde_json::to_vec_pretty(&report) {
                json.push(b'\n');
                files.push(CaptureFile {
                    kind: ANALYSIS_KIND.into(),
                    extension: "json".into(),
                    bytes: json,
                });
            }
        }
        Err(e @ AnalysisError::NoTone { .. }) if !vibrates => {
            excitation.amplitude_mm = Some(0.0);
            excitation.speed_rpm = Some(0.0);
            excitation
                .quality_flags
                .push(format!("no vibration measured: {e}"));
        }
        Err(e) => {
            excitation.quality_flags.push(format!("analysis: {e}"));
        }
    }
    Measured { excitation, files }
}

/// How the stored excitation was measured.
pub const METHOD: &str = "rigd analyze of the run's capture";

/// The quality flags of a report, in plain words: clipping, lost and garbled data, the rate's
/// source, aliasing risk, then the analysis's own warnings.
pub fn quality_flags(r: &VibrationReport) -> Vec<String> {
    let mut flags = Vec::new();
    if r.clipped_fraction > 0.0 {
        flags.push(format!(
            "clipped: {:.1} % of samples at ±16 g (left out of the sine fit; headline {})",
            100.0 * r.clipped_fraction,
            r.headline
        ));
    }
    if r.lost_samples > 0 {
        flags.push(format!(
            "lost: {} samples in {} gap(s)",
            r.lost_samples, r.gaps
        ));
    }
    if r.garbled_frames > 0 {
        flags.push(format!("garbled: {} frames", r.garbled_frames));
    }
    if r.sample_rate_source != RateSource::ArrivalTimes {
        flags.push(format!(
            "rate: {:.3} Hz not measured from arrival times",
            r.sample_rate_hz
        ));
    }
    if r.aliasing.risk > Risk::Low {
        flags.push(
            format!(
                "aliasing risk {:?}: {}",
                r.aliasing.risk,
                r.aliasing.reasons.join("; ")
            )
            .to_lowercase(),
        );
    }
    flags.extend(r.warnings.iter().map(|w| format!("analysis: {w}")));
    flags
}

#[cfg(test)]
mod tests {
    use super::*;
    use rig_analysis::synth::{generate, SynthPreset};

    fn capture_of(preset: SynthPreset, seconds: f64) -> Vec<u8> {
        let mut spec = preset.spec();
        spec.duration_s = seconds;
        let synth = generate(&spec);
        let mut header = CaptureHeader::new("imu");
        header.rate_hz = Some(spec.nominal_rate_hz);
        let mut c = RunCapture::new(&header);
        for chunk in &synth.chunks {
            c.chunk(chunk.t_host_s, &chunk.bytes);
        }
        assert_eq!(c.chunks(), synth.chunks.len());
        c.finish().unwrap()
    }

    #[test]
    fn the_measurement_is_the_analysis_of_the_capture() {
        let bytes = capture_of(SynthPreset::High, 10.0);
        let m = measure_capture("t", bytes.clone(), true);
        let cap = capture::read_capture_bytes("t", &bytes, &ReadOptions::default()).unwrap();
        let r = rig_analysis::analyze(&cap.record, &AnalysisOptions::default()).unwrap();
        let x = &m.excitation;
        assert_eq!(x.amplitude_mm, Some(r.amplitude_mm));
        assert_eq!(x.frequency_hz, Some(r.frequency_hz));
        assert_eq!(x.speed_rpm, Some(r.speed_rpm));
        assert_eq!(x.amplitude_mm_u, Some(r.amplitude_mm_u));
        assert_eq!(x.frequency_hz_u, Some(r.frequency_hz_u));
        assert_eq!(x.speed_rpm_u, Some(r.speed_rpm_u));
        assert_eq!(x.method.as_deref(), Some(METHOD));
        assert!((r.amplitude_mm - 1.2).abs() < 0.012, "{}", r.amplitude_mm);
        // The high preset clips its crest: flagged, with the analysis's share.
        assert!(
            x.quality_flags.iter().any(|f| f.starts_with("clipped: ")),
            "{x:?}"
        );
        assert_eq!(m.files.len(), 2);
        assert_eq!(
            (m.files[0].kind.as_str(), m.files[0].extension.as_str()),
            ("accel", "jsonl")
        );
        assert_eq!(m.files[0].bytes, bytes);
        let report: serde_json::Value = serde_json::from_slice(&m.files[1].bytes).unwrap();
        assert_eq!(report["amplitude_mm"].as_f64(), Some(r.amplitude_mm));
    }

    #[test]
    fn no_tone_is_zero_without_vibration_and_unmeasured_with_it() {
        let bytes = capture_of(SynthPreset::Still, 5.0);
        let still = measure_capture("t", bytes.clone(), false);
        assert_eq!(still.excitation.amplitude_mm, Some(0.0));
        assert_eq!(still.excitation.speed_rpm, Some(0.0));
        assert_eq!(still.excitation.frequency_hz, None);
        assert!(still.excitation.quality_flags[0].starts_with("no vibration measured: "));
        let shaken = measure_capture("t", bytes, true);
        assert_eq!(shaken.excitation.amplitude_mm, None);
        assert!(shaken.excitation.quality_flags[0].contains("no clear vibration tone"));
        assert_eq!(
            shaken.files.len(),
            1,
            "the capture is kept, there is no report"
        );
    }

    #[test]
    fn an_unreadable_capture_is_flagged_not_measured() {
        let m = measure_capture("t", b"{\"capture\":\"rig-capture/1\"}\n".to_vec(), true);
        assert_eq!(m.excitation.amplitude_mm, None);
        assert!(
            m.excitation.quality_flags[0].starts_with("capture unreadable: "),
            "{:?}",
            m.excitation.quality_flags
        );
    }
}
