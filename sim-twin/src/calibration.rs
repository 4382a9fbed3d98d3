//! The study's two calibration tests as simulations: the angle-of-repose pile (particles fall
//! freely onto a plate; the angle from the stationary pile's profile) and the sliding plate
//! (particles generated on a polypropylene plate, the plate tilted about its end hinge; the
//! onset of sliding gives the critical angle). Defaults are the study's set-up and calibrated
//! parameters (its Tables 1 and 9); the `ci` constructors are small, softer versions for tests.
//!
//! For calibration over a design ([`VirtualTest`], [`TestSpec`]): each test's response column,
//! the study's physical target, a set-up's cache key with the [`ENGINE_REVISION`].

use crate::contact::RollingModel;
use crate::engine::{LeavePolicy, ParticleInit, SimConfig, Simulation, TimeStep};
use crate::error::{check_nonneg, SimError};
use crate::geometry::{Motion, Rotation, Wall};
use crate::material::{rayleigh_time_step_s, Interaction, Material, MaterialTable};
use crate::math::{norm2, sub};
use crate::study::{Factory, Region};
use rig_config::rng::SplitMix64;
use rig_config::twin::TwinConfig;

/// Materials: 0 = `particle` with shear modulus `g_pa`, 1 = `wall` with its G scaled by the
/// same factor (so a softened test keeps the study's stiffness ratio), with the given pairs.
fn materials(
    particle: &Material,
    wall: &Material,
    g_pa: f64,
    pp: Interaction,
    pw: Interaction,
) -> Result<MaterialTable, SimError> {
    check_nonneg("shear_modulus_pa", g_pa, true)?;
    check_nonneg("particle shear_modulus_pa", particle.shear_modulus_pa, true)?;
    let f = g_pa / particle.shear_modulus_pa;
    let urea = Material {
        shear_modulus_pa: g_pa,
        ..particle.clone()
    };
    let wall = Material {
        shear_modulus_pa: wall.shear_modulus_pa * f,
        ..wall.clone()
    };
    let mut t = MaterialTable::new(vec![urea, wall], pp)?;
    t.set_interaction(0, 1, pw)?;
    t.set_interaction(1, 1, pw)?;
    Ok(t)
}

/// The step `fraction` × Rayleigh of a `particle` sphere with shear modulus `g_pa` (fixed,
/// because the simulations start empty and are filled by a factory).
fn fixed_step(
    fraction: f64,
    radius_m: f64,
    particle: &Material,
    g_pa: f64,
) -> Result<TimeStep, SimError> {
    if !(fraction > 0.0 && fraction <= 1.0) {
        return Err(SimError::InvalidParameter {
            what: "rayleigh_fraction".into(),
            value: fraction,
            hint: "must be in (0, 1]",
        });
    }
    let m = Material {
        shear_modulus_pa: g_pa,
        ..particle.clone()
    };
    Ok(TimeStep::Fixed(
        fraction * rayleigh_time_step_s(radius_m, &m),
    ))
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

/// What the two calibration tests share: the spheres, the plate they land or rest on (the plane
/// z = 0), and the contact model between them.
#[derive(Debug, Clone, PartialEq)]
pub struct CalibrationModel {
    /// Particle radius, m (the study: 0.8475e-3).
    pub radius_m: f64,
    /// Particle material (the study's urea).
    pub particle: Material,
    /// Plate material (the study's polypropylene).
    pub wall: Material,
    /// Particle shear modulus used, Pa (the study: 2.8e7; the plate's is scaled alike).
    pub shear_modulus_pa: f64,
    /// Time step as a fraction of the Rayleigh step (the study: 0.2).
    pub rayleigh_fraction: f64,
    /// Urea–urea interaction.
    pub particle_particle: Interaction,
    /// Urea–plate interaction.
    pub particle_wall: Interaction,
    /// Rolling-friction model.
    pub rolling: RollingModel,
}

impl CalibrationModel {
    /// The study's spheres, plate and contact model with the materials and coefficients of a rig
    /// file's `[twin]`.
    pub fn from_twin(c: &TwinConfig) -> Self {
        Self {
            radius_m: c.particle_radius_m,
            particle: Material::from_twin("urea", &c.particle),
            wall: Material::from_twin("plate", &c.wall),
            shear_modulus_pa: c.particle.shear_modulus_pa,
            rayleigh_fraction: c.rayleigh_fraction,
            particle_particle: c.particle_particle.into(),
            particle_wall: c.particle_wall.into(),
            rolling: RollingModel::ConstantTorque,
        }
    }

    /// An empty simulation of the plate in the domain `lo`..`hi` at [`fixed_step`], particles
    /// that leave the domain removed (the caller has checked the radius).
    fn plate_simulation(&self, lo: [f64; 3], hi: [f64; 3]) -> Result<Simulation, SimError> {
        let r = self.radius_m;
        let mats = materials(
            &self.particle,
            &self.wall,
            self.shear_modulus_pa,
            self.particle_particle,
            self.particle_wall,
        )?;
        let cfg = SimConfig {
            time_step: fixed_step(
                self.rayleigh_fraction,
                r,
                &self.particle,
                self.shear_modulus_pa,
            )?,
            skin_m: 0.4 * r,
            domain_lo: lo,
            domain_hi: hi,
            rolling: self.rolling,
            on_leave: LeavePolicy::Remove,
            ..SimConfig::default()
        };
        let walls = vec![Wall::plane("plate", [0.0; 3], [0.0, 0.0, 1.0], 1)?];
        Simulation::new(cfg, mats, &[], walls)
    }

    /// Mass of one sphere, kg.
    fn sphere_mass_kg(&self) -> f64 {
        self.particle.density_kg_per_m3 * 4.0 / 3.0 * std::f64::consts::PI * self.radius_m.powi(3)
    }
}

/// The angle-of-repose test.
#[derive(Debug, Clone, PartialEq)]
pub struct ReposeSpec {
    /// Particles poured (the study: 1000).
    pub particles: usize,
    /// Spheres, plate and contact model.
    pub model: CalibrationModel,
    /// Pour rate, particles/s.
    pub rate_per_s: f64,
    /// Height of the pouring region's floor above the plate, m (default 50 mm: the region must
    /// stay clear of the growing pile, which reaches ~2× its final height while it is poured;
    /// at 20 mm the pile grew into the region, stalled the pour and set the result by that).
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
        Self::from_twin(&TwinConfig::STUDY)
    }
}

impl ReposeSpec {
    /// The study's set-up with the materials and coefficients of a rig file's `[twin]`.
    pub fn from_twin(c: &TwinConfig) -> Self {
        Self {
            particles: 1000,
            model: CalibrationModel::from_twin(c),
            rate_per_s: 2000.0,
            drop_height_m: 0.05,
            max_time_s: 3.0,
            rest_speed_m_per_s: 2e-3,
            seed: 3,
        }
    }

    /// A small, softer version for tests (`particles` spheres, G = 5e6 Pa, poured 40 mm up).
    pub fn ci(particles: usize) -> Self {
        let mut spec = Self {
            particles,
            drop_height_m: 0.04,
            max_time_s: 1.5,
            ..Self::default()
        };
        spec.model.shear_modulus_pa = 5e6;
        spec
    }
}

/// The pile.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReposeResult {
    /// Angle of repose, degrees, measured as the study did on its images: the pile's side
    /// silhouette seen from three directions 60° apart, each flank's boundary fitted by least
    /// squares between 20 % and 80 % of the height above the base layer; the mean of the six.
    pub angle_deg: f64,
    /// The same from the axisymmetric profile (top of the spheres in 1 d radial bins), degrees
    /// (`None` where the profile has too few bins in the band, e.g. a narrow tower).
    pub radial_angle_deg: Option<f64>,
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
    angle_of_repose_pile(spec).map(|(r, _)| r)
}

/// Run the repose test and keep the pile: the result and every sphere on the plate at the
/// end as (x, y, z, radius), m (to render the pile, e.g. for the photo measurement).
pub fn angle_of_repose_pile(spec: &ReposeSpec) -> Result<(ReposeResult, Vec<[f64; 4]>), SimError> {
    let r = spec.model.radius_m;
    check_nonneg("radius_m", r, true)?;
    check_nonneg("rate_per_s", spec.rate_per_s, true)?;
    if spec.particles < 50 {
        return Err(SimError::Config(format!(
            "repose test needs at least 50 particles, got {}",
            spec.particles
        )));
    }
    let span = 150.0 * r * (spec.particles as f64 / 1000.0).cbrt().max(0.5);
    let mut sim = spec.model.plate_simulation(
        [-span, -span, -4.0 * r],
        [span, span, spec.drop_height_m + 20.0 * r],
    )?;
    let m = spec.model.sphere_mass_kg();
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
    let (radial_angle_deg, height_m, radius_m) = pile_angle(&sim, r)?;
    let angle_deg = silhouette_angle(&sim, r)?;
    let p = sim.particles();
    let pile = (0..p.len())
        .filter(|&i| p.active[i])
        .map(|i| {
            let x = p.position[i];
            [x[0], x[1], x[2], p.radius[i]]
        })
        .collect();
    Ok((
        ReposeResult {
            angle_deg,
            radial_angle_deg,
            height_m,
            radius_m,
            particles: sim.active_count(),
            time_s: sim.time_s(),
            steps: sim.step_count(),
        },
        pile,
    ))
}

/// Angle of a pile centred on the z axis: the top of the spheres in radial bins one diameter
/// wide, a least-squares line through the bins whose top lies between 20 % and 80 % of the
/// pile's height (above the plate's monolayer). Returns (angle °, height m, radius m); the angle
/// is `None` when fewer than 3 bins lie in the band.
fn pile_angle(sim: &Simulation, r: f64) -> Result<(Option<f64>, f64, f64), SimError> {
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
    if h < 4.0 * r {
        return Err(SimError::Config(format!(
            "pile too flat to measure (height {:.2} mm): more particles",
            h * 1e3
        )));
    }
    if pts.len() < 3 {
        return Ok((None, h, (edge as f64 + 1.0) * bin));
    }
    let nn = pts.len() as f64;
    let mr = pts.iter().map(|p| p.0).sum::<f64>() / nn;
    let mz = pts.iter().map(|p| p.1).sum::<f64>() / nn;
    let sxy: f64 = pts.iter().map(|p| (p.0 - mr) * (p.1 - mz)).sum();
    let sxx: f64 = pts.iter().map(|p| (p.0 - mr).powi(2)).sum();
    let slope = sxy / sxx.max(1e-300);
    Ok((
        Some((-slope).atan().to_degrees()),
        h,
        (edge as f64 + 1.0) * bin,
    ))
}

/// Least-squares slope (rise per run) of points (x, z).
fn slope(pts: &[(f64, f64)]) -> f64 {
    let nn = pts.len() as f64;
    let mx = pts.iter().map(|p| p.0).sum::<f64>() / nn;
    let mz = pts.iter().map(|p| p.1).sum::<f64>() / nn;
    let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - mz)).sum();
    let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
    sxy / sxx.max(1e-300)
}

/// The study's image measurement (section 2.3.1: boundary extracted, slope by least squares,
/// three directions): for each view direction the silhouette's upper boundary z(u) over the
/// horizontal image coordinate u (top of every sphere's disc, sampled every R/2), split at the
/// summit; each flank's outline (the highest boundary between the pile's edge and each point,
/// so that a dip between grains or towers is bridged, as a photo's outline does) between 20 %
/// and 80 % of the height above the base layer (2R) is fitted by a straight line against the
/// distance from the summit; the result is the mean angle of the six flanks, degrees.
fn silhouette_angle(sim: &Simulation, r: f64) -> Result<f64, SimError> {
    let p = sim.particles();
    let act: Vec<usize> = (0..p.len()).filter(|&i| p.active[i]).collect();
    if act.is_empty() {
        return Err(SimError::Config("no particles left on the plate".into()));
    }
    let n = act.len() as f64;
    let cx = act.iter().map(|&i| p.position[i][0]).sum::<f64>() / n;
    let cy = act.iter().map(|&i| p.position[i][1]).sum::<f64>() / n;
    let du = 0.5 * r;
    let mut angles = Vec::new();
    for view in 0..3 {
        let phi = view as f64 * std::f64::consts::PI / 3.0;
        let (s, c) = phi.sin_cos();
        // image axis e = (−sin φ, cos φ): u = e · (x − centre)
        let us: Vec<(f64, f64)> = act
            .iter()
            .map(|&i| {
                let x = p.position[i];
                (-(x[0] - cx) * s + (x[1] - cy) * c, x[2])
            })
            .collect();
        let umax = us.iter().map(|q| q.0.abs()).fold(0.0f64, f64::max) + r;
        let nb = (umax / du).ceil() as i64;
        let mut top: Vec<(f64, f64)> = Vec::new();
        for k in -nb..=nb {
            let u = k as f64 * du;
            let z = us
                .iter()
                .filter(|q| (q.0 - u).abs() < r)
                .map(|q| q.1 + (r * r - (q.0 - u).powi(2)).sqrt())
                .fold(f64::NEG_INFINITY, f64::max);
            if z.is_finite() {
                top.push((u, z));
            }
        }
        let h = top.iter().map(|t| t.1).fold(0.0f64, f64::max);
        let base = 2.0 * r;
        let (lo, hi) = (base + 0.2 * (h - base), base + 0.8 * (h - base));
        // the summit: the middle of the samples at the greatest height
        let at_top: Vec<usize> = (0..top.len()).filter(|&k| top[k].1 >= h).collect();
        let Some((&first, &last)) = at_top.first().zip(at_top.last()) else {
            continue;
        };
        let m = (first + last) / 2;
        let um = top[m].0;
        // each flank as a photo's outline shows it: from the pile's edge towards the summit,
        // the highest boundary so far (a dip between grains or towers is bridged), its points in
        // the height band, against the distance from the summit
        let left = (0..m).scan(f64::NEG_INFINITY, |env, k| {
            *env = env.max(top[k].1);
            Some((um - top[k].0, *env))
        });
        let right = (m + 1..top.len()).rev().scan(f64::NEG_INFINITY, |env, k| {
            *env = env.max(top[k].1);
            Some((top[k].0 - um, *env))
        });
        let flanks: [Vec<(f64, f64)>; 2] = [left.collect(), right.collect()];
        for flank in flanks {
            let pts: Vec<(f64, f64)> = flank
                .into_iter()
                .filter(|t| t.1 >= lo && t.1 <= hi)
                .collect();
            if pts.len() >= 3 {
                angles.push((-slope(&pts)).atan().to_degrees());
            }
        }
    }
    if angles.len() < 4 {
        return Err(SimError::Config(
            "pile too flat to measure its silhouette: more particles".into(),
        ));
    }
    Ok(angles.iter().sum::<f64>() / angles.len() as f64)
}

/// The sliding-plate test.
#[derive(Debug, Clone, PartialEq)]
pub struct SlidingSpec {
    /// Particles generated (the study: 50).
    pub particles: usize,
    /// Spheres, plate and contact model.
    pub model: CalibrationModel,
    /// Generation rate, particles/s (the study: 10).
    pub rate_per_s: f64,
    /// Tilt starts at, s (the study: 5).
    pub tilt_start_s: f64,
    /// Tilt rate, rad/s (the study: 1).
    pub tilt_rad_per_s: f64,
    /// Distance from the hinge to the particles' generation region, m.
    pub hinge_distance_m: f64,
    /// The study's onset criterion, "the first sustained departure of the ensemble-averaged
    /// particle velocity from the stationary baseline", made numerical: the mean speed of the
    /// particles relative to the plate (their velocity minus the plate's rigid-body velocity
    /// at their centres; the baseline is 0 for particles at rest on the plate) must exceed this,
    /// m/s …
    pub onset_speed_m_per_s: f64,
    /// … and stay above it for this long, s ("sustained"); the onset is the first sample of
    /// that excursion.
    pub onset_persist_s: f64,
    /// Give up above this angle, degrees.
    pub max_angle_deg: f64,
    /// Seed.
    pub seed: u64,
}

impl Default for SlidingSpec {
    fn default() -> Self {
        Self::from_twin(&TwinConfig::STUDY)
    }
}

impl SlidingSpec {
    /// The study's set-up with the materials and coefficients of a rig file's `[twin]`.
    pub fn from_twin(c: &TwinConfig) -> Self {
        Self {
            particles: 50,
            model: CalibrationModel::from_twin(c),
            rate_per_s: 10.0,
            tilt_start_s: 5.0,
            tilt_rad_per_s: 1.0,
            hinge_distance_m: 0.05,
            onset_speed_m_per_s: 2e-3,
            onset_persist_s: 0.05,
            max_angle_deg: 60.0,
            seed: 5,
        }
    }

    /// A small, softer, faster version for tests: 20 particles at 100/s, tilt from 0.4 s.
    pub fn ci() -> Self {
        let mut spec = Self {
            particles: 20,
            rate_per_s: 100.0,
            tilt_start_s: 0.4,
            ..Self::default()
        };
        spec.model.shear_modulus_pa = 1e6;
        spec
    }
}

/// The sliding test's outcome.
#[derive(Debug, Clone, PartialEq)]
pub struct SlidingResult {
    /// Plate angle at the onset of sliding, degrees.
    pub angle_deg: f64,
    /// Particles on the plate.
    pub particles: usize,
    /// Simulated time at the onset, s.
    pub time_s: f64,
    /// Steps.
    pub steps: u64,
    /// The velocity response (the study's Figure 9): (time s, plate angle °, mean absolute
    /// particle speed m/s, mean speed relative to the plate m/s), one row per millisecond from
    /// the tilt's start.
    pub response: Vec<[f64; 4]>,
}

/// Run the sliding test. The plate is the plane z = 0 with its hinge along the y axis; from
/// `tilt_start_s` it turns about the hinge so that its far end (x > 0) rises.
pub fn sliding_angle(spec: &SlidingSpec) -> Result<SlidingResult, SimError> {
    let r = spec.model.radius_m;
    check_nonneg("radius_m", r, true)?;
    check_nonneg("rate_per_s", spec.rate_per_s, true)?;
    check_nonneg("tilt_rad_per_s", spec.tilt_rad_per_s, true)?;
    check_nonneg("tilt_start_s", spec.tilt_start_s, true)?;
    check_nonneg("onset_speed_m_per_s", spec.onset_speed_m_per_s, true)?;
    check_nonneg("onset_persist_s", spec.onset_persist_s, false)?;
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
    let xc = spec.hinge_distance_m;
    let span = xc + 0.05;
    let mut sim = spec
        .model
        .plate_simulation([-span, -0.05, -span], [span, 0.05, span])?;
    // generation as EDEM's factory does it: particle k appears at t = k / rate (the first at
    // t = 0), at a random free spot of the region above the plate
    let w = 7.0 * r;
    let mut rng = SplitMix64::new(spec.seed);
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
    let rotation = Rotation {
        center: [0.0; 3],
        axis: [0.0, -1.0, 0.0],
        omega_rad_per_s: om,
    };
    let plate =
        Wall::plane("plate (tilting)", [0.0; 3], [s0, 0.0, c0], 1)?.with_motion(Motion {
            translation: None,
            rotation: Some(rotation),
        })?;
    sim.set_wall(0, plate)?;
    // plate's rigid-body velocity at x: ω × x with ω = −om ŷ about the hinge at the origin
    let plate_velocity = |x: [f64; 3]| [-om * x[2], 0.0, om * x[0]];
    let speeds = |sim: &Simulation| {
        let p = sim.particles();
        let (mut abs, mut rel, mut n) = (0.0f64, 0.0f64, 0.0f64);
        for i in 0..p.len() {
            if p.active[i] {
                abs += norm2(p.velocity[i]).sqrt();
                rel += norm2(sub(p.velocity[i], plate_velocity(p.position[i]))).sqrt();
                n += 1.0;
            }
        }
        (abs / n.max(1.0), rel / n.max(1.0))
    };
    let every = ((1e-3 / sim.dt_s()).ceil() as u64).max(1);
    let persist = (spec.onset_persist_s / (every as f64 * sim.dt_s())).ceil() as usize;
    let mut response: Vec<[f64; 4]> = Vec::new();
    // index of the first sample of the current excursion above the threshold
    let mut above_since: Option<usize> = None;
    loop {
        sim.run_steps(every)?;
        let t = sim.time_s();
        let phi = om * (t - t0);
        let (v_abs, v_rel) = speeds(&sim);
        response.push([t, phi.to_degrees(), v_abs, v_rel]);
        let k = response.len() - 1;
        if v_rel > spec.onset_speed_m_per_s {
            let first = *above_since.get_or_insert(k);
            if k - first >= persist {
                let onset = response[first];
                return Ok(SlidingResult {
                    angle_deg: onset[1],
                    particles: sim.active_count(),
                    time_s: onset[0],
                    steps: sim.step_count(),
                    response,
                });
            }
        } else {
            above_since = None;
        }
        if phi.to_degrees() > spec.max_angle_deg {
            return Err(SimError::Config(format!(
                "no sliding up to {} degrees",
                spec.max_angle_deg
            )));
        }
    }
}

/// The engine's revision for caches of its results: the crate's version and a number raised
/// whenever a change moves simulated results (contact law, integrator, a test's set-up or
/// measurement). Cached virtual-test results keyed by another revision are not reused.
pub const ENGINE_REVISION: &str = concat!("sim-twin ", env!("CARGO_PKG_VERSION"), " results r2");

/// The study's two virtual calibration tests.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum VirtualTest {
    /// The angle-of-repose pile ([`angle_of_repose`]).
    Repose,
    /// The tilting plate ([`sliding_angle`]).
    Sliding,
}

impl VirtualTest {
    /// Both tests.
    pub const ALL: [VirtualTest; 2] = [VirtualTest::Repose, VirtualTest::Sliding];

    /// The name on the command line: `repose`, `sliding`.
    pub fn name(self) -> &'static str {
        match self {
            VirtualTest::Repose => "repose",
            VirtualTest::Sliding => "sliding",
        }
    }

    /// The response's column in a results file: `angle_of_repose_deg`, `sliding_angle_deg`.
    pub fn response(self) -> &'static str {
        match self {
            VirtualTest::Repose => "angle_of_repose_deg",
            VirtualTest::Sliding => "sliding_angle_deg",
        }
    }

    /// The study's physical measurement, degrees: 33.23° (its Table 3) and 15.32° (Table 4).
    pub fn physical_target_deg(self) -> f64 {
        match self {
            VirtualTest::Repose => 33.23,
            VirtualTest::Sliding => 15.32,
        }
    }

    /// The relative difference from the physical target that the study's own consistency
    /// check reached with its calibrated set (Table 10): 1.71 % and 3.98 %.
    pub fn study_consistency_percent(self) -> f64 {
        match self {
            VirtualTest::Repose => 1.71,
            VirtualTest::Sliding => 3.98,
        }
    }

    /// The test at the study's size with a rig file's `[twin]`, with its default seed.
    pub fn study_size(self, twin: &TwinConfig) -> TestSpec {
        match self {
            VirtualTest::Repose => TestSpec::Repose(ReposeSpec::from_twin(twin)),
            VirtualTest::Sliding => TestSpec::Sliding(SlidingSpec::from_twin(twin)),
        }
    }
}

/// One virtual test, set up: what a design run simulates.
#[derive(Debug, Clone, PartialEq)]
pub enum TestSpec {
    /// A repose pile.
    Repose(ReposeSpec),
    /// A tilting plate.
    Sliding(SlidingSpec),
}

impl TestSpec {
    /// Which test.
    pub fn test(&self) -> VirtualTest {
        match self {
            TestSpec::Repose(_) => VirtualTest::Repose,
            TestSpec::Sliding(_) => VirtualTest::Sliding,
        }
    }

    /// The seed of the pour or of the generation.
    pub fn seed(&self) -> u64 {
        match self {
            TestSpec::Repose(s) => s.seed,
            TestSpec::Sliding(s) => s.seed,
        }
    }

    /// The same set-up with another seed.
    pub fn with_seed(&self, seed: u64) -> Self {
        let mut s = self.clone();
        match &mut s {
            TestSpec::Repose(r) => r.seed = seed,
            TestSpec::Sliding(r) => r.seed = seed,
        }
        s
    }

    /// The contact model.
    pub fn model_mut(&mut self) -> &mut CalibrationModel {
        match self {
            TestSpec::Repose(s) => &mut s.model,
            TestSpec::Sliding(s) => &mut s.model,
        }
    }

    /// Run it: the angle, degrees.
    pub fn run(&self) -> Result<f64, SimError> {
        match self {
            TestSpec::Repose(s) => angle_of_repose(s).map(|r| r.angle_deg),
            TestSpec::Sliding(s) => sliding_angle(s).map(|r| r.angle_deg),
        }
    }

    /// Everything that decides the result, as text: the engine's revision and every field of
    /// the set-up (materials, contacts, sizes, rates, criteria, seed; floats in Rust's
    /// shortest round-trip form). Equal keys give equal results.
    pub fn cache_key(&self) -> String {
        format!("{ENGINE_REVISION}; {self:?}")
    }
}
