//! The study's set-up parts (issue 5): the factory at the study's 1.9 kg/s, monitored regions
//! (mass, mean speed, total contact force), the parametric hopper with its 6-flute 80 mm wheel,
//! and bad input to the set-up.

use crate::support::{urea_mass_kg, R};
use sim_twin::geometry::Shape;
use sim_twin::study::{fluted_wheel, hopper_walls, sample_region, Factory, HopperSpec, Region};
use sim_twin::{
    MaterialTable, ParticleInit, SimConfig, SimError, Simulation, TimeStep, TriMesh, Wall,
};

/// The study's factory: 1.9 kg/s (0.95 kg in 0.5 s). Over the first 2 ms (~1 200 spheres) the
/// created mass follows 1.9 kg/s × t within one sphere at every insertion, in the study's hopper.
#[test]
fn factory_fills_at_the_study_rate() {
    let spec = HopperSpec {
        vibration: None,
        ..HopperSpec::default()
    };
    let walls = hopper_walls(&spec, 1).unwrap();
    let (hx, hy) = (0.5 * spec.length_m, 0.5 * spec.width_m);
    let cfg = SimConfig {
        time_step: TimeStep::Fixed(3.7564e-6),
        domain_lo: [-hx - 0.01, -hy - 0.01, -0.12],
        domain_hi: [hx + 0.01, hy + 0.01, 0.3],
        on_leave: sim_twin::LeavePolicy::Remove,
        ..SimConfig::default()
    };
    let mut sim = Simulation::new(cfg, MaterialTable::study(), &[], walls).unwrap();
    let region = Region {
        lo: [-hx + 0.01, -hy + 0.01, 0.15],
        hi: [hx - 0.01, hy - 0.01, 0.24],
    };
    let mut f = Factory::new(region, R, 0, 0.95, 1.9, [0.0, 0.0, -0.5], 1).unwrap();
    let m = urea_mass_kg(R);
    let mut checked = 0;
    for s in 0..540u64 {
        if s % 20 == 0 {
            f.insert_due(&mut sim).unwrap();
            let due = 1.9 * sim.time_s();
            assert!(
                (f.created_kg() - due).abs() <= m * (1.0 + 1e-9),
                "t {} s: created {} kg, due {due} kg",
                sim.time_s(),
                f.created_kg()
            );
            checked += 1;
        }
        sim.step().unwrap();
    }
    assert!(
        checked > 20 && f.created_kg() > 3.5e-3,
        "{}",
        f.created_kg()
    );
    let all: f64 = sim.particles().mass.iter().sum();
    assert!((all - f.created_kg()).abs() < 1e-12, "{all}");
    // every sphere was created inside the region
    let p = sim.particles();
    assert!(p.position.iter().all(|x| x[2] > 0.1));
}

/// Spheres resting apart on a floor: a region around them reports their mass, a near-zero mean
/// speed and a total contact force equal to their weight; a region beside them reports nothing.
#[test]
fn monitored_region_reports_mass_speed_and_contact_force() {
    let floor = Wall::plane("floor", [0.0; 3], [0.0, 0.0, 1.0], 1).unwrap();
    let init: Vec<ParticleInit> = (0..9)
        .map(|k| {
            let (i, j) = ((k % 3) as f64, (k / 3) as f64);
            ParticleInit::at_rest([4.0 * R * i, 4.0 * R * j, R * 1.01], R, 0)
        })
        .collect();
    let cfg = SimConfig {
        time_step: TimeStep::Fixed(3.7564e-6),
        domain_lo: [-0.02; 3],
        domain_hi: [0.02; 3],
        ..SimConfig::default()
    };
    let mut sim = Simulation::new(cfg, MaterialTable::study(), &init, vec![floor]).unwrap();
    sim.run_steps(40_000).unwrap();
    let around = Region {
        lo: [-R * 2.0, -R * 2.0, 0.0],
        hi: [R * 10.0, R * 10.0, 4.0 * R],
    };
    let s = sample_region(&sim, &around);
    let m = urea_mass_kg(R);
    assert_eq!(s.count, 9);
    assert!((s.mass_kg / (9.0 * m) - 1.0).abs() < 1e-12, "{s:?}");
    assert!(s.mean_speed_m_per_s < 1e-4, "{s:?}");
    let weight = 9.0 * m * 9.81;
    assert!(
        (s.total_contact_force_n / weight - 1.0).abs() < 0.01,
        "total contact force {} N vs weight {weight} N",
        s.total_contact_force_n
    );
    let beside = Region {
        lo: [0.01, 0.01, 0.0],
        hi: [0.02, 0.02, 0.01],
    };
    let e = sample_region(&sim, &beside);
    assert_eq!((e.count, e.mass_kg, e.total_contact_force_n), (0, 0.0, 0.0));
}

fn mesh_of(w: &Wall) -> &TriMesh {
    match &w.shape {
        Shape::Mesh(m) => m,
        other => panic!("{} is not a mesh: {other:?}", w.name),
    }
}

/// The study's hopper: inside 300 × 200 mm, floor with a 50 mm outlet, and below it a wheel of
/// 80 mm diameter with 6 flutes 60° apart, turning about its axis.
#[test]
fn hopper_geometry_is_the_studys() {
    let spec = HopperSpec::default();
    assert_eq!(
        (
            spec.length_m,
            spec.width_m,
            spec.height_m,
            spec.outlet_diameter_m
        ),
        (0.3, 0.2, 0.25, 0.05)
    );
    assert_eq!((spec.wheel_diameter_m, spec.flutes), (0.08, 6));
    let walls = hopper_walls(&spec, 1).unwrap();
    let floor = walls.iter().find(|w| w.name == "hopper floor").unwrap();
    // the hole: the innermost floor vertices lie on a 25 mm circle, and nothing inside it
    let rmin = mesh_of(floor)
        .triangles()
        .iter()
        .flatten()
        .map(|v| (v[0] * v[0] + v[1] * v[1]).sqrt())
        .fold(f64::INFINITY, f64::min);
    assert!((rmin - 0.025).abs() < 1e-9, "outlet radius {rmin}");
    // the side walls bound 300 × 200 mm
    for (name, x) in [("hopper x-", -0.15), ("hopper x+", 0.15)] {
        let w = walls.iter().find(|w| w.name == name).unwrap();
        match &w.shape {
            Shape::Plane { point, .. } => assert!((point[0] - x).abs() < 1e-12),
            other => panic!("{other:?}"),
        }
    }
    let wheel = walls.iter().find(|w| w.name == "wheel").unwrap();
    let rot = wheel.motion.rotation.expect("the wheel turns");
    let c = rot.center;
    let mut tips = vec![];
    for v in mesh_of(wheel).triangles().iter().flatten() {
        let (dx, dz) = (v[0] - c[0], v[2] - c[2]);
        let r = (dx * dx + dz * dz).sqrt();
        assert!(r <= 0.04 + 1e-12, "vertex outside the 80 mm wheel: {r}");
        if (r - 0.04).abs() < 1e-9 {
            let a = dz.atan2(dx).to_degrees().rem_euclid(360.0);
            if !tips.iter().any(|t: &f64| (t - a).abs() < 1e-6) {
                tips.push(a);
            }
        }
    }
    tips.sort_by(|a, b| a.total_cmp(b));
    assert_eq!(tips.len(), 6, "flute tips at {tips:?}");
    for w in tips.windows(2) {
        assert!((w[1] - w[0] - 60.0).abs() < 1e-6, "{tips:?}");
    }
    // below the floor, clear of it
    assert!(c[2] + 0.04 < 0.0);
    assert_eq!(fluted_wheel(0.08, 0.05, 6).unwrap().len(), 12);
}

/// Bad set-up input gives one-line errors naming what to change.
#[test]
fn bad_setup_input_is_named() {
    let region = Region {
        lo: [0.0; 3],
        hi: [0.01; 3],
    };
    let e = Factory::new(region, R, 0, 0.95, f64::NAN, [0.0; 3], 1)
        .unwrap_err()
        .to_string();
    assert!(e.contains("rate_kg_per_s"), "{e}");
    let e = Factory::new(region, R, 0, -1.0, 1.9, [0.0; 3], 1)
        .unwrap_err()
        .to_string();
    assert!(e.contains("total_mass_kg"), "{e}");
    // a simulation that starts empty has no particle to take a Rayleigh step from
    let e = Simulation::new(SimConfig::default(), MaterialTable::study(), &[], vec![])
        .unwrap_err()
        .to_string();
    assert!(e.contains("Fixed"), "{e}");
    // a factory particle above the fixed step's Rayleigh limit is refused
    let cfg = SimConfig {
        time_step: TimeStep::Fixed(1.5e-5),
        domain_lo: [-0.1; 3],
        domain_hi: [0.1; 3],
        ..SimConfig::default()
    };
    let mut sim = Simulation::new(cfg, MaterialTable::study(), &[], vec![]).unwrap();
    let e = sim
        .add_particles(&[ParticleInit::at_rest([0.0; 3], 0.5e-3, 0)])
        .unwrap_err();
    assert!(matches!(e, SimError::StepTooLarge { .. }), "{e}");
    // a degenerate triangle in an STL is named by index
    let tri = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
    let flat = [[0.0, 0.0, 0.0], [1.0, 1.0, 0.0], [2.0, 2.0, 0.0]];
    let stl = TriMesh::new("ok", vec![tri]).unwrap().to_binary_stl();
    // binary STL: 80-byte header, u32 count, then 50 bytes a triangle (normal, 3 vertices, attr)
    let mut with_flat = stl[..84].to_vec();
    with_flat[80..84].copy_from_slice(&2u32.to_le_bytes());
    with_flat.extend_from_slice(&stl[84..]);
    with_flat.extend_from_slice(&[0u8; 12]);
    for v in flat {
        for c in v {
            with_flat.extend_from_slice(&(c as f32).to_le_bytes());
        }
    }
    with_flat.extend_from_slice(&[0, 0]);
    let e = TriMesh::parse_stl("hopper.stl", &with_flat, 1.0)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("hopper.stl") && e.contains("triangle 1") && e.contains("degenerate"),
        "{e}"
    );
}
