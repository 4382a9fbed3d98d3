//! Walls: planes, boxes (six planes), cylinders and triangle meshes (STL, ASCII or binary), each
//! with its own material and an optional kinematic motion (sinusoidal translation, steady
//! rotation). Contacts are found in the wall's body frame and mapped back to the world.

use crate::error::SimError;
use crate::math::{
    add, cross, dot, mat_mul, mat_t_mul, norm, rotation_matrix, scale, sub, unit, V3,
};

/// The shape of a wall, in its body frame (= world frame at t = 0).
#[derive(Debug, Clone)]
pub enum Shape {
    /// Infinite plane through `point` with unit `normal` pointing into the particle side.
    Plane {
        /// A point on the plane, m.
        point: V3,
        /// Unit normal towards the particles.
        normal: V3,
    },
    /// Lateral surface of a cylinder.
    Cylinder {
        /// A point on the axis, m.
        origin: V3,
        /// Unit axis direction.
        axis: V3,
        /// Radius, m.
        radius_m: f64,
        /// Axial extent (from `origin`, along `axis`), m; contacts only within it.
        extent_m: (f64, f64),
        /// Particles inside (a tube) rather than outside (a shaft).
        inside: bool,
    },
    /// A triangle mesh (two-sided).
    Mesh(TriMesh),
}

/// Sinusoidal translation x(t) = A sin(2πft + φ) along a unit direction (the vibrating hopper).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sinusoid {
    /// Unit direction.
    pub direction: V3,
    /// Peak amplitude A, m.
    pub amplitude_m: f64,
    /// Frequency f, Hz.
    pub frequency_hz: f64,
    /// Phase φ, rad.
    pub phase_rad: f64,
}

/// Steady rotation about an axis (the fluted wheel).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rotation {
    /// A point on the axis, m.
    pub center: V3,
    /// Unit axis.
    pub axis: V3,
    /// Angular speed, rad/s (right-handed about `axis`).
    pub omega_rad_per_s: f64,
}

/// Kinematic motion of a wall: rotation about its (translated) centre, then translation.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Motion {
    /// Optional sinusoidal translation.
    pub translation: Option<Sinusoid>,
    /// Optional steady rotation.
    pub rotation: Option<Rotation>,
}

/// A wall: shape, material index and motion.
#[derive(Debug, Clone)]
pub struct Wall {
    /// Shape in the body frame.
    pub shape: Shape,
    /// Index into the material table.
    pub material: usize,
    /// Kinematic motion.
    pub motion: Motion,
    /// Name for messages.
    pub name: String,
}

impl Wall {
    /// A plane wall.
    pub fn plane(name: &str, point: V3, normal: V3, material: usize) -> Result<Self, SimError> {
        let normal = unit(normal)
            .ok_or_else(|| SimError::Config(format!("wall {name}: zero or non-finite normal")))?;
        check_v3(name, "point", point)?;
        Ok(Self {
            shape: Shape::Plane { point, normal },
            material,
            motion: Motion::default(),
            name: name.into(),
        })
    }
    /// The six inward-facing planes of an axis-aligned box `lo`..`hi` (particles inside).
    pub fn box_inside(name: &str, lo: V3, hi: V3, material: usize) -> Result<Vec<Self>, SimError> {
        check_v3(name, "lo", lo)?;
        check_v3(name, "hi", hi)?;
        if (0..3).any(|k| hi[k] <= lo[k]) {
            return Err(SimError::Config(format!(
                "wall {name}: box hi must exceed lo on every axis"
            )));
        }
        let mut v = Vec::new();
        for k in 0..3 {
            let mut n = [0.0; 3];
            n[k] = 1.0;
            v.push(Self::plane(
                &format!("{name}.{}lo", ['x', 'y', 'z'][k]),
                lo,
                n,
                material,
            )?);
            n[k] = -1.0;
            v.push(Self::plane(
                &format!("{name}.{}hi", ['x', 'y', 'z'][k]),
                hi,
                n,
                material,
            )?);
        }
        Ok(v)
    }
    /// A cylinder wall.
    pub fn cylinder(
        name: &str,
        origin: V3,
        axis: V3,
        radius_m: f64,
        extent_m: (f64, f64),
        inside: bool,
        material: usize,
    ) -> Result<Self, SimError> {
        let axis = unit(axis)
            .ok_or_else(|| SimError::Config(format!("wall {name}: zero or non-finite axis")))?;
        check_v3(name, "origin", origin)?;
        crate::error::check_nonneg(format!("wall {name} radius_m"), radius_m, true)?;
        if extent_m.0.partial_cmp(&extent_m.1) != Some(std::cmp::Ordering::Less) {
            return Err(SimError::Config(format!(
                "wall {name}: cylinder extent must be increasing"
            )));
        }
        Ok(Self {
            shape: Shape::Cylinder {
                origin,
                axis,
                radius_m,
                extent_m,
                inside,
            },
            material,
            motion: Motion::default(),
            name: name.into(),
        })
    }
    /// A mesh wall.
    pub fn mesh(name: &str, mesh: TriMesh, material: usize) -> Self {
        Self {
            shape: Shape::Mesh(mesh),
            material,
            motion: Motion::default(),
            name: name.into(),
        }
    }
    /// The same wall with a motion.
    pub fn with_motion(mut self, motion: Motion) -> Result<Self, SimError> {
        if let Some(s) = motion.translation {
            check_v3(&self.name, "translation direction", s.direction)?;
            crate::error::check_nonneg(
                format!("wall {} amplitude_m", self.name),
                s.amplitude_m,
                false,
            )?;
            crate::error::check_nonneg(
                format!("wall {} frequency_hz", self.name),
                s.frequency_hz,
                false,
            )?;
        }
        if let Some(r) = motion.rotation {
            check_v3(&self.name, "rotation axis", r.axis)?;
            check_v3(&self.name, "rotation center", r.center)?;
            if !r.omega_rad_per_s.is_finite() {
                return Err(SimError::InvalidParameter {
                    what: format!("wall {} omega_rad_per_s", self.name),
                    value: r.omega_rad_per_s,
                    hint: "must be finite",
                });
            }
        }
        let mut m = motion;
        if let Some(s) = m.translation.as_mut() {
            s.direction = unit(s.direction).ok_or_else(|| {
                SimError::Config(format!("wall {}: zero translation direction", self.name))
            })?;
        }
        if let Some(r) = m.rotation.as_mut() {
            r.axis = unit(r.axis).ok_or_else(|| {
                SimError::Config(format!("wall {}: zero rotation axis", self.name))
            })?;
        }
        self.motion = m;
        Ok(self)
    }
}

/// How far a wall can move between two neighbour-list rebuilds, so that a rebuild can leave
/// out the particles it cannot reach before the next one (the engine's wall candidates).
#[derive(Debug, Clone, Copy)]
pub(crate) enum Sweep {
    /// Still: a candidate when its contacts at the reach are not empty.
    Still,
    /// Translating only, never more than `extra_m` from where it is now (2A for a sinusoid):
    /// a candidate when its contacts at reach + `extra_m` are not empty.
    Shifted {
        /// Largest displacement from the present position, m.
        extra_m: f64,
    },
    /// Turning (and maybe translating by up to `extra_m`): all of it stays inside the cylinder
    /// of radius `r_max_m` about the axis through `point` (world, now) along `axis`, between
    /// axial coordinates `h_lo_m` and `h_hi_m`.
    Turning {
        /// A point of the rotation axis, world frame, now.
        point: V3,
        /// Unit axis.
        axis: V3,
        /// Farthest point of the wall from the axis, m.
        r_max_m: f64,
        /// Lowest axial coordinate of the wall relative to `point`, m.
        h_lo_m: f64,
        /// Highest axial coordinate, m.
        h_hi_m: f64,
        /// Largest translation from the present position, m.
        extra_m: f64,
    },
    /// No bound (a turning plane): always a candidate.
    Always,
}

impl Wall {
    /// The largest displacement of a translating (and not turning) wall from any of its
    /// positions, m (0 for other walls): what its contact bins must answer beyond the reach.
    pub(crate) fn shift_extra_m(&self) -> f64 {
        match (self.motion.translation, self.motion.rotation) {
            (Some(s), None) => 2.0 * s.amplitude_m,
            _ => 0.0,
        }
    }

    /// This wall's sweep bound at `pose` (its pose now).
    pub(crate) fn sweep(&self, pose: &Pose) -> Sweep {
        let extra_m = self.motion.translation.map_or(0.0, |s| 2.0 * s.amplitude_m);
        let Some(r) = self.motion.rotation else {
            return if extra_m > 0.0 {
                Sweep::Shifted { extra_m }
            } else {
                Sweep::Still
            };
        };
        let (c, a) = (r.center, r.axis);
        let mut r_max: f64 = 0.0;
        let (mut h_lo, mut h_hi) = (f64::INFINITY, f64::NEG_INFINITY);
        let mut take = |v: V3, pad: f64| {
            let w = sub(v, c);
            let h = dot(w, a);
            let rr = norm(sub(w, scale(a, h)));
            r_max = r_max.max(rr + pad);
            h_lo = h_lo.min(h - pad);
            h_hi = h_hi.max(h + pad);
        };
        match &self.shape {
            Shape::Plane { .. } => return Sweep::Always,
            Shape::Cylinder {
                origin,
                axis,
                radius_m,
                extent_m,
                ..
            } => {
                take(add(*origin, scale(*axis, extent_m.0)), *radius_m);
                take(add(*origin, scale(*axis, extent_m.1)), *radius_m);
            }
            Shape::Mesh(m) => {
                for t in &m.tris {
                    for v in t {
                        take(*v, 0.0);
                    }
                }
            }
        }
        Sweep::Turning {
            point: add(c, pose.offset),
            axis: a,
            r_max_m: r_max,
            h_lo_m: h_lo,
            h_hi_m: h_hi,
            extra_m,
        }
    }
}

impl Sweep {
    /// Can the wall touch a sphere at `p` with reach `reach` (radius + gap + skin) before the
    /// next rebuild? `hits` is scratch space for the contact query.
    #[inline]
    pub(crate) fn may_touch(
        &self,
        wall: &Wall,
        pose: &Pose,
        p: V3,
        reach: f64,
        hits: &mut [WallHit; MAX_MESH_HITS],
    ) -> bool {
        match *self {
            Sweep::Still => wall.shape.hits(pose, p, reach, hits) > 0,
            Sweep::Shifted { extra_m } => wall.shape.hits(pose, p, reach + extra_m, hits) > 0,
            Sweep::Turning {
                point,
                axis,
                r_max_m,
                h_lo_m,
                h_hi_m,
                extra_m,
            } => {
                let w = sub(p, point);
                let h = dot(w, axis);
                let m = reach + extra_m;
                h >= h_lo_m - m && h <= h_hi_m + m && norm(sub(w, scale(axis, h))) <= r_max_m + m
            }
            Sweep::Always => true,
        }
    }
}

fn check_v3(name: &str, what: &str, v: V3) -> Result<(), SimError> {
    if !crate::math::finite3(v) {
        return Err(SimError::Config(format!(
            "wall {name}: {what} is not finite"
        )));
    }
    Ok(())
}

/// The pose of a wall at one instant (rotation R, offset u: x_world = R(x_body − c) + c + u).
#[derive(Debug, Clone, Copy)]
pub struct Pose {
    rot: [[f64; 3]; 3],
    center: V3,
    offset: V3,
    lin_vel: V3,
    ang_vel: V3,
    identity: bool,
}

impl Motion {
    /// The pose at time `t_s`.
    pub fn pose(&self, t_s: f64) -> Pose {
        let (offset, lin_vel) = match self.translation {
            Some(s) => {
                let w = 2.0 * std::f64::consts::PI * s.frequency_hz;
                let ph = w * t_s + s.phase_rad;
                (
                    scale(s.direction, s.amplitude_m * ph.sin()),
                    scale(s.direction, s.amplitude_m * w * ph.cos()),
                )
            }
            None => ([0.0; 3], [0.0; 3]),
        };
        let (rot, center, ang_vel) = match self.rotation {
            Some(r) => (
                rotation_matrix(r.axis, r.omega_rad_per_s * t_s),
                r.center,
                scale(r.axis, r.omega_rad_per_s),
            ),
            None => (
                [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
                [0.0; 3],
                [0.0; 3],
            ),
        };
        let identity = self.translation.is_none() && self.rotation.is_none();
        Pose {
            rot,
            center,
            offset,
            lin_vel,
            ang_vel,
            identity,
        }
    }
}

impl Pose {
    #[inline(always)]
    fn to_body(self, p: V3) -> V3 {
        if self.identity {
            return p;
        }
        add(
            mat_t_mul(&self.rot, sub(sub(p, self.offset), self.center)),
            self.center,
        )
    }
    #[inline(always)]
    fn to_world_dir(self, d: V3) -> V3 {
        if self.identity {
            return d;
        }
        mat_mul(&self.rot, d)
    }
    /// Velocity of the wall material at world point `p`, m/s.
    #[inline(always)]
    pub fn velocity_at(&self, p: V3) -> V3 {
        if self.identity {
            return [0.0; 3];
        }
        add(
            self.lin_vel,
            cross(self.ang_vel, sub(p, add(self.center, self.offset))),
        )
    }
    /// Angular velocity of the wall, rad/s.
    #[inline(always)]
    pub fn angular_velocity(&self) -> V3 {
        self.ang_vel
    }
}

/// One wall contact found for a particle (world frame).
#[derive(Debug, Clone, Copy)]
pub struct WallHit {
    /// Unit normal, wall → particle centre.
    pub n: V3,
    /// Distance from the particle centre to the wall surface, m.
    pub distance_m: f64,
}

/// Up to this many separate mesh contacts per particle and mesh (edges, concave corners).
pub const MAX_MESH_HITS: usize = 4;

impl Shape {
    /// Contacts of a sphere at world `p` with radius `reach` (radius plus any cohesion gap).
    /// Writes into `out`, returns how many (planes and cylinders: 0 or 1).
    #[inline]
    pub fn hits(
        &self,
        pose: &Pose,
        p: V3,
        reach: f64,
        out: &mut [WallHit; MAX_MESH_HITS],
    ) -> usize {
        let pb = pose.to_body(p);
        match self {
            Shape::Plane { point, normal } => {
                let s = dot(sub(pb, *point), *normal);
                if s < reach {
                    out[0] = WallHit {
                        n: pose.to_world_dir(*normal),
                        distance_m: s,
                    };
                    1
                } else {
                    0
                }
            }
            Shape::Cylinder {
                origin,
                axis,
                radius_m,
                extent_m,
                inside,
            } => {
                let w = sub(pb, *origin);
                let h = dot(w, *axis);
                if h < extent_m.0 || h > extent_m.1 {
                    return 0;
                }
                let radial = sub(w, scale(*axis, h));
                let rho = norm(radial);
                if rho <= 0.0 {
                    return 0;
                }
                let (s, nb) = if *inside {
                    (radius_m - rho, scale(radial, -1.0 / rho))
                } else {
                    (rho - radius_m, scale(radial, 1.0 / rho))
                };
                if s < reach {
                    out[0] = WallHit {
                        n: pose.to_world_dir(nb),
                        distance_m: s,
                    };
                    1
                } else {
                    0
                }
            }
            Shape::Mesh(m) => m.hits(pose, pb, reach, out),
        }
    }
}

/// A triangle mesh with precomputed normals, bounds and (once the engine has called
/// [`TriMesh::prepare_search`]) a uniform bin grid over its body frame, so that a contact query
/// looks at the triangles near the particle only instead of all of them.
#[derive(Debug, Clone)]
pub struct TriMesh {
    tris: Vec<[V3; 3]>,
    normals: Vec<V3>,
    lo: V3,
    hi: V3,
    bins: MeshBins,
}

/// Uniform bins over a mesh's (inflated) bounding box: bin c lists, in ascending order, every
/// triangle that comes within `margin_m` of some point of the bin. A query of reach ≤ `margin_m`
/// at point p therefore needs only the triangles of p's bin, and visits them in the same order as
/// a scan over all triangles would (the same contacts, bit for bit).
#[derive(Debug, Clone, Default)]
struct MeshBins {
    /// Largest query reach the bins answer, m (0: not built, scan everything).
    margin_m: f64,
    lo: V3,
    inv_h: f64,
    dims: [usize; 3],
    /// CSR: bin c holds `tris[start[c]..start[c + 1]]`.
    start: Vec<u32>,
    tris: Vec<u32>,
}

/// Most bins a mesh grid may have.
const MAX_MESH_BINS: usize = 1 << 21;

impl MeshBins {
    fn build(mesh_lo: V3, mesh_hi: V3, tris: &[[V3; 3]], normals: &[V3], margin_m: f64) -> Self {
        let lo = mesh_lo.map(|x| x - margin_m);
        let hi = mesh_hi.map(|x| x + margin_m);
        let ext = [0, 1, 2].map(|k| (hi[k] - lo[k]).max(margin_m));
        let target = (8 * tris.len()).clamp(1024, 1 << 18) as f64;
        let mut h = ((ext[0] * ext[1] * ext[2]) / target).cbrt().max(margin_m);
        let dims = loop {
            let d = ext.map(|e| ((e / h).ceil() as usize).max(1));
            if d[0].saturating_mul(d[1]).saturating_mul(d[2]) <= MAX_MESH_BINS {
                break d;
            }
            h *= 1.25;
        };
        let mut b = MeshBins {
            margin_m,
            lo,
            inv_h: 1.0 / h,
            dims,
            start: vec![0; dims[0] * dims[1] * dims[2] + 1],
            tris: Vec::new(),
        };
        // two passes over the same (triangle, bin) pairs: count, then fill in triangle order
        let mut near = Vec::new();
        let mut start = vec![0u32; b.start.len()];
        for (tri, nrm) in tris.iter().zip(normals) {
            near.clear();
            b.bins_near(tri, *nrm, h, &mut near);
            for &c in &near {
                start[c + 1] += 1;
            }
        }
        for c in 0..start.len() - 1 {
            start[c + 1] += start[c];
        }
        let mut list = vec![0u32; start[start.len() - 1] as usize];
        let mut cursor = start.clone();
        for (t, (tri, nrm)) in tris.iter().zip(normals).enumerate() {
            near.clear();
            b.bins_near(tri, *nrm, h, &mut near);
            for &c in &near {
                list[cursor[c] as usize] = t as u32;
                cursor[c] += 1;
            }
        }
        b.start = start;
        b.tris = list;
        b
    }

    /// Bins that may hold a point within `margin_m` of the triangle: inside its bounding box
    /// inflated by the margin, and within margin + half a bin's extent of its plane.
    fn bins_near(&self, tri: &[V3; 3], nrm: V3, h: f64, out: &mut Vec<usize>) {
        let m = self.margin_m;
        let mut c0 = [0usize; 3];
        let mut c1 = [0usize; 3];
        for k in 0..3 {
            let tlo = tri[0][k].min(tri[1][k]).min(tri[2][k]) - m;
            let thi = tri[0][k].max(tri[1][k]).max(tri[2][k]) + m;
            c0[k] = self.coord(k, tlo);
            c1[k] = self.coord(k, thi);
        }
        let slack = m + 0.5 * h * (nrm[0].abs() + nrm[1].abs() + nrm[2].abs());
        for z in c0[2]..=c1[2] {
            for y in c0[1]..=c1[1] {
                for x in c0[0]..=c1[0] {
                    let centre = [
                        self.lo[0] + (x as f64 + 0.5) * h,
                        self.lo[1] + (y as f64 + 0.5) * h,
                        self.lo[2] + (z as f64 + 0.5) * h,
                    ];
                    if dot(sub(centre, tri[0]), nrm).abs() <= slack {
                        out.push(x + self.dims[0] * (y + self.dims[1] * z));
                    }
                }
            }
        }
    }

    #[inline(always)]
    fn coord(&self, k: usize, v: f64) -> usize {
        (((v - self.lo[k]) * self.inv_h).max(0.0) as usize).min(self.dims[k] - 1)
    }

    /// The triangles of the bin holding body-frame point `p`.
    #[inline]
    fn near(&self, p: V3) -> &[u32] {
        let c = self.coord(0, p[0])
            + self.dims[0] * (self.coord(1, p[1]) + self.dims[1] * self.coord(2, p[2]));
        &self.tris[self.start[c] as usize..self.start[c + 1] as usize]
    }

    fn memory_bytes(&self) -> usize {
        (self.start.capacity() + self.tris.capacity()) * 4
    }
}

impl TriMesh {
    /// A mesh from triangles; refuses degenerate (zero-area) or non-finite triangles, naming the
    /// triangle index.
    pub fn new(source_name: &str, tris: Vec<[V3; 3]>) -> Result<Self, SimError> {
        if tris.is_empty() {
            return Err(SimError::Mesh {
                source_name: source_name.into(),
                message: "no triangles".into(),
            });
        }
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        let mut normals = Vec::with_capacity(tris.len());
        for (k, t) in tris.iter().enumerate() {
            for v in t {
                if !crate::math::finite3(*v) {
                    return Err(SimError::Mesh {
                        source_name: source_name.into(),
                        message: format!("triangle {k} has a non-finite vertex"),
                    });
                }
                for a in 0..3 {
                    lo[a] = lo[a].min(v[a]);
                    hi[a] = hi[a].max(v[a]);
                }
            }
            let c = cross(sub(t[1], t[0]), sub(t[2], t[0]));
            let area2 = norm(c);
            let longest = norm(sub(t[1], t[0]))
                .max(norm(sub(t[2], t[1])))
                .max(norm(sub(t[0], t[2])));
            if area2.partial_cmp(&(1e-9 * longest * longest)) != Some(std::cmp::Ordering::Greater) {
                return Err(SimError::Mesh {
                    source_name: source_name.into(),
                    message: format!("triangle {k} is degenerate (zero area: repeated or collinear vertices); repair the mesh"),
                });
            }
            normals.push(scale(c, 1.0 / area2));
        }
        Ok(Self {
            tris,
            normals,
            lo,
            hi,
            bins: MeshBins::default(),
        })
    }

    /// Build the bin grid for queries of reach up to `max_reach_m` (particle radius plus cohesion
    /// gap plus neighbour skin); the engine calls this whenever the largest reach grows. Queries
    /// with a larger reach than prepared fall back to scanning every triangle (same result).
    pub fn prepare_search(&mut self, max_reach_m: f64) {
        if !(max_reach_m > 0.0 && max_reach_m.is_finite()) || max_reach_m <= self.bins.margin_m {
            return;
        }
        // headroom so that a slowly growing reach (a factory adding larger particles) rarely rebins
        self.bins = MeshBins::build(
            self.lo,
            self.hi,
            &self.tris,
            &self.normals,
            1.25 * max_reach_m,
        );
    }

    /// Largest query reach the bin grid answers, m (0 before [`TriMesh::prepare_search`]).
    pub fn search_reach_m(&self) -> f64 {
        self.bins.margin_m
    }

    /// Heap bytes held (triangles, normals, bins).
    pub fn memory_bytes(&self) -> usize {
        self.tris.capacity() * std::mem::size_of::<[V3; 3]>()
            + self.normals.capacity() * std::mem::size_of::<V3>()
            + self.bins.memory_bytes()
    }
    /// Number of triangles.
    pub fn len(&self) -> usize {
        self.tris.len()
    }
    /// True for a mesh without triangles (never: construction refuses it).
    pub fn is_empty(&self) -> bool {
        self.tris.is_empty()
    }
    /// The triangles.
    pub fn triangles(&self) -> &[[V3; 3]] {
        &self.tris
    }

    /// Read an STL file (binary or ASCII), scaling coordinates by `scale_to_m` (e.g. 1e-3 for mm).
    pub fn read_stl(path: &std::path::Path, scale_to_m: f64) -> Result<Self, SimError> {
        let bytes = std::fs::read(path).map_err(|e| SimError::Io {
            path: path.display().to_string(),
            source: e,
        })?;
        Self::parse_stl(&path.display().to_string(), &bytes, scale_to_m)
    }

    /// Parse STL bytes (binary when the size matches the binary layout, else ASCII).
    pub fn parse_stl(name: &str, bytes: &[u8], scale_to_m: f64) -> Result<Self, SimError> {
        crate::error::check_nonneg(format!("{name} scale_to_m"), scale_to_m, true)?;
        let err = |m: String| SimError::Mesh {
            source_name: name.into(),
            message: m,
        };
        let binary = bytes.len() >= 84 && {
            let n = u32::from_le_bytes([bytes[80], bytes[81], bytes[82], bytes[83]]) as usize;
            bytes.len() == 84 + 50 * n
        };
        let mut tris = Vec::new();
        if binary {
            let n = (bytes.len() - 84) / 50;
            for k in 0..n {
                let b = &bytes[84 + 50 * k..84 + 50 * (k + 1)];
                let f = |o: usize| {
                    f32::from_le_bytes([b[o], b[o + 1], b[o + 2], b[o + 3]]) as f64 * scale_to_m
                };
                let v = |i: usize| [f(12 + 12 * i), f(16 + 12 * i), f(20 + 12 * i)];
                tris.push([v(0), v(1), v(2)]);
            }
        } else {
            let text = std::str::from_utf8(bytes)
                .map_err(|_| err("neither binary STL (size mismatch) nor ASCII text".into()))?;
            if !text.trim_start().starts_with("solid") {
                return Err(err(
                    "neither binary STL (size mismatch) nor ASCII STL (no 'solid')".into(),
                ));
            }
            let mut verts: Vec<V3> = Vec::new();
            for (ln, line) in text.lines().enumerate() {
                let mut it = line.split_whitespace();
                match it.next() {
                    Some("vertex") => {
                        let mut v = [0.0; 3];
                        for c in v.iter_mut() {
                            let tok = it.next().ok_or_else(|| {
                                err(format!("line {}: vertex needs 3 numbers", ln + 1))
                            })?;
                            *c = tok
                                .parse::<f64>()
                                .map_err(|_| err(format!("line {}: bad number '{tok}'", ln + 1)))?
                                * scale_to_m;
                        }
                        verts.push(v);
                    }
                    Some("endloop") => {
                        if verts.len() != 3 {
                            return Err(err(format!(
                                "line {}: facet with {} vertices (need 3)",
                                ln + 1,
                                verts.len()
                            )));
                        }
                        tris.push([verts[0], verts[1], verts[2]]);
                        verts.clear();
                    }
                    _ => {}
                }
            }
        }
        Self::new(name, tris)
    }

    /// Write as binary STL (for the parametric geometry).
    pub fn to_binary_stl(&self) -> Vec<u8> {
        let mut b = vec![0u8; 80];
        b.extend_from_slice(&(self.tris.len() as u32).to_le_bytes());
        for (t, n) in self.tris.iter().zip(&self.normals) {
            for v in std::iter::once(n).chain(t.iter()) {
                for c in v {
                    b.extend_from_slice(&(*c as f32).to_le_bytes());
                }
            }
            b.extend_from_slice(&[0, 0]);
        }
        b
    }

    fn hits(&self, pose: &Pose, pb: V3, reach: f64, out: &mut [WallHit; MAX_MESH_HITS]) -> usize {
        if (0..3).any(|a| pb[a] < self.lo[a] - reach || pb[a] > self.hi[a] + reach) {
            return 0;
        }
        let mut n_hits = 0usize;
        let mut cand: [(f64, V3); MAX_MESH_HITS] = [(0.0, [0.0; 3]); MAX_MESH_HITS];
        if reach <= self.bins.margin_m {
            for &t in self.bins.near(pb) {
                let t = t as usize;
                self.candidate(t, pb, reach, &mut cand, &mut n_hits);
            }
        } else {
            for t in 0..self.tris.len() {
                self.candidate(t, pb, reach, &mut cand, &mut n_hits);
            }
        }
        // deepest first, so history slot 0 follows the main contact
        cand[..n_hits].sort_by(|a, b| a.0.total_cmp(&b.0));
        for k in 0..n_hits {
            out[k] = WallHit {
                n: pose.to_world_dir(cand[k].1),
                distance_m: cand[k].0,
            };
        }
        n_hits
    }

    /// Triangle `t` as a contact candidate of body-frame point `pb`: kept when within `reach`,
    /// merged with a nearly parallel candidate already found (shared edges, coplanar faces).
    #[inline(always)]
    fn candidate(
        &self,
        t: usize,
        pb: V3,
        reach: f64,
        cand: &mut [(f64, V3); MAX_MESH_HITS],
        n_hits: &mut usize,
    ) {
        let tri = &self.tris[t];
        let s = dot(sub(pb, tri[0]), self.normals[t]);
        if s.abs() >= reach {
            return;
        }
        let q = closest_point_on_triangle(pb, tri);
        let d = sub(pb, q);
        let dist = norm(d);
        if dist >= reach || dist <= 0.0 {
            return;
        }
        let nb = scale(d, 1.0 / dist);
        for c in cand.iter_mut().take(*n_hits) {
            if dot(c.1, nb) > 0.95 {
                if dist < c.0 {
                    *c = (dist, nb);
                }
                return;
            }
        }
        if *n_hits < MAX_MESH_HITS {
            cand[*n_hits] = (dist, nb);
            *n_hits += 1;
        }
    }
}

/// Closest point on triangle `t` to `p` (Ericson, Real-Time Collision Detection, 5.1.5).
pub fn closest_point_on_triangle(p: V3, t: &[V3; 3]) -> V3 {
    let (a, b, c) = (t[0], t[1], t[2]);
    let ab = sub(b, a);
    let ac = sub(c, a);
    let ap = sub(p, a);
    let d1 = dot(ab, ap);
    let d2 = dot(ac, ap);
    if d1 <= 0.0 && d2 <= 0.0 {
        return a;
    }
    let bp = sub(p, b);
    let d3 = dot(ab, bp);
    let d4 = dot(ac, bp);
    if d3 >= 0.0 && d4 <= d3 {
        return b;
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        let v = d1 / (d1 - d3);
        return add(a, scale(ab, v));
    }
    let cp = sub(p, c);
    let d5 = dot(ab, cp);
    let d6 = dot(ac, cp);
    if d6 >= 0.0 && d5 <= d6 {
        return c;
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        let w = d2 / (d2 - d6);
        return add(a, scale(ac, w));
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return add(b, scale(sub(c, b), w));
    }
    let denom = 1.0 / (va + vb + vc);
    let v = vb * denom;
    let w = vc * denom;
    add(a, add(scale(ab, v), scale(ac, w)))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square() -> Vec<[V3; 3]> {
        vec![
            [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0]],
            [[0.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0]],
        ]
    }

    #[test]
    fn stl_binary_and_ascii_round_trip() {
        let m = TriMesh::new("sq", square()).unwrap();
        let bin = m.to_binary_stl();
        let back = TriMesh::parse_stl("b", &bin, 1.0).unwrap();
        assert_eq!(back.len(), 2);
        let ascii = "solid sq\n facet normal 0 0 1\n  outer loop\n   vertex 0 0 0\n   vertex 1000 0 0\n   vertex 1000 1000 0\n  endloop\n endfacet\nendsolid\n";
        let a = TriMesh::parse_stl("a", ascii.as_bytes(), 1e-3).unwrap();
        assert!((a.triangles()[0][1][0] - 1.0).abs() < 1e-12);
    }

    #[test]
    fn degenerate_triangle_is_named() {
        let mut t = square();
        t.push([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0], [2.0, 2.0, 2.0]]);
        let e = TriMesh::new("bad.stl", t).unwrap_err().to_string();
        assert!(e.contains("triangle 2") && e.contains("degenerate"), "{e}");
        let e = TriMesh::parse_stl("x", b"garbage", 1.0)
            .unwrap_err()
            .to_string();
        assert!(e.contains("neither"), "{e}");
    }

    #[test]
    fn coplanar_triangles_give_one_contact() {
        let m = TriMesh::new("sq", square()).unwrap();
        let pose = Motion::default().pose(0.0);
        let mut out = [WallHit {
            n: [0.0; 3],
            distance_m: 0.0,
        }; MAX_MESH_HITS];
        // above the shared diagonal
        let k = Shape::Mesh(m).hits(&pose, [0.5, 0.5, 0.09], 0.1, &mut out);
        assert_eq!(k, 1);
        assert!((out[0].distance_m - 0.09).abs() < 1e-12 && (out[0].n[2] - 1.0).abs() < 1e-12);
    }

    /// A wavy 24 × 24-cell surface (1152 triangles, tilted every which way) plus a vertical fin.
    fn wavy_mesh() -> TriMesh {
        let n = 24;
        let z = |i: usize, j: usize| 0.01 * ((i as f64 * 0.7).sin() + (j as f64 * 1.3).cos());
        let v = |i: usize, j: usize| [i as f64 * 0.01, j as f64 * 0.01, z(i, j)];
        let mut t = Vec::new();
        for i in 0..n {
            for j in 0..n {
                t.push([v(i, j), v(i + 1, j), v(i + 1, j + 1)]);
                t.push([v(i, j), v(i + 1, j + 1), v(i, j + 1)]);
            }
        }
        t.push([[0.1, 0.0, 0.0], [0.1, 0.2, 0.0], [0.1, 0.1, 0.05]]);
        TriMesh::new("wavy", t).unwrap()
    }

    #[test]
    fn binned_mesh_search_gives_the_brute_force_contacts() {
        let brute = wavy_mesh();
        let mut binned = brute.clone();
        binned.prepare_search(0.004);
        assert!(binned.search_reach_m() >= 0.004);
        let (sb, sn) = (Shape::Mesh(brute), Shape::Mesh(binned));
        let pose = Motion::default().pose(0.0);
        let blank = WallHit {
            n: [0.0; 3],
            distance_m: 0.0,
        };
        let mut rng = rig_config::rng::SplitMix64::new(7);
        let (mut contacts, mut visited) = (0usize, 0usize);
        for k in 0..4000 {
            let p = [
                -0.01 + 0.26 * rng.next_f64(),
                -0.01 + 0.26 * rng.next_f64(),
                -0.025 + 0.08 * rng.next_f64(),
            ];
            // reaches within the prepared one, and a few beyond it (brute-force fallback)
            let reach = if k % 10 == 0 {
                0.008
            } else {
                0.004 * rng.next_f64()
            };
            let (mut a, mut b) = ([blank; MAX_MESH_HITS], [blank; MAX_MESH_HITS]);
            let na = sb.hits(&pose, p, reach, &mut a);
            let nb = sn.hits(&pose, p, reach, &mut b);
            assert_eq!(na, nb, "hit count at {p:?} reach {reach}");
            for (x, y) in a.iter().zip(&b).take(na) {
                assert_eq!(x.distance_m.to_bits(), y.distance_m.to_bits(), "at {p:?}");
                assert_eq!(x.n, y.n, "at {p:?}");
            }
            contacts += na;
            if let Shape::Mesh(m) = &sn {
                visited += m.bins.near(p).len();
            }
        }
        assert!(
            contacts > 500,
            "the sample should touch the mesh often: {contacts}"
        );
        // the bins must actually prune: far fewer triangles looked at than the 1153 of a scan
        let mean = visited as f64 / 4000.0;
        assert!(mean < 40.0, "mean triangles per query {mean}");
    }

    #[test]
    fn moving_wall_pose_and_velocity() {
        let m = Motion {
            translation: Some(Sinusoid {
                direction: [0.0, 0.0, 1.0],
                amplitude_m: 1e-3,
                frequency_hz: 50.0,
                phase_rad: 0.0,
            }),
            rotation: None,
        };
        let p = m.pose(0.0);
        let v = p.velocity_at([0.0; 3]);
        assert!((v[2] - 1e-3 * 2.0 * std::f64::consts::PI * 50.0).abs() < 1e-12);
        let r = Motion {
            translation: None,
            rotation: Some(Rotation {
                center: [0.0; 3],
                axis: [0.0, 0.0, 1.0],
                omega_rad_per_s: 2.0,
            }),
        };
        let v = r.pose(0.3).velocity_at([1.0, 0.0, 0.0]);
        assert!((v[1] - 2.0).abs() < 1e-12);
    }
}
