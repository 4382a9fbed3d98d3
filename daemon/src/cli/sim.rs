//! `rigd sim`: the DEM digital twin from the command line (`bench` against the LIGGGHTS peer
//! case, `run` for a scenario with VTK/CSV output and a progress bar, `beverloo` for the
//! bin-discharge check, `repose` and `sliding` for the study's two calibration tests).
//!
//! Materials and contact coefficients come from rig-config's `[twin]` section
//! ([`rig_config::twin::TwinConfig`]): the study's values unless `--rig-config RIG.toml` gives
//! others.

use std::path::PathBuf;

use super::CliError;
use rig_config::twin::TwinConfig;
use sim_twin::study::{self, Factory, HopperSpec, Output, Region};
use sim_twin::{Interaction, LeavePolicy, MaterialTable, SimConfig, Simulation, TimeStep, Wall};

/// Arguments of `rigd sim`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The rig file whose `[twin]` section overrides the study's materials and contact
    /// coefficients (any key left out keeps the study's value).
    #[arg(long, global = true, value_name = "RIG.toml")]
    pub rig_config: Option<PathBuf>,
    /// Deprecated spelling of --rig-config.
    #[arg(long, global = true, hide = true, value_name = "RIG.toml")]
    pub config: Option<PathBuf>,
    /// What to do.
    #[command(subcommand)]
    pub command: SimCommand,
}

/// The `rigd sim` subcommands.
#[derive(Debug, clap::Subcommand)]
pub enum SimCommand {
    /// Time the engine on the LIGGGHTS peer case (settled bed from a LAMMPS data file).
    Bench(BenchArgs),
    /// Run a scenario and write VTK snapshots and a CSV of the monitored signals.
    Run(RunArgs),
    /// Discharge a flat-bottomed bin through circular orifices; measured flow vs Beverloo.
    Beverloo(BeverlooArgs),
    /// The study's angle-of-repose test (particles poured onto a plate).
    Repose(ReposeArgs),
    /// The study's sliding-plate test (plate tilted about its hinge; critical angle).
    Sliding(SlidingArgs),
}

/// Arguments of `rigd sim beverloo`.
#[derive(Debug, clap::Args)]
pub struct BeverlooArgs {
    /// Orifice diameters in particle diameters (D/d), comma-separated.
    #[arg(long, value_delimiter = ',', default_values_t = vec![6.0, 8.0, 10.0])]
    pub orifice_d: Vec<f64>,
    /// The small CI-sized case (12 d bin, ~1 500 particles) instead of the full one.
    #[arg(long)]
    pub small: bool,
    /// Particle diameter, m.
    #[arg(long, default_value_t = 4e-3)]
    pub particle_diameter_m: f64,
    /// Particle shear modulus, Pa (scaled case; urea is 2.8e7).
    #[arg(long)]
    pub shear_modulus_pa: Option<f64>,
    /// Particle–particle rolling friction (default 0: spheres, for which Beverloo's C and k
    /// hold; with `--config` the file's value).
    #[arg(long)]
    pub mu_r: Option<f64>,
    /// Beverloo C.
    #[arg(long, default_value_t = 0.58)]
    pub c: f64,
    /// Beverloo k.
    #[arg(long, default_value_t = 1.5)]
    pub k: f64,
    /// Worker threads.
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
}

/// Arguments of `rigd sim repose`.
#[derive(Debug, clap::Args)]
pub struct ReposeArgs {
    /// Particles poured (the study: 1000).
    #[arg(long, default_value_t = 1000)]
    pub particles: usize,
    /// Particle shear modulus, Pa (default: the config's, the study's 2.8e7).
    #[arg(long)]
    pub shear_modulus_pa: Option<f64>,
    /// Urea–urea static friction (default: the config's, calibrated 0.30).
    #[arg(long)]
    pub mu_s: Option<f64>,
    /// Urea–urea rolling friction (default: the config's, calibrated 0.49).
    #[arg(long)]
    pub mu_r: Option<f64>,
    /// Urea–urea restitution (default: the config's, calibrated 0.39).
    #[arg(long)]
    pub restitution: Option<f64>,
    /// Worker threads.
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
}

/// Arguments of `rigd sim sliding`.
#[derive(Debug, clap::Args)]
pub struct SlidingArgs {
    /// Particles generated (the study: 50).
    #[arg(long, default_value_t = 50)]
    pub particles: usize,
    /// Generation rate, particles/s (the study: 10).
    #[arg(long, default_value_t = 10.0)]
    pub rate_per_s: f64,
    /// Tilt start, s (the study: 5).
    #[arg(long, default_value_t = 5.0)]
    pub tilt_start_s: f64,
    /// Tilt rate, rad/s (the study: 1).
    #[arg(long, default_value_t = 1.0)]
    pub tilt_rad_per_s: f64,
    /// Particle shear modulus, Pa (default: the config's, the study's 2.8e7).
    #[arg(long)]
    pub shear_modulus_pa: Option<f64>,
    /// Urea–PP static friction (default: the config's, calibrated 0.57).
    #[arg(long)]
    pub wall_mu_s: Option<f64>,
    /// Urea–PP rolling friction (default: the config's, calibrated 0.21).
    #[arg(long)]
    pub wall_mu_r: Option<f64>,
    /// Urea–PP restitution (default: the config's, calibrated 0.24).
    #[arg(long)]
    pub wall_restitution: Option<f64>,
    /// Worker threads.
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
}

/// Arguments of `rigd sim bench`.
#[derive(Debug, clap::Args)]
pub struct BenchArgs {
    /// Worker threads.
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
    /// The settled bed (LAMMPS data file written by the peer case's in.settle).
    #[arg(long)]
    pub bed: PathBuf,
    /// Untimed steps first.
    #[arg(long, default_value_t = 1000)]
    pub relax: u64,
    /// Timed steps of the static bed.
    #[arg(long, default_value_t = 5000)]
    pub steps: u64,
    /// Timed steps of the column collapse (+x wall moved from L to 3L).
    #[arg(long, default_value_t = 5000)]
    pub flow: u64,
}

/// Scenarios of `rigd sim run`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Scenario {
    /// The study's hopper (300 × 200 × 250 mm, 50 mm outlet, fluted wheel), filled by a factory.
    Hopper,
    /// A flat-bottomed bin with a circular orifice (Beverloo check), filled by a factory.
    Bin,
}

/// Arguments of `rigd sim run`.
#[derive(Debug, clap::Args)]
pub struct RunArgs {
    /// Which scenario.
    #[arg(long, value_enum, default_value_t = Scenario::Bin)]
    pub scenario: Scenario,
    /// Simulated time, s.
    #[arg(long, default_value_t = 0.2)]
    pub time_s: f64,
    /// Mass the factory creates, kg (the study: 0.95).
    #[arg(long, default_value_t = 0.01)]
    pub mass_kg: f64,
    /// Factory rate, kg/s (the study: 1.9).
    #[arg(long, default_value_t = 1.9)]
    pub rate_kg_per_s: f64,
    /// Orifice diameter of the bin scenario, m.
    #[arg(long, default_value_t = 0.012)]
    pub orifice_m: f64,
    /// Vibration frequency of the hopper, Hz (0: none).
    #[arg(long, default_value_t = 58.33)]
    pub frequency_hz: f64,
    /// Vibration amplitude (peak) of the hopper, mm.
    #[arg(long, default_value_t = 1.2, value_name = "MM")]
    pub amplitude_mm: f64,
    /// Deprecated: the amplitude in metres (use --amplitude-mm).
    #[arg(long, hide = true, value_name = "M")]
    pub amplitude_m: Option<f64>,
    /// Output folder (VTK snapshots, signals.csv).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// VTK snapshot every this many steps (0: none).
    #[arg(long, default_value_t = 0)]
    pub vtk_every: u64,
    /// Signal sample every this many steps.
    #[arg(long, default_value_t = 500)]
    pub sample_every: u64,
    /// Worker threads.
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
    /// Seed of the factory.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

/// Run `rigd sim`.
pub fn run(args: Args) -> Result<(), CliError> {
    let twin = match super::rig_config_path(&args.rig_config, &args.config) {
        Some(path) => Some(TwinConfig::load(&path).map_err(CliError::new)?),
        None => None,
    };
    let cfg = twin.unwrap_or_default();
    match args.command {
        SimCommand::Bench(a) => bench(a),
        SimCommand::Run(a) => run_scenario(a, &cfg),
        SimCommand::Beverloo(a) => beverloo(a, twin.as_ref()),
        SimCommand::Repose(a) => repose(a, &cfg),
        SimCommand::Sliding(a) => sliding(a, &cfg),
    }
}

/// A value from the command line, else the config's (the simulation checks it either way).
fn pick(flag: Option<f64>, from_config: f64) -> f64 {
    flag.unwrap_or(from_config)
}

fn beverloo(a: BeverlooArgs, twin: Option<&TwinConfig>) -> Result<(), CliError> {
    use sim_twin::validate::{bin_discharge, BinDischargeSpec};
    let mut spec = if a.small {
        BinDischargeSpec::ci()
    } else {
        BinDischargeSpec::default()
    };
    if let Some(t) = twin {
        spec.particle_particle = Interaction::from(t.particle_particle);
        spec.particle_wall = Interaction::from(t.particle_wall);
    }
    spec.particle_diameter_m = a.particle_diameter_m;
    spec.beverloo_c = a.c;
    spec.beverloo_k = a.k;
    if let Some(g) = a.shear_modulus_pa {
        spec.shear_modulus_pa = g;
    }
    if let Some(m) = a.mu_r {
        spec.particle_particle.rolling_friction = m;
    }
    if a.orifice_d.is_empty() {
        return Err(CliError::new("--orifice-d needs at least one D/d"));
    }
    let pool = pool(a.threads)?;
    println!(
        "# rigd sim beverloo: d {} m, bin {} d, fill {} d, G {} Pa, C {} k {}, flow fitted {:.0}-{:.0} % discharged",
        spec.particle_diameter_m,
        spec.bin_width_d,
        spec.fill_height_d,
        spec.shear_modulus_pa,
        spec.beverloo_c,
        spec.beverloo_k,
        100.0 * spec.fit_fractions.0,
        100.0 * spec.fit_fractions.1
    );
    let mut worst: f64 = 0.0;
    for &k in &a.orifice_d {
        let r = pool
            .install(|| bin_discharge(&spec, k * spec.particle_diameter_m))
            .map_err(CliError::new)?;
        worst = worst.max((r.ratio() - 1.0).abs());
        println!(
            "D_over_d={:.2} D_m={:.4} particles={} bulk_density_kg_per_m3={:.1} measured_kg_per_s={:.5} beverloo_kg_per_s={:.5} ratio={:.3}",
            r.orifice_over_d,
            r.orifice_m,
            r.particles,
            r.bulk_density_kg_per_m3,
            r.measured_kg_per_s,
            r.beverloo_kg_per_s,
            r.ratio()
        );
    }
    println!(
        "# largest deviation from Beverloo {:.1} % ({} the 15 % of issue 5)",
        100.0 * worst,
        if worst <= 0.15 { "within" } else { "outside" }
    );
    Ok(())
}

fn repose(a: ReposeArgs, cfg: &TwinConfig) -> Result<(), CliError> {
    use sim_twin::calibration::{angle_of_repose, ReposeSpec};
    let mut spec = ReposeSpec {
        particles: a.particles,
        ..ReposeSpec::from_twin(cfg)
    };
    spec.model.shear_modulus_pa = pick(a.shear_modulus_pa, spec.model.shear_modulus_pa);
    let pp = &mut spec.model.particle_particle;
    pp.static_friction = pick(a.mu_s, pp.static_friction);
    pp.rolling_friction = pick(a.mu_r, pp.rolling_friction);
    pp.restitution = pick(a.restitution, pp.restitution);
    let pool = pool(a.threads)?;
    let bar = spinner(format!(
        "pouring {} particles, then letting the pile come to rest (at most {} s simulated)",
        spec.particles, spec.max_time_s
    ));
    let r = pool.install(|| angle_of_repose(&spec));
    bar.finish_and_clear();
    let r = r.map_err(CliError::new)?;
    println!(
        "# rigd sim repose: {} particles, G {} Pa, urea-urea e {} mu_s {} mu_r {}; pile at rest after {:.3} s ({} steps)",
        r.particles,
        spec.model.shear_modulus_pa,
        spec.model.particle_particle.restitution,
        spec.model.particle_particle.static_friction,
        spec.model.particle_particle.rolling_friction,
        r.time_s,
        r.steps
    );
    println!("pile_height_m={:.5}", r.height_m);
    println!("pile_radius_m={:.5}", r.radius_m);
    println!("angle_of_repose_deg={:.2}", r.angle_deg);
    println!(
        "angle_of_repose_radial_profile_deg={:.2}",
        r.radial_angle_deg
    );
    println!("# the study: EDEM 33.80 deg, physical 33.23 deg");
    println!("{}", repose_verdict(r.angle_deg));
    Ok(())
}

/// The study's EDEM angle of repose, degrees, and the band the twin's full-size pile is held
/// to (docs/dem.md's validation table).
pub const STUDY_REPOSE_DEG: f64 = 33.80;
/// Half-width of that band, degrees.
pub const REPOSE_BAND_DEG: f64 = 4.0;

/// Whether an angle of repose agrees with the study's within the band, in one line.
fn repose_verdict(angle_deg: f64) -> String {
    let off = angle_deg - STUDY_REPOSE_DEG;
    let agrees = off.abs() <= REPOSE_BAND_DEG;
    format!(
        "# {}: {angle_deg:.2} deg is {:.2} deg {} the study's {STUDY_REPOSE_DEG:.2} deg ({} the ±{REPOSE_BAND_DEG:.0} deg band)",
        if agrees { "agrees" } else { "DISAGREES" },
        off.abs(),
        if off >= 0.0 { "above" } else { "below" },
        if agrees { "within" } else { "outside" }
    )
}

/// A spinner on standard error with the elapsed time, for a computation without steps to count.
fn spinner(message: String) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new_spinner();
    if let Ok(style) =
        indicatif::ProgressStyle::with_template("{spinner} [{elapsed_precise}] {msg}")
    {
        bar.set_style(style);
    }
    bar.set_message(message);
    bar.enable_steady_tick(std::time::Duration::from_millis(200));
    bar
}

fn sliding(a: SlidingArgs, cfg: &TwinConfig) -> Result<(), CliError> {
    use sim_twin::calibration::{sliding_angle, SlidingSpec};
    let mut spec = SlidingSpec {
        particles: a.particles,
        rate_per_s: a.rate_per_s,
        tilt_start_s: a.tilt_start_s,
        tilt_rad_per_s: a.tilt_rad_per_s,
        ..SlidingSpec::from_twin(cfg)
    };
    spec.model.shear_modulus_pa = pick(a.shear_modulus_pa, spec.model.shear_modulus_pa);
    let pw = &mut spec.model.particle_wall;
    pw.static_friction = pick(a.wall_mu_s, pw.static_friction);
    pw.rolling_friction = pick(a.wall_mu_r, pw.rolling_friction);
    pw.restitution = pick(a.wall_restitution, pw.restitution);
    let pool = pool(a.threads)?;
    let r = pool
        .install(|| sliding_angle(&spec))
        .map_err(CliError::new)?;
    println!(
        "# rigd sim sliding: {} particles at {}/s, tilt {} rad/s from {} s, urea-PP e {} mu_s {} mu_r {}; onset at {:.4} s ({} steps)",
        r.particles,
        a.rate_per_s,
        a.tilt_rad_per_s,
        a.tilt_start_s,
        spec.model.particle_wall.restitution,
        spec.model.particle_wall.static_friction,
        spec.model.particle_wall.rolling_friction,
        r.time_s,
        r.steps
    );
    println!("sliding_angle_deg={:.2}", r.angle_deg);
    println!("# the study: EDEM 15.93 deg, physical 15.32 deg");
    Ok(())
}

fn pool(threads: usize) -> Result<rayon::ThreadPool, CliError> {
    if threads == 0 {
        return Err(CliError::new("--threads must be at least 1"));
    }
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| CliError::new(format!("thread pool: {e}")))
}

fn bench(a: BenchArgs) -> Result<(), CliError> {
    let data = sim_twin::io::read_lammps_data(&a.bed).map_err(CliError::new)?;
    let pool = pool(a.threads)?;
    let (f, c) = pool.install(|| -> Result<_, CliError> {
        let mut sim = sim_twin::bench::peer_simulation(&data).map_err(CliError::new)?;
        let f = sim_twin::bench::run_peer_phases(&mut sim, a.relax, a.steps, a.flow)
            .map_err(CliError::new)?;
        Ok((f, sim.counters()))
    })?;
    let t = a.threads;
    println!(
        "# rigd sim bench: N={} threads={t} relax={} static={} flow={} steps, dt 3.76e-6 s",
        f.n, a.relax, a.steps, a.flow
    );
    println!(
        "# contacts/particle {:.3}, rebuilds static/flow {}/{}, bytes/particle {:.0}",
        f.contacts_per_particle, f.rebuilds.0, f.rebuilds.1, f.bytes_per_particle
    );
    println!(
        "# time in step: force {:.1} %, rebuild {:.1} %",
        100.0 * c.force_s / c.step_s.max(1e-12),
        100.0 * c.rebuild_s / c.step_s.max(1e-12)
    );
    println!(
        "rigd_pts_per_s_{t}thread_N{}={:.4e}",
        f.n, f.static_pts_per_s
    );
    println!(
        "rigd_pts_per_s_{t}thread_N{}_flow={:.4e}",
        f.n, f.flow_pts_per_s
    );
    Ok(())
}

fn run_scenario(a: RunArgs, twin: &TwinConfig) -> Result<(), CliError> {
    let amplitude_m = match a.amplitude_m {
        Some(m) => {
            super::deprecated("--amplitude-m", "--amplitude-mm (in mm)");
            m
        }
        None => a.amplitude_mm / 1000.0,
    };
    if !(a.time_s > 0.0 && a.time_s.is_finite()) {
        return Err(CliError::new(format!(
            "--time-s must be positive, got {}",
            a.time_s
        )));
    }
    let r = twin.particle_radius_m;
    let mats = MaterialTable::from_twin(twin).map_err(CliError::new)?;
    // the simulation starts empty (factory), so the step is fixed from the config's particles
    let urea = sim_twin::Material::from_twin("particle", &twin.particle);
    let dt_s = twin.rayleigh_fraction * sim_twin::material::rayleigh_time_step_s(r, &urea);
    let (walls, domain_lo, domain_hi, fill, regions) = match a.scenario {
        Scenario::Hopper => {
            let spec = HopperSpec {
                vibration: (a.frequency_hz > 0.0).then_some((
                    a.frequency_hz,
                    amplitude_m,
                    [0.0, 0.0, 1.0],
                )),
                ..HopperSpec::default()
            };
            let walls = study::hopper_walls(&spec, 1).map_err(CliError::new)?;
            let (hx, hy) = (0.5 * spec.length_m, 0.5 * spec.width_m);
            let fill = Region {
                lo: [-hx + 0.01, -hy + 0.01, 0.15],
                hi: [hx - 0.01, hy - 0.01, 0.24],
            };
            let regions = vec![
                (
                    "hopper".to_string(),
                    Region {
                        lo: [-hx, -hy, 0.0],
                        hi: [hx, hy, spec.height_m],
                    },
                ),
                (
                    "outlet".to_string(),
                    Region {
                        lo: [-0.025, -0.025, -0.01],
                        hi: [0.025, 0.025, 0.02],
                    },
                ),
            ];
            (
                walls,
                [-hx - 0.01, -hy - 0.01, -0.12],
                [hx + 0.01, hy + 0.01, 0.3],
                fill,
                regions,
            )
        }
        Scenario::Bin => {
            let (l, h) = (0.06, 0.08);
            let floor = study::floor_with_outlet(l, l, a.orifice_m, 48).map_err(CliError::new)?;
            let mut walls =
                Wall::box_inside("bin", [-0.5 * l, -0.5 * l, -0.05], [0.5 * l, 0.5 * l, h], 1)
                    .map_err(CliError::new)?;
            walls.retain(|w| w.name != "bin.zlo" && w.name != "bin.zhi");
            walls.push(Wall::mesh("bin floor", floor, 1));
            let fill = Region {
                lo: [-0.5 * l + 0.002, -0.5 * l + 0.002, 0.02],
                hi: [0.5 * l - 0.002, 0.5 * l - 0.002, h - 0.002],
            };
            let regions = vec![(
                "bin".to_string(),
                Region {
                    lo: [-0.5 * l, -0.5 * l, 0.0],
                    hi: [0.5 * l, 0.5 * l, h],
                },
            )];
            (
                walls,
                [-0.5 * l - 0.01, -0.5 * l - 0.01, -0.04],
                [0.5 * l + 0.01, 0.5 * l + 0.01, h + 0.01],
                fill,
                regions,
            )
        }
    };
    let cfg = SimConfig {
        time_step: TimeStep::Fixed(dt_s),
        domain_lo,
        domain_hi,
        on_leave: LeavePolicy::Remove,
        remove_below_z_m: Some(domain_lo[2] + 0.005),
        ..SimConfig::default()
    };
    let pool = pool(a.threads)?;
    let steps = (a.time_s / dt_s).ceil() as u64;
    let bar = indicatif::ProgressBar::new(1000);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{bar:40} {percent:>3}% sim t {msg} | {per_sec} | ETA {eta}",
        )
        .map_err(|e| CliError::new(format!("progress bar: {e}")))?,
    );
    let out = Output {
        dir: a.out.clone(),
        vtk_every: a.vtk_every,
        sample_every: a.sample_every.max(1),
    };
    let table = pool.install(|| -> Result<_, CliError> {
        let mut sim = Simulation::new(cfg, mats, &[], walls).map_err(CliError::new)?;
        let mut factory = Factory::new(
            fill,
            r,
            0,
            a.mass_kg,
            a.rate_kg_per_s,
            [0.0, 0.0, -0.5],
            a.seed,
        )
        .map_err(CliError::new)?;
        let t = study::run_scenario(
            &mut sim,
            steps,
            Some(&mut factory),
            &regions,
            &out,
            |t, frac| {
                bar.set_position((frac * 1000.0) as u64);
                bar.set_message(format!("{t:.4} s"));
            },
        )
        .map_err(CliError::new)?;
        Ok((t, sim.counters(), factory.created_kg()))
    })?;
    bar.finish_and_clear();
    let (t, c, created) = table;
    println!(
        "# scenario {}: {steps} steps, created {:.4} kg, discharged {:.4} kg",
        match a.scenario {
            Scenario::Hopper => "hopper",
            Scenario::Bin => "bin",
        },
        created,
        c.removed_mass_kg
    );
    if let Some(last) = t.rows.last() {
        for (k, name) in t.columns.iter().enumerate() {
            println!("{name}={:.6e}", last.get(k).copied().unwrap_or(f64::NAN));
        }
    }
    if let Some(d) = &a.out {
        println!("# wrote {}", d.join("signals.csv").display());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Debug, clap::Parser)]
    struct Cli {
        #[command(flatten)]
        sim: Args,
    }

    fn write(name: &str, text: &str) -> PathBuf {
        let p = std::env::temp_dir().join(format!("rigd-sim-{}-{name}.toml", std::process::id()));
        std::fs::write(&p, text).unwrap();
        p
    }

    #[test]
    fn config_values_are_checked_and_name_the_key() {
        let bad = write("bad", "[twin.particle]\nshear_modulus_pa = -1.0\n");
        for argv in [
            vec!["sim", "--config", bad.to_str().unwrap(), "sliding"],
            vec!["sim", "repose", "--config", bad.to_str().unwrap()],
        ] {
            let cli = Cli::try_parse_from(argv).unwrap();
            let e = run(cli.sim).unwrap_err().to_string();
            assert!(e.contains("twin.particle.shear_modulus_pa"), "{e}");
        }
        let unknown = write("unknown", "[twin.particle]\nmodulus = 1.0\n");
        let cli =
            Cli::try_parse_from(["sim", "--config", unknown.to_str().unwrap(), "sliding"]).unwrap();
        assert!(run(cli.sim).unwrap_err().to_string().contains("modulus"));
        let missing =
            Cli::try_parse_from(["sim", "--config", "/nonexistent/rig.toml", "sliding"]).unwrap();
        assert!(run(missing.sim)
            .unwrap_err()
            .to_string()
            .contains("/nonexistent/rig.toml"));
        let _ = std::fs::remove_file(bad);
        let _ = std::fs::remove_file(unknown);
    }

    #[test]
    fn the_repose_verdict_holds_the_angle_to_the_band() {
        // 33.80 ± 4 deg: 29.80 and 37.80 are the band's edges.
        assert!(repose_verdict(31.28).starts_with("# agrees: 31.28 deg is 2.52 deg below"));
        assert!(repose_verdict(37.8).contains("within"));
        let off = repose_verdict(28.74);
        assert!(
            off.starts_with("# DISAGREES: 28.74 deg is 5.06 deg below"),
            "{off}"
        );
        assert!(off.contains("outside the ±4 deg band"), "{off}");
    }

    #[test]
    fn config_reaches_the_simulation() {
        // a value the file sets reaches the spec; the keys it leaves out keep the study's
        let cfg = TwinConfig::from_toml_str("[twin.particle_wall]\nstatic_friction = 0.1\n", "t")
            .unwrap();
        let spec = sim_twin::calibration::SlidingSpec::from_twin(&cfg);
        assert_eq!(spec.model.particle_wall.static_friction, 0.1);
        assert_eq!(spec.model.particle_wall.rolling_friction, 0.21);
        // the CLI reads the file and goes on to check the run
        let ok = write("ok", "[twin.particle_particle]\nrolling_friction = 0.2\n");
        let cli = Cli::try_parse_from([
            "sim",
            "--config",
            ok.to_str().unwrap(),
            "sliding",
            "--rate-per-s",
            "1",
            "--tilt-start-s",
            "1",
        ])
        .unwrap();
        // 50 particles at 1/s cannot be made before the tilt at 1 s: refused before any run
        let e = run(cli.sim).unwrap_err().to_string();
        assert!(e.contains("tilt"), "{e}");
        let _ = std::fs::remove_file(ok);
    }
}
