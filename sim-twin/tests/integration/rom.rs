//! The reduced-order discharge model fitted to twin predictions: from predictions made by a
//! known discharge law (written here: level, vibration gain and exponent, cohesion factors, lag,
//! wheel speeds), the fit recovers that law's shape and keeps the study's level; it refuses
//! predictions without a reference, of mixed scalings, or that discharge nothing, each with its
//! kind; and bench runs then move the level by the documented shrinkage.

use sim_twin::twin::rom::{
    intensity, BenchDischarge, Rom, RomErrorKind, RomInput, RomSource, TABLE_14,
};
use sim_twin::twin::{Engine, Excitation, MassPoint, Prediction, Scaling};

/// The law the synthetic twin follows.
const LEVEL_G_PER_S: f64 = 12.0; // at 30 r/min, no vibration, no cohesion
const KAPPA: f64 = 0.1;
const BETA: f64 = 0.5;
const LAG_S: f64 = 0.4;

fn cohesion_factor(gamma_j_per_m2: f64) -> f64 {
    [(0.0, 1.0), (0.1, 0.8), (0.3, 0.6)]
        .into_iter()
        .find(|(g, _)| (g - gamma_j_per_m2).abs() < 1e-12)
        .map(|(_, h)| h)
        .unwrap_or_else(|| panic!("no factor for {gamma_j_per_m2}"))
}

fn scaling(k: f64, surface_energy_j_per_m2: f64) -> Scaling {
    Scaling {
        coarse_graining: k,
        shear_modulus_factor: 0.01,
        particle_radius_m: 0.8475e-3 * k,
        particle_mass_kg: 3.15e-6 * k * k * k,
        particle_shear_modulus_pa: 2.8e5,
        wall_shear_modulus_pa: 7e6,
        particle_particle_surface_energy_j_per_m2: k * surface_energy_j_per_m2,
        particle_wall_surface_energy_j_per_m2: 0.0,
        time_step_s: 1e-5,
        skin_m: 1e-3,
        outlet_over_d: 9.8,
        flute_depth_over_d: 2.4,
        slice_width_m: None,
    }
}

/// A 5 s prediction of the law at `metering_rpm`, `frequency_hz` / `amplitude_mm` and surface
/// energy `gamma`, from a model of coarse graining `k`.
fn prediction(metering_rpm: f64, f: f64, a: f64, gamma: f64, k: f64) -> Prediction {
    let g = intensity(f, a);
    let rate =
        LEVEL_G_PER_S * metering_rpm / 30.0 * (1.0 + KAPPA * g.powf(BETA)) * cohesion_factor(gamma);
    let mass_curve: Vec<MassPoint> = (0..=100)
        .map(|i| {
            let t_s = f64::from(i) * 0.05;
            MassPoint {
                t_s,
                discharged_g: rate * (t_s - LAG_S).max(0.0),
            }
        })
        .collect();
    Prediction {
        engine: Engine::Rigd,
        engine_version: "test".into(),
        cache_key: format!("tw1-{metering_rpm}-{f}-{a}-{gamma}"),
        treatment: format!("{f}Hz/{a}mm"),
        excitation: Excitation::vertical(f, a),
        metering_rpm,
        duration_s: 5.0,
        predicted_mass_g: rate * (5.0 - LAG_S),
        rate_curve: Vec::new(),
        mass_curve,
        inserted_mass_g: 1000.0,
        retained_mass_g: 0.0,
        scaling: scaling(k, gamma),
        particles: 11_740,
        steps: 0,
        settle_s: 0.5,
        wall_s: 1.0,
        threads: 1,
    }
}

fn set() -> Vec<Prediction> {
    vec![
        prediction(60.0, 0.0, 0.0, 0.0, 3.0),
        prediction(30.0, 29.17, 0.2, 0.0, 3.0),
        prediction(45.0, 58.33, 1.2, 0.0, 3.0),
        prediction(30.0, 58.33, 1.2, 0.1, 3.0),
        prediction(30.0, 0.0, 0.0, 0.3, 3.0),
    ]
}

#[test]
fn the_fit_recovers_the_twins_shape_and_keeps_the_studys_level() {
    let rom = Rom::fit_twin(&set()).unwrap();
    assert!((rom.vibration_gain - KAPPA).abs() < 1e-9, "{rom:?}");
    assert!((rom.vibration_exponent - BETA).abs() < 1e-9, "{rom:?}");
    assert_eq!(rom.cohesion.len(), 3, "{:?}", rom.cohesion);
    for ((g, h), (wg, wh)) in rom
        .cohesion
        .iter()
        .zip([(0.0, 1.0), (0.1, 0.8), (0.3, 0.6)])
    {
        assert!((g - wg).abs() < 1e-12 && (h - wh).abs() < 1e-9, "{g} {h}");
    }
    assert!((rom.lag_s - LAG_S).abs() < 1e-9, "{}", rom.lag_s);
    // The level is the study's: 464.305 g in 30 s; the twin's is recorded beside it.
    let base = TABLE_14[0].mean_g / 30.0;
    assert!((rom.base_rate_g_per_s - base).abs() < 1e-12);
    match rom.source {
        RomSource::Twin {
            predictions,
            level_ratio,
        } => {
            assert_eq!(predictions, 5);
            assert!((level_ratio - LEVEL_G_PER_S / base).abs() < 1e-9);
        }
        other => panic!("{other:?}"),
    }
    // Evaluated: the study's level times the twin's shape, after the twin's lag.
    let x = RomInput::new(40.0, 58.33, 1.2, 0.2);
    let shape = 40.0 / 30.0 * (1.0 + KAPPA * intensity(58.33, 1.2).powf(BETA)) * 0.7;
    assert!((rom.rate_g_per_s(&x) - base * shape).abs() < 1e-9);
    assert!((rom.mass_g(&x, 10.0) - base * shape * (10.0 - LAG_S)).abs() < 1e-9);
    assert_eq!(rom.mass_g(&x, 0.3), 0.0, "nothing before the lag");
}

#[test]
fn one_vibrated_intensity_keeps_the_exponent_and_no_gain_means_none() {
    let table = Rom::table_14();
    let one = Rom::fit_twin(&set()[..2]).unwrap();
    assert_eq!(one.vibration_exponent, table.vibration_exponent);
    // κ solves the one point: rate/ref − 1 = κ Γ^β at the study's β.
    let g = intensity(29.17, 0.2);
    let want = KAPPA * g.powf(BETA) / g.powf(table.vibration_exponent);
    assert!(
        (one.vibration_gain - want).abs() < 1e-9,
        "{}",
        one.vibration_gain
    );
    // The study's cohesion knots stay where the twin ran no cohesion.
    assert_eq!(one.cohesion, table.cohesion);
    // A twin whose shaking discharges no faster than rest: no vibration term.
    let mut flat = set()[..2].to_vec();
    flat[1] = Prediction {
        excitation: Excitation::vertical(29.17, 0.2),
        ..flat[0].clone()
    };
    flat[1].metering_rpm = 60.0;
    assert_eq!(Rom::fit_twin(&flat).unwrap().vibration_gain, 0.0);
}

#[test]
fn unfit_sets_are_refused_with_their_kind() {
    let e = Rom::fit_twin(&set()[1..4]).unwrap_err();
    assert_eq!(e.kind(), RomErrorKind::NoReference, "{e}");
    assert_eq!(
        Rom::fit_twin(&[]).unwrap_err().kind(),
        RomErrorKind::NoReference
    );
    let mut mixed = set();
    mixed[2] = prediction(45.0, 58.33, 1.2, 0.0, 4.0);
    let e = Rom::fit_twin(&mixed).unwrap_err();
    assert_eq!(e.kind(), RomErrorKind::MixedScaling, "{e}");
    assert!(e.to_string().contains(&mixed[2].cache_key), "{e}");
    let mut empty = set();
    for m in &mut empty[0].mass_curve {
        m.discharged_g = 0.0;
    }
    empty[0].predicted_mass_g = 0.0;
    let e = Rom::fit_twin(&empty).unwrap_err();
    assert_eq!(e.kind(), RomErrorKind::BadPrediction, "{e}");
    assert!(!e.to_string().contains('\n'));
}

#[test]
fn bench_runs_then_set_the_level() {
    let rom = Rom::fit_twin(&set()).unwrap();
    let x = RomInput::new(30.0, 58.33, 1.2, 0.0);
    let expected = rom.mass_g(&x, 30.0);
    // Four runs 10 % above the model, prior weight 3: λ = (3 + 4 × 1.1) / 7.
    let runs = [BenchDischarge {
        input: x,
        collect_s: 30.0,
        mass_g: 1.1 * expected,
    }; 4];
    let updated = rom.updated(&runs);
    let lambda = (3.0 + 4.0 * 1.1) / 7.0;
    assert!((updated.bench_factor - lambda).abs() < 1e-12);
    assert!((updated.mass_g(&x, 30.0) - lambda * expected).abs() < 1e-9);
    assert_eq!(rom.bench_runs, 0, "updated() leaves the prior alone");
}
