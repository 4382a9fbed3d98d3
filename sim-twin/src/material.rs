//! Materials, per-pair interaction coefficients and the derived contact constants
//! (E*, G*, β, …) of Hertz–Mindlin, as EDEM defines them (the study's contact model).
//!
//! The defaults (the study's Table 1 materials and calibrated coefficients) come from
//! rig-config's `[twin]` schema ([`rig_config::twin::TwinConfig`]); [`MaterialTable::from_twin`]
//! builds a table from a rig file's values.

use rig_config::twin::{TwinConfig, TwinInteraction, TwinMaterial};

use crate::error::{check_nonneg, SimError};

/// A bulk material (particles or walls).
#[derive(Debug, Clone, PartialEq)]
pub struct Material {
    /// Name for messages and output.
    pub name: String,
    /// Density, kg/m³ (walls: unused by the engine).
    pub density_kg_per_m3: f64,
    /// Shear modulus G, Pa.
    pub shear_modulus_pa: f64,
    /// Poisson's ratio ν, in [0, 0.5).
    pub poisson_ratio: f64,
}

impl Material {
    /// Young's modulus E = 2G(1+ν), Pa.
    pub fn youngs_modulus_pa(&self) -> f64 {
        2.0 * self.shear_modulus_pa * (1.0 + self.poisson_ratio)
    }
    /// A material from rig-config's `[twin]` values.
    pub fn from_twin(name: &str, m: &TwinMaterial) -> Self {
        Self {
            name: name.into(),
            density_kg_per_m3: m.density_kg_per_m3,
            shear_modulus_pa: m.shear_modulus_pa,
            poisson_ratio: m.poisson_ratio,
        }
    }
    /// The study's urea (rig-config default): ρ 1236 kg/m³, G 2.8e7 Pa, ν 0.4.
    pub fn urea() -> Self {
        Self::from_twin("urea", &TwinMaterial::UREA)
    }
    /// The study's polypropylene wall (rig-config default): ρ 910 kg/m³, G 7e8 Pa, ν 0.45.
    pub fn polypropylene() -> Self {
        Self::from_twin("polypropylene", &TwinMaterial::POLYPROPYLENE)
    }
}

/// What happens when two materials touch.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Interaction {
    /// Coefficient of restitution e, in (0, 1].
    pub restitution: f64,
    /// Coefficient of static (Coulomb) friction μs, ≥ 0.
    pub static_friction: f64,
    /// Coefficient of rolling friction μr, ≥ 0.
    pub rolling_friction: f64,
    /// JKR surface energy γ, J/m² (0: plain Hertz–Mindlin).
    pub surface_energy_j_per_m2: f64,
}

impl Interaction {
    /// Calibrated urea–urea (rig-config default): e 0.39, μs 0.30, μr 0.49, no cohesion.
    pub fn urea_urea() -> Self {
        TwinInteraction::UREA_UREA.into()
    }
    /// Calibrated urea–PP (rig-config default): e 0.24, μs 0.57, μr 0.21.
    pub fn urea_pp() -> Self {
        TwinInteraction::UREA_PP.into()
    }
}

impl From<TwinInteraction> for Interaction {
    fn from(t: TwinInteraction) -> Self {
        Self {
            restitution: t.restitution,
            static_friction: t.static_friction,
            rolling_friction: t.rolling_friction,
            surface_energy_j_per_m2: t.surface_energy_j_per_m2,
        }
    }
}

/// Constants a contact kernel needs for one material pair (derived once).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PairCoeffs {
    /// E*, Pa: 1/E* = (1−νi²)/Ei + (1−νj²)/Ej.
    pub e_star_pa: f64,
    /// G*, Pa: 1/G* = (2−νi)/Gi + (2−νj)/Gj.
    pub g_star_pa: f64,
    /// β = ln e / √(ln² e + π²) (≤ 0).
    pub beta: f64,
    /// −2√(5/6) β (≥ 0): damping = this × √(S m*) × relative velocity.
    pub damping_factor: f64,
    /// √(8G*/(2E*)): √(St m*) = this × √(Sn m*).
    pub st_over_sn_sqrt: f64,
    /// μs.
    pub static_friction: f64,
    /// μr.
    pub rolling_friction: f64,
    /// γ, J/m².
    pub surface_energy_j_per_m2: f64,
}

impl PairCoeffs {
    fn derive(a: &Material, b: &Material, it: &Interaction) -> Self {
        let ea = a.youngs_modulus_pa();
        let eb = b.youngs_modulus_pa();
        let e_star = 1.0
            / ((1.0 - a.poisson_ratio * a.poisson_ratio) / ea
                + (1.0 - b.poisson_ratio * b.poisson_ratio) / eb);
        let g_star = 1.0
            / ((2.0 - a.poisson_ratio) / a.shear_modulus_pa
                + (2.0 - b.poisson_ratio) / b.shear_modulus_pa);
        let ln_e = it.restitution.ln();
        let beta = ln_e / (ln_e * ln_e + std::f64::consts::PI * std::f64::consts::PI).sqrt();
        Self {
            e_star_pa: e_star,
            g_star_pa: g_star,
            beta,
            damping_factor: -2.0 * (5.0f64 / 6.0).sqrt() * beta,
            st_over_sn_sqrt: (4.0 * g_star / e_star).sqrt(),
            static_friction: it.static_friction,
            rolling_friction: it.rolling_friction,
            surface_energy_j_per_m2: it.surface_energy_j_per_m2,
        }
    }

    /// JKR cut-off contact radius a_c, m, for reduced radius `r_star_m` (0 without cohesion).
    pub fn jkr_cutoff_radius_m(&self, r_star_m: f64) -> f64 {
        let g = self.surface_energy_j_per_m2;
        if g <= 0.0 {
            return 0.0;
        }
        let pi = std::f64::consts::PI;
        (9.0 * pi * g * r_star_m * r_star_m / (2.0 * self.e_star_pa)
            * (0.75 - 1.0 / std::f64::consts::SQRT_2))
            .cbrt()
    }
    /// JKR cut-off overlap δc, m (≤ 0: a gap), for reduced radius `r_star_m`.
    pub fn jkr_cutoff_overlap_m(&self, r_star_m: f64) -> f64 {
        let g = self.surface_energy_j_per_m2;
        if g <= 0.0 {
            return 0.0;
        }
        let ac = self.jkr_cutoff_radius_m(r_star_m);
        ac * ac / r_star_m - (4.0 * std::f64::consts::PI * g * ac / self.e_star_pa).sqrt()
    }
}

/// All materials of a simulation and the interaction of every pair (symmetric).
#[derive(Debug, Clone)]
pub struct MaterialTable {
    materials: Vec<Material>,
    interactions: Vec<Interaction>,
    coeffs: Vec<PairCoeffs>,
}

impl MaterialTable {
    /// A table of `materials`, every pair starting as `default`.
    pub fn new(materials: Vec<Material>, default: Interaction) -> Result<Self, SimError> {
        if materials.is_empty() || materials.len() > u16::MAX as usize {
            return Err(SimError::Config(format!(
                "material table needs 1..{} materials, got {}",
                u16::MAX,
                materials.len()
            )));
        }
        for (i, m) in materials.iter().enumerate() {
            check_nonneg(
                format!("material {i} ({}) density_kg_per_m3", m.name),
                m.density_kg_per_m3,
                true,
            )?;
            check_nonneg(
                format!("material {i} ({}) shear_modulus_pa", m.name),
                m.shear_modulus_pa,
                true,
            )?;
            check_nonneg(
                format!("material {i} ({}) poisson_ratio", m.name),
                m.poisson_ratio,
                false,
            )?;
            if m.poisson_ratio >= 0.5 {
                return Err(SimError::InvalidParameter {
                    what: format!("material {i} ({}) poisson_ratio", m.name),
                    value: m.poisson_ratio,
                    hint: "must be in [0, 0.5)",
                });
            }
        }
        let n = materials.len();
        let mut t = Self {
            materials,
            interactions: vec![default; n * n],
            coeffs: Vec::new(),
        };
        validate_interaction(&default, "default")?;
        t.rederive();
        Ok(t)
    }

    /// The study's two materials (0 = urea, 1 = polypropylene) with its calibrated pairs:
    /// rig-config's defaults, [`TwinConfig::STUDY`].
    pub fn study() -> Self {
        Self::twin_unchecked(&TwinConfig::STUDY)
    }

    /// The table of a rig file's `[twin]` values: 0 = particles, 1 = walls; particle–wall
    /// coefficients also serve wall–wall (walls never touch). Values are checked again here.
    pub fn from_twin(c: &TwinConfig) -> Result<Self, SimError> {
        let mut t = Self::new(
            vec![
                Material::from_twin("particle", &c.particle),
                Material::from_twin("wall", &c.wall),
            ],
            c.particle_particle.into(),
        )?;
        t.set_interaction(0, 1, c.particle_wall.into())?;
        t.set_interaction(1, 1, c.particle_wall.into())?;
        Ok(t)
    }

    fn twin_unchecked(c: &TwinConfig) -> Self {
        let mut t = Self {
            materials: vec![
                Material::from_twin("urea", &c.particle),
                Material::from_twin("polypropylene", &c.wall),
            ],
            interactions: vec![c.particle_particle.into(); 4],
            coeffs: Vec::new(),
        };
        t.interactions[1] = c.particle_wall.into();
        t.interactions[2] = c.particle_wall.into();
        t.interactions[3] = c.particle_wall.into();
        t.rederive();
        t
    }

    /// Set the interaction of materials `a` and `b` (both orders).
    pub fn set_interaction(&mut self, a: usize, b: usize, it: Interaction) -> Result<(), SimError> {
        let n = self.materials.len();
        if a >= n || b >= n {
            return Err(SimError::Config(format!(
                "interaction {a}-{b}: material index out of range (table has {n})"
            )));
        }
        validate_interaction(&it, &format!("interaction {a}-{b}"))?;
        self.interactions[a * n + b] = it;
        self.interactions[b * n + a] = it;
        self.rederive();
        Ok(())
    }

    fn rederive(&mut self) {
        let n = self.materials.len();
        self.coeffs = (0..n * n)
            .map(|k| {
                PairCoeffs::derive(
                    &self.materials[k / n],
                    &self.materials[k % n],
                    &self.interactions[k],
                )
            })
            .collect();
    }

    /// Number of materials.
    pub fn len(&self) -> usize {
        self.materials.len()
    }
    /// Always false (a table has at least one material).
    pub fn is_empty(&self) -> bool {
        self.materials.is_empty()
    }
    /// Material `i`.
    pub fn material(&self, i: usize) -> Option<&Material> {
        self.materials.get(i)
    }
    /// Interaction of `a` and `b`.
    pub fn interaction(&self, a: usize, b: usize) -> Option<&Interaction> {
        let n = self.materials.len();
        (a < n && b < n).then(|| &self.interactions[a * n + b])
    }
    /// Derived constants of the pair `a`–`b` (panics never: indices are checked at set-up).
    #[inline(always)]
    pub fn coeffs(&self, a: usize, b: usize) -> &PairCoeffs {
        &self.coeffs[a * self.materials.len() + b]
    }
    /// True when some pair (particle or wall material) has JKR cohesion.
    pub fn any_cohesion(&self) -> bool {
        self.coeffs.iter().any(|c| c.surface_energy_j_per_m2 > 0.0)
    }
    /// Derived constants, if the indices exist.
    pub fn try_coeffs(&self, a: usize, b: usize) -> Option<&PairCoeffs> {
        let n = self.materials.len();
        (a < n && b < n).then(|| &self.coeffs[a * n + b])
    }
}

fn validate_interaction(it: &Interaction, who: &str) -> Result<(), SimError> {
    if !(it.restitution > 0.0 && it.restitution <= 1.0) {
        return Err(SimError::InvalidParameter {
            what: format!("{who} restitution"),
            value: it.restitution,
            hint: "must be in (0, 1]",
        });
    }
    check_nonneg(format!("{who} static_friction"), it.static_friction, false)?;
    check_nonneg(
        format!("{who} rolling_friction"),
        it.rolling_friction,
        false,
    )?;
    check_nonneg(
        format!("{who} surface_energy_j_per_m2"),
        it.surface_energy_j_per_m2,
        false,
    )?;
    Ok(())
}

/// Rayleigh time step π R √(ρ/G) / (0.1631 ν + 0.8766), s.
pub fn rayleigh_time_step_s(radius_m: f64, m: &Material) -> f64 {
    std::f64::consts::PI * radius_m * (m.density_kg_per_m3 / m.shear_modulus_pa).sqrt()
        / (0.1631 * m.poisson_ratio + 0.8766)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn study_constants_match_facts() {
        let t = MaterialTable::study();
        let uu = t.coeffs(0, 0);
        assert!(
            (uu.e_star_pa / 4.667e7 - 1.0).abs() < 1e-3,
            "{}",
            uu.e_star_pa
        );
        assert!(
            (uu.g_star_pa / 8.75e6 - 1.0).abs() < 1e-3,
            "{}",
            uu.g_star_pa
        );
        assert!((uu.beta / -0.28710 - 1.0).abs() < 1e-3, "{}", uu.beta);
        let up = t.coeffs(0, 1);
        assert!(
            (up.e_star_pa / 9.003e7 - 1.0).abs() < 1e-3,
            "{}",
            up.e_star_pa
        );
        assert!(
            (up.g_star_pa / 1.6847e7 - 1.0).abs() < 1e-3,
            "{}",
            up.g_star_pa
        );
        assert!((up.beta / -0.41359 - 1.0).abs() < 1e-3, "{}", up.beta);
        let tr = rayleigh_time_step_s(0.8475e-3, &Material::urea());
        assert!((tr / 1.878e-5 - 1.0).abs() < 2e-3, "{tr}");
    }

    #[test]
    fn jkr_cutoff_matches_facts() {
        let mut t = MaterialTable::study();
        let it = Interaction {
            surface_energy_j_per_m2: 0.3,
            ..Interaction::urea_urea()
        };
        t.set_interaction(0, 0, it).unwrap();
        let dc = t.coeffs(0, 0).jkr_cutoff_overlap_m(4.2375e-4);
        assert!((dc / -0.66e-6 - 1.0).abs() < 0.02, "{dc}");
    }

    #[test]
    fn defaults_come_from_rig_config_and_a_rig_file_overrides_them() {
        let study = MaterialTable::study();
        let from_cfg = MaterialTable::from_twin(&TwinConfig::default()).unwrap();
        assert_eq!(study.coeffs(0, 0), from_cfg.coeffs(0, 0));
        assert_eq!(study.coeffs(0, 1), from_cfg.coeffs(0, 1));
        let c = TwinConfig::from_toml_str(
            "[twin.particle_particle]\nrestitution = 0.9\n[twin.particle]\nshear_modulus_pa = 1e6\n",
            "t",
        )
        .unwrap();
        let t = MaterialTable::from_twin(&c).unwrap();
        assert_eq!(t.interaction(0, 0).unwrap().restitution, 0.9);
        assert_eq!(t.material(0).unwrap().shear_modulus_pa, 1e6);
        assert_eq!(t.interaction(1, 0), study.interaction(1, 0));
        // a config built in code is checked again
        let mut bad = TwinConfig::default();
        bad.wall.poisson_ratio = f64::NAN;
        let e = MaterialTable::from_twin(&bad).unwrap_err().to_string();
        assert!(e.contains("poisson_ratio"), "{e}");
    }

    #[test]
    fn bad_parameters_are_refused() {
        let mut m = Material::urea();
        m.shear_modulus_pa = f64::NAN;
        let e = MaterialTable::new(vec![m], Interaction::urea_urea()).unwrap_err();
        assert!(e.to_string().contains("shear_modulus_pa"), "{e}");
        let mut t = MaterialTable::study();
        let bad = Interaction {
            static_friction: -0.1,
            ..Interaction::urea_urea()
        };
        let e = t.set_interaction(0, 1, bad).unwrap_err();
        assert!(e.to_string().contains("static_friction"), "{e}");
        let bad = Interaction {
            restitution: 0.0,
            ..Interaction::urea_urea()
        };
        assert!(t.set_interaction(0, 1, bad).is_err());
    }
}
