//! `neurocan study`: the comparisons of the thesis' Appendix E, as Markdown tables.
//!
//! The thesis' order:
//!
//! 1. **Optimiser and initial weights** on the first-order plant (`q̇ = n(u, q)`, 5 hidden
//!    units, prediction model): Levenberg–Marquardt, steepest descent and momentum, each from
//!    input-scaled and Nguyen–Widrow weights, over several seeds.
//! 2. **Prediction or simulation model** ([`prediction_vs_simulation`], the thesis' Fig. 4):
//!    one hidden neuron, both trainings from the same initial weights; then the pendulum
//!    identifier trained each way (`training.model`), one cycle at `T0` = 4.
//! 3. **Number of samples** (201 / 601 / 1001) for the 5-40-2 pendulum identifier, one
//!    training cycle at `T0` = 4.
//! 4. **Input signal**: thesis torque, multisine, chirp and APRBS of the same peak, one cycle.
//! 5. **Number of hidden neurons** (20 / 40 / 100) with the full warm-started amplitude
//!    schedule of the default experiment.
//! 6. **Output bias**: the default experiment with and without a bias on the output layer.
//!
//! The pendulum studies run the identification stage of [`crate::pipeline`] on variants of
//! the default config (each in its own folder under `study/`), so they are evaluated exactly
//! as the main job is: through the firmware's f32 net, on the held-out test input.

use std::path::Path;
use std::time::Instant;

use indicatif::{ProgressBar, ProgressDrawTarget};
use nalgebra::DMatrix;
use neurocan_shared::plant::{Dynamics, FirstOrderPlant, Integrator};

pub mod derivatives;
pub mod prediction_vs_simulation;

use crate::pipeline::{
    self, Context, ExperimentConfig, Identification, PipelineError, TrainingModel,
};
use crate::reference::ReferenceMlp;
use crate::report::plot::{self, Panel, Series};
use crate::report::{num, Report, Section};
use crate::signals::Signal;
use crate::train::{self, Init, LmSettings, Optimizer, Samples, TrainOptions};

/// Study size.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct StudyOptions {
    /// Seeds per optimiser/initialisation pair.
    pub seeds: u64,
    /// Epochs for Levenberg–Marquardt on the first-order plant.
    pub lm_epochs: usize,
    /// Epochs for the first-order optimisers.
    pub first_order_epochs: usize,
    /// Show progress.
    pub progress: bool,
}

impl Default for StudyOptions {
    fn default() -> Self {
        Self {
            seeds: 5,
            lm_epochs: 200,
            first_order_epochs: 1000,
            progress: true,
        }
    }
}

/// A model `q̇ = f(u, q)` of the first-order plant, integrated like the plant.
struct FirstOrderModel<F>(F);

impl<F: Fn(f64, f64) -> f64> Dynamics<1> for FirstOrderModel<F> {
    fn derivative(&self, x: &[f64; 1], u: f64) -> [f64; 1] {
        [(self.0)(u, x[0])]
    }
}

/// `(q, q̇)` of the first-order plant under `input`.
fn first_order_record(input: &[f64], integrator: &Integrator) -> (Vec<f64>, Vec<f64>) {
    let plant = FirstOrderPlant::THESIS;
    let mut x = [0.0];
    let mut q = Vec::with_capacity(input.len());
    let mut rate = Vec::with_capacity(input.len());
    for &u in input {
        q.push(x[0]);
        rate.push(plant.derivative(&x, u)[0]);
        x = integrator.step(&plant, &x, u);
    }
    (q, rate)
}

fn first_order_samples(input: &[f64], q: &[f64], rate: &[f64]) -> Samples {
    let n = input.len();
    Samples {
        inputs: DMatrix::from_fn(n, 2, |k, c| if c == 0 { input[k] } else { q[k] }),
        targets: DMatrix::from_fn(n, 1, |k, _| rate[k]),
    }
}

/// Study 1's data on the Appendix E plant: samples `(u, q) → q̇`.
pub struct AppendixE {
    /// Training samples (thesis torque, 501 samples, T0 = 0.01 s).
    pub train: Samples,
    /// Validation samples (another thesis torque, 150 samples).
    pub valid: Samples,
    /// The held-out multisine input (301 samples).
    pub test_input: Vec<f64>,
    /// The plant's `q` under it.
    pub test_q: Vec<f64>,
    /// The plant's `q̇` under it.
    pub test_rate: Vec<f64>,
}

impl Default for AppendixE {
    fn default() -> Self {
        Self::new()
    }
}

/// The training input of the small-plant studies (1 and 2): 501 samples of the thesis signal
/// at amplitude 1.
pub fn small_plant_train_input() -> Vec<f64> {
    Signal::thesis(1.0, 7).sample(501, 0.01).unwrap_or_default()
}

/// The held-out test input of the small-plant studies (1 and 2): a 6-component multisine.
pub fn small_plant_test_input() -> Vec<f64> {
    Signal::Multisine {
        amplitude: 1.0,
        f_min: 0.1,
        f_max: 1.5,
        components: 6,
        seed: 9,
    }
    .sample(301, 0.01)
    .unwrap_or_default()
}

impl AppendixE {
    /// The setting of study 1.
    pub fn new() -> Self {
        let integrator = Integrator::DEFAULT;
        let train_input = small_plant_train_input();
        let valid_input = Signal::thesis(1.0, 8).sample(150, 0.01).unwrap_or_default();
        let test_input = small_plant_test_input();
        let (q, rate) = first_order_record(&train_input, &integrator);
        let (vq, vrate) = first_order_record(&valid_input, &integrator);
        let (test_q, test_rate) = first_order_record(&test_input, &integrator);
        Self {
            train: first_order_samples(&train_input, &q, &rate),
            valid: first_order_samples(&valid_input, &vq, &vrate),
            test_input,
            test_q,
            test_rate,
        }
    }

    /// The simulation model: `q` from integrating `rate(u, q)` under the test input.
    pub fn simulate(&self, rate: impl Fn(f64, f64) -> f64) -> Vec<f64> {
        let integrator = Integrator::DEFAULT;
        let model = FirstOrderModel(rate);
        let mut x = [0.0];
        self.test_input
            .iter()
            .map(|&u| {
                let q = x[0];
                x = integrator.step(&model, &x, u);
                q
            })
            .collect()
    }
}

/// The fit in percent of `estimate` to `reference`: `100 (1 − ‖r − e‖ / ‖r − mean(r)‖)`.
pub fn fit_percent(reference: &[f64], estimate: &[f64]) -> f64 {
    let n = reference.len().min(estimate.len());
    if n == 0 {
        return f64::NAN;
    }
    let mean = reference[..n].iter().sum::<f64>() / n as f64;
    let err: f64 = reference
        .iter()
        .zip(estimate)
        .map(|(r, e)| (r - e) * (r - e))
        .sum();
    let spread: f64 = reference[..n].iter().map(|r| (r - mean) * (r - mean)).sum();
    100.0 * (1.0 - (err / spread).sqrt())
}

fn median(mut v: Vec<f64>) -> f64 {
    v.retain(|x| !x.is_nan());
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

fn bar(progress: bool, len: u64, prefix: &str) -> ProgressBar {
    let b = ProgressBar::new(len);
    if !progress {
        b.set_draw_target(ProgressDrawTarget::hidden());
    }
    b.set_prefix(prefix.to_owned());
    if let Ok(style) =
        indicatif::ProgressStyle::with_template("{prefix:>14} [{bar:30}] {pos}/{len} {msg}")
    {
        b.set_style(style.progress_chars("=> "));
    }
    b
}

/// One optimiser/initialisation pair of study 1 (medians over the seeds).
#[derive(Clone, Debug, PartialEq)]
pub struct OptimiserResult {
    /// The rule.
    pub optimizer: Optimizer,
    /// The initial weights.
    pub init: Init,
    /// Epochs run.
    pub epochs: usize,
    /// Training loss after 10 epochs.
    pub loss_at_10: f64,
    /// Training loss after 100 epochs.
    pub loss_at_100: f64,
    /// Final (best) training loss.
    pub final_loss: f64,
    /// Simulation-model fit on the held-out input (%).
    pub test_fit: f64,
    /// Training time (ms).
    pub time_ms: f64,
}

type Curve = (String, Vec<f64>, Vec<f64>);

/// Study 1's numbers: every optimiser × initialisation on the first-order plant, and the
/// first seed's loss curves.
pub fn optimiser_comparison(
    options: &StudyOptions,
) -> Result<(Vec<OptimiserResult>, Vec<Curve>), PipelineError> {
    let data = AppendixE::new();
    let (train_set, valid_set) = (&data.train, &data.valid);
    let methods = [
        (
            Optimizer::LevenbergMarquardt(LmSettings::default()),
            options.lm_epochs,
        ),
        (
            Optimizer::SteepestDescent { learning_rate: 0.1 },
            options.first_order_epochs,
        ),
        (
            Optimizer::Momentum {
                learning_rate: 0.02,
                momentum: 0.9,
            },
            options.first_order_epochs,
        ),
    ];
    let inits = [Init::InputScaled, Init::NguyenWidrow];
    let progress = bar(
        options.progress,
        (methods.len() * inits.len()) as u64 * options.seeds,
        "optimisers",
    );
    let mut results = Vec::new();
    let mut curves: Vec<Curve> = Vec::new();
    for (optimizer, epochs) in methods {
        for init in inits {
            let (mut at10, mut at100, mut fin, mut fits, mut times) =
                (vec![], vec![], vec![], vec![], vec![]);
            for seed in 0..options.seeds {
                let mut net =
                    ReferenceMlp::zeros(2, 5, 1, neurocan_shared::model::Activation::Tanh, false);
                let opts = TrainOptions {
                    optimizer,
                    init,
                    max_epochs: epochs,
                    // No early stopping: the thesis compares the loss curves themselves.
                    max_validation_fails: usize::MAX,
                    seed: 100 + seed,
                    ..TrainOptions::default()
                };
                let started = Instant::now();
                let report = train::train(&mut net, train_set, Some(valid_set), &opts)
                    .map_err(|source| PipelineError::Train { cycle: 0, source })?;
                times.push(started.elapsed().as_secs_f64());
                let h = &report.best().history;
                let loss_at =
                    |e: usize| h.get(e.min(h.len() - 1)).map_or(f64::NAN, |r| r.train_loss);
                at10.push(loss_at(10));
                at100.push(loss_at(100));
                fin.push(report.best().best_train_loss);
                let sim = data.simulate(|u, q| net.predict(&[u, q])[0]);
                fits.push(fit_percent(&data.test_q, &sim));
                if seed == 0 {
                    curves.push((
                        format!("{} / {}", optimizer.name(), init),
                        h.iter().map(|r| r.epoch as f64).collect(),
                        h.iter().map(|r| r.train_loss).collect(),
                    ));
                }
                progress.inc(1);
            }
            results.push(OptimiserResult {
                optimizer,
                init,
                epochs,
                loss_at_10: median(at10),
                loss_at_100: median(at100),
                final_loss: median(fin),
                test_fit: median(fits),
                time_ms: 1e3 * median(times),
            });
        }
    }
    progress.finish_and_clear();
    Ok((results, curves))
}

/// Study 1: optimisers and initial weights on the first-order plant.
fn optimisers(out: &Path, options: &StudyOptions) -> Result<Section, PipelineError> {
    let (results, curves) = optimiser_comparison(options)?;
    let rows: Vec<Vec<String>> = results
        .iter()
        .map(|r| {
            vec![
                r.optimizer.name().to_string(),
                r.init.to_string(),
                r.epochs.to_string(),
                num(r.loss_at_10),
                num(r.loss_at_100),
                num(r.final_loss),
                num(r.test_fit),
                format!("{:.1}", r.time_ms),
            ]
        })
        .collect();
    let mut s = Section::new("1. Optimiser and initial weights (first-order plant)");
    s.paragraph(format!(
        "Plant q̇ = 5u − q − π(atan 2q − atan q/2), identified as q̇ = n(u, q) with 5 tanh units \
         and no output bias, as a prediction model on 501 samples (thesis torque, T0 = 1), \
         no early stopping. Figures are medians over {} seeds; the test is the simulation model \
         (q̇ integrated) on a held-out multisine. Steepest descent uses η = 0.1, momentum η = 0.02, \
         α = 0.9 (stable choices for the normalised loss; larger rates diverged).",
        options.seeds
    ));
    s.table(
        &[
            "optimiser",
            "init",
            "epochs",
            "loss @10",
            "loss @100",
            "final loss",
            "test fit (%)",
            "time (ms)",
        ],
        &rows,
    );
    let series: Vec<Series<'_>> = curves
        .iter()
        .map(|(l, x, y)| Series::solid(l.clone(), x, y))
        .collect();
    plot::draw(
        &out.join("study-optimisers.png"),
        &[Panel {
            title: "First-order plant: training loss (seed 0)".into(),
            x_label: "epoch".into(),
            y_label: "MSE (normalised)".into(),
            log_y: true,
            series,
        }],
        900,
        420,
    )?;
    s.figure(
        "study-optimisers.png",
        "Training loss of each optimiser and initialisation (first seed).",
    );
    Ok(s)
}

struct Variant {
    label: String,
    config: ExperimentConfig,
}

fn run_variant(
    out: &Path,
    name: &str,
    v: &Variant,
) -> Result<(Identification, f64), PipelineError> {
    let dir = out.join("study").join(name);
    let started = Instant::now();
    let mut ctx = Context::new(v.config.clone(), &dir, false)?;
    let id = pipeline::identify(&mut ctx)?;
    Ok((id, started.elapsed().as_secs_f64()))
}

fn variant_rows(
    out: &Path,
    prefix: &str,
    variants: &[Variant],
    progress: bool,
) -> Result<Vec<Vec<String>>, PipelineError> {
    use rayon::prelude::*;
    let b = bar(progress, variants.len() as u64, prefix);
    // The variants are independent: identified in parallel, tabulated in order. Each row's
    // time is its own wall time, so it grows when the cores are shared.
    let identified = variants
        .par_iter()
        .enumerate()
        .map(|(i, v)| {
            let run = run_variant(out, &format!("{prefix}-{i}"), v);
            b.inc(1);
            run
        })
        .collect::<Result<Vec<_>, PipelineError>>()?;
    let mut rows = Vec::new();
    for (v, (id, secs)) in variants.iter().zip(identified) {
        let first = id.cycles.first();
        let last = id.cycles.last();
        let sim = |c: Option<&pipeline::CycleResult>| {
            c.map_or("-".into(), |c| {
                let f = c.simulation.angles.fit_percent;
                let d = c
                    .simulation
                    .diverged_at
                    .map_or(String::new(), |k| format!(" (diverged at {k})"));
                format!("{} / {}{d}", num(f[0]), num(f[1]))
            })
        };
        let epochs: usize = id.cycles.iter().map(|c| c.report.total_epochs()).sum();
        rows.push(vec![
            v.label.clone(),
            id.net.parameter_count().to_string(),
            epochs.to_string(),
            last.and_then(|c| c.report.best().best_validation_loss)
                .map_or("-".into(), num),
            last.map_or("-".into(), |c| {
                format!(
                    "{} / {}",
                    num(c.one_step_test.fit_percent[0]),
                    num(c.one_step_test.fit_percent[1])
                )
            }),
            sim(first),
            sim(last),
            format!("{secs:.1}"),
        ]);
    }
    b.finish_and_clear();
    Ok(rows)
}

const PENDULUM_HEADER: [&str; 8] = [
    "variant",
    "weights",
    "epochs",
    "val loss (last cycle)",
    "one-step fit α̈ / β̈ (%)",
    "simulation fit α / β after cycle 1 (%)",
    "after last cycle (%)",
    "time (s)",
];

/// Run every study and write `study.md` (and its figure) into `out`.
pub fn run(
    base: &ExperimentConfig,
    out: &Path,
    options: &StudyOptions,
) -> Result<Report, PipelineError> {
    std::fs::create_dir_all(out).map_err(|source| PipelineError::Io {
        path: out.to_owned(),
        source,
    })?;
    let started = Instant::now();
    let mut report = Report::new("NeuroCAN study: the thesis' Appendix E");
    report.preamble = format!(
        "Produced by `neurocan study` from {} (seed {}). Pendulum variants run the identification \
         stage of `neurocan train` on the default plant and are evaluated like it: through the \
         firmware's f32 net, one-step on each cycle's test block, and as a simulation model on the \
         held-out input. Fit is 100·(1 − ‖y − ŷ‖/‖y − ȳ‖) in %. Each variant's files are under `study/`.",
        crate::plant::artefact_name(Path::new(&base.origin)),
        base.seed
    );
    report.push(optimisers(out, options)?);

    let single = |label: String, f: &dyn Fn(&mut ExperimentConfig)| {
        let mut config = base.clone();
        config.excitation.amplitudes = vec![4.0];
        f(&mut config);
        Variant { label, config }
    };
    let mut s = prediction_vs_simulation::section(out, options)?;
    let models: Vec<Variant> = [
        TrainingModel::Prediction,
        TrainingModel::Simulation,
        TrainingModel::PredictionThenSimulation,
    ]
    .iter()
    .map(|&m| {
        let mut v = single(format!("trained {}", m.describe()), &|c| {
            c.training.model = m;
            // One seeded run, so every variant starts from the same initial weights.
            c.training.restarts = 1;
        });
        v.label = format!("trained {}", m.describe());
        v
    })
    .collect();
    s.paragraph(
        "The pendulum identifier (5-40-2) trained each way from the same initial weights, one \
         cycle at T0 = 4 (`training.model`; simulation-model training runs at most \
         `training.simulation_epochs` epochs over the training block):",
    );
    s.table(
        &PENDULUM_HEADER,
        &variant_rows(out, "model", &models, options.progress)?,
    );
    report.push(s);

    let samples: Vec<Variant> = [201usize, 601, 1001]
        .iter()
        .map(|&n| single(format!("{n} samples"), &|c| c.data.train_samples = n))
        .collect();
    let mut s = Section::new("3. Number of samples (5-40-2 identifier)");
    s.paragraph(
        "One training cycle at T0 = 4 with N training samples (then 150 validation and 150 test). \
         With 201 samples there are fewer samples than the net's 320 weights.",
    );
    s.table(
        &PENDULUM_HEADER,
        &variant_rows(out, "samples", &samples, options.progress)?,
    );
    report.push(s);

    let peak = 4.0;
    let signals = [
        Signal::thesis(peak, 0),
        Signal::Multisine {
            amplitude: peak,
            f_min: 0.1,
            f_max: 2.0,
            components: 10,
            seed: 0,
        },
        Signal::Chirp {
            amplitude: peak,
            f_start: 0.1,
            f_end: 2.0,
        },
        Signal::Aprbs {
            amplitude: peak,
            min_hold: 20,
            max_hold: 80,
            seed: 0,
        },
    ];
    let inputs: Vec<Variant> = signals
        .iter()
        .map(|sig| {
            let sig = sig.clone();
            single(format!("{} (peak {peak})", sig.kind()), &move |c| {
                c.excitation.signal = sig.clone()
            })
        })
        .collect();
    let mut s = Section::new("4. Type of input signal");
    s.paragraph("One training cycle with each excitation at the same peak amplitude; the same held-out test input.");
    s.table(
        &PENDULUM_HEADER,
        &variant_rows(out, "input", &inputs, options.progress)?,
    );
    report.push(s);

    let hidden: Vec<Variant> = [20usize, 40, 100]
        .iter()
        .map(|&h| {
            let mut config = base.clone();
            config.network.hidden = h;
            Variant {
                label: format!("{h} hidden"),
                config,
            }
        })
        .collect();
    let mut s = Section::new("5. Number of hidden neurons (amplitude schedule)");
    s.paragraph(format!(
        "The default experiment's warm-started cycles (T0 = {:?}) with 20, 40 and 100 hidden units.",
        base.excitation.amplitudes
    ));
    s.table(
        &PENDULUM_HEADER,
        &variant_rows(out, "hidden", &hidden, options.progress)?,
    );
    report.push(s);

    let bias: Vec<Variant> = [false, true]
        .iter()
        .map(|&b| {
            let mut config = base.clone();
            config.network.output_bias = b;
            Variant {
                label: if b {
                    "with output bias"
                } else {
                    "no output bias (thesis)"
                }
                .into(),
                config,
            }
        })
        .collect();
    let mut s = Section::new("6. Bias on the output layer");
    s.paragraph(
        "The default experiment with and without an output bias. Without it, zero inputs give \
         zero normalised output, which the thesis argues suits a body not moving freely in gravity.",
    );
    s.table(
        &PENDULUM_HEADER,
        &variant_rows(out, "bias", &bias, options.progress)?,
    );
    report.push(s);

    report.push(derivatives::section(base, out, options.progress)?);

    let mut s = Section::new("Run");
    s.paragraph(format!(
        "Wall time of the study: {:.1} s.",
        started.elapsed().as_secs_f64()
    ));
    report.push(s);
    let path = out.join("study.md");
    crate::fs::write_atomic(&path, report.to_markdown().as_bytes())
        .map_err(|source| PipelineError::Io { path, source })?;
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn levenberg_marquardt_beats_steepest_descent_on_the_first_order_plant() {
        let options = StudyOptions {
            seeds: 2,
            lm_epochs: 50,
            first_order_epochs: 200,
            progress: false,
        };
        let (results, curves) = optimiser_comparison(&options).unwrap();
        assert_eq!(results.len(), 6);
        assert_eq!(curves.len(), 6);
        let find = |name: &str, init: Init| {
            results
                .iter()
                .find(|r| r.optimizer.name() == name && r.init == init)
                .unwrap()
        };
        for init in [Init::InputScaled, Init::NguyenWidrow] {
            let lm = find("Levenberg-Marquardt", init);
            let sd = find("steepest descent", init);
            // The thesis' finding, by orders of magnitude, with a quarter of the epochs.
            assert!(lm.final_loss * 100.0 < sd.final_loss, "{lm:?} vs {sd:?}");
            assert!(lm.test_fit > 95.0, "{lm:?}");
        }
    }
}
