//! `"twin": true` on a real `rigd serve --rig sim --rig-config RIG.toml --confirm-load` with a
//! CI-size twin: the campaign is started with the twin alongside (`GET /api/campaigns/{id}/twin`
//! shows it under `alongside`); paused at a load prompt, the twin finishes what is due; resumed
//! over the API, the campaign goes on with its twin (a second `twin-started` event); once the
//! campaign has completed, the twin's predictions fill the report in — one per treatment,
//! predicted against the bench's valid runs (n, mean, difference), the same predictions
//! `rigd export --series twin` exports — and the runner logged the discharge model it judged
//! each run by. SIGTERM while a twin prediction runs: the process still exits 0 within 5 s, the
//! campaign paused, no prediction half-written; the next server resumes it with its twin and
//! the predictions are stored. A twin the model refuses is a 400 naming `twin`, with nothing
//! stored; a bad `[twin.prediction]` stops `rigd serve` at its start.

use std::time::Duration;

use serde_json::Value;

use crate::support::rigd::{temp_dir, text, CI_TWIN_RIG};
use crate::support::serve::Server;

const MINUTES: Duration = Duration::from_secs(60);

const DESIGN: &str = r#"{"treatments": ["58.33Hz/1.2mm", "no-vibration"], "replicates": 2,
  "seed": 11, "procedure": {"settle_s": 5, "collect_s": 10}, "twin": true}"#;

/// Answer every load prompt of campaign `id` until it has `status`.
async fn confirm_until(server: &Server, id: i64, status: &str) {
    let start = std::time::Instant::now();
    loop {
        let (_, c) = server.get(&format!("/api/campaigns/{id}")).await;
        if c["status"] == status {
            return;
        }
        let (_, s) = server.get("/api/status").await;
        if s["running"]["state"] == "await-load" {
            let (code, v) = server.control(id, "confirm-load").await;
            // The prompt may close between the status and the request.
            assert!(code == 202 || code == 422, "{code}: {v}");
        }
        assert!(
            start.elapsed() < 3 * MINUTES,
            "campaign {id} not {status}: {c}\nlog:\n{}",
            server.log_text()
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_twin_runs_beside_a_served_campaign_and_fills_its_report_in() {
    let files = temp_dir("serve-twin-rig");
    let rig = files.path().join("rig.toml");
    std::fs::write(&rig, CI_TWIN_RIG).unwrap();
    let server = Server::start(
        "twin",
        "max",
        &["--rig-config", rig.to_str().unwrap(), "--confirm-load"],
    );
    let id = server.start_campaign(DESIGN).await;
    let twin_path = format!("/api/campaigns/{id}/twin");

    // Started with the twin alongside; paused at the first load prompt (nothing run yet), the
    // twin has nothing due and finishes.
    server
        .wait_json("/api/status", MINUTES, "the first load prompt", |v| {
            v["running"]["state"] == "await-load"
        })
        .await;
    let (code, v) = server.control(id, "pause").await;
    assert_eq!(code, 202, "{v}");
    server.wait_status(id, "paused", MINUTES).await;
    let t = server
        .wait_json(&twin_path, MINUTES, "the paused campaign's twin", |v| {
            v["alongside"]["finished"] == true
        })
        .await;
    assert_eq!(t["treatments"], Value::Array(vec![]), "{t}");

    // Resumed over the API: the twin goes on with it.
    let (code, v) = server.control(id, "resume").await;
    assert_eq!(code, 202, "{v}");
    confirm_until(&server, id, "completed").await;
    let t = server
        .wait_json(&twin_path, 3 * MINUTES, "every prediction stored", |v| {
            v["alongside"]["finished"] == true
                && v["treatments"]
                    .as_array()
                    .is_some_and(|a| a.len() == 2 && a.iter().all(|x| x["twin"].is_object()))
        })
        .await;
    let started: i64 = server.sql(&format!(
        "SELECT COUNT(*) FROM campaign_events WHERE campaign_id = {id} AND event = 'twin-started'"
    ));
    assert_eq!(started, 2, "started, and again on resume");
    assert_eq!(t["failures"], Value::Array(vec![]), "{t}");
    let jobs = t["alongside"]["jobs"].as_array().unwrap();
    assert!(
        jobs.iter()
            .all(|j| j["state"] == "stored" || j["state"] == "replaced"),
        "{jobs:?}"
    );

    // Predicted against measured: the bench's valid runs and the stored predictions.
    let out = server.rigd(&[
        "export",
        "--campaign",
        &id.to_string(),
        "--json",
        "--series",
        "twin",
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let exported: Value = serde_json::from_slice(&out.stdout).unwrap();
    let (_, runs) = server.get(&format!("/api/runs?campaign={id}")).await;
    for x in t["treatments"].as_array().unwrap() {
        let name = x["treatment"].as_str().unwrap();
        let masses: Vec<f64> = runs
            .as_array()
            .unwrap()
            .iter()
            .filter(|r| {
                r["treatment"] == name && r["status"] == "completed" && r["flagged"] == false
            })
            .map(|r| r["mass_g"].as_f64().unwrap())
            .collect();
        assert_eq!(x["bench"]["n"], masses.len() as i64, "{x}");
        let mean = masses.iter().sum::<f64>() / masses.len() as f64;
        assert!(
            (x["bench"]["mean_g"].as_f64().unwrap() - mean).abs() < 1e-9,
            "{x}"
        );
        let predicted = x["twin"]["predicted_mass_g"].as_f64().unwrap();
        assert!(
            (x["difference_g"].as_f64().unwrap() - (predicted - mean)).abs() < 1e-9,
            "{x}"
        );
        let twin_id = x["twin"]["id"].as_i64().unwrap();
        let row = exported
            .as_array()
            .unwrap()
            .iter()
            .find(|r| r["twin_run_id"] == twin_id)
            .unwrap_or_else(|| panic!("twin run {twin_id} not exported: {exported}"));
        assert_eq!(row["treatment"], name);
        assert_eq!(row["predicted_mass_g"], x["twin"]["predicted_mass_g"]);
    }

    // The runner logged the model it judged the runs by (the CI-size twin is never fitted).
    let models: i64 = server.sql(&format!(
        "SELECT COUNT(*) FROM campaign_events WHERE campaign_id = {id} AND event = 'discharge-model' AND detail LIKE 'the study''s Table 14 (%'"
    ));
    assert!(models >= 1, "no discharge-model event");
    let fitted: i64 = server.sql(&format!(
        "SELECT COUNT(*) FROM campaign_events WHERE campaign_id = {id} AND event = 'discharge-model' AND detail LIKE 'fitted%'"
    ));
    assert_eq!(fitted, 0);
}

/// A treatment of 3 mm at 40 Hz: beyond the twin's 2.5 mm, within the motor's range.
const BIG: &str = "replicates = 2\ntreatments = [\"big\"]\n[[treatment]]\nname = \"big\"\nspeed_rpm = 2400\namplitude_mm = 3.0\n";

/// A twin that takes a while: 30 s of metering of the 20 g slice.
const SLOW_TWIN_RIG: &str = "\
[twin.prediction]
slice_width_mm = 30.0
charge_g = 20.0
duration_s = 30.0
settle_max_s = 0.2
threads = 1
first_runs = 1
";

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigterm_with_a_twin_running_exits_in_time_and_the_next_server_resumes_with_it() {
    let files = temp_dir("serve-twin-sigterm-rig");
    let rig = files.path().join("rig.toml");
    std::fs::write(&rig, SLOW_TWIN_RIG).unwrap();
    let rig = rig.to_str().unwrap().to_string();
    let mut first = Server::start("twin-sigterm", "2", &["--rig-config", &rig]);
    first.keep();
    let id = first
        .start_campaign(
            r#"{"treatments": ["no-vibration", "58.33Hz/1.2mm"], "replicates": 3, "seed": 5,
                "procedure": {"settle_s": 5, "collect_s": 10}, "twin": true}"#,
        )
        .await;
    let twin_path = format!("/api/campaigns/{id}/twin");
    first
        .wait_json(&twin_path, 3 * MINUTES, "a twin prediction running", |v| {
            v["alongside"]["jobs"]
                .as_array()
                .is_some_and(|j| j.iter().any(|j| j["state"] == "running"))
        })
        .await;
    let (status, took) = first.signal_and_wait(rustix::process::Signal::TERM);
    assert_eq!(status.code(), Some(0), "{status:?}\n{}", first.log_text());
    assert!(took < Duration::from_secs(5), "exited after {took:?}");
    let campaign: String = first.sql(&format!("SELECT status FROM campaigns WHERE id = {id}"));
    assert_eq!(campaign, "paused", "{}", first.log_text());
    let half: i64 = first.sql(
        "SELECT COUNT(*) FROM twin_runs t WHERE NOT EXISTS \
         (SELECT 1 FROM twin_rate_curve k WHERE k.twin_run_id = t.id)",
    );
    assert_eq!(half, 0, "a prediction without its curve");
    let dir = first.dir.clone();
    drop(first);

    let second = Server::start_in(&dir, "max", &["--rig-config", &rig]);
    let (code, v) = second.control(id, "resume").await;
    assert_eq!(code, 202, "{v}");
    second.wait_status(id, "completed", 3 * MINUTES).await;
    let t = second
        .wait_json(&twin_path, 5 * MINUTES, "every prediction stored", |v| {
            v["alongside"]["finished"] == true
                && v["treatments"]
                    .as_array()
                    .is_some_and(|a| a.len() == 2 && a.iter().all(|x| x["twin"].is_object()))
        })
        .await;
    assert_eq!(t["failures"], Value::Array(vec![]), "{t}");
    let started: i64 = second.sql(&format!(
        "SELECT COUNT(*) FROM campaign_events WHERE campaign_id = {id} AND event = 'twin-started'"
    ));
    assert_eq!(started, 2, "started, and again on resume");
    drop(second);
    let _ = std::fs::remove_dir_all(&dir);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_twin_the_model_refuses_is_a_400_naming_twin_and_stores_nothing() {
    let server = Server::start("twin-refused", "max", &[]);
    // 3 mm is beyond the twin's 2.5 mm (the motor would run it).
    let (code, v) = server
        .post(
            "/api/campaigns",
            &format!(r#"{{"toml": {BIG:?}, "twin": true}}"#),
            true,
        )
        .await;
    assert_eq!(code, 400, "{v}");
    assert_eq!(v["field"], "twin", "{v}");
    let error = v["error"].as_str().unwrap();
    assert!(
        error.contains("treatment big") && error.contains("amplitude"),
        "{error}"
    );
    assert_eq!(error.lines().count(), 1, "{error}");
    let (_, list) = server.get("/api/campaigns").await;
    assert_eq!(list, Value::Array(vec![]), "nothing stored");
    // Without the twin the same design starts.
    let (code, v) = server
        .post(
            "/api/campaigns",
            &format!(r#"{{"toml": {BIG:?}, "twin": false}}"#),
            true,
        )
        .await;
    assert_eq!(code, 201, "{v}");
}

#[test]
fn a_bad_twin_prediction_section_stops_the_server_at_its_start() {
    let files = temp_dir("serve-twin-bad");
    let rig = files.path().join("rig.toml");
    std::fs::write(&rig, "[twin.prediction]\nthreads = 0\n").unwrap();
    let db = files.path().join("rigd.sqlite");
    let out = crate::support::rigd::rigd(&[
        "serve",
        "--rig",
        "sim",
        "--rig-config",
        rig.to_str().unwrap(),
        "--listen",
        "127.0.0.1:0",
        "--db",
        db.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    let err = text(&out.stderr);
    assert!(err.contains("twin.prediction.threads"), "{err}");
    assert_eq!(err.trim_end().lines().count(), 1, "one line: {err}");
    assert!(!db.exists(), "nothing stored");
}
