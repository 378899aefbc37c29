//! Kohonen self-organising maps, 1-D and 2-D, in f64 on the host and learning online on the
//! device (`neurocan_firmware::nn::Som`) from the same model file.
//!
//! The rule (Kohonen 2001, eq. 3.3, Gaussian neighbourhood): the best-matching unit `c` is
//! the nearest prototype, every unit moves by `η(t) h_cj(t) (x − w_j)`,
//! `h_cj = exp(−‖r_c − r_j‖² / (2σ(t)²))` on lattice positions `r`, `η` and `σ` decaying
//! exponentially. Prototypes start uniform in a small square at the data's centre, so the
//! map has to order itself.
//!
//! Figures: the quantisation error (mean distance to the BMU) and the topographic error of
//! Kiviluoto (1996): the fraction of samples whose best and second-best units are not
//! lattice neighbours (4-neighbourhood on the 2-D lattice, ±1 on the 1-D one).

use nalgebra::SVector;
use neurocan_firmware::nn::Som;
use neurocan_shared::model::kinds::{Decay, SomParams};
use neurocan_shared::model::{Activation, ModelFile, NetworkKind};

use super::data::{Rng, Shape};
use super::{
    decay, identity_file, layer, png, quantisation_error, save_model, square_cell_mean_distance,
    SavedModel,
};
use crate::demo::{DemoContext, DemoError};
use crate::report::plot::{self, Layer as MapLayer, MapPanel};
use crate::report::{num, Section};

/// One map's settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MapConfig {
    /// Lattice rows (1 for a 1-D map).
    pub rows: u16,
    /// Lattice columns.
    pub cols: u16,
    /// Learning rate schedule.
    pub rate: Decay,
    /// Neighbourhood width schedule.
    pub radius: Decay,
    /// Training samples (the schedules' length).
    pub steps: u32,
    /// The data.
    pub shape: Shape,
}

impl MapConfig {
    /// The file's parameters at `step`.
    pub fn params(&self, step: u32) -> SomParams {
        SomParams {
            rows: self.rows,
            cols: self.cols,
            learning_rate: self.rate,
            radius: self.radius,
            steps: self.steps,
            step,
        }
    }

    fn units(&self) -> usize {
        usize::from(self.rows) * usize::from(self.cols)
    }
}

/// The demo's maps: 10 × 10 on the uniform square and on a ring, 1 × 30 on the ring.
pub fn maps(quick: bool) -> [MapConfig; 3] {
    let steps = if quick { 10_000 } else { 40_000 };
    let ring = Shape::Ring {
        inner: 0.25,
        outer: 0.45,
    };
    let rate = Decay {
        initial: 0.5,
        final_value: 0.01,
    };
    let square = MapConfig {
        rows: 10,
        cols: 10,
        rate,
        radius: Decay {
            initial: 5.0,
            final_value: 0.5,
        },
        steps,
        shape: Shape::Square,
    };
    let chain = MapConfig {
        rows: 1,
        cols: 30,
        radius: Decay {
            initial: 10.0,
            final_value: 0.5,
        },
        shape: ring,
        ..square
    };
    [
        square,
        MapConfig {
            shape: ring,
            ..square
        },
        chain,
    ]
}

/// A map in f64: prototypes row-major on the lattice.
#[derive(Clone, Debug, PartialEq)]
pub struct Map {
    /// The settings.
    pub config: MapConfig,
    /// Prototypes.
    pub prototypes: Vec<(f64, f64)>,
}

impl Map {
    /// Lattice (row, column) of unit `j`.
    pub fn position(&self, j: usize) -> (f64, f64) {
        let cols = usize::from(self.config.cols);
        ((j / cols) as f64, (j % cols) as f64)
    }

    /// Best and second-best units of `x`.
    pub fn two_best(&self, x: (f64, f64)) -> (usize, usize) {
        let mut best = [(usize::MAX, f64::INFINITY); 2];
        for (j, w) in self.prototypes.iter().enumerate() {
            let d = (w.0 - x.0).powi(2) + (w.1 - x.1).powi(2);
            if d < best[0].1 {
                best = [(j, d), best[0]];
            } else if d < best[1].1 {
                best[1] = (j, d);
            }
        }
        (best[0].0, best[1].0)
    }

    /// The f64 rule for one sample at step `t`.
    pub fn learn(&mut self, x: (f64, f64), t: u32) {
        let (c, _) = self.two_best(x);
        let eta = decay(self.config.rate, self.config.steps, t);
        let sigma = decay(self.config.radius, self.config.steps, t);
        let rc = self.position(c);
        for j in 0..self.prototypes.len() {
            let rj = self.position(j);
            let lattice = (rj.0 - rc.0).powi(2) + (rj.1 - rc.1).powi(2);
            let h = (-lattice / (2.0 * sigma * sigma)).exp();
            let w = &mut self.prototypes[j];
            w.0 += eta * h * (x.0 - w.0);
            w.1 += eta * h * (x.1 - w.1);
        }
    }

    /// Kiviluoto's topographic error over `test`.
    pub fn topographic_error(&self, test: &[(f64, f64)]) -> f64 {
        let bad = test
            .iter()
            .filter(|&&x| {
                let (a, b) = self.two_best(x);
                let (ra, rb) = (self.position(a), self.position(b));
                (ra.0 - rb.0).abs() + (ra.1 - rb.1).abs() != 1.0
            })
            .count();
        bad as f64 / test.len().max(1) as f64
    }

    /// Links between lattice neighbours, for the plot.
    pub fn links(&self) -> Vec<((f64, f64), (f64, f64))> {
        let (rows, cols) = (usize::from(self.config.rows), usize::from(self.config.cols));
        let mut out = Vec::new();
        for r in 0..rows {
            for c in 0..cols {
                let j = r * cols + c;
                if c + 1 < cols {
                    out.push((self.prototypes[j], self.prototypes[j + 1]));
                }
                if r + 1 < rows {
                    out.push((self.prototypes[j], self.prototypes[j + cols]));
                }
            }
        }
        out
    }

    /// The model file at step `step` (rounded to f32 here, once).
    pub fn to_model_file(&self, step: u32, name: &str, provenance: &str) -> ModelFile {
        let params = self.config.params(step);
        let units = self.config.units();
        let dims = params.lattice_dims();
        let mut weights: Vec<f32> = self
            .prototypes
            .iter()
            .flat_map(|&(x, y)| [x as f32, y as f32])
            .collect();
        if dims == 2 {
            weights.extend((0..units).map(|j| params.position(j).0));
        }
        weights.extend((0..units).map(|j| params.position(j).1));
        identity_file(
            NetworkKind::Som,
            name,
            provenance,
            vec![
                layer(2, units, Activation::Linear, false),
                layer(units, dims, Activation::Linear, false),
            ],
            (-10.0, 10.0),
            &params.to_params(),
            weights,
        )
    }
}

/// One map's results.
#[derive(Clone, Debug, PartialEq)]
pub struct MapResults {
    /// The f64 map after training.
    pub host: Map,
    /// The device's map after learning from the same start, in f64 for the figures.
    pub device: Map,
    /// The start.
    pub start: ModelFile,
    /// Quantisation error, host and device.
    pub quantisation: [f64; 2],
    /// Topographic error, host and device.
    pub topographic: [f64; 2],
    /// Training samples (the first few thousand, for the plot).
    pub samples: Vec<(f64, f64)>,
}

/// Run the device's learning for a map of `N` units.
fn learn_on_device<const N: usize>(
    start: &ModelFile,
    samples: &[(f64, f64)],
    config: MapConfig,
) -> Result<Map, String> {
    let bytes = start.to_bytes().map_err(|e| e.to_string())?;
    let view = neurocan_shared::model::decode(&bytes).map_err(|e| e.to_string())?;
    let mut som = Som::<2, N>::from_model(&view).map_err(|e| e.to_string())?;
    for &(x, y) in samples {
        som.learn(&SVector::from([x as f32, y as f32]));
    }
    Ok(Map {
        config,
        prototypes: som
            .prototypes()
            .iter()
            .map(|p| (f64::from(p.x), f64::from(p.y)))
            .collect(),
    })
}

/// Train one map on host and device and measure it on 5000 fresh samples.
pub fn run_map(config: MapConfig, seed: u64, stream: u64) -> Result<MapResults, String> {
    let mut rng = Rng::new(seed, stream);
    let samples = config.shape.samples(&mut rng, config.steps as usize);
    let test = config.shape.samples(&mut rng, 5000);
    let initial: Vec<(f64, f64)> = (0..config.units())
        .map(|_| (rng.uniform(0.45, 0.55), rng.uniform(0.45, 0.55)))
        .collect();
    let start_map = Map {
        config,
        prototypes: initial,
    };
    let start = start_map.to_model_file(0, "som-start", "uniform in [0.45, 0.55]^2");
    let mut host = Map {
        config,
        prototypes: start
            .weights
            .chunks(2)
            .take(config.units())
            .map(|c| (f64::from(c[0]), f64::from(c[1])))
            .collect(),
    };
    for (t, &x) in samples.iter().enumerate() {
        host.learn(x, t as u32);
    }
    let device = match config.units() {
        100 => learn_on_device::<100>(&start, &samples, config)?,
        30 => learn_on_device::<30>(&start, &samples, config)?,
        n => return Err(format!("no firmware SOM of {n} units in this build")),
    };
    Ok(MapResults {
        quantisation: [
            quantisation_error(&test, &host.prototypes),
            quantisation_error(&test, &device.prototypes),
        ],
        topographic: [
            host.topographic_error(&test),
            device.topographic_error(&test),
        ],
        host,
        device,
        start,
        samples: samples.into_iter().take(4000).collect(),
    })
}

/// `neurocan demo som`.
pub fn demo(ctx: &DemoContext) -> Result<Section, DemoError> {
    let mut s = Section::new("Kohonen self-organising maps (1-D and 2-D)");
    s.paragraph(
        "Gaussian neighbourhood on the lattice, learning rate and width decaying exponentially; \
         prototypes start uniform in [0.45, 0.55]², so the map must unfold. Quantisation \
         error = mean distance of 5000 fresh samples to their best-matching unit; topographic \
         error (Kiviluoto) = fraction of samples whose best and second-best units are not \
         lattice neighbours. Host = f64 training; device = the firmware's `Som<2, N>::learn` \
         from the same model file on the same samples. A 2-D lattice cannot cover a ring \
         without stretching across its hole (units and links in the hole, a large \
         topographic error); the 1-D lattice, whose topology a ring's circumference shares, \
         follows it.",
    );
    let mut rows = Vec::new();
    let mut panels_data = Vec::new();
    for (index, config) in maps(ctx.quick).into_iter().enumerate() {
        let r =
            run_map(config, ctx.seed, 60 + index as u64).map_err(|e| super::failed("som", e))?;
        let name = format!(
            "som-{}x{}-{}",
            config.rows,
            config.cols,
            config.shape.slug()
        );
        let trained = r.host.to_model_file(
            config.steps,
            &name,
            &format!(
                "neurocan demo som: {} x {} on the {}, {} samples, seed {}",
                config.rows,
                config.cols,
                config.shape.name(),
                config.steps,
                ctx.seed
            ),
        );
        let saved: SavedModel = match config.units() {
            100 => save_model(ctx, &name, &trained, Som::<2, 100>::from_model)?.0,
            _ => save_model(ctx, &name, &trained, Som::<2, 30>::from_model)?.0,
        };
        let ideal = square_cell_mean_distance() / (config.units() as f64).sqrt();
        rows.push(vec![
            format!("{} × {}", config.rows, config.cols),
            config.shape.name(),
            config.steps.to_string(),
            format!("{} / {}", num(r.quantisation[0]), num(r.quantisation[1])),
            if matches!(config.shape, Shape::Square) {
                num(ideal)
            } else {
                "".into()
            },
            format!("{} / {}", num(r.topographic[0]), num(r.topographic[1])),
            format!("`{}`, {} B", saved.file, saved.len),
        ]);
        panels_data.push((config, r));
    }
    s.table(
        &[
            "lattice",
            "data",
            "samples",
            "quantisation error host / device",
            "square lattice",
            "topographic error host / device",
            "model file",
        ],
        &rows,
    );
    let links: Vec<_> = panels_data.iter().map(|(_, r)| r.device.links()).collect();
    let nodes: Vec<_> = panels_data
        .iter()
        .map(|(_, r)| r.device.prototypes.clone())
        .collect();
    let panels: Vec<MapPanel<'_>> = panels_data
        .iter()
        .zip(links.iter().zip(&nodes))
        .map(|((config, r), (links, nodes))| MapPanel {
            title: format!(
                "{} x {} on the {} (device)",
                config.rows,
                config.cols,
                config.shape.name()
            ),
            layers: vec![
                MapLayer::Points {
                    label: "samples".into(),
                    points: &r.samples,
                    radius: 1,
                },
                MapLayer::Segments {
                    label: "lattice links".into(),
                    segments: links,
                },
                MapLayer::Points {
                    label: "prototypes".into(),
                    points: nodes,
                    radius: 3,
                },
            ],
        })
        .collect();
    let (path, file) = png(ctx, "som", "maps");
    plot::draw_maps(&path, &panels, 480)?;
    s.figure(
        file,
        "SOM: the device's maps over their data (lattice neighbours joined)",
    );
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The brief's bound: topographic error below 0.05 on the uniform square (a 10 × 10 map
    /// that unfolded without a twist), on host and device; the quantisation error within
    /// 20 % of the square lattice's 0.3826/√N (a SOM's border units sit inside the data,
    /// which costs a few per cent at N = 100).
    #[test]
    fn the_2d_map_unfolds_on_the_square() {
        let r = run_map(maps(true)[0], 1, 60).unwrap();
        let ideal = square_cell_mean_distance() / 10.0;
        for k in 0..2 {
            assert!(r.topographic[k] < 0.05, "{:?}", r.topographic);
            assert!(
                r.quantisation[k] < 1.2 * ideal,
                "{:?} vs {ideal}",
                r.quantisation
            );
        }
    }

    /// A 1-D map on a ring follows it: consecutive units stay close (every lattice link
    /// shorter than the ring's width 0.2, so the chain never cuts across the hole), and the
    /// topographic error is below 0.05.
    #[test]
    fn the_1d_map_follows_the_ring() {
        let r = run_map(maps(true)[2], 1, 62).unwrap();
        for map in [&r.host, &r.device] {
            let longest = map
                .links()
                .iter()
                .map(|&(a, b)| super::super::distance(a, b))
                .fold(0.0, f64::max);
            assert!(longest < 0.2, "longest link {longest}");
        }
        assert!(
            r.topographic.iter().all(|&e| e < 0.05),
            "{:?}",
            r.topographic
        );
    }
}
