//! Radial basis function networks, trained by the robotics summary's recipe: receptive
//! fields first ("based on clustering of the training data"), then the output weights with
//! the centres and widths fixed.
//!
//! 1. **Centres** by k-means (Lloyd's algorithm: assign each sample to its nearest centre,
//!    move each centre to the mean of its samples, until no assignment changes), started by
//!    k-means++ (Arthur & Vassilvitskii 2007), in normalised input units (`[−1, 1]` over the
//!    training range).
//! 2. **Widths** by the P-nearest-neighbour rule of Moody & Darken (1989) with an overlap
//!    factor: `σ_u = r · √( (1/P) Σ_{p ≤ P} ‖c_u − c_(p)‖² )` over the `P = 2` centres
//!    nearest to `c_u`, `r = 2` ([`WIDTH_OVERLAP`]; with `r = 1` neighbouring units overlap
//!    so little that the net interpolates badly between centres: on the Appendix E plant the
//!    simulation fit fell from 92–93 % to 70–82 % when this was measured).
//! 3. **Output weights** `w_0, w_u` by linear least squares on the design matrix
//!    `[1, φ_1(x), …, φ_K(x)]`, with a ridge `λ = 1e-6` in normalised units (Tikhonov) so
//!    that nearly collinear units do not get large weights of opposite sign.
//!
//! [`RbfNet`] is the f64 net; [`RbfNet::to_model_file`] rounds it to f32 once.

use nalgebra::{DMatrix, DVector, SVector};
use neurocan_firmware::nn::{Exact, Mlp, Rbf};
use neurocan_shared::model::{Activation, DecodeError, ModelFile, NetworkKind};

use super::data::Rng;
use super::{failed, identity_file, layer, png, save_model, SavedModel};
use crate::demo::{DemoContext, DemoError};
use crate::reference::{interval, ReferenceMlp, Scaling};
use crate::report::plot::{self, Panel, Series};
use crate::report::{num, Section};
use crate::study::{fit_percent, AppendixE};
use crate::train::{self, Init, LmSettings, Optimizer, TrainOptions};

/// The outcome of [`kmeans`].
#[derive(Clone, Debug, PartialEq)]
pub struct KMeans {
    /// The centres.
    pub centres: Vec<Vec<f64>>,
    /// Lloyd iterations run.
    pub iterations: usize,
    /// The objective `Σ ‖x − m_assigned‖²` after each iteration.
    pub objective: Vec<f64>,
    /// Whether it stopped because no assignment changed.
    pub converged: bool,
}

fn squared(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}

fn nearest(centres: &[Vec<f64>], x: &[f64]) -> (usize, f64) {
    centres
        .iter()
        .enumerate()
        .map(|(j, c)| (j, squared(c, x)))
        .fold(
            (0, f64::INFINITY),
            |best, c| if c.1 < best.1 { c } else { best },
        )
}

/// k-means++ seeding then Lloyd's algorithm, at most `max_iterations` iterations.
pub fn kmeans(points: &[Vec<f64>], k: usize, max_iterations: usize, rng: &mut Rng) -> KMeans {
    let k = k.min(points.len()).max(1);
    let mut centres = vec![points[rng.index(points.len())].clone()];
    while centres.len() < k {
        let d2: Vec<f64> = points.iter().map(|p| nearest(&centres, p).1).collect();
        let total: f64 = d2.iter().sum();
        let mut pick = rng.unit() * total;
        let mut chosen = points.len() - 1;
        for (i, d) in d2.iter().enumerate() {
            if pick < *d {
                chosen = i;
                break;
            }
            pick -= d;
        }
        centres.push(points[chosen].clone());
    }
    let mut assignment = vec![usize::MAX; points.len()];
    let mut objective = Vec::new();
    let mut converged = false;
    let mut iterations = 0;
    while iterations < max_iterations {
        iterations += 1;
        let mut changed = false;
        let mut cost = 0.0;
        for (slot, p) in assignment.iter_mut().zip(points) {
            let (j, d) = nearest(&centres, p);
            cost += d;
            if *slot != j {
                *slot = j;
                changed = true;
            }
        }
        if !changed {
            objective.push(cost);
            converged = true;
            break;
        }
        let dims = points[0].len();
        let mut sums = vec![vec![0.0; dims]; k];
        let mut counts = vec![0usize; k];
        for (&j, p) in assignment.iter().zip(points) {
            counts[j] += 1;
            for (s, v) in sums[j].iter_mut().zip(p) {
                *s += v;
            }
        }
        for ((c, s), n) in centres.iter_mut().zip(sums).zip(counts) {
            // An empty cluster keeps its centre (it cannot happen after k-means++ seeding
            // on distinct points, but the rule must not divide by zero).
            if n > 0 {
                *c = s.iter().map(|v| v / n as f64).collect();
            }
        }
        let cost_after: f64 = assignment
            .iter()
            .zip(points)
            .map(|(&j, p)| squared(&centres[j], p))
            .sum();
        objective.push(cost_after);
    }
    KMeans {
        centres,
        iterations,
        objective,
        converged,
    }
}

/// The overlap factor `r` of the width rule.
pub const WIDTH_OVERLAP: f64 = 2.0;
/// The ridge of the output weights' least squares (normalised units).
pub const RIDGE: f64 = 1e-6;

/// Moody & Darken's width rule: `overlap` times the RMS distance to the `p` nearest other
/// centres.
pub fn widths(centres: &[Vec<f64>], p: usize, overlap: f64) -> Vec<f64> {
    centres
        .iter()
        .enumerate()
        .map(|(u, c)| {
            let mut d: Vec<f64> = centres
                .iter()
                .enumerate()
                .filter(|(v, _)| *v != u)
                .map(|(_, o)| squared(c, o))
                .collect();
            d.sort_by(f64::total_cmp);
            let taken = d.len().min(p).max(1);
            let mean = d.iter().take(taken).sum::<f64>() / taken as f64;
            // One centre alone: a width of 1 normalised unit.
            if mean > 0.0 {
                overlap * mean.sqrt()
            } else {
                1.0
            }
        })
        .collect()
}

/// An RBF net in f64 with one output: `y = D(w_0 + Σ w_u φ_u(N(x)))`.
#[derive(Clone, Debug, PartialEq)]
pub struct RbfNet {
    /// Centres in normalised input units.
    pub centres: Vec<Vec<f64>>,
    /// Widths `σ_u`.
    pub widths: Vec<f64>,
    /// Output weights `w_u`.
    pub weights: Vec<f64>,
    /// Output bias `w_0`.
    pub bias: f64,
    /// Input normalisation.
    pub input_norm: Vec<Scaling>,
    /// Output de-normalisation.
    pub output_denorm: Scaling,
    /// Training envelope per raw input.
    pub envelope: Vec<(f64, f64)>,
}

impl RbfNet {
    /// `φ_u` for normalised inputs.
    pub fn activations(&self, xn: &[f64]) -> Vec<f64> {
        self.centres
            .iter()
            .zip(&self.widths)
            .map(|(c, s)| (-squared(c, xn) / (2.0 * s * s)).exp())
            .collect()
    }

    /// Normalised inputs.
    pub fn normalise(&self, x: &[f64]) -> Vec<f64> {
        x.iter()
            .zip(&self.input_norm)
            .map(|(v, s)| (v - s.offset) * s.scale)
            .collect()
    }

    /// The raw output for raw inputs `x`.
    pub fn predict(&self, x: &[f64]) -> f64 {
        let phi = self.activations(&self.normalise(x));
        let yn = self.bias
            + self
                .weights
                .iter()
                .zip(&phi)
                .map(|(w, p)| w * p)
                .sum::<f64>();
        yn * self.output_denorm.scale + self.output_denorm.offset
    }

    /// Number of units.
    pub fn units(&self) -> usize {
        self.centres.len()
    }

    /// Values the model file stores.
    pub fn parameter_count(&self) -> usize {
        let (k, i) = (self.units(), self.input_norm.len());
        k * i + k + k + 1
    }

    /// The model file (every value rounded to f32 here, once).
    pub fn to_model_file(&self, name: &str, provenance: &str) -> ModelFile {
        let (k, i) = (self.units(), self.input_norm.len());
        let mut weights: Vec<f32> = self.centres.iter().flatten().map(|&c| c as f32).collect();
        weights.extend(self.widths.iter().map(|&s| s as f32));
        weights.extend(self.weights.iter().map(|&w| w as f32));
        weights.push(self.bias as f32);
        ModelFile {
            input_norm: self.input_norm.iter().map(Scaling::to_affine).collect(),
            output_denorm: vec![self.output_denorm.to_affine()],
            envelope: self.envelope.iter().copied().map(interval).collect(),
            ..identity_file(
                NetworkKind::Rbf,
                name,
                provenance,
                vec![
                    layer(i, k, Activation::Gaussian, true),
                    layer(k, 1, Activation::Linear, true),
                ],
                (0.0, 0.0),
                &[],
                weights,
            )
        }
    }
}

/// What [`fit`] did.
#[derive(Clone, Debug, PartialEq)]
pub struct Fit {
    /// The net.
    pub net: RbfNet,
    /// k-means' run.
    pub kmeans: KMeans,
}

/// The de-normalisation `y = y_n · half + mid` that maps `[−1, 1]` onto `[lo, hi]`.
pub fn output_scaling(lo: f64, hi: f64) -> Scaling {
    let half = 0.5 * (hi - lo);
    Scaling {
        offset: 0.5 * (hi + lo),
        scale: if half > 0.0 && half.is_finite() {
            half
        } else {
            1.0
        },
    }
}

/// `(min, max)` of `values`.
pub fn range_of(values: impl Iterator<Item = f64>) -> (f64, f64) {
    values.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
        (lo.min(v), hi.max(v))
    })
}

/// Train an RBF net of `k` units on rows `inputs → target` by the module's recipe.
pub fn fit(inputs: &[Vec<f64>], targets: &[f64], k: usize, rng: &mut Rng) -> Result<Fit, String> {
    if inputs.is_empty() || inputs.len() != targets.len() {
        return Err(format!(
            "{} input rows and {} targets",
            inputs.len(),
            targets.len()
        ));
    }
    let dims = inputs[0].len();
    let envelope: Vec<(f64, f64)> = (0..dims)
        .map(|c| range_of(inputs.iter().map(|r| r[c])))
        .collect();
    let input_norm: Vec<Scaling> = envelope
        .iter()
        .map(|&(lo, hi)| Scaling::to_unit_range(lo, hi))
        .collect();
    let (lo, hi) = range_of(targets.iter().copied());
    let output_denorm = output_scaling(lo, hi);
    let normalised: Vec<Vec<f64>> = inputs
        .iter()
        .map(|x| {
            x.iter()
                .zip(&input_norm)
                .map(|(v, s)| (v - s.offset) * s.scale)
                .collect()
        })
        .collect();
    let km = kmeans(&normalised, k, 200, rng);
    let mut net = RbfNet {
        widths: widths(&km.centres, 2, WIDTH_OVERLAP),
        centres: km.centres.clone(),
        weights: Vec::new(),
        bias: 0.0,
        input_norm,
        output_denorm,
        envelope,
    };
    let units = net.units();
    let design = DMatrix::from_fn(normalised.len(), units + 1, |r, c| {
        if c == units {
            1.0
        } else {
            let (centre, s) = (&net.centres[c], net.widths[c]);
            (-squared(centre, &normalised[r]) / (2.0 * s * s)).exp()
        }
    });
    let t = DVector::from_iterator(
        targets.len(),
        targets
            .iter()
            .map(|y| (y - output_denorm.offset) / output_denorm.scale),
    );
    let gram = design.transpose() * &design + DMatrix::identity(units + 1, units + 1) * RIDGE;
    let w = gram
        .cholesky()
        .ok_or("least squares: the normal equations are not positive definite")?
        .solve(&(design.transpose() * t));
    net.weights = w.iter().take(units).copied().collect();
    net.bias = w[units];
    Ok(Fit { net, kmeans: km })
}

/// `sqrt(mean((a − b)²))`.
pub fn rmse(a: &[f64], b: &[f64]) -> f64 {
    (a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum::<f64>() / a.len().max(1) as f64).sqrt()
}

/// The 1-D target of the first part: `sin(3x) exp(−x²/4)` on `[−3, 3]`.
pub fn target(x: f64) -> f64 {
    (3.0 * x).sin() * (-x * x / 4.0).exp()
}

/// One model of the Appendix E comparison.
#[derive(Clone, Debug, PartialEq)]
pub struct PlantModel {
    /// Its name in the table.
    pub name: String,
    /// Values in the model file.
    pub parameters: usize,
    /// Multiply-adds and exponentials (or tanh) per inference.
    pub operations: (usize, usize),
    /// One-step RMSE of `q̇` on the held-out input.
    pub test_rmse: f64,
    /// Simulation-model fit (%) on the held-out input.
    pub simulation_fit: f64,
    /// Largest `|firmware f32 − host f64|` of `q̇` on the held-out samples.
    pub firmware_deviation: f64,
    /// The model file.
    pub file: ModelFile,
}

/// The demo's settings.
#[derive(Clone, Debug, PartialEq)]
pub struct Config {
    /// Noisy samples of the 1-D target.
    pub samples: usize,
    /// Their noise.
    pub noise: f64,
    /// Units of the 1-D net.
    pub units: usize,
    /// Units of the Appendix E RBF nets.
    pub plant_units: [usize; 2],
    /// LM epochs of the Appendix E MLP (study 1's setting).
    pub mlp_epochs: usize,
}

impl Config {
    /// Quick or full (the same: the nets are small).
    pub fn new(_quick: bool) -> Self {
        Self {
            samples: 200,
            noise: 0.05,
            units: 12,
            plant_units: [5, 20],
            mlp_epochs: 200,
        }
    }
}

/// Everything the demo measures.
#[derive(Clone, Debug, PartialEq)]
pub struct Results {
    /// The 1-D net.
    pub curve: Fit,
    /// The noisy samples.
    pub samples: Vec<(f64, f64)>,
    /// RMSE against the noise-free target on a 1001-point grid.
    pub curve_rmse: f64,
    /// RMSE on the training samples.
    pub train_rmse: f64,
    /// The Appendix E models: the MLP first, then the RBF nets.
    pub plant: Vec<PlantModel>,
    /// The linear baseline on Appendix E: test RMSE and simulation fit.
    pub linear: (f64, f64),
}

/// The Appendix E MLP: study 1's 2-5-1 tanh net without output bias, LM from input-scaled
/// weights (seed 100, the study's first).
pub fn appendix_e_mlp(data: &AppendixE, epochs: usize) -> Result<ReferenceMlp, String> {
    let mut net = ReferenceMlp::zeros(2, 5, 1, Activation::Tanh, false);
    let options = TrainOptions {
        optimizer: Optimizer::LevenbergMarquardt(LmSettings::default()),
        init: Init::InputScaled,
        max_epochs: epochs,
        max_validation_fails: usize::MAX,
        seed: 100,
        ..TrainOptions::default()
    };
    train::train(&mut net, &data.train, Some(&data.valid), &options).map_err(|e| e.to_string())?;
    Ok(net)
}

/// The Appendix E RBF of `k` units.
pub fn appendix_e_rbf(data: &AppendixE, k: usize, seed: u64) -> Result<RbfNet, String> {
    let inputs: Vec<Vec<f64>> = data
        .train
        .inputs
        .row_iter()
        .map(|r| r.iter().copied().collect())
        .collect();
    let targets: Vec<f64> = data.train.targets.iter().copied().collect();
    Ok(fit(&inputs, &targets, k, &mut Rng::new(seed, 31))?.net)
}

/// Accuracy of a plant model `rate(u, q)` and its f32 twin on the held-out input.
fn plant_accuracy(
    data: &AppendixE,
    host: impl Fn(f64, f64) -> f64,
    device: impl Fn(f64, f64) -> f64,
) -> (f64, f64, f64) {
    let pairs: Vec<(f64, f64)> = data
        .test_input
        .iter()
        .copied()
        .zip(data.test_q.iter().copied())
        .collect();
    let predicted: Vec<f64> = pairs.iter().map(|&(u, q)| host(u, q)).collect();
    let deviation = pairs
        .iter()
        .zip(&predicted)
        .map(|(&(u, q), y)| (device(u, q) - y).abs())
        .fold(0.0, f64::max);
    let simulated = data.simulate(&host);
    (
        rmse(&predicted, &data.test_rate),
        fit_percent(&data.test_q, &simulated),
        deviation,
    )
}

fn built<T, E: std::fmt::Display>(
    file: &ModelFile,
    build: impl FnOnce(&neurocan_shared::model::ModelView<'_>) -> Result<T, E>,
) -> Result<T, String> {
    let bytes = file.to_bytes().map_err(|e| e.to_string())?;
    let view = neurocan_shared::model::decode(&bytes).map_err(|e| e.to_string())?;
    build(&view).map_err(|e| e.to_string())
}

/// The best linear model `q̇ = a u + b q + c` (least squares on the training samples): test
/// RMSE of `q̇` and simulation fit, the baseline a nonlinear model must beat.
pub fn linear_baseline(data: &AppendixE) -> (f64, f64) {
    let n = data.train.len();
    let a = DMatrix::from_fn(n, 3, |r, c| {
        if c == 2 {
            1.0
        } else {
            data.train.inputs[(r, c)]
        }
    });
    let t = DVector::from_iterator(n, data.train.targets.iter().copied());
    let w = a
        .svd(true, true)
        .solve(&t, 1e-12)
        .unwrap_or_else(|_| DVector::zeros(3));
    let rate = |u: f64, q: f64| w[0] * u + w[1] * q + w[2];
    let (test_rmse, fit, _) = plant_accuracy(data, rate, rate);
    (test_rmse, fit)
}

/// The MLP and the RBF nets on the Appendix E plant.
pub fn plant_comparison(config: &Config, seed: u64) -> Result<Vec<PlantModel>, String> {
    let data = AppendixE::new();
    let mlp = appendix_e_mlp(&data, config.mlp_epochs)?;
    let mlp_file = mlp.to_model_file(
        "appendix-e-mlp-2-5-1",
        "neurocan demo rbf: study 1's 2-5-1 tanh MLP, no output bias, LM 200 epochs, seed 100",
    );
    let fw = built(&mlp_file, Mlp::<2, 5, 1>::from_model)?;
    let (test_rmse, simulation_fit, firmware_deviation) = plant_accuracy(
        &data,
        |u, q| mlp.predict(&[u, q])[0],
        |u, q| {
            let y = fw.forward_with::<Exact>(&SVector::from([u as f32, q as f32]));
            f64::from(y.output.x)
        },
    );
    let mut models = vec![PlantModel {
        name: "MLP 2-5-1 (LM)".into(),
        parameters: mlp.parameter_count(),
        operations: (Mlp::<2, 5, 1>::MULTIPLY_ADDS, 5),
        test_rmse,
        simulation_fit,
        firmware_deviation,
        file: mlp_file,
    }];
    for k in config.plant_units {
        let net = appendix_e_rbf(&data, k, seed)?;
        let file = net.to_model_file(
            &format!("appendix-e-rbf-2-{k}-1"),
            &format!(
                "neurocan demo rbf: {k} units, k-means++ and Lloyd (seed {seed}), widths by \
                 Moody-Darken P = 2, least-squares output weights"
            ),
        );
        let device: Box<dyn Fn(f64, f64) -> f64> = match k {
            5 => {
                let fw = built(&file, Rbf::<2, 5, 1>::from_model)?;
                Box::new(move |u, q| {
                    let x = SVector::from([u as f32, q as f32]);
                    f64::from(fw.forward_with::<Exact>(&x).output.x)
                })
            }
            20 => {
                let fw = built(&file, Rbf::<2, 20, 1>::from_model)?;
                Box::new(move |u, q| {
                    let x = SVector::from([u as f32, q as f32]);
                    f64::from(fw.forward_with::<Exact>(&x).output.x)
                })
            }
            other => return Err(format!("no firmware RBF of {other} units in this build")),
        };
        let (test_rmse, simulation_fit, firmware_deviation) =
            plant_accuracy(&data, |u, q| net.predict(&[u, q]), device);
        models.push(PlantModel {
            name: format!("RBF 2-{k}-1 (k-means, LS)"),
            parameters: net.parameter_count(),
            operations: (k * 2 + k, k),
            test_rmse,
            simulation_fit,
            firmware_deviation,
            file,
        });
    }
    Ok(models)
}

/// Run the experiment (no files).
pub fn run(config: &Config, seed: u64) -> Result<Results, DemoError> {
    let mut rng = Rng::new(seed, 30);
    let samples: Vec<(f64, f64)> = (0..config.samples)
        .map(|_| {
            let x = rng.uniform(-3.0, 3.0);
            (x, target(x) + config.noise * rng.normal())
        })
        .collect();
    let inputs: Vec<Vec<f64>> = samples.iter().map(|(x, _)| vec![*x]).collect();
    let targets: Vec<f64> = samples.iter().map(|(_, y)| *y).collect();
    let curve = fit(&inputs, &targets, config.units, &mut rng).map_err(|e| failed("rbf fit", e))?;
    let grid: Vec<f64> = (0..=1000)
        .map(|i| -3.0 + 6.0 * f64::from(i) / 1000.0)
        .collect();
    let on_grid: Vec<f64> = grid.iter().map(|&x| curve.net.predict(&[x])).collect();
    let truth: Vec<f64> = grid.iter().map(|&x| target(x)).collect();
    let fitted: Vec<f64> = inputs.iter().map(|x| curve.net.predict(x)).collect();
    Ok(Results {
        curve_rmse: rmse(&on_grid, &truth),
        train_rmse: rmse(&fitted, &targets),
        samples,
        curve,
        plant: plant_comparison(config, seed).map_err(|e| failed("Appendix E", e))?,
        linear: linear_baseline(&AppendixE::new()),
    })
}

/// Build the firmware type of an Appendix E model file (the sizes this demo uses).
fn build_plant_model(view: &neurocan_shared::model::ModelView<'_>) -> Result<(), DecodeError> {
    let units = view.header.layers.first().map_or(0, |l| l.outputs);
    match (view.header.kind, units) {
        (NetworkKind::Mlp, _) => Mlp::<2, 5, 1>::from_model(view)
            .map(drop)
            .map_err(DecodeError::from),
        (_, 5) => Rbf::<2, 5, 1>::from_model(view).map(drop),
        _ => Rbf::<2, 20, 1>::from_model(view).map(drop),
    }
}

/// Lines of `target/qemu/report.txt` about the Appendix E nets, if `cargo xtask qemu` ran.
fn qemu_lines() -> Vec<String> {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../target/qemu/report.txt");
    std::fs::read_to_string(path)
        .map(|text| {
            text.lines()
                .filter(|l| l.contains("<2,5,1>") || l.contains("<2,20,1>"))
                .map(str::to_owned)
                .collect()
        })
        .unwrap_or_default()
}

/// `neurocan demo rbf`.
pub fn demo(ctx: &DemoContext) -> Result<Section, DemoError> {
    let config = Config::new(ctx.quick);
    let r = run(&config, ctx.seed)?;
    let mut s = Section::new("RBF network (k-means centres, Moody–Darken widths, least squares)");
    s.paragraph(format!(
        "Function approximation: {} samples of sin(3x)·exp(−x²/4) on [−3, 3] with noise σ = {}, \
         {} Gaussian units. k-means++ and Lloyd's algorithm {} after {} iterations \
         (objective {} → {}); widths by Moody and Darken's rule with overlap 2 (twice the RMS distance to the 2 nearest \
         centres); output weights by least squares. RMSE on the training samples {}, against \
         the noise-free function on a 1001-point grid {}.",
        config.samples,
        config.noise,
        config.units,
        if r.curve.kmeans.converged {
            "converged"
        } else {
            "stopped"
        },
        r.curve.kmeans.iterations,
        num(*r.curve.kmeans.objective.first().unwrap_or(&f64::NAN)),
        num(*r.curve.kmeans.objective.last().unwrap_or(&f64::NAN)),
        num(r.train_rmse),
        num(r.curve_rmse),
    ));
    let mut saved: Vec<SavedModel> = Vec::new();
    for m in &r.plant {
        let name = format!("rbf-{}", m.file.name);
        let (file, ()) = save_model(ctx, &name, &m.file, build_plant_model)?;
        saved.push(file);
    }
    s.paragraph(
        "Appendix E plant q̇ = 5u − q − π(atan 2q − atan q/2), learnt as q̇ = n(u, q) from study \
         1's 501 training samples (thesis torque); test on the held-out multisine: one-step \
         RMSE of q̇ and the simulation model's fit (q̇ integrated by RK4, as in `neurocan \
         study`). The MLP is study 1's net (2-5-1 tanh, no output bias, Levenberg–Marquardt, \
         200 epochs, input-scaled start).",
    );
    let mut rows: Vec<Vec<String>> = r
        .plant
        .iter()
        .zip(&saved)
        .map(|(m, f)| {
            vec![
                m.name.clone(),
                m.parameters.to_string(),
                format!("{} + {} exp/tanh", m.operations.0, m.operations.1),
                num(m.test_rmse),
                num(m.simulation_fit),
                num(m.firmware_deviation),
                format!("`{}`, {} B", f.file, f.len),
            ]
        })
        .collect();
    rows.push(vec![
        "linear q̇ = a u + b q + c (least squares)".into(),
        "3".into(),
        "2".into(),
        num(r.linear.0),
        num(r.linear.1),
        "".into(),
        "".into(),
    ]);
    s.table(
        &[
            "model",
            "weights",
            "multiply-adds per inference",
            "test RMSE q̇",
            "simulation fit (%)",
            "max |f32 − f64|",
            "model file",
        ],
        &rows,
    );
    let lines = qemu_lines();
    if lines.is_empty() {
        s.paragraph(
            "Instructions per inference on the Cortex-M4: `cargo xtask qemu` measures them \
             (`target/qemu/report.txt`, section `family`).",
        );
    } else {
        s.paragraph(format!(
            "Instructions per inference on the Cortex-M4, from the last `cargo xtask qemu` \
             (`target/qemu/report.txt`):\n\n```text\n{}\n```",
            lines.join("\n")
        ));
    }
    let xs: Vec<f64> = r.samples.iter().map(|p| p.0).collect();
    let ys: Vec<f64> = r.samples.iter().map(|p| p.1).collect();
    let mut order: Vec<usize> = (0..xs.len()).collect();
    order.sort_by(|&a, &b| xs[a].total_cmp(&xs[b]));
    let (sx, sy): (Vec<f64>, Vec<f64>) = order.iter().map(|&i| (xs[i], ys[i])).unzip();
    let grid: Vec<f64> = (0..=600).map(|i| -3.0 + 0.01 * f64::from(i)).collect();
    let fit_line: Vec<f64> = grid.iter().map(|&x| r.curve.net.predict(&[x])).collect();
    let truth: Vec<f64> = grid.iter().map(|&x| target(x)).collect();
    let data = AppendixE::new();
    let t: Vec<f64> = (0..data.test_q.len()).map(|k| k as f64 * 0.01).collect();
    let mlp = ReferenceMlp::from_model_file(&r.plant[0].file).map_err(|e| failed("MLP", e))?;
    let mlp_sim = data.simulate(|u, q| mlp.predict(&[u, q])[0]);
    let (path, file) = png(ctx, "rbf", "fits");
    let mut sims: Vec<(String, Vec<f64>)> = vec![("MLP 2-5-1".into(), mlp_sim)];
    for k in config.plant_units {
        let net = appendix_e_rbf(&data, k, ctx.seed).map_err(|e| failed("RBF", e))?;
        sims.push((
            format!("RBF 2-{k}-1"),
            data.simulate(|u, q| net.predict(&[u, q])),
        ));
    }
    let mut plant_series = vec![Series::solid("plant", &t, &data.test_q)];
    for (name, q) in &sims {
        plant_series.push(Series::dashed(name.clone(), &t, q));
    }
    plot::draw(
        &path,
        &[
            Panel {
                title: format!("{} Gaussian units on noisy samples", config.units),
                x_label: "x".into(),
                y_label: "y".into(),
                log_y: false,
                series: vec![
                    Series::solid("sin(3x) exp(-x^2/4)", &grid, &truth),
                    Series::dashed("RBF", &grid, &fit_line),
                    Series::dashed("samples (joined)", &sx, &sy),
                ],
            },
            Panel {
                title: "Appendix E plant, held-out multisine: simulation models".into(),
                x_label: "t (s)".into(),
                y_label: "q".into(),
                log_y: false,
                series: plant_series,
            },
        ],
        900,
        360,
    )?;
    s.figure(
        file,
        "RBF: the 1-D fit, and the Appendix E simulation models against the plant",
    );
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Lloyd's algorithm never increases its objective and stops when assignments settle
    /// (Lloyd 1982); on three well-separated blobs it finds their means.
    #[test]
    fn kmeans_descends_and_finds_separated_clusters() {
        let mut rng = Rng::new(5, 1);
        let means = [(-5.0, 0.0), (0.0, 5.0), (5.0, 0.0)];
        let points: Vec<Vec<f64>> = (0..300)
            .map(|i| {
                let (mx, my) = means[i % 3];
                vec![mx + 0.3 * rng.normal(), my + 0.3 * rng.normal()]
            })
            .collect();
        let km = kmeans(&points, 3, 100, &mut rng);
        assert!(km.converged);
        assert!(km.objective.windows(2).all(|w| w[1] <= w[0] + 1e-9));
        for (mx, my) in means {
            let (_, d) = nearest(&km.centres, &[mx, my]);
            // Standard error of a 100-point mean of N(0, 0.3²) per axis is 0.03.
            assert!(d.sqrt() < 0.15, "mean ({mx}, {my}) missed by {}", d.sqrt());
        }
    }

    #[test]
    fn widths_are_the_rms_distance_to_two_neighbours() {
        let centres = vec![vec![0.0], vec![1.0], vec![3.0]];
        let w = widths(&centres, 2, 1.0);
        assert!((w[0] - ((1.0 + 9.0) / 2.0f64).sqrt()).abs() < 1e-12);
        assert!((w[1] - ((1.0 + 4.0) / 2.0f64).sqrt()).abs() < 1e-12);
        assert_eq!(
            widths(&centres, 2, 2.0)[2],
            2.0 * ((4.0 + 9.0) / 2.0f64).sqrt()
        );
    }

    /// The fit's error against the true function must be below the noise it was fitted to
    /// (σ = 0.05): least squares on 200 samples with 13 free weights averages the noise
    /// down by about sqrt(13/200), so an error near σ would mean the units cannot represent
    /// the function. The training residual must be near σ·sqrt(1 − 13/200) (not overfitted).
    #[test]
    fn the_curve_fit_is_below_the_noise_level() {
        let r = run(&Config::new(true), 1).unwrap();
        assert!(r.curve_rmse < 0.05, "{}", r.curve_rmse);
        assert!(
            r.train_rmse > 0.8 * 0.05 && r.train_rmse < 1.2 * 0.05,
            "{}",
            r.train_rmse
        );
    }

    /// On the Appendix E plant every nonlinear model must beat the best linear model
    /// `q̇ = a u + b q + c` on the held-out input, in one-step RMSE and in simulation fit (a
    /// model that does not has learnt nothing of the atan terms), and the firmware's f32
    /// output must stay within 1e-4 of the f64 net's on every test sample (|q̇| reaches
    /// about 5, so 1e-4 is some 200 f32 roundings).
    #[test]
    fn appendix_e_models_beat_the_linear_model_and_run_on_the_firmware() {
        let models = plant_comparison(&Config::new(true), 1).unwrap();
        let (linear_rmse, linear_fit) = linear_baseline(&AppendixE::new());
        assert_eq!(models.len(), 3);
        for m in &models {
            assert!(
                m.test_rmse < linear_rmse,
                "{}: {} vs {linear_rmse}",
                m.name,
                m.test_rmse
            );
            assert!(
                m.simulation_fit > linear_fit,
                "{}: fit {}",
                m.name,
                m.simulation_fit
            );
            assert!(
                m.firmware_deviation < 1e-4,
                "{}: {}",
                m.name,
                m.firmware_deviation
            );
            assert_eq!(m.file.weights.len(), m.parameters, "{}", m.name);
        }
    }
}
