//! The operator's load prompt on a real `rigd serve --confirm-load` (the simulated rig waits for
//! the load as the real bench does), answered from both sides of the one database: each run
//! waits at `await-load` with the motor off, the live stream carries the prompt ("load 1.0 kg
//! — confirm", action `confirm-load`) and takes it back once answered; the CLI's
//! `rigd campaign confirm-load --db` and the API's `confirm-load` each let one run go on; the
//! CLI's `rigd campaign abort --db` at the prompt aborts the campaign the server runs, with the
//! runs done kept valid.

use std::time::Duration;

use futures_util::StreamExt;
use serde_json::Value;

use crate::support::serve::Server;

const MINUTES: Duration = Duration::from_secs(60);

/// Wait for a run other than `not` waiting at its load prompt; its id. The motor is off there.
async fn at_the_prompt(server: &Server, not: Option<i64>) -> i64 {
    let v = server
        .wait_json("/api/status", MINUTES, "a run at its load prompt", |v| {
            v["running"]["state"] == "await-load"
                && v["running"]["run_id"].is_i64()
                && v["running"]["run_id"].as_i64() != not
        })
        .await;
    assert_eq!(v["motor"]["duty"], 0.0, "no vibration before the load: {v}");
    v["running"]["run_id"].as_i64().unwrap()
}

/// The `prompt` events of the live stream, read until `count` have come or 3 minutes pass.
async fn prompts(server: &Server, count: usize) -> tokio::task::JoinHandle<Vec<Value>> {
    let r = server
        .http()
        .get(server.url("/api/live"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 200);
    tokio::spawn(async move {
        let mut body = r.bytes_stream();
        let (mut text, mut got) = (String::new(), Vec::new());
        let deadline = tokio::time::Instant::now() + 3 * MINUTES;
        while got.len() < count {
            let Ok(Some(Ok(chunk))) = tokio::time::timeout_at(deadline, body.next()).await else {
                break;
            };
            text.push_str(&String::from_utf8_lossy(&chunk));
            while let Some(end) = text.find("\n\n") {
                let event: String = text.drain(..end + 2).collect();
                if event.starts_with("event: prompt\n") {
                    if let Some(data) = event.lines().find_map(|l| l.strip_prefix("data:")) {
                        got.push(serde_json::from_str(data.trim()).unwrap_or(Value::Null));
                    }
                }
            }
        }
        got
    })
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_load_prompt_is_answered_by_the_cli_and_the_api_and_the_clis_abort_ends_it() {
    let server = Server::start("operator", "max", &["--confirm-load"]);
    let live = prompts(&server, 6).await;
    let id = server
        .start_campaign(r#"{"replicates": 2, "seed": 11, "procedure": {"settle_s": 2}}"#)
        .await;
    let campaign = format!("/api/campaigns/{id}");

    // Run 1 waits for the operator, even at --speed max; the CLI confirms the load.
    let first = at_the_prompt(&server, None).await;
    tokio::time::sleep(Duration::from_millis(500)).await;
    let (_, s) = server.get("/api/status").await;
    assert_eq!(s["running"]["state"], "await-load", "it waits: {s}");
    let out = server.rigd(&["campaign", "confirm-load", "--campaign", &id.to_string()]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    server
        .wait_json(&campaign, MINUTES, "run 1 done", |v| v["valid"] == 1)
        .await;

    // Run 2: the API confirms it.
    let second = at_the_prompt(&server, Some(first)).await;
    let (status, v) = server.control(id, "confirm-load").await;
    assert_eq!(status, 202, "{v}");
    server
        .wait_json(&campaign, MINUTES, "run 2 done", |v| v["valid"] == 2)
        .await;

    // Run 3: the CLI aborts the campaign at the prompt.
    let third = at_the_prompt(&server, Some(second)).await;
    let out = server.rigd(&["campaign", "abort", "--campaign", &id.to_string()]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let done = server.wait_status(id, "aborted", MINUTES).await;
    assert_eq!(done["valid"], 2, "{done}");
    let runs = done["runs"].as_array().unwrap();
    let completed: Vec<i64> = runs
        .iter()
        .filter(|r| r["status"] == "completed")
        .filter_map(|r| r["id"].as_i64())
        .collect();
    assert_eq!(completed, vec![first, second], "{done}");
    let aborted = runs.iter().find(|r| r["id"] == third).unwrap();
    assert_ne!(aborted["status"], "completed", "{aborted}");
    server
        .wait_json("/api/status", MINUTES, "idle", |v| v["running"].is_null())
        .await;
    // The prompt with nothing waiting is refused.
    assert_eq!(server.control(id, "confirm-load").await.0, 422);

    // The live stream asked three times and took each question back.
    let got = live.await.unwrap();
    let opened: Vec<&Value> = got.iter().filter(|p| p["open"] == true).collect();
    assert_eq!(opened.len(), 3, "{got:#?}");
    for p in &opened {
        assert_eq!(p["label"], "load 1.0 kg — confirm", "{p}");
        assert_eq!(p["action"], "confirm-load", "{p}");
        assert_eq!(p["campaign_id"], id, "{p}");
        assert!(p["t_s"].as_f64().is_some_and(|t| t > 1.0e9), "{p}");
    }
    let run_ids: Vec<i64> = opened.iter().filter_map(|p| p["run_id"].as_i64()).collect();
    assert_eq!(run_ids, vec![first, second, third], "{got:#?}");
    assert_eq!(
        got.iter().filter(|p| p["open"] == false).count(),
        3,
        "{got:#?}"
    );
}
