//! Back-propagation with momentum, the lecture's rule `Δw(n) = η δ x + α Δw(n − 1)`, shown on
//! its two examples: XOR with a 2-2-1 sigmoid net, and approximating a function with a
//! 1-10-1 tanh net. It is `crate::train`'s batch rule (`Optimizer::Momentum`); the demo runs
//! it beside plain steepest descent at the same η (the same rule with `α = 0`) and, for the
//! function, Levenberg–Marquardt.
//!
//! The losses are `crate::train`'s: mean squared error in normalised output units.

use nalgebra::DMatrix;
use neurocan_firmware::nn::{Exact, Mlp};
use neurocan_shared::model::Activation;

use super::{png, save_model};
use crate::demo::{DemoContext, DemoError};
use crate::reference::ReferenceMlp;
use crate::report::plot::{self, Panel, Series};
use crate::report::{num, Section};
use crate::train::{self, Init, LmSettings, Optimizer, Samples, TrainOptions, TrainReport};

/// The demo's settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Config {
    /// Epochs of the first-order rules.
    pub epochs: usize,
    /// Learning rate `η` of both first-order rules on XOR.
    pub learning_rate: f64,
    /// The same on the sine (smaller: 41 samples of a 31-weight net diverge at XOR's rate).
    pub sine_learning_rate: f64,
    /// Momentum `α`.
    pub momentum: f64,
    /// Seeded restarts (the best is kept; XOR has local minima).
    pub restarts: usize,
    /// The goal loss that counts as learnt.
    pub goal: f64,
}

impl Config {
    /// Quick or full.
    pub fn new(quick: bool) -> Self {
        Self {
            epochs: if quick { 3000 } else { 10_000 },
            learning_rate: 0.5,
            sine_learning_rate: 0.05,
            momentum: 0.9,
            restarts: 3,
            goal: 1e-3,
        }
    }
}

/// XOR on `{0, 1}²`.
pub fn xor_samples() -> Samples {
    Samples {
        inputs: DMatrix::from_row_slice(4, 2, &[0.0, 0.0, 0.0, 1.0, 1.0, 0.0, 1.0, 1.0]),
        targets: DMatrix::from_row_slice(4, 1, &[0.0, 1.0, 1.0, 0.0]),
    }
}

/// `sin(x)` on 41 points of `[−π, π]`.
pub fn sine_samples() -> Samples {
    let x: Vec<f64> = (0..41)
        .map(|i| -std::f64::consts::PI + std::f64::consts::TAU * f64::from(i) / 40.0)
        .collect();
    Samples {
        inputs: DMatrix::from_column_slice(x.len(), 1, &x),
        targets: DMatrix::from_iterator(x.len(), 1, x.iter().map(|v| v.sin())),
    }
}

/// One training run and its net.
#[derive(Clone, Debug)]
pub struct Run {
    /// The rule's name.
    pub rule: String,
    /// The trained net.
    pub net: ReferenceMlp,
    /// The report (losses per epoch).
    pub report: TrainReport,
}

impl Run {
    /// First epoch whose training loss is at most `goal`.
    pub fn epochs_to(&self, goal: f64) -> Option<usize> {
        self.report
            .best()
            .history
            .iter()
            .find(|r| r.train_loss <= goal)
            .map(|r| r.epoch)
    }
}

fn fit(
    samples: &Samples,
    hidden: usize,
    activation: Activation,
    optimizer: Optimizer,
    epochs: usize,
    config: &Config,
) -> Result<Run, String> {
    let mut net = ReferenceMlp::zeros(samples.inputs.ncols(), hidden, 1, activation, true);
    let options = TrainOptions {
        optimizer,
        init: Init::NguyenWidrow,
        max_epochs: epochs,
        goal: 0.0,
        max_validation_fails: usize::MAX,
        restarts: config.restarts,
        seed: 7,
        ..TrainOptions::default()
    };
    let report = train::train(&mut net, samples, None, &options).map_err(|e| e.to_string())?;
    Ok(Run {
        rule: optimizer.name().to_owned(),
        net,
        report,
    })
}

/// XOR (2-2-1 sigmoid) and sin (1-10-1 tanh), each with momentum and with steepest descent;
/// sin also with Levenberg–Marquardt.
pub fn run(config: &Config) -> Result<(Vec<Run>, Vec<Run>), String> {
    // The lecture's rule and the same without momentum, at learning rate `eta`.
    let rules = |eta: f64| {
        (
            Optimizer::Momentum {
                learning_rate: eta,
                momentum: config.momentum,
            },
            Optimizer::SteepestDescent { learning_rate: eta },
        )
    };
    let (momentum, plain) = rules(config.learning_rate);
    let (sine_momentum, sine_plain) = rules(config.sine_learning_rate);
    let xor = xor_samples();
    let sine = sine_samples();
    let xor_runs = vec![
        fit(
            &xor,
            2,
            Activation::Sigmoid,
            momentum,
            config.epochs,
            config,
        )?,
        fit(&xor, 2, Activation::Sigmoid, plain, config.epochs, config)?,
    ];
    let sine_runs = vec![
        fit(
            &sine,
            10,
            Activation::Tanh,
            sine_momentum,
            config.epochs,
            config,
        )?,
        fit(
            &sine,
            10,
            Activation::Tanh,
            sine_plain,
            config.epochs,
            config,
        )?,
        fit(
            &sine,
            10,
            Activation::Tanh,
            Optimizer::LevenbergMarquardt(LmSettings::default()),
            200,
            config,
        )?,
    ];
    Ok((xor_runs, sine_runs))
}

/// RMSE of a net against `sin` on a 401-point grid of `[−π, π]`.
pub fn sine_rmse(net: &ReferenceMlp) -> f64 {
    let n = 401;
    let sum: f64 = (0..n)
        .map(|i| {
            let x = -std::f64::consts::PI + std::f64::consts::TAU * f64::from(i) / f64::from(n - 1);
            (net.predict(&[x])[0] - x.sin()).powi(2)
        })
        .sum();
    (sum / f64::from(n)).sqrt()
}

/// A loss curve: the rule's name, epochs and losses.
type Curve = (String, (Vec<f64>, Vec<f64>));

/// `neurocan demo backprop`.
pub fn demo(ctx: &DemoContext) -> Result<Section, DemoError> {
    let config = Config::new(ctx.quick);
    let (xor_runs, sine_runs) = run(&config).map_err(|e| super::failed("backprop", e))?;
    let mut s = Section::new("Back-propagation with momentum (MLP)");
    s.paragraph(format!(
        "The lecture's rule Δw(n) = −η ∂E/∂w + α Δw(n − 1) (batch, `neurocan_host::train`, \
         α = {}) against the same rule without momentum (α = 0), {} epochs, best of {} seeded \
         Nguyen–Widrow starts; loss = MSE in normalised output units. XOR: 2-2-1 sigmoid with \
         output bias, η = {}; sin on [−π, π] (41 samples): 1-10-1 tanh, η = {}, and \
         Levenberg–Marquardt (200 epochs) for comparison.",
        config.momentum,
        config.epochs,
        config.restarts,
        config.learning_rate,
        config.sine_learning_rate
    ));
    let xor = xor_samples();
    let mut rows = Vec::new();
    for r in &xor_runs {
        let outputs: Vec<String> = (0..4)
            .map(|k| {
                let x = [xor.inputs[(k, 0)], xor.inputs[(k, 1)]];
                num(r.net.predict(&x)[0])
            })
            .collect();
        rows.push(vec![
            format!("XOR, {}", r.rule),
            num(r.report.best().best_train_loss),
            r.epochs_to(config.goal)
                .map_or("not reached".into(), |e| e.to_string()),
            outputs.join(", "),
        ]);
    }
    for r in &sine_runs {
        rows.push(vec![
            format!("sin, {}", r.rule),
            num(r.report.best().best_train_loss),
            r.epochs_to(config.goal)
                .map_or("not reached".into(), |e| e.to_string()),
            format!("RMSE on a 401-point grid {}", num(sine_rmse(&r.net))),
        ]);
    }
    s.table(
        &[
            "task, rule",
            "final loss",
            &format!("epochs to loss {}", config.goal),
            "outputs (00, 01, 10, 11) / error",
        ],
        &rows,
    );
    let file = xor_runs[0]
        .net
        .to_model_file("xor-2-2-1", "neurocan demo backprop: XOR, momentum");
    let (saved, fw) = save_model(ctx, "backprop-xor", &file, |v| {
        Mlp::<2, 2, 1>::from_model(v)
    })?;
    let device: Vec<String> = (0..4)
        .map(|k| {
            let x = nalgebra::SVector::from([xor.inputs[(k, 0)] as f32, xor.inputs[(k, 1)] as f32]);
            num(f64::from(fw.forward_with::<Exact>(&x).output.x))
        })
        .collect();
    s.paragraph(format!(
        "The momentum XOR net as a model file `{}` ({} bytes): the firmware's `Mlp<2,2,1>` \
         gives {} for 00, 01, 10, 11.",
        saved.file,
        saved.len,
        device.join(", ")
    ));
    let curve = |r: &Run| -> (Vec<f64>, Vec<f64>) {
        r.report
            .best()
            .history
            .iter()
            .map(|h| (h.epoch as f64, h.train_loss))
            .unzip()
    };
    let xor_curves: Vec<Curve> = xor_runs
        .iter()
        .map(|r| (r.rule.clone(), curve(r)))
        .collect();
    let sine_curves: Vec<Curve> = sine_runs
        .iter()
        .map(|r| (r.rule.clone(), curve(r)))
        .collect();
    let (path, file) = png(ctx, "backprop", "losses");
    plot::draw(
        &path,
        &[
            Panel {
                title: "XOR (2-2-1 sigmoid): training loss".into(),
                x_label: "epoch".into(),
                y_label: "MSE".into(),
                log_y: true,
                series: xor_curves
                    .iter()
                    .map(|(n, (x, y))| Series::solid(n.clone(), x, y))
                    .collect(),
            },
            Panel {
                title: "sin (1-10-1 tanh): training loss".into(),
                x_label: "epoch".into(),
                y_label: "MSE".into(),
                log_y: true,
                series: sine_curves
                    .iter()
                    .map(|(n, (x, y))| Series::solid(n.clone(), x, y))
                    .collect(),
            },
        ],
        900,
        320,
    )?;
    s.figure(
        file,
        "Back-propagation: loss curves with and without momentum",
    );
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// XOR: a 2-2-1 sigmoid net can represent it exactly, so momentum must reach the goal
    /// and classify all four points (threshold 0.5); momentum reaches it in fewer epochs
    /// than the same rule without (the lecture: "increase velocity when the gradient does
    /// not change"). sin: momentum gets the grid RMSE below 0.02 (2 % of the amplitude).
    #[test]
    fn momentum_learns_xor_and_the_sine() {
        let config = Config::new(true);
        let (xor_runs, sine_runs) = run(&config).unwrap();
        let xor = xor_samples();
        let momentum = &xor_runs[0];
        let reached = momentum
            .epochs_to(config.goal)
            .expect("momentum learns XOR");
        for k in 0..4 {
            let x = [xor.inputs[(k, 0)], xor.inputs[(k, 1)]];
            let y = momentum.net.predict(&x)[0];
            assert_eq!(y > 0.5, xor.targets[(k, 0)] > 0.5, "{x:?} -> {y}");
        }
        if let Some(plain) = xor_runs[1].epochs_to(config.goal) {
            assert!(reached < plain, "momentum {reached} vs plain {plain}");
        }
        assert!(
            sine_rmse(&sine_runs[0].net) < 0.02,
            "{}",
            sine_rmse(&sine_runs[0].net)
        );
    }
}
