//! Removal below an outlet and discharge through an orifice (issue 5's discharge checks).

use sim_twin::study::floor_with_outlet;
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
