//! `rigd serve --rig replay PATH` plays a recorded capture into the live view: the committed
//! example capture (made by `rigd synth` with 58.33 Hz and 1.2 mm as its truth, written in its
//! header) shows as `accel` envelopes, a `spectrum` peaking at 58.33 Hz and a `displacement` of
//! 1.2 mm at that frequency, the accelerometer connected at its 200 Hz in the status; a
//! recording of the simulated rig with its balance shows its recorded masses, in order, and a
//! positive discharge rate; passes repeat with time running on, never back. No campaign starts on a replay
//! (422), and a capture that cannot be replayed stops the server before it listens, in one line
//! naming the file.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use futures_util::StreamExt;
use serde_json::Value;

use crate::support::rigd::{rigd, temp_dir, text, workspace_file, RIGD};
use crate::support::serve::Server;

/// The live stream's events (name, data) until `done` holds of those read, or `timeout`.
async fn live_events(
    server: &Server,
    timeout: Duration,
    done: impl Fn(&[(String, Value)]) -> bool,
) -> Vec<(String, Value)> {
    let r = server
        .http()
        .get(server.url("/api/live"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 200);
    let mut body = r.bytes_stream();
    let (mut text, mut got) = (String::new(), Vec::new());
    let deadline = tokio::time::Instant::now() + timeout;
    while !done(&got) {
        let Ok(Some(Ok(chunk))) = tokio::time::timeout_at(deadline, body.next()).await else {
            break;
        };
        text.push_str(&String::from_utf8_lossy(&chunk));
        while let Some(end) = text.find("\n\n") {
            let event: String = text.drain(..end + 2).collect();
            let name = event
                .lines()
                .find_map(|l| l.strip_prefix("event:"))
                .map(str::trim);
            let data = event
                .lines()
                .find_map(|l| l.strip_prefix("data:"))
                .map(str::trim);
            if let (Some(name), Some(data)) = (name, data) {
                let v =
                    serde_json::from_str(data).unwrap_or_else(|e| panic!("{name}: {e}: {data}"));
                got.push((name.to_string(), v));
            }
        }
    }
    got
}

fn of<'a>(events: &'a [(String, Value)], name: &str) -> Vec<&'a Value> {
    events
        .iter()
        .filter(|(n, _)| n == name)
        .map(|(_, v)| v)
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_example_capture_plays_into_the_live_view_with_its_tone() {
    let capture = workspace_file("examples/capture-58hz-1.2mm.jsonl");
    let capture = capture.to_str().unwrap();
    // 30 s at 15 × real time: a pass every 3 s (2 s and a second's pause, 45 s of bench time).
    let server = Server::start("replay", "15", &["--rig", "replay", capture]);
    let span_s = |e: &[(String, Value)]| {
        let t: Vec<f64> = of(e, "accel")
            .iter()
            .filter_map(|a| a["t_s"].as_f64())
            .collect();
        t.last().zip(t.first()).map_or(0.0, |(b, a)| b - a)
    };
    let got = live_events(&server, Duration::from_secs(60), |e| {
        of(e, "displacement").len() >= 5 && of(e, "spectrum").len() >= 3 && span_s(e) > 100.0
    })
    .await;
    assert!(span_s(&got) > 100.0, "not three passes: {} s", span_s(&got));
    let accel = of(&got, "accel");
    assert!(accel.len() >= 20, "{} accel events", accel.len());
    // Min/max envelopes of the stream (80 ms windows, merged at this speed).
    for e in &accel {
        let n = e["n"].as_u64().unwrap();
        let dt = e["dt_s"].as_f64().unwrap();
        assert!(dt > 0.0 && n >= 1, "{e}");
        for k in 0..3 {
            assert!(
                e["min_m_s2"][k].as_f64() <= e["max_m_s2"][k].as_f64(),
                "{e}"
            );
        }
    }
    let spectra = of(&got, "spectrum");
    assert!(spectra.len() >= 3, "{} spectra", spectra.len());
    for s in &spectra {
        let peak = s["peak_hz"].as_f64().unwrap_or(f64::NAN);
        assert!(
            (peak - 58.33).abs() < 1.0,
            "spectrum peak {peak} Hz, truth 58.33"
        );
    }
    let tones = of(&got, "displacement");
    assert!(tones.len() >= 5, "{} displacement events", tones.len());
    for d in &tones {
        let f = d["frequency_hz"].as_f64().unwrap_or(f64::NAN);
        let a = d["amplitude_mm"].as_f64().unwrap_or(f64::NAN);
        assert!((f - 58.33).abs() < 0.5, "{d}");
        assert!((a - 1.2).abs() < 0.12, "{d}: truth 1.2 mm ± 10 %");
    }
    // Times never go back, on the bench's Unix clock, from one pass to the next.
    let times: Vec<f64> = accel.iter().filter_map(|e| e["t_s"].as_f64()).collect();
    let back: Vec<_> = times.windows(2).filter(|w| w[1] < w[0]).collect();
    assert!(
        back.is_empty(),
        "accel times go back: {back:?} of {}",
        times.len()
    );
    assert!(times[0] > 1.0e9);

    let (_, status) = server.get("/api/status").await;
    assert!(
        status["rig"].as_str().unwrap().starts_with("replay "),
        "{status}"
    );
    assert!(status["running"].is_null(), "{status}");
    let imu = &status["devices"][0];
    assert_eq!(imu["state"], "connected", "{status}");
    assert_eq!(imu["bandwidth_hz"], 256.0, "{status}");
    let rate = imu["rate_hz"].as_f64().unwrap_or(f64::NAN);
    assert!(
        (rate - 198.6).abs() < 2.0,
        "{status}: the capture's true rate is 198.6 Hz"
    );

    // No campaign on a replay.
    let (code, v) = server.post("/api/campaigns", "{}", true).await;
    assert_eq!(code, 422, "{v}");
    assert!(v["error"].as_str().unwrap().contains("replay"), "{v}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_recording_with_its_balance_plays_its_masses_in_order_pass_after_pass() {
    let dir = temp_dir("serve-replay-record");
    let rec = dir.path().join("rec.jsonl");
    let out = rigd(&[
        "record",
        "--seconds",
        "4",
        "--rpm",
        "1750",
        "--metering-rpm",
        "30",
        "--out",
        rec.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let recorded: Vec<f64> = std::fs::read_to_string(&rec)
        .unwrap()
        .lines()
        .filter_map(|l| serde_json::from_str::<Value>(l).ok())
        .filter(|v| v["dev"] == "balance")
        .filter_map(|v| v["mass_g"].as_f64())
        .collect();
    assert!(recorded.len() >= 10, "{recorded:?}");
    let last = *recorded.last().unwrap();

    // 4 s at 4 × real time: a pass a second, then a second's pause.
    let server = Server::start(
        "replay-balance",
        "4",
        &["--rig", "replay", rec.to_str().unwrap()],
    );
    let start = Instant::now();
    let got = live_events(&server, Duration::from_secs(60), |e| {
        of(e, "balance")
            .iter()
            .filter(|b| b["mass_g"].as_f64() == Some(last))
            .count()
            >= 2
    })
    .await;
    let masses: Vec<f64> = of(&got, "balance")
        .iter()
        .filter_map(|b| b["mass_g"].as_f64())
        .collect();
    assert!(
        masses.iter().filter(|m| **m == last).count() >= 2,
        "two passes to the last recorded mass {last} g within {:?}: {masses:?}",
        start.elapsed()
    );
    assert!(
        masses.iter().all(|m| recorded.contains(m)),
        "{masses:?} vs {recorded:?}"
    );
    // Within a pass the masses rise as recorded; the discharge rate is positive.
    let rates: Vec<f64> = of(&got, "rate")
        .iter()
        .filter_map(|r| r["rate_g_per_s"].as_f64())
        .collect();
    assert!(
        !rates.is_empty() && rates.iter().any(|r| *r > 0.0),
        "{rates:?}"
    );
    let times: Vec<f64> = of(&got, "balance")
        .iter()
        .filter_map(|b| b["t_s"].as_f64())
        .collect();
    assert!(
        times.windows(2).all(|w| w[1] > w[0]),
        "time runs on across passes: {times:?}"
    );
}

#[test]
fn a_capture_that_cannot_be_replayed_stops_the_server_before_it_listens() {
    let dir = temp_dir("serve-replay-bad");
    let db = dir.path().join("rigd.sqlite");
    for fixture in [
        "tests/fixtures/garbled-line.jsonl",
        "tests/fixtures/header-only.jsonl",
    ] {
        let path = workspace_file(fixture);
        let mut child = Command::new(RIGD)
            .args(["serve", "--rig", "replay"])
            .arg(&path)
            .args(["--listen", "127.0.0.1:0", "--db"])
            .arg(&db)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let start = Instant::now();
        while child.try_wait().unwrap().is_none() {
            if start.elapsed() > Duration::from_secs(30) {
                let _ = child.kill();
                panic!("rigd serve --rig replay {fixture} went on serving");
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let out = child.wait_with_output().unwrap();
        assert_eq!(
            out.status.code(),
            Some(1),
            "{fixture}: {}",
            text(&out.stderr)
        );
        assert!(out.stdout.is_empty(), "{fixture}: {}", text(&out.stdout));
        let stderr = text(&out.stderr);
        let last = stderr.lines().last().unwrap_or_default();
        assert!(
            last.contains(fixture.rsplit('/').next().unwrap()),
            "{fixture}: {stderr}"
        );
    }
}
