//! The little linear algebra the estimators need: a dense solver for ≤ 10 unknowns, the singular
//! values of a 3×2 matrix and the eigen-decomposition of a symmetric 3×3 matrix.

/// Solve `a x = b` (n × n, row-major `a`) by Gaussian elimination with partial pivoting.
/// Returns `None` when the matrix is (numerically) singular.
pub fn solve(a: &mut [f64], b: &mut [f64], n: usize) -> Option<()> {
    debug_assert!(a.len() >= n * n && b.len() >= n);
    let scale = a.iter().take(n * n).fold(0.0_f64, |m, v| m.max(v.abs()));
    if scale <= 0.0 || !scale.is_finite() {
        return None;
    }
    for col in 0..n {
        let (piv, best) = (col..n)
            .map(|r| (r, a[r * n + col].abs()))
            .fold((col, -1.0), |acc, x| if x.1 > acc.1 { x } else { acc });
        if best <= scale * 1e-13 {
            return None;
        }
        if piv != col {
            for k in 0..n {
                a.swap(col * n + k, piv * n + k);
            }
            b.swap(col, piv);
        }
        let d = a[col * n + col];
        for r in col + 1..n {
            let f = a[r * n + col] / d;
            if f != 0.0 {
                for k in col..n {
                    a[r * n + k] -= f * a[col * n + k];
                }
                b[r] -= f * b[col];
            }
        }
    }
    for col in (0..n).rev() {
        let mut s = b[col];
        for k in col + 1..n {
            s -= a[col * n + k] * b[k];
        }
        b[col] = s / a[col * n + col];
    }
    b.iter().take(n).all(|v| v.is_finite()).then_some(())
}

/// Singular values (σ1 ≥ σ2) of the 3×2 matrix `m` (rows = axes, columns = cos/sin parts) and the
/// unit left singular vector of σ1: the major semi-axis length and direction of the ellipse
/// traced by `m · (cos θ, sin θ)`.
pub fn ellipse_axes(m: [[f64; 2]; 3]) -> (f64, f64, [f64; 3]) {
    let p: f64 = m.iter().map(|r| r[0] * r[0]).sum();
    let r: f64 = m.iter().map(|r| r[1] * r[1]).sum();
    let q: f64 = m.iter().map(|r| r[0] * r[1]).sum();
    let mean = 0.5 * (p + r);
    let rad = (0.25 * (p - r) * (p - r) + q * q).sqrt();
    let l1 = mean + rad;
    let l2 = (mean - rad).max(0.0);
    // Eigenvector of [[p, q], [q, r]] for l1.
    let v = if q.abs() > 1e-300 {
        let (x, y) = (l1 - r, q);
        let n = (x * x + y * y).sqrt();
        [x / n, y / n]
    } else if p >= r {
        [1.0, 0.0]
    } else {
        [0.0, 1.0]
    };
    let s1 = l1.sqrt();
    let mut u = [0.0; 3];
    if s1 > 0.0 {
        for i in 0..3 {
            u[i] = (m[i][0] * v[0] + m[i][1] * v[1]) / s1;
        }
    }
    (s1, l2.sqrt(), orient(u))
}

/// Flip a direction so that its largest component is positive (directions have no sign).
pub fn orient(u: [f64; 3]) -> [f64; 3] {
    let k = (0..3)
        .max_by(|&a, &b| u[a].abs().total_cmp(&u[b].abs()))
        .unwrap_or(0);
    if u[k] < 0.0 {
        u.map(|c| -c)
    } else {
        u
    }
}

/// Eigenvalues (descending) and unit eigenvectors of a symmetric 3×3 matrix (cyclic Jacobi).
pub fn sym3_eigen(mut a: [[f64; 3]; 3]) -> ([f64; 3], [[f64; 3]; 3]) {
    let mut v = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    for _sweep in 0..50 {
        let off = a[0][1].abs() + a[0][2].abs() + a[1][2].abs();
        let diag = a[0][0].abs() + a[1][1].abs() + a[2][2].abs();
        if off <= 1e-15 * diag || off == 0.0 {
            break;
        }
        for (p, q) in [(0, 1), (0, 2), (1, 2)] {
            if a[p][q].abs() < 1e-300 {
                continue;
            }
            let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
            let t = theta.signum().max(0.0) * 2.0 - 1.0;
            let t = t / (theta.abs() + (theta * theta + 1.0).sqrt());
            let c = 1.0 / (t * t + 1.0).sqrt();
            let s = t * c;
            for k in 0..3 {
                let akp = a[k][p];
                let akq = a[k][q];
                a[k][p] = c * akp - s * akq;
                a[k][q] = s * akp + c * akq;
            }
            for k in 0..3 {
                let apk = a[p][k];
                let aqk = a[q][k];
                a[p][k] = c * apk - s * aqk;
                a[q][k] = s * apk + c * aqk;
            }
            for row in v.iter_mut() {
                let vkp = row[p];
                let vkq = row[q];
                row[p] = c * vkp - s * vkq;
                row[q] = s * vkp + c * vkq;
            }
        }
    }
    let mut idx = [0usize, 1, 2];
    idx.sort_by(|&i, &j| a[j][j].total_cmp(&a[i][i]));
    let vals = idx.map(|i| a[i][i]);
    let vecs = idx.map(|i| [v[0][i], v[1][i], v[2][i]]);
    (vals, vecs)
}

/// The q-quantile (0 ≤ q ≤ 1, linear interpolation); `None` when empty.
pub fn quantile(values: &[f64], q: f64) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let pos = q.clamp(0.0, 1.0) * (v.len() - 1) as f64;
    let lo = pos.floor() as usize;
    let hi = pos.ceil() as usize;
    Some(v[lo] + (v[hi] - v[lo]) * (pos - lo as f64))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn solves_a_small_system() {
        let mut a = vec![4.0, 1.0, 0.0, 1.0, 3.0, 1.0, 0.0, 1.0, 2.0];
        let mut b = vec![1.0, 2.0, 3.0];
        solve(&mut a, &mut b, 3).unwrap();
        let x = b;
        let a0 = [4.0, 1.0, 0.0, 1.0, 3.0, 1.0, 0.0, 1.0, 2.0];
        for r in 0..3 {
            let s: f64 = (0..3).map(|k| a0[r * 3 + k] * x[k]).sum();
            assert!((s - [1.0, 2.0, 3.0][r]).abs() < 1e-12);
        }
        let mut sing = vec![1.0, 2.0, 2.0, 4.0];
        let mut b2 = vec![1.0, 1.0];
        assert!(solve(&mut sing, &mut b2, 2).is_none());
    }

    #[test]
    fn ellipse_of_known_axes() {
        // major 2 along (1,1,0)/√2, minor 0.5 along z, phase-shifted.
        let s = std::f64::consts::FRAC_1_SQRT_2;
        let rot = 0.3_f64;
        let (c, sn) = (rot.cos(), rot.sin());
        // m·(cos θ, sin θ) = 2 u sin(θ+rot) + 0.5 w cos(θ+rot)
        let u = [s, s, 0.0];
        let w = [0.0, 0.0, 1.0];
        let mut m = [[0.0; 2]; 3];
        for i in 0..3 {
            m[i][0] = 2.0 * u[i] * sn + 0.5 * w[i] * c;
            m[i][1] = 2.0 * u[i] * c - 0.5 * w[i] * sn;
        }
        let (s1, s2, dir) = ellipse_axes(m);
        assert!((s1 - 2.0).abs() < 1e-12 && (s2 - 0.5).abs() < 1e-12);
        assert!((dir[0] - s).abs() < 1e-12 && (dir[1] - s).abs() < 1e-12);
    }

    #[test]
    fn jacobi_eigen() {
        let a = [[2.0, 1.0, 0.0], [1.0, 2.0, 0.0], [0.0, 0.0, 0.5]];
        let (vals, vecs) = sym3_eigen(a);
        assert!((vals[0] - 3.0).abs() < 1e-12);
        assert!((vals[1] - 1.0).abs() < 1e-12);
        assert!((vals[2] - 0.5).abs() < 1e-12);
        assert!((vecs[0][0].abs() - std::f64::consts::FRAC_1_SQRT_2).abs() < 1e-12);
        assert_eq!(quantile(&[0.0, 10.0], 0.25), Some(2.5));
    }
}
