//! Line charts and maps for reports (plotters; PNG through the bitmap backend, or SVG; system
//! TrueType fonts through fontconfig: Debian's `fonts-dejavu-core` is enough).
//!
//! [`draw`] lays out one or more [`Panel`]s stacked vertically in one image, PNG or SVG by the
//! file name ([`FigureFormat`]). One style for every chart: each series has its own colour and
//! [`Stroke`], legends sit in a column right of the data, and a series marked
//! [`Series::off_scale`] (a run that fell) does not stretch the y axis. Non-finite points are
//! skipped, so a diverged series still plots up to where it diverged.
//! [`draw_maps`] draws 2-D point clouds with line segments over them, side by side (data,
//! prototypes and the edges of a map or graph, a decision line), on equal x and y scales.

use std::path::Path;

use plotters::prelude::*;
use thiserror::Error;

/// Why a plot could not be drawn.
#[derive(Debug, Error)]
#[error("{path}: cannot draw the plot: {message}")]
pub struct PlotError {
    /// The image path.
    pub path: String,
    /// What went wrong.
    pub message: String,
}

/// How a line is drawn. Laws that overlap (NCTC under NCTC+I) get different patterns, so
/// none hides another; [`Stroke::nth`] hands them out in turn.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stroke {
    /// A continuous line.
    Solid,
    /// Dashes of 8 pixels, gaps of 5.
    Dashed,
    /// Dots every 6 pixels.
    Dotted,
    /// Dashes of 16 pixels, gaps of 5.
    LongDashed,
}

impl Stroke {
    /// The patterns in the order [`Stroke::nth`] hands them out.
    pub const CYCLE: [Stroke; 4] = [
        Stroke::Solid,
        Stroke::Dashed,
        Stroke::Dotted,
        Stroke::LongDashed,
    ];

    /// The `index`-th pattern, cycling.
    pub fn nth(index: usize) -> Self {
        Self::CYCLE[index % Self::CYCLE.len()]
    }
}

/// One line.
#[derive(Clone, Debug)]
pub struct Series<'a> {
    /// Legend label.
    pub label: String,
    /// x values.
    pub x: &'a [f64],
    /// y values (same length as `x`).
    pub y: &'a [f64],
    /// Its pattern.
    pub stroke: Stroke,
    /// Left out of the y range (a run that fell): drawn only until it first leaves the range
    /// the other series set, and its legend says so, so the successful responses stay readable.
    pub off_scale: bool,
}

impl<'a> Series<'a> {
    /// A solid line.
    pub fn solid(label: impl Into<String>, x: &'a [f64], y: &'a [f64]) -> Self {
        Self {
            label: label.into(),
            x,
            y,
            stroke: Stroke::Solid,
            off_scale: false,
        }
    }

    /// A dashed line.
    pub fn dashed(label: impl Into<String>, x: &'a [f64], y: &'a [f64]) -> Self {
        Self::solid(label, x, y).stroke(Stroke::Dashed)
    }

    /// The same line with another pattern.
    pub fn stroke(self, stroke: Stroke) -> Self {
        Self { stroke, ..self }
    }

    /// The same line, left out of the y range when `off_scale` (see [`Series::off_scale`]).
    pub fn off_scale(self, off_scale: bool) -> Self {
        Self { off_scale, ..self }
    }
}

/// One chart of a figure.
#[derive(Clone, Debug)]
pub struct Panel<'a> {
    /// Chart title.
    pub title: String,
    /// x-axis label.
    pub x_label: String,
    /// y-axis label.
    pub y_label: String,
    /// Logarithmic y axis (non-positive values are skipped).
    pub log_y: bool,
    /// The lines.
    pub series: Vec<Series<'a>>,
}

/// The line colours, in the order series are drawn (also `crate::robot::plot`'s).
pub const COLOURS: [RGBColor; 6] = [
    RGBColor(0, 0, 0),
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(255, 127, 14),
];

/// The image format of a line chart, from its file name: `.svg` is SVG, anything else PNG.
#[derive(
    Clone,
    Copy,
    Debug,
    Default,
    PartialEq,
    Eq,
    clap::ValueEnum,
    serde::Deserialize,
    serde::Serialize,
)]
#[serde(rename_all = "lowercase")]
pub enum FigureFormat {
    /// PNG bitmaps (the default).
    #[default]
    Png,
    /// SVG vector images (line charts; maps and robot scenes stay PNG).
    Svg,
}

impl FigureFormat {
    /// The file extension, without the dot.
    pub fn extension(self) -> &'static str {
        match self {
            FigureFormat::Png => "png",
            FigureFormat::Svg => "svg",
        }
    }

    /// `stem.png` or `stem.svg`.
    pub fn file(self, stem: &str) -> String {
        format!("{stem}.{}", self.extension())
    }

    /// The format `path` names.
    pub fn of(path: &Path) -> Self {
        match path.extension().and_then(|e| e.to_str()) {
            Some(e) if e.eq_ignore_ascii_case("svg") => FigureFormat::Svg,
            _ => FigureFormat::Png,
        }
    }
}

/// Is `y` drawn on this axis at all?
fn drawable(x: f64, y: f64, log_y: bool) -> bool {
    x.is_finite() && y.is_finite() && !(log_y && y <= 0.0)
}

fn range(panel: &Panel<'_>) -> ((f64, f64), (f64, f64)) {
    let (mut x0, mut x1, mut y0, mut y1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    // Off-scale series count for x only, unless every series is off scale.
    let all_off = panel.series.iter().all(|s| s.off_scale);
    for s in &panel.series {
        for (&x, &y) in s.x.iter().zip(s.y) {
            if !drawable(x, y, panel.log_y) {
                continue;
            }
            x0 = x0.min(x);
            x1 = x1.max(x);
            if !s.off_scale || all_off {
                y0 = y0.min(y);
                y1 = y1.max(y);
            }
        }
    }
    if !x0.is_finite() {
        (x0, x1) = (0.0, 1.0);
    }
    if !y0.is_finite() {
        (y0, y1) = if panel.log_y {
            (1e-3, 1.0)
        } else {
            (-1.0, 1.0)
        };
    }
    if x1 <= x0 {
        x1 = x0 + 1.0;
    }
    if panel.log_y {
        if y1 <= y0 {
            y1 = y0 * 10.0;
        }
        ((x0, x1), (y0 / 1.5, y1 * 1.5))
    } else {
        let pad = if y1 > y0 { 0.05 * (y1 - y0) } else { 1.0 };
        ((x0, x1), (y0 - pad, y1 + pad))
    }
}

/// The points of `s` that are drawn in the y range `(y0, y1)`, and whether the series left
/// it: an off-scale series stops at its first point outside the range.
fn visible_points(s: &Series<'_>, log_y: bool, (y0, y1): (f64, f64)) -> (Vec<(f64, f64)>, bool) {
    let mut points = Vec::with_capacity(s.x.len());
    for (&x, &y) in s.x.iter().zip(s.y) {
        if !drawable(x, y, log_y) {
            continue;
        }
        if s.off_scale && !(y0..=y1).contains(&y) {
            return (points, true);
        }
        points.push((x, y));
    }
    (points, false)
}

/// The legend text of a series that left the plot.
const LEFT_THE_PLOT: &str = " (leaves the plot)";

/// Draw `panels` stacked vertically into an image of `width` × (`panel_height` · count):
/// SVG if `path` ends in `.svg`, else PNG. Each panel's legend sits to the right of its
/// chart, outside the data.
pub fn draw(
    path: &Path,
    panels: &[Panel<'_>],
    width: u32,
    panel_height: u32,
) -> Result<(), PlotError> {
    let fail = |e: String| PlotError {
        path: path.display().to_string(),
        message: e,
    };
    let size = (width, panel_height * panels.len().max(1) as u32);
    // Drawn to a temporary file and renamed: never a half-written image.
    crate::fs::replace_with(
        path,
        |tmp| match FigureFormat::of(path) {
            FigureFormat::Svg => {
                draw_panels(&SVGBackend::new(tmp, size).into_drawing_area(), panels).map_err(fail)
            }
            FigureFormat::Png => {
                draw_panels(&BitMapBackend::new(tmp, size).into_drawing_area(), panels)
                    .map_err(fail)
            }
        },
        |e| fail(e.to_string()),
    )
}

/// The legend column's width in pixels: room for the longest label at 14 px.
fn legend_width(panels: &[Panel<'_>]) -> u32 {
    let longest = panels
        .iter()
        .flat_map(|p| &p.series)
        .map(|s| s.label.chars().count() + if s.off_scale { LEFT_THE_PLOT.len() } else { 0 })
        .max()
        .unwrap_or(0);
    (48 + 8 * longest as u32).clamp(90, 320)
}

fn draw_panels<DB: DrawingBackend>(
    root: &DrawingArea<DB, plotters::coord::Shift>,
    panels: &[Panel<'_>],
) -> Result<(), String> {
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let legend = legend_width(panels);
    let areas = root.split_evenly((panels.len().max(1), 1));
    for (panel, area) in panels.iter().zip(areas.iter()) {
        let (width, _) = area.dim_in_pixel();
        let (chart, legend_area) = area.split_horizontally(width.saturating_sub(legend) as i32);
        let left = draw_panel(panel, &chart)?;
        draw_legend(panel, &left, &legend_area)?;
    }
    root.present().map_err(|e| e.to_string())
}

/// Tick labels: powers of ten on a log axis (`1e-5`), plain numbers otherwise.
fn axis_label(v: f64, log: bool) -> String {
    // A tick at zero computed as 1.4e-17 is zero.
    let v = if !log && v.abs() < 1e-12 { 0.0 } else { v };
    if log {
        format!("{v:.0e}")
    } else if v != 0.0 && (v.abs() < 1e-3 || v.abs() >= 1e5) {
        format!("{v:.1e}")
    } else {
        let s = format!("{v:.3}");
        let s = s.trim_end_matches('0').trim_end_matches('.');
        if s == "-0" {
            "0".into()
        } else {
            s.to_owned()
        }
    }
}

/// Draw one chart; returns, per series, whether it left the plot.
fn draw_panel<DB: DrawingBackend>(
    panel: &Panel<'_>,
    area: &DrawingArea<DB, plotters::coord::Shift>,
) -> Result<Vec<bool>, String> {
    let ((x0, x1), (y0, y1)) = range(panel);
    let mut builder = ChartBuilder::on(area);
    builder
        .caption(&panel.title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(70);
    let mut left = Vec::with_capacity(panel.series.len());
    macro_rules! finish {
        ($chart:expr) => {{
            let mut chart = $chart;
            chart
                .configure_mesh()
                .x_desc(panel.x_label.as_str())
                .y_desc(panel.y_label.as_str())
                .x_label_formatter(&|v: &f64| axis_label(*v, false))
                .y_label_formatter(&|v: &f64| axis_label(*v, panel.log_y))
                .label_style(("sans-serif", 14))
                .draw()
                .map_err(|e| e.to_string())?;
            for (i, s) in panel.series.iter().enumerate() {
                let style = ShapeStyle::from(&COLOURS[i % COLOURS.len()]).stroke_width(2);
                let (points, gone) = visible_points(s, panel.log_y, (y0, y1));
                left.push(gone);
                match s.stroke {
                    Stroke::Solid => chart
                        .draw_series(LineSeries::new(points, style))
                        .map(|_| ()),
                    Stroke::Dashed => chart
                        .draw_series(DashedLineSeries::new(points, 8, 5, style))
                        .map(|_| ()),
                    Stroke::LongDashed => chart
                        .draw_series(DashedLineSeries::new(points, 16, 5, style))
                        .map(|_| ()),
                    Stroke::Dotted => chart
                        .draw_series(DottedLineSeries::new(points, 0, 6, move |c| {
                            Circle::new(c, 1, style.filled())
                        }))
                        .map(|_| ()),
                }
                .map_err(|e| e.to_string())?;
            }
        }};
    }
    if panel.log_y {
        finish!(builder
            .build_cartesian_2d(x0..x1, (y0..y1).log_scale())
            .map_err(|e| e.to_string())?);
    } else {
        finish!(builder
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(|e| e.to_string())?);
    }
    Ok(left)
}

/// The legend of `panel` in its own column: a sample of each line's colour and pattern,
/// then its label (with [`LEFT_THE_PLOT`] for a series that left it).
fn draw_legend<DB: DrawingBackend>(
    panel: &Panel<'_>,
    left: &[bool],
    area: &DrawingArea<DB, plotters::coord::Shift>,
) -> Result<(), String> {
    let font = ("sans-serif", 14).into_font();
    for (i, s) in panel.series.iter().enumerate() {
        let colour = COLOURS[i % COLOURS.len()];
        let style = ShapeStyle::from(&colour).stroke_width(2);
        let y = 44 + 20 * i as i32;
        // The sample: 30 pixels of the pattern.
        let pieces: Vec<(i32, i32)> = match s.stroke {
            Stroke::Solid => vec![(0, 30)],
            Stroke::Dashed => vec![(0, 8), (13, 21), (26, 30)],
            Stroke::LongDashed => vec![(0, 16), (21, 30)],
            Stroke::Dotted => (0..6).map(|k| (6 * k, 6 * k + 1)).collect(),
        };
        for (a, b) in pieces {
            area.draw(&PathElement::new(vec![(4 + a, y), (4 + b, y)], style))
                .map_err(|e| e.to_string())?;
        }
        let label = if left.get(i).copied().unwrap_or(false) {
            format!("{}{LEFT_THE_PLOT}", s.label)
        } else {
            s.label.clone()
        };
        area.draw(&Text::new(label, (40, y - 8), font.clone()))
            .map_err(|e| e.to_string())?;
    }
    Ok(())
}

/// A straight segment between two points.
pub type Segment = ((f64, f64), (f64, f64));

/// Something drawn on a 2-D map.
#[derive(Clone, Debug)]
pub enum Layer<'a> {
    /// Dots of `radius` pixels.
    Points {
        /// Legend label.
        label: String,
        /// `(x, y)` of each dot.
        points: &'a [(f64, f64)],
        /// Radius in pixels.
        radius: u32,
    },
    /// Straight segments (graph edges, lattice links, a decision line).
    Segments {
        /// Legend label.
        label: String,
        /// End points of each segment.
        segments: &'a [Segment],
    },
}

/// One 2-D map of a figure.
#[derive(Clone, Debug)]
pub struct MapPanel<'a> {
    /// Chart title.
    pub title: String,
    /// The layers, drawn in order (later on top), each in the next colour.
    pub layers: Vec<Layer<'a>>,
}

/// The square box around every point of `panel`, padded by 5 %.
fn map_range(panel: &MapPanel<'_>) -> ((f64, f64), (f64, f64)) {
    let mut xs = Vec::new();
    let mut ys = Vec::new();
    for layer in &panel.layers {
        match layer {
            Layer::Points { points, .. } => {
                for &(x, y) in points.iter() {
                    xs.push(x);
                    ys.push(y);
                }
            }
            Layer::Segments { segments, .. } => {
                for &((x0, y0), (x1, y1)) in segments.iter() {
                    xs.extend([x0, x1]);
                    ys.extend([y0, y1]);
                }
            }
        }
    }
    let bounds = |v: &[f64]| {
        v.iter()
            .filter(|a| a.is_finite())
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &a| {
                (lo.min(a), hi.max(a))
            })
    };
    let ((x0, x1), (y0, y1)) = (bounds(&xs), bounds(&ys));
    if !(x0.is_finite() && y0.is_finite()) {
        return ((-1.0, 1.0), (-1.0, 1.0));
    }
    let half = 0.5 * (x1 - x0).max(y1 - y0).max(1e-9) * 1.05;
    let (cx, cy) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
    ((cx - half, cx + half), (cy - half, cy + half))
}

/// One drawing area of a PNG.
pub type Area<'a> = DrawingArea<BitMapBackend<'a>, plotters::coord::Shift>;

/// Draw `items` side by side into a PNG of `panel_width × height` pixels per item, each with
/// `draw_one`; written to a temporary file and renamed, never a half-written image.
pub fn draw_side_by_side<T>(
    path: &Path,
    items: &[T],
    (panel_width, height): (u32, u32),
    draw_one: impl Fn(&T, &Area<'_>) -> Result<(), String>,
) -> Result<(), PlotError> {
    let fail = |message: String| PlotError {
        path: path.display().to_string(),
        message,
    };
    let width = panel_width * items.len().max(1) as u32;
    crate::fs::replace_with(
        path,
        |tmp| {
            let root = BitMapBackend::new(tmp, (width, height)).into_drawing_area();
            root.fill(&WHITE).map_err(|e| fail(e.to_string()))?;
            let areas = root.split_evenly((1, items.len().max(1)));
            for (item, area) in items.iter().zip(areas.iter()) {
                draw_one(item, area).map_err(fail)?;
            }
            root.present().map_err(|e| fail(e.to_string()))
        },
        |e| fail(e.to_string()),
    )
}

/// Draw `panels` side by side into a PNG of (`size` · count) × `size` pixels.
pub fn draw_maps(path: &Path, panels: &[MapPanel<'_>], size: u32) -> Result<(), PlotError> {
    draw_side_by_side(path, panels, (size, size), draw_map)
}

/// Light grey for the first layer (the data), then the line colours.
fn map_colour(index: usize) -> RGBColor {
    match index {
        0 => RGBColor(170, 170, 170),
        i => COLOURS[i % COLOURS.len()],
    }
}

fn draw_map(
    panel: &MapPanel<'_>,
    area: &DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>,
) -> Result<(), String> {
    let ((x0, x1), (y0, y1)) = map_range(panel);
    let mut chart = ChartBuilder::on(area)
        .caption(&panel.title, ("sans-serif", 18))
        .margin(12)
        .x_label_area_size(30)
        .y_label_area_size(50)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_label_formatter(&|v: &f64| axis_label(*v, false))
        .y_label_formatter(&|v: &f64| axis_label(*v, false))
        .label_style(("sans-serif", 13))
        .draw()
        .map_err(|e| e.to_string())?;
    for (index, layer) in panel.layers.iter().enumerate() {
        let colour = map_colour(index);
        let style = ShapeStyle::from(&colour).stroke_width(1);
        match layer {
            Layer::Points {
                label,
                points,
                radius,
            } => {
                let r = *radius as i32;
                chart
                    .draw_series(
                        points
                            .iter()
                            .filter(|(x, y)| x.is_finite() && y.is_finite())
                            .map(|&p| Circle::new(p, r, style.filled())),
                    )
                    .map_err(|e| e.to_string())?
                    .label(label.as_str())
                    .legend(move |(x, y)| Circle::new((x + 8, y), r.max(3), style.filled()));
            }
            Layer::Segments { label, segments } => {
                let line = ShapeStyle::from(&colour).stroke_width(2);
                chart
                    .draw_series(
                        segments
                            .iter()
                            .map(|&(a, b)| PathElement::new(vec![a, b], line)),
                    )
                    .map_err(|e| e.to_string())?
                    .label(label.as_str())
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], line));
            }
        }
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .label_font(("sans-serif", 13))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(|e| e.to_string())?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn draws_a_png_with_text() {
        let dir = std::env::temp_dir().join(format!("neurocan-plot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("t.png");
        let x: Vec<f64> = (0..100).map(f64::from).collect();
        let y: Vec<f64> = x.iter().map(|v| (v / 10.0).sin()).collect();
        let z: Vec<f64> = x.iter().map(|v| 1.0 / (1.0 + v)).collect();
        draw(
            &path,
            &[
                Panel {
                    title: "Sine".into(),
                    x_label: "t (s)".into(),
                    y_label: "y".into(),
                    log_y: false,
                    series: vec![Series::solid("sin", &x, &y), Series::dashed("cos", &x, &z)],
                },
                Panel {
                    title: "Log".into(),
                    x_label: "epoch".into(),
                    y_label: "loss".into(),
                    log_y: true,
                    series: vec![Series::solid("1/(1+x)", &x, &z)],
                },
            ],
            640,
            300,
        )
        .unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(&bytes[1..4], b"PNG");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_run_that_fell_does_not_set_the_y_range_and_stops_where_it_leaves_it() {
        let x: Vec<f64> = (0..100).map(f64::from).collect();
        let held: Vec<f64> = x.iter().map(|v| (v / 10.0).sin()).collect();
        let fell: Vec<f64> = x.iter().map(|v| v * v).collect();
        let panel = Panel {
            title: "Setpoint".into(),
            x_label: "t (s)".into(),
            y_label: "β (deg)".into(),
            log_y: false,
            series: vec![
                Series::solid("held", &x, &held),
                Series::solid("fell", &x, &fell)
                    .stroke(Stroke::nth(1))
                    .off_scale(true),
            ],
        };
        let (_, (y0, y1)) = range(&panel);
        // The sine's range, padded by 5 % of its span: nothing of x² beyond it.
        assert!(
            y0 < -0.99 && y0 > -1.2 && y1 > 0.99 && y1 < 1.2,
            "{y0}..{y1}"
        );
        let (points, gone) = visible_points(&panel.series[1], false, (y0, y1));
        assert!(gone);
        // 0², 1² are inside ±1.1, 2² = 4 is not.
        assert_eq!(points, vec![(0.0, 0.0), (1.0, 1.0)]);
        let (points, gone) = visible_points(&panel.series[0], false, (y0, y1));
        assert!(!gone && points.len() == 100);
    }

    #[test]
    fn the_format_follows_the_file_name_and_svg_is_written() {
        assert_eq!(FigureFormat::of(Path::new("a/b.svg")), FigureFormat::Svg);
        assert_eq!(FigureFormat::of(Path::new("a/b.SVG")), FigureFormat::Svg);
        assert_eq!(FigureFormat::of(Path::new("a/b.png")), FigureFormat::Png);
        assert_eq!(FigureFormat::Svg.file("bode"), "bode.svg");
        let dir = std::env::temp_dir().join(format!("neurocan-svg-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("t.svg");
        let x: Vec<f64> = (0..10).map(f64::from).collect();
        draw(
            &path,
            &[Panel {
                title: "Line".into(),
                x_label: "t (s)".into(),
                y_label: "y".into(),
                log_y: false,
                series: Stroke::CYCLE
                    .iter()
                    .map(|&s| Series::solid(format!("{s:?}"), &x, &x).stroke(s))
                    .collect(),
            }],
            640,
            300,
        )
        .unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(text.starts_with("<svg"), "{}", &text[..text.len().min(80)]);
        // Every label is in the legend.
        for s in Stroke::CYCLE {
            assert!(text.contains(&format!("{s:?}")), "{s:?} missing");
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn draws_a_map_with_points_and_segments() {
        let dir = std::env::temp_dir().join(format!("neurocan-map-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("m.png");
        let points: Vec<(f64, f64)> = (0..50)
            .map(|i| (f64::from(i).cos(), f64::from(i).sin()))
            .collect();
        let segments = [((0.0, 0.0), (1.0, 1.0)), ((1.0, 0.0), (0.0, 1.0))];
        let panel = MapPanel {
            title: "Map".into(),
            layers: vec![
                Layer::Points {
                    label: "data".into(),
                    points: &points,
                    radius: 2,
                },
                Layer::Segments {
                    label: "edges".into(),
                    segments: &segments,
                },
            ],
        };
        let ((x0, x1), (y0, y1)) = map_range(&panel);
        assert!((x1 - x0 - (y1 - y0)).abs() < 1e-12, "square box");
        assert!(x0 < -0.99 && x1 > 1.0 && y0 < -0.99 && y1 > 1.0);
        draw_maps(&path, &[panel.clone(), panel], 300).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(&bytes[1..4], b"PNG");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
