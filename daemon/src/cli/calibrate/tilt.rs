//! `rigd calibrate tilt`: the sliding angle from an accelerometer capture of the tilting plate
//! (the sensor on the plate, the sample on it; any capture format the daemon reads:
//! rig-capture/1 over BLE or serial, raw bytes, WitMotion's CSV). The analysis is
//! `rig_analysis::tilt`: the tilt from the gravity vector, the onset marked with `--onset-s` or
//! detected where the raising stops.

use std::path::PathBuf;

use rig_analysis::tilt::{sliding_angle, Onset, TiltOptions};

use super::CliError;
use crate::capture::{read_capture, ReadOptions};

/// Arguments of `rigd calibrate tilt`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The capture.
    pub capture: PathBuf,
    /// The onset of sliding as the operator marked it, s from the first sample (default:
    /// detected where the tilt stops rising).
    #[arg(long)]
    pub onset_s: Option<f64>,
    /// The sensor's rate, Hz (raw captures and CSVs without times need it).
    #[arg(long)]
    pub rate: Option<f64>,
    /// Level reference: the first this many seconds, with the plate level.
    #[arg(long, default_value_t = 1.0)]
    pub level_s: f64,
    /// Print the report (with the tilt series) as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Run `rigd calibrate tilt`.
pub fn run(a: Args) -> Result<(), CliError> {
    let cap = read_capture(
        &a.capture,
        &ReadOptions {
            format: None,
            rate_hz: a.rate,
        },
    )
    .map_err(CliError::new)?;
    let o = TiltOptions {
        sample_rate_hz: a.rate,
        level_s: a.level_s,
        onset_s: a.onset_s,
        ..TiltOptions::default()
    };
    let r = sliding_angle(&cap.record, &o)
        .map_err(|e| CliError::new(format!("{}: {e}", a.capture.display())))?;
    if a.json {
        let text =
            serde_json::to_string_pretty(&r).map_err(|e| CliError::new(format!("JSON: {e}")))?;
        println!("{text}");
        return Ok(());
    }
    println!(
        "# rigd calibrate tilt {}: {}",
        a.capture.display(),
        cap.summary()
    );
    for w in &cap.warnings {
        println!("# warning: {w}");
    }
    println!(
        "# level reference {:.3} g over the first {} s; rate {:.2} Hz; the rise {:.2} deg/s; largest tilt {:.2} deg",
        r.level_g, a.level_s, r.sample_rate_hz, r.rise_rate_deg_per_s, r.max_tilt_deg
    );
    println!(
        "onset_s={:.3} ({})",
        r.onset_s,
        match r.onset {
            Onset::Marked => "marked",
            Onset::Detected => "detected: the tilt stopped rising",
        }
    );
    println!("sliding_angle_deg={:.2}", r.sliding_angle_deg);
    Ok(())
}
