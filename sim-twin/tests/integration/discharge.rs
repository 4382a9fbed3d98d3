//! Removal below an outlet and discharge through an orifice (issue 5's discharge checks).

use crate::support::{urea_mass_kg, R, UREA_DENSITY_KG_PER_M3};
use sim_twin::study::floor_with_outlet;
use sim_twin::validate::{bin_discharge, BinDischargeSpec};
use sim_twin::{LeavePolicy, MaterialTable, ParticleInit, SimConfig, Simulation, TimeStep, Wall};

/// Particles over an opening fall through and are removed below it, their mass counted exactly
/// once; particles over the solid floor stay.
#[test]
fn particles_through_outlet_are_removed_and_counted_once() {
    let r = R;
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
    let mass = |p: &ParticleInit| urea_mass_kg(p.radius_m);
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

/// Beverloo for CI: the same check as the full one on a smaller system (12 d square bin,
/// 12 d fill, 1 452 spheres of 4 mm, G 5e4 Pa): three orifices, D/d 6, 7 and 8, each within
/// 15 % of W = C ρb √g (D − k d)^{5/2} with C 0.58, k 1.5 and ρb the measured packing; the flow
/// grows with D about as (D − k d)^{5/2}.
#[test]
fn beverloo_fast_three_orifices_within_15_percent() {
    let spec = BinDischargeSpec::ci();
    let d = spec.particle_diameter_m;
    let mut rs = vec![];
    for k in [6.0, 7.0, 8.0] {
        let r = bin_discharge(&spec, k * d).unwrap();
        eprintln!(
            "D/d {:.2}: rho_b {:.1} kg/m3, measured {:.5} kg/s, Beverloo {:.5} kg/s, ratio {:.3}",
            r.orifice_over_d,
            r.bulk_density_kg_per_m3,
            r.measured_kg_per_s,
            r.beverloo_kg_per_s,
            r.ratio()
        );
        let phi = r.bulk_density_kg_per_m3 / UREA_DENSITY_KG_PER_M3;
        assert!((0.55..0.68).contains(&phi), "packing fraction {phi}: {r:?}");
        assert!((r.ratio() - 1.0).abs() < 0.15, "D/d {k}: {r:?}");
        assert!(r.discharged_kg > 0.45 * r.bed_mass_kg);
        rs.push(r);
    }
    let (a, b) = (&rs[0], &rs[2]);
    let exponent = (b.measured_kg_per_s / a.measured_kg_per_s).ln()
        / ((b.orifice_over_d - 1.5) / (a.orifice_over_d - 1.5)).ln();
    assert!((2.0..3.0).contains(&exponent), "flow ~ (D − kd)^{exponent}");
}

/// With the calibrated rolling friction (μr 0.49, EDEM type A: the urea's shape) the spheres
/// flow like angular grains, well below the spherical correlation (docs/dem.md, "Beverloo").
#[test]
fn calibrated_rolling_friction_slows_the_discharge() {
    let spheres = BinDischargeSpec::ci();
    let mut angular = BinDischargeSpec::ci();
    angular.particle_particle.rolling_friction = 0.49;
    angular.particle_wall.rolling_friction = 0.21;
    let d = spheres.particle_diameter_m;
    let a = bin_discharge(&spheres, 7.0 * d).unwrap();
    let b = bin_discharge(&angular, 7.0 * d).unwrap();
    assert!(
        b.measured_kg_per_s < 0.85 * a.measured_kg_per_s,
        "{} vs {}",
        b.measured_kg_per_s,
        a.measured_kg_per_s
    );
}

/// The full check: three orifices in a 20 d bin, each within 15 % of Beverloo. Minutes in
/// release (`rigd sim beverloo` runs the same); too slow for CI.
#[test]
#[ignore = "minutes in release; run with --ignored --release (figures in docs/dem.md)"]
fn beverloo_full_within_15_percent() {
    let spec = BinDischargeSpec::default();
    let d = spec.particle_diameter_m;
    for k in [6.0, 8.0, 10.0] {
        let t = std::time::Instant::now();
        let r = bin_discharge(&spec, k * d).unwrap();
        eprintln!(
            "D/d {:.2}: {} spheres, rho_b {:.1} kg/m3, measured {:.5} kg/s, Beverloo {:.5} kg/s, ratio {:.3} ({:.0} s)",
            r.orifice_over_d,
            r.particles,
            r.bulk_density_kg_per_m3,
            r.measured_kg_per_s,
            r.beverloo_kg_per_s,
            r.ratio(),
            t.elapsed().as_secs_f64()
        );
        assert!((r.ratio() - 1.0).abs() < 0.15, "D/d {k}: {r:?}");
    }
}
