//! SIGINT and SIGTERM to the rigd binary driving an observable motor stop it: `rigd record
//! --rig hardware` and `rigd campaign --rig hardware`, run against the rig-MCU emulator (motor),
//! the WT9011 serial emulator (accelerometer) and, for the campaign, the MT-SICS balance
//! emulator, all on PTYs as the bench's `/dev/ttyUSB*`. For each signal: the emulator's last duty
//! is 0, set by a `Stop` from rigd after the signal (the watchdog never tripped), before the
//! process exited; rigd says "motor stopped" and exits 130 (SIGINT) or 143 (SIGTERM); the
//! campaign's run is stored `interrupted` with reason `signal: SIG…` and the campaign `paused`.
//! Also: a second campaign on the same bench and database is refused naming the runner's pid,
//! a second Ctrl-C within 2 s exits at once, and the capture's header names the real devices.

use firmware_protocol::mcu::HostToMcu;
use rig_daemon::devices::balance_serial::Dialect;
use rig_emulators::{balance, mcu, pty, wt9011};
use std::io::{BufRead, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// The emulated bench: each emulator on a thread and runtime of its own (as real devices are:
/// nothing the test does holds up the MCU's watchdog clock).
struct Bench {
    mcu: Arc<Mutex<mcu::McuLog>>,
    mcu_port: String,
    accel_port: String,
    balance_port: String,
}

fn on_own_thread<F, Fut>(f: F) -> String
where
    F: FnOnce(pty::PtyPair) -> Fut + Send + 'static,
    Fut: std::future::Future<Output = ()>,
{
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        rt.block_on(async move {
            let pair = pty::open().unwrap();
            tx.send(pair.path.clone()).unwrap();
            f(pair).await;
        });
    });
    rx.recv().unwrap()
}

impl Bench {
    fn start() -> Self {
        let log = Arc::new(Mutex::new(mcu::McuLog::default()));
        let mcu_log = Arc::clone(&log);
        let mcu_port = on_own_thread(move |p| async move {
            let _keep = p.slave_keepalive;
            mcu::run(p.master, mcu_log).await;
        });
        let accel_port = on_own_thread(|p| async move {
            let _keep = p.slave_keepalive;
            let program = wt9011::Wt9011Program {
                frequency_hz: 58.33,
                amplitude_mm: 1.2,
                ..Default::default()
            };
            let log = Arc::new(Mutex::new(wt9011::Wt9011Log::default()));
            wt9011::run(p.master, program, log).await;
        });
        let balance_port = on_own_thread(|p| async move {
            let _keep = p.slave_keepalive;
            let state = Arc::new(Mutex::new(balance::BalanceState {
                gross_g: 150.0,
                ..Default::default()
            }));
            balance::run(p.master, Dialect::MtSics, state).await;
        });
        Self {
            mcu: log,
            mcu_port,
            accel_port,
            balance_port,
        }
    }

    /// The rig file: motor through the MCU, the WT9011 on serial, with or without the balance.
    fn rig_file(&self, dir: &Path, with_balance: bool) -> PathBuf {
        let path = dir.join("rig.toml");
        let mut text = format!(
            "[devices.motor]\nbackend = \"mcu\"\nramp_s = 0.5\n\n\
             [devices.mcu]\nport = \"{}\"\n\n\
             [devices.accelerometer]\nbackend = \"wt9011-serial\"\nport = \"{}\"\n\n\
             [devices.metering]\nbackend = \"none\"\n",
            self.mcu_port, self.accel_port
        );
        if with_balance {
            text.push_str(&format!(
                "\n[devices.balance]\nbackend = \"mt-sics\"\nport = \"{}\"\n",
                self.balance_port
            ));
        }
        std::fs::write(&path, text).unwrap();
        path
    }

    fn duty_now(&self) -> u16 {
        self.mcu.lock().unwrap().duty_now()
    }

    fn received(&self) -> usize {
        self.mcu.lock().unwrap().received.len()
    }

    /// Wait until the motor has run above 50 % duty for `held`.
    fn wait_running(&self, limit: Duration, held: Duration) -> bool {
        let start = Instant::now();
        let mut since: Option<Instant> = None;
        while start.elapsed() < limit {
            if self.duty_now() > 500 {
                let t = *since.get_or_insert_with(Instant::now);
                if t.elapsed() >= held {
                    return true;
                }
            } else {
                since = None;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        false
    }

    /// After the process exited at `exited`: the last duty is 0, set by a `Stop` that rigd
    /// sent after message `from` (the signal), at or before `exited`, and the watchdog never
    /// tripped (also not in the second after the exit, when rigd's heartbeats have stopped).
    fn assert_stopped_by_rigd(&self, from: usize, exited: Instant, what: &str) {
        std::thread::sleep(Duration::from_millis(1000));
        let log = self.mcu.lock().unwrap();
        assert!(
            log.duty_changes.iter().any(|d| d.1 > 500),
            "{what}: the motor never ran"
        );
        let (stopped_at, last) = *log.duty_changes.last().unwrap();
        assert_eq!(last, 0, "{what}: motor left running");
        assert!(
            stopped_at <= exited,
            "{what}: the motor stopped {:?} after rigd exited",
            stopped_at - exited
        );
        assert!(
            log.watchdog_trips.is_empty(),
            "{what}: stopped by the watchdog: {:?}",
            log.watchdog_trips
        );
        assert!(
            log.received[from..]
                .iter()
                .any(|m| matches!(m, HostToMcu::Stop { .. })),
            "{what}: no Stop from rigd after the signal"
        );
    }
}

fn signal(child: &Child, sig: rustix::process::Signal) {
    let pid = rustix::process::Pid::from_raw(child.id() as i32).unwrap();
    rustix::process::kill_process(pid, sig).unwrap();
}

/// Wait for the child with a limit; kill it (and fail) past the limit. Returns its output and
/// the instant its exit was seen.
fn wait(mut child: Child, limit: Duration, what: &str) -> (std::process::Output, Instant) {
    let start = Instant::now();
    loop {
        if child.try_wait().unwrap().is_some() {
            let seen = Instant::now();
            return (child.wait_with_output().unwrap(), seen);
        }
        if start.elapsed() > limit {
            let _ = child.kill();
            let o = child.wait_with_output().unwrap();
            panic!(
                "{what}: rigd did not exit within {limit:?}: {}",
                String::from_utf8_lossy(&o.stderr)
            );
        }
        std::thread::sleep(Duration::from_millis(2));
    }
}

fn record_is_stopped_by(sig: rustix::process::Signal, name: &str, code: i32, spoken: &str) {
    let bench = Bench::start();
    let dir = tempfile::tempdir().unwrap();
    let cfg = bench.rig_file(dir.path(), false);
    let out = dir.path().join("run.jsonl");
    let child = Command::new(env!("CARGO_BIN_EXE_rigd"))
        .args(["record", "--rig", "hardware", "--rig-config"])
        .arg(&cfg)
        .args(["--seconds", "600", "--rpm", "3000", "--out"])
        .arg(&out)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    if !bench.wait_running(Duration::from_secs(30), Duration::from_millis(500)) {
        let (o, _) = wait(child, Duration::from_secs(5), name);
        panic!(
            "{name}: the motor never ran: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    }
    let from = bench.received();
    signal(&child, sig);
    let (o, exited) = wait(child, Duration::from_secs(20), name);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(code), "{name}: {stderr}");
    bench.assert_stopped_by_rigd(from, exited, name);
    assert!(
        stderr.contains(&format!(
            "recording interrupted by {spoken}; motor stopped; capture kept up to then in {}",
            out.display()
        )),
        "{name}: {stderr}"
    );
    // The capture: real devices named in its header, completed up to the signal.
    let text = std::fs::read_to_string(&out).unwrap();
    let header: serde_json::Value = serde_json::from_str(text.lines().next().unwrap()).unwrap();
    assert_eq!(header["rig"], "hardware", "{header}");
    assert_eq!(header["devices"]["motor"], "mcu", "{header}");
    assert_eq!(
        header["devices"]["accelerometer"], "wt9011-serial",
        "{header}"
    );
    let end: serde_json::Value = serde_json::from_str(text.lines().last().unwrap()).unwrap();
    assert_eq!(end["interrupted"], true, "{end}");
}

#[test]
fn sigint_stops_rigd_record_on_the_hardware_rig() {
    record_is_stopped_by(rustix::process::Signal::INT, "SIGINT", 130, "Ctrl-C");
}

#[test]
fn sigterm_stops_rigd_record_on_the_hardware_rig() {
    record_is_stopped_by(rustix::process::Signal::TERM, "SIGTERM", 143, "SIGTERM");
}

/// A hardware campaign of one replicate (30 s of collection), the load confirmed on stdin when
/// prompted; stderr lines come back on the channel.
fn start_campaign(
    cfg: &Path,
    db: &Path,
    settle_s: &str,
) -> (Child, std::sync::mpsc::Receiver<String>) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_rigd"))
        .args(["campaign", "--rig", "hardware", "--rig-config"])
        .arg(cfg)
        .args([
            "--replicates",
            "1",
            "--treatment",
            "58.33Hz/1.2mm",
            "--settle-s",
            settle_s,
            "--collect-s",
            "30",
            "--db",
        ])
        .arg(db)
        .stdin(Stdio::piped())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let stdin = child.stdin.take().unwrap();
    let stderr = child.stderr.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let mut stdin = stdin;
        for line in std::io::BufReader::new(stderr).lines() {
            let Ok(line) = line else { break };
            if line.contains("Load 1.0 kg of urea into the hopper") {
                let _ = stdin.write_all(b"\n");
                let _ = stdin.flush();
            }
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    (child, rx)
}

fn lines(rx: &std::sync::mpsc::Receiver<String>) -> String {
    rx.try_iter().collect::<Vec<_>>().join("\n")
}

fn campaign_is_stopped_by(sig: rustix::process::Signal, name: &str, code: i32, spoken: &str) {
    let bench = Bench::start();
    let dir = tempfile::tempdir().unwrap();
    let cfg = bench.rig_file(dir.path(), true);
    let db = dir.path().join("lab.sqlite");
    let (child, rx) = start_campaign(&cfg, &db, "1");
    if !bench.wait_running(Duration::from_secs(60), Duration::from_millis(500)) {
        let (o, _) = wait(child, Duration::from_secs(5), name);
        panic!("{name}: the motor never ran: {o:?}\n{}", lines(&rx));
    }
    // Another campaign on the same bench and database is refused, naming the runner.
    let second = Command::new(env!("CARGO_BIN_EXE_rigd"))
        .args(["campaign", "--rig", "hardware", "--rig-config"])
        .arg(&cfg)
        .arg("--db")
        .arg(&db)
        .stdin(Stdio::null())
        .output()
        .unwrap();
    let refusal = String::from_utf8_lossy(&second.stderr);
    assert_eq!(second.status.code(), Some(1), "{refusal}");
    assert!(
        refusal.contains(&format!("runner pid {}", child.id()))
            && refusal.contains("campaign 1")
            && refusal.contains("is running on this bench"),
        "{refusal}"
    );
    assert!(
        bench.duty_now() > 500,
        "the refused campaign touched the motor"
    );

    let from = bench.received();
    signal(&child, sig);
    let (o, exited) = wait(child, Duration::from_secs(20), name);
    let stderr = lines(&rx);
    assert_eq!(o.status.code(), Some(code), "{name}: {stderr}");
    bench.assert_stopped_by_rigd(from, exited, name);
    let resume = format!("go on with: rigd campaign resume --db {}", db.display());
    assert!(
        stderr.contains(&format!(
            "rigd: run 1 interrupted by {spoken}; motor stopped; {resume}"
        )),
        "{name}: {stderr}"
    );
    let conn = rusqlite::Connection::open(&db).unwrap();
    let (status, reason): (String, String) = conn
        .query_row(
            "SELECT status, abort_reason FROM runs WHERE id = 1",
            [],
            |r| Ok((r.get(0)?, r.get(1)?)),
        )
        .unwrap();
    assert_eq!(
        (status.as_str(), reason.as_str()),
        ("interrupted", format!("signal: {name}").as_str())
    );
    let (c_status, note): (String, String) = conn
        .query_row(
            "SELECT status, status_note FROM campaigns WHERE id = 1",
            [],
            |r| Ok((r.get(0)?, r.get(1)?)),
        )
        .unwrap();
    assert_eq!(c_status, "paused");
    assert!(note.contains(&format!("interrupted by {name}")), "{note}");
}

#[test]
fn sigint_stops_rigd_campaign_on_the_hardware_rig() {
    campaign_is_stopped_by(rustix::process::Signal::INT, "SIGINT", 130, "Ctrl-C");
}

#[test]
fn sigterm_stops_rigd_campaign_on_the_hardware_rig() {
    campaign_is_stopped_by(rustix::process::Signal::TERM, "SIGTERM", 143, "SIGTERM");
}

#[test]
fn a_second_ctrl_c_within_2_s_exits_at_once() {
    // In a long settle the runner looks for the signal once a second: a second Ctrl-C 100 ms
    // after the first ends the process before the orderly path has said anything.
    let bench = Bench::start();
    let dir = tempfile::tempdir().unwrap();
    let cfg = bench.rig_file(dir.path(), true);
    let db = dir.path().join("lab.sqlite");
    let (child, rx) = start_campaign(&cfg, &db, "60");
    let start = Instant::now();
    let settling = loop {
        let state: Option<String> = db
            .exists()
            .then(|| {
                rusqlite::Connection::open_with_flags(
                    &db,
                    rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY,
                )
                .and_then(|c| c.query_row("SELECT state FROM runs WHERE id = 1", [], |r| r.get(0)))
                .ok()
            })
            .flatten();
        if state.as_deref() == Some("settle") {
            break true;
        }
        if start.elapsed() > Duration::from_secs(60) {
            break false;
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    if !settling {
        let (o, _) = wait(child, Duration::from_secs(5), "settle");
        panic!("never settled: {o:?}\n{}", lines(&rx));
    }
    signal(&child, rustix::process::Signal::INT);
    std::thread::sleep(Duration::from_millis(100));
    let _ = rustix::process::kill_process(
        rustix::process::Pid::from_raw(child.id() as i32).unwrap(),
        rustix::process::Signal::INT,
    );
    let (o, _) = wait(child, Duration::from_secs(5), "second Ctrl-C");
    let stderr = lines(&rx);
    assert_eq!(o.status.code(), Some(130), "{stderr}");
    assert!(stderr.contains("Ctrl-C again: exiting at once"), "{stderr}");
    assert!(
        !stderr.contains("go on with"),
        "the orderly path ran: {stderr}"
    );
    assert_eq!(bench.duty_now(), 0);
    assert!(bench.mcu.lock().unwrap().watchdog_trips.is_empty());
}
