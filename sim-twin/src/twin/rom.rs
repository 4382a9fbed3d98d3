//! The reduced-order model (ROM) of the bench's discharge: the mass the metering wheel has
//! delivered `t` seconds after it started, from the wheel speed `n`, the vibration intensity
//! `Γ = (2πf)²A/g` and the urea's cohesion (its JKR surface energy `γ`), in nanoseconds where a
//! twin prediction takes minutes. rigd compares the balance with it during a run (the arch
//! alarm); the daemon composes it from the study's figures, the twin's predictions and the
//! bench's own runs.
//!
//! # Model
//! ```text
//! m(t) = ṁ · max(0, t − t₀)
//! ṁ    = λ · q₀ · (n / n_ref) · (1 + κ Γ^β) · h(γ)
//! ```
//! - `q₀` ([`Rom::base_rate_g_per_s`]): the rate at the reference wheel speed `n_ref`
//!   ([`Rom::reference_metering_rpm`], 30 r/min) without vibration or cohesion;
//! - `n / n_ref`: a fluted wheel meters by volume, so the rate is proportional to its speed
//!   (assumption: the flutes fill completely at every speed the rig uses);
//! - `1 + κ Γ^β` ([`Rom::vibration_gain`], [`Rom::vibration_exponent`]): what shaking adds;
//! - `h(γ)` ([`Rom::cohesion`]): piecewise linear through its knots `(γ, h)`, `h(0) = 1`, held
//!   at the last knot beyond it;
//! - `t₀` ([`Rom::lag_s`]): the time the first grains take to reach the pan;
//! - `λ` ([`Rom::bench_factor`]): the bench's own level against the model, 1 until bench runs
//!   update it.
//!
//! # Default: the study's Table 14
//! [`Rom::table_14`] is the study's bench (Wu, Gao, Wang, Agronomy 2026, 16, 1728, Table 14):
//! `q₀ = 464.305 g / 30 s` (the mean without vibration), and `κ = k / m₀`, `β` from the power
//! law through its three means, `m̄(Γ) = m₀ + k Γ^β` with `β = ln(102.503/28.130) / ln 24 =
//! 0.4069`, `k = 32.81 g` ([`table_14_curve`]): at 30 r/min and no cohesion the ROM's 30 s mass
//! is each Table 14 mean exactly. The study did not record its wheel speed; 30 r/min is the
//! rig's default (`procedure.metering_speed_rpm`). Its cohesion knots are the study's JKR
//! sensitivity runs read as a rate: the mean particle velocity over 5–18 s fell from 0.0613 to
//! 0.0472, 0.0429 and 0.0397 m/s at γ = 0.05, 0.15 and 0.30 J/m², so `h` = 0.770, 0.700, 0.648
//! there ([`STUDY_JKR_COHESION`]; assumption: the metered rate falls as the bed's mean velocity
//! does). No lag (`t₀ = 0`): Table 14 holds 30 s totals only.
//!
//! # Fitted to the twin
//! [`Rom::fit_twin`] takes the twin's [`Prediction`]s (one scaling) and keeps what a scaled
//! model transfers, its *shape*, not its level (coarse graining and the soft contacts change the
//! absolute rate: docs/dem.md, "Twin"). Each prediction's rate and lag are the straight line
//! through its mass curve after its first third, `m = ṁ (t − t₀)`, its rate normalised to `n_ref`
//! by `n_ref / n`. The reference is the rate without vibration or cohesion (required); the
//! vibration term is the least-squares line of `ln(ṁ/ṁ_ref − 1)` on `ln Γ` over the vibrated
//! predictions without cohesion (one intensity: `κ` alone, `β` kept; none faster than the
//! reference: `κ = 0`); each surface energy's knot is its mean `ṁ / (ṁ_ref (1 + κ Γ^β))`; the lag
//! is the predictions' median `t₀`. `q₀` stays Table 14's: the bench sets the level.
//!
//! # Updated with the bench
//! [`Rom::update`] takes the bench's completed valid runs (their measured excitation, wheel
//! speed, collection time and weighed mass) and sets the level factor to the running mean of
//! each run's mass over the ROM's, shrunk towards 1 by [`Rom::bench_prior_runs`] (3) runs:
//! `λ = (w₀ + Σ mᵢ / m̂ᵢ) / (w₀ + N)`. After ten runs the bench's own level weighs 77 %.

use serde::{Deserialize, Serialize};

use super::run::Prediction;

/// Standard gravity, m/s²: the `g` of `Γ = (2πf)²A/g`.
pub const STANDARD_GRAVITY_M_PER_S2: f64 = 9.80665;

/// Vibration intensity `Γ = (2πf)² A / g` of a vibration at `frequency_hz` with peak
/// displacement `amplitude_mm`: the peak acceleration of `x = A sin 2πft` in units of standard
/// gravity. 0 for zero, negative or non-finite input.
pub fn intensity(frequency_hz: f64, amplitude_mm: f64) -> f64 {
    let w = std::f64::consts::TAU * frequency_hz;
    let gamma = w * w * amplitude_mm * 1e-3 / STANDARD_GRAVITY_M_PER_S2;
    if gamma.is_finite() && frequency_hz > 0.0 && amplitude_mm > 0.0 {
        gamma
    } else {
        0.0
    }
}

/// One of the study's settings with its bench result (Table 14).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Anchor {
    /// Motor speed, r/min (0: no vibration).
    pub speed_rpm: f64,
    /// Peak displacement amplitude, mm.
    pub amplitude_mm: f64,
    /// Mean mass discharged in 30 s over 20 replicates, g.
    pub mean_g: f64,
    /// Sample standard deviation of those 20 masses, g.
    pub sd_g: f64,
}

impl Anchor {
    /// The setting's vibration intensity Γ.
    pub fn intensity(&self) -> f64 {
        intensity(self.speed_rpm / 60.0, self.amplitude_mm)
    }
}

/// The study's three settings and bench results (Table 14), in increasing intensity.
pub const TABLE_14: [Anchor; 3] = [
    Anchor {
        speed_rpm: 0.0,
        amplitude_mm: 0.0,
        mean_g: 464.305,
        sd_g: 19.980,
    },
    Anchor {
        speed_rpm: 1750.0,
        amplitude_mm: 0.2,
        mean_g: 492.435,
        sd_g: 17.630,
    },
    Anchor {
        speed_rpm: 3500.0,
        amplitude_mm: 1.2,
        mean_g: 566.808,
        sd_g: 20.565,
    },
];

/// Replicates per treatment behind [`TABLE_14`].
pub const TABLE_14_REPLICATES: u32 = 20;

/// The collection time of [`TABLE_14`]'s masses, s.
pub const TABLE_14_COLLECT_S: f64 = 30.0;

/// The power law `m̄(Γ) = m₀ + k Γ^β` through [`TABLE_14`]'s three means.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PowerLaw {
    /// `m₀`, g: the mean without vibration.
    pub m0_g: f64,
    /// `k`, g.
    pub k_g: f64,
    /// `β`.
    pub beta: f64,
}

/// `(m₀, k, β)` solved from [`TABLE_14`]: `β = ln(Δ₂/Δ₁) / ln(Γ₂/Γ₁)`, `k = Δ₁ / Γ₁^β`, with
/// `Δᵢ` the vibrated means less `m₀`. Three points, three parameters: no residual.
pub fn table_14_curve() -> PowerLaw {
    let [rest, low, high] = TABLE_14;
    let (d1, d2) = (low.mean_g - rest.mean_g, high.mean_g - rest.mean_g);
    let (g1, g2) = (low.intensity(), high.intensity());
    let beta = (d2 / d1).ln() / (g2 / g1).ln();
    PowerLaw {
        m0_g: rest.mean_g,
        k_g: d1 / g1.powf(beta),
        beta,
    }
}

/// The study's JKR sensitivity runs as cohesion knots `(γ J/m², h)`: the mean particle velocity
/// over 5–18 s at each surface energy over the velocity without cohesion (0.0613, 0.0472,
/// 0.0429, 0.0397 m/s).
pub const STUDY_JKR_COHESION: [(f64, f64); 4] = [
    (0.0, 1.0),
    (0.05, 0.0472 / 0.0613),
    (0.15, 0.0429 / 0.0613),
    (0.30, 0.0397 / 0.0613),
];

/// What the ROM is evaluated at.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RomInput {
    /// Metering-wheel speed, r/min.
    pub metering_rpm: f64,
    /// Vibration intensity Γ ([`intensity`]).
    pub intensity: f64,
    /// The urea's particle–particle JKR surface energy γ, J/m² (0: no cohesion).
    pub surface_energy_j_per_m2: f64,
}

impl RomInput {
    /// A run at `metering_rpm` shaken at `frequency_hz` and `amplitude_mm`, urea of surface
    /// energy `surface_energy_j_per_m2`.
    pub fn new(
        metering_rpm: f64,
        frequency_hz: f64,
        amplitude_mm: f64,
        surface_energy_j_per_m2: f64,
    ) -> Self {
        Self {
            metering_rpm,
            intensity: intensity(frequency_hz, amplitude_mm),
            surface_energy_j_per_m2,
        }
    }
}

/// One completed valid bench run, for [`Rom::update`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BenchDischarge {
    /// Its measured wheel speed, intensity and the urea's cohesion.
    pub input: RomInput,
    /// Collection time, s.
    pub collect_s: f64,
    /// Weighed mass, g.
    pub mass_g: f64,
}

/// What a fit could not do.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum RomErrorKind {
    /// No prediction without vibration and cohesion to take the others against.
    NoReference,
    /// The predictions are of different scalings or geometries (their levels differ).
    MixedScaling,
    /// A prediction is unusable (non-finite figures, no discharge, no time).
    BadPrediction,
}

/// A fit failed: one line saying what and where.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{message}")]
pub struct RomError {
    kind: RomErrorKind,
    message: String,
}

impl RomError {
    fn new(kind: RomErrorKind, message: impl Into<String>) -> Self {
        Self {
            kind,
            message: message.into(),
        }
    }

    /// What went wrong.
    pub fn kind(&self) -> RomErrorKind {
        self.kind
    }
}

/// Where a ROM's shape comes from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
#[non_exhaustive]
pub enum RomSource {
    /// The study's Table 14 and JKR runs ([`Rom::table_14`]).
    Table14,
    /// Fitted to twin predictions.
    Twin {
        /// Predictions used.
        predictions: usize,
        /// The twin's rate without vibration or cohesion at `n_ref` over Table 14's, the level
        /// the fit leaves out.
        level_ratio: f64,
    },
}

/// The reduced-order model (see the module docs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Rom {
    /// `q₀`: the rate at the reference wheel speed without vibration or cohesion, g/s.
    pub base_rate_g_per_s: f64,
    /// `n_ref`, r/min.
    pub reference_metering_rpm: f64,
    /// `κ` of the vibration term `1 + κ Γ^β`.
    pub vibration_gain: f64,
    /// `β` of the vibration term.
    pub vibration_exponent: f64,
    /// The cohesion factor's knots `(γ J/m², h)`, in increasing γ, the first `(0, 1)`.
    pub cohesion: Vec<(f64, f64)>,
    /// `t₀`: the lag before the first grains reach the pan, s.
    pub lag_s: f64,
    /// `λ`: the bench's level against the model.
    pub bench_factor: f64,
    /// Bench runs behind `λ`.
    pub bench_runs: u32,
    /// Sum of those runs' mass over the ROM's (before `λ`).
    pub bench_ratio_sum: f64,
    /// `w₀`: the prior's weight, in runs.
    pub bench_prior_runs: f64,
    /// Where the shape comes from.
    pub source: RomSource,
}

impl Default for Rom {
    fn default() -> Self {
        Self::table_14()
    }
}

/// Clamp a model input to a finite non-negative number.
fn non_negative(x: f64) -> f64 {
    if x.is_finite() {
        x.max(0.0)
    } else {
        0.0
    }
}

impl Rom {
    /// The study's bench (module docs, "Default").
    pub fn table_14() -> Self {
        let c = table_14_curve();
        Self {
            base_rate_g_per_s: c.m0_g / TABLE_14_COLLECT_S,
            reference_metering_rpm: 30.0,
            vibration_gain: c.k_g / c.m0_g,
            vibration_exponent: c.beta,
            cohesion: STUDY_JKR_COHESION.to_vec(),
            lag_s: 0.0,
            bench_factor: 1.0,
            bench_runs: 0,
            bench_ratio_sum: 0.0,
            bench_prior_runs: 3.0,
            source: RomSource::Table14,
        }
    }

    /// The cohesion factor `h(γ)`.
    pub fn cohesion_factor(&self, surface_energy_j_per_m2: f64) -> f64 {
        let g = non_negative(surface_energy_j_per_m2);
        let k = &self.cohesion;
        let Some(&(g_last, h_last)) = k.last() else {
            return 1.0;
        };
        if g >= g_last {
            return h_last;
        }
        let i = k.partition_point(|&(x, _)| x <= g);
        if i == 0 {
            return k[0].1;
        }
        let ((x0, y0), (x1, y1)) = (k[i - 1], k[i]);
        if x1 > x0 {
            y0 + (y1 - y0) * (g - x0) / (x1 - x0)
        } else {
            y1
        }
    }

    /// The rate before the bench factor, g/s.
    fn shape_rate_g_per_s(&self, x: &RomInput) -> f64 {
        let n = non_negative(x.metering_rpm);
        let gamma = non_negative(x.intensity);
        let vib = 1.0 + self.vibration_gain * gamma.powf(self.vibration_exponent);
        let r = self.base_rate_g_per_s * n / self.reference_metering_rpm
            * vib
            * self.cohesion_factor(x.surface_energy_j_per_m2);
        non_negative(r)
    }

    /// The steady discharge rate `ṁ`, g/s (never negative, never NaN).
    pub fn rate_g_per_s(&self, x: &RomInput) -> f64 {
        non_negative(self.bench_factor * self.shape_rate_g_per_s(x))
    }

    /// The mass delivered `t_s` seconds after the wheel started, g: `ṁ · max(0, t − t₀)`.
    pub fn mass_g(&self, x: &RomInput, t_s: f64) -> f64 {
        self.rate_g_per_s(x) * non_negative(non_negative(t_s) - self.lag_s)
    }

    /// Take in the bench's completed valid runs (module docs, "Updated with the bench"); runs
    /// the model expects nothing of, or with a mass or time that is not a positive number, are
    /// left out.
    pub fn update(&mut self, runs: &[BenchDischarge]) {
        for r in runs {
            let expected = self.shape_rate_g_per_s(&r.input)
                * non_negative(non_negative(r.collect_s) - self.lag_s);
            if expected > 0.0 && r.mass_g.is_finite() && r.mass_g >= 0.0 {
                self.bench_ratio_sum += r.mass_g / expected;
                self.bench_runs += 1;
            }
        }
        let w0 = non_negative(self.bench_prior_runs);
        let n = f64::from(self.bench_runs);
        if w0 + n > 0.0 {
            self.bench_factor = (w0 + self.bench_ratio_sum) / (w0 + n);
        }
    }

    /// This model updated with `runs` ([`Rom::update`]).
    pub fn updated(&self, runs: &[BenchDischarge]) -> Self {
        let mut r = self.clone();
        r.update(runs);
        r
    }

    /// The study's level with the shape of the twin's `predictions` (module docs, "Fitted to
    /// the twin"); every prediction must be of one scaling and geometry.
    pub fn fit_twin(predictions: &[Prediction]) -> Result<Self, RomError> {
        let mut rom = Self::table_14();
        let Some(first) = predictions.first() else {
            return Err(RomError::new(
                RomErrorKind::NoReference,
                "rom: no twin predictions to fit",
            ));
        };
        let mut samples = Vec::with_capacity(predictions.len());
        for p in predictions {
            if !same_model(first, p) {
                return Err(RomError::new(
                    RomErrorKind::MixedScaling,
                    format!(
                        "rom: twin prediction {} ({}) is of another scaling or charge than {} ({}): fit one scaling at a time",
                        p.cache_key, p.treatment, first.cache_key, first.treatment
                    ),
                ));
            }
            samples.push(TwinSample::of(p)?);
        }
        let zero = |x: f64| x.abs() < 1e-9;
        let refs: Vec<&TwinSample> = samples
            .iter()
            .filter(|s| zero(s.gamma) && zero(s.cohesion))
            .collect();
        if refs.is_empty() {
            return Err(RomError::new(
                RomErrorKind::NoReference,
                "rom: the twin predictions need one without vibration and without cohesion (the reference the others are taken against)",
            ));
        }
        let q_ref = refs.iter().map(|s| s.rate).sum::<f64>() / refs.len() as f64;
        if q_ref.is_nan() || q_ref <= 0.0 {
            return Err(RomError::new(
                RomErrorKind::BadPrediction,
                format!("rom: the twin's reference discharges nothing ({q_ref} g/s)"),
            ));
        }
        // The vibration term, from the vibrated predictions without cohesion.
        let gains: Vec<(f64, f64)> = samples
            .iter()
            .filter(|s| s.gamma > 0.0 && zero(s.cohesion))
            .map(|s| (s.gamma, s.rate / q_ref - 1.0))
            .collect();
        if !gains.is_empty() {
            let positive: Vec<(f64, f64)> = gains
                .iter()
                .filter(|(_, y)| *y > 0.0)
                .map(|&(g, y)| (g.ln(), y.ln()))
                .collect();
            let distinct = {
                let mut g: Vec<f64> = positive.iter().map(|p| p.0).collect();
                g.sort_by(f64::total_cmp);
                g.dedup_by(|a, b| (*a - *b).abs() < 1e-9);
                g.len()
            };
            if positive.is_empty() {
                rom.vibration_gain = 0.0;
            } else if distinct < 2 {
                let beta = rom.vibration_exponent;
                let k = positive
                    .iter()
                    .map(|(lg, ly)| (ly - beta * lg).exp())
                    .sum::<f64>()
                    / positive.len() as f64;
                rom.vibration_gain = k;
            } else {
                let n = positive.len() as f64;
                let mx = positive.iter().map(|p| p.0).sum::<f64>() / n;
                let my = positive.iter().map(|p| p.1).sum::<f64>() / n;
                let sxy: f64 = positive.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
                let sxx: f64 = positive.iter().map(|p| (p.0 - mx).powi(2)).sum();
                let beta = sxy / sxx;
                rom.vibration_exponent = beta;
                rom.vibration_gain = (my - beta * mx).exp();
            }
        }
        // The cohesion knots: each surface energy's mean rate over what vibration alone gives.
        let mut knots: Vec<(f64, f64, usize)> = Vec::new();
        for s in samples.iter().filter(|s| s.cohesion > 0.0) {
            let vib = 1.0 + rom.vibration_gain * s.gamma.powf(rom.vibration_exponent);
            let h = s.rate / (q_ref * vib);
            match knots.iter_mut().find(|k| (k.0 - s.cohesion).abs() < 1e-9) {
                Some(k) => {
                    k.1 += h;
                    k.2 += 1;
                }
                None => knots.push((s.cohesion, h, 1)),
            }
        }
        if !knots.is_empty() {
            knots.sort_by(|a, b| a.0.total_cmp(&b.0));
            rom.cohesion = std::iter::once((0.0, 1.0))
                .chain(knots.iter().map(|k| (k.0, k.1 / k.2 as f64)))
                .collect();
        }
        let mut lags: Vec<f64> = samples.iter().map(|s| s.lag_s).collect();
        lags.sort_by(f64::total_cmp);
        rom.lag_s = lags[lags.len() / 2];
        if lags.len().is_multiple_of(2) {
            rom.lag_s = 0.5 * (lags[lags.len() / 2 - 1] + lags[lags.len() / 2]);
        }
        rom.source = RomSource::Twin {
            predictions: predictions.len(),
            level_ratio: q_ref / rom.base_rate_g_per_s,
        };
        Ok(rom)
    }
}

/// Are two predictions of one model (scaling, geometry, charge), so that their rates compare?
fn same_model(a: &Prediction, b: &Prediction) -> bool {
    let (x, y) = (&a.scaling, &b.scaling);
    let close = |p: f64, q: f64| (p - q).abs() <= 1e-9 * p.abs().max(q.abs()).max(1.0);
    close(x.coarse_graining, y.coarse_graining)
        && close(x.shear_modulus_factor, y.shear_modulus_factor)
        && close(x.particle_radius_m, y.particle_radius_m)
        && x.slice_width_m.map(|w| (w * 1e9).round()) == y.slice_width_m.map(|w| (w * 1e9).round())
        && close(a.inserted_mass_g, b.inserted_mass_g)
}

/// A prediction as the fit sees it.
#[derive(Debug, Clone, Copy)]
struct TwinSample {
    /// Γ.
    gamma: f64,
    /// The configured surface energy, J/m².
    cohesion: f64,
    /// Rate at `n_ref` = 30 r/min, g/s.
    rate: f64,
    /// Lag, s.
    lag_s: f64,
}

impl TwinSample {
    fn of(p: &Prediction) -> Result<Self, RomError> {
        let bad = |what: &str| {
            RomError::new(
                RomErrorKind::BadPrediction,
                format!(
                    "rom: twin prediction {} ({}): {what}",
                    p.cache_key, p.treatment
                ),
            )
        };
        let n = p.metering_rpm;
        if !(n.is_finite() && n > 0.0) {
            return Err(bad(&format!("metering speed {n} r/min")));
        }
        let s = &p.scaling;
        let cohesion = s.particle_particle_surface_energy_j_per_m2 / s.coarse_graining;
        if !(cohesion.is_finite() && cohesion >= 0.0) {
            return Err(bad("surface energy not a number"));
        }
        let (rate, lag_s) = line_through(p).ok_or_else(|| bad("no discharge to fit a rate to"))?;
        Ok(Self {
            gamma: intensity(p.excitation.frequency_hz, p.excitation.amplitude_mm),
            cohesion,
            rate: rate * 30.0 / n,
            lag_s,
        })
    }
}

/// `(ṁ g/s, t₀ s)` of the least-squares line `m = ṁ (t − t₀)` through the mass curve after its
/// first third (t₀ clamped to [0, that third]); the mean rate over the duration when the curve
/// has fewer than three points there. `None` without a positive rate.
fn line_through(p: &Prediction) -> Option<(f64, f64)> {
    let d = p.duration_s;
    if !(d.is_finite() && d > 0.0) {
        return None;
    }
    let pts: Vec<(f64, f64)> = p
        .mass_curve
        .iter()
        .filter(|m| m.t_s >= d / 3.0 && m.t_s.is_finite() && m.discharged_g.is_finite())
        .map(|m| (m.t_s, m.discharged_g))
        .collect();
    if pts.len() < 3 {
        let r = p.predicted_mass_g / d;
        return (r.is_finite() && r > 0.0).then_some((r, 0.0));
    }
    let n = pts.len() as f64;
    let mt = pts.iter().map(|p| p.0).sum::<f64>() / n;
    let mm = pts.iter().map(|p| p.1).sum::<f64>() / n;
    let stt: f64 = pts.iter().map(|p| (p.0 - mt).powi(2)).sum();
    let stm: f64 = pts.iter().map(|p| (p.0 - mt) * (p.1 - mm)).sum();
    let rate = stm / stt;
    if !(rate.is_finite() && rate > 0.0) {
        return None;
    }
    let lag = (mt - mm / rate).clamp(0.0, d / 3.0);
    Some((rate, lag))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_is_table_14_at_30_r_per_min() {
        let rom = Rom::table_14();
        for a in TABLE_14 {
            let x = RomInput::new(30.0, a.speed_rpm / 60.0, a.amplitude_mm, 0.0);
            assert!((rom.mass_g(&x, 30.0) - a.mean_g).abs() < 1e-9, "{a:?}");
        }
        // β and k as worked by hand: ln(102.503/28.130)/ln 24, 28.130/0.6849^β.
        let c = table_14_curve();
        assert!((c.beta - 0.40688).abs() < 1e-4, "{}", c.beta);
        assert!((c.k_g - 32.81).abs() < 0.01, "{}", c.k_g);
        // The study's accelerations: 161.2 and 6.72 m/s².
        let g = STANDARD_GRAVITY_M_PER_S2;
        assert!((TABLE_14[2].intensity() * g - 161.2).abs() < 0.05);
        assert!((TABLE_14[1].intensity() * g - 6.72).abs() < 0.005);
    }

    #[test]
    fn rate_follows_the_wheel_and_the_cohesion_knots() {
        let rom = Rom::table_14();
        let at = |n: f64, g: f64| rom.rate_g_per_s(&RomInput::new(n, 0.0, 0.0, g));
        assert!((at(60.0, 0.0) - 2.0 * at(30.0, 0.0)).abs() < 1e-12);
        assert_eq!(at(0.0, 0.0), 0.0);
        // The study's velocities: 0.0397 / 0.0613 at 0.30 J/m²; half-way between knots.
        assert!((at(30.0, 0.30) / at(30.0, 0.0) - 0.0397 / 0.0613).abs() < 1e-12);
        let mid = 0.5 * (0.0472 + 0.0429) / 0.0613;
        assert!((at(30.0, 0.10) / at(30.0, 0.0) - mid).abs() < 1e-12);
        assert!((at(30.0, 1.0) / at(30.0, 0.0) - 0.0397 / 0.0613).abs() < 1e-12);
        for bad in [f64::NAN, f64::INFINITY, -3.0] {
            let x = RomInput {
                metering_rpm: bad,
                intensity: bad,
                surface_energy_j_per_m2: bad,
            };
            assert!(rom.rate_g_per_s(&x).is_finite());
            assert!(rom.mass_g(&x, bad).is_finite());
        }
    }

    #[test]
    fn the_bench_pulls_the_level_with_its_prior_weight() {
        let mut rom = Rom::table_14();
        let x = RomInput::new(30.0, 0.0, 0.0, 0.0);
        // Ten runs at 90 % of the model: (3 + 10 × 0.9) / 13.
        let runs = [BenchDischarge {
            input: x,
            collect_s: 30.0,
            mass_g: 0.9 * 464.305,
        }; 10];
        rom.update(&runs);
        assert!((rom.bench_factor - 12.0 / 13.0).abs() < 1e-12);
        assert_eq!(rom.bench_runs, 10);
        // Useless runs change nothing.
        let before = rom.clone();
        rom.update(&[BenchDischarge {
            input: RomInput::new(0.0, 0.0, 0.0, 0.0),
            collect_s: 30.0,
            mass_g: 10.0,
        }]);
        rom.update(&[BenchDischarge {
            input: x,
            collect_s: 30.0,
            mass_g: f64::NAN,
        }]);
        assert_eq!(rom, before);
    }
}
