//! The full quadratic model in coded factors, fitted by least squares through a QR
//! decomposition (nalgebra; never the normal equations), with the diagnostics Design-Expert
//! reports: ANOVA for the model and each term, lack of fit against pure error, R², adjusted and
//! predicted R², residual SD, CV, Shapiro–Wilk of the residuals and internally studentised
//! residuals.

use nalgebra::{DMatrix, DVector};

use super::RsmError;
use crate::normality::{shapiro_wilk, ShapiroWilk};

/// One term of the quadratic model; the indices count the factors from 0.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Term {
    /// The constant.
    Intercept,
    /// x_i.
    Linear(usize),
    /// x_i·x_j, i < j.
    Interaction(usize, usize),
    /// x_i².
    Square(usize),
}

impl Term {
    /// The full quadratic model's terms for `k` factors, in the study's order: intercept,
    /// linear, interactions (x1x2, x1x3, x2x3, …), squares.
    pub fn quadratic(k: usize) -> Vec<Term> {
        let mut t = vec![Term::Intercept];
        t.extend((0..k).map(Term::Linear));
        for i in 0..k {
            for j in i + 1..k {
                t.push(Term::Interaction(i, j));
            }
        }
        t.extend((0..k).map(Term::Square));
        t
    }

    /// The term's value at coded point `x`.
    pub fn eval(&self, x: &[f64]) -> f64 {
        match *self {
            Term::Intercept => 1.0,
            Term::Linear(i) => x[i],
            Term::Interaction(i, j) => x[i] * x[j],
            Term::Square(i) => x[i] * x[i],
        }
    }

    /// The term's name from the factors' labels: `intercept`, `x1`, `x1*x2`, `x1^2`.
    pub fn name(&self, labels: &[String]) -> String {
        match *self {
            Term::Intercept => "intercept".into(),
            Term::Linear(i) => labels[i].clone(),
            Term::Interaction(i, j) => format!("{}*{}", labels[i], labels[j]),
            Term::Square(i) => format!("{}^2", labels[i]),
        }
    }
}

/// One line of an ANOVA table.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AnovaRow {
    /// Sum of squares.
    pub ss: f64,
    /// Degrees of freedom.
    pub df: usize,
    /// Mean square, SS / df.
    pub ms: f64,
    /// F against the residual mean square.
    pub f: f64,
    /// Upper-tail probability of F.
    pub p: f64,
}

/// Sum of squares and degrees of freedom.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SumOfSquares {
    /// Sum of squares.
    pub ss: f64,
    /// Degrees of freedom.
    pub df: usize,
}

/// The lack-of-fit test, or why it cannot be made.
#[derive(Debug, Clone, PartialEq)]
pub enum LackOfFit {
    /// Lack of fit (SS, df, MS, F against pure error, p) and the pure error.
    Tested {
        /// Lack of fit.
        lack_of_fit: AnovaRow,
        /// Pure error from the replicated points.
        pure_error: SumOfSquares,
    },
    /// Not testable: no replicated points, no lack-of-fit degrees of freedom, or no pure
    /// error; the reason in words.
    NotTestable(String),
}

/// A fitted full quadratic model and its diagnostics.
#[derive(Debug, Clone, PartialEq)]
pub struct QuadraticFit {
    /// The factors' labels (e.g. `x1`, `x2`, `x3`), which name the terms.
    pub labels: Vec<String>,
    /// The terms, in [`Term::quadratic`] order.
    pub terms: Vec<Term>,
    /// Their coefficients.
    pub coefficients: Vec<f64>,
    /// The model against the mean (regression SS, p − 1 df).
    pub model: AnovaRow,
    /// Each term but the intercept: its partial ("type III") SS, the increase in residual SS
    /// when it alone is dropped, on 1 df.
    pub term_anova: Vec<AnovaRow>,
    /// Residual SS and df.
    pub residual: SumOfSquares,
    /// Lack of fit against pure error.
    pub lack_of_fit: LackOfFit,
    /// Total SS about the mean.
    pub total_ss: f64,
    /// R² = 1 − SS_res / SS_tot.
    pub r2: f64,
    /// Adjusted R² = 1 − MS_res / (SS_tot / (n − 1)).
    pub adj_r2: f64,
    /// Predicted R² = 1 − PRESS / SS_tot (`None` when a run has leverage 1).
    pub pred_r2: Option<f64>,
    /// PRESS = Σ (e_i / (1 − h_ii))².
    pub press: Option<f64>,
    /// Residual SD, √MS_res.
    pub residual_sd: f64,
    /// Mean of the response.
    pub mean: f64,
    /// CV % = 100 × residual SD / mean (`None` for a zero mean).
    pub cv_percent: Option<f64>,
    /// The Shapiro–Wilk test of the residuals (`None` when the residuals have no spread).
    pub shapiro_wilk: Option<ShapiroWilk>,
    /// Fitted values.
    pub fitted: Vec<f64>,
    /// Residuals, observed − fitted.
    pub residuals: Vec<f64>,
    /// Leverages h_ii.
    pub leverage: Vec<f64>,
    /// Internally studentised residuals e_i / (s √(1 − h_ii)) (`None` at leverage 1).
    pub studentized: Vec<Option<f64>>,
    /// The response's smallest and largest observed value.
    pub observed_range: (f64, f64),
}

impl QuadraticFit {
    /// Number of runs.
    pub fn n(&self) -> usize {
        self.fitted.len()
    }

    /// The model's prediction at coded point `x`.
    pub fn predict(&self, x: &[f64]) -> f64 {
        self.terms
            .iter()
            .zip(&self.coefficients)
            .map(|(t, b)| t.eval(x) * b)
            .sum()
    }

    /// The largest absolute studentised residual.
    pub fn max_abs_studentized(&self) -> Option<f64> {
        self.studentized
            .iter()
            .flatten()
            .map(|v| v.abs())
            .fold(None, |m, v| Some(m.map_or(v, |m: f64| m.max(v))))
    }
}

/// Coded points closer than this in every coordinate are replicates.
const SAME_POINT: f64 = 1e-9;

/// Fit the full quadratic model in the coded factors `x` (one row per run, one column per
/// factor, named by `labels`) to the response `y`.
///
/// Errors: rows of different lengths, a value that is not finite, fewer runs than the model's
/// terms plus one (no residual degrees of freedom), a design in which some term cannot be
/// estimated (singular: named), a response with no spread.
pub fn fit_quadratic(
    labels: &[String],
    x: &[Vec<f64>],
    y: &[f64],
) -> Result<QuadraticFit, RsmError> {
    let k = labels.len();
    let n = y.len();
    if k == 0 {
        return Err(RsmError::BadData("no factors".into()));
    }
    if x.len() != n {
        return Err(RsmError::BadData(format!(
            "{} factor rows for {n} responses",
            x.len()
        )));
    }
    for (r, row) in x.iter().enumerate() {
        if row.len() != k {
            return Err(RsmError::BadData(format!(
                "run {} has {} factor values, expected {k}",
                r + 1,
                row.len()
            )));
        }
        if let Some(v) = row
            .iter()
            .chain(std::iter::once(&y[r]))
            .find(|v| !v.is_finite())
        {
            return Err(RsmError::BadData(format!(
                "run {}: value {v} is not finite",
                r + 1
            )));
        }
    }
    let terms = Term::quadratic(k);
    let p = terms.len();
    if n <= p {
        return Err(RsmError::TooFewRuns { runs: n, terms: p });
    }
    let a = DMatrix::from_fn(n, p, |i, j| terms[j].eval(&x[i]));
    let yv = DVector::from_column_slice(y);
    let qr = a.clone().qr();
    let r = qr.r();
    // a term whose column is (numerically) a combination of the earlier ones
    let scale = (0..p).map(|j| a.column(j).norm()).collect::<Vec<_>>();
    for j in 0..p {
        if r[(j, j)].abs() <= 1e-10 * scale[j].max(1e-300) {
            return Err(RsmError::Singular {
                term: terms[j].name(labels),
            });
        }
    }
    let q = qr.q();
    let qty = q.transpose() * &yv;
    let b = r
        .solve_upper_triangular(&qty)
        .ok_or_else(|| RsmError::Singular {
            term: "the design".into(),
        })?;
    let fitted: Vec<f64> = (a.clone() * &b).iter().copied().collect();
    let residuals: Vec<f64> = y.iter().zip(&fitted).map(|(o, f)| o - f).collect();
    let leverage: Vec<f64> = (0..n).map(|i| q.row(i).norm_squared()).collect();
    let mean = y.iter().sum::<f64>() / n as f64;
    let total_ss: f64 = y.iter().map(|v| (v - mean).powi(2)).sum();
    if total_ss.is_nan() || total_ss <= 0.0 {
        return Err(RsmError::BadData(
            "the response has no spread: nothing to fit".into(),
        ));
    }
    let sse: f64 = residuals.iter().map(|e| e * e).sum();
    let dfe = n - p;
    let mse = sse / dfe as f64;
    if sse.is_nan() || sse <= 1e-12 * total_ss {
        return Err(RsmError::BadData(
            "the model fits the responses exactly: no residual error to test against".into(),
        ));
    }
    let ssm = total_ss - sse;
    let f_sf = |f: f64, d1: usize, d2: usize| -> Result<f64, RsmError> {
        if f.is_finite() {
            crate::f_sf(f, d1 as f64, d2 as f64).map_err(RsmError::from)
        } else {
            Ok(0.0)
        }
    };
    let ratio = |ms: f64| ms / mse;
    let model_ms = ssm / (p - 1) as f64;
    let model_f = ratio(model_ms);
    let model = AnovaRow {
        ss: ssm,
        df: p - 1,
        ms: model_ms,
        f: model_f,
        p: f_sf(model_f, p - 1, dfe)?,
    };
    // partial SS of term j: b_j² / [(AᵀA)⁻¹]_jj, with (AᵀA)⁻¹ = R⁻¹R⁻ᵀ
    let rinv = r.clone().try_inverse().ok_or_else(|| RsmError::Singular {
        term: "the design".into(),
    })?;
    let mut term_anova = Vec::with_capacity(p - 1);
    for j in 1..p {
        let cjj = rinv.row(j).norm_squared();
        let ss = b[j] * b[j] / cjj;
        let f = ratio(ss);
        term_anova.push(AnovaRow {
            ss,
            df: 1,
            ms: ss,
            f,
            p: f_sf(f, 1, dfe)?,
        });
    }
    let lack_of_fit = lack_of_fit(x, y, sse, dfe, &f_sf)?;
    let press = if leverage.iter().all(|h| *h < 1.0 - 1e-9) {
        Some(
            residuals
                .iter()
                .zip(&leverage)
                .map(|(e, h)| (e / (1.0 - h)).powi(2))
                .sum::<f64>(),
        )
    } else {
        None
    };
    let s = mse.sqrt();
    let studentized = residuals
        .iter()
        .zip(&leverage)
        .map(|(e, h)| {
            let d = s * (1.0 - h).max(0.0).sqrt();
            (d > 0.0 && h < &(1.0 - 1e-9)).then(|| e / d)
        })
        .collect();
    let shapiro = shapiro_wilk(&residuals).ok();
    let observed_range = y
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &v| {
            (lo.min(v), hi.max(v))
        });
    Ok(QuadraticFit {
        labels: labels.to_vec(),
        terms,
        coefficients: b.iter().copied().collect(),
        model,
        term_anova,
        residual: SumOfSquares { ss: sse, df: dfe },
        lack_of_fit,
        total_ss,
        r2: 1.0 - sse / total_ss,
        adj_r2: 1.0 - mse / (total_ss / (n - 1) as f64),
        pred_r2: press.map(|p| 1.0 - p / total_ss),
        press,
        residual_sd: s,
        mean,
        cv_percent: (mean != 0.0).then(|| 100.0 * s / mean.abs()),
        shapiro_wilk: shapiro,
        fitted,
        residuals,
        leverage,
        studentized,
        observed_range,
    })
}

/// Pure error from the groups of replicated coded points, lack of fit the rest of the
/// residual.
fn lack_of_fit(
    x: &[Vec<f64>],
    y: &[f64],
    sse: f64,
    dfe: usize,
    f_sf: &dyn Fn(f64, usize, usize) -> Result<f64, RsmError>,
) -> Result<LackOfFit, RsmError> {
    let mut groups: Vec<(Vec<f64>, Vec<f64>)> = Vec::new();
    for (row, &v) in x.iter().zip(y) {
        match groups
            .iter_mut()
            .find(|(p, _)| p.iter().zip(row).all(|(a, b)| (a - b).abs() <= SAME_POINT))
        {
            Some((_, vals)) => vals.push(v),
            None => groups.push((row.clone(), vec![v])),
        }
    }
    let df_pe: usize = groups.iter().map(|(_, v)| v.len() - 1).sum();
    if df_pe == 0 {
        return Ok(LackOfFit::NotTestable(
            "no replicated points, so no pure error".into(),
        ));
    }
    let ss_pe: f64 = groups
        .iter()
        .map(|(_, v)| {
            let m = v.iter().sum::<f64>() / v.len() as f64;
            v.iter().map(|a| (a - m).powi(2)).sum::<f64>()
        })
        .sum();
    let pure_error = SumOfSquares {
        ss: ss_pe,
        df: df_pe,
    };
    if dfe <= df_pe {
        return Ok(LackOfFit::NotTestable(format!(
            "no lack-of-fit degrees of freedom ({dfe} residual, {df_pe} pure error)"
        )));
    }
    if ss_pe.is_nan() || ss_pe <= 0.0 {
        return Ok(LackOfFit::NotTestable(
            "the replicated points agree exactly: pure error is zero".into(),
        ));
    }
    let df_lof = dfe - df_pe;
    let ss_lof = (sse - ss_pe).max(0.0);
    let ms = ss_lof / df_lof as f64;
    let f = ms / (ss_pe / df_pe as f64);
    Ok(LackOfFit::Tested {
        lack_of_fit: AnovaRow {
            ss: ss_lof,
            df: df_lof,
            ms,
            f,
            p: f_sf(f, df_lof, df_pe)?,
        },
        pure_error,
    })
}
