//! `rigd serve --rig sim` as a client sees it, over real HTTP on port 0: the study's 3 × 20
//! campaign started over the API completes and its statistics are `rigd stats --campaign`'s;
//! pause, pause-now, resume, abort and STOP behave as the CLI's (same database rows), and the
//! CLI's `rigd campaign pause` works on a campaign the server runs; a second start is 409
//! naming what runs; every mutating endpoint but STOP is 401 without the token; bad input is 400
//! naming the field; a 10 MB body is 413; ids that are paths are 404.

use std::time::Duration;

use crate::support::serve::Server;
use serde_json::Value;

const MINUTES: Duration = Duration::from_secs(60);

/// A short design: `replicates` of the three study treatments, 5 s settle.
fn quick(replicates: u32) -> String {
    format!(r#"{{"replicates": {replicates}, "seed": 5, "procedure": {{"settle_s": 5}}}}"#)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_study_campaign_over_the_api_completes_with_the_statistics_of_rigd_stats() {
    let server = Server::start("study", "max", &[]);
    // The study's design (3 treatments × 20, randomised); a short settle keeps the debug suite
    // quick (the settle is waiting, the same code either way).
    let id = server
        .start_campaign(r#"{"seed": 42, "procedure": {"settle_s": 2}}"#)
        .await;
    let done = server.wait_status(id, "completed", 20 * MINUTES).await;
    assert_eq!(done["planned"], 60, "{done}");
    assert_eq!(done["completed"], 60, "{done}");
    assert_eq!(done["order"].as_array().map(Vec::len), Some(60));
    let runs = done["runs"].as_array().unwrap();
    assert!(runs.len() >= 60);
    let valid = runs
        .iter()
        .filter(|r| r["status"] == "completed" && r["flagged"] == false)
        .count();
    assert_eq!(valid, 60, "{done}");
    assert_eq!(done["valid"], 60);

    // The statistics are `rigd stats --campaign ID --json`'s, to the last digit.
    let (status, api_stats) = server.get(&format!("/api/campaigns/{id}/stats")).await;
    assert_eq!(status, 200, "{api_stats}");
    let cli = server.rigd(&["stats", "--campaign", &id.to_string(), "--json"]);
    assert!(
        cli.status.success(),
        "{}",
        String::from_utf8_lossy(&cli.stderr)
    );
    let cli_stats: Value = serde_json::from_slice(&cli.stdout).unwrap();
    assert_eq!(api_stats, cli_stats);
    let groups = api_stats["groups"].as_array().unwrap();
    assert_eq!(groups.len(), 3);
    assert!(groups.iter().all(|g| g["n"] == 20), "{api_stats}");

    // The CSV is `rigd export --csv`'s.
    let (status, csv) = server
        .get_bytes(&format!("/api/campaigns/{id}/export.csv"))
        .await;
    assert_eq!(status, 200);
    let cli = server.rigd(&["export", &id.to_string(), "--csv"]);
    assert_eq!(csv, cli.stdout);

    // One run in full: its capture is the stored file, byte for byte, and its spectrum peaks at
    // the treatment's frequency.
    let run = runs
        .iter()
        .find(|r| r["treatment"] == "58.33Hz/1.2mm" && r["status"] == "completed")
        .unwrap();
    let run_id = run["id"].as_i64().unwrap();
    let (status, detail) = server.get(&format!("/api/runs/{run_id}")).await;
    assert_eq!(status, 200, "{detail}");
    assert_eq!(detail["has_capture"], true);
    assert!(detail["transitions"].as_array().unwrap().len() >= 8);
    assert!(detail["analysis"]["frequency_hz"].is_f64(), "{detail}");
    assert!(
        detail["metadata"].get("captures").is_none(),
        "no server paths"
    );
    let stored: String = server.sql(&format!(
        "SELECT path FROM captures WHERE run_id = {run_id} AND kind = 'accel'"
    ));
    let file = std::fs::read(server.dir.join(stored)).unwrap();
    let (status, served) = server
        .get_bytes(&format!("/api/runs/{run_id}/capture"))
        .await;
    assert_eq!(status, 200);
    assert_eq!(served, file);
    let (_, spectrum) = server.get(&format!("/api/runs/{run_id}/spectrum")).await;
    let peak = spectrum["peak_hz"].as_f64().unwrap();
    assert!((peak - 58.33).abs() < 1.0, "{peak}");
    let (_, balance) = server.get(&format!("/api/runs/{run_id}/balance")).await;
    let readings: i64 = server.sql(&format!(
        "SELECT COUNT(*) FROM balance_samples WHERE run_id = {run_id}"
    ));
    assert_eq!(balance.as_array().map(Vec::len), Some(readings as usize));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn pause_pause_now_resume_and_abort_behave_as_the_clis() {
    let server = Server::start("control", "50", &[]);
    let id = server.start_campaign(&quick(20)).await;

    // Pause after the current run.
    server.wait_state("collect", MINUTES).await;
    let (status, v) = server.control(id, "pause").await;
    assert_eq!(status, 202, "{v}");
    assert_eq!(v["action"], "pause");
    let paused = server.wait_status(id, "paused", MINUTES).await;
    let runs = paused["runs"].as_array().unwrap();
    assert!(runs.iter().all(|r| r["status"] == "completed"), "{paused}");
    server
        .wait_json("/api/status", MINUTES, "idle", |v| v["running"].is_null())
        .await;
    // Pausing a paused campaign: nothing to pause.
    assert_eq!(server.control(id, "pause").await.0, 422);

    // Resume, then pause now: the run in progress is aborted (repeated on resume).
    let (status, v) = server.control(id, "resume").await;
    assert_eq!(status, 202, "{v}");
    server.wait_state("settle", MINUTES).await;
    let (status, _) = server.control(id, "pause-now").await;
    assert_eq!(status, 202);
    server.wait_status(id, "paused", MINUTES).await;
    let reason: String = server.sql(&format!(
        "SELECT abort_reason FROM runs WHERE campaign_id = {id} AND status = 'aborted'"
    ));
    assert!(reason.contains("pause now"), "{reason}");
    let fault: i64 = server.sql(&format!(
        "SELECT abort_is_fault FROM runs WHERE campaign_id = {id} AND status = 'aborted'"
    ));
    assert_eq!(
        fault, 0,
        "a pause-now is no fault: the replicate is repeated"
    );

    // The CLI's pause works on a campaign the server runs.
    assert_eq!(server.control(id, "resume").await.0, 202);
    server.wait_state("settle", MINUTES).await;
    let out = server.rigd(&["campaign", "pause", "--campaign", &id.to_string()]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    server.wait_status(id, "paused", MINUTES).await;

    // Abort, for good.
    assert_eq!(server.control(id, "resume").await.0, 202);
    server.wait_state("settle", MINUTES).await;
    let (status, _) = server.control(id, "abort").await;
    assert_eq!(status, 202);
    server.wait_status(id, "aborted", MINUTES).await;
    let (status, v) = server.control(id, "resume").await;
    assert_eq!(status, 422, "{v}");
    assert!(v["error"].as_str().unwrap().contains("aborted"), "{v}");
    // Every transition of the aborted run was stored, the abort last.
    let last: String = server.sql(&format!(
        "SELECT t.to_state FROM transitions t JOIN runs r ON r.id = t.run_id
         WHERE r.campaign_id = {id} AND r.status = 'aborted' ORDER BY r.id DESC, t.seq DESC LIMIT 1"
    ));
    assert_eq!(last, "aborted");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn stop_stops_the_motor_aborts_the_run_and_pauses_the_campaign() {
    let server = Server::start("stop", "20", &[]);
    // STOP with nothing running is fine, and needs no token.
    let (status, v) = server.post("/api/motor/stop", "", false).await;
    assert_eq!(status, 200, "{v}");
    assert!(v["run_aborted"].is_null());

    let id = server.start_campaign(&quick(2)).await;
    let running = server
        .wait_json("/api/status", MINUTES, "a vibrating collection", |v| {
            v["running"]["state"] == "collect"
                && v["running"]["run_id"].is_i64()
                && v["motor"]["duty"].as_f64().is_some_and(|d| d > 0.0)
        })
        .await;
    let run_id = running["running"]["run_id"].as_i64().unwrap();

    let (status, v) = server.post("/api/motor/stop", "", false).await;
    assert_eq!(status, 200, "{v}");
    assert_eq!(v["run_aborted"], run_id, "{v}");
    assert_eq!(v["campaign_paused"], id, "{v}");
    let (_, s) = server.get("/api/status").await;
    assert_eq!(s["motor"]["duty"], 0.0, "{s}");
    assert!(s["running"].is_null(), "{s}");
    let c = server.wait_status(id, "paused", MINUTES).await;
    let stopped = c["runs"]
        .as_array()
        .unwrap()
        .iter()
        .find(|r| r["id"] == run_id)
        .unwrap()
        .clone();
    assert_eq!(stopped["status"], "aborted");
    let (reason, fault): (String, i64) = (
        server.sql(&format!(
            "SELECT abort_reason FROM runs WHERE id = {run_id}"
        )),
        server.sql(&format!(
            "SELECT abort_is_fault FROM runs WHERE id = {run_id}"
        )),
    );
    assert_eq!(reason, "operator stop");
    assert_eq!(fault, 0);
    // The motor was read back at 0 when the runner ended.
    let read_back = server
        .log_lines()
        .into_iter()
        .filter_map(|l| l["fields"]["motor_duty"].as_f64())
        .next_back();
    assert_eq!(read_back, Some(0.0), "{}", server.log_text());
    // The STOP was logged with who asked.
    assert!(server.log_lines().iter().any(|l| {
        l["fields"]["action"] == "stop"
            && l["fields"]["who"]
                .as_str()
                .is_some_and(|w| w.starts_with("loopback"))
    }));
    // Resumed, the stopped replicate is run again and the campaign completes.
    assert_eq!(server.control(id, "resume").await.0, 202);
    let done = server.wait_status(id, "completed", 5 * MINUTES).await;
    assert_eq!(done["valid"], 6, "{done}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn one_campaign_at_a_time_tokens_fields_limits_and_ids() {
    let server = Server::start("guards", "20", &[]);
    let id = server.start_campaign(&quick(2)).await;

    // A second start is 409 and says what runs.
    let (status, v) = server.post("/api/campaigns", "{}", true).await;
    assert_eq!(status, 409, "{v}");
    assert_eq!(v["running"]["campaign_id"], id, "{v}");
    assert!(
        v["error"]
            .as_str()
            .unwrap()
            .contains(&format!("campaign {id}")),
        "{v}"
    );
    // So is resuming another campaign while one runs.
    assert_eq!(server.control(id, "resume").await.0, 409);

    // Every mutating endpoint but STOP needs the token.
    let mut mutating = vec!["/api/campaigns".to_string()];
    for action in ["pause", "pause-now", "resume", "abort", "confirm-load"] {
        mutating.push(format!("/api/campaigns/{id}/{action}"));
    }
    for path in &mutating {
        let (status, v) = server.post(path, "{}", false).await;
        assert_eq!(status, 401, "{path}: {v}");
        let r = server
            .http()
            .post(server.url(path))
            .bearer_auth("not-the-token-0123456789")
            .send()
            .await
            .unwrap();
        assert_eq!(r.status().as_u16(), 401, "{path} with a wrong token");
    }
    // The campaign ran on untouched.
    let (_, c) = server.get(&format!("/api/campaigns/{id}")).await;
    assert_eq!(c["status"], "running", "{c}");

    // Bad input: 400 naming the field.
    let cases = [
        (r#"{"replicates": 0}"#, "replicates"),
        (r#"{"replicates": 1001}"#, "replicates"),
        (
            r#"{"treatments": ["58.33Hz/1.2mm", "90Hz/9mm"]}"#,
            "treatments[1]",
        ),
        (
            r#"{"procedure": {"settle_s": "long"}}"#,
            "procedure.settle_s",
        ),
        (r#"{"procedure": {"collect_s": -3}}"#, "procedure.collect_s"),
        (r#"{"order": "sideways"}"#, "order"),
        (
            r#"{"treatments": ["fast"], "treatment": [{"name": "fast", "speed_rpm": 99999, "amplitude_mm": 1.0}]}"#,
            "treatments[0]",
        ),
        (r#"{"toml": "replicates = \"x\""}"#, "toml"),
        (r#"{"bogus": 1}"#, "bogus"),
        (
            r#"{"procedure": {"settle_s": 5, "bogus": 1}}"#,
            "procedure.bogus",
        ),
        (
            r#"{"factorial": {"speeds_rpm": [1750], "bogus": 1}}"#,
            "factorial.bogus",
        ),
        (
            r#"{"metadata": {"operater": "A. Tech"}}"#,
            "metadata.operater",
        ),
        (r#"{"toml": "replicates = 2", "seed": 4}"#, "seed"),
    ];
    for (body, field) in cases {
        let (status, v) = server.post("/api/campaigns", body, true).await;
        assert_eq!(status, 400, "{body}: {v}");
        assert_eq!(v["field"], field, "{body}: {v}");
    }
    // A 10 MB body is 413.
    let big = "x".repeat(10 * 1024 * 1024);
    let (status, _) = server.post("/api/campaigns", &big, true).await;
    assert_eq!(status, 413);

    // Ids are never paths.
    for path in [
        "/api/runs/../../etc/passwd",
        "/api/runs/..%2F..%2Fetc%2Fpasswd",
        "/api/runs/%2E%2E%2F%2E%2E%2Fetc%2Fpasswd/capture",
        "/api/campaigns/1abc",
        "/api/runs/-1",
        "/api/runs/99999",
        "/api/runs/99999/capture",
        "/api/campaigns/99999",
    ] {
        let (status, v) = server.get(path).await;
        assert_eq!(status, 404, "{path}: {v}");
    }
    // An unknown campaign's action is 404 too.
    assert_eq!(server.control(99999, "pause").await.0, 404);
    // Confirming a load nobody asked for (the sim loads itself) is 422.
    assert_eq!(server.control(id, "confirm-load").await.0, 422);
    // Each control request was logged with who asked.
    server.control(id, "abort").await;
    server.wait_status(id, "aborted", MINUTES).await;
    assert!(
        server.log_lines().iter().any(|l| {
            l["fields"]["action"] == "abort"
                && l["fields"]["who"]
                    .as_str()
                    .is_some_and(|w| w.starts_with("token "))
        }),
        "{}",
        server.log_text()
    );
    assert!(
        !server.log_text().contains(&server.token),
        "the token is never logged"
    );
}
