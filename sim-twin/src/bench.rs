//! The LIGGGHTS peer benchmark case (../shared/bench/liggghts-peer/): the settled urea bed read
//! from the LAMMPS data file, the same materials, walls, model and step, a static phase and a
//! column collapse (the +x wall moved from L to 3L); and small random beds for tests.

use std::time::Instant;

use crate::contact::RollingModel;
use crate::engine::{LeavePolicy, ParticleInit, SimConfig, Simulation, TimeStep};
use crate::error::SimError;
use crate::geometry::Wall;
use crate::io::LammpsData;
use crate::material::MaterialTable;
use rig_config::rng::SplitMix64;

/// Time step of the peer case, s (20 % of the urea Rayleigh step).
pub const PEER_DT_S: f64 = 3.76e-6;
/// Neighbour skin of the peer case, m.
pub const PEER_SKIN_M: f64 = 0.4e-3;
/// Index of the +x wall (moved for the flow phase).
pub const PEER_XHI_WALL: usize = 1;

/// Box side L of the peer case for `n` particles of radius `r_m`: (N Vp / 0.6)^(1/3).
pub fn peer_side_m(n: usize, r_m: f64) -> f64 {
    (n as f64 * 4.0 / 3.0 * std::f64::consts::PI * r_m.powi(3) / 0.6).cbrt()
}

/// The peer case as a simulation: study materials (type 1 = urea), PP planes at x = 0, L,
/// y = 0, L and z = 0, constant-directional-torque rolling friction, dt 3.76e-6 s, skin 0.4 mm.
/// The domain already spans 0..3L in x for the collapse.
pub fn peer_simulation(data: &LammpsData) -> Result<Simulation, SimError> {
    let n = data.particles.len();
    if n == 0 {
        return Err(SimError::Config("bed file has no particles".into()));
    }
    let mats = MaterialTable::study();
    let urea = mats.material(0).map(|m| m.density_kg_per_m3).unwrap_or(0.0);
    for (k, (p, rho)) in data.particles.iter().zip(&data.densities).enumerate() {
        if p.material != 0 {
            return Err(SimError::Config(format!(
                "bed atom {} has type {}: the peer case has urea (type 1) only",
                data.ids[k],
                p.material + 1
            )));
        }
        if (rho / urea - 1.0).abs() > 1e-6 {
            return Err(SimError::Config(format!(
                "bed atom {} has density {rho}: the peer case uses urea at {urea}",
                data.ids[k]
            )));
        }
    }
    let r = data.particles[0].radius_m;
    let l = peer_side_m(n, r);
    let zmax = data
        .particles
        .iter()
        .map(|p| p.position[2])
        .fold(0.0, f64::max);
    let cfg = SimConfig {
        gravity_m_per_s2: [0.0, 0.0, -9.81],
        time_step: TimeStep::Fixed(PEER_DT_S),
        skin_m: PEER_SKIN_M,
        domain_lo: [-0.1 * l, -0.1 * l, -0.1 * l],
        domain_hi: [3.1 * l, 1.1 * l, (2.0 * zmax).max(data.box_hi[2]).max(l)],
        rolling: RollingModel::ConstantTorque,
        on_leave: LeavePolicy::Error,
        remove_below_z_m: None,
        max_initial_overlap_fraction: 0.05,
        sort_particles: true,
    };
    let walls = vec![
        Wall::plane("x0", [0.0; 3], [1.0, 0.0, 0.0], 1)?,
        Wall::plane("xL", [l, 0.0, 0.0], [-1.0, 0.0, 0.0], 1)?,
        Wall::plane("y0", [0.0; 3], [0.0, 1.0, 0.0], 1)?,
        Wall::plane("yL", [0.0, l, 0.0], [0.0, -1.0, 0.0], 1)?,
        Wall::plane("z0", [0.0; 3], [0.0, 0.0, 1.0], 1)?,
    ];
    Simulation::new(cfg, mats, &data.particles, walls)
}

/// Figures of one benchmark run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BenchFigures {
    /// Particles.
    pub n: usize,
    /// Static phase, particle-steps per second.
    pub static_pts_per_s: f64,
    /// Flow (column collapse) phase, particle-steps per second.
    pub flow_pts_per_s: f64,
    /// Mean particle–particle contacts per particle at the end of the static phase.
    pub contacts_per_particle: f64,
    /// Neighbour-list rebuilds in the static and flow phases.
    pub rebuilds: (u64, u64),
    /// Memory held by the engine per particle, bytes.
    pub bytes_per_particle: f64,
}

/// Run the peer phases on `sim` (built by [`peer_simulation`]): `relax` untimed steps, `steps`
/// timed static steps, then move the +x wall to 3L and time `flow` steps.
pub fn run_peer_phases(
    sim: &mut Simulation,
    relax: u64,
    steps: u64,
    flow: u64,
) -> Result<BenchFigures, SimError> {
    let n = sim.active_count();
    let l = match &sim.walls()[PEER_XHI_WALL].shape {
        crate::geometry::Shape::Plane { point, .. } => point[0],
        _ => {
            return Err(SimError::Config(
                "wall 1 of the peer case is not the +x plane".into(),
            ))
        }
    };
    sim.run_steps(relax)?;
    let r0 = sim.counters().rebuilds;
    let t0 = Instant::now();
    sim.run_steps(steps)?;
    let ts = t0.elapsed().as_secs_f64();
    let contacts = sim.mean_contacts();
    let r1 = sim.counters().rebuilds;
    let mat = sim.walls()[PEER_XHI_WALL].material;
    sim.set_wall(
        PEER_XHI_WALL,
        Wall::plane("x3L", [3.0 * l, 0.0, 0.0], [-1.0, 0.0, 0.0], mat)?,
    )?;
    let t1 = Instant::now();
    sim.run_steps(flow)?;
    let tf = t1.elapsed().as_secs_f64();
    let r2 = sim.counters().rebuilds;
    Ok(BenchFigures {
        n,
        static_pts_per_s: n as f64 * steps as f64 / ts.max(1e-12),
        flow_pts_per_s: n as f64 * flow as f64 / tf.max(1e-12),
        contacts_per_particle: contacts,
        rebuilds: (r1 - r0, r2 - r1),
        bytes_per_particle: sim.memory_bytes() as f64 / n.max(1) as f64,
    })
}

/// A loose random bed of `n` urea spheres (jittered lattice, no overlaps) falling into a PP box
/// of the peer case's proportions; for tests and quick benchmarks.
pub fn small_bed(n: usize, seed: u64) -> Result<Simulation, SimError> {
    let r = 0.8475e-3;
    let l = peer_side_m(n, r);
    let pitch = 2.2 * r;
    let per = ((l - 2.0 * r) / pitch).floor().max(1.0) as usize;
    let mut rng = SplitMix64::new(seed);
    let mut ps = Vec::with_capacity(n);
    let mut k = 0usize;
    while ps.len() < n {
        let (ix, iy, iz) = (k % per, (k / per) % per, k / (per * per));
        k += 1;
        let j = |rng: &mut SplitMix64| 0.08 * r * (rng.next_f64() - 0.5);
        let x = [
            r * 1.1 + ix as f64 * pitch + j(&mut rng),
            r * 1.1 + iy as f64 * pitch + j(&mut rng),
            r * 1.1 + iz as f64 * pitch + j(&mut rng),
        ];
        let v = [
            0.05 * (rng.next_f64() - 0.5),
            0.05 * (rng.next_f64() - 0.5),
            -0.1,
        ];
        ps.push(ParticleInit {
            velocity: v,
            ..ParticleInit::at_rest(x, r, 0)
        });
    }
    let h = ps.iter().map(|p| p.position[2]).fold(0.0, f64::max) + 2.0 * r;
    let cfg = SimConfig {
        time_step: TimeStep::Fixed(PEER_DT_S),
        skin_m: PEER_SKIN_M,
        domain_lo: [-0.1 * l; 3],
        domain_hi: [1.1 * l, 1.1 * l, 1.5 * h],
        ..SimConfig::default()
    };
    let mut walls = Wall::box_inside("box", [0.0; 3], [l, l, 1.4 * h], 1)?;
    walls.retain(|w| w.name != "box.zhi");
    Simulation::new(cfg, MaterialTable::study(), &ps, walls)
}
