//! `rigd calibrate photo`: the angle of repose from a side photo of a pile (PNG or JPEG), as the
//! study measured its physical piles: `rig_analysis::repose_photo` on the image's luminance, the
//! scale from the pile's known base width. Photos from several directions: one command each,
//! the angle is their mean (the study used three per trial).

use std::path::PathBuf;

use rig_analysis::repose_photo::{repose_angle, Luma, PhotoOptions};

use super::CliError;

/// Arguments of `rigd calibrate photo`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The photos (PNG or JPEG): each measured, then their mean.
    #[arg(required = true)]
    pub images: Vec<PathBuf>,
    /// The pile's base width, mm (for the scale: height and width in mm).
    #[arg(long)]
    pub base_width_mm: Option<f64>,
    /// Print the reports as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Decode an image file to luminance.
pub fn load_luma(path: &std::path::Path) -> Result<(usize, usize, Vec<u8>), CliError> {
    let img = image::ImageReader::open(path)
        .map_err(|e| CliError::new(format!("{}: {e}", path.display())))?
        .with_guessed_format()
        .map_err(|e| CliError::new(format!("{}: {e}", path.display())))?
        .decode()
        .map_err(|e| CliError::new(format!("{}: {e}", path.display())))?
        .to_luma8();
    let (w, h) = (img.width() as usize, img.height() as usize);
    Ok((w, h, img.into_raw()))
}

/// Run `rigd calibrate photo`.
pub fn run(a: Args) -> Result<(), CliError> {
    let o = PhotoOptions {
        base_width_mm: a.base_width_mm,
        ..PhotoOptions::default()
    };
    let mut reports = Vec::new();
    for path in &a.images {
        let (width, height, pixels) = load_luma(path)?;
        let r = repose_angle(
            &Luma {
                width,
                height,
                pixels: &pixels,
            },
            &o,
        )
        .map_err(|e| CliError::new(format!("{}: {e}", path.display())))?;
        reports.push((path.display().to_string(), r));
    }
    let mean = reports.iter().map(|(_, r)| r.angle_deg).sum::<f64>() / reports.len() as f64;
    if a.json {
        let list: Vec<serde_json::Value> = reports
            .iter()
            .map(|(p, r)| serde_json::json!({ "image": p, "report": r }))
            .collect();
        let v = serde_json::json!({ "photos": list, "angle_of_repose_deg": mean });
        let text =
            serde_json::to_string_pretty(&v).map_err(|e| CliError::new(format!("JSON: {e}")))?;
        println!("{text}");
        return Ok(());
    }
    println!("# rigd calibrate photo: {} photo(s)", reports.len());
    for (p, r) in &reports {
        let scale = match (r.mm_per_px, r.height_mm) {
            (Some(s), Some(hmm)) => format!(", {s:.4} mm/px, height {hmm:.1} mm"),
            _ => String::new(),
        };
        println!(
            "{p}: angle {:.2} deg (left {:.2}, right {:.2}); pile {} px high, base {} px{scale}; threshold {}, pile {}",
            r.angle_deg,
            r.left.angle_deg,
            r.right.angle_deg,
            r.height_px,
            r.base_width_px,
            r.threshold,
            if r.pile_is_dark { "dark" } else { "light" }
        );
    }
    println!("angle_of_repose_deg={mean:.2}");
    Ok(())
}
