//! The twin (issue 15) at CI size: the scaled hopper conserves mass and lets particles out only
//! through the metering box's window; the wheel turns and the hopper vibrates as the case says
//! (closed forms written here); a prediction records what it simulated; the cache key rounds
//! the excitation within its tolerance and splits beyond it; bad cases are refused with their
//! kind; the exported LIGGGHTS deck parses back (meshes as STL, the charge, the materials); and,
//! where LIGGGHTS is installed (required under CI), its smoke run on 2 ranks reads back the
//! mass the deck inserts.

use std::f64::consts::PI;
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;

use rig_config::treatment::study_treatments;
use sim_twin::geometry::Shape;
use sim_twin::twin::liggghts::{self, DeckOptions, LiggghtsRun};
use sim_twin::twin::{
    predict, Excitation, Model, Progress, RunControl, Scale, TwinCase, TwinErrorKind, TwinGeometry,
};
use sim_twin::TriMesh;

fn ci() -> TwinCase {
    TwinCase::ci(&study_treatments()[0])
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("sim-twin-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// The enclosure as documented (TwinGeometry's fields, written out here): the hopper cavity
/// (taper from the bottom square to the full section, slice walls) and the metering box
/// (duct narrowing to the slot, then the shell's circle about the wheel's axis, end plates).
struct Enclosure {
    g: TwinGeometry,
    /// Axis height: below the duct by the slot edge's height on the shell circle.
    zc: f64,
    rh: f64,
}

impl Enclosure {
    fn new(g: TwinGeometry) -> Self {
        let rh = 0.5 * g.wheel_diameter_m + g.clearance_m;
        let rs = 0.5 * g.slot_width_m;
        let zc = -g.duct_height_m - (rh * rh - rs * rs).sqrt();
        Self { g, zc, rh }
    }
    fn axis_polar(&self, p: [f64; 3]) -> (f64, f64) {
        let (x, z) = (p[0], p[2] - self.zc);
        ((x * x + z * z).sqrt(), z.atan2(x).to_degrees())
    }
    /// Is a particle centre at `p` inside (with `tol` for contact overlaps)?
    fn inside(&self, p: [f64; 3], tol: f64) -> bool {
        let g = &self.g;
        let half_w = g.slice_width_m.map_or(0.5 * g.hopper_width_m, |w| 0.5 * w);
        if p[1].abs() > half_w + tol {
            return false;
        }
        let (x, z) = (p[0].abs(), p[2]);
        if z >= -tol {
            let u = (z / g.taper_height_m).clamp(0.0, 1.0);
            let b = 0.5 * g.bottom_side_m;
            let hx = b + (0.5 * g.hopper_length_m - b) * u;
            let hy = b + (0.5 * g.hopper_width_m - b) * u;
            return z <= g.hopper_height_m + tol && x <= hx + tol && p[1].abs() <= hy + tol;
        }
        let ly = (0.5 * g.outlet_diameter_m).min(half_w);
        if p[1].abs() > ly + tol {
            return false;
        }
        if z >= -g.duct_height_m {
            let f = -z / g.duct_height_m;
            let half = 0.5 * g.outlet_diameter_m * (1.0 - f) + 0.5 * g.slot_width_m * f;
            if x <= half + tol {
                return true;
            }
        }
        self.axis_polar(p).0 <= self.rh + tol
    }
}

/// Mass conservation (loaded = in the model + discharged, at every check) and the only way out:
/// every particle that leaves the enclosure does so through the exit window (its last position
/// inside lies in the window's sector, out at the wheel's rim), and every particle the engine
/// removes had left that way first.
#[test]
fn ci_slice_conserves_mass_and_lets_particles_out_only_through_the_window() {
    let case = ci();
    let mut m = Model::new(&case).unwrap();
    let enc = Enclosure::new(case.geometry);
    let r = m.scaling.particle_radius_m;
    let n = m.sim.particles().len();
    let loaded: f64 = m.sim.particles().mass.iter().sum();
    assert!((loaded - 1e-3 * case.charge_g).abs() < m.scaling.particle_mass_kg);
    let (w0, w1) = case.geometry.exit_window_deg;
    let mut out = vec![false; n];
    let mut last_inside = m.sim.particles().position.clone();
    let mut left = 0usize;
    let mut check = |m: &Model| {
        let p = m.sim.particles();
        let active: f64 = (0..n).filter(|&i| p.active[i]).map(|i| p.mass[i]).sum();
        let removed = m.sim.counters().removed_mass_kg;
        assert!(
            (active + removed - loaded).abs() <= 1e-12 * loaded,
            "mass: {active} + {removed} != {loaded}"
        );
        for i in 0..n {
            let id = p.id[i] as usize;
            if !p.active[i] {
                assert!(
                    out[id],
                    "particle {id} removed without leaving by the window"
                );
                continue;
            }
            let inside = enc.inside(p.position[i], 0.5 * r);
            if inside && !out[id] {
                last_inside[id] = p.position[i];
            } else if !inside && !out[id] {
                let (rad, th) = enc.axis_polar(last_inside[id]);
                assert!(
                    th > w0 - 15.0 && th < w1 + 15.0 && rad > 0.5 * case.geometry.wheel_diameter_m - 2.0 * r,
                    "particle {id} left at {:?} (last inside at r {rad:.4} m, {th:.1} deg), not by the window ({w0}..{w1} deg)",
                    p.position[i]
                );
                out[id] = true;
                left += 1;
            }
        }
    };
    // settle (no motion, nothing may leave), then 1 s of metering at 60 r/min under vibration
    for _ in 0..150 {
        m.sim.run_steps(20).unwrap();
        check(&m);
    }
    assert_eq!(
        m.sim.counters().removed,
        0,
        "nothing leaves before metering"
    );
    m.start_metering().unwrap();
    let steps = (case.duration_s / m.sim.dt_s()).round() as u64;
    for _ in 0..steps / 20 {
        m.sim.run_steps(20).unwrap();
        check(&m);
    }
    let c = m.sim.counters();
    assert!(c.removed > 10, "the wheel meters particles out: {c:?}");
    assert!(left >= c.removed as usize);
}

/// The wheel turns at the case's speed from its rest angle, and the hopper, the box and the
/// wheel vibrate together from zero displacement, when metering starts at t0.
#[test]
fn wheel_and_vibration_start_at_rest_and_move_as_the_case_says() {
    let case = TwinCase {
        excitation: Excitation {
            frequency_hz: 58.25,
            amplitude_mm: 1.2,
            direction: [0.0, 0.0, 1.0],
        },
        metering_rpm: 30.0,
        ..ci()
    };
    let mut m = Model::new(&case).unwrap();
    m.sim.run_steps(37).unwrap();
    let t0 = m.sim.time_s();
    m.start_metering().unwrap();
    let w = 30.0 * 2.0 * PI / 60.0;
    let zc = Enclosure::new(case.geometry).zc;
    let (a, om) = (1.2e-3, 2.0 * PI * 58.25);
    for (k, wall) in m.sim.walls().iter().enumerate() {
        let s = wall.motion.translation.unwrap();
        assert_eq!(s.direction, [0.0, 0.0, 1.0]);
        assert_eq!((s.amplitude_m, s.frequency_hz), (a, 58.25));
        // displacement A sin(ω (t − t0)): zero at t0, velocity A ω there
        assert!((s.phase_rad + om * t0).abs() < 1e-9, "wall {k} phase");
        for tau in [0.0, 0.003, 0.011] {
            let pose = wall.motion.pose(t0 + tau);
            let p = [0.01, 0.0, zc + 0.02];
            let v = pose.velocity_at(p);
            let vz = a * om * (om * tau).cos();
            if k < 2 {
                assert!(
                    (v[2] - vz).abs() < 1e-9 && v[0].abs() < 1e-12,
                    "wall {k}: {v:?}"
                );
            } else {
                // wheel: ω about +y through the (vibrating) axis; at p the turning part is
                // ω × (p − axis point) = (ω·dz, 0, −ω·dx)
                let zc_now = zc + a * (om * tau).sin();
                let want = [w * (p[2] - zc_now), 0.0, vz - w * p[0]];
                for c in 0..3 {
                    assert!(
                        (v[c] - want[c]).abs() < 1e-9,
                        "wheel at {tau}: {v:?} vs {want:?}"
                    );
                }
            }
        }
    }
    // the wheel's mesh is the rest mesh turned back by ω t0 about its axis, so that the
    // engine's angle ω t puts it at rest angle at t0
    let Shape::Mesh(turned) = &m.sim.walls()[2].shape else {
        panic!("wheel is a mesh");
    };
    let rest = m.meshes.wheel.triangles();
    let (s, c) = (-w * t0).sin_cos();
    for (tr, tt) in rest.iter().zip(turned.triangles()) {
        for (v, u) in tr.iter().zip(tt) {
            let (dx, dz) = (v[0], v[2] - zc);
            // rotation about +y by θ: x' = x cos θ + z sin θ, z' = −x sin θ + z cos θ
            let want = [dx * c + dz * s, v[1], -dx * s + dz * c + zc];
            for k in 0..3 {
                assert!((u[k] - want[k]).abs() < 1e-12, "{u:?} vs {want:?}");
            }
        }
    }
    // at rest: 6 teeth, tips on the 40 mm radius, centred 60° apart from the top
    let tips: Vec<f64> = rest
        .iter()
        .flatten()
        .filter(|v| ((v[0].powi(2) + (v[2] - zc).powi(2)).sqrt() - 0.040).abs() < 1e-9)
        .map(|v| (v[2] - zc).atan2(v[0]).to_degrees().rem_euclid(360.0))
        .collect();
    for k in 0..6 {
        let centre = 90.0 + 60.0 * k as f64;
        let near = |d: f64| {
            tips.iter()
                .any(|t| ((t - d + 540.0) % 360.0 - 180.0).abs() < 1e-6)
        };
        assert!(
            near(centre - 15.0) && near(centre + 15.0),
            "tooth {k} edges at {centre}±15°"
        );
    }
}

/// A prediction records what it simulated: the quantised excitation, its key, particles × mass
/// as the charge, predicted + retained = inserted, a rate curve that integrates to the predicted
/// mass, the steps of settling and metering; progress is reported and a set cancel flag stops
/// the run with its kind.
#[test]
fn prediction_records_what_it_simulated_and_cancels() {
    let mut case = ci();
    case.duration_s = 0.4;
    case.settle_max_s = 0.3;
    case.excitation.frequency_hz = 58.3;
    let mut calls = Vec::new();
    let mut seen = |p: &Progress| calls.push(p.fraction);
    let p = predict(
        &case,
        RunControl {
            threads: 2,
            cancel: None,
            progress: Some(&mut seen),
        },
    )
    .unwrap();
    let q = case.quantised();
    assert_eq!(p.excitation, q.excitation);
    assert_eq!(p.excitation.frequency_hz, 58.25);
    assert_eq!(p.cache_key, case.cache_key().to_string());
    let m = p.scaling.particle_mass_kg;
    assert!((p.inserted_mass_g - 1e3 * m * p.particles as f64).abs() < 1e-9);
    assert!((p.predicted_mass_g + p.retained_mass_g - p.inserted_mass_g).abs() < 1e-9);
    let integral: f64 = p
        .rate_curve
        .iter()
        .zip(bin_widths(&p.rate_curve, p.duration_s))
        .map(|(r, w)| r.rate_g_per_s * w)
        .sum();
    assert!((integral - p.predicted_mass_g).abs() < 1e-9, "{integral}");
    let dt = p.scaling.time_step_s;
    assert!((p.duration_s - 0.4).abs() <= dt);
    assert_eq!(
        p.steps,
        (p.settle_s / dt).round() as u64 + (p.duration_s / dt).round() as u64
    );
    assert_eq!(p.threads, 2);
    assert!(calls.windows(2).all(|w| w[1] >= w[0]) && calls.last() == Some(&1.0));
    let stop = AtomicBool::new(true);
    let e = predict(
        &case,
        RunControl {
            threads: 1,
            cancel: Some(&stop),
            progress: None,
        },
    )
    .unwrap_err();
    assert_eq!(e.kind(), TwinErrorKind::Cancelled, "{e}");
}

/// Widths of the rate curve's bins from their middles (the first starts at 0).
fn bin_widths(r: &[sim_twin::twin::RatePoint], end_s: f64) -> Vec<f64> {
    let mut edge = 0.0;
    r.iter()
        .map(|p| {
            let w = 2.0 * (p.t_s - edge);
            edge += w;
            assert!(edge <= end_s + 1e-9);
            w
        })
        .collect()
}

/// FNV-1a 64, written out here as the reference for the key's hash.
fn fnv1a(text: &str) -> u64 {
    text.bytes().fold(0xcbf29ce484222325, |h, b| {
        (h ^ b as u64).wrapping_mul(0x100000001b3)
    })
}

/// The cache key: the same for excitations within the tolerance (0.25 Hz, 0.02 mm, 0.05 of the
/// unit direction, 0.5 r/min, ±d), different beyond it or for any other input; its hash is
/// FNV-1a of its text, shown as tw1-<16 hex>.
#[test]
fn cache_key_is_stable_within_tolerance_and_splits_beyond() {
    let base = TwinCase::for_treatment(&study_treatments()[0]);
    let with = |f: f64, a: f64, d: [f64; 3], rpm: f64| TwinCase {
        excitation: Excitation {
            frequency_hz: f,
            amplitude_mm: a,
            direction: d,
        },
        metering_rpm: rpm,
        ..base.clone()
    };
    let k0 = with(58.33, 1.2, [0.0, 0.0, 1.0], 30.0).cache_key();
    assert_eq!(k0.hash, fnv1a(&k0.text));
    let shown = k0.to_string();
    assert!(shown.starts_with("tw1-") && shown.len() == 20, "{shown}");
    for same in [
        with(58.35, 1.2, [0.0, 0.0, 1.0], 30.0),
        with(58.33, 1.205, [0.0, 0.0, 1.0], 30.0),
        with(58.33, 1.2, [0.01, 0.0, 1.0], 30.0),
        with(58.33, 1.2, [0.0, 0.0, -2.0], 30.0),
        with(58.33, 1.2, [0.0, 0.0, 1.0], 30.2),
    ] {
        assert_eq!(same.cache_key(), k0, "{:?}", same.excitation);
    }
    for other in [
        with(58.7, 1.2, [0.0, 0.0, 1.0], 30.0),
        with(58.33, 1.25, [0.0, 0.0, 1.0], 30.0),
        with(58.33, 1.2, [0.2, 0.0, 1.0], 30.0),
        with(58.33, 1.2, [0.0, 0.0, 1.0], 31.0),
        TwinCase {
            seed: 2,
            ..with(58.33, 1.2, [0.0, 0.0, 1.0], 30.0)
        },
        TwinCase {
            scale: Scale {
                coarse_graining: 3.5,
                ..Scale::RIG
            },
            ..with(58.33, 1.2, [0.0, 0.0, 1.0], 30.0)
        },
    ] {
        assert_ne!(other.cache_key(), k0, "{:?}", other.excitation);
    }
    let mut mat = with(58.33, 1.2, [0.0, 0.0, 1.0], 30.0);
    mat.materials.particle_particle.rolling_friction = 0.4;
    assert_ne!(mat.cache_key(), k0);
    // no vibration: one key whatever the (unused) direction
    assert_eq!(
        with(0.0, 0.0, [1.0, 0.0, 0.0], 30.0).cache_key(),
        with(0.0, 0.0, [0.0, 0.0, 1.0], 30.0).cache_key()
    );
}

/// Bad cases: one-line errors with their kind, before anything runs.
#[test]
fn bad_cases_are_refused_with_their_kind() {
    let e = TwinCase::for_treatment_name("58Hz").unwrap_err();
    assert_eq!(e.kind(), TwinErrorKind::UnknownTreatment);
    let base = ci();
    let exc = |f: f64, a: f64, d: [f64; 3]| TwinCase {
        excitation: Excitation {
            frequency_hz: f,
            amplitude_mm: a,
            direction: d,
        },
        ..base.clone()
    };
    for (case, kind, says) in [
        (
            exc(100.0, 1.0, [0.0, 0.0, 1.0]),
            TwinErrorKind::ExcitationOutOfRange,
            "100 Hz",
        ),
        (
            exc(50.0, 3.0, [0.0, 0.0, 1.0]),
            TwinErrorKind::ExcitationOutOfRange,
            "3 mm",
        ),
        // (2π·70)²·2 mm = 39 g
        (
            exc(70.0, 2.0, [0.0, 0.0, 1.0]),
            TwinErrorKind::ExcitationOutOfRange,
            "g peak",
        ),
        (
            exc(50.0, 0.0, [0.0, 0.0, 1.0]),
            TwinErrorKind::ExcitationOutOfRange,
            "both",
        ),
        (
            exc(50.0, 1.0, [0.0, 0.0, 0.0]),
            TwinErrorKind::ExcitationOutOfRange,
            "direction",
        ),
        (
            exc(f64::NAN, 1.0, [0.0, 0.0, 1.0]),
            TwinErrorKind::ExcitationOutOfRange,
            "NaN",
        ),
        (
            TwinCase {
                metering_rpm: 500.0,
                ..base.clone()
            },
            TwinErrorKind::ExcitationOutOfRange,
            "metering speed",
        ),
        (
            // 50 mm / (6 × 1.695 mm) = 4.92 diameters
            TwinCase {
                scale: Scale {
                    coarse_graining: 6.0,
                    ..Scale::RIG
                },
                geometry: TwinGeometry::default(),
                ..base.clone()
            },
            TwinErrorKind::ScaleTooCoarse,
            "Beverloo",
        ),
        (
            // 12 mm / (5 × 1.695 mm) = 1.42 diameters deep
            TwinCase {
                scale: Scale {
                    coarse_graining: 5.0,
                    ..Scale::RIG
                },
                geometry: TwinGeometry::default(),
                ..base.clone()
            },
            TwinErrorKind::ScaleTooCoarse,
            "flutes",
        ),
        (
            TwinCase {
                scale: Scale {
                    coarse_graining: 0.5,
                    ..Scale::RIG
                },
                ..base.clone()
            },
            TwinErrorKind::InvalidCase,
            "coarse-graining",
        ),
        (
            TwinCase {
                scale: Scale {
                    shear_modulus_factor: 0.0,
                    ..Scale::RIG
                },
                ..base.clone()
            },
            TwinErrorKind::InvalidCase,
            "shear-modulus",
        ),
        (
            TwinCase {
                duration_s: -1.0,
                ..base.clone()
            },
            TwinErrorKind::InvalidCase,
            "duration_s",
        ),
    ] {
        let e = case.check().unwrap_err();
        assert_eq!(e.kind(), kind, "{e}");
        assert!(e.to_string().contains(says), "{e}");
        assert!(!e.to_string().contains('\n'), "one line: {e}");
    }
    // a charge the hopper cannot hold is refused when the model is built
    let big = TwinCase {
        charge_g: 4000.0,
        ..base
    };
    let e = Model::new(&big).err().unwrap();
    assert_eq!(e.kind(), TwinErrorKind::InvalidCase);
    assert!(e.to_string().contains("holds"), "{e}");
}

/// The numbers after `key` on the first input line (not a comment) holding it.
fn numbers_after(text: &str, key: &str) -> Vec<f64> {
    let line = text
        .lines()
        .find(|l| !l.starts_with('#') && l.contains(key))
        .unwrap_or_else(|| panic!("no line with {key}"));
    let rest = &line[line.find(key).unwrap_or(0) + key.len()..];
    rest.split_whitespace()
        .filter_map(|w| w.parse().ok())
        .collect()
}

/// The exported deck parses back: its three meshes are STL with the meshes' triangles, its
/// data file holds the charge (particles × ρ π d³ / 6 = the charge within one particle), and
/// the input's materials, step, motion and skin equal the case's.
#[test]
fn exported_deck_parses_back_to_the_case() {
    let mut case = ci();
    case.excitation.direction = [0.0, 0.6, 0.8];
    let dir = tmp("deck");
    let m = liggghts::export_deck(&case, &DeckOptions::default(), &dir).unwrap();
    let meshes = case.quantised().geometry.meshes().unwrap();
    for (name, mesh) in meshes.named() {
        let stl = TriMesh::read_stl(&dir.join(format!("meshes/{name}.stl")), 1.0).unwrap();
        assert_eq!(stl.len(), mesh.len(), "{name}");
        for (a, b) in stl.triangles().iter().zip(mesh.triangles()) {
            for (u, v) in a.iter().zip(b) {
                for k in 0..3 {
                    assert!((u[k] - v[k]).abs() < 1e-9, "{name}");
                }
            }
        }
    }
    // the charge
    let data = std::fs::read_to_string(dir.join("particles.data")).unwrap();
    let atoms: Vec<Vec<f64>> = data
        .lines()
        .skip_while(|l| l.trim() != "Atoms")
        .skip(1)
        .filter(|l| !l.trim().is_empty())
        .map(|l| l.split_whitespace().map(|w| w.parse().unwrap()).collect())
        .collect();
    assert_eq!(atoms.len(), m.particles);
    let mass_kg: f64 = atoms.iter().map(|a| a[3] * PI / 6.0 * a[2].powi(3)).sum();
    let one = 1236.0 * PI / 6.0 * (2.0 * 3.0 * 0.8475e-3f64).powi(3);
    assert!((1e3 * mass_kg - m.inserted_mass_g).abs() < 1e-9 * m.inserted_mass_g);
    assert!((mass_kg - 1e-3 * case.charge_g).abs() <= one);
    // the materials and the run
    let deck = std::fs::read_to_string(dir.join("in.twin")).unwrap();
    let c = &case.materials;
    let e = |g: f64, nu: f64| 2.0 * 0.01 * g * (1.0 + nu);
    let close = |a: &[f64], b: &[f64]| {
        a.len() == b.len()
            && a.iter()
                .zip(b)
                .all(|(x, y)| (x - y).abs() <= 1e-12 * y.abs())
    };
    let ym = numbers_after(&deck, "youngsModulus");
    assert!(
        close(
            &ym,
            &[
                e(c.particle.shear_modulus_pa, c.particle.poisson_ratio),
                e(c.wall.shear_modulus_pa, c.wall.poisson_ratio)
            ]
        ),
        "{ym:?}"
    );
    assert!(close(&numbers_after(&deck, "poissonsRatio"), &[0.4, 0.45]));
    assert!(close(
        &numbers_after(&deck, "coefficientRestitution"),
        &[2.0, 0.39, 0.24, 0.24, 0.24]
    ));
    assert!(close(
        &numbers_after(&deck, "coefficientFriction"),
        &[2.0, 0.30, 0.57, 0.57, 0.57]
    ));
    // cdt's R* torque: the particle-particle coefficient doubled to give EDEM's
    assert!(close(
        &numbers_after(&deck, "coefficientRollingFriction"),
        &[2.0, 0.98, 0.21, 0.21, 0.21]
    ));
    assert!(close(&numbers_after(&deck, "timestep"), &[m.time_step_s]));
    assert!(close(
        &numbers_after(&deck, "neighbor"),
        &[m.scaling.skin_m]
    ));
    assert!(deck.contains("soft_particles yes") && !deck.contains("hard_particles yes"));
    let a = 1.2e-3;
    assert!(close(
        &numbers_after(&deck, "mesh hopper wiggle"),
        &[0.0, 0.6 * a, 0.8 * a, 1.0 / 58.25]
    ));
    let rot = numbers_after(&deck, "rotate origin");
    let zc = Enclosure::new(case.geometry).zc;
    assert!(close(&rot, &[0.0, 0.0, zc, 0.0, 1.0, 0.0, 1.0]), "{rot:?}");
    assert!(!deck.contains("cohesion"), "no surface energy, no cohesion");
    // a folder with something in it is refused, and left alone
    let e = liggghts::export_deck(&case, &DeckOptions::default(), &dir).unwrap_err();
    assert_eq!(e.kind(), TwinErrorKind::Io);
    assert!(dir.join("in.twin").is_file());
    let _ = std::fs::remove_dir_all(&dir);
}

/// Missing tools name what to install; a deck's output that is missing or truncated is a
/// BadOutput error (the reader on written outputs, no LIGGGHTS needed).
#[test]
fn missing_liggghts_and_bad_output_are_one_line_errors() {
    let empty = tmp("empty-path");
    std::fs::create_dir_all(&empty).unwrap();
    for ranks in [1, 2] {
        let e = liggghts::find_tools(empty.as_os_str(), ranks).unwrap_err();
        assert_eq!(e.kind(), TwinErrorKind::MissingTool);
        assert!(
            e.to_string()
                .contains("apt-get install liggghts openmpi-bin"),
            "{e}"
        );
    }
    let mut case = ci();
    case.duration_s = 0.2;
    let dir = tmp("bad-output");
    let m = liggghts::export_deck(&case, &DeckOptions::default(), &dir).unwrap();
    let e = liggghts::read_run(&dir, 1, 0.0).unwrap_err();
    assert_eq!(e.kind(), TwinErrorKind::BadOutput, "{e}");
    // a log and a table cut short: the run ended early
    let out = dir.join("out");
    std::fs::create_dir_all(&out).unwrap();
    let start = 1000;
    let every = m.sample_every_steps;
    std::fs::write(
        out.join("log.liggghts"),
        format!(
            "LIGGGHTS (Version test)\nINSERTED_KG {} ATOMS {}\nMETERING_START {start}\n",
            1e-3 * m.inserted_mass_g,
            m.particles
        ),
    )
    .unwrap();
    std::fs::write(
        out.join("discharge.txt"),
        format!(
            "step t_s discharged_kg atoms mean_speed_m_per_s\n{} 0.05 0 {} 0.1\n",
            start + every,
            m.particles
        ),
    )
    .unwrap();
    let e = liggghts::read_run(&dir, 1, 0.0).unwrap_err();
    assert_eq!(e.kind(), TwinErrorKind::BadOutput);
    assert!(e.to_string().contains("METERING_END"), "{e}");
    // the whole run: read back into a prediction
    let end = start + m.metering_steps;
    let t_end = m.metering_steps as f64 * m.time_step_s;
    let mut table = String::from("step t_s discharged_kg atoms mean_speed_m_per_s\n");
    for k in 1..=m.metering_steps / every {
        table.push_str(&format!(
            "{} {} {} {} 0.1\n",
            start + k * every,
            (k * every) as f64 * m.time_step_s,
            1e-4 * k as f64,
            m.particles
        ));
    }
    std::fs::write(out.join("discharge.txt"), &table).unwrap();
    let log = format!(
        "LIGGGHTS (Version test)\nINSERTED_KG {} ATOMS {}\nMETERING_START {start}\nMETERING_END {end} {t_end} 0.0005 {} 0.1\n",
        1e-3 * m.inserted_mass_g,
        m.particles,
        m.particles
    );
    std::fs::write(out.join("log.liggghts"), &log).unwrap();
    let p = liggghts::read_run(&dir, 2, 12.5).unwrap();
    assert_eq!(p.predicted_mass_g, 0.5);
    assert_eq!((p.threads, p.wall_s, p.particles), (2, 12.5, m.particles));
    assert_eq!(p.cache_key, case.cache_key().to_string());
    // a garbled row
    std::fs::write(out.join("discharge.txt"), table.replace(" 0.1\n", " x\n")).unwrap();
    let e = liggghts::read_run(&dir, 2, 0.0).unwrap_err();
    assert_eq!(e.kind(), TwinErrorKind::BadOutput);
    assert!(e.to_string().contains("discharge.txt:2"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_dir_all(&empty);
}

fn have_liggghts() -> bool {
    let path = std::env::var_os("PATH").unwrap_or_default();
    match liggghts::find_tools(&path, 2) {
        Ok(_) => true,
        Err(e) => {
            assert!(
                std::env::var_os("CI").is_none(),
                "CI is set but LIGGGHTS cannot run: {e}; .ci/run installs liggghts and openmpi-bin"
            );
            eprintln!("SKIPPED: {e}");
            false
        }
    }
}

/// LIGGGHTS on 2 ranks runs the exported deck's smoke case and reports the mass it read: the
/// data file's particles × ρ π d³ / 6, nothing discharged after 300 steps.
#[test]
fn liggghts_smoke_run_on_two_ranks_reads_back_the_inserted_mass() {
    if !have_liggghts() {
        return;
    }
    let dir = tmp("smoke");
    let m = liggghts::export_deck(&ci(), &DeckOptions::default(), &dir).unwrap();
    let s = liggghts::smoke_deck(
        &dir,
        &LiggghtsRun {
            ranks: 2,
            dumps: false,
        },
    )
    .unwrap();
    let data = std::fs::read_to_string(dir.join("particles.data")).unwrap();
    let mass_g: f64 = 1e3
        * data
            .lines()
            .skip_while(|l| l.trim() != "Atoms")
            .skip(1)
            .filter(|l| !l.trim().is_empty())
            .map(|l| {
                let w: Vec<f64> = l.split_whitespace().map(|w| w.parse().unwrap()).collect();
                w[3] * PI / 6.0 * w[2].powi(3)
            })
            .sum::<f64>();
    assert!(
        (s.inserted_mass_g - mass_g).abs() < 1e-6 * mass_g,
        "{s:?} vs {mass_g}"
    );
    assert_eq!(s.particles, m.particles);
    assert!(s.discharged_mass_g.abs() < 1e-9, "{s:?}");
    assert_eq!(s.steps, liggghts::SMOKE_STEPS);
    assert!(
        s.engine_version.contains("LIGGGHTS"),
        "{}",
        s.engine_version
    );
    let _ = std::fs::remove_dir_all(&dir);
}
