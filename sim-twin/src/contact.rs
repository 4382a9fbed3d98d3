//! The contact laws: Hertz–Mindlin (no slip) with restitution damping and tangential history,
//! Hertz–Mindlin with JKR cohesion (EDEM's form), and the two rolling-friction models.
//!
//! One kernel, [`contact_force`], serves particle–particle and particle–wall contacts: the caller
//! supplies the geometry ([`ContactGeom`]) and the pair's [`PairCoeffs`]; the kernel updates the
//! contact's [`History`] and returns the force and torque on the particle.
//!
//! Conventions: `n` is the unit normal pointing from the other body towards this particle, `δ` is
//! the overlap (> 0 when pressed together; JKR keeps attraction down to the cut-off δc < 0).
//! Friction bound: |Ft| ≤ μs·Fn with Fn the total normal force (elastic + damping) clamped at 0;
//! with JKR the bound is μs·max(Fn + 3πγR*, 0) (Thornton–Yin's "Fn + 2·F_pull-off", so friction
//! survives under adhesive tension). Rolling friction uses the same Fn as the friction bound.
//!
//! Onset/offset correction (plain Hertz only): velocity Verlet samples the force once a step,
//! and the Hertz force k δ^{3/2} has a kink at δ = 0, so the impulse of the steps around the
//! instant of touching (and of parting) is wrong by k v^{3/2} h^{5/2} ζ(−3/2, s), where h is the
//! step, v the normal speed and s the fraction of the step spent in contact (ζ the Hurwitz zeta;
//! the Euler–Maclaurin error of a midpoint sum of a ^{3/2} power starting inside a cell). Left
//! alone it makes each collision gain or lose ~1e-3 of its kinetic energy at 20 % of the
//! Rayleigh step (∝ h^{5/2}), a random walk of the total energy. [`contact_force_split`]
//! subtracts that impulse in the first step in contact (s = δ / (v h), v the approach speed
//! that carried the pair in) and in the last one (s = δ / (v′ h), v′ the separation speed of
//! the next drift, v′ = v + h F/m*), which cuts the per-collision error about a hundredfold.
//! The damping force (∝ δ^{1/4} vn) has a sharper kink, corrected the same way with
//! ζ(−1/4, s). The corrections are a small part of one step's force, vanish with the step and
//! leave contacts that do not open or close this step alone.

use crate::material::PairCoeffs;
use crate::math::{add, cross, dot, norm, norm2, scale, sub, V3};

/// Rolling-friction model (one for the whole simulation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RollingModel {
    /// No rolling resistance.
    None,
    /// EDEM's standard (type A) constant directional torque τi = −μr Fn Ri ω̂i. Like EDEM's, it
    /// flips sign with ω at rest (chatter); use [`RollingModel::Epsd`] where that matters.
    ConstantTorque,
    /// Elastic–plastic spring–dashpot (Ai et al. 2011, model C): a rolling spring
    /// kr = 2.25 Sn μr² R*² on the relative rolling rotation, capped at μr Fn R*, with a dashpot of
    /// `damping_ratio` × 2√(Ir kr) while the spring is below the cap. At rest the spring holds
    /// the torque, so it does not chatter.
    Epsd {
        /// Rolling viscous damping ratio ηr (Ai et al. use 0.3).
        damping_ratio: f64,
    },
}

/// What a contact remembers from step to step.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct History {
    /// Tangential spring displacement ξt, m (in the tangent plane).
    pub tangential_m: V3,
    /// EPSD rolling spring torque, N·m (unused by the other rolling models).
    pub rolling_nm: V3,
}

impl History {
    /// Forget the contact (it has opened).
    #[inline(always)]
    pub fn clear(&mut self) {
        *self = History::default();
    }
}

/// Geometry and kinematics of one contact, seen from the particle the force acts on.
#[derive(Debug, Clone, Copy)]
pub struct ContactGeom {
    /// Unit normal, from the other body towards this particle.
    pub n: V3,
    /// Overlap δ, m.
    pub overlap_m: f64,
    /// Reduced radius R*, m (wall: the particle radius).
    pub r_star_m: f64,
    /// Reduced mass m*, kg (wall: the particle mass).
    pub m_star_kg: f64,
    /// Distance from this particle's centre to the contact point, m.
    pub arm_m: f64,
    /// This particle's radius Ri, m (type A torque arm).
    pub radius_m: f64,
    /// Velocity of this particle's surface minus the other's, at the contact point, m/s.
    pub v_rel: V3,
    /// Unit vector of this particle's angular velocity (zero when at rest).
    pub omega_hat: V3,
    /// This particle's angular velocity minus the other body's, rad/s.
    pub omega_rel: V3,
    /// Effective rolling inertia Ir, kg·m² (EPSD only).
    pub rolling_inertia: f64,
    /// The other particle's centre-to-contact distance, m (0 for a wall).
    pub arm_other_m: f64,
    /// The other particle's radius, m (0 for a wall).
    pub radius_other_m: f64,
    /// Unit vector of the other particle's angular velocity (type A torque on it; zero for a wall).
    pub omega_hat_other: V3,
}

/// Force and torque on the particle from one contact.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ContactOut {
    /// Force, N.
    pub force: V3,
    /// Torque about the particle centre, N·m.
    pub torque: V3,
    /// Torque on the other particle about its centre, N·m (its force is −`force`).
    pub torque_other: V3,
    /// Normal force (signed: < 0 attractive), N.
    pub normal_force_n: f64,
}

/// Hurwitz zeta ζ(−p, s) for p > 0 and s in [0, 1] (Euler–Maclaurin after six terms, three
/// Bernoulli corrections; error below 1e-9 for p ≤ 2): ζ(−3/2, 0) = ζ(−3/2) ≈ −0.0254852.
#[inline]
pub fn hurwitz_zeta_neg(p: f64, s: f64) -> f64 {
    const N: usize = 6;
    let mut sum = 0.0;
    for j in 0..N {
        sum += (j as f64 + s).powf(p);
    }
    let b = N as f64 + s;
    let bp = b.powf(p);
    // B2/2!, B4/4!, B6/6!
    let bern = [1.0 / 12.0, -1.0 / 720.0, 1.0 / 30240.0];
    let mut rising = -p; // (−p)(−p+1)…(−p+2k−2)
    let mut corr = 0.0;
    for (k, bk) in bern.iter().enumerate() {
        corr += bk * rising * bp / b.powi(2 * k as i32 + 1);
        rising *= (-p + 2.0 * k as f64 + 1.0) * (-p + 2.0 * k as f64 + 2.0);
    }
    sum - bp * b / (p + 1.0) + 0.5 * bp + corr
}

/// JKR contact radius a (m) for overlap δ (m), on the stable branch, by Newton on √a.
/// `k` = √(4πγ/E*). Returns `None` below the cut-off branch turning point (no real root).
#[inline]
pub fn jkr_contact_radius_m(overlap_m: f64, r_star_m: f64, k: f64) -> Option<f64> {
    // δ = s⁴/R − k s with s = √a; f(s) convex, start right of the root (see module docs).
    let s_turn = (k * r_star_m / 4.0).cbrt();
    let mut s = if overlap_m > 0.0 {
        (2.0 * r_star_m * overlap_m)
            .sqrt()
            .sqrt()
            .max((2.0 * k * r_star_m).cbrt())
    } else {
        (2.0 * k * r_star_m).cbrt()
    };
    for _ in 0..40 {
        let s3 = s * s * s;
        let f = s3 * s / r_star_m - k * s - overlap_m;
        let fp = 4.0 * s3 / r_star_m - k;
        if fp <= 0.0 {
            return None;
        }
        let ds = f / fp;
        s -= ds;
        if ds.abs() <= 1e-13 * s {
            break;
        }
    }
    if s < s_turn || !s.is_finite() {
        return None;
    }
    Some(s * s)
}

/// JKR force (N, > 0 repulsive) at contact radius `a_m`.
#[inline]
pub fn jkr_force_n(a_m: f64, r_star_m: f64, e_star_pa: f64, surface_energy: f64) -> f64 {
    let pi = std::f64::consts::PI;
    -4.0 * (pi * surface_energy * e_star_pa).sqrt() * a_m.powf(1.5)
        + 4.0 * e_star_pa * a_m * a_m * a_m / (3.0 * r_star_m)
}

/// Evaluate one contact: updates `hist` (tangential spring, rolling spring) and returns the
/// force and torque on the particle. The caller decides the contact exists (δ > 0, or δ > δc
/// with JKR) and clears the history when it opens.
#[inline(always)]
pub fn contact_force(
    c: &PairCoeffs,
    rolling: RollingModel,
    g: &ContactGeom,
    hist: &mut History,
    dt_s: f64,
) -> ContactOut {
    contact_force_split(
        c,
        rolling,
        g,
        &mut hist.tangential_m,
        &mut hist.rolling_nm,
        dt_s,
    )
}

/// [`contact_force`] with the two springs held separately (the engine stores them in separate
/// arrays so that models without a rolling spring never touch it).
#[inline(always)]
pub fn contact_force_split(
    c: &PairCoeffs,
    rolling: RollingModel,
    g: &ContactGeom,
    tangential_m: &mut V3,
    rolling_nm: &mut V3,
    dt_s: f64,
) -> ContactOut {
    let n = g.n;
    let delta = g.overlap_m;
    let r_star = g.r_star_m;
    let gamma = c.surface_energy_j_per_m2;

    // normal: elastic part and contact radius
    let (f_el, a, bound_offset) = if gamma > 0.0 {
        if delta < c.jkr_cutoff_overlap_m(r_star) {
            return ContactOut::default();
        }
        let k = (4.0 * std::f64::consts::PI * gamma / c.e_star_pa).sqrt();
        match jkr_contact_radius_m(delta, r_star, k) {
            Some(a) => (
                jkr_force_n(a, r_star, c.e_star_pa, gamma),
                a,
                3.0 * std::f64::consts::PI * gamma * r_star,
            ),
            _ => return ContactOut::default(),
        }
    } else {
        if delta <= 0.0 {
            return ContactOut::default();
        }
        let a = (r_star * delta).sqrt();
        (4.0 / 3.0 * c.e_star_pa * a * delta, a, 0.0)
    };
    let sn = 2.0 * c.e_star_pa * a;
    let damp_n = c.damping_factor * (sn * g.m_star_kg).sqrt();
    let vn = dot(g.v_rel, n);
    let mut fn_total = f_el - damp_n * vn;
    if gamma <= 0.0 {
        // onset (approaching) or offset (separating in the next drift) within this step: the
        // normal speed that carries the pair across δ = 0 (module docs)
        // (speed × m*, so that the common case costs no division)
        let m = g.m_star_kg;
        let speed_m = if vn < 0.0 {
            -vn * m
        } else {
            vn * m + dt_s * fn_total
        };
        if speed_m > 0.0 && delta * m < speed_m * dt_s {
            let reach = speed_m / m * dt_s;
            let s = delta / reach;
            // both terms at δ = reach: elastic k·reach^{3/2}, damping ∝ reach^{1/4}
            let f_el_reach = f_el * (reach / delta).powf(1.5);
            let f_damp_reach = -damp_n * vn * (reach / delta).powf(0.25);
            fn_total -=
                f_el_reach * hurwitz_zeta_neg(1.5, s) + f_damp_reach * hurwitz_zeta_neg(0.25, s);
        }
    }
    let fn_bound = (fn_total + bound_offset).max(0.0);

    // tangential: spring history kept in the tangent plane, magnitude preserved
    let vt = sub(g.v_rel, scale(n, vn));
    let st = 8.0 * c.g_star_pa * a;
    let damp_t = c.damping_factor * c.st_over_sn_sqrt * (sn * g.m_star_kg).sqrt();
    // keep the spring in the current tangent plane (projection; the normal turns little per step)
    let mut xi = *tangential_m;
    xi = sub(xi, scale(n, dot(xi, n)));
    xi = add(xi, scale(vt, dt_s));
    let mut ft = sub(scale(xi, -st), scale(vt, damp_t));
    let ft_max = c.static_friction * fn_bound;
    let ft2 = norm2(ft);
    if ft2 > ft_max * ft_max {
        let ftn = ft2.sqrt();
        ft = scale(ft, ft_max / ftn);
        // sliding: the spring carries the whole Coulomb force (no stored damping excess), so the
        // force stays at the bound while the contact keeps sliding, loading or unloading
        xi = if st > 0.0 {
            scale(ft, -1.0 / st)
        } else {
            [0.0; 3]
        };
    }
    *tangential_m = xi;

    let force = add(scale(n, fn_total), ft);
    // contact point at −arm·n from this centre, +arm_other·n from the other; the other body
    // feels −ft there, so its torque is (arm_other/arm) times this one
    let nxf = cross(n, ft);
    let mut torque = scale(nxf, -g.arm_m);
    let mut torque_other = scale(nxf, -g.arm_other_m);

    match rolling {
        RollingModel::None => {}
        RollingModel::ConstantTorque => {
            if c.rolling_friction > 0.0 {
                let k = -c.rolling_friction * fn_bound;
                torque = add(torque, scale(g.omega_hat, k * g.radius_m));
                torque_other = add(torque_other, scale(g.omega_hat_other, k * g.radius_other_m));
            }
        }
        RollingModel::Epsd { damping_ratio } => {
            if c.rolling_friction > 0.0 {
                let wr = g.omega_rel;
                let wr_t = sub(wr, scale(n, dot(wr, n)));
                let kr = 2.25 * sn * c.rolling_friction * c.rolling_friction * r_star * r_star;
                let mut m = *rolling_nm;
                m = sub(m, scale(n, dot(m, n)));
                m = sub(m, scale(wr_t, kr * dt_s));
                let m_max = c.rolling_friction * fn_bound * r_star;
                let mm = norm(m);
                let mut total = m;
                if mm > m_max {
                    m = if mm > 0.0 { scale(m, m_max / mm) } else { m };
                    total = m;
                } else {
                    let cr = damping_ratio * 2.0 * (g.rolling_inertia * kr).sqrt();
                    total = sub(total, scale(wr_t, cr));
                }
                *rolling_nm = m;
                torque = add(torque, total);
                torque_other = sub(torque_other, total);
            }
        }
    }
    ContactOut {
        force,
        torque,
        torque_other,
        normal_force_n: fn_total,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hurwitz_zeta_matches_brute_force() {
        // ζ(−p, s) = lim Σ_{j<N} (j+s)^p − (N+s)^{p+1}/(p+1) + (N+s)^p/2 − p (N+s)^{p−1}/12
        let brute = |p: f64, s: f64| {
            let n = 2_000;
            let sum: f64 = (0..n).map(|j| (j as f64 + s).powf(p)).sum();
            let b = n as f64 + s;
            sum - b.powf(p + 1.0) / (p + 1.0) + b.powf(p) / 2.0 - p * b.powf(p - 1.0) / 12.0
        };
        for &p in &[0.25, 1.5] {
            for &s in &[0.0, 0.1, 0.37, 0.5, 0.9, 1.0] {
                let z = hurwitz_zeta_neg(p, s);
                assert!(
                    (z - brute(p, s)).abs() < 1e-6,
                    "p {p} s {s}: {z} vs {}",
                    brute(p, s)
                );
            }
        }
        assert!((hurwitz_zeta_neg(1.5, 0.0) + 0.025_485_201_9).abs() < 1e-9);
        // ζ(−1/4) = −0.5 + ... : ζ(−p, 1) = ζ(−p, 0) for every p
        assert!((hurwitz_zeta_neg(0.25, 1.0) - hurwitz_zeta_neg(0.25, 0.0)).abs() < 1e-9);
    }

    #[test]
    fn jkr_radius_inverts_overlap() {
        let (r, e, gm) = (4.2375e-4, 4.667e7, 0.3);
        let k = (4.0 * std::f64::consts::PI * gm / e).sqrt();
        for &a in &[1.5e-5, 2e-5, 3e-5, 1e-4] {
            let d = a * a / r - (k * k * a).sqrt();
            let got = jkr_contact_radius_m(d, r, k).unwrap();
            assert!((got / a - 1.0).abs() < 1e-9, "{a} {got}");
        }
    }

    #[test]
    fn jkr_force_meets_its_closed_forms() {
        // urea on urea at γ 0.3 J/m²: E* 4.667e7 Pa, R* = R/2 = 4.2375e-4 m. With
        // u = a^{3/2} √(E*/(πγ)) / R*, F/(πγR*) = (4/3)u² − 4u: zero at u = 3 (a0³ = 9πγR*²/E*),
        // its minimum −3 at u = 3/2 (a³ = 9πγR*²/(4E*)), and −3/2 at the smaller root of
        // u² − 3u + 9/8 = 0, u = 3/2 − 3/(2√2) (EDEM's cut-off radius a_c)
        let (r, e, g) = (4.2375e-4, 4.667e7, 0.3);
        let pi = std::f64::consts::PI;
        let radius = |u: f64| (u * u * pi * g * r * r / e).cbrt();
        let f_per = |u: f64| jkr_force_n(radius(u), r, e, g) / (pi * g * r);
        assert!(f_per(3.0).abs() < 1e-12, "{}", f_per(3.0));
        assert!((f_per(1.5) + 3.0).abs() < 1e-12, "{}", f_per(1.5));
        let u_c = 1.5 - 1.5 / std::f64::consts::SQRT_2;
        assert!((f_per(u_c) + 1.5).abs() < 1e-12, "{}", f_per(u_c));
        // no radius pulls harder than the minimum
        for k in 1..600 {
            let u = k as f64 * 0.01;
            assert!(f_per(u) >= -3.0 - 1e-12, "u {u}: {}", f_per(u));
        }
        // the literature figure: F(a_c) ≈ −0.60 mN for urea at γ 0.3
        let f_c = jkr_force_n(radius(u_c), r, e, g);
        assert!((f_c / -0.60e-3 - 1.0).abs() < 0.02, "{f_c}");
        // the material's cut-off radius is that a_c
        let mut t = crate::material::MaterialTable::study();
        let it = crate::material::Interaction {
            surface_energy_j_per_m2: g,
            ..crate::material::Interaction::urea_urea()
        };
        t.set_interaction(0, 0, it).unwrap();
        let c = t.coeffs(0, 0);
        assert!((c.e_star_pa / e - 1.0).abs() < 1e-3, "{}", c.e_star_pa);
        let a_c = (u_c * u_c * pi * g * r * r / c.e_star_pa).cbrt();
        let got = c.jkr_cutoff_radius_m(r);
        assert!((got / a_c - 1.0).abs() < 1e-12, "{got} vs {a_c}");
    }
}
