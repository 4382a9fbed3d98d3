//! `rigd campaign`: run a campaign (default: the study's 3 treatments × 20 replicates) on a rig,
//! and `rigd campaign resume|pause|abort|confirm-load|status|list` to manage stored ones.
//!
//! On a rig that does not load its own hopper (`--rig hardware`, or `--confirm-load` on the
//! simulated rig) each replicate prompts the operator on the terminal to load the charge; the
//! answer comes from stdin (Enter; `p` pauses, `a` aborts) or from another process
//! (`rigd campaign confirm-load`, a request in the database like `rigd campaign pause`).

use super::{CliError, DbArgs};
use crate::campaign::report;
use crate::campaign::twin::{self as campaign_twin, TwinSettings};
use crate::campaign::{
    run_campaign_with, CampaignOutcome, CampaignProgress, Control, Interruption, NoControl,
    RunnerOptions, RunnerParts, WithShutdown,
};
use crate::clock::ClockMode;
use crate::procedure::bench::{AutoOperator, Bench, Operator, OperatorAnswer};
use crate::procedure::driver::ReplicateProgress;
use crate::procedure::rig_bench::RigBench;
use crate::rig::sim::{ArchInjection, SimRigConfig};
use crate::rig::RigChoice;
use crate::shutdown::Shutdown;
use crate::store::{ControlRequest, PlannedRow, Store};
use rig_config::campaign::{CampaignSpec, LoadDetection, ProcedureSpec, RunOrder};
use std::cell::RefCell;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::rc::Rc;
use std::sync::mpsc::{Receiver, TryRecvError};

/// Arguments of `rigd campaign`.
#[derive(Debug, clap::Args)]
#[command(args_conflicts_with_subcommands = true)]
pub struct Args {
    /// Manage a stored campaign instead of starting one.
    #[command(subcommand)]
    pub action: Option<Action>,
    /// Options of a new campaign.
    #[command(flatten)]
    pub run: RunArgs,
}

/// `rigd campaign` subcommands.
#[derive(Debug, clap::Subcommand)]
pub enum Action {
    /// Go on with a paused or interrupted campaign (the interrupted replicate is repeated).
    Resume(ResumeArgs),
    /// Ask a running campaign to pause after its current run (`--now`: abort and repeat it).
    Pause(PauseArgs),
    /// Ask a running campaign to abort (its current run is aborted, motor stopped first).
    Abort(TargetArgs),
    /// Tell a running campaign that waits at its load prompt that the hopper is loaded.
    ConfirmLoad(TargetArgs),
    /// Show a campaign's progress and statistics so far.
    Status(TargetArgs),
    /// List the stored campaigns.
    List(DbArgs),
}

/// Which campaign.
#[derive(Debug, Clone, clap::Args)]
pub struct TargetArgs {
    /// The database.
    #[command(flatten)]
    pub db: DbArgs,
    /// Campaign id (default: the newest unfinished one).
    #[arg(long, value_name = "ID")]
    pub campaign: Option<i64>,
}

/// Arguments of `rigd campaign pause`.
#[derive(Debug, Clone, clap::Args)]
pub struct PauseArgs {
    /// Which campaign.
    #[command(flatten)]
    pub target: TargetArgs,
    /// Pause now: abort the current run (it is repeated on resume).
    #[arg(long)]
    pub now: bool,
}

/// Arguments of `rigd campaign resume`.
#[derive(Debug, Clone, clap::Args)]
pub struct ResumeArgs {
    /// Which campaign.
    #[command(flatten)]
    pub target: TargetArgs,
    /// Simulated rig: virtual clock speed, `max` or a factor (N × real time).
    #[arg(long, default_value = "max", value_parser = ClockMode::parse, allow_hyphen_values = true)]
    pub speed: ClockMode,
    /// The rig file (TOML: the bench's `[devices]`; on the simulated rig its `[devices.motor]`
    /// and `[twin]`); needed to resume on --rig hardware.
    #[arg(long, value_name = "RIG.toml")]
    pub rig_config: Option<PathBuf>,
    /// Simulated rig: have the operator confirm each load (as on the real bench).
    #[arg(long)]
    pub confirm_load: bool,
    /// Run the digital twin alongside (see `rigd campaign --twin`); a campaign that ran with
    /// the twin goes on with it without this.
    #[arg(long)]
    pub twin: bool,
    /// Simulated rig: in run RUN (its id), from AT_S s after the metering wheel starts, for
    /// DURATION_S s, nothing leaves the hopper (repeat for more arches).
    #[arg(long = "inject-arch", value_name = "RUN:AT_S:DURATION_S")]
    pub inject_arch: Vec<ArchInjection>,
    /// Print the final report as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Options of a new campaign.
#[derive(Debug, Clone, clap::Args)]
pub struct RunArgs {
    /// The rig: `sim` (the simulated rig: motor, accelerometer, balance, metering drive; its
    /// vibration amplitude follows the motor speed as the study's motor's does),
    /// `sim-factorial` (the same simulated rig with the amplitude set from each treatment, so
    /// that amplitude and frequency vary independently as factorial designs need, and a
    /// simulated lab temperature/RH probe) or `hardware` (the devices of `--rig-config`, real
    /// clock).
    #[arg(long, default_value = "sim")]
    pub rig: String,
    /// The rig file (TOML: the bench's `[devices]`, see `rigd devices`; needed by --rig
    /// hardware; on the simulated rig its `[devices.motor]` and `[twin]` are read).
    #[arg(long, value_name = "RIG.toml")]
    pub rig_config: Option<PathBuf>,
    /// Simulated rig: have the operator confirm each load (as on the real bench) instead of
    /// the simulation loading the hopper itself.
    #[arg(long)]
    pub confirm_load: bool,
    /// Simulated rig: in run RUN (its id, as printed), from AT_S s after the metering wheel
    /// starts, for DURATION_S s, nothing leaves the hopper: an arch, to see the arch/stall
    /// alarm (repeat for more arches).
    #[arg(long = "inject-arch", value_name = "RUN:AT_S:DURATION_S")]
    pub inject_arch: Vec<ArchInjection>,
    /// Simulated rig: virtual clock speed, `max` or a factor (N × real time).
    #[arg(long, default_value = "max", value_parser = ClockMode::parse, allow_hyphen_values = true)]
    pub speed: ClockMode,
    /// Seed of the run-order randomisation and of the simulated rig (default: from the clock;
    /// printed and stored either way).
    #[arg(long)]
    pub seed: Option<u64>,
    /// The database.
    #[command(flatten)]
    pub db: DbArgs,
    /// The campaign design (TOML: treatments, replicates, order, procedure, metadata).
    #[arg(long, value_name = "FILE.toml")]
    pub campaign_file: Option<PathBuf>,
    /// Deprecated spelling of --campaign-file.
    #[arg(long, hide = true, value_name = "FILE.toml")]
    pub config: Option<PathBuf>,
    /// Campaign name (default: `study-replication` for the study's design, else the design
    /// file's name, else `custom`).
    #[arg(long)]
    pub name: Option<String>,
    /// Treatment to run (repeat; built-in names: 58.33Hz/1.2mm, 29.17Hz/0.2mm, no-vibration).
    #[arg(long = "treatment", value_name = "NAME")]
    pub treatments: Vec<String>,
    /// Replicates per treatment (default 20).
    #[arg(long)]
    pub replicates: Option<u32>,
    /// Run order: randomised, blocked or listed.
    #[arg(long)]
    pub order: Option<RunOrder>,
    /// Settle time after loading, s (default 150).
    #[arg(long, value_name = "S")]
    pub settle_s: Option<f64>,
    /// Collection time, s (default 30).
    #[arg(long, value_name = "S")]
    pub collect_s: Option<f64>,
    /// Operator's name.
    #[arg(long)]
    pub operator: Option<String>,
    /// Urea lot.
    #[arg(long)]
    pub urea_lot: Option<String>,
    /// Fresh urea.
    #[arg(long, conflicts_with = "reused")]
    pub fresh: bool,
    /// Reused urea.
    #[arg(long)]
    pub reused: bool,
    /// Lab temperature, °C (a sensor reading overrides it).
    #[arg(long, value_name = "C")]
    pub temperature_c: Option<f64>,
    /// Lab relative humidity, % (a sensor reading overrides it).
    #[arg(long, value_name = "PERCENT")]
    pub rh_percent: Option<f64>,
    /// Notes stored with every run.
    #[arg(long)]
    pub notes: Option<String>,
    /// Run the digital twin alongside: each treatment's 30 s prediction on the scaled hopper
    /// with the excitation its first valid runs measured, on low-priority background threads
    /// (materials from the rig file's `[twin]`, size from its `[twin.prediction]`); the report sets
    /// it against the bench.
    #[arg(long)]
    pub twin: bool,
    /// Print the final report as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Run `rigd campaign`.
pub fn run(args: Args) -> Result<(), CliError> {
    match args.action {
        None => start(args.run),
        Some(Action::Resume(a)) => resume(a),
        Some(Action::Pause(a)) => control(
            &a.target,
            if a.now {
                ControlRequest::PauseNow
            } else {
                ControlRequest::PauseAfterRun
            },
        ),
        Some(Action::Abort(a)) => control(&a, ControlRequest::Abort),
        Some(Action::ConfirmLoad(a)) => control(&a, ControlRequest::ConfirmLoad),
        Some(Action::Status(a)) => status(&a),
        Some(Action::List(a)) => list(&a),
    }
}

fn spec_from(args: &RunArgs) -> Result<(CampaignSpec, Option<PathBuf>), CliError> {
    let file = match (&args.campaign_file, &args.config) {
        (Some(p), _) => Some(p.clone()),
        (None, Some(p)) => {
            super::deprecated("--config", "--campaign-file");
            Some(p.clone())
        }
        (None, None) => None,
    };
    let mut spec = match &file {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .map_err(|e| CliError::new(format!("{}: {e}", path.display())))?;
            CampaignSpec::from_toml(&text)
                .map_err(|e| CliError::new(format!("{}: {e}", path.display())))?
        }
        None => CampaignSpec::default(),
    };
    if args.name.is_some() {
        spec.name = args.name.clone();
    }
    if !args.treatments.is_empty() {
        spec.treatments = Some(args.treatments.clone());
    }
    if args.replicates.is_some() {
        spec.replicates = args.replicates;
    }
    if let Some(o) = args.order {
        spec.order = o;
    }
    if let Some(s) = args.settle_s {
        spec.procedure.settle_s = s;
    }
    if let Some(s) = args.collect_s {
        spec.procedure.collect_s = s;
    }
    let m = &mut spec.metadata;
    if args.operator.is_some() {
        m.operator = args.operator.clone();
    }
    if args.urea_lot.is_some() {
        m.urea_lot = args.urea_lot.clone();
    }
    if args.fresh {
        m.fresh_urea = Some(true);
    }
    if args.reused {
        m.fresh_urea = Some(false);
    }
    if args.temperature_c.is_some() {
        m.temperature_c = args.temperature_c;
    }
    if args.rh_percent.is_some() {
        m.rh_percent = args.rh_percent;
    }
    if args.notes.is_some() {
        m.notes = args.notes.clone();
    }
    Ok((spec, file))
}

/// The name of a campaign not given one: `study-replication` for the study's own design (its
/// three treatments × 20, randomised), else the design file's stem, else `custom`.
fn default_name(campaign: &rig_config::campaign::Campaign, file: Option<&Path>) -> String {
    let study = CampaignSpec::default().validate();
    let is_study = study.is_ok_and(|s| {
        campaign.treatments == s.treatments
            && campaign.replicates == s.replicates
            && campaign.order == s.order
    });
    if is_study {
        return "study-replication".into();
    }
    file.and_then(|f| f.file_stem())
        .map(|s| s.to_string_lossy().into_owned())
        .filter(|s| !s.is_empty())
        .unwrap_or_else(|| "custom".into())
}

fn clock_seed() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64 ^ u64::from(std::process::id()).rotate_left(32))
        .unwrap_or(1)
}

/// The rig a campaign runs on, and how it is set up.
#[derive(Debug, Clone)]
struct RigSetup<'a> {
    rig: RigChoice,
    speed: ClockMode,
    rig_config: Option<&'a Path>,
    confirm_load: bool,
    /// Arches to inject (simulated rigs only).
    arches: &'a [ArchInjection],
}

impl RigSetup<'_> {
    /// Does the operator confirm each load?
    fn operator_loads(&self) -> bool {
        self.rig == RigChoice::Hardware || self.confirm_load
    }
}

const NOT_REPLAY: &str =
    "--rig replay: campaigns run on sim, sim-factorial or hardware (replay is for rigd record)";

/// `--rig` of a campaign: one word, any rig but `replay`.
fn campaign_rig(kind: &str) -> Result<RigChoice, CliError> {
    if kind == "replay" {
        return Err(CliError::new(NOT_REPLAY));
    }
    RigChoice::parse(&[kind]).map_err(CliError::new)
}

fn check_rig(setup: &RigSetup<'_>) -> Result<(), CliError> {
    if let RigChoice::Replay(_) = setup.rig {
        return Err(CliError::new(NOT_REPLAY));
    }
    if setup.rig == RigChoice::Hardware && !setup.arches.is_empty() {
        return Err(CliError::new(
            "--inject-arch: only the simulated rig arches on request (--rig sim or sim-factorial)",
        ));
    }
    if setup.rig == RigChoice::Hardware && setup.rig_config.is_none() {
        return Err(CliError::new(
            "--rig hardware needs --rig-config RIG.toml (the [devices] of the bench)",
        ));
    }
    Ok(())
}

/// The rig file's settings of the simulated rig: its `[devices.motor]` (speed table, duty
/// limits, ramp) and metering speed, its `[twin]` checked (errors name the file and key).
fn sim_rig_file(path: &Path, cfg: SimRigConfig) -> Result<SimRigConfig, CliError> {
    let rig = super::load_rig_config(path)?;
    rig_config::twin::TwinConfig::load(path).map_err(CliError::new)?;
    Ok(cfg.with_rig_file(&rig))
}

/// The description a hardware rig is stored under: `hardware (RIG.toml)`, the file's full path
/// (so that two runners on one bench are recognised whatever path each was given).
fn hardware_description(path: &Path) -> String {
    let shown = std::fs::canonicalize(path).unwrap_or_else(|_| path.to_path_buf());
    format!("hardware ({})", shown.display())
}

/// Build the hardware rig from a rig configuration, on the real clock, with its hopper load cell
/// and lab environment sensor when configured.
fn hardware_bench(path: &Path, seed: u64) -> Result<Box<dyn Bench>, CliError> {
    let cfg = super::load_rig_config(path)?;
    if !super::declares_devices(path)? {
        return Err(CliError::new(format!(
            "{}: no [devices] section: --rig hardware has nothing real to drive (see `rigd devices --rig-config FILE`)",
            path.display()
        )));
    }
    let mode = ClockMode::Real;
    let rt = mode
        .runtime()
        .map_err(|e| CliError::new(format!("cannot start the runtime: {e}")))?;
    let clock = rt.block_on(async { crate::clock::Clock::start(mode) });
    let (rig, lab) = rt
        .block_on(crate::rig::hardware::build_with_lab(
            &cfg.devices,
            clock,
            seed,
        ))
        .map_err(|e| CliError::new(format!("{}: {e}", path.display())))?;
    let mut bench = RigBench::new(rt, clock, rig, hardware_description(path));
    bench.set_operator_confirms_load(true);
    if let Some(cell) = lab.hopper_load_cell {
        bench.set_hopper_load_cell(cell);
    }
    if let Some(sensor) = lab.environment {
        bench.set_environment_sensor(sensor);
    }
    Ok(Box::new(bench))
}

/// The simulated rig's configuration for a setup (`None` for the hardware rig).
fn sim_config(setup: &RigSetup<'_>, seed: u64) -> Result<Option<SimRigConfig>, CliError> {
    let Some(cfg) = setup.rig.sim_config(seed) else {
        return Ok(None);
    };
    match setup.rig_config {
        Some(path) => sim_rig_file(path, cfg).map(Some),
        None => Ok(Some(cfg)),
    }
}

/// The speed range of the setup's motor, to check the treatments against before anything runs.
fn motor_settings(
    setup: &RigSetup<'_>,
    seed: u64,
) -> Result<crate::devices::MotorSettings, CliError> {
    if let Some(sim) = sim_config(setup, seed)? {
        return Ok(crate::devices::MotorSettings::new(
            sim.speed_table,
            sim.duty_min,
            sim.duty_max,
            sim.ramp_s,
        ));
    }
    match setup.rig_config {
        Some(path) => Ok(crate::devices::MotorSettings::from_config(
            &super::load_rig_config(path)?.devices.motor,
        )),
        None => Err(CliError::new(
            "--rig hardware needs --rig-config RIG.toml (the [devices] of the bench)",
        )),
    }
}

/// Every treatment's speed within the motor's range, before anything moves.
fn check_speeds(
    treatments: &[rig_config::treatment::Treatment],
    motor: &crate::devices::MotorSettings,
) -> Result<(), CliError> {
    for t in treatments {
        motor
            .check_rpm(t.speed_rpm)
            .map_err(|e| CliError::new(format!("treatment {}: {e}", t.name)))?;
    }
    Ok(())
}

/// Build the bench for a rig.
fn make_bench(setup: &RigSetup<'_>, seed: u64) -> Result<Box<dyn Bench>, CliError> {
    check_rig(setup)?;
    if let Some(cfg) = sim_config(setup, seed)? {
        let mut bench = RigBench::sim_with(cfg, setup.speed)
            .map_err(|e| CliError::new(format!("starting the simulated rig: {e}")))?;
        bench.set_operator_confirms_load(setup.confirm_load);
        bench.inject_arches(setup.arches).map_err(CliError::new)?;
        return Ok(Box::new(bench));
    }
    match setup.rig_config {
        Some(path) => hardware_bench(path, seed),
        None => Err(CliError::new(
            "--rig hardware needs --rig-config RIG.toml (the [devices] of the bench)",
        )),
    }
}

/// `procedure.load = "load-cell"` needs a rig with a hopper load cell.
fn check_load_detection(bench: &dyn Bench, procedure: &ProcedureSpec) -> Result<(), CliError> {
    if procedure.load == LoadDetection::LoadCell && !bench.has_hopper_load_cell() {
        return Err(CliError::new(format!(
            "procedure.load: \"load-cell\" needs a hopper load cell, and rig {} has none (use load = \"confirm\")",
            bench.describe()
        )));
    }
    Ok(())
}

fn start(args: RunArgs) -> Result<(), CliError> {
    let choice = RigSetup {
        rig: campaign_rig(&args.rig)?,
        speed: args.speed,
        rig_config: args.rig_config.as_deref(),
        confirm_load: args.confirm_load,
        arches: &args.inject_arch,
    };
    check_rig(&choice)?;
    // Everything is validated before the database is touched.
    let (mut spec, file) = spec_from(&args)?;
    let mut campaign = spec.validate().map_err(CliError::new)?;
    if spec.name.is_none() {
        let name = default_name(&campaign, file.as_deref());
        spec.name = Some(name.clone());
        campaign.name = name;
    }
    let seed = args.seed.or(campaign.seed).unwrap_or_else(clock_seed);
    spec.seed = Some(seed);
    let spec_toml = spec.to_toml().map_err(CliError::new)?;
    let plan = campaign.plan(seed);
    let db_path = args.db.path()?;
    check_speeds(&campaign.treatments, &motor_settings(&choice, seed)?)?;
    let twin = twin_settings(
        args.twin,
        choice.rig_config,
        &campaign.treatments,
        campaign.procedure.collect_s,
    )?;
    refuse_busy_bench(&db_path, &choice)?;
    let shutdown = listen()?;
    // The rig next (a hardware rig opens its ports), then the database: a rig that cannot run
    // the campaign leaves no database behind.
    let bench = make_bench(&choice, seed)?;
    check_load_detection(bench.as_ref(), &campaign.procedure)?;
    let mut store = Store::open(&db_path).map_err(CliError::new)?;
    let rig = bench.describe();
    let id = store
        .create_campaign(&campaign, &spec_toml, seed, &rig, choice.rig.name(), &plan)
        .map_err(CliError::new)?;
    eprintln!(
        "rigd: campaign {id} \"{}\": {} × {} = {}, {} order, seed {seed}, rig {rig}",
        campaign.name,
        report::count(campaign.treatments.len(), "treatment"),
        report::count(campaign.replicates as usize, "replicate"),
        report::count(plan.len(), "run"),
        campaign.order.as_str()
    );
    eprintln!("rigd: database {}", db_path.display());
    drive(
        store,
        &db_path,
        id,
        bench,
        choice.operator_loads(),
        args.json,
        shutdown,
        Alongside {
            options: runner_options(choice.rig_config, twin.is_some())?,
            twin,
        },
    )
}

/// The twin's settings when `--twin` is given: the rig file's `[twin]` and `[twin.prediction]`,
/// every treatment's nominal case checked against what the model covers (before anything is
/// stored).
fn twin_settings(
    wanted: bool,
    rig_config: Option<&Path>,
    treatments: &[rig_config::treatment::Treatment],
    collect_s: f64,
) -> Result<Option<TwinSettings>, CliError> {
    if !wanted {
        return Ok(None);
    }
    let s = TwinSettings::from_rig_file(rig_config).map_err(CliError::new)?;
    s.check(treatments, collect_s).map_err(CliError::new)?;
    Ok(Some(s))
}

/// How the runner judges the runs: the urea's cohesion from the rig file's `[twin]` (none
/// without one), the model refitted to the twin's predictions when the twin runs alongside.
fn runner_options(rig_config: Option<&Path>, twin: bool) -> Result<RunnerOptions, CliError> {
    let materials = match rig_config {
        Some(path) => rig_config::twin::TwinConfig::load(path).map_err(CliError::new)?,
        None => rig_config::twin::TwinConfig::STUDY,
    };
    Ok(RunnerOptions::for_rig(&materials, twin))
}

/// What runs alongside the bench: the runner's options and the twin.
struct Alongside {
    options: RunnerOptions,
    twin: Option<TwinSettings>,
}

/// Listen for SIGINT and SIGTERM: the campaign's shutdown path.
fn listen() -> Result<Shutdown, CliError> {
    Shutdown::listen()
        .map_err(|e| CliError::new(format!("cannot listen for SIGINT and SIGTERM: {e}")))
}

/// Refuse to start a campaign on a bench another live runner of this database drives: a
/// hardware rig of the same rig file. (Each simulated rig is its own: sim campaigns may run
/// side by side.)
fn refuse_busy_bench(db_path: &Path, setup: &RigSetup<'_>) -> Result<(), CliError> {
    if !db_path.exists() || setup.rig != RigChoice::Hardware {
        return Ok(());
    }
    let Some(path) = setup.rig_config else {
        return Ok(());
    };
    let mine = hardware_description(path);
    // A database that cannot be read yet (an empty file, an older schema) has no runner: the
    // campaign's own open creates or migrates it, or says why not.
    let Ok(store) = Store::open_read(db_path) else {
        return Ok(());
    };
    for (c, pid) in store.live_runners().map_err(CliError::new)? {
        if c.rig_kind == "hardware" && c.rig == mine {
            return Err(CliError::new(format!(
                "campaign {} \"{}\" is running on this bench ({}) in {} (runner pid {pid}): wait for it, or pause it with `rigd campaign pause --campaign {} --db {}`",
                c.id,
                c.name,
                c.rig,
                db_path.display(),
                c.id,
                db_path.display()
            )));
        }
    }
    Ok(())
}

fn resume(args: ResumeArgs) -> Result<(), CliError> {
    let db_path = args.target.db.existing()?;
    let store = Store::open(&db_path).map_err(CliError::new)?;
    let id = match args.target.campaign {
        Some(id) => id,
        None => store
            .latest_unfinished()
            .map_err(CliError::new)?
            .ok_or_else(|| {
                CliError::new(format!(
                    "{}: no paused or interrupted campaign to resume",
                    db_path.display()
                ))
            })?,
    };
    let row = store.campaign(id).map_err(CliError::new)?;
    let choice = RigSetup {
        rig: RigChoice::from_stored(&row.rig_kind)
            .map_err(|e| CliError::new(format!("stored campaign {id}: {e}")))?,
        speed: args.speed,
        rig_config: args.rig_config.as_deref(),
        confirm_load: args.confirm_load,
        arches: &args.inject_arch,
    };
    check_rig(&choice)?;
    let campaign = CampaignSpec::from_toml(&row.spec_toml)
        .and_then(|s| s.validate())
        .map_err(|e| CliError::new(format!("stored campaign {id}: {e}")))?;
    check_speeds(&campaign.treatments, &motor_settings(&choice, row.seed)?)?;
    let ran_with_twin = campaign_twin::ran_with_twin(&store, id).map_err(CliError::new)?;
    if ran_with_twin && !args.twin {
        eprintln!("rigd: campaign {id} ran with the digital twin: it goes on with it");
    }
    let twin = twin_settings(
        args.twin || ran_with_twin,
        choice.rig_config,
        &campaign.treatments,
        campaign.procedure.collect_s,
    )?;
    let shutdown = listen()?;
    let bench = make_bench(&choice, row.seed)?;
    check_load_detection(bench.as_ref(), &campaign.procedure)?;
    eprintln!(
        "rigd: resuming campaign {id} \"{}\" ({})",
        row.name,
        row.status.as_str()
    );
    drive(
        store,
        &db_path,
        id,
        bench,
        choice.operator_loads(),
        args.json,
        shutdown,
        Alongside {
            options: runner_options(choice.rig_config, twin.is_some())?,
            twin,
        },
    )
}

/// Lines typed on stdin, read by a background thread; shared by the control and the load
/// prompt (both on the runner's thread).
type Lines = Rc<RefCell<Receiver<String>>>;

fn stdin_lines() -> Lines {
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let mut line = String::new();
        while std::io::stdin().read_line(&mut line).is_ok_and(|n| n > 0) {
            if tx.send(line.trim().to_string()).is_err() {
                break;
            }
            line.clear();
        }
    });
    Rc::new(RefCell::new(rx))
}

/// Control requests typed on stdin between load prompts.
struct LineControl(Lines);

impl Control for LineControl {
    fn poll(&mut self) -> Option<ControlRequest> {
        loop {
            let line = self.0.borrow().try_recv().ok()?;
            match line.as_str() {
                "p" | "pause" => return Some(ControlRequest::PauseAfterRun),
                "n" | "now" | "pause now" => return Some(ControlRequest::PauseNow),
                "a" | "abort" => return Some(ControlRequest::Abort),
                _ => {}
            }
        }
    }
}

/// The operator at the terminal: prompts for each load and waits for Enter on stdin or a
/// `rigd campaign confirm-load` request in the database. `p` or a pause request, `a` or an
/// abort request, answer with an abort of the (not yet started) run, and the request is left in
/// the database for the runner to act on between runs.
struct TerminalOperator {
    lines: Lines,
    db: Store,
    db_path: PathBuf,
    campaign_id: i64,
    /// Set when something failed: the load prompt aborts the run with it.
    error: Option<String>,
    /// The process's shutdown: a signal ends the prompt (the run is stored interrupted).
    shutdown: Shutdown,
}

impl TerminalOperator {
    fn wait(&mut self, since_unix_s: f64) -> Result<OperatorAnswer, crate::store::StoreError> {
        let id = self.campaign_id;
        let mut stdin_open = true;
        loop {
            if let Some(signal) = self.shutdown.requested() {
                return Ok(OperatorAnswer::Abort(signal.reason()));
            }
            if stdin_open {
                let next = self.lines.borrow().try_recv();
                match next {
                    Ok(line) => match line.as_str() {
                        "" | "y" | "yes" | "ok" => {
                            eprintln!("rigd: load confirmed on the terminal");
                            return Ok(OperatorAnswer::Loaded);
                        }
                        "p" | "pause" | "n" => {
                            self.db.request(id, ControlRequest::PauseNow)?;
                        }
                        "a" | "abort" => {
                            self.db.request(id, ControlRequest::Abort)?;
                        }
                        other => eprintln!(
                            "rigd: {other:?}: press Enter once the hopper is loaded (p = pause, a = abort)"
                        ),
                    },
                    Err(TryRecvError::Empty) => {}
                    Err(TryRecvError::Disconnected) => stdin_open = false,
                }
            }
            if self.db.take_load_confirmation(id, since_unix_s)? {
                eprintln!("rigd: load confirmed by rigd campaign confirm-load");
                return Ok(OperatorAnswer::Loaded);
            }
            if let Some(r) = self.db.pending_request(id)? {
                return Ok(OperatorAnswer::Abort(format!(
                    "{} at the load prompt (nothing run; the replicate is repeated)",
                    r.as_str()
                )));
            }
            std::thread::sleep(std::time::Duration::from_millis(50));
        }
    }
}

impl Operator for TerminalOperator {
    fn announce_load(&mut self, charge_kg: f64, what: &str) {
        eprintln!("rigd: {what}");
        eprintln!(
            "rigd: Load {charge_kg:.1} kg of urea into the hopper: the hopper load cell detects it (p = pause, a = abort)"
        );
    }

    fn confirm_load(&mut self, charge_kg: f64, what: &str) -> OperatorAnswer {
        let since = crate::clock::unix_now_s();
        eprintln!("rigd: {what}");
        eprintln!(
            "rigd: Load {charge_kg:.1} kg of urea into the hopper, then press Enter (p = pause, a = abort)"
        );
        eprintln!(
            "rigd: (or from another shell: rigd campaign confirm-load --db {})",
            self.db_path.display()
        );
        match self.wait(since) {
            Ok(a) => a,
            Err(e) => {
                let reason = format!("load prompt: {e}");
                self.error = Some(reason.clone());
                OperatorAnswer::Abort(reason)
            }
        }
    }
}

#[allow(clippy::too_many_arguments)]
fn drive(
    mut store: Store,
    db_path: &Path,
    id: i64,
    mut bench: Box<dyn Bench>,
    operator_loads: bool,
    json: bool,
    shutdown: Shutdown,
    alongside: Alongside,
) -> Result<(), CliError> {
    let Alongside { options, twin } = alongside;
    let mut control_db = Store::open(db_path).map_err(CliError::new)?;
    // The twin watches the database on its own connections and threads (low priority): the
    // acquisition below is the same with or without it.
    let twin = match twin {
        Some(settings) => Some(campaign_twin::start(db_path, id, settings).map_err(CliError::new)?),
        None => None,
    };
    let terminal = std::io::stdin().is_terminal();
    let lines = (terminal || operator_loads).then(stdin_lines);
    let inner: Box<dyn Control> = match &lines {
        Some(l) => {
            if terminal {
                eprintln!(
                    "rigd: type p⏎ to pause after this run, n⏎ to pause now, a⏎ to abort; Ctrl-C stops the motor now (the run is repeated on resume)"
                );
            }
            Box::new(LineControl(Rc::clone(l)))
        }
        None => Box::new(NoControl),
    };
    let mut control = WithShutdown {
        inner,
        shutdown: shutdown.clone(),
    };
    let mut progress = BarProgress::new();
    let mut auto = AutoOperator;
    let mut terminal_operator = match (&lines, operator_loads) {
        (Some(l), true) => Some(TerminalOperator {
            lines: Rc::clone(l),
            db: Store::open(db_path).map_err(CliError::new)?,
            db_path: db_path.to_path_buf(),
            campaign_id: id,
            error: None,
            shutdown: shutdown.clone(),
        }),
        _ => None,
    };
    let operator: &mut dyn Operator = match terminal_operator.as_mut() {
        Some(t) => t,
        None => &mut auto,
    };
    let outcome = run_campaign_with(
        &mut store,
        &mut control_db,
        id,
        RunnerParts {
            bench: bench.as_mut(),
            operator,
            control: &mut control,
            progress: &mut progress,
        },
        &options,
    )
    .map_err(CliError::new)?;
    // The bench goes first: its guard has stopped the motor, its ports close.
    drop(bench);
    if let Some(e) = terminal_operator.as_ref().and_then(|t| t.error.as_ref()) {
        eprintln!("rigd: {e}");
    }
    let resume_hint = format!(
        "rigd campaign resume --db {}",
        report::shell_quote(&db_path.display().to_string())
    );
    if let CampaignOutcome::Interrupted(i) = &outcome {
        // Say it before the report: what the operator needs to know first. Twin runs still
        // going are cancelled (the handle's drop); a resume with --twin runs them again.
        drop(twin);
        return Err(interrupted(id, i, &resume_hint));
    }
    if let Some(t) = twin {
        wait_for_twin(t, &shutdown);
    }
    print_report(&store, id, json)?;
    match outcome {
        CampaignOutcome::Completed => {
            let lacking = report::lacking_valid_runs(&store, id).map_err(CliError::new)?;
            if lacking.is_empty() {
                return Ok(());
            }
            Err(CliError::with_code(
                super::EXIT_TREATMENT_WITHOUT_VALID_RUNS,
                format!(
                    "campaign {id} completed, but {} no valid run: {}",
                    if lacking.len() == 1 {
                        "a treatment has".to_string()
                    } else {
                        format!("{} treatments have", lacking.len())
                    },
                    lacking.join("; ")
                ),
            ))
        }
        CampaignOutcome::Paused(note) => {
            eprintln!("rigd: campaign {id} paused ({note}); go on with: {resume_hint}");
            Ok(())
        }
        CampaignOutcome::Aborted(note) => {
            Err(CliError::new(format!("campaign {id} aborted ({note})")))
        }
        CampaignOutcome::Interrupted(i) => Err(interrupted(id, &i, &resume_hint)),
    }
}

/// Wait for the twin runs still queued or running, with their progress on standard error; a
/// signal cancels them (the campaign's records are complete; the report shows what was stored).
fn wait_for_twin(twin: campaign_twin::CampaignTwin, shutdown: &Shutdown) {
    twin.campaign_ended();
    let pending = twin.status().pending();
    if pending > 0 {
        eprintln!(
            "rigd: waiting for the digital twin ({} queued or running; Ctrl-C skips it)",
            report::count(pending, "run")
        );
    }
    let bar =
        indicatif::ProgressBar::with_draw_target(None, indicatif::ProgressDrawTarget::stderr());
    if let Ok(style) =
        indicatif::ProgressStyle::with_template("{spinner} [{elapsed_precise}] twin: {msg}")
    {
        bar.set_style(style);
    }
    let hidden = bar.is_hidden();
    let mut last = String::new();
    let status = twin.wait(
        std::time::Duration::from_millis(200),
        |s| {
            let line = s.line();
            if hidden {
                // Not a terminal: a line when it changes, at most every few seconds' worth.
                if line != last && !line.contains('%') {
                    eprintln!("rigd: twin: {line}");
                }
            } else {
                bar.set_message(line.clone());
                bar.tick();
            }
            last = line;
        },
        || shutdown.requested().is_some(),
    );
    bar.finish_and_clear();
    if let Some(e) = &status.error {
        eprintln!("rigd: {e}");
    }
    for j in &status.jobs {
        if let campaign_twin::JobState::Failed { error } = &j.state {
            eprintln!("rigd: twin run of {} not stored: {error}", j.treatment);
        }
    }
}

/// The line a signal ends a campaign with, and its exit status (130, 143).
fn interrupted(id: i64, i: &Interruption, resume_hint: &str) -> CliError {
    let what = match i.run_id {
        Some(run) => format!("run {run} interrupted by {}", i.signal.spoken()),
        None => format!(
            "campaign {id} interrupted by {} between runs",
            i.signal.spoken()
        ),
    };
    let motor = match &i.motor_stop {
        Ok(()) => "motor stopped".to_string(),
        Err(e) => format!("motor stop NOT confirmed ({e}): check the bench"),
    };
    CliError::with_code(
        i.signal.exit_code(),
        format!("{what}; {motor}; go on with: {resume_hint}"),
    )
}

/// Print the campaign report (header, statistics, data location).
pub fn print_report(store: &Store, id: i64, json: bool) -> Result<(), CliError> {
    let pairs = report::ordered_masses(store, id).map_err(CliError::new)?;
    let twin = campaign_twin::comparisons(store, id).map_err(CliError::new)?;
    let twin_failures = campaign_twin::failures(store, id).map_err(CliError::new)?;
    if json {
        let c = store.campaign(id).map_err(CliError::new)?;
        let p = store.progress(id).map_err(CliError::new)?;
        let value = serde_json::json!({
            "campaign": {
                "id": c.id, "name": c.name, "status": c.status, "status_note": c.status_note,
                "seed": c.seed, "run_order": c.run_order, "rig": c.rig,
            },
            "progress": p,
            "statistics": report::statistics_json(&pairs),
            "twin": campaign_twin::report_json(&twin, &twin_failures),
            "data": report::data_location(store, id),
        });
        println!(
            "{}",
            serde_json::to_string_pretty(&value).map_err(CliError::new)?
        );
        return Ok(());
    }
    print!("{}", report::header(store, id).map_err(CliError::new)?);
    println!();
    print!("{}", report::statistics_text(&pairs, id));
    println!();
    let twin_text = campaign_twin::report_text(&twin, &twin_failures);
    if !twin_text.is_empty() {
        print!("{twin_text}");
        println!();
    }
    print!("{}", report::footer(store, id));
    if !twin.is_empty() {
        let loc = report::data_location(store, id);
        println!(
            "  rigd export --campaign {id} --csv --series twin --db {}   (the twin's predictions)",
            report::shell_quote(&loc.database)
        );
    }
    Ok(())
}

fn target_id(store: &Store, t: &TargetArgs) -> Result<i64, CliError> {
    match t.campaign {
        Some(id) => super::known_campaign(store, id).map(|()| id),
        None => store
            .latest_unfinished()
            .map_err(CliError::new)?
            .ok_or_else(|| CliError::new("no unfinished campaign (give --campaign ID)")),
    }
}

fn control(t: &TargetArgs, request: ControlRequest) -> Result<(), CliError> {
    let path = t.db.existing()?;
    let mut store = Store::open(&path).map_err(CliError::new)?;
    let id = target_id(&store, t)?;
    store.request(id, request).map_err(CliError::new)?;
    println!("asked campaign {id} to {}", request.as_str());
    Ok(())
}

fn status(t: &TargetArgs) -> Result<(), CliError> {
    let store = Store::open_read(&t.db.existing()?).map_err(CliError::new)?;
    let id = match t.campaign {
        Some(id) => {
            super::known_campaign(&store, id)?;
            id
        }
        None => match store.latest_unfinished().map_err(CliError::new)? {
            Some(id) => id,
            None => store
                .campaigns()
                .map_err(CliError::new)?
                .first()
                .map(|c| c.id)
                .ok_or_else(|| CliError::new("no campaigns in the database"))?,
        },
    };
    print_report(&store, id, false)
}

fn list(a: &DbArgs) -> Result<(), CliError> {
    let store = Store::open_read(&a.existing()?).map_err(CliError::new)?;
    println!(
        "{:>4}  {:<24} {:<12} {:>9}  {:<24} rig",
        "id", "name", "status", "valid", "created"
    );
    for c in store.campaigns().map_err(CliError::new)? {
        let p = store.progress(c.id).map_err(CliError::new)?;
        println!(
            "{:>4}  {:<24} {:<12} {:>4}/{:<4}  {:<24} {}",
            c.id,
            c.name,
            c.status.as_str(),
            p.done,
            p.planned,
            crate::store::iso_utc(c.created_unix_s),
            c.rig
        );
    }
    Ok(())
}

/// indicatif progress: a bar over planned runs with ETA, and the current run's state.
struct BarProgress {
    bar: indicatif::ProgressBar,
    current: String,
}

/// The template of the campaign's progress bar: runs done of planned, ETA, the current run's
/// state with its countdown.
const BAR_TEMPLATE: &str =
    "{spinner} [{elapsed_precise}] {bar:30} {pos}/{len} runs, ETA {eta} {msg}";

impl BarProgress {
    /// The bar on standard error (drawn only when it is a terminal).
    fn new() -> Self {
        Self::with_target(indicatif::ProgressDrawTarget::stderr())
    }

    fn with_target(target: indicatif::ProgressDrawTarget) -> Self {
        let bar = indicatif::ProgressBar::with_draw_target(Some(0), target);
        if let Ok(style) = indicatif::ProgressStyle::with_template(BAR_TEMPLATE) {
            bar.set_style(style);
        }
        Self {
            bar,
            current: String::new(),
        }
    }

    /// A line above the bar (on standard error).
    fn say(&self, line: &str) {
        if self.bar.is_hidden() {
            eprintln!("rigd: {line}");
        } else {
            self.bar.println(format!("rigd: {line}"));
        }
    }
}

impl CampaignProgress for BarProgress {
    fn start(&mut self, planned: u32, done: u32) {
        self.bar.set_length(u64::from(planned));
        self.bar.set_position(u64::from(done));
        self.bar.reset_eta();
    }

    fn run_started(&mut self, planned: &PlannedRow, attempt: u32, run_id: i64) {
        self.current = format!(
            "run {run_id} {} #{}{}",
            planned.treatment,
            planned.replicate,
            if attempt > 1 {
                format!(" (attempt {attempt})")
            } else {
                String::new()
            }
        );
    }

    fn replicate(&mut self, p: ReplicateProgress) {
        let left = p
            .remaining_s
            .map(|s| format!(" {s:.0} s left"))
            .unwrap_or_default();
        self.bar
            .set_message(format!("{}: {}{left}", self.current, p.state.as_str()));
    }

    fn alarm(&mut self, run_id: i64, alarm: &crate::procedure::arch::ArchAlarm) {
        self.say(&format!("run {run_id}: ALARM {}", alarm.message()));
    }

    fn discharge_model(&mut self, words: &str) {
        self.say(&format!("the arch alarm's discharge model: {words}"));
    }

    fn run_finished(&mut self, valid: bool, line: &str) {
        if valid {
            self.bar.inc(1);
        }
        if !valid {
            self.say(line);
        }
    }

    fn finish(&mut self, _outcome: &CampaignOutcome) {
        self.bar.finish_and_clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::procedure::machine::State;

    #[test]
    fn progress_counts_valid_runs_and_counts_the_settling_down() {
        let mut p = BarProgress::with_target(indicatif::ProgressDrawTarget::hidden());
        p.start(60, 2);
        assert_eq!((p.bar.length(), p.bar.position()), (Some(60), 2));
        let planned = PlannedRow {
            id: 9,
            position: 4,
            treatment: "58.33Hz/1.2mm".into(),
            replicate: 3,
            block: 0,
        };
        p.run_started(&planned, 2, 7);
        for (left, shown) in [(149.6, "150"), (120.2, "120"), (0.0, "0")] {
            p.replicate(ReplicateProgress {
                state: State::Settle,
                remaining_s: Some(left),
            });
            assert_eq!(
                p.bar.message(),
                format!("run 7 58.33Hz/1.2mm #3 (attempt 2): settle {shown} s left")
            );
        }
        p.run_finished(true, "ok");
        p.run_finished(false, "run 8: FLAGGED");
        assert_eq!(p.bar.position(), 3, "only valid runs advance the bar");
        assert!(BAR_TEMPLATE.contains("ETA {eta}"));
    }
}
