//! The live stream never holds the acquisition up: during a simulated campaign with 20 live
//! clients reading and one that connected and never reads, every run's stored capture is, byte
//! for byte, the capture of the same campaign run with no client at all (no sample lost or
//! moved); the 20 readers get the documented events; the stalled client is dropped and, when
//! it reads at last, finds the `lagged` event and the end of its stream.

use std::time::Duration;

use crate::support::serve::Server;
use futures_util::StreamExt;
use tokio::io::{AsyncReadExt, AsyncWriteExt};

const MINUTES: Duration = Duration::from_secs(60);
const DESIGN: &str = r#"{"replicates": 20, "seed": 21, "procedure": {"settle_s": 2}}"#;

/// Every stored accelerometer capture of campaign `id`, in run order.
fn captures(server: &Server, id: i64) -> Vec<Vec<u8>> {
    let conn = rusqlite::Connection::open_with_flags(
        &server.db,
        rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY,
    )
    .unwrap();
    let mut st = conn
        .prepare(
            "SELECT k.path FROM captures k JOIN runs r ON r.id = k.run_id
             WHERE r.campaign_id = ?1 AND k.kind = 'accel' ORDER BY r.id",
        )
        .unwrap();
    let paths: Vec<String> = st
        .query_map([id], |r| r.get(0))
        .unwrap()
        .map(Result::unwrap)
        .collect();
    paths
        .iter()
        .map(|p| std::fs::read(server.dir.join(p)).unwrap())
        .collect()
}

/// The events of an SSE text: (event, data) pairs.
fn events(text: &str) -> Vec<(String, String)> {
    let mut out = Vec::new();
    let (mut name, mut data) = (String::new(), String::new());
    for line in text.lines() {
        if let Some(n) = line.strip_prefix("event:") {
            name = n.trim().to_string();
        } else if let Some(d) = line.strip_prefix("data:") {
            data = d.trim().to_string();
        } else if line.is_empty() && !name.is_empty() {
            out.push((std::mem::take(&mut name), std::mem::take(&mut data)));
        }
    }
    out
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_stalled_client_and_twenty_readers_lose_no_sample_and_the_stalled_one_is_dropped() {
    // The reference: the campaign with nobody watching.
    let quiet = Server::start("live-quiet", "max", &[]);
    let id = quiet.start_campaign(DESIGN).await;
    quiet.wait_status(id, "completed", 10 * MINUTES).await;
    let reference = captures(&quiet, id);
    assert_eq!(reference.len(), 60);
    drop(quiet);

    let busy = Server::start("live-busy", "max", &[]);
    let addr = busy.base.trim_start_matches("http://").to_string();
    // The stalled client: asks for the stream with a small receive buffer, then never reads.
    let socket = tokio::net::TcpSocket::new_v4().unwrap();
    socket.set_recv_buffer_size(4096).unwrap();
    let mut stalled = socket.connect(addr.parse().unwrap()).await.unwrap();
    stalled
        .write_all(
            format!("GET /api/live HTTP/1.1\r\nHost: {addr}\r\nAccept: text/event-stream\r\nConnection: close\r\n\r\n")
                .as_bytes(),
        )
        .await
        .unwrap();
    // Twenty readers.
    let mut readers = Vec::new();
    for _ in 0..20 {
        let r = busy.http().get(busy.url("/api/live")).send().await.unwrap();
        assert_eq!(r.status().as_u16(), 200);
        readers.push(tokio::spawn(async move {
            let mut text = String::new();
            let mut body = r.bytes_stream();
            while let Ok(Some(chunk)) =
                tokio::time::timeout(Duration::from_secs(30), body.next()).await
            {
                match chunk {
                    Ok(bytes) => text.push_str(&String::from_utf8_lossy(&bytes)),
                    Err(_) => break,
                }
                if text.contains("\"state\":\"idle\"") {
                    break;
                }
            }
            text
        }));
    }
    let id2 = busy.start_campaign(DESIGN).await;
    busy.wait_status(id2, "completed", 10 * MINUTES).await;

    // No sample lost: every run's capture is the quiet campaign's, byte for byte.
    let watched = captures(&busy, id2);
    assert_eq!(watched.len(), reference.len());
    for (i, (a, b)) in reference.iter().zip(&watched).enumerate() {
        assert!(
            a == b,
            "run {i}'s capture differs with live clients ({} vs {} bytes)",
            a.len(),
            b.len()
        );
    }

    // The readers got the streams of the campaign.
    for r in readers {
        let text = r.await.unwrap();
        let got = events(&text);
        let names: std::collections::BTreeSet<&str> = got.iter().map(|(n, _)| n.as_str()).collect();
        for want in [
            "accel",
            "spectrum",
            "displacement",
            "balance",
            "rate",
            "state",
        ] {
            assert!(names.contains(want), "a reader missed {want}: {names:?}");
        }
        assert!(!names.contains("lagged"), "a reader that reads was dropped");
        for (name, data) in &got {
            let v: serde_json::Value =
                serde_json::from_str(data).unwrap_or_else(|e| panic!("{name}: {e}: {data}"));
            assert!(
                v["t_s"].as_f64().is_some_and(|t| t > 1.0e9),
                "{name}: t_s in Unix s: {data}"
            );
        }
    }

    // The stalled client was dropped and is told so when it reads at last.
    let mut rest = Vec::new();
    let read_all =
        tokio::time::timeout(Duration::from_secs(60), stalled.read_to_end(&mut rest)).await;
    let text = String::from_utf8_lossy(&rest);
    let tail: String = text
        .chars()
        .rev()
        .take(400)
        .collect::<Vec<_>>()
        .into_iter()
        .rev()
        .collect();
    assert!(
        read_all.is_ok(),
        "the stalled client's stream did not end ({} bytes, {} events): …{tail}",
        rest.len(),
        events(&text).len()
    );
    assert!(text.contains("event: lagged"), "no lagged event: …{tail}");
    let lagged = events(&text)
        .into_iter()
        .filter(|(n, _)| n == "lagged")
        .collect::<Vec<_>>();
    assert_eq!(lagged.len(), 1);
    let missed: serde_json::Value = serde_json::from_str(&lagged[0].1).unwrap();
    assert!(missed["missed"].as_u64().is_some_and(|m| m > 0), "{missed}");
    assert!(busy.log_text().contains("live client fell behind"));
}
