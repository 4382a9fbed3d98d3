//! The campaign runner against the simulated bench, through the library: pause now, pause after
//! the run, abort, flagged runs, device faults, resume; and the study's campaign on the simulated
//! rig lands in the sampling bands of the study's bench results.

use crate::support::rigd::temp_dir;
use rig_config::campaign::CampaignSpec;
use rig_config::treatment::Treatment;
use rig_daemon::campaign::{
    run_campaign, CampaignOutcome, CampaignRunError, Control, NoControl, NoProgress, RunnerParts,
};
use rig_daemon::clock::ClockMode;
use rig_daemon::procedure::bench::{
    AutoOperator, BalanceSample, Bench, BenchError, CaptureResult, Environment,
};
use rig_daemon::procedure::rig_bench::RigBench;
use rig_daemon::rig::sim::AmplitudeSource;
use rig_daemon::rig::RigChoice;
use rig_daemon::store::{ControlRequest, Store};

fn new_campaign(path: &std::path::Path, toml: &str, seed: u64) -> (Store, Store, i64) {
    let spec = CampaignSpec::from_toml(toml).unwrap();
    let c = spec.validate().unwrap();
    let mut store = Store::open(path).unwrap();
    let plan = c.plan(seed);
    let id = store
        .create_campaign(&c, &spec.to_toml().unwrap(), seed, "test", "sim", &plan)
        .unwrap();
    let control_db = Store::open(path).unwrap();
    (store, control_db, id)
}

/// Sends `request` on the `at`-th poll.
struct After {
    polls: usize,
    at: usize,
    request: ControlRequest,
}

impl Control for After {
    fn poll(&mut self) -> Option<ControlRequest> {
        self.polls += 1;
        (self.polls == self.at).then_some(self.request)
    }
}

/// A bench around the simulated rig (`sim-factorial`: amplitude from the treatment, lab probe)
/// that logs drive commands and can misbehave.
struct Wrapped {
    inner: RigBench,
    log: Vec<String>,
    amplitude_scale: f64,
    balance_fails_after: Option<usize>,
    balance_reads: usize,
}

impl Wrapped {
    fn new(seed: u64) -> Self {
        Self {
            inner: RigBench::sim_with(
                RigChoice::Sim(AmplitudeSource::Treatment)
                    .sim_config(seed)
                    .unwrap(),
                ClockMode::AsFastAsPossible,
            )
            .unwrap(),
            log: Vec::new(),
            amplitude_scale: 1.0,
            balance_fails_after: None,
            balance_reads: 0,
        }
    }
}

impl Bench for Wrapped {
    fn now_s(&self) -> f64 {
        self.inner.now_s()
    }
    fn wait_until(&mut self, t_s: f64) {
        self.inner.wait_until(t_s)
    }
    fn poll_period_s(&self) -> f64 {
        self.inner.poll_period_s()
    }
    fn describe(&self) -> String {
        "wrapped sim".into()
    }
    fn prepare(&mut self, treatment: &Treatment, run_key: u64) {
        self.inner.prepare(treatment, run_key)
    }
    fn simulated_pour_s(&self) -> Option<f64> {
        self.inner.simulated_pour_s()
    }
    fn simulate_loading(&mut self, charge_kg: f64) -> bool {
        self.inner.simulate_loading(charge_kg)
    }
    fn read_balance(&mut self) -> Result<BalanceSample, BenchError> {
        self.balance_reads += 1;
        if self
            .balance_fails_after
            .is_some_and(|n| self.balance_reads > n)
        {
            return Err(BenchError::new("balance", "no reply"));
        }
        self.inner.read_balance()
    }
    fn hopper_mass_kg(&mut self) -> Result<Option<f64>, BenchError> {
        self.inner.hopper_mass_kg()
    }
    fn set_vibration_rpm(&mut self, rpm: f64) -> Result<(), BenchError> {
        self.log.push(format!("vibration {rpm}"));
        self.inner.set_vibration_rpm(rpm)
    }
    fn vibration_speed_rpm(&mut self) -> Result<f64, BenchError> {
        self.inner.vibration_speed_rpm()
    }
    fn set_metering_rpm(&mut self, rpm: f64) -> Result<(), BenchError> {
        self.log.push(format!("metering {rpm}"));
        self.inner.set_metering_rpm(rpm)
    }
    fn metering_speed_rpm(&mut self) -> Result<f64, BenchError> {
        self.inner.metering_speed_rpm()
    }
    fn start_capture(&mut self) -> Result<(), BenchError> {
        self.inner.start_capture()
    }
    fn stop_capture(&mut self) -> Result<CaptureResult, BenchError> {
        let mut c = self.inner.stop_capture()?;
        c.excitation.amplitude_mm = c.excitation.amplitude_mm.map(|a| a * self.amplitude_scale);
        Ok(c)
    }
    fn environment(&mut self) -> Environment {
        self.inner.environment()
    }
}

fn run(
    store: &mut Store,
    control_db: &mut Store,
    id: i64,
    bench: &mut dyn Bench,
    control: &mut dyn Control,
) -> Result<CampaignOutcome, CampaignRunError> {
    run_campaign(
        store,
        control_db,
        id,
        RunnerParts {
            bench,
            operator: &mut AutoOperator,
            control,
            progress: &mut NoProgress,
        },
    )
}

const SMALL: &str = "replicates = 2\n[procedure]\nsettle_s = 5\n";

#[test]
fn pause_now_aborts_the_run_motor_first_and_resume_repeats_it() {
    let tmp = temp_dir("pause-now");
    let path = tmp.path().join("rigd.sqlite");
    let (mut store, mut cdb, id) = new_campaign(&path, SMALL, 3);
    let mut bench = Wrapped::new(3);
    // Polls happen every 0.1 s of virtual time: poll 600 is inside the second run.
    let mut control = After {
        polls: 0,
        at: 600,
        request: ControlRequest::PauseNow,
    };
    let out = run(&mut store, &mut cdb, id, &mut bench, &mut control).unwrap();
    assert!(
        matches!(out, CampaignOutcome::Paused(ref n) if n.contains("repeated")),
        "{out:?}"
    );
    let runs = store.runs(Some(id)).unwrap();
    let aborted: Vec<_> = runs.iter().filter(|r| r.status == "aborted").collect();
    assert_eq!(aborted.len(), 1);
    // Whatever ran was stopped, vibration before metering.
    let stops: Vec<_> = bench.log.iter().rev().take(2).collect();
    assert_eq!(stops, ["metering 0", "vibration 0"]);
    let c = store.campaign(id).unwrap();
    assert_eq!(c.status.as_str(), "paused");

    let aborted_position = aborted[0].position;
    let out = run(&mut store, &mut cdb, id, &mut bench, &mut NoControl).unwrap();
    assert_eq!(out, CampaignOutcome::Completed);
    let runs = store.runs(Some(id)).unwrap();
    let repeat = runs
        .iter()
        .find(|r| r.position == aborted_position && r.status == "completed")
        .expect("the aborted replicate is repeated");
    assert_eq!(repeat.attempt, 2);
    let p = store.progress(id).unwrap();
    assert_eq!(p.done, 6);
    assert_eq!(p.planned, 6);
    assert_eq!(store.valid_masses(id).unwrap().len(), 6);
}

#[test]
fn pause_after_run_finishes_the_run_first() {
    let tmp = temp_dir("pause-after");
    let path = tmp.path().join("rigd.sqlite");
    let (mut store, mut cdb, id) = new_campaign(&path, SMALL, 4);
    let mut bench = Wrapped::new(4);
    let mut control = After {
        polls: 0,
        at: 100,
        request: ControlRequest::PauseAfterRun,
    };
    let out = run(&mut store, &mut cdb, id, &mut bench, &mut control).unwrap();
    assert!(matches!(out, CampaignOutcome::Paused(_)));
    let runs = store.runs(Some(id)).unwrap();
    assert_eq!(runs.len(), 1);
    assert_eq!(runs[0].status, "completed");
    assert_eq!(runs[0].state, "done");
}

#[test]
fn abort_ends_the_campaign_for_good() {
    let tmp = temp_dir("abort");
    let path = tmp.path().join("rigd.sqlite");
    let (mut store, mut cdb, id) = new_campaign(&path, SMALL, 5);
    let mut bench = Wrapped::new(5);
    let mut control = After {
        polls: 0,
        at: 1000,
        request: ControlRequest::Abort,
    };
    let out = run(&mut store, &mut cdb, id, &mut bench, &mut control).unwrap();
    assert!(matches!(out, CampaignOutcome::Aborted(_)));
    assert_eq!(store.campaign(id).unwrap().status.as_str(), "aborted");
    let err = run(&mut store, &mut cdb, id, &mut bench, &mut NoControl).unwrap_err();
    assert!(
        err.to_string().contains("aborted: nothing to resume"),
        "{err}"
    );
}

#[test]
fn requests_from_another_connection_are_seen() {
    let tmp = temp_dir("db-request");
    let path = tmp.path().join("rigd.sqlite");
    let (mut store, mut cdb, id) = new_campaign(&path, SMALL, 6);
    let mut other = Store::open(&path).unwrap();
    other.request(id, ControlRequest::PauseAfterRun).unwrap();
    let mut bench = Wrapped::new(6);
    // claim() discards requests made before the runner started; make one after.
    let mut control = After {
        polls: 0,
        at: 0,
        request: ControlRequest::Abort,
    };
    let out = run(&mut store, &mut cdb, id, &mut bench, &mut control).unwrap();
    assert_eq!(out, CampaignOutcome::Completed);
    // Now a request while paused-between-runs is honoured at the next run boundary.
    let (mut store2, mut cdb2, id2) = new_campaign(&path, SMALL, 7);
    struct Requester {
        store: Store,
        id: i64,
        polls: usize,
    }
    impl Control for Requester {
        fn poll(&mut self) -> Option<ControlRequest> {
            self.polls += 1;
            if self.polls == 50 {
                self.store
                    .request(self.id, ControlRequest::PauseNow)
                    .unwrap();
            }
            None
        }
    }
    let mut req = Requester {
        store: Store::open(&path).unwrap(),
        id: id2,
        polls: 0,
    };
    let out = run(&mut store2, &mut cdb2, id2, &mut bench, &mut req).unwrap();
    assert!(matches!(out, CampaignOutcome::Paused(_)), "{out:?}");
    assert_eq!(store2.runs(Some(id2)).unwrap()[0].status, "aborted");
}

#[test]
fn out_of_tolerance_runs_are_flagged_kept_and_repeated() {
    let tmp = temp_dir("flagged");
    let path = tmp.path().join("rigd.sqlite");
    let (mut store, mut cdb, id) = new_campaign(
        &path,
        "replicates = 1\ntreatments = [\"58.33Hz/1.2mm\", \"no-vibration\"]\n[procedure]\nsettle_s = 1\nmax_attempts = 2\n",
        8,
    );
    let mut bench = Wrapped::new(8);
    bench.amplitude_scale = 0.5;
    let out = run(&mut store, &mut cdb, id, &mut bench, &mut NoControl).unwrap();
    assert_eq!(out, CampaignOutcome::Completed);
    let runs = store.runs(Some(id)).unwrap();
    let vib: Vec<_> = runs
        .iter()
        .filter(|r| r.treatment == "58.33Hz/1.2mm")
        .collect();
    assert_eq!(vib.len(), 2, "repeated up to max_attempts");
    assert!(vib
        .iter()
        .all(|r| r.flagged == Some(true) && r.mass_g.is_some()));
    let masses = store.valid_masses(id).unwrap();
    assert_eq!(masses.len(), 1);
    assert_eq!(masses[0].0, "no-vibration");
    let p = store.progress(id).unwrap();
    assert_eq!((p.done, p.planned, p.flagged), (1, 2, 2));
    let row = store.run_row(vib[0].id).unwrap();
    let reasons = row
        .columns
        .iter()
        .position(|c| c == "flag_reasons")
        .unwrap();
    assert!(row.rows[0][reasons].as_str().unwrap().contains("amplitude"));
}

#[test]
fn a_device_fault_aborts_the_run_and_pauses_the_campaign() {
    let tmp = temp_dir("fault");
    let path = tmp.path().join("rigd.sqlite");
    let (mut store, mut cdb, id) = new_campaign(
        &path,
        "replicates = 1\ntreatments = [\"58.33Hz/1.2mm\"]\n[procedure]\nsettle_s = 1\n",
        9,
    );
    let mut bench = Wrapped::new(9);
    bench.balance_fails_after = Some(20);
    let out = run(&mut store, &mut cdb, id, &mut bench, &mut NoControl).unwrap();
    assert!(
        matches!(out, CampaignOutcome::Paused(ref n) if n.contains("balance")),
        "{out:?}"
    );
    let runs = store.runs(Some(id)).unwrap();
    assert_eq!(runs[0].status, "aborted");
    assert_eq!(bench.log.last().map(String::as_str), Some("metering 0"));
    assert!(bench.log.iter().any(|l| l == "vibration 0"));
    // The data taken before the fault are kept.
    assert!(!store.balance_series(runs[0].id).unwrap().is_empty());
    let tr = store.transitions(runs[0].id).unwrap();
    assert_eq!(tr.last().unwrap().to, "aborted");
    assert!(tr
        .last()
        .unwrap()
        .reason
        .as_deref()
        .unwrap()
        .contains("no reply"));
}

#[test]
fn a_replicate_follows_the_protocol_and_collects_exactly_30_s() {
    let tmp = temp_dir("protocol");
    let path = tmp.path().join("rigd.sqlite");
    let (mut store, mut cdb, id) = new_campaign(
        &path,
        "replicates = 1\ntreatments = [\"29.17Hz/0.2mm\"]\n",
        10,
    );
    let mut bench = Wrapped::new(10);
    run(&mut store, &mut cdb, id, &mut bench, &mut NoControl).unwrap();
    let run_id = store.runs(Some(id)).unwrap()[0].id;
    let tr = store.transitions(run_id).unwrap();
    let states: Vec<&str> = tr.iter().map(|t| t.to.as_str()).collect();
    assert_eq!(
        states,
        [
            "await-load",
            "settle",
            "tare",
            "spin-up",
            "collect",
            "stopping",
            "await-stable",
            "record",
            "done"
        ]
    );
    assert!(tr.windows(2).all(|w| w[0].t_unix_s <= w[1].t_unix_s));
    let at = |s: &str| tr.iter().find(|t| t.to == s).unwrap().t_unix_s;
    assert!((at("tare") - at("settle") - 150.0).abs() < 1e-6);
    assert!((at("stopping") - at("collect") - 30.0).abs() < 1e-6);
    let row = store.run_row(run_id).unwrap();
    let get = |c: &str| row.rows[0][row.columns.iter().position(|x| x == c).unwrap()].clone();
    let mass = get("mass_g").as_f64().unwrap();
    let tare = get("tare_g").as_f64().unwrap();
    let fin = get("final_g").as_f64().unwrap();
    assert!((mass - (fin - tare)).abs() < 1e-9);
    assert!(mass > 400.0 && mass < 600.0, "{mass}");
    assert!(get("discharge_cv_percent").as_f64().unwrap() > 0.0);
    assert!((get("achieved_speed_rpm").as_f64().unwrap() - 1750.0).abs() < 30.0);
    assert!(get("temperature_c").as_f64().is_some());
    assert!(get("software_version")
        .as_str()
        .unwrap()
        .starts_with("rigd "));
    // The files: the accelerometer capture (rig-capture/1, 30 s at ~198.6 Hz, hex) and the
    // analysis report it gave.
    let captures = get("captures");
    let files: Vec<&str> = captures.as_str().unwrap().split(';').collect();
    assert_eq!(files.len(), 2, "{files:?}");
    let accel = files.iter().find(|f| f.ends_with("-accel.jsonl")).unwrap();
    let bytes = std::fs::metadata(accel).unwrap().len();
    assert!(bytes > 2 * 20 * 5000, "{bytes}");
    let report = files
        .iter()
        .find(|f| f.ends_with("-analysis.json"))
        .unwrap();
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(report).unwrap()).unwrap();
    assert_eq!(
        get("measured_amplitude_mm").as_f64(),
        report["amplitude_mm"].as_f64()
    );
    let a = report["amplitude_mm"].as_f64().unwrap();
    assert!((a - 0.2).abs() < 0.02, "{a} mm");
    assert!(store.rate_curve(run_id).unwrap().len() >= 25);
}

/// A database made by an older rigd (schema 2) is migrated on the first write open, its data
/// kept; reading commands refuse to migrate it.
#[test]
fn an_older_schema_is_migrated_keeping_its_data() {
    use rig_daemon::store::schema::MIGRATIONS;
    let tmp = temp_dir("migrate");
    let path = tmp.path().join("rigd.sqlite");
    {
        let conn = rusqlite::Connection::open(&path).unwrap();
        for (i, sql) in MIGRATIONS.iter().take(2).enumerate() {
            conn.execute_batch(sql).unwrap();
            conn.pragma_update(None, "user_version", i as i64 + 1)
                .unwrap();
        }
        conn.execute_batch(
            "INSERT INTO campaigns (id, name, created_unix_s, status, run_order, seed, replicates,
                spec_toml, config_version, software_version, rig, rig_kind)
             VALUES (1, 'old', 0, 'completed', 'listed', 7, 1, 'replicates = 1', 'fnv1a:0',
                'rigd 0.0.1', 'sim', 'sim');",
        )
        .unwrap();
    }
    let err = Store::open_read(&path).unwrap_err().to_string();
    assert!(err.contains("schema version 2 is older than"), "{err}");
    let store = Store::open(&path).unwrap();
    assert_eq!(store.schema_version().unwrap(), MIGRATIONS.len() as i64);
    let c = store.campaign(1).unwrap();
    assert_eq!((c.name.as_str(), c.seed), ("old", 7));
    drop(store);
    let conn = rusqlite::Connection::open(&path).unwrap();
    let columns: Vec<String> = conn
        .prepare("SELECT name FROM pragma_table_info('runs')")
        .unwrap()
        .query_map([], |r| r.get(0))
        .unwrap()
        .collect::<Result<_, _>>()
        .unwrap();
    for col in [
        "measured_speed_rpm",
        "live_amplitude_mm",
        "temperature_source",
    ] {
        assert!(columns.iter().any(|c| c == col), "no column {col}");
    }
    assert!(Store::open_read(&path).is_ok());
}

/// The study's campaign on the simulated rig (`rigd campaign --rig sim`: closed-loop motor,
/// measured excitation, weighed masses; 3 treatments × 20 replicates, seed 42) lands each
/// treatment's mean and SD within the sampling bands of the study's bench results (Table 14 of
/// Wu, Gao, Wang, Agronomy 2026, 16, 1728), the bands worked out here from the study's SD and n.
#[test]
fn a_simulated_study_campaign_lands_in_the_sampling_bands_of_table_14() {
    // Table 14: treatment, mean g, sample SD g (20 replicates each).
    const TABLE_14: [(&str, f64, f64); 3] = [
        ("58.33Hz/1.2mm", 566.808, 20.565),
        ("29.17Hz/0.2mm", 492.435, 17.630),
        ("no-vibration", 464.305, 19.980),
    ];
    // Two-sided 99.9 % standard-normal quantile.
    const Z: f64 = 3.2905;
    let tmp = temp_dir("table-14");
    let path = tmp.path().join("rigd.sqlite");
    let (mut store, mut cdb, id) = new_campaign(&path, "[procedure]\nsettle_s = 5\n", 42);
    let mut bench = RigBench::sim(42, ClockMode::AsFastAsPossible).unwrap();
    let out = run(&mut store, &mut cdb, id, &mut bench, &mut NoControl).unwrap();
    assert_eq!(out, CampaignOutcome::Completed);
    let masses = store.valid_masses(id).unwrap();
    assert_eq!(masses.len(), 60);
    for (name, mu, sigma) in TABLE_14 {
        let x: Vec<f64> = masses
            .iter()
            .filter(|(t, _)| t == name)
            .map(|(_, m)| *m)
            .collect();
        let n = x.len() as f64;
        assert_eq!(n, 20.0, "{name}");
        let mean = x.iter().sum::<f64>() / n;
        let sd = (x.iter().map(|m| (m - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
        // The mean of n normal draws: μ ± z σ/√n.
        let half = Z * sigma / n.sqrt();
        assert!(
            (mean - mu).abs() < half,
            "{name}: mean {mean:.3} g outside {mu} ± {half:.3} g"
        );
        // The SD: (n−1)s²/σ² is χ²(n−1); its quantiles by Wilson–Hilferty,
        // k (1 − 2/(9k) ± z √(2/(9k)))³.
        let k = n - 1.0;
        let q = |z: f64| k * (1.0 - 2.0 / (9.0 * k) + z * (2.0 / (9.0 * k)).sqrt()).powi(3);
        let (lo, hi) = (sigma * (q(-Z) / k).sqrt(), sigma * (q(Z) / k).sqrt());
        assert!(
            sd > lo && sd < hi,
            "{name}: SD {sd:.3} g outside {lo:.3}–{hi:.3} g"
        );
    }
}
