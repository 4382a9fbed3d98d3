//! Removal below an outlet and discharge through an orifice (issue 5's discharge checks).

use sim_twin::study::floor_with_outlet;
use sim_twin::validate::{bin_discharge, BinDischargeSpec};
use sim_twin::{LeavePolicy, MaterialTable, ParticleInit, SimConfig, Simulation, TimeStep, Wall};

/// Particles over an opening fall through and are removed below it, their mass counted exactly
/// once; particles over the solid floor stay.
#[test]
fn particles_through_outlet_are_removed_and_counted_once() {
    let r = 0.8475e-3;
    let floor = floor_with_outlet(0.02, 0.02, 0.006, 48).unwrap();
    let walls = vec![Wall::mesh("floor", floor, 1)];
    // distinct radii so the mass sum identifies who was removed
    let over_hole: Vec<ParticleInit> = (0..4)
        .map(|k| {
            let rk = r * (0.8 + 0.05 * k as f64);
            ParticleInit::at_rest([0.0, 0.0, 0.002 + 0.0025 * k as f64], rk, 0)
        })
        .collect();
    let over_floor: Vec<ParticleInit> = [[0.006, 0.0], [-0.006, 0.0], [0.0, 0.006]]
        .iter()
        .enumerate()
        .map(|(k, xy)| ParticleInit::at_rest([xy[0], xy[1], 0.002], r * (1.0 + 0.03 * k as f64), 0))
        .collect();
    let mut init = over_hole.clone();
    init.extend(over_floor.iter().copied());
    let cfg = SimConfig {
        time_step: TimeStep::Fixed(3.76e-6),
        domain_lo: [-0.011, -0.011, -0.01],
        domain_hi: [0.011, 0.011, 0.02],
        on_leave: LeavePolicy::Error,
        remove_below_z_m: Some(-0.004),
        ..SimConfig::default()
    };
    let mut sim = Simulation::new(cfg, MaterialTable::study(), &init, walls).unwrap();
    let mass = |p: &ParticleInit| 1236.0 * 4.0 / 3.0 * std::f64::consts::PI * p.radius_m.powi(3);
    let want_kg: f64 = over_hole.iter().map(mass).sum();
    // nothing is removed before anything reaches the outlet
    sim.run_steps(1000).unwrap();
    assert_eq!(sim.counters().removed, 0);
    // the top one falls ~0.0115 m + 0.004 m: ~0.06 s; run 0.1 s
    sim.run_steps(26_600).unwrap();
    let c = sim.counters();
    assert_eq!(c.removed, over_hole.len() as u64, "removed count");
    assert!(
        (c.removed_mass_kg - want_kg).abs() <= 1e-12 * want_kg,
        "removed {} kg, want {want_kg} kg",
        c.removed_mass_kg
    );
    let p = sim.particles();
    for i in 0..p.len() {
        let was_over_hole = (p.id[i] as usize) < over_hole.len();
        assert_eq!(
            p.active[i], !was_over_hole,
            "particle {} active flag",
            p.id[i]
        );
        if p.active[i] {
            assert!(
                p.position[i][2] > 0.0,
                "floor particle {} fell through",
                p.id[i]
            );
        }
    }
    // counted exactly once: more steps change nothing
    sim.run_steps(5000).unwrap();
    let c2 = sim.counters();
    assert_eq!(c2.removed, c.removed);
    assert_eq!(c2.removed_mass_kg, c.removed_mass_kg);
    assert_eq!(sim.active_count(), over_floor.len());
}

/// Scaled-down Beverloo check for CI (~1 500 spheres, D/d = 6 and 7.5 in a 12 d bin): the flow
/// rate is within the band the small bin can give and grows with D about as (D − k d)^{5/2}.
/// The small bin's walls and the calibrated (high) rolling friction keep it below Beverloo's C =
/// 0.58 (see the README for the figures); the full check is `beverloo_full_within_15_percent`.
#[test]
fn bin_discharge_scaled_follows_beverloo_trend() {
    let spec = BinDischargeSpec::ci();
    let d = spec.particle_diameter_m;
    let a = bin_discharge(&spec, 6.0 * d).unwrap();
    let b = bin_discharge(&spec, 7.5 * d).unwrap();
    for r in [&a, &b] {
        let phi = r.bulk_density_kg_per_m3 / 1236.0;
        assert!((0.55..0.72).contains(&phi), "packing fraction {phi}: {r:?}");
        assert!(
            (0.45..1.15).contains(&r.ratio()),
            "measured/Beverloo {}: {r:?}",
            r.ratio()
        );
        assert!(r.discharged_kg > 0.45 * r.bed_mass_kg);
    }
    let exponent = (b.measured_kg_per_s / a.measured_kg_per_s).ln()
        / ((b.orifice_over_d - 1.5) / (a.orifice_over_d - 1.5)).ln();
    assert!((2.0..3.6).contains(&exponent), "flow ~ (D − kd)^{exponent}");
}

/// The full check: three orifices in a 20 d bin, each within 15 % of Beverloo. Minutes in
/// release (`rigd sim beverloo` runs the same); too slow for CI.
#[test]
#[ignore = "minutes in release; run with --ignored --release (figures in the README)"]
fn beverloo_full_within_15_percent() {
    let spec = BinDischargeSpec::default();
    let d = spec.particle_diameter_m;
    for k in [6.0, 8.0, 10.0] {
        let r = bin_discharge(&spec, k * d).unwrap();
        assert!((r.ratio() - 1.0).abs() < 0.15, "D/d {k}: {r:?}");
    }
}
