//! The motor's duty-to-speed table: piecewise-linear, both ways.

/// `(duty, r/min)` points, duty increasing, speed not falling.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SpeedTable {
    points: Vec<(f64, f64)>,
}

impl SpeedTable {
    /// A table from checked points (rig-config validates them); fewer than two points give a
    /// table that maps everything to duty 0.
    pub fn new(points: Vec<(f64, f64)>) -> Self {
        Self { points }
    }

    /// The duty expected to give `rpm`, clamped to the table's ends; 0 for `rpm <= 0`.
    pub fn duty_for_rpm(&self, rpm: f64) -> f64 {
        if rpm.is_nan() || rpm <= 0.0 || self.points.len() < 2 {
            return 0.0;
        }
        for w in self.points.windows(2) {
            let ((d0, r0), (d1, r1)) = (w[0], w[1]);
            if rpm <= r1 && r1 > r0 {
                let f = ((rpm - r0) / (r1 - r0)).clamp(0.0, 1.0);
                return d0 + f * (d1 - d0);
            }
        }
        self.points.last().map(|p| p.0).unwrap_or(0.0)
    }

    /// The speed the table expects at `duty`.
    pub fn rpm_for_duty(&self, duty: f64) -> f64 {
        if self.points.len() < 2 || !duty.is_finite() {
            return 0.0;
        }
        for w in self.points.windows(2) {
            let ((d0, r0), (d1, r1)) = (w[0], w[1]);
            if duty <= d1 {
                let f = ((duty - d0) / (d1 - d0)).clamp(0.0, 1.0);
                return r0 + f * (r1 - r0);
            }
        }
        self.points.last().map(|p| p.1).unwrap_or(0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interpolates_both_ways() {
        let t = SpeedTable::new(vec![(0.0, 0.0), (0.1, 0.0), (1.0, 4000.0)]);
        assert!((t.duty_for_rpm(3500.0) - 0.8875).abs() < 1e-12);
        assert!((t.rpm_for_duty(0.8875) - 3500.0).abs() < 1e-9);
        assert_eq!(t.duty_for_rpm(0.0), 0.0);
        assert_eq!(t.duty_for_rpm(9000.0), 1.0);
        assert_eq!(t.rpm_for_duty(0.05), 0.0);
    }
}
