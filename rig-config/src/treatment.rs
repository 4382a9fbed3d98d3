//! Treatments: the excitation a replicate is run under, and the tolerance a measured excitation
//! must meet for the run to count.
//!
//! A treatment names a vibration-motor speed (r/min; the nominal vibration frequency is speed/60),
//! a displacement amplitude (peak A of x = A sin(2πft), mm) and a [`Tolerance`]. The study's three
//! treatments are [`study_treatments`]: `58.33Hz/1.2mm`, `29.17Hz/0.2mm` and `no-vibration`
//! (the names of `bench-discharge-masses.csv`).

use serde::{Deserialize, Serialize};

/// Relative tolerance (0.5 %) allowed between a treatment's frequency and speed/60.
const FREQUENCY_SPEED_MISMATCH: f64 = 0.005;

/// How far a measured excitation may stray from the treatment before the run is flagged.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Tolerance {
    /// Allowed deviation of the achieved motor speed, percent of the nominal speed.
    pub speed_percent: f64,
    /// Allowed deviation of the measured amplitude, percent of the nominal amplitude.
    pub amplitude_percent: f64,
    /// Allowed deviation of the measured amplitude in mm, whichever of this and the percentage is
    /// larger (this is what bounds the residual vibration of a no-vibration treatment).
    pub amplitude_floor_mm: f64,
    /// Allowed motor speed in r/min, whichever of this and the percentage is larger (bounds the
    /// residual speed of a no-vibration treatment).
    pub speed_floor_rpm: f64,
}

impl Default for Tolerance {
    fn default() -> Self {
        Self {
            speed_percent: 3.0,
            amplitude_percent: 15.0,
            amplitude_floor_mm: 0.03,
            speed_floor_rpm: 30.0,
        }
    }
}

/// One treatment of a campaign.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Treatment {
    /// Unique name within a campaign, e.g. `58.33Hz/1.2mm`.
    pub name: String,
    /// Nominal vibration frequency, Hz (speed / 60; 0 for no vibration).
    pub frequency_hz: f64,
    /// Vibration-motor speed set point, r/min (0 for no vibration).
    pub speed_rpm: f64,
    /// Nominal peak displacement amplitude, mm (0 for no vibration).
    pub amplitude_mm: f64,
    /// What a measured excitation must meet.
    pub tolerance: Tolerance,
}

/// A treatment as written in TOML: give `speed_rpm` or `frequency_hz` (or both, consistent).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TreatmentSpec {
    /// Unique name.
    pub name: String,
    /// Nominal vibration frequency, Hz.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frequency_hz: Option<f64>,
    /// Motor speed, r/min.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub speed_rpm: Option<f64>,
    /// Peak displacement amplitude, mm.
    pub amplitude_mm: f64,
    /// Tolerance; defaults to [`Tolerance::default`].
    #[serde(default)]
    pub tolerance: Tolerance,
}

/// What is wrong with a treatment definition.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum TreatmentError {
    /// Neither speed nor frequency given.
    #[error("{key}: give speed_rpm or frequency_hz")]
    NoSpeed {
        /// TOML key of the treatment.
        key: String,
    },
    /// A number is negative, NaN or infinite.
    #[error("{key}: {value} is not a finite, non-negative number")]
    BadNumber {
        /// TOML key of the value.
        key: String,
        /// The value.
        value: f64,
    },
    /// Frequency and speed disagree.
    #[error("{key}: frequency_hz {frequency_hz} does not match speed_rpm {speed_rpm} / 60")]
    Mismatch {
        /// TOML key of the treatment.
        key: String,
        /// Frequency given.
        frequency_hz: f64,
        /// Speed given.
        speed_rpm: f64,
    },
    /// Vibration with no amplitude or amplitude with no vibration.
    #[error("{key}: amplitude_mm and speed must be both zero (no vibration) or both positive")]
    ZeroMix {
        /// TOML key of the treatment.
        key: String,
    },
    /// Empty name.
    #[error("{key}: the treatment name is empty")]
    EmptyName {
        /// TOML key of the treatment.
        key: String,
    },
    /// A name that is neither one of the study's treatments nor of the `<f>Hz/<A>mm` form.
    #[error("unknown treatment `{name}`: give one of the study's (58.33Hz/1.2mm, 29.17Hz/0.2mm, no-vibration) or a name like 40Hz/0.5mm")]
    UnknownName {
        /// The name given.
        name: String,
    },
}

impl TreatmentError {
    /// The TOML key at fault (`treatment[0].amplitude_mm`).
    pub fn key(&self) -> &str {
        match self {
            Self::NoSpeed { key }
            | Self::BadNumber { key, .. }
            | Self::Mismatch { key, .. }
            | Self::ZeroMix { key }
            | Self::EmptyName { key } => key,
            // A name from a list of treatment names (a campaign's `treatments`).
            Self::UnknownName { .. } => "treatments",
        }
    }
}

fn check_number(key: String, value: f64) -> Result<f64, TreatmentError> {
    if value.is_finite() && value >= 0.0 {
        Ok(value)
    } else {
        Err(TreatmentError::BadNumber { key, value })
    }
}

impl Tolerance {
    fn validate(&self, key: &str) -> Result<(), TreatmentError> {
        check_number(format!("{key}.tolerance.speed_percent"), self.speed_percent)?;
        check_number(
            format!("{key}.tolerance.amplitude_percent"),
            self.amplitude_percent,
        )?;
        check_number(
            format!("{key}.tolerance.amplitude_floor_mm"),
            self.amplitude_floor_mm,
        )?;
        check_number(
            format!("{key}.tolerance.speed_floor_rpm"),
            self.speed_floor_rpm,
        )?;
        Ok(())
    }
}

impl TreatmentSpec {
    /// Validate into a [`Treatment`]; `key` is where it sits in the TOML (for error messages).
    pub fn validate(&self, key: &str) -> Result<Treatment, TreatmentError> {
        if self.name.trim().is_empty() {
            return Err(TreatmentError::EmptyName {
                key: format!("{key}.name"),
            });
        }
        let amplitude_mm = check_number(format!("{key}.amplitude_mm"), self.amplitude_mm)?;
        let (speed_rpm, frequency_hz) = match (self.speed_rpm, self.frequency_hz) {
            (None, None) => {
                return Err(TreatmentError::NoSpeed {
                    key: key.to_string(),
                })
            }
            (Some(s), None) => {
                let s = check_number(format!("{key}.speed_rpm"), s)?;
                (s, s / 60.0)
            }
            (None, Some(f)) => {
                let f = check_number(format!("{key}.frequency_hz"), f)?;
                (f * 60.0, f)
            }
            (Some(s), Some(f)) => {
                let s = check_number(format!("{key}.speed_rpm"), s)?;
                let f = check_number(format!("{key}.frequency_hz"), f)?;
                let expected = s / 60.0;
                if (f - expected).abs() > FREQUENCY_SPEED_MISMATCH * expected.max(1e-9) {
                    return Err(TreatmentError::Mismatch {
                        key: key.to_string(),
                        frequency_hz: f,
                        speed_rpm: s,
                    });
                }
                (s, f)
            }
        };
        if (speed_rpm > 0.0) != (amplitude_mm > 0.0) {
            return Err(TreatmentError::ZeroMix {
                key: key.to_string(),
            });
        }
        self.tolerance.validate(key)?;
        Ok(Treatment {
            name: self.name.clone(),
            frequency_hz,
            speed_rpm,
            amplitude_mm,
            tolerance: self.tolerance,
        })
    }
}

/// The outcome of checking a measured excitation against a treatment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ExcitationCheck {
    /// Achieved speed within tolerance?
    pub speed_ok: bool,
    /// Measured amplitude within tolerance?
    pub amplitude_ok: bool,
    /// Plain-word reasons for any failure, empty when both pass.
    pub reasons: Vec<String>,
}

impl ExcitationCheck {
    /// Both within tolerance?
    pub fn ok(&self) -> bool {
        self.speed_ok && self.amplitude_ok
    }
}

impl Treatment {
    /// Does the treatment vibrate at all?
    pub fn vibrates(&self) -> bool {
        self.speed_rpm > 0.0
    }

    /// Nominal peak acceleration (2πf)²A, m/s².
    pub fn peak_acceleration_m_per_s2(&self) -> f64 {
        let omega = 2.0 * std::f64::consts::PI * self.frequency_hz;
        omega * omega * self.amplitude_mm / 1000.0
    }

    /// Check an achieved speed and a measured amplitude; a missing measurement (`None`) fails.
    pub fn check(
        &self,
        achieved_speed_rpm: Option<f64>,
        measured_amplitude_mm: Option<f64>,
    ) -> ExcitationCheck {
        let tol = &self.tolerance;
        let mut reasons = Vec::new();
        let speed_allowed = (self.speed_rpm * tol.speed_percent / 100.0).max(tol.speed_floor_rpm);
        let speed_ok = match achieved_speed_rpm {
            Some(s) if s.is_finite() => {
                let ok = (s - self.speed_rpm).abs() <= speed_allowed;
                if !ok {
                    reasons.push(format!(
                        "speed {s:.1} r/min outside {:.1} ± {speed_allowed:.1} r/min",
                        self.speed_rpm
                    ));
                }
                ok
            }
            _ => {
                reasons.push("no achieved speed measured".to_string());
                false
            }
        };
        let amp_allowed =
            (self.amplitude_mm * tol.amplitude_percent / 100.0).max(tol.amplitude_floor_mm);
        let amplitude_ok = match measured_amplitude_mm {
            Some(a) if a.is_finite() => {
                let ok = (a - self.amplitude_mm).abs() <= amp_allowed;
                if !ok {
                    reasons.push(format!(
                        "amplitude {a:.3} mm outside {:.3} ± {amp_allowed:.3} mm",
                        self.amplitude_mm
                    ));
                }
                ok
            }
            _ => {
                reasons.push("no amplitude measured".to_string());
                false
            }
        };
        ExcitationCheck {
            speed_ok,
            amplitude_ok,
            reasons,
        }
    }
}

/// The study's three treatments, in the order of its Table 14.
pub fn study_treatments() -> Vec<Treatment> {
    let tolerance = Tolerance::default();
    vec![
        Treatment {
            name: "58.33Hz/1.2mm".to_string(),
            frequency_hz: 3500.0 / 60.0,
            speed_rpm: 3500.0,
            amplitude_mm: 1.2,
            tolerance,
        },
        Treatment {
            name: "29.17Hz/0.2mm".to_string(),
            frequency_hz: 1750.0 / 60.0,
            speed_rpm: 1750.0,
            amplitude_mm: 0.2,
            tolerance,
        },
        Treatment {
            name: "no-vibration".to_string(),
            frequency_hz: 0.0,
            speed_rpm: 0.0,
            amplitude_mm: 0.0,
            tolerance,
        },
    ]
}

/// A treatment from its name: one of the study's three ([`study_treatments`]), or any name of the
/// `<f>Hz/<A>mm` form ([`factorial_name`]'s, e.g. `40Hz/0.5mm`; speed = 60 f), with the default
/// tolerance. Anything else, a negative or non-finite number, or a vibration with zero amplitude
/// (or the reverse), is refused.
pub fn treatment_from_name(name: &str) -> Result<Treatment, TreatmentError> {
    let name = name.trim();
    if let Some(t) = study_treatments().into_iter().find(|t| t.name == name) {
        return Ok(t);
    }
    let unknown = || TreatmentError::UnknownName {
        name: name.to_string(),
    };
    let (f, a) = name.split_once("Hz/").ok_or_else(unknown)?;
    let a = a.strip_suffix("mm").ok_or_else(unknown)?;
    let number = |s: &str| {
        s.trim()
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite() && *v >= 0.0)
    };
    let (frequency_hz, amplitude_mm) = match (number(f), number(a)) {
        (Some(f), Some(a)) => (f, a),
        _ => return Err(unknown()),
    };
    TreatmentSpec {
        name: name.to_string(),
        frequency_hz: Some(frequency_hz),
        speed_rpm: None,
        amplitude_mm,
        tolerance: Tolerance::default(),
    }
    .validate(name)
}

/// The name of a full-factorial cell: `<f>Hz/<A>mm` with the frequency to 2 decimals.
pub fn factorial_name(speed_rpm: f64, amplitude_mm: f64) -> String {
    format!("{:.2}Hz/{}mm", speed_rpm / 60.0, amplitude_mm)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn study_treatments_match_the_paper() {
        let t = study_treatments();
        assert_eq!(t.len(), 3);
        assert!((t[0].frequency_hz - 58.33).abs() < 0.01);
        assert!((t[1].frequency_hz - 29.17).abs() < 0.01);
        assert!((t[0].peak_acceleration_m_per_s2() - 161.2).abs() < 0.1);
        assert!((t[1].peak_acceleration_m_per_s2() - 6.72).abs() < 0.01);
        assert!(!t[2].vibrates());
        assert_eq!(factorial_name(3500.0, 1.2), t[0].name);
        assert_eq!(factorial_name(1750.0, 0.2), t[1].name);
    }

    #[test]
    fn check_flags_out_of_tolerance() {
        let t = &study_treatments()[0];
        assert!(t.check(Some(3490.0), Some(1.18)).ok());
        let c = t.check(Some(3300.0), Some(1.18));
        assert!(!c.speed_ok && c.amplitude_ok);
        assert!(c.reasons[0].contains("speed 3300.0"));
        let c = t.check(Some(3500.0), Some(0.9));
        assert!(!c.amplitude_ok);
        assert!(!t.check(None, Some(1.2)).ok());
        assert!(!t.check(Some(3500.0), Some(f64::NAN)).ok());
        let none = &study_treatments()[2];
        assert!(none.check(Some(0.0), Some(0.01)).ok());
        assert!(!none.check(Some(0.0), Some(0.2)).ok());
    }

    #[test]
    fn treatments_from_names() {
        // the study's names give the study's treatments (speed 3500, not 58.33 × 60)
        for t in study_treatments() {
            assert_eq!(treatment_from_name(&t.name).unwrap(), t);
        }
        let t = treatment_from_name("40Hz/0.5mm").unwrap();
        assert_eq!(
            (t.frequency_hz, t.speed_rpm, t.amplitude_mm),
            (40.0, 2400.0, 0.5)
        );
        assert_eq!(t.tolerance, Tolerance::default());
        for bad in [
            "fast",
            "58.33Hz",
            "58.33Hz/1.2",
            "xHz/1mm",
            "-5Hz/1mm",
            "NaNHz/1mm",
            "",
        ] {
            let e = treatment_from_name(bad).unwrap_err();
            assert!(
                matches!(e, TreatmentError::UnknownName { .. }),
                "{bad}: {e}"
            );
            assert!(e.to_string().contains("unknown treatment"), "{e}");
        }
        // vibration without amplitude is a definition error, not an unknown name
        assert!(matches!(
            treatment_from_name("40Hz/0mm"),
            Err(TreatmentError::ZeroMix { .. })
        ));
    }

    #[test]
    fn spec_validation() {
        let spec = TreatmentSpec {
            name: "x".into(),
            frequency_hz: None,
            speed_rpm: Some(3000.0),
            amplitude_mm: 0.5,
            tolerance: Tolerance::default(),
        };
        let t = spec.validate("treatment[0]").unwrap();
        assert_eq!(t.frequency_hz, 50.0);
        let bad = TreatmentSpec {
            frequency_hz: Some(40.0),
            ..spec.clone()
        };
        let e = bad.validate("treatment[0]").unwrap_err();
        assert!(e.to_string().starts_with("treatment[0]:"), "{e}");
        let bad = TreatmentSpec {
            amplitude_mm: 0.0,
            ..spec.clone()
        };
        assert!(matches!(
            bad.validate("k"),
            Err(TreatmentError::ZeroMix { .. })
        ));
        let bad = TreatmentSpec {
            speed_rpm: Some(-1.0),
            ..spec
        };
        assert!(bad
            .validate("t")
            .unwrap_err()
            .to_string()
            .contains("t.speed_rpm"));
    }
}
