//! Synthetic accelerometer captures with known truth.
//!
//! (Interface stub: the generator arrives with the analysis work.)

use serde::{Deserialize, Serialize};

/// How the sensor was linked to the host: decides chunking and arrival jitter.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Link {
    /// BLE notifications of 1–4 frames, bursty arrival.
    #[default]
    Ble,
    /// 115200-baud serial, reads split anywhere.
    Serial,
}

/// What to synthesise.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SynthSpec {
    /// Vibration frequency, Hz.
    pub frequency_hz: f64,
    /// Peak displacement amplitude along the principal direction, mm.
    pub amplitude_mm: f64,
    /// Capture length, s.
    pub duration_s: f64,
    /// Rate the sensor is set to, Hz.
    pub nominal_rate_hz: f64,
    /// Rate the sensor really samples at, Hz.
    pub true_rate_hz: f64,
    /// Random seed.
    pub seed: u64,
    /// Link kind.
    pub link: Link,
}

/// One chunk as the host would receive it.
#[derive(Debug, Clone, PartialEq)]
pub struct SynthChunk {
    /// Host arrival time, s since capture start.
    pub t_host_s: f64,
    /// The bytes received.
    pub bytes: Vec<u8>,
}

/// The truth behind a synthetic capture.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SynthTruth {
    /// Vibration frequency, Hz.
    pub frequency_hz: f64,
    /// Peak amplitude along the principal direction, mm.
    pub amplitude_mm: f64,
    /// True sample rate, Hz.
    pub sample_rate_hz: f64,
}

/// A synthetic capture: what the host received, and the truth.
#[derive(Debug, Clone, PartialEq)]
pub struct SynthCapture {
    /// The spec it was made from.
    pub spec: SynthSpec,
    /// The received chunks in order.
    pub chunks: Vec<SynthChunk>,
    /// What an ideal analysis should find.
    pub truth: SynthTruth,
}

/// Generate a capture.
pub fn generate(spec: &SynthSpec) -> SynthCapture {
    SynthCapture {
        spec: spec.clone(),
        chunks: Vec::new(),
        truth: SynthTruth {
            frequency_hz: spec.frequency_hz,
            amplitude_mm: spec.amplitude_mm,
            sample_rate_hz: spec.true_rate_hz,
        },
    }
}
