//! The twin's hopper and metering box as triangle meshes, in metres, with the outlet plane at
//! z = 0 and the outlet on the z axis.
//!
//! - **Hopper** (two meshes, vibrating together): the study's inside dimensions, 300 × 200 mm in plan and
//!   250 mm tall, closed by a lid; its lower part a pyramidal taper from the full section at
//!   `taper_height_m` down to a square bottom plate of `bottom_side_m` holding the 50 mm circular
//!   outlet (`study::floor_with_outlet`). Below the outlet the **metering box**: a duct
//!   (`duct_height_m`) narrowing from the outlet's width to a slot (`slot_width_m`) above the
//!   wheel, two end plates and a cylindrical shell around the wheel, `clearance_m` outside the
//!   flute tips, open at the top (the inlet, where the slot meets it) and over an **exit
//!   window** on the +x side below the axis. Everything that leaves
//!   the hopper passes the flutes and falls out of that window.
//! - **Wheel** (one mesh, vibrating with the hopper and turning): the study's 80 mm external-
//!   fluted wheel with 6 flutes, its axis along y at `axis_z_m()`: solid teeth (two radial faces
//!   and a faceted tip arc each) between grooves `flute_depth_m` deep and `flute_angle_deg` wide,
//!   the groove bottoms a faceted hub. Positive speed turns the top of the wheel towards +x, so a
//!   flute fills at the inlet, travels under the shell on the +x side and empties at the window.
//!
//! The study gives the hopper's inside dimensions, the outlet and the wheel's diameter and flute
//! count; its Figure 14 (dimensions in cm) is not reproduced in the text, so the taper, the duct and
//! slot, the shell, the flute depth and width and the wheel's length are this model's assumptions,
//! chosen as documented in `docs/dem.md` ("The twin: the scaled hopper"): a flat 300 × 200 mm
//! floor with a 50 mm hole would keep all but ~0.1 kg of the 1 kg charge at the urea's 33° angle of repose, against the
//! 464 g the bench discharges in 30 s without vibration, so the hopper must converge on the
//! outlet.
//!
//! A **slice** keeps |y| ≤ W/2 of everything: every triangle is clipped to the slab and two
//! walls close it (the wheel and the box get at most the slab's length), for cases small enough
//! to run unscaled.

use serde::{Deserialize, Serialize};

use crate::error::SimError;
use crate::geometry::TriMesh;
use crate::math::{cross, norm, sub, V3};
use crate::study::floor_with_outlet;

/// The twin's geometry (defaults: the study's dimensions where it gives them; see the module
/// docs for which are assumptions).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TwinGeometry {
    /// Hopper inside length (x), m: the study's 0.300.
    pub hopper_length_m: f64,
    /// Hopper inside width (y), m: the study's 0.200.
    pub hopper_width_m: f64,
    /// Hopper inside height above the outlet plane, m: the study's 0.250.
    pub hopper_height_m: f64,
    /// Height of the top of the taper above the outlet plane, m (assumed 0.120: 45° on the long
    /// sides, 60° on the short ones, both steeper than the urea's 33° repose angle).
    pub taper_height_m: f64,
    /// Side of the square bottom plate holding the outlet, m (assumed 0.060).
    pub bottom_side_m: f64,
    /// Outlet diameter, m: the study's 0.050.
    pub outlet_diameter_m: f64,
    /// Polygon segments of the outlet circle.
    pub outlet_segments: usize,
    /// Height of the duct from the outlet down to the shell, m (assumed 0.020).
    pub duct_height_m: f64,
    /// Width (x) of the slot the duct narrows to above the wheel, m (assumed 0.030). The flute
    /// tips pass under the slot's edge where their path is 21.5° from horizontal, so a particle
    /// caught between a tooth and the edge is pushed up and out (the wedge is wider than twice
    /// the friction angle) instead of being squeezed until it is shot out, as it is when the
    /// edge sits where the path dives (a 50 mm slot: 38° wedges, particles leaving at 10–20 m/s
    /// with kinematic walls).
    pub slot_width_m: f64,
    /// Wheel diameter at the flute tips, m: the study's 0.080.
    pub wheel_diameter_m: f64,
    /// Number of flutes: the study's 6.
    pub flutes: usize,
    /// Groove depth, m (assumed 0.012).
    pub flute_depth_m: f64,
    /// Groove width at the tip circle, degrees of the 360 / flutes pitch (assumed 30).
    pub flute_angle_deg: f64,
    /// Wheel length along its axis (y), m (assumed 0.048: the outlet's diameter less the end
    /// clearances).
    pub wheel_length_m: f64,
    /// Gap between the flute tips and the shell, and between the wheel's ends and the end
    /// plates, m (assumed 0.001: below the study's 1.695 mm particle diameter, so nothing leaks
    /// past the flutes at any scale).
    pub clearance_m: f64,
    /// The exit window in the shell, from and to (degrees, measured in the x–z plane from +x
    /// towards +z about the wheel's axis): assumed −70° to −20°.
    pub exit_window_deg: (f64, f64),
    /// Keep only |y| ≤ W/2 (a walled slice), m; None for the whole hopper.
    pub slice_width_m: Option<f64>,
}

impl Default for TwinGeometry {
    fn default() -> Self {
        Self {
            hopper_length_m: 0.300,
            hopper_width_m: 0.200,
            hopper_height_m: 0.250,
            taper_height_m: 0.120,
            bottom_side_m: 0.060,
            outlet_diameter_m: 0.050,
            outlet_segments: 32,
            duct_height_m: 0.020,
            slot_width_m: 0.030,
            wheel_diameter_m: 0.080,
            flutes: 6,
            flute_depth_m: 0.012,
            flute_angle_deg: 30.0,
            wheel_length_m: 0.048,
            clearance_m: 0.001,
            exit_window_deg: (-70.0, -20.0),
            slice_width_m: None,
        }
    }
}

/// The three meshes of the twin, in their body frames (= world frame at rest). The hopper and
/// the metering box move together; they are two meshes so that each has its own bounding box
/// and contact bins (the box's many small triangles would otherwise share the hopper's coarse
/// bins).
#[derive(Debug, Clone)]
pub struct TwinMeshes {
    /// Hopper walls, taper and lid (and the slice walls).
    pub hopper: TriMesh,
    /// Bottom plate with the outlet, duct, end plates and shell.
    pub metering_box: TriMesh,
    /// The fluted wheel (teeth and groove bottoms).
    pub wheel: TriMesh,
}

impl TwinMeshes {
    /// The meshes with their names, in wall order (hopper, metering box, wheel).
    pub fn named(&self) -> [(&'static str, &TriMesh); 3] {
        [
            ("hopper", &self.hopper),
            ("metering_box", &self.metering_box),
            ("wheel", &self.wheel),
        ]
    }
}

fn cfg_err(m: String) -> SimError {
    SimError::Config(m)
}

impl TwinGeometry {
    /// Radius of the shell around the wheel, m.
    pub fn shell_radius_m(&self) -> f64 {
        0.5 * self.wheel_diameter_m + self.clearance_m
    }
    /// Half-length of the metering box (the end plates' |y|), m.
    pub fn box_half_length_m(&self) -> f64 {
        let h = 0.5 * self.outlet_diameter_m;
        match self.slice_width_m {
            Some(w) => h.min(0.5 * w),
            None => h,
        }
    }
    /// Wheel length in use (shortened to fit a slice), m.
    pub fn wheel_length_in_use_m(&self) -> f64 {
        self.wheel_length_m
            .min(2.0 * (self.box_half_length_m() - self.clearance_m))
    }
    /// Angle where the slot's walls (|x| = slot half-width) meet the shell, degrees.
    fn inlet_angle_deg(&self) -> f64 {
        (0.5 * self.slot_width_m / self.shell_radius_m())
            .acos()
            .to_degrees()
    }
    /// Height of the wheel's axis, m (below the outlet plane).
    pub fn axis_z_m(&self) -> f64 {
        let rh = self.shell_radius_m();
        -self.duct_height_m - rh * self.inlet_angle_deg().to_radians().sin()
    }
    /// Lowest point of the geometry (the shell's bottom), m.
    pub fn bottom_z_m(&self) -> f64 {
        self.axis_z_m() - self.shell_radius_m()
    }
    /// Height below which a particle counts as discharged (it has fallen out of the window
    /// past the bottom of the shell), m.
    pub fn discharge_z_m(&self) -> f64 {
        self.bottom_z_m() - 0.010
    }
    /// Flute volume swept per revolution (grooves between hub and tip circle over the wheel's
    /// length), m³.
    pub fn flute_volume_per_rev_m3(&self) -> f64 {
        let (r, rh) = (
            0.5 * self.wheel_diameter_m,
            0.5 * self.wheel_diameter_m - self.flute_depth_m,
        );
        self.flute_angle_deg / 360.0
            * self.flutes as f64
            * std::f64::consts::PI
            * (r * r - rh * rh)
            * self.wheel_length_in_use_m()
    }
    /// Half-extents of the hopper's inside section at height `z_m` (x, y), m.
    pub fn section_half_m(&self, z_m: f64) -> (f64, f64) {
        let b = 0.5 * self.bottom_side_m;
        let (hx, hy) = (0.5 * self.hopper_length_m, 0.5 * self.hopper_width_m);
        let u = (z_m / self.taper_height_m).clamp(0.0, 1.0);
        (b + (hx - b) * u, b + (hy - b) * u)
    }

    /// Check the dimensions against each other; the error names the one at fault.
    pub fn check(&self) -> Result<(), SimError> {
        let pos = |what: &str, v: f64| {
            crate::error::check_nonneg(format!("twin geometry {what}"), v, true)
        };
        pos("hopper_length_m", self.hopper_length_m)?;
        pos("hopper_width_m", self.hopper_width_m)?;
        pos("hopper_height_m", self.hopper_height_m)?;
        pos("taper_height_m", self.taper_height_m)?;
        pos("bottom_side_m", self.bottom_side_m)?;
        pos("outlet_diameter_m", self.outlet_diameter_m)?;
        pos("duct_height_m", self.duct_height_m)?;
        pos("wheel_diameter_m", self.wheel_diameter_m)?;
        pos("flute_depth_m", self.flute_depth_m)?;
        pos("flute_angle_deg", self.flute_angle_deg)?;
        pos("wheel_length_m", self.wheel_length_m)?;
        pos("clearance_m", self.clearance_m)?;
        pos("slot_width_m", self.slot_width_m)?;
        if self.taper_height_m >= self.hopper_height_m {
            return Err(cfg_err(format!(
                "twin geometry: taper_height_m {} must be below hopper_height_m {}",
                self.taper_height_m, self.hopper_height_m
            )));
        }
        if self.bottom_side_m > self.hopper_length_m.min(self.hopper_width_m) {
            return Err(cfg_err(format!(
                "twin geometry: bottom_side_m {} is wider than the hopper",
                self.bottom_side_m
            )));
        }
        if self.outlet_diameter_m >= self.bottom_side_m {
            return Err(cfg_err(format!(
                "twin geometry: outlet_diameter_m {} must be smaller than bottom_side_m {}",
                self.outlet_diameter_m, self.bottom_side_m
            )));
        }
        if self.outlet_diameter_m >= 2.0 * self.shell_radius_m() {
            return Err(cfg_err(format!(
                "twin geometry: the outlet ({} m) must be narrower than the wheel's shell ({} m)",
                self.outlet_diameter_m,
                2.0 * self.shell_radius_m()
            )));
        }
        if self.flutes < 2 || self.flutes > 24 {
            return Err(cfg_err(format!(
                "twin geometry: flutes = {}: must be 2..=24",
                self.flutes
            )));
        }
        let pitch = 360.0 / self.flutes as f64;
        if self.flute_angle_deg >= pitch {
            return Err(cfg_err(format!(
                "twin geometry: flute_angle_deg {} leaves no tooth in a {pitch}° pitch",
                self.flute_angle_deg
            )));
        }
        if self.flute_depth_m >= 0.45 * self.wheel_diameter_m {
            return Err(cfg_err(format!(
                "twin geometry: flute_depth_m {} leaves no hub",
                self.flute_depth_m
            )));
        }
        if !(8..=256).contains(&self.outlet_segments) {
            return Err(cfg_err(format!(
                "twin geometry: outlet_segments = {}: must be 8..=256",
                self.outlet_segments
            )));
        }
        let (a, b) = self.exit_window_deg;
        let inlet = self.inlet_angle_deg();
        if !(a.is_finite() && b.is_finite() && -180.0 < a && a < b && b < inlet.min(0.0)) {
            return Err(cfg_err(format!(
                "twin geometry: exit_window_deg ({a}, {b}) must satisfy -180 < from < to < 0 (below the axis, away from the inlet)"
            )));
        }
        if self.slot_width_m > self.outlet_diameter_m {
            return Err(cfg_err(format!(
                "twin geometry: slot_width_m {} must not be wider than the outlet {}",
                self.slot_width_m, self.outlet_diameter_m
            )));
        }
        if let Some(w) = self.slice_width_m {
            if !(w.is_finite() && w > 4.0 * self.clearance_m && w <= self.hopper_width_m) {
                return Err(cfg_err(format!(
                    "twin geometry: slice_width_m {w} must be in ({}, {}] m",
                    4.0 * self.clearance_m,
                    self.hopper_width_m
                )));
            }
        }
        Ok(())
    }

    /// The two meshes (checks the dimensions first).
    pub fn meshes(&self) -> Result<TwinMeshes, SimError> {
        self.check()?;
        let mut hopper = Vec::new();
        self.hopper_triangles(&mut hopper);
        let mut metering_box = Vec::new();
        self.box_triangles(&mut metering_box)?;
        let mut wheel = Vec::new();
        self.wheel_triangles(&mut wheel);
        if let Some(w) = self.slice_width_m {
            hopper = clip_to_slab(&hopper, 0.5 * w);
            metering_box = clip_to_slab(&metering_box, 0.5 * w);
            wheel = clip_to_slab(&wheel, 0.5 * w);
            let (hx, h) = (0.5 * self.hopper_length_m, self.hopper_height_m);
            let z0 = self.bottom_z_m() - 0.002;
            for y in [-0.5 * w, 0.5 * w] {
                push_quad(
                    &mut hopper,
                    [-hx, y, z0],
                    [hx, y, z0],
                    [hx, y, h],
                    [-hx, y, h],
                );
            }
        }
        Ok(TwinMeshes {
            hopper: TriMesh::new("twin hopper", hopper)?,
            metering_box: TriMesh::new("twin metering box", metering_box)?,
            wheel: TriMesh::new("twin wheel", wheel)?,
        })
    }

    fn hopper_triangles(&self, out: &mut Vec<[V3; 3]>) {
        let b = 0.5 * self.bottom_side_m;
        let (hx, hy, ht, h) = (
            0.5 * self.hopper_length_m,
            0.5 * self.hopper_width_m,
            self.taper_height_m,
            self.hopper_height_m,
        );
        // taper: bottom square (±b) at z = 0 to the full section at z = ht
        let bot = [[-b, -b, 0.0], [b, -b, 0.0], [b, b, 0.0], [-b, b, 0.0]];
        let mid = [[-hx, -hy, ht], [hx, -hy, ht], [hx, hy, ht], [-hx, hy, ht]];
        let top = [[-hx, -hy, h], [hx, -hy, h], [hx, hy, h], [-hx, hy, h]];
        for k in 0..4 {
            let k1 = (k + 1) % 4;
            push_quad(out, bot[k], bot[k1], mid[k1], mid[k]);
            push_quad(out, mid[k], mid[k1], top[k1], top[k]);
        }
        push_quad(out, top[0], top[1], top[2], top[3]);
    }

    fn box_triangles(&self, out: &mut Vec<[V3; 3]>) -> Result<(), SimError> {
        let plate = floor_with_outlet(
            self.bottom_side_m,
            self.bottom_side_m,
            self.outlet_diameter_m,
            self.outlet_segments,
        )?;
        out.extend_from_slice(plate.triangles());
        let ro = 0.5 * self.outlet_diameter_m;
        let rs = 0.5 * self.slot_width_m;
        let ly = self.box_half_length_m();
        let rh = self.shell_radius_m();
        let zc = self.axis_z_m();
        let z_meet = -self.duct_height_m;
        // duct walls from the outlet's edge (|x| = ro) down to the slot (|x| = rs) at the shell
        for sx in [-1.0, 1.0] {
            push_quad(
                out,
                [sx * ro, -ly, 0.0],
                [sx * ro, ly, 0.0],
                [sx * rs, ly, z_meet],
                [sx * rs, -ly, z_meet],
            );
        }
        // end plates y = ±ly (not where a slice wall already closes the box)
        let on_slice = self
            .slice_width_m
            .is_some_and(|w| (0.5 * w - ly).abs() < 1e-12);
        if !on_slice {
            let (x0, x1, z0) = (-rh - 0.002, rh + 0.002, self.bottom_z_m() - 0.002);
            let x0 = x0.min(-ro - 0.002);
            let x1 = x1.max(ro + 0.002);
            for y in [-ly, ly] {
                push_quad(out, [x0, y, z0], [x1, y, z0], [x1, y, 0.0], [x0, y, 0.0]);
            }
        }
        // the shell: from the window's top edge to the +x slot edge, and from the -x slot edge
        // round the bottom to the window's lower edge
        let inlet = self.inlet_angle_deg();
        let (w0, w1) = self.exit_window_deg;
        for (a0, a1) in [(w1, inlet), (180.0 - inlet, 360.0 + w0)] {
            let n = (((a1 - a0) / 5.0).ceil() as usize).max(1);
            let p = |deg: f64, y: f64| {
                let t = f64::to_radians(deg);
                [rh * t.cos(), y, zc + rh * t.sin()]
            };
            for s in 0..n {
                let t0 = a0 + (a1 - a0) * s as f64 / n as f64;
                let t1 = a0 + (a1 - a0) * (s + 1) as f64 / n as f64;
                push_quad(out, p(t0, -ly), p(t1, -ly), p(t1, ly), p(t0, ly));
            }
        }
        Ok(())
    }

    fn wheel_triangles(&self, out: &mut Vec<[V3; 3]>) {
        let r = 0.5 * self.wheel_diameter_m;
        let rh = r - self.flute_depth_m;
        let ly = 0.5 * self.wheel_length_in_use_m();
        let zc = self.axis_z_m();
        let pitch = 360.0 / self.flutes as f64;
        let groove = self.flute_angle_deg;
        let tooth = pitch - groove;
        let p = |rad: f64, deg: f64, y: f64| {
            let t = deg.to_radians();
            [rad * t.cos(), y, zc + rad * t.sin()]
        };
        let arc = |out: &mut Vec<[V3; 3]>, rad: f64, a0: f64, a1: f64| {
            let n = (((a1 - a0) / 7.5).ceil() as usize).max(1);
            for s in 0..n {
                let t0 = a0 + (a1 - a0) * s as f64 / n as f64;
                let t1 = a0 + (a1 - a0) * (s + 1) as f64 / n as f64;
                push_quad(
                    out,
                    p(rad, t0, -ly),
                    p(rad, t1, -ly),
                    p(rad, t1, ly),
                    p(rad, t0, ly),
                );
            }
        };
        for k in 0..self.flutes {
            // tooth k centred on 90° + k·pitch (a tooth at the top at rest), groove after it
            let c = 90.0 + k as f64 * pitch;
            let (t0, t1) = (c - 0.5 * tooth, c + 0.5 * tooth);
            for a in [t0, t1] {
                push_quad(out, p(rh, a, -ly), p(r, a, -ly), p(r, a, ly), p(rh, a, ly));
            }
            arc(out, r, t0, t1);
            arc(out, rh, t1, t1 + groove);
        }
    }
}

fn push_quad(out: &mut Vec<[V3; 3]>, a: V3, b: V3, c: V3, d: V3) {
    out.push([a, b, c]);
    out.push([a, c, d]);
}

/// Clip triangles to the slab |y| ≤ `half_m`, fan-triangulating what is left of each; pieces
/// of (near) zero area are dropped.
pub fn clip_to_slab(tris: &[[V3; 3]], half_m: f64) -> Vec<[V3; 3]> {
    let eps = 1e-12;
    let mut out = Vec::new();
    for t in tris {
        let mut poly: Vec<V3> = t.to_vec();
        for (sign, bound) in [(1.0, half_m), (-1.0, half_m)] {
            // keep sign·y ≤ bound
            let inside = |p: &V3| sign * p[1] <= bound + eps;
            let mut next = Vec::with_capacity(poly.len() + 2);
            for k in 0..poly.len() {
                let (a, b) = (poly[k], poly[(k + 1) % poly.len()]);
                let (ia, ib) = (inside(&a), inside(&b));
                if ia {
                    next.push(a);
                }
                if ia != ib {
                    let s = (bound - sign * a[1]) / (sign * (b[1] - a[1]));
                    next.push([
                        a[0] + s * (b[0] - a[0]),
                        a[1] + s * (b[1] - a[1]),
                        a[2] + s * (b[2] - a[2]),
                    ]);
                }
            }
            poly = next;
            if poly.len() < 3 {
                break;
            }
        }
        if poly.len() < 3 {
            continue;
        }
        for k in 1..poly.len() - 1 {
            let tri = [poly[0], poly[k], poly[k + 1]];
            let area2 = norm(cross(sub(tri[1], tri[0]), sub(tri[2], tri[0])));
            let longest = norm(sub(tri[1], tri[0]))
                .max(norm(sub(tri[2], tri[1])))
                .max(norm(sub(tri[0], tri[2])));
            if area2 > 1e-6 * longest * longest {
                out.push(tri);
            }
        }
    }
    out
}
