//! What a twin run is asked ([`TwinCase`]: materials, geometry, excitation, metering speed,
//! scale, duration), what it may be asked ([`TwinCase::check`], errors with a [`TwinErrorKind`]),
//! the scaling it resolves to ([`Scaling`]) and the key its result is cached under
//! ([`CacheKey`]).

use serde::{Deserialize, Serialize};

use rig_config::treatment::{treatment_from_name, Treatment};
use rig_config::twin::{TwinConfig, TwinPrediction};

use super::geometry::TwinGeometry;
use crate::contact::RollingModel;
use crate::material::{rayleigh_time_step_s, Interaction, Material, MaterialTable};

/// Version of the twin model (geometry builders, fill, phases): part of every cache key, so a
/// change to the model never serves an old result.
pub const TWIN_MODEL_VERSION: u32 = 1;

/// The engine's name and version as recorded with a prediction.
pub fn engine_version() -> String {
    format!(
        "sim-twin {} (twin model {TWIN_MODEL_VERSION})",
        env!("CARGO_PKG_VERSION")
    )
}

/// What kind of error a twin run met (for the caller's handling; the message says the rest).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum TwinErrorKind {
    /// The treatment name is neither the study's nor of the `<f>Hz/<A>mm` form.
    UnknownTreatment,
    /// Frequency, amplitude, acceleration or direction outside what the model covers.
    ExcitationOutOfRange,
    /// The coarse-graining factor makes the particles too large for the outlet or the flutes.
    ScaleTooCoarse,
    /// Any other parameter out of range (materials, geometry, charge, duration, …).
    InvalidCase,
    /// The engine stopped (a particle left the domain, a NaN, …).
    Engine,
    /// The caller's cancel flag was set.
    Cancelled,
    /// LIGGGHTS or mpirun is not installed.
    MissingTool,
    /// LIGGGHTS ran but failed (its exit status and last log line are in the message).
    ToolFailed,
    /// LIGGGHTS output (or a deck file) is missing, truncated or malformed.
    BadOutput,
    /// A file could not be read or written.
    Io,
}

/// An error of the twin: one line naming what and where, with its [`TwinErrorKind`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{message}")]
pub struct TwinError {
    kind: TwinErrorKind,
    message: String,
}

impl TwinError {
    /// An error of `kind`; newlines in `message` become spaces (one line).
    pub fn new(kind: TwinErrorKind, message: impl Into<String>) -> Self {
        Self {
            kind,
            message: message.into().replace('\n', " "),
        }
    }
    /// What kind of error.
    pub fn kind(&self) -> TwinErrorKind {
        self.kind
    }
}

impl From<crate::SimError> for TwinError {
    fn from(e: crate::SimError) -> Self {
        let kind = match e {
            crate::SimError::Io { .. } => TwinErrorKind::Io,
            crate::SimError::InvalidParameter { .. }
            | crate::SimError::Config(_)
            | crate::SimError::Mesh { .. }
            | crate::SimError::StepTooLarge { .. } => TwinErrorKind::InvalidCase,
            _ => TwinErrorKind::Engine,
        };
        Self::new(kind, format!("twin: {e}"))
    }
}

/// The hopper's vibration: x(t) = A sin(2πft) along a direction (the accelerometer's principal
/// direction; world axes: x along the hopper's 300 mm length, y along its 200 mm width and the
/// wheel's axis, z up).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Excitation {
    /// Frequency f, Hz (0: no vibration).
    pub frequency_hz: f64,
    /// Peak displacement amplitude A, mm (0: no vibration).
    pub amplitude_mm: f64,
    /// Direction (any length; normalised, and its sign made canonical, by the model).
    pub direction: [f64; 3],
}

/// The model covers frequencies up to this, Hz (the motor's 3500 r/min is 58.33 Hz).
pub const MAX_FREQUENCY_HZ: f64 = 80.0;
/// The model covers amplitudes up to this, mm (the study's largest: 1.2 mm).
pub const MAX_AMPLITUDE_MM: f64 = 2.5;
/// The model covers peak accelerations up to this many g (the study's largest: 16.4 g).
pub const MAX_PEAK_ACCELERATION_G: f64 = 25.0;
/// The model covers metering-wheel speeds up to this, r/min.
pub const MAX_METERING_RPM: f64 = 120.0;

/// Cache-key tolerance of the frequency: it is rounded to the nearest multiple of this, Hz.
pub const FREQUENCY_STEP_HZ: f64 = 0.25;
/// Cache-key tolerance of the amplitude: rounded to the nearest multiple of this, mm.
pub const AMPLITUDE_STEP_MM: f64 = 0.02;
/// Cache-key tolerance of the direction: each component of the unit vector is rounded to the
/// nearest multiple of this (about 3°).
pub const DIRECTION_STEP: f64 = 0.05;
/// Cache-key tolerance of the metering speed: rounded to the nearest multiple of this, r/min.
pub const METERING_STEP_RPM: f64 = 0.5;

impl Excitation {
    /// No vibration.
    pub fn none() -> Self {
        Self {
            frequency_hz: 0.0,
            amplitude_mm: 0.0,
            direction: [0.0, 0.0, 1.0],
        }
    }
    /// A vertical vibration (the study does not record the direction; vertical is the model's
    /// default until the accelerometer gives one).
    pub fn vertical(frequency_hz: f64, amplitude_mm: f64) -> Self {
        Self {
            frequency_hz,
            amplitude_mm,
            direction: [0.0, 0.0, 1.0],
        }
    }
    /// A treatment's nominal excitation, vertical.
    pub fn from_treatment(t: &Treatment) -> Self {
        if t.vibrates() {
            Self::vertical(t.frequency_hz, t.amplitude_mm)
        } else {
            Self::none()
        }
    }
    /// Does it vibrate?
    pub fn vibrates(&self) -> bool {
        self.frequency_hz > 0.0 && self.amplitude_mm > 0.0
    }
    /// Peak acceleration (2πf)²A in units of standard gravity: the vibration intensity Γ of
    /// the discharge model ([`super::rom::intensity`], g = 9.80665 m/s²).
    pub fn peak_acceleration_g(&self) -> f64 {
        let w = 2.0 * std::f64::consts::PI * self.frequency_hz;
        w * w * self.amplitude_mm * 1e-3 / super::rom::STANDARD_GRAVITY_M_PER_S2
    }
    /// The unit direction with a canonical sign (its largest component positive: ±d is the
    /// same vibration), or None for a zero or non-finite vector.
    pub fn unit_direction(&self) -> Option<[f64; 3]> {
        let d = self.direction;
        let n = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        if !(n > 0.0 && n.is_finite()) {
            return None;
        }
        let mut u = d.map(|c| c / n);
        let big = (0..3)
            .max_by(|&a, &b| u[a].abs().total_cmp(&u[b].abs()))
            .unwrap_or(2);
        if u[big] < 0.0 {
            u = u.map(|c| -c);
        }
        Some(u)
    }

    fn check(&self) -> Result<(), TwinError> {
        let out = |m: String| TwinError::new(TwinErrorKind::ExcitationOutOfRange, m);
        let (f, a) = (self.frequency_hz, self.amplitude_mm);
        if !(f.is_finite() && (0.0..=MAX_FREQUENCY_HZ).contains(&f)) {
            return Err(out(format!(
                "twin: excitation frequency {f} Hz is outside what the model covers (0 to {MAX_FREQUENCY_HZ} Hz)"
            )));
        }
        if !(a.is_finite() && (0.0..=MAX_AMPLITUDE_MM).contains(&a)) {
            return Err(out(format!(
                "twin: excitation amplitude {a} mm is outside what the model covers (0 to {MAX_AMPLITUDE_MM} mm)"
            )));
        }
        if (f > 0.0) != (a > 0.0) {
            return Err(out(format!(
                "twin: excitation {f} Hz / {a} mm: frequency and amplitude must be both zero (no vibration) or both positive"
            )));
        }
        let g = self.peak_acceleration_g();
        if g > MAX_PEAK_ACCELERATION_G {
            return Err(out(format!(
                "twin: excitation {f} Hz / {a} mm is {g:.1} g peak, above the {MAX_PEAK_ACCELERATION_G} g the model covers"
            )));
        }
        if self.vibrates() && self.unit_direction().is_none() {
            return Err(out(format!(
                "twin: excitation direction {:?} is zero or not finite",
                self.direction
            )));
        }
        Ok(())
    }

    /// The excitation rounded to the cache key's tolerances (what a keyed run simulates).
    pub fn quantised(&self) -> Self {
        if !self.vibrates() {
            return Self::none();
        }
        let r = |v: f64, step: f64| (v / step).round() * step;
        let d = self
            .unit_direction()
            .map(|u| u.map(|c| r(c, DIRECTION_STEP)))
            .unwrap_or([0.0, 0.0, 1.0]);
        Self {
            frequency_hz: r(self.frequency_hz, FREQUENCY_STEP_HZ),
            amplitude_mm: r(self.amplitude_mm, AMPLITUDE_STEP_MM),
            direction: d,
        }
    }
}

/// How the model is scaled down to run on a small computer (module docs of [`crate::twin`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Scale {
    /// Coarse-graining factor k ≥ 1: particles k times the configured radius, same density,
    /// restitution, friction and rolling friction; N falls as k⁻³ and the step grows as k.
    pub coarse_graining: f64,
    /// Both shear moduli (particle and wall) are multiplied by this, in (0, 1]; the step grows
    /// as its −1/2 power.
    pub shear_modulus_factor: f64,
}

impl Scale {
    /// The full-size model: k = 1, the configured moduli.
    pub const UNSCALED: Self = Self {
        coarse_graining: 1.0,
        shear_modulus_factor: 1.0,
    };
    /// The rig's default: k = 3, moduli / 100 (a 30 s prediction in minutes on 2 cores).
    pub const RIG: Self = Self {
        coarse_graining: 3.0,
        shear_modulus_factor: 0.01,
    };
}

impl Default for Scale {
    fn default() -> Self {
        Self::RIG
    }
}

/// The smallest outlet the model accepts, in particle diameters: below ~5 d Beverloo's
/// correlation breaks down (intermittent arching of the particles themselves).
pub const MIN_OUTLET_OVER_D: f64 = 5.0;
/// The shallowest flute the model accepts, in particle diameters.
pub const MIN_FLUTE_DEPTH_OVER_D: f64 = 1.5;

/// The scaled values a case resolves to (recorded with each prediction).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Scaling {
    /// Coarse-graining factor k.
    pub coarse_graining: f64,
    /// Shear-modulus factor.
    pub shear_modulus_factor: f64,
    /// Particle radius, m (k × the configured one).
    pub particle_radius_m: f64,
    /// Particle mass, kg.
    pub particle_mass_kg: f64,
    /// Particle shear modulus, Pa.
    pub particle_shear_modulus_pa: f64,
    /// Wall shear modulus, Pa.
    pub wall_shear_modulus_pa: f64,
    /// Particle–particle JKR surface energy, J/m² (k × the configured one).
    pub particle_particle_surface_energy_j_per_m2: f64,
    /// Particle–wall JKR surface energy, J/m².
    pub particle_wall_surface_energy_j_per_m2: f64,
    /// Time step, s (the configured fraction of the scaled particle's Rayleigh step).
    pub time_step_s: f64,
    /// Neighbour-list skin, m ([`SKIN_OVER_D`] particle diameters).
    pub skin_m: f64,
    /// Outlet diameter in particle diameters.
    pub outlet_over_d: f64,
    /// Flute depth in particle diameters.
    pub flute_depth_over_d: f64,
    /// Hopper slice width, m (None: the whole hopper).
    pub slice_width_m: Option<f64>,
}

impl Scaling {
    /// The material table of the scaled model: 0 = particles, 1 = walls.
    pub fn material_table(&self, c: &TwinConfig) -> Result<MaterialTable, TwinError> {
        let particle = Material {
            shear_modulus_pa: self.particle_shear_modulus_pa,
            ..Material::from_twin("particle", &c.particle)
        };
        let wall = Material {
            shear_modulus_pa: self.wall_shear_modulus_pa,
            ..Material::from_twin("wall", &c.wall)
        };
        let pp = Interaction {
            surface_energy_j_per_m2: self.particle_particle_surface_energy_j_per_m2,
            ..Interaction::from(c.particle_particle)
        };
        let pw = Interaction {
            surface_energy_j_per_m2: self.particle_wall_surface_energy_j_per_m2,
            ..Interaction::from(c.particle_wall)
        };
        let mut t = MaterialTable::new(vec![particle, wall], pp)?;
        t.set_interaction(0, 1, pw)?;
        t.set_interaction(1, 1, pw)?;
        Ok(t)
    }
}

/// Neighbour-list skin in particle diameters. The 58.33 Hz / 1.2 mm vibration (16 g) throws
/// the bed by millimetres every 17 ms period: a skin of 0.8 d rebuilds the list about 5 times a
/// period instead of 25 at the peer case's 0.24 d (measured: docs/benchmarks.md). The skin
/// changes how often the list is rebuilt, not the forces.
pub const SKIN_OVER_D: f64 = 0.8;

/// One twin run's inputs.
#[derive(Debug, Clone, PartialEq)]
pub struct TwinCase {
    /// Treatment name (for records; the excitation is what is simulated).
    pub treatment: String,
    /// The hopper's vibration.
    pub excitation: Excitation,
    /// Metering-wheel speed, r/min (rig-config's `[devices.metering] rpm`, 30 by default).
    pub metering_rpm: f64,
    /// Materials and contacts (rig-config's `[twin]`).
    pub materials: TwinConfig,
    /// Rolling-friction model (the study's: EDEM's constant directional torque).
    pub rolling: RollingModel,
    /// Geometry.
    pub geometry: TwinGeometry,
    /// Scaling.
    pub scale: Scale,
    /// Charge loaded into the hopper, g (the bench's 1000).
    pub charge_g: f64,
    /// Simulated discharge time, s (the bench's 30).
    pub duration_s: f64,
    /// Settling before the wheel and the vibration start: at least this, s.
    pub settle_min_s: f64,
    /// Settling ends once the mean particle speed is below this, m/s …
    pub settle_speed_m_per_s: f64,
    /// … or after this long, s.
    pub settle_max_s: f64,
    /// Seed of the fill's lattice jitter.
    pub seed: u64,
    /// Discharged mass sampled every this, s.
    pub sample_interval_s: f64,
    /// Width of the rate curve's bins, s.
    pub rate_bin_s: f64,
}

impl TwinCase {
    /// The bench's run for `treatment` with the study's materials: its nominal excitation
    /// (vertical), 30 r/min, 1 kg, 30 s, the rig's scale.
    pub fn for_treatment(treatment: &Treatment) -> Self {
        Self {
            treatment: treatment.name.clone(),
            excitation: Excitation::from_treatment(treatment),
            metering_rpm: 30.0,
            materials: TwinConfig::STUDY,
            rolling: RollingModel::ConstantTorque,
            geometry: TwinGeometry::default(),
            scale: Scale::RIG,
            charge_g: 1000.0,
            duration_s: 30.0,
            settle_min_s: 0.3,
            settle_speed_m_per_s: 0.01,
            settle_max_s: 2.0,
            seed: 1,
            sample_interval_s: 0.05,
            rate_bin_s: 1.0,
        }
    }

    /// A CI-size case of `treatment`: a 30 mm slice of the hopper holding 40 g, the rig's
    /// scale, 1 s of metering at 60 r/min after at most 0.6 s of settling (about 500 particles:
    /// seconds in the test profile).
    pub fn ci(treatment: &Treatment) -> Self {
        Self {
            geometry: TwinGeometry {
                slice_width_m: Some(0.030),
                ..TwinGeometry::default()
            },
            charge_g: 40.0,
            duration_s: 1.0,
            metering_rpm: 60.0,
            settle_max_s: 0.6,
            ..Self::for_treatment(treatment)
        }
    }

    /// [`TwinCase::for_treatment`] from a treatment name (`58.33Hz/1.2mm`, `no-vibration`,
    /// `40Hz/0.5mm`, …); an unknown name is a [`TwinErrorKind::UnknownTreatment`].
    pub fn for_treatment_name(name: &str) -> Result<Self, TwinError> {
        let t = treatment_from_name(name)
            .map_err(|e| TwinError::new(TwinErrorKind::UnknownTreatment, format!("twin: {e}")))?;
        Ok(Self::for_treatment(&t))
    }

    /// The case run as `p` (rig-config's `[twin.prediction]`) says: its scale, slice, charge,
    /// settling limit and, when given, duration (threads, workers and first runs are the
    /// caller's business). Not checked: [`TwinCase::check`] says what does not fit.
    pub fn with_prediction(mut self, p: &TwinPrediction) -> Self {
        self.scale = Scale {
            coarse_graining: p.coarse_graining,
            shear_modulus_factor: p.shear_modulus_factor,
        };
        self.geometry.slice_width_m = p.slice_width_mm.map(|w| 1e-3 * w);
        self.charge_g = p.charge_g;
        if let Some(d) = p.duration_s {
            self.duration_s = d;
        }
        self.settle_max_s = p.settle_max_s;
        self.settle_min_s = self.settle_min_s.min(p.settle_max_s);
        self
    }

    /// The case with its excitation and metering speed rounded to the cache key's tolerances:
    /// what [`crate::twin::predict`] simulates, so a cached result is exactly its key's.
    pub fn quantised(&self) -> Self {
        Self {
            excitation: self.excitation.quantised(),
            metering_rpm: (self.metering_rpm / METERING_STEP_RPM).round() * METERING_STEP_RPM,
            ..self.clone()
        }
    }

    /// Check everything; the first fault, as a one-line error with its kind.
    pub fn check(&self) -> Result<(), TwinError> {
        let bad = |m: String| TwinError::new(TwinErrorKind::InvalidCase, m);
        self.materials
            .check()
            .map_err(|e| bad(format!("twin: {e}")))?;
        self.excitation.check()?;
        let rpm = self.metering_rpm;
        if !(rpm.is_finite() && (0.0..=MAX_METERING_RPM).contains(&rpm)) {
            return Err(TwinError::new(
                TwinErrorKind::ExcitationOutOfRange,
                format!("twin: metering speed {rpm} r/min is outside what the model covers (0 to {MAX_METERING_RPM} r/min)"),
            ));
        }
        if let RollingModel::Epsd { damping_ratio } = self.rolling {
            if !(damping_ratio.is_finite() && damping_ratio >= 0.0) {
                return Err(bad(format!(
                    "twin: rolling damping ratio {damping_ratio} must be finite and >= 0"
                )));
            }
        }
        self.geometry
            .check()
            .map_err(|e| bad(format!("twin: {e}")))?;
        let k = self.scale.coarse_graining;
        if !(k.is_finite() && k >= 1.0) {
            return Err(bad(format!(
                "twin: coarse-graining factor {k} must be finite and >= 1 (1 = unscaled)"
            )));
        }
        let g = self.scale.shear_modulus_factor;
        if !(g.is_finite() && g > 0.0 && g <= 1.0) {
            return Err(bad(format!(
                "twin: shear-modulus factor {g} must be in (0, 1]"
            )));
        }
        let d = 2.0 * k * self.materials.particle_radius_m;
        let outlet_d = self.geometry.outlet_diameter_m / d;
        if outlet_d < MIN_OUTLET_OVER_D {
            let k_max = self.geometry.outlet_diameter_m
                / (MIN_OUTLET_OVER_D * 2.0 * self.materials.particle_radius_m);
            return Err(TwinError::new(
                TwinErrorKind::ScaleTooCoarse,
                format!(
                    "twin: scale {k} makes the {:.0} mm outlet {outlet_d:.2} particle diameters wide, under the {MIN_OUTLET_OVER_D} at which Beverloo's flow law breaks down; use a scale of at most {k_max:.2}",
                    1e3 * self.geometry.outlet_diameter_m
                ),
            ));
        }
        let flute_d = self.geometry.flute_depth_m / d;
        if flute_d < MIN_FLUTE_DEPTH_OVER_D {
            return Err(TwinError::new(
                TwinErrorKind::ScaleTooCoarse,
                format!(
                    "twin: scale {k} makes the {:.0} mm flutes {flute_d:.2} particle diameters deep, under {MIN_FLUTE_DEPTH_OVER_D}: they would not carry the particles",
                    1e3 * self.geometry.flute_depth_m
                ),
            ));
        }
        if self.geometry.clearance_m >= d {
            return Err(bad(format!(
                "twin: clearance {} m is not smaller than the particle diameter {d} m: particles would leak past the flutes",
                self.geometry.clearance_m
            )));
        }
        if let Some(w) = self.geometry.slice_width_m {
            if w < 4.0 * d {
                return Err(TwinError::new(
                    TwinErrorKind::ScaleTooCoarse,
                    format!(
                        "twin: the {:.1} mm slice is {:.2} particle diameters wide; it needs at least 4",
                        1e3 * w,
                        w / d
                    ),
                ));
            }
        }
        let pos = |what: &str, v: f64, max: f64| {
            if v.is_finite() && v > 0.0 && v <= max {
                Ok(())
            } else {
                Err(bad(format!("twin: {what} = {v}: must be in (0, {max}]")))
            }
        };
        pos("charge_g", self.charge_g, 5000.0)?;
        pos("duration_s", self.duration_s, 600.0)?;
        pos("settle_max_s", self.settle_max_s, 60.0)?;
        pos("sample_interval_s", self.sample_interval_s, 10.0)?;
        pos("rate_bin_s", self.rate_bin_s, 600.0)?;
        pos("settle_speed_m_per_s", self.settle_speed_m_per_s, 10.0)?;
        if !(self.settle_min_s.is_finite()
            && self.settle_min_s >= 0.0
            && self.settle_min_s <= self.settle_max_s)
        {
            return Err(bad(format!(
                "twin: settle_min_s = {}: must be in [0, settle_max_s]",
                self.settle_min_s
            )));
        }
        if self.rate_bin_s < self.sample_interval_s {
            return Err(bad(format!(
                "twin: rate_bin_s {} is shorter than sample_interval_s {}",
                self.rate_bin_s, self.sample_interval_s
            )));
        }
        // the step must resolve the vibration
        let s = self.scaling_unchecked();
        if self.excitation.vibrates() {
            let per_period = 1.0 / (self.excitation.frequency_hz * s.time_step_s);
            if per_period < 20.0 {
                return Err(TwinError::new(
                    TwinErrorKind::ExcitationOutOfRange,
                    format!(
                        "twin: at {} Hz the scaled step {:.3e} s gives {per_period:.1} steps a vibration period, under 20; use a smaller scale or shear-modulus factor",
                        self.excitation.frequency_hz, s.time_step_s
                    ),
                ));
            }
        }
        Ok(())
    }

    /// The scaled values (checks the case first).
    pub fn scaling(&self) -> Result<Scaling, TwinError> {
        self.check()?;
        Ok(self.scaling_unchecked())
    }

    fn scaling_unchecked(&self) -> Scaling {
        let c = &self.materials;
        let k = self.scale.coarse_graining;
        let g = self.scale.shear_modulus_factor;
        let r = k * c.particle_radius_m;
        let particle = Material {
            shear_modulus_pa: g * c.particle.shear_modulus_pa,
            ..Material::from_twin("particle", &c.particle)
        };
        let d = 2.0 * r;
        Scaling {
            coarse_graining: k,
            shear_modulus_factor: g,
            particle_radius_m: r,
            particle_mass_kg: c.particle.density_kg_per_m3 * 4.0 / 3.0
                * std::f64::consts::PI
                * r
                * r
                * r,
            particle_shear_modulus_pa: particle.shear_modulus_pa,
            wall_shear_modulus_pa: g * c.wall.shear_modulus_pa,
            particle_particle_surface_energy_j_per_m2: k * c
                .particle_particle
                .surface_energy_j_per_m2,
            particle_wall_surface_energy_j_per_m2: k * c.particle_wall.surface_energy_j_per_m2,
            time_step_s: c.rayleigh_fraction * rayleigh_time_step_s(r, &particle),
            skin_m: SKIN_OVER_D * d,
            outlet_over_d: self.geometry.outlet_diameter_m / d,
            flute_depth_over_d: self.geometry.flute_depth_m / d,
            slice_width_m: self.geometry.slice_width_m,
        }
    }

    /// Every input of the case as JSON, for the record of a prediction (`twin_runs`): the
    /// treatment, metering speed, materials and contacts, rolling model, geometry, scale,
    /// charge, phases, seed and sampling, and the cache key's canonical text.
    pub fn parameters(&self) -> serde_json::Value {
        let c = &self.materials;
        let m = |x: &rig_config::twin::TwinMaterial| {
            serde_json::json!({
                "density_kg_per_m3": x.density_kg_per_m3,
                "shear_modulus_pa": x.shear_modulus_pa,
                "poisson_ratio": x.poisson_ratio,
            })
        };
        let i = |x: &rig_config::twin::TwinInteraction| {
            serde_json::json!({
                "restitution": x.restitution,
                "static_friction": x.static_friction,
                "rolling_friction": x.rolling_friction,
                "surface_energy_j_per_m2": x.surface_energy_j_per_m2,
            })
        };
        serde_json::json!({
            "treatment": self.treatment,
            "metering_rpm": self.metering_rpm,
            "materials": {
                "particle_radius_m": c.particle_radius_m,
                "rayleigh_fraction": c.rayleigh_fraction,
                "particle": m(&c.particle),
                "wall": m(&c.wall),
                "particle_particle": i(&c.particle_particle),
                "particle_wall": i(&c.particle_wall),
            },
            "rolling": match self.rolling {
                RollingModel::None => "none".to_string(),
                RollingModel::ConstantTorque => "cdt".to_string(),
                RollingModel::Epsd { damping_ratio } => format!("epsd (damping ratio {damping_ratio})"),
            },
            "geometry": self.geometry,
            "scale": self.scale,
            "charge_g": self.charge_g,
            "duration_s": self.duration_s,
            "settle_min_s": self.settle_min_s,
            "settle_speed_m_per_s": self.settle_speed_m_per_s,
            "settle_max_s": self.settle_max_s,
            "seed": self.seed,
            "sample_interval_s": self.sample_interval_s,
            "rate_bin_s": self.rate_bin_s,
            "cache_text": self.cache_key().text,
        })
    }

    /// The key a result of this case is cached under: the canonical text of every input
    /// that changes the result (the twin model's version, materials, rolling model, geometry,
    /// scale, charge, phases, seed, sampling) with the excitation and metering speed rounded
    /// to the tolerances above, and its 64-bit FNV-1a hash. Two cases that round to the same
    /// values share a key; an excitation that drifts by more than one tolerance step never
    /// does.
    pub fn cache_key(&self) -> CacheKey {
        let q = self.quantised();
        let e = q.excitation;
        let c = &q.materials;
        let g = &q.geometry;
        let steps = |v: f64, s: f64| (v / s).round() as i64;
        let mut t = format!("twin-model={TWIN_MODEL_VERSION}");
        let mut kv = |k: &str, v: String| {
            t.push(';');
            t.push_str(k);
            t.push('=');
            t.push_str(&v);
        };
        if e.vibrates() {
            kv(
                "excitation",
                format!(
                    "f{}x{FREQUENCY_STEP_HZ}Hz,a{}x{AMPLITUDE_STEP_MM}mm,d({},{},{})x{DIRECTION_STEP}",
                    steps(e.frequency_hz, FREQUENCY_STEP_HZ),
                    steps(e.amplitude_mm, AMPLITUDE_STEP_MM),
                    steps(e.direction[0], DIRECTION_STEP),
                    steps(e.direction[1], DIRECTION_STEP),
                    steps(e.direction[2], DIRECTION_STEP)
                ),
            );
        } else {
            kv("excitation", "none".into());
        }
        kv(
            "metering",
            format!(
                "{}x{METERING_STEP_RPM}rpm",
                steps(q.metering_rpm, METERING_STEP_RPM)
            ),
        );
        let m = |x: &rig_config::twin::TwinMaterial| {
            format!(
                "{:e},{:e},{:e}",
                x.density_kg_per_m3, x.shear_modulus_pa, x.poisson_ratio
            )
        };
        let i = |x: &rig_config::twin::TwinInteraction| {
            format!(
                "{:e},{:e},{:e},{:e}",
                x.restitution, x.static_friction, x.rolling_friction, x.surface_energy_j_per_m2
            )
        };
        kv(
            "materials",
            format!(
                "r{:e},f{:e},p[{}],w[{}],pp[{}],pw[{}]",
                c.particle_radius_m,
                c.rayleigh_fraction,
                m(&c.particle),
                m(&c.wall),
                i(&c.particle_particle),
                i(&c.particle_wall)
            ),
        );
        kv(
            "rolling",
            match q.rolling {
                RollingModel::None => "none".into(),
                RollingModel::ConstantTorque => "cdt".into(),
                RollingModel::Epsd { damping_ratio } => format!("epsd{damping_ratio:e}"),
            },
        );
        kv(
            "geometry",
            format!(
                "{:e},{:e},{:e},{:e},{:e},{:e},{},{:e},{:e},{},{:e},{:e},{:e},{:e},({:e},{:e}),{:e},{}",
                g.hopper_length_m,
                g.hopper_width_m,
                g.hopper_height_m,
                g.taper_height_m,
                g.bottom_side_m,
                g.outlet_diameter_m,
                g.outlet_segments,
                g.duct_height_m,
                g.wheel_diameter_m,
                g.flutes,
                g.flute_depth_m,
                g.flute_angle_deg,
                g.wheel_length_m,
                g.clearance_m,
                g.exit_window_deg.0,
                g.exit_window_deg.1,
                g.slot_width_m,
                g.slice_width_m
                    .map_or("whole".to_string(), |w| format!("{w:e}"))
            ),
        );
        kv(
            "scale",
            format!(
                "k{:e},g{:e}",
                q.scale.coarse_graining, q.scale.shear_modulus_factor
            ),
        );
        kv(
            "run",
            format!(
                "charge{:e}g,{:e}s,settle({:e},{:e},{:e}),seed{},sample{:e},bin{:e}",
                q.charge_g,
                q.duration_s,
                q.settle_min_s,
                q.settle_speed_m_per_s,
                q.settle_max_s,
                q.seed,
                q.sample_interval_s,
                q.rate_bin_s
            ),
        );
        CacheKey::of_text(t)
    }
}

/// A stable cache key: canonical text and its FNV-1a 64-bit hash (the same on every platform
/// and build). `Display` gives `tw1-<16 hex digits>`.
#[derive(Debug, Clone, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct CacheKey {
    /// The canonical text hashed.
    pub text: String,
    /// Its FNV-1a 64-bit hash.
    pub hash: u64,
}

impl CacheKey {
    fn of_text(text: String) -> Self {
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        for b in text.bytes() {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
        Self { text, hash: h }
    }
}

impl std::fmt::Display for CacheKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "tw{TWIN_MODEL_VERSION}-{:016x}", self.hash)
    }
}
