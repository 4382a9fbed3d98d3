//! The model of the sensor's low-pass filter: what its bandwidth setting does to a vibration.
//!
//! The WT9011DCL-BT50 filters its accelerometer at a configurable bandwidth (register `0x1F`:
//! 256, 188, 98, 42, 20, 10 or 5 Hz; 20 Hz is often the default). Its datasheets give the
//! settings, not the filter's shape, so rigd models it as a **second-order Butterworth
//! low-pass** with its −3 dB point at the setting:
//!
//! |H(f)| = 1 / √(1 + (f/f_c)⁴),  arg H(f) = −atan2(√2·f/f_c, 1 − (f/f_c)²).
//!
//! Maximally flat in its pass band, it loses 0.13 % of a 58.33 Hz tone at 256 Hz, 0.5 % at
//! 188 Hz, 6 % at 98 Hz and 88 % at 20 Hz. The analysis judges the bandwidth with it (the
//! attenuation warning) and the synthetic captures apply it ([`crate::synth::SynthSpec`]'s
//! `bandwidth_hz`), so the warning is tested on data that shows the loss. The analysis does not
//! correct for it: the real filter's shape is not known well enough.

/// The bandwidth settings of the sensor (register `0x1F` codes 0–6), Hz.
pub const BANDWIDTH_SETTINGS_HZ: [f64; 7] = [256.0, 188.0, 98.0, 42.0, 20.0, 10.0, 5.0];

/// The model's name, as the warnings state it.
pub const MODEL: &str = "second-order Butterworth model of the sensor's filter";

/// Attenuation above which the analysis warns, as a fraction of the amplitude.
pub const NOTICEABLE_LOSS: f64 = 0.01;

/// The sensor's low-pass filter at one bandwidth setting.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorLowPass {
    /// −3 dB frequency, Hz.
    pub bandwidth_hz: f64,
}

impl SensorLowPass {
    /// The filter at `bandwidth_hz`.
    pub fn new(bandwidth_hz: f64) -> Self {
        Self { bandwidth_hz }
    }

    /// f / f_c, 0 for a bandwidth that is not a positive number (no filter).
    fn ratio(&self, frequency_hz: f64) -> f64 {
        if self.bandwidth_hz.is_finite() && self.bandwidth_hz > 0.0 && frequency_hz.is_finite() {
            frequency_hz.abs() / self.bandwidth_hz
        } else {
            0.0
        }
    }

    /// |H(f)|: the fraction of a tone's amplitude that passes.
    pub fn gain(&self, frequency_hz: f64) -> f64 {
        let r = self.ratio(frequency_hz);
        1.0 / (1.0 + r.powi(4)).sqrt()
    }

    /// arg H(f), rad (negative: the output lags).
    pub fn phase_rad(&self, frequency_hz: f64) -> f64 {
        let r = self.ratio(frequency_hz);
        -(std::f64::consts::SQRT_2 * r).atan2(1.0 - r * r)
    }

    /// 1 − |H(f)|: the fraction of the amplitude lost.
    pub fn attenuation(&self, frequency_hz: f64) -> f64 {
        1.0 - self.gain(frequency_hz)
    }
}

/// The narrowest setting that loses at most [`NOTICEABLE_LOSS`] of a tone at `frequency_hz`
/// (less bandwidth lets less noise and aliasing in); `None` when even 256 Hz loses more.
pub fn lowest_setting_for(frequency_hz: f64) -> Option<f64> {
    BANDWIDTH_SETTINGS_HZ
        .iter()
        .copied()
        .filter(|&bw| SensorLowPass::new(bw).attenuation(frequency_hz) <= NOTICEABLE_LOSS)
        .reduce(f64::min)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn minus_3_db_and_minus_90_degrees_at_the_bandwidth() {
        let f = SensorLowPass::new(98.0);
        assert!((f.gain(98.0) - 0.5f64.sqrt()).abs() < 1e-12);
        assert!((f.phase_rad(98.0) + std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert_eq!(f.gain(0.0), 1.0);
        // Two octaves above: (f/fc)^4 = 256.
        assert!((f.gain(392.0) - 1.0 / 257f64.sqrt()).abs() < 1e-12);
        assert!(f.phase_rad(392.0) < -std::f64::consts::FRAC_PI_2);
    }

    #[test]
    fn the_study_tone_and_the_settings() {
        let f = 58.33;
        // 1 / sqrt(1 + (58.33/20)^4) = 0.1168.
        assert!((SensorLowPass::new(20.0).gain(f) - 0.1168).abs() < 1e-3);
        assert!(SensorLowPass::new(256.0).attenuation(f) < 0.002);
        assert_eq!(lowest_setting_for(f), Some(188.0));
        assert_eq!(lowest_setting_for(29.17), Some(98.0));
        assert_eq!(lowest_setting_for(200.0), None);
    }

    #[test]
    fn no_bandwidth_is_no_filter() {
        for bw in [0.0, -1.0, f64::NAN] {
            assert_eq!(SensorLowPass::new(bw).gain(58.0), 1.0);
            assert_eq!(SensorLowPass::new(bw).phase_rad(58.0), 0.0);
        }
    }
}
