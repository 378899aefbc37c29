//! Planar figures for the robot demos: heat maps over a workspace or a configuration space,
//! with obstacles, paths and arm poses drawn on top (plotters, bitmap backend).
//!
//! [`draw`] lays out [`Scene`]s side by side in one PNG. A scene is optional heat-map cells
//! (NaN cells stay white, a colour bar shows the scale), then filled discs, then polylines,
//! in that order. Line charts over time are `crate::report::plot`'s.

use std::path::Path;

use plotters::prelude::*;

use crate::report::plot::{PlotError, COLOURS as PALETTE};

/// A grid of values over a rectangle: `values[row * columns + column]`, row 0 at the bottom.
#[derive(Clone, Debug)]
pub struct Grid<'a> {
    /// x range covered by the columns.
    pub x: (f64, f64),
    /// y range covered by the rows.
    pub y: (f64, f64),
    /// Number of columns.
    pub columns: usize,
    /// The values; NaN for cells without one.
    pub values: &'a [f64],
    /// The value the colour scale ends at (larger values get the top colour).
    pub max: f64,
    /// What the colour means, with its unit.
    pub label: String,
}

/// A polyline.
#[derive(Clone, Debug)]
pub struct Line<'a> {
    /// Legend label (empty: no legend entry).
    pub label: String,
    /// The points.
    pub points: &'a [(f64, f64)],
    /// Colour index into the palette.
    pub colour: usize,
    /// Mark every point with a dot.
    pub dots: bool,
}

/// One planar chart.
#[derive(Clone, Debug, Default)]
pub struct Scene<'a> {
    /// Title.
    pub title: String,
    /// x-axis label.
    pub x_label: String,
    /// y-axis label.
    pub y_label: String,
    /// x range shown.
    pub x: (f64, f64),
    /// y range shown.
    pub y: (f64, f64),
    /// Heat-map cells under everything.
    pub grid: Option<Grid<'a>>,
    /// Filled discs `(centre x, centre y, radius)`: obstacles.
    pub discs: Vec<(f64, f64, f64)>,
    /// Polylines over the rest.
    pub lines: Vec<Line<'a>>,
}

/// A perceptually ordered colour for `t ∈ [0, 1]` (five anchors of viridis, linearly
/// interpolated).
pub fn colour_of(t: f64) -> RGBColor {
    const ANCHORS: [(f64, f64, f64); 5] = [
        (68.0, 1.0, 84.0),
        (59.0, 82.0, 139.0),
        (33.0, 145.0, 140.0),
        (94.0, 201.0, 98.0),
        (253.0, 231.0, 37.0),
    ];
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let at = t * (ANCHORS.len() - 1) as f64;
    let i = (at.floor() as usize).min(ANCHORS.len() - 2);
    let f = at - i as f64;
    let (a, b) = (ANCHORS[i], ANCHORS[i + 1]);
    let mix = |x: f64, y: f64| (x + (y - x) * f).round() as u8;
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

/// A tick label: up to two decimals, never `-0`.
fn tick(v: f64) -> String {
    let text = format!("{v:.2}");
    let text = text.trim_end_matches('0').trim_end_matches('.');
    if text == "-0" || text.is_empty() {
        "0".into()
    } else {
        text.to_owned()
    }
}

/// Draw `scenes` side by side into a PNG of `panel_width × height` per scene.
pub fn draw(
    path: &Path,
    scenes: &[Scene<'_>],
    panel_width: u32,
    height: u32,
) -> Result<(), PlotError> {
    crate::report::plot::draw_side_by_side(path, scenes, (panel_width, height), draw_scene)
}

fn draw_scene(
    scene: &Scene<'_>,
    area: &DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>,
) -> Result<(), String> {
    let err = |e: &dyn std::fmt::Display| e.to_string();
    let (plot_area, bar_area) = if scene.grid.is_some() {
        let (w, _) = area.dim_in_pixel();
        area.split_horizontally(w.saturating_sub(90))
    } else {
        let (w, _) = area.dim_in_pixel();
        area.split_horizontally(w)
    };
    let mut chart = ChartBuilder::on(&plot_area)
        .caption(&scene.title, ("sans-serif", 18))
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(55)
        .build_cartesian_2d(scene.x.0..scene.x.1, scene.y.0..scene.y.1)
        .map_err(|e| err(&e))?;
    chart
        .configure_mesh()
        .x_desc(scene.x_label.as_str())
        .y_desc(scene.y_label.as_str())
        .x_label_formatter(&|v: &f64| tick(*v))
        .y_label_formatter(&|v: &f64| tick(*v))
        .disable_mesh()
        .label_style(("sans-serif", 13))
        .draw()
        .map_err(|e| err(&e))?;
    if let Some(grid) = &scene.grid {
        let columns = grid.columns.max(1);
        let rows = grid.values.len() / columns;
        let dx = (grid.x.1 - grid.x.0) / columns as f64;
        let dy = (grid.y.1 - grid.y.0) / rows.max(1) as f64;
        let max = if grid.max > 0.0 { grid.max } else { 1.0 };
        let cells = grid.values.iter().enumerate().filter_map(|(k, v)| {
            if !v.is_finite() {
                return None;
            }
            let (row, column) = (k / columns, k % columns);
            let x0 = grid.x.0 + column as f64 * dx;
            let y0 = grid.y.0 + row as f64 * dy;
            Some(Rectangle::new(
                [(x0, y0), (x0 + dx, y0 + dy)],
                colour_of(v / max).filled(),
            ))
        });
        chart.draw_series(cells).map_err(|e| err(&e))?;
        draw_colour_bar(&bar_area, max, &grid.label)?;
    }
    let discs = scene.discs.iter().map(|&(cx, cy, r)| {
        let outline: Vec<(f64, f64)> = (0..=48)
            .map(|k| {
                let a = std::f64::consts::TAU * f64::from(k) / 48.0;
                (cx + r * a.cos(), cy + r * a.sin())
            })
            .collect();
        Polygon::new(outline, RGBColor(150, 150, 150).filled())
    });
    chart.draw_series(discs).map_err(|e| err(&e))?;
    let mut any_label = false;
    for line in &scene.lines {
        let colour = PALETTE[line.colour % PALETTE.len()];
        let style = ShapeStyle::from(&colour).stroke_width(2);
        let series = chart
            .draw_series(std::iter::once(PathElement::new(
                line.points.to_vec(),
                style,
            )))
            .map_err(|e| err(&e))?;
        if !line.label.is_empty() {
            any_label = true;
            series
                .label(line.label.as_str())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
        }
        if line.dots {
            chart
                .draw_series(
                    line.points
                        .iter()
                        .map(|&p| Circle::new(p, 3, colour.filled())),
                )
                .map_err(|e| err(&e))?;
        }
    }
    if any_label {
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .label_font(("sans-serif", 13))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(|e| err(&e))?;
    }
    Ok(())
}

fn draw_colour_bar(
    area: &DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>,
    max: f64,
    label: &str,
) -> Result<(), String> {
    let err = |e: &dyn std::fmt::Display| e.to_string();
    let mut bar = ChartBuilder::on(area)
        .margin_top(40)
        .margin_bottom(50)
        .margin_right(5)
        .y_label_area_size(45)
        .build_cartesian_2d(0.0..1.0, 0.0..max)
        .map_err(|e| err(&e))?;
    bar.configure_mesh()
        .disable_x_axis()
        .disable_mesh()
        .y_desc(label)
        .label_style(("sans-serif", 12))
        .draw()
        .map_err(|e| err(&e))?;
    let steps = 64;
    bar.draw_series((0..steps).map(|k| {
        let lo = max * k as f64 / steps as f64;
        let hi = max * (k + 1) as f64 / steps as f64;
        Rectangle::new(
            [(0.0, lo), (1.0, hi)],
            colour_of((k as f64 + 0.5) / steps as f64).filled(),
        )
    }))
    .map_err(|e| err(&e))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_short_and_never_negative_zero() {
        assert_eq!(tick(-0.0001), "0");
        assert_eq!(tick(0.5), "0.5");
        assert_eq!(tick(-0.25), "-0.25");
        assert_eq!(tick(2.0), "2");
    }

    #[test]
    fn colours_run_from_dark_to_bright() {
        assert_eq!(colour_of(0.0), RGBColor(68, 1, 84));
        assert_eq!(colour_of(1.0), RGBColor(253, 231, 37));
        assert_eq!(colour_of(2.0), colour_of(1.0));
        assert_eq!(colour_of(f64::NAN), colour_of(0.0));
        let luminance =
            |c: RGBColor| 0.3 * f64::from(c.0) + 0.6 * f64::from(c.1) + 0.1 * f64::from(c.2);
        for k in 0..10 {
            let (a, b) = (f64::from(k) / 10.0, f64::from(k + 1) / 10.0);
            assert!(luminance(colour_of(b)) > luminance(colour_of(a)));
        }
    }

    #[test]
    fn draws_a_scene_with_every_layer() {
        let dir = std::env::temp_dir().join(format!("neurocan-robot-plot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("scene.png");
        let values: Vec<f64> = (0..100)
            .map(|k| if k % 7 == 0 { f64::NAN } else { f64::from(k) })
            .collect();
        let points = [(0.0, 0.0), (0.5, 0.2), (0.9, 0.9)];
        let scene = Scene {
            title: "t".into(),
            x_label: "x".into(),
            y_label: "y".into(),
            x: (0.0, 1.0),
            y: (0.0, 1.0),
            grid: Some(Grid {
                x: (0.0, 1.0),
                y: (0.0, 1.0),
                columns: 10,
                values: &values,
                max: 99.0,
                label: "v".into(),
            }),
            discs: vec![(0.5, 0.5, 0.1)],
            lines: vec![Line {
                label: "path".into(),
                points: &points,
                colour: 2,
                dots: true,
            }],
        };
        draw(
            &path,
            &[
                scene.clone(),
                Scene {
                    grid: None,
                    ..scene
                },
            ],
            400,
            300,
        )
        .unwrap();
        assert_eq!(&std::fs::read(&path).unwrap()[1..4], b"PNG");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
