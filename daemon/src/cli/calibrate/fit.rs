//! `rigd calibrate fit` and `rigd calibrate predict`: the full quadratic model of a results file
//! (`rig_stats::rsm::fit_quadratic`) printed like the study's Equations (8)–(9) and Tables 7–8,
//! or as JSON ([`FitFile`]), which `predict` and `optimize` read back.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use rig_stats::rsm::{fit_quadratic, AnovaRow, LackOfFit, QuadraticFit, Term};
use serde::{Deserialize, Serialize};

use super::table::{fmt_num, read_table, Levels, Response};
use super::{key_number, CliError};

/// Arguments of `rigd calibrate fit`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The results file (a design with its response column).
    pub results: PathBuf,
    /// The response column (default: the last column that is not `run` or a factor).
    #[arg(long)]
    pub response: Option<String>,
    /// Print the fit as JSON (the file `predict` and `optimize` read).
    #[arg(long)]
    pub json: bool,
}

/// Arguments of `rigd calibrate predict`.
#[derive(Debug, clap::Args)]
pub struct PredictArgs {
    /// A fit (`rigd calibrate fit --json` output) or a results file (fitted first).
    pub fit: PathBuf,
    /// The point: `x1=0.66,x2=0.356,...` (coded, by label) or `NAME=VALUE` (actual, by factor
    /// name); every factor once.
    #[arg(long, value_delimiter = ',', required = true)]
    pub at: Vec<String>,
    /// The response column of a results file.
    #[arg(long)]
    pub response: Option<String>,
}

/// ANOVA line in the JSON.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AnovaJson {
    /// Sum of squares.
    pub ss: f64,
    /// Degrees of freedom.
    pub df: usize,
    /// Mean square.
    pub ms: f64,
    /// F.
    pub f: f64,
    /// p.
    pub p: f64,
}

impl From<AnovaRow> for AnovaJson {
    fn from(r: AnovaRow) -> Self {
        Self {
            ss: r.ss,
            df: r.df,
            ms: r.ms,
            f: r.f,
            p: r.p,
        }
    }
}

/// Lack of fit in the JSON.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LackOfFitJson {
    /// SS.
    pub ss: f64,
    /// df.
    pub df: usize,
    /// F against pure error.
    pub f: f64,
    /// p.
    pub p: f64,
}

/// SS and df.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SsJson {
    /// SS.
    pub ss: f64,
    /// df.
    pub df: usize,
}

/// A factor of a fit: its label, its columns, its levels (coded ↔ actual).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FactorJson {
    /// `x<i>`.
    pub label: String,
    /// The name (a `[twin]` key in rigd's designs).
    pub name: String,
    /// The coded column, `x<i>_<name>`.
    pub column: String,
    /// (coded, actual) levels, by coded value; empty when the file had no actual column.
    pub levels: Vec<(f64, f64)>,
    /// The largest absolute coded value in the design (the axial distance α).
    pub alpha: f64,
}

/// A fit as `rigd calibrate fit --json` writes it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FitFile {
    /// The results file fitted.
    pub source: String,
    /// The response column.
    pub response: String,
    /// Runs.
    pub n: usize,
    /// The factors, in column order.
    pub factors: Vec<FactorJson>,
    /// Term → coefficient (terms `intercept`, `x1`, `x1*x2`, `x1^2`, …).
    pub coefficients: BTreeMap<String, f64>,
    /// Term → ANOVA line, and `model`.
    pub anova: BTreeMap<String, AnovaJson>,
    /// Residual SS and df.
    pub residual: SsJson,
    /// Lack of fit (null when not testable).
    pub lack_of_fit: Option<LackOfFitJson>,
    /// Pure error (null without replicated points).
    pub pure_error: Option<SsJson>,
    /// Why lack of fit was not tested (absent when it was).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lack_of_fit_note: Option<String>,
    /// R².
    pub r2: f64,
    /// Adjusted R².
    pub adj_r2: f64,
    /// Predicted R² (PRESS; null at leverage 1).
    pub pred_r2: Option<f64>,
    /// Residual SD.
    pub residual_sd: f64,
    /// Response mean.
    pub mean: f64,
    /// CV %.
    pub cv_percent: Option<f64>,
    /// Shapiro–Wilk p of the residuals.
    pub shapiro_wilk_p: Option<f64>,
    /// Largest absolute internally studentised residual.
    pub max_abs_studentized_residual: Option<f64>,
    /// Per run (file order): run, observed, fitted, internally studentised residual.
    pub runs: Vec<RunJson>,
    /// Smallest and largest observed response.
    pub observed_range: (f64, f64),
}

/// One run of a fit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunJson {
    /// Run number.
    pub run: usize,
    /// Observed response.
    pub observed: f64,
    /// Fitted response.
    pub fitted: f64,
    /// Internally studentised residual.
    pub studentized_residual: Option<f64>,
}

/// A fit read back: the model to evaluate and its factors.
#[derive(Debug, Clone, PartialEq)]
pub struct Model {
    /// Where it came from.
    pub source: String,
    /// The response's name.
    pub response: String,
    /// Factors.
    pub factors: Vec<FactorJson>,
    /// Terms and coefficients.
    pub terms: Vec<(Term, f64)>,
    /// Smallest and largest observed response.
    pub observed_range: (f64, f64),
}

impl Model {
    /// The prediction at coded point `x` (one value per factor, in order).
    pub fn predict(&self, x: &[f64]) -> f64 {
        self.terms.iter().map(|(t, b)| t.eval(x) * b).sum()
    }

    /// Factor `i`'s levels as a map.
    pub fn levels(&self, i: usize) -> Levels {
        Levels {
            points: self.factors[i].levels.clone(),
        }
    }
}

/// Fit a results file.
pub fn fit_file(path: &Path, response: Option<&str>) -> Result<(FitFile, QuadraticFit), CliError> {
    let t = read_table(path, Response::Required(response))?;
    let labels = t.labels();
    let x: Vec<Vec<f64>> = t.rows.iter().map(|r| r.coded.clone()).collect();
    let y: Vec<f64> = t.rows.iter().filter_map(|r| r.response).collect();
    let f =
        fit_quadratic(&labels, &x, &y).map_err(|e| CliError::new(format!("{}: {e}", t.path)))?;
    let mut factors = Vec::new();
    for (i, c) in t.factors.iter().enumerate() {
        factors.push(FactorJson {
            label: c.label.clone(),
            name: c.name.clone(),
            column: c.column.clone(),
            levels: t.levels(i)?.points,
            alpha: t.coded_extent(i),
        });
    }
    let names: Vec<String> = f.terms.iter().map(|t| t.name(&labels)).collect();
    let coefficients = names
        .iter()
        .cloned()
        .zip(f.coefficients.iter().copied())
        .collect();
    let mut anova: BTreeMap<String, AnovaJson> = names[1..]
        .iter()
        .cloned()
        .zip(f.term_anova.iter().map(|r| AnovaJson::from(*r)))
        .collect();
    anova.insert("model".into(), f.model.into());
    let (lack_of_fit, pure_error, note) = match &f.lack_of_fit {
        LackOfFit::Tested {
            lack_of_fit,
            pure_error,
        } => (
            Some(LackOfFitJson {
                ss: lack_of_fit.ss,
                df: lack_of_fit.df,
                f: lack_of_fit.f,
                p: lack_of_fit.p,
            }),
            Some(SsJson {
                ss: pure_error.ss,
                df: pure_error.df,
            }),
            None,
        ),
        LackOfFit::NotTestable(why) => (None, None, Some(why.clone())),
    };
    let file = FitFile {
        source: t.path.clone(),
        response: t.response.clone().unwrap_or_default(),
        n: f.n(),
        factors,
        coefficients,
        anova,
        residual: SsJson {
            ss: f.residual.ss,
            df: f.residual.df,
        },
        lack_of_fit,
        pure_error,
        lack_of_fit_note: note,
        r2: f.r2,
        adj_r2: f.adj_r2,
        pred_r2: f.pred_r2,
        residual_sd: f.residual_sd,
        mean: f.mean,
        cv_percent: f.cv_percent,
        shapiro_wilk_p: f.shapiro_wilk.map(|s| s.p),
        max_abs_studentized_residual: f.max_abs_studentized(),
        runs: t
            .rows
            .iter()
            .zip(&f.fitted)
            .zip(&f.studentized)
            .map(|((r, fit), s)| RunJson {
                run: r.run,
                observed: r.response.unwrap_or(f64::NAN),
                fitted: *fit,
                studentized_residual: *s,
            })
            .collect(),
        observed_range: f.observed_range,
    };
    Ok((file, f))
}

/// Read a model: a fit's JSON, or a results file to fit.
pub fn load_model(path: &Path, response: Option<&str>) -> Result<Model, CliError> {
    let shown = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|e| CliError::new(format!("{shown}: {e}")))?;
    let looks_json = bytes
        .iter()
        .find(|b| !b.is_ascii_whitespace())
        .is_some_and(|b| *b == b'{');
    let file = if looks_json {
        serde_json::from_slice::<FitFile>(&bytes)
            .map_err(|e| CliError::new(format!("{shown}: not a rigd calibrate fit: {e}")))?
    } else {
        fit_file(path, response)?.0
    };
    let labels: Vec<String> = file.factors.iter().map(|f| f.label.clone()).collect();
    let mut terms = Vec::new();
    for t in Term::quadratic(labels.len()) {
        let name = t.name(&labels);
        let b = *file
            .coefficients
            .get(&name)
            .ok_or_else(|| CliError::new(format!("{shown}: no coefficient for term {name}")))?;
        if !b.is_finite() {
            return Err(CliError::new(format!(
                "{shown}: coefficient {name} is not finite"
            )));
        }
        terms.push((t, b));
    }
    Ok(Model {
        source: shown,
        response: file.response,
        factors: file.factors,
        terms,
        observed_range: file.observed_range,
    })
}

/// A point from `--at` items: coded by label or actual by name; every factor once.
pub fn coded_point(model: &Model, items: &[String]) -> Result<Vec<f64>, CliError> {
    let mut x: Vec<Option<f64>> = vec![None; model.factors.len()];
    for item in items {
        let (k, v) = key_number(item, "--at")?;
        let (i, coded) = if let Some(i) = model.factors.iter().position(|f| f.label == k) {
            (i, v)
        } else if let Some(i) = model.factors.iter().position(|f| f.name == k) {
            let c = model.levels(i).coded(v).ok_or_else(|| {
                let l = &model.factors[i].levels;
                match (l.first(), l.last()) {
                    (Some(a), Some(b)) => CliError::new(format!(
                        "--at {item}: {k} = {v} is outside the design's levels, {} to {}",
                        fmt_num(a.1.min(b.1)),
                        fmt_num(a.1.max(b.1))
                    )),
                    _ => CliError::new(format!(
                        "--at {item}: {} has no actual values: give {} (coded)",
                        model.source, model.factors[i].label
                    )),
                }
            })?;
            (i, c)
        } else {
            let known: Vec<String> = model
                .factors
                .iter()
                .map(|f| format!("{} ({})", f.label, f.name))
                .collect();
            return Err(CliError::new(format!(
                "--at {item}: {k} is not a factor of {}: {}",
                model.source,
                known.join(", ")
            )));
        };
        if x[i].is_some() {
            return Err(CliError::new(format!(
                "--at: factor {} given twice",
                model.factors[i].label
            )));
        }
        x[i] = Some(coded);
    }
    x.iter()
        .zip(&model.factors)
        .map(|(v, f)| {
            v.ok_or_else(|| CliError::new(format!("--at: no value for {} ({})", f.label, f.name)))
        })
        .collect()
}

/// Run `rigd calibrate fit`.
pub fn run(a: Args) -> Result<(), CliError> {
    let (file, f) = fit_file(&a.results, a.response.as_deref())?;
    if a.json {
        let text =
            serde_json::to_string_pretty(&file).map_err(|e| CliError::new(format!("JSON: {e}")))?;
        println!("{text}");
        return Ok(());
    }
    let labels = &f.labels;
    println!(
        "# rigd calibrate fit {}: {} runs, response {}, full quadratic model in coded factors",
        file.source, file.n, file.response
    );
    for c in &file.factors {
        println!("# {} = {} (column {})", c.label, c.name, c.column);
    }
    println!("{}", equation(&file.response, &f));
    println!();
    println!(
        "{:<12} {:>14} {:>4} {:>14} {:>10} {:>8}",
        "source", "SS", "df", "MS", "F", "p"
    );
    let line = |name: &str, r: &AnovaRow| {
        println!(
            "{:<12} {:>14.4} {:>4} {:>14.4} {:>10.4} {:>8}",
            name,
            r.ss,
            r.df,
            r.ms,
            r.f,
            fmt_p(r.p)
        )
    };
    line("model", &f.model);
    for (t, r) in f.terms[1..].iter().zip(&f.term_anova) {
        line(&t.name(labels), r);
    }
    println!(
        "{:<12} {:>14.4} {:>4} {:>14.4}",
        "residual",
        f.residual.ss,
        f.residual.df,
        f.residual.ss / f.residual.df as f64
    );
    match &f.lack_of_fit {
        LackOfFit::Tested {
            lack_of_fit,
            pure_error,
        } => {
            line("lack of fit", lack_of_fit);
            println!(
                "{:<12} {:>14.4} {:>4} {:>14.4}",
                "pure error",
                pure_error.ss,
                pure_error.df,
                pure_error.ss / pure_error.df as f64
            );
        }
        LackOfFit::NotTestable(why) => println!("# lack of fit not testable: {why}"),
    }
    println!("{:<12} {:>14.4} {:>4}", "total", f.total_ss, f.n() - 1);
    println!();
    let opt = |v: Option<f64>, d: usize| v.map_or("undefined".to_string(), |v| format!("{v:.d$}"));
    println!("r2={:.4}", f.r2);
    println!("adj_r2={:.4}", f.adj_r2);
    println!("pred_r2={}", opt(f.pred_r2, 4));
    println!("residual_sd={:.4}", f.residual_sd);
    println!("mean={:.4}", f.mean);
    println!("cv_percent={}", opt(f.cv_percent, 2));
    println!("shapiro_wilk_p={}", opt(f.shapiro_wilk.map(|s| s.p), 3));
    println!(
        "max_abs_studentized_residual={}",
        opt(f.max_abs_studentized(), 2)
    );
    Ok(())
}

fn fmt_p(p: f64) -> String {
    if p < 1e-4 {
        "<0.0001".into()
    } else {
        format!("{p:.4}")
    }
}

/// The coded equation, as the study prints it: `Y = 41.378 − 1.456 x1 + … − 2.840 x3^2`.
pub fn equation(response: &str, f: &QuadraticFit) -> String {
    let mut s = format!("{response} = {:.3}", f.coefficients[0]);
    for (t, b) in f.terms.iter().zip(&f.coefficients).skip(1) {
        let sign = if *b < 0.0 { '-' } else { '+' };
        s.push_str(&format!(" {sign} {:.3} {}", b.abs(), t.name(&f.labels)));
    }
    s
}

/// Run `rigd calibrate predict`.
pub fn predict(a: PredictArgs) -> Result<(), CliError> {
    let m = load_model(&a.fit, a.response.as_deref())?;
    let x = coded_point(&m, &a.at)?;
    println!("# rigd calibrate predict: {} ({})", m.source, m.response);
    for (i, (f, c)) in m.factors.iter().zip(&x).enumerate() {
        let actual = m
            .levels(i)
            .actual(*c)
            .map_or(String::new(), |v| format!(" {}={}", f.name, fmt_num(v)));
        let outside = if c.abs() > f.alpha + 1e-9 {
            " (outside the design)"
        } else {
            ""
        };
        println!("{}={:.4}{actual}{outside}", f.label, c);
    }
    println!("{}={:.4}", m.response, m.predict(&x));
    Ok(())
}
