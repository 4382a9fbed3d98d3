//! The time loop: structure-of-arrays particle state, the sorted-grid Verlet neighbour list with
//! contact history kept across rebuilds, the parallel force pass, velocity-Verlet integration
//! with quaternion orientation, and the per-step checks (NaN, domain, Rayleigh step).
//!
//! Parallelism: the neighbour list is a half list (row i holds the neighbours j > i, sorted).
//! Particles are numbered along a Morton (Z) curve of their grid cells at start-up, so that a run
//! of consecutive indices is a compact region of space. The force pass takes the rows in fixed
//! chunks of consecutive particles, one task per chunk, and evaluates each pair once, in its
//! owner's row: the owner's load gets the force, and a partner in the same chunk gets its share at
//! once (about 85 % of the pairs in the peer bed); a partner in another chunk gets it through a
//! per-pair slot, which the gather (fused with the second half kick) adds in the fixed order of a
//! reverse index of those cross-chunk pairs. The chunks depend on the particle count alone, so
//! every sum is taken in one order whatever the thread count: results are bit-identical for a
//! given input at any thread count. Steps that do not rebuild the list allocate nothing; a
//! rebuild reuses its buffers and only grows them when the list gets longer.
//!
//! Batched pairs: with plain Hertz–Mindlin (no JKR) and no rolling spring, a chunk first lists
//! its pairs within reach, then evaluates them four at a time with the lane-wise kernel of
//! [`crate::lanes`] (vector instructions, and four independent dependency chains instead of
//! one), and adds the results in the one-at-a-time order: the same bits as the scalar pass,
//! which the other models use (tested).
//!
//! Two-level list: the neighbour list (reach + skin) holds the contact history; the force pass
//! walks only its inner list, the entries within reach + skin / 8, rebuilt from the neighbour
//! list (no grid search) whenever the sum of the steps' largest displacements passes half of
//! that inner skin. A pair left out cannot come within reach before then, so the results are
//! bit-identical to walking the whole list (tested), with a third fewer distance tests and
//! their unpredictable branches in a settled bed.
//!
//! # Layout
//! - this file: settings, particle state, the grid and the two-level list, the time loop (kick,
//!   drift, gather) and its checks;
//! - `force.rs`: the force pass, one pair at a time and batched, and the wall contacts;
//! - `checkpoint.rs`: the state as bytes and back.

mod checkpoint;
mod force;

use rayon::prelude::*;

use crate::contact::{History, RollingModel};
use crate::error::{check_nonneg, SimError};
use crate::geometry::{Pose, Wall, WallHit, MAX_MESH_HITS};
use crate::material::{rayleigh_time_step_s, MaterialTable, PairCoeffs};
use crate::math::{add, axpy, dot, finite3, norm2, quat_integrate, scale, sub, unit, V3};
use crate::par::{for_rows, Layout};
use force::forget_pair;

/// How the time step is chosen.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TimeStep {
    /// This fraction of the Rayleigh step of the smallest/softest initial particle (the study:
    /// 0.2). Needs initial particles: a simulation that starts empty (filled by a factory) uses
    /// [`TimeStep::RayleighFractionOf`] with the factory's particle size instead.
    RayleighFraction(f64),
    /// This fraction of the Rayleigh step of a particle of `radius_m` and `material` (or of the
    /// smallest/softest initial particle, if that needs a smaller step): for a simulation that
    /// starts empty and is filled later.
    RayleighFractionOf {
        /// Fraction of the Rayleigh step, in (0, 1].
        fraction: f64,
        /// Radius of the smallest particle the simulation will hold, m.
        radius_m: f64,
        /// Its material index.
        material: usize,
    },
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
    /// Renumber particles along a Morton curve of the grid at start-up (cache locality, and most
    /// pairs within one force-pass chunk); ids keep the input order.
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
    /// Fill cursors of the counting sort (kept to avoid allocating per rebuild).
    next: Vec<u32>,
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
        self.next.clear();
        self.next.extend_from_slice(&self.cell_start);
        for (i, c) in cursor.iter_mut().enumerate() {
            if *c != u32::MAX {
                let slot = self.next[*c as usize];
                self.next[*c as usize] += 1;
                self.sorted[slot as usize] = i as u32;
            }
        }
        self.cell_of = cursor;
    }
    /// Particle indices in Morton (Z-curve) order of their cells, ties by index: neighbours in
    /// space are mostly neighbours in index, at every scale, so a chunk of consecutive
    /// particles is a compact region.
    fn morton_order(&self, pos: &[V3]) -> Vec<usize> {
        fn spread(v: usize) -> u64 {
            // 21 bits -> every third bit of 63
            let mut x = (v as u64) & 0x1f_ffff;
            x = (x | x << 32) & 0x1f_0000_0000_ffff;
            x = (x | x << 16) & 0x1f_0000_ff00_00ff;
            x = (x | x << 8) & 0x100f_00f0_0f00_f00f;
            x = (x | x << 4) & 0x10c3_0c30_c30c_30c3;
            x = (x | x << 2) & 0x1249_2492_4924_9249;
            x
        }
        let mut keyed: Vec<(u64, usize)> = pos
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let [x, y, z] = self.coords(*p);
                (spread(x) | spread(y) << 1 | spread(z) << 2, i)
            })
            .collect();
        keyed.sort_unstable();
        keyed.into_iter().map(|(_, i)| i).collect()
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
    /// Rebuilds of the inner list alone (from the neighbour list, between its rebuilds).
    pub inner_rebuilds: u64,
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
    /// Chunk size of the force pass the reverse index was built for (`pair_chunk`).
    pair_chunk: usize,
    // wall history: WALL_SLOTS per wall and particle
    whist: Vec<History>,
    won: Vec<bool>,
    /// Per particle: bit w set when wall w (< 64) may touch it before the next rebuild.
    wmask: Vec<u64>,
    grid: Grid,
    x_at_build: Vec<V3>,
    // inner list: per row, the entries k (ascending) whose pair can come within reach before
    // the next inner rebuild; laid out like `idx` (row i at off[i]..off[i] + inner_len[i])
    inner: Vec<u32>,
    inner_len: Vec<u32>,
    /// Sum over the steps since the inner list was built of the largest displacement, m.
    inner_travel_m: f64,
    /// Put every neighbour-list entry in the inner list (the reference the tests compare with).
    inner_all: bool,
    /// Evaluate the pairs one at a time even where the batched kernel applies (the reference
    /// the tests compare with).
    scalar_pairs: bool,
    /// Keep the batched kernel on the baseline instruction set even where AVX2 is there (the
    /// tests compare the two).
    no_wide_lanes: bool,
    /// Make every moving wall a candidate of every particle at each rebuild instead of culling
    /// by its sweep (the reference the tests compare with).
    no_wall_cull: bool,
    max_gap_m: f64,
    need_rebuild: bool,
    counters: Counters,
}

/// The inner list's skin as a fraction of the neighbour skin (module docs, "Two-level list"): in
/// the settled peer bed the force pass then walks 2.7 entries a row instead of 4.3, 2.1 of them
/// in contact.
const INNER_SKIN_FRACTION: f64 = 0.125;

/// History slots per wall and particle (a mesh keeps one per separate contact).
const WALL_SLOTS: usize = 1;

/// Most particles per chunk of the force pass (one task each; a pair whose partner lies in the
/// owner's chunk is added to the partner at once, the others go through the gather).
const PAIR_CHUNK_MAX: usize = 1024;

/// The force pass's chunk size for `n` particles: the fewest chunks of at most
/// [`PAIR_CHUNK_MAX`], of equal size (so the two halves rayon splits are equally loaded). It
/// depends on `n` alone, so the summation order, and with it every result, is the same at any
/// thread count.
fn pair_chunk(n: usize) -> usize {
    n.div_ceil(n.div_ceil(PAIR_CHUNK_MAX).max(1)).max(1)
}

/// This step's result of a pair (i < j, in i's row) for the gather pass; valid where `on`.
#[derive(Debug, Clone, Copy, Default)]
struct PairOut {
    /// Force on i (on j: −this).
    force_i: V3,
    /// Torque on j.
    torque_j: V3,
}

/// The constants of a step's per-particle updates.
#[derive(Clone, Copy)]
struct StepConsts {
    dt: f64,
    half: f64,
    g: V3,
    lo: V3,
    hi: V3,
    zmin: f64,
}

/// What the half kick and drift of a step found.
#[derive(Clone, Copy, Default)]
struct DriftOut {
    /// Largest squared displacement since the last rebuild, m².
    max_d2: f64,
    /// Largest squared displacement in this step's drift, m².
    max_step_d2: f64,
    /// Lowest-index particle with a non-finite position (0) or outside the domain/outlet (1).
    bad: Option<(usize, u8)>,
}

impl DriftOut {
    fn merge(self, b: DriftOut) -> DriftOut {
        DriftOut {
            max_d2: self.max_d2.max(b.max_d2),
            max_step_d2: self.max_step_d2.max(b.max_step_d2),
            bad: match (self.bad, b.bad) {
                (Some(x), Some(y)) => Some(if x.0 <= y.0 { x } else { y }),
                (x, None) => x,
                (None, y) => y,
            },
        }
    }
}

/// The lower-index of two optional bad particles.
fn first_bad(
    a: Option<(usize, &'static str)>,
    b: Option<(usize, &'static str)>,
) -> Option<(usize, &'static str)> {
    match (a, b) {
        (Some(x), Some(y)) => Some(if x.0 <= y.0 { x } else { y }),
        (x, None) => x,
        (None, y) => y,
    }
}

/// Half kick with this step's load, drift, orientation and ω̂ update of particle `i`, and its
/// checks.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn kick_drift_one(
    i: usize,
    x: &mut V3,
    v: &mut V3,
    w: &mut V3,
    wh: &mut V3,
    q: &mut [f64; 4],
    im: f64,
    ii: f64,
    l: &Load,
    x0: &V3,
    c: &StepConsts,
) -> DriftOut {
    axpy(v, c.half, add(scale(l.force, im), c.g));
    axpy(x, c.dt, *v);
    axpy(w, c.half * ii, l.torque);
    let wn = norm2(*w);
    *wh = if wn > 0.0 {
        scale(*w, 1.0 / wn.sqrt())
    } else {
        [0.0; 3]
    };
    quat_integrate(q, *w, c.dt);
    let bad = if !finite3(*x) {
        Some((i, 0u8))
    } else if (0..3).any(|k| x[k] < c.lo[k] || x[k] > c.hi[k]) || x[2] < c.zmin {
        Some((i, 1u8))
    } else {
        None
    };
    DriftOut {
        max_d2: if bad.is_some() {
            0.0
        } else {
            norm2(sub(*x, *x0))
        },
        max_step_d2: if bad.is_some() {
            0.0
        } else {
            norm2(*v) * (c.dt * c.dt)
        },
        bad,
    }
}

/// Second half kick of particle `i` with the new load; names a non-finite result.
#[inline(always)]
fn kick_one(
    i: usize,
    v: &mut V3,
    w: &mut V3,
    im: f64,
    ii: f64,
    l: &Load,
    c: &StepConsts,
) -> Option<(usize, &'static str)> {
    axpy(v, c.half, add(scale(l.force, im), c.g));
    axpy(w, c.half * ii, l.torque);
    if !finite3(*v) {
        Some((i, "velocity"))
    } else if !finite3(*w) {
        Some((i, "angular velocity"))
    } else {
        None
    }
}

/// Add to `load` (particle `j`'s own-row sum) what its lower-index neighbours computed for it,
/// in the fixed order of the reverse index: the same sum whatever the thread count.
#[inline(always)]
fn gather(load: &mut Load, j: usize, rev_off: &[u32], rev: &[u32], on: &[bool], pout: &[PairOut]) {
    let (mut f, mut t) = (load.force, load.torque);
    for &k in &rev[rev_off[j] as usize..rev_off[j + 1] as usize] {
        if on[k as usize] {
            let s = &pout[k as usize];
            f = sub(f, s.force_i);
            t = add(t, s.torque_j);
        }
    }
    *load = Load {
        force: f,
        torque: t,
    };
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
            pair_chunk: PAIR_CHUNK_MAX,
            rev: Vec::new(),
            whist: Vec::new(),
            won: Vec::new(),
            wmask: Vec::new(),
            grid: Grid::default(),
            x_at_build: Vec::new(),
            inner: Vec::new(),
            inner_len: Vec::new(),
            inner_travel_m: 0.0,
            inner_all: false,
            scalar_pairs: false,
            no_wide_lanes: false,
            no_wall_cull: false,
            max_gap_m: 0.0,
            need_rebuild: true,
            counters: Counters::default(),
        };
        sim.max_gap_m = sim.jkr_max_gap();
        sim.set_time_step()?;
        sim.check_domain_initial()?;
        sim.setup_grid();
        if sim.cfg.sort_particles && !sim.particles.is_empty() {
            let order = sim.grid.morton_order(&sim.particles.position);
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
        let check_fraction = |f: f64| {
            if f > 0.0 && f <= 1.0 {
                Ok(f)
            } else {
                Err(SimError::InvalidParameter {
                    what: "time_step Rayleigh fraction".into(),
                    value: f,
                    hint: "must be in (0, 1]",
                })
            }
        };
        self.dt_s = match self.cfg.time_step {
            TimeStep::RayleighFraction(f) => {
                let f = check_fraction(f)?;
                if !tr.is_finite() {
                    return Err(SimError::Config(
                        "time step: TimeStep::RayleighFraction needs initial particles to size the \
                         Rayleigh step; for a simulation filled later use \
                         TimeStep::RayleighFractionOf { fraction, radius_m, material } with the \
                         factory's smallest particle, or TimeStep::Fixed"
                            .into(),
                    ));
                }
                f * tr
            }
            TimeStep::RayleighFractionOf {
                fraction,
                radius_m,
                material,
            } => {
                let f = check_fraction(fraction)?;
                check_nonneg("time_step radius_m", radius_m, true)?;
                let mat = self.materials.material(material).ok_or_else(|| {
                    SimError::Config(format!(
                        "time step: material {material} not in the table ({} materials)",
                        self.materials.len()
                    ))
                })?;
                let t_ref = rayleigh_time_step_s(radius_m, mat);
                if t_ref < tr {
                    tr = t_ref;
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
        self.rayleigh_s = tr;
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
        self.prepare_mesh_search(rmax);
    }

    /// Bin the mesh walls for the largest wall query: radius + cohesion gap + skin.
    fn prepare_mesh_search(&mut self, rmax: f64) {
        let reach = rmax + self.max_gap_m + self.cfg.skin_m;
        for w in &mut self.walls {
            // a translating mesh is culled at a rebuild with its sweep added to the reach
            let extra = w.shift_extra_m();
            if let crate::geometry::Shape::Mesh(m) = &mut w.shape {
                m.prepare_search(reach + extra);
            }
        }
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
        } else if self.hr.len() < acc as usize {
            // never read or written without a rolling spring: zeroed pages stay untouched;
            // grown (with headroom) only when the list outgrows it, like the other buffers
            self.hr = vec![[0.0; 3]; acc as usize + acc as usize / 8];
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
        // wall candidates: the walls that can come within reach + skin of a particle before the
        // next rebuild (still walls where they are; moving ones anywhere in their sweep)
        self.wmask.clear();
        self.wmask.resize(n, 0);
        let walls = &self.walls;
        let poses = &self.poses;
        let sweeps: Vec<crate::geometry::Sweep> = walls
            .iter()
            .zip(poses)
            .map(|(w, p)| match w.sweep(p) {
                crate::geometry::Sweep::Still => crate::geometry::Sweep::Still,
                _ if self.no_wall_cull => crate::geometry::Sweep::Always,
                s => s,
            })
            .collect();
        let sweeps = &sweeps;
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
                for (w, ((wall, pose), sweep)) in
                    walls.iter().zip(poses).zip(sweeps).enumerate().take(64)
                {
                    if sweep.may_touch(
                        wall,
                        pose,
                        p.position[i],
                        p.radius[i] + reach_extra,
                        &mut hits,
                    ) {
                        m |= 1 << w;
                    } else if wonrow[w * WALL_SLOTS] {
                        wonrow[w * WALL_SLOTS] = false;
                        wrow[w * WALL_SLOTS].clear();
                    }
                }
                *mask = m;
            },
        );
        self.build_reverse_index();
        self.x_at_build.clear();
        self.x_at_build.extend_from_slice(&self.particles.position);
        self.build_inner();
        self.counters.rebuilds += 1;
        self.need_rebuild = false;
    }

    fn inner_skin_m(&self) -> f64 {
        INNER_SKIN_FRACTION * self.cfg.skin_m
    }

    /// The inner list from the neighbour list at the present positions: the entries within
    /// reach + inner skin. A pair left out is beyond reach now, so its contact (if it was on)
    /// is forgotten here, as the force pass would have done.
    fn build_inner(&mut self) {
        let n = self.particles.len();
        let p = &self.particles;
        let (off, idx) = (&self.off, &self.idx);
        let extra = if self.inner_all {
            f64::INFINITY
        } else {
            self.max_gap_m + self.inner_skin_m()
        };
        let epsd = matches!(self.cfg.rolling, RollingModel::Epsd { .. });
        self.inner_len.clear();
        self.inner_len.resize(n, 0);
        self.inner.resize(idx.len(), 0);
        for_rows(
            0,
            &mut self.inner_len,
            &mut self.inner[..],
            Layout::Csr(off),
            (&mut self.on[..], (&mut self.ht[..], &mut self.hr[..])),
            Layout::Csr(off),
            256,
            &|i, len, inrow, (onrow, (htrow, hrrow))| {
                let mut m = 0;
                if p.active[i] {
                    let xi = p.position[i];
                    let ri = p.radius[i];
                    let row = &idx[off[i] as usize..off[i + 1] as usize];
                    for (k, &j) in row.iter().enumerate() {
                        let j = j as usize;
                        let c = ri + p.radius[j] + extra;
                        if norm2(sub(xi, p.position[j])) < c * c {
                            inrow[m] = k as u32;
                            m += 1;
                        } else if onrow[k] {
                            forget_pair(&mut onrow[k], &mut htrow[k], &mut hrrow[k], epsd);
                        }
                    }
                }
                *len = m as u32;
            },
        );
        self.inner_travel_m = 0.0;
    }

    /// The reverse index of the pairs whose partner lies in another chunk than its owner (the
    /// ones [`gather`] adds): for particle j, the list entries k with `idx[k] == j`, in owner
    /// order, so the gather order is fixed.
    fn build_reverse_index(&mut self) {
        let n = self.particles.len();
        let (off, idx) = (&self.off, &self.idx);
        let chunk = pair_chunk(n);
        self.pair_chunk = chunk;
        let cross = |owner: usize, j: u32| owner / chunk != j as usize / chunk;
        self.rev_off.clear();
        self.rev_off.resize(n + 1, 0);
        for i in 0..n {
            for &j in &idx[off[i] as usize..off[i + 1] as usize] {
                if cross(i, j) {
                    self.rev_off[j as usize + 1] += 1;
                }
            }
        }
        for k in 0..n {
            self.rev_off[k + 1] += self.rev_off[k];
        }
        self.rev.clear();
        self.rev.resize(self.rev_off[n] as usize, 0);
        self.counts.clear();
        self.counts.extend_from_slice(&self.rev_off[..n]);
        for i in 0..n {
            let row = off[i] as usize..off[i + 1] as usize;
            for (k, &j) in row.clone().zip(&idx[row]) {
                if cross(i, j) {
                    let c = &mut self.counts[j as usize];
                    self.rev[*c as usize] = k as u32;
                    *c += 1;
                }
            }
        }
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
        self.force_pass();
        let (rev_off, rev, on, pout) = (&self.rev_off, &self.rev, &self.on, &self.pout);
        self.load
            .par_iter_mut()
            .enumerate()
            .with_min_len(512)
            .for_each(|(j, load)| gather(load, j, rev_off, rev, on, pout));
    }

    /// Advance one step. Errors name the step and the particle (by its id).
    pub fn step(&mut self) -> Result<(), SimError> {
        self.run_steps(1)
    }

    /// The constants of a step's per-particle updates.
    fn step_consts(&self) -> StepConsts {
        StepConsts {
            dt: self.dt_s,
            half: 0.5 * self.dt_s,
            g: self.cfg.gravity_m_per_s2,
            lo: self.cfg.domain_lo,
            hi: self.cfg.domain_hi,
            zmin: self.cfg.remove_below_z_m.unwrap_or(f64::NEG_INFINITY),
        }
    }

    /// The first half of a step on its own: half kick and drift of every particle.
    fn kick_drift_pass(&mut self) -> DriftOut {
        let c = self.step_consts();
        let p = &mut self.particles;
        (
            p.position.par_iter_mut(),
            p.velocity.par_iter_mut(),
            p.omega.par_iter_mut(),
            self.omega_hat.par_iter_mut(),
            p.orientation.par_iter_mut(),
            p.inv_mass.par_iter(),
            p.inv_inertia.par_iter(),
            p.active.par_iter(),
            self.load.par_iter(),
            self.x_at_build.par_iter(),
        )
            .into_par_iter()
            .enumerate()
            .with_min_len(512)
            .map(|(i, (x, v, w, wh, q, im, ii, a, l, x0))| {
                if !*a {
                    return DriftOut::default();
                }
                kick_drift_one(i, x, v, w, wh, q, *im, *ii, l, x0, &c)
            })
            .reduce(DriftOut::default, DriftOut::merge)
    }

    /// The rest of a step whose half kick and drift gave `drift`: wall poses, leavers, rebuild,
    /// forces, gather and second half kick. With `more`, the next step's half kick and drift are
    /// done in the same pass over the particles (the same arithmetic as doing them apart) and
    /// their result returned.
    fn finish_step(&mut self, drift: DriftOut, more: bool) -> Result<DriftOut, SimError> {
        let step_no = self.step + 1;
        self.step = step_no;
        self.time_s += self.dt_s;
        for (pose, w) in self.poses.iter_mut().zip(&self.walls) {
            *pose = w.motion.pose(self.time_s);
        }
        if let Some((i, kind)) = drift.bad {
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
        self.inner_travel_m += drift.max_step_d2.sqrt();
        if self.need_rebuild || drift.max_d2 > skin_half * skin_half {
            let t0 = std::time::Instant::now();
            self.rebuild();
            self.counters.rebuild_s += t0.elapsed().as_secs_f64();
        } else if !self.inner_all && 2.0 * self.inner_travel_m > 0.99 * self.inner_skin_m() {
            // two particles may have closed in by twice the travel: rebuild before a pair
            // left out could reach (1 % margin for rounding)
            let t0 = std::time::Instant::now();
            self.build_inner();
            self.counters.inner_rebuilds += 1;
            self.counters.rebuild_s += t0.elapsed().as_secs_f64();
        }
        let t1 = std::time::Instant::now();
        self.force_pass();
        self.counters.force_s += t1.elapsed().as_secs_f64();
        let c = self.step_consts();
        let p = &mut self.particles;
        let (rev_off, rev, on, pout) = (&self.rev_off, &self.rev, &self.on, &self.pout);
        let (bad, next) = if more {
            (
                p.position.par_iter_mut(),
                p.velocity.par_iter_mut(),
                p.omega.par_iter_mut(),
                self.omega_hat.par_iter_mut(),
                p.orientation.par_iter_mut(),
                p.inv_mass.par_iter(),
                p.inv_inertia.par_iter(),
                p.active.par_iter(),
                self.load.par_iter_mut(),
                self.x_at_build.par_iter(),
            )
                .into_par_iter()
                .enumerate()
                .with_min_len(512)
                .map(|(i, (x, v, w, wh, q, im, ii, a, l, x0))| {
                    gather(l, i, rev_off, rev, on, pout);
                    if !*a {
                        return (None, DriftOut::default());
                    }
                    let bad = kick_one(i, v, w, *im, *ii, l, &c);
                    (bad, kick_drift_one(i, x, v, w, wh, q, *im, *ii, l, x0, &c))
                })
                .reduce(
                    || (None, DriftOut::default()),
                    |a, b| (first_bad(a.0, b.0), a.1.merge(b.1)),
                )
        } else {
            let bad = (
                p.velocity.par_iter_mut(),
                p.omega.par_iter_mut(),
                p.inv_mass.par_iter(),
                p.inv_inertia.par_iter(),
                p.active.par_iter(),
                self.load.par_iter_mut(),
            )
                .into_par_iter()
                .enumerate()
                .with_min_len(512)
                .map(|(i, (v, w, im, ii, a, l))| {
                    gather(l, i, rev_off, rev, on, pout);
                    if !*a {
                        return None;
                    }
                    kick_one(i, v, w, *im, *ii, l, &c)
                })
                .reduce(|| None, first_bad);
            (bad, DriftOut::default())
        };
        if let Some((i, q)) = bad {
            return Err(SimError::NonFinite {
                step: step_no,
                particle: self.particles.id[i] as usize,
                quantity: q,
            });
        }
        Ok(next)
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

    /// Run `n` steps (the same result as `n` calls of [`Simulation::step`]; between steps the
    /// second half kick of one and the first of the next share a pass over the particles).
    pub fn run_steps(&mut self, n: u64) -> Result<(), SimError> {
        if n == 0 {
            return Ok(());
        }
        let t0 = std::time::Instant::now();
        let mut drift = self.kick_drift_pass();
        for s in 0..n {
            drift = self.finish_step(drift, s + 1 < n)?;
        }
        self.counters.step_s += t0.elapsed().as_secs_f64();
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
        let rmax = self.particles.radius.iter().cloned().fold(0.0, f64::max);
        self.prepare_mesh_search(rmax.max(1e-6));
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

    /// Heap memory held by the simulation, bytes: particle state, neighbour lists and their
    /// history (current and previous, as both are kept), reverse index, wall histories, grid,
    /// walls (mesh triangles and bins) and materials; capacities, not lengths. The EPSD
    /// rolling-spring arrays count only with that model: otherwise they are allocated zeroed
    /// and never touched, so the OS never backs them with pages.
    pub fn memory_bytes(&self) -> usize {
        fn cap<T>(v: &Vec<T>) -> usize {
            v.capacity() * std::mem::size_of::<T>()
        }
        let p = &self.particles;
        let particles = cap(&p.id)
            + cap(&p.position)
            + cap(&p.velocity)
            + cap(&p.omega)
            + cap(&p.orientation)
            + cap(&p.radius)
            + cap(&p.mass)
            + cap(&p.inv_mass)
            + cap(&p.inv_inertia)
            + cap(&p.material)
            + cap(&p.active)
            + cap(&self.load)
            + cap(&self.omega_hat)
            + cap(&self.x_at_build)
            + cap(&self.wmask);
        let rolling_springs = if matches!(self.cfg.rolling, RollingModel::Epsd { .. }) {
            cap(&self.hr) + cap(&self.old_hr)
        } else {
            0
        };
        let lists = cap(&self.off)
            + cap(&self.old_off)
            + cap(&self.idx)
            + cap(&self.old_idx)
            + cap(&self.on)
            + cap(&self.old_on)
            + cap(&self.ht)
            + cap(&self.old_ht)
            + rolling_springs
            + cap(&self.pout)
            + cap(&self.counts)
            + cap(&self.rev_off)
            + cap(&self.rev)
            + cap(&self.inner)
            + cap(&self.inner_len);
        let walls = cap(&self.whist)
            + cap(&self.won)
            + cap(&self.poses)
            + self.walls.capacity() * std::mem::size_of::<Wall>()
            + self
                .walls
                .iter()
                .map(|w| match &w.shape {
                    crate::geometry::Shape::Mesh(m) => m.memory_bytes(),
                    _ => 0,
                })
                .sum::<usize>();
        let grid = cap(&self.grid.cell_start)
            + cap(&self.grid.sorted)
            + cap(&self.grid.cell_of)
            + cap(&self.grid.next);
        let nm = self.materials.len();
        let materials = nm * std::mem::size_of::<crate::material::Material>()
            + nm * nm
                * (std::mem::size_of::<PairCoeffs>()
                    + std::mem::size_of::<crate::material::Interaction>());
        particles + lists + walls + grid + materials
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Wall;

    fn box_walls() -> Vec<Wall> {
        Wall::box_inside("bin", [0.0; 3], [0.01, 0.01, 0.02], 1).unwrap()
    }

    fn empty(ts: TimeStep) -> Result<Simulation, SimError> {
        let cfg = SimConfig {
            time_step: ts,
            domain_lo: [-0.001; 3],
            domain_hi: [0.011, 0.011, 0.021],
            ..SimConfig::default()
        };
        Simulation::new(cfg, MaterialTable::study(), &[], box_walls())
    }

    #[test]
    fn empty_simulation_needs_a_sized_rayleigh_step() {
        // the old trap: no particles + RayleighFraction silently ran at 1e-6 s
        let e = empty(TimeStep::RayleighFraction(0.2))
            .unwrap_err()
            .to_string();
        assert!(e.contains("RayleighFractionOf"), "{e}");
        let r = 0.8475e-3;
        let sim = empty(TimeStep::RayleighFractionOf {
            fraction: 0.2,
            radius_m: r,
            material: 0,
        })
        .unwrap();
        let want = 0.2 * rayleigh_time_step_s(r, &crate::material::Material::urea());
        assert_eq!(sim.dt_s(), want);
        assert!((sim.dt_s() / 3.757e-6 - 1.0).abs() < 2e-3, "{}", sim.dt_s());
        // bad references are named
        let e = empty(TimeStep::RayleighFractionOf {
            fraction: 0.2,
            radius_m: r,
            material: 7,
        })
        .unwrap_err()
        .to_string();
        assert!(e.contains("material 7"), "{e}");
        let e = empty(TimeStep::RayleighFractionOf {
            fraction: 0.2,
            radius_m: -1.0,
            material: 0,
        })
        .unwrap_err()
        .to_string();
        assert!(e.contains("radius_m"), "{e}");
    }

    #[test]
    fn rayleigh_fraction_of_takes_the_smaller_step_and_guards_the_factory() {
        let r = 0.8475e-3;
        let mut sim = empty(TimeStep::RayleighFractionOf {
            fraction: 0.2,
            radius_m: r,
            material: 0,
        })
        .unwrap();
        // a particle a tenth of the reference size needs a smaller step than the one chosen: refused
        let small = ParticleInit::at_rest([0.005, 0.005, 0.01], 0.1 * r, 0);
        assert!(matches!(
            sim.add_particles(&[small]),
            Err(SimError::StepTooLarge { .. })
        ));
        let ok = ParticleInit::at_rest([0.005, 0.005, 0.01], r, 0);
        assert_eq!(sim.add_particles(&[ok]).unwrap(), 0..1);
        // with initial particles smaller than the reference, the step follows them
        let cfg = SimConfig {
            time_step: TimeStep::RayleighFractionOf {
                fraction: 0.2,
                radius_m: r,
                material: 0,
            },
            domain_lo: [-0.001; 3],
            domain_hi: [0.011, 0.011, 0.021],
            ..SimConfig::default()
        };
        let s2 = Simulation::new(cfg, MaterialTable::study(), &[small], box_walls()).unwrap();
        let want = 0.2 * rayleigh_time_step_s(0.1 * r, &crate::material::Material::urea());
        assert_eq!(s2.dt_s(), want);
    }

    #[test]
    fn run_steps_equals_single_steps_bit_for_bit() {
        // run_steps fuses one step's second half kick with the next step's first: the same
        // arithmetic as stepping one at a time, so the same bits (rebuilds included)
        let mut a = crate::bench::small_bed(150, 9).unwrap();
        let mut b = crate::bench::small_bed(150, 9).unwrap();
        a.run_steps(1500).unwrap();
        for _ in 0..1500 {
            b.step().unwrap();
        }
        assert!(a.counters().rebuilds > 2, "the run should rebuild the list");
        assert_eq!(a.counters().rebuilds, b.counters().rebuilds);
        assert_same_state(&a, &b);
        assert_eq!(a.step_count(), 1500);
        assert_eq!(a.time_s(), b.time_s());
    }

    #[test]
    fn inner_list_gives_the_bits_of_the_whole_neighbour_list() {
        // a falling, colliding bed: pairs close in and open all the time; the inner list must
        // leave out only pairs that cannot reach each other before its next rebuild
        let mut a = crate::bench::small_bed(300, 5).unwrap();
        let mut b = crate::bench::small_bed(300, 5).unwrap();
        b.inner_all = true;
        b.build_inner();
        let (mut walked_a, mut walked_b) = (0u64, 0u64);
        for _ in 0..40 {
            a.run_steps(50).unwrap();
            b.run_steps(50).unwrap();
            walked_a += a.inner_len.iter().map(|&l| u64::from(l)).sum::<u64>();
            walked_b += b.inner_len.iter().map(|&l| u64::from(l)).sum::<u64>();
        }
        let c = a.counters();
        assert!(c.rebuilds > 2 && c.inner_rebuilds > 2, "{c:?}");
        assert!(
            (walked_a as f64) < 0.9 * walked_b as f64,
            "the inner list should be shorter: {walked_a} vs {walked_b}"
        );
        assert_same_state(&a, &b);
    }

    #[test]
    fn thread_count_does_not_change_a_bit() {
        // 1500 particles: two force-pass chunks, so pairs across chunks go through the gather;
        // in 4000 steps the bed lands on the floor (contacts close, slide and open, the lists
        // rebuild, about one contact a particle at the end).
        // One, two and four threads split the work differently, never the arithmetic.
        let run = |threads: usize| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| {
                    let mut s = crate::bench::small_bed(1500, 11).unwrap();
                    assert_eq!(rayon::current_num_threads(), threads);
                    s.run_steps(4000).unwrap();
                    s
                })
        };
        let one = run(1);
        assert!(one.particles().len().div_ceil(one.pair_chunk) >= 2);
        assert!(one.counters().rebuilds > 2, "{:?}", one.counters());
        assert!(one.mean_contacts() > 0.5, "{}", one.mean_contacts());
        assert!(one.whist.iter().any(|h| h.tangential_m != [0.0; 3]));
        for threads in [2, 4] {
            assert_same_state(&one, &run(threads));
        }
    }

    /// Every bit of two simulations' dynamic state: particles, loads, contact flags and
    /// springs, wall histories.
    fn assert_same_state(a: &Simulation, b: &Simulation) {
        assert_eq!(a.particles().position, b.particles().position);
        assert_eq!(a.particles().velocity, b.particles().velocity);
        assert_eq!(a.particles().omega, b.particles().omega);
        assert_eq!(a.loads(), b.loads());
        assert_eq!(a.on, b.on);
        assert_eq!(a.ht, b.ht);
        assert_eq!(a.hr, b.hr);
        assert_eq!(a.whist, b.whist);
    }

    /// The peer-like falling bed of `n` particles, thrown five times as fast, with every other
    /// particle of the second material (so that pairs of three coefficient sets meet).
    fn two_material_bed(n: usize, seed: u64) -> Simulation {
        let a = crate::bench::small_bed(n, seed).unwrap();
        let mut ps: Vec<ParticleInit> = (0..a.particles().len())
            .map(|i| {
                let p = a.particles();
                // five times the speed: more collisions in a short run
                ParticleInit {
                    velocity: scale(p.velocity[i], 5.0),
                    ..ParticleInit::at_rest(p.position[i], p.radius[i], i % 2)
                }
            })
            .collect();
        ps.sort_by(|x, y| x.position[2].total_cmp(&y.position[2]));
        let cfg = SimConfig {
            time_step: TimeStep::RayleighFraction(0.2),
            ..a.config().clone()
        };
        Simulation::new(cfg, a.materials().clone(), &ps, a.walls().to_vec()).unwrap()
    }

    /// Run three copies from `make` side by side, pairs batched (on 256-bit vectors where the
    /// processor has AVX2), batched on the baseline instruction set, and one at a time, and
    /// compare every bit of their state, contact flags and springs included.
    fn assert_same_runs(make: impl Fn() -> Simulation, blocks: usize) {
        let mut sims = [make(), make(), make()];
        sims[1].no_wide_lanes = true;
        sims[2].scalar_pairs = true;
        for _ in 0..blocks {
            for s in &mut sims {
                s.run_steps(50).unwrap();
            }
        }
        let [a, rest @ ..] = &sims;
        assert!(a.counters().rebuilds > 2, "{:?}", a.counters());
        for b in rest {
            assert_same_state(a, b);
        }
    }

    #[test]
    fn batched_pairs_give_the_bits_of_one_at_a_time() {
        // 1500 particles: two force-pass chunks, so pairs across chunks go through the gather;
        // the bed falls onto the floor, so contacts close and open (the scalar redo) and slide
        let a = crate::bench::small_bed(1500, 11).unwrap();
        assert!(a.pair_chunk < a.particles().len());
        assert_same_runs(|| crate::bench::small_bed(1500, 11).unwrap(), 40);
        // per-pair coefficients (two particle materials), no rolling friction
        assert_same_runs(
            || {
                let mut s = two_material_bed(400, 4);
                s.cfg.rolling = RollingModel::None;
                s
            },
            40,
        );
    }

    #[test]
    fn culling_moving_walls_by_their_sweep_gives_the_bits_of_checking_them_always() {
        // the twin's CI slice: a vibrating hopper and box (translation) and a turning, vibrating
        // wheel (rotation); at each rebuild a particle gets a moving wall as a candidate only if
        // the wall's sweep can reach it, which must leave every contact in place
        let case = crate::twin::TwinCase::ci(&rig_config::treatment::study_treatments()[0]);
        let run = |cull: bool| {
            let mut m = crate::twin::Model::new(&case).unwrap();
            m.sim.no_wall_cull = !cull;
            m.sim.run_steps(2000).unwrap();
            m.start_metering().unwrap();
            m.sim.run_steps(3000).unwrap();
            m
        };
        let (a, b) = (run(true), run(false));
        assert!(a.sim.counters().rebuilds > 5, "{:?}", a.sim.counters());
        assert!(a.sim.whist.iter().any(|h| h.tangential_m != [0.0; 3]));
        // culling leaves out most (particle, moving wall) candidates: in a thin slice every
        // particle is near the slice walls (hopper), few are near the box or the wheel
        let bits = |s: &Simulation| s.wmask.iter().map(|m| m.count_ones()).sum::<u32>();
        assert!(
            3 * bits(&a.sim) < 2 * bits(&b.sim),
            "{} vs {}",
            bits(&a.sim),
            bits(&b.sim)
        );
        assert_same_state(&a.sim, &b.sim);
    }

    #[test]
    fn memory_bytes_counts_every_buffer_and_scales_with_particles() {
        let small = crate::bench::small_bed(200, 3).unwrap();
        let big = crate::bench::small_bed(800, 3).unwrap();
        let per = |s: &Simulation| s.memory_bytes() as f64 / s.active_count() as f64;
        // at least the per-particle state (id, 6 vectors, quaternion, 4 scalars, material,
        // flag, load, wall mask, wall histories)
        let nw = small.walls().len();
        let floor = 8 + 6 * 24 + 32 + 4 * 8 + 2 + 1 + 48 + 8 + nw * (48 + 1);
        assert!(per(&small) > floor as f64, "{} vs {floor}", per(&small));
        assert!(per(&big) > floor as f64);
        // and not a fixed overhead dominating: per-particle figures of 200 and 800 are close
        assert!(
            (per(&big) / per(&small) - 1.0).abs() < 0.5,
            "{} {}",
            per(&big),
            per(&small)
        );
    }
}
