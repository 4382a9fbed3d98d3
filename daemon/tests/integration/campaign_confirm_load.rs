//! The operator's load confirmation, end to end: `rigd campaign --rig sim --confirm-load` prompts
//! on the terminal and waits; the run proceeds only once the operator presses Enter (stdin) or
//! another process runs `rigd campaign confirm-load`, and the confirmation is stored as the
//! await-load → settle state change at the time it came.

use crate::support::rigd::{temp_dir, RIGD};
use rig_daemon::store::Store;
use std::io::{BufRead, BufReader, Write};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

const PROMPT: &str = "Load 1.0 kg of urea into the hopper, then press Enter (p = pause, a = abort)";

fn unix_now() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap()
        .as_secs_f64()
}

/// Start a one-replicate campaign that waits for the operator; stderr lines come on the channel.
fn start(db: &Path) -> (Child, Receiver<String>) {
    let mut child = Command::new(RIGD)
        .args([
            "campaign",
            "--rig",
            "sim",
            "--confirm-load",
            "--speed",
            "1",
            "--replicates",
            "1",
            "--treatment",
            "no-vibration",
            "--settle-s",
            "1",
            "--collect-s",
            "3",
            "--seed",
            "11",
            "--db",
            db.to_str().unwrap(),
        ])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("rigd starts");
    let stderr = child.stderr.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    (child, rx)
}

fn wait_for_prompt(rx: &Receiver<String>) -> Vec<String> {
    let mut seen = Vec::new();
    let until = Instant::now() + Duration::from_secs(60);
    loop {
        let left = until.saturating_duration_since(Instant::now());
        match rx.recv_timeout(left) {
            Ok(line) => {
                let found = line.contains(PROMPT);
                seen.push(line);
                if found {
                    return seen;
                }
            }
            Err(RecvTimeoutError::Timeout) | Err(RecvTimeoutError::Disconnected) => {
                panic!("no load prompt; stderr so far: {seen:#?}")
            }
        }
    }
}

fn wait_exit(child: &mut Child, limit: Duration) -> std::process::ExitStatus {
    let until = Instant::now() + limit;
    loop {
        if let Some(s) = child.try_wait().unwrap() {
            return s;
        }
        if Instant::now() > until {
            let _ = child.kill();
            panic!("rigd did not finish within {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// While the prompt waits: the run sits in await-load and nothing after it has happened.
fn assert_waiting(db: &Path) {
    let store = Store::open_read(db).unwrap();
    let runs = store.runs(None).unwrap();
    assert_eq!(runs.len(), 1, "{runs:?}");
    assert_eq!(runs[0].state, "await-load", "{runs:?}");
    let tr = store.transitions(runs[0].id).unwrap();
    assert_eq!(
        tr.last().map(|t| t.to.as_str()),
        Some("await-load"),
        "{tr:?}"
    );
}

/// After the run: it was recorded with a mass, and the confirmation is the await-load → settle
/// transition, stored at (not before) the confirmation time.
fn assert_confirmed_at(db: &Path, confirmed_unix_s: f64) {
    let store = Store::open_read(db).unwrap();
    let runs = store.runs(None).unwrap();
    assert_eq!(runs.len(), 1, "{runs:?}");
    let run = &runs[0];
    assert!(run.mass_g.is_some_and(f64::is_finite), "{run:?}");
    let tr = store.transitions(run.id).unwrap();
    let states: Vec<&str> = tr.iter().map(|t| t.to.as_str()).collect();
    assert_eq!(states.first(), Some(&"await-load"), "{states:?}");
    assert_eq!(states.last(), Some(&"done"), "{states:?}");
    let load = tr
        .iter()
        .find(|t| t.from == "await-load" && t.to == "settle")
        .unwrap_or_else(|| panic!("no await-load → settle transition: {tr:?}"));
    let prompted = tr.iter().find(|t| t.to == "await-load").unwrap();
    // The real clock: the prompt waited about 1.5 s before the confirmation came.
    assert!(
        prompted.t_unix_s < confirmed_unix_s - 1.0,
        "prompt at {} confirmed at {confirmed_unix_s}",
        prompted.t_unix_s
    );
    assert!(
        load.t_unix_s >= confirmed_unix_s - 0.05 && load.t_unix_s < confirmed_unix_s + 5.0,
        "confirmation stored at {}, given at {confirmed_unix_s}",
        load.t_unix_s
    );
    // Every later state comes after the confirmation.
    assert!(tr
        .iter()
        .filter(|t| t.seq > load.seq)
        .all(|t| t.t_unix_s >= load.t_unix_s));
}

#[test]
fn load_confirmed_on_stdin() {
    let tmp = temp_dir("stdin");
    let dir = tmp.path();
    let db = dir.join("rigd.sqlite");
    let (mut child, rx) = start(&db);
    wait_for_prompt(&rx);
    std::thread::sleep(Duration::from_millis(1500));
    assert!(child.try_wait().unwrap().is_none(), "rigd went on alone");
    assert_waiting(&db);
    // A stray word is not a confirmation.
    let mut stdin = child.stdin.take().unwrap();
    stdin.write_all(b"hello\n").unwrap();
    std::thread::sleep(Duration::from_millis(300));
    assert_waiting(&db);
    let confirmed = unix_now();
    stdin.write_all(b"\n").unwrap();
    stdin.flush().unwrap();
    let status = wait_exit(&mut child, Duration::from_secs(60));
    let rest: Vec<String> = rx.try_iter().collect();
    assert!(status.success(), "rigd failed: {rest:#?}");
    assert!(
        rest.iter()
            .any(|l| l.contains("load confirmed on the terminal")),
        "{rest:#?}"
    );
    assert_confirmed_at(&db, confirmed);
}

#[test]
fn load_confirmed_by_another_process() {
    let tmp = temp_dir("process");
    let dir = tmp.path();
    let db = dir.join("rigd.sqlite");
    let (mut child, rx) = start(&db);
    wait_for_prompt(&rx);
    std::thread::sleep(Duration::from_millis(1500));
    assert!(child.try_wait().unwrap().is_none(), "rigd went on alone");
    assert_waiting(&db);
    let confirmed = unix_now();
    let out = Command::new(RIGD)
        .args(["campaign", "confirm-load", "--db", db.to_str().unwrap()])
        .stdin(Stdio::null())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let status = wait_exit(&mut child, Duration::from_secs(60));
    let rest: Vec<String> = rx.try_iter().collect();
    assert!(status.success(), "rigd failed: {rest:#?}");
    assert!(
        rest.iter()
            .any(|l| l.contains("load confirmed by rigd campaign confirm-load")),
        "{rest:#?}"
    );
    assert_confirmed_at(&db, confirmed);
    // The request is handled: none is left for a later prompt.
    let store = Store::open_read(&db).unwrap();
    assert_eq!(store.pending_request(1).unwrap(), None);
}

#[test]
fn abort_at_the_load_prompt_stops_before_anything_runs() {
    let tmp = temp_dir("abort");
    let dir = tmp.path();
    let db = dir.join("rigd.sqlite");
    let (mut child, rx) = start(&db);
    wait_for_prompt(&rx);
    let mut stdin = child.stdin.take().unwrap();
    stdin.write_all(b"a\n").unwrap();
    stdin.flush().unwrap();
    let status = wait_exit(&mut child, Duration::from_secs(60));
    assert!(!status.success(), "an aborted campaign exits non-zero");
    let store = Store::open_read(&db).unwrap();
    let runs = store.runs(None).unwrap();
    assert_eq!(runs.len(), 1, "{runs:?}");
    assert_eq!(runs[0].mass_g, None);
    let tr = store.transitions(runs[0].id).unwrap();
    assert!(tr.iter().all(|t| t.to != "settle"), "{tr:?}");
    assert_eq!(tr.last().map(|t| t.to.as_str()), Some("aborted"), "{tr:?}");
}
