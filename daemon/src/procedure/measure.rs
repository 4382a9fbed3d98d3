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
//!
//! # Facts and warnings
//! Some of what the analysis reports is what the treatment does by design ([`Expected`]): the
//! 1.2 mm crest at 58.33 Hz (16.4 g) clips the sensor's ±16 g range, 58.33 Hz at 200 Hz is 3.4
//! samples a cycle, the rig's 256 Hz bandwidth setting is above Nyquist, and the control has no
//! tone. Those are recorded as the run's conditions ([`Excitation::conditions`], facts), not as
//! warnings; warnings ([`Excitation::quality_flags`]) are what a technician should act on (a
//! crest that clips where the treatment should not, lost or garbled data, a risk above the
//! treatment's own, a tone where none should be, or none where one should).

use super::bench::{CaptureFile, Excitation};
use crate::capture::{self, CaptureHeader, CaptureWriter, ReadOptions};
use crate::devices::AccelSettings;
use rig_analysis::{AnalysisError, AnalysisOptions, RateSource, Risk, VibrationReport};

/// The accelerometer's range, g (the WT9011's ±16 g setting).
pub const FULL_SCALE_G: f64 = firmware_protocol::witmotion::ACC_FULL_SCALE_G;
/// Standard gravity, m/s².
const G_M_PER_S2: f64 = firmware_protocol::witmotion::STANDARD_GRAVITY_MS2;

/// What a treatment shows in its capture by design (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Expected {
    /// Does the treatment shake the hopper at all?
    pub vibrates: bool,
    /// Nominal vibration frequency, Hz (0 without vibration).
    pub frequency_hz: f64,
    /// Does its crest, with gravity, reach the sensor's range: `(2πf)²A + 1 g ≥ 16 g`?
    pub clips: bool,
    /// The aliasing risk the analysis gives a clean capture of it at the rig's sensor
    /// settings ([`AccelSettings::RIG_DEFAULT`]).
    pub aliasing: Risk,
}

impl Expected {
    /// What a treatment of `frequency_hz` and peak amplitude `amplitude_mm` shows, sampled at
    /// the rig's settings.
    pub fn of(frequency_hz: f64, amplitude_mm: f64) -> Self {
        let vibrates = frequency_hz > 0.0 && amplitude_mm > 0.0;
        let omega = 2.0 * std::f64::consts::PI * frequency_hz;
        let peak_g = omega * omega * amplitude_mm / 1000.0 / G_M_PER_S2;
        let clips = vibrates && peak_g + 1.0 >= FULL_SCALE_G;
        let s = AccelSettings::RIG_DEFAULT;
        // The analysis's own rules (rig_analysis, step 7c), on the nominal figures.
        let mut aliasing = Risk::Low;
        if vibrates {
            let per_cycle = s.rate_hz / frequency_hz;
            if per_cycle < 2.5 {
                aliasing = Risk::High;
            } else if per_cycle < 4.0 {
                aliasing = Risk::Moderate;
            }
            if clips || s.bandwidth_hz > s.rate_hz / 2.0 {
                aliasing = aliasing.max(Risk::Moderate);
            }
        }
        Self {
            vibrates,
            frequency_hz: if vibrates { frequency_hz } else { 0.0 },
            clips,
            aliasing,
        }
    }

    /// What a treatment shows.
    pub fn of_treatment(t: &rig_config::treatment::Treatment) -> Self {
        if t.vibrates() {
            Self::of(t.frequency_hz, t.amplitude_mm)
        } else {
            Self::of(0.0, 0.0)
        }
    }
}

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

/// Analyse a run's rig-capture/1 `capture` as `rigd analyze` does, for a treatment that shows
/// `expected`. Without vibration "no tone" is the expected result and reads as 0 mm at
/// 0 r/min (a condition of the run); with vibration any failure leaves the amplitude
/// unmeasured (so the run is flagged) and says why in the quality flags.
pub fn measure_capture(label: &str, capture: Vec<u8>, expected: Expected) -> Measured {
    let vibrates = expected.vibrates;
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
            let (facts, warnings) = split_flags(&report, &expected);
            excitation.conditions.extend(facts);
            excitation.quality_flags.extend(warnings);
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
                .conditions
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

/// The report's quality flags split into the conditions the treatment has by design (facts)
/// and the warnings (see the module docs): clipping where the treatment clips, an aliasing risk
/// no higher than the treatment's own, and the analysis's clipping warning there, are facts.
pub fn split_flags(r: &VibrationReport, expected: &Expected) -> (Vec<String>, Vec<String>) {
    let mut facts = Vec::new();
    let mut warnings = Vec::new();
    for (kind, text) in classified_flags(r) {
        let by_design = match kind {
            Flag::Clipping => expected.clips,
            Flag::Aliasing => expected.vibrates && r.aliasing.risk <= expected.aliasing,
            Flag::AnalysisClipping => expected.clips,
            Flag::Other => false,
        };
        if by_design {
            facts.push(text);
        } else {
            warnings.push(text);
        }
    }
    (facts, warnings)
}

/// What a quality flag is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Flag {
    /// Samples at the range's limit.
    Clipping,
    /// The aliasing risk.
    Aliasing,
    /// The analysis's warning about clipped samples.
    AnalysisClipping,
    /// Anything else.
    Other,
}

/// The quality flags of a report, in plain words: clipping, lost and garbled data, the rate's
/// source, aliasing risk, then the analysis's own warnings (facts and warnings alike; see
/// [`split_flags`]).
pub fn quality_flags(r: &VibrationReport) -> Vec<String> {
    classified_flags(r).into_iter().map(|(_, t)| t).collect()
}

fn classified_flags(r: &VibrationReport) -> Vec<(Flag, String)> {
    let mut flags = Vec::new();
    if r.clipped_fraction > 0.0 {
        flags.push((
            Flag::Clipping,
            format!(
                "clipped: {:.1} % of samples at ±16 g (left out of the sine fit; headline {})",
                100.0 * r.clipped_fraction,
                r.headline
            ),
        ));
    }
    if r.lost_samples > 0 {
        flags.push((
            Flag::Other,
            format!("lost: {} samples in {} gap(s)", r.lost_samples, r.gaps),
        ));
    }
    if r.garbled_frames > 0 {
        flags.push((Flag::Other, format!("garbled: {} frames", r.garbled_frames)));
    }
    if r.sample_rate_source != RateSource::ArrivalTimes {
        flags.push((
            Flag::Other,
            format!(
                "rate: {:.3} Hz not measured from arrival times",
                r.sample_rate_hz
            ),
        ));
    }
    if r.aliasing.risk > Risk::Low {
        let risk = match r.aliasing.risk {
            Risk::High => "high",
            Risk::Moderate => "moderate",
            _ => "low",
        };
        flags.push((
            Flag::Aliasing,
            format!("aliasing risk {risk}: {}", r.aliasing.reasons.join("; ")).to_lowercase(),
        ));
    }
    flags.extend(r.warnings.iter().map(|w| {
        // The analysis's clipping warning ("N % of samples are clipped at ±16 g …").
        let kind = if w.contains("are clipped at") {
            Flag::AnalysisClipping
        } else {
            Flag::Other
        };
        (kind, format!("analysis: {w}"))
    }));
    flags
}

#[cfg(test)]
mod tests {
    use super::*;
    use rig_analysis::synth::{generate, SynthPreset};

    #[test]
    fn the_treatments_expect_what_their_figures_give() {
        // (2π·58.33)²·1.2 mm = 161.2 m/s² = 16.4 g: with gravity past ±16 g.
        let fast = Expected::of(58.33, 1.2);
        assert!(fast.clips && fast.vibrates);
        // 200 Hz / 58.33 Hz = 3.43 samples a cycle: moderate.
        assert_eq!(fast.aliasing, Risk::Moderate);
        // (2π·29.17)²·0.2 mm = 6.7 m/s² = 0.69 g; 6.9 samples a cycle; 256 Hz > Nyquist 100 Hz.
        let slow = Expected::of(29.17, 0.2);
        assert!(!slow.clips && slow.vibrates);
        assert_eq!(slow.aliasing, Risk::Moderate);
        // 0.2 mm at 58.33 Hz: 2.7 g, no clipping.
        assert!(!Expected::of(58.33, 0.2).clips);
        let control = Expected::of(0.0, 0.0);
        assert!(!control.vibrates && !control.clips);
        // 120 Hz at 200 Hz: 1.7 samples a cycle.
        assert_eq!(Expected::of(120.0, 0.05).aliasing, Risk::High);
    }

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
        let m = measure_capture("t", bytes.clone(), Expected::of(58.33, 1.2));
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
        // The high preset clips its crest, as the 58.33 Hz / 1.2 mm treatment does by design:
        // a condition of the run, with the analysis's share, not a warning.
        assert!(
            x.conditions.iter().any(|f| f.starts_with("clipped: ")),
            "{x:?}"
        );
        assert!(
            !x.quality_flags
                .iter()
                .any(|f| f.contains("clipp") || f.contains("aliasing")),
            "{x:?}"
        );
        // For a treatment that should not clip (0.2 mm at 58.33 Hz: 2.7 g), it is a warning.
        let small = measure_capture("t", bytes.clone(), Expected::of(58.33, 0.2));
        assert!(
            small
                .excitation
                .quality_flags
                .iter()
                .any(|f| f.starts_with("clipped: ")),
            "{:?}",
            small.excitation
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
        let still = measure_capture("t", bytes.clone(), Expected::of(0.0, 0.0));
        assert_eq!(still.excitation.amplitude_mm, Some(0.0));
        assert_eq!(still.excitation.speed_rpm, Some(0.0));
        assert_eq!(still.excitation.frequency_hz, None);
        // The control's expected result: a condition, no warning.
        assert!(still.excitation.conditions[0].starts_with("no vibration measured: "));
        assert!(still.excitation.quality_flags.is_empty());
        let shaken = measure_capture("t", bytes, Expected::of(58.33, 1.2));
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
        let m = measure_capture(
            "t",
            b"{\"capture\":\"rig-capture/1\"}\n".to_vec(),
            Expected::of(58.33, 1.2),
        );
        assert_eq!(m.excitation.amplitude_mm, None);
        assert!(
            m.excitation.quality_flags[0].starts_with("capture unreadable: "),
            "{:?}",
            m.excitation.quality_flags
        );
    }
}
