//! The token guards: every mutating endpoint refuses a request without the right token (and the
//! backend never hears of it); STOP works without one and records who asked; reads are open on
//! loopback, need the token with `read_token` or off loopback; control requests are logged with
//! who and what, and the token text never appears in the log; CORS only when configured.

use rig_web::{ControlAction, WebConfig};

use crate::support::*;

/// Every mutating endpoint but STOP, typed from the issue: (path, body).
fn mutating() -> Vec<(String, &'static str)> {
    let mut v = vec![("/api/campaigns".to_string(), "{}")];
    for action in ["pause", "pause-now", "resume", "abort", "confirm-load"] {
        v.push((format!("/api/campaigns/{CAMPAIGN}/{action}"), ""));
    }
    v
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_mutating_endpoint_needs_the_token() {
    let server = serve().await;
    let http = client();
    let wrong = [
        None,
        Some("Bearer not-the-token-0123456789".to_string()),
        Some(format!("Basic {TOKEN}")),
        Some(format!("Bearer {TOKEN}x")),
        Some("Bearer".to_string()),
    ];
    for (path, body) in mutating() {
        for auth in &wrong {
            let mut req = http.post(server.url(&path)).body(body);
            if let Some(a) = auth {
                req = req.header("authorization", a);
            }
            let r = req.send().await.unwrap_or_else(|e| panic!("{path}: {e}"));
            assert_eq!(r.status(), 401, "{path} with {auth:?}");
            assert_eq!(
                r.headers().get("www-authenticate").map(|v| v.as_bytes()),
                Some(&b"Bearer realm=\"rigd\""[..]),
                "{path}"
            );
            let body = json_of(r).await;
            assert!(
                body["error"].as_str().is_some_and(|e| e.contains("token")),
                "{body}"
            );
        }
    }
    assert_eq!(
        server.fake.control_calls(),
        vec![],
        "a refused request reached the backend"
    );

    // With the token (any case of the scheme) each goes through, recorded with the token's id.
    for (path, body) in mutating() {
        let r = http
            .post(server.url(&path))
            .header("authorization", format!("bearer {TOKEN}"))
            .body(body)
            .send()
            .await
            .unwrap_or_else(|e| panic!("{path}: {e}"));
        assert!(r.status().is_success(), "{path}: {}", r.status());
    }
    let calls = server.fake.control_calls();
    assert_eq!(calls.len(), 6);
    let id = token().id().to_string();
    for call in &calls {
        let caller = match call {
            Call::Start(_, c) | Call::Control(_, _, c) | Call::Stop(c) => c,
            other => panic!("{other:?}"),
        };
        assert_eq!(caller.token_id.as_deref(), Some(id.as_str()));
        assert!(caller.peer.is_some_and(|p| p.ip().is_loopback()));
    }
    let actions: Vec<ControlAction> = calls
        .iter()
        .filter_map(|c| match c {
            Call::Control(CAMPAIGN, a, _) => Some(*a),
            _ => None,
        })
        .collect();
    assert_eq!(actions, ControlAction::ALL.to_vec());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn stop_works_without_a_token_and_records_who_asked() {
    let server = serve().await;
    let http = client();
    let r = http
        .post(server.url("/api/motor/stop"))
        .send()
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(r.status(), 200);
    let body = json_of(r).await;
    assert_eq!(body["run_aborted"], RUN);
    assert_eq!(body["campaign_paused"], CAMPAIGN);
    // With our token, and with a wrong one (a STOP is never refused).
    for auth in [
        format!("Bearer {TOKEN}"),
        "Bearer wrong-wrong-wrong-wrong".into(),
    ] {
        let r = http
            .post(server.url("/api/motor/stop"))
            .header("authorization", auth)
            .send()
            .await
            .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(r.status(), 200);
    }
    let callers: Vec<_> = server
        .fake
        .control_calls()
        .into_iter()
        .map(|c| match c {
            Call::Stop(c) => c,
            other => panic!("{other:?}"),
        })
        .collect();
    assert_eq!(callers.len(), 3);
    assert_eq!(callers[0].token_id, None);
    assert!(callers[0].peer.is_some_and(|p| p.ip().is_loopback()));
    assert!(callers[0].to_string().starts_with("loopback 127.0.0.1:"));
    assert_eq!(callers[1].token_id.as_deref(), Some(token().id()));
    assert_eq!(callers[2].token_id, None);
}

async fn status_of(server: &Server, path: &str, with_token: bool) -> u16 {
    let mut req = client().get(server.url(path));
    if with_token {
        req = req.bearer_auth(TOKEN);
    }
    req.send()
        .await
        .unwrap_or_else(|e| panic!("{path}: {e}"))
        .status()
        .as_u16()
}

const READS: [&str; 7] = [
    "/api/status",
    "/api/campaigns",
    "/api/campaigns/1/stats",
    "/api/campaigns/1/twin",
    "/api/runs",
    "/api/runs/11/balance",
    "/plots/runs/11/rate.svg",
];

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn reads_are_open_on_loopback_and_need_the_token_elsewhere() {
    let open = serve().await;
    for path in READS {
        assert_eq!(status_of(&open, path, false).await, 200, "{path}");
    }
    let read_token = serve_with(Fake::new(), loopback_config().read_token(true)).await;
    // Listening on every interface: reads need the token whatever read_token says.
    let lan = serve_with(
        Fake::new(),
        WebConfig::new(token(), ([0, 0, 0, 0], 8080).into()).read_token(false),
    )
    .await;
    for server in [&read_token, &lan] {
        for path in READS.iter().chain(["/api/live"].iter()) {
            assert_eq!(status_of(server, path, false).await, 401, "{path}");
        }
        for path in READS {
            assert_eq!(status_of(server, path, true).await, 200, "{path}");
        }
        // The pages hold no data: served to anyone; STOP always works.
        for path in ["/", "/campaigns", "/runs/11", "/assets/app.js"] {
            assert_eq!(status_of(server, path, false).await, 200, "{path}");
        }
        let r = client()
            .post(server.url("/api/motor/stop"))
            .send()
            .await
            .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(r.status(), 200);
    }
    // A refused read never reached the backend: each was served once, with the token.
    for server in [&read_token, &lan] {
        let calls = server.fake.calls();
        for call in [
            Call::Status,
            Call::Campaigns,
            Call::Runs(None),
            Call::Stats(1),
            Call::Twin(1),
        ] {
            assert_eq!(calls.iter().filter(|c| **c == call).count(), 1, "{call:?}");
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn open_reads_need_a_loopback_host_name() {
    // A page elsewhere whose name was made to resolve to 127.0.0.1 (DNS rebinding) sends its
    // own name as Host: it reads nothing without the token.
    let server = serve().await;
    for host in ["localhost:8080", "127.0.0.1", "[::1]:8080"] {
        let (status, _) = raw_request_to(server.addr, host, "GET", "/api/status").await;
        assert_eq!(status, 200, "{host}");
    }
    for host in [
        "evil.example",
        "evil.example:8080",
        "localhost.evil.example",
    ] {
        let (status, body) = raw_request_to(server.addr, host, "GET", "/api/status").await;
        assert_eq!(status, 401, "{host}: {body}");
        let (status, _) = raw_request_to(server.addr, host, "GET", "/").await;
        assert_eq!(status, 200, "{host}: the page shell holds no data");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn control_requests_are_logged_with_who_and_what_and_never_the_token() {
    let server = serve().await;
    let http = client();
    let r = http
        .post(server.url("/api/campaigns/1/pause-now"))
        .bearer_auth(TOKEN)
        .send()
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(r.status(), 202);
    let r = http
        .post(server.url("/api/campaigns/1/abort"))
        .send()
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(r.status(), 401);
    let r = http
        .post(server.url("/api/motor/stop"))
        .send()
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(r.status(), 200);
    let log = log_text();
    let id = token().id().to_string();
    let port = |line: &&str| line.contains("127.0.0.1:");
    assert!(
        log.lines()
            .filter(port)
            .any(|l| l.contains(&format!("token {id}"))
                && l.contains("pause-now")
                && l.contains("control request")),
        "{log}"
    );
    assert!(
        log.lines()
            .any(|l| l.contains("refused") && l.contains("/api/campaigns/1/abort")),
        "{log}"
    );
    assert!(
        log.lines()
            .any(|l| l.contains("STOP") && l.contains("loopback 127.0.0.1:")),
        "{log}"
    );
    assert!(!log.contains(TOKEN), "the token was logged");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn no_cors_headers_unless_configured() {
    let plain = serve().await;
    let r = client()
        .get(plain.url("/api/status"))
        .header("origin", "https://elsewhere.example")
        .send()
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(r.status(), 200);
    assert!(r.headers().get("access-control-allow-origin").is_none());

    let config = loopback_config()
        .cors_origins(vec!["https://bench.example".into()])
        .unwrap_or_else(|e| panic!("{e}"));
    let cors = serve_with(Fake::new(), config).await;
    let preflight = |origin: &'static str| {
        client()
            .request(reqwest::Method::OPTIONS, cors.url("/api/campaigns/1/pause"))
            .header("origin", origin)
            .header("access-control-request-method", "POST")
            .header("access-control-request-headers", "authorization")
            .send()
    };
    let r = preflight("https://bench.example")
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(
        r.headers()
            .get("access-control-allow-origin")
            .map(|v| v.as_bytes()),
        Some(&b"https://bench.example"[..])
    );
    let r = preflight("https://elsewhere.example")
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    assert!(r.headers().get("access-control-allow-origin").is_none());
    // The preflight is not a control request.
    assert_eq!(cors.fake.control_calls(), vec![]);
}
