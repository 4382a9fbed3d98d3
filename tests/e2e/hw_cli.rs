//! `rigd record` and `rigd devices` end to end: the built binary on the simulated rig.

use crate::support::rigd::{rigd, temp_dir, RIGD};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

#[test]
fn record_on_sim_holds_speed_and_writes_capture() {
    let tmp = temp_dir("hw-rec");
    let dir = tmp.path();
    let out = dir.join("run.jsonl");
    let o = rigd(&[
        "record",
        "--seconds",
        "12",
        "--rpm",
        "3500",
        "--out",
        out.to_str().unwrap(),
        "--rig",
        "sim",
        "--speed",
        "max",
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let achieved = v["achieved_rpm"].as_f64().unwrap();
    assert!((achieved - 3500.0).abs() <= 35.0, "{achieved}");
    assert!(String::from_utf8_lossy(&o.stderr).contains("motor stopped"));
    // Replay it: same control trace.
    let out2 = dir.join("replay.jsonl");
    let o2 = rigd(&[
        "record",
        "--seconds",
        "12",
        "--rpm",
        "3500",
        "--out",
        out2.to_str().unwrap(),
        "--rig",
        "replay",
        out.to_str().unwrap(),
        "--json",
    ]);
    assert!(
        o2.status.success(),
        "{}",
        String::from_utf8_lossy(&o2.stderr)
    );
    let v2: serde_json::Value = serde_json::from_slice(&o2.stdout).unwrap();
    assert_eq!(v["estimates"], v2["estimates"]);
}

#[test]
fn sigterm_stops_the_motor_and_completes_the_capture() {
    let tmp = temp_dir("hw-term");
    let dir = tmp.path();
    let out = dir.join("run.jsonl");
    let child = Command::new(RIGD)
        .args([
            "record",
            "--seconds",
            "600",
            "--rpm",
            "3500",
            "--out",
            out.to_str().unwrap(),
            "--speed",
            "1",
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Wait until the capture has data, then SIGTERM.
    let start = Instant::now();
    while std::fs::metadata(&out).map(|m| m.len()).unwrap_or(0) < 100
        && start.elapsed() < Duration::from_secs(20)
    {
        std::thread::sleep(Duration::from_millis(100));
    }
    std::thread::sleep(Duration::from_millis(1500));
    let pid = child.id().to_string();
    let killed = Command::new("kill").args(["-TERM", &pid]).status().unwrap();
    assert!(killed.success());
    let o = child.wait_with_output().unwrap();
    // 128 + SIGTERM's 15, as shells expect of a command a signal stopped.
    assert_eq!(
        o.status.code(),
        Some(143),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(String::from_utf8_lossy(&o.stderr).contains("motor stopped"));
    assert!(String::from_utf8_lossy(&o.stdout).contains("interrupted"));
    let text = std::fs::read_to_string(&out).unwrap();
    assert!(
        text.lines()
            .last()
            .unwrap()
            .contains("\"interrupted\":true"),
        "capture ends with the end event"
    );
}

#[test]
fn bad_device_config_names_the_device() {
    let tmp = temp_dir("hw-cfg");
    let dir = tmp.path();
    let cfg = dir.join("rig.toml");
    std::fs::write(&cfg, "[devices.motor]\nbackend = \"rpi-pwm\"\npin = 7\n").unwrap();
    let o = rigd(&["devices", "--config", cfg.to_str().unwrap()]);
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.starts_with("rigd: ") && e.contains("devices.motor") && e.contains("GPIO 7"),
        "{e}"
    );
    std::fs::write(&cfg, "[devices.motor]\nbackend = \"rpi-pwm\"\npin = 18\n").unwrap();
    let o = rigd(&["devices", "--config", cfg.to_str().unwrap(), "--probe"]);
    if std::path::Path::new("/sys/firmware/devicetree/base/model").exists() {
        // perhaps a Pi, where the probe may find the PWM: nothing to assert here
        let why = "the off-a-Pi probe error needs a machine without a device tree";
        assert!(std::env::var_os("CI").is_none(), "CI is set but {why}");
        eprintln!("SKIPPED the rpi-pwm probe check: {why}");
    } else {
        assert!(!o.status.success());
        let e = String::from_utf8_lossy(&o.stderr);
        assert!(
            e.contains("motor backend rpi-pwm: this machine is not a Raspberry Pi (GPIO18)"),
            "{e}"
        );
    }
    std::fs::write(
        &cfg,
        "[devices.accelerometer]\nbackend = \"wt9011-serial\"\nport = \"/dev/rigd-no-such-port\"\n",
    )
    .unwrap();
    let o = rigd(&["devices", "--config", cfg.to_str().unwrap(), "--probe"]);
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("accelerometer wt9011-serial /dev/rigd-no-such-port")
            && e.contains("cannot open serial port"),
        "{e}"
    );
    std::fs::write(
        &cfg,
        "[devices.balance]\nbackend = \"mt-sics\"\nport = \"/dev/rigd-no-such-port\"\n",
    )
    .unwrap();
    let o = rigd(&["devices", "--config", cfg.to_str().unwrap(), "--probe"]);
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("balance backend mt-sics /dev/rigd-no-such-port"),
        "{e}"
    );
    let o = rigd(&["devices", "--probe"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stdout).contains("probe accelerometer  ok: 200 Hz"));
}
