//! Bulk validation cases of issue 5: discharge of a flat-bottomed bin through a circular orifice
//! against Beverloo's correlation.
//!
//! Beverloo is dimensionless in D/d, so the case is scaled: larger spheres and a softer shear
//! modulus than urea (the number of steps per discharge scales as √(G / (ρ g d))), keeping the
//! overlap under the bed's weight at a percent or so of a diameter. The bed is poured onto a
//! closed floor (a plug plane over the orifice), settles, its bulk density is measured in the
//! core of the bed, the plug is taken away and the discharged mass (particles removed below the
//! orifice) is fitted against time between two discharged fractions.
//!
//! Beverloo's constants (C ≈ 0.58, k ≈ 1.5, Nedderman's review) are for spheres and near-
//! spherical grains, with ρb the bulk density of the bed. The check therefore uses spheres: the
//! urea's calibrated restitution and static friction, but no rolling friction. The study's
//! calibrated μr = 0.49 (EDEM type A) stands in for the urea's shape; with it the spheres flow
//! like angular grains, for which Beverloo's k is larger (up to ~2.9) and C smaller: the
//! discharge is then 15–40 % below the spherical correlation (docs/dem.md, "Beverloo", gives the
//! figures).

use crate::engine::{LeavePolicy, ParticleInit, SimConfig, Simulation, TimeStep};
use crate::error::SimError;
use crate::geometry::Wall;
use crate::material::{Interaction, Material, MaterialTable};
use crate::math::norm2;
use crate::study::{beverloo_kg_per_s, floor_with_outlet};
use rig_config::rng::SplitMix64;

/// The scaled bin-discharge case.
#[derive(Debug, Clone, PartialEq)]
pub struct BinDischargeSpec {
    /// Mean particle diameter d, m (radii spread uniformly by ±`radius_spread`).
    pub particle_diameter_m: f64,
    /// Relative radius spread (0.05: ±5 %), against crystallisation on the flat floor.
    pub radius_spread: f64,
    /// Inside width of the square bin, in particle diameters.
    pub bin_width_d: f64,
    /// Height of the poured (lattice) column before settling, in particle diameters.
    pub fill_height_d: f64,
    /// Particle shear modulus, Pa (urea: 2.8e7; the scaled case uses less).
    pub shear_modulus_pa: f64,
    /// Time step as a fraction of the Rayleigh step.
    pub rayleigh_fraction: f64,
    /// Particle–particle interaction.
    pub particle_particle: Interaction,
    /// Particle–wall interaction.
    pub particle_wall: Interaction,
    /// Longest settling time before the orifice opens, s (settling stops when the mean speed
    /// is below 2 % of √(g d)).
    pub settle_s: f64,
    /// Flow rate fitted between these discharged fractions of the bed's mass.
    pub fit_fractions: (f64, f64),
    /// Give up (error) when the upper fraction has not left after this long, s.
    pub max_discharge_s: f64,
    /// Beverloo C.
    pub beverloo_c: f64,
    /// Beverloo k.
    pub beverloo_k: f64,
    /// Seed of the lattice jitter and radius spread.
    pub seed: u64,
}

impl Default for BinDischargeSpec {
    /// The full check: 4 mm spheres, a 20 d bin, ~9 400 particles, the urea's calibrated e and
    /// μs, no rolling friction (spheres).
    fn default() -> Self {
        Self {
            particle_diameter_m: 4e-3,
            radius_spread: 0.05,
            bin_width_d: 20.0,
            fill_height_d: 30.0,
            shear_modulus_pa: 1e6,
            rayleigh_fraction: 0.25,
            particle_particle: Interaction {
                rolling_friction: 0.0,
                ..Interaction::urea_urea()
            },
            particle_wall: Interaction {
                rolling_friction: 0.0,
                ..Interaction::urea_pp()
            },
            settle_s: 1.0,
            fit_fractions: (0.2, 0.6),
            max_discharge_s: 20.0,
            beverloo_c: 0.58,
            beverloo_k: 1.5,
            seed: 7,
        }
    }
}

impl BinDischargeSpec {
    /// A small version for CI: a 12 d bin, 12 d fill, 1 452 particles, G = 5e4 Pa.
    pub fn ci() -> Self {
        Self {
            bin_width_d: 12.0,
            fill_height_d: 12.0,
            shear_modulus_pa: 5e4,
            settle_s: 0.6,
            fit_fractions: (0.15, 0.45),
            ..Self::default()
        }
    }
}

/// What one orifice gave.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DischargeResult {
    /// Orifice diameter D, m.
    pub orifice_m: f64,
    /// D / d.
    pub orifice_over_d: f64,
    /// Particles in the bed.
    pub particles: usize,
    /// Bed mass, kg.
    pub bed_mass_kg: f64,
    /// Measured bulk density of the settled bed's core, kg/m³.
    pub bulk_density_kg_per_m3: f64,
    /// Measured steady mass flow (least squares between the fit fractions), kg/s.
    pub measured_kg_per_s: f64,
    /// Beverloo's W for this D, d and measured ρb, kg/s.
    pub beverloo_kg_per_s: f64,
    /// Mass discharged when the run stopped, kg.
    pub discharged_kg: f64,
    /// Simulated steps, settling included.
    pub steps: u64,
}

impl DischargeResult {
    /// measured / Beverloo.
    pub fn ratio(&self) -> f64 {
        self.measured_kg_per_s / self.beverloo_kg_per_s
    }
}

/// Run the bin discharge for one orifice diameter (m).
pub fn bin_discharge(spec: &BinDischargeSpec, orifice_m: f64) -> Result<DischargeResult, SimError> {
    let d = spec.particle_diameter_m;
    crate::error::check_nonneg("particle_diameter_m", d, true)?;
    crate::error::check_nonneg("orifice_m", orifice_m, true)?;
    crate::error::check_nonneg("shear_modulus_pa", spec.shear_modulus_pa, true)?;
    let (f_lo, f_hi) = spec.fit_fractions;
    if !(0.0 < f_lo && f_lo < f_hi && f_hi < 1.0) {
        return Err(SimError::Config(format!(
            "fit fractions must satisfy 0 < lo < hi < 1, got {f_lo}, {f_hi}"
        )));
    }
    let half_w = 0.5 * spec.bin_width_d * d;
    if orifice_m >= 2.0 * half_w * 0.9 {
        return Err(SimError::Config(format!(
            "orifice {orifice_m} m does not fit a bin {} m wide",
            2.0 * half_w
        )));
    }
    if !(spec.radius_spread >= 0.0 && spec.radius_spread < 0.3) {
        return Err(SimError::Config(format!(
            "radius_spread must be in [0, 0.3), got {}",
            spec.radius_spread
        )));
    }
    let urea = Material {
        name: "scaled urea".into(),
        shear_modulus_pa: spec.shear_modulus_pa,
        ..Material::urea()
    };
    let wall = Material {
        name: "scaled polypropylene".into(),
        shear_modulus_pa: 25.0 * spec.shear_modulus_pa,
        ..Material::polypropylene()
    };
    let mut mats = MaterialTable::new(vec![urea, wall], spec.particle_particle)?;
    mats.set_interaction(0, 1, spec.particle_wall)?;
    mats.set_interaction(1, 1, spec.particle_wall)?;

    // poured column: a jittered simple-cubic lattice
    let r_max = 0.5 * d * (1.0 + spec.radius_spread);
    let pitch = 2.0 * r_max * 1.02;
    let n_xy = ((2.0 * half_w - 2.0 * r_max) / pitch).floor() as usize + 1;
    let n_z = ((spec.fill_height_d * d) / pitch).floor() as usize + 1;
    let mut rng = SplitMix64::new(spec.seed);
    let mut init = Vec::with_capacity(n_xy * n_xy * n_z);
    for iz in 0..n_z {
        for iy in 0..n_xy {
            for ix in 0..n_xy {
                let mut x = [
                    -half_w + r_max + ix as f64 * pitch,
                    -half_w + r_max + iy as f64 * pitch,
                    r_max + 0.2 * d + iz as f64 * pitch,
                ];
                for v in x.iter_mut().take(2) {
                    *v += 0.01 * d * (rng.next_f64() - 0.5);
                }
                let rad = 0.5 * d * (1.0 + spec.radius_spread * (2.0 * rng.next_f64() - 1.0));
                init.push(ParticleInit {
                    velocity: [
                        0.05 * (rng.next_f64() - 0.5),
                        0.05 * (rng.next_f64() - 0.5),
                        0.0,
                    ],
                    ..ParticleInit::at_rest(x, rad, 0)
                });
            }
        }
    }
    let top = spec.fill_height_d * d + 2.0 * pitch;
    let mut walls = vec![
        Wall::plane("bin x-", [-half_w, 0.0, 0.0], [1.0, 0.0, 0.0], 1)?,
        Wall::plane("bin x+", [half_w, 0.0, 0.0], [-1.0, 0.0, 0.0], 1)?,
        Wall::plane("bin y-", [0.0, -half_w, 0.0], [0.0, 1.0, 0.0], 1)?,
        Wall::plane("bin y+", [0.0, half_w, 0.0], [0.0, -1.0, 0.0], 1)?,
        Wall::mesh(
            "bin floor",
            floor_with_outlet(2.0 * half_w, 2.0 * half_w, orifice_m, 64)?,
            1,
        ),
    ];
    let plug = walls.len();
    walls.push(Wall::plane("plug", [0.0; 3], [0.0, 0.0, 1.0], 1)?);
    let cfg = SimConfig {
        time_step: TimeStep::RayleighFraction(spec.rayleigh_fraction),
        skin_m: 0.2 * d,
        domain_lo: [-half_w - d, -half_w - d, -6.0 * d],
        domain_hi: [half_w + d, half_w + d, top + 4.0 * d],
        on_leave: LeavePolicy::Remove,
        remove_below_z_m: Some(-3.0 * d),
        ..SimConfig::default()
    };
    let mut sim = Simulation::new(cfg, mats, &init, walls)?;
    let n = sim.active_count();
    let bed_mass_kg: f64 = sim.particles().mass.iter().sum();

    // settle: until the mean speed is below 2 % of √(g d), at most `settle_s`
    let chunk = ((0.02 / sim.dt_s()).ceil() as u64).max(1);
    let settle_steps = (spec.settle_s / sim.dt_s()).ceil() as u64;
    let v_ref = (9.81 * d).sqrt();
    let mut settled = 0;
    let mean_speed = loop {
        sim.run_steps(chunk)?;
        settled += chunk;
        let p = sim.particles();
        let v: f64 = (0..p.len())
            .filter(|&i| p.active[i])
            .map(|i| norm2(p.velocity[i]).sqrt())
            .sum::<f64>()
            / n.max(1) as f64;
        if v < 0.02 * v_ref && sim.time_s() > 0.05 {
            break v;
        }
        if settled >= settle_steps {
            return Err(SimError::Config(format!(
                "bed not settled after {} s (mean speed {v:.4} m/s): raise settle_s",
                spec.settle_s
            )));
        }
    };
    let _ = mean_speed;
    let p = sim.particles();
    let bed_top = (0..p.len())
        .filter(|&i| p.active[i])
        .map(|i| p.position[i][2])
        .fold(0.0f64, f64::max);
    // core: away from the walls and floor by 2 d, below the top by 3 d (sphere centres)
    let (c_lo, c_hi) = (2.0 * d, bed_top - 3.0 * d);
    if c_hi - c_lo < 2.0 * d || half_w < 3.0 * d {
        return Err(SimError::Config(
            "bed too small to measure its bulk density: raise fill_height_d or bin_width_d".into(),
        ));
    }
    let core_half = half_w - 2.0 * d;
    let core_mass: f64 = (0..p.len())
        .filter(|&i| {
            let x = p.position[i];
            p.active[i]
                && x[0].abs() < core_half
                && x[1].abs() < core_half
                && x[2] > c_lo
                && x[2] < c_hi
        })
        .map(|i| p.mass[i])
        .sum();
    let bulk_density_kg_per_m3 = core_mass / ((2.0 * core_half).powi(2) * (c_hi - c_lo));
    let mean_d = 2.0 * p.radius.iter().sum::<f64>() / p.len().max(1) as f64;

    // open
    sim.set_wall(
        plug,
        Wall::plane("plug (open)", [0.0, 0.0, -1e3], [0.0, 0.0, 1.0], 1)?,
    )?;
    let m0 = sim.counters().removed_mass_kg;
    let t0 = sim.time_s();
    let every = ((0.002 / sim.dt_s()).ceil() as u64).max(1);
    let max_steps = (spec.max_discharge_s / sim.dt_s()).ceil() as u64;
    let (lo_kg, hi_kg) = (f_lo * bed_mass_kg, f_hi * bed_mass_kg);
    let mut pts: Vec<(f64, f64)> = Vec::new();
    let mut s = 0;
    loop {
        sim.run_steps(every)?;
        s += every;
        let out = sim.counters().removed_mass_kg - m0;
        if out >= lo_kg && out <= hi_kg {
            pts.push((sim.time_s() - t0, out));
        }
        if out > hi_kg {
            break;
        }
        if s >= max_steps {
            return Err(SimError::Config(format!(
                "orifice {orifice_m} m: only {:.1} % of the bed left in {} s (arched or jammed?)",
                100.0 * out / bed_mass_kg,
                spec.max_discharge_s
            )));
        }
    }
    if pts.len() < 3 {
        return Err(SimError::Config(format!(
            "orifice {orifice_m} m: too few samples in the fit window ({}): lower the sample interval",
            pts.len()
        )));
    }
    let nn = pts.len() as f64;
    let mt = pts.iter().map(|p| p.0).sum::<f64>() / nn;
    let mm = pts.iter().map(|p| p.1).sum::<f64>() / nn;
    let sxy: f64 = pts.iter().map(|p| (p.0 - mt) * (p.1 - mm)).sum();
    let sxx: f64 = pts.iter().map(|p| (p.0 - mt).powi(2)).sum();
    let measured_kg_per_s = sxy / sxx.max(1e-300);
    Ok(DischargeResult {
        orifice_m,
        orifice_over_d: orifice_m / mean_d,
        particles: n,
        bed_mass_kg,
        bulk_density_kg_per_m3,
        measured_kg_per_s,
        beverloo_kg_per_s: beverloo_kg_per_s(
            bulk_density_kg_per_m3,
            orifice_m,
            mean_d,
            spec.beverloo_c,
            spec.beverloo_k,
        ),
        discharged_kg: sim.counters().removed_mass_kg - m0,
        steps: sim.step_count(),
    })
}
