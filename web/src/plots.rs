//! The static plots, drawn on the server as SVG with plotters (its SVG backend alone: text is
//! written as SVG `<text>` for the browser to set, so no font is needed here). Pure functions
//! from the API types to SVG text; `routes::plots` serves them under `/plots/…`.

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::api::{AccelExcerpt, BalancePoint, CampaignDetail, RatePoint, Spectrum};
use crate::error::ApiError;

/// Width and height of every plot, px (the page scales it).
pub const SIZE_PX: (u32, u32) = (720, 360);

const PALETTE: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(255, 127, 14),
    RGBColor(23, 190, 207),
];

/// One named line.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// Its name in the legend.
    pub name: String,
    /// Its points `(x, y)`; non-finite ones are left out.
    pub points: Vec<(f64, f64)>,
}

/// A line plot.
#[derive(Debug, Clone, PartialEq)]
pub struct LinePlot {
    /// The caption.
    pub title: String,
    /// The x axis, with its unit.
    pub x_desc: String,
    /// The y axis, with its unit.
    pub y_desc: String,
    /// The lines.
    pub series: Vec<Series>,
}

fn draw_error<E: std::fmt::Debug>(e: E) -> ApiError {
    ApiError::internal(format!("the plot could not be drawn: {e:?}"))
}

/// `[lo, hi]` of finite values, widened by 5 % (or by 1 when flat); `None` when there are none.
fn span(values: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    if lo > hi {
        return None;
    }
    let pad = if hi > lo {
        0.05 * (hi - lo)
    } else {
        1.0f64.max(0.05 * lo.abs())
    };
    Some((lo - pad, hi + pad))
}

fn no_data(root: &DrawingArea<SVGBackend<'_>, Shift>, title: &str) -> Result<(), ApiError> {
    let (w, h) = SIZE_PX;
    let style = ("sans-serif", 18)
        .into_font()
        .color(&BLACK)
        .pos(Pos::new(HPos::Center, VPos::Center));
    root.draw(&Text::new(
        format!("{title}: no data"),
        ((w / 2) as i32, (h / 2) as i32),
        style,
    ))
    .map_err(draw_error)
}

/// Draw a line plot.
pub fn line_plot(plot: &LinePlot) -> Result<String, ApiError> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, SIZE_PX).into_drawing_area();
        root.fill(&WHITE).map_err(draw_error)?;
        let points = || {
            plot.series
                .iter()
                .flat_map(|s| s.points.iter())
                .filter(|(x, y)| x.is_finite() && y.is_finite())
        };
        let (Some((x0, x1)), Some((y0, y1))) =
            (span(points().map(|p| p.0)), span(points().map(|p| p.1)))
        else {
            no_data(&root, &plot.title)?;
            root.present().map_err(draw_error)?;
            drop(root);
            return Ok(svg);
        };
        let mut chart = ChartBuilder::on(&root)
            .caption(&plot.title, ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(48)
            .y_label_area_size(72)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(draw_error)?;
        chart
            .configure_mesh()
            .x_desc(plot.x_desc.as_str())
            .y_desc(plot.y_desc.as_str())
            .label_style(("sans-serif", 14))
            .axis_desc_style(("sans-serif", 15))
            .light_line_style(WHITE.mix(0.0))
            .draw()
            .map_err(draw_error)?;
        for (i, s) in plot.series.iter().enumerate() {
            let color = PALETTE[i % PALETTE.len()];
            let pts: Vec<(f64, f64)> = s
                .points
                .iter()
                .copied()
                .filter(|(x, y)| x.is_finite() && y.is_finite())
                .collect();
            chart
                .draw_series(LineSeries::new(pts, color.stroke_width(2)))
                .map_err(draw_error)?
                .label(s.name.as_str())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], color));
        }
        if plot.series.len() > 1 {
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .position(SeriesLabelPosition::UpperRight)
                .draw()
                .map_err(draw_error)?;
        }
        root.present().map_err(draw_error)?;
    }
    Ok(svg)
}

/// The acceleration excerpt: x, y, z against time.
pub fn accel_plot(excerpt: &AccelExcerpt) -> Result<String, ApiError> {
    let axis = |k: usize, name: &str| Series {
        name: name.to_string(),
        points: excerpt
            .samples
            .iter()
            .map(|s| (s.t_s, s.accel_m_s2[k]))
            .collect(),
    };
    let title = match excerpt.rate_hz {
        Some(r) if r.is_finite() => format!("Acceleration ({r:.1} Hz samples)"),
        _ => "Acceleration".to_string(),
    };
    line_plot(&LinePlot {
        title,
        x_desc: "time, s".into(),
        y_desc: "acceleration, m/s²".into(),
        series: vec![axis(0, "x"), axis(1, "y"), axis(2, "z")],
    })
}

/// The amplitude spectrum.
pub fn spectrum_plot(spectrum: &Spectrum) -> Result<String, ApiError> {
    let title = match spectrum.peak_hz {
        Some(p) if p.is_finite() => format!("Spectrum (peak {p:.2} Hz)"),
        _ => "Spectrum".to_string(),
    };
    line_plot(&LinePlot {
        title,
        x_desc: "frequency, Hz".into(),
        y_desc: "amplitude, m/s²".into(),
        series: vec![Series {
            name: "amplitude".into(),
            points: spectrum
                .amplitude_m_s2
                .iter()
                .enumerate()
                .map(|(i, a)| (i as f64 * spectrum.resolution_hz, *a))
                .collect(),
        }],
    })
}

/// The balance series, against seconds since its first reading.
pub fn balance_plot(points: &[BalancePoint]) -> Result<String, ApiError> {
    let t0 = points
        .iter()
        .map(|p| p.t_unix_s)
        .find(|t| t.is_finite())
        .unwrap_or(0.0);
    line_plot(&LinePlot {
        title: "Balance".into(),
        x_desc: "time since the first reading, s".into(),
        y_desc: "mass, g".into(),
        series: vec![Series {
            name: "mass".into(),
            points: points.iter().map(|p| (p.t_unix_s - t0, p.mass_g)).collect(),
        }],
    })
}

/// The discharge-rate curve.
pub fn rate_plot(points: &[RatePoint]) -> Result<String, ApiError> {
    line_plot(&LinePlot {
        title: "Discharge rate".into(),
        x_desc: "time since the collection started, s".into(),
        y_desc: "rate, g/s".into(),
        series: vec![Series {
            name: "rate".into(),
            points: points.iter().map(|p| (p.t_s, p.rate_g_per_s)).collect(),
        }],
    })
}

/// One treatment of the strip plot.
#[derive(Debug, Clone, PartialEq)]
pub struct Strip {
    /// Treatment name.
    pub name: String,
    /// The valid runs' masses, g.
    pub masses_g: Vec<f64>,
    /// Mean and 95 % CI from the statistics, g, where known.
    pub mean_ci_g: Option<(f64, [f64; 2])>,
    /// Tukey letters, where known.
    pub letters: Option<String>,
}

/// The strips of a campaign: its treatments in plan order, the masses of its valid runs
/// (completed and not flagged), and the mean, 95 % CI and letters of the statistics (the JSON
/// of `rigd stats --json`: `groups[].name/mean/ci95`, `letters{name: "a"}`), where present.
pub fn strips(detail: &CampaignDetail, stats: Option<&serde_json::Value>) -> Vec<Strip> {
    let mut names: Vec<String> = Vec::new();
    for p in &detail.order {
        if !names.contains(&p.treatment) {
            names.push(p.treatment.clone());
        }
    }
    for r in &detail.runs {
        if !names.contains(&r.treatment) {
            names.push(r.treatment.clone());
        }
    }
    let groups = stats
        .and_then(|s| s.get("groups"))
        .and_then(|g| g.as_array())
        .cloned()
        .unwrap_or_default();
    names
        .into_iter()
        .map(|name| {
            let masses_g = detail
                .runs
                .iter()
                .filter(|r| {
                    r.treatment == name && r.status == "completed" && r.flagged == Some(false)
                })
                .filter_map(|r| r.mass_g)
                .filter(|m| m.is_finite())
                .collect();
            let group = groups
                .iter()
                .find(|g| g.get("name").and_then(|n| n.as_str()) == Some(name.as_str()));
            let mean_ci_g = group.and_then(|g| {
                let mean = g.get("mean")?.as_f64()?;
                let ci = g.get("ci95")?.as_array()?;
                let (lo, hi) = (ci.first()?.as_f64()?, ci.get(1)?.as_f64()?);
                (mean.is_finite() && lo.is_finite() && hi.is_finite()).then_some((mean, [lo, hi]))
            });
            let letters = stats
                .and_then(|s| s.get("letters"))
                .and_then(|l| l.get(&name))
                .and_then(|l| l.as_str())
                .map(str::to_string);
            Strip {
                name,
                masses_g,
                mean_ci_g,
                letters,
            }
        })
        .collect()
}

/// Deterministic jitter in [−0.5, 0.5): the fractional part of i·φ (golden ratio), so the
/// points of a strip spread evenly and the same data always draw the same.
fn jitter(i: usize) -> f64 {
    let phi = 0.618_033_988_749_895;
    (i as f64 * phi).fract() - 0.5
}

/// The strip plot: each valid run's mass as a point over its treatment, the mean as a bar and
/// the 95 % CI as a whisker, the Tukey letters above.
pub fn strip_plot(strips: &[Strip]) -> Result<String, ApiError> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, SIZE_PX).into_drawing_area();
        root.fill(&WHITE).map_err(draw_error)?;
        let values = || {
            strips.iter().flat_map(|s| {
                s.masses_g
                    .iter()
                    .copied()
                    .chain(s.mean_ci_g.iter().flat_map(|(_, ci)| ci.iter().copied()))
            })
        };
        let (Some((y0, y1)), false) = (span(values()), strips.is_empty()) else {
            no_data(&root, "Discharged mass")?;
            root.present().map_err(draw_error)?;
            drop(root);
            return Ok(svg);
        };
        // Head-room for the letters.
        let y1 = y1 + 0.08 * (y1 - y0);
        let k = strips.len() as f64;
        let mut chart = ChartBuilder::on(&root)
            .caption("Discharged mass per treatment", ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(64)
            .build_cartesian_2d(-0.5..(k - 0.5), y0..y1)
            .map_err(draw_error)?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(0)
            .y_desc("mass, g")
            .label_style(("sans-serif", 14))
            .axis_desc_style(("sans-serif", 15))
            .light_line_style(WHITE.mix(0.0))
            .draw()
            .map_err(draw_error)?;
        let label_style = ("sans-serif", 14)
            .into_font()
            .color(&BLACK)
            .pos(Pos::new(HPos::Center, VPos::Top));
        let letter_style = ("sans-serif", 16)
            .into_font()
            .color(&BLACK)
            .pos(Pos::new(HPos::Center, VPos::Bottom));
        for (i, s) in strips.iter().enumerate() {
            let x = i as f64;
            let color = PALETTE[i % PALETTE.len()];
            chart
                .draw_series(s.masses_g.iter().enumerate().map(|(j, &m)| {
                    Circle::new((x + 0.36 * jitter(j), m), 4, color.mix(0.75).filled())
                }))
                .map_err(draw_error)?;
            if let Some((mean, [lo, hi])) = s.mean_ci_g {
                let black = BLACK.stroke_width(2);
                chart
                    .draw_series([
                        PathElement::new(
                            vec![(x - 0.3, mean), (x + 0.3, mean)],
                            BLACK.stroke_width(3),
                        ),
                        PathElement::new(vec![(x, lo), (x, hi)], black),
                        PathElement::new(vec![(x - 0.1, lo), (x + 0.1, lo)], black),
                        PathElement::new(vec![(x - 0.1, hi), (x + 0.1, hi)], black),
                    ])
                    .map_err(draw_error)?;
            }
            // The name under the axis, the letters over the strip: placed in pixels.
            let (px, py) = chart.backend_coord(&(x, y0));
            root.draw(&Text::new(
                s.name.clone(),
                (px, py + 8),
                label_style.clone(),
            ))
            .map_err(draw_error)?;
            if let Some(letters) = &s.letters {
                let (lx, ly) = chart.backend_coord(&(x, y1));
                root.draw(&Text::new(
                    letters.clone(),
                    (lx, ly + 22),
                    letter_style.clone(),
                ))
                .map_err(draw_error)?;
            }
        }
        root.present().map_err(draw_error)?;
    }
    Ok(svg)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn jitter_spreads_within_half_a_slot() {
        let j: Vec<f64> = (0..100).map(jitter).collect();
        assert!(j.iter().all(|v| (-0.5..0.5).contains(v)));
        // Any 20 consecutive values cover both halves of the slot.
        assert!(j[..20].iter().any(|&v| v < -0.25) && j[..20].iter().any(|&v| v > 0.25));
    }

    #[test]
    fn spans_pad_and_skip_non_finite() {
        assert_eq!(span([1.0, 3.0, f64::NAN].into_iter()), Some((0.9, 3.1)));
        assert_eq!(span([5.0].into_iter()), Some((4.0, 6.0)));
        assert_eq!(span([f64::INFINITY].into_iter()), None);
        assert_eq!(span(std::iter::empty()), None);
    }
}
