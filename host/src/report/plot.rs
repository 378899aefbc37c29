//! PNG line charts for reports (plotters, bitmap backend, system TrueType fonts through
//! fontconfig: Debian's `fonts-dejavu-core` is enough).
//!
//! [`draw`] lays out one or more [`Panel`]s stacked vertically in one image. Non-finite
//! points are skipped, so a diverged series still plots up to where it diverged.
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

/// One line.
#[derive(Clone, Debug)]
pub struct Series<'a> {
    /// Legend label.
    pub label: String,
    /// x values.
    pub x: &'a [f64],
    /// y values (same length as `x`).
    pub y: &'a [f64],
    /// Dashed instead of solid.
    pub dashed: bool,
}

impl<'a> Series<'a> {
    /// A solid line.
    pub fn solid(label: impl Into<String>, x: &'a [f64], y: &'a [f64]) -> Self {
        Self {
            label: label.into(),
            x,
            y,
            dashed: false,
        }
    }

    /// A dashed line.
    pub fn dashed(label: impl Into<String>, x: &'a [f64], y: &'a [f64]) -> Self {
        Self {
            dashed: true,
            ..Self::solid(label, x, y)
        }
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

fn range(panel: &Panel<'_>) -> ((f64, f64), (f64, f64)) {
    let (mut x0, mut x1, mut y0, mut y1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for s in &panel.series {
        for (&x, &y) in s.x.iter().zip(s.y) {
            if !(x.is_finite() && y.is_finite()) || (panel.log_y && y <= 0.0) {
                continue;
            }
            x0 = x0.min(x);
            x1 = x1.max(x);
            y0 = y0.min(y);
            y1 = y1.max(y);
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

/// Draw `panels` stacked vertically into a PNG of `width` × (`panel_height` · count).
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
    let height = panel_height * panels.len().max(1) as u32;
    // Drawn to a temporary file and renamed: never a half-written image.
    crate::fs::replace_with(
        path,
        |tmp| {
            let root = BitMapBackend::new(tmp, (width, height)).into_drawing_area();
            root.fill(&WHITE).map_err(|e| fail(e.to_string()))?;
            let areas = root.split_evenly((panels.len().max(1), 1));
            for (panel, area) in panels.iter().zip(areas.iter()) {
                draw_panel(panel, area).map_err(fail)?;
            }
            root.present().map_err(|e| fail(e.to_string()))
        },
        |e| fail(e.to_string()),
    )
}

/// Tick labels: powers of ten on a log axis (`1e-5`), plain numbers otherwise.
fn axis_label(v: f64, log: bool) -> String {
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

fn draw_panel(
    panel: &Panel<'_>,
    area: &DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>,
) -> Result<(), String> {
    let ((x0, x1), (y0, y1)) = range(panel);
    let mut builder = ChartBuilder::on(area);
    builder
        .caption(&panel.title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(70);
    macro_rules! finish {
        ($chart:expr, $keep:expr) => {{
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
                let colour = COLOURS[i % COLOURS.len()];
                let style = ShapeStyle::from(&colour).stroke_width(2);
                let points: Vec<(f64, f64)> =
                    s.x.iter()
                        .zip(s.y)
                        .map(|(&x, &y)| (x, y))
                        .filter(|&(x, y)| x.is_finite() && y.is_finite() && $keep(y))
                        .collect();
                let legend =
                    move |(x, y): (i32, i32)| PathElement::new(vec![(x, y), (x + 24, y)], style);
                if s.dashed {
                    chart
                        .draw_series(DashedLineSeries::new(points, 8, 5, style))
                        .map_err(|e| e.to_string())?
                        .label(s.label.as_str())
                        .legend(legend);
                } else {
                    chart
                        .draw_series(LineSeries::new(points, style))
                        .map_err(|e| e.to_string())?
                        .label(s.label.as_str())
                        .legend(legend);
                }
            }
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperRight)
                .label_font(("sans-serif", 14))
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .draw()
                .map_err(|e| e.to_string())?;
        }};
    }
    if panel.log_y {
        let chart = builder
            .build_cartesian_2d(x0..x1, (y0..y1).log_scale())
            .map_err(|e| e.to_string())?;
        finish!(chart, |y: f64| y > 0.0);
    } else {
        let chart = builder
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(|e| e.to_string())?;
        finish!(chart, |_y: f64| true);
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
