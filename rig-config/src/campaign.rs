//! Campaign designs: which treatments, how many replicates, in what run order, and the
//! replicate procedure's settings.
//!
//! A campaign is written in TOML ([`CampaignSpec`], parsed with [`CampaignSpec::from_toml`]) or
//! built from the command line, then validated into a [`Campaign`]. [`Campaign::plan`] turns it
//! into the run order: completely randomised from a stored seed, blocked (every block holds each
//! treatment once, randomised within the block), or as listed. The generator is
//! [`SplitMix64`], fixed here so that a stored seed gives the same order in every version.
//!
//! ```toml
//! name = "study-replication"
//! replicates = 20                 # per treatment; default 20
//! order = "randomised"            # "randomised" | "blocked" | "listed"
//! seed = 42                       # optional; chosen and stored by the runner if absent
//! treatments = ["58.33Hz/1.2mm", "29.17Hz/0.2mm", "no-vibration"]
//!
//! [procedure]                     # all optional
//! settle_s = 150
//! collect_s = 30
//! charge_kg = 1.0
//! load = "confirm"                # or "load-cell"
//!
//! [[treatment]]                   # extra (or overriding) treatment definitions
//! name = "40Hz/0.5mm"
//! speed_rpm = 2400
//! amplitude_mm = 0.5
//!
//! [factorial]                     # speed × amplitude: frequency and amplitude independently
//! speeds_rpm = [1750, 3500]
//! amplitudes_mm = [0.2, 1.2]
//! control = true                  # add the no-vibration treatment
//!
//! [metadata]
//! operator = "A. Tech"
//! urea_lot = "L-2026-03"
//! fresh_urea = true
//! ```
//! Without `treatments`, `[[treatment]]` or `[factorial]`, a campaign runs the study's three
//! treatments ([`crate::treatment::study_treatments`]).

use crate::treatment::{
    factorial_name, study_treatments, Treatment, TreatmentError, TreatmentSpec,
};
use serde::{Deserialize, Serialize};
use std::collections::BTreeSet;

/// Replicates per treatment when none is given (the study's 20).
pub const DEFAULT_REPLICATES: u32 = 20;

/// How runs are ordered.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum RunOrder {
    /// Completely randomised from the seed.
    #[default]
    #[serde(alias = "randomized", alias = "random")]
    Randomised,
    /// Blocks of one run per treatment, randomised within each block.
    Blocked,
    /// As listed: all replicates of the first treatment, then the next.
    Listed,
}

impl RunOrder {
    /// The TOML / CLI word for this order.
    pub fn as_str(self) -> &'static str {
        match self {
            RunOrder::Randomised => "randomised",
            RunOrder::Blocked => "blocked",
            RunOrder::Listed => "listed",
        }
    }
}

impl std::str::FromStr for RunOrder {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "randomised" | "randomized" | "random" => Ok(Self::Randomised),
            "blocked" => Ok(Self::Blocked),
            "listed" => Ok(Self::Listed),
            other => Err(format!(
                "unknown run order {other:?} (expected randomised, blocked or listed)"
            )),
        }
    }
}

/// How the procedure learns the hopper has been loaded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum LoadDetection {
    /// The operator confirms on the CLI or the web.
    #[default]
    Confirm,
    /// A hopper load cell sees the charge arrive.
    LoadCell,
}

/// Settings of the replicate procedure.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ProcedureSpec {
    /// Mass of urea loaded per replicate, kg.
    pub charge_kg: f64,
    /// How loading is detected.
    pub load: LoadDetection,
    /// With a load cell: fraction of the charge that counts as loaded (0–1).
    pub load_fraction: f64,
    /// Time the bed is left to settle after loading, s.
    pub settle_s: f64,
    /// Collection time with vibration and metering running, s.
    pub collect_s: f64,
    /// Metering-wheel speed, r/min.
    pub metering_speed_rpm: f64,
    /// How long the motor may take to reach its speed before collection, s.
    pub spinup_timeout_s: f64,
    /// How long to wait for a stable balance reading, s.
    pub stable_timeout_s: f64,
    /// Attempts per planned replicate (flagged or aborted runs are repeated up to this).
    pub max_attempts: u32,
}

impl Default for ProcedureSpec {
    fn default() -> Self {
        Self {
            charge_kg: 1.0,
            load: LoadDetection::Confirm,
            load_fraction: 0.95,
            settle_s: 150.0,
            collect_s: 30.0,
            metering_speed_rpm: 30.0,
            spinup_timeout_s: 10.0,
            stable_timeout_s: 60.0,
            max_attempts: 3,
        }
    }
}

/// A speed × amplitude full-factorial design.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FactorialSpec {
    /// Motor speeds, r/min (each > 0).
    pub speeds_rpm: Vec<f64>,
    /// Amplitude settings, mm (each > 0).
    pub amplitudes_mm: Vec<f64>,
    /// Add the no-vibration control.
    #[serde(default)]
    pub control: bool,
}

/// Run metadata recorded with every run of the campaign (may be overridden per run).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct RunMetadata {
    /// Who ran it.
    pub operator: Option<String>,
    /// Urea lot.
    pub urea_lot: Option<String>,
    /// Fresh (true) or reused (false) urea.
    pub fresh_urea: Option<bool>,
    /// Lab temperature, °C (entered; a sensor reading overrides it).
    pub temperature_c: Option<f64>,
    /// Lab relative humidity, % (entered; a sensor reading overrides it).
    pub rh_percent: Option<f64>,
    /// Free text.
    pub notes: Option<String>,
}

/// A campaign as written in TOML, before validation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct CampaignSpec {
    /// Campaign name.
    #[serde(default)]
    pub name: Option<String>,
    /// Replicates per treatment.
    #[serde(default)]
    pub replicates: Option<u32>,
    /// Run order.
    #[serde(default)]
    pub order: RunOrder,
    /// Seed of the randomisation.
    #[serde(default)]
    pub seed: Option<u64>,
    /// Names of the treatments to run (built-in or defined under `[[treatment]]`).
    #[serde(default)]
    pub treatments: Option<Vec<String>>,
    /// Treatment definitions.
    #[serde(default, rename = "treatment", skip_serializing_if = "Vec::is_empty")]
    pub treatment_defs: Vec<TreatmentSpec>,
    /// Full-factorial design.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub factorial: Option<FactorialSpec>,
    /// Procedure settings.
    #[serde(default)]
    pub procedure: ProcedureSpec,
    /// Metadata for every run.
    #[serde(default)]
    pub metadata: RunMetadata,
}

/// What is wrong with a campaign.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum CampaignError {
    /// The TOML does not parse or does not fit the schema.
    #[error("campaign TOML: {0}")]
    Toml(String),
    /// A treatment name that is neither built in nor defined.
    #[error("{key}: unknown treatment {name:?} (known: {known})")]
    UnknownTreatment {
        /// TOML key where the name appears.
        key: String,
        /// The name.
        name: String,
        /// Known names, comma separated.
        known: String,
    },
    /// The same treatment twice.
    #[error("{key}: duplicate treatment {name:?}")]
    DuplicateTreatment {
        /// TOML key of the second occurrence.
        key: String,
        /// The name.
        name: String,
    },
    /// `replicates = 0`.
    #[error("{key}: replicates must be at least 1, got 0")]
    ZeroReplicates {
        /// TOML key.
        key: String,
    },
    /// No treatments at all.
    #[error("{key}: the campaign has no treatments")]
    NoTreatments {
        /// TOML key.
        key: String,
    },
    /// A treatment definition is wrong.
    #[error(transparent)]
    Treatment(#[from] TreatmentError),
    /// Some other value is out of range.
    #[error("{key}: {message}")]
    InvalidValue {
        /// TOML key.
        key: String,
        /// What is wrong.
        message: String,
    },
}

impl CampaignError {
    /// The TOML key at fault (`treatments[1]`, `procedure.settle_s`); `None` for a text that
    /// does not parse.
    pub fn key(&self) -> Option<&str> {
        match self {
            Self::Toml(_) => None,
            Self::UnknownTreatment { key, .. }
            | Self::DuplicateTreatment { key, .. }
            | Self::ZeroReplicates { key }
            | Self::NoTreatments { key }
            | Self::InvalidValue { key, .. } => Some(key),
            Self::Treatment(t) => Some(t.key()),
        }
    }
}

/// A validated campaign design.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Campaign {
    /// Name.
    pub name: String,
    /// Treatments in listed order.
    pub treatments: Vec<Treatment>,
    /// Replicates per treatment.
    pub replicates: u32,
    /// Run order kind.
    pub order: RunOrder,
    /// Seed, if fixed by the spec.
    pub seed: Option<u64>,
    /// Procedure settings.
    pub procedure: ProcedureSpec,
    /// Metadata for every run.
    pub metadata: RunMetadata,
}

/// One run of the plan.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct PlannedRun {
    /// Position in the run order, from 0.
    pub position: u32,
    /// Treatment name.
    pub treatment: String,
    /// Replicate number within the treatment, from 1.
    pub replicate: u32,
    /// Block number (blocked order; otherwise 0), from 1 when blocked.
    pub block: u32,
}

/// The run-order generator (re-exported from [`crate::rng`], the workspace's one PRNG).
pub use crate::rng::SplitMix64;

fn positive(key: String, value: f64, allow_zero: bool) -> Result<(), CampaignError> {
    let ok = value.is_finite() && (value > 0.0 || (allow_zero && value == 0.0));
    if ok {
        Ok(())
    } else {
        Err(CampaignError::InvalidValue {
            key,
            message: format!(
                "{value} is not a {} finite number",
                if allow_zero {
                    "non-negative"
                } else {
                    "positive"
                }
            ),
        })
    }
}

impl ProcedureSpec {
    /// Check every value is in range.
    pub fn validate(&self) -> Result<(), CampaignError> {
        positive("procedure.charge_kg".into(), self.charge_kg, false)?;
        positive("procedure.settle_s".into(), self.settle_s, true)?;
        positive("procedure.collect_s".into(), self.collect_s, false)?;
        positive(
            "procedure.metering_speed_rpm".into(),
            self.metering_speed_rpm,
            true,
        )?;
        positive(
            "procedure.spinup_timeout_s".into(),
            self.spinup_timeout_s,
            false,
        )?;
        positive(
            "procedure.stable_timeout_s".into(),
            self.stable_timeout_s,
            false,
        )?;
        if !(self.load_fraction > 0.0 && self.load_fraction <= 1.0) {
            return Err(CampaignError::InvalidValue {
                key: "procedure.load_fraction".into(),
                message: format!("{} is not in (0, 1]", self.load_fraction),
            });
        }
        if self.max_attempts == 0 {
            return Err(CampaignError::InvalidValue {
                key: "procedure.max_attempts".into(),
                message: "must be at least 1".into(),
            });
        }
        Ok(())
    }
}

impl CampaignSpec {
    /// Parse TOML text.
    pub fn from_toml(text: &str) -> Result<Self, CampaignError> {
        toml::from_str(text).map_err(|e| CampaignError::Toml(crate::toml_error_line(&e, text)))
    }

    /// Serialise to TOML (what is stored with a campaign).
    pub fn to_toml(&self) -> Result<String, CampaignError> {
        toml::to_string(self).map_err(|e| CampaignError::Toml(e.to_string()))
    }

    /// Validate into a [`Campaign`].
    pub fn validate(&self) -> Result<Campaign, CampaignError> {
        let replicates = self.replicates.unwrap_or(DEFAULT_REPLICATES);
        if replicates == 0 {
            return Err(CampaignError::ZeroReplicates {
                key: "replicates".into(),
            });
        }
        self.procedure.validate()?;

        // The catalogue: built-ins, overridden or extended by [[treatment]].
        let mut catalogue: Vec<Treatment> = study_treatments();
        let mut defined = BTreeSet::new();
        let mut defined_order = Vec::new();
        for (i, def) in self.treatment_defs.iter().enumerate() {
            let key = format!("treatment[{i}]");
            let t = def.validate(&key)?;
            if !defined.insert(t.name.clone()) {
                return Err(CampaignError::DuplicateTreatment {
                    key: format!("{key}.name"),
                    name: t.name,
                });
            }
            defined_order.push(t.name.clone());
            match catalogue.iter_mut().find(|c| c.name == t.name) {
                Some(slot) => *slot = t,
                None => catalogue.push(t),
            }
        }

        let mut chosen: Vec<Treatment> = Vec::new();
        let push = |chosen: &mut Vec<Treatment>, t: Treatment, key: String| {
            if chosen.iter().any(|c| c.name == t.name) {
                return Err(CampaignError::DuplicateTreatment { key, name: t.name });
            }
            chosen.push(t);
            Ok(())
        };
        if let Some(names) = &self.treatments {
            for (i, name) in names.iter().enumerate() {
                let key = format!("treatments[{i}]");
                let Some(t) = catalogue.iter().find(|c| &c.name == name) else {
                    return Err(CampaignError::UnknownTreatment {
                        key,
                        name: name.clone(),
                        known: catalogue
                            .iter()
                            .map(|c| c.name.as_str())
                            .collect::<Vec<_>>()
                            .join(", "),
                    });
                };
                push(&mut chosen, t.clone(), key)?;
            }
        } else if self.factorial.is_none() {
            if defined_order.is_empty() {
                chosen = study_treatments();
            } else {
                for name in &defined_order {
                    if let Some(t) = catalogue.iter().find(|c| &c.name == name) {
                        chosen.push(t.clone());
                    }
                }
            }
        }
        if let Some(f) = &self.factorial {
            if f.speeds_rpm.is_empty() {
                return Err(CampaignError::InvalidValue {
                    key: "factorial.speeds_rpm".into(),
                    message: "no speeds".into(),
                });
            }
            if f.amplitudes_mm.is_empty() {
                return Err(CampaignError::InvalidValue {
                    key: "factorial.amplitudes_mm".into(),
                    message: "no amplitudes".into(),
                });
            }
            for (i, s) in f.speeds_rpm.iter().enumerate() {
                positive(format!("factorial.speeds_rpm[{i}]"), *s, false)?;
            }
            for (i, a) in f.amplitudes_mm.iter().enumerate() {
                positive(format!("factorial.amplitudes_mm[{i}]"), *a, false)?;
            }
            for (i, s) in f.speeds_rpm.iter().enumerate() {
                for (j, a) in f.amplitudes_mm.iter().enumerate() {
                    let name = factorial_name(*s, *a);
                    let t = catalogue
                        .iter()
                        .find(|c| c.name == name)
                        .cloned()
                        .unwrap_or(Treatment {
                            name,
                            frequency_hz: s / 60.0,
                            speed_rpm: *s,
                            amplitude_mm: *a,
                            tolerance: Default::default(),
                        });
                    push(
                        &mut chosen,
                        t,
                        format!("factorial (speeds_rpm[{i}] × amplitudes_mm[{j}])"),
                    )?;
                }
            }
            if f.control {
                let control = catalogue
                    .iter()
                    .find(|c| c.name == "no-vibration")
                    .cloned()
                    .unwrap_or_else(|| study_treatments()[2].clone());
                push(&mut chosen, control, "factorial.control".into())?;
            }
        }
        if chosen.is_empty() {
            return Err(CampaignError::NoTreatments {
                key: "treatments".into(),
            });
        }
        let name = match &self.name {
            Some(n) if n.trim().is_empty() => {
                return Err(CampaignError::InvalidValue {
                    key: "name".into(),
                    message: "empty name".into(),
                })
            }
            Some(n) => n.clone(),
            None => "campaign".to_string(),
        };
        Ok(Campaign {
            name,
            treatments: chosen,
            replicates,
            order: self.order,
            seed: self.seed,
            procedure: self.procedure,
            metadata: self.metadata.clone(),
        })
    }
}

impl Campaign {
    /// Number of planned runs (treatments × replicates).
    pub fn run_count(&self) -> usize {
        self.treatments.len() * self.replicates as usize
    }

    /// Look a treatment up by name.
    pub fn treatment(&self, name: &str) -> Option<&Treatment> {
        self.treatments.iter().find(|t| t.name == name)
    }

    /// The run order for `seed` (ignored for listed order).
    pub fn plan(&self, seed: u64) -> Vec<PlannedRun> {
        let mut rng = SplitMix64::new(seed);
        let mut runs = Vec::with_capacity(self.run_count());
        match self.order {
            RunOrder::Listed | RunOrder::Randomised => {
                for t in &self.treatments {
                    for r in 1..=self.replicates {
                        runs.push((t.name.clone(), r, 0));
                    }
                }
                if self.order == RunOrder::Randomised {
                    rng.shuffle(&mut runs);
                }
            }
            RunOrder::Blocked => {
                for b in 1..=self.replicates {
                    let mut block: Vec<_> = self
                        .treatments
                        .iter()
                        .map(|t| (t.name.clone(), b, b))
                        .collect();
                    rng.shuffle(&mut block);
                    runs.extend(block);
                }
            }
        }
        runs.into_iter()
            .enumerate()
            .map(|(i, (treatment, replicate, block))| PlannedRun {
                position: i as u32,
                treatment,
                replicate,
                block,
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Campaign, CampaignError> {
        CampaignSpec::from_toml(text)?.validate()
    }

    #[test]
    fn default_is_the_study() {
        let c = parse("").unwrap();
        assert_eq!(c.treatments.len(), 3);
        assert_eq!(c.replicates, 20);
        assert_eq!(c.run_count(), 60);
        assert_eq!(c.procedure.settle_s, 150.0);
        assert_eq!(c.procedure.collect_s, 30.0);
        assert_eq!(c.order, RunOrder::Randomised);
    }

    #[test]
    fn randomised_plan_is_a_permutation_and_reproducible() {
        let c = parse("replicates = 5").unwrap();
        let a = c.plan(7);
        assert_eq!(a, c.plan(7));
        assert_ne!(a, c.plan(8));
        for t in &c.treatments {
            let mut reps: Vec<u32> = a
                .iter()
                .filter(|r| r.treatment == t.name)
                .map(|r| r.replicate)
                .collect();
            reps.sort();
            assert_eq!(reps, vec![1, 2, 3, 4, 5]);
        }
        // Not the listed order.
        let listed: Vec<_> = parse("replicates = 5\norder = \"listed\"").unwrap().plan(7);
        assert_ne!(
            a.iter().map(|r| &r.treatment).collect::<Vec<_>>(),
            listed.iter().map(|r| &r.treatment).collect::<Vec<_>>()
        );
        assert!(listed[..5].iter().all(|r| r.treatment == "58.33Hz/1.2mm"));
    }

    #[test]
    fn blocked_plan_has_each_treatment_once_per_block() {
        let c = parse("replicates = 4\norder = \"blocked\"").unwrap();
        let plan = c.plan(3);
        for (b, chunk) in plan.chunks(3).enumerate() {
            let names: BTreeSet<_> = chunk.iter().map(|r| r.treatment.as_str()).collect();
            assert_eq!(names.len(), 3);
            assert!(chunk.iter().all(|r| r.block == b as u32 + 1));
        }
    }

    #[test]
    fn factorial_crosses_speed_and_amplitude() {
        let c = parse(
            "[factorial]\nspeeds_rpm = [1750, 3500]\namplitudes_mm = [0.2, 1.2]\ncontrol = true",
        )
        .unwrap();
        let names: Vec<_> = c.treatments.iter().map(|t| t.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "29.17Hz/0.2mm",
                "29.17Hz/1.2mm",
                "58.33Hz/0.2mm",
                "58.33Hz/1.2mm",
                "no-vibration"
            ]
        );
        assert_eq!(c.treatments[1].speed_rpm, 1750.0);
        assert_eq!(c.treatments[1].amplitude_mm, 1.2);
    }

    #[test]
    fn bad_input_names_the_key() {
        let e = parse("treatments = [\"58.33Hz/1.2mm\", \"fast\"]").unwrap_err();
        assert!(matches!(e, CampaignError::UnknownTreatment { .. }));
        assert!(e
            .to_string()
            .starts_with("treatments[1]: unknown treatment \"fast\""));
        let e = parse("replicates = 0").unwrap_err();
        assert_eq!(
            e.to_string(),
            "replicates: replicates must be at least 1, got 0"
        );
        let e = parse("treatments = [\"no-vibration\", \"no-vibration\"]").unwrap_err();
        assert!(e.to_string().starts_with("treatments[1]: duplicate"));
        let e = parse(
            "[[treatment]]\nname=\"a\"\nspeed_rpm=100\namplitude_mm=1\n[[treatment]]\nname=\"a\"\nspeed_rpm=200\namplitude_mm=1",
        )
        .unwrap_err();
        assert!(
            e.to_string().starts_with("treatment[1].name: duplicate"),
            "{e}"
        );
        let e = parse("[procedure]\ncollect_s = 0").unwrap_err();
        assert!(e.to_string().starts_with("procedure.collect_s"));
        let e = parse("replicas = 3").unwrap_err();
        assert!(e.to_string().contains("replicas"), "{e}");
        let e = parse("[factorial]\nspeeds_rpm = [1750, 1750]\namplitudes_mm = [0.2]").unwrap_err();
        assert!(matches!(e, CampaignError::DuplicateTreatment { .. }));
    }

    #[test]
    fn defined_treatments_are_used_and_override() {
        let c = parse(
            "treatments = [\"no-vibration\", \"x\"]\n[[treatment]]\nname = \"x\"\nfrequency_hz = 40\namplitude_mm = 0.5\n[treatment.tolerance]\nspeed_percent = 1\n",
        )
        .unwrap();
        assert_eq!(c.treatments[1].speed_rpm, 2400.0);
        assert_eq!(c.treatments[1].tolerance.speed_percent, 1.0);
        assert_eq!(c.treatments[1].tolerance.amplitude_percent, 15.0);
    }

    #[test]
    fn spec_round_trips_through_toml() {
        let spec = CampaignSpec::from_toml(
            "name = \"n\"\nseed = 9\norder = \"blocked\"\n[factorial]\nspeeds_rpm = [1000]\namplitudes_mm = [0.3]\n[metadata]\noperator = \"me\"",
        )
        .unwrap();
        let back = CampaignSpec::from_toml(&spec.to_toml().unwrap()).unwrap();
        assert_eq!(spec, back);
    }

    /// Computed independently (a Python SplitMix64 + Fisher–Yates) from the generator's
    /// definition.
    const PINNED_42: &str = "29.17Hz/0.2mm 58.33Hz/1.2mm 58.33Hz/1.2mm 29.17Hz/0.2mm \
        58.33Hz/1.2mm 29.17Hz/0.2mm 58.33Hz/1.2mm no-vibration 29.17Hz/0.2mm 29.17Hz/0.2mm \
        29.17Hz/0.2mm 29.17Hz/0.2mm";
    const PINNED_BLOCKED_7: &str =
        "29.17Hz/0.2mm no-vibration 58.33Hz/1.2mm no-vibration 29.17Hz/0.2mm 58.33Hz/1.2mm";

    #[test]
    fn a_stored_seed_gives_the_same_order_in_every_version() {
        // Pinned: the run order of seed 42 (the README's main command) and of a blocked plan.
        let c = CampaignSpec::default().validate().unwrap();
        let order: Vec<String> = c
            .plan(42)
            .iter()
            .take(12)
            .map(|p| p.treatment.clone())
            .collect();
        assert_eq!(order.join(" "), PINNED_42);
        let b = CampaignSpec::from_toml("order = \"blocked\"\nreplicates = 2\n")
            .unwrap()
            .validate()
            .unwrap();
        let order: Vec<String> = b.plan(7).iter().map(|p| p.treatment.clone()).collect();
        assert_eq!(order.join(" "), PINNED_BLOCKED_7);
    }
}
