//! The study's two calibration tests as simulations: the angle-of-repose pile (particles fall
//! freely onto a plate; the angle from the stationary pile's profile) and the sliding plate
//! (particles generated on a polypropylene plate, the plate tilted about its end hinge; the
//! onset of sliding gives the critical angle). Defaults are the study's set-up and calibrated
//! parameters (FACTS.md); the `ci` constructors are small, softer versions for tests.

use crate::contact::RollingModel;
use crate::engine::{LeavePolicy, ParticleInit, SimConfig, Simulation, TimeStep};
use crate::error::{check_nonneg, SimError};
use crate::geometry::{Motion, Rotation, Wall};
use crate::material::{rayleigh_time_step_s, Interaction, Material, MaterialTable};
use crate::math::{norm2, sub, SplitMix64};
use crate::study::{Factory, Region};

/// Materials: 0 = urea (shear modulus `g_pa`), 1 = polypropylene (its G scaled by the same
/// factor), with the given pairs.
fn materials(g_pa: f64, pp: Interaction, pw: Interaction) -> Result<MaterialTable, SimError> {
    check_nonneg("shear_modulus_pa", g_pa, true)?;
    let f = g_pa / Material::urea().shear_modulus_pa;
    let urea = Material {
        shear_modulus_pa: g_pa,
        ..Material::urea()
    };
    let pp_mat = Material::polypropylene();
    let wall = Material {
        shear_modulus_pa: pp_mat.shear_modulus_pa * f,
        ..pp_mat
    };
    let mut t = MaterialTable::new(vec![urea, wall], pp)?;
    t.set_interaction(0, 1, pw)?;
    t.set_interaction(1, 1, pw)?;
    Ok(t)
}

/// The step `fraction` × Rayleigh of a urea sphere with shear modulus `g_pa` (fixed, because
/// the simulations start empty and are filled by a factory).
fn fixed_step(fraction: f64, radius_m: f64, g_pa: f64) -> Result<TimeStep, SimError> {
    if !(fraction > 0.0 && fraction <= 1.0) {
        return Err(SimError::InvalidParameter {
            what: "rayleigh_fraction".into(),
            value: fraction,
            hint: "must be in (0, 1]",
        });
    }
    let m = Material {
        shear_modulus_pa: g_pa,
        ..Material::urea()
    };
    Ok(TimeStep::Fixed(
        fraction * rayleigh_time_step_s(radius_m, &m),
    ))
}

fn sphere_mass_kg(radius_m: f64) -> f64 {
    Material::urea().density_kg_per_m3 * 4.0 / 3.0 * std::f64::consts::PI * radius_m.powi(3)
}

fn mean_speed(sim: &Simulation) -> f64 {
    let p = sim.particles();
    let n = sim.active_count().max(1) as f64;
    (0..p.len())
        .filter(|&i| p.active[i])
        .map(|i| norm2(p.velocity[i]).sqrt())
        .sum::<f64>()
        / n
}

/// The angle-of-repose test.
#[derive(Debug, Clone, PartialEq)]
pub struct ReposeSpec {
    /// Particles poured (the study: 1000).
    pub particles: usize,
    /// Particle radius, m (the study: 0.8475e-3).
    pub radius_m: f64,
    /// Particle shear modulus, Pa (the study: 2.8e7).
    pub shear_modulus_pa: f64,
    /// Time step as a fraction of the Rayleigh step (the study: 0.2).
    pub rayleigh_fraction: f64,
    /// Urea–urea interaction.
    pub particle_particle: Interaction,
    /// Urea–plate interaction.
    pub particle_wall: Interaction,
    /// Rolling-friction model.
    pub rolling: RollingModel,
    /// Pour rate, particles/s.
    pub rate_per_s: f64,
    /// Height of the pouring region's floor above the plate, m.
    pub drop_height_m: f64,
    /// Give up after this simulated time, s.
    pub max_time_s: f64,
    /// The pile counts as stationary when the mean particle speed is below this, m/s.
    pub rest_speed_m_per_s: f64,
    /// Seed of the pour.
    pub seed: u64,
}

impl Default for ReposeSpec {
    fn default() -> Self {
        Self {
            particles: 1000,
            radius_m: 0.8475e-3,
            shear_modulus_pa: 2.8e7,
            rayleigh_fraction: 0.2,
            particle_particle: Interaction::urea_urea(),
            particle_wall: Interaction::urea_pp(),
            rolling: RollingModel::ConstantTorque,
            rate_per_s: 2000.0,
            drop_height_m: 0.02,
            max_time_s: 3.0,
            rest_speed_m_per_s: 2e-3,
            seed: 3,
        }
    }
}

impl ReposeSpec {
    /// A small, softer version for tests (`particles` spheres, G = 1e6 Pa).
    pub fn ci(particles: usize) -> Self {
        Self {
            particles,
            shear_modulus_pa: 1e6,
            drop_height_m: 0.012,
            max_time_s: 1.5,
            ..Self::default()
        }
    }
}

/// The pile.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReposeResult {
    /// Angle of repose, degrees (least-squares slope of the pile's surface profile).
    pub angle_deg: f64,
    /// Pile height (top of the highest sphere), m.
    pub height_m: f64,
    /// Radius where the profile falls to 20 % of the height, m.
    pub radius_m: f64,
    /// Particles on the plate at the end.
    pub particles: usize,
    /// Simulated time, s.
    pub time_s: f64,
    /// Steps.
    pub steps: u64,
}

/// Run the repose test.
pub fn angle_of_repose(spec: &ReposeSpec) -> Result<ReposeResult, SimError> {
    let r = spec.radius_m;
    check_nonneg("radius_m", r, true)?;
    check_nonneg("rate_per_s", spec.rate_per_s, true)?;
    if spec.particles < 50 {
        return Err(SimError::Config(format!(
            "repose test needs at least 50 particles, got {}",
            spec.particles
        )));
    }
    let mats = materials(
        spec.shear_modulus_pa,
        spec.particle_particle,
        spec.particle_wall,
    )?;
    let span = 150.0 * r * (spec.particles as f64 / 1000.0).cbrt().max(0.5);
    let cfg = SimConfig {
        time_step: fixed_step(spec.rayleigh_fraction, r, spec.shear_modulus_pa)?,
        skin_m: 0.4 * r,
        domain_lo: [-span, -span, -4.0 * r],
        domain_hi: [span, span, spec.drop_height_m + 20.0 * r],
        rolling: spec.rolling,
        on_leave: LeavePolicy::Remove,
        ..SimConfig::default()
    };
    let walls = vec![Wall::plane("plate", [0.0; 3], [0.0, 0.0, 1.0], 1)?];
    let mut sim = Simulation::new(cfg, mats, &[], walls)?;
    let m = sphere_mass_kg(r);
    let w = 6.0 * r;
    let mut f = Factory::new(
        Region {
            lo: [-w, -w, spec.drop_height_m],
            hi: [w, w, spec.drop_height_m + 8.0 * r],
        },
        r,
        0,
        (spec.particles as f64 + 0.5) * m,
        spec.rate_per_s * m,
        [0.0, 0.0, -0.3],
        spec.seed,
    )?;
    let pour_s = spec.particles as f64 / spec.rate_per_s;
    let check = ((0.01 / sim.dt_s()).ceil() as u64).max(1);
    let max_steps = (spec.max_time_s / sim.dt_s()).ceil() as u64;
    let mut s = 0u64;
    loop {
        if s.is_multiple_of(100) {
            f.insert_due(&mut sim)?;
        }
        sim.step()?;
        s += 1;
        if s.is_multiple_of(check)
            && sim.time_s() > pour_s + 0.05
            && f.created_kg() >= (spec.particles as f64 - 0.5) * m
            && mean_speed(&sim) < spec.rest_speed_m_per_s
        {
            break;
        }
        if s >= max_steps {
            return Err(SimError::Config(format!(
                "pile not at rest after {} s (mean speed {:.4} m/s, {} of {} particles poured): \
                 raise max_time_s",
                spec.max_time_s,
                mean_speed(&sim),
                sim.active_count(),
                spec.particles
            )));
        }
    }
    let (angle_deg, height_m, radius_m) = pile_angle(&sim, r)?;
    Ok(ReposeResult {
        angle_deg,
        height_m,
        radius_m,
        particles: sim.active_count(),
        time_s: sim.time_s(),
        steps: sim.step_count(),
    })
}

/// Angle of a pile centred on the z axis: the top of the spheres in radial bins one diameter
/// wide, a least-squares line through the bins whose top lies between 20 % and 80 % of the
/// pile's height (above the plate's monolayer). Returns (angle °, height m, radius m).
fn pile_angle(sim: &Simulation, r: f64) -> Result<(f64, f64, f64), SimError> {
    let p = sim.particles();
    let bin = 2.0 * r;
    let mut tops: Vec<f64> = Vec::new();
    // centre of the pile: mass centroid in x, y
    let (mut cx, mut cy, mut n) = (0.0, 0.0, 0.0);
    for i in 0..p.len() {
        if p.active[i] {
            cx += p.position[i][0];
            cy += p.position[i][1];
            n += 1.0;
        }
    }
    if n < 1.0 {
        return Err(SimError::Config("no particles left on the plate".into()));
    }
    let (cx, cy) = (cx / n, cy / n);
    for i in 0..p.len() {
        if !p.active[i] {
            continue;
        }
        let x = p.position[i];
        let rr = ((x[0] - cx).powi(2) + (x[1] - cy).powi(2)).sqrt();
        let k = (rr / bin) as usize;
        if k >= tops.len() {
            tops.resize(k + 1, 0.0);
        }
        tops[k] = tops[k].max(x[2] + p.radius[i]);
    }
    let h = tops.iter().copied().fold(0.0f64, f64::max);
    // the monolayer is ~2r; measure the cone above it
    let base = 2.0 * r;
    let (lo, hi) = (base + 0.2 * (h - base), base + 0.8 * (h - base));
    // outermost bin still above 20 %: the pile's edge; bins from the centre outwards to it
    let edge = tops.iter().rposition(|&t| t >= lo).unwrap_or(0);
    let pts: Vec<(f64, f64)> = (0..=edge)
        .filter(|&k| tops[k] >= lo && tops[k] <= hi)
        .map(|k| ((k as f64 + 0.5) * bin, tops[k]))
        .collect();
    if pts.len() < 3 || h < 4.0 * r {
        return Err(SimError::Config(format!(
            "pile too flat to measure (height {:.2} mm, {} profile bins): more particles",
            h * 1e3,
            pts.len()
        )));
    }
    let nn = pts.len() as f64;
    let mr = pts.iter().map(|p| p.0).sum::<f64>() / nn;
    let mz = pts.iter().map(|p| p.1).sum::<f64>() / nn;
    let sxy: f64 = pts.iter().map(|p| (p.0 - mr) * (p.1 - mz)).sum();
    let sxx: f64 = pts.iter().map(|p| (p.0 - mr).powi(2)).sum();
    let slope = sxy / sxx.max(1e-300);
    Ok(((-slope).atan().to_degrees(), h, (edge as f64 + 1.0) * bin))
}

/// The sliding-plate test.
#[derive(Debug, Clone, PartialEq)]
pub struct SlidingSpec {
    /// Particles generated (the study: 50).
    pub particles: usize,
    /// Particle radius, m.
    pub radius_m: f64,
    /// Particle shear modulus, Pa (the study: 2.8e7).
    pub shear_modulus_pa: f64,
    /// Time step as a fraction of the Rayleigh step.
    pub rayleigh_fraction: f64,
    /// Urea–urea interaction.
    pub particle_particle: Interaction,
    /// Urea–plate (polypropylene) interaction.
    pub particle_wall: Interaction,
    /// Rolling-friction model.
    pub rolling: RollingModel,
    /// Generation rate, particles/s (the study: 10).
    pub rate_per_s: f64,
    /// Tilt starts at, s (the study: 5).
    pub tilt_start_s: f64,
    /// Tilt rate, rad/s (the study: 1).
    pub tilt_rad_per_s: f64,
    /// Distance from the hinge to the particles' generation region, m.
    pub hinge_distance_m: f64,
    /// Sliding has begun when the particles' centroid moved this far along the plate (in the
    /// plate's frame), in particle diameters.
    pub onset_displacement_d: f64,
    /// Give up above this angle, degrees.
    pub max_angle_deg: f64,
    /// Seed.
    pub seed: u64,
}

impl Default for SlidingSpec {
    fn default() -> Self {
        Self {
            particles: 50,
            radius_m: 0.8475e-3,
            shear_modulus_pa: 2.8e7,
            rayleigh_fraction: 0.2,
            particle_particle: Interaction::urea_urea(),
            particle_wall: Interaction::urea_pp(),
            rolling: RollingModel::ConstantTorque,
            rate_per_s: 10.0,
            tilt_start_s: 5.0,
            tilt_rad_per_s: 1.0,
            hinge_distance_m: 0.05,
            onset_displacement_d: 0.5,
            max_angle_deg: 60.0,
            seed: 5,
        }
    }
}

impl SlidingSpec {
    /// A small, softer, faster version for tests: 20 particles at 100/s, tilt from 0.4 s.
    pub fn ci() -> Self {
        Self {
            particles: 20,
            shear_modulus_pa: 1e6,
            rate_per_s: 100.0,
            tilt_start_s: 0.4,
            ..Self::default()
        }
    }
}

/// The sliding test's outcome.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SlidingResult {
    /// Plate angle at the onset of sliding, degrees.
    pub angle_deg: f64,
    /// Particles on the plate.
    pub particles: usize,
    /// Simulated time at the onset, s.
    pub time_s: f64,
    /// Steps.
    pub steps: u64,
}

/// Run the sliding test. The plate is the plane z = 0 with its hinge along the y axis; from
/// `tilt_start_s` it turns about the hinge so that its far end (x > 0) rises.
pub fn sliding_angle(spec: &SlidingSpec) -> Result<SlidingResult, SimError> {
    let r = spec.radius_m;
    check_nonneg("radius_m", r, true)?;
    check_nonneg("rate_per_s", spec.rate_per_s, true)?;
    check_nonneg("tilt_rad_per_s", spec.tilt_rad_per_s, true)?;
    check_nonneg("tilt_start_s", spec.tilt_start_s, true)?;
    if spec.particles == 0 {
        return Err(SimError::Config("sliding test needs particles".into()));
    }
    let gen_s = spec.particles as f64 / spec.rate_per_s;
    if gen_s > spec.tilt_start_s {
        return Err(SimError::Config(format!(
            "generating {} particles at {}/s takes {gen_s} s, not before the tilt at {} s",
            spec.particles, spec.rate_per_s, spec.tilt_start_s
        )));
    }
    let mats = materials(
        spec.shear_modulus_pa,
        spec.particle_particle,
        spec.particle_wall,
    )?;
    let xc = spec.hinge_distance_m;
    let span = xc + 0.05;
    let cfg = SimConfig {
        time_step: fixed_step(spec.rayleigh_fraction, r, spec.shear_modulus_pa)?,
        skin_m: 0.4 * r,
        domain_lo: [-span, -0.05, -span],
        domain_hi: [span, 0.05, span],
        rolling: spec.rolling,
        on_leave: LeavePolicy::Remove,
        ..SimConfig::default()
    };
    let walls = vec![Wall::plane("plate", [0.0; 3], [0.0, 0.0, 1.0], 1)?];
    let mut sim = Simulation::new(cfg, mats, &[], walls)?;
    // generation as EDEM's factory does it: particle k appears at t = k / rate (the first at
    // t = 0), at a random free spot of the region above the plate
    let w = 7.0 * r;
    let mut rng = SplitMix64(spec.seed);
    let tilt_steps = (spec.tilt_start_s / sim.dt_s()).round() as u64;
    let mut created = 0usize;
    for _ in 0..tilt_steps {
        if created < spec.particles && sim.time_s() >= created as f64 / spec.rate_per_s {
            let p = sim.particles();
            let spot = (0..200).find_map(|_| {
                let x = [
                    xc + w * (2.0 * rng.next_f64() - 1.0),
                    w * (2.0 * rng.next_f64() - 1.0),
                    3.0 * r + 2.5 * r * rng.next_f64(),
                ];
                let free = (0..p.len())
                    .all(|i| !p.active[i] || norm2(sub(p.position[i], x)) > (2.2 * r) * (2.2 * r));
                free.then_some(x)
            });
            let x = spot.ok_or_else(|| {
                SimError::Config(format!(
                    "no free spot for particle {created}: fewer particles or a larger region"
                ))
            })?;
            sim.add_particles(&[ParticleInit::at_rest(x, r, 0)])?;
            created += 1;
        }
        sim.step()?;
    }
    let t0 = sim.time_s();
    let om = spec.tilt_rad_per_s;
    // Motion turns the body by ω t about the axis; pre-turn the body plane by −ω t0 so the
    // plate is level at t0. Axis −y: the far end (x > 0) rises.
    let (s0, c0) = (om * t0).sin_cos();
    let plate =
        Wall::plane("plate (tilting)", [0.0; 3], [s0, 0.0, c0], 1)?.with_motion(Motion {
            translation: None,
            rotation: Some(Rotation {
                center: [0.0; 3],
                axis: [0.0, -1.0, 0.0],
                omega_rad_per_s: om,
            }),
        })?;
    sim.set_wall(0, plate)?;
    // plate-frame x of the centroid: x_b = x cos φ + z sin φ
    let body_x = |sim: &Simulation, phi: f64| {
        let p = sim.particles();
        let (s, c) = phi.sin_cos();
        let (mut sum, mut n) = (0.0f64, 0.0f64);
        for i in 0..p.len() {
            if p.active[i] {
                sum += p.position[i][0] * c + p.position[i][2] * s;
                n += 1.0;
            }
        }
        sum / n.max(1.0)
    };
    let x0 = body_x(&sim, 0.0);
    let every = ((1e-3 / sim.dt_s()).ceil() as u64).max(1);
    loop {
        sim.run_steps(every)?;
        let phi = om * (sim.time_s() - t0);
        let moved = x0 - body_x(&sim, phi);
        if moved > spec.onset_displacement_d * 2.0 * r {
            return Ok(SlidingResult {
                angle_deg: phi.to_degrees(),
                particles: sim.active_count(),
                time_s: sim.time_s(),
                steps: sim.step_count(),
            });
        }
        if phi.to_degrees() > spec.max_angle_deg {
            return Err(SimError::Config(format!(
                "no sliding up to {} degrees",
                spec.max_angle_deg
            )));
        }
    }
}
