//! Winner-take-all competitive learning on a 2-D distribution, in f64 on the host and in
//! f32 on the device (`neurocan_firmware::nn::Competitive<2, 16>`), from the same model
//! file: prototypes started on random samples, the winner (nearest prototype, the lecture's
//! method 2) moved by `η(t) (x − w)`, `η` decaying exponentially from 0.5 to 0.005.
//!
//! The figure of merit is the quantisation error, the mean distance of a sample to its
//! winner. No quantiser of `K` points does much better on the uniform unit square than the
//! square lattice, whose error is `0.3826 / √K` ([`super::square_cell_mean_distance`]); the
//! hexagonal lattice, optimal in the plane (Fejes Tóth), is 1.5 % lower.

use nalgebra::SVector;
use neurocan_firmware::nn::Competitive;
use neurocan_shared::model::kinds::{CompetitiveParams, Decay};
use neurocan_shared::model::{Activation, ModelFile, NetworkKind};

use super::data::{Rng, Shape};
use super::{
    decay, identity_file, layer, png, quantisation_error, save_model, square_cell_mean_distance,
};
use crate::demo::{DemoContext, DemoError};
use crate::report::plot::{self, Layer as MapLayer, MapPanel};
use crate::report::{num, Section};

/// Units.
pub const UNITS: usize = 16;

/// The demo's settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Config {
    /// Learning rate schedule.
    pub rate: Decay,
    /// Training samples (the schedule's length).
    pub steps: u32,
    /// Test samples for the error.
    pub test: usize,
}

impl Config {
    /// Quick or full.
    pub fn new(quick: bool) -> Self {
        Self {
            rate: Decay {
                initial: 0.5,
                final_value: 0.005,
            },
            steps: if quick { 10_000 } else { 40_000 },
            test: 5000,
        }
    }
}

/// The f64 rule: each sample moves its nearest prototype.
pub fn train(prototypes: &mut [(f64, f64)], samples: &[(f64, f64)], config: &Config) {
    for (t, &x) in samples.iter().enumerate() {
        let winner = nearest(prototypes, x);
        let eta = decay(config.rate, config.steps, t as u32);
        let w = &mut prototypes[winner];
        w.0 += eta * (x.0 - w.0);
        w.1 += eta * (x.1 - w.1);
    }
}

/// The index of the prototype nearest to `x` (the first of equals).
pub fn nearest(prototypes: &[(f64, f64)], x: (f64, f64)) -> usize {
    let mut best = (0, f64::INFINITY);
    for (j, w) in prototypes.iter().enumerate() {
        let d = (w.0 - x.0).powi(2) + (w.1 - x.1).powi(2);
        if d < best.1 {
            best = (j, d);
        }
    }
    best.0
}

/// The model file of a competitive layer with `prototypes` at step `step` of the schedule.
pub fn to_model_file(
    prototypes: &[(f64, f64)],
    config: &Config,
    step: u32,
    name: &str,
    provenance: &str,
) -> ModelFile {
    let params = CompetitiveParams {
        learning_rate: config.rate,
        steps: config.steps,
        step,
    };
    identity_file(
        NetworkKind::Competitive,
        name,
        provenance,
        vec![layer(2, prototypes.len(), Activation::Linear, false)],
        (-10.0, 10.0),
        &params.to_params(),
        prototypes
            .iter()
            .flat_map(|&(x, y)| [x as f32, y as f32])
            .collect(),
    )
}

/// Everything the demo measures.
#[derive(Clone, Debug, PartialEq)]
pub struct Results {
    /// Training samples.
    pub samples: Vec<(f64, f64)>,
    /// Initial prototypes (random samples).
    pub initial: Vec<(f64, f64)>,
    /// After f64 training.
    pub host: Vec<(f64, f64)>,
    /// After learning on the device (f32).
    pub device: Vec<(f64, f64)>,
    /// Quantisation errors on fresh test samples: initial, host, device.
    pub errors: [f64; 3],
    /// Units that win no test sample, host and device.
    pub dead: [usize; 2],
}

fn dead_units(prototypes: &[(f64, f64)], test: &[(f64, f64)]) -> usize {
    let mut wins = vec![0usize; prototypes.len()];
    for &x in test {
        wins[nearest(prototypes, x)] += 1;
    }
    wins.iter().filter(|&&w| w == 0).count()
}

/// Run on the uniform square (no files); `initial_file` builds the device's start.
pub fn run(config: &Config, seed: u64) -> Result<(Results, ModelFile), String> {
    let mut rng = Rng::new(seed, 50);
    let shape = Shape::Square;
    let samples = shape.samples(&mut rng, config.steps as usize);
    let test = shape.samples(&mut rng, config.test);
    let initial: Vec<(f64, f64)> = (0..UNITS)
        .map(|_| samples[rng.index(samples.len())])
        .collect();
    let start = to_model_file(&initial, config, 0, "competitive-start", "random samples");
    let rounded: Vec<(f64, f64)> = start
        .weights
        .chunks(2)
        .map(|c| (f64::from(c[0]), f64::from(c[1])))
        .collect();
    let mut host = rounded.clone();
    train(&mut host, &samples, config);
    let bytes = start.to_bytes().map_err(|e| e.to_string())?;
    let view = neurocan_shared::model::decode(&bytes).map_err(|e| e.to_string())?;
    let mut layer = Competitive::<2, UNITS>::from_model(&view).map_err(|e| e.to_string())?;
    for &(x, y) in &samples {
        layer.learn(&SVector::from([x as f32, y as f32]));
    }
    let device: Vec<(f64, f64)> = layer
        .prototypes()
        .iter()
        .map(|p| (f64::from(p.x), f64::from(p.y)))
        .collect();
    let errors = [
        quantisation_error(&test, &rounded),
        quantisation_error(&test, &host),
        quantisation_error(&test, &device),
    ];
    let dead = [dead_units(&host, &test), dead_units(&device, &test)];
    Ok((
        Results {
            samples,
            initial: rounded,
            host,
            device,
            errors,
            dead,
        },
        start,
    ))
}

/// `neurocan demo competitive`.
pub fn demo(ctx: &DemoContext) -> Result<Section, DemoError> {
    let config = Config::new(ctx.quick);
    let (r, start) = run(&config, ctx.seed).map_err(|e| super::failed("competitive", e))?;
    let trained = to_model_file(
        &r.host,
        &config,
        config.steps,
        "competitive-16",
        &format!(
            "neurocan demo competitive: winner-take-all, {} samples of the uniform square, \
             rate 0.5 -> 0.005, seed {}",
            config.steps, ctx.seed
        ),
    );
    let (saved, _) = save_model(ctx, "competitive", &trained, |v| {
        Competitive::<2, UNITS>::from_model(v)
    })?;
    let (saved_start, _) = save_model(ctx, "competitive-start", &start, |v| {
        Competitive::<2, UNITS>::from_model(v)
    })?;
    let ideal = square_cell_mean_distance() / (UNITS as f64).sqrt();
    let mut s = Section::new("Competitive learning (winner-take-all)");
    s.paragraph(format!(
        "{UNITS} prototypes started on random samples of the uniform unit square; each of {} \
         samples moves its winner (nearest prototype) by η(t)(x − w), η from {} to {} \
         (exponential). Quantisation error = mean distance of {} fresh samples to their \
         winner; the square-lattice quantiser of {UNITS} cells has {}.",
        config.steps,
        config.rate.initial,
        config.rate.final_value,
        config.test,
        num(ideal)
    ));
    s.table(
        &[
            "prototypes",
            "quantisation error",
            "/ square lattice",
            "units never winning",
        ],
        &[
            vec![
                "initial (random samples)".to_string(),
                num(r.errors[0]),
                num(r.errors[0] / ideal),
                "".into(),
            ],
            vec![
                "host, f64".to_string(),
                num(r.errors[1]),
                num(r.errors[1] / ideal),
                r.dead[0].to_string(),
            ],
            vec![
                "firmware `Competitive<2,16>::learn`, f32".to_string(),
                num(r.errors[2]),
                num(r.errors[2] / ideal),
                r.dead[1].to_string(),
            ],
        ],
    );
    s.paragraph(format!(
        "Model files: `{}` (trained, {} bytes, CRC {:#010x}) and `{}` (the device's start, {} \
         bytes).",
        saved.file, saved.len, saved.crc, saved_start.file, saved_start.len
    ));
    let data: Vec<(f64, f64)> = r.samples.iter().take(3000).copied().collect();
    let (path, file) = png(ctx, "competitive", "prototypes");
    plot::draw_maps(
        &path,
        &[MapPanel {
            title: "uniform square: prototypes".into(),
            layers: vec![
                MapLayer::Points {
                    label: "samples".into(),
                    points: &data,
                    radius: 1,
                },
                MapLayer::Points {
                    label: "initial".into(),
                    points: &r.initial,
                    radius: 4,
                },
                MapLayer::Points {
                    label: "host f64".into(),
                    points: &r.host,
                    radius: 5,
                },
                MapLayer::Points {
                    label: "device f32".into(),
                    points: &r.device,
                    radius: 3,
                },
            ],
        }],
        560,
    )?;
    s.figure(
        file,
        "Competitive learning: prototypes before and after, host and device",
    );
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Against the square lattice's 0.3826/√K (the module doc): within 15 % for the host
    /// and the device, every unit winning something (prototypes started on samples cannot
    /// die on a connected support), and far better than the random start.
    #[test]
    fn competitive_learning_approaches_the_lattice_quantiser() {
        let config = Config::new(true);
        let (r, _) = run(&config, 1).unwrap();
        let ideal = square_cell_mean_distance() / (UNITS as f64).sqrt();
        for e in &r.errors[1..] {
            assert!(*e < 1.15 * ideal, "{e} vs {ideal}");
        }
        assert!(r.errors[0] > r.errors[1]);
        assert_eq!(r.dead, [0, 0]);
    }
}
