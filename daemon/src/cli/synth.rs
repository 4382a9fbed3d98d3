//! `rigd synth`: write a synthetic accelerometer capture (rig-capture/1) with known truth.
//!
//! The generator is [`rig_analysis::synth::generate`]; this module picks the spec from a preset and
//! flags, writes the chunks atomically with [`crate::capture::CaptureWriter`], and puts the truth
//! both in the header (keys `spec` and `truth`) and on stdout (or in `--truth PATH`).

use super::CliError;
use crate::capture::{self, CaptureHeader, CaptureWriter};
use rig_analysis::synth::{self, SynthPreset, SynthSpec, Transport};
use serde_json::Value;
use std::io::Write;
use std::path::PathBuf;

/// The sensor model synthetic captures claim to come from.
pub const SYNTH_SENSOR: &str = "WT9011DCL-BT50";

/// How the synthetic sensor is linked (chunking and arrival jitter).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum LinkArg {
    /// BLE notifications of 1–4 frames, bursty arrival.
    Ble,
    /// 115200-baud serial, reads split anywhere.
    Serial,
}

impl From<LinkArg> for Transport {
    fn from(l: LinkArg) -> Self {
        match l {
            LinkArg::Ble => Transport::Ble,
            LinkArg::Serial => Transport::Serial,
        }
    }
}

/// Arguments of `rigd synth`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Where to write the capture (rig-capture/1 JSON Lines); written atomically.
    #[arg(long, value_name = "PATH")]
    pub out: PathBuf,
    /// Start from this preset: low, high, oblique, wander, still (default: high).
    #[arg(long, value_name = "NAME")]
    pub preset: Option<String>,
    /// Vibration frequency, Hz (overrides the preset's).
    #[arg(
        long = "frequency-hz",
        alias = "freq",
        value_name = "HZ",
        allow_negative_numbers = true
    )]
    pub freq: Option<f64>,
    /// Peak displacement amplitude along the principal direction, mm (overrides the preset's).
    #[arg(long, value_name = "MM", allow_negative_numbers = true)]
    pub amplitude_mm: Option<f64>,
    /// Capture length, s.
    #[arg(long, value_name = "S", allow_negative_numbers = true)]
    pub seconds: Option<f64>,
    /// Nominal sensor rate, Hz; the true rate follows at the preset's ratio unless
    /// --true-rate-hz.
    #[arg(
        long = "rate-hz",
        alias = "rate",
        value_name = "HZ",
        allow_negative_numbers = true
    )]
    pub rate: Option<f64>,
    /// True sample rate, Hz (real units run 0.5–1 % under nominal).
    #[arg(
        long = "true-rate-hz",
        alias = "true-rate",
        value_name = "HZ",
        allow_negative_numbers = true
    )]
    pub true_rate: Option<f64>,
    /// Random seed (noise, drift, arrival jitter).
    #[arg(long, value_name = "N")]
    pub seed: Option<u64>,
    /// Link kind.
    #[arg(long, value_enum, value_name = "ble|serial")]
    pub link: Option<LinkArg>,
    /// Write the truth (JSON) to this file instead of printing it.
    #[arg(long, value_name = "PATH")]
    pub truth: Option<PathBuf>,
}

/// Run `rigd synth`.
pub fn run(args: Args) -> Result<(), CliError> {
    let (spec, preset) = build_spec(&args)?;
    let nyquist_hz = spec.true_rate_hz / 2.0;
    if spec.frequency_hz >= nyquist_hz && spec.amplitude_mm > 0.0 {
        let fs = spec.true_rate_hz;
        let alias_hz = (spec.frequency_hz - (spec.frequency_hz / fs).round() * fs).abs();
        eprintln!(
            "rigd: warning: {} Hz is at or above the Nyquist frequency ({nyquist_hz} Hz) of the \
             {fs} Hz sampling: the samples show an alias at {alias_hz:.2} Hz",
            spec.frequency_hz
        );
    }
    let capture = synth::generate(&spec);
    let truth = serde_json::to_value(&capture.truth)
        .map_err(|e| CliError::new(format!("cannot serialise the truth: {e}")))?;
    let spec_json = serde_json::to_value(&capture.spec)
        .map_err(|e| CliError::new(format!("cannot serialise the spec: {e}")))?;

    let mut header = CaptureHeader::new(crate::capture::rig::DEFAULT_IMU_DEV);
    header.sensor = Some(SYNTH_SENSOR.into());
    let link_name = match capture.spec.link {
        Transport::Ble => "ble",
        Transport::Serial => "serial",
    };
    header.link = Some(link_name.into());
    header.rate_hz = Some(capture.spec.nominal_rate_hz);
    header.bandwidth_hz = capture.spec.bandwidth_hz;
    header.extra.insert("synthetic".into(), Value::Bool(true));
    header.extra.insert(
        "generator".into(),
        Value::from(concat!("rigd synth ", env!("CARGO_PKG_VERSION"))),
    );
    header.extra.insert(
        "preset".into(),
        preset.map_or(Value::Null, |p| Value::from(p.name())),
    );
    header.extra.insert("spec".into(), spec_json);
    header.extra.insert("truth".into(), truth.clone());

    let out_label = args.out.display().to_string();
    let bytes_total: usize = capture.chunks.iter().map(|c| c.bytes.len()).sum();
    capture::write_atomically(&args.out, |file| {
        let mut writer = CaptureWriter::new(file, &header)?;
        for chunk in &capture.chunks {
            writer.write_chunk(chunk.t_host_s, &chunk.bytes)?;
        }
        writer.flush()
    })
    .map_err(|e| CliError::new(format!("{out_label}: cannot write the capture: {e}")))?;

    let mut stdout = std::io::stdout().lock();
    let mut say = |line: String| {
        // A closed stdout (e.g. `| head`) is not worth failing for: the capture is written.
        let _ = writeln!(stdout, "{line}");
    };
    say(format!(
        "wrote {out_label}: {} chunks, {bytes_total} bytes of {} frames, {} s at {} Hz nominal \
         ({} Hz true), {link_name} link",
        capture.chunks.len(),
        capture.truth.samples,
        capture.spec.duration_s,
        capture.spec.nominal_rate_hz,
        capture.spec.true_rate_hz,
    ));
    match &args.truth {
        Some(path) => {
            let label = path.display().to_string();
            let mut text = serde_json::to_string_pretty(&truth)
                .map_err(|e| CliError::new(format!("cannot serialise the truth: {e}")))?;
            text.push('\n');
            capture::write_atomically(path, |f| f.write_all(text.as_bytes()))
                .map_err(|e| CliError::new(format!("{label}: cannot write the truth: {e}")))?;
            say(format!("truth written to {label}"));
        }
        None => say(format!("truth {truth}")),
    }
    Ok(())
}

/// The spec the arguments ask for, and the preset it started from (if named).
pub fn build_spec(args: &Args) -> Result<(SynthSpec, Option<SynthPreset>), CliError> {
    let preset = match &args.preset {
        Some(name) => Some(name.parse::<SynthPreset>().map_err(CliError::new)?),
        None => None,
    };
    let mut spec = preset.unwrap_or(SynthPreset::High).spec();
    let positive = |flag: &str, v: f64| {
        if v.is_finite() && v > 0.0 {
            Ok(v)
        } else {
            Err(CliError::new(format!(
                "{flag} must be a positive number, not {v}"
            )))
        }
    };
    if let Some(f) = args.freq {
        spec.frequency_hz = positive("--frequency-hz", f)?;
    }
    if let Some(a) = args.amplitude_mm {
        if !(a.is_finite() && a >= 0.0) {
            return Err(CliError::new(format!(
                "--amplitude-mm must be a number >= 0, not {a}"
            )));
        }
        spec.amplitude_mm = a;
        spec.minor_amplitude_mm = spec.minor_amplitude_mm.min(a);
    }
    if let Some(s) = args.seconds {
        spec.duration_s = positive("--seconds", s)?;
    }
    if let Some(r) = args.rate {
        let ratio = spec.true_rate_hz / spec.nominal_rate_hz;
        spec.nominal_rate_hz = positive("--rate-hz", r)?;
        spec.true_rate_hz = r * ratio;
    }
    if let Some(r) = args.true_rate {
        spec.true_rate_hz = positive("--true-rate-hz", r)?;
    }
    if let Some(seed) = args.seed {
        spec.seed = seed;
    }
    if let Some(link) = args.link {
        spec.link = link.into();
    }
    spec.validate().map_err(CliError::new)?;
    Ok((spec, preset))
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    fn args(extra: &[&str]) -> Args {
        let mut argv = vec!["rigd", "synth", "--out", "x.jsonl"];
        argv.extend_from_slice(extra);
        match crate::cli::Cli::try_parse_from(argv) {
            Ok(crate::cli::Cli {
                command: crate::cli::Command::Synth(a),
            }) => a,
            other => panic!("not a synth command line: {other:?}"),
        }
    }

    #[test]
    fn default_is_the_high_preset() {
        let (spec, preset) = build_spec(&args(&[])).unwrap();
        assert_eq!(preset, None);
        assert_eq!(spec, SynthPreset::High.spec());
    }

    #[test]
    fn flags_override_the_preset_and_keep_the_rate_ratio() {
        let (spec, preset) = build_spec(&args(&[
            "--preset",
            "low",
            "--frequency-hz",
            "40",
            "--amplitude-mm",
            "0.5",
            "--seconds",
            "3",
            "--rate-hz",
            "100",
            "--seed",
            "9",
            "--link",
            "serial",
        ]))
        .unwrap();
        assert_eq!(preset, Some(SynthPreset::Low));
        let low = SynthPreset::Low.spec();
        assert_eq!(spec.frequency_hz, 40.0);
        assert_eq!(spec.amplitude_mm, 0.5);
        assert_eq!(spec.duration_s, 3.0);
        assert_eq!(spec.nominal_rate_hz, 100.0);
        let ratio = low.true_rate_hz / low.nominal_rate_hz;
        assert!((spec.true_rate_hz - 100.0 * ratio).abs() < 1e-9);
        assert_eq!(spec.seed, 9);
        assert_eq!(spec.link, Transport::Serial);
        let (spec, _) = build_spec(&args(&["--rate-hz", "100", "--true-rate-hz", "99"])).unwrap();
        assert_eq!(spec.true_rate_hz, 99.0);
        // The old spellings, for one release.
        let (old, _) = build_spec(&args(&[
            "--freq",
            "40",
            "--rate",
            "100",
            "--true-rate",
            "99",
        ]))
        .unwrap();
        assert_eq!(
            (old.frequency_hz, old.nominal_rate_hz, old.true_rate_hz),
            (40.0, 100.0, 99.0)
        );
    }

    #[test]
    fn amplitude_below_the_minor_axis_shrinks_it() {
        let (spec, _) =
            build_spec(&args(&["--preset", "oblique", "--amplitude-mm", "0.1"])).unwrap();
        assert_eq!(spec.amplitude_mm, 0.1);
        assert!(spec.minor_amplitude_mm <= 0.1);
    }

    #[test]
    fn bad_values_are_refused() {
        for bad in [
            &["--preset", "loud"][..],
            &["--seconds", "0"],
            &["--seconds", "-1"],
            &["--freq", "NaN"],
            &["--freq", "0"],
            &["--amplitude-mm", "-0.1"],
            &["--rate", "inf"],
            &["--true-rate", "0"],
        ] {
            let e = build_spec(&args(bad)).unwrap_err();
            assert!(!e.to_string().contains('\n'), "{bad:?}: {e}");
        }
    }
}
