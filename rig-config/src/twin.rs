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
//! ```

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

impl Default for TwinConfig {
    fn default() -> Self {
        Self::STUDY
    }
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
    fn missing_file_names_it() {
        let e = TwinConfig::load(std::path::Path::new("/nonexistent/rig.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("/nonexistent/rig.toml"), "{e}");
    }
}
