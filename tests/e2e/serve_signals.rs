//! How `rigd serve` ends: SIGTERM (and SIGINT) during a run stop the motor first (the sim
//! motor's duty read back 0), store the run `interrupted` with reason `signal: SIGTERM`, leave
//! the campaign `paused`, and the process exits 0 within 5 s; after a SIGKILL during a run the
//! next `rigd serve` offers the campaign for resume (`interrupted`) and a resume over the API
//! completes it, the interrupted run kept with its data and its replicate repeated. On the way,
//! the status of a vibrating run shows the accelerometer's battery as the sensor reports it.

use std::time::Duration;

use crate::support::serve::Server;
use rustix::process::Signal;

const MINUTES: Duration = Duration::from_secs(60);

fn quick(replicates: u32) -> String {
    format!(r#"{{"replicates": {replicates}, "seed": 9, "procedure": {{"settle_s": 5}}}}"#)
}

/// Wait for a run collecting with the motor turning.
async fn collecting(server: &Server) -> i64 {
    let v = server
        .wait_json("/api/status", MINUTES, "a vibrating collection", |v| {
            v["running"]["state"] == "collect"
                && v["running"]["run_id"].is_i64()
                && v["motor"]["duty"].as_f64().is_some_and(|d| d > 0.0)
        })
        .await;
    // The sensor's own report, read as its stream started with the motor.
    let accel = v["devices"]
        .as_array()
        .and_then(|d| d.iter().find(|d| d["name"] == "accelerometer"))
        .unwrap_or_else(|| panic!("no accelerometer in {v}"));
    assert_eq!(accel["battery_v"], 3.95, "{v}");
    v["running"]["run_id"].as_i64().unwrap()
}

async fn signal_during_a_run(signal: Signal, name: &str) {
    let mut server = Server::start(&format!("signal-{name}"), "20", &[]);
    let id = server.start_campaign(&quick(3)).await;
    let run = collecting(&server).await;
    let (status, took) = server.signal_and_wait(signal);
    assert_eq!(
        status.code(),
        Some(0),
        "{name}: {status:?}\n{}",
        server.log_text()
    );
    assert!(
        took < Duration::from_secs(5),
        "{name}: exited after {took:?}"
    );
    let (run_status, reason): (String, String) = (
        server.sql(&format!("SELECT status FROM runs WHERE id = {run}")),
        server.sql(&format!("SELECT abort_reason FROM runs WHERE id = {run}")),
    );
    assert_eq!(run_status, "interrupted", "{name}");
    assert_eq!(reason, format!("signal: {name}"));
    let campaign: String = server.sql(&format!("SELECT status FROM campaigns WHERE id = {id}"));
    assert_eq!(campaign, "paused", "{name}");
    // Motor first: the runner read the sim motor back at duty 0 after the stop.
    let read_back = server
        .log_lines()
        .into_iter()
        .filter_map(|l| l["fields"]["motor_duty"].as_f64())
        .next_back();
    assert_eq!(read_back, Some(0.0), "{name}: {}", server.log_text());
    // The run's replicate is repeated on resume: rigd campaign resume completes the campaign.
    let out = server.rigd(&["campaign", "resume", "--speed", "max"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let valid: i64 = server.sql(&format!(
        "SELECT COUNT(*) FROM runs WHERE campaign_id = {id} AND status = 'completed' AND flagged = 0"
    ));
    assert_eq!(valid, 9);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigterm_during_a_run_stops_the_motor_stores_it_interrupted_and_exits_0() {
    signal_during_a_run(Signal::TERM, "SIGTERM").await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigint_does_the_same() {
    signal_during_a_run(Signal::INT, "SIGINT").await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn after_a_sigkill_the_next_server_offers_the_campaign_and_a_resume_completes_it() {
    let mut first = Server::start("sigkill", "50", &[]);
    first.keep();
    let id = first
        .start_campaign(r#"{"seed": 3, "procedure": {"settle_s": 2}}"#)
        .await;
    // Some runs done, one collecting.
    first
        .wait_json(
            &format!("/api/campaigns/{id}"),
            5 * MINUTES,
            "two runs done",
            |v| v["valid"].as_i64().is_some_and(|n| n >= 2),
        )
        .await;
    let run = collecting(&first).await;
    let samples_before: i64 = first.sql(&format!(
        "SELECT COUNT(*) FROM balance_samples WHERE run_id = {run}"
    ));
    first.kill();
    let dir = first.dir.clone();
    drop(first);

    let second = Server::start_in(&dir, "max", &[]);
    let (_, c) = second.get(&format!("/api/campaigns/{id}")).await;
    assert_eq!(c["status"], "interrupted", "offered for resume: {c}");
    let killed = c["runs"]
        .as_array()
        .unwrap()
        .iter()
        .find(|r| r["id"] == run)
        .unwrap()
        .clone();
    assert_eq!(killed["status"], "interrupted", "{killed}");
    assert!(second.log_text().contains("offered for resume"));

    let (status, v) = second.control(id, "resume").await;
    assert_eq!(status, 202, "{v}");
    let done = second.wait_status(id, "completed", 20 * MINUTES).await;
    assert_eq!(done["completed"], 60, "{done}");
    assert_eq!(done["valid"], 60, "{done}");
    // The interrupted run is kept, with what it had stored, and its replicate was repeated.
    let runs = done["runs"].as_array().unwrap();
    let kept = runs.iter().find(|r| r["id"] == run).unwrap();
    assert_eq!(kept["status"], "interrupted");
    let samples_after: i64 = second.sql(&format!(
        "SELECT COUNT(*) FROM balance_samples WHERE run_id = {run}"
    ));
    assert_eq!(samples_after, samples_before);
    let repeated = runs.iter().any(|r| {
        r["position"] == kept["position"]
            && r["status"] == "completed"
            && r["id"].as_i64() > Some(run)
    });
    assert!(repeated, "{done}");
    let _ = std::fs::remove_dir_all(&dir);
}
