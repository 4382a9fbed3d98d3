//! `rigd campaign`: run a campaign (default: the study's 3 treatments × 20 replicates) on a rig,
//! and `rigd campaign resume|pause|abort|status|list` to manage stored ones.

use super::CliError;
use crate::campaign::report;
use crate::campaign::{
    run_campaign, CampaignOutcome, CampaignProgress, ChannelControl, Control, NoControl,
    RunnerParts,
};
use crate::clock::ClockMode;
use crate::procedure::bench::{AutoOperator, Bench};
use crate::procedure::driver::ReplicateProgress;
use crate::procedure::rig_bench::RigBench;
use crate::procedure::sim_bench::{SimBench, SimSpeed};
use crate::store::{default_db_path, ControlRequest, PlannedRow, Store};
use rig_config::campaign::{CampaignSpec, RunOrder};
use std::io::IsTerminal;
use std::path::PathBuf;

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
    /// Show a campaign's progress and statistics so far.
    Status(TargetArgs),
    /// List the stored campaigns.
    List(DbArgs),
}

/// The database option.
#[derive(Debug, Clone, clap::Args)]
pub struct DbArgs {
    /// Database file (default: $XDG_DATA_HOME/rigd/rigd.sqlite).
    #[arg(long, value_name = "PATH")]
    pub db: Option<PathBuf>,
}

impl DbArgs {
    /// The database path to use.
    pub fn path(&self) -> Result<PathBuf, CliError> {
        match &self.db {
            Some(p) => Ok(p.clone()),
            None => default_db_path().map_err(CliError::new),
        }
    }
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
    #[arg(long, default_value = "max")]
    pub speed: SimSpeed,
    /// Print the final report as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Options of a new campaign.
#[derive(Debug, Clone, clap::Args)]
pub struct RunArgs {
    /// The rig: `sim` (the simulated rig: motor, accelerometer, balance, metering drive) or
    /// `simple-sim` (a self-contained bench model whose amplitude follows the treatment, for
    /// full-factorial designs).
    #[arg(long, default_value = "sim")]
    pub rig: String,
    /// Simulated rig: virtual clock speed, `max` or a factor (N × real time).
    #[arg(long, default_value = "max")]
    pub speed: SimSpeed,
    /// Seed of the run-order randomisation and of the simulated rig (default: from the clock;
    /// printed and stored either way).
    #[arg(long)]
    pub seed: Option<u64>,
    /// The database.
    #[command(flatten)]
    pub db: DbArgs,
    /// Campaign TOML file (treatments, replicates, order, procedure, metadata).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Campaign name.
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
        Some(Action::Status(a)) => status(&a),
        Some(Action::List(a)) => list(&a),
    }
}

fn spec_from(args: &RunArgs) -> Result<CampaignSpec, CliError> {
    let mut spec = match &args.config {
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
    if spec.name.is_none() {
        spec.name = Some("study-replication".into());
    }
    Ok(spec)
}

fn clock_seed() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64 ^ u64::from(std::process::id()).rotate_left(32))
        .unwrap_or(1)
}

fn check_rig(rig: &str) -> Result<(), CliError> {
    match rig {
        "sim" | "simple-sim" => Ok(()),
        other => Err(CliError::new(format!(
            "--rig {other:?}: unknown rig (available: sim, simple-sim)"
        ))),
    }
}

/// Build the bench for a rig kind.
fn make_bench(
    rig: &str,
    seed: u64,
    speed: SimSpeed,
    collect_s: f64,
) -> Result<Box<dyn Bench>, CliError> {
    check_rig(rig)?;
    if rig == "simple-sim" {
        return Ok(Box::new(SimBench::new(seed, speed, collect_s)));
    }
    let mode = match speed {
        SimSpeed::Max => ClockMode::AsFastAsPossible,
        SimSpeed::Factor(1.0) => ClockMode::Real,
        SimSpeed::Factor(f) => ClockMode::Faster(f),
    };
    RigBench::sim(seed, mode)
        .map(|b| Box::new(b) as Box<dyn Bench>)
        .map_err(|e| CliError::new(format!("starting the simulated rig: {e}")))
}

fn start(args: RunArgs) -> Result<(), CliError> {
    check_rig(&args.rig)?;
    // Everything is validated before the database is touched.
    let mut spec = spec_from(&args)?;
    let campaign = spec.validate().map_err(CliError::new)?;
    let seed = args.seed.or(campaign.seed).unwrap_or_else(clock_seed);
    spec.seed = Some(seed);
    let spec_toml = spec.to_toml().map_err(CliError::new)?;
    let plan = campaign.plan(seed);
    let db_path = args.db.path()?;
    let mut store = Store::open(&db_path).map_err(CliError::new)?;
    let bench = make_bench(&args.rig, seed, args.speed, campaign.procedure.collect_s)?;
    let rig = bench.describe();
    let id = store
        .create_campaign(&campaign, &spec_toml, seed, &rig, &args.rig, &plan)
        .map_err(CliError::new)?;
    eprintln!(
        "rigd: campaign {id} \"{}\": {} treatments × {} replicates = {} runs, {} order, seed {seed}, rig {rig}",
        campaign.name,
        campaign.treatments.len(),
        campaign.replicates,
        plan.len(),
        campaign.order.as_str()
    );
    eprintln!("rigd: database {}", db_path.display());
    drive(store, &db_path, id, bench, args.json)
}

fn resume(args: ResumeArgs) -> Result<(), CliError> {
    let db_path = args.target.db.path()?;
    if !db_path.exists() {
        return Err(CliError::new(format!(
            "database {} does not exist",
            db_path.display()
        )));
    }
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
    check_rig(&row.rig_kind)?;
    let campaign = CampaignSpec::from_toml(&row.spec_toml)
        .and_then(|s| s.validate())
        .map_err(|e| CliError::new(format!("stored campaign {id}: {e}")))?;
    let bench = make_bench(
        &row.rig_kind,
        row.seed,
        args.speed,
        campaign.procedure.collect_s,
    )?;
    eprintln!(
        "rigd: resuming campaign {id} \"{}\" ({})",
        row.name,
        row.status.as_str()
    );
    drive(store, &db_path, id, bench, args.json)
}

fn drive(
    mut store: Store,
    db_path: &std::path::Path,
    id: i64,
    mut bench: Box<dyn Bench>,
    json: bool,
) -> Result<(), CliError> {
    let mut control_db = Store::open(db_path).map_err(CliError::new)?;
    let mut control: Box<dyn Control> = if std::io::stdin().is_terminal() {
        eprintln!(
            "rigd: type p⏎ to pause after this run, n⏎ to pause now, a⏎ to abort; Ctrl-C = crash (resume repeats the run)"
        );
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let mut line = String::new();
            while std::io::stdin().read_line(&mut line).is_ok_and(|n| n > 0) {
                let req = match line.trim() {
                    "p" | "pause" => Some(ControlRequest::PauseAfterRun),
                    "n" | "now" | "pause now" => Some(ControlRequest::PauseNow),
                    "a" | "abort" => Some(ControlRequest::Abort),
                    _ => None,
                };
                if let Some(r) = req {
                    if tx.send(r).is_err() {
                        break;
                    }
                }
                line.clear();
            }
        });
        Box::new(ChannelControl(rx))
    } else {
        Box::new(NoControl)
    };
    let mut progress = BarProgress::new();
    let mut operator = AutoOperator;
    let outcome = run_campaign(
        &mut store,
        &mut control_db,
        id,
        RunnerParts {
            bench: bench.as_mut(),
            operator: &mut operator,
            control: control.as_mut(),
            progress: &mut progress,
        },
    )
    .map_err(CliError::new)?;
    print_report(&store, id, json)?;
    match outcome {
        CampaignOutcome::Completed => Ok(()),
        CampaignOutcome::Paused(note) => {
            eprintln!(
                "rigd: campaign {id} paused ({note}); go on with: rigd campaign resume --db {}",
                db_path.display()
            );
            Ok(())
        }
        CampaignOutcome::Aborted(note) => {
            Err(CliError::new(format!("campaign {id} aborted ({note})")))
        }
    }
}

/// Print the campaign report (header, statistics, data location).
pub fn print_report(store: &Store, id: i64, json: bool) -> Result<(), CliError> {
    let pairs = report::ordered_masses(store, id).map_err(CliError::new)?;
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
    print!("{}", report::footer(store, id));
    Ok(())
}

fn target_id(store: &Store, t: &TargetArgs) -> Result<i64, CliError> {
    match t.campaign {
        Some(id) => Ok(id),
        None => store
            .latest_unfinished()
            .map_err(CliError::new)?
            .ok_or_else(|| CliError::new("no unfinished campaign (give --campaign ID)")),
    }
}

fn control(t: &TargetArgs, request: ControlRequest) -> Result<(), CliError> {
    let path = t.db.path()?;
    if !path.exists() {
        return Err(CliError::new(format!(
            "database {} does not exist",
            path.display()
        )));
    }
    let mut store = Store::open(&path).map_err(CliError::new)?;
    let id = target_id(&store, t)?;
    store.request(id, request).map_err(CliError::new)?;
    println!("asked campaign {id} to {}", request.as_str());
    Ok(())
}

fn status(t: &TargetArgs) -> Result<(), CliError> {
    let store = Store::open_read(&t.db.path()?).map_err(CliError::new)?;
    let id = match t.campaign {
        Some(id) => id,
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
    let store = Store::open_read(&a.path()?).map_err(CliError::new)?;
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

impl BarProgress {
    fn new() -> Self {
        let bar = indicatif::ProgressBar::with_draw_target(
            Some(0),
            indicatif::ProgressDrawTarget::stderr(),
        );
        if let Ok(style) = indicatif::ProgressStyle::with_template(
            "{spinner} [{elapsed_precise}] {bar:30} {pos}/{len} runs, ETA {eta} {msg}",
        ) {
            bar.set_style(style);
        }
        Self {
            bar,
            current: String::new(),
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

    fn run_finished(&mut self, valid: bool, line: &str) {
        if valid {
            self.bar.inc(1);
        }
        if !valid {
            if self.bar.is_hidden() {
                eprintln!("rigd: {line}");
            } else {
                self.bar.println(format!("rigd: {line}"));
            }
        }
    }

    fn finish(&mut self, _outcome: &CampaignOutcome) {
        self.bar.finish_and_clear();
    }
}
