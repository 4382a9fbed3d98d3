//! The time loop: structure-of-arrays particle state, the sorted-grid Verlet neighbour list with
//! contact history kept across rebuilds, the parallel force pass, velocity-Verlet integration
//! with quaternion orientation, and the per-step checks (NaN, domain, Rayleigh step).
//!
//! Parallelism: each particle sums the forces on itself over a full (both-ways) neighbour list,
//! so every force is computed by one thread in a fixed order: results are bit-identical for a
//! given input whatever the thread count. Steps that do not rebuild the list allocate nothing;
//! a rebuild reuses its buffers and only grows them when the list gets longer.

use rayon::prelude::*;

use crate::contact::{contact_force, contact_force_split, ContactGeom, History, RollingModel};
use crate::error::{check_nonneg, SimError};
use crate::geometry::{Pose, Wall, WallHit, MAX_MESH_HITS};
use crate::material::{rayleigh_time_step_s, MaterialTable};
use crate::math::{add, axpy, cross, dot, finite3, norm2, quat_integrate, scale, sub, unit, V3};
use crate::par::{for_rows, Layout};

/// How the time step is chosen.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TimeStep {
    /// This fraction of the Rayleigh step (the study: 0.2).
    RayleighFraction(f64),
    /// A fixed step, s (refused above the Rayleigh step).
    Fixed(f64),
}

/// What to do with a particle outside the domain.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LeavePolicy {
    /// Stop with [`SimError::LeftDomain`].
    Error,
    /// Remove it and count its mass as discharged.
    Remove,
}

/// Simulation-wide settings.
#[derive(Debug, Clone)]
pub struct SimConfig {
    /// Gravity, m/s².
    pub gravity_m_per_s2: V3,
    /// Time step choice.
    pub time_step: TimeStep,
    /// Neighbour-list skin, m (rebuild when a particle moved half of it).
    pub skin_m: f64,
    /// Domain lower corner, m.
    pub domain_lo: V3,
    /// Domain upper corner, m.
    pub domain_hi: V3,
    /// Rolling-friction model.
    pub rolling: RollingModel,
    /// Particles outside the domain.
    pub on_leave: LeavePolicy,
    /// Remove particles whose centre falls below this height (an outlet), m.
    pub remove_below_z_m: Option<f64>,
    /// Largest initial overlap allowed, as a fraction of the smaller radius.
    pub max_initial_overlap_fraction: f64,
    /// Reorder particles along the grid at start-up (cache locality); ids keep the input order.
    pub sort_particles: bool,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            gravity_m_per_s2: [0.0, 0.0, -9.81],
            time_step: TimeStep::RayleighFraction(0.2),
            skin_m: 0.4e-3,
            domain_lo: [-1.0; 3],
            domain_hi: [1.0; 3],
            rolling: RollingModel::ConstantTorque,
            on_leave: LeavePolicy::Error,
            remove_below_z_m: None,
            max_initial_overlap_fraction: 0.05,
            sort_particles: true,
        }
    }
}

/// One particle's initial state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ParticleInit {
    /// Centre, m.
    pub position: V3,
    /// Velocity, m/s.
    pub velocity: V3,
    /// Angular velocity, rad/s.
    pub omega: V3,
    /// Radius, m.
    pub radius_m: f64,
    /// Material index.
    pub material: usize,
}

impl ParticleInit {
    /// A particle at rest.
    pub fn at_rest(position: V3, radius_m: f64, material: usize) -> Self {
        Self {
            position,
            velocity: [0.0; 3],
            omega: [0.0; 3],
            radius_m,
            material,
        }
    }
}

/// Force and torque on a particle from its contacts.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Load {
    /// Contact force, N (gravity not included).
    pub force: V3,
    /// Contact torque, N·m.
    pub torque: V3,
}

/// The particle state, one array per quantity.
#[derive(Debug, Clone, Default)]
pub struct Particles {
    /// Caller's id (input index, or the LAMMPS atom id).
    pub id: Vec<u64>,
    /// Centres, m.
    pub position: Vec<V3>,
    /// Velocities, m/s.
    pub velocity: Vec<V3>,
    /// Angular velocities, rad/s.
    pub omega: Vec<V3>,
    /// Orientation quaternions [w, x, y, z].
    pub orientation: Vec<[f64; 4]>,
    /// Radii, m.
    pub radius: Vec<f64>,
    /// Masses, kg.
    pub mass: Vec<f64>,
    /// 1 / mass.
    pub inv_mass: Vec<f64>,
    /// 1 / moment of inertia (solid sphere, 2/5 m r²).
    pub inv_inertia: Vec<f64>,
    /// Material indices.
    pub material: Vec<u16>,
    /// False once removed.
    pub active: Vec<bool>,
}

impl Particles {
    /// Number of particle slots (removed ones included).
    pub fn len(&self) -> usize {
        self.position.len()
    }
    /// True without particles.
    pub fn is_empty(&self) -> bool {
        self.position.is_empty()
    }
    fn push(&mut self, id: u64, p: &ParticleInit, density: f64) {
        let r = p.radius_m;
        let m = density * 4.0 / 3.0 * std::f64::consts::PI * r * r * r;
        self.id.push(id);
        self.position.push(p.position);
        self.velocity.push(p.velocity);
        self.omega.push(p.omega);
        self.orientation.push([1.0, 0.0, 0.0, 0.0]);
        self.radius.push(r);
        self.mass.push(m);
        self.inv_mass.push(1.0 / m);
        self.inv_inertia.push(1.0 / (0.4 * m * r * r));
        self.material.push(p.material as u16);
        self.active.push(true);
    }
    fn permute(&mut self, order: &[usize]) {
        fn p<T: Copy>(v: &mut Vec<T>, o: &[usize]) {
            let nv: Vec<T> = o.iter().map(|&i| v[i]).collect();
            *v = nv;
        }
        p(&mut self.id, order);
        p(&mut self.position, order);
        p(&mut self.velocity, order);
        p(&mut self.omega, order);
        p(&mut self.orientation, order);
        p(&mut self.radius, order);
        p(&mut self.mass, order);
        p(&mut self.inv_mass, order);
        p(&mut self.inv_inertia, order);
        p(&mut self.material, order);
        p(&mut self.active, order);
    }
}

/// Uniform grid over the domain, particles sorted by cell (counting sort).
#[derive(Debug, Clone, Default)]
struct Grid {
    lo: V3,
    inv_h: f64,
    dims: [usize; 3],
    cell_start: Vec<u32>,
    sorted: Vec<u32>,
    cell_of: Vec<u32>,
}

impl Grid {
    fn setup(&mut self, lo: V3, hi: V3, h: f64) {
        let mut h = h;
        loop {
            let dims = [0, 1, 2].map(|k| (((hi[k] - lo[k]) / h).ceil() as usize).max(1));
            if dims[0].saturating_mul(dims[1]).saturating_mul(dims[2]) <= 1 << 25 {
                self.dims = dims;
                break;
            }
            h *= 1.25;
        }
        self.lo = lo;
        self.inv_h = 1.0 / h;
    }
    #[inline(always)]
    fn coords(&self, p: V3) -> [usize; 3] {
        [0, 1, 2]
            .map(|k| (((p[k] - self.lo[k]) * self.inv_h).max(0.0) as usize).min(self.dims[k] - 1))
    }
    fn build(&mut self, pos: &[V3], active: &[bool]) {
        let ncell = self.dims[0] * self.dims[1] * self.dims[2];
        self.cell_start.clear();
        self.cell_start.resize(ncell + 1, 0);
        self.cell_of.clear();
        for (p, &a) in pos.iter().zip(active) {
            let c = if a {
                let [x, y, z] = self.coords(*p);
                (x + self.dims[0] * (y + self.dims[1] * z)) as u32
            } else {
                u32::MAX
            };
            self.cell_of.push(c);
            if a {
                self.cell_start[c as usize + 1] += 1;
            }
        }
        for k in 0..ncell {
            self.cell_start[k + 1] += self.cell_start[k];
        }
        let total = self.cell_start[ncell] as usize;
        self.sorted.clear();
        self.sorted.resize(total, 0);
        // fill from per-cell cursors kept in a temporary pass over cell_start (stable order)
        let mut cursor = std::mem::take(&mut self.cell_of);
        // reuse: convert cell ids into destination slots
        let mut next = self.cell_start.clone();
        for (i, c) in cursor.iter_mut().enumerate() {
            if *c != u32::MAX {
                let slot = next[*c as usize];
                next[*c as usize] += 1;
                self.sorted[slot as usize] = i as u32;
            }
        }
        self.cell_of = cursor;
    }
    /// Call `f(j)` for every particle in the 27 cells around `p`.
    #[inline(always)]
    fn for_near(&self, p: V3, mut f: impl FnMut(usize)) {
        let [cx, cy, cz] = self.coords(p);
        let [nx, ny, nz] = self.dims;
        for z in cz.saturating_sub(1)..=(cz + 1).min(nz - 1) {
            for y in cy.saturating_sub(1)..=(cy + 1).min(ny - 1) {
                let row = nx * (y + ny * z);
                let x0 = cx.saturating_sub(1);
                let x1 = (cx + 1).min(nx - 1);
                let s = self.cell_start[row + x0] as usize;
                let e = self.cell_start[row + x1 + 1] as usize;
                for &j in &self.sorted[s..e] {
                    f(j as usize);
                }
            }
        }
    }
}

/// Counters and totals of a running simulation.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Counters {
    /// Neighbour-list rebuilds.
    pub rebuilds: u64,
    /// Particles removed (outlet or domain).
    pub removed: u64,
    /// Mass removed, kg.
    pub removed_mass_kg: f64,
    /// Wall-clock seconds spent in neighbour-list rebuilds.
    pub rebuild_s: f64,
    /// Wall-clock seconds spent in the force pass (contacts, walls, gather).
    pub force_s: f64,
    /// Wall-clock seconds spent in `step` altogether (the rest is integration and checks).
    pub step_s: f64,
}

/// A DEM simulation.
#[derive(Debug)]
pub struct Simulation {
    cfg: SimConfig,
    materials: MaterialTable,
    walls: Vec<Wall>,
    poses: Vec<Pose>,
    /// Particle state (read it freely; change it through the methods).
    particles: Particles,
    load: Vec<Load>,
    /// ω/|ω| per particle, refreshed each step for the type A rolling torque.
    omega_hat: Vec<V3>,
    dt_s: f64,
    rayleigh_s: f64,
    step: u64,
    time_s: f64,
    // neighbour list (CSR, rows sorted by j) and its history
    off: Vec<u32>,
    idx: Vec<u32>,
    on: Vec<bool>,
    ht: Vec<V3>,
    hr: Vec<V3>,
    pout: Vec<PairOut>,
    old_off: Vec<u32>,
    old_idx: Vec<u32>,
    old_on: Vec<bool>,
    old_ht: Vec<V3>,
    old_hr: Vec<V3>,
    counts: Vec<u32>,
    // reverse index: for particle j, the entries k (in owners' rows) with idx[k] == j
    rev_off: Vec<u32>,
    rev: Vec<u32>,
    // wall history: WALL_SLOTS per wall and particle
    whist: Vec<History>,
    won: Vec<bool>,
    /// Per particle: bit w set when wall w (< 64) may touch it before the next rebuild.
    wmask: Vec<u64>,
    grid: Grid,
    x_at_build: Vec<V3>,
    max_gap_m: f64,
    need_rebuild: bool,
    counters: Counters,
}

/// History slots per wall and particle (a mesh keeps one per separate contact).
const WALL_SLOTS: usize = 1;

/// This step's result of a pair (i < j, in i's row) for the gather pass; valid where `on`.
#[derive(Debug, Clone, Copy, Default)]
struct PairOut {
    /// Force on i (on j: −this).
    force_i: V3,
    /// Torque on j.
    torque_j: V3,
}

impl Simulation {
    /// Build a simulation; checks parameters, the time step and initial overlaps.
    pub fn new(
        cfg: SimConfig,
        materials: MaterialTable,
        particles: &[ParticleInit],
        walls: Vec<Wall>,
    ) -> Result<Self, SimError> {
        check_nonneg("skin_m", cfg.skin_m, true)?;
        check_nonneg(
            "max_initial_overlap_fraction",
            cfg.max_initial_overlap_fraction,
            false,
        )?;
        if !finite3(cfg.gravity_m_per_s2) || !finite3(cfg.domain_lo) || !finite3(cfg.domain_hi) {
            return Err(SimError::Config(
                "gravity and domain corners must be finite".into(),
            ));
        }
        if (0..3).any(|k| cfg.domain_hi[k] <= cfg.domain_lo[k]) {
            return Err(SimError::Config(
                "domain_hi must exceed domain_lo on every axis".into(),
            ));
        }
        if let RollingModel::Epsd { damping_ratio } = cfg.rolling {
            check_nonneg("rolling damping_ratio", damping_ratio, false)?;
        }
        for w in &walls {
            if w.material >= materials.len() {
                return Err(SimError::Config(format!(
                    "wall {}: material {} not in the table ({} materials)",
                    w.name,
                    w.material,
                    materials.len()
                )));
            }
        }
        let mut p = Particles::default();
        for (k, pi) in particles.iter().enumerate() {
            Self::check_init(k, pi, &materials)?;
            let m = materials
                .material(pi.material)
                .map(|m| m.density_kg_per_m3)
                .unwrap_or(1.0);
            p.push(k as u64, pi, m);
        }
        let mut sim = Self {
            poses: walls.iter().map(|w| w.motion.pose(0.0)).collect(),
            walls,
            cfg,
            materials,
            particles: p,
            load: Vec::new(),
            omega_hat: Vec::new(),
            dt_s: 0.0,
            rayleigh_s: f64::INFINITY,
            step: 0,
            time_s: 0.0,
            off: vec![0],
            idx: Vec::new(),
            on: Vec::new(),
            ht: Vec::new(),
            hr: Vec::new(),
            pout: Vec::new(),
            old_off: vec![0],
            old_idx: Vec::new(),
            old_on: Vec::new(),
            old_ht: Vec::new(),
            old_hr: Vec::new(),
            counts: Vec::new(),
            rev_off: Vec::new(),
            rev: Vec::new(),
            whist: Vec::new(),
            won: Vec::new(),
            wmask: Vec::new(),
            grid: Grid::default(),
            x_at_build: Vec::new(),
            max_gap_m: 0.0,
            need_rebuild: true,
            counters: Counters::default(),
        };
        sim.max_gap_m = sim.jkr_max_gap();
        sim.set_time_step()?;
        sim.check_domain_initial()?;
        sim.setup_grid();
        if sim.cfg.sort_particles && !sim.particles.is_empty() {
            sim.grid
                .build(&sim.particles.position, &sim.particles.active);
            let order: Vec<usize> = sim.grid.sorted.iter().map(|&i| i as usize).collect();
            if order.len() == sim.particles.len() {
                sim.particles.permute(&order);
            }
        }
        sim.whist = vec![History::default(); sim.particles.len() * sim.walls.len() * WALL_SLOTS];
        sim.won = vec![false; sim.whist.len()];
        sim.load = vec![Load::default(); sim.particles.len()];
        sim.refresh_omega_hat();
        sim.rebuild();
        sim.check_overlaps()?;
        sim.compute_forces();
        Ok(sim)
    }

    fn check_init(k: usize, pi: &ParticleInit, materials: &MaterialTable) -> Result<(), SimError> {
        check_nonneg(format!("particle {k} radius_m"), pi.radius_m, true)?;
        if !finite3(pi.position) || !finite3(pi.velocity) || !finite3(pi.omega) {
            return Err(SimError::Config(format!(
                "particle {k}: position, velocity and omega must be finite"
            )));
        }
        if pi.material >= materials.len() {
            return Err(SimError::Config(format!(
                "particle {k}: material {} not in the table ({} materials)",
                pi.material,
                materials.len()
            )));
        }
        Ok(())
    }

    fn jkr_max_gap(&self) -> f64 {
        let n = self.materials.len();
        let rmax = self.particles.radius.iter().cloned().fold(0.0, f64::max);
        let mut g: f64 = 0.0;
        for a in 0..n {
            for b in 0..n {
                // δc grows (in magnitude) with R*; R* ≤ rmax (wall) bounds it
                g = g.max(
                    -self
                        .materials
                        .coeffs(a, b)
                        .jkr_cutoff_overlap_m(rmax.max(1e-12)),
                );
            }
        }
        g
    }

    fn set_time_step(&mut self) -> Result<(), SimError> {
        let mut tr = f64::INFINITY;
        let mut rr = 0.0;
        for (r, &m) in self.particles.radius.iter().zip(&self.particles.material) {
            if let Some(mat) = self.materials.material(m as usize) {
                let t = rayleigh_time_step_s(*r, mat);
                if t < tr {
                    tr = t;
                    rr = *r;
                }
            }
        }
        self.rayleigh_s = tr;
        self.dt_s = match self.cfg.time_step {
            TimeStep::RayleighFraction(f) => {
                if !(f > 0.0 && f <= 1.0) {
                    return Err(SimError::InvalidParameter {
                        what: "time_step Rayleigh fraction".into(),
                        value: f,
                        hint: "must be in (0, 1]",
                    });
                }
                if !tr.is_finite() {
                    return Err(SimError::Config(
                        "time_step: a Rayleigh fraction needs particles to take the Rayleigh \
                         step from; a simulation that starts empty (filled by a factory) needs \
                         TimeStep::Fixed (e.g. 0.2 × material::rayleigh_time_step_s)"
                            .into(),
                    ));
                }
                f * tr
            }
            TimeStep::Fixed(dt) => {
                check_nonneg("time_step_s", dt, true)?;
                if dt > tr {
                    return Err(SimError::StepTooLarge {
                        dt_s: dt,
                        rayleigh_s: tr,
                        radius_m: rr,
                    });
                }
                dt
            }
        };
        Ok(())
    }

    fn check_domain_initial(&self) -> Result<(), SimError> {
        for (i, x) in self.particles.position.iter().enumerate() {
            if (0..3).any(|k| x[k] < self.cfg.domain_lo[k] || x[k] > self.cfg.domain_hi[k]) {
                return Err(SimError::LeftDomain {
                    step: 0,
                    particle: i,
                    position: *x,
                    lo: self.cfg.domain_lo,
                    hi: self.cfg.domain_hi,
                });
            }
        }
        Ok(())
    }

    fn setup_grid(&mut self) {
        let rmax = self
            .particles
            .radius
            .iter()
            .cloned()
            .fold(0.0, f64::max)
            .max(1e-6);
        let h = 2.0 * (rmax + self.max_gap_m) + self.cfg.skin_m;
        self.grid.setup(self.cfg.domain_lo, self.cfg.domain_hi, h);
    }

    fn check_overlaps(&self) -> Result<(), SimError> {
        let p = &self.particles;
        for i in 0..p.len() {
            for k in self.off[i] as usize..self.off[i + 1] as usize {
                let j = self.idx[k] as usize;
                if j <= i {
                    continue;
                }
                let d = norm2(sub(p.position[i], p.position[j])).sqrt();
                let ov = p.radius[i] + p.radius[j] - d;
                let rmin = p.radius[i].min(p.radius[j]);
                if ov > self.cfg.max_initial_overlap_fraction * rmin {
                    return Err(SimError::InitialOverlap {
                        i: p.id[i] as usize,
                        j: p.id[j] as usize,
                        overlap_m: ov,
                        percent: 100.0 * ov / rmin,
                        limit_percent: 100.0 * self.cfg.max_initial_overlap_fraction,
                    });
                }
            }
        }
        Ok(())
    }

    /// Rebuild the neighbour list, carrying contact history over.
    fn rebuild(&mut self) {
        let n = self.particles.len();
        self.grid
            .build(&self.particles.position, &self.particles.active);
        std::mem::swap(&mut self.off, &mut self.old_off);
        std::mem::swap(&mut self.idx, &mut self.old_idx);
        std::mem::swap(&mut self.on, &mut self.old_on);
        std::mem::swap(&mut self.ht, &mut self.old_ht);
        std::mem::swap(&mut self.hr, &mut self.old_hr);
        let p = &self.particles;
        let grid = &self.grid;
        let extra = self.cfg.skin_m + self.max_gap_m;
        let near = |i: usize, f: &mut dyn FnMut(usize)| {
            if !p.active[i] {
                return;
            }
            let xi = p.position[i];
            let ri = p.radius[i];
            grid.for_near(xi, |j| {
                if j > i {
                    let c = ri + p.radius[j] + extra;
                    if norm2(sub(xi, p.position[j])) < c * c {
                        f(j);
                    }
                }
            });
        };
        self.counts.clear();
        self.counts.resize(n, 0);
        self.counts
            .par_iter_mut()
            .enumerate()
            .with_min_len(256)
            .for_each(|(i, c)| {
                let mut k = 0u32;
                near(i, &mut |_| k += 1);
                *c = k;
            });
        self.off.clear();
        self.off.push(0);
        let mut acc = 0u32;
        for &c in &self.counts {
            acc += c;
            self.off.push(acc);
        }
        self.idx.clear();
        self.idx.resize(acc as usize, 0);
        self.on.clear();
        self.on.resize(acc as usize, false);
        let epsd = matches!(self.cfg.rolling, RollingModel::Epsd { .. });
        self.ht.clear();
        self.ht.resize(acc as usize, [0.0; 3]);
        if epsd {
            self.hr.clear();
            self.hr.resize(acc as usize, [0.0; 3]);
        } else if self.hr.len() != acc as usize {
            // never read or written without a rolling spring: zeroed pages stay untouched
            self.hr = vec![[0.0; 3]; acc as usize];
        }
        self.pout.clear();
        self.pout.resize(acc as usize, PairOut::default());
        let old_off = &self.old_off;
        let old_idx = &self.old_idx;
        let old_on = &self.old_on;
        let old_ht = &self.old_ht;
        let old_hr = &self.old_hr;
        let old_n = old_off.len() - 1;
        let mut dummy: Vec<()> = vec![(); n];
        for_rows(
            0,
            &mut dummy,
            &mut self.idx[..],
            Layout::Csr(&self.off),
            (&mut self.on[..], (&mut self.ht[..], &mut self.hr[..])),
            Layout::Csr(&self.off),
            128,
            &|i, _, row, (onrow, (htrow, hrrow))| {
                let mut k = 0;
                near(i, &mut |j| {
                    row[k] = j as u32;
                    k += 1;
                });
                row.sort_unstable();
                if i < old_n {
                    let (s, e) = (old_off[i] as usize, old_off[i + 1] as usize);
                    let orow = &old_idx[s..e];
                    let oht = &old_ht[s..e];
                    let oon = &old_on[s..e];
                    let mut a = 0;
                    for (b, &j) in row.iter().enumerate() {
                        while a < orow.len() && orow[a] < j {
                            a += 1;
                        }
                        if a < orow.len() && orow[a] == j {
                            htrow[b] = oht[a];
                            if epsd {
                                hrrow[b] = old_hr[s + a];
                            }
                            onrow[b] = oon[a];
                        }
                    }
                }
            },
        );
        // wall candidates: static walls within reach + skin, moving walls always
        self.wmask.clear();
        self.wmask.resize(n, 0);
        let walls = &self.walls;
        let poses = &self.poses;
        let reach_extra = self.max_gap_m + self.cfg.skin_m;
        let nw = walls.len() * WALL_SLOTS;
        let p = &self.particles;
        for_rows(
            0,
            &mut self.wmask,
            &mut self.won[..],
            Layout::Stride(nw),
            &mut self.whist[..],
            Layout::Stride(nw),
            256,
            &|i, mask, wonrow: &mut [bool], wrow: &mut [History]| {
                let mut hits = [WallHit {
                    n: [0.0; 3],
                    distance_m: 0.0,
                }; MAX_MESH_HITS];
                let mut m = 0u64;
                for (w, (wall, pose)) in walls.iter().zip(poses).enumerate().take(64) {
                    let moving =
                        wall.motion.translation.is_some() || wall.motion.rotation.is_some();
                    if moving
                        || wall.shape.hits(
                            pose,
                            p.position[i],
                            p.radius[i] + reach_extra,
                            &mut hits,
                        ) > 0
                    {
                        m |= 1 << w;
                    } else if wonrow[w * WALL_SLOTS] {
                        wonrow[w * WALL_SLOTS] = false;
                        wrow[w * WALL_SLOTS].clear();
                    }
                }
                *mask = m;
            },
        );
        // reverse index (entries sorted by owner, so the gather order is fixed)
        self.rev_off.clear();
        self.rev_off.resize(n + 1, 0);
        for &j in &self.idx {
            self.rev_off[j as usize + 1] += 1;
        }
        for k in 0..n {
            self.rev_off[k + 1] += self.rev_off[k];
        }
        self.rev.clear();
        self.rev.resize(self.idx.len(), 0);
        self.counts.clear();
        self.counts.extend_from_slice(&self.rev_off[..n]);
        for (k, &j) in self.idx.iter().enumerate() {
            let c = &mut self.counts[j as usize];
            self.rev[*c as usize] = k as u32;
            *c += 1;
        }
        self.x_at_build.clear();
        self.x_at_build.extend_from_slice(&self.particles.position);
        self.counters.rebuilds += 1;
        self.need_rebuild = false;
    }

    fn refresh_omega_hat(&mut self) {
        self.omega_hat.clear();
        self.omega_hat.extend(
            self.particles
                .omega
                .iter()
                .map(|w| unit(*w).unwrap_or([0.0; 3])),
        );
    }

    /// Contact forces and torques on every particle (gravity is added by the integrator).
    fn compute_forces(&mut self) {
        let p = &self.particles;
        let what = &self.omega_hat;
        let wmask = &self.wmask;
        let mats = &self.materials;
        let walls = &self.walls;
        let poses = &self.poses;
        let idx = &self.idx;
        let rolling = self.cfg.rolling;
        let dt = self.dt_s;
        let gap = self.max_gap_m;
        let nw = walls.len() * WALL_SLOTS;
        let epsd = matches!(rolling, RollingModel::Epsd { .. });
        let off = &self.off;
        for_rows(
            0,
            &mut self.load,
            (
                &mut self.on[..],
                (&mut self.ht[..], (&mut self.hr[..], &mut self.pout[..])),
            ),
            Layout::Csr(off),
            (&mut self.won[..], &mut self.whist[..]),
            Layout::Stride(nw),
            128,
            &|i,
              load,
              (onrow, (htrow, (hrrow, orow))),
              (wonrow, wrow): (&mut [bool], &mut [History])| {
                let mut f = [0.0; 3];
                let mut t = [0.0; 3];
                if !p.active[i] {
                    *load = Load::default();
                    return;
                }
                let xi = p.position[i];
                let vi = p.velocity[i];
                let wi = p.omega[i];
                let ri = p.radius[i];
                let mi = p.mass[i];
                let mat_i = p.material[i] as usize;
                let ir_i = 1.4 * mi * ri * ri;
                let row = &idx[off[i] as usize..off[i + 1] as usize];
                for (k, &j) in row.iter().enumerate() {
                    let j = j as usize;
                    let d = sub(xi, p.position[j]);
                    let d2 = norm2(d);
                    let rj = p.radius[j];
                    let rs = ri + rj;
                    let reach = rs + gap;
                    if d2 >= reach * reach || d2 == 0.0 {
                        if onrow[k] {
                            onrow[k] = false;
                            htrow[k] = [0.0; 3];
                            if epsd {
                                hrrow[k] = [0.0; 3];
                            }
                        }
                        continue;
                    }
                    let dist = d2.sqrt();
                    let n = scale(d, 1.0 / dist);
                    let delta = rs - dist;
                    let c = mats.coeffs(mat_i, p.material[j] as usize);
                    if delta <= 0.0 && c.surface_energy_j_per_m2 <= 0.0 {
                        if onrow[k] {
                            onrow[k] = false;
                            htrow[k] = [0.0; 3];
                            if epsd {
                                hrrow[k] = [0.0; 3];
                            }
                        }
                        continue;
                    }
                    let mj = p.mass[j];
                    let arm_i = ri - 0.5 * delta;
                    let arm_j = rj - 0.5 * delta;
                    let wj = p.omega[j];
                    let vci = add(vi, cross(wi, scale(n, -arm_i)));
                    let vcj = add(p.velocity[j], cross(wj, scale(n, arm_j)));
                    let rolling_inertia = if epsd {
                        let ir_j = 1.4 * mj * rj * rj;
                        ir_i * ir_j / (ir_i + ir_j)
                    } else {
                        0.0
                    };
                    let g = ContactGeom {
                        n,
                        overlap_m: delta,
                        r_star_m: ri * rj / rs,
                        m_star_kg: mi * mj / (mi + mj),
                        arm_m: arm_i,
                        radius_m: ri,
                        v_rel: sub(vci, vcj),
                        omega_hat: what[i],
                        omega_rel: sub(wi, wj),
                        rolling_inertia,
                        arm_other_m: arm_j,
                        radius_other_m: rj,
                        omega_hat_other: what[j],
                    };
                    let out = contact_force_split(c, rolling, &g, &mut htrow[k], &mut hrrow[k], dt);
                    if out.normal_force_n == 0.0 && out.force == [0.0; 3] {
                        onrow[k] = false;
                        htrow[k] = [0.0; 3];
                        if epsd {
                            hrrow[k] = [0.0; 3];
                        }
                        continue;
                    }
                    orow[k] = PairOut {
                        force_i: out.force,
                        torque_j: out.torque_other,
                    };
                    onrow[k] = true;
                    f = add(f, out.force);
                    t = add(t, out.torque);
                }
                let mut hits = [WallHit {
                    n: [0.0; 3],
                    distance_m: 0.0,
                }; MAX_MESH_HITS];
                let mut mask = wmask[i];
                let nwall = walls.len();
                let mut w_next = 64usize;
                loop {
                    // walls from the candidate mask, then every wall past the 64th
                    let w = if mask != 0 {
                        let w = mask.trailing_zeros() as usize;
                        mask &= mask - 1;
                        w
                    } else if w_next < nwall {
                        w_next += 1;
                        w_next - 1
                    } else {
                        break;
                    };
                    let (wall, pose) = (&walls[w], &poses[w]);
                    let nh = wall.shape.hits(pose, xi, ri + gap, &mut hits);
                    let flag = &mut wonrow[w * WALL_SLOTS];
                    if nh == 0 {
                        if *flag {
                            wrow[w * WALL_SLOTS].clear();
                            *flag = false;
                        }
                        continue;
                    }
                    let slot = &mut wrow[w * WALL_SLOTS];
                    let c = mats.coeffs(mat_i, wall.material);
                    for (k, hit) in hits.iter().take(nh).enumerate() {
                        let delta = ri - hit.distance_m;
                        if delta <= 0.0 && c.surface_energy_j_per_m2 <= 0.0 {
                            if k == 0 {
                                slot.clear();
                                *flag = false;
                            }
                            continue;
                        }
                        let arm = hit.distance_m.max(0.0);
                        let pc = sub(xi, scale(hit.n, arm));
                        let vw = pose.velocity_at(pc);
                        let vci = add(vi, cross(wi, scale(hit.n, -arm)));
                        let g = ContactGeom {
                            n: hit.n,
                            overlap_m: delta,
                            r_star_m: ri,
                            m_star_kg: mi,
                            arm_m: arm,
                            radius_m: ri,
                            v_rel: sub(vci, vw),
                            omega_hat: what[i],
                            omega_rel: sub(wi, pose.angular_velocity()),
                            rolling_inertia: ir_i,
                            arm_other_m: 0.0,
                            radius_other_m: 0.0,
                            omega_hat_other: [0.0; 3],
                        };
                        // secondary mesh contacts (edges, corners) carry no tangential history
                        let mut tmp = History::default();
                        let h = if k == 0 {
                            *flag = true;
                            &mut *slot
                        } else {
                            &mut tmp
                        };
                        let out = contact_force(c, rolling, &g, h, dt);
                        f = add(f, out.force);
                        t = add(t, out.torque);
                    }
                }
                *load = Load {
                    force: f,
                    torque: t,
                };
            },
        );
        // gather: each particle adds what its lower-index neighbours computed for it
        let on = &self.on;
        let pout = &self.pout;
        let rev_off = &self.rev_off;
        let rev = &self.rev;
        self.load
            .par_iter_mut()
            .enumerate()
            .with_min_len(512)
            .for_each(|(j, load)| {
                for &k in &rev[rev_off[j] as usize..rev_off[j + 1] as usize] {
                    if on[k as usize] {
                        let s = &pout[k as usize];
                        load.force = sub(load.force, s.force_i);
                        load.torque = add(load.torque, s.torque_j);
                    }
                }
            });
    }

    /// Advance one step. Errors name the step and the particle (by its id).
    pub fn step(&mut self) -> Result<(), SimError> {
        let t_start = std::time::Instant::now();
        let dt = self.dt_s;
        let g = self.cfg.gravity_m_per_s2;
        let half = 0.5 * dt;
        let step_no = self.step + 1;
        let lo = self.cfg.domain_lo;
        let hi = self.cfg.domain_hi;
        let zmin = self.cfg.remove_below_z_m.unwrap_or(f64::NEG_INFINITY);
        // (1) half kick, drift; (2) checks, in one parallel pass
        let p = &mut self.particles;
        let load = &self.load;
        let xb = &self.x_at_build;
        let (max_d2, bad) = (
            p.position.par_iter_mut(),
            p.velocity.par_iter_mut(),
            p.omega.par_iter_mut(),
            self.omega_hat.par_iter_mut(),
            p.orientation.par_iter_mut(),
            p.inv_mass.par_iter(),
            p.inv_inertia.par_iter(),
            p.active.par_iter(),
            load.par_iter(),
            xb.par_iter(),
        )
            .into_par_iter()
            .enumerate()
            .with_min_len(512)
            .map(|(i, (x, v, w, wh, q, im, ii, a, l, x0))| {
                if !*a {
                    return (0.0, None);
                }
                axpy(v, half, add(scale(l.force, *im), g));
                axpy(x, dt, *v);
                axpy(w, half * ii, l.torque);
                let wn = norm2(*w);
                *wh = if wn > 0.0 {
                    scale(*w, 1.0 / wn.sqrt())
                } else {
                    [0.0; 3]
                };
                quat_integrate(q, *w, dt);
                if !finite3(*x) {
                    return (0.0, Some((i, 0u8)));
                }
                if (0..3).any(|k| x[k] < lo[k] || x[k] > hi[k]) || x[2] < zmin {
                    return (0.0, Some((i, 1u8)));
                }
                (norm2(sub(*x, *x0)), None)
            })
            .reduce(
                || (0.0, None),
                |a, b| {
                    (
                        a.0.max(b.0),
                        match (a.1, b.1) {
                            (Some(x), Some(y)) => Some(if x.0 <= y.0 { x } else { y }),
                            (x, None) => x,
                            (None, y) => y,
                        },
                    )
                },
            );
        self.step = step_no;
        self.time_s += dt;
        for (pose, w) in self.poses.iter_mut().zip(&self.walls) {
            *pose = w.motion.pose(self.time_s);
        }
        if let Some((i, kind)) = bad {
            if kind == 0 {
                return Err(SimError::NonFinite {
                    step: step_no,
                    particle: self.particles.id[i] as usize,
                    quantity: "position",
                });
            }
            self.handle_leavers(step_no)?;
        }
        let skin_half = 0.5 * self.cfg.skin_m;
        if self.need_rebuild || max_d2 > skin_half * skin_half {
            let t0 = std::time::Instant::now();
            self.rebuild();
            self.counters.rebuild_s += t0.elapsed().as_secs_f64();
        }
        let t1 = std::time::Instant::now();
        self.compute_forces();
        let t2 = std::time::Instant::now();
        self.counters.force_s += (t2 - t1).as_secs_f64();
        // (3) second half kick and NaN check
        let p = &mut self.particles;
        let load = &self.load;
        let bad = (
            p.velocity.par_iter_mut(),
            p.omega.par_iter_mut(),
            p.inv_mass.par_iter(),
            p.inv_inertia.par_iter(),
            p.active.par_iter(),
            load.par_iter(),
        )
            .into_par_iter()
            .enumerate()
            .with_min_len(512)
            .map(|(i, (v, w, im, ii, a, l))| {
                if !*a {
                    return None;
                }
                axpy(v, half, add(scale(l.force, *im), g));
                axpy(w, half * ii, l.torque);
                if !finite3(*v) {
                    Some((i, "velocity"))
                } else if !finite3(*w) {
                    Some((i, "angular velocity"))
                } else {
                    None
                }
            })
            .reduce(
                || None,
                |a, b| match (a, b) {
                    (Some(x), Some(y)) => Some(if x.0 <= y.0 { x } else { y }),
                    (x, None) => x,
                    (None, y) => y,
                },
            );
        self.counters.step_s += t_start.elapsed().as_secs_f64();
        if let Some((i, q)) = bad {
            return Err(SimError::NonFinite {
                step: step_no,
                particle: self.particles.id[i] as usize,
                quantity: q,
            });
        }
        Ok(())
    }

    fn handle_leavers(&mut self, step_no: u64) -> Result<(), SimError> {
        let lo = self.cfg.domain_lo;
        let hi = self.cfg.domain_hi;
        let zmin = self.cfg.remove_below_z_m.unwrap_or(f64::NEG_INFINITY);
        for i in 0..self.particles.len() {
            if !self.particles.active[i] {
                continue;
            }
            let x = self.particles.position[i];
            let outside = (0..3).any(|k| x[k] < lo[k] || x[k] > hi[k]);
            if (outside && self.cfg.on_leave == LeavePolicy::Error) && x[2] >= zmin {
                return Err(SimError::LeftDomain {
                    step: step_no,
                    particle: self.particles.id[i] as usize,
                    position: x,
                    lo,
                    hi,
                });
            }
            if outside || x[2] < zmin {
                self.particles.active[i] = false;
                self.particles.velocity[i] = [0.0; 3];
                self.particles.omega[i] = [0.0; 3];
                self.load[i] = Load::default();
                self.counters.removed += 1;
                self.counters.removed_mass_kg += self.particles.mass[i];
                self.need_rebuild = true;
            }
        }
        Ok(())
    }

    /// Run `n` steps.
    pub fn run_steps(&mut self, n: u64) -> Result<(), SimError> {
        for _ in 0..n {
            self.step()?;
        }
        Ok(())
    }

    /// Add particles (a factory); refuses ones overlapping existing particles or each other
    /// by more than the configured fraction. Returns their indices.
    pub fn add_particles(
        &mut self,
        new: &[ParticleInit],
    ) -> Result<std::ops::Range<usize>, SimError> {
        let start = self.particles.len();
        for (k, pi) in new.iter().enumerate() {
            Self::check_init(start + k, pi, &self.materials)?;
            if (0..3).any(|a| {
                pi.position[a] < self.cfg.domain_lo[a] || pi.position[a] > self.cfg.domain_hi[a]
            }) {
                return Err(SimError::LeftDomain {
                    step: self.step,
                    particle: start + k,
                    position: pi.position,
                    lo: self.cfg.domain_lo,
                    hi: self.cfg.domain_hi,
                });
            }
            let mat = self.materials.material(pi.material).cloned();
            if let Some(m) = mat {
                let tr = rayleigh_time_step_s(pi.radius_m, &m);
                if self.dt_s > tr {
                    return Err(SimError::StepTooLarge {
                        dt_s: self.dt_s,
                        rayleigh_s: tr,
                        radius_m: pi.radius_m,
                    });
                }
            }
        }
        let rmax_old = self.particles.radius.iter().cloned().fold(0.0, f64::max);
        for (k, pi) in new.iter().enumerate() {
            let d = self
                .materials
                .material(pi.material)
                .map(|m| m.density_kg_per_m3)
                .unwrap_or(1.0);
            self.particles.push((start + k) as u64, pi, d);
        }
        self.load.resize(self.particles.len(), Load::default());
        self.refresh_omega_hat();
        self.whist.resize(
            self.particles.len() * self.walls.len() * WALL_SLOTS,
            History::default(),
        );
        self.won.resize(self.whist.len(), false);
        let rmax = self.particles.radius.iter().cloned().fold(0.0, f64::max);
        if rmax > rmax_old {
            self.max_gap_m = self.jkr_max_gap();
            self.setup_grid();
        }
        self.rebuild();
        // overlap check of the new ones against everything
        let p = &self.particles;
        for i in 0..p.len() {
            for k in self.off[i] as usize..self.off[i + 1] as usize {
                let j = self.idx[k] as usize;
                if i < start && j < start {
                    continue;
                }
                let dd = norm2(sub(p.position[i], p.position[j])).sqrt();
                let ov = p.radius[i] + p.radius[j] - dd;
                let rmin = p.radius[i].min(p.radius[j]);
                if ov > self.cfg.max_initial_overlap_fraction * rmin {
                    let e = SimError::InitialOverlap {
                        i,
                        j: p.id[j] as usize,
                        overlap_m: ov,
                        percent: 100.0 * ov / rmin,
                        limit_percent: 100.0 * self.cfg.max_initial_overlap_fraction,
                    };
                    self.truncate(start);
                    return Err(e);
                }
            }
        }
        self.compute_forces();
        Ok(start..self.particles.len())
    }

    fn truncate(&mut self, n: usize) {
        let p = &mut self.particles;
        p.id.truncate(n);
        p.position.truncate(n);
        p.velocity.truncate(n);
        p.omega.truncate(n);
        p.orientation.truncate(n);
        p.radius.truncate(n);
        p.mass.truncate(n);
        p.inv_mass.truncate(n);
        p.inv_inertia.truncate(n);
        p.material.truncate(n);
        p.active.truncate(n);
        self.load.truncate(n);
        self.omega_hat.truncate(n);
        self.whist.truncate(n * self.walls.len() * WALL_SLOTS);
        self.won.truncate(n * self.walls.len() * WALL_SLOTS);
        self.rebuild();
    }

    /// Move a wall to a new place or give it a new motion (e.g. the benchmark's column collapse).
    pub fn set_wall(&mut self, k: usize, wall: Wall) -> Result<(), SimError> {
        if k >= self.walls.len() {
            return Err(SimError::Config(format!(
                "no wall {k} ({} walls)",
                self.walls.len()
            )));
        }
        if wall.material >= self.materials.len() {
            return Err(SimError::Config(format!(
                "wall {}: material {} not in the table",
                wall.name, wall.material
            )));
        }
        self.poses[k] = wall.motion.pose(self.time_s);
        self.walls[k] = wall;
        let nw = self.walls.len() * WALL_SLOTS;
        for row in self.whist.chunks_mut(nw) {
            for s in &mut row[k * WALL_SLOTS..(k + 1) * WALL_SLOTS] {
                s.clear();
            }
        }
        for row in self.won.chunks_mut(nw) {
            for s in &mut row[k * WALL_SLOTS..(k + 1) * WALL_SLOTS] {
                *s = false;
            }
        }
        self.need_rebuild = true;
        Ok(())
    }

    /// Set a particle's velocity and angular velocity (tests, scripted motion).
    pub fn set_particle_velocity(
        &mut self,
        i: usize,
        velocity: V3,
        omega: V3,
    ) -> Result<(), SimError> {
        if i >= self.particles.len() || !finite3(velocity) || !finite3(omega) {
            return Err(SimError::Config(format!(
                "set_particle_velocity: no particle {i} or non-finite value"
            )));
        }
        self.particles.velocity[i] = velocity;
        self.particles.omega[i] = omega;
        self.omega_hat[i] = unit(omega).unwrap_or([0.0; 3]);
        Ok(())
    }

    /// Set a particle's position (scripted motion); the next step rebuilds the neighbour list.
    pub fn set_particle_position(&mut self, i: usize, position: V3) -> Result<(), SimError> {
        if i >= self.particles.len() || !finite3(position) {
            return Err(SimError::Config(format!(
                "set_particle_position: no particle {i} or non-finite value"
            )));
        }
        self.particles.position[i] = position;
        self.need_rebuild = true;
        Ok(())
    }

    /// Recompute the contact loads for the current state without advancing (after scripted moves).
    pub fn refresh_loads(&mut self) {
        self.rebuild();
        self.compute_forces();
    }

    /// The particle state.
    pub fn particles(&self) -> &Particles {
        &self.particles
    }
    /// Contact loads of the last step, per particle.
    pub fn loads(&self) -> &[Load] {
        &self.load
    }
    /// The walls.
    pub fn walls(&self) -> &[Wall] {
        &self.walls
    }
    /// The material table.
    pub fn materials(&self) -> &MaterialTable {
        &self.materials
    }
    /// Settings.
    pub fn config(&self) -> &SimConfig {
        &self.cfg
    }
    /// The step in use, s.
    pub fn dt_s(&self) -> f64 {
        self.dt_s
    }
    /// The Rayleigh step of the smallest/softest particle, s.
    pub fn rayleigh_step_s(&self) -> f64 {
        self.rayleigh_s
    }
    /// Steps done.
    pub fn step_count(&self) -> u64 {
        self.step
    }
    /// Simulated time, s.
    pub fn time_s(&self) -> f64 {
        self.time_s
    }
    /// Counters (rebuilds, removals).
    pub fn counters(&self) -> Counters {
        self.counters
    }
    /// Number of active particles.
    pub fn active_count(&self) -> usize {
        self.particles.active.iter().filter(|a| **a).count()
    }
    /// Mean particle–particle contacts per active particle (δ > 0).
    pub fn mean_contacts(&self) -> f64 {
        let p = &self.particles;
        let mut c = 0usize;
        for i in 0..p.len() {
            for k in self.off[i] as usize..self.off[i + 1] as usize {
                let j = self.idx[k] as usize;
                let rs = p.radius[i] + p.radius[j];
                if norm2(sub(p.position[i], p.position[j])) < rs * rs {
                    c += 1;
                }
            }
        }
        2.0 * c as f64 / self.active_count().max(1) as f64
    }

    /// Memory held by the state, lists and histories, bytes (capacities, not lengths).
    pub fn memory_bytes(&self) -> usize {
        use std::mem::size_of;
        let p = &self.particles;
        let v3 = size_of::<V3>();
        p.id.capacity() * 8
            + (p.position.capacity() + p.velocity.capacity() + p.omega.capacity()) * v3
            + p.orientation.capacity() * 32
            + (p.radius.capacity()
                + p.mass.capacity()
                + p.inv_mass.capacity()
                + p.inv_inertia.capacity())
                * 8
            + p.material.capacity() * 2
            + p.active.capacity()
            + self.load.capacity() * size_of::<Load>()
            + (self.off.capacity()
                + self.old_off.capacity()
                + self.idx.capacity()
                + self.old_idx.capacity()
                + self.counts.capacity())
                * 4
            + (self.ht.capacity() + self.old_ht.capacity()) * size_of::<V3>()
            + if matches!(self.cfg.rolling, RollingModel::Epsd { .. }) {
                (self.hr.capacity() + self.old_hr.capacity()) * size_of::<V3>()
            } else {
                0 // allocated zeroed, never touched
            }
            + (self.on.capacity() + self.old_on.capacity())
            + self.pout.capacity() * size_of::<PairOut>()
            + (self.rev_off.capacity() + self.rev.capacity()) * 4
            + self.whist.capacity() * size_of::<History>()
            + self.won.capacity()
            + (self.grid.cell_start.capacity()
                + self.grid.sorted.capacity()
                + self.grid.cell_of.capacity())
                * 4
            + self.x_at_build.capacity() * v3
    }

    /// Total energy, J: translational + rotational kinetic, gravitational (relative to z = 0) and
    /// the elastic energy stored in Hertz contacts (8/15 E* √R* δ^{5/2}; tangential springs
    /// and JKR surface terms not included).
    pub fn energy_j(&self) -> f64 {
        let p = &self.particles;
        let g = self.cfg.gravity_m_per_s2;
        let mut e = 0.0;
        for i in 0..p.len() {
            if !p.active[i] {
                continue;
            }
            let m = p.mass[i];
            e += 0.5 * m * norm2(p.velocity[i]) + 0.5 / p.inv_inertia[i] * norm2(p.omega[i])
                - m * dot(g, p.position[i]);
            for k in self.off[i] as usize..self.off[i + 1] as usize {
                let j = self.idx[k] as usize;
                if j < i {
                    continue;
                }
                let rs = p.radius[i] + p.radius[j];
                let d = norm2(sub(p.position[i], p.position[j])).sqrt();
                let delta = rs - d;
                if delta > 0.0 {
                    let c = self
                        .materials
                        .coeffs(p.material[i] as usize, p.material[j] as usize);
                    e += 8.0 / 15.0
                        * c.e_star_pa
                        * (p.radius[i] * p.radius[j] / rs).sqrt()
                        * delta.powf(2.5);
                }
            }
            let mut hits = [WallHit {
                n: [0.0; 3],
                distance_m: 0.0,
            }; MAX_MESH_HITS];
            for (wall, pose) in self.walls.iter().zip(&self.poses) {
                let nh = wall.shape.hits(pose, p.position[i], p.radius[i], &mut hits);
                let c = self.materials.coeffs(p.material[i] as usize, wall.material);
                for h in hits.iter().take(nh) {
                    let delta = p.radius[i] - h.distance_m;
                    if delta > 0.0 {
                        e += 8.0 / 15.0 * c.e_star_pa * p.radius[i].sqrt() * delta.powf(2.5);
                    }
                }
            }
        }
        e
    }
}

/// Little-endian writer/reader of the checkpoint format.
struct Ck {
    b: Vec<u8>,
    pos: usize,
}

impl Ck {
    fn u(&mut self, v: u64) {
        self.b.extend_from_slice(&v.to_le_bytes());
    }
    fn f(&mut self, v: f64) {
        self.b.extend_from_slice(&v.to_le_bytes());
    }
    fn v3s(&mut self, v: &[V3]) {
        self.u(v.len() as u64);
        for x in v {
            for c in x {
                self.f(*c);
            }
        }
    }
    fn fs(&mut self, v: &[f64]) {
        self.u(v.len() as u64);
        for x in v {
            self.f(*x);
        }
    }
    fn us(&mut self, v: impl ExactSizeIterator<Item = u64>) {
        self.u(v.len() as u64);
        for x in v {
            self.u(x);
        }
    }
    fn take_u(&mut self) -> Result<u64, SimError> {
        let e = self.pos + 8;
        let s = self
            .b
            .get(self.pos..e)
            .ok_or_else(|| SimError::Config("checkpoint truncated".into()))?;
        self.pos = e;
        let mut a = [0u8; 8];
        a.copy_from_slice(s);
        Ok(u64::from_le_bytes(a))
    }
    fn take_f(&mut self) -> Result<f64, SimError> {
        Ok(f64::from_bits(self.take_u()?))
    }
    fn take_len(&mut self, max: usize) -> Result<usize, SimError> {
        let n = self.take_u()? as usize;
        if n > max {
            return Err(SimError::Config(format!(
                "checkpoint: array of {n} exceeds {max}"
            )));
        }
        Ok(n)
    }
    fn take_v3s(&mut self, max: usize) -> Result<Vec<V3>, SimError> {
        let n = self.take_len(max)?;
        (0..n)
            .map(|_| Ok([self.take_f()?, self.take_f()?, self.take_f()?]))
            .collect()
    }
    fn take_fs(&mut self, max: usize) -> Result<Vec<f64>, SimError> {
        let n = self.take_len(max)?;
        (0..n).map(|_| self.take_f()).collect()
    }
    fn take_us(&mut self, max: usize) -> Result<Vec<u64>, SimError> {
        let n = self.take_len(max)?;
        (0..n).map(|_| self.take_u()).collect()
    }
}

const CHECKPOINT_MAGIC: u64 = 0x3150_4b43_4447_4952; // "RIGDCKP1"

impl Simulation {
    /// The complete dynamic state (particles, contact lists and histories, time) as bytes.
    /// Restore it with [`Simulation::restore_checkpoint`] on a simulation built with the same
    /// configuration, materials and walls; the continuation is bit-identical.
    pub fn checkpoint_bytes(&self) -> Vec<u8> {
        let mut c = Ck {
            b: Vec::new(),
            pos: 0,
        };
        let p = &self.particles;
        c.u(CHECKPOINT_MAGIC);
        c.u(self.walls.len() as u64);
        c.u(self.step);
        c.f(self.time_s);
        c.f(self.dt_s);
        c.us(p.id.iter().copied());
        c.v3s(&p.position);
        c.v3s(&p.velocity);
        c.v3s(&p.omega);
        c.fs(&p.orientation.iter().flatten().copied().collect::<Vec<_>>());
        c.fs(&p.radius);
        c.fs(&p.mass);
        c.us(p.material.iter().map(|&m| m as u64));
        c.us(p.active.iter().map(|&a| a as u64));
        c.v3s(
            &self
                .load
                .iter()
                .flat_map(|l| [l.force, l.torque])
                .collect::<Vec<_>>(),
        );
        c.v3s(&self.omega_hat);
        c.us(self.off.iter().map(|&x| x as u64));
        c.us(self.idx.iter().map(|&x| x as u64));
        c.us(self.on.iter().map(|&x| x as u64));
        c.v3s(
            &self
                .ht
                .iter()
                .zip(&self.hr)
                .flat_map(|(t, r)| [*t, *r])
                .collect::<Vec<_>>(),
        );
        c.v3s(
            &self
                .whist
                .iter()
                .flat_map(|h| [h.tangential_m, h.rolling_nm])
                .collect::<Vec<_>>(),
        );
        c.us(self.won.iter().map(|&x| x as u64));
        c.us(self.wmask.iter().copied());
        c.v3s(&self.x_at_build);
        c.u(self.counters.rebuilds);
        c.u(self.counters.removed);
        c.f(self.counters.removed_mass_kg);
        c.u(self.need_rebuild as u64);
        c.b
    }

    /// Replace the dynamic state with a checkpoint written by [`Simulation::checkpoint_bytes`].
    pub fn restore_checkpoint(&mut self, bytes: &[u8]) -> Result<(), SimError> {
        let mut c = Ck {
            b: bytes.to_vec(),
            pos: 0,
        };
        if c.take_u()? != CHECKPOINT_MAGIC {
            return Err(SimError::Config("not a rigd checkpoint (bad magic)".into()));
        }
        if c.take_u()? as usize != self.walls.len() {
            return Err(SimError::Config(
                "checkpoint was written with a different number of walls".into(),
            ));
        }
        let max = bytes.len() / 8;
        let step = c.take_u()?;
        let time_s = c.take_f()?;
        let dt = c.take_f()?;
        if dt != self.dt_s {
            return Err(SimError::Config(format!(
                "checkpoint time step {dt:e} s differs from this simulation's {:e} s",
                self.dt_s
            )));
        }
        let id = c.take_us(max)?;
        let n = id.len();
        let position = c.take_v3s(max)?;
        let velocity = c.take_v3s(max)?;
        let omega = c.take_v3s(max)?;
        let q = c.take_fs(max)?;
        let radius = c.take_fs(max)?;
        let mass = c.take_fs(max)?;
        let material = c.take_us(max)?;
        let active = c.take_us(max)?;
        let load = c.take_v3s(max)?;
        let omega_hat = c.take_v3s(max)?;
        let off = c.take_us(max)?;
        let idx = c.take_us(max)?;
        let on = c.take_us(max)?;
        let hist = c.take_v3s(max)?;
        let whist = c.take_v3s(max)?;
        let won = c.take_us(max)?;
        let wmask = c.take_us(max)?;
        let x_at_build = c.take_v3s(max)?;
        let rebuilds = c.take_u()?;
        let removed = c.take_u()?;
        let removed_mass_kg = c.take_f()?;
        let need_rebuild = c.take_u()? != 0;
        let nw = self.walls.len() * WALL_SLOTS;
        let ok = [
            position.len(),
            velocity.len(),
            omega.len(),
            radius.len(),
            mass.len(),
            material.len(),
            active.len(),
            omega_hat.len(),
            x_at_build.len(),
            wmask.len(),
        ]
        .iter()
        .all(|&l| l == n)
            && q.len() == 4 * n
            && load.len() == 2 * n
            && off.len() == n + 1
            && off.last().copied() == Some(idx.len() as u64)
            && on.len() == idx.len()
            && hist.len() == 2 * idx.len()
            && whist.len() == 2 * n * nw
            && won.len() == n * nw
            && idx.iter().all(|&j| (j as usize) < n)
            && material
                .iter()
                .all(|&m| (m as usize) < self.materials.len());
        if !ok {
            return Err(SimError::Config(
                "checkpoint arrays are inconsistent (corrupt file?)".into(),
            ));
        }
        let p = &mut self.particles;
        p.id = id;
        p.position = position;
        p.velocity = velocity;
        p.omega = omega;
        p.orientation = q.chunks(4).map(|c| [c[0], c[1], c[2], c[3]]).collect();
        p.inv_mass = mass.iter().map(|m| 1.0 / m).collect();
        p.inv_inertia = mass
            .iter()
            .zip(&radius)
            .map(|(m, r)| 1.0 / (0.4 * m * r * r))
            .collect();
        p.radius = radius;
        p.mass = mass;
        p.material = material.iter().map(|&m| m as u16).collect();
        p.active = active.iter().map(|&a| a != 0).collect();
        self.load = load
            .chunks(2)
            .map(|c| Load {
                force: c[0],
                torque: c[1],
            })
            .collect();
        self.omega_hat = omega_hat;
        self.off = off.iter().map(|&x| x as u32).collect();
        self.idx = idx.iter().map(|&x| x as u32).collect();
        self.on = on.iter().map(|&x| x != 0).collect();
        self.ht = hist.chunks(2).map(|c| c[0]).collect();
        self.hr = hist.chunks(2).map(|c| c[1]).collect();
        self.pout = vec![PairOut::default(); self.idx.len()];
        self.whist = whist
            .chunks(2)
            .map(|c| History {
                tangential_m: c[0],
                rolling_nm: c[1],
            })
            .collect();
        self.won = won.iter().map(|&x| x != 0).collect();
        self.wmask = wmask;
        self.x_at_build = x_at_build;
        self.step = step;
        self.time_s = time_s;
        self.counters = Counters {
            rebuilds,
            removed,
            removed_mass_kg,
            ..Counters::default()
        };
        self.need_rebuild = need_rebuild;
        for (pose, w) in self.poses.iter_mut().zip(&self.walls) {
            *pose = w.motion.pose(time_s);
        }
        self.max_gap_m = self.jkr_max_gap();
        self.setup_grid();
        // reverse index from the restored list
        let n = self.particles.len();
        self.rev_off = vec![0; n + 1];
        for &j in &self.idx {
            self.rev_off[j as usize + 1] += 1;
        }
        for k in 0..n {
            self.rev_off[k + 1] += self.rev_off[k];
        }
        self.rev = vec![0; self.idx.len()];
        let mut cur: Vec<u32> = self.rev_off[..n].to_vec();
        for (k, &j) in self.idx.iter().enumerate() {
            self.rev[cur[j as usize] as usize] = k as u32;
            cur[j as usize] += 1;
        }
        Ok(())
    }
}
