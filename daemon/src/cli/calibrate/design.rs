//! `rigd calibrate design`: a central composite design over `[twin]` keys (2^k factorial at
//! the coded ±1 levels LO and HI, axial points at ±α, centre points; axial settings below a
//! `--clamp` minimum clamped, as the study's Table 2), in a run order randomised from the seed.
//! Every run's settings are checked against the `[twin]` schema before anything is written.

use std::io::Write;
use std::path::PathBuf;

use rig_config::twin::TwinConfig;
use rig_stats::rsm::{central_composite, FactorRange};

use super::table::fmt_num;
use super::{key_number, CliError};

/// Arguments of `rigd calibrate design`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Factors as `[twin]` keys with the actual values at coded −1 and +1:
    /// `NAME=LO:HI,...` (e.g. `particle_particle.restitution=0.05:0.47`).
    #[arg(long, value_delimiter = ',', required = true)]
    pub factors: Vec<String>,
    /// Axial distance α in coded units (the study: 1.682).
    #[arg(long, default_value_t = 1.682)]
    pub alpha: f64,
    /// Centre points (the study: 3, which with 3 factors gives its 17 runs).
    #[arg(long, default_value_t = 3)]
    pub centre_points: usize,
    /// Smallest physical value of a factor, `NAME=MIN,...`: axial settings below it are
    /// clamped to it (the study: 0.01).
    #[arg(long, value_delimiter = ',')]
    pub clamp: Vec<String>,
    /// Seed of the randomised run order.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Index of the first factor's label `x<i>` (the study's sliding test: 4, for x4–x6).
    #[arg(long, default_value_t = 1)]
    pub first_index: usize,
    /// The design file to write.
    #[arg(long)]
    pub out: PathBuf,
}

/// Run `rigd calibrate design`.
pub fn run(a: Args) -> Result<(), CliError> {
    let mut factors: Vec<FactorRange> = Vec::new();
    let probe = TwinConfig::default();
    for item in &a.factors {
        let (name, range) = item
            .split_once('=')
            .ok_or_else(|| CliError::new(format!("--factors {item:?}: expected NAME=LO:HI")))?;
        let name = name.trim();
        probe
            .get(name)
            .map_err(|e| CliError::new(format!("--factors: {e}")))?;
        let (lo, hi) = range
            .split_once(':')
            .ok_or_else(|| CliError::new(format!("--factors {item:?}: expected NAME=LO:HI")))?;
        let num = |t: &str| -> Result<f64, CliError> {
            t.trim()
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| {
                    CliError::new(format!("--factors {item:?}: {t:?} is not a finite number"))
                })
        };
        if factors.iter().any(|f| f.name == name) {
            return Err(CliError::new(format!("--factors: {name} given twice")));
        }
        factors.push(FactorRange {
            name: name.to_string(),
            lo: num(lo)?,
            hi: num(hi)?,
            min: None,
        });
    }
    for item in &a.clamp {
        let (name, min) = key_number(item, "--clamp")?;
        let f = factors.iter_mut().find(|f| f.name == name).ok_or_else(|| {
            CliError::new(format!("--clamp {item:?}: {name} is not one of --factors"))
        })?;
        f.min = Some(min);
    }
    if a.first_index == 0 {
        return Err(CliError::new("--first-index must be at least 1"));
    }
    let d = central_composite(&factors, a.alpha, a.centre_points, Some(a.seed))
        .map_err(|e| CliError::new(format!("design: {e}")))?;
    // every run must be a valid [twin]
    for r in &d.runs {
        let mut c = TwinConfig::default();
        for (f, v) in factors.iter().zip(&r.actual) {
            c.set(&f.name, *v).map_err(CliError::new)?;
        }
        c.check().map_err(|e| {
            CliError::new(format!(
                "design: run {} (coded {}): {e}: narrow the range or --clamp it",
                r.run,
                r.coded
                    .iter()
                    .map(|v| fmt_num(*v))
                    .collect::<Vec<_>>()
                    .join(", ")
            ))
        })?;
    }
    let mut header = vec!["run".to_string()];
    for (i, f) in factors.iter().enumerate() {
        header.push(format!("x{}_{}", a.first_index + i, f.name));
        header.push(f.name.clone());
    }
    crate::capture::write_atomically(&a.out, |out| {
        writeln!(out, "{}", header.join(","))?;
        for r in &d.runs {
            let mut cells = vec![r.run.to_string()];
            for (c, v) in r.coded.iter().zip(&r.actual) {
                cells.push(fmt_num(*c));
                cells.push(fmt_num(*v));
            }
            writeln!(out, "{}", cells.join(","))?;
        }
        Ok(())
    })
    .map_err(|e| CliError::new(format!("{}: {e}", a.out.display())))?;
    println!(
        "# rigd calibrate design: {} factors, alpha {}, {} centre points, seed {}: {} runs",
        factors.len(),
        a.alpha,
        a.centre_points,
        a.seed,
        d.runs.len()
    );
    for (i, f) in factors.iter().enumerate() {
        let levels: Vec<String> = [-a.alpha, -1.0, 0.0, 1.0, a.alpha]
            .iter()
            .map(|&c| format!("{}: {}", fmt_num(c), fmt_num(f.actual(c))))
            .collect();
        println!("x{} {}  {}", a.first_index + i, f.name, levels.join("  "));
    }
    println!("# wrote {}", a.out.display());
    Ok(())
}
