//! The simulated rig through the acquisition core: closed loop, motor guard, capture contents;
//! and every simulated source weighs what the one discharge model gives.

use rig_daemon::acquisition::{record, RecordPlan};
use rig_daemon::clock::{Clock, ClockMode};
use rig_daemon::devices::{MotorGuard, MotorSettings};
use rig_daemon::rig::sim::SimRigConfig;
use rig_daemon::rig::Rig;

fn run_sim(
    seconds: f64,
    rpm: f64,
    closed_loop: bool,
    out: &std::path::Path,
) -> (rig_daemon::acquisition::RecordSummary, f64, f64) {
    let rt = ClockMode::AsFastAsPossible.runtime().unwrap();
    rt.block_on(async {
        let clock = Clock::start(ClockMode::AsFastAsPossible);
        let mut rig = Rig::sim(SimRigConfig::default(), clock);
        let (_tx, rx) = tokio::sync::watch::channel(false);
        let plan = RecordPlan {
            seconds,
            target_rpm: rpm,
            metering_rpm: 30.0,
            closed_loop,
            ..RecordPlan::default()
        };
        let bench = rig.bench.clone().unwrap();
        // Probe the true speed just before the end through a side task.
        let probe = tokio::spawn({
            let bench = bench.clone();
            async move {
                clock.sleep_s(seconds - 0.5).await;
                bench.motor_rpm()
            }
        });
        let summary = record(&mut rig, &plan, out, clock, rx).await.unwrap();
        let true_rpm = probe.await.unwrap();
        (summary, true_rpm, bench.duty())
    })
}

#[test]
fn closed_loop_holds_3500_within_35_rpm() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run.jsonl");
    let (s, true_rpm, duty_after) = run_sim(20.0, 3500.0, true, &out);
    assert!(s.samples > 19 * 195, "{}", s.samples);
    let achieved = s.achieved_rpm.unwrap();
    assert!((achieved - 3500.0).abs() <= 35.0, "achieved {achieved}");
    assert!(
        s.max_error_rpm.unwrap() <= 35.0,
        "max error {:?}",
        s.max_error_rpm
    );
    // The truth, not just the estimate: the simulated motor (which slips 1.5 % under the table).
    assert!((true_rpm - 3500.0).abs() <= 35.0, "true {true_rpm}");
    assert_eq!(duty_after, 0.0, "motor stopped at the end");
    // Amplitude grows to about 1.2 mm (the estimate leaves clipped samples out).
    let last = s.estimates.last().unwrap();
    let a = last.amplitude_mm.unwrap();
    assert!((a - 1.2).abs() < 0.15, "amplitude {a}");
    let text = std::fs::read_to_string(&out).unwrap();
    let first: serde_json::Value = serde_json::from_str(text.lines().next().unwrap()).unwrap();
    assert_eq!(first["capture"], "rig-capture/1");
    assert_eq!(first["rate_hz"], 200.0);
    assert!(
        text.lines()
            .filter(|l| l.contains("\"dev\":\"control\""))
            .count()
            >= 19
    );
    assert!(text.lines().any(|l| l.contains("\"dev\":\"balance\"")));
}

#[test]
fn open_loop_misses_the_target_by_the_slip() {
    let dir = tempfile::tempdir().unwrap();
    let (s, true_rpm, _) = run_sim(8.0, 3500.0, false, &dir.path().join("run.jsonl"));
    // Without trimming the motor runs 1.5 % under the table: about 3447 r/min.
    assert!((true_rpm - 3447.5).abs() < 10.0, "{true_rpm}");
    let achieved = s.achieved_rpm.unwrap();
    assert!((achieved - 3447.5).abs() < 15.0, "{achieved}");
}

#[test]
fn guard_stops_motor_on_panic() {
    let rt = ClockMode::AsFastAsPossible.runtime().unwrap();
    rt.block_on(async {
        let clock = Clock::start(ClockMode::AsFastAsPossible);
        let rig = Rig::sim(SimRigConfig::default(), clock);
        let bench = rig.bench.clone().unwrap();
        let mut motor = rig.motor;
        let task = tokio::spawn(async move {
            let _guard = MotorGuard::new(motor.stopper());
            motor.set_target_rpm(3500.0, &clock).await.unwrap();
            clock.sleep_s(1.0).await;
            panic!("something went wrong mid-run");
        });
        let joined = task.await;
        assert!(joined.unwrap_err().is_panic());
        assert_eq!(bench.duty(), 0.0);
    });
}

#[test]
fn stop_signal_ends_run_and_stops_motor() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run.jsonl");
    let rt = ClockMode::AsFastAsPossible.runtime().unwrap();
    rt.block_on(async {
        let clock = Clock::start(ClockMode::AsFastAsPossible);
        let mut rig = Rig::sim(SimRigConfig::default(), clock);
        let bench = rig.bench.clone().unwrap();
        let (tx, rx) = tokio::sync::watch::channel(false);
        tokio::spawn(async move {
            clock.sleep_s(5.0).await;
            let _ = tx.send(true);
        });
        let plan = RecordPlan {
            seconds: 60.0,
            target_rpm: 3500.0,
            ..RecordPlan::default()
        };
        let s = record(&mut rig, &plan, &out, clock, rx).await.unwrap();
        assert!(s.interrupted);
        assert!(clock.now_s() < 10.0);
        assert_eq!(bench.duty(), 0.0);
        let mut m = rig.motor;
        m.stop().await.unwrap(); // idempotent
        m.stop().await.unwrap();
    });
    let text = std::fs::read_to_string(&out).unwrap();
    assert!(text
        .lines()
        .last()
        .unwrap()
        .contains("\"interrupted\":true"));
}

#[test]
fn dropping_the_run_future_stops_the_motor() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run.jsonl");
    let rt = ClockMode::AsFastAsPossible.runtime().unwrap();
    rt.block_on(async {
        let clock = Clock::start(ClockMode::AsFastAsPossible);
        let mut rig = Rig::sim(SimRigConfig::default(), clock);
        let bench = rig.bench.clone().unwrap();
        let (_tx, rx) = tokio::sync::watch::channel(false);
        let plan = RecordPlan {
            seconds: 60.0,
            target_rpm: 3500.0,
            ..RecordPlan::default()
        };
        let r = clock
            .timeout(6.0, record(&mut rig, &plan, &out, clock, rx))
            .await;
        assert!(r.is_none(), "timed out mid-run");
        assert_eq!(bench.duty(), 0.0);
    });
}

fn lines_of(text: &str, dev: &str) -> Vec<String> {
    let tag = format!("\"dev\":\"{dev}\"");
    text.lines()
        .filter(|l| l.contains(&tag) && !l.contains("\"capture\""))
        .map(str::to_string)
        .collect()
}

#[test]
fn replay_reproduces_the_run_exactly() {
    let dir = tempfile::tempdir().unwrap();
    let original = dir.path().join("original.jsonl");
    let (s1, _, _) = run_sim(12.0, 3500.0, true, &original);
    let replayed = dir.path().join("replayed.jsonl");
    // Replay at 50× real time on a multi-threaded runtime: a different clock, the same results.
    let mode = ClockMode::Faster(50.0);
    let rt = mode.runtime().unwrap();
    let s2 = rt.block_on(async {
        let clock = Clock::start(mode);
        let table = rig_config::devices::default_speed_table();
        let mut rig =
            Rig::replay(&original, clock, MotorSettings::new(table, 0.0, 1.0, 2.0)).unwrap();
        let (_tx, rx) = tokio::sync::watch::channel(false);
        let plan = RecordPlan {
            seconds: 12.0,
            target_rpm: 3500.0,
            metering_rpm: 30.0,
            ..RecordPlan::default()
        };
        record(&mut rig, &plan, &replayed, clock, rx).await.unwrap()
    });
    assert_eq!(s1.samples, s2.samples);
    for (a, b) in s1.estimates.iter().zip(&s2.estimates) {
        assert_eq!(a, b);
    }
    assert_eq!(s1.estimates.len(), s2.estimates.len());
    assert_eq!(s1.achieved_rpm, s2.achieved_rpm);
    let (a, b) = (
        std::fs::read_to_string(&original).unwrap(),
        std::fs::read_to_string(&replayed).unwrap(),
    );
    assert_eq!(lines_of(&a, "imu"), lines_of(&b, "imu"));
    assert_eq!(lines_of(&a, "control"), lines_of(&b, "control"));
    assert!(lines_of(&a, "control").len() >= 11);
}

#[test]
fn replay_rejects_a_broken_capture() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("bad.jsonl");
    std::fs::write(&p, "{\"capture\":\"rig-capture/1\",\"dev\":\"imu\"}\n{\"t\":0.1,\"dev\":\"imu\",\"hex\":\"zz\"}\n").unwrap();
    let rt = ClockMode::AsFastAsPossible.runtime().unwrap();
    let e = rt.block_on(async {
        let settings = MotorSettings::new(vec![], 0.0, 1.0, 2.0);
        Rig::replay(&p, Clock::start(ClockMode::AsFastAsPossible), settings)
            .unwrap_err()
            .to_string()
    });
    assert!(e.contains("line 2") && e.contains("hex"), "{e}");
}

/// The replicate procedure as the campaign runner drives it, through the public API:
/// load → settle → tare → run 30 s (motor + wheel, recorded) → stop → weigh.
#[test]
fn replicate_procedure_on_the_sim_rig() {
    let dir = tempfile::tempdir().unwrap();
    let rt = ClockMode::AsFastAsPossible.runtime().unwrap();
    let masses: Vec<f64> = rt.block_on(async {
        let clock = Clock::start(ClockMode::AsFastAsPossible);
        let mut rig = Rig::sim(
            SimRigConfig {
                seed: 42,
                hopper_g: 0.0,
                ..SimRigConfig::default()
            },
            clock,
        );
        let bench = rig.bench.clone().unwrap();
        let mut masses = Vec::new();
        for k in 0..3 {
            bench.empty_tray();
            bench.load_hopper_g(1000.0);
            clock.sleep_s(150.0).await; // leave 2–3 min
            rig.balance.tare().await.unwrap();
            let (_tx, rx) = tokio::sync::watch::channel(false);
            let plan = RecordPlan {
                seconds: 30.0,
                target_rpm: 3500.0,
                metering_rpm: 30.0,
                ..RecordPlan::default()
            };
            let out = dir.path().join(format!("rep{k}.jsonl"));
            let s = record(&mut rig, &plan, &out, clock, rx).await.unwrap();
            assert!((s.achieved_rpm.unwrap() - 3500.0).abs() <= 35.0);
            let weighed = rig.balance.read_stable().await.unwrap();
            masses.push(weighed.mass_g);
            // Whatever stayed in the hopper is emptied before the next load.
            let left = bench.hopper_g();
            bench.load_hopper_g(-left);
        }
        masses
    });
    for m in &masses {
        // 566.808 g mean, SD 20.6 g: well inside ±5 SD, and different replicate to replicate.
        assert!((m - 566.808).abs() < 5.0 * 20.565, "{masses:?}");
    }
    assert!(
        masses.windows(2).all(|w| (w[0] - w[1]).abs() > 1e-6),
        "{masses:?}"
    );
}

/// Every simulated source is the one bench with the one discharge model: the sim rig (what
/// `--rig sim` campaigns and `rigd record --rig sim` build), its factorial configuration
/// (`sim-factorial`) set for a study treatment, and a hardware rig whose devices are all `sim`
/// weigh, for one seed and one motor command, the mass `rig::sim::discharge` gives for the
/// intensity they ran at and the replicate's draw — and so the same mass.
#[test]
fn every_simulated_source_weighs_what_the_one_discharge_model_gives() {
    use rig_daemon::rig::sim::{discharge, AmplitudeSource, SimBench};
    use rig_daemon::rig::RigChoice;
    let rt = ClockMode::AsFastAsPossible.runtime().unwrap();
    let weighed: Vec<(&str, f64, f64)> = rt.block_on(async {
        let clock = Clock::start(ClockMode::AsFastAsPossible);
        let seed = 9;
        let sim = RigChoice::Sim(AmplitudeSource::MotorSpeed);
        let factorial = RigChoice::Sim(AmplitudeSource::Treatment);
        let factorial_rig = Rig::sim(factorial.sim_config(seed).unwrap(), clock);
        // The factorial rig's eccentric set for the study's 58.33 Hz / 1.2 mm.
        factorial_rig
            .bench
            .as_ref()
            .unwrap()
            .set_treatment(3500.0, 1.2);
        let hardware =
            rig_daemon::rig::hardware::build(&rig_config::DevicesConfig::default(), clock, seed)
                .await
                .unwrap();
        let mut out = Vec::new();
        for (name, mut rig) in [
            ("sim", Rig::sim(sim.sim_config(seed).unwrap(), clock)),
            ("sim-factorial", factorial_rig),
            ("hardware, all sim", hardware),
        ] {
            let bench: SimBench = rig.bench.clone().expect("a simulated rig has its bench");
            let start = clock.now_s();
            rig.motor.set_target_rpm(3500.0, &clock).await.unwrap();
            clock.sleep_until_s(start + 5.0).await; // well past the soft start and the lag
            rig.balance.tare().await.unwrap();
            let gamma = bench.intensity_now();
            rig.metering.set_speed_rpm(30.0).await.unwrap();
            clock.sleep_until_s(start + 35.0).await;
            rig.metering.set_speed_rpm(0.0).await.unwrap();
            rig.motor.stop().await.unwrap();
            let mass = rig.balance.read_stable().await.unwrap().mass_g;
            let model = discharge::replicate_mass_g(gamma, bench.replicate_z());
            out.push((name, mass, model));
        }
        out
    });
    for (name, mass, model) in &weighed {
        // 0.01 g balance resolution.
        assert!(
            (mass - model).abs() < 0.02,
            "{name}: weighed {mass} g, model {model} g"
        );
        assert!(
            (mass - weighed[0].1).abs() < 0.02,
            "{name}: {mass} vs sim {}",
            weighed[0].1
        );
    }
    // The open loop runs 1.5 % under 3500 r/min, so a little under the study's 566.8 g on
    // average; one replicate is within 4 SD of it.
    assert!((weighed[0].1 - 566.808).abs() < 4.0 * 20.565, "{weighed:?}");
}
