//! The study's calibration tests (angle of repose, sliding plate) in small, softer versions:
//! each asserts the angle lies in a sensible band and moves the right way with the friction
//! coefficient that controls it. The full runs (`rigd sim repose`, `rigd sim sliding`) and their
//! figures are in docs/dem.md.

use sim_twin::calibration::{
    angle_of_repose, sliding_angle, ReposeResult, ReposeSpec, SlidingSpec,
};

/// Seeds of the CI piles. A pour is chaotic: one pile's angle moves by degrees with the last bits
/// of the arithmetic (a reordered sum, say), and a 300-sphere pile (4 diameters high) ranged from
/// 16° to 23° over seeds, so the CI piles have the study's 1000 spheres and the trend is asserted
/// on the mean of several pours, not on one.
const PILE_SEEDS: [u64; 3] = [3, 4, 5];

/// Mean (angle, radial angle, height) of the pile over [`PILE_SEEDS`], poured in parallel.
fn mean_pile(spec: &ReposeSpec) -> (f64, f64, f64) {
    let piles: Vec<ReposeResult> = std::thread::scope(|s| {
        let runs: Vec<_> = PILE_SEEDS
            .iter()
            .map(|&seed| {
                let spec = ReposeSpec {
                    seed,
                    ..spec.clone()
                };
                s.spawn(move || angle_of_repose(&spec).unwrap())
            })
            .collect();
        runs.into_iter().map(|r| r.join().unwrap()).collect()
    });
    for p in &piles {
        assert_eq!(p.particles, 1000, "{p:?}");
        eprintln!("{p:?}");
    }
    let mean = |f: fn(&ReposeResult) -> f64| piles.iter().map(f).sum::<f64>() / piles.len() as f64;
    (
        mean(|p| p.angle_deg),
        mean(|p| p.radial_angle_deg),
        mean(|p| p.height_m),
    )
}

#[test]
fn repose_angle_in_band_and_grows_with_rolling_friction() {
    let (angle, radial, height) = mean_pile(&ReposeSpec::ci(1000));
    let mut low = ReposeSpec::ci(1000);
    low.model.particle_particle.rolling_friction = 0.2;
    low.model.particle_wall.rolling_friction = 0.1;
    let (low_angle, low_radial, low_height) = mean_pile(&low);
    eprintln!("calibrated {angle:.2}° ({radial:.2}° radial, {height:.5} m), low {low_angle:.2}° ({low_radial:.2}°, {low_height:.5} m)");
    assert!(
        (20.0..50.0).contains(&angle),
        "calibrated mean pile angle {angle}°"
    );
    assert!(
        low_angle < angle - 3.0,
        "lower rolling friction must give a flatter pile: {low_angle}° vs {angle}°"
    );
    assert!(height > low_height, "{height} m vs {low_height} m");
    // both measurements see the steeper pile
    assert!(low_radial < radial - 2.0, "{low_radial}° vs {radial}°");
}

#[test]
fn sliding_angle_in_band_and_grows_with_static_friction() {
    let calibrated = sliding_angle(&SlidingSpec::ci()).unwrap();
    let mut low = SlidingSpec::ci();
    low.model.particle_wall.static_friction = 0.1;
    let low = sliding_angle(&low).unwrap();
    assert_eq!(calibrated.particles, 20, "{calibrated:?}");
    assert!(
        (10.0..30.0).contains(&calibrated.angle_deg),
        "calibrated sliding angle {calibrated:?}"
    );
    assert!(
        low.angle_deg < calibrated.angle_deg - 3.0,
        "lower plate friction must slide earlier: {low:?} vs {calibrated:?}"
    );
    // sliding starts after the tilt does, and not before tan θ exceeds μs = 0.1 by much less
    // than the calibrated case's margin
    assert!(low.angle_deg > 0.1f64.atan().to_degrees() - 1.0, "{low:?}");
}

#[test]
fn calibration_specs_refuse_bad_input() {
    let mut s = SlidingSpec::ci();
    s.rate_per_s = 10.0; // 20 particles take 2 s, after the tilt at 0.4 s
    let e = sliding_angle(&s).unwrap_err().to_string();
    assert!(e.contains("tilt"), "{e}");
    let mut r = ReposeSpec::ci(300);
    r.model.radius_m = f64::NAN;
    assert!(angle_of_repose(&r).is_err());
    let r = ReposeSpec::ci(10);
    assert!(angle_of_repose(&r).unwrap_err().to_string().contains("50"));
}

/// The study's full-size calibration tests (1000 spheres poured; 50 spheres on the tilting
/// plate), calibrated parameters, G 2.8e7 Pa, 20 % of Rayleigh. Minutes in release; run with
/// `--ignored --release` (figures in docs/dem.md, "Validation").
#[test]
#[ignore = "minutes in release; run with --ignored --release (figures in docs/dem.md)"]
fn study_calibration_tests_full_size() {
    let t = std::time::Instant::now();
    let s = sliding_angle(&SlidingSpec::default()).unwrap();
    eprintln!(
        "sliding: {:.2} deg at {:.4} s, {} spheres ({:.0} s)",
        s.angle_deg,
        s.time_s,
        s.particles,
        t.elapsed().as_secs_f64()
    );
    for row in s.response.iter().step_by(20) {
        eprintln!(
            "  t {:.3} phi {:.2} v_abs {:.5} v_rel {:.5}",
            row[0], row[1], row[2], row[3]
        );
    }
    // the study's procedure and onset criterion: within 3° of its EDEM 15.93° (docs/study.md)
    assert!((s.angle_deg - 15.93).abs() < 3.0, "{}", s.angle_deg);
    assert_eq!(s.particles, 50);
    let t = std::time::Instant::now();
    let r = angle_of_repose(&ReposeSpec::default()).unwrap();
    eprintln!(
        "repose: silhouette {:.2} deg, radial {:.2} deg, h {:.2} mm, {} spheres, at rest {:.3} s ({:.0} s)",
        r.angle_deg,
        r.radial_angle_deg,
        r.height_m * 1e3,
        r.particles,
        r.time_s,
        t.elapsed().as_secs_f64()
    );
    // the study's procedure as far as it is recorded, its measurement: within 4° of its EDEM
    // 33.80° (4.07° is the residual SD of the study's own response-surface fit; docs/study.md)
    assert!((r.angle_deg - 33.80).abs() < 4.0, "{r:?}");
    assert_eq!(r.particles, 1000);
}
