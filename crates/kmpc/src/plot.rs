//! PNG figures (plotters, bitmap backend) for `kmpc run` and `kmpc experiment`.
//!
//! The font is bundled (`assets/DejaVuSans.ttf`, registered with ab_glyph) so that figures
//! render identically on any machine, without a system font lookup.
use anyhow::{Result, anyhow};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::Path;
use std::sync::Once;

static FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");
static REGISTER: Once = Once::new();

/// Registers the bundled font as "sans-serif" (once per process).
pub fn register_font() {
    REGISTER.call_once(|| {
        // the bundled file is a valid TrueType font: failure here is a build defect
        plotters::style::register_font("sans-serif", FontStyle::Normal, FONT)
            .unwrap_or_else(|_| panic!("the bundled DejaVuSans.ttf does not parse"));
    });
}

/// How a series is drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Style {
    /// A polyline.
    Line,
    /// A dashed-looking thin polyline (the reference).
    Thin,
    /// Small dots.
    Points,
}

/// One named series.
#[derive(Debug, Clone)]
pub struct Series {
    /// Legend entry.
    pub name: String,
    /// `(x, y)` points.
    pub points: Vec<(f64, f64)>,
    /// Line or points.
    pub style: Style,
    /// Index into the palette (0 is black).
    pub color: usize,
}

impl Series {
    /// A series.
    pub fn new(
        name: impl Into<String>,
        points: Vec<(f64, f64)>,
        style: Style,
        color: usize,
    ) -> Self {
        Self {
            name: name.into(),
            points,
            style,
            color,
        }
    }
}

/// One chart.
#[derive(Debug, Clone, Default)]
pub struct Panel {
    /// Caption.
    pub title: String,
    /// Axis label.
    pub x_label: String,
    /// Axis label.
    pub y_label: String,
    /// The series.
    pub series: Vec<Series>,
    /// Same scale on both axes (tracks).
    pub equal_aspect: bool,
    /// Fixed y range, else from the data.
    pub y_range: Option<(f64, f64)>,
}

/// Palette: black, then colours that stay apart in print.
pub fn color(i: usize) -> RGBColor {
    const P: [RGBColor; 8] = [
        RGBColor(0, 0, 0),
        RGBColor(31, 119, 180),
        RGBColor(214, 39, 40),
        RGBColor(44, 160, 44),
        RGBColor(148, 103, 189),
        RGBColor(255, 127, 14),
        RGBColor(23, 190, 207),
        RGBColor(140, 86, 75),
    ];
    P[i % P.len()]
}

fn bounds(panel: &Panel) -> ((f64, f64), (f64, f64)) {
    let mut x = (f64::INFINITY, f64::NEG_INFINITY);
    let mut y = (f64::INFINITY, f64::NEG_INFINITY);
    for s in &panel.series {
        for &(px, py) in &s.points {
            if px.is_finite() && py.is_finite() {
                x = (x.0.min(px), x.1.max(px));
                y = (y.0.min(py), y.1.max(py));
            }
        }
    }
    if !x.0.is_finite() {
        x = (0.0, 1.0);
        y = (0.0, 1.0);
    }
    if let Some(r) = panel.y_range {
        y = r;
    }
    let pad = |r: (f64, f64)| {
        let w = (r.1 - r.0).max(1e-9);
        (r.0 - 0.05 * w, r.1 + 0.05 * w)
    };
    (pad(x), if panel.y_range.is_some() { y } else { pad(y) })
}

/// Draws `panel` into `area`.
pub fn draw_panel(area: &DrawingArea<BitMapBackend<'_>, Shift>, panel: &Panel) -> Result<()> {
    let ((mut x0, mut x1), (mut y0, mut y1)) = bounds(panel);
    if panel.equal_aspect {
        // widen one range so that one metre is as long on both axes (plot area ≈ area − labels)
        let (w, h) = area.dim_in_pixel();
        let (pw, ph) = ((w as f64 - 70.0).max(10.0), (h as f64 - 80.0).max(10.0));
        let (sx, sy) = ((x1 - x0) / pw, (y1 - y0) / ph);
        if sx > sy {
            let c = 0.5 * (y0 + y1);
            let half = 0.5 * sx * ph;
            (y0, y1) = (c - half, c + half);
        } else {
            let c = 0.5 * (x0 + x1);
            let half = 0.5 * sy * pw;
            (x0, x1) = (c - half, c + half);
        }
    }
    let mut chart = ChartBuilder::on(area)
        .caption(&panel.title, ("sans-serif", 18))
        .margin(8)
        .x_label_area_size(34)
        .y_label_area_size(58)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(|e| anyhow!("plot: {e}"))?;
    chart
        .configure_mesh()
        .x_desc(&panel.x_label)
        .y_desc(&panel.y_label)
        .label_style(("sans-serif", 13))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()
        .map_err(|e| anyhow!("plot: {e}"))?;
    // thin series (the reference) last, on top of the runs
    let ordered = panel
        .series
        .iter()
        .filter(|s| s.style != Style::Thin)
        .chain(panel.series.iter().filter(|s| s.style == Style::Thin));
    for s in ordered {
        let c = color(s.color);
        let pts = s
            .points
            .iter()
            .copied()
            .filter(|(a, b)| a.is_finite() && b.is_finite());
        let anno = match s.style {
            Style::Line => chart.draw_series(LineSeries::new(pts, c.stroke_width(2))),
            Style::Thin => chart.draw_series(LineSeries::new(pts, c.stroke_width(1))),
            Style::Points => chart.draw_series(pts.map(|p| Circle::new(p, 2, c.filled()))),
        }
        .map_err(|e| anyhow!("plot: {e}"))?;
        anno.label(&s.name)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(3)));
    }
    if panel.series.iter().any(|s| !s.name.is_empty()) {
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(RGBColor(160, 160, 160))
            .label_font(("sans-serif", 13))
            .position(SeriesLabelPosition::UpperRight)
            .draw()
            .map_err(|e| anyhow!("plot: {e}"))?;
    }
    Ok(())
}

/// Writes a PNG of `panels` on a `rows × cols` grid, `cell` pixels each, under `title`.
pub fn save(
    path: &Path,
    title: &str,
    panels: &[Panel],
    (rows, cols): (usize, usize),
    cell: (u32, u32),
) -> Result<()> {
    register_font();
    let size = (cell.0 * cols as u32, cell.1 * rows as u32 + 36);
    let root = BitMapBackend::new(path, size).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow!("plot: {e}"))?;
    let root = root
        .titled(title, ("sans-serif", 22))
        .map_err(|e| anyhow!("plot: {e}"))?;
    let cells = root.split_evenly((rows, cols));
    for (panel, area) in panels.iter().zip(cells.iter()) {
        draw_panel(area, panel)?;
    }
    root.present()
        .map_err(|e| anyhow!("cannot write `{}`: {e}", path.display()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_a_png_with_the_bundled_font() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.png");
        let panel = Panel {
            title: "test θ".into(),
            x_label: "t (s)".into(),
            y_label: "y".into(),
            series: vec![
                Series::new(
                    "line",
                    (0..50)
                        .map(|i| (i as f64, (i as f64 * 0.2).sin()))
                        .collect(),
                    Style::Line,
                    1,
                ),
                Series::new(
                    "dots",
                    (0..50).map(|i| (i as f64, 0.5)).collect(),
                    Style::Points,
                    2,
                ),
            ],
            ..Panel::default()
        };
        let track = Panel {
            equal_aspect: true,
            series: vec![Series::new(
                "",
                vec![(0.0, 0.0), (4.0, 1.0)],
                Style::Thin,
                0,
            )],
            ..Panel::default()
        };
        save(&path, "figure", &[panel, track], (1, 2), (400, 300)).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(&bytes[1..4], b"PNG");
        assert!(bytes.len() > 2000);
    }
}
