//! The arch alarm's discharge model refitted to the campaign's own twin predictions
//! (`RunnerOptions::twin_refit`, what `rigd campaign --twin` and `"twin": true` run with): with
//! the twin's predictions stored, the alarm of a run expects the twin's shape (here the twin
//! says shaking meters 1.5 times the rate without, where the study's Table 14 says 1.22
//! times), and the campaign logs the model it judged by as a `discharge-model` event; a
//! smoke-size twin (0.2 s of a 30 s collection) is not fitted, and the alarm expects what it
//! expects without the twin. Three campaigns of one seed, on the simulated rig with one
//! injected arch in the first vibrated run (the runs before it are unvibrated ones, which the
//! two models expect the same of, so the bench's level behind both is the same).

use crate::support::rigd::temp_dir;
use rig_config::campaign::CampaignSpec;
use rig_daemon::campaign::twin::{fit_rom, TwinFit};
use rig_daemon::campaign::{
    run_campaign_with, CampaignOutcome, NoControl, NoProgress, RunnerOptions, RunnerParts,
};
use rig_daemon::clock::ClockMode;
use rig_daemon::procedure::bench::AutoOperator;
use rig_daemon::procedure::rig_bench::RigBench;
use rig_daemon::rig::sim::{AmplitudeSource, ArchInjection};
use rig_daemon::rig::RigChoice;
use rig_daemon::store::{NewTwinRun, Store};
use sim_twin::twin::rom::{intensity, Rom, RomInput};
use sim_twin::twin::{Engine, Prediction, RatePoint, TwinCase};

const DESIGN: &str = "treatments = [\"58.33Hz/1.2mm\", \"no-vibration\"]\nreplicates = 2\n[procedure]\nsettle_s = 5\n";
const SEED: u64 = 21;
const VIBRATED: &str = "58.33Hz/1.2mm";
/// The twin's rate without vibration, g/s, and what shaking multiplies it by.
const TWIN_RATE_G_PER_S: f64 = 10.0;
const TWIN_SHAKING_GAIN: f64 = 1.5;

/// A stored-shape twin prediction of `treatment`: a flat rate over `duration_s`.
fn prediction(treatment: &str, rate_g_per_s: f64, duration_s: f64) -> Prediction {
    let case = TwinCase::for_treatment_name(treatment).unwrap();
    let bins = duration_s.ceil() as usize;
    let rate_curve = (0..bins)
        .map(|i| {
            let start = i as f64;
            let end = (start + 1.0).min(duration_s);
            RatePoint {
                t_s: 0.5 * (start + end),
                rate_g_per_s,
            }
        })
        .collect();
    let mass = rate_g_per_s * duration_s;
    Prediction {
        engine: Engine::Rigd,
        engine_version: sim_twin::twin::engine_version(),
        cache_key: case.cache_key().to_string(),
        treatment: treatment.to_string(),
        excitation: case.excitation,
        metering_rpm: 30.0,
        duration_s,
        predicted_mass_g: mass,
        rate_curve,
        mass_curve: Vec::new(),
        inserted_mass_g: 1000.0,
        retained_mass_g: 1000.0 - mass,
        scaling: case.scaling().unwrap(),
        particles: 11_752,
        steps: 270_000,
        settle_s: 0.6,
        wall_s: 600.0,
        threads: 2,
    }
}

/// Campaign 1 of a new database, its twin's predictions stored over `twin_s` (none: no twin).
fn campaign(path: &std::path::Path, twin_s: Option<f64>) -> (Store, Store, i64) {
    let spec = CampaignSpec::from_toml(DESIGN).unwrap();
    let c = spec.validate().unwrap();
    let mut store = Store::open(path).unwrap();
    let plan = c.plan(SEED);
    let id = store
        .create_campaign(&c, &spec.to_toml().unwrap(), SEED, "test", "sim", &plan)
        .unwrap();
    if let Some(d) = twin_s {
        for (t, rate) in [
            ("no-vibration", TWIN_RATE_G_PER_S),
            (VIBRATED, TWIN_SHAKING_GAIN * TWIN_RATE_G_PER_S),
        ] {
            let p = prediction(t, rate, d);
            store
                .insert_twin_run(&NewTwinRun {
                    campaign_id: Some(id),
                    prediction: &p,
                    parameters: serde_json::json!({}),
                    excitation_source: "nominal".into(),
                    measured: None,
                    cached_from: None,
                    created_unix_s: 1_796_900_000.0,
                })
                .unwrap();
        }
    }
    (store, Store::open(path).unwrap(), id)
}

/// Run it with an arch in `arched_run`; the grams its alarm expected, and the campaign's
/// `discharge-model` events.
fn run(
    path: &std::path::Path,
    twin_s: Option<f64>,
    refit: bool,
    arched_run: i64,
) -> (f64, Vec<String>, Store) {
    let (mut store, mut control_db, id) = campaign(path, twin_s);
    let mut bench = RigBench::sim_with(
        RigChoice::Sim(AmplitudeSource::MotorSpeed)
            .sim_config(SEED)
            .unwrap(),
        ClockMode::AsFastAsPossible,
    )
    .unwrap();
    bench
        .inject_arches(&[ArchInjection {
            run: arched_run,
            at_s: 10.0,
            duration_s: 6.0,
        }])
        .unwrap();
    let outcome = run_campaign_with(
        &mut store,
        &mut control_db,
        id,
        RunnerParts {
            bench: &mut bench,
            operator: &mut AutoOperator,
            control: &mut NoControl,
            progress: &mut NoProgress,
        },
        &RunnerOptions::for_rig(&rig_config::twin::TwinConfig::STUDY, refit),
    )
    .unwrap();
    assert_eq!(outcome, CampaignOutcome::Completed);
    let alarms: Vec<String> = store
        .transitions(arched_run)
        .unwrap()
        .into_iter()
        .filter(|t| t.from == "collect" && t.to == "collect")
        .filter_map(|t| t.reason)
        .collect();
    assert_eq!(alarms.len(), 1, "run {arched_run}: {alarms:?}");
    // "… 47 % of the 56.7 g the discharge model expects (alarm below 50 %)"
    let expected_g: f64 = alarms[0]
        .split_once(" g the discharge model expects")
        .and_then(|(head, _)| head.rsplit_once("of the "))
        .and_then(|(_, n)| n.parse().ok())
        .unwrap_or_else(|| panic!("no expectation in {:?}", alarms[0]));
    let events = store.twin_events(id, "discharge-model").unwrap();
    (expected_g, events, store)
}

#[test]
fn the_alarm_expects_the_shape_of_the_campaigns_twin_predictions() {
    let tmp = temp_dir("twin-refit");
    // The first vibrated run's id: the plan's order, no run repeated before it.
    let plan = CampaignSpec::from_toml(DESIGN)
        .unwrap()
        .validate()
        .unwrap()
        .plan(SEED);
    let first = plan
        .iter()
        .position(|p| p.treatment == VIBRATED)
        .expect("a vibrated run");
    let arched = first as i64 + 1;

    let (without, events, _) = run(&tmp.path().join("plain.sqlite"), None, false, arched);
    assert!(events.is_empty(), "no refit, no events: {events:?}");

    let (fitted, events, store) = run(&tmp.path().join("twin.sqlite"), Some(30.0), true, arched);
    let fit = fit_rom(&store, 1, 30.0).unwrap();
    let TwinFit::Fitted { rom, twin_runs } = &fit else {
        panic!("not fitted: {fit:?}");
    };
    assert_eq!(twin_runs, &[2, 1], "in the campaign's treatment order");
    assert_eq!(events, vec![fit.describe()]);
    assert!(
        events[0].starts_with("fitted to twin runs 2, 1"),
        "{events:?}"
    );
    // The twin's shape: shaking multiplies the rate by 1.5 at the treatment's intensity.
    let g = intensity(3500.0 / 60.0, 1.2);
    let at = |gamma: f64| RomInput {
        metering_rpm: 30.0,
        intensity: gamma,
        surface_energy_j_per_m2: 0.0,
    };
    assert!(
        (rom.rate_g_per_s(&at(g)) / rom.rate_g_per_s(&at(0.0)) - TWIN_SHAKING_GAIN).abs() < 1e-9
    );
    // The alarm of the arched run expected that, against Table 14's shape without the twin.
    let table = Rom::table_14();
    let table_gain = table.rate_g_per_s(&at(g)) / table.rate_g_per_s(&at(0.0));
    let want = TWIN_SHAKING_GAIN / table_gain;
    let got = fitted / without;
    assert!(
        (got / want - 1.0).abs() < 0.01,
        "{fitted} g against {without} g: ratio {got}, the shapes' {want}"
    );

    // A smoke-size twin is not fitted: the alarm expects what it does without the twin.
    let (smoke, events, _) = run(&tmp.path().join("smoke.sqlite"), Some(0.2), true, arched);
    assert_eq!(events.len(), 1, "{events:?}");
    assert!(
        events[0].contains("covers 0.2 s of the 30 s collection"),
        "{events:?}"
    );
    assert_eq!(smoke, without);
}
