//! Vibration analysis: from accelerometer samples to frequency and displacement amplitude.
//!
//! (Interface stub: the estimators arrive with the analysis work.)

use crate::accel::AccelRecord;
use serde::Serialize;

/// Knobs of the analysis.
#[derive(Debug, Clone, Default)]
pub struct AnalysisOptions {}

/// What went wrong analysing a record.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum AnalysisError {
    /// The record has no samples.
    #[error("no accelerometer samples")]
    NoSamples,
}

/// The result of analysing one record; serialised as `rigd analyze --json` prints it.
#[derive(Debug, Clone, Serialize)]
pub struct VibrationReport {
    /// Estimated true sample rate, Hz.
    pub sample_rate_hz: f64,
    /// Plain-word warnings about data quality.
    pub warnings: Vec<String>,
}

impl std::fmt::Display for VibrationReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(f, "sample rate  {:.3} Hz", self.sample_rate_hz)
    }
}

/// Analyse a whole record.
pub fn analyze(
    record: &AccelRecord,
    _options: &AnalysisOptions,
) -> Result<VibrationReport, AnalysisError> {
    if record.is_empty() {
        return Err(AnalysisError::NoSamples);
    }
    Err(AnalysisError::NoSamples)
}
