//! The discharge model of the simulated bench: how much urea leaves the hopper in a 30 s
//! collection, as a function of how hard the hopper is shaken. Every simulated source uses it
//! (`--rig sim` and its factorial configuration, the sim backends of a hardware rig, `rigd record
//! --rig sim`): they are all [`super::SimBench`].
//!
//! # Variable
//! The vibration intensity `Γ = (2πf)² A / g`: the peak acceleration of the hopper's motion
//! `x = A sin 2πft` in units of standard gravity. It is the dimensionless group that governs
//! vibrated granular beds (whether the bed lifts off, whether arches break), and it is the one
//! figure that a factorial design varying amplitude and frequency separately still orders: two
//! settings of equal `Γ` shake the urea equally hard whatever their frequency. The study's
//! settings: 29.17 Hz (1750 r/min) at 0.2 mm is `Γ = 0.685` (6.72 m/s²), 58.33 Hz (3500 r/min)
//! at 1.2 mm is `Γ = 16.44` (161.2 m/s²); they differ by exactly 2² × 6 = 24.
//!
//! # Mean
//! `m̄(Γ) = m₀ + k Γ^β` at the nominal metering-wheel speed, where `m₀ = 464.305 g` (the study's
//! mean without vibration) and `k`, `β` are solved from the two vibrated means (Table 14 of Wu,
//! Gao, Wang, Agronomy 2026, 16, 1728): `β = ln(Δ₂/Δ₁) / ln(Γ₂/Γ₁) = ln(102.503/28.130) / ln 24
//! = 0.4069` and `k = Δ₁ / Γ₁^β = 32.81 g`, with `Δᵢ` the vibrated means less `m₀`. Three points
//! and three parameters: the curve passes through every mean and has no residual to judge it by.
//! A power law with an exponent below 1 says what the study's means show: a little shaking
//! (Γ < 1, the bed never lifts off) already adds 28 g, and 24 times the intensity adds only 3.6
//! times as much again. The anchors and the curve are those of rigd's reduced-order model
//! ([`sim_twin::twin::rom`], its Table 14 default): the simulated bench and what rigd expects of
//! a bench share them, so on the simulated rig that default is exact in the mean.
//!
//! # Scatter
//! A replicate discharges `m = max(0, m̄(Γ) + σ(Γ) z)` with `z` one standard normal drawn per
//! replicate (the load's packing and moisture: the scatter is between replicates, not within a
//! run). `σ` is interpolated linearly in the mean between the study's (mean, SD) points —
//! (464.305, 19.980), (492.435, 17.630), (566.808, 20.565) g — and held at the end values beyond
//! them, so each of the study's settings has exactly its SD. The study's mean-centred Levene test
//! finds the three SDs equal (p = 0.919): the interpolation reproduces Table 14, it does not claim
//! that the SD depends on the intensity (a pooled 19.43 g would fit the study as well).
//!
//! # Figures against Table 14
//! | Setting | Γ | Table 14 mean / SD, g | model m̄ / σ, g |
//! |---|---|---|---|
//! | no vibration | 0 | 464.305 / 19.980 | 464.305 / 19.980 |
//! | 29.17 Hz, 0.2 mm | 0.685 | 492.435 / 17.630 | 492.435 / 17.630 |
//! | 58.33 Hz, 1.2 mm | 16.44 | 566.808 / 20.565 | 566.808 / 20.565 |
//!
//! Through the whole rig (closed-loop motor, measured excitation, weighed masses),
//! `rigd campaign --rig sim --speed max --seed 42` reports 567.119 / 15.269, 496.243 / 15.780
//! and 463.491 / 22.114 g (mean / SD of 20), one-way ANOVA F(2, 57) = 173.3, p < 0.001, and
//! Tukey HSD separates all three pairs (p < 0.001): the study reports F = 148.54 and the same
//! three groups. Each mean lies within 1 standard error (σ/√20, 4.0–4.6 g) of the study's, each
//! SD within the χ² sampling band of 20 replicates; the daemon's tests check a whole campaign
//! against bands computed from the study's SD and n.
//!
//! # Assumptions
//! - The discharge depends on the vibration only through `Γ` (untested by the study, whose two
//!   settings change amplitude and frequency together); beyond `Γ = 16.4` the power law is an
//!   extrapolation.
//! - The metering wheel sets the scale: the mass is proportional to its speed over the nominal
//!   speed ([`super::SimRigConfig::nominal_wheel_rpm`], 30 r/min: the study did not record its
//!   wheel speed) and to the collection time over 30 s; within a run the rate follows `Γ` at each
//!   instant (the motor's spin-up and the closed loop's trims show in the mass), with no arching
//!   dynamics, flute pulsation or fall delay.
//! - The hopper never runs dry within a run unless the simulation's hopper holds less than the
//!   run takes (then it stops at empty).

pub use sim_twin::twin::rom::{intensity, Anchor, TABLE_14, TABLE_14_REPLICATES};

/// `(m₀, k, β)` of the mean curve, solved from [`TABLE_14`] (the curve the ROM's default is
/// anchored on too: [`sim_twin::twin::rom::table_14_curve`]).
fn mean_curve() -> (f64, f64, f64) {
    let c = sim_twin::twin::rom::table_14_curve();
    (c.m0_g, c.k_g, c.beta)
}

/// The exponent β and coefficient k (g) of `m̄(Γ) = m₀ + k Γ^β`.
pub fn power_law() -> (f64, f64) {
    let (_, k, beta) = mean_curve();
    (beta, k)
}

/// Mean mass discharged in 30 s at nominal wheel speed at intensity `gamma`, g.
pub fn mean_mass_g(gamma: f64) -> f64 {
    let (m0, k, beta) = mean_curve();
    let g = if gamma.is_finite() {
        gamma.max(0.0)
    } else {
        0.0
    };
    m0 + k * g.powf(beta)
}

/// Between-replicate standard deviation of the 30 s mass at intensity `gamma`, g.
pub fn sd_mass_g(gamma: f64) -> f64 {
    let m = mean_mass_g(gamma);
    let [a, b, c] = TABLE_14;
    let lerp =
        |p: Anchor, q: Anchor| p.sd_g + (q.sd_g - p.sd_g) * (m - p.mean_g) / (q.mean_g - p.mean_g);
    if m <= a.mean_g {
        a.sd_g
    } else if m <= b.mean_g {
        lerp(a, b)
    } else if m <= c.mean_g {
        lerp(b, c)
    } else {
        c.sd_g
    }
}

/// The 30 s mass of a replicate whose standard-normal draw is `z`, at intensity `gamma`, g
/// (never negative).
pub fn replicate_mass_g(gamma: f64, z: f64) -> f64 {
    let z = if z.is_finite() { z } else { 0.0 };
    (mean_mass_g(gamma) + sd_mass_g(gamma) * z).max(0.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use firmware_protocol::witmotion::STANDARD_GRAVITY_MS2;

    #[test]
    fn the_study_settings_have_the_papers_accelerations() {
        // The study: 161.2 and 6.72 m/s² peak.
        let g = STANDARD_GRAVITY_MS2;
        assert!((TABLE_14[2].intensity() * g - 161.2).abs() < 0.05);
        assert!((TABLE_14[1].intensity() * g - 6.72).abs() < 0.005);
        assert_eq!(TABLE_14[0].intensity(), 0.0);
        // (2 × speed)² × 6 × amplitude.
        assert!((TABLE_14[2].intensity() / TABLE_14[1].intensity() - 24.0).abs() < 1e-9);
    }

    #[test]
    fn the_model_passes_through_every_mean_and_sd_of_table_14() {
        for a in TABLE_14 {
            let gamma = a.intensity();
            assert!((mean_mass_g(gamma) - a.mean_g).abs() < 1e-9, "{a:?}");
            assert!((sd_mass_g(gamma) - a.sd_g).abs() < 1e-9, "{a:?}");
            assert!((replicate_mass_g(gamma, 1.0) - a.mean_g - a.sd_g).abs() < 1e-9);
        }
        // The power law's figures, worked by hand: ln(102.503/28.130)/ln 24, 28.130/0.6849^β.
        let (beta, k) = power_law();
        assert!((beta - 0.40688).abs() < 1e-4, "{beta}");
        assert!((k - 32.81).abs() < 0.01, "{k}");
    }

    #[test]
    fn more_shaking_discharges_more_and_nonsense_gives_no_nan() {
        let mut last = 0.0;
        for i in 0..=400 {
            let gamma = f64::from(i) * 0.1;
            let m = mean_mass_g(gamma);
            assert!(m >= last, "not monotone at {gamma}");
            let sd = sd_mass_g(gamma);
            assert!((17.63..=20.565).contains(&sd), "{gamma}: {sd}");
            last = m;
        }
        for bad in [f64::NAN, f64::INFINITY, -1.0] {
            assert_eq!(mean_mass_g(bad), 464.305, "{bad}");
            assert!(replicate_mass_g(bad, f64::NAN).is_finite());
            assert_eq!(intensity(bad, 1.0), 0.0);
            assert_eq!(intensity(50.0, bad), 0.0);
        }
        assert_eq!(replicate_mass_g(0.0, -1e3), 0.0, "never negative");
        // Equal intensity, equal discharge, whatever the frequency (the model's variable).
        let a = intensity(58.33, 0.2);
        let b = intensity(29.165, 0.8);
        assert!((mean_mass_g(a) - mean_mass_g(b)).abs() < 1e-6);
    }
}
