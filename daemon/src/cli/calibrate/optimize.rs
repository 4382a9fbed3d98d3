//! `rigd calibrate optimize`: Derringer–Suich desirability (target-is-best) of one or more
//! fits over the design region, several starts (`rig_stats::rsm::maximise_desirability`). Fits
//! that share no factor (the same `x<i>_<name>` column) are optimised each over its own
//! factors; fits that share one, together, by their combined desirability. A target outside
//! what the fitted surface reaches in the region is refused with the nearest reachable value.
//! `--out` writes the calibrated values as a rig-config `[twin]` fragment.

use std::io::Write;
use std::path::PathBuf;

use rig_config::twin::TwinConfig;
use rig_stats::rsm::optimize::{maximise_desirability, surface_range, Surface, TargetGoal};

use super::fit::{load_model, Model};
use super::table::fmt_num;
use super::{base_twin, CliError};

/// Arguments of `rigd calibrate optimize`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// A fit (`rigd calibrate fit --json`) or a results file; repeat with one `--target` each.
    #[arg(long, required = true)]
    pub fit: Vec<PathBuf>,
    /// The target of each `--fit`, in its order (e.g. 33.23 for the repose angle).
    #[arg(long, required = true)]
    pub target: Vec<f64>,
    /// The region: the cube of the coded ±1 levels, or out to the axial points (±α).
    #[arg(long, value_enum, default_value_t = Bounds::Cube)]
    pub bounds: Bounds,
    /// Starts of the search (the region's centre and points drawn from the seed).
    #[arg(long, default_value_t = 24)]
    pub starts: usize,
    /// Seed of the start points.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Rig TOML whose `[twin]` the written fragment is checked against (default: the default).
    #[arg(long)]
    pub rig_config: Option<PathBuf>,
    /// Write the calibrated values as a `[twin]` fragment (a rig file for `--rig-config`).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// The search region.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Bounds {
    /// Coded −1 to +1 on every factor.
    Cube,
    /// Coded −α to +α (each factor's largest coded value in its design).
    Axial,
}

/// The optimum of one group of fits.
#[derive(Debug, Clone, PartialEq)]
pub struct GroupOptimum {
    /// The factors' columns, coded values and actual values (where known).
    pub factors: Vec<(String, String, f64, Option<f64>)>,
    /// Each fit's response name, prediction and desirability.
    pub responses: Vec<(String, f64, f64)>,
    /// The combined desirability.
    pub desirability: f64,
}

/// Run `rigd calibrate optimize`.
pub fn run(a: Args) -> Result<(), CliError> {
    if a.fit.len() != a.target.len() {
        return Err(CliError::new(format!(
            "{} --fit but {} --target: give one target per fit",
            a.fit.len(),
            a.target.len()
        )));
    }
    if let Some(t) = a.target.iter().find(|t| !t.is_finite()) {
        return Err(CliError::new(format!("--target {t}: not a finite number")));
    }
    if a.starts == 0 {
        return Err(CliError::new("--starts must be at least 1"));
    }
    let models: Vec<Model> = a
        .fit
        .iter()
        .map(|p| load_model(p, None))
        .collect::<Result<_, _>>()?;
    let results = optimise(&models, &a.target, a.bounds, a.starts, a.seed)?;
    println!(
        "# rigd calibrate optimize: desirability (Derringer-Suich, target-is-best, limits the surface's range in the region), {} region, {} starts",
        match a.bounds {
            Bounds::Cube => "cube (coded -1..1)",
            Bounds::Axial => "axial (coded -alpha..alpha)",
        },
        a.starts
    );
    for g in &results {
        for (column, name, coded, actual) in &g.factors {
            let actual =
                actual.map_or(String::new(), |v| format!(" {name}={}", fmt_num(round6(v))));
            println!("coded {column}={coded:.4}{actual}");
        }
        for (resp, y, d) in &g.responses {
            println!("predicted {resp}={y:.4} desirability={d:.4}");
        }
        println!("desirability={:.4}", g.desirability);
    }
    if let Some(out) = &a.out {
        let base = base_twin(a.rig_config.as_deref())?;
        let mut cfg = base;
        let mut keys: Vec<String> = Vec::new();
        let mut columns: Vec<&str> = Vec::new();
        for g in &results {
            for (column, name, _, actual) in &g.factors {
                if let Some(k) = keys.iter().position(|k| k == name) {
                    return Err(CliError::new(format!(
                        "--out: {name} is factor {} of one fit and {column} of another, optimised apart: name it by one column in both designs to optimise it together",
                        columns[k]
                    )));
                }
                let v = actual.ok_or_else(|| {
                    CliError::new(format!(
                        "--out: factor {column} has no actual values in its fit: cannot write [twin]"
                    ))
                })?;
                cfg.set(name, round6(v))
                    .map_err(|e| CliError::new(format!("--out: factor {column}: {e}")))?;
                keys.push(name.clone());
                columns.push(column);
            }
        }
        cfg.check()
            .map_err(|e| CliError::new(format!("--out: the optimum is not a valid [twin]: {e}")))?;
        let mut comment = String::from("rigd calibrate optimize: the calibrated contacts\n");
        for (m, t) in models.iter().zip(&a.target) {
            comment.push_str(&format!("fit {} ({}), target {t}\n", m.source, m.response));
        }
        for g in &results {
            for (resp, y, _) in &g.responses {
                comment.push_str(&format!("predicted {resp} = {y:.3}\n"));
            }
        }
        let key_refs: Vec<&str> = keys.iter().map(String::as_str).collect();
        let text = cfg
            .toml_fragment(&key_refs, comment.trim_end())
            .map_err(CliError::new)?;
        // what is written must read back as the same [twin]
        let back =
            TwinConfig::from_toml_str(&text, &out.display().to_string()).map_err(CliError::new)?;
        for k in &keys {
            if back.get(k).ok() != cfg.get(k).ok() {
                return Err(CliError::new(format!(
                    "--out: {k} does not read back (internal error)"
                )));
            }
        }
        crate::capture::write_atomically(out, |w| w.write_all(text.as_bytes()))
            .map_err(|e| CliError::new(format!("{}: {e}", out.display())))?;
        println!("# wrote {}", out.display());
    }
    Ok(())
}

/// A fit's surface over a group's coordinates.
type OwnedSurface<'a> = Box<dyn Fn(&[f64]) -> f64 + 'a>;

/// Six decimals: what a `[twin]` fragment keeps.
fn round6(v: f64) -> f64 {
    (v * 1e6).round() / 1e6
}

/// Two fits' (coded, actual) levels of a factor agree: the same coded values at the same
/// settings (to the six decimals of a `[twin]` fragment); a fit without actual values agrees with
/// any.
fn same_levels(a: &[(f64, f64)], b: &[(f64, f64)]) -> bool {
    if a.is_empty() || b.is_empty() {
        return true;
    }
    a.len() == b.len()
        && a.iter()
            .zip(b)
            .all(|(p, q)| (p.0 - q.0).abs() <= 1e-9 && (p.1 - q.1).abs() <= 1e-6)
}

/// Optimise `models` to `targets`: groups of fits linked by shared factor columns.
pub fn optimise(
    models: &[Model],
    targets: &[f64],
    bounds: Bounds,
    starts: usize,
    seed: u64,
) -> Result<Vec<GroupOptimum>, CliError> {
    // groups: union of fits that share a factor column
    let mut group: Vec<usize> = (0..models.len()).collect();
    fn root(g: &mut [usize], i: usize) -> usize {
        let mut r = i;
        while g[r] != r {
            r = g[r];
        }
        g[i] = r;
        r
    }
    for i in 0..models.len() {
        for j in i + 1..models.len() {
            let shared = models[i]
                .factors
                .iter()
                .any(|f| models[j].factors.iter().any(|h| h.column == f.column));
            if shared {
                let (ri, rj) = (root(&mut group, i), root(&mut group, j));
                group[rj] = ri;
            }
        }
    }
    let mut out = Vec::new();
    let mut seen: Vec<usize> = Vec::new();
    for i in 0..models.len() {
        let r = root(&mut group, i);
        if seen.contains(&r) {
            continue;
        }
        seen.push(r);
        let members: Vec<usize> = (0..models.len())
            .filter(|&j| root(&mut group, j) == r)
            .collect();
        // the group's factors: the union of its fits' columns, in order of appearance
        let mut cols: Vec<(String, String, f64, usize, usize)> = Vec::new(); // column, name, α, model, index
        for &m in &members {
            for (k, f) in models[m].factors.iter().enumerate() {
                match cols.iter().find(|c| c.0 == f.column) {
                    None => cols.push((f.column.clone(), f.name.clone(), f.alpha, m, k)),
                    // one coded value must be one setting in every fit that shares the column
                    Some(c) if !same_levels(&models[c.3].factors[c.4].levels, &f.levels) => {
                        return Err(CliError::new(format!(
                            "factor {}: {} and {} code it with different levels, so a coded optimum has no one setting: fit them over one design",
                            f.column, models[c.3].source, models[m].source
                        )));
                    }
                    Some(_) => {}
                }
            }
        }
        let b: Vec<(f64, f64)> = cols
            .iter()
            .map(|c| match bounds {
                Bounds::Cube => (-1.0, 1.0),
                Bounds::Axial => (-c.2.max(1.0), c.2.max(1.0)),
            })
            .collect();
        // each fit reads its own coordinates of the group's point
        let maps: Vec<Vec<usize>> = members
            .iter()
            .map(|&m| {
                models[m]
                    .factors
                    .iter()
                    .map(|f| cols.iter().position(|c| c.0 == f.column).unwrap_or(0))
                    .collect()
            })
            .collect();
        let surfaces: Vec<OwnedSurface<'_>> = members
            .iter()
            .zip(&maps)
            .map(|(&m, map)| {
                let model = &models[m];
                Box::new(move |x: &[f64]| {
                    let own: Vec<f64> = map.iter().map(|&i| x[i]).collect();
                    model.predict(&own)
                }) as OwnedSurface<'_>
            })
            .collect();
        let mut goals = Vec::new();
        for (s, &m) in surfaces.iter().zip(&members) {
            let range = surface_range(s.as_ref(), &b, starts, seed);
            let t = targets[m];
            let (lo, hi) = (range.min.1, range.max.1);
            if t < lo || t > hi {
                let nearest = if t < lo { lo } else { hi };
                return Err(CliError::new(format!(
                    "--target {t} for {} ({}): outside what the fitted surface reaches in the {} region, {lo:.3} to {hi:.3}: the nearest reachable value is {nearest:.3}",
                    models[m].source,
                    models[m].response,
                    match bounds {
                        Bounds::Cube => "cube",
                        Bounds::Axial => "axial",
                    }
                )));
            }
            goals.push(TargetGoal {
                low: lo,
                target: t,
                high: hi,
            });
        }
        let refs: Vec<Surface> = surfaces.iter().map(|s| s.as_ref()).collect();
        let o = maximise_desirability(&refs, &goals, &b, starts, seed);
        let factors = cols
            .iter()
            .zip(&o.x)
            .map(|(c, &x)| {
                let actual = models[c.3].levels(c.4).actual(x);
                (c.0.clone(), c.1.clone(), x, actual)
            })
            .collect();
        let responses = members
            .iter()
            .zip(o.responses.iter().zip(&o.desirabilities))
            .map(|(&m, (y, d))| (models[m].response.clone(), *y, *d))
            .collect();
        out.push(GroupOptimum {
            factors,
            responses,
            desirability: o.desirability,
        });
    }
    Ok(out)
}
