//! The JSON shapes of the issue, key for key (the key lists are typed here from the issue's
//! text), what reaches the backend for each call, and the download headers.

use std::collections::BTreeSet;

use rig_web::{CampaignDesign, ControlAction};
use serde_json::Value;

use crate::support::*;

fn keys(v: &Value) -> BTreeSet<String> {
    v.as_object()
        .map(|o| o.keys().cloned().collect())
        .unwrap_or_default()
}

fn set(names: &[&str]) -> BTreeSet<String> {
    names.iter().map(|s| s.to_string()).collect()
}

async fn get_json(server: &Server, path: &str) -> Value {
    let r = client()
        .get(server.url(path))
        .send()
        .await
        .unwrap_or_else(|e| panic!("{path}: {e}"));
    assert_eq!(r.status(), 200, "{path}");
    assert!(r
        .headers()
        .get("content-type")
        .is_some_and(|v| v.as_bytes().starts_with(b"application/json")));
    json_of(r).await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn status_has_the_issues_keys() {
    let server = serve().await;
    let s = get_json(&server, "/api/status").await;
    assert_eq!(
        keys(&s),
        set(&["rig", "devices", "motor", "running", "version"])
    );
    let device = &s["devices"][0];
    assert_eq!(
        keys(device),
        set(&[
            "name",
            "kind",
            "state",
            "rate_hz",
            "bandwidth_hz",
            "battery_v"
        ])
    );
    assert_eq!(device["state"], "connected");
    assert_eq!(s["devices"][1]["state"], "stale");
    assert_eq!(s["devices"][1]["battery_v"], Value::Null);
    assert_eq!(
        keys(&s["motor"]),
        set(&["target_rpm", "achieved_rpm", "duty"])
    );
    assert_eq!(
        keys(&s["running"]),
        set(&["campaign_id", "run_id", "state", "state_remaining_s"])
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn campaigns_have_the_issues_keys() {
    let server = serve().await;
    let list = get_json(&server, "/api/campaigns").await;
    let head = set(&[
        "id",
        "name",
        "status",
        "planned",
        "completed",
        "valid",
        "flagged",
        "eta_s",
    ]);
    assert_eq!(keys(&list[0]), head);
    let c = get_json(&server, "/api/campaigns/1").await;
    let mut detail = head.clone();
    detail.extend(set(&["order", "runs"]));
    assert_eq!(keys(&c), detail);
    assert_eq!(c["status"], "completed");
    assert_eq!(
        keys(&c["order"][0]),
        set(&["position", "treatment", "replicate"])
    );
    let run_keys = keys(&c["runs"][0]);
    for k in [
        "id",
        "position",
        "attempt",
        "status",
        "flagged",
        "flag_reasons",
        "mass_g",
    ] {
        assert!(run_keys.contains(k), "runs[] lacks {k}: {run_keys:?}");
    }
    let flagged: Vec<&Value> = c["runs"]
        .as_array()
        .map(|a| a.iter().filter(|r| r["flagged"] == true).collect())
        .unwrap_or_default();
    assert_eq!(flagged.len(), 1);
    assert!(flagged[0]["flag_reasons"][0].is_string());
    // Stats are the backend's JSON, untouched.
    assert_eq!(
        get_json(&server, "/api/campaigns/1/stats").await,
        server.fake.stats
    );
    // So is the twin's.
    assert_eq!(
        get_json(&server, "/api/campaigns/1/twin").await,
        twin_fixture()
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn starting_hands_the_design_and_who_to_the_backend() {
    let server = serve().await;
    let http = client();
    let r = http
        .post(server.url("/api/campaigns"))
        .bearer_auth(TOKEN)
        .body("{}")
        .send()
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(r.status(), 201);
    assert_eq!(
        r.headers().get("location").map(|v| v.as_bytes()),
        Some(&b"/api/campaigns/2"[..])
    );
    assert_eq!(json_of(r).await, serde_json::json!({"id": 2}));
    let toml = "replicates = 3\norder = \"blocked\"\n";
    let r = http
        .post(server.url("/api/campaigns"))
        .bearer_auth(TOKEN)
        .json(&serde_json::json!({"toml": toml, "twin": true}))
        .send()
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(r.status(), 201);
    let r = http
        .post(server.url("/api/campaigns"))
        .bearer_auth(TOKEN)
        .json(&serde_json::json!({"replicates": 5, "treatments": ["no-vibration"], "procedure": {"settle_s": 1}}))
        .send()
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(r.status(), 201);
    let starts: Vec<_> = server
        .fake
        .control_calls()
        .into_iter()
        .filter_map(|c| match c {
            Call::Start(s, caller) => Some((s, caller)),
            _ => None,
        })
        .collect();
    assert_eq!(starts.len(), 3);
    assert_eq!(starts[0].0.design, CampaignDesign::Keys(Default::default()));
    assert!(!starts[0].0.twin);
    assert_eq!(starts[1].0.design, CampaignDesign::Toml(toml.into()));
    assert!(starts[1].0.twin);
    match &starts[2].0.design {
        CampaignDesign::Keys(k) => {
            assert_eq!(k["replicates"], 5);
            assert_eq!(k["procedure"]["settle_s"], 1);
        }
        other => panic!("{other:?}"),
    }
    assert!(starts
        .iter()
        .all(|(_, c)| c.token_id.as_deref() == Some(token().id())));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn each_control_action_is_accepted_with_its_name() {
    let server = serve().await;
    for action in ControlAction::ALL {
        let r = client()
            .post(server.url(&format!("/api/campaigns/1/{action}")))
            .bearer_auth(TOKEN)
            .send()
            .await
            .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(r.status(), 202, "{action}");
        let body = json_of(r).await;
        assert_eq!(keys(&body), set(&["campaign_id", "action", "message"]));
        assert_eq!(body["action"], action.as_str());
        assert_eq!(body["message"], format!("{action} requested"));
    }
    let actions: Vec<_> = server
        .fake
        .control_calls()
        .into_iter()
        .filter_map(|c| match c {
            Call::Control(1, a, _) => Some(a),
            _ => None,
        })
        .collect();
    assert_eq!(actions, ControlAction::ALL.to_vec());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn runs_and_their_series() {
    let server = serve().await;
    let all = get_json(&server, "/api/runs").await;
    assert_eq!(all.as_array().map(Vec::len), Some(10));
    let _ = get_json(&server, "/api/runs?campaign=1").await;
    assert!(server.fake.calls().contains(&Call::Runs(Some(1))));
    let run = get_json(&server, "/api/runs/11").await;
    for k in [
        "id",
        "campaign_id",
        "treatment",
        "metadata",
        "transitions",
        "analysis",
        "has_capture",
    ] {
        assert!(run.get(k).is_some(), "run lacks {k}");
    }
    let balance = get_json(&server, "/api/runs/11/balance").await;
    assert_eq!(keys(&balance[0]), set(&["t_unix_s", "mass_g", "stable"]));
    let rate = get_json(&server, "/api/runs/11/rate-curve").await;
    assert_eq!(keys(&rate[0]), set(&["t_s", "rate_g_per_s"]));
    let accel = get_json(&server, "/api/runs/11/accel").await;
    assert_eq!(accel["samples"].as_array().map(Vec::len), Some(200));
    let spectrum = get_json(&server, "/api/runs/11/spectrum").await;
    assert_eq!(spectrum["peak_hz"], 58.5);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn downloads_come_as_attachments_resolved_by_id() {
    let server = serve().await;
    let r = client()
        .get(server.url("/api/runs/11/capture"))
        .send()
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(r.status(), 200);
    assert_eq!(
        r.headers().get("content-disposition").map(|v| v.as_bytes()),
        Some(&b"attachment; filename=\"run-11-accel.jsonl\""[..])
    );
    let bytes = r.bytes().await.unwrap_or_default();
    assert_eq!(&bytes[..], b"{\"format\":\"rig-capture/1\"}\n");
    let r = client()
        .get(server.url("/api/campaigns/1/export.csv"))
        .send()
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(r.status(), 200);
    assert!(r
        .headers()
        .get("content-type")
        .is_some_and(|v| v.as_bytes().starts_with(b"text/csv")));
    assert_eq!(
        r.headers().get("content-disposition").map(|v| v.as_bytes()),
        Some(&b"attachment; filename=\"campaign-1.csv\""[..])
    );
    let text = r.text().await.unwrap_or_default();
    assert_eq!(text.lines().next(), Some("run,treatment,mass_g"));
    assert_eq!(text.lines().count(), 11);
}
