//! The angle of repose from a side photo of a pile, as the study measured its physical piles
//! (section 2.3.1: background removed, the pile's boundary extracted, each flank's slope by
//! least squares).
//!
//! On a luminance image (row 0 at the top): (1) background separation by Otsu's threshold, the
//! pile being the class that the image's top rows are not (a pile photographed against a plain
//! background, standing on the image's lower part); (2) the pile is the largest 4-connected
//! region of that class; (3) its boundary is, per column, the top-most pile pixel, and its base
//! the lowest pile row; (4) each flank's boundary points (left and right of the summit) between
//! 20 % and 80 % of the height above the base are fitted by a straight line (least squares), the
//! flank's angle atan |slope|; the result is the mean of the two. A known base width calibrates
//! the scale (mm per pixel) for the pile's height and width; the angle needs square pixels only.

/// A grey image: `width × height` luminance values, row by row from the top.
#[derive(Debug, Clone, PartialEq)]
pub struct Luma<'a> {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// `width × height` values.
    pub pixels: &'a [u8],
}

/// Knobs of the photo measurement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PhotoOptions {
    /// The pile's base width, mm, for the scale (default: none, lengths in pixels only).
    pub base_width_mm: Option<f64>,
    /// The fitted band of heights, as fractions of the pile's height (default 0.2 to 0.8).
    pub band: (f64, f64),
}

impl Default for PhotoOptions {
    fn default() -> Self {
        Self {
            base_width_mm: None,
            band: (0.2, 0.8),
        }
    }
}

/// One flank's fit.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Flank {
    /// Its angle, degrees.
    pub angle_deg: f64,
    /// Boundary points fitted.
    pub points: usize,
    /// RMS distance of those points from the fitted line, pixels.
    pub rms_px: f64,
}

/// The measurement of one photo.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct PhotoReport {
    /// Angle of repose, degrees: the mean of the two flanks.
    pub angle_deg: f64,
    /// The left flank.
    pub left: Flank,
    /// The right flank.
    pub right: Flank,
    /// Luminance threshold separating pile from background (Otsu).
    pub threshold: u8,
    /// Is the pile the darker class?
    pub pile_is_dark: bool,
    /// Pile height, pixels.
    pub height_px: usize,
    /// Base width (the pile's widest row near its base), pixels.
    pub base_width_px: usize,
    /// mm per pixel, from the base width given.
    pub mm_per_px: Option<f64>,
    /// Pile height, mm.
    pub height_mm: Option<f64>,
}

/// Why a photo gives no angle.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum PhotoError {
    /// Pixel buffer and size disagree, or the image is tiny.
    #[error("{0}")]
    BadImage(String),
    /// One luminance class only: no pile against a background.
    #[error("the image has no contrast between a pile and a background")]
    NoContrast,
    /// The pile is too small or too flat to measure.
    #[error("{0}")]
    NoPile(String),
    /// An option is out of range.
    #[error("{option}: {reason}")]
    InvalidOption {
        /// Which.
        option: &'static str,
        /// Why.
        reason: String,
    },
}

/// Otsu's threshold: the level that maximises the between-class variance (values ≤ t below).
fn otsu(pixels: &[u8]) -> Option<u8> {
    let mut hist = [0u64; 256];
    for &p in pixels {
        hist[p as usize] += 1;
    }
    let total = pixels.len() as f64;
    let sum_all: f64 = hist
        .iter()
        .enumerate()
        .map(|(i, &h)| i as f64 * h as f64)
        .sum();
    let (mut w0, mut sum0) = (0.0f64, 0.0f64);
    let mut best: Option<(f64, u8)> = None;
    for (t, &h) in hist.iter().enumerate().take(255) {
        w0 += h as f64;
        sum0 += t as f64 * h as f64;
        let w1 = total - w0;
        if w0 == 0.0 || w1 == 0.0 {
            continue;
        }
        let m0 = sum0 / w0;
        let m1 = (sum_all - sum0) / w1;
        let between = w0 * w1 * (m0 - m1).powi(2);
        if best.is_none_or(|(b, _)| between > b) {
            best = Some((between, t as u8));
        }
    }
    best.map(|(_, t)| t)
}

/// Measure the angle of repose on a photo.
pub fn repose_angle(img: &Luma, o: &PhotoOptions) -> Result<PhotoReport, PhotoError> {
    let (w, h) = (img.width, img.height);
    if w < 16 || h < 16 || img.pixels.len() != w * h {
        return Err(PhotoError::BadImage(format!(
            "image of {w} x {h} pixels with {} values: needs at least 16 x 16",
            img.pixels.len()
        )));
    }
    let (lo, hi) = o.band;
    if !(lo >= 0.0 && lo < hi && hi <= 1.0) {
        return Err(PhotoError::InvalidOption {
            option: "band",
            reason: format!("{lo} to {hi}: must satisfy 0 <= low < high <= 1"),
        });
    }
    if let Some(b) = o.base_width_mm {
        if !(b.is_finite() && b > 0.0) {
            return Err(PhotoError::InvalidOption {
                option: "base_width_mm",
                reason: format!("{b} must be finite and > 0"),
            });
        }
    }
    let t = otsu(img.pixels).ok_or(PhotoError::NoContrast)?;
    // the background is the class of the top rows
    let top_rows = (h / 20).max(1);
    let dark_top = img.pixels[..top_rows * w]
        .iter()
        .filter(|&&p| p <= t)
        .count();
    let pile_is_dark = dark_top * 2 < top_rows * w;
    let is_pile = |p: u8| (p <= t) == pile_is_dark;
    // the largest 4-connected pile region
    let mut label = vec![0u32; w * h];
    let (mut best_label, mut best_size, mut next) = (0u32, 0usize, 0u32);
    let mut stack = Vec::new();
    for start in 0..w * h {
        if label[start] != 0 || !is_pile(img.pixels[start]) {
            continue;
        }
        next += 1;
        let mut size = 0usize;
        label[start] = next;
        stack.push(start);
        while let Some(i) = stack.pop() {
            size += 1;
            let (x, y) = (i % w, i / w);
            let mut visit = |j: usize| {
                if label[j] == 0 && is_pile(img.pixels[j]) {
                    label[j] = next;
                    stack.push(j);
                }
            };
            if x > 0 {
                visit(i - 1);
            }
            if x + 1 < w {
                visit(i + 1);
            }
            if y > 0 {
                visit(i - w);
            }
            if y + 1 < h {
                visit(i + w);
            }
        }
        if size > best_size {
            best_size = size;
            best_label = next;
        }
    }
    if best_size < 50 {
        return Err(PhotoError::NoPile(format!(
            "the largest region of the pile's class has {best_size} pixels: no pile"
        )));
    }
    // boundary: per column, the top-most pixel of the region; the base, its lowest row
    let mut top: Vec<Option<usize>> = vec![None; w];
    let mut base_row = 0usize;
    for y in 0..h {
        for x in 0..w {
            if label[y * w + x] == best_label {
                if top[x].is_none() {
                    top[x] = Some(y);
                }
                base_row = base_row.max(y);
            }
        }
    }
    let heights: Vec<Option<f64>> = top
        .iter()
        .map(|t| t.map(|y| (base_row + 1 - y) as f64))
        .collect();
    let height_px = heights.iter().flatten().fold(0.0f64, |m, v| m.max(*v));
    if height_px < 10.0 {
        return Err(PhotoError::NoPile(format!(
            "the pile is {height_px} pixels high: too flat to measure (at least 10)"
        )));
    }
    // summit: the middle of the columns at the greatest height
    let summit_cols: Vec<usize> = (0..w).filter(|&x| heights[x] == Some(height_px)).collect();
    let summit = summit_cols.iter().sum::<usize>() as f64 / summit_cols.len() as f64;
    let (zlo, zhi) = (lo * height_px, hi * height_px);
    let flank = |left: bool| -> Result<Flank, PhotoError> {
        let pts: Vec<(f64, f64)> = (0..w)
            .filter(|&x| {
                if left {
                    (x as f64) < summit
                } else {
                    (x as f64) > summit
                }
            })
            .filter_map(|x| heights[x].map(|z| (x as f64 + 0.5, z)))
            .filter(|(_, z)| *z >= zlo && *z <= zhi)
            .collect();
        if pts.len() < 3 {
            return Err(PhotoError::NoPile(format!(
                "the {} flank has {} boundary points between {:.0} % and {:.0} % of the height: too few",
                if left { "left" } else { "right" },
                pts.len(),
                100.0 * lo,
                100.0 * hi
            )));
        }
        let n = pts.len() as f64;
        let mx = pts.iter().map(|p| p.0).sum::<f64>() / n;
        let mz = pts.iter().map(|p| p.1).sum::<f64>() / n;
        let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
        let sxz: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - mz)).sum();
        let slope = sxz / sxx.max(1e-300);
        let rms = (pts
            .iter()
            .map(|p| (p.1 - mz - slope * (p.0 - mx)).powi(2))
            .sum::<f64>()
            / n)
            .sqrt()
            / (1.0 + slope * slope).sqrt();
        Ok(Flank {
            angle_deg: slope.abs().atan().to_degrees(),
            points: pts.len(),
            rms_px: rms,
        })
    };
    let left = flank(true)?;
    let right = flank(false)?;
    // base width: the widest extent of the region over its lowest 2 % of height (at least a row)
    let rows = ((0.02 * height_px).ceil() as usize).max(1);
    let mut base_width_px = 0usize;
    for y in base_row + 1 - rows.min(base_row + 1)..=base_row {
        let xs: Vec<usize> = (0..w).filter(|&x| label[y * w + x] == best_label).collect();
        if let (Some(a), Some(b)) = (xs.first(), xs.last()) {
            base_width_px = base_width_px.max(b - a + 1);
        }
    }
    let mm_per_px = o.base_width_mm.map(|b| b / base_width_px as f64);
    Ok(PhotoReport {
        angle_deg: 0.5 * (left.angle_deg + right.angle_deg),
        left,
        right,
        threshold: t,
        pile_is_dark,
        height_px: height_px as usize,
        base_width_px,
        mm_per_px,
        height_mm: mm_per_px.map(|s| s * height_px),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A pile: a symmetric cone's silhouette of `angle` degrees on a plate, dark on light.
    fn cone(w: usize, h: usize, angle_deg: f64) -> Vec<u8> {
        let slope = angle_deg.to_radians().tan();
        let (cx, base) = (w as f64 / 2.0, h as f64 * 0.9);
        let half = 0.4 * w as f64;
        let mut px = vec![230u8; w * h];
        for y in 0..h {
            for x in 0..w {
                let (xf, yf) = (x as f64 + 0.5, y as f64 + 0.5);
                let z = base - yf;
                let d = (xf - cx).abs();
                if z >= 0.0 && d <= half && z <= slope * (half - d) {
                    px[y * w + x] = 40;
                }
            }
        }
        px
    }

    #[test]
    fn a_drawn_cone_measures_its_angle() {
        for angle in [25.0, 33.23, 40.0] {
            let px = cone(600, 400, angle);
            let img = Luma {
                width: 600,
                height: 400,
                pixels: &px,
            };
            let r = repose_angle(
                &img,
                &PhotoOptions {
                    base_width_mm: Some(120.0),
                    ..PhotoOptions::default()
                },
            )
            .unwrap();
            assert!((r.angle_deg - angle).abs() < 0.3, "{angle}: {r:?}");
            assert!(r.pile_is_dark);
            assert!((r.base_width_px as f64 - 480.0).abs() <= 2.0, "{r:?}");
            assert!((r.mm_per_px.unwrap() - 0.25).abs() < 0.002, "{r:?}");
        }
    }

    #[test]
    fn a_blank_image_has_no_pile() {
        let px = vec![128u8; 64 * 64];
        let img = Luma {
            width: 64,
            height: 64,
            pixels: &px,
        };
        assert_eq!(
            repose_angle(&img, &PhotoOptions::default()),
            Err(PhotoError::NoContrast)
        );
        let img = Luma {
            width: 64,
            height: 65,
            pixels: &px,
        };
        assert!(matches!(
            repose_angle(&img, &PhotoOptions::default()),
            Err(PhotoError::BadImage(_))
        ));
    }
}
