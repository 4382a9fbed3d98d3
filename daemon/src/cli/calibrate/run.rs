//! `rigd calibrate run`: the virtual test at every point of a design, several points in
//! parallel. The results file is the design with the response column; after each point it is
//! rewritten atomically with every finished run, so a killed run loses at most the points in
//! flight, and a rerun skips the finished ones (and refuses a results file of another design).
//! Each result is also cached under a key made of the engine's revision and the whole test
//! set-up with its parameters and seed (`sim_twin::calibration::TestSpec::cache_key`), so a
//! point simulated before, in this or any design, is not simulated again.
//!
//! Run `r` of a design uses the seed `--seed + r`: the centre replicates are independent pours.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use rayon::prelude::*;
use rig_config::twin::TwinConfig;
use sim_twin::calibration::{TestSpec, VirtualTest};

use super::table::{fmt_num, read_table, Response, Row, Table};
use super::{base_twin, pool, test_spec, CliError, SizeArg, TestArg};

/// Arguments of `rigd calibrate run`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The design (from `rigd calibrate design`).
    pub design: PathBuf,
    /// Which virtual test.
    #[arg(long, value_enum)]
    pub test: TestArg,
    /// Rig TOML whose `[twin]` gives every key the design does not vary.
    #[arg(long)]
    pub rig_config: Option<PathBuf>,
    /// Points simulated at once (each on one thread).
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
    /// The tests' size.
    #[arg(long, value_enum, default_value_t = SizeArg::Study)]
    pub size: SizeArg,
    /// Base seed: run r pours (or generates) with seed + r.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Cache folder (default: $XDG_CACHE_HOME/rigd/calibrate, else ~/.cache/rigd/calibrate).
    #[arg(long)]
    pub cache: Option<PathBuf>,
    /// Neither read nor write the cache.
    #[arg(long)]
    pub no_cache: bool,
    /// The results file (created, or continued).
    #[arg(long)]
    pub out: PathBuf,
}

/// One design point to simulate.
struct Point {
    row: Row,
    spec: TestSpec,
}

/// Run `rigd calibrate run`.
pub fn run(a: Args) -> Result<(), CliError> {
    let test = VirtualTest::from(a.test);
    let design = read_table(&a.design, Response::Optional(None))?;
    if let Some(col) = &design.response {
        return Err(CliError::new(format!(
            "{}: column {col:?} is neither `run` nor a factor: give the design, not a results file",
            design.path
        )));
    }
    let base = base_twin(a.rig_config.as_deref())?;
    // every factor must be a [twin] key with actual values; every run a valid [twin]
    for f in &design.factors {
        base.get(&f.name)
            .map_err(|e| CliError::new(format!("{}: column {}: {e}", design.path, f.column)))?;
    }
    let mut points = Vec::with_capacity(design.rows.len());
    for row in &design.rows {
        let mut cfg = base;
        for (f, v) in design.factors.iter().zip(&row.actual) {
            let v = v.ok_or_else(|| {
                CliError::new(format!(
                    "{}: no actual column {:?} for factor {}: the run needs actual values",
                    design.path, f.name, f.column
                ))
            })?;
            cfg.set(&f.name, v).map_err(CliError::new)?;
        }
        cfg.check().map_err(|e| {
            CliError::new(format!(
                "{}:{} (run {}): {e}",
                design.path, row.line, row.run
            ))
        })?;
        let spec = test_spec(test, a.size, &cfg).with_seed(a.seed.wrapping_add(row.run as u64));
        points.push(Point {
            row: row.clone(),
            spec,
        });
    }
    // the results so far
    let mut done: Vec<(Row, f64)> = Vec::new();
    if a.out.exists() {
        let prior = read_table(&a.out, Response::Optional(Some(test.response())))
            .map_err(|e| CliError::new(format!("{e} (the results of --test {})", test.name())))?;
        check_same_design(&design, &prior)?;
        for r in prior.rows {
            if let Some(v) = r.response {
                done.push((r, v));
            }
        }
    }
    let cache = if a.no_cache {
        None
    } else {
        Some(match &a.cache {
            Some(d) => d.clone(),
            None => default_cache_dir()?,
        })
    };
    if let Some(dir) = &cache {
        std::fs::create_dir_all(dir)
            .map_err(|e| CliError::new(format!("cache {}: {e}", dir.display())))?;
    }
    let pending: Vec<&Point> = points
        .iter()
        .filter(|p| !done.iter().any(|(r, _)| r.run == p.row.run))
        .collect();
    println!(
        "# rigd calibrate run: {} ({} runs, {} done, {} to run), test {}, size {}, {} thread(s), engine {}",
        design.path,
        points.len(),
        done.len(),
        pending.len(),
        test.name(),
        a.size.name(),
        a.threads,
        sim_twin::calibration::ENGINE_REVISION
    );
    let header = results_header(&design, test);
    let state = Mutex::new(done);
    // write the file at once, so that a fresh run leaves a (header-only) results file
    write_results(&a.out, &header, &design, &state.lock().map_err(poisoned)?)?;
    let bar = indicatif::ProgressBar::new(pending.len() as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{bar:40} {pos}/{len} points | elapsed {elapsed_precise} | ETA {eta_precise} {msg}",
        )
        .map_err(|e| CliError::new(format!("progress bar: {e}")))?,
    );
    let failures: Mutex<Vec<String>> = Mutex::new(Vec::new());
    let workers = pool(a.threads)?;
    workers.install(|| {
        pending.par_iter().for_each(|p| {
            let t0 = std::time::Instant::now();
            let key = p.spec.cache_key();
            let cached = cache.as_deref().and_then(|d| cache_read(d, &key));
            let result = match cached {
                Some(v) => Ok((v, true)),
                None => p.spec.run().map(|v| (v, false)),
            };
            match result {
                Ok((v, was_cached)) => {
                    if let (Some(d), false) = (&cache, was_cached) {
                        if let Err(e) = cache_write(d, &key, v) {
                            say(&bar, format!("# cache not written: {e}"));
                        }
                    }
                    let mut s = match state.lock() {
                        Ok(s) => s,
                        Err(e) => e.into_inner(),
                    };
                    s.push((p.row.clone(), v));
                    if let Err(e) = write_results(&a.out, &header, &design, &s) {
                        push(&failures, format!("run {}: {e}", p.row.run));
                    }
                    say(
                        &bar,
                        format!(
                            "run {:>3}: {}={:.3}{}",
                            p.row.run,
                            test.response(),
                            v,
                            if was_cached {
                                " (cached)".to_string()
                            } else {
                                format!(" ({:.0} s)", t0.elapsed().as_secs_f64())
                            }
                        ),
                    );
                }
                Err(e) => push(&failures, format!("run {}: {e}", p.row.run)),
            }
            bar.inc(1);
        })
    });
    bar.finish_and_clear();
    let failures = failures.into_inner().unwrap_or_else(|e| e.into_inner());
    let n_done = state.lock().map_err(poisoned)?.len();
    println!(
        "# {} of {} runs in {}",
        n_done,
        points.len(),
        a.out.display()
    );
    if let Some(first) = failures.first() {
        return Err(CliError::new(format!(
            "{} point(s) failed, first {first}; the others are in {} (rerun to retry)",
            failures.len(),
            a.out.display()
        )));
    }
    Ok(())
}

/// A line above the progress bar, or on stdout when the bar is hidden (no terminal: a log).
pub fn say(bar: &indicatif::ProgressBar, line: String) {
    if bar.is_hidden() {
        println!("{line}");
    } else {
        bar.println(line);
    }
}

fn push(v: &Mutex<Vec<String>>, s: String) {
    match v.lock() {
        Ok(mut g) => g.push(s),
        Err(e) => e.into_inner().push(s),
    }
}

fn poisoned<T>(_: std::sync::PoisonError<T>) -> CliError {
    CliError::new("internal error: a worker panicked")
}

fn results_header(design: &Table, test: VirtualTest) -> Vec<String> {
    let mut h = design.headers.clone();
    h.push(test.response().to_string());
    h
}

/// The finished runs in run order, as the design's columns plus the response.
fn write_results(
    path: &Path,
    header: &[String],
    design: &Table,
    done: &[(Row, f64)],
) -> Result<(), CliError> {
    let mut rows: Vec<&(Row, f64)> = done.iter().collect();
    rows.sort_by_key(|(r, _)| r.run);
    crate::capture::write_atomically(path, |out| {
        writeln!(out, "{}", header.join(","))?;
        for (r, v) in rows {
            let mut cells = vec![String::new(); header.len()];
            for (i, h) in header.iter().enumerate() {
                if h == "run" {
                    cells[i] = r.run.to_string();
                }
                for (k, f) in design.factors.iter().enumerate() {
                    if h == &f.column {
                        cells[i] = fmt_num(r.coded[k]);
                    } else if h == &f.name {
                        cells[i] = r.actual[k].map(fmt_num).unwrap_or_default();
                    }
                }
            }
            if let Some(last) = cells.last_mut() {
                *last = format!("{v:.4}");
            }
            writeln!(out, "{}", cells.join(","))?;
        }
        Ok(())
    })
    .map_err(|e| CliError::new(format!("{}: {e}", path.display())))
}

/// A results file must have the design's columns and, for each of its runs, the design's
/// settings.
fn check_same_design(design: &Table, prior: &Table) -> Result<(), CliError> {
    let mut expect = design.headers.clone();
    if let Some(r) = &prior.response {
        expect.push(r.clone());
    }
    if prior.headers != expect {
        return Err(CliError::new(format!(
            "{}: columns {} are not {}'s plus the response: a results file from another design",
            prior.path,
            prior.headers.join(","),
            design.path
        )));
    }
    for r in &prior.rows {
        let d = design.rows.iter().find(|d| d.run == r.run).ok_or_else(|| {
            CliError::new(format!(
                "{}:{}: run {} is not in {}: a results file from another design",
                prior.path, r.line, r.run, design.path
            ))
        })?;
        for (k, f) in design.factors.iter().enumerate() {
            let same = |a: f64, b: f64| (a - b).abs() <= 1e-9 * a.abs().max(b.abs()).max(1.0);
            let actual_same = match (r.actual[k], d.actual[k]) {
                (Some(x), Some(y)) => same(x, y),
                (None, None) => true,
                _ => false,
            };
            if !same(r.coded[k], d.coded[k]) || !actual_same {
                return Err(CliError::new(format!(
                    "{}:{}: run {} has {} = {} where {} has {}: a results file from another design",
                    prior.path,
                    r.line,
                    r.run,
                    f.column,
                    fmt_num(r.coded[k]),
                    design.path,
                    fmt_num(d.coded[k])
                )));
            }
        }
    }
    Ok(())
}

fn default_cache_dir() -> Result<PathBuf, CliError> {
    if let Some(x) = std::env::var_os("XDG_CACHE_HOME").filter(|v| !v.is_empty()) {
        return Ok(PathBuf::from(x).join("rigd/calibrate"));
    }
    match std::env::var_os("HOME").filter(|v| !v.is_empty()) {
        Some(h) => Ok(PathBuf::from(h).join(".cache/rigd/calibrate")),
        None => Err(CliError::new(
            "no cache folder: set XDG_CACHE_HOME or HOME, or give --cache DIR or --no-cache",
        )),
    }
}

/// FNV-1a, 64 bits: the cache file's name (the key itself is stored in the file and compared).
fn fnv1a(text: &str) -> u64 {
    text.bytes().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

fn cache_path(dir: &Path, key: &str) -> PathBuf {
    dir.join(format!("{:016x}.json", fnv1a(key)))
}

fn cache_read(dir: &Path, key: &str) -> Option<f64> {
    let text = std::fs::read_to_string(cache_path(dir, key)).ok()?;
    let v: serde_json::Value = serde_json::from_str(&text).ok()?;
    (v.get("key")?.as_str()? == key)
        .then(|| v.get("response")?.as_f64())
        .flatten()
        .filter(|x| x.is_finite())
}

fn cache_write(dir: &Path, key: &str, response: f64) -> Result<(), CliError> {
    let path = cache_path(dir, key);
    let body = serde_json::json!({ "key": key, "response": response });
    crate::capture::write_atomically(&path, |out| writeln!(out, "{body}"))
        .map_err(|e| CliError::new(format!("{}: {e}", path.display())))
}

/// The `[twin]` of one design row (for tests and `check`).
pub fn twin_of_row(base: &TwinConfig, design: &Table, row: &Row) -> Result<TwinConfig, CliError> {
    let mut cfg = *base;
    for (f, v) in design.factors.iter().zip(&row.actual) {
        if let Some(v) = v {
            cfg.set(&f.name, *v).map_err(CliError::new)?;
        }
    }
    Ok(cfg)
}
