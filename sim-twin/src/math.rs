//! Small fixed-size vector helpers (`[f64; 3]`, and 3-vectors of lanes) used by the contact
//! kernels.

/// A 3-vector in metres, metres per second, newtons, … (units given by the field using it).
pub type V3 = [f64; 3];

/// What the vector helpers need of a component: `f64`, or the lane type of [`crate::lanes`]
/// (so the batched kernel's vector arithmetic is this file's, not a copy of it).
pub(crate) trait Scalar:
    Copy + std::ops::Add<Output = Self> + std::ops::Sub<Output = Self> + std::ops::Mul<Output = Self>
{
}
impl<T> Scalar for T where
    T: Copy + std::ops::Add<Output = T> + std::ops::Sub<Output = T> + std::ops::Mul<Output = T>
{
}

#[inline(always)]
pub(crate) fn add<T: Scalar>(a: [T; 3], b: [T; 3]) -> [T; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
#[inline(always)]
pub(crate) fn sub<T: Scalar>(a: [T; 3], b: [T; 3]) -> [T; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
#[inline(always)]
pub(crate) fn scale<T: Scalar>(a: [T; 3], s: T) -> [T; 3] {
    [a[0] * s, a[1] * s, a[2] * s]
}
#[inline(always)]
pub(crate) fn dot<T: Scalar>(a: [T; 3], b: [T; 3]) -> T {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
#[inline(always)]
pub(crate) fn cross<T: Scalar>(a: [T; 3], b: [T; 3]) -> [T; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
#[inline(always)]
pub(crate) fn norm2(a: V3) -> f64 {
    dot(a, a)
}
#[inline(always)]
pub(crate) fn norm(a: V3) -> f64 {
    dot(a, a).sqrt()
}
#[inline(always)]
pub(crate) fn axpy(acc: &mut V3, s: f64, a: V3) {
    acc[0] += s * a[0];
    acc[1] += s * a[1];
    acc[2] += s * a[2];
}
/// Unit vector, or `None` for a (near-)zero vector or a non-finite one.
pub(crate) fn unit(a: V3) -> Option<V3> {
    let n = norm(a);
    if n > 0.0 && n.is_finite() {
        Some(scale(a, 1.0 / n))
    } else {
        None
    }
}
pub(crate) fn finite3(a: V3) -> bool {
    a[0].is_finite() && a[1].is_finite() && a[2].is_finite()
}

/// A rotation matrix (row-major) for angle `theta_rad` about unit `axis` (Rodrigues).
pub(crate) fn rotation_matrix(axis: V3, theta_rad: f64) -> [[f64; 3]; 3] {
    let (s, c) = theta_rad.sin_cos();
    let t = 1.0 - c;
    let [x, y, z] = axis;
    [
        [t * x * x + c, t * x * y - s * z, t * x * z + s * y],
        [t * x * y + s * z, t * y * y + c, t * y * z - s * x],
        [t * x * z - s * y, t * y * z + s * x, t * z * z + c],
    ]
}
#[inline(always)]
pub(crate) fn mat_mul(m: &[[f64; 3]; 3], v: V3) -> V3 {
    [dot(m[0], v), dot(m[1], v), dot(m[2], v)]
}
#[inline(always)]
pub(crate) fn mat_t_mul(m: &[[f64; 3]; 3], v: V3) -> V3 {
    [
        m[0][0] * v[0] + m[1][0] * v[1] + m[2][0] * v[2],
        m[0][1] * v[0] + m[1][1] * v[1] + m[2][1] * v[2],
        m[0][2] * v[0] + m[1][2] * v[1] + m[2][2] * v[2],
    ]
}

/// Quaternion `q ← q + dt/2 · (0, ω) ⊗ q`, renormalised (`q = [w, x, y, z]`).
///
/// The increment is orthogonal to `q`, so a unit `q` comes out with |q|² = 1 + (ω dt/2)²; there
/// one Newton step for 1/|q| from 1 (1.5 − |q|²/2, error ≈ 3/8 (|q|² − 1)², below 4e-11 where it
/// is used, |q|² within 1e-5 of 1: |ω dt| < 6e-3) renormalises without the square root and division, whose latency was a third
/// of the per-particle pass. The error does not accumulate: each step pulls |q| back to 1
/// quadratically. Far from unit (a wild ω or a hand-set `q`) it takes the exact path.
#[inline(always)]
pub(crate) fn quat_integrate(q: &mut [f64; 4], omega: V3, dt: f64) {
    let [w, x, y, z] = *q;
    let [ox, oy, oz] = omega;
    let h = 0.5 * dt;
    let nw = w + h * (-ox * x - oy * y - oz * z);
    let nx = x + h * (ox * w + oy * z - oz * y);
    let ny = y + h * (-ox * z + oy * w + oz * x);
    let nz = z + h * (ox * y - oy * x + oz * w);
    let n2 = nw * nw + nx * nx + ny * ny + nz * nz;
    let inv = if (n2 - 1.0).abs() < 1e-5 {
        1.5 - 0.5 * n2
    } else if n2 > 0.0 {
        1.0 / n2.sqrt()
    } else {
        return;
    };
    *q = [nw * inv, nx * inv, ny * inv, nz * inv];
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Rotate `v` by the unit quaternion `q`.
    fn rotate(q: [f64; 4], v: V3) -> V3 {
        let [w, x, y, z] = q;
        let u = [x, y, z];
        let t = scale(cross(u, v), 2.0);
        add(add(v, scale(t, w)), cross(u, t))
    }

    #[test]
    fn quaternion_follows_a_constant_spin_and_stays_unit() {
        // 800 rad/s about a tilted axis, the peer step: 1e5 steps turn it by 300.8 rad
        let axis = unit([0.3, -0.5, 0.8]).unwrap();
        let (rate, dt, steps) = (800.0, 3.76e-6, 100_000);
        let mut q = [1.0, 0.0, 0.0, 0.0];
        for _ in 0..steps {
            quat_integrate(&mut q, scale(axis, rate), dt);
        }
        // each step leaves |q| − 1 ≈ −3/8 (ω dt/2)⁴ = −1.9e-12, and that does not build up
        let n = q.iter().map(|c| c * c).sum::<f64>().sqrt();
        assert!((n - 1.0).abs() < 4e-12, "|q| = {n}");
        // a vector normal to the axis has turned by the exact angle (to the scheme's
        // (ω dt)²/12 relative phase error, 7e-7 here)
        let e1 = unit(cross(axis, [1.0, 0.0, 0.0])).unwrap();
        let e2 = cross(axis, e1);
        let r = rotate(q, e1);
        let (angle, want) = (dot(r, e2).atan2(dot(r, e1)), rate * dt * steps as f64);
        let wrapped =
            (want + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
        assert!((angle - wrapped).abs() < 1e-3, "{angle} vs {wrapped}");
        // the axis itself does not move
        assert!(norm2(sub(rotate(q, axis), axis)) < 1e-20);
    }

    #[test]
    fn quaternion_far_from_unit_is_renormalised_exactly() {
        let mut q = [2.0, 0.0, 0.0, 0.0];
        quat_integrate(&mut q, [0.0, 0.0, 1.0], 1e-3);
        let n = q.iter().map(|c| c * c).sum::<f64>().sqrt();
        assert!((n - 1.0).abs() < 1e-15, "|q| = {n}");
        // a zero quaternion is left alone, never NaN
        let mut z = [0.0; 4];
        quat_integrate(&mut z, [1.0, 2.0, 3.0], 1e-3);
        assert_eq!(z, [0.0; 4]);
    }
}
