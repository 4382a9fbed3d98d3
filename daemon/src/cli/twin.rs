//! `rigd twin`: the digital twin of the bench (`sim_twin::twin`): `run` one treatment's 30 s
//! prediction on rigd's engine or through LIGGGHTS, `jkr` the study's JKR sensitivity case,
//! `export` the case as a LIGGGHTS deck, `bench` the 30 s target's benchmark.
//!
//! Materials and contacts come from the `[twin]` section of `--rig-config RIG.toml` (the
//! study's values without it), the metering-wheel speed from its `[devices.metering] rpm`
//! (30 r/min by default); flags override both. The excitation is the treatment's nominal one,
//! vertical, unless `--frequency-hz`, `--amplitude-mm` or `--direction` give the measured one.

use std::io::Write;
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;

use super::CliError;
use rig_config::twin::{TwinConfig, TwinPrediction};
use sim_twin::twin::liggghts::{self, DeckOptions, LiggghtsRun, SjkrModel};
use sim_twin::twin::{self, jkr, Prediction, Progress, RunControl, Scale, TwinCase};
use sim_twin::RollingModel;

/// Arguments of `rigd twin`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// What to do.
    #[command(subcommand)]
    pub command: TwinCommand,
}

/// The `rigd twin` subcommands.
#[derive(Debug, clap::Subcommand)]
pub enum TwinCommand {
    /// Predict the mass one treatment discharges in 30 s (rigd's engine, or LIGGGHTS).
    Run(RunArgs),
    /// The study's JKR sensitivity case: velocity, retained mass and contact force per surface
    /// energy.
    Jkr(JkrArgs),
    /// Write the case as a LIGGGHTS input deck (unscaled unless --scale is given).
    Export(ExportArgs),
    /// Time one treatment's 30 s prediction (wall, CPU, particle-steps per second, load).
    Bench(BenchArgs),
}

/// Which engine.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum EngineArg {
    /// rigd's own DEM engine.
    Rigd,
    /// LIGGGHTS through mpirun (an exported deck).
    Liggghts,
}

/// Rolling-friction model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum RollingArg {
    /// EDEM's constant directional torque (the study's); LIGGGHTS `cdt`.
    Cdt,
    /// Elastic–plastic spring–dashpot (damping ratio 0.3); LIGGGHTS `epsd2`.
    Epsd,
    /// None.
    None,
}

/// Cohesion model of the LIGGGHTS deck.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum CohesionArg {
    /// `sjkr`.
    Sjkr,
    /// `sjkr2`.
    Sjkr2,
}

/// What defines the case (shared by the subcommands).
#[derive(Debug, Clone, clap::Args)]
pub struct CaseArgs {
    /// Treatment: one of the study's (58.33Hz/1.2mm, 29.17Hz/0.2mm, no-vibration) or any
    /// `<f>Hz/<A>mm`.
    #[arg(long, default_value = "58.33Hz/1.2mm")]
    pub treatment: String,
    /// Measured vibration frequency, Hz (default: the treatment's).
    #[arg(long)]
    pub frequency_hz: Option<f64>,
    /// Measured peak amplitude, mm (default: the treatment's).
    #[arg(long)]
    pub amplitude_mm: Option<f64>,
    /// Principal direction of the vibration, x,y,z (x along the hopper's length, y along the
    /// wheel's axis, z up; default vertical).
    #[arg(long, value_delimiter = ',', allow_negative_numbers = true)]
    pub direction: Option<Vec<f64>>,
    /// Metering-wheel speed, r/min (default: the rig file's `[devices.metering]` rpm, else 30).
    #[arg(long)]
    pub metering_rpm: Option<f64>,
    /// Rig TOML: its `[twin]` section gives materials and contacts, `[twin.prediction]` the scale,
    /// slice, charge and settling of run/jkr/bench, `[devices.metering]` the wheel speed.
    #[arg(long)]
    pub rig_config: Option<PathBuf>,
    /// Coarse-graining factor k (1: unscaled; default `[twin.prediction]`'s, else 3, for
    /// run/jkr/bench; 1 for export).
    #[arg(long)]
    pub scale: Option<f64>,
    /// Factor on both shear moduli, in (0, 1] (default `[twin.prediction]`'s, else 0.01, for
    /// run/jkr/bench; 1 for export).
    #[arg(long)]
    pub shear_factor: Option<f64>,
    /// Keep only a walled slice |y| <= W/2 of the hopper, mm.
    #[arg(long)]
    pub slice_mm: Option<f64>,
    /// Charge, g (the bench's 1000; the JKR case: generated, the study's 950, over 0.5 s).
    #[arg(long)]
    pub charge_g: Option<f64>,
    /// Simulated metering time, s (30; the JKR case: 35).
    #[arg(long)]
    pub duration_s: Option<f64>,
    /// Longest settling before metering, s (2).
    #[arg(long)]
    pub settle_max_s: Option<f64>,
    /// Rolling-friction model.
    #[arg(long, value_enum, default_value_t = RollingArg::Cdt)]
    pub rolling: RollingArg,
    /// Seed of the fill's lattice jitter.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

/// Arguments of `rigd twin run`.
#[derive(Debug, clap::Args)]
pub struct RunArgs {
    /// The case.
    #[command(flatten)]
    pub case: CaseArgs,
    /// Engine.
    #[arg(long, value_enum, default_value_t = EngineArg::Rigd)]
    pub engine: EngineArg,
    /// Worker threads (rigd's engine).
    #[arg(long, default_value_t = 2)]
    pub threads: usize,
    /// MPI ranks (LIGGGHTS; 1 runs liggghts without mpirun).
    #[arg(long, default_value_t = 2)]
    pub mpi: usize,
    /// Run this deck (written by `rigd twin export`) instead of exporting the case.
    #[arg(long)]
    pub deck: Option<PathBuf>,
    /// LIGGGHTS: run a few hundred steps only, to check an installation.
    #[arg(long)]
    pub smoke: bool,
    /// LIGGGHTS: write particle and mesh dumps.
    #[arg(long)]
    pub dumps: bool,
    /// Print the prediction as JSON.
    #[arg(long)]
    pub json: bool,
    /// Store the prediction in this database's `twin_runs` (as a run by hand, of no campaign).
    #[arg(long, value_name = "PATH")]
    pub db: Option<PathBuf>,
}

/// Arguments of `rigd twin jkr`.
#[derive(Debug, clap::Args)]
pub struct JkrArgs {
    /// The case (its charge and settling are the JKR case's own).
    #[command(flatten)]
    pub case: CaseArgs,
    /// Surface energies, J/m², comma-separated.
    #[arg(
        long,
        value_delimiter = ',',
        allow_negative_numbers = true,
        default_values_t = vec![0.0, 0.05, 0.15, 0.30]
    )]
    pub surface_energy: Vec<f64>,
    /// Worker threads.
    #[arg(long, default_value_t = 2)]
    pub threads: usize,
    /// Print the results as JSON (with the monitored region's signals).
    #[arg(long)]
    pub json: bool,
}

/// Arguments of `rigd twin export`.
#[derive(Debug, clap::Args)]
pub struct ExportArgs {
    /// The case.
    #[command(flatten)]
    pub case: CaseArgs,
    /// Engine of the deck.
    #[arg(long, value_enum)]
    pub engine: EngineArg,
    /// Folder to create.
    #[arg(long)]
    pub out: PathBuf,
    /// LIGGGHTS cohesion model (where a surface energy is set).
    #[arg(long, value_enum, default_value_t = CohesionArg::Sjkr)]
    pub cohesion: CohesionArg,
}

/// Arguments of `rigd twin bench`.
#[derive(Debug, clap::Args)]
pub struct BenchArgs {
    /// The case.
    #[command(flatten)]
    pub case: CaseArgs,
    /// Engine (LIGGGHTS runs the case exported as a deck, or --deck).
    #[arg(long, value_enum, default_value_t = EngineArg::Rigd)]
    pub engine: EngineArg,
    /// Worker threads (rigd's engine) or MPI ranks (LIGGGHTS).
    #[arg(long, default_value_t = 2)]
    pub threads: usize,
    /// LIGGGHTS: run this deck instead of exporting the case.
    #[arg(long)]
    pub deck: Option<PathBuf>,
}

/// Run `rigd twin`.
pub fn run(args: Args) -> Result<(), CliError> {
    let stdout = std::io::stdout();
    run_to(args, &mut stdout.lock())
}

/// Run `rigd twin`, writing its report to `out`.
pub fn run_to(args: Args, out: &mut dyn Write) -> Result<(), CliError> {
    let mut w = Out(out);
    match args.command {
        TwinCommand::Run(a) => run_cmd(a, &mut w),
        TwinCommand::Jkr(a) => jkr_cmd(a, &mut w),
        TwinCommand::Export(a) => export_cmd(a, &mut w),
        TwinCommand::Bench(a) => bench_cmd(a, &mut w),
    }
}

/// The report's writer: a failed write is a one-line error.
struct Out<'a>(&'a mut dyn Write);

impl Out<'_> {
    fn line(&mut self, s: impl std::fmt::Display) -> Result<(), CliError> {
        writeln!(self.0, "{s}").map_err(|e| CliError::new(format!("output: {e}")))
    }
}

impl CaseArgs {
    /// The case these flags describe, checked. `scaled` (run, jkr, bench): the rig file's
    /// `[twin.prediction]` (else the rig's defaults: k 3, moduli / 100, 1 kg) under the flags;
    /// otherwise (export) the unscaled model unless --scale / --shear-factor say otherwise.
    pub fn to_case(&self, scaled: bool) -> Result<TwinCase, CliError> {
        let mut c = TwinCase::for_treatment_name(&self.treatment).map_err(CliError::new)?;
        let mut prediction = TwinPrediction::RIG;
        if let Some(p) = &self.rig_config {
            c.materials = TwinConfig::load(p).map_err(CliError::new)?;
            prediction = TwinPrediction::load(p).map_err(CliError::new)?;
            let rig = rig_config::RigConfig::load(p).map_err(CliError::new)?;
            c.metering_rpm = rig.devices.metering.rpm;
        }
        let scale = if scaled {
            c = c.with_prediction(&prediction);
            c.scale
        } else {
            Scale::UNSCALED
        };
        if let Some(f) = self.frequency_hz {
            c.excitation.frequency_hz = f;
        }
        if let Some(a) = self.amplitude_mm {
            c.excitation.amplitude_mm = a;
        }
        if let Some(d) = &self.direction {
            let [x, y, z] = d[..] else {
                return Err(CliError::new(format!(
                    "--direction needs three numbers x,y,z, got {}",
                    d.len()
                )));
            };
            c.excitation.direction = [x, y, z];
        }
        if let Some(r) = self.metering_rpm {
            c.metering_rpm = r;
        }
        c.scale = Scale {
            coarse_graining: self.scale.unwrap_or(scale.coarse_graining),
            shear_modulus_factor: self.shear_factor.unwrap_or(scale.shear_modulus_factor),
        };
        if let Some(w) = self.slice_mm {
            c.geometry.slice_width_m = Some(1e-3 * w);
        }
        if let Some(m) = self.charge_g {
            c.charge_g = m;
        }
        if let Some(d) = self.duration_s {
            c.duration_s = d;
        }
        if let Some(s) = self.settle_max_s {
            c.settle_max_s = s;
            c.settle_min_s = c.settle_min_s.min(s);
        }
        c.rolling = match self.rolling {
            RollingArg::Cdt => RollingModel::ConstantTorque,
            RollingArg::Epsd => RollingModel::Epsd { damping_ratio: 0.3 },
            RollingArg::None => RollingModel::None,
        };
        c.seed = self.seed;
        c.check().map_err(CliError::new)?;
        Ok(c)
    }
}

fn progress_bar() -> Result<indicatif::ProgressBar, CliError> {
    let bar = indicatif::ProgressBar::new(1000);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{bar:40} {percent:>3}% {msg} | ETA {eta}")
            .map_err(|e| CliError::new(format!("progress bar: {e}")))?,
    );
    Ok(bar)
}

/// Run a prediction on rigd's engine with a progress bar on stderr.
fn predict_with_bar(case: &TwinCase, threads: usize) -> Result<Prediction, CliError> {
    if threads == 0 {
        return Err(CliError::new("--threads must be at least 1"));
    }
    let bar = progress_bar()?;
    let cancel = AtomicBool::new(false);
    let mut show = |p: &Progress| {
        bar.set_position((p.fraction * 1000.0) as u64);
        bar.set_message(match p.phase {
            twin::Phase::Settling => format!("settling, t {:.2} s", p.phase_t_s),
            twin::Phase::Metering => format!(
                "metering, t {:.1} s, {:.1} g out",
                p.phase_t_s, p.discharged_g
            ),
        });
    };
    let r = twin::predict(
        case,
        RunControl {
            threads,
            cancel: Some(&cancel),
            progress: Some(&mut show),
        },
    );
    bar.finish_and_clear();
    r.map_err(CliError::new)
}

fn print_prediction(w: &mut Out, p: &Prediction, json: bool) -> Result<(), CliError> {
    if json {
        let s = serde_json::to_string_pretty(p).map_err(|e| CliError::new(format!("json: {e}")))?;
        w.line(s)?;
        return Ok(());
    }
    let e = &p.excitation;
    let s = &p.scaling;
    w.line(format!(
        "# rigd twin run: treatment {}, {} Hz / {} mm along ({}, {}, {}), wheel {} r/min, {:.3} s; {}",
        p.treatment,
        e.frequency_hz,
        e.amplitude_mm,
        e.direction[0],
        e.direction[1],
        e.direction[2],
        p.metering_rpm,
        p.duration_s,
        p.engine_version
    ))?;
    w.line(format!(
        "# scaling: k {} (radius {:.3} mm, {} particles), shear moduli x {} ({:.3e} / {:.3e} Pa), step {:.4e} s, outlet {:.1} d, flutes {:.1} d deep{}",
        s.coarse_graining,
        1e3 * s.particle_radius_m,
        p.particles,
        s.shear_modulus_factor,
        s.particle_shear_modulus_pa,
        s.wall_shear_modulus_pa,
        s.time_step_s,
        s.outlet_over_d,
        s.flute_depth_over_d,
        s.slice_width_m
            .map_or(String::new(), |w| format!(", slice {:.1} mm", 1e3 * w))
    ))?;
    w.line(format!("predicted_mass_g={:.2}", p.predicted_mass_g))?;
    w.line(format!("inserted_mass_g={:.2}", p.inserted_mass_g))?;
    w.line(format!("retained_mass_g={:.2}", p.retained_mass_g))?;
    let rates: Vec<f64> = p.rate_curve.iter().map(|r| r.rate_g_per_s).collect();
    if !rates.is_empty() {
        let mean = rates.iter().sum::<f64>() / rates.len() as f64;
        let (lo, hi) = rates
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &r| {
                (a.min(r), b.max(r))
            });
        w.line(format!(
            "rate_g_per_s: mean {mean:.2}, min {lo:.2}, max {hi:.2}"
        ))?;
        let line: Vec<String> = p
            .rate_curve
            .iter()
            .map(|r| format!("{:.1}", r.rate_g_per_s))
            .collect();
        w.line(format!(
            "rate_curve_g_per_s (bins from t = 0): {}",
            line.join(" ")
        ))?;
    }
    w.line(format!(
        "wall_s={:.1} steps={} particles={} settle_s={:.3} threads={}",
        p.wall_s, p.steps, p.particles, p.settle_s, p.threads
    ))?;
    w.line(format!("cache_key={}", p.cache_key))?;
    Ok(())
}

fn run_cmd(a: RunArgs, w: &mut Out) -> Result<(), CliError> {
    if a.db.is_some() && a.smoke {
        return Err(CliError::new(
            "--db stores predictions; --smoke checks an installation and predicts nothing: give one of them",
        ));
    }
    // The database opens first, so that a bad --db fails before a long run, not after it.
    let mut store = match &a.db {
        Some(p) => Some(crate::store::Store::open(p).map_err(CliError::new)?),
        None => None,
    };
    let source = if a.case.frequency_hz.is_some()
        || a.case.amplitude_mm.is_some()
        || a.case.direction.is_some()
    {
        "given by hand"
    } else {
        "the treatment's nominal, vertical"
    };
    let (p, case) = match a.engine {
        EngineArg::Rigd => {
            if a.deck.is_some() || a.smoke || a.dumps {
                return Err(CliError::new(
                    "--deck, --smoke and --dumps are for --engine liggghts",
                ));
            }
            let case = a.case.to_case(true)?;
            (predict_with_bar(&case, a.threads)?, Some(case))
        }
        EngineArg::Liggghts => {
            let run = LiggghtsRun {
                ranks: a.mpi,
                dumps: a.dumps,
            };
            let (dir, temporary, case) = match &a.deck {
                Some(d) => (d.clone(), false, None),
                None => {
                    let case = a.case.to_case(true)?;
                    let d =
                        std::env::temp_dir().join(format!("rigd-twin-deck-{}", std::process::id()));
                    let _ = std::fs::remove_dir_all(&d);
                    liggghts::export_deck(&case, &DeckOptions::default(), &d)
                        .map_err(CliError::new)?;
                    (d, true, Some(case))
                }
            };
            let r = if a.smoke {
                liggghts::smoke_deck(&dir, &run).map(Outcome::Smoke)
            } else {
                let cancel = AtomicBool::new(false);
                liggghts::run_deck(&dir, &run, Some(&cancel))
                    .map(|p| Outcome::Prediction(Box::new(p)))
            };
            if temporary {
                let _ = std::fs::remove_dir_all(&dir);
            }
            match r.map_err(CliError::new)? {
                Outcome::Smoke(s) => return print_smoke(w, &s, a.json),
                Outcome::Prediction(p) => (*p, case),
            }
        }
    };
    if let Some(store) = store.as_mut() {
        let parameters = match &case {
            Some(c) => c.parameters(),
            None => serde_json::json!({ "deck": a.deck.as_ref().map(|d| d.display().to_string()) }),
        };
        let id = store
            .insert_twin_run(&crate::store::NewTwinRun {
                campaign_id: None,
                prediction: &p,
                parameters,
                excitation_source: if case.is_some() {
                    source.to_string()
                } else {
                    "the deck's".to_string()
                },
                measured: None,
                cached_from: None,
                created_unix_s: crate::clock::unix_now_s(),
            })
            .map_err(CliError::new)?;
        eprintln!(
            "rigd: stored as twin run {id} in {}",
            store.path().display()
        );
    }
    print_prediction(w, &p, a.json)
}

/// What a LIGGGHTS run gave.
enum Outcome {
    Smoke(liggghts::SmokeReport),
    Prediction(Box<Prediction>),
}

fn print_smoke(w: &mut Out, s: &liggghts::SmokeReport, json: bool) -> Result<(), CliError> {
    if json {
        let t = serde_json::to_string_pretty(s).map_err(|e| CliError::new(format!("json: {e}")))?;
        w.line(t)?;
        return Ok(());
    }
    w.line(format!(
        "# rigd twin run --engine liggghts --smoke: {} ranks, {}",
        s.ranks, s.engine_version
    ))?;
    w.line(format!("inserted_mass_g={:.4}", s.inserted_mass_g))?;
    w.line(format!(
        "deck_inserted_mass_g={:.4}",
        s.deck_inserted_mass_g
    ))?;
    w.line(format!("particles={}", s.particles))?;
    w.line(format!("discharged_mass_g={:.4}", s.discharged_mass_g))?;
    w.line(format!("steps={}", s.steps))?;
    w.line(format!("wall_s={:.1}", s.wall_s))?;
    Ok(())
}

fn jkr_cmd(a: JkrArgs, w: &mut Out) -> Result<(), CliError> {
    if a.surface_energy.is_empty() {
        return Err(CliError::new("--surface-energy needs at least one value"));
    }
    if a.threads == 0 {
        return Err(CliError::new("--threads must be at least 1"));
    }
    let mut base_args = a.case.clone();
    base_args.duration_s = None;
    let base = base_args.to_case(true)?;
    let mut case = jkr::JkrCase::study(base);
    if let Some(g) = a.case.charge_g {
        // a smaller charge (e.g. for a slice) is generated over the study's 0.5 s
        case.rate_g_per_s = g / (case.generated_g / case.rate_g_per_s);
        case.generated_g = g;
    }
    if let Some(d) = a.case.duration_s {
        case.duration_s = d;
        case.velocity_window_s.1 = case.velocity_window_s.1.min(d);
        case.velocity_window_s.0 = case.velocity_window_s.0.min(0.5 * case.velocity_window_s.1);
        case.metering_from_s = case.metering_from_s.min(d);
        case.vibration_from_s = case.vibration_from_s.min(d);
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(a.threads)
        .build()
        .map_err(|e| CliError::new(format!("thread pool: {e}")))?;
    let mut points = Vec::new();
    for &g in &a.surface_energy {
        let bar = progress_bar()?;
        let r = pool.install(|| {
            jkr::run_jkr(&case, g, None, |t, f| {
                bar.set_position((f * 1000.0) as u64);
                bar.set_message(format!("gamma {g} J/m2, t {t:.1} s"));
            })
        });
        bar.finish_and_clear();
        points.push(r.map_err(CliError::new)?);
    }
    if a.json {
        let s = serde_json::to_string_pretty(&points)
            .map_err(|e| CliError::new(format!("json: {e}")))?;
        w.line(s)?;
        return Ok(());
    }
    let s = &points[0].scaling;
    w.line(format!(
        "# rigd twin jkr: {} g at {} g/s, {} s, vibration from {} s, wheel from {} s; k {}, shear moduli x {}; velocity over {}-{} s",
        case.generated_g,
        case.rate_g_per_s,
        case.duration_s,
        case.vibration_from_s,
        case.metering_from_s,
        s.coarse_graining,
        s.shear_modulus_factor,
        case.velocity_window_s.0,
        case.velocity_window_s.1
    ))?;
    w.line("# the study (EDEM, unscaled): velocity 0.0613 -> 0.0472 -> 0.0429 -> 0.0397 m/s, peak force 2.283 -> 2.704 N, retained peak 0.1619 -> 0.2057 kg")?;
    for p in &points {
        w.line(format!(
            "surface_energy_j_per_m2={} mean_velocity_m_per_s={:.4} retained_peak_kg={:.4} retained_end_kg={:.4} peak_total_force_n={:.3} discharged_kg={:.4} particles={} wall_s={:.0}",
            p.surface_energy_j_per_m2,
            p.mean_velocity_m_per_s,
            p.retained_peak_kg,
            p.retained_end_kg,
            p.peak_total_force_n,
            p.discharged_kg,
            p.particles,
            p.wall_s
        ))?;
    }
    Ok(())
}

fn export_cmd(a: ExportArgs, w: &mut Out) -> Result<(), CliError> {
    if a.engine != EngineArg::Liggghts {
        return Err(CliError::new(
            "rigd twin export writes LIGGGHTS decks: give --engine liggghts",
        ));
    }
    let case = a.case.to_case(false)?;
    let opts = DeckOptions {
        cohesion: match a.cohesion {
            CohesionArg::Sjkr => SjkrModel::Sjkr,
            CohesionArg::Sjkr2 => SjkrModel::Sjkr2,
        },
        ..DeckOptions::default()
    };
    let m = liggghts::export_deck(&case, &opts, &a.out).map_err(CliError::new)?;
    w.line(format!(
        "# wrote {}: in.twin, particles.data ({} particles, {:.2} g), {}, twin.json",
        a.out.display(),
        m.particles,
        m.inserted_mass_g,
        m.meshes.join(", ")
    ))?;
    w.line(format!(
        "# run it: rigd twin run --engine liggghts --mpi 2 --deck {}",
        a.out.display()
    ))?;
    w.line(format!("cache_key={}", m.cache_key))?;
    Ok(())
}

/// CPU seconds (user + system) of this process and of its waited-for children so far:
/// /proc/self/stat's utime, stime, cutime and cstime, in the kernel's USER_HZ ticks (100 a
/// second on Linux).
fn cpu_s() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/self/stat").ok()?;
    let f: Vec<&str> = s.rsplit_once(')')?.1.split_whitespace().collect();
    let mut t = 0.0;
    for k in 11..15 {
        t += f.get(k)?.parse::<f64>().ok()?;
    }
    Some(t / 100.0)
}

fn loadavg() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_else(|_| "unknown".into())
}

/// Particle-steps of a prediction: the particles loaded over the settling steps, then the
/// particles still in (loaded less discharged) over each sample's steps of metering.
fn particle_steps(p: &Prediction) -> f64 {
    let dt = p.scaling.time_step_s;
    let m_g = 1e3 * p.scaling.particle_mass_kg;
    p.particles as f64 * (p.settle_s / dt).round()
        + p.mass_curve
            .windows(2)
            .map(|w| (p.particles as f64 - w[1].discharged_g / m_g) * (w[1].t_s - w[0].t_s) / dt)
            .sum::<f64>()
}

fn bench_cmd(a: BenchArgs, w: &mut Out) -> Result<(), CliError> {
    let case = a.case.to_case(true)?;
    let t = a.threads;
    let load0 = loadavg();
    let c0 = cpu_s();
    let (p, tag) = match a.engine {
        EngineArg::Rigd => (predict_with_bar(&case, t)?, "rigd"),
        EngineArg::Liggghts => {
            let run = LiggghtsRun {
                ranks: t,
                dumps: false,
            };
            let (dir, temporary) = match &a.deck {
                Some(d) => (d.clone(), false),
                None => {
                    let d = std::env::temp_dir()
                        .join(format!("rigd-twin-bench-{}", std::process::id()));
                    let _ = std::fs::remove_dir_all(&d);
                    liggghts::export_deck(&case, &DeckOptions::default(), &d)
                        .map_err(CliError::new)?;
                    (d, true)
                }
            };
            let r = liggghts::run_deck(&dir, &run, None);
            if temporary {
                let _ = std::fs::remove_dir_all(&dir);
            }
            (r.map_err(CliError::new)?, "liggghts")
        }
    };
    let cpu = match (c0, cpu_s()) {
        (Some(a), Some(b)) => format!("{:.1}", b - a),
        _ => "unknown".into(),
    };
    let pts = particle_steps(&p);
    let dt = p.scaling.time_step_s;
    // the run's wall time scaled to 30 s of metering at the same cost per step (an estimate
    // when the run was shorter; particles leaving make it an upper bound)
    let wall_30 = p.wall_s * ((p.settle_s / dt).round() + (30.0 / dt).round())
        / ((p.settle_s + p.duration_s) / dt).round().max(1.0);
    w.line(format!(
        "# rigd twin bench: {tag}, treatment {}, {:.2} s metering + {:.2} s settling, {} particles, k {}, {t} threads/ranks, load before {load0}, after {}, {}",
        p.treatment,
        p.duration_s,
        p.settle_s,
        p.particles,
        p.scaling.coarse_graining,
        loadavg(),
        p.engine_version
    ))?;
    w.line(format!("{tag}_twin_wall_s_{t}thread={:.1}", p.wall_s))?;
    w.line(format!("{tag}_twin_cpu_s_{t}thread={cpu}"))?;
    w.line(format!(
        "{tag}_twin_pts_per_s_{t}thread={:.4e}",
        pts / p.wall_s.max(1e-9)
    ))?;
    w.line(format!(
        "{tag}_twin_wall_30s_estimate_s_{t}thread={wall_30:.1}"
    ))?;
    w.line(format!("predicted_mass_g={:.2}", p.predicted_mass_g))?;
    w.line(format!("steps={}", p.steps))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    //! The command line of the twin: flags and the rig file reach the case, bad input is a
    //! one-line error before anything runs, a CI-size prediction prints the JSON the daemon
    //! side reads, and the export writes a deck that reads back.
    use super::*;
    use clap::Parser;

    #[derive(Debug, clap::Parser)]
    struct Cli {
        #[command(flatten)]
        twin: Args,
    }

    fn parse(argv: &[&str]) -> Args {
        Cli::try_parse_from(std::iter::once("twin").chain(argv.iter().copied()))
            .unwrap()
            .twin
    }

    fn case_of(argv: &[&str], scaled: bool) -> Result<TwinCase, CliError> {
        match parse(argv).command {
            TwinCommand::Run(a) => a.case.to_case(scaled),
            _ => panic!("run expected"),
        }
    }

    fn out_of(argv: &[&str]) -> Result<String, CliError> {
        let mut buf = Vec::new();
        run_to(parse(argv), &mut buf)?;
        Ok(String::from_utf8(buf).unwrap())
    }

    fn tmp(name: &str) -> PathBuf {
        std::env::temp_dir().join(format!("rigd-twin-cli-{}-{name}", std::process::id()))
    }

    #[test]
    fn flags_and_the_rig_file_reach_the_case() {
        let c = case_of(
            &[
                "run",
                "--treatment",
                "29.17Hz/0.2mm",
                "--amplitude-mm",
                "0.25",
                "--direction",
                "0.1,-0.2,1",
                "--scale",
                "3.5",
                "--shear-factor",
                "0.02",
                "--metering-rpm",
                "25",
                "--rolling",
                "epsd",
            ],
            true,
        )
        .unwrap();
        assert_eq!(c.treatment, "29.17Hz/0.2mm");
        assert_eq!(c.excitation.frequency_hz, 1750.0 / 60.0);
        assert_eq!(c.excitation.amplitude_mm, 0.25);
        assert_eq!(c.excitation.direction, [0.1, -0.2, 1.0]);
        assert_eq!(c.metering_rpm, 25.0);
        assert_eq!(c.scale.coarse_graining, 3.5);
        assert_eq!(c.scale.shear_modulus_factor, 0.02);
        assert_eq!(c.rolling, RollingModel::Epsd { damping_ratio: 0.3 });
        // defaults: the rig scale for run, unscaled for export
        assert_eq!(case_of(&["run"], true).unwrap().scale, Scale::RIG);
        assert_eq!(case_of(&["run"], false).unwrap().scale, Scale::UNSCALED);
        // the rig file's [twin] and [devices.metering] rpm
        let f = tmp("rig.toml");
        std::fs::write(
            &f,
            "[devices.metering]\nbackend = \"none\"\nrpm = 40.0\n[twin.particle_particle]\nrolling_friction = 0.3\n[twin.prediction]\ncoarse_graining = 3.5\nslice_width_mm = 40.0\ncharge_g = 60.0\nduration_s = 2.0\n",
        )
        .unwrap();
        let c = case_of(&["run", "--rig-config", f.to_str().unwrap()], true).unwrap();
        assert_eq!(c.metering_rpm, 40.0);
        assert_eq!(c.materials.particle_particle.rolling_friction, 0.3);
        assert_eq!(c.materials.particle_wall.rolling_friction, 0.21);
        // its [twin.prediction] sizes the scaled case, under the flags; an export stays unscaled
        assert_eq!(c.scale.coarse_graining, 3.5);
        assert_eq!(c.scale.shear_modulus_factor, 0.01);
        assert_eq!(c.geometry.slice_width_m, Some(0.040));
        assert_eq!((c.charge_g, c.duration_s), (60.0, 2.0));
        let e = case_of(&["run", "--rig-config", f.to_str().unwrap()], false).unwrap();
        assert_eq!(e.scale, Scale::UNSCALED);
        assert_eq!(e.geometry.slice_width_m, None);
        let c = case_of(
            &[
                "run",
                "--rig-config",
                f.to_str().unwrap(),
                "--metering-rpm",
                "20",
            ],
            true,
        )
        .unwrap();
        assert_eq!(c.metering_rpm, 20.0);
        let _ = std::fs::remove_file(f);
    }

    #[test]
    fn bad_input_is_one_line_before_anything_runs() {
        let bad = tmp("bad.toml");
        std::fs::write(&bad, "[twin.particle]\nshear_modulus_pa = -1.0\n").unwrap();
        for (argv, says) in [
            (vec!["run", "--treatment", "fast"], "unknown treatment"),
            (vec!["run", "--scale", "7"], "Beverloo"),
            (vec!["run", "--frequency-hz", "120"], "120 Hz"),
            (
                vec!["run", "--amplitude-mm", "0", "--frequency-hz", "50"],
                "both zero",
            ),
            (vec!["run", "--threads", "0"], "--threads"),
            (vec!["run", "--direction", "1,0"], "three numbers"),
            (vec!["run", "--deck", "/nonexistent"], "--engine liggghts"),
            (
                vec!["run", "--rig-config", bad.to_str().unwrap()],
                "twin.particle.shear_modulus_pa",
            ),
            (
                vec!["run", "--engine", "liggghts", "--deck", "/nonexistent/deck"],
                "not a deck",
            ),
            (
                vec!["export", "--engine", "rigd", "--out", "/tmp/x"],
                "--engine liggghts",
            ),
            (
                vec!["jkr", "--surface-energy", "-1", "--duration-s", "0.1"],
                "surface energy",
            ),
        ] {
            let e = out_of(&argv).unwrap_err().to_string();
            assert!(e.contains(says), "{argv:?}: {e}");
            assert!(!e.contains('\n'), "{argv:?}: one line: {e}");
        }
        let _ = std::fs::remove_file(bad);
    }

    #[test]
    fn a_ci_size_run_prints_the_json_the_daemon_side_reads() {
        let ci = [
            "run",
            "--slice-mm",
            "30",
            "--charge-g",
            "40",
            "--metering-rpm",
            "60",
            "--duration-s",
            "0.3",
            "--settle-max-s",
            "0.3",
            "--threads",
            "1",
        ];
        let json = out_of(&[&ci[..], &["--json"]].concat()).unwrap();
        let v: serde_json::Value = serde_json::from_str(&json).unwrap();
        let mass = v["predicted_mass_g"].as_f64().unwrap();
        let inserted = v["inserted_mass_g"].as_f64().unwrap();
        let retained = v["retained_mass_g"].as_f64().unwrap();
        assert!(
            mass >= 0.0 && (mass + retained - inserted).abs() < 1e-9,
            "{v}"
        );
        assert!((inserted - 40.0).abs() < 0.1, "{inserted}");
        let curve = v["rate_curve"].as_array().unwrap();
        assert!(
            !curve.is_empty()
                && curve[0]["t_s"].is_number()
                && curve[0]["rate_g_per_s"].is_number()
        );
        assert_eq!(v["scaling"]["coarse_graining"].as_f64(), Some(3.0));
        assert!(v["wall_s"].as_f64().unwrap() > 0.0);
        assert_eq!(v["engine"], "rigd");
        assert!(v["cache_key"].as_str().unwrap().starts_with("tw1-"));
        // the text report of the same case names the figures
        let text = out_of(&ci).unwrap();
        for key in [
            "predicted_mass_g=",
            "retained_mass_g=",
            "rate_g_per_s:",
            "wall_s=",
            "cache_key=tw1-",
        ] {
            assert!(text.contains(key), "{key}: {text}");
        }
    }

    #[test]
    fn a_run_by_hand_is_stored_with_db_and_refused_with_smoke() {
        let dir = tempfile::tempdir().unwrap();
        let db = dir.path().join("twin.sqlite");
        let dbs = db.to_str().unwrap();
        let ci = [
            "run",
            "--slice-mm",
            "30",
            "--charge-g",
            "20",
            "--duration-s",
            "0.1",
            "--settle-max-s",
            "0.1",
            "--threads",
            "1",
            "--frequency-hz",
            "50",
            "--json",
            "--db",
            dbs,
        ];
        let v: serde_json::Value = serde_json::from_str(&out_of(&ci).unwrap()).unwrap();
        let store = crate::store::Store::open_read(&db).unwrap();
        let rows = store.twin_runs(None).unwrap();
        assert_eq!(rows.len(), 1);
        let r = &rows[0];
        assert_eq!(r.campaign_id, None);
        assert_eq!(Some(r.predicted_mass_g), v["predicted_mass_g"].as_f64());
        assert_eq!(r.frequency_hz, 50.0);
        assert_eq!(r.excitation_source, "given by hand");
        assert_eq!(Some(r.cache_key.as_str()), v["cache_key"].as_str());
        let params: serde_json::Value = serde_json::from_str(&r.parameters_json).unwrap();
        assert_eq!(params["charge_g"], 20.0);
        let curve = store.twin_rate_curve(r.id).unwrap();
        assert_eq!(curve.len(), v["rate_curve"].as_array().unwrap().len());
        // a smoke run predicts nothing to store; a --db that cannot be opened fails first
        let e = out_of(&["run", "--engine", "liggghts", "--smoke", "--db", dbs])
            .unwrap_err()
            .to_string();
        assert!(e.contains("--smoke") && !e.contains('\n'), "{e}");
        let e = out_of(&["run", "--db", "/proc/rigd-none/x.sqlite"])
            .unwrap_err()
            .to_string();
        assert!(e.contains("/proc/rigd-none") && !e.contains('\n'), "{e}");
        assert_eq!(store.twin_runs(None).unwrap().len(), 1);
    }

    #[test]
    fn export_writes_a_deck_that_reads_back() {
        let dir = tmp("deck");
        let _ = std::fs::remove_dir_all(&dir);
        let text = out_of(&[
            "export",
            "--engine",
            "liggghts",
            "--out",
            dir.to_str().unwrap(),
            "--scale",
            "3",
            "--slice-mm",
            "30",
            "--charge-g",
            "40",
        ])
        .unwrap();
        let m = liggghts::read_manifest(&dir).unwrap();
        assert!(text.contains(&m.cache_key), "{text}");
        assert_eq!(m.scaling.coarse_graining, 3.0);
        // unscaled moduli by default for an export
        assert_eq!(m.scaling.shear_modulus_factor, 1.0);
        assert!((m.inserted_mass_g - 40.0).abs() < 0.1);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
