//! Bad requests get JSON errors with the right status and never reach the backend: 404 for ids
//! that are not integers and for traversal paths (sent raw, as a client that does not tidy them
//! would), 413 for a 10 MB body (declared or chunked), 400 naming the field, the backend's
//! 400/409/422 passed through with its field and what is running, 405 and unknown paths as
//! JSON, 503 when the backend never confirms a STOP, 500 (and the server going on) when it
//! panics.

use rig_web::{ApiError, Running, STOP_TIMEOUT_S};

use crate::support::*;

/// Read endpoints with an id, typed from the issue and the crate's table.
const ID_READS: [&str; 14] = [
    "/api/campaigns/{}",
    "/api/campaigns/{}/stats",
    "/api/campaigns/{}/twin",
    "/api/campaigns/{}/export.csv",
    "/api/runs/{}",
    "/api/runs/{}/capture",
    "/api/runs/{}/balance",
    "/api/runs/{}/rate-curve",
    "/api/runs/{}/accel",
    "/api/runs/{}/spectrum",
    "/plots/campaigns/{}/masses.svg",
    "/plots/runs/{}/accel.svg",
    "/campaigns/{}",
    "/runs/{}",
];

const BAD_IDS: [&str; 9] = [
    "abc",
    "-1",
    "1.5",
    "1e3",
    "0x1",
    "%20",
    "%2E%2E%2F%2E%2E%2Fetc%2Fpasswd",
    "..%2F..%2Fetc%2Fpasswd",
    "%FF",
];

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn ids_that_are_not_integers_are_404_and_never_reach_the_backend() {
    let server = serve().await;
    let http = client();
    for template in ID_READS {
        for id in BAD_IDS {
            let path = template.replace("{}", id);
            let r = http
                .get(server.url(&path))
                .send()
                .await
                .unwrap_or_else(|e| panic!("{path}: {e}"));
            assert_eq!(r.status(), 404, "{path}");
            let body = json_of(r).await;
            assert!(body["error"].is_string(), "{path}: {body}");
            assert!(body.get("field").is_some(), "{path}: {body}");
        }
    }
    for id in BAD_IDS {
        let path = format!("/api/campaigns/{id}/pause");
        let r = http
            .post(server.url(&path))
            .bearer_auth(TOKEN)
            .send()
            .await
            .unwrap_or_else(|e| panic!("{path}: {e}"));
        assert_eq!(r.status(), 404, "{path}");
    }
    assert_eq!(server.fake.calls(), vec![], "a bad id reached the backend");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn traversal_paths_sent_raw_are_404() {
    let server = serve().await;
    for path in [
        "/api/runs/../../etc/passwd",
        "/api/runs/11/../../../etc/passwd",
        "/api/runs/11/capture/../../../../etc/passwd",
        "/api/runs/..%2F..%2Fetc%2Fpasswd/capture",
        "/assets/../Cargo.toml",
        "/assets/..%2F..%2FCargo.toml",
        "/assets/vendor/uplot-1.6.32/../../../src/lib.rs",
        "/plots/runs/11/..%2F..%2F..%2Fetc%2Fpasswd",
    ] {
        let (status, body) = raw_request(server.addr, "GET", path).await;
        assert_eq!(status, 404, "{path}: {body}");
        assert!(!body.contains("root:"), "{path}");
        assert!(!body.contains("[workspace]"), "{path}");
        let json: serde_json::Value =
            serde_json::from_str(&body).unwrap_or_else(|e| panic!("{path}: {e}: {body}"));
        assert!(json["error"].is_string());
    }
    assert_eq!(server.fake.calls(), vec![]);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn unknown_ids_are_404_from_the_backend() {
    let server = serve().await;
    for path in [
        "/api/runs/999",
        "/api/campaigns/999",
        "/api/runs/10/capture",
    ] {
        let r = client()
            .get(server.url(path))
            .send()
            .await
            .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(r.status(), 404, "{path}");
    }
    let calls = server.fake.calls();
    assert_eq!(
        calls,
        vec![Call::Run(999), Call::Campaign(999), Call::Capture(10)]
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_10_mb_body_is_413() {
    let server = serve().await;
    let http = client();
    let big = vec![b' '; 10 * 1024 * 1024];
    for path in ["/api/campaigns", "/api/campaigns/1/pause"] {
        let r = http
            .post(server.url(path))
            .bearer_auth(TOKEN)
            .header("content-type", "application/json")
            .body(big.clone())
            .send()
            .await
            .unwrap_or_else(|e| panic!("{path}: {e}"));
        assert_eq!(r.status(), 413, "{path}");
        let body = json_of(r).await;
        assert!(
            body["error"].as_str().is_some_and(|e| e.contains("limit")),
            "{body}"
        );
    }
    // Chunked: no length declared, cut while reading.
    let chunks: Vec<Result<Vec<u8>, std::io::Error>> =
        (0..160).map(|_| Ok(vec![b' '; 64 * 1024])).collect();
    let r = http
        .post(server.url("/api/campaigns"))
        .bearer_auth(TOKEN)
        .body(reqwest::Body::wrap_stream(futures_util::stream::iter(
            chunks,
        )))
        .send()
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(r.status(), 413);
    assert!(json_of(r).await["error"].is_string());
    // A client that asks before sending (curl does for big bodies) gets the 413 without
    // sending any of it.
    let mut s = tokio::net::TcpStream::connect(server.addr)
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    let head = format!(
        "POST /api/campaigns HTTP/1.1\r\nHost: {}\r\nAuthorization: Bearer {TOKEN}\r\n\
         Content-Length: 10485760\r\nExpect: 100-continue\r\n\r\n",
        server.addr
    );
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    s.write_all(head.as_bytes())
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    let mut buf = vec![0u8; 4096];
    let n = tokio::time::timeout(std::time::Duration::from_secs(10), s.read(&mut buf))
        .await
        .unwrap_or_else(|_| panic!("no reply without the body"))
        .unwrap_or(0);
    let reply = String::from_utf8_lossy(&buf[..n]).into_owned();
    assert!(reply.starts_with("HTTP/1.1 413"), "{reply}");
    assert_eq!(server.fake.control_calls(), vec![]);
}

async fn post_start(server: &Server, body: &str) -> (u16, serde_json::Value) {
    let r = client()
        .post(server.url("/api/campaigns"))
        .bearer_auth(TOKEN)
        .header("content-type", "application/json")
        .body(body.to_string())
        .send()
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    let status = r.status().as_u16();
    (status, json_of(r).await)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_json_values_are_400_naming_the_field() {
    let server = serve().await;
    let cases = [
        (r#"{"replicates": 0}"#, Some("replicates")),
        (r#"{"replicates": 1001}"#, Some("replicates")),
        (r#"{"replicates": "twenty"}"#, Some("replicates")),
        (
            r#"{"treatments": ["no-vibration", 7]}"#,
            Some("treatments[1]"),
        ),
        (r#"{"seed": -1}"#, Some("seed")),
        (r#"{"order": 3}"#, Some("order")),
        (r#"{"procedure": "fast"}"#, Some("procedure")),
        (r#"{"twin": "yes"}"#, Some("twin")),
        (r#"{"replicatez": 3}"#, Some("replicatez")),
        (r#"{"toml": "x = 1", "seed": 3}"#, Some("seed")),
        ("{", None),
        ("[1, 2]", None),
    ];
    for (body, field) in cases {
        let (status, json) = post_start(&server, body).await;
        assert_eq!(status, 400, "{body}: {json}");
        assert_eq!(json["field"].as_str(), field, "{body}: {json}");
        if let Some(f) = field {
            let head = f.split('[').next().unwrap_or(f);
            assert!(
                json["error"].as_str().is_some_and(|e| e.contains(head)),
                "{json}"
            );
        }
    }
    assert_eq!(
        server.fake.control_calls(),
        vec![],
        "a bad body reached the backend"
    );
    // The backend's own verdict (rig-config's) passes through with its field.
    server.fake.expect(Reply::Error(ApiError::invalid(
        "treatments[1]",
        "treatments[1]: unknown treatment \"fast\"",
    )));
    let (status, json) = post_start(&server, r#"{"treatments": ["no-vibration", "fast"]}"#).await;
    assert_eq!(status, 400);
    assert_eq!(json["field"], "treatments[1]");
    assert_eq!(json["error"], "treatments[1]: unknown treatment \"fast\"");
    // A bad query parameter names itself.
    let r = client()
        .get(server.url("/api/runs?campaign=first"))
        .send()
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(r.status(), 400);
    assert_eq!(json_of(r).await["field"], "campaign");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn conflicts_pass_through_with_what_is_running() {
    let server = serve().await;
    let running = Running {
        campaign_id: Some(3),
        run_id: Some(41),
        state: "collect".into(),
        state_remaining_s: Some(12.5),
    };
    server.fake.expect(Reply::Error(ApiError::conflict(
        format!("{running} is running"),
        Some(running.clone()),
    )));
    let (status, json) = post_start(&server, "{}").await;
    assert_eq!(status, 409);
    assert_eq!(json["error"], "campaign 3, run 41 (collect) is running");
    assert_eq!(json["running"]["campaign_id"], 3);
    assert_eq!(json["running"]["run_id"], 41);
    assert_eq!(json["running"]["state"], "collect");
    assert_eq!(json["running"]["state_remaining_s"], 12.5);
    // And a control action the state does not allow: 422.
    server.fake.expect(Reply::Error(ApiError::unprocessable(
        "campaign 1 is completed: nothing to resume",
    )));
    let r = client()
        .post(server.url("/api/campaigns/1/resume"))
        .bearer_auth(TOKEN)
        .send()
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(r.status(), 422);
    assert_eq!(
        json_of(r).await["error"],
        "campaign 1 is completed: nothing to resume"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn unknown_paths_methods_and_actions_are_json_errors() {
    let server = serve().await;
    let http = client();
    let r = http
        .get(server.url("/api/nothing"))
        .send()
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(r.status(), 404);
    assert!(json_of(r).await["error"].is_string());
    for (method, path) in [
        (reqwest::Method::GET, "/api/motor/stop"),
        (reqwest::Method::DELETE, "/api/campaigns/1"),
        (reqwest::Method::PUT, "/api/campaigns"),
    ] {
        let r = http
            .request(method.clone(), server.url(path))
            .bearer_auth(TOKEN)
            .send()
            .await
            .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(r.status(), 405, "{method} {path}");
        assert!(json_of(r).await["error"].is_string());
    }
    let r = http
        .post(server.url("/api/campaigns/1/explode"))
        .bearer_auth(TOKEN)
        .send()
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(r.status(), 404);
    let e = json_of(r).await["error"]
        .as_str()
        .unwrap_or_default()
        .to_string();
    assert!(
        e.contains("explode") && e.contains("pause-now") && e.contains("confirm-load"),
        "{e}"
    );
    assert_eq!(server.fake.control_calls(), vec![]);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_panicking_backend_gets_a_500_and_the_server_goes_on() {
    let server = serve().await;
    let r = client()
        .get(server.url(&format!("/api/runs/{PANICS}")))
        .send()
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(r.status(), 500);
    assert!(json_of(r).await["error"].is_string());
    let r = client()
        .get(server.url("/api/runs/11"))
        .send()
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(r.status(), 200);
    assert!(log_text().contains("fake backend: run 666 panics"));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stop_the_backend_never_confirms_is_503_not_a_hang() {
    let server = serve().await;
    server.fake.expect(Reply::Hang);
    let r = client()
        .post(server.url("/api/motor/stop"))
        .send()
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(r.status(), 503);
    let e = json_of(r).await["error"]
        .as_str()
        .unwrap_or_default()
        .to_string();
    assert!(e.contains(&format!("{STOP_TIMEOUT_S} s")), "{e}");
}
