//! PNG figures (plotters, bitmap backend) for `kmpc run` and `kmpc experiment`.
//!
//! The font is bundled (`assets/DejaVuSans.ttf`, registered with ab_glyph) so that figures
//! render identically on any machine, without a system font lookup.
use anyhow::{Result, anyhow};
use plotters::coord::Shift;
use plotters::coord::ranged1d::{Ranged, ValueFormatter};
use plotters::coord::types::RangedCoordf64;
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
    /// The reference: a wide light band under the other series, where a run that follows
    /// it closely still shows it on both sides, and a thin dashed line on top of them.
    Thin,
    /// Small dots.
    Points,
    /// A polyline with a dot on each point: a few measured values (a sweep).
    Marked,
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
    /// Fixed x range, else from the data (strips that share a time axis).
    pub x_range: Option<(f64, f64)>,
    /// A logarithmic y axis (the positive values only): errors that span metres to
    /// micrometres.
    pub log_y: bool,
    /// Whole-number values on the y axis (a horizon): the range widened by half a step on
    /// each side of the data and a tick on whole numbers only.
    pub integer_y: bool,
    /// Whole-number values on the x axis (a count of steps): labels on whole numbers only.
    pub integer_x: bool,
    /// The legend in the lower right corner instead of the upper right (where the data
    /// rise to the right).
    pub legend_lower: bool,
}

/// The reference's band.
const BAND: RGBColor = RGBColor(200, 200, 200);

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
            if px.is_finite() && py.is_finite() && (!panel.log_y || py > 0.0) {
                x = (x.0.min(px), x.1.max(px));
                y = (y.0.min(py), y.1.max(py));
            }
        }
    }
    if !x.0.is_finite() {
        x = (0.0, 1.0);
        y = if panel.log_y { (0.1, 1.0) } else { (0.0, 1.0) };
    }
    let pad = |r: (f64, f64)| {
        let w = (r.1 - r.0).max(1e-9);
        (r.0 - 0.05 * w, r.1 + 0.05 * w)
    };
    let x = panel.x_range.unwrap_or_else(|| pad(x));
    let y = if let Some(r) = panel.y_range {
        r
    } else if panel.integer_y {
        (y.0.floor() - 0.5, y.1.ceil() + 0.5)
    } else if panel.log_y {
        // a little room in log space; at least a decade
        let (lo, hi) = (y.0 / 1.5, y.1 * 1.5);
        (lo.min(hi / 10.0), hi)
    } else {
        pad(y)
    };
    (x, y)
}

/// The height (pixels) at which an [`Panel::equal_aspect`] panel `width` pixels wide shows
/// its data without widening either range much: the plot area takes the data's aspect
/// (within `[min, max]`).
pub fn equal_aspect_height(panel: &Panel, width: u32, (min, max): (u32, u32)) -> u32 {
    let ((x0, x1), (y0, y1)) = bounds(panel);
    let pw = (width as f64 - PLOT_MARGIN_W).max(10.0);
    let ph = pw * (y1 - y0) / (x1 - x0).max(1e-9);
    ((ph + PLOT_MARGIN_H).round() as u32).clamp(min, max)
}

/// The pixels around a panel's plot area: its labels and caption (about).
const PLOT_MARGIN_W: f64 = 70.0;
const PLOT_MARGIN_H: f64 = 80.0;

/// Draws `panel` into `area`.
pub fn draw_panel(area: &DrawingArea<BitMapBackend<'_>, Shift>, panel: &Panel) -> Result<()> {
    let ((mut x0, mut x1), (mut y0, mut y1)) = bounds(panel);
    if panel.equal_aspect {
        // widen one range so that one metre is as long on both axes (plot area ≈ area − labels)
        let (w, h) = area.dim_in_pixel();
        let pw = (w as f64 - PLOT_MARGIN_W).max(10.0);
        let ph = (h as f64 - PLOT_MARGIN_H).max(10.0);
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
    let mut builder = ChartBuilder::on(area);
    builder
        .caption(&panel.title, ("sans-serif", 18))
        .margin(8)
        .x_label_area_size(34)
        .y_label_area_size(58);
    if panel.log_y {
        let mut chart = builder
            .build_cartesian_2d(x0..x1, (y0..y1).log_scale())
            .map_err(|e| anyhow!("plot: {e}"))?;
        // a label on each power of ten when there are a few decades, else on 1, 2, … 9 too
        let decades = (y1 / y0).log10();
        let ticks = if decades >= 2.5 {
            decades.ceil() as usize
        } else {
            10
        };
        fill(&mut chart, panel, ticks, &short_number)
    } else if panel.integer_y {
        // at most 6 ticks, on whole numbers: the labels of any others are left out
        let ticks = ((y1 - y0).round() as usize).clamp(2, 6);
        let mut chart = builder
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(|e| anyhow!("plot: {e}"))?;
        fill(&mut chart, panel, ticks, &|v: &f64| whole_number(*v))
    } else {
        let mut chart = builder
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(|e| anyhow!("plot: {e}"))?;
        fill(&mut chart, panel, 10, &short_number)
    }
}

/// A tick label on whole numbers only: `v` without decimals, or nothing between them.
fn whole_number(v: f64) -> String {
    if (v - v.round()).abs() < 1e-9 {
        format!("{v:.0}")
    } else {
        String::new()
    }
}

/// A tick label: `v` to a millionth, with no trailing zeros (`0.5`, `2`, `1e-5` as `0.00001`).
fn short_number(v: &f64) -> String {
    let r = (v * 1e6).round() / 1e6;
    format!("{}", if r == 0.0 { 0.0 } else { r })
}

/// Draws the mesh (`y_ticks` labels at most, written by `y_label`), the series and the
/// legend of `panel` on `chart`.
fn fill<'a, 'b: 'a, Y>(
    chart: &mut ChartContext<'a, BitMapBackend<'b>, Cartesian2d<RangedCoordf64, Y>>,
    panel: &Panel,
    y_ticks: usize,
    y_label: &dyn Fn(&f64) -> String,
) -> Result<()>
where
    Y: Ranged<ValueType = f64> + ValueFormatter<f64>,
{
    let whole_x = |v: &f64| whole_number(*v);
    let x = chart.x_range();
    let mut mesh = chart.configure_mesh();
    if panel.integer_x {
        // a label on each whole number, none between them
        let ticks = ((x.end - x.start).round() as usize + 1).clamp(2, 11);
        mesh.x_labels(ticks).x_label_formatter(&whole_x);
    }
    mesh.x_desc(&panel.x_label)
        .y_desc(&panel.y_label)
        .y_labels(y_ticks)
        .y_label_formatter(y_label)
        .label_style(("sans-serif", 13))
        .light_line_style(RGBColor(235, 235, 235));
    if panel.log_y {
        // a light line at 2, 3, … 9 of each decade
        mesh.y_max_light_lines(1);
    }
    mesh.draw().map_err(|e| anyhow!("plot: {e}"))?;
    let points = |s: &Series| {
        let log_y = panel.log_y;
        s.points
            .iter()
            .copied()
            .filter(move |(a, b)| a.is_finite() && b.is_finite() && (!log_y || *b > 0.0))
            .collect::<Vec<_>>()
    };
    // the reference's band first, under the runs
    for s in panel.series.iter().filter(|s| s.style == Style::Thin) {
        chart
            .draw_series(LineSeries::new(points(s), BAND.stroke_width(7)))
            .map_err(|e| anyhow!("plot: {e}"))?;
    }
    for s in panel.series.iter().filter(|s| s.style != Style::Thin) {
        let c = color(s.color);
        let anno = match s.style {
            Style::Points => {
                chart.draw_series(points(s).into_iter().map(|p| Circle::new(p, 2, c.filled())))
            }
            Style::Marked => {
                chart
                    .draw_series(points(s).into_iter().map(|p| Circle::new(p, 4, c.filled())))
                    .map_err(|e| anyhow!("plot: {e}"))?;
                chart.draw_series(LineSeries::new(points(s), c.stroke_width(2)))
            }
            _ => chart.draw_series(LineSeries::new(points(s), c.stroke_width(2))),
        }
        .map_err(|e| anyhow!("plot: {e}"))?;
        // a series without a name (the single values under a mean) has no legend entry
        if !s.name.is_empty() {
            anno.label(&s.name).legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(3))
            });
        }
    }
    // and its dashes last, on top of them
    for s in panel.series.iter().filter(|s| s.style == Style::Thin) {
        let c = color(s.color);
        chart
            .draw_series(DashedLineSeries::new(points(s), 6, 4, c.stroke_width(1)))
            .map_err(|e| anyhow!("plot: {e}"))?
            .label(&s.name)
            .legend(move |(x, y)| {
                EmptyElement::at((x, y))
                    + PathElement::new(vec![(0, 0), (18, 0)], BAND.stroke_width(7))
                    + PathElement::new(vec![(0, 0), (6, 0)], c.stroke_width(1))
                    + PathElement::new(vec![(10, 0), (16, 0)], c.stroke_width(1))
            });
    }
    if panel.series.iter().any(|s| !s.name.is_empty()) {
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(RGBColor(160, 160, 160))
            .label_font(("sans-serif", 13))
            .position(if panel.legend_lower {
                SeriesLabelPosition::LowerRight
            } else {
                SeriesLabelPosition::UpperRight
            })
            .draw()
            .map_err(|e| anyhow!("plot: {e}"))?;
    }
    Ok(())
}

/// One row of a figure: its panels side by side, `height` pixels high.
pub struct Row<'a> {
    /// The panels, left to right, of equal width.
    pub panels: &'a [Panel],
    /// The row's height (pixels).
    pub height: u32,
}

/// The height of a figure's title (pixels).
const TITLE_HEIGHT: u32 = 36;

/// Writes a PNG `width` pixels wide of `rows`, top to bottom, under `title`.
pub fn save_rows(path: &Path, title: &str, width: u32, rows: &[Row<'_>]) -> Result<()> {
    register_font();
    let height = rows.iter().map(|r| r.height).sum::<u32>() + TITLE_HEIGHT;
    let mut rgb = vec![0u8; 3 * width as usize * height as usize];
    draw_rows(&mut rgb, title, (width, height), rows)?;
    write_png(path, (width, height), &rgb)
}

/// Draws `rows` under `title` into the RGB buffer `rgb` of `size` pixels.
fn draw_rows(rgb: &mut [u8], title: &str, size: (u32, u32), rows: &[Row<'_>]) -> Result<()> {
    let root = BitMapBackend::with_buffer(rgb, size).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow!("plot: {e}"))?;
    let root = root
        .titled(title, ("sans-serif", 22))
        .map_err(|e| anyhow!("plot: {e}"))?;
    let mut rest = root.clone();
    for row in rows {
        let (top, bottom) = rest.split_vertically(row.height);
        let cells = top.split_evenly((1, row.panels.len().max(1)));
        for (panel, area) in row.panels.iter().zip(cells.iter()) {
            draw_panel(area, panel)?;
        }
        rest = bottom;
    }
    root.present().map_err(|e| anyhow!("plot: {e}"))?;
    Ok(())
}

/// Encodes the RGB buffer `rgb` of `size` pixels as a PNG file at `path` (the png crate
/// directly: plotters' own encoder would bring in the whole `image` crate with its JPEG
/// decoder).
fn write_png(path: &Path, (width, height): (u32, u32), rgb: &[u8]) -> Result<()> {
    let write = || -> std::result::Result<(), Box<dyn std::error::Error>> {
        let file = std::io::BufWriter::new(std::fs::File::create(path)?);
        let mut encoder = png::Encoder::new(file, width, height);
        encoder.set_color(png::ColorType::Rgb);
        encoder.set_depth(png::BitDepth::Eight);
        let mut writer = encoder.write_header()?;
        writer.write_image_data(rgb)?;
        writer.finish()?;
        Ok(())
    };
    write().map_err(|e| anyhow!("cannot write `{}`: {e}", path.display()))
}

/// Writes a PNG of `panels` on a `rows × cols` grid, `cell` pixels each, under `title`.
pub fn save(
    path: &Path,
    title: &str,
    panels: &[Panel],
    (rows, cols): (usize, usize),
    cell: (u32, u32),
) -> Result<()> {
    let grid: Vec<Row<'_>> = panels
        .chunks(cols.max(1))
        .take(rows)
        .map(|panels| Row {
            panels,
            height: cell.1,
        })
        .collect();
    save_rows(path, title, cell.0 * cols as u32, &grid)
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

    fn points(points: &[(f64, f64)]) -> Panel {
        Panel {
            series: vec![Series::new("", points.to_vec(), Style::Points, 1)],
            ..Panel::default()
        }
    }

    #[test]
    fn a_whole_number_axis_is_widened_by_half_a_step() {
        let mut p = points(&[(0.0, 24.0), (1.0, 25.0), (2.0, 24.0)]);
        p.integer_y = true;
        assert_eq!(bounds(&p).1, (23.5, 25.5));
        p.series[0].points = vec![(0.0, 25.0)];
        assert_eq!(bounds(&p).1, (24.5, 25.5));
    }

    #[test]
    fn a_log_axis_leaves_out_what_it_cannot_show_and_spans_a_decade() {
        let mut p = points(&[(0.0, 0.0), (1.0, -1.0), (2.0, 3e-3), (3.0, 1e3)]);
        p.log_y = true;
        let (x, (y0, y1)) = bounds(&p);
        assert!(x.0 < 2.0 && x.1 > 3.0, "{x:?}");
        assert!(
            (y0 - 2e-3).abs() < 1e-12 && (y1 - 1.5e3).abs() < 1e-9,
            "{y0} {y1}"
        );
        p.series[0].points = vec![(0.0, 5.0), (1.0, 6.0)];
        let (_, (y0, y1)) = bounds(&p);
        assert!(y1 / y0 >= 10.0 - 1e-9, "{y0} {y1}");
    }

    #[test]
    fn whole_number_labels_leave_out_the_values_between() {
        assert_eq!(whole_number(2.0), "2");
        assert_eq!(whole_number(0.5), "");
        assert_eq!(whole_number(2.999), "");
    }

    #[test]
    fn a_sweep_with_marked_lines_and_a_whole_number_axis_renders() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("sweep.png");
        let mut p = points(&[(0.0, 3.0), (1.0, 5.0), (2.0, 40.0), (3.0, 90.0)]);
        p.series[0].style = Style::Marked;
        p.series[0].name = "mean".into();
        p.series
            .push(Series::new("", vec![(1.0, 4.0)], Style::Points, 1));
        p.integer_x = true;
        p.log_y = true;
        save(&path, "sweep", &[p], (1, 1), (500, 300)).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(&bytes[1..4], b"PNG");
    }

    #[test]
    fn a_wide_track_gets_a_low_panel() {
        // 25 m by 1 m: the plot area takes the path's aspect, within the bounds asked for
        let mut p = points(&[(0.0, 0.0), (25.0, 1.0)]);
        p.equal_aspect = true;
        let h = equal_aspect_height(&p, 1570, (1, 10_000));
        assert!(
            (h as f64 - (80.0 + 1500.0 * 1.1 / 27.5)).abs() <= 1.0,
            "{h}"
        );
        assert_eq!(equal_aspect_height(&p, 1570, (300, 600)), 300);
    }

    #[test]
    fn rows_of_panels_make_one_png_of_their_heights() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("rows.png");
        let mut log = points(&[(0.0, 1.0), (1.0, 1e-4)]);
        log.log_y = true;
        let mut strip = points(&[(0.0, 24.0), (1.0, 25.0)]);
        strip.integer_y = true;
        let track = Panel {
            equal_aspect: true,
            series: vec![Series::new(
                "reference",
                vec![(0.0, 0.0), (9.0, 1.0)],
                Style::Thin,
                0,
            )],
            ..Panel::default()
        };
        let top = [track];
        let bottom = [log, strip];
        let rows = [
            Row {
                panels: &top,
                height: 200,
            },
            Row {
                panels: &bottom,
                height: 300,
            },
        ];
        save_rows(&path, "rows", 800, &rows).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(&bytes[1..4], b"PNG");
        // the IHDR chunk: width and height, big-endian
        let be = |b: &[u8]| u32::from_be_bytes(b.try_into().unwrap());
        assert_eq!(
            (be(&bytes[16..20]), be(&bytes[20..24])),
            (800, 200 + 300 + 36)
        );
    }
}
