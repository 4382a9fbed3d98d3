//! The `[twin]` section: the digital twin's materials and contact coefficients.
//!
//! The defaults are the study's Table 1 (urea and polypropylene) and its calibrated contact
//! coefficients (Table 9); the DEM engine (`sim-twin`) builds its material table from this
//! schema, so a rig file can override any one value. Every number is checked: NaN, infinite,
//! negative or out-of-range values are refused with the key named, e.g.
//! `twin.particle.shear_modulus_pa = NaN: must be finite and > 0`.
//!
//! ```toml
//! [twin]
//! particle_radius_m = 0.8475e-3
//! rayleigh_fraction = 0.2
//!
//! [twin.particle]            # urea (Table 1)
//! density_kg_per_m3 = 1236.0
//! shear_modulus_pa = 2.8e7
//! poisson_ratio = 0.4
//!
//! [twin.wall]                # polypropylene (Table 1)
//! density_kg_per_m3 = 910.0
//! shear_modulus_pa = 7.0e8
//! poisson_ratio = 0.45
//!
//! [twin.particle_particle]   # urea–urea, calibrated
//! restitution = 0.39
//! static_friction = 0.30
//! rolling_friction = 0.49
//! surface_energy_j_per_m2 = 0.0
//!
//! [twin.particle_wall]       # urea–PP, calibrated
//! restitution = 0.24
//! static_friction = 0.57
//! rolling_friction = 0.21
//! surface_energy_j_per_m2 = 0.0
//!
//! [twin.prediction]          # how the scaled hopper runs (TwinPrediction)
//! coarse_graining = 3.0      # particles k times larger
//! shear_modulus_factor = 0.01
//! # slice_width_mm = 30.0    # a walled slice of the hopper instead of all of it
//! charge_g = 1000.0
//! # duration_s = 30.0        # default: the campaign's collection time (30 s by hand)
//! settle_max_s = 2.0
//! threads = 2                # threads of one twin run
//! workers = 1                # twin runs at once beside a campaign
//! first_runs = 2             # completed runs whose measured excitation a treatment's twin takes
//! ```
//!
//! [`TwinConfig`] holds the materials and contacts (what a calibration changes);
//! [`TwinPrediction`] how the twin's prediction is run (scale, slice, charge, duration, threads).

use serde::Deserialize;

/// A `[twin]` value that is wrong: the full key, the value and what is allowed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{key} = {value}: {allowed}")]
pub struct TwinConfigError {
    /// The full key, e.g. `twin.particle.shear_modulus_pa`.
    pub key: String,
    /// The value given.
    pub value: f64,
    /// What is allowed.
    pub allowed: &'static str,
}

/// Any error reading a twin configuration (file, TOML or a value).
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum TwinLoadError {
    /// The file could not be read.
    #[error("config {path}: {source}")]
    Read {
        /// The file.
        path: String,
        /// Why.
        source: std::io::Error,
    },
    /// The TOML does not parse, or has unknown keys in `[twin]`.
    #[error("config {path}: {message}")]
    Toml {
        /// The file (or `<text>`).
        path: String,
        /// The parser's message.
        message: String,
    },
    /// A value is out of range.
    #[error("config {path}: {source}")]
    Value {
        /// The file (or `<text>`).
        path: String,
        /// Which key and why.
        source: TwinConfigError,
    },
}

/// A bulk material.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TwinMaterial {
    /// Density, kg/m³.
    pub density_kg_per_m3: f64,
    /// Shear modulus G, Pa.
    pub shear_modulus_pa: f64,
    /// Poisson's ratio ν, in [0, 0.5).
    pub poisson_ratio: f64,
}

impl TwinMaterial {
    /// The study's urea (Table 1): ρ 1236 kg/m³, G 2.8e7 Pa, ν 0.4.
    pub const UREA: Self = Self {
        density_kg_per_m3: 1236.0,
        shear_modulus_pa: 2.8e7,
        poisson_ratio: 0.4,
    };
    /// The study's polypropylene (Table 1): ρ 910 kg/m³, G 7e8 Pa, ν 0.45.
    pub const POLYPROPYLENE: Self = Self {
        density_kg_per_m3: 910.0,
        shear_modulus_pa: 7e8,
        poisson_ratio: 0.45,
    };

    fn check(&self, table: &str) -> Result<(), TwinConfigError> {
        positive(format!("{table}.density_kg_per_m3"), self.density_kg_per_m3)?;
        positive(format!("{table}.shear_modulus_pa"), self.shear_modulus_pa)?;
        let nu = self.poisson_ratio;
        if !(nu.is_finite() && (0.0..0.5).contains(&nu)) {
            return Err(TwinConfigError {
                key: format!("{table}.poisson_ratio"),
                value: nu,
                allowed: "must be in [0, 0.5)",
            });
        }
        Ok(())
    }
}

impl Default for TwinMaterial {
    fn default() -> Self {
        Self::UREA
    }
}

/// The contact coefficients of one material pair.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TwinInteraction {
    /// Coefficient of restitution e, in (0, 1].
    pub restitution: f64,
    /// Coefficient of static friction μs, ≥ 0.
    pub static_friction: f64,
    /// Coefficient of rolling friction μr, ≥ 0.
    pub rolling_friction: f64,
    /// JKR surface energy γ, J/m², ≥ 0 (0: plain Hertz–Mindlin).
    #[serde(default)]
    pub surface_energy_j_per_m2: f64,
}

impl TwinInteraction {
    /// Calibrated urea–urea (Table 9): e 0.39, μs 0.30, μr 0.49.
    pub const UREA_UREA: Self = Self {
        restitution: 0.39,
        static_friction: 0.30,
        rolling_friction: 0.49,
        surface_energy_j_per_m2: 0.0,
    };
    /// Calibrated urea–PP (Table 9): e 0.24, μs 0.57, μr 0.21.
    pub const UREA_PP: Self = Self {
        restitution: 0.24,
        static_friction: 0.57,
        rolling_friction: 0.21,
        surface_energy_j_per_m2: 0.0,
    };

    fn check(&self, table: &str) -> Result<(), TwinConfigError> {
        let e = self.restitution;
        if !(e > 0.0 && e <= 1.0) {
            return Err(TwinConfigError {
                key: format!("{table}.restitution"),
                value: e,
                allowed: "must be in (0, 1]",
            });
        }
        non_negative(format!("{table}.static_friction"), self.static_friction)?;
        non_negative(format!("{table}.rolling_friction"), self.rolling_friction)?;
        non_negative(
            format!("{table}.surface_energy_j_per_m2"),
            self.surface_energy_j_per_m2,
        )
    }
}

/// An interaction table as written: every key optional, missing ones from the default pair.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawInteraction {
    restitution: Option<f64>,
    static_friction: Option<f64>,
    rolling_friction: Option<f64>,
    surface_energy_j_per_m2: Option<f64>,
}

impl RawInteraction {
    fn over(self, d: TwinInteraction) -> TwinInteraction {
        TwinInteraction {
            restitution: self.restitution.unwrap_or(d.restitution),
            static_friction: self.static_friction.unwrap_or(d.static_friction),
            rolling_friction: self.rolling_friction.unwrap_or(d.rolling_friction),
            surface_energy_j_per_m2: self
                .surface_energy_j_per_m2
                .unwrap_or(d.surface_energy_j_per_m2),
        }
    }
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMaterial {
    density_kg_per_m3: Option<f64>,
    shear_modulus_pa: Option<f64>,
    poisson_ratio: Option<f64>,
}

impl RawMaterial {
    fn over(self, d: TwinMaterial) -> TwinMaterial {
        TwinMaterial {
            density_kg_per_m3: self.density_kg_per_m3.unwrap_or(d.density_kg_per_m3),
            shear_modulus_pa: self.shear_modulus_pa.unwrap_or(d.shear_modulus_pa),
            poisson_ratio: self.poisson_ratio.unwrap_or(d.poisson_ratio),
        }
    }
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTwin {
    particle_radius_m: Option<f64>,
    rayleigh_fraction: Option<f64>,
    #[serde(default)]
    prediction: RawPrediction,
    #[serde(default)]
    particle: RawMaterial,
    #[serde(default)]
    wall: RawMaterial,
    #[serde(default)]
    particle_particle: RawInteraction,
    #[serde(default)]
    particle_wall: RawInteraction,
}

#[derive(Debug, Default, Deserialize)]
struct RawFile {
    #[serde(default)]
    twin: RawTwin,
}

/// The twin's materials and contacts: particles (material 0) and walls (material 1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TwinConfig {
    /// Particle radius, m (the study: 0.8475e-3).
    pub particle_radius_m: f64,
    /// Time step as a fraction of the Rayleigh step, in (0, 1] (the study: 0.2).
    pub rayleigh_fraction: f64,
    /// The particle material (urea).
    pub particle: TwinMaterial,
    /// The wall material (polypropylene).
    pub wall: TwinMaterial,
    /// Particle–particle contacts.
    pub particle_particle: TwinInteraction,
    /// Particle–wall contacts (also used wall–wall, which never touch).
    pub particle_wall: TwinInteraction,
}

impl TwinConfig {
    /// The study's values: Table 1 materials, Table 9 calibrated coefficients, R 0.8475 mm,
    /// 20 % of the Rayleigh step.
    pub const STUDY: Self = Self {
        particle_radius_m: 0.8475e-3,
        rayleigh_fraction: 0.2,
        particle: TwinMaterial::UREA,
        wall: TwinMaterial::POLYPROPYLENE,
        particle_particle: TwinInteraction::UREA_UREA,
        particle_wall: TwinInteraction::UREA_PP,
    };

    /// Check every value; the error names the key.
    pub fn check(&self) -> Result<(), TwinConfigError> {
        positive("twin.particle_radius_m".into(), self.particle_radius_m)?;
        let f = self.rayleigh_fraction;
        if !(f > 0.0 && f <= 1.0) {
            return Err(TwinConfigError {
                key: "twin.rayleigh_fraction".into(),
                value: f,
                allowed: "must be in (0, 1]",
            });
        }
        self.particle.check("twin.particle")?;
        self.wall.check("twin.wall")?;
        self.particle_particle.check("twin.particle_particle")?;
        self.particle_wall.check("twin.particle_wall")
    }

    /// Parse the `[twin]` table of a TOML text (other tables are ignored; missing keys keep
    /// the study's values); `origin` names the text in errors.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, TwinLoadError> {
        let raw: RawFile = toml::from_str(text).map_err(|e| TwinLoadError::Toml {
            path: origin.to_string(),
            message: crate::toml_error_line(&e, text),
        })?;
        let t = raw.twin;
        let d = Self::STUDY;
        let c = Self {
            particle_radius_m: t.particle_radius_m.unwrap_or(d.particle_radius_m),
            rayleigh_fraction: t.rayleigh_fraction.unwrap_or(d.rayleigh_fraction),
            particle: t.particle.over(d.particle),
            wall: t.wall.over(d.wall),
            particle_particle: t.particle_particle.over(d.particle_particle),
            particle_wall: t.particle_wall.over(d.particle_wall),
        };
        c.check().map_err(|source| TwinLoadError::Value {
            path: origin.to_string(),
            source,
        })?;
        Ok(c)
    }

    /// Read a TOML file's `[twin]` table.
    pub fn load(path: &std::path::Path) -> Result<Self, TwinLoadError> {
        let shown = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| TwinLoadError::Read {
            path: shown.clone(),
            source,
        })?;
        Self::from_toml_str(&text, &shown)
    }
}

/// A `[twin]` key named that does not exist (for setting values by name).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("unknown [twin] key {key:?}: known keys are {}", TwinConfig::KEYS.join(", "))]
pub struct UnknownTwinKey {
    /// The name given.
    pub key: String,
}

impl TwinMaterial {
    fn slot(&mut self, field: &str) -> Option<&mut f64> {
        match field {
            "density_kg_per_m3" => Some(&mut self.density_kg_per_m3),
            "shear_modulus_pa" => Some(&mut self.shear_modulus_pa),
            "poisson_ratio" => Some(&mut self.poisson_ratio),
            _ => None,
        }
    }
}

impl TwinInteraction {
    fn slot(&mut self, field: &str) -> Option<&mut f64> {
        match field {
            "restitution" => Some(&mut self.restitution),
            "static_friction" => Some(&mut self.static_friction),
            "rolling_friction" => Some(&mut self.rolling_friction),
            "surface_energy_j_per_m2" => Some(&mut self.surface_energy_j_per_m2),
            _ => None,
        }
    }
}

impl TwinConfig {
    /// Every numeric `[twin]` key, by its dotted name below `twin.`: the names
    /// [`TwinConfig::set`] and [`TwinConfig::get`] take (with or without the `twin.` prefix),
    /// and `rigd calibrate`'s factor names.
    pub const KEYS: &'static [&'static str] = &[
        "particle_radius_m",
        "rayleigh_fraction",
        "particle.density_kg_per_m3",
        "particle.shear_modulus_pa",
        "particle.poisson_ratio",
        "wall.density_kg_per_m3",
        "wall.shear_modulus_pa",
        "wall.poisson_ratio",
        "particle_particle.restitution",
        "particle_particle.static_friction",
        "particle_particle.rolling_friction",
        "particle_particle.surface_energy_j_per_m2",
        "particle_wall.restitution",
        "particle_wall.static_friction",
        "particle_wall.rolling_friction",
        "particle_wall.surface_energy_j_per_m2",
    ];

    fn slot(&mut self, key: &str) -> Option<&mut f64> {
        let name = key.strip_prefix("twin.").unwrap_or(key);
        match name.split_once('.') {
            None => match name {
                "particle_radius_m" => Some(&mut self.particle_radius_m),
                "rayleigh_fraction" => Some(&mut self.rayleigh_fraction),
                _ => None,
            },
            Some(("particle", f)) => self.particle.slot(f),
            Some(("wall", f)) => self.wall.slot(f),
            Some(("particle_particle", f)) => self.particle_particle.slot(f),
            Some(("particle_wall", f)) => self.particle_wall.slot(f),
            Some(_) => None,
        }
    }

    /// The value of a key by its dotted name (`particle_wall.rolling_friction`).
    pub fn get(&self, key: &str) -> Result<f64, UnknownTwinKey> {
        let mut c = *self;
        c.slot(key).map(|v| *v).ok_or_else(|| UnknownTwinKey {
            key: key.to_string(),
        })
    }

    /// Set a key by its dotted name. The value is not checked here: [`TwinConfig::check`]
    /// does that for the whole set.
    pub fn set(&mut self, key: &str, value: f64) -> Result<(), UnknownTwinKey> {
        let slot = self.slot(key).ok_or_else(|| UnknownTwinKey {
            key: key.to_string(),
        })?;
        *slot = value;
        Ok(())
    }

    /// A TOML `[twin]` fragment setting `keys` to this configuration's values (tables as
    /// [`TwinConfig::from_toml_str`] reads them; every other key keeps its default), preceded
    /// by `comment` lines.
    pub fn toml_fragment(&self, keys: &[&str], comment: &str) -> Result<String, UnknownTwinKey> {
        let mut top: Vec<(String, f64)> = Vec::new();
        let mut tables: Vec<(String, Vec<(String, f64)>)> = Vec::new();
        for key in keys {
            let v = self.get(key)?;
            let name = key.strip_prefix("twin.").unwrap_or(key);
            match name.split_once('.') {
                None => top.push((name.to_string(), v)),
                Some((t, f)) => match tables.iter_mut().find(|(n, _)| n == t) {
                    Some((_, fields)) => fields.push((f.to_string(), v)),
                    None => tables.push((t.to_string(), vec![(f.to_string(), v)])),
                },
            }
        }
        let mut out = String::new();
        for line in comment.lines() {
            out.push_str("# ");
            out.push_str(line);
            out.push('\n');
        }
        out.push_str("[twin]\n");
        for (k, v) in &top {
            out.push_str(&format!("{k} = {}\n", toml_float(*v)));
        }
        for (t, fields) in &tables {
            out.push_str(&format!("\n[twin.{t}]\n"));
            for (k, v) in fields {
                out.push_str(&format!("{k} = {}\n", toml_float(*v)));
            }
        }
        Ok(out)
    }
}

/// A float as TOML writes it (always with a decimal point or exponent).
fn toml_float(v: f64) -> String {
    let s = format!("{v:?}");
    if s.contains('.') || s.contains('e') || s.contains("inf") || s.contains("NaN") {
        s
    } else {
        format!("{s}.0")
    }
}

impl Default for TwinConfig {
    fn default() -> Self {
        Self::STUDY
    }
}

/// How the twin runs a prediction (`[twin.prediction]`): the scaled model's size and the work it
/// may take. The physics checks (the outlet at least 5 particle diameters wide, the step
/// resolving the vibration) are sim-twin's, on the case these settings make.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TwinPrediction {
    /// Coarse-graining factor k ≥ 1 (particles k times the configured radius).
    pub coarse_graining: f64,
    /// Factor on both shear moduli, in (0, 1].
    pub shear_modulus_factor: f64,
    /// Keep only a walled slice |y| ≤ W/2 of the hopper, mm (None: the whole hopper).
    pub slice_width_mm: Option<f64>,
    /// Charge loaded into the hopper, g.
    pub charge_g: f64,
    /// Simulated metering time, s (None: the campaign's collection time; 30 s by hand).
    pub duration_s: Option<f64>,
    /// Longest settling before metering, s.
    pub settle_max_s: f64,
    /// Threads of one twin run.
    pub threads: usize,
    /// Twin runs at once beside a campaign.
    pub workers: usize,
    /// Completed (valid) runs of a treatment whose measured excitation its twin run takes.
    pub first_runs: usize,
}

impl TwinPrediction {
    /// The rig's defaults: k = 3, moduli / 100, the whole hopper, 1 kg, 2 s of settling at
    /// most, 2 threads, 1 worker, the first 2 completed runs.
    pub const RIG: Self = Self {
        coarse_graining: 3.0,
        shear_modulus_factor: 0.01,
        slice_width_mm: None,
        charge_g: 1000.0,
        duration_s: None,
        settle_max_s: 2.0,
        threads: 2,
        workers: 1,
        first_runs: 2,
    };

    /// Check every value; the error names the key.
    pub fn check(&self) -> Result<(), TwinConfigError> {
        let t = "twin.prediction";
        let k = self.coarse_graining;
        if !(k.is_finite() && k >= 1.0) {
            return Err(TwinConfigError {
                key: format!("{t}.coarse_graining"),
                value: k,
                allowed: "must be finite and >= 1 (1 = unscaled)",
            });
        }
        let g = self.shear_modulus_factor;
        if !(g.is_finite() && g > 0.0 && g <= 1.0) {
            return Err(TwinConfigError {
                key: format!("{t}.shear_modulus_factor"),
                value: g,
                allowed: "must be in (0, 1]",
            });
        }
        if let Some(w) = self.slice_width_mm {
            positive(format!("{t}.slice_width_mm"), w)?;
        }
        positive(format!("{t}.charge_g"), self.charge_g)?;
        if let Some(d) = self.duration_s {
            positive(format!("{t}.duration_s"), d)?;
        }
        positive(format!("{t}.settle_max_s"), self.settle_max_s)?;
        for (key, v, max) in [
            ("threads", self.threads, 64),
            ("workers", self.workers, 16),
            ("first_runs", self.first_runs, 1000),
        ] {
            if !(1..=max).contains(&v) {
                return Err(TwinConfigError {
                    key: format!("{t}.{key}"),
                    value: v as f64,
                    allowed: match key {
                        "threads" => "must be a whole number from 1 to 64",
                        "workers" => "must be a whole number from 1 to 16",
                        _ => "must be a whole number from 1 to 1000",
                    },
                });
            }
        }
        Ok(())
    }

    /// Parse the `[twin.prediction]` table of a TOML text (missing keys keep [`Self::RIG`]'s
    /// values; the rest of `[twin]` is checked too); `origin` names the text in errors.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, TwinLoadError> {
        TwinConfig::from_toml_str(text, origin)?;
        let raw: RawFile = toml::from_str(text).map_err(|e| TwinLoadError::Toml {
            path: origin.to_string(),
            message: crate::toml_error_line(&e, text),
        })?;
        let p = raw.twin.prediction;
        let d = Self::RIG;
        let whole = |key: &str, v: Option<i64>, dflt: usize| -> Result<usize, TwinLoadError> {
            match v {
                None => Ok(dflt),
                Some(n) => usize::try_from(n).map_err(|_| TwinLoadError::Value {
                    path: origin.to_string(),
                    source: TwinConfigError {
                        key: format!("twin.prediction.{key}"),
                        value: n as f64,
                        allowed: "must be a positive whole number",
                    },
                }),
            }
        };
        let c = Self {
            coarse_graining: p.coarse_graining.unwrap_or(d.coarse_graining),
            shear_modulus_factor: p.shear_modulus_factor.unwrap_or(d.shear_modulus_factor),
            slice_width_mm: p.slice_width_mm.or(d.slice_width_mm),
            charge_g: p.charge_g.unwrap_or(d.charge_g),
            duration_s: p.duration_s.or(d.duration_s),
            settle_max_s: p.settle_max_s.unwrap_or(d.settle_max_s),
            threads: whole("threads", p.threads, d.threads)?,
            workers: whole("workers", p.workers, d.workers)?,
            first_runs: whole("first_runs", p.first_runs, d.first_runs)?,
        };
        c.check().map_err(|source| TwinLoadError::Value {
            path: origin.to_string(),
            source,
        })?;
        Ok(c)
    }

    /// Read a TOML file's `[twin.prediction]` table.
    pub fn load(path: &std::path::Path) -> Result<Self, TwinLoadError> {
        let shown = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| TwinLoadError::Read {
            path: shown.clone(),
            source,
        })?;
        Self::from_toml_str(&text, &shown)
    }
}

impl Default for TwinPrediction {
    fn default() -> Self {
        Self::RIG
    }
}

/// `[twin.prediction]` as written: every key optional.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawPrediction {
    coarse_graining: Option<f64>,
    shear_modulus_factor: Option<f64>,
    slice_width_mm: Option<f64>,
    charge_g: Option<f64>,
    duration_s: Option<f64>,
    settle_max_s: Option<f64>,
    threads: Option<i64>,
    workers: Option<i64>,
    first_runs: Option<i64>,
}

fn positive(key: String, value: f64) -> Result<(), TwinConfigError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(TwinConfigError {
            key,
            value,
            allowed: "must be finite and > 0",
        })
    }
}

fn non_negative(key: String, value: f64) -> Result<(), TwinConfigError> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(TwinConfigError {
            key,
            value,
            allowed: "must be finite and >= 0",
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn empty_text_gives_the_study() {
        let c = TwinConfig::from_toml_str("", "t").unwrap();
        assert_eq!(c, TwinConfig::STUDY);
        assert!(TwinConfig::STUDY.check().is_ok());
        // other tables are not this parser's business
        let c = TwinConfig::from_toml_str("[devices.motor]\nbackend = \"sim\"\n", "t").unwrap();
        assert_eq!(c, TwinConfig::STUDY);
    }

    #[test]
    fn the_prediction_table_overrides_the_rig_defaults_and_names_bad_keys() {
        assert_eq!(
            TwinPrediction::from_toml_str("", "t").unwrap(),
            TwinPrediction::RIG
        );
        let p = TwinPrediction::from_toml_str(
            "[twin.prediction]\ncoarse_graining = 3.5\nslice_width_mm = 30.0\nduration_s = 2.0\nworkers = 2\n",
            "t",
        )
        .unwrap();
        assert_eq!(p.coarse_graining, 3.5);
        assert_eq!(p.slice_width_mm, Some(30.0));
        assert_eq!(p.duration_s, Some(2.0));
        assert_eq!(p.workers, 2);
        assert_eq!(p.charge_g, 1000.0);
        assert_eq!(p.first_runs, 2);
        // the materials parser takes the same file
        assert_eq!(
            TwinConfig::from_toml_str("[twin.prediction]\nthreads = 1\n", "t").unwrap(),
            TwinConfig::STUDY
        );
        for (text, key) in [
            (
                "[twin.prediction]\ncoarse_graining = 0.5\n",
                "twin.prediction.coarse_graining",
            ),
            (
                "[twin.prediction]\nshear_modulus_factor = 2.0\n",
                "twin.prediction.shear_modulus_factor",
            ),
            (
                "[twin.prediction]\ncharge_g = nan\n",
                "twin.prediction.charge_g",
            ),
            (
                "[twin.prediction]\nduration_s = -1.0\n",
                "twin.prediction.duration_s",
            ),
            (
                "[twin.prediction]\nthreads = 0\n",
                "twin.prediction.threads",
            ),
            (
                "[twin.prediction]\nworkers = -3\n",
                "twin.prediction.workers",
            ),
            (
                "[twin.prediction]\nfirst_runs = 0\n",
                "twin.prediction.first_runs",
            ),
            (
                "[twin.particle]\nshear_modulus_pa = -1.0\n",
                "twin.particle.shear_modulus_pa",
            ),
        ] {
            let e = TwinPrediction::from_toml_str(text, "rig.toml")
                .unwrap_err()
                .to_string();
            assert!(e.contains(key) && e.contains("rig.toml"), "{text}: {e}");
        }
        let e = TwinPrediction::from_toml_str("[twin.prediction]\nscale = 3\n", "rig.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("scale"), "{e}");
    }

    #[test]
    fn a_key_overrides_only_itself() {
        let c = TwinConfig::from_toml_str(
            "[twin.particle_particle]\nrolling_friction = 0.1\n[twin.wall]\nshear_modulus_pa = 1e8\n",
            "t",
        )
        .unwrap();
        assert_eq!(c.particle_particle.rolling_friction, 0.1);
        assert_eq!(c.particle_particle.restitution, 0.39);
        assert_eq!(c.wall.shear_modulus_pa, 1e8);
        assert_eq!(c.wall.poisson_ratio, 0.45);
        assert_eq!(c.particle_wall, TwinInteraction::UREA_PP);
    }

    #[test]
    fn nan_negative_and_out_of_range_name_the_key() {
        let cases = [
            (
                "[twin.particle]\nshear_modulus_pa = nan\n",
                "twin.particle.shear_modulus_pa",
            ),
            (
                "[twin.wall]\ndensity_kg_per_m3 = -1.0\n",
                "twin.wall.density_kg_per_m3",
            ),
            (
                "[twin.particle]\npoisson_ratio = 0.5\n",
                "twin.particle.poisson_ratio",
            ),
            (
                "[twin.particle_wall]\nstatic_friction = -0.2\n",
                "twin.particle_wall.static_friction",
            ),
            (
                "[twin.particle_particle]\nrestitution = 0.0\n",
                "twin.particle_particle.restitution",
            ),
            (
                "[twin.particle_particle]\nrolling_friction = inf\n",
                "twin.particle_particle.rolling_friction",
            ),
            (
                "[twin.particle_particle]\nsurface_energy_j_per_m2 = -0.1\n",
                "twin.particle_particle.surface_energy_j_per_m2",
            ),
            (
                "[twin]\nrayleigh_fraction = 1.5\n",
                "twin.rayleigh_fraction",
            ),
            (
                "[twin]\nparticle_radius_m = 0.0\n",
                "twin.particle_radius_m",
            ),
        ];
        for (text, key) in cases {
            let e = TwinConfig::from_toml_str(text, "rig.toml")
                .unwrap_err()
                .to_string();
            assert!(
                e.contains(key) && e.starts_with("config rig.toml: "),
                "{text}: {e}"
            );
            assert!(!e.contains('\n'), "one line: {e}");
        }
    }

    #[test]
    fn unknown_keys_and_bad_types_are_refused() {
        let e = TwinConfig::from_toml_str("[twin.particle]\nshear_modulus = 1e7\n", "t")
            .unwrap_err()
            .to_string();
        assert!(e.contains("shear_modulus"), "{e}");
        let e = TwinConfig::from_toml_str("[twin]\nrayleigh_fraction = \"big\"\n", "t")
            .unwrap_err()
            .to_string();
        assert!(e.contains("rayleigh_fraction"), "{e}");
    }

    #[test]
    fn keys_by_name_set_get_and_round_trip_through_a_fragment() {
        let mut c = TwinConfig::STUDY;
        for key in TwinConfig::KEYS {
            let v = c.get(key).unwrap();
            c.set(key, v * 0.5 + 0.01).unwrap();
            assert_eq!(
                c.get(&format!("twin.{key}")).unwrap(),
                v * 0.5 + 0.01,
                "{key}"
            );
        }
        let mut d = TwinConfig::STUDY;
        d.set("particle_wall.rolling_friction", 0.123).unwrap();
        d.set("twin.particle_particle.restitution", 0.45).unwrap();
        d.set("rayleigh_fraction", 0.1).unwrap();
        let text = d
            .toml_fragment(
                &[
                    "particle_wall.rolling_friction",
                    "particle_particle.restitution",
                    "rayleigh_fraction",
                ],
                "made by a test\nsecond line",
            )
            .unwrap();
        assert!(
            text.starts_with("# made by a test\n# second line\n[twin]\n"),
            "{text}"
        );
        assert_eq!(TwinConfig::from_toml_str(&text, "fragment").unwrap(), d);
        let e = d
            .set("particle_wall.friction", 1.0)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("\"particle_wall.friction\"") && e.contains("particle_wall.static_friction"),
            "{e}"
        );
        assert!(d.get("nozzle.size").is_err());
        assert!(d.get("particle_particle").is_err());
    }

    #[test]
    fn missing_file_names_it() {
        let e = TwinConfig::load(std::path::Path::new("/nonexistent/rig.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("/nonexistent/rig.toml"), "{e}");
    }
}
