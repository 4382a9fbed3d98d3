//! The balance on the rig MCU's load-cell samples, over the MCU emulator on a PTY (the real
//! driver, the real framing): tare, stable reads, the streamed readings with time and
//! stability, lost samples, ADC faults, saturation, and `rigd record` on a rig whose motor and
//! balance share the MCU.

use crate::support::mcu::{open_link, rig_toml, spawn};
use crate::support::rigd::RIGD;
use rig_daemon::clock::{Clock, ClockMode};
use rig_daemon::devices::load_cell::{Calibration, Stability};
use rig_daemon::devices::mcu_balance::McuBalance;
use rig_daemon::devices::{
    Balance, BalanceReading, Device, ErrorKind, MotorControl, MotorSettings,
};
use rig_emulators::mcu;
use std::time::{Duration, Instant};

/// 100 counts per gram with 1000 counts at zero (the emulator's defaults), 2 counts of noise.
fn noisy() -> mcu::McuControl {
    mcu::McuControl {
        noise_counts: 2.0,
        sample_period_s: 0.05,
        ..mcu::McuControl::default()
    }
}

fn calibration() -> Calibration {
    Calibration {
        g_per_count: 0.01,
        tare_counts: 0.0,
    }
}

fn stability() -> Stability {
    Stability {
        window_s: 0.5,
        band_g: 0.1,
        min_samples: 5,
    }
}

#[test]
fn tare_read_stable_and_stream_with_time_and_stability() {
    let rt = ClockMode::Real.runtime().unwrap();
    rt.block_on(async {
        let (link, _log, ctl, _keep) = open_link(mcu::McuControl {
            mass_g: 37.5, // a tray on the cell
            ..noisy()
        })
        .await;
        let mut bal = McuBalance::on_link(link.clone(), calibration(), stability());
        assert_eq!(bal.name(), "balance backend mcu pty");
        // Tare: the tray's counts become the zero.
        bal.tare().await.unwrap();
        let zero = bal.calibration().tare_counts;
        assert!((zero - 4750.0).abs() < 3.0, "tare {zero}");
        let r = bal.read_stable().await.unwrap();
        assert!(r.stable && r.mass_g.abs() < 0.06, "{r:?}");
        // 250 g on the tray: a stable reading of 250 g.
        ctl.lock().unwrap().mass_g = 287.5;
        let at_250 = bal.read_stable().await.unwrap();
        assert!((at_250.mass_g - 250.0).abs() < 0.06, "{at_250:?}");
        assert!(
            at_250.raw.starts_with("mcu load cell #") && at_250.raw.contains(" counts t_us="),
            "{}",
            at_250.raw
        );
        // Streamed: times increase, a change is unstable until the window has settled.
        ctl.lock().unwrap().mass_g = 337.5;
        let t0 = Instant::now();
        let mut readings = Vec::new();
        while t0.elapsed() < Duration::from_millis(1200) {
            readings.push(bal.read().await.unwrap());
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        assert!(readings.windows(2).all(|w| w[1].t_rig_s > w[0].t_rig_s));
        let first_new = readings
            .iter()
            .position(|r| (r.mass_g - 300.0).abs() < 0.06)
            .unwrap();
        assert!(!readings[first_new].stable, "a step is not stable at once");
        let last = readings.last().unwrap();
        assert!(
            last.stable && (last.mass_g - 300.0).abs() < 0.06,
            "{last:?}"
        );
        // The window is 0.5 s of arrivals, the readings' times: stable only once the old load's
        // last sample is 0.5 s back, and stable as soon as that is so (the last unstable
        // reading is within 0.5 s of the step's first) — however the readings were spaced.
        let last_old_t = std::iter::once(&at_250)
            .chain(&readings[..first_new])
            .filter(|r| (r.mass_g - 250.0).abs() < 0.06)
            .map(|r| r.t_rig_s)
            .fold(f64::NEG_INFINITY, f64::max);
        let first_stable = first_new + readings[first_new..].iter().position(|r| r.stable).unwrap();
        let settled = readings[first_stable].t_rig_s - last_old_t;
        assert!(settled >= 0.5, "stable {settled} s after the old load");
        let unsettled = readings[first_stable - 1].t_rig_s - readings[first_new].t_rig_s;
        assert!(
            unsettled < 0.5,
            "still unstable {unsettled} s after the step"
        );
        assert_eq!(link.load_cell_counts().1, 0, "no sample lost");
    });
}

#[test]
fn read_stable_fails_typed_when_the_load_keeps_moving() {
    let rt = ClockMode::Real.runtime().unwrap();
    rt.block_on(async {
        // 50 counts of noise = 0.5 g spread, against a 0.1 g band.
        let (link, _log, _ctl, _keep) = open_link(mcu::McuControl {
            noise_counts: 50.0,
            ..noisy()
        })
        .await;
        let mut bal = McuBalance::on_link(
            link.clone(),
            calibration(),
            Stability {
                window_s: 0.2,
                ..stability()
            },
        );
        bal.set_stable_timeout_s(1.0);
        let r = bal.read().await.unwrap();
        assert!(!r.stable);
        let t = Instant::now();
        let e = bal.tare().await.unwrap_err();
        assert_eq!(e.kind(), ErrorKind::Unstable, "{e}");
        assert!(e.to_string().contains("within 1 s"), "{e}");
        assert!(t.elapsed() >= Duration::from_millis(950));
        assert_eq!(
            bal.calibration().tare_counts,
            0.0,
            "a failed tare changes nothing"
        );
        let e = bal.read_stable().await.unwrap_err();
        assert_eq!(e.kind(), ErrorKind::Unstable, "{e}");
    });
}

#[test]
fn lost_samples_adc_faults_and_saturation_are_reported() {
    let rt = ClockMode::Real.runtime().unwrap();
    rt.block_on(async {
        let (link, _log, ctl, _keep) = open_link(noisy()).await;
        let mut bal = McuBalance::on_link(link.clone(), calibration(), stability());
        let r = bal.read_stable().await.unwrap();
        assert!(r.stable);
        // Three sample numbers skipped: counted, and the window starts again.
        ctl.lock().unwrap().skip_samples = 3;
        tokio::time::sleep(Duration::from_millis(120)).await;
        let r = bal.read().await.unwrap();
        assert_eq!(link.load_cell_counts().1, 3);
        assert!(!r.stable, "{r:?}");
        // The ADC does not convert: the MCU says so and the read fails typed.
        ctl.lock().unwrap().adc_not_ready = true;
        tokio::time::sleep(Duration::from_millis(100)).await;
        let e = loop {
            match bal.read().await {
                Ok(_) => continue, // samples still buffered
                Err(e) => break e,
            }
        };
        assert_eq!(e.kind(), ErrorKind::Timeout, "{e}");
        assert!(e.to_string().contains("LoadCellTimeout"), "{e}");
        // It converts again (the fault holds until the next sample arrives).
        ctl.lock().unwrap().adc_not_ready = false;
        let t = Instant::now();
        while bal.read().await.is_err() {
            assert!(
                t.elapsed() < Duration::from_secs(1),
                "no sample after the ADC recovered"
            );
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
        // Over range: the ADC saturates, which is an overload, not a mass.
        ctl.lock().unwrap().mass_g = 1.0e6;
        let e = loop {
            match bal.read().await {
                Ok(r) if r.mass_g < 1.0e4 => continue,
                Ok(r) => panic!("a saturated ADC gave a mass: {r:?}"),
                Err(e) => break e,
            }
        };
        assert_eq!(e.kind(), ErrorKind::Overload, "{e}");
        ctl.lock().unwrap().mass_g = -1.0e6;
        let e = loop {
            match bal.read().await {
                Ok(_) => continue,
                Err(e) if e.kind() == ErrorKind::Overload => continue,
                Err(e) => break e,
            }
        };
        assert_eq!(e.kind(), ErrorKind::Underload, "{e}");
    });
}

#[test]
fn the_balance_fails_lost_with_its_mcu_and_times_out_without_samples() {
    let rt = ClockMode::Real.runtime().unwrap();
    rt.block_on(async {
        let (link, _log, ctl, _keep) = open_link(mcu::McuControl {
            // One sample every 3 s: the first read times out.
            sample_period_s: 3.0,
            ..mcu::McuControl::default()
        })
        .await;
        let mut bal = McuBalance::on_link(link.clone(), calibration(), stability());
        let e = bal.read().await.unwrap_err();
        assert_eq!(e.kind(), ErrorKind::Timeout, "{e}");
        assert!(e.to_string().contains("no load-cell sample"), "{e}");
        ctl.lock().unwrap().acks = false;
        let e = tokio::time::timeout(Duration::from_secs(2), link.failed())
            .await
            .unwrap();
        assert_eq!(e.kind(), ErrorKind::Lost);
        let e = bal.read().await.unwrap_err();
        assert_eq!(e.kind(), ErrorKind::Lost, "{e}");
        assert!(
            e.to_string()
                .starts_with("balance backend mcu pty: MCU lost"),
            "{e}"
        );
    });
}

/// When the MCU took the sample behind `r` (its `t_us`, on the emulator's clock).
fn taken_at(log: &std::sync::Mutex<mcu::McuLog>, r: &BalanceReading) -> Instant {
    let t_us = r
        .raw
        .split_once("t_us=")
        .and_then(|(_, us)| us.trim().parse::<u64>().ok())
        .unwrap_or_else(|| panic!("no t_us in {:?}", r.raw));
    log.lock()
        .unwrap()
        .instant_of(t_us)
        .expect("the emulator started")
}

#[test]
fn motor_and_balance_share_the_link() {
    let rt = ClockMode::Real.runtime().unwrap();
    rt.block_on(async {
        let (link, log, _ctl, _keep) = open_link(mcu::McuControl {
            discharge_g_per_s: 100.0,
            ..noisy()
        })
        .await;
        let settings = MotorSettings::new(vec![(0.0, 0.0), (1.0, 4000.0)], 0.0, 1.0, 0.2);
        let mut motor = MotorControl::new(link.motor(), settings);
        let mut bal = McuBalance::on_link(link.clone(), calibration(), stability());
        bal.tare().await.unwrap();
        let before = bal.read().await.unwrap();
        motor.set_target_rpm(2000.0, &Clock::real()).await.unwrap();
        tokio::time::sleep(Duration::from_millis(600)).await;
        motor.stop().await.unwrap();
        assert_eq!(log.lock().unwrap().duty_now(), 0);
        let duty = log.lock().unwrap().duty_changes.clone();
        let stopped = duty.last().expect("duty changes").0;
        // A reading of a sample the MCU took after the stop.
        let after = loop {
            let r = bal.read().await.unwrap();
            if taken_at(&log, &r) > stopped {
                break r;
            }
        };
        // What fell while the motor ran: 100 g/s at full duty, over the duty the MCU applied
        // (its log, on its clock: a late test thread does not change it), about 0.7 s at half
        // duty with the ramp.
        let fell_g: f64 = duty
            .windows(2)
            .map(|w| {
                100.0 * f64::from(w[0].1) / 1000.0 * w[1].0.duration_since(w[0].0).as_secs_f64()
            })
            .sum();
        assert!(fell_g > 20.0, "the motor ran: {duty:?}");
        let gained = after.mass_g - before.mass_g;
        assert!(
            (gained - fell_g).abs() < 0.2,
            "the balance gained {gained} g of the {fell_g} g that fell"
        );
    });
}

#[test]
fn rigd_record_streams_the_mcu_balance() {
    let rt = ClockMode::Real.runtime().unwrap();
    rt.block_on(async {
        let emulator = spawn(mcu::McuControl {
            mass_g: 12.0,
            discharge_g_per_s: 40.0,
            ..noisy()
        });
        let log = std::sync::Arc::clone(&emulator.log);
        let dir = tempfile::tempdir().unwrap();
        let cfg = dir.path().join("rig.toml");
        std::fs::write(
            &cfg,
            rig_toml(
                &emulator.path,
                "[devices.balance]\nbackend = \"mcu\"\ncalibration_g_per_count = 0.01\n\
                 tare_counts = 1000\n",
            ),
        )
        .unwrap();
        let out = dir.path().join("run.jsonl");
        let o = tokio::task::spawn_blocking({
            let cfg = cfg.clone();
            let out = out.clone();
            move || {
                std::process::Command::new(RIGD)
                    .args([
                        "record",
                        "--rig",
                        "hardware",
                        "--seconds",
                        "3",
                        "--rpm",
                        "2000",
                        "--open-loop",
                    ])
                    .arg("--config")
                    .arg(&cfg)
                    .arg("--out")
                    .arg(&out)
                    .output()
            }
        })
        .await
        .unwrap()
        .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let text = std::fs::read_to_string(&out).unwrap();
        let masses: Vec<(f64, f64, String)> = text
            .lines()
            .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
            .filter(|v| v["dev"] == "balance")
            .map(|v| {
                (
                    v["t"].as_f64().unwrap_or(f64::NAN),
                    v["mass_g"].as_f64().unwrap_or(f64::NAN),
                    v["text"].as_str().unwrap_or("").to_string(),
                )
            })
            .collect();
        assert!(
            masses.len() >= 10,
            "{} balance lines in\n{text}",
            masses.len()
        );
        assert!(masses.iter().all(|m| m.2.starts_with("mcu load cell #")));
        assert!(masses.windows(2).all(|w| w[1].0 > w[0].0), "times increase");
        let (first, last) = (masses[0].1, masses[masses.len() - 1].1);
        assert!((first - 12.0).abs() < 3.0, "first {first}");
        // About 40 g/s × duty 0.55 × 2.5 s running.
        assert!(last - first > 20.0, "{first} → {last}");
        assert_eq!(log.lock().unwrap().duty_now(), 0);
    });
}

#[test]
fn rigd_devices_probes_the_mcu_motor_and_balance() {
    let rt = ClockMode::Real.runtime().unwrap();
    rt.block_on(async {
        let emulator = spawn(mcu::McuControl {
            mass_g: 123.45,
            ..mcu::McuControl::default()
        });
        let dir = tempfile::tempdir().unwrap();
        let cfg = dir.path().join("rig.toml");
        std::fs::write(
            &cfg,
            format!(
                "[devices.motor]\nbackend = \"mcu\"\n[devices.balance]\nbackend = \"mcu\"\n\
                 calibration_g_per_count = 0.01\ntare_counts = 1000\n\
                 [devices.mcu]\nport = \"{}\"\n",
                emulator.path
            ),
        )
        .unwrap();
        let o = tokio::task::spawn_blocking(move || {
            std::process::Command::new(RIGD)
                .args(["devices", "--probe", "--config"])
                .arg(&cfg)
                .output()
        })
        .await
        .unwrap()
        .unwrap();
        let stdout = String::from_utf8_lossy(&o.stdout);
        assert!(
            o.status.success(),
            "{stdout}{}",
            String::from_utf8_lossy(&o.stderr)
        );
        assert!(
            stdout.contains("probe motor          ok: motor backend mcu"),
            "{stdout}"
        );
        assert!(
            stdout.contains("probe balance        ok: 123.45 g"),
            "{stdout}"
        );
    });
}
