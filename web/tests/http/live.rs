//! `GET /api/live` over a real socket: every event type arrives in the order published, as its
//! own SSE event type with the inner JSON (with `t_s`) as data; a client that connects and never
//! reads is dropped (its subscription released) and, when it finally reads, finds the events it
//! got in order and a last `lagged` event, while every publish returned at once and a reading
//! client beside it got every event; a client that goes away releases its subscription; closing
//! the hub ends every live response.

use std::time::Duration;

use futures_util::StreamExt;
use rig_web::api::{ControlAction, Spectrum};
use rig_web::live::*;
use tokio::io::{AsyncReadExt, AsyncWriteExt};

use crate::support::*;

/// Reads SSE events off a reqwest response.
struct Reader {
    stream: std::pin::Pin<
        Box<dyn futures_util::Stream<Item = reqwest::Result<axum::body::Bytes>> + Send>,
    >,
    parser: SseParser,
    got: Vec<WireEvent>,
}

impl Reader {
    async fn open(server: &Server) -> Self {
        let r = client()
            .get(server.url("/api/live"))
            .send()
            .await
            .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(r.status(), 200);
        assert!(r
            .headers()
            .get("content-type")
            .is_some_and(|v| v.as_bytes().starts_with(b"text/event-stream")));
        Self {
            stream: Box::pin(r.bytes_stream()),
            parser: SseParser::default(),
            got: Vec::new(),
        }
    }

    /// Read until `n` events in all have arrived (bounded: 20 s).
    async fn until(&mut self, n: usize) {
        let deadline = tokio::time::Instant::now() + Duration::from_secs(20);
        while self.got.len() < n {
            let next = tokio::time::timeout_at(deadline, self.stream.next()).await;
            match next {
                Ok(Some(Ok(chunk))) => {
                    let text = String::from_utf8_lossy(&chunk).into_owned();
                    self.got.extend(self.parser.feed(&text));
                }
                other => panic!(
                    "stream ended or stalled at {} of {n}: {other:?}",
                    self.got.len()
                ),
            }
        }
    }
}

fn one_of_each(t0: f64) -> Vec<LiveEvent> {
    vec![
        LiveEvent::State(StateChange {
            t_s: t0,
            campaign_id: Some(1),
            run_id: Some(11),
            treatment: Some("58.33Hz/1.2mm".into()),
            from: Some("prepare".into()),
            state: "await-load".into(),
            remaining_s: None,
            reason: None,
        }),
        LiveEvent::Prompt(Prompt {
            t_s: t0 + 0.1,
            campaign_id: 1,
            run_id: Some(11),
            message: "Load 1.0 kg of urea into the hopper".into(),
            action: ControlAction::ConfirmLoad,
            label: "load 1.0 kg — confirm".into(),
            open: true,
        }),
        LiveEvent::Accel(AccelEnvelope {
            t_s: t0 + 0.2,
            dt_s: 0.08,
            n: 16,
            min_m_s2: [-160.0, -3.0, 9.7],
            max_m_s2: [161.0, 3.0, 9.9],
        }),
        LiveEvent::Spectrum(Spectrum {
            t_s: t0 + 0.3,
            resolution_hz: 0.5,
            amplitude_m_s2: vec![0.1, 0.2, 160.0],
            peak_hz: Some(1.0),
        }),
        LiveEvent::Displacement(Displacement {
            t_s: t0 + 0.4,
            amplitude_mm: 1.19,
            frequency_hz: Some(58.3),
        }),
        LiveEvent::Balance(LiveBalance {
            t_s: t0 + 0.5,
            mass_g: 12.0,
            stable: false,
        }),
        LiveEvent::Rate(LiveRate {
            t_s: t0 + 0.6,
            rate_g_per_s: 18.9,
        }),
        LiveEvent::Alarm(Alarm {
            t_s: t0 + 0.7,
            severity: AlarmSeverity::Warning,
            source: "balance".into(),
            message: "balance stale for 2 s".into(),
        }),
    ]
}

fn check(got: &WireEvent, want: &LiveEvent) {
    assert_eq!(got.name, want.name());
    let data: serde_json::Value =
        serde_json::from_str(&got.data).unwrap_or_else(|e| panic!("{e}: {}", got.data));
    let expected: serde_json::Value = serde_json::from_str(&want.data_json()).unwrap_or_default();
    assert_eq!(data, expected);
    assert_eq!(data["t_s"].as_f64(), Some(want.t_s()));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn events_arrive_in_order_with_their_type_and_t_s() {
    let server = serve().await;
    let mut reader = Reader::open(&server).await;
    assert!(wait_subscribers(&server.fake.hub, 1).await);
    let mut published = one_of_each(1000.0);
    let mut d = rig_web::Decimator::for_page();
    for i in 0..2000 {
        let t = 1001.0 + i as f64 / 200.0;
        if let Some(e) = d.push(t, [i as f64, 0.0, 9.81]) {
            published.push(LiveEvent::Accel(e));
        }
    }
    for e in &published {
        server.fake.hub.publish(e.clone());
    }
    reader.until(published.len()).await;
    let names: Vec<&str> = reader.got.iter().take(8).map(|e| e.name.as_str()).collect();
    assert_eq!(
        names,
        [
            "state",
            "prompt",
            "accel",
            "spectrum",
            "displacement",
            "balance",
            "rate",
            "alarm"
        ]
    );
    for (got, want) in reader.got.iter().zip(&published) {
        check(got, want);
    }
    let ts: Vec<f64> = published.iter().map(LiveEvent::t_s).collect();
    assert!(ts.windows(2).all(|w| w[1] > w[0]));
}

/// A spectrum of `bins` bins (about 20 bytes of JSON a bin) at `t_s`.
fn big(t_s: f64, bins: usize) -> LiveEvent {
    LiveEvent::Spectrum(Spectrum {
        t_s,
        resolution_hz: 0.1,
        amplitude_m_s2: (0..bins).map(|i| (i as f64 + t_s) / 7.0).collect(),
        peak_hz: None,
    })
}

/// The body of a chunked HTTP response read so far: (headers seen, decoded body, complete).
fn dechunk(raw: &[u8]) -> (bool, Vec<u8>, bool) {
    let Some(head_end) = raw.windows(4).position(|w| w == b"\r\n\r\n") else {
        return (false, Vec::new(), false);
    };
    let mut i = head_end + 4;
    let mut body = Vec::new();
    loop {
        let Some(line_end) = raw[i..].windows(2).position(|w| w == b"\r\n") else {
            return (true, body, false);
        };
        let size_text = String::from_utf8_lossy(&raw[i..i + line_end]).into_owned();
        let size = usize::from_str_radix(size_text.split(';').next().unwrap_or("").trim(), 16)
            .unwrap_or_else(|e| panic!("chunk size {size_text:?}: {e}"));
        let start = i + line_end + 2;
        if size == 0 {
            return (true, body, true);
        }
        if raw.len() < start + size + 2 {
            return (true, body, false);
        }
        body.extend_from_slice(&raw[start..start + size]);
        i = start + size + 2;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stalled_client_is_dropped_and_told_while_the_publisher_never_waits() {
    let server = serve_with(Fake::new(), loopback_config().sse_client_buffer(32)).await;
    let hub = server.fake.hub.clone();

    // The stalled client: a small receive window, one request, then nothing read.
    let socket = tokio::net::TcpSocket::new_v4().unwrap_or_else(|e| panic!("{e}"));
    socket
        .set_recv_buffer_size(4096)
        .unwrap_or_else(|e| panic!("{e}"));
    let mut stalled = socket
        .connect(server.addr)
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    let request = format!("GET /api/live HTTP/1.1\r\nHost: {}\r\n\r\n", server.addr);
    stalled
        .write_all(request.as_bytes())
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    let mut reader = Reader::open(&server).await;
    assert!(wait_subscribers(&hub, 2).await);

    // Publish in batches the reading client takes in full before the next; stop once the
    // stalled one has been dropped (bounded: 400 batches of 16 × ~40 kB, 256 MB).
    let mut published = Vec::new();
    let mut returned = 0usize;
    let mut dropped = false;
    for batch in 0..400 {
        for k in 0..16 {
            let e = big((batch * 16 + k) as f64, 2048);
            hub.publish(e.clone());
            returned += 1;
            published.push(e);
        }
        reader.until(published.len()).await;
        if hub.subscribers() == 1 {
            dropped = true;
            break;
        }
    }
    assert!(dropped, "the stalled client was never dropped");
    assert_eq!(returned, published.len());
    // The reading client goes on getting everything.
    for k in 0..16 {
        let e = big((published.len() + k) as f64, 16);
        hub.publish(e.clone());
        published.push(e);
    }
    reader.until(published.len()).await;
    assert_eq!(reader.got.len(), published.len());
    for (got, want) in reader.got.iter().zip(&published) {
        check(got, want);
    }

    // Now the stalled client reads: what it got, in order, then `lagged`, then the end.
    let mut raw = Vec::new();
    let mut buf = vec![0u8; 1 << 16];
    let deadline = tokio::time::Instant::now() + Duration::from_secs(60);
    let body = loop {
        let (_, body, complete) = dechunk(&raw);
        if complete {
            break body;
        }
        match tokio::time::timeout_at(deadline, stalled.read(&mut buf)).await {
            Ok(Ok(0)) => break dechunk(&raw).1,
            Ok(Ok(n)) => raw.extend_from_slice(&buf[..n]),
            other => panic!("stalled client's read: {other:?} after {} bytes", raw.len()),
        }
    };
    let head = String::from_utf8_lossy(&raw[..raw.len().min(200)]).into_owned();
    assert!(head.starts_with("HTTP/1.1 200"), "{head}");
    let mut parser = SseParser::default();
    let events = parser.feed(&String::from_utf8_lossy(&body));
    let (last, delivered) = events.split_last().unwrap_or_else(|| panic!("no events"));
    assert_eq!(last.name, "lagged");
    let lagged: serde_json::Value = serde_json::from_str(&last.data).unwrap_or_default();
    let missed = lagged["missed"].as_u64().unwrap_or(0);
    assert!(missed >= 1, "{lagged}");
    assert!(lagged["t_s"].is_number());
    assert!(!delivered.is_empty() && delivered.len() < published.len());
    for (got, want) in delivered.iter().zip(&published) {
        check(got, want);
    }
    // Event i was published at t_s = i: the lagged time is that of the first it did not get.
    assert_eq!(
        lagged["t_s"].as_f64(),
        Some(delivered.len() as f64),
        "{lagged}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_client_that_goes_away_releases_its_subscription() {
    let server = serve().await;
    let hub = server.fake.hub.clone();
    let reader = Reader::open(&server).await;
    assert!(wait_subscribers(&hub, 1).await);
    drop(reader);
    let mut released = false;
    for i in 0..2000 {
        hub.publish(big(i as f64, 64));
        if hub.subscribers() == 0 {
            released = true;
            break;
        }
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    assert!(released);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn closing_the_hub_ends_every_live_response() {
    // What a graceful shutdown needs: open live responses finish instead of holding it up.
    let server = serve().await;
    let hub = server.fake.hub.clone();
    let mut a = Reader::open(&server).await;
    let mut b = Reader::open(&server).await;
    assert!(wait_subscribers(&hub, 2).await);
    hub.publish(big(1.0, 4));
    a.until(1).await;
    b.until(1).await;
    hub.close();
    for reader in [&mut a, &mut b] {
        let end = tokio::time::timeout(Duration::from_secs(10), async {
            while let Some(chunk) = reader.stream.next().await {
                if chunk.is_err() {
                    return false;
                }
            }
            true
        })
        .await;
        assert_eq!(end.ok(), Some(true), "the response did not end cleanly");
    }
}
