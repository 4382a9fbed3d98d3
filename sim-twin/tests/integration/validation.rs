//! Validation of the contact laws against their analytical results (issue 5), each with its
//! tolerance. All run in well under a second or two in the debug test profile.

use crate::support::{on_threads, urea_mass_kg, R};
use sim_twin::{
    Interaction, Material, MaterialTable, ParticleInit, RollingModel, SimConfig, SimError,
    Simulation, TimeStep, Wall,
};

fn table(it_pp: Interaction, it_pw: Interaction) -> MaterialTable {
    let mut t = MaterialTable::study();
    t.set_interaction(0, 0, it_pp).unwrap();
    t.set_interaction(0, 1, it_pw).unwrap();
    t
}

fn cfg(dt: f64, rolling: RollingModel, gravity: bool) -> SimConfig {
    SimConfig {
        gravity_m_per_s2: if gravity { [0.0, 0.0, -9.81] } else { [0.0; 3] },
        time_step: TimeStep::Fixed(dt),
        domain_lo: [-0.05; 3],
        domain_hi: [0.05; 3],
        rolling,
        ..SimConfig::default()
    }
}

fn it(e: f64, mu: f64, mur: f64, gamma: f64) -> Interaction {
    Interaction {
        restitution: e,
        static_friction: mu,
        rolling_friction: mur,
        surface_energy_j_per_m2: gamma,
    }
}

/// Head-on impact of two urea spheres at relative speed `v`; returns (restitution, contact time).
fn pair_impact(e: f64, v: f64, dt: f64) -> (f64, f64) {
    let t = table(it(e, 0.3, 0.0, 0.0), Interaction::urea_pp());
    let gap = 1e-6;
    let a = ParticleInit {
        velocity: [0.5 * v, 0.0, 0.0],
        ..ParticleInit::at_rest([-R - gap, 0.0, 0.0], R, 0)
    };
    let b = ParticleInit {
        velocity: [-0.5 * v, 0.0, 0.0],
        ..ParticleInit::at_rest([R + gap, 0.0, 0.0], R, 0)
    };
    let mut sim = Simulation::new(cfg(dt, RollingModel::None, false), t, &[a, b], vec![]).unwrap();
    let mut in_contact = 0u64;
    let mut started = false;
    for _ in 0..200_000 {
        sim.step().unwrap();
        let p = sim.particles();
        let d = (p.position[1][0] - p.position[0][0]).abs();
        if d < 2.0 * R {
            in_contact += 1;
            started = true;
        } else if started {
            break;
        }
    }
    let p = sim.particles();
    // ids are kept; sorting may swap the two slots, so use the x order
    let (l, r) = if p.position[0][0] < p.position[1][0] {
        (0, 1)
    } else {
        (1, 0)
    };
    let rel = p.velocity[r][0] - p.velocity[l][0];
    (rel / v, in_contact as f64 * dt)
}

/// Hertz's elastic contact duration 2.87 (m*²/(R* E*² v))^{1/5}, s, of two urea spheres.
fn hertz_duration(v: f64) -> f64 {
    let (m_star, r_star, e_star) = urea_pair();
    2.8683 * (m_star * m_star / (r_star * e_star * e_star * v)).powf(0.2)
}

/// m*, R*, E* of two urea spheres, from Table 1 written out here (not from the engine).
fn urea_pair() -> (f64, f64, f64) {
    let (g, nu, rho) = (2.8e7, 0.4, 1236.0);
    let e = 2.0 * g * (1.0 + nu);
    let e_star = 1.0 / (2.0 * (1.0 - nu * nu) / e);
    let m = rho * 4.0 / 3.0 * std::f64::consts::PI * R.powi(3);
    (0.5 * m, 0.5 * R, e_star)
}

/// Reference for the damped Hertz contact (EDEM's / LIGGGHTS' Hertz–Mindlin normal law), by an
/// independent high-accuracy solution of its equation of motion
///   m* δ'' = −(4/3) E* √R* δ^{3/2} − 2√(5/6) (−β) √(2 E* √(R* δ) m*) δ',  β = ln e/√(ln²e + π²)
/// from δ = 0, δ' = v until δ returns to 0 (classical RK4, `n` steps per elastic Hertz time,
/// the exit crossing interpolated). Returns (restitution −δ'_end/v, contact duration s).
/// The damping term grows as δ^{1/4}, so unlike a linear dashpot the duration depends on e
/// (Antypov & Elliott 2011, EPL 93, 24003); this is the reference the engine must match.
fn damped_hertz_reference(e: f64, v: f64, n: usize) -> (f64, f64) {
    let (m_star, r_star, e_star) = urea_pair();
    let ln_e = e.ln();
    let beta = ln_e / (ln_e * ln_e + std::f64::consts::PI.powi(2)).sqrt();
    let k = 4.0 / 3.0 * e_star * r_star.sqrt();
    let c = -2.0 * (5.0f64 / 6.0).sqrt() * beta * (2.0 * e_star * r_star.sqrt() * m_star).sqrt();
    let acc = |d: f64, u: f64| {
        let d = d.max(0.0);
        -(k * d.powf(1.5) + c * d.powf(0.25) * u) / m_star
    };
    let h = hertz_duration(v) / n as f64;
    let (mut d, mut u, mut t) = (0.0f64, v, 0.0f64);
    loop {
        let (k1d, k1u) = (u, acc(d, u));
        let (k2d, k2u) = (u + 0.5 * h * k1u, acc(d + 0.5 * h * k1d, u + 0.5 * h * k1u));
        let (k3d, k3u) = (u + 0.5 * h * k2u, acc(d + 0.5 * h * k2d, u + 0.5 * h * k2u));
        let (k4d, k4u) = (u + h * k3u, acc(d + h * k3d, u + h * k3u));
        let dn = d + h / 6.0 * (k1d + 2.0 * k2d + 2.0 * k3d + k4d);
        let un = u + h / 6.0 * (k1u + 2.0 * k2u + 2.0 * k3u + k4u);
        if dn < 0.0 && t > 0.0 {
            let s = d / (d - dn);
            return (-(u + s * (un - u)) / v, t + s * h);
        }
        (d, u, t) = (dn, un, t + h);
    }
}

#[test]
fn damped_hertz_reference_is_converged_and_elastic_limit_is_hertz() {
    for &e in &[0.24, 0.39, 0.9, 1.0] {
        let (ea, ta) = damped_hertz_reference(e, 1.0, 20_000);
        let (eb, tb) = damped_hertz_reference(e, 1.0, 40_000);
        assert!(
            (ea / eb - 1.0).abs() < 1e-5 && (ta / tb - 1.0).abs() < 1e-5,
            "e {e}: {ea} {eb} {ta} {tb}"
        );
    }
    let (e1, t1) = damped_hertz_reference(1.0, 1.0, 40_000);
    assert!((e1 - 1.0).abs() < 1e-6, "{e1}");
    assert!((t1 / hertz_duration(1.0) - 1.0).abs() < 1e-3, "{t1}");
    // the damped contact lasts longer than Hertz's
    let (_, t24) = damped_hertz_reference(0.24, 1.0, 40_000);
    assert!(t24 > 1.05 * t1, "{t24} vs {t1}");
}

#[test]
fn normal_impact_restitution_within_1_percent() {
    for &e in &[0.24, 0.39, 0.9] {
        let (got, _) = pair_impact(e, 1.0, 2e-7);
        eprintln!("e {e}: dt 2e-7 s -> {got}");
        assert!((got / e - 1.0).abs() < 0.01, "e = {e}: got {got}");
    }
}

/// At the study's step (20 % of Rayleigh) the dashpot sees velocity Verlet's half-step
/// velocities, a lag of h/2 in a contact of ~15 steps: the restitution comes out a few percent
/// low for strong damping (documented in docs/dem.md), exact as h → 0 (test above).
#[test]
fn normal_impact_restitution_at_the_study_step() {
    for &(e, tol) in &[(0.24, 0.07), (0.39, 0.04), (0.9, 0.01)] {
        let (got, _) = pair_impact(e, 1.0, 3.7564e-6);
        eprintln!("e {e}: dt 3.76e-6 s -> {got}");
        assert!(
            got < e && (got / e - 1.0).abs() < tol,
            "e = {e}, dt 3.76e-6 s: got {got}"
        );
    }
}

#[test]
fn contact_duration_within_2_percent_of_damped_hertz() {
    for &v in &[0.3, 1.0] {
        for &e in &[0.24, 0.39, 0.9, 1.0] {
            let (_, tc) = pair_impact(e, v, 2e-7);
            let (_, want) = damped_hertz_reference(e, v, 20_000);
            eprintln!("e {e} v {v}: engine {tc:e} s, damped Hertz {want:e} s");
            assert!(
                (tc / want - 1.0).abs() < 0.02,
                "e = {e}, v = {v}: {tc} s vs damped Hertz {want} s"
            );
        }
        // e = 1: the classical Hertz duration itself
        let (_, tc) = pair_impact(1.0, v, 2e-7);
        assert!((tc / hertz_duration(v) - 1.0).abs() < 0.02, "{tc}");
    }
}

/// Sphere hitting a z = 0 plane at (vt, −vn); returns (tangential impulse / compressive normal
/// impulse, ωR/Δvt, contact-point slip after). The compressive normal impulse sums max(Fn, 0):
/// the damping makes Fn slightly attractive at the end of unloading, and the Coulomb bound uses
/// max(Fn, 0).
fn oblique(vt: f64, vn: f64, mu: f64) -> (f64, f64, f64) {
    let t = table(Interaction::urea_urea(), it(0.5, mu, 0.0, 0.0));
    let p = ParticleInit {
        velocity: [vt, 0.0, -vn],
        ..ParticleInit::at_rest([0.0, 0.0, R + 1e-6], R, 0)
    };
    let wall = Wall::plane("floor", [0.0; 3], [0.0, 0.0, 1.0], 1).unwrap();
    let dt = 2e-7;
    let mut sim = Simulation::new(cfg(dt, RollingModel::None, false), t, &[p], vec![wall]).unwrap();
    let mut started = false;
    let (mut jn, mut jt) = (0.0, 0.0);
    for _ in 0..100_000 {
        sim.step().unwrap();
        let f = sim.loads()[0].force;
        jn += f[2].max(0.0) * dt;
        jt += -f[0] * dt;
        let z = sim.particles().position[0][2];
        if z < R {
            started = true;
        } else if started {
            break;
        }
    }
    let p = sim.particles();
    let v = p.velocity[0];
    let w = p.omega[0];
    let dvt = vt - v[0];
    assert!(
        (p.mass[0] * dvt / jt - 1.0).abs() < 1e-9,
        "impulse bookkeeping"
    );
    // for motion along +x, friction spins the sphere about +y; contact-point slip = v + ω R
    let slip = v[0] + w[1] * R;
    (jt / jn, w[1] * R / dvt, slip)
}

#[test]
fn oblique_impact_sliding_follows_coulomb_exactly() {
    let mu = 0.3;
    let (ratio, spin, slip) = oblique(2.0, 0.5, mu);
    assert!((ratio / mu - 1.0).abs() < 1e-3, "Jt/Jn = {ratio}, μ = {mu}");
    // solid sphere: ω R = (5/2) Δvt, less the torque arm's R − δ (δ/R ≈ 1 % at 0.5 m/s)
    assert!((spin / 2.5 - 1.0).abs() < 1e-2, "ωR/Δvt = {spin}");
    assert!(slip > 0.0, "still sliding at the end: {slip}");
}

#[test]
fn oblique_impact_sticking_trend() {
    let mu = 0.3;
    let mut last = 0.0;
    let mut ratios = vec![];
    for &vt in &[0.02, 0.1, 0.3, 1.0, 2.0] {
        let (ratio, _, _) = oblique(vt, 0.5, mu);
        ratios.push(ratio);
        assert!(
            ratio >= last - 1e-9,
            "Jt/Jn should grow with incidence: {ratios:?}"
        );
        assert!(ratio <= mu * (1.0 + 1e-3), "never above μ: {ratios:?}");
        last = ratio;
    }
    // small incidence: sticking, well below the Coulomb limit
    assert!(ratios[0] < 0.8 * mu, "{ratios:?}");
    assert!((ratios[4] / mu - 1.0).abs() < 1e-3, "{ratios:?}");
}

fn jkr_sim(gamma: f64, gap: f64) -> Simulation {
    let t = table(it(0.39, 0.3, 0.0, gamma), Interaction::urea_pp());
    let a = ParticleInit::at_rest([-R - 0.5 * gap, 0.0, 0.0], R, 0);
    let b = ParticleInit::at_rest([R + 0.5 * gap, 0.0, 0.0], R, 0);
    let mut c = cfg(3.76e-6, RollingModel::None, false);
    c.sort_particles = false;
    Simulation::new(c, t, &[a, b], vec![]).unwrap()
}

fn jkr_equilibrium(gamma: f64) -> f64 {
    let t = MaterialTable::study();
    let e = t.coeffs(0, 0).e_star_pa;
    let r = 0.5 * R;
    let a0 = (9.0 * std::f64::consts::PI * gamma * r * r / e).cbrt();
    a0 * a0 / r - (4.0 * std::f64::consts::PI * gamma * a0 / e).sqrt()
}

#[test]
fn jkr_pair_settles_to_equilibrium_overlap() {
    let gamma = 0.3;
    // start just inside the attraction range (gap 0.3 µm < |δc| ≈ 0.66 µm)
    let mut sim = jkr_sim(gamma, 0.3e-6);
    sim.run_steps(20_000).unwrap();
    let p = sim.particles();
    let overlap = 2.0 * R - (p.position[1][0] - p.position[0][0]).abs();
    let want = jkr_equilibrium(gamma);
    assert!(
        (overlap / want - 1.0).abs() < 0.01,
        "overlap {overlap} vs JKR {want}"
    );
    let v = p.velocity[0][0].abs() + p.velocity[1][0].abs();
    assert!(v < 1e-5, "at rest: {v}");
}

#[test]
fn jkr_pull_off_within_2_percent() {
    let gamma = 0.3;
    let r_star = 0.5 * R;
    let d0 = jkr_equilibrium(gamma);
    let mut sim = jkr_sim(gamma, -d0);
    // quasi-static separation: place the spheres at decreasing overlap, evaluate the loads
    let mut min_f = 0.0f64;
    let mut last_f = 0.0f64;
    let mut last_overlap = d0;
    let step = 1e-10;
    for k in 0..100_000 {
        let overlap = d0 - k as f64 * step;
        let half = R - 0.5 * overlap;
        sim.set_particle_position(0, [-half, 0.0, 0.0]).unwrap();
        sim.set_particle_position(1, [half, 0.0, 0.0]).unwrap();
        sim.refresh_loads();
        let f = sim.loads()[1].force[0];
        if f == 0.0 && min_f < 0.0 {
            break;
        }
        min_f = min_f.min(f);
        last_f = f;
        last_overlap = overlap;
    }
    // the references, the closed forms of JKR as EDEM implements it (Hertz–Mindlin with JKR):
    // F(a) = −4√(πγE*) a^{3/2} + 4E*a³/(3R*), δ(a) = a²/R* − √(4πγa/E*)
    let pi = std::f64::consts::PI;
    let e_star = MaterialTable::study().coeffs(0, 0).e_star_pa;
    let force = |a: f64| {
        -4.0 * (pi * gamma * e_star).sqrt() * a.powf(1.5)
            + 4.0 * e_star * a.powi(3) / (3.0 * r_star)
    };
    let overlap_at = |a: f64| a * a / r_star - (4.0 * pi * gamma * a / e_star).sqrt();
    // EDEM's cut-off a_c is where F = −3/2 πγR* below the curve's minimum: with
    // u = a^{3/2} √(E*/(πγ)) / R*, F/(πγR*) = (4/3)u² − 4u = −3/2 has the smaller root
    // u = 3/2 − 3/(2√2), so a_c³ = u² πγR*²/E*; the contact opens below δc = δ(a_c)
    let u = 1.5 - 1.5 / std::f64::consts::SQRT_2;
    let a_c = (u * u * pi * gamma * r_star * r_star / e_star).cbrt();
    let cut = overlap_at(a_c);
    // the literature figure for urea at γ 0.3: δc ≈ −0.66 µm
    assert!((cut / -0.66e-6 - 1.0).abs() < 0.02, "cut-off {cut}");
    assert!(
        (last_overlap - cut).abs() < 2.0 * step,
        "released at {last_overlap}, cut-off {cut}"
    );
    // up to the release the pair is on the stable branch (a above δ's minimum at
    // a_t³ = πγR*²/(4E*), where dδ/da = 0): its radius at δc by bisection on [a_t, a0], with
    // a0³ = 9πγR*²/E* the radius at zero force, where δ > 0 > δc
    let (mut lo, mut hi) = (
        (pi * gamma * r_star * r_star / (4.0 * e_star)).cbrt(),
        (9.0 * pi * gamma * r_star * r_star / e_star).cbrt(),
    );
    assert!(overlap_at(lo) < cut && overlap_at(hi) > cut);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if overlap_at(mid) < cut {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let f_cut = force(0.5 * (lo + hi));
    assert!(
        (last_f / f_cut - 1.0).abs() < 0.02,
        "force at release {last_f} vs {f_cut}"
    );
    // the largest tension the pair sustains: the curve's minimum (dF/da = 0 at
    // a³ = 9πγR*²/(4E*)), −3 π γ R* (load-controlled pull-off); the release force lies between
    // EDEM's quoted F(a_c) = −1.5 π γ R* and that minimum
    let pull_off = -3.0 * pi * gamma * r_star;
    assert!(
        (min_f / pull_off - 1.0).abs() < 0.02,
        "max tension {min_f} vs {pull_off}"
    );
    let release = last_f / (pi * gamma * r_star);
    assert!(
        (-3.0..-1.5).contains(&release),
        "release force {release} π γ R*"
    );
    eprintln!("release force / (π γ R*) = {release}");
}

/// A sphere rolling on a PP plane from v0; returns (distance until it stops, its rest ω history).
fn roll(model: RollingModel, v0: f64) -> (f64, Vec<f64>) {
    let mur = 0.21;
    let t = table(Interaction::urea_urea(), it(0.24, 0.57, mur, 0.0));
    let m = urea_mass_kg(R);
    let e_star = t.coeffs(0, 1).e_star_pa;
    let delta = (3.0 * m * 9.81 / (4.0 * e_star * R.sqrt())).powf(2.0 / 3.0);
    let p = ParticleInit {
        velocity: [v0, 0.0, 0.0],
        omega: [0.0, v0 / R, 0.0],
        ..ParticleInit::at_rest([0.0, 0.0, R - delta], R, 0)
    };
    let wall = Wall::plane("floor", [0.0; 3], [0.0, 0.0, 1.0], 1).unwrap();
    let mut sim = Simulation::new(cfg(3.76e-6, model, true), t, &[p], vec![wall]).unwrap();
    let mut stop_x = None;
    let mut rest = vec![];
    for _ in 0..60_000 {
        sim.step().unwrap();
        let p = sim.particles();
        if stop_x.is_none() && p.velocity[0][0] <= 0.0 {
            stop_x = Some(p.position[0][0]);
        }
        if stop_x.is_some() {
            rest.push(p.omega[0][1]);
            if rest.len() > 20_000 {
                break;
            }
        }
    }
    (stop_x.unwrap_or(f64::NAN), rest)
}

#[test]
fn rolling_sphere_stops_within_2_percent_of_model() {
    let v0 = 0.05;
    // constant torque μr Fn R against rolling: a = (5/7) μr g, s = 7 v0² / (10 μr g)
    let want = 7.0 * v0 * v0 / (10.0 * 0.21 * 9.81);
    for model in [
        RollingModel::ConstantTorque,
        RollingModel::Epsd { damping_ratio: 0.3 },
    ] {
        let (s, _) = roll(model, v0);
        assert!(
            (s / want - 1.0).abs() < 0.02,
            "{model:?}: stopped after {s} m, model {want} m"
        );
    }
}

#[test]
fn epsd_does_not_chatter_at_rest_constant_torque_does() {
    let flips = |w: &[f64]| w.windows(2).filter(|p| p[0] * p[1] < 0.0).count();
    let (_, a) = roll(RollingModel::ConstantTorque, 0.05);
    let (_, b) = roll(RollingModel::Epsd { damping_ratio: 0.3 }, 0.05);
    let tail = |w: &[f64]| {
        w[w.len() - 1000..]
            .iter()
            .map(|x| x.abs())
            .fold(0.0, f64::max)
    };
    eprintln!(
        "flips A {} EPSD {}; tail A {:e} EPSD {:e}",
        flips(&a),
        flips(&b),
        tail(&a),
        tail(&b)
    );
    assert!(flips(&a) > 10, "type A flips {}", flips(&a));
    assert!(
        tail(&b) < 0.1 * tail(&a).max(1e-30) || tail(&b) < 1e-6,
        "EPSD rest |ω| {} vs type A {}",
        tail(&b),
        tail(&a)
    );
}

/// An elastic sphere hitting a plane at the engine's default step (20 % of Rayleigh), touching
/// at every phase of a step: the kinetic energy after equals the energy before within 5e-5.
/// Without the kernel's onset/offset correction (`contact` module docs) velocity Verlet gains
/// or loses up to ~2e-3 of it per collision here, depending on the phase: the Hertz force's kink
/// at δ = 0 is what made the total energy random-walk.
#[test]
fn elastic_collision_conserves_energy_at_every_phase() {
    let t = table(it(1.0, 0.0, 0.0, 0.0), it(1.0, 0.0, 0.0, 0.0));
    let step = match SimConfig::default().time_step {
        TimeStep::RayleighFraction(f) => f,
        other => panic!("{other:?}"),
    };
    assert_eq!(step, 0.2);
    let mut worst: f64 = 0.0;
    for &v in &[0.05, 0.3, 1.0] {
        for k in 0..16 {
            let p = ParticleInit {
                velocity: [0.0, 0.0, -v],
                ..ParticleInit::at_rest([0.0, 0.0, R + 1e-6 + 2.35e-7 * k as f64 * v], R, 0)
            };
            let wall = Wall::plane("floor", [0.0; 3], [0.0, 0.0, 1.0], 1).unwrap();
            let mut c = cfg(1e-6, RollingModel::None, false);
            c.time_step = TimeStep::RayleighFraction(step);
            let mut sim = Simulation::new(c, t.clone(), &[p], vec![wall]).unwrap();
            let e0 = sim.energy_j();
            let mut touched = false;
            for _ in 0..20_000 {
                sim.step().unwrap();
                let z = sim.particles().position[0][2];
                touched |= z < R;
                if touched && z > R {
                    break;
                }
            }
            assert!(touched);
            let rel = (sim.energy_j() - e0) / e0;
            worst = worst.max(rel.abs());
        }
    }
    eprintln!("largest relative energy change of a collision {worst:e}");
    assert!(
        worst < 5e-5,
        "largest relative energy change of a collision {worst:e}"
    );
}

/// Total energy (kinetic, rotational, gravitational, Hertz elastic 8/15 E*√R* δ^{5/2}) of 8
/// elastic frictionless spheres bouncing in a box under gravity, at the engine's default step
/// (20 % of Rayleigh): relative drift over 1e5 steps < 1e-4. Compared at an instant without
/// any contact (the elastic energy of a contact in progress carries velocity Verlet's bounded
/// O(h²) fluctuation, ~1 % at this step, which is not drift).
#[test]
fn energy_drift_below_1e_4_elastic_frictionless() {
    let t = table(it(1.0, 0.0, 0.0, 0.0), it(1.0, 0.0, 0.0, 0.0));
    let l = 8.0 * R;
    let mut ps = vec![];
    let mut rng = rig_config::rng::SplitMix64::new(7);
    for ix in 0..2 {
        for iy in 0..2 {
            for iz in 0..2 {
                let c = [
                    (ix as f64 + 0.5) * l / 2.0,
                    (iy as f64 + 0.5) * l / 2.0,
                    (iz as f64 + 0.5) * l / 2.0,
                ];
                let v = [0, 1, 2].map(|_| 0.4 * (rng.next_f64() - 0.5));
                ps.push(ParticleInit {
                    velocity: v,
                    ..ParticleInit::at_rest(c, R, 0)
                });
            }
        }
    }
    let walls = Wall::box_inside("box", [0.0; 3], [l; 3], 1).unwrap();
    let mut c = cfg(3.76e-6, RollingModel::None, true);
    c.time_step = SimConfig::default().time_step;
    let mut sim = Simulation::new(c, t, &ps, walls).unwrap();
    assert!((sim.dt_s() / (0.2 * sim.rayleigh_step_s()) - 1.0).abs() < 1e-12);
    let e0 = sim.energy_j();
    let in_contact = |sim: &Simulation| {
        let p = sim.particles();
        let touching_wall = p
            .position
            .iter()
            .any(|x| x.iter().any(|&c| c < R || c > l - R));
        sim.mean_contacts() > 0.0 || touching_wall
    };
    for k in 0..10 {
        sim.run_steps(10_000).unwrap();
        eprintln!(
            "{k} {:e} contacts {}",
            (sim.energy_j() - e0) / e0,
            sim.mean_contacts()
        );
    }
    let mut extra = 0;
    while in_contact(&sim) && extra < 20_000 {
        sim.step().unwrap();
        extra += 1;
    }
    assert!(!in_contact(&sim), "no contact-free instant found");
    let e1 = sim.energy_j();
    assert!(
        ((e1 - e0) / e0).abs() < 1e-4,
        "relative drift {}",
        (e1 - e0) / e0
    );
    assert!(sim.counters().rebuilds > 1);
}

#[test]
fn bad_input_is_refused_clearly() {
    let t = MaterialTable::study();
    // overlapping particles
    let a = ParticleInit::at_rest([0.0; 3], R, 0);
    let b = ParticleInit::at_rest([R, 0.0, 0.0], R, 0);
    let e = Simulation::new(
        cfg(1e-6, RollingModel::None, false),
        t.clone(),
        &[a, b],
        vec![],
    )
    .unwrap_err();
    assert!(matches!(e, SimError::InitialOverlap { .. }), "{e}");
    assert!(e.to_string().contains("overlap"), "{e}");
    // step above Rayleigh
    let e = Simulation::new(
        cfg(5e-5, RollingModel::None, false),
        t.clone(),
        &[a],
        vec![],
    )
    .unwrap_err();
    assert!(
        matches!(e, SimError::StepTooLarge { .. }) && e.to_string().contains("Rayleigh"),
        "{e}"
    );
    // negative radius
    let e = Simulation::new(
        cfg(1e-6, RollingModel::None, false),
        t.clone(),
        &[ParticleInit::at_rest([0.0; 3], -R, 0)],
        vec![],
    )
    .unwrap_err();
    assert!(e.to_string().contains("radius_m"), "{e}");
    // unknown material
    assert!(Simulation::new(
        cfg(1e-6, RollingModel::None, false),
        t.clone(),
        &[ParticleInit::at_rest([0.0; 3], R, 5)],
        vec![]
    )
    .is_err());
    // leaving the domain
    let fast = ParticleInit {
        velocity: [100.0, 0.0, 0.0],
        ..a
    };
    let mut sim = Simulation::new(
        cfg(1e-6, RollingModel::None, false),
        t.clone(),
        &[fast],
        vec![],
    )
    .unwrap();
    let e = sim.run_steps(10_000).unwrap_err();
    assert!(
        matches!(
            e,
            SimError::LeftDomain {
                particle: 0,
                step: 500..=501,
                ..
            }
        ),
        "{e}"
    );
    // a wall shaken absurdly hard makes non-finite forces: caught at once, particle named
    let m = Material::urea();
    assert!(m.youngs_modulus_pa() > 0.0);
    let shaker = sim_twin::Motion {
        translation: Some(sim_twin::Sinusoid {
            direction: [0.0, 0.0, 1.0],
            amplitude_m: 1e300,
            frequency_hz: 1e300,
            phase_rad: 0.0,
        }),
        rotation: None,
    };
    let wall = Wall::plane("floor", [0.0; 3], [0.0, 0.0, 1.0], 1)
        .unwrap()
        .with_motion(shaker)
        .unwrap();
    let on = ParticleInit::at_rest([0.0, 0.0, R * 0.999], R, 0);
    let mut c = cfg(1e-6, RollingModel::None, false);
    c.domain_lo = [-1e306; 3];
    c.domain_hi = [1e306; 3];
    let mut sim = Simulation::new(c, t, &[on], vec![wall]).unwrap();
    let e = sim.run_steps(3).unwrap_err();
    assert!(
        matches!(
            e,
            SimError::NonFinite {
                particle: 0,
                step: 1,
                ..
            }
        ),
        "{e}"
    );
}

#[test]
fn checkpoint_restart_is_bit_identical() {
    let mut a = sim_twin::bench::small_bed(200, 5).unwrap();
    a.run_steps(150).unwrap();
    let ck = a.checkpoint_bytes();
    a.run_steps(150).unwrap();
    let mut b = sim_twin::bench::small_bed(200, 5).unwrap();
    b.restore_checkpoint(&ck).unwrap();
    b.run_steps(150).unwrap();
    assert_eq!(a.particles().position, b.particles().position);
    assert_eq!(a.particles().omega, b.particles().omega);
    assert!(b.restore_checkpoint(&ck[..ck.len() / 2]).is_err());
    assert!(b.restore_checkpoint(b"not a checkpoint").is_err());
}

/// A free cloud of 2500 jostled spheres (three chunks of the force pass, so most contacts are
/// within a chunk and some cross chunks), no walls, no gravity, the study's contact model.
fn jostled_cloud() -> Simulation {
    let per = 14usize;
    let pitch = 2.02 * R;
    let mut rng = rig_config::rng::SplitMix64::new(17);
    let mut ps = Vec::new();
    for k in 0..2500usize {
        let (ix, iy, iz) = (k % per, (k / per) % per, k / (per * per));
        let x = [ix, iy, iz].map(|c| c as f64 * pitch);
        let v = [0, 1, 2].map(|_| 0.4 * (rng.next_f64() - 0.5));
        let w = [0, 1, 2].map(|_| 200.0 * (rng.next_f64() - 0.5));
        ps.push(ParticleInit {
            velocity: v,
            omega: w,
            ..ParticleInit::at_rest(x, R, 0)
        });
    }
    let cfg = SimConfig {
        domain_lo: [-0.02; 3],
        domain_hi: [0.05; 3],
        ..cfg(3.76e-6, RollingModel::ConstantTorque, false)
    };
    Simulation::new(cfg, MaterialTable::study(), &ps, vec![]).unwrap()
}

fn momentum(sim: &Simulation) -> ([f64; 3], f64) {
    let p = sim.particles();
    let mut total = [0.0; 3];
    let mut scale = 0.0;
    for (m, v) in p.mass.iter().zip(&p.velocity) {
        for k in 0..3 {
            total[k] += m * v[k];
            scale += (m * v[k]).abs();
        }
    }
    (total, scale)
}

#[test]
fn chunked_force_pass_conserves_momentum_and_ignores_thread_count() {
    // every pair force reaches both partners once, whether they share a force-pass chunk or not:
    // a lost or doubled cross-chunk share would change the total momentum by ~ its impulse
    let run = |threads: usize| {
        on_threads(threads, || {
            let mut sim = jostled_cloud();
            let (p0, scale) = momentum(&sim);
            let mut touched = 0.0;
            for _ in 0..6 {
                sim.run_steps(50).unwrap();
                touched += sim.mean_contacts();
            }
            let (p1, _) = momentum(&sim);
            let drift = (0..3).map(|k| (p1[k] - p0[k]).abs()).fold(0.0, f64::max);
            assert!(touched > 1.0, "the cloud must collide: {touched}");
            assert!(drift < 1e-12 * scale, "momentum drift {drift} of {scale}");
            (
                sim.particles().position.clone(),
                sim.particles().omega.clone(),
            )
        })
    };
    assert!(run(1) == run(2), "1 and 2 threads differ");
}
