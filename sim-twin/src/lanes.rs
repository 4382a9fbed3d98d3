//! The batched particle–particle kernel: plain Hertz–Mindlin (no JKR) with no rolling friction
//! or the constant directional torque, evaluated for [`LANES`] contacts at once.
//!
//! One contact's kernel is a long chain of dependent square roots, divisions and products
//! (distance → overlap → contact radius → damping → normal force → friction bound → Coulomb
//! cap), longer than the processor can look ahead, so contact after contact waits on it. Here
//! the same arithmetic runs lane by lane over [`LANES`] independent contacts, written without
//! branches, which the compiler packs into vector instructions (two lanes to an SSE2 register)
//! and whose chains overlap. Every lane computes exactly what [`contact_force_split`] computes
//! for its contact, operation for operation (the `lanes_equal_the_scalar_kernel` test checks the
//! bits); a lane whose contact needs the onset/offset correction is flagged for the scalar kernel
//! instead ([`LaneOut::redo`]), as it is rare and needs the Hurwitz zeta.
//!
//! [`contact_force_split`]: crate::contact::contact_force_split

use crate::material::PairCoeffs;
use crate::math::{add, cross, dot, scale, sub};

/// Contacts per batch.
pub const LANES: usize = 4;

/// One quantity for each lane.
pub type Lane = [f64; LANES];

/// A 3-vector for each lane, one array per component.
pub type Lane3 = [Lane; 3];

/// What the kernel needs of [`LANES`] candidate pairs (i, j): the two particles' state, the
/// pair's tangential spring and its coefficients. Unused lanes hold a harmless pair (see
/// [`LaneIn::pad`]).
#[derive(Debug, Clone, Copy, Default)]
pub struct LaneIn {
    /// xi − xj, m.
    pub d: Lane3,
    /// Ri + Rj, m.
    pub radius_sum_m: Lane,
    /// Ri, m.
    pub radius_i_m: Lane,
    /// Rj, m.
    pub radius_j_m: Lane,
    /// mi, kg.
    pub mass_i_kg: Lane,
    /// mj, kg.
    pub mass_j_kg: Lane,
    /// vi, m/s.
    pub v_i: Lane3,
    /// ωi, rad/s.
    pub w_i: Lane3,
    /// vj, m/s.
    pub v_j: Lane3,
    /// ωj, rad/s.
    pub w_j: Lane3,
    /// ω̂i.
    pub w_hat_i: Lane3,
    /// ω̂j.
    pub w_hat_j: Lane3,
    /// Tangential spring ξt before this step, m.
    pub tangential_m: Lane3,
    /// E*, Pa.
    pub e_star_pa: Lane,
    /// G*, Pa.
    pub g_star_pa: Lane,
    /// Normal damping factor.
    pub damping_factor: Lane,
    /// √(St/Sn).
    pub st_over_sn_sqrt: Lane,
    /// μs.
    pub static_friction: Lane,
    /// μr.
    pub rolling_friction: Lane,
}

impl LaneIn {
    /// Put pair coefficients `c` in lane `l`.
    #[inline(always)]
    pub fn set_coeffs(&mut self, l: usize, c: &PairCoeffs) {
        self.e_star_pa[l] = c.e_star_pa;
        self.g_star_pa[l] = c.g_star_pa;
        self.damping_factor[l] = c.damping_factor;
        self.st_over_sn_sqrt[l] = c.st_over_sn_sqrt;
        self.static_friction[l] = c.static_friction;
        self.rolling_friction[l] = c.rolling_friction;
    }

    /// Fill lane `l` with a pair that is not in contact (apart by twice its reach), so that an
    /// unfilled lane computes values that nobody reads. Its coefficients stay as they are.
    pub fn pad(&mut self, l: usize) {
        self.d[0][l] = 1.0;
        self.d[1][l] = 0.0;
        self.d[2][l] = 0.0;
        self.radius_sum_m[l] = 0.5;
        self.radius_i_m[l] = 0.25;
        self.radius_j_m[l] = 0.25;
        self.mass_i_kg[l] = 1.0;
        self.mass_j_kg[l] = 1.0;
        for c in 0..3 {
            self.v_i[c][l] = 0.0;
            self.w_i[c][l] = 0.0;
            self.v_j[c][l] = 0.0;
            self.w_j[c][l] = 0.0;
            self.w_hat_i[c][l] = 0.0;
            self.w_hat_j[c][l] = 0.0;
            self.tangential_m[c][l] = 0.0;
        }
    }
}

/// The kernel's results for [`LANES`] pairs, seen from i (j gets −`force`).
#[derive(Debug, Clone, Copy, Default)]
pub struct LaneOut {
    /// The pair overlaps (δ > 0); otherwise nothing else here holds and the contact is open.
    pub touching: [bool; LANES],
    /// The contact opens or closes within this step: evaluate it with the scalar kernel (which
    /// applies the onset/offset correction); nothing else here holds.
    pub redo: [bool; LANES],
    /// Force on i, N.
    pub force: Lane3,
    /// Torque on i, N·m.
    pub torque: Lane3,
    /// Torque on j, N·m.
    pub torque_other: Lane3,
    /// Normal force, N.
    pub normal_force_n: Lane,
    /// The tangential spring after this step, m.
    pub tangential_m: Lane3,
}

/// [`LANES`] values with lane-wise arithmetic: each operation is a loop over the lanes, which
/// the compiler turns into vector instructions. Same IEEE operations as the scalar kernel, so
/// the same bits.
#[derive(Debug, Clone, Copy)]
struct F(Lane);

/// A lane mask (all bits set where true), from a comparison.
#[derive(Debug, Clone, Copy)]
struct M([u64; LANES]);

macro_rules! lanewise {
    ($trait:ident, $f:ident, $op:tt) => {
        impl std::ops::$trait for F {
            type Output = F;
            #[inline(always)]
            fn $f(self, o: F) -> F {
                F(std::array::from_fn(|l| self.0[l] $op o.0[l]))
            }
        }
    };
}
lanewise!(Add, add, +);
lanewise!(Sub, sub, -);
lanewise!(Mul, mul, *);
lanewise!(Div, div, /);

impl std::ops::Neg for F {
    type Output = F;
    #[inline(always)]
    fn neg(self) -> F {
        F(std::array::from_fn(|l| -self.0[l]))
    }
}

macro_rules! compare {
    ($f:ident, $op:tt) => {
        #[inline(always)]
        fn $f(self, o: F) -> M {
            M(std::array::from_fn(|l| if self.0[l] $op o.0[l] { u64::MAX } else { 0 }))
        }
    };
}

impl F {
    #[inline(always)]
    fn splat(x: f64) -> F {
        F([x; LANES])
    }
    #[inline(always)]
    fn sqrt(self) -> F {
        F(std::array::from_fn(|l| self.0[l].sqrt()))
    }
    #[inline(always)]
    fn max(self, o: F) -> F {
        F(std::array::from_fn(|l| self.0[l].max(o.0[l])))
    }
    compare!(lt, <);
    compare!(gt, >);
}

impl M {
    #[inline(always)]
    fn and(self, o: M) -> M {
        M(std::array::from_fn(|l| self.0[l] & o.0[l]))
    }
    /// `a` where set, else `b`.
    #[inline(always)]
    fn pick(self, a: F, b: F) -> F {
        F(std::array::from_fn(|l| {
            f64::from_bits((a.0[l].to_bits() & self.0[l]) | (b.0[l].to_bits() & !self.0[l]))
        }))
    }
    #[inline(always)]
    fn pick3(self, a: [F; 3], b: [F; 3]) -> [F; 3] {
        [
            self.pick(a[0], b[0]),
            self.pick(a[1], b[1]),
            self.pick(a[2], b[2]),
        ]
    }
    #[inline(always)]
    fn bools(self) -> [bool; LANES] {
        std::array::from_fn(|l| self.0[l] != 0)
    }
}

type F3 = [F; 3];

#[inline(always)]
fn ld(v: &Lane3) -> F3 {
    [F(v[0]), F(v[1]), F(v[2])]
}
/// Evaluate [`LANES`] pairs. `rolling_torque`: the constant directional torque is on (else no
/// rolling friction). Writes nothing but `out`; the caller stores the springs of the lanes that
/// are `touching` and not `redo`.
#[inline(always)]
pub fn hertz_lanes(inp: &LaneIn, rolling_torque: bool, dt_s: f64, out: &mut LaneOut) {
    let dt = F::splat(dt_s);
    let zero = F::splat(0.0);
    // geometry, as the engine's force pass computes it
    let d = ld(&inp.d);
    let d2 = dot(d, d);
    let dist = d2.sqrt();
    let n = scale(d, F::splat(1.0) / dist);
    let (ri, rj, rs) = (F(inp.radius_i_m), F(inp.radius_j_m), F(inp.radius_sum_m));
    let (mi, mj) = (F(inp.mass_i_kg), F(inp.mass_j_kg));
    let delta = rs - dist;
    let half = F::splat(0.5);
    let arm_i = ri - half * delta;
    let arm_j = rj - half * delta;
    let wi = ld(&inp.w_i);
    let wj = ld(&inp.w_j);
    let vci = add(ld(&inp.v_i), cross(wi, scale(n, -arm_i)));
    let vcj = add(ld(&inp.v_j), cross(wj, scale(n, arm_j)));
    let v_rel = sub(vci, vcj);
    let r_star = ri * rj / rs;
    let m_star = mi * mj / (mi + mj);
    // contact_force_split, plain Hertz branch
    let e_star = F(inp.e_star_pa);
    let damping = F(inp.damping_factor);
    let a = (r_star * delta).sqrt();
    let f_el = F::splat(4.0 / 3.0) * e_star * a * delta;
    let sn = F::splat(2.0) * e_star * a;
    let damp_n = damping * (sn * m_star).sqrt();
    let vn = dot(v_rel, n);
    let fn_total = f_el - damp_n * vn;
    let speed_m = vn.lt(zero).pick(-vn * m_star, vn * m_star + dt * fn_total);
    let redo = speed_m.gt(zero).and((delta * m_star).lt(speed_m * dt));
    let fn_bound = (fn_total + zero).max(zero);
    let vt = sub(v_rel, scale(n, vn));
    let st = F::splat(8.0) * F(inp.g_star_pa) * a;
    let damp_t = damping * F(inp.st_over_sn_sqrt) * (sn * m_star).sqrt();
    let mut xi = ld(&inp.tangential_m);
    xi = sub(xi, scale(n, dot(xi, n)));
    xi = add(xi, scale(vt, dt));
    let ft_stick = sub(scale(xi, -st), scale(vt, damp_t));
    let ft_max = F(inp.static_friction) * fn_bound;
    let ft2 = dot(ft_stick, ft_stick);
    let sliding = ft2.gt(ft_max * ft_max);
    let ftn = ft2.sqrt();
    let ft_slide = scale(ft_stick, ft_max / ftn);
    let xi_slide = st
        .gt(zero)
        .pick3(scale(ft_slide, -F::splat(1.0) / st), [zero; 3]);
    let ft = sliding.pick3(ft_slide, ft_stick);
    let xi = sliding.pick3(xi_slide, xi);
    let force = add(scale(n, fn_total), ft);
    let nxf = cross(n, ft);
    let mut torque = scale(nxf, -arm_i);
    let mut torque_other = scale(nxf, -arm_j);
    if rolling_torque {
        let mu_r = F(inp.rolling_friction);
        let k = -mu_r * fn_bound;
        let on = mu_r.gt(zero);
        torque = on.pick3(add(torque, scale(ld(&inp.w_hat_i), k * ri)), torque);
        torque_other = on.pick3(
            add(torque_other, scale(ld(&inp.w_hat_j), k * rj)),
            torque_other,
        );
    }
    out.touching = delta.gt(zero).bools();
    out.redo = redo.bools();
    for c in 0..3 {
        out.force[c] = force[c].0;
        out.torque[c] = torque[c].0;
        out.torque_other[c] = torque_other[c].0;
        out.tangential_m[c] = xi[c].0;
    }
    out.normal_force_n = fn_total.0;
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::contact::{contact_force_split, ContactGeom, RollingModel};
    use crate::material::MaterialTable;
    use crate::math::{norm, norm2, unit, V3};
    use rig_config::rng::SplitMix64;

    fn v(rng: &mut SplitMix64, s: f64) -> V3 {
        [0, 1, 2].map(|_| s * (2.0 * rng.next_f64() - 1.0))
    }

    #[test]
    fn lanes_equal_the_scalar_kernel() {
        // random pairs around the peer size: apart, touching, opening and closing within the
        // step, sticking and sliding; every lane not flagged for redo must give the scalar
        // kernel's bits, springs included
        let table = MaterialTable::study();
        let dt = 3.76e-6;
        let mut rng = SplitMix64::new(7);
        let (mut touching, mut redo, mut sliding) = (0, 0, 0);
        for rolling in [RollingModel::ConstantTorque, RollingModel::None] {
            for _ in 0..2000 {
                let mut inp = LaneIn::default();
                let mut want = Vec::new();
                for l in 0..LANES {
                    let c = table.coeffs(l % 2, (l / 2) % 2);
                    let ri = 0.85e-3 * (0.7 + 0.6 * rng.next_f64());
                    let rj = 0.85e-3 * (0.7 + 0.6 * rng.next_f64());
                    let (mi, mj) = (4e-6 * ri / 0.85e-3, 4e-6 * rj / 0.85e-3);
                    let dir = v(&mut rng, 1.0);
                    let len = norm(dir);
                    let dist = (ri + rj) * (1.0 - 0.01 * (2.0 * rng.next_f64() - 0.5));
                    let d = dir.map(|x| x / len * dist);
                    let (vi, wi, vj, wj) = (
                        v(&mut rng, 0.3),
                        v(&mut rng, 300.0),
                        v(&mut rng, 0.3),
                        v(&mut rng, 300.0),
                    );
                    let hat = |w: V3| unit(w).unwrap_or([0.0; 3]);
                    let spring_scale = 2e-6 * rng.next_f64();
                    let spring = v(&mut rng, spring_scale);
                    for a in 0..3 {
                        inp.d[a][l] = d[a];
                        inp.v_i[a][l] = vi[a];
                        inp.w_i[a][l] = wi[a];
                        inp.v_j[a][l] = vj[a];
                        inp.w_j[a][l] = wj[a];
                        inp.w_hat_i[a][l] = hat(wi)[a];
                        inp.w_hat_j[a][l] = hat(wj)[a];
                        inp.tangential_m[a][l] = spring[a];
                    }
                    inp.radius_sum_m[l] = ri + rj;
                    inp.radius_i_m[l] = ri;
                    inp.radius_j_m[l] = rj;
                    inp.mass_i_kg[l] = mi;
                    inp.mass_j_kg[l] = mj;
                    inp.set_coeffs(l, c);
                    // the engine's scalar geometry (force.rs, `pair_geom`)
                    let dist = norm2(d).sqrt();
                    let n = scale(d, 1.0 / dist);
                    let delta = ri + rj - dist;
                    let (arm_i, arm_j) = (ri - 0.5 * delta, rj - 0.5 * delta);
                    let vci = add(vi, cross(wi, scale(n, -arm_i)));
                    let vcj = add(vj, cross(wj, scale(n, arm_j)));
                    let g = ContactGeom {
                        n,
                        overlap_m: delta,
                        r_star_m: ri * rj / (ri + rj),
                        m_star_kg: mi * mj / (mi + mj),
                        arm_m: arm_i,
                        radius_m: ri,
                        v_rel: sub(vci, vcj),
                        omega_hat: hat(wi),
                        omega_rel: sub(wi, wj),
                        rolling_inertia: 0.0,
                        arm_other_m: arm_j,
                        radius_other_m: rj,
                        omega_hat_other: hat(wj),
                    };
                    let (mut t, mut r) = (spring, [0.0; 3]);
                    let out = (delta > 0.0)
                        .then(|| contact_force_split(c, rolling, &g, &mut t, &mut r, dt));
                    want.push((out, t, delta, (n, c.static_friction)));
                }
                let mut got = LaneOut::default();
                hertz_lanes(&inp, rolling == RollingModel::ConstantTorque, dt, &mut got);
                for (l, (out, spring, delta, n_mu)) in want.into_iter().enumerate() {
                    assert_eq!(got.touching[l], delta > 0.0);
                    let Some(out) = out else { continue };
                    touching += 1;
                    if got.redo[l] {
                        redo += 1;
                        continue;
                    }
                    let at = |x: &Lane3| [x[0][l], x[1][l], x[2][l]];
                    assert_eq!(at(&got.force), out.force);
                    assert_eq!(at(&got.torque), out.torque);
                    assert_eq!(at(&got.torque_other), out.torque_other);
                    assert_eq!(got.normal_force_n[l], out.normal_force_n);
                    assert_eq!(at(&got.tangential_m), spring);
                    // on the Coulomb bound: |Ft| = μs Fn
                    let fn_n = out.normal_force_n;
                    let ftn = norm(sub(out.force, scale(n_mu.0, fn_n)));
                    let bound = n_mu.1 * fn_n.max(0.0);
                    sliding += usize::from((ftn - bound).abs() <= 1e-9 * bound);
                }
            }
        }
        // every regime was met
        assert!(
            touching > 4000 && redo > 100 && touching - redo > 3000,
            "{touching} {redo}"
        );
        assert!(
            sliding > 100 && sliding < touching - redo - 100,
            "{sliding}"
        );
    }
}
