//! Running a [`TwinCase`] on rigd's engine: fill, settle, then meter for the duration with the
//! wheel turning and the hopper vibrating; the result is a [`Prediction`].

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use serde::{Deserialize, Serialize};

use super::case::{engine_version, Excitation, Scaling, TwinCase, TwinError, TwinErrorKind};
use super::geometry::TwinMeshes;
use crate::engine::{LeavePolicy, ParticleInit, SimConfig, Simulation, TimeStep};
use crate::geometry::{Motion, Rotation, Sinusoid, TriMesh, Wall};
use crate::math::{mat_mul, norm, rotation_matrix, sub, V3};
use rig_config::rng::SplitMix64;

/// Which engine produced a prediction.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Engine {
    /// rigd's own DEM engine (sim-twin).
    Rigd,
    /// LIGGGHTS, from an exported deck.
    Liggghts,
}

/// One point of the discharge-rate curve: the mean rate over the bin ending at `t_s` + half a
/// bin (`t_s` is the bin's middle, s from the start of metering).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RatePoint {
    /// Middle of the bin, s.
    pub t_s: f64,
    /// Mean discharge rate over the bin, g/s.
    pub rate_g_per_s: f64,
}

/// One sample of the discharged mass.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MassPoint {
    /// Time from the start of metering, s.
    pub t_s: f64,
    /// Mass discharged since then, g.
    pub discharged_g: f64,
}

/// What a twin run predicts, and how it got there.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Prediction {
    /// The engine.
    pub engine: Engine,
    /// Its name and version.
    pub engine_version: String,
    /// The case's cache key (`tw1-…`).
    pub cache_key: String,
    /// Treatment name.
    pub treatment: String,
    /// The excitation simulated (the case's, rounded to the cache key's tolerances).
    pub excitation: Excitation,
    /// Metering-wheel speed simulated, r/min.
    pub metering_rpm: f64,
    /// Discharge time simulated, s.
    pub duration_s: f64,
    /// Mass discharged in `duration_s` from the start of metering, g.
    pub predicted_mass_g: f64,
    /// Discharge rate per bin.
    pub rate_curve: Vec<RatePoint>,
    /// Discharged mass at every sample.
    pub mass_curve: Vec<MassPoint>,
    /// Charge loaded, g (particles × particle mass).
    pub inserted_mass_g: f64,
    /// Still in the hopper and metering box at the end, g.
    pub retained_mass_g: f64,
    /// The scaling used.
    pub scaling: Scaling,
    /// Particles loaded.
    pub particles: usize,
    /// Steps simulated (settling and metering).
    pub steps: u64,
    /// Settling time before metering started, s.
    pub settle_s: f64,
    /// Wall-clock time of the run, s.
    pub wall_s: f64,
    /// Worker threads used.
    pub threads: usize,
}

/// Phase of a running prediction.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    /// The charge settles (wheel stopped, no vibration).
    Settling,
    /// The wheel turns and the hopper vibrates.
    Metering,
}

/// Progress of a running prediction, reported at every sample.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Progress {
    /// Current phase.
    pub phase: Phase,
    /// Simulated time in the phase, s.
    pub phase_t_s: f64,
    /// Fraction of the metering done (0 while settling).
    pub fraction: f64,
    /// Discharged so far, g.
    pub discharged_g: f64,
    /// Steps so far.
    pub steps: u64,
    /// Wall-clock time so far, s.
    pub wall_s: f64,
}

/// How to run: threads, a cancel flag, a progress callback.
pub struct RunControl<'a> {
    /// Worker threads: 0 runs on the caller's current rayon pool (e.g. a low-priority pool
    /// the caller built), n ≥ 1 on a pool of n threads made for the run.
    pub threads: usize,
    /// Set it (from any thread) to stop the run at its next sample: the result is a
    /// [`TwinErrorKind::Cancelled`] error.
    pub cancel: Option<&'a AtomicBool>,
    /// Called at every sample (every `sample_interval_s` of simulated time).
    pub progress: Option<&'a mut (dyn FnMut(&Progress) + Send)>,
}

impl Default for RunControl<'_> {
    fn default() -> Self {
        Self {
            threads: 1,
            cancel: None,
            progress: None,
        }
    }
}

/// The scaled hopper as a simulation at rest (walls still): the engine's settings, the
/// walls (0 = hopper, 1 = metering box, 2 = wheel) and the fill. [`predict`] runs it; tests look inside.
pub struct Model {
    /// The case as simulated (quantised).
    pub case: TwinCase,
    /// Its scaling.
    pub scaling: Scaling,
    /// The meshes at rest.
    pub meshes: TwinMeshes,
    /// The simulation, filled, at t = 0.
    pub sim: Simulation,
}

impl Model {
    /// Build the model of `case` (quantised first, then checked), filled with its charge.
    pub fn new(case: &TwinCase) -> Result<Self, TwinError> {
        Self::build(case, true)
    }

    /// The model of `case` with no particles (for a factory to fill).
    pub fn empty(case: &TwinCase) -> Result<Self, TwinError> {
        Self::build(case, false)
    }

    fn build(case: &TwinCase, filled: bool) -> Result<Self, TwinError> {
        let case = case.quantised();
        let scaling = case.scaling()?;
        let meshes = case.geometry.meshes()?;
        let mats = scaling.material_table(&case.materials)?;
        let g = &case.geometry;
        let a = 1e-3 * case.excitation.amplitude_mm;
        let margin = 0.01 + a;
        let (hx, hy) = (0.5 * g.hopper_length_m, 0.5 * g.hopper_width_m);
        let cfg = SimConfig {
            time_step: TimeStep::Fixed(scaling.time_step_s),
            skin_m: scaling.skin_m,
            domain_lo: [
                -hx - margin,
                -hy - margin,
                g.discharge_z_m() - margin - 0.01,
            ],
            domain_hi: [hx + margin, hy + margin, g.hopper_height_m + margin],
            rolling: case.rolling,
            // the hopper and the box are closed but for the window: whatever leaves the domain
            // (falling below the window, or shot sideways out of it) is discharged
            on_leave: LeavePolicy::Remove,
            remove_below_z_m: Some(g.discharge_z_m()),
            ..SimConfig::default()
        };
        let fill = if filled {
            fill_lattice(&case, &scaling)?
        } else {
            Vec::new()
        };
        let walls = meshes
            .named()
            .iter()
            .map(|(name, m)| Wall::mesh(name, (*m).clone(), 1))
            .collect();
        let sim = Simulation::new(cfg, mats, &fill, walls)?;
        Ok(Self {
            case,
            scaling,
            meshes,
            sim,
        })
    }

    /// Start metering now: the hopper (and the wheel with it) vibrates from zero displacement,
    /// and the wheel turns from its present angle.
    pub fn start_metering(&mut self) -> Result<(), TwinError> {
        let t0 = self.sim.time_s();
        for (k, w) in metering_walls(&self.case, &self.meshes, t0)?
            .into_iter()
            .enumerate()
        {
            self.sim.set_wall(k, w)?;
        }
        Ok(())
    }

    /// Mass still in the model, kg.
    pub fn retained_kg(&self) -> f64 {
        let p = self.sim.particles();
        (0..p.len())
            .filter(|&i| p.active[i])
            .map(|i| p.mass[i])
            .sum()
    }

    /// Mean speed of the particles still in, m/s.
    pub fn mean_speed_m_per_s(&self) -> f64 {
        let p = self.sim.particles();
        let (mut s, mut n) = (0.0, 0usize);
        for i in 0..p.len() {
            if p.active[i] {
                s += norm(p.velocity[i]);
                n += 1;
            }
        }
        if n == 0 {
            0.0
        } else {
            s / n as f64
        }
    }
}

/// The case's vibration started at `t0_s` (zero displacement then), or None without one.
pub fn vibration_from(case: &TwinCase, t0_s: f64) -> Option<Sinusoid> {
    let e = case.excitation;
    e.vibrates().then(|| Sinusoid {
        direction: e.unit_direction().unwrap_or([0.0, 0.0, 1.0]),
        amplitude_m: 1e-3 * e.amplitude_mm,
        frequency_hz: e.frequency_hz,
        phase_rad: -2.0 * std::f64::consts::PI * e.frequency_hz * t0_s,
    })
}

/// A hopper or box wall shaken by `translation`.
pub fn shaken_wall(
    name: &str,
    mesh: &TriMesh,
    translation: Option<Sinusoid>,
) -> Result<Wall, TwinError> {
    Ok(Wall::mesh(name, mesh.clone(), 1).with_motion(Motion {
        translation,
        rotation: None,
    })?)
}

/// The wheel, shaken by `translation` and, from `turning_from_s`, turning at the case's speed:
/// its mesh is turned back by ω t0 so that the engine's rotation (angle ω t) starts from the
/// wheel's rest angle at t0.
pub fn wheel_wall(
    case: &TwinCase,
    mesh: &TriMesh,
    translation: Option<Sinusoid>,
    turning_from_s: Option<f64>,
) -> Result<Wall, TwinError> {
    let omega = case.metering_rpm * std::f64::consts::TAU / 60.0;
    let center = [0.0, 0.0, case.geometry.axis_z_m()];
    let axis = [0.0, 1.0, 0.0];
    let (mesh, rotation) = match turning_from_s {
        Some(t0) if omega != 0.0 => (
            rotate_mesh(mesh, center, axis, -omega * t0)?,
            Some(Rotation {
                center,
                axis,
                omega_rad_per_s: omega,
            }),
        ),
        _ => (mesh.clone(), None),
    };
    Ok(Wall::mesh("wheel", mesh, 1).with_motion(Motion {
        translation,
        rotation,
    })?)
}

/// The walls once metering starts at `t0_s`: the vibration from zero displacement at t0 (the
/// hopper, the box and the wheel together) and the wheel turning from its rest angle.
pub fn metering_walls(
    case: &TwinCase,
    meshes: &TwinMeshes,
    t0_s: f64,
) -> Result<[Wall; 3], TwinError> {
    let tr = vibration_from(case, t0_s);
    Ok([
        shaken_wall("hopper", &meshes.hopper, tr)?,
        shaken_wall("metering_box", &meshes.metering_box, tr)?,
        wheel_wall(case, &meshes.wheel, tr, Some(t0_s))?,
    ])
}

fn rotate_mesh(m: &TriMesh, center: V3, axis: V3, angle: f64) -> Result<TriMesh, TwinError> {
    let rot = rotation_matrix(axis, angle);
    let tris: Vec<[V3; 3]> = m
        .triangles()
        .iter()
        .map(|t| {
            t.map(|v| {
                let r = mat_mul(&rot, sub(v, center));
                [r[0] + center[0], r[1] + center[1], r[2] + center[2]]
            })
        })
        .collect();
    Ok(TriMesh::new("twin wheel", tris)?)
}

/// The charge as particles at rest on a jittered simple-cubic lattice (pitch 2.1 R) filling the
/// hopper from the bottom: the lowest lattice points at least 1.05 R inside every face, as many
/// as the charge's mass needs. Refused when the hopper cannot hold it.
pub fn fill_lattice(case: &TwinCase, s: &Scaling) -> Result<Vec<ParticleInit>, TwinError> {
    let g = &case.geometry;
    let r = s.particle_radius_m;
    let n = (1e-3 * case.charge_g / s.particle_mass_kg).round() as usize;
    if n == 0 {
        return Err(TwinError::new(
            TwinErrorKind::InvalidCase,
            format!(
                "twin: a charge of {} g is less than one particle of {:.3} g",
                case.charge_g,
                1e3 * s.particle_mass_kg
            ),
        ));
    }
    let c = 1.05 * r;
    let pitch = 2.1 * r;
    let b = 0.5 * g.bottom_side_m;
    let (hx, hy, ht, h) = (
        0.5 * g.hopper_length_m,
        0.5 * g.hopper_width_m,
        g.taper_height_m,
        g.hopper_height_m,
    );
    // inward unit normals of the four sloped faces (x+, x−, y+, y−) and a point of each
    let nx = {
        let l = (ht * ht + (hx - b) * (hx - b)).sqrt();
        (ht / l, (hx - b) / l)
    };
    let ny = {
        let l = (ht * ht + (hy - b) * (hy - b)).sqrt();
        (ht / l, (hy - b) / l)
    };
    let inside = |p: V3| -> bool {
        let (x, y, z) = (p[0], p[1], p[2]);
        let sx = |sign: f64| nx.1 * z - nx.0 * (sign * x - b);
        let sy = |sign: f64| ny.1 * z - ny.0 * (sign * y - b);
        z >= c
            && z <= h - c
            && x.abs() <= hx - c
            && y.abs() <= hy - c
            && sx(1.0) >= c
            && sx(-1.0) >= c
            && sy(1.0) >= c
            && sy(-1.0) >= c
            && match g.slice_width_m {
                Some(w) => y.abs() <= 0.5 * w - c,
                None => true,
            }
    };
    let ix = ((2.0 * (hx - c)) / pitch).floor() as i64;
    let iy = ((2.0 * (hy - c)) / pitch).floor() as i64;
    let mut rng = SplitMix64::new(case.seed);
    let mut out = Vec::with_capacity(n);
    let mut z = c;
    while out.len() < n && z <= h - c {
        for j in 0..=iy {
            for i in 0..=ix {
                if out.len() >= n {
                    break;
                }
                let p = [
                    -hx + c + i as f64 * pitch + 0.04 * r * (rng.next_f64() - 0.5),
                    -hy + c + j as f64 * pitch + 0.04 * r * (rng.next_f64() - 0.5),
                    z,
                ];
                if inside(p) {
                    out.push(ParticleInit::at_rest(p, r, 0));
                }
            }
        }
        z += pitch;
    }
    if out.len() < n {
        return Err(TwinError::new(
            TwinErrorKind::InvalidCase,
            format!(
                "twin: the hopper holds {} of the {n} particles of a {} g charge at this scale",
                out.len(),
                case.charge_g
            ),
        ));
    }
    Ok(out)
}

/// Run a prediction: build the model, settle, meter for `duration_s`.
pub fn predict(case: &TwinCase, control: RunControl<'_>) -> Result<Prediction, TwinError> {
    let RunControl {
        threads,
        cancel,
        progress,
    } = control;
    if threads == 0 {
        let t = rayon::current_num_threads();
        return predict_here(case, t, cancel, progress);
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| {
            TwinError::new(
                TwinErrorKind::InvalidCase,
                format!("twin: thread pool: {e}"),
            )
        })?;
    pool.install(|| predict_here(case, threads, cancel, progress))
}

fn predict_here(
    case: &TwinCase,
    threads: usize,
    cancel: Option<&AtomicBool>,
    mut progress: Option<&mut (dyn FnMut(&Progress) + Send)>,
) -> Result<Prediction, TwinError> {
    let wall0 = Instant::now();
    let mut model = Model::new(case)?;
    let q = model.case.clone();
    let dt = model.sim.dt_s();
    let every = ((q.sample_interval_s / dt).round() as u64).max(1);
    let cancelled = || cancel.is_some_and(|c| c.load(Ordering::Relaxed));
    let stop = || {
        TwinError::new(
            TwinErrorKind::Cancelled,
            format!("twin: cancelled (case {})", q.cache_key()),
        )
    };
    let mut report = |p: Progress| {
        if let Some(f) = progress.as_deref_mut() {
            f(&p);
        }
    };
    // settle
    let max_settle = (q.settle_max_s / dt).round() as u64;
    let min_settle = (q.settle_min_s / dt).round() as u64;
    let mut s = 0u64;
    while s < max_settle {
        let n = every.min(max_settle - s);
        model.sim.run_steps(n)?;
        s += n;
        if cancelled() {
            return Err(stop());
        }
        report(Progress {
            phase: Phase::Settling,
            phase_t_s: model.sim.time_s(),
            fraction: 0.0,
            discharged_g: 1e3 * model.sim.counters().removed_mass_kg,
            steps: model.sim.step_count(),
            wall_s: wall0.elapsed().as_secs_f64(),
        });
        if s >= min_settle && model.mean_speed_m_per_s() < q.settle_speed_m_per_s {
            break;
        }
    }
    let settle_s = model.sim.time_s();
    let removed0 = model.sim.counters().removed_mass_kg;
    model.start_metering()?;
    let total = (q.duration_s / dt).round().max(1.0) as u64;
    let mut mass_curve = vec![MassPoint {
        t_s: 0.0,
        discharged_g: 0.0,
    }];
    let mut done = 0u64;
    while done < total {
        let n = every.min(total - done);
        model.sim.run_steps(n)?;
        done += n;
        let m = 1e3 * (model.sim.counters().removed_mass_kg - removed0);
        mass_curve.push(MassPoint {
            t_s: done as f64 * dt,
            discharged_g: m,
        });
        if cancelled() {
            return Err(stop());
        }
        report(Progress {
            phase: Phase::Metering,
            phase_t_s: done as f64 * dt,
            fraction: done as f64 / total as f64,
            discharged_g: m,
            steps: model.sim.step_count(),
            wall_s: wall0.elapsed().as_secs_f64(),
        });
    }
    let particles = model.sim.particles().len();
    let inserted = particles as f64 * model.scaling.particle_mass_kg;
    let predicted_mass_g = mass_curve.last().map_or(0.0, |m| m.discharged_g);
    Ok(Prediction {
        engine: Engine::Rigd,
        engine_version: engine_version(),
        cache_key: q.cache_key().to_string(),
        treatment: q.treatment.clone(),
        excitation: q.excitation,
        metering_rpm: q.metering_rpm,
        duration_s: total as f64 * dt,
        predicted_mass_g,
        rate_curve: rate_curve(&mass_curve, q.rate_bin_s),
        mass_curve,
        inserted_mass_g: 1e3 * inserted,
        retained_mass_g: 1e3 * model.retained_kg(),
        scaling: model.scaling,
        particles,
        steps: model.sim.step_count(),
        settle_s,
        wall_s: wall0.elapsed().as_secs_f64(),
        threads,
    })
}

/// The discharge-rate curve of a mass curve: mean rate over consecutive bins of `bin_s` from
/// t = 0 (the last bin may be shorter; a bin with no sample inside is skipped), linearly
/// interpolating the mass at the bin edges.
pub fn rate_curve(mass: &[MassPoint], bin_s: f64) -> Vec<RatePoint> {
    let mut out = Vec::new();
    let (Some(first), Some(last)) = (mass.first(), mass.last()) else {
        return out;
    };
    if bin_s.is_nan() || bin_s <= 0.0 || last.t_s <= first.t_s {
        return out;
    }
    let at = |t: f64| -> f64 {
        let k = mass.partition_point(|m| m.t_s < t);
        if k == 0 {
            return mass[0].discharged_g;
        }
        if k >= mass.len() {
            return last.discharged_g;
        }
        let (a, b) = (mass[k - 1], mass[k]);
        if b.t_s <= a.t_s {
            return b.discharged_g;
        }
        a.discharged_g + (b.discharged_g - a.discharged_g) * (t - a.t_s) / (b.t_s - a.t_s)
    };
    let mut t0 = first.t_s;
    while t0 < last.t_s - 1e-9 {
        let t1 = (t0 + bin_s).min(last.t_s);
        out.push(RatePoint {
            t_s: 0.5 * (t0 + t1),
            rate_g_per_s: (at(t1) - at(t0)) / (t1 - t0),
        });
        t0 = t1;
    }
    out
}
