//! A real `rigd serve` for the tests: the binary spawned on port 0 with a database of its own,
//! its one `listening on http://…` line read from standard output, its token read from the token
//! file it made; its log (standard error, JSON lines) kept in a file. Dropped, it is killed (and
//! its scratch folder removed unless [`Server::keep`] kept it for a restart).

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;

use super::rigd::{temp_dir, RIGD};

/// A running server.
pub struct Server {
    pub child: Child,
    /// What it printed: `http://ADDR:PORT`.
    pub listening: String,
    /// Where requests go: `listening`, with a wildcard address as `127.0.0.1`.
    pub base: String,
    pub token: String,
    /// The token file it read or made (`--token-file`, or `rigd.token` beside the database).
    pub token_file: PathBuf,
    pub dir: PathBuf,
    pub db: PathBuf,
    pub log: PathBuf,
    http: reqwest::Client,
    /// The scratch folder [`Server::start`] made, removed on drop unless kept.
    scratch: Option<tempfile::TempDir>,
}

impl Server {
    /// `rigd serve --rig sim --speed SPEED` with `extra` arguments on a fresh database (`extra`
    /// may name another `--rig` or `--listen`).
    pub fn start(name: &str, speed: &str, extra: &[&str]) -> Self {
        let scratch = temp_dir(&format!("serve-{name}"));
        let mut server = Self::start_in(scratch.path(), speed, extra);
        server.scratch = Some(scratch);
        server
    }

    /// The same in `dir` (its `rigd.sqlite`; a restart finds what the last server left).
    pub fn start_in(dir: &Path, speed: &str, extra: &[&str]) -> Self {
        let db = dir.join("rigd.sqlite");
        let log = dir.join(format!(
            "serve-{}.log",
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map(|d| d.as_nanos())
                .unwrap_or(0)
        ));
        let log_file = std::fs::File::create(&log).unwrap();
        let mut args = vec!["serve"];
        if !extra.contains(&"--rig") {
            args.extend(["--rig", "sim"]);
        }
        args.extend([
            "--speed",
            speed,
            "--db",
            db.to_str().unwrap(),
            "--log-format",
            "json",
        ]);
        if !extra.contains(&"--listen") {
            args.extend(["--listen", "127.0.0.1:0"]);
        }
        args.extend_from_slice(extra);
        let token_file = extra
            .iter()
            .position(|a| *a == "--token-file")
            .and_then(|i| extra.get(i + 1))
            .map_or_else(|| dir.join("rigd.token"), PathBuf::from);
        let mut child = Command::new(RIGD)
            .args(&args)
            .env("RUST_LOG", "info")
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::from(log_file))
            .spawn()
            .expect("rigd serve starts");
        let stdout = child.stdout.take().unwrap();
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let mut lines = BufReader::new(stdout).lines();
            let first = lines.next().and_then(Result::ok);
            let _ = tx.send(first);
            // Anything more on standard output would be a bug; drain it so rigd never blocks.
            for line in lines.map_while(Result::ok) {
                eprintln!("rigd serve printed more on stdout: {line}");
            }
        });
        let line = rx
            .recv_timeout(Duration::from_secs(120))
            .ok()
            .flatten()
            .unwrap_or_else(|| {
                let log = std::fs::read_to_string(&log).unwrap_or_default();
                panic!("no listening line from rigd serve; its log:\n{log}")
            });
        let listening = line
            .strip_prefix("listening on ")
            .unwrap_or_else(|| panic!("first line {line:?}"))
            .to_string();
        let base = listening.replace("http://0.0.0.0:", "http://127.0.0.1:");
        assert!(base.starts_with("http://127.0.0.1:"), "{listening}");
        let token = std::fs::read_to_string(&token_file)
            .unwrap_or_else(|e| panic!("the token file {}: {e}", token_file.display()))
            .trim()
            .to_string();
        Self {
            child,
            listening,
            base,
            token,
            token_file,
            dir: dir.to_path_buf(),
            db,
            log,
            http: reqwest::Client::builder()
                .timeout(Duration::from_secs(30))
                .build()
                .unwrap(),
            scratch: None,
        }
    }

    /// Keep the folder after this server (a restart reuses it; the caller removes it).
    pub fn keep(&mut self) {
        if let Some(scratch) = self.scratch.take() {
            let _ = scratch.keep();
        }
    }

    pub fn url(&self, path: &str) -> String {
        format!("{}{path}", self.base)
    }

    pub fn http(&self) -> &reqwest::Client {
        &self.http
    }

    /// GET `path` (no token): status and JSON body (`Null` when not JSON).
    pub async fn get(&self, path: &str) -> (u16, Value) {
        let r = self.http.get(self.url(path)).send().await.unwrap();
        let status = r.status().as_u16();
        let body = r.text().await.unwrap_or_default();
        (status, serde_json::from_str(&body).unwrap_or(Value::Null))
    }

    /// GET `path` with the token: status and JSON body.
    pub async fn get_with_token(&self, path: &str) -> (u16, Value) {
        let r = self
            .http
            .get(self.url(path))
            .bearer_auth(&self.token)
            .send()
            .await
            .unwrap();
        let status = r.status().as_u16();
        let body = r.text().await.unwrap_or_default();
        (status, serde_json::from_str(&body).unwrap_or(Value::Null))
    }

    /// GET `path` and its body as bytes.
    pub async fn get_bytes(&self, path: &str) -> (u16, Vec<u8>) {
        let r = self.http.get(self.url(path)).send().await.unwrap();
        let status = r.status().as_u16();
        (status, r.bytes().await.unwrap_or_default().to_vec())
    }

    /// POST `body` to `path`, with the token when `token`.
    pub async fn post(&self, path: &str, body: &str, token: bool) -> (u16, Value) {
        let mut req = self
            .http
            .post(self.url(path))
            .header("content-type", "application/json")
            .body(body.to_string());
        if token {
            req = req.bearer_auth(&self.token);
        }
        let r = req.send().await.unwrap();
        let status = r.status().as_u16();
        let text = r.text().await.unwrap_or_default();
        (status, serde_json::from_str(&text).unwrap_or(Value::Null))
    }

    /// Start a campaign; its id.
    pub async fn start_campaign(&self, body: &str) -> i64 {
        let (status, v) = self.post("/api/campaigns", body, true).await;
        assert_eq!(status, 201, "{v}");
        v["id"].as_i64().unwrap()
    }

    /// A control action on campaign `id`, with the token; status and body.
    pub async fn control(&self, id: i64, action: &str) -> (u16, Value) {
        self.post(&format!("/api/campaigns/{id}/{action}"), "", true)
            .await
    }

    /// Poll `GET path` until `done` holds of its JSON, or panic after `timeout`.
    pub async fn wait_json(
        &self,
        path: &str,
        timeout: Duration,
        what: &str,
        done: impl Fn(&Value) -> bool,
    ) -> Value {
        let start = Instant::now();
        let mut last = Value::Null;
        while start.elapsed() < timeout {
            let (status, v) = self.get_with_token(path).await;
            if status == 200 && done(&v) {
                return v;
            }
            last = v;
            tokio::time::sleep(Duration::from_millis(25)).await;
        }
        panic!(
            "{what}: not within {timeout:?}; last {path}: {last}\nlog:\n{}",
            self.log_text()
        );
    }

    /// Wait until campaign `id` has status `status`.
    pub async fn wait_status(&self, id: i64, status: &str, timeout: Duration) -> Value {
        self.wait_json(
            &format!("/api/campaigns/{id}"),
            timeout,
            &format!("campaign {id} {status}"),
            |v| v["status"] == status,
        )
        .await
    }

    /// Wait until the status says a run of campaign `id` is in `state`.
    pub async fn wait_state(&self, state: &str, timeout: Duration) -> Value {
        self.wait_json("/api/status", timeout, state, |v| {
            v["running"]["state"] == state && v["running"]["run_id"].is_i64()
        })
        .await
    }

    pub fn log_text(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    /// The log's JSON lines.
    pub fn log_lines(&self) -> Vec<Value> {
        self.log_text()
            .lines()
            .filter_map(|l| serde_json::from_str(l).ok())
            .collect()
    }

    /// Send `signal` and wait for the exit; the status and how long it took.
    pub fn signal_and_wait(&mut self, signal: rustix::process::Signal) -> (ExitStatus, Duration) {
        let pid = rustix::process::Pid::from_raw(self.child.id() as i32).unwrap();
        let sent = Instant::now();
        rustix::process::kill_process(pid, signal).unwrap();
        loop {
            if let Some(status) = self.child.try_wait().unwrap() {
                return (status, sent.elapsed());
            }
            if sent.elapsed() > Duration::from_secs(30) {
                let _ = self.child.kill();
                panic!("rigd serve did not exit within 30 s of {signal:?}");
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    /// SIGKILL it (and reap it, so that the next server sees the pid gone).
    pub fn kill(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }

    /// A read-only look at the database.
    pub fn sql<T: rusqlite::types::FromSql>(&self, sql: &str) -> T {
        let conn = rusqlite::Connection::open_with_flags(
            &self.db,
            rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY,
        )
        .unwrap();
        conn.query_row(sql, [], |r| r.get(0))
            .unwrap_or_else(|e| panic!("{sql}: {e}"))
    }

    /// `rigd ARGS` on this server's database (`--db` added).
    pub fn rigd(&self, args: &[&str]) -> std::process::Output {
        let mut all: Vec<&str> = args.to_vec();
        all.extend(["--db", self.db.to_str().unwrap()]);
        Command::new(RIGD)
            .args(&all)
            .stdin(Stdio::null())
            .output()
            .unwrap()
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        self.kill();
        // A failing test keeps its folder (database, log) to look at.
        if std::thread::panicking() {
            self.keep();
        }
    }
}
