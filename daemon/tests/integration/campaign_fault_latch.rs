//! A motor fault latched by the MCU (it stopped the motor on its own, and refuses the motor until
//! `stop()`) during a campaign: the runner stops the motor first, which clears the latch, pauses
//! the campaign with the fault named, and on resume the replicate is repeated and succeeds (the
//! latch does not make every later replicate fail).
//!
//! The bench is the simulated one with the MCU's latch modelled as the MCU driver behaves
//! (`devices::mcu`: `set_duty`/`duty` fail with the fault until `stop()`).

use rig_config::campaign::CampaignSpec;
use rig_config::treatment::Treatment;
use rig_daemon::campaign::{run_campaign, CampaignOutcome, NoControl, NoProgress, RunnerParts};
use rig_daemon::clock::ClockMode;
use rig_daemon::procedure::bench::{
    AutoOperator, BalanceSample, Bench, BenchError, CaptureResult, Environment,
};
use rig_daemon::procedure::rig_bench::RigBench;
use rig_daemon::store::Store;

const FAULT: &str = "the MCU stopped the motor: motor driver overcurrent";

/// The simulated bench with an MCU motor-fault latch.
struct Latching {
    inner: RigBench,
    /// Drive calls, in order.
    log: Vec<String>,
    /// Latch the fault at this speed poll (counted over the bench's life).
    fault_at_poll: Option<usize>,
    polls: usize,
    latched: bool,
}

impl Latching {
    fn new(seed: u64) -> Self {
        Self {
            inner: RigBench::sim(seed, ClockMode::AsFastAsPossible).unwrap(),
            log: Vec::new(),
            fault_at_poll: None,
            polls: 0,
            latched: false,
        }
    }

    fn check(&self) -> Result<(), BenchError> {
        if self.latched {
            Err(BenchError::new("motor backend mcu", FAULT))
        } else {
            Ok(())
        }
    }
}

impl Bench for Latching {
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
        "latching sim".into()
    }
    fn prepare(&mut self, treatment: &Treatment, run_key: u64) {
        self.log.push("prepare".into());
        self.inner.prepare(treatment, run_key)
    }
    fn simulated_pour_s(&self) -> Option<f64> {
        self.inner.simulated_pour_s()
    }
    fn simulate_loading(&mut self, charge_kg: f64) -> bool {
        self.inner.simulate_loading(charge_kg)
    }
    fn read_balance(&mut self) -> Result<BalanceSample, BenchError> {
        self.inner.read_balance()
    }
    fn hopper_mass_kg(&mut self) -> Result<Option<f64>, BenchError> {
        self.inner.hopper_mass_kg()
    }
    fn set_vibration_rpm(&mut self, rpm: f64) -> Result<(), BenchError> {
        self.log.push(format!("vibration {rpm}"));
        if rpm == 0.0 {
            // `stop()`: acknowledged, clears the latch.
            self.latched = false;
        } else {
            self.check()?;
        }
        self.inner.set_vibration_rpm(rpm)
    }
    fn vibration_speed_rpm(&mut self) -> Result<f64, BenchError> {
        self.polls += 1;
        if self.fault_at_poll == Some(self.polls) {
            self.log.push("FAULT".into());
            self.latched = true;
            self.inner.set_vibration_rpm(0.0)?;
        }
        self.check()?;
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
        self.log.push("start capture".into());
        // The capture reads the motor's duty for the record: it fails while latched.
        self.check()?;
        self.inner.start_capture()
    }
    fn stop_capture(&mut self) -> Result<CaptureResult, BenchError> {
        self.inner.stop_capture()
    }
    fn environment(&mut self) -> Environment {
        self.inner.environment()
    }
}

fn campaign(tag: &str) -> (tempfile::TempDir, Store, Store, i64) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join(format!("{tag}.sqlite"));
    let toml = "replicates = 2\ntreatments = [\"58.33Hz/1.2mm\"]\n[procedure]\nsettle_s = 1\nmax_attempts = 3\n";
    let spec = CampaignSpec::from_toml(toml).unwrap();
    let c = spec.validate().unwrap();
    let mut store = Store::open(&path).unwrap();
    let plan = c.plan(5);
    let id = store
        .create_campaign(&c, &spec.to_toml().unwrap(), 5, "test", "sim", &plan)
        .unwrap();
    let control_db = Store::open(&path).unwrap();
    (dir, store, control_db, id)
}

fn run(store: &mut Store, cdb: &mut Store, id: i64, bench: &mut Latching) -> CampaignOutcome {
    run_campaign(
        store,
        cdb,
        id,
        RunnerParts {
            bench,
            operator: &mut AutoOperator,
            control: &mut NoControl,
            progress: &mut NoProgress,
        },
    )
    .unwrap()
}

/// What the bench was told after the fault, up to the next replicate.
fn after_fault(log: &[String]) -> Vec<String> {
    let at = log
        .iter()
        .position(|l| l == "FAULT")
        .expect("the fault happened");
    log[at + 1..]
        .iter()
        .take_while(|l| *l != "prepare")
        .cloned()
        .collect()
}

#[test]
fn a_latched_motor_fault_stops_the_motor_first_pauses_naming_it_and_resume_repeats_the_run() {
    let (_dir, mut store, mut cdb, id) = campaign("latch");
    let mut bench = Latching::new(5);
    // Well into the first replicate (the motor is up by then).
    bench.fault_at_poll = Some(40);
    let out = run(&mut store, &mut cdb, id, &mut bench);
    match &out {
        CampaignOutcome::Paused(note) => assert!(note.contains(FAULT), "{note}"),
        other => panic!("expected a pause naming the fault, got {other:?}"),
    }
    // The motor was stopped before anything else, and that cleared the latch.
    let after = after_fault(&bench.log);
    assert_eq!(
        after.first().map(String::as_str),
        Some("vibration 0"),
        "{after:?}"
    );
    assert!(
        !after
            .iter()
            .any(|l| l.starts_with("metering") && l != "metering 0"),
        "{after:?}"
    );
    assert!(!bench.latched);
    let runs = store.runs(Some(id)).unwrap();
    assert_eq!(runs.len(), 1);
    assert_eq!(runs[0].status, "aborted");

    // Resume: the aborted replicate runs again (attempt 2) and both replicates complete.
    let out = run(&mut store, &mut cdb, id, &mut bench);
    assert_eq!(out, CampaignOutcome::Completed);
    let runs = store.runs(Some(id)).unwrap();
    let completed = runs.iter().filter(|r| r.status == "completed").count();
    assert_eq!(completed, 2, "{runs:?}");
}

#[test]
fn a_fault_latched_before_the_run_aborts_at_the_first_drive_command_and_does_not_start_the_wheel() {
    let (_dir, mut store, mut cdb, id) = campaign("prelatched");
    let mut bench = Latching::new(6);
    // Latched while idle (e.g. between runs): the first start of the motor fails with it.
    bench.latched = true;
    bench.log.push("FAULT".into());
    let out = run(&mut store, &mut cdb, id, &mut bench);
    match &out {
        CampaignOutcome::Paused(note) => assert!(note.contains(FAULT), "{note}"),
        other => panic!("expected a pause naming the fault, got {other:?}"),
    }
    let drives: Vec<&String> = bench
        .log
        .iter()
        .filter(|l| l.starts_with("vibration") || l.starts_with("metering"))
        .collect();
    // The failed start, then the stop (motor first), and the wheel never ran.
    assert_eq!(
        drives.first().map(|s| s.as_str()),
        Some("vibration 3500"),
        "{drives:?}"
    );
    assert_eq!(
        drives.get(1).map(|s| s.as_str()),
        Some("vibration 0"),
        "{drives:?}"
    );
    assert!(!drives
        .iter()
        .any(|l| l.starts_with("metering") && *l != "metering 0"));
    assert!(!bench.latched, "the stop clears the latch");
    let out = run(&mut store, &mut cdb, id, &mut bench);
    assert_eq!(out, CampaignOutcome::Completed);
}

#[test]
fn a_capture_that_fails_on_the_latch_never_starts_the_metering_wheel() {
    let (_dir, mut store, mut cdb, id) = campaign("capture");
    // The fault latches just as the capture starts (StartCapture, then StartMetering).
    let mut latch_on_capture = LatchOnCapture(Latching::new(7));
    let out = run_campaign(
        &mut store,
        &mut cdb,
        id,
        RunnerParts {
            bench: &mut latch_on_capture,
            operator: &mut AutoOperator,
            control: &mut NoControl,
            progress: &mut NoProgress,
        },
    )
    .unwrap();
    let bench = latch_on_capture.0;
    assert!(
        matches!(out, CampaignOutcome::Paused(ref n) if n.contains(FAULT)),
        "{out:?}"
    );
    let at = bench.log.iter().position(|l| l == "start capture").unwrap();
    let next: Vec<&String> = bench.log[at + 1..].iter().collect();
    assert_eq!(
        next.first().map(|s| s.as_str()),
        Some("vibration 0"),
        "{next:?}"
    );
    assert!(
        !next
            .iter()
            .any(|l| l.starts_with("metering") && *l != "metering 0"),
        "{next:?}"
    );
}

/// Latches the fault as the capture starts.
struct LatchOnCapture(Latching);

impl Bench for LatchOnCapture {
    fn now_s(&self) -> f64 {
        self.0.now_s()
    }
    fn wait_until(&mut self, t_s: f64) {
        self.0.wait_until(t_s)
    }
    fn poll_period_s(&self) -> f64 {
        self.0.poll_period_s()
    }
    fn describe(&self) -> String {
        self.0.describe()
    }
    fn prepare(&mut self, treatment: &Treatment, run_key: u64) {
        self.0.prepare(treatment, run_key)
    }
    fn simulated_pour_s(&self) -> Option<f64> {
        self.0.simulated_pour_s()
    }
    fn simulate_loading(&mut self, charge_kg: f64) -> bool {
        self.0.simulate_loading(charge_kg)
    }
    fn read_balance(&mut self) -> Result<BalanceSample, BenchError> {
        self.0.read_balance()
    }
    fn hopper_mass_kg(&mut self) -> Result<Option<f64>, BenchError> {
        self.0.hopper_mass_kg()
    }
    fn set_vibration_rpm(&mut self, rpm: f64) -> Result<(), BenchError> {
        self.0.set_vibration_rpm(rpm)
    }
    fn vibration_speed_rpm(&mut self) -> Result<f64, BenchError> {
        self.0.vibration_speed_rpm()
    }
    fn set_metering_rpm(&mut self, rpm: f64) -> Result<(), BenchError> {
        self.0.set_metering_rpm(rpm)
    }
    fn metering_speed_rpm(&mut self) -> Result<f64, BenchError> {
        self.0.metering_speed_rpm()
    }
    fn start_capture(&mut self) -> Result<(), BenchError> {
        self.0.latched = true;
        self.0.start_capture()
    }
    fn stop_capture(&mut self) -> Result<CaptureResult, BenchError> {
        self.0.stop_capture()
    }
    fn environment(&mut self) -> Environment {
        self.0.environment()
    }
}
