//! The study's set-up as parts: a particle factory filling by mass at a rate, monitored regions
//! (mass, mean speed, total contact force), the hopper (300 × 200 × 250 mm, 50 mm outlet) and
//! the 6-flute 80 mm metering wheel as parametric geometry, and a scenario runner that writes
//! VTK snapshots and a CSV of the signals.

use std::path::Path;

use crate::engine::{ParticleInit, Simulation};
use crate::error::{check_nonneg, SimError};
use crate::geometry::{Motion, Rotation, Sinusoid, TriMesh, Wall};
use crate::io::{write_vtk, SignalTable};
use crate::math::{norm, V3};
use rig_config::rng::SplitMix64;

/// An axis-aligned box region, m.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Region {
    /// Lower corner.
    pub lo: V3,
    /// Upper corner.
    pub hi: V3,
}

impl Region {
    /// True when `x` is inside.
    pub fn contains(&self, x: V3) -> bool {
        (0..3).all(|k| x[k] >= self.lo[k] && x[k] <= self.hi[k])
    }
}

/// What a monitored region holds at one instant.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RegionSample {
    /// Particle mass inside, kg.
    pub mass_kg: f64,
    /// Mean particle speed inside, m/s (0 when empty).
    pub mean_speed_m_per_s: f64,
    /// Sum of the contact-force magnitudes on the particles inside, N (EDEM's "Total Force").
    pub total_contact_force_n: f64,
    /// Particles inside.
    pub count: usize,
}

/// Sample a region.
pub fn sample_region(sim: &Simulation, r: &Region) -> RegionSample {
    let p = sim.particles();
    let loads = sim.loads();
    let mut s = RegionSample::default();
    let mut speed = 0.0;
    for (i, load) in loads.iter().enumerate().take(p.len()) {
        if p.active[i] && r.contains(p.position[i]) {
            s.mass_kg += p.mass[i];
            speed += norm(p.velocity[i]);
            s.total_contact_force_n += norm(load.force);
            s.count += 1;
        }
    }
    if s.count > 0 {
        s.mean_speed_m_per_s = speed / s.count as f64;
    }
    s
}

/// A factory: spheres of one radius and material created in a box region, by mass at a rate,
/// on a jittered lattice, skipping slots that would overlap existing particles.
#[derive(Debug, Clone)]
pub struct Factory {
    /// Where particles appear.
    pub region: Region,
    /// Radius, m.
    pub radius_m: f64,
    /// Material index.
    pub material: usize,
    /// Total mass to create, kg.
    pub total_mass_kg: f64,
    /// Rate, kg/s.
    pub rate_kg_per_s: f64,
    /// Initial velocity, m/s.
    pub velocity: V3,
    /// Seed of the lattice jitter.
    pub seed: u64,
    created_kg: f64,
    rng: SplitMix64,
}

impl Factory {
    /// A factory (checks its parameters).
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        region: Region,
        radius_m: f64,
        material: usize,
        total_mass_kg: f64,
        rate_kg_per_s: f64,
        velocity: V3,
        seed: u64,
    ) -> Result<Self, SimError> {
        check_nonneg("factory radius_m", radius_m, true)?;
        check_nonneg("factory total_mass_kg", total_mass_kg, false)?;
        check_nonneg("factory rate_kg_per_s", rate_kg_per_s, true)?;
        if (0..3).any(|k| region.hi[k] - region.lo[k] < 2.2 * radius_m) {
            return Err(SimError::Config(
                "factory region is smaller than one particle".into(),
            ));
        }
        Ok(Self {
            region,
            radius_m,
            material,
            total_mass_kg,
            rate_kg_per_s,
            velocity,
            seed,
            created_kg: 0.0,
            rng: SplitMix64::new(seed),
        })
    }
    /// Mass created so far, kg.
    pub fn created_kg(&self) -> f64 {
        self.created_kg
    }
    /// Create what is due by the simulation's current time. Returns how many were added.
    pub fn insert_due(&mut self, sim: &mut Simulation) -> Result<usize, SimError> {
        let due = (self.rate_kg_per_s * sim.time_s()).min(self.total_mass_kg);
        let density = sim
            .materials()
            .material(self.material)
            .map(|m| m.density_kg_per_m3)
            .ok_or_else(|| {
                SimError::Config(format!(
                    "factory material {} not in the table",
                    self.material
                ))
            })?;
        let r = self.radius_m;
        let m = density * 4.0 / 3.0 * std::f64::consts::PI * r * r * r;
        let want = ((due - self.created_kg) / m).floor() as usize;
        if want == 0 {
            return Ok(0);
        }
        let pitch = 2.1 * r;
        let dims = [0, 1, 2].map(|k| {
            (((self.region.hi[k] - self.region.lo[k] - 2.0 * r) / pitch).floor() as usize + 1)
                .max(1)
        });
        let p = sim.particles();
        let near: Vec<(V3, f64)> = (0..p.len())
            .filter(|&i| p.active[i])
            .filter(|&i| {
                (0..3).all(|k| {
                    p.position[i][k] > self.region.lo[k] - 3.0 * r
                        && p.position[i][k] < self.region.hi[k] + 3.0 * r
                })
            })
            .map(|i| (p.position[i], p.radius[i]))
            .collect();
        let mut new = Vec::new();
        let total = dims[0] * dims[1] * dims[2];
        let start = (self.rng.next_u64() % total as u64) as usize;
        for s in 0..total {
            if new.len() >= want {
                break;
            }
            let c = (start + s) % total;
            let ix = [
                c % dims[0],
                (c / dims[0]) % dims[1],
                c / (dims[0] * dims[1]),
            ];
            let mut x = [0.0; 3];
            for k in 0..3 {
                x[k] = self.region.lo[k]
                    + r
                    + ix[k] as f64 * pitch
                    + 0.04 * r * (self.rng.next_f64() - 0.5);
            }
            let free = near.iter().all(|(y, ry)| {
                let d2 = (0..3).map(|k| (x[k] - y[k]).powi(2)).sum::<f64>();
                d2 > (r + ry) * (r + ry)
            });
            if free {
                new.push(ParticleInit {
                    velocity: self.velocity,
                    ..ParticleInit::at_rest(x, r, self.material)
                });
            }
        }
        if new.is_empty() {
            return Ok(0);
        }
        let n = new.len();
        sim.add_particles(&new)?;
        self.created_kg += n as f64 * m;
        Ok(n)
    }
}

/// Dimensions of the study's hopper and metering wheel, m.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HopperSpec {
    /// Inside length (x), m: 0.300.
    pub length_m: f64,
    /// Inside width (y), m: 0.200.
    pub width_m: f64,
    /// Inside height (z), m: 0.250.
    pub height_m: f64,
    /// Outlet diameter in the floor, m: 0.050.
    pub outlet_diameter_m: f64,
    /// Wheel diameter, m: 0.080.
    pub wheel_diameter_m: f64,
    /// Number of flutes: 6.
    pub flutes: usize,
    /// Wheel length along its axis (y), m (not given by the study; 0.05 by default).
    pub wheel_length_m: f64,
    /// Wheel speed, rad/s (not recorded by the study; 2 by default).
    pub wheel_speed_rad_per_s: f64,
    /// Vibration (frequency Hz, amplitude m, direction) of the hopper; None for no vibration.
    pub vibration: Option<(f64, f64, V3)>,
}

impl Default for HopperSpec {
    fn default() -> Self {
        Self {
            length_m: 0.300,
            width_m: 0.200,
            height_m: 0.250,
            outlet_diameter_m: 0.050,
            wheel_diameter_m: 0.080,
            flutes: 6,
            wheel_length_m: 0.050,
            wheel_speed_rad_per_s: 2.0,
            vibration: Some((58.33, 1.2e-3, [0.0, 0.0, 1.0])),
        }
    }
}

/// The hopper floor (z = 0, centred on the origin) with a circular outlet, as triangles.
pub fn floor_with_outlet(
    length_m: f64,
    width_m: f64,
    outlet_diameter_m: f64,
    segments: usize,
) -> Result<TriMesh, SimError> {
    let (hx, hy, r) = (0.5 * length_m, 0.5 * width_m, 0.5 * outlet_diameter_m);
    if !(r > 0.0 && r < hx.min(hy)) {
        return Err(SimError::Config(
            "outlet must be smaller than the floor".into(),
        ));
    }
    let mut angles: Vec<f64> = (0..segments.max(8))
        .map(|k| k as f64 * std::f64::consts::TAU / segments.max(8) as f64)
        .collect();
    let c = (hy / hx).atan();
    for a in [
        c,
        std::f64::consts::PI - c,
        std::f64::consts::PI + c,
        std::f64::consts::TAU - c,
    ] {
        angles.push(a);
    }
    angles.sort_by(|a, b| a.total_cmp(b));
    let rect = |a: f64| {
        let (s, co) = a.sin_cos();
        let t = (hx / co.abs().max(1e-300)).min(hy / s.abs().max(1e-300));
        [t * co, t * s, 0.0]
    };
    let circ = |a: f64| [r * a.cos(), r * a.sin(), 0.0];
    let mut tris = Vec::new();
    for k in 0..angles.len() {
        let (a0, a1) = (angles[k], angles[(k + 1) % angles.len()]);
        if (a1 - a0).abs() < 1e-12 {
            continue;
        }
        tris.push([circ(a0), rect(a0), rect(a1)]);
        tris.push([circ(a0), rect(a1), circ(a1)]);
    }
    TriMesh::new("hopper floor", tris)
}

/// The fluted wheel: `flutes` radial plates of radius D/2 and length L along y, centred on the
/// origin (triangles; two-sided).
pub fn fluted_wheel(diameter_m: f64, length_m: f64, flutes: usize) -> Result<TriMesh, SimError> {
    let r = 0.5 * diameter_m;
    let hl = 0.5 * length_m;
    let mut tris = Vec::new();
    for k in 0..flutes.max(1) {
        let a = k as f64 * std::f64::consts::TAU / flutes.max(1) as f64;
        let (s, c) = a.sin_cos();
        let tip = |y: f64| [r * c, y, r * s];
        let hub = |y: f64| [0.2 * r * c, y, 0.2 * r * s];
        tris.push([hub(-hl), tip(-hl), tip(hl)]);
        tris.push([hub(-hl), tip(hl), hub(hl)]);
    }
    TriMesh::new("fluted wheel", tris)
}

/// The study's hopper as walls (material `wall_material`): four side planes, the floor with its
/// outlet (vibrating with the sides), and the rotating wheel below the outlet. The hopper's
/// floor is at z = 0, centred on x = y = 0.
pub fn hopper_walls(spec: &HopperSpec, wall_material: usize) -> Result<Vec<Wall>, SimError> {
    let vib = match spec.vibration {
        Some((f, a, d)) => Motion {
            translation: Some(Sinusoid {
                direction: d,
                amplitude_m: a,
                frequency_hz: f,
                phase_rad: 0.0,
            }),
            rotation: None,
        },
        None => Motion::default(),
    };
    let (hx, hy) = (0.5 * spec.length_m, 0.5 * spec.width_m);
    let mut w = vec![
        Wall::plane("hopper x-", [-hx, 0.0, 0.0], [1.0, 0.0, 0.0], wall_material)?
            .with_motion(vib)?,
        Wall::plane("hopper x+", [hx, 0.0, 0.0], [-1.0, 0.0, 0.0], wall_material)?
            .with_motion(vib)?,
        Wall::plane("hopper y-", [0.0, -hy, 0.0], [0.0, 1.0, 0.0], wall_material)?
            .with_motion(vib)?,
        Wall::plane("hopper y+", [0.0, hy, 0.0], [0.0, -1.0, 0.0], wall_material)?
            .with_motion(vib)?,
        Wall::mesh(
            "hopper floor",
            floor_with_outlet(spec.length_m, spec.width_m, spec.outlet_diameter_m, 48)?,
            wall_material,
        )
        .with_motion(vib)?,
    ];
    let wheel_z = -0.5 * spec.wheel_diameter_m - 0.005;
    let mut wheel = fluted_wheel(spec.wheel_diameter_m, spec.wheel_length_m, spec.flutes)?;
    let shifted: Vec<[V3; 3]> = wheel
        .triangles()
        .iter()
        .map(|t| t.map(|v| [v[0], v[1], v[2] + wheel_z]))
        .collect();
    wheel = TriMesh::new("fluted wheel", shifted)?;
    w.push(
        Wall::mesh("wheel", wheel, wall_material).with_motion(Motion {
            translation: None,
            rotation: Some(Rotation {
                center: [0.0, 0.0, wheel_z],
                axis: [0.0, 1.0, 0.0],
                omega_rad_per_s: spec.wheel_speed_rad_per_s,
            }),
        })?,
    );
    Ok(w)
}

/// Output settings of [`run_scenario`].
#[derive(Debug, Clone, Default)]
pub struct Output {
    /// Folder for VTK snapshots and the CSV (None: no files).
    pub dir: Option<std::path::PathBuf>,
    /// Write a VTK snapshot every this many steps (0: never).
    pub vtk_every: u64,
    /// Sample the signals every this many steps (≥ 1).
    pub sample_every: u64,
}

/// Run `steps` steps with an optional factory and monitored regions; returns the signal table
/// (time, discharged mass, then mass / mean speed / total force per region). `progress` is
/// called after every sample with (simulated time, fraction done).
pub fn run_scenario(
    sim: &mut Simulation,
    steps: u64,
    mut factory: Option<&mut Factory>,
    regions: &[(String, Region)],
    out: &Output,
    mut progress: impl FnMut(f64, f64),
) -> Result<SignalTable, SimError> {
    let mut table = SignalTable {
        columns: vec!["t_s".into(), "discharged_kg".into()],
        rows: vec![],
    };
    for (name, _) in regions {
        table.columns.push(format!("{name}_mass_kg"));
        table.columns.push(format!("{name}_mean_speed_m_per_s"));
        table.columns.push(format!("{name}_total_contact_force_n"));
    }
    if let Some(d) = &out.dir {
        std::fs::create_dir_all(d).map_err(|e| SimError::Io {
            path: d.display().to_string(),
            source: e,
        })?;
    }
    let every = out.sample_every.max(1);
    for s in 1..=steps {
        if let Some(f) = factory.as_deref_mut() {
            if s % 100 == 1 {
                f.insert_due(sim)?;
            }
        }
        sim.step()?;
        if s % every == 0 || s == steps {
            let mut row = vec![sim.time_s(), sim.counters().removed_mass_kg];
            for (_, r) in regions {
                let x = sample_region(sim, r);
                row.extend([x.mass_kg, x.mean_speed_m_per_s, x.total_contact_force_n]);
            }
            table.rows.push(row);
            progress(sim.time_s(), s as f64 / steps as f64);
        }
        if let Some(d) = &out.dir {
            if out.vtk_every > 0 && s % out.vtk_every == 0 {
                write_vtk(sim, &d.join(format!("particles_{s:08}.vtk")))?;
            }
        }
    }
    if let Some(d) = &out.dir {
        table.write_csv(&d.join("signals.csv"))?;
    }
    Ok(table)
}

/// Write a mesh as binary STL (for inspecting the parametric geometry).
pub fn write_stl(mesh: &TriMesh, path: &Path) -> Result<(), SimError> {
    std::fs::write(path, mesh.to_binary_stl()).map_err(|e| SimError::Io {
        path: path.display().to_string(),
        source: e,
    })
}

/// Beverloo mass flow W = C ρb √g (D − k d)^{5/2}, kg/s.
pub fn beverloo_kg_per_s(
    bulk_density_kg_per_m3: f64,
    orifice_m: f64,
    particle_diameter_m: f64,
    c: f64,
    k: f64,
) -> f64 {
    let d = (orifice_m - k * particle_diameter_m).max(0.0);
    c * bulk_density_kg_per_m3 * 9.81f64.sqrt() * d.powf(2.5)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hopper_geometry_builds_and_has_a_hole() {
        let spec = HopperSpec::default();
        let walls = hopper_walls(&spec, 1).unwrap();
        assert_eq!(walls.len(), 6);
        let floor = floor_with_outlet(0.3, 0.2, 0.05, 48).unwrap();
        // area = rectangle − circle (polygonal circle, so slightly less)
        let area: f64 = floor
            .triangles()
            .iter()
            .map(|t| {
                let a = crate::math::sub(t[1], t[0]);
                let b = crate::math::sub(t[2], t[0]);
                0.5 * norm(crate::math::cross(a, b))
            })
            .sum();
        let want = 0.3 * 0.2 - std::f64::consts::PI * 0.025f64.powi(2);
        assert!((area / want - 1.0).abs() < 2e-3, "{area} vs {want}");
        assert_eq!(fluted_wheel(0.08, 0.05, 6).unwrap().len(), 12);
    }

    #[test]
    fn factory_fills_by_mass_at_rate_and_regions_see_it() {
        let cfg = crate::engine::SimConfig {
            time_step: crate::engine::TimeStep::Fixed(3.76e-6),
            domain_lo: [-0.001; 3],
            domain_hi: [0.013, 0.013, 0.05],
            ..Default::default()
        };
        let walls =
            crate::geometry::Wall::box_inside("bin", [0.0; 3], [0.012, 0.012, 0.045], 1).unwrap();
        let mut sim =
            Simulation::new(cfg, crate::material::MaterialTable::study(), &[], walls).unwrap();
        let region = Region {
            lo: [0.0, 0.0, 0.02],
            hi: [0.012, 0.012, 0.04],
        };
        let mut f = Factory::new(region, 0.8475e-3, 0, 2e-4, 0.1, [0.0; 3], 5).unwrap();
        let regions = vec![(
            "all".to_string(),
            Region {
                lo: [-1.0; 3],
                hi: [1.0; 3],
            },
        )];
        let t = run_scenario(
            &mut sim,
            1000,
            Some(&mut f),
            &regions,
            &Output {
                dir: None,
                vtk_every: 0,
                sample_every: 100,
            },
            |_, _| {},
        )
        .unwrap();
        let m = 1236.0 * 4.0 / 3.0 * std::f64::consts::PI * 0.8475e-3f64.powi(3);
        // 0.1 kg/s for 1000 × 3.76e-6 s = 3.76e-4 kg due, capped at 2e-4 kg
        assert!((f.created_kg() - 2e-4).abs() <= m, "{}", f.created_kg());
        let last = t.rows.last().unwrap();
        assert!(
            (last[2] - f.created_kg()).abs() < 1e-12,
            "region mass {} vs created {}",
            last[2],
            f.created_kg()
        );
        assert!(last[3] > 0.0, "particles fall: mean speed {}", last[3]);
    }

    #[test]
    fn beverloo_matches_hand_value() {
        // ρb 800 kg/m³, D 50 mm, d 1.695 mm, C 0.58, k 1.5, by hand:
        // D − k d = 0.05 − 0.0025425 = 0.0474575 m; its 5/2 power = 0.0474575² × √0.0474575
        // = 2.252214e-3 × 0.2178474 = 4.906391e-4; √9.81 = 3.132092;
        // W = 0.58 × 800 × 3.132092 × 4.906391e-4 = 0.713041 kg/s
        let w = beverloo_kg_per_s(800.0, 0.05, 1.695e-3, 0.58, 1.5);
        assert!((w / 0.713041 - 1.0).abs() < 2e-6, "{w}");
        // an orifice no wider than k d lets nothing through
        assert_eq!(beverloo_kg_per_s(800.0, 2.0e-3, 1.695e-3, 0.58, 1.5), 0.0);
    }
}
