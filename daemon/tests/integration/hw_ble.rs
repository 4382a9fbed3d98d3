//! The btleplug driver, for real, against a fake BlueZ on a private D-Bus: python3-dbusmock's
//! `bluez5` template plus the sensor's GATT objects (tests/support/wt9011_gatt.py, loaded by
//! tests/support/fake_bluez.py). Needs `dbus-daemon` and python3-dbusmock (Debian: dbus,
//! python3-dbusmock; `.ci/run` installs them). Without them each test says so and passes, except
//! when the environment variable `CI` is set: CI installs them, so there a missing tool fails the
//! test instead of hiding it.
//!
//! btleplug finds the bus through `DBUS_SYSTEM_BUS_ADDRESS`, which libdbus reads once per
//! process: so the test binary runs one private bus for all of this module's tests (a shell
//! watches our stdin and stops the bus when the process ends; the variable then names it for the
//! whole process, whose other tests use no BLE), and the tests take turns (a lock), each starting
//! its own fake BlueZ on it and stopping it at the end.
#![cfg(feature = "ble")]

use crate::support::accel_rig::{self, events, imu_frames, runs, sim_rig_with};
use rig_daemon::acquisition::{backoff_s, record, AcquisitionError, RecordPlan, RecordSummary};
use rig_daemon::clock::{Clock, ClockMode};
use rig_daemon::devices::witmotion_ble::Wt9011Ble;
use rig_daemon::devices::{AccelSettings, Accelerometer, ErrorKind};
use serde_json::{json, Value};
use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::{Mutex, MutexGuard, OnceLock};

/// Rig time runs this many times faster than wall time in the streaming tests (the fake sensor
/// samples that much faster too). Kept low: the stale limit (2 rig s) and the register reply
/// limit (1 rig s) shrink with it, and a loaded machine delays the fake's notifications.
const SCALE: f64 = 2.0;
/// The fake's true rate at the 200 Hz setting (0.993 × nominal).
const TRUE_HZ: f64 = 198.6;

static TURN: Mutex<()> = Mutex::new(());

struct Kill(Child);
impl Drop for Kill {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// The fake BlueZ of one test (or none) on the shared bus, and the test's turn. Dropping it
/// stops the fake.
struct FakeBluez {
    _mock: Option<Kill>,
    dir: tempfile::TempDir,
    _turn: MutexGuard<'static, ()>,
}

/// The private bus of this process: its address, and the pipes that keep it alive.
struct SharedBus {
    address: String,
    _watch: (Child, std::process::ChildStdin, std::process::ChildStdout),
}

static SHARED: OnceLock<SharedBus> = OnceLock::new();

/// Start the private bus (once) and point btleplug at it.
fn shared_bus() -> &'static str {
    &SHARED
        .get_or_init(|| {
            // The bus lives until our end of the pipe closes, that is until this process ends.
            let mut sh = Command::new("/bin/sh")
                .args([
                    "-c",
                    "/usr/bin/dbus-daemon --session --nofork --print-address=1 & pid=$!; \
                     read _ignored; kill $pid; wait $pid",
                ])
                .stdin(Stdio::piped())
                .stdout(Stdio::piped())
                .spawn()
                .unwrap();
            let stdin = sh.stdin.take().unwrap();
            let mut stdout = BufReader::new(sh.stdout.take().unwrap());
            let mut line = String::new();
            stdout.read_line(&mut line).unwrap();
            let address = line.trim().to_string();
            assert!(address.starts_with("unix:"), "{address}");
            std::env::set_var("DBUS_SYSTEM_BUS_ADDRESS", &address);
            SharedBus {
                address,
                _watch: (sh, stdin, stdout.into_inner()),
            }
        })
        .address
}

impl FakeBluez {
    fn path(&self, name: &str) -> PathBuf {
        self.dir.path().join(name)
    }

    /// What the fake sensor logged.
    fn log(&self) -> Vec<Value> {
        std::fs::read_to_string(self.path("sensor.jsonl"))
            .unwrap_or_default()
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect()
    }

    /// The `(reg, lo, hi)` of every command the sensor received.
    fn commands(&self) -> Vec<(u8, u8, u8)> {
        self.log()
            .iter()
            .filter(|v| v["event"] == "command")
            .map(|v| {
                let b = |k: &str| v[k].as_u64().unwrap() as u8;
                (b("reg"), b("lo"), b("hi"))
            })
            .collect()
    }

    fn count(&self, event: &str) -> usize {
        self.log().iter().filter(|v| v["event"] == event).count()
    }
}

fn have_tools() -> bool {
    let dbus = std::path::Path::new("/usr/bin/dbus-daemon").exists();
    let mock = Command::new("/usr/bin/python3")
        .args(["-c", "import dbusmock"])
        .status()
        .map(|s| s.success())
        .unwrap_or(false);
    if !(dbus && mock) {
        let why =
            "needs /usr/bin/dbus-daemon and python3-dbusmock (Debian: dbus, python3-dbusmock)";
        assert!(
            std::env::var_os("CI").is_none(),
            "CI is set but the fake BlueZ cannot run: {why}; .ci/run installs them"
        );
        eprintln!("SKIPPED: {why}");
    }
    dbus && mock
}

/// The test's turn on the shared bus; with `sensor` (the fake's parameters, see
/// wt9011_gatt.py) a fresh fake BlueZ with that sensor on it, without none (BlueZ absent).
/// `None`: the tools are missing (the test is skipped).
fn bus(sensor: Option<Value>) -> Option<FakeBluez> {
    let turn = TURN.lock().unwrap_or_else(|e| e.into_inner());
    if !have_tools() {
        return None;
    }
    let address = shared_bus();
    let dir = tempfile::tempdir().unwrap();
    let mock = sensor.map(|mut params| {
        let mock = Command::new("/usr/bin/python3")
            .args(["-m", "dbusmock", "--system", "--template", "bluez5"])
            .env("DBUS_SYSTEM_BUS_ADDRESS", address)
            .stdout(Stdio::null())
            .spawn()
            .unwrap();
        let pid = mock.id();
        let mock = Kill(mock);
        params["log_path"] = json!(dir.path().join("sensor.jsonl"));
        // The setup waits for org.bluez to be this mock's (the last test's may still be going).
        let setup = Command::new("/usr/bin/python3")
            .arg(concat!(
                env!("CARGO_MANIFEST_DIR"),
                "/tests/support/fake_bluez.py"
            ))
            .arg(params.to_string())
            .arg(pid.to_string())
            .env("DBUS_SYSTEM_BUS_ADDRESS", address)
            .output()
            .unwrap();
        assert!(
            setup.status.success(),
            "fake_bluez.py: {}",
            String::from_utf8_lossy(&setup.stderr)
        );
        mock
    });
    if mock.is_none() {
        let gone = Command::new("/usr/bin/python3")
            .arg(concat!(
                env!("CARGO_MANIFEST_DIR"),
                "/tests/support/fake_bluez.py"
            ))
            .arg("--absent")
            .env("DBUS_SYSTEM_BUS_ADDRESS", address)
            .output()
            .unwrap();
        assert!(
            gone.status.success(),
            "{}",
            String::from_utf8_lossy(&gone.stderr)
        );
    }
    Some(FakeBluez {
        _mock: mock,
        dir,
        _turn: turn,
    })
}

/// Record `seconds` of the fake sensor through the acquisition core on a `SCALE`× clock.
fn record_ble(fake: &FakeBluez, seconds: f64) -> (Result<RecordSummary, AcquisitionError>, String) {
    record_ble_with(fake, seconds, RecordPlan::default())
}

fn record_ble_with(
    fake: &FakeBluez,
    seconds: f64,
    plan: RecordPlan,
) -> (Result<RecordSummary, AcquisitionError>, String) {
    let mode = ClockMode::Faster(SCALE);
    let rt = mode.runtime().unwrap();
    let out = fake.path("capture.jsonl");
    let summary = rt.block_on(async {
        let clock = Clock::start(mode);
        let accel = Wt9011Ble::new("WT", None, clock);
        let mut rig = sim_rig_with(Box::new(accel), clock);
        let (_tx, rx) = tokio::sync::watch::channel(false);
        let plan = RecordPlan { seconds, ..plan };
        record(&mut rig, &plan, &out, clock, rx).await
    });
    (summary, std::fs::read_to_string(&out).unwrap_or_default())
}

/// Streaming parameters of the fake at `SCALE`×, lasting longer than any test.
fn streaming() -> Value {
    json!({"time_scale": SCALE, "frames": 100_000})
}

#[test]
fn ble_stream_200_hz_for_30_s_loses_no_frame() {
    let Some(fake) = bus(Some(streaming())) else {
        return;
    };
    let (summary, text) = record_ble(&fake, 30.0);
    let summary = summary.unwrap();
    assert_eq!((summary.rate_hz, summary.bandwidth_hz), (200.0, 256.0));
    let cmds = fake.commands();
    assert_eq!(
        &cmds[..3],
        &[(0x69, 0x88, 0xB5), (0x03, 0x0B, 0x00), (0x1F, 0x00, 0x00)],
        "unlock, rate 200 Hz, bandwidth 256 Hz"
    );
    assert!(cmds.contains(&(0x27, 0x03, 0x00)) && cmds.contains(&(0x27, 0x1F, 0x00)));
    let (sizes, counters) = imu_frames(&text);
    // Delivery may lag the sensor a little on a loaded machine: the capture ends at 30 s of
    // arrival time, so it may hold a few frames less than 30 s of sampling.
    assert!(
        counters.len() as f64 > 29.0 * TRUE_HZ,
        "{} frames in 30 s",
        counters.len()
    );
    let r = runs(&counters);
    assert_eq!(r.len(), 1, "a frame was lost: runs {r:?}");
    assert_eq!(summary.samples as usize, counters.len());
    assert!(
        sizes.iter().all(|n| (1..=4).contains(n)) && sizes.contains(&1) && sizes.contains(&4),
        "1-4 frames per notification"
    );
    assert!(summary.gaps.is_empty(), "{:?}", summary.gaps);
    assert!(events(&text, "stale").is_empty());
}

/// The gap in `summary` against the truth in the capture: one jump in the counters, where the
/// gap says, with about the samples it estimates missing. Returns the gap's reason.
fn check_one_gap(summary: &RecordSummary, text: &str, seconds: f64) -> String {
    assert_eq!(summary.gaps.len(), 1, "{:?}", summary.gaps);
    let g = &summary.gaps[0];
    let (_, counters) = imu_frames(text);
    let r = runs(&counters);
    assert_eq!(
        r.len(),
        2,
        "one jump in the counters: {r:?} {:?} {:?}",
        summary.warnings,
        accel_rig::lines(text)
            .iter()
            .filter(|v| v["dev"] == "event")
            .collect::<Vec<_>>()
    );
    assert_eq!(g.next_index as usize, r[1].0, "{g:?}");
    let jump = i64::from(r[1].1.wrapping_sub(r[0].2) & 0x7FFF);
    let truth = (jump - 1) as f64;
    let err = (g.missing_samples_est as f64 - truth).abs();
    // Both sides are timed by their arrival, which a loaded machine delays by up to ~0.1 s.
    assert!(
        err <= (0.08 * truth).max(40.0),
        "estimated {} missing, {truth} really: {g:?}",
        g.missing_samples_est
    );
    // The span matches the samples lost at the true rate, give or take the delivery.
    let span_s = g.to_s - g.from_s;
    assert!(
        (span_s - truth / TRUE_HZ).abs() < 0.6,
        "{span_s} s for {truth} samples"
    );
    // After the gap the stream runs to the end, every frame there.
    let last_t = accel_rig::lines(text)
        .iter()
        .filter(|v| v["dev"] == "imu")
        .filter_map(|v| v["t"].as_f64())
        .fold(0.0, f64::max);
    assert!(
        last_t > seconds - 0.5,
        "data after the gap up to {last_t} s"
    );
    let after = (r[1].2 - r[1].1) as f64 + 1.0;
    assert!(
        after > (seconds - g.to_s - 0.5) * TRUE_HZ,
        "{after} frames after the gap"
    );
    assert_eq!(summary.samples as usize, counters.len());
    g.reason.clone()
}

#[test]
fn ble_link_dropped_mid_stream_reconnects_with_backoff() {
    // After 700 frames (~3.5 rig s) the sensor drops the link and refuses connections for 3 rig s.
    let mut params = streaming();
    params["drop_after"] = json!(700);
    params["drop_mode"] = json!("disconnect");
    params["down_ms"] = json!(3000.0 / SCALE);
    let Some(fake) = bus(Some(params)) else {
        return;
    };
    let seconds = 11.0;
    let (summary, text) = record_ble(&fake, seconds);
    let summary = summary.unwrap();
    let reason = check_one_gap(&summary, &text, seconds);
    assert!(
        reason.contains("link lost") && reason.contains("disconnected"),
        "{reason}"
    );
    let g = &summary.gaps[0];
    assert!(g.to_s - g.from_s > 2.9, "{g:?}");
    // Refused attempts, each after a longer backoff, then one that worked and configured again.
    let failed = events(&text, "reconnect failed");
    assert!(!failed.is_empty(), "connections were refused while down");
    assert_eq!(g.reconnect_attempts as usize, failed.len() + 1, "{g:?}");
    assert!(fake.count("connect refused") >= failed.len());
    for w in failed.windows(2) {
        let a = w[0]["attempt"].as_u64().unwrap() as u32;
        let dt = w[1]["t"].as_f64().unwrap() - w[0]["t"].as_f64().unwrap();
        assert!(dt >= 0.9 * backoff_s(a), "attempt {a}: next after {dt} s");
    }
    assert_eq!(events(&text, "link lost").len(), 1);
    let back = events(&text, "reconnected");
    assert_eq!(back.len(), 1);
    assert_eq!(back[0]["rate_hz"], 200.0);
    let unlocks = fake
        .commands()
        .iter()
        .filter(|c| **c == (0x69, 0x88, 0xB5))
        .count();
    assert_eq!(
        unlocks, 2,
        "configured at connect and again at the reconnect"
    );
    assert!(events(&text, "gap")[0]["missing_samples_est"]
        .as_u64()
        .is_some());
}

#[test]
fn ble_device_removed_mid_stream_is_found_again() {
    // The device vanishes from BlueZ (out of range) for 4 rig s: notifications just stop.
    let mut params = streaming();
    params["drop_after"] = json!(700);
    params["drop_mode"] = json!("remove");
    params["down_ms"] = json!(4000.0 / SCALE);
    let Some(fake) = bus(Some(params)) else {
        return;
    };
    let seconds = 11.0;
    let (summary, text) = record_ble(&fake, seconds);
    let summary = summary.unwrap();
    let reason = check_one_gap(&summary, &text, seconds);
    assert!(reason.contains("gone from BlueZ"), "{reason}");
    assert!(summary.gaps[0].reconnect_attempts >= 1);
    assert_eq!(events(&text, "reconnected").len(), 1);
    assert_eq!(fake.count("restored"), 1);
}

#[test]
fn ble_notifications_stopping_is_a_stale_gap() {
    // Connected all along, but nothing notified for 4 rig s.
    let mut params = streaming();
    params["drop_after"] = json!(700);
    params["drop_mode"] = json!("silent");
    params["down_ms"] = json!(4000.0 / SCALE);
    let Some(fake) = bus(Some(params)) else {
        return;
    };
    let seconds = 11.0;
    let (summary, text) = record_ble(&fake, seconds);
    let summary = summary.unwrap();
    let reason = check_one_gap(&summary, &text, seconds);
    assert!(reason.starts_with("stale"), "{reason}");
    assert_eq!(summary.gaps[0].reconnect_attempts, 0);
    assert!(!events(&text, "stale").is_empty());
    assert!(events(&text, "link lost").is_empty());
}

#[test]
fn ble_driver_configures_reads_info_and_sees_the_link_end() {
    let Some(fake) = bus(Some(json!({"time_scale": SCALE, "frames": 1200}))) else {
        return;
    };
    let mode = ClockMode::Faster(SCALE);
    let rt = mode.runtime().unwrap();
    let last_counter = rt.block_on(async {
        let clock = Clock::start(mode);
        let mut a = Wt9011Ble::new("WT", None, clock);
        a.connect().await.unwrap();
        let got = a.configure(AccelSettings::RIG_DEFAULT).await.unwrap();
        assert_eq!(got, AccelSettings::RIG_DEFAULT);
        let info = a.info().await.unwrap();
        assert_eq!(info.battery_v, Some(3.95));
        assert_eq!(info.temperature_c, Some(23.5));
        assert_eq!(info.firmware.as_deref(), Some("1234.0007"));
        let mut indices = Vec::new();
        let mut counters = Vec::new();
        let mut dec = firmware_protocol::witmotion::StreamDecoder::new();
        let end = loop {
            match a.next_chunk().await {
                Ok(c) => {
                    indices.extend(c.samples.iter().map(|s| s.index));
                    dec.push(&c.bytes, |f| {
                        if let firmware_protocol::witmotion::Frame::Stream(s) = f {
                            counters.push(s.angle_raw[2])
                        }
                    });
                }
                Err(e) => break e,
            }
        };
        // Numbered from 0 (what came while configuring was dropped), none lost up to the last
        // frame the sensor sent.
        assert_eq!(indices.first(), Some(&0));
        assert!(indices.windows(2).all(|w| w[1] == w[0] + 1));
        assert_eq!(runs(&counters).len(), 1, "{:?}", runs(&counters));
        assert!(indices.len() > 1100, "{}", indices.len());
        assert_eq!(indices.len(), counters.len());
        let last_counter = counters.last().copied();
        // BlueZ says Connected = false: lost at once, not after the stale limit.
        assert_eq!(end.kind(), ErrorKind::Disconnected, "{end}");
        assert!(end.to_string().contains("disconnected"), "{end}");
        a.disconnect().await.unwrap();
        // The sensor is off now: a reconnect fails at connect, naming the device and the call.
        let e = a.connect().await.unwrap_err();
        assert!(
            e.to_string()
                .starts_with("accelerometer wt9011-ble \"WT*\": connect:"),
            "{e}"
        );
        last_counter
    });
    let finished: Vec<Value> = fake
        .log()
        .into_iter()
        .filter(|v| v["event"] == "finished")
        .collect();
    assert_eq!(finished.len(), 1);
    let last_sent = finished[0]["k"].as_i64().unwrap() - 1;
    assert_eq!(last_counter.map(i64::from), Some(last_sent & 0x7FFF));
}

/// Connect with the driver on a 1× clock; scan 1 s, calls limited to 1 s.
fn connect_error(prefix: &str, address: Option<&str>) -> rig_daemon::devices::DeviceError {
    let rt = ClockMode::Real.runtime().unwrap();
    rt.block_on(async {
        let mut a = Wt9011Ble::new(prefix, address, Clock::real())
            .with_scan_timeout_s(1.0)
            .with_call_timeout_s(1.0);
        a.connect().await.unwrap_err()
    })
}

#[test]
fn ble_absent_bluez_adapter_or_power_are_clear_errors() {
    if let Some(_bus) = bus(None) {
        let e = connect_error("WT", None);
        assert_eq!(e.kind(), ErrorKind::NotPresent, "{e}");
        assert!(e.to_string().contains("is bluetoothd running"), "{e}");
    }
    if let Some(_fake) = bus(Some(json!({"adapter": false}))) {
        let e = connect_error("WT", None);
        assert_eq!(e.kind(), ErrorKind::NotPresent, "{e}");
        assert_eq!(
            e.to_string(),
            "accelerometer wt9011-ble \"WT*\": no Bluetooth adapter: is one plugged in \
             (`bluetoothctl list`)?"
        );
    }
    if let Some(_fake) = bus(Some(json!({"powered": false}))) {
        let e = connect_error("WT", None);
        assert_eq!(e.kind(), ErrorKind::NotPresent, "{e}");
        assert!(e.to_string().contains("powered off"), "{e}");
    }
}

#[test]
fn ble_no_matching_device_within_the_scan_timeout() {
    if let Some(_fake) = bus(Some(json!({"device": false}))) {
        let wall = std::time::Instant::now();
        let e = connect_error("WT", None);
        assert_eq!(e.kind(), ErrorKind::NotPresent, "{e}");
        assert!(
            e.to_string().contains(
                "no device named \"WT*\" found in 1 s of scanning: is it on, charged, in range"
            ),
            "{e}"
        );
        assert!(wall.elapsed().as_secs_f64() < 8.0, "{:?}", wall.elapsed());
    }
    if let Some(_fake) = bus(Some(json!({"frames": 10}))) {
        // There is a WT901BLE67, but not at the configured address.
        let e = connect_error("WT", Some("aa:bb:cc:dd:ee:ff"));
        assert_eq!(e.kind(), ErrorKind::NotPresent, "{e}");
        assert!(
            e.to_string()
                .contains("no device named \"WT*\" at AA:BB:CC:DD:EE:FF found in 1 s"),
            "{e}"
        );
        let e = connect_error("XY", None);
        assert!(e.to_string().contains("no device named \"XY*\""), "{e}");
    }
}

#[test]
fn ble_wrong_device_refused_or_hung_connections_are_clear_errors() {
    if let Some(fake) = bus(Some(json!({"gatt": false}))) {
        let e = connect_error("WT", None);
        assert_eq!(e.kind(), ErrorKind::Protocol, "{e}");
        assert!(e.to_string().contains("0xFFE5"), "{e}");
        assert_eq!(
            fake.count("disconnected by the central"),
            1,
            "left connected"
        );
    }
    if let Some(_fake) = bus(Some(json!({"refuse_connect": true}))) {
        let e = connect_error("WT", None);
        assert!(e.to_string().contains("connect:"), "{e}");
        assert!(
            e.to_string().contains("le-connection-abort-by-local"),
            "{e}"
        );
    }
    if let Some(_fake) = bus(Some(json!({"hang_connect_s": 6.0}))) {
        // The call's own limit fires (2 s), long before the hung daemon answers or bluez-async
        // gives up (30 s).
        let wall = std::time::Instant::now();
        let e = connect_error("WT", None);
        assert_eq!(e.kind(), ErrorKind::Timeout, "{e}");
        assert!(
            e.to_string().contains("connect: no answer within 2 s"),
            "{e}"
        );
        assert!(wall.elapsed().as_secs_f64() < 6.0, "{:?}", wall.elapsed());
    }
}

#[test]
fn ble_bandwidth_mismatch_warns_or_refuses() {
    let mut params = streaming();
    params["ignore_bandwidth"] = json!(true);
    let Some(fake) = bus(Some(params)) else {
        return;
    };
    let (summary, _) = record_ble(&fake, 2.0);
    let summary = summary.unwrap();
    assert_eq!((summary.rate_hz, summary.bandwidth_hz), (200.0, 20.0));
    assert!(
        summary
            .warnings
            .iter()
            .any(|w| w.contains("reads back 200 Hz / 20 Hz")),
        "{:?}",
        summary.warnings
    );
    let plan = RecordPlan {
        refuse_mismatch: true,
        ..RecordPlan::default()
    };
    let (refused, _) = record_ble_with(&fake, 2.0, plan);
    match refused {
        Err(AcquisitionError::Device(e)) => {
            assert_eq!(e.kind(), ErrorKind::ConfigMismatch, "{e}");
            assert!(e.to_string().contains("256 Hz bandwidth"), "{e}");
        }
        other => panic!("expected a refusal, got {other:?}"),
    }
}
