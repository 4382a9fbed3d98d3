//! The figures of docs/benchmarks.md's "Service" section: `rigd serve --rig sim` on loopback,
//! loaded by bounded clients of this process only.
//!
//! - API latency: `GET /api/status` p50 and p99 with 20 clients (each a fixed number of
//!   requests, back to back), idle and during a campaign;
//! - a simulated campaign's wall time (the study's 3 treatments × 20 replicates, `--speed max`)
//!   with 0, 20 and 100 live clients reading `/api/live`, the events each client got a second,
//!   and whether every run's capture is byte for byte the one with no client (acquisition
//!   unaffected);
//! - memory: the server's resident set idle, and its peak over a campaign with 20 clients.
//!
//! ```sh
//! cargo build --release -p rig-daemon --bin rigd
//! cargo run --release -p rig-daemon --example bench_serve -- target/release/rigd
//! ```

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use futures_util::StreamExt;

/// The study's design: 3 treatments × 20 replicates, randomised, its procedure as is.
const DESIGN: &str = r#"{"seed": 8}"#;
const STATUS_REQUESTS_PER_CLIENT: usize = 200;

struct Server {
    child: Child,
    base: String,
    token: String,
    dir: PathBuf,
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

fn start(rigd: &Path, name: &str) -> Server {
    let dir = std::env::temp_dir().join(format!("rigd-bench-serve-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("a temporary folder");
    let db = dir.join("rigd.sqlite");
    let mut child = Command::new(rigd)
        .args([
            "serve",
            "--rig",
            "sim",
            "--speed",
            "max",
            "--listen",
            "127.0.0.1:0",
        ])
        .arg("--db")
        .arg(&db)
        .env("RUST_LOG", "warn")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("rigd serve starts");
    let stdout = child.stdout.take().expect("its stdout");
    let mut line = String::new();
    BufReader::new(stdout)
        .read_line(&mut line)
        .expect("the listening line");
    let base = line.trim().trim_start_matches("listening on ").to_string();
    let token = std::fs::read_to_string(dir.join("rigd.token"))
        .expect("the token file")
        .trim()
        .to_string();
    Server {
        child,
        base,
        token,
        dir,
    }
}

/// Resident set and its peak, KiB (`/proc/PID/status`).
fn rss_kib(pid: u32) -> (u64, u64) {
    let text = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
    let field = |name: &str| {
        text.lines()
            .find(|l| l.starts_with(name))
            .and_then(|l| l.split_whitespace().nth(1))
            .and_then(|n| n.parse().ok())
            .unwrap_or(0)
    };
    (field("VmRSS:"), field("VmHWM:"))
}

/// CPU time the process has used, s (user + system, `/proc/PID/stat`, at 100 ticks a second).
fn cpu_s(pid: u32) -> f64 {
    let text = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
    // The fields after the command name, which is in parentheses and may hold spaces.
    let rest = text.rsplit_once(')').map_or("", |(_, r)| r);
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let ticks = |i: usize| {
        fields
            .get(i)
            .and_then(|f| f.parse::<f64>().ok())
            .unwrap_or(0.0)
    };
    // utime and stime are fields 14 and 15 of the line, 12 and 13 after the name and state.
    (ticks(11) + ticks(12)) / 100.0
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() - 1) as f64 * p).round() as usize;
    sorted[i]
}

/// p50 and p99 of `GET /api/status`, ms, over 20 clients.
async fn status_latency(http: &reqwest::Client, base: &str) -> (f64, f64) {
    let mut tasks = Vec::new();
    for _ in 0..20 {
        let http = http.clone();
        let url = format!("{base}/api/status");
        tasks.push(tokio::spawn(async move {
            let mut ms = Vec::with_capacity(STATUS_REQUESTS_PER_CLIENT);
            for _ in 0..STATUS_REQUESTS_PER_CLIENT {
                let t = Instant::now();
                if let Ok(r) = http.get(&url).send().await {
                    let _ = r.bytes().await;
                    ms.push(t.elapsed().as_secs_f64() * 1e3);
                }
            }
            ms
        }));
    }
    let mut all = Vec::new();
    for t in tasks {
        all.extend(t.await.unwrap_or_default());
    }
    all.sort_by(f64::total_cmp);
    (percentile(&all, 0.5), percentile(&all, 0.99))
}

/// What one campaign gave.
struct Figures {
    wall_s: f64,
    /// The server's CPU time over its life (start, the campaign, its clients), s.
    cpu_s: f64,
    per_client_per_s: f64,
    captures: Vec<Vec<u8>>,
    peak_kib: u64,
}

/// A campaign with `clients` live readers.
async fn campaign(rigd: &Path, clients: usize) -> Figures {
    let server = start(rigd, &format!("campaign-{clients}"));
    let http = reqwest::Client::new();
    let mut readers = Vec::new();
    for _ in 0..clients {
        let r = http
            .get(format!("{}/api/live", server.base))
            .send()
            .await
            .expect("a live stream");
        readers.push(tokio::spawn(async move {
            let mut events = 0u64;
            let mut body = r.bytes_stream();
            let mut tail = String::new();
            while let Some(Ok(chunk)) = body.next().await {
                let text = String::from_utf8_lossy(&chunk);
                events += text.matches("\nevent: ").count() as u64
                    + u64::from(text.starts_with("event: "));
                tail.push_str(&text);
                if tail.contains("\"state\":\"idle\"") {
                    break;
                }
                if tail.len() > 4096 {
                    tail = tail.split_off(tail.len() - 256);
                }
            }
            events
        }));
    }
    let t0 = Instant::now();
    let id: i64 = http
        .post(format!("{}/api/campaigns", server.base))
        .bearer_auth(&server.token)
        .body(DESIGN)
        .send()
        .await
        .expect("POST /api/campaigns")
        .json::<serde_json::Value>()
        .await
        .ok()
        .and_then(|v| v["id"].as_i64())
        .expect("a campaign id");
    let mut latency = None;
    loop {
        let v: serde_json::Value = http
            .get(format!("{}/api/campaigns/{id}", server.base))
            .send()
            .await
            .expect("GET campaign")
            .json()
            .await
            .unwrap_or_default();
        if v["status"] != "running" {
            break;
        }
        if latency.is_none() && clients == 20 {
            latency = Some(status_latency(&http, &server.base).await);
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let wall_s = t0.elapsed().as_secs_f64();
    let (_, peak) = rss_kib(server.child.id());
    let cpu = cpu_s(server.child.id());
    let mut events = 0;
    for r in readers {
        events += r.await.unwrap_or(0);
    }
    let per_client_per_s = if clients > 0 {
        events as f64 / clients as f64 / wall_s
    } else {
        0.0
    };
    if let Some((p50, p99)) = latency {
        println!(
            "GET /api/status, 20 clients, during a campaign: p50 {p50:.2} ms, p99 {p99:.2} ms"
        );
    }
    let conn = rusqlite::Connection::open(server.dir.join("rigd.sqlite")).expect("the database");
    let mut st = conn
        .prepare("SELECT path FROM captures WHERE kind = 'accel' ORDER BY run_id")
        .expect("a query");
    let captures = st
        .query_map([], |r| r.get::<_, String>(0))
        .expect("captures")
        .filter_map(Result::ok)
        .map(|p| std::fs::read(server.dir.join(p)).unwrap_or_default())
        .collect();
    Figures {
        wall_s,
        cpu_s: cpu,
        per_client_per_s,
        captures,
        peak_kib: peak,
    }
}

#[tokio::main]
async fn main() {
    let rigd = PathBuf::from(
        std::env::args()
            .nth(1)
            .unwrap_or_else(|| "target/release/rigd".into()),
    );
    {
        let server = start(&rigd, "idle");
        tokio::time::sleep(Duration::from_millis(500)).await;
        let (rss, _) = rss_kib(server.child.id());
        println!("RSS idle: {:.1} MiB", rss as f64 / 1024.0);
        let (p50, p99) = status_latency(&reqwest::Client::new(), &server.base).await;
        println!("GET /api/status, 20 clients, idle: p50 {p50:.2} ms, p99 {p99:.2} ms");
    }
    let quiet = campaign(&rigd, 0).await;
    println!(
        "campaign (60 runs), 0 clients: {:.1} s wall, rigd CPU {:.1} s, peak RSS {:.1} MiB",
        quiet.wall_s,
        quiet.cpu_s,
        quiet.peak_kib as f64 / 1024.0
    );
    // 0 again last: the order of the runs is no part of the figures.
    for clients in [20, 100, 0] {
        let f = campaign(&rigd, clients).await;
        println!(
            "campaign (60 runs), {clients} clients: {:.1} s wall, rigd CPU {:.1} s, {:.1} events/s a client ({:.0} in all), peak RSS {:.1} MiB, captures {}",
            f.wall_s,
            f.cpu_s,
            f.per_client_per_s,
            f.per_client_per_s * clients as f64,
            f.peak_kib as f64 / 1024.0,
            if f.captures == quiet.captures { "identical to the first 0-client run" } else { "DIFFER from the first 0-client run" }
        );
    }
}
