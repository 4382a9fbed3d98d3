//! `rigd calibrate check`: the virtual tests at a calibrated `[twin]` against the physical
//! targets, as the study's Table 10 (a consistency check: the targets are those the calibration
//! aimed at). Each test runs at the study's size with `--seeds` independent pours (or plate
//! generations) in parallel; the report gives each, their mean, the relative difference from the
//! target and whether it lies within the study's own consistency (1.71 % and 3.98 %).

use std::path::PathBuf;

use rayon::prelude::*;
use sim_twin::calibration::VirtualTest;

use super::{base_twin, pool, test_spec, CliError, SizeArg, TestArg};

/// Arguments of `rigd calibrate check`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Rig TOML with the calibrated `[twin]` (default: rig-config's default `[twin]`).
    #[arg(long)]
    pub rig_config: Option<PathBuf>,
    /// Which tests (default both).
    #[arg(long, value_enum, value_delimiter = ',')]
    pub tests: Vec<TestArg>,
    /// Independent pours (generations) per test.
    #[arg(long, default_value_t = 3)]
    pub seeds: usize,
    /// The first seed (default: each test's own, 3 for the pile, 5 for the plate); then the
    /// next ones.
    #[arg(long)]
    pub first_seed: Option<u64>,
    /// The tests' size.
    #[arg(long, value_enum, default_value_t = SizeArg::Study)]
    pub size: SizeArg,
    /// Simulations at once.
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
    /// Targets instead of the study's physical 33.23° and 15.32°, one per test.
    #[arg(long, value_delimiter = ',')]
    pub targets: Vec<f64>,
}

/// Run `rigd calibrate check`.
pub fn run(a: Args) -> Result<(), CliError> {
    let twin = base_twin(a.rig_config.as_deref())?;
    let tests: Vec<VirtualTest> = if a.tests.is_empty() {
        VirtualTest::ALL.to_vec()
    } else {
        a.tests.iter().map(|t| VirtualTest::from(*t)).collect()
    };
    if !a.targets.is_empty() && a.targets.len() != tests.len() {
        return Err(CliError::new(format!(
            "--targets: {} values for {} tests",
            a.targets.len(),
            tests.len()
        )));
    }
    if a.seeds == 0 {
        return Err(CliError::new("--seeds must be at least 1"));
    }
    let jobs: Vec<(usize, u64)> = (0..tests.len())
        .flat_map(|t| (1..=a.seeds as u64).map(move |s| (t, s)))
        .collect();
    let specs: Vec<_> = jobs
        .iter()
        .map(|&(t, s)| {
            let spec = test_spec(tests[t], a.size, &twin);
            let seed = a.first_seed.unwrap_or(spec.seed()).wrapping_add(s - 1);
            spec.with_seed(seed)
        })
        .collect();
    println!(
        "# rigd calibrate check: {}, size {}, {} seed(s) per test, {} thread(s)",
        a.rig_config
            .as_ref()
            .map_or("the default [twin]".to_string(), |p| p
                .display()
                .to_string()),
        a.size.name(),
        a.seeds,
        a.threads
    );
    let bar = indicatif::ProgressBar::new(specs.len() as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{bar:40} {pos}/{len} simulations | elapsed {elapsed_precise} | ETA {eta_precise}",
        )
        .map_err(|e| CliError::new(format!("progress bar: {e}")))?,
    );
    let results: Vec<Result<f64, String>> = pool(a.threads)?.install(|| {
        specs
            .par_iter()
            .map(|s| {
                let r = s.run().map_err(|e| e.to_string());
                bar.inc(1);
                r
            })
            .collect()
    });
    bar.finish_and_clear();
    for (t, test) in tests.iter().enumerate() {
        let target = a
            .targets
            .get(t)
            .copied()
            .unwrap_or_else(|| test.physical_target_deg());
        let mut values = Vec::new();
        for (k, (job, r)) in jobs.iter().zip(&results).enumerate() {
            if job.0 != t {
                continue;
            }
            match r {
                Ok(v) => {
                    println!(
                        "{} seed {}: {}={v:.3}",
                        test.name(),
                        specs[k].seed(),
                        test.response()
                    );
                    values.push(*v);
                }
                Err(e) => {
                    return Err(CliError::new(format!(
                        "{} seed {}: {e}",
                        test.name(),
                        specs[k].seed()
                    )))
                }
            }
        }
        let mean = values.iter().sum::<f64>() / values.len() as f64;
        let sd = if values.len() > 1 {
            (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (values.len() - 1) as f64)
                .sqrt()
        } else {
            0.0
        };
        let rel = 100.0 * (mean - target) / target;
        let allowed = test.study_consistency_percent();
        println!(
            "{}: simulated {mean:.2} (SD {sd:.2}, {} seed(s)), target {target:.2}, relative difference {rel:+.2} % ({} the study's {allowed:.2} %)",
            test.response(),
            values.len(),
            if rel.abs() <= allowed { "within" } else { "outside" }
        );
    }
    Ok(())
}
