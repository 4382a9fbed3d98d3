//! The force pass: every contact's force and torque, added to its two particles' loads.
//!
//! Owns the pair evaluation of one step: the one-at-a-time pass (any model) and the batched pass
//! (plain Hertz–Mindlin with no rolling spring, four pairs at a time through
//! [`crate::lanes`], and its AVX2 build), the wall contacts of a row, and the per-thread pair
//! buffers. The parent module owns the lists they walk and the gather that completes the loads.

use super::{Load, PairOut, Particles, Simulation, WALL_SLOTS};
use crate::contact::{
    contact_force, contact_force_split, ContactGeom, ContactOut, History, RollingModel,
};
use crate::geometry::{Pose, Wall, WallHit, MAX_MESH_HITS};
use crate::lanes::{hertz_lanes, LaneIn, LaneOut, LANES};
use crate::material::{MaterialTable, PairCoeffs};
use crate::math::{add, cross, norm2, scale, sub, V3};
use crate::par::{for_chunks, Layout, Rows};

/// The owner of a row: what the force pass reads of particle i once per row.
#[derive(Clone, Copy)]
struct Owner {
    x: V3,
    v: V3,
    w: V3,
    w_hat: V3,
    r: f64,
    m: f64,
    mat: usize,
    /// 1.4 m r², the sphere's moment of inertia about a tangent through its contact point (the
    /// rolling inertia of the EPSD model and of wall contacts).
    ir: f64,
}

impl Owner {
    #[inline(always)]
    fn of(p: &Particles, what: &[V3], i: usize) -> Owner {
        let (r, m) = (p.radius[i], p.mass[i]);
        Owner {
            x: p.position[i],
            v: p.velocity[i],
            w: p.omega[i],
            w_hat: what[i],
            r,
            m,
            mat: p.material[i] as usize,
            ir: 1.4 * m * r * r,
        }
    }
}

/// The geometry of pair (owner, j) at separation `d` = xi − xj (|d|² = `d2` > 0), or `None`
/// when it does not touch and has no cohesion to keep it.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn pair_geom(
    me: &Owner,
    p: &Particles,
    what: &[V3],
    j: usize,
    d: V3,
    d2: f64,
    c: &PairCoeffs,
    epsd: bool,
) -> Option<ContactGeom> {
    let dist = d2.sqrt();
    let n = scale(d, 1.0 / dist);
    let rj = p.radius[j];
    let rs = me.r + rj;
    let delta = rs - dist;
    if delta <= 0.0 && c.surface_energy_j_per_m2 <= 0.0 {
        return None;
    }
    let mj = p.mass[j];
    let arm_i = me.r - 0.5 * delta;
    let arm_j = rj - 0.5 * delta;
    let wj = p.omega[j];
    let vci = add(me.v, cross(me.w, scale(n, -arm_i)));
    let vcj = add(p.velocity[j], cross(wj, scale(n, arm_j)));
    let rolling_inertia = if epsd {
        let ir_j = 1.4 * mj * rj * rj;
        me.ir * ir_j / (me.ir + ir_j)
    } else {
        0.0
    };
    Some(ContactGeom {
        n,
        overlap_m: delta,
        r_star_m: me.r * rj / rs,
        m_star_kg: me.m * mj / (me.m + mj),
        arm_m: arm_i,
        radius_m: me.r,
        v_rel: sub(vci, vcj),
        omega_hat: me.w_hat,
        omega_rel: sub(me.w, wj),
        rolling_inertia,
        arm_other_m: arm_j,
        radius_other_m: rj,
        omega_hat_other: what[j],
    })
}

/// What the wall contacts of a row need besides the row.
struct WallKit<'a> {
    walls: &'a [Wall],
    poses: &'a [Pose],
    mats: &'a MaterialTable,
    rolling: RollingModel,
    gap: f64,
    dt: f64,
}

impl WallKit<'_> {
    /// Add the owner's wall contacts to `f` and `t` (walls from the candidate mask, then every
    /// wall past the 64th), updating their flags and histories.
    #[inline(always)]
    fn add_wall_contacts(
        &self,
        me: &Owner,
        wmask: u64,
        wonrow: &mut [bool],
        wrow: &mut [History],
        f: &mut V3,
        t: &mut V3,
    ) {
        let (walls, poses) = (self.walls, self.poses);
        let mut hits = [WallHit {
            n: [0.0; 3],
            distance_m: 0.0,
        }; MAX_MESH_HITS];
        let mut mask = wmask;
        let nwall = walls.len();
        let mut w_next = 64usize;
        loop {
            let w = if mask != 0 {
                let w = mask.trailing_zeros() as usize;
                mask &= mask - 1;
                w
            } else if w_next < nwall {
                w_next += 1;
                w_next - 1
            } else {
                break;
            };
            let (wall, pose) = (&walls[w], &poses[w]);
            let nh = wall.shape.hits(pose, me.x, me.r + self.gap, &mut hits);
            let flag = &mut wonrow[w * WALL_SLOTS];
            if nh == 0 {
                if *flag {
                    wrow[w * WALL_SLOTS].clear();
                    *flag = false;
                }
                continue;
            }
            let slot = &mut wrow[w * WALL_SLOTS];
            let c = self.mats.coeffs(me.mat, wall.material);
            for (k, hit) in hits.iter().take(nh).enumerate() {
                let delta = me.r - hit.distance_m;
                if delta <= 0.0 && c.surface_energy_j_per_m2 <= 0.0 {
                    if k == 0 {
                        slot.clear();
                        *flag = false;
                    }
                    continue;
                }
                let arm = hit.distance_m.max(0.0);
                let pc = sub(me.x, scale(hit.n, arm));
                let vw = pose.velocity_at(pc);
                let vci = add(me.v, cross(me.w, scale(hit.n, -arm)));
                let g = ContactGeom {
                    n: hit.n,
                    overlap_m: delta,
                    r_star_m: me.r,
                    m_star_kg: me.m,
                    arm_m: arm,
                    radius_m: me.r,
                    v_rel: sub(vci, vw),
                    omega_hat: me.w_hat,
                    omega_rel: sub(me.w, pose.angular_velocity()),
                    rolling_inertia: me.ir,
                    arm_other_m: 0.0,
                    radius_other_m: 0.0,
                    omega_hat_other: [0.0; 3],
                };
                // secondary mesh contacts (edges, corners) carry no tangential history
                let mut tmp = History::default();
                let h = if k == 0 {
                    *flag = true;
                    &mut *slot
                } else {
                    &mut tmp
                };
                let out = contact_force(c, self.rolling, &g, h, self.dt);
                *f = add(*f, out.force);
                *t = add(*t, out.torque);
            }
        }
    }
}

/// A pair within reach, listed by the batched force pass: its list entry (relative to the
/// chunk's first) and partner.
#[derive(Clone, Copy)]
struct LanePair {
    entry: u32,
    j: u32,
}

/// What the batched force pass reads: the state, the lists and the settings.
struct LaneCtx<'a> {
    p: &'a Particles,
    what: &'a [V3],
    wmask: &'a [u64],
    mats: &'a MaterialTable,
    idx: &'a [u32],
    off: &'a [u32],
    inner: &'a [u32],
    inner_len: &'a [u32],
    wk: WallKit<'a>,
    rolling_torque: bool,
    nw: usize,
    one_material: Option<&'a PairCoeffs>,
}

/// A chunk's rows of the per-pair and per-wall state the batched force pass updates (entries
/// relative to the chunk's first).
struct LaneRows<'a> {
    on: &'a mut [bool],
    ht: &'a mut [V3],
    hr: &'a mut [V3],
    pout: &'a mut [PairOut],
    won: &'a mut [bool],
    whist: &'a mut [History],
}

/// True where the batched kernel may run on 256-bit vectors (AVX2, detected at run time): the
/// same operations on wider registers, so the same bits (no fused multiply-add is enabled).
fn wide_lanes_available() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// [`LaneCtx::chunk`] compiled for AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn lane_chunk_avx2(
    ctx: &LaneCtx,
    lo: usize,
    loads: &mut [Load],
    rows: LaneRows,
    scratch: &mut LaneScratch,
) {
    ctx.chunk(lo, loads, rows, scratch);
}

impl LaneCtx<'_> {
    /// [`LaneCtx::chunk`] on 256-bit vectors where `wide` (which the caller has from
    /// [`wide_lanes_available`]), else on the baseline instruction set.
    fn chunk_dispatch(
        &self,
        wide: bool,
        lo: usize,
        loads: &mut [Load],
        rows: LaneRows,
        scratch: &mut LaneScratch,
    ) {
        #[cfg(target_arch = "x86_64")]
        if wide {
            // SAFETY: `wide` comes from `wide_lanes_available`, which checked at run time that
            // this processor has AVX2, the one requirement of `lane_chunk_avx2`.
            #[allow(unsafe_code)]
            unsafe {
                lane_chunk_avx2(self, lo, loads, rows, scratch)
            };
            return;
        }
        let _ = wide;
        self.chunk(lo, loads, rows, scratch);
    }

    /// The batched force pass over one chunk (particles `lo..lo + loads.len()`): list its
    /// pairs within reach, evaluate them [`LANES`] at a time, add the results row by row.
    #[inline(always)]
    fn chunk(&self, lo: usize, loads: &mut [Load], rows: LaneRows, scratch: &mut LaneScratch) {
        let LaneCtx {
            p,
            what,
            wmask,
            mats,
            idx,
            off,
            inner,
            inner_len,
            ref wk,
            rolling_torque,
            nw,
            one_material,
        } = *self;
        let LaneRows {
            on,
            ht,
            hr,
            pout,
            won,
            whist,
        } = rows;
        let (rolling, dt, gap, walls) = (wk.rolling, wk.dt, wk.gap, wk.walls);
        let hi = lo + loads.len();
        let base = off[lo] as usize;
        loads.fill(Load::default());
        let LaneScratch {
            pairs,
            row_start,
            results,
        } = scratch;
        pairs.clear();
        row_start.clear();
        results.clear();
        let mut inp = LaneIn::default();
        let mut out = LaneOut::default();
        if let Some(c) = one_material {
            for l in 0..LANES {
                inp.set_coeffs(l, c);
            }
        }
        // the pairs within reach, in row order, into the kernel's lanes (a batch at a time);
        // the others are forgotten
        let mut l = 0;
        for i in lo..hi {
            row_start.push(pairs.len() as u32);
            if !p.active[i] {
                continue;
            }
            let me = Owner::of(p, what, i);
            let start = off[i] as usize;
            let row = &idx[start..off[i + 1] as usize];
            for &k in &inner[start..start + inner_len[i] as usize] {
                let k = k as usize;
                let j = row[k] as usize;
                let d = sub(me.x, p.position[j]);
                let d2 = norm2(d);
                let rj = p.radius[j];
                let reach = me.r + rj + gap;
                let e = start + k - base;
                if d2 >= reach * reach || d2 == 0.0 {
                    if on[e] {
                        forget_pair(&mut on[e], &mut ht[e], &mut hr[e], false);
                    }
                    continue;
                }
                pairs.push(LanePair {
                    entry: e as u32,
                    j: j as u32,
                });
                if one_material.is_none() {
                    inp.set_coeffs(l, mats.coeffs(me.mat, p.material[j] as usize));
                }
                let (vj, wj, hj, t) = (p.velocity[j], p.omega[j], what[j], ht[e]);
                for a in 0..3 {
                    inp.d[a][l] = d[a];
                    inp.v_i[a][l] = me.v[a];
                    inp.w_i[a][l] = me.w[a];
                    inp.v_j[a][l] = vj[a];
                    inp.w_j[a][l] = wj[a];
                    inp.w_hat_i[a][l] = me.w_hat[a];
                    inp.w_hat_j[a][l] = hj[a];
                    inp.tangential_m[a][l] = t[a];
                }
                inp.radius_sum_m[l] = me.r + rj;
                inp.radius_i_m[l] = me.r;
                inp.radius_j_m[l] = rj;
                inp.mass_i_kg[l] = me.m;
                inp.mass_j_kg[l] = p.mass[j];
                l += 1;
                if l == LANES {
                    hertz_lanes(&inp, rolling_torque, dt, &mut out);
                    results.push(out);
                    l = 0;
                }
            }
        }
        row_start.push(pairs.len() as u32);
        if l > 0 {
            for pad in l..LANES {
                inp.pad(pad);
            }
            hertz_lanes(&inp, rolling_torque, dt, &mut out);
            results.push(out);
        }
        // rows in order: a row's pairs in list order, then its walls
        for i in lo..hi {
            if !p.active[i] {
                loads[i - lo] = Load::default();
                continue;
            }
            let Load {
                force: mut f,
                torque: mut t,
            } = loads[i - lo];
            let span = row_start[i - lo] as usize..row_start[i - lo + 1] as usize;
            for (n, q) in span.clone().zip(&pairs[span]) {
                let (j, e) = (q.j as usize, q.entry as usize);
                let (o, l) = (&results[n / LANES], n % LANES);
                let res = if o.redo[l] {
                    // opens or closes this step: the scalar kernel's correction
                    let me = Owner::of(p, what, i);
                    let d = sub(me.x, p.position[j]);
                    let c = mats.coeffs(me.mat, p.material[j] as usize);
                    match pair_geom(&me, p, what, j, d, norm2(d), c, false) {
                        Some(g) => contact_force_split(c, rolling, &g, &mut ht[e], &mut hr[e], dt),
                        None => ContactOut::default(),
                    }
                } else if !o.touching[l] {
                    if on[e] {
                        forget_pair(&mut on[e], &mut ht[e], &mut hr[e], false);
                    }
                    continue;
                } else {
                    let v = |x: &crate::lanes::Lane3| [x[0][l], x[1][l], x[2][l]];
                    ht[e] = v(&o.tangential_m);
                    ContactOut {
                        force: v(&o.force),
                        torque: v(&o.torque),
                        torque_other: v(&o.torque_other),
                        normal_force_n: o.normal_force_n[l],
                    }
                };
                let state = (&mut on[e], &mut ht[e], &mut hr[e], &mut pout[e]);
                add_pair(&res, (&mut f, &mut t), j, lo, loads, state, false);
            }
            if wmask[i] != 0 || walls.len() > 64 {
                let w = (i - lo) * nw;
                wk.add_wall_contacts(
                    &Owner::of(p, what, i),
                    wmask[i],
                    &mut won[w..w + nw],
                    &mut whist[w..w + nw],
                    &mut f,
                    &mut t,
                );
            }
            loads[i - lo] = Load {
                force: f,
                torque: t,
            };
        }
    }
}

/// A worker thread's buffers for the batched force pass, reused from step to step (they grow
/// to the largest chunk's pair count and stay).
#[derive(Default)]
struct LaneScratch {
    /// The chunk's pairs within reach, in row order.
    pairs: Vec<LanePair>,
    /// Per row of the chunk, its first pair (one past the end last).
    row_start: Vec<u32>,
    /// The kernel's results, one per batch of [`LANES`] pairs.
    results: Vec<LaneOut>,
}

thread_local! {
    static PAIRS: std::cell::RefCell<LaneScratch> = std::cell::RefCell::new(LaneScratch::default());
}

/// Add pair (i, j)'s result to i's running sums `acc` and to j: at once when j is in the chunk
/// (`loads` from particle `lo`), else through the pair's gather slot; or forget the pair when
/// it gave nothing (a JKR pair past its cut-off).
#[inline(always)]
fn add_pair(
    out: &ContactOut,
    acc: (&mut V3, &mut V3),
    j: usize,
    lo: usize,
    loads: &mut [Load],
    (on, ht, hr, slot): (&mut bool, &mut V3, &mut V3, &mut PairOut),
    epsd: bool,
) {
    if out.normal_force_n == 0.0 && out.force == [0.0; 3] {
        forget_pair(on, ht, hr, epsd);
        return;
    }
    *on = true;
    *acc.0 = add(*acc.0, out.force);
    *acc.1 = add(*acc.1, out.torque);
    if j < lo + loads.len() {
        let lj = &mut loads[j - lo];
        lj.force = sub(lj.force, out.force);
        lj.torque = add(lj.torque, out.torque_other);
    } else {
        *slot = PairOut {
            force_i: out.force,
            torque_j: out.torque_other,
        };
    }
}

/// A pair has opened: clear its contact flag and springs.
#[inline(always)]
pub(super) fn forget_pair(on: &mut bool, ht: &mut V3, hr: &mut V3, epsd: bool) {
    *on = false;
    *ht = [0.0; 3];
    if epsd {
        *hr = [0.0; 3];
    }
}

impl Simulation {
    /// The owner half of the force pass: each particle evaluates the pairs of its own row
    /// (neighbours of higher index; those in its inner list) and its walls. Rows are taken in
    /// fixed chunks of `pair_chunk` (at most 1024) particles, one chunk per task, in row order: a
    /// partner in the same chunk gets its share added to its load at once; a partner in another
    /// chunk gets it through `pout`, added by [`gather`] in the fixed order of the reverse index.
    pub(super) fn force_pass(&mut self) {
        let lanes = !self.scalar_pairs
            && !matches!(self.cfg.rolling, RollingModel::Epsd { .. })
            && !self.materials.any_cohesion();
        if lanes {
            self.force_pass_lanes();
        } else {
            self.force_pass_scalar();
        }
    }

    /// The force pass one contact at a time (any model).
    fn force_pass_scalar(&mut self) {
        let p = &self.particles;
        let what = &self.omega_hat;
        let wmask = &self.wmask;
        let mats = &self.materials;
        let walls = &self.walls;
        let poses = &self.poses;
        let idx = &self.idx;
        let rolling = self.cfg.rolling;
        let dt = self.dt_s;
        let gap = self.max_gap_m;
        let nw = walls.len() * WALL_SLOTS;
        let epsd = matches!(rolling, RollingModel::Epsd { .. });
        let off = &self.off;
        let (inner, inner_len) = (&self.inner, &self.inner_len);
        let wk = WallKit {
            walls,
            poses,
            mats,
            rolling,
            gap,
            dt,
        };
        for_chunks(
            0,
            &mut self.load,
            (
                &mut self.on[..],
                (&mut self.ht[..], (&mut self.hr[..], &mut self.pout[..])),
            ),
            Layout::Csr(off),
            (&mut self.won[..], &mut self.whist[..]),
            Layout::Stride(nw),
            self.pair_chunk,
            &|lo, loads: &mut [Load], mut rows, mut wrows| {
                let hi = lo + loads.len();
                loads.fill(Load::default());
                for i in lo..hi {
                    let len = (off[i + 1] - off[i]) as usize;
                    let ((onrow, (htrow, (hrrow, orow))), rest) = rows.split_rows(len);
                    rows = rest;
                    let ((wonrow, wrow), wrest): ((&mut [bool], &mut [History]), _) =
                        wrows.split_rows(nw);
                    wrows = wrest;
                    if !p.active[i] {
                        loads[i - lo] = Load::default();
                        continue;
                    }
                    let Load {
                        force: mut f,
                        torque: mut t,
                    } = loads[i - lo];
                    let me = Owner::of(p, what, i);
                    let start = off[i] as usize;
                    let row = &idx[start..off[i + 1] as usize];
                    for &k in &inner[start..start + inner_len[i] as usize] {
                        let k = k as usize;
                        let j = row[k] as usize;
                        let d = sub(me.x, p.position[j]);
                        let d2 = norm2(d);
                        let rs = me.r + p.radius[j];
                        let reach = rs + gap;
                        if d2 >= reach * reach || d2 == 0.0 {
                            if onrow[k] {
                                forget_pair(&mut onrow[k], &mut htrow[k], &mut hrrow[k], epsd);
                            }
                            continue;
                        }
                        let c = mats.coeffs(me.mat, p.material[j] as usize);
                        let Some(g) = pair_geom(&me, p, what, j, d, d2, c, epsd) else {
                            if onrow[k] {
                                forget_pair(&mut onrow[k], &mut htrow[k], &mut hrrow[k], epsd);
                            }
                            continue;
                        };
                        let out =
                            contact_force_split(c, rolling, &g, &mut htrow[k], &mut hrrow[k], dt);
                        let state = (&mut onrow[k], &mut htrow[k], &mut hrrow[k], &mut orow[k]);
                        add_pair(&out, (&mut f, &mut t), j, lo, loads, state, epsd);
                    }
                    wk.add_wall_contacts(&me, wmask[i], wonrow, wrow, &mut f, &mut t);
                    loads[i - lo] = Load {
                        force: f,
                        torque: t,
                    };
                }
            },
        );
    }

    /// The force pass for plain Hertz–Mindlin with no rolling friction or the constant torque
    /// (no JKR, no rolling spring): the same results, bit for bit, with the pairs evaluated
    /// [`LANES`] at a time by [`hertz_lanes`]. A chunk first walks its rows' inner lists and
    /// lists the pairs within reach (forgetting the others), then takes that list in batches and
    /// adds each pair's result to its owner, its partner and the walls in the same order as the
    /// one-at-a-time pass: row by row, a row's pairs in list order, then its walls.
    fn force_pass_lanes(&mut self) {
        let p = &self.particles;
        let mats = &self.materials;
        let walls = &self.walls;
        let rolling = self.cfg.rolling;
        let dt = self.dt_s;
        let gap = self.max_gap_m;
        let nw = walls.len() * WALL_SLOTS;
        let off = &self.off;
        let ctx = LaneCtx {
            p,
            what: &self.omega_hat,
            wmask: &self.wmask,
            mats,
            idx: &self.idx,
            off,
            inner: &self.inner,
            inner_len: &self.inner_len,
            wk: WallKit {
                walls,
                poses: &self.poses,
                mats,
                rolling,
                gap,
                dt,
            },
            rolling_torque: matches!(rolling, RollingModel::ConstantTorque),
            nw,
            // one particle material: the pair coefficients are the same in every lane
            one_material: match p.material.split_first() {
                Some((&m, rest)) if rest.iter().all(|&x| x == m) => {
                    Some(mats.coeffs(m as usize, m as usize))
                }
                _ => None,
            },
        };
        let wide = !self.no_wide_lanes && wide_lanes_available();
        for_chunks(
            0,
            &mut self.load,
            (
                &mut self.on[..],
                (&mut self.ht[..], (&mut self.hr[..], &mut self.pout[..])),
            ),
            Layout::Csr(off),
            (&mut self.won[..], &mut self.whist[..]),
            Layout::Stride(nw),
            self.pair_chunk,
            &|lo, loads: &mut [Load], (on, (ht, (hr, pout))), (won, whist)| {
                PAIRS.with(|cell| {
                    let rows = LaneRows {
                        on,
                        ht,
                        hr,
                        pout,
                        won,
                        whist,
                    };
                    let scratch = &mut *cell.borrow_mut();
                    ctx.chunk_dispatch(wide, lo, loads, rows, scratch);
                });
            },
        );
    }
}
