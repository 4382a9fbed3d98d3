//! The btleplug driver, for real, against a fake BlueZ on a private D-Bus: python3-dbusmock's
//! `bluez5` template plus the sensor's GATT objects (tests/support/fake_bluez.py). Needs
//! `dbus-daemon` and python3-dbusmock (Debian: dbus, python3-dbusmock; `.ci/run` installs
//! them); without them the test says so and passes vacuously.
#![cfg(feature = "ble")]

use firmware_protocol::witmotion::{Frame, StreamDecoder};
use rig_daemon::clock::Clock;
use rig_daemon::devices::witmotion_ble::Wt9011Ble;
use rig_daemon::devices::{AccelSettings, Accelerometer, ErrorKind};
use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};

struct Kill(Child);
impl Drop for Kill {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn have_tools() -> bool {
    let dbus = std::path::Path::new("/usr/bin/dbus-daemon").exists();
    let mock = Command::new("/usr/bin/python3")
        .args(["-c", "import dbusmock"])
        .status()
        .map(|s| s.success())
        .unwrap_or(false);
    dbus && mock
}

#[test]
fn ble_stream_through_btleplug_on_fake_bluez() {
    if !have_tools() {
        eprintln!("SKIPPED: needs /usr/bin/dbus-daemon and python3-dbusmock");
        return;
    }
    let mut daemon = Command::new("/usr/bin/dbus-daemon")
        .args(["--session", "--nofork", "--print-address=1"])
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut line = String::new();
    BufReader::new(daemon.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let _daemon = Kill(daemon);
    let address = line.trim().to_string();
    assert!(address.starts_with("unix:"), "{address}");
    let frames = 2400u32;
    let _mock = Kill(
        Command::new("/usr/bin/python3")
            .args(["-m", "dbusmock", "--system", "--template", "bluez5"])
            .env("DBUS_SYSTEM_BUS_ADDRESS", &address)
            .env("FAKE_BLE_FRAMES", frames.to_string())
            .env("FAKE_BLE_PERIOD_MS", "10")
            .stdout(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let setup = Command::new("/usr/bin/python3")
        .arg(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/tests/support/fake_bluez.py"
        ))
        .env("DBUS_SYSTEM_BUS_ADDRESS", &address)
        .output()
        .unwrap();
    assert!(
        setup.status.success(),
        "{}",
        String::from_utf8_lossy(&setup.stderr)
    );
    // This test binary holds only this test: the variable reaches btleplug's D-Bus connection.
    std::env::set_var("DBUS_SYSTEM_BUS_ADDRESS", &address);

    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(async {
        let clock = Clock::real();
        let mut a = Wt9011Ble::new("WT", None, clock);
        a.connect().await.unwrap();
        let got = a.configure(AccelSettings::RIG_DEFAULT).await.unwrap();
        assert_eq!(got, AccelSettings::RIG_DEFAULT);
        let info = a.info().await.unwrap();
        assert_eq!(info.battery_v, Some(3.95));
        let mut dec = StreamDecoder::new();
        let mut counters = Vec::new();
        let mut sizes = std::collections::BTreeSet::new();
        let end = loop {
            match a.next_chunk().await {
                Ok(c) => {
                    sizes.insert(c.samples.len());
                    dec.push(&c.bytes, |f| {
                        if let Frame::Stream(s) = f {
                            counters.push(s.angle_raw[2] as u32)
                        }
                    });
                }
                Err(e) => break e,
            }
        };
        assert_eq!(counters.len() as u32, frames, "every frame arrived");
        assert!(
            counters.windows(2).all(|w| w[1] == w[0] + 1),
            "in order, none lost"
        );
        assert!(
            sizes.contains(&1) && sizes.contains(&4),
            "1-4 frames per notification: {sizes:?}"
        );
        assert!(
            matches!(end.kind(), ErrorKind::Disconnected | ErrorKind::Stale),
            "{end}"
        );
        a.disconnect().await.unwrap();
    });
}
