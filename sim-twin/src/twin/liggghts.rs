//! The twin's case as a LIGGGHTS (3.8, MPI) input deck, its runner and its output reader, for
//! the unscaled model on a cluster (or the scaled one beside rigd's engine, for the benchmark).
//!
//! [`export_deck`] writes a folder:
//! - `in.twin`: the input (units SI): materials and contacts from the case (Hertz with
//!   tangential history; rolling friction `cdt` or `epsd2`; cohesion `sjkr` or `sjkr2` where a
//!   surface energy is set), the three meshes as `fix mesh/surface`, their motion as `fix
//!   move/mesh` (a `wiggle` of the hopper, box and wheel for the vibration, then a `rotate` of the
//!   wheel), the charge read from `particles.data`, the same settling rule as rigd's (blocks of
//!   one sample until the mean speed is below the case's threshold, between its minimum and
//!   maximum), then the metering run, printing the discharged mass every sample to
//!   `OUT/discharge.txt` and, with `DUMPS = 1`, particle and mesh dumps to `OUT/post/`. A
//!   particle leaving the box (`boundary f f f`, `thermo_modify lost ignore`) is discharged;
//!   the box's floor is the discharge height.
//! - `meshes/{hopper,metering_box,wheel}.stl`: ASCII STL in metres, the meshes rigd uses.
//! - `particles.data`: the charge, the lattice rigd fills (atom_style granular).
//! - `twin.json`: the [`DeckManifest`] (what the reader needs, and what the deck inserts).
//!
//! [`run_deck`] runs it through `mpirun` (plain `liggghts` on one rank) and reads the result
//! into the same [`Prediction`] as rigd's engine gives; [`smoke_deck`] runs a few hundred
//! steps to check an installation. Gotchas handled: `-screen /dev/null` (not `none`), seeds
//! are not needed (the charge is read, not inserted at random), `OMPI_ALLOW_RUN_AS_ROOT` as
//! root, `--bind-to core` and `OMPI_MCA_btl=self,vader` on several ranks.
//!
//! # Differences from rigd's engine and EDEM, stated in the deck too
//! - Rolling friction: EDEM's type A (rigd's `ConstantTorque`) is τ = μr Fn Ri along the
//!   particle's own ω; LIGGGHTS' `cdt` is μr Fn R* along the relative ω, half the torque for
//!   equal spheres, so the deck writes 2 μr for particle–particle pairs (R* = R/2) and μr for
//!   particle–wall ones (R* = R). `epsd2` (for rigd's `Epsd`) takes its rolling stiffness from
//!   the tangential one and has no rolling dashpot (rigd's EPSD: from the normal stiffness, with
//!   a dashpot).
//! - Cohesion: EDEM's JKR (rigd's) attracts down to a gap δc < 0 and follows the JKR curve;
//!   LIGGGHTS' SJKR adds F = k·A only while overlapping (A the contact area: `sjkr` the
//!   sphere–sphere intersection, ≈ πRδ for equal spheres; `sjkr2` 2πδ·2R*), with no force at a
//!   gap and no hysteresis. The deck sets the cohesion energy density k so that SJKR gives
//!   JKR's pull-off force 1.5 πγR* at an overlap of [`SJKR_REFERENCE_OVERLAP_OVER_D`] particle
//!   diameters (the order of the settled bed's overlaps).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};

use super::case::{engine_version, Excitation, Scaling, TwinCase, TwinError, TwinErrorKind};
use super::run::{fill_lattice, rate_curve, Engine, MassPoint, Prediction};
use crate::contact::RollingModel;
use crate::geometry::TriMesh;
use crate::math::{cross, norm, sub};

/// Format tag of the deck manifest.
pub const DECK_FORMAT: &str = "rigd-twin-deck/1";

/// Overlap, in particle diameters, at which the deck's SJKR force equals JKR's pull-off force.
pub const SJKR_REFERENCE_OVERLAP_OVER_D: f64 = 0.01;

/// Steps of a smoke run.
pub const SMOKE_STEPS: u64 = 300;

/// LIGGGHTS' cohesion model for a case with a surface energy.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SjkrModel {
    /// `sjkr`: A = the sphere–sphere intersection area.
    Sjkr,
    /// `sjkr2`: A = 2π δ 2R*.
    Sjkr2,
}

impl SjkrModel {
    /// LIGGGHTS' keyword.
    pub fn keyword(self) -> &'static str {
        match self {
            Self::Sjkr => "sjkr",
            Self::Sjkr2 => "sjkr2",
        }
    }
    /// Contact area at overlap `delta_m` of a sphere of radius `r_m` on an equal sphere
    /// (`wall`: false) or on a wall (R* = R), m².
    pub fn area_m2(self, r_m: f64, delta_m: f64, wall: bool) -> f64 {
        let r_star = if wall { r_m } else { 0.5 * r_m };
        match self {
            // equal spheres: π δ (4R − δ) / 4; sphere on a plane: the circle of radius² = 2Rδ − δ²
            Self::Sjkr => {
                if wall {
                    std::f64::consts::PI * (2.0 * r_m * delta_m - delta_m * delta_m)
                } else {
                    std::f64::consts::PI * delta_m * (4.0 * r_m - delta_m) / 4.0
                }
            }
            Self::Sjkr2 => 2.0 * std::f64::consts::PI * delta_m * 2.0 * r_star,
        }
    }
    /// The cohesion energy density (J/m³) giving JKR's pull-off force 1.5 πγR* at the
    /// reference overlap, for surface energy `gamma` and particle radius `r_m`.
    pub fn energy_density_j_per_m3(self, gamma: f64, r_m: f64, wall: bool) -> f64 {
        if gamma <= 0.0 {
            return 0.0;
        }
        let r_star = if wall { r_m } else { 0.5 * r_m };
        let delta = SJKR_REFERENCE_OVERLAP_OVER_D * 2.0 * r_m;
        1.5 * std::f64::consts::PI * gamma * r_star / self.area_m2(r_m, delta, wall)
    }
}

/// Options of [`export_deck`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DeckOptions {
    /// Cohesion model (used where a surface energy is set).
    pub cohesion: SjkrModel,
    /// Particle and mesh dumps every this many seconds of metering (when run with DUMPS = 1).
    pub dump_interval_s: f64,
}

impl Default for DeckOptions {
    fn default() -> Self {
        Self {
            cohesion: SjkrModel::Sjkr,
            dump_interval_s: 1.0,
        }
    }
}

/// What a deck holds and how to read its output (`twin.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DeckManifest {
    /// [`DECK_FORMAT`].
    pub format: String,
    /// The case's cache key.
    pub cache_key: String,
    /// Treatment name.
    pub treatment: String,
    /// rigd's engine version that wrote the deck.
    pub written_by: String,
    /// Excitation simulated.
    pub excitation: Excitation,
    /// Metering-wheel speed, r/min.
    pub metering_rpm: f64,
    /// Metering time, s.
    pub duration_s: f64,
    /// Time step, s.
    pub time_step_s: f64,
    /// Steps between samples.
    pub sample_every_steps: u64,
    /// Metering steps.
    pub metering_steps: u64,
    /// Settling: at least this many samples …
    pub settle_min_blocks: u64,
    /// … and at most this many.
    pub settle_max_blocks: u64,
    /// Mean speed that ends settling, m/s.
    pub settle_speed_m_per_s: f64,
    /// Steps of a smoke run.
    pub smoke_steps: u64,
    /// Particles in `particles.data`.
    pub particles: usize,
    /// Mass of one particle, kg.
    pub particle_mass_kg: f64,
    /// Mass the deck inserts (particles × particle mass), g.
    pub inserted_mass_g: f64,
    /// The scaling.
    pub scaling: Scaling,
    /// Width of the rate curve's bins, s.
    pub rate_bin_s: f64,
    /// Rolling friction as written (`cdt`, `epsd2` or `none`).
    pub rolling_friction: String,
    /// Cohesion keyword where used (`sjkr`, `sjkr2`), else None.
    pub cohesion: Option<SjkrModel>,
    /// Cohesion energy densities (particle–particle, particle–wall), J/m³.
    pub cohesion_energy_density_j_per_m3: (f64, f64),
    /// Mesh files (relative to the deck).
    pub meshes: Vec<String>,
}

/// What a smoke run read back.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SmokeReport {
    /// Mass LIGGGHTS reports in the box after reading the charge, g.
    pub inserted_mass_g: f64,
    /// Mass the deck inserts (its manifest), g.
    pub deck_inserted_mass_g: f64,
    /// Particles LIGGGHTS reports.
    pub particles: usize,
    /// Discharged by the end of the smoke run, g (0 expected so early).
    pub discharged_mass_g: f64,
    /// Steps run.
    pub steps: u64,
    /// MPI ranks.
    pub ranks: usize,
    /// LIGGGHTS' version line.
    pub engine_version: String,
    /// Wall-clock time, s.
    pub wall_s: f64,
}

fn io_err(path: &Path, e: std::io::Error) -> TwinError {
    TwinError::new(TwinErrorKind::Io, format!("twin: {}: {e}", path.display()))
}

/// An ASCII STL of `mesh` (metres), solid `name`.
pub fn ascii_stl(name: &str, mesh: &TriMesh) -> String {
    let mut s = format!("solid {name}\n");
    for t in mesh.triangles() {
        let c = cross(sub(t[1], t[0]), sub(t[2], t[0]));
        let l = norm(c);
        let n = if l > 0.0 { c.map(|v| v / l) } else { c };
        let _ = writeln!(s, "  facet normal {:e} {:e} {:e}", n[0], n[1], n[2]);
        s.push_str("    outer loop\n");
        for v in t {
            let _ = writeln!(s, "      vertex {:.9e} {:.9e} {:.9e}", v[0], v[1], v[2]);
        }
        s.push_str("    endloop\n  endfacet\n");
    }
    let _ = writeln!(s, "endsolid {name}");
    s
}

/// Write the deck of `case` into `dir` (created; refused if it exists and is not empty). The
/// files are written into a sibling folder first and renamed into place, so a failure leaves
/// nothing half-written.
pub fn export_deck(
    case: &TwinCase,
    opts: &DeckOptions,
    dir: &Path,
) -> Result<DeckManifest, TwinError> {
    let q = case.quantised();
    let s = q.scaling()?;
    if !(opts.dump_interval_s.is_finite() && opts.dump_interval_s > 0.0) {
        return Err(TwinError::new(
            TwinErrorKind::InvalidCase,
            format!(
                "twin: dump interval {} s must be positive",
                opts.dump_interval_s
            ),
        ));
    }
    if let Ok(mut entries) = std::fs::read_dir(dir) {
        if entries.next().is_some() {
            return Err(TwinError::new(
                TwinErrorKind::Io,
                format!(
                    "twin: {} exists and is not empty; give a new folder",
                    dir.display()
                ),
            ));
        }
    }
    let meshes = q.geometry.meshes()?;
    let fill = fill_lattice(&q, &s)?;
    let (text, manifest) = deck_text(&q, &s, opts, fill.len())?;
    let parent = dir
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(parent).map_err(|e| io_err(parent, e))?;
    let name = dir
        .file_name()
        .map(|n| n.to_string_lossy().to_string())
        .unwrap_or_else(|| "deck".into());
    let tmp = parent.join(format!(".{name}.partial-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    let write = || -> Result<(), TwinError> {
        std::fs::create_dir_all(tmp.join("meshes")).map_err(|e| io_err(&tmp, e))?;
        for (mname, m) in meshes.named() {
            let p = tmp.join("meshes").join(format!("{mname}.stl"));
            std::fs::write(&p, ascii_stl(mname, m)).map_err(|e| io_err(&p, e))?;
        }
        let p = tmp.join("particles.data");
        std::fs::write(&p, particles_data(&q, &s, &fill)).map_err(|e| io_err(&p, e))?;
        let p = tmp.join("in.twin");
        std::fs::write(&p, &text).map_err(|e| io_err(&p, e))?;
        let p = tmp.join("twin.json");
        let json = serde_json::to_string_pretty(&manifest)
            .map_err(|e| TwinError::new(TwinErrorKind::Io, format!("twin: manifest: {e}")))?;
        std::fs::write(&p, json + "\n").map_err(|e| io_err(&p, e))?;
        if dir.exists() {
            std::fs::remove_dir(dir).map_err(|e| io_err(dir, e))?;
        }
        std::fs::rename(&tmp, dir).map_err(|e| io_err(dir, e))
    };
    let r = write();
    if r.is_err() {
        let _ = std::fs::remove_dir_all(&tmp);
    }
    r.map(|()| manifest)
}

fn particles_data(q: &TwinCase, s: &Scaling, fill: &[crate::engine::ParticleInit]) -> String {
    let (lo, hi) = domain(q);
    let mut t = String::with_capacity(64 * fill.len() + 512);
    let _ = writeln!(
        t,
        "LIGGGHTS data file: the charge of rigd twin case {} ({} particles of radius {:e} m)\n",
        q.cache_key(),
        fill.len(),
        s.particle_radius_m
    );
    let _ = writeln!(t, "{} atoms\n2 atom types\n", fill.len());
    let _ = writeln!(t, "{:.9e} {:.9e} xlo xhi", lo[0], hi[0]);
    let _ = writeln!(t, "{:.9e} {:.9e} ylo yhi", lo[1], hi[1]);
    let _ = writeln!(t, "{:.9e} {:.9e} zlo zhi\n", lo[2], hi[2]);
    t.push_str("Atoms\n\n");
    let rho = q.materials.particle.density_kg_per_m3;
    for (i, p) in fill.iter().enumerate() {
        let _ = writeln!(
            t,
            "{} 1 {:.12e} {:e} {:.12e} {:.12e} {:.12e}",
            i + 1,
            2.0 * p.radius_m,
            rho,
            p.position[0],
            p.position[1],
            p.position[2]
        );
    }
    t
}

/// The simulation box: rigd's domain, its floor the discharge height.
fn domain(q: &TwinCase) -> ([f64; 3], [f64; 3]) {
    let g = &q.geometry;
    let a = 1e-3 * q.excitation.amplitude_mm;
    let margin = 0.01 + a;
    let (hx, hy) = (0.5 * g.hopper_length_m, 0.5 * g.hopper_width_m);
    (
        [-hx - margin, -hy - margin, g.discharge_z_m()],
        [hx + margin, hy + margin, g.hopper_height_m + margin],
    )
}

fn deck_text(
    q: &TwinCase,
    s: &Scaling,
    opts: &DeckOptions,
    particles: usize,
) -> Result<(String, DeckManifest), TwinError> {
    let c = &q.materials;
    let dt = s.time_step_s;
    let every = ((q.sample_interval_s / dt).round() as u64).max(1);
    let metering_steps = (q.duration_s / dt).round().max(1.0) as u64;
    let settle_min = (q.settle_min_s / (every as f64 * dt)).round() as u64;
    let settle_max = ((q.settle_max_s / (every as f64 * dt)).round() as u64).max(1);
    let dump_every = ((opts.dump_interval_s / dt).round() as u64).max(1);
    let e = |g: f64, nu: f64| 2.0 * g * (1.0 + nu);
    let (ep, ew) = (
        e(s.particle_shear_modulus_pa, c.particle.poisson_ratio),
        e(s.wall_shear_modulus_pa, c.wall.poisson_ratio),
    );
    let (pp, pw) = (c.particle_particle, c.particle_wall);
    let (rolling, mu_r_pp, mu_r_pw) = match q.rolling {
        RollingModel::None => ("none", 0.0, 0.0),
        RollingModel::ConstantTorque => ("cdt", 2.0 * pp.rolling_friction, pw.rolling_friction),
        RollingModel::Epsd { .. } => ("epsd2", pp.rolling_friction, pw.rolling_friction),
    };
    let (gpp, gpw) = (
        s.particle_particle_surface_energy_j_per_m2,
        s.particle_wall_surface_energy_j_per_m2,
    );
    let r = s.particle_radius_m;
    let cohesive = gpp > 0.0 || gpw > 0.0;
    let ced = (
        opts.cohesion.energy_density_j_per_m3(gpp, r, false),
        opts.cohesion.energy_density_j_per_m3(gpw, r, true),
    );
    let roll_kw = if rolling == "none" {
        String::new()
    } else {
        format!(" rolling_friction {rolling}")
    };
    let coh_pp = if gpp > 0.0 {
        format!(" cohesion {}", opts.cohesion.keyword())
    } else {
        String::new()
    };
    let coh_pw = if gpw > 0.0 {
        format!(" cohesion {}", opts.cohesion.keyword())
    } else {
        String::new()
    };
    let g = &q.geometry;
    let key = q.cache_key();
    let mut t = String::new();
    let mut l = |line: &str| {
        t.push_str(line);
        t.push('\n');
    };
    l(&format!(
        "# rigd twin: LIGGGHTS input for case {key} (treatment {}), written by {}",
        q.treatment,
        engine_version()
    ));
    l("# Units SI. Run from this folder:  liggghts -in in.twin -var OUT out -log out/log.liggghts -screen /dev/null");
    l("# (or mpirun -np N --bind-to core liggghts ...; `rigd twin run --engine liggghts --deck DIR` does this");
    l("# and reads OUT/discharge.txt back). -var SMOKE 1 runs a few hundred steps only; -var DUMPS 1 writes dumps.");
    l(&format!(
        "# Scaling: coarse graining k = {}, shear moduli x {} (particle G {:e} Pa, wall G {:e} Pa),",
        s.coarse_graining,
        s.shear_modulus_factor,
        s.particle_shear_modulus_pa,
        s.wall_shear_modulus_pa
    ));
    l(&format!(
        "#   particle radius {:e} m, surface energies x k; outlet {:.2} d, flutes {:.2} d deep.",
        r, s.outlet_over_d, s.flute_depth_over_d
    ));
    l(&format!(
        "# Excitation: {} Hz, {} mm peak along ({}, {}, {}); wheel {} r/min; {} g charge; {} s metering.",
        q.excitation.frequency_hz,
        q.excitation.amplitude_mm,
        q.excitation.direction[0],
        q.excitation.direction[1],
        q.excitation.direction[2],
        q.metering_rpm,
        q.charge_g,
        q.duration_s
    ));
    l("");
    l("variable SMOKE index 0");
    l("variable DUMPS index 0");
    l("variable OUT index out");
    l(&format!("variable EVERY equal {every}"));
    l(&format!("variable METER_STEPS equal {metering_steps}"));
    l(&format!("variable SETTLE_MIN_BLOCKS equal {settle_min}"));
    l(&format!("variable SETTLE_MAX_BLOCKS equal {settle_max}"));
    l(&format!(
        "variable SETTLE_SPEED equal {:e}",
        q.settle_speed_m_per_s
    ));
    l(&format!("variable SMOKE_STEPS equal {SMOKE_STEPS}"));
    l(&format!("variable DUMP_EVERY equal {dump_every}"));
    l("");
    l("atom_style  granular");
    l("atom_modify map array");
    l("boundary    f f f");
    l("newton      off");
    l("communicate single vel yes");
    l("units       si");
    l("# split along x only: the charge lies at the bottom of a tall box");
    l("processors  * 1 1");
    l("read_data   particles.data");
    l(&format!("neighbor    {:e} bin", s.skin_m));
    l("neigh_modify delay 0");
    l("# LIGGGHTS refuses moduli outside 5e6..1e9 Pa in SI units unless told: the unscaled PP wall");
    l("# (2.03e9 Pa) needs hard_particles, a reduced shear modulus soft_particles");
    if ew > 1e9 || ep > 1e9 {
        l("hard_particles yes");
    }
    if ep < 5e6 || ew < 5e6 {
        l("soft_particles yes");
    }
    l("");
    l("# materials: type 1 = particles, type 2 = walls (E = 2G(1+nu))");
    l(&format!(
        "fix m1 all property/global youngsModulus peratomtype {ep:e} {ew:e}"
    ));
    l(&format!(
        "fix m2 all property/global poissonsRatio peratomtype {:e} {:e}",
        c.particle.poisson_ratio, c.wall.poisson_ratio
    ));
    l(&format!(
        "fix m3 all property/global coefficientRestitution peratomtypepair 2 {:e} {:e} {:e} {:e}",
        pp.restitution, pw.restitution, pw.restitution, pw.restitution
    ));
    l(&format!(
        "fix m4 all property/global coefficientFriction peratomtypepair 2 {:e} {:e} {:e} {:e}",
        pp.static_friction, pw.static_friction, pw.static_friction, pw.static_friction
    ));
    if rolling != "none" {
        if rolling == "cdt" {
            l("# rolling friction: EDEM's type A (rigd's) is mu_r Fn R_i along the particle's own omega;");
            l("# LIGGGHTS' cdt is mu_r Fn R* along the relative omega. R* = R/2 between equal spheres, so the");
            l(&format!(
                "# particle-particle coefficient is written as 2 x {} to give EDEM's torque; at walls R* = R.",
                pp.rolling_friction
            ));
        } else {
            l("# rolling friction epsd2: rolling stiffness from the tangential one, no rolling dashpot");
            l("# (rigd's EPSD takes it from the normal stiffness and has a dashpot).");
        }
        l(&format!(
            "fix m5 all property/global coefficientRollingFriction peratomtypepair 2 {mu_r_pp:e} {mu_r_pw:e} {mu_r_pw:e} {mu_r_pw:e}"
        ));
    }
    if cohesive {
        l("# cohesion: EDEM's JKR (rigd's) attracts down to a gap dc < 0 along the JKR curve; SJKR adds");
        l(&format!(
            "# F = k A only while overlapping ({}: A = {}), with no force at a gap and no hysteresis.",
            opts.cohesion.keyword(),
            match opts.cohesion {
                SjkrModel::Sjkr => "the sphere-sphere intersection area",
                SjkrModel::Sjkr2 => "2 pi delta 2R*",
            }
        ));
        l(&format!(
            "# k is set so that SJKR gives JKR's pull-off force 1.5 pi gamma R* at an overlap of {} d",
            SJKR_REFERENCE_OVERLAP_OVER_D
        ));
        l(&format!(
            "# (gamma = {gpp:e} / {gpw:e} J/m2 particle-particle / particle-wall, scaled by k)."
        ));
        l(&format!(
            "fix m6 all property/global cohesionEnergyDensity peratomtypepair 2 {:e} {:e} {:e} {:e}",
            ced.0, ced.1, ced.1, ced.1
        ));
    }
    l(&format!(
        "pair_style  gran model hertz tangential history{coh_pp}{roll_kw}"
    ));
    l("pair_coeff  * *");
    l(&format!("timestep    {dt:e}"));
    l("fix gravi all gravity 9.81 vector 0.0 0.0 -1.0");
    l("");
    l("# walls: the hopper, the metering box and the fluted wheel (metres)");
    for name in ["hopper", "metering_box", "wheel"] {
        l(&format!(
            "fix {name} all mesh/surface file meshes/{name}.stl type 2 curvature_tolerant yes"
        ));
    }
    l(&format!(
        "fix walls all wall/gran model hertz tangential history{coh_pw}{roll_kw} mesh n_meshes 3 meshes hopper metering_box wheel"
    ));
    l("fix integr all nve/sphere");
    l("");
    l("variable vmag atom sqrt(vx*vx+vy*vy+vz*vz)");
    l("compute  vmean all reduce ave v_vmag");
    l("variable vm equal c_vmean");
    l("variable nat equal count(all)");
    l("variable mnow equal mass(all)");
    l("thermo_style custom step atoms c_vmean");
    l("thermo      ${EVERY}");
    l("thermo_modify lost ignore norm no");
    l("run 0");
    l("variable M0 equal ${mnow}");
    l("print \"INSERTED_KG ${M0} ATOMS ${nat}\"");
    l("variable dis equal ${M0}-mass(all)");
    l("variable st equal step");
    l("");
    l("if \"${SMOKE} == 1\" then \"jump SELF smoke\"");
    l("");
    l("# settle: blocks of one sample until the mean speed is below SETTLE_SPEED (between the");
    l("# minimum and the maximum number of blocks), as rigd does");
    l("variable b loop ${SETTLE_MAX_BLOCKS}");
    l("label settle");
    l("run ${EVERY}");
    l("if \"${b} >= ${SETTLE_MIN_BLOCKS} && ${vm} < ${SETTLE_SPEED}\" then \"jump SELF settled\"");
    l("next b");
    l("jump SELF settle");
    l("label settled");
    l("variable S0 equal ${st}");
    l("print \"METERING_START ${S0}\"");
    l("jump SELF motion");
    l("label motion_done");
    l(&format!("variable t equal (step-${{S0}})*{dt:e}"));
    l("fix out all print ${EVERY} \"${st} ${t} ${dis} ${nat} ${vm}\" file ${OUT}/discharge.txt screen no title \"step t_s discharged_kg atoms mean_speed_m_per_s\"");
    l("if \"${DUMPS} == 1\" then \"dump dpart all custom ${DUMP_EVERY} ${OUT}/post/particles_*.liggghts id type x y z vx vy vz radius\" \"dump dmesh all mesh/stl ${DUMP_EVERY} ${OUT}/post/mesh_*.stl\"");
    l("run ${METER_STEPS}");
    l("# the last sample (the run need not end on a multiple of EVERY)");
    l("print \"METERING_END ${st} ${t} ${dis} ${nat} ${vm}\"");
    l("jump SELF end");
    l("");
    l("label smoke");
    l("variable S0 equal ${st}");
    l("jump SELF motion");
    l("label smoke_motion_done");
    l("fix out all print 100 \"${st} ${dis} ${nat} ${vm}\" file ${OUT}/smoke.txt screen no title \"step discharged_kg atoms mean_speed_m_per_s\"");
    l("run ${SMOKE_STEPS}");
    l("print \"SMOKE_END ${st} ${dis}\"");
    l("jump SELF end");
    l("");
    l("# the motion, from zero displacement and the wheel's rest angle: the vibration first, then the");
    l("# wheel's rotation about its axis (which moves with the vibration: LIGGGHTS superposes them so)");
    l("label motion");
    let ex = q.excitation;
    if ex.vibrates() {
        let d = ex.unit_direction().unwrap_or([0.0, 0.0, 1.0]);
        let a = 1e-3 * ex.amplitude_mm;
        let period = 1.0 / ex.frequency_hz;
        for name in ["hopper", "metering_box", "wheel"] {
            l(&format!(
                "fix shake_{name} all move/mesh mesh {name} wiggle amplitude {:e} {:e} {:e} period {period:e}",
                a * d[0],
                a * d[1],
                a * d[2]
            ));
        }
    }
    if q.metering_rpm > 0.0 {
        l(&format!(
            "fix turn_wheel all move/mesh mesh wheel rotate origin 0.0 0.0 {:e} axis 0.0 1.0 0.0 period {:e}",
            g.axis_z_m(),
            60.0 / q.metering_rpm
        ));
    }
    l("if \"${SMOKE} == 1\" then \"jump SELF smoke_motion_done\" else \"jump SELF motion_done\"");
    l("");
    l("label end");
    let manifest = DeckManifest {
        format: DECK_FORMAT.into(),
        cache_key: key.to_string(),
        treatment: q.treatment.clone(),
        written_by: engine_version(),
        excitation: q.excitation,
        metering_rpm: q.metering_rpm,
        duration_s: metering_steps as f64 * dt,
        time_step_s: dt,
        sample_every_steps: every,
        metering_steps,
        settle_min_blocks: settle_min,
        settle_max_blocks: settle_max,
        settle_speed_m_per_s: q.settle_speed_m_per_s,
        smoke_steps: SMOKE_STEPS,
        particles,
        particle_mass_kg: s.particle_mass_kg,
        inserted_mass_g: 1e3 * particles as f64 * s.particle_mass_kg,
        scaling: *s,
        rate_bin_s: q.rate_bin_s,
        rolling_friction: rolling.into(),
        cohesion: cohesive.then_some(opts.cohesion),
        cohesion_energy_density_j_per_m3: ced,
        meshes: ["hopper", "metering_box", "wheel"]
            .iter()
            .map(|n| format!("meshes/{n}.stl"))
            .collect(),
    };
    Ok((t, manifest))
}

/// Read a deck's manifest (`DIR/twin.json`).
pub fn read_manifest(dir: &Path) -> Result<DeckManifest, TwinError> {
    let p = dir.join("twin.json");
    let text = std::fs::read_to_string(&p).map_err(|e| {
        TwinError::new(
            TwinErrorKind::BadOutput,
            format!(
                "twin: {} is not a deck written by rigd twin export ({}: {e})",
                dir.display(),
                p.display()
            ),
        )
    })?;
    let m: DeckManifest = serde_json::from_str(&text).map_err(|e| {
        TwinError::new(
            TwinErrorKind::BadOutput,
            format!("twin: {}: {e}", p.display()),
        )
    })?;
    if m.format != DECK_FORMAT {
        return Err(TwinError::new(
            TwinErrorKind::BadOutput,
            format!(
                "twin: {}: format {:?}, expected {DECK_FORMAT:?}",
                p.display(),
                m.format
            ),
        ));
    }
    for f in m
        .meshes
        .iter()
        .map(String::as_str)
        .chain(["in.twin", "particles.data"])
    {
        if !dir.join(f).is_file() {
            return Err(TwinError::new(
                TwinErrorKind::BadOutput,
                format!("twin: deck {} lacks {f}", dir.display()),
            ));
        }
    }
    Ok(m)
}

/// Where `program` is in the folders of a PATH-style list.
fn which_in(path: &std::ffi::OsStr, program: &str) -> Option<PathBuf> {
    std::env::split_paths(path)
        .map(|d| d.join(program))
        .find(|p| p.is_file())
}

/// The programs a run on `ranks` ranks needs, looked up in `path` (a PATH-style list; the
/// process's PATH in [`run_deck`]): `liggghts`, and `mpirun` for more than one rank. A missing
/// one is a [`TwinErrorKind::MissingTool`] error saying what to install.
pub fn find_tools(
    path: &std::ffi::OsStr,
    ranks: usize,
) -> Result<(PathBuf, Option<PathBuf>), TwinError> {
    let missing = |what: &str| {
        TwinError::new(
            TwinErrorKind::MissingTool,
            format!(
                "twin: {what} not found on PATH: install it with apt-get install liggghts openmpi-bin"
            ),
        )
    };
    if ranks == 0 {
        return Err(TwinError::new(
            TwinErrorKind::InvalidCase,
            "twin: --mpi needs at least 1 rank",
        ));
    }
    let liggghts = which_in(path, "liggghts").ok_or_else(|| missing("liggghts"))?;
    let mpirun = if ranks > 1 {
        Some(which_in(path, "mpirun").ok_or_else(|| missing("mpirun"))?)
    } else {
        None
    };
    Ok((liggghts, mpirun))
}

fn is_root() -> bool {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("Uid:"))
                .and_then(|l| l.split_whitespace().nth(2).map(|u| u == "0"))
        })
        .unwrap_or(false)
}

/// How to run a deck.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LiggghtsRun {
    /// MPI ranks (1: plain `liggghts`, no mpirun).
    pub ranks: usize,
    /// Write particle and mesh dumps.
    pub dumps: bool,
}

/// The folder a run writes into: `DIR/out` (or `DIR/smoke`), emptied first.
fn fresh_out(dir: &Path, name: &str) -> Result<PathBuf, TwinError> {
    let out = dir.join(name);
    if out.exists() {
        std::fs::remove_dir_all(&out).map_err(|e| io_err(&out, e))?;
    }
    std::fs::create_dir_all(out.join("post")).map_err(|e| io_err(&out, e))?;
    Ok(out)
}

/// Run LIGGGHTS in `dir` with `vars`; returns the log path and the wall time.
fn launch(
    dir: &Path,
    out: &str,
    run: &LiggghtsRun,
    vars: &[(&str, String)],
    cancel: Option<&AtomicBool>,
) -> Result<(PathBuf, f64), TwinError> {
    let path = std::env::var_os("PATH").unwrap_or_default();
    let (liggghts, mpirun) = find_tools(&path, run.ranks)?;
    let mut cmd = if let Some(mpirun) = mpirun {
        let mut c = Command::new(mpirun);
        c.args(["-np", &run.ranks.to_string(), "--bind-to", "core"])
            .arg(&liggghts);
        c.env("OMPI_MCA_btl", "self,vader")
            .env("OMPI_MCA_btl_vader_single_copy_mechanism", "none");
        if is_root() {
            c.env("OMPI_ALLOW_RUN_AS_ROOT", "1")
                .env("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1");
        }
        c
    } else {
        Command::new(liggghts)
    };
    let log = dir.join(out).join("log.liggghts");
    cmd.current_dir(dir)
        .args(["-in", "in.twin", "-log"])
        .arg(format!("{out}/log.liggghts"))
        .args(["-screen", "/dev/null", "-var", "OUT", out]);
    for (k, v) in vars {
        cmd.args(["-var", k, v]);
    }
    cmd.stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    let t0 = Instant::now();
    let mut child = cmd.spawn().map_err(|e| {
        TwinError::new(
            TwinErrorKind::MissingTool,
            format!("twin: cannot start LIGGGHTS: {e}: install it with apt-get install liggghts openmpi-bin"),
        )
    })?;
    let status = loop {
        if let Some(st) = child.try_wait().map_err(|e| io_err(dir, e))? {
            break st;
        }
        if cancel.is_some_and(|c| c.load(Ordering::Relaxed)) {
            let _ = child.kill();
            let _ = child.wait();
            return Err(TwinError::new(
                TwinErrorKind::Cancelled,
                format!("twin: LIGGGHTS run in {} cancelled", dir.display()),
            ));
        }
        std::thread::sleep(Duration::from_millis(100));
    };
    let wall_s = t0.elapsed().as_secs_f64();
    let mut stderr = String::new();
    if let Some(mut e) = child.stderr.take() {
        use std::io::Read as _;
        let _ = e.read_to_string(&mut stderr);
    }
    if !status.success() {
        let log_text = std::fs::read_to_string(&log).unwrap_or_default();
        let telling = |l: &&str| {
            let t = l.trim();
            !t.is_empty() && !t.chars().all(|c| c == '-')
        };
        let why = log_text
            .lines()
            .find(|l| l.contains("ERROR"))
            .or_else(|| stderr.lines().find(|l| l.contains("ERROR")))
            .or_else(|| log_text.lines().rev().find(telling))
            .or_else(|| stderr.lines().rev().find(telling))
            .unwrap_or("no message")
            .trim()
            .to_string();
        return Err(TwinError::new(
            TwinErrorKind::ToolFailed,
            format!(
                "twin: LIGGGHTS in {} failed ({status}): {why} (log: {})",
                dir.display(),
                log.display()
            ),
        ));
    }
    Ok((log, wall_s))
}

fn bad(m: String) -> TwinError {
    TwinError::new(TwinErrorKind::BadOutput, m)
}

/// The LIGGGHTS version line of a log ("LIGGGHTS (Version LIGGGHTS-PUBLIC 3.8.0, …)").
fn version_of(log: &str) -> String {
    log.lines()
        .find(|l| l.starts_with("LIGGGHTS"))
        .map(|l| l.trim().to_string())
        .unwrap_or_else(|| "LIGGGHTS (version not in log)".into())
}

/// The numbers after `tag` at the start of a log line.
fn tagged(log: &str, tag: &str) -> Option<Vec<f64>> {
    log.lines().find_map(|l| l.strip_prefix(tag)).map(|rest| {
        rest.split_whitespace()
            .filter_map(|w| w.parse::<f64>().ok())
            .collect()
    })
}

/// Rows of a whitespace table written by `fix print` (title line skipped), each with `cols`
/// finite numbers; a malformed line names the file and line.
fn table(path: &Path, cols: usize) -> Result<Vec<Vec<f64>>, TwinError> {
    let text = std::fs::read_to_string(path).map_err(|e| {
        bad(format!(
            "twin: LIGGGHTS output {} missing: {e}",
            path.display()
        ))
    })?;
    let mut rows = Vec::new();
    for (k, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || k == 0 && !line.starts_with(|c: char| c.is_ascii_digit()) {
            continue;
        }
        let v: Vec<f64> = line
            .split_whitespace()
            .map(|w| w.parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|_| {
                bad(format!(
                    "twin: {}:{}: not a row of numbers: {line:?}",
                    path.display(),
                    k + 1
                ))
            })?;
        if v.len() != cols || v.iter().any(|x| !x.is_finite()) {
            return Err(bad(format!(
                "twin: {}:{}: expected {cols} finite numbers, got {line:?} (truncated?)",
                path.display(),
                k + 1
            )));
        }
        rows.push(v);
    }
    Ok(rows)
}

/// Run the deck in `dir` (written by [`export_deck`]) and read its output into a prediction.
/// Missing or truncated output is a [`TwinErrorKind::BadOutput`] error.
pub fn run_deck(
    dir: &Path,
    run: &LiggghtsRun,
    cancel: Option<&AtomicBool>,
) -> Result<Prediction, TwinError> {
    read_manifest(dir)?;
    fresh_out(dir, "out")?;
    let (_, wall_s) = launch(
        dir,
        "out",
        run,
        &[("DUMPS", if run.dumps { "1" } else { "0" }.into())],
        cancel,
    )?;
    read_run(dir, run.ranks, wall_s)
}

/// Read the output of a finished run of the deck in `dir` (`DIR/out`: the log and
/// `discharge.txt`) into a prediction; `ranks` and `wall_s` are recorded as given.
pub fn read_run(dir: &Path, ranks: usize, wall_s: f64) -> Result<Prediction, TwinError> {
    let m = read_manifest(dir)?;
    let log_path = dir.join("out").join("log.liggghts");
    let log = std::fs::read_to_string(&log_path)
        .map_err(|e| bad(format!("twin: LIGGGHTS log {}: {e}", log_path.display())))?;
    let ins = tagged(&log, "INSERTED_KG ")
        .filter(|v| v.len() == 2)
        .ok_or_else(|| bad(format!("twin: {}: no INSERTED_KG line", log_path.display())))?;
    let start = tagged(&log, "METERING_START ")
        .and_then(|v| v.first().copied())
        .ok_or_else(|| {
            bad(format!(
                "twin: {}: no METERING_START line",
                log_path.display()
            ))
        })?;
    let end = tagged(&log, "METERING_END ")
        .filter(|v| v.len() == 5)
        .ok_or_else(|| {
            bad(format!(
                "twin: {}: the metering run did not finish (no METERING_END line)",
                log_path.display()
            ))
        })?;
    let rows = table(&dir.join("out").join("discharge.txt"), 5)?;
    let mut mass_curve = vec![MassPoint {
        t_s: 0.0,
        discharged_g: 0.0,
    }];
    for r in rows.iter().chain(std::iter::once(&end)) {
        if r[0] <= start || mass_curve.last().is_some_and(|m| r[1] <= m.t_s) {
            continue;
        }
        mass_curve.push(MassPoint {
            t_s: r[1],
            discharged_g: 1e3 * r[2],
        });
    }
    let last_step = end[0];
    let steps_done = (last_step - start).round() as u64;
    if steps_done != m.metering_steps {
        return Err(bad(format!(
            "twin: {}: the metering run ended at step {} of {} (truncated)",
            dir.display(),
            steps_done,
            m.metering_steps
        )));
    }
    let expected_rows = m.metering_steps / m.sample_every_steps;
    if (rows.iter().filter(|r| r[0] > start).count() as u64) < expected_rows {
        return Err(bad(format!(
            "twin: {}: discharge.txt has fewer than the {expected_rows} samples of the run (truncated)",
            dir.join("out").join("discharge.txt").display()
        )));
    }
    let predicted = mass_curve.last().map_or(0.0, |p| p.discharged_g);
    let inserted_g = 1e3 * ins[0];
    Ok(Prediction {
        engine: Engine::Liggghts,
        engine_version: version_of(&log),
        cache_key: m.cache_key.clone(),
        treatment: m.treatment.clone(),
        excitation: m.excitation,
        metering_rpm: m.metering_rpm,
        duration_s: m.metering_steps as f64 * m.time_step_s,
        predicted_mass_g: predicted,
        rate_curve: rate_curve(&mass_curve, m.rate_bin_s),
        mass_curve,
        inserted_mass_g: inserted_g,
        retained_mass_g: inserted_g - predicted,
        scaling: m.scaling,
        particles: ins[1].round() as usize,
        steps: last_step.round() as u64,
        settle_s: start * m.time_step_s,
        wall_s,
        threads: ranks,
    })
}

/// Run the deck's smoke case ([`SMOKE_STEPS`] steps with the walls moving) and report what
/// LIGGGHTS read back.
pub fn smoke_deck(dir: &Path, run: &LiggghtsRun) -> Result<SmokeReport, TwinError> {
    read_manifest(dir)?;
    fresh_out(dir, "smoke")?;
    let (_, wall_s) = launch(dir, "smoke", run, &[("SMOKE", "1".into())], None)?;
    read_smoke(dir, run.ranks, wall_s)
}

/// Read the output of a finished smoke run (`DIR/smoke/log.liggghts`).
pub fn read_smoke(dir: &Path, ranks: usize, wall_s: f64) -> Result<SmokeReport, TwinError> {
    let m = read_manifest(dir)?;
    let log_path = dir.join("smoke").join("log.liggghts");
    let log = std::fs::read_to_string(&log_path)
        .map_err(|e| bad(format!("twin: LIGGGHTS log {}: {e}", log_path.display())))?;
    let ins = tagged(&log, "INSERTED_KG ")
        .filter(|v| v.len() == 2)
        .ok_or_else(|| bad(format!("twin: {}: no INSERTED_KG line", log_path.display())))?;
    let end = tagged(&log, "SMOKE_END ")
        .filter(|v| v.len() == 2)
        .ok_or_else(|| {
            bad(format!(
                "twin: {}: the smoke run did not finish (no SMOKE_END line)",
                log_path.display()
            ))
        })?;
    Ok(SmokeReport {
        inserted_mass_g: 1e3 * ins[0],
        deck_inserted_mass_g: m.inserted_mass_g,
        particles: ins[1].round() as usize,
        discharged_mass_g: 1e3 * end[1],
        steps: end[0].round() as u64,
        ranks,
        engine_version: version_of(&log),
        wall_s,
    })
}
