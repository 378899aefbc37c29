//! Training a [`ReferenceMlp`] on input/target samples: Levenberg–Marquardt, steepest
//! descent and back-propagation with momentum, with early stopping and seeded restarts.
//!
//! The rule a caller relies on: [`train`] leaves in the net the **best weights it saw**
//! (lowest validation loss when a validation set is given, else lowest training loss),
//! whatever made it stop, divergence included; the [`TrainReport`] says why it stopped.
//! Everything is deterministic for a given [`TrainOptions::seed`].
//!
//! Losses are mean squared errors in the net's normalised output units (see
//! [`init`] for the normalisation), so they compare across outputs of different units.
//!
//! # Levenberg–Marquardt defaults (those of MATLAB's `trainlm`)
//! `μ₀ = 0.001`, `μ ← 0.1 μ` after an accepted step, `μ ← 10 μ` after a rejected one,
//! stop when `μ > 1e10`. Each step solves `(JᵀJ + μI) Δw = Jᵀe` (`e = t − y`, `J = ∂y/∂w`,
//! the same step as `−(JᵀJ + μI)⁻¹ J_eᵀ e` with `J_e = ∂e/∂w`) by Cholesky; a matrix that is
//! not positive definite counts as a rejected step.
//!
//! # First-order rules
//! Steepest descent: `Δw = −η ∇E`. Momentum (the lecture's rule):
//! `Δw(t) = −η ∇E + α Δw(t−1)`. `E` is the mean squared normalised error.

pub mod batch_activation;
pub mod init;
pub mod jacobian;
pub mod simulation;
pub mod solve;

use std::time::{Duration, Instant};

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};
use thiserror::Error;

pub use init::{initialise, Init};
pub use jacobian::{loss, normal_equations, NormalEquations};

use crate::reference::ReferenceMlp;

/// Input/target pairs, one row per sample.
#[derive(Clone, Debug, PartialEq)]
pub struct Samples {
    /// Raw inputs (`N × I`).
    pub inputs: DMatrix<f64>,
    /// Raw targets (`N × O`).
    pub targets: DMatrix<f64>,
}

/// Why samples are unusable.
#[derive(Debug, Error, PartialEq)]
pub enum SamplesError {
    /// Inputs and targets have different row counts.
    #[error("inputs have {inputs} rows but targets have {targets}")]
    RowMismatch {
        /// Input rows.
        inputs: usize,
        /// Target rows.
        targets: usize,
    },
    /// There are no samples.
    #[error("the sample set is empty")]
    Empty,
    /// A value is NaN or infinite.
    #[error("{matrix} row {row} column {column} is not finite")]
    NonFinite {
        /// `inputs` or `targets`.
        matrix: &'static str,
        /// Sample index.
        row: usize,
        /// Column index.
        column: usize,
    },
}

impl Samples {
    /// Check and wrap inputs and targets.
    pub fn new(inputs: DMatrix<f64>, targets: DMatrix<f64>) -> Result<Self, SamplesError> {
        if inputs.nrows() != targets.nrows() {
            return Err(SamplesError::RowMismatch {
                inputs: inputs.nrows(),
                targets: targets.nrows(),
            });
        }
        if inputs.nrows() == 0 {
            return Err(SamplesError::Empty);
        }
        for (matrix, m) in [("inputs", &inputs), ("targets", &targets)] {
            for row in 0..m.nrows() {
                for column in 0..m.ncols() {
                    if !m[(row, column)].is_finite() {
                        return Err(SamplesError::NonFinite {
                            matrix,
                            row,
                            column,
                        });
                    }
                }
            }
        }
        Ok(Self { inputs, targets })
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.inputs.nrows()
    }

    /// Whether there are no samples (never true for a checked set).
    pub fn is_empty(&self) -> bool {
        self.inputs.nrows() == 0
    }

    /// `(min, max)` of each input column.
    pub fn input_ranges(&self) -> Vec<(f64, f64)> {
        column_ranges(&self.inputs)
    }

    /// `(min, max)` of each target column.
    pub fn target_ranges(&self) -> Vec<(f64, f64)> {
        column_ranges(&self.targets)
    }

    /// The samples `start..start + len` (clamped to the set).
    pub fn rows(&self, start: usize, len: usize) -> Samples {
        let start = start.min(self.len());
        let len = len.min(self.len() - start);
        Samples {
            inputs: self.inputs.rows(start, len).into_owned(),
            targets: self.targets.rows(start, len).into_owned(),
        }
    }

    /// Both sets stacked (the same columns).
    pub fn concat(&self, other: &Samples) -> Samples {
        let stack = |a: &DMatrix<f64>, b: &DMatrix<f64>| {
            let mut m = DMatrix::zeros(a.nrows() + b.nrows(), a.ncols());
            m.rows_mut(0, a.nrows()).copy_from(a);
            m.rows_mut(a.nrows(), b.nrows()).copy_from(b);
            m
        };
        Samples {
            inputs: stack(&self.inputs, &other.inputs),
            targets: stack(&self.targets, &other.targets),
        }
    }
}

fn column_ranges(m: &DMatrix<f64>) -> Vec<(f64, f64)> {
    m.column_iter()
        .map(|c| {
            c.iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &v| {
                    (lo.min(v), hi.max(v))
                })
        })
        .collect()
}

/// Levenberg–Marquardt damping schedule.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LmSettings {
    /// Initial damping `μ₀`.
    pub mu: f64,
    /// Factor applied to `μ` after an accepted step.
    pub mu_decrease: f64,
    /// Factor applied to `μ` after a rejected step.
    pub mu_increase: f64,
    /// Training stops when `μ` exceeds this.
    pub mu_max: f64,
}

impl Default for LmSettings {
    fn default() -> Self {
        Self {
            mu: 1e-3,
            mu_decrease: 0.1,
            mu_increase: 10.0,
            mu_max: 1e10,
        }
    }
}

/// The optimisation rule.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", tag = "method", deny_unknown_fields)]
pub enum Optimizer {
    /// Levenberg–Marquardt (the thesis' choice).
    LevenbergMarquardt(LmSettings),
    /// Batch steepest descent with a fixed learning rate.
    SteepestDescent {
        /// Learning rate `η`.
        learning_rate: f64,
    },
    /// Batch back-propagation with momentum.
    Momentum {
        /// Learning rate `η`.
        learning_rate: f64,
        /// Momentum `α` in `[0, 1)`.
        momentum: f64,
    },
}

impl Optimizer {
    /// A short name for reports.
    pub fn name(&self) -> &'static str {
        match self {
            Self::LevenbergMarquardt(_) => "Levenberg-Marquardt",
            Self::SteepestDescent { .. } => "steepest descent",
            Self::Momentum { .. } => "momentum",
        }
    }
}

/// Everything [`train`] needs besides the net and the data.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrainOptions {
    /// The rule.
    pub optimizer: Optimizer,
    /// How to start; [`Init::Keep`] continues from the net as it is (one run, no restarts).
    pub init: Init,
    /// Largest number of epochs per run.
    pub max_epochs: usize,
    /// Stop when the training loss falls to this.
    pub goal: f64,
    /// Stop when the gradient norm of the loss falls below this.
    pub min_gradient: f64,
    /// Stop after this many epochs in a row without a new best validation loss.
    pub max_validation_fails: usize,
    /// Runs from different seeds (`seed`, `seed + 1`, …); the best is kept.
    pub restarts: usize,
    /// Seed of the first run.
    pub seed: u64,
    /// A loss above this multiple of the initial loss (or non-finite) is divergence.
    pub divergence_factor: f64,
}

impl Default for TrainOptions {
    fn default() -> Self {
        Self {
            optimizer: Optimizer::LevenbergMarquardt(LmSettings::default()),
            init: Init::InputScaled,
            max_epochs: 200,
            goal: 0.0,
            min_gradient: 1e-10,
            max_validation_fails: 6,
            restarts: 1,
            seed: 1,
            divergence_factor: 1e6,
        }
    }
}

/// Why training cannot start.
#[derive(Debug, Error, PartialEq)]
pub enum TrainError {
    /// The samples do not fit the net.
    #[error("{set} set has {found} {what} columns, the net has {expected}")]
    Shape {
        /// `training` or `validation`.
        set: &'static str,
        /// `input` or `target`.
        what: &'static str,
        /// The net's count.
        expected: usize,
        /// The samples' count.
        found: usize,
    },
    /// An option is out of range.
    #[error("option `{field}` {problem}")]
    Option {
        /// The option.
        field: &'static str,
        /// What is wrong.
        problem: &'static str,
    },
}

/// One epoch of one run.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct EpochRecord {
    /// Epoch number, 0 = before the first step.
    pub epoch: usize,
    /// Training loss after the epoch.
    pub train_loss: f64,
    /// Validation loss after the epoch.
    pub validation_loss: Option<f64>,
    /// LM damping after the epoch.
    pub mu: Option<f64>,
    /// Norm of the loss gradient at the start of the epoch (none for epoch 0).
    pub gradient_norm: Option<f64>,
}

/// Why a run stopped.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub enum StopReason {
    /// The epoch limit.
    MaxEpochs,
    /// The training loss reached the goal.
    Goal,
    /// The gradient vanished.
    MinGradient,
    /// The validation loss stopped improving (early stopping).
    ValidationStop,
    /// LM could not find a better point before `μ` exceeded its limit.
    MuLimit,
    /// The loss became non-finite or exploded; the best weights were kept.
    Diverged {
        /// Epoch at which it happened.
        epoch: usize,
        /// The offending loss.
        loss: f64,
    },
}

impl std::fmt::Display for StopReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::MaxEpochs => f.write_str("epoch limit reached"),
            Self::Goal => f.write_str("loss goal reached"),
            Self::MinGradient => f.write_str("gradient below the minimum"),
            Self::ValidationStop => f.write_str("validation loss stopped improving"),
            Self::MuLimit => f.write_str("Levenberg-Marquardt damping reached its limit"),
            Self::Diverged { epoch, loss } => write!(
                f,
                "training diverged at epoch {epoch} (loss {loss:e}); the best weights so far were kept"
            ),
        }
    }
}

/// The outcome of one run (one seed).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RunReport {
    /// The seed of the initial weights.
    pub seed: u64,
    /// Every epoch.
    pub history: Vec<EpochRecord>,
    /// Why it stopped.
    pub stop: StopReason,
    /// The epoch whose weights were kept.
    pub best_epoch: usize,
    /// Training loss of the kept weights.
    pub best_train_loss: f64,
    /// Validation loss of the kept weights.
    pub best_validation_loss: Option<f64>,
}

impl RunReport {
    /// The loss the run is ranked by: validation if present, else training.
    pub fn score(&self) -> f64 {
        self.best_validation_loss.unwrap_or(self.best_train_loss)
    }
}

/// The outcome of [`train`].
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TrainReport {
    /// The optimiser's name.
    pub optimizer: &'static str,
    /// Every run.
    pub runs: Vec<RunReport>,
    /// Index of the run whose weights the net now holds.
    pub chosen: usize,
    /// Wall time of all runs.
    #[serde(skip)]
    pub elapsed: Duration,
}

impl TrainReport {
    /// The run whose weights the net holds.
    pub fn best(&self) -> &RunReport {
        &self.runs[self.chosen]
    }

    /// Total epochs over every run.
    pub fn total_epochs(&self) -> usize {
        self.runs
            .iter()
            .map(|r| r.history.len().saturating_sub(1))
            .sum()
    }

    /// The divergence of the chosen run, if it diverged.
    pub fn diverged(&self) -> Option<StopReason> {
        match self.best().stop {
            d @ StopReason::Diverged { .. } => Some(d),
            _ => None,
        }
    }
}

/// What a progress callback sees after each epoch.
#[derive(Clone, Copy, Debug)]
pub struct Progress<'a> {
    /// Run index (0-based).
    pub run: usize,
    /// Number of runs.
    pub runs: usize,
    /// The epoch just finished.
    pub record: &'a EpochRecord,
    /// The epoch limit.
    pub max_epochs: usize,
}

/// Train `net` on `train_set`, early-stopping on `validation` if given. See the module doc.
pub fn train(
    net: &mut ReferenceMlp,
    train_set: &Samples,
    validation: Option<&Samples>,
    options: &TrainOptions,
) -> Result<TrainReport, TrainError> {
    train_with_progress(net, train_set, validation, options, &mut |_| {})
}

fn check_shapes(net: &ReferenceMlp, set: &'static str, s: &Samples) -> Result<(), TrainError> {
    for (what, expected, found) in [
        ("input", net.inputs(), s.inputs.ncols()),
        ("target", net.outputs(), s.targets.ncols()),
    ] {
        if expected != found {
            return Err(TrainError::Shape {
                set,
                what,
                expected,
                found,
            });
        }
    }
    Ok(())
}

fn check_options(options: &TrainOptions) -> Result<(), TrainError> {
    let bad = |field, problem| Err(TrainError::Option { field, problem });
    if options.restarts == 0 {
        return bad("restarts", "must be at least 1");
    }
    if options.divergence_factor.is_nan() || options.divergence_factor <= 1.0 {
        return bad("divergence_factor", "must be greater than 1");
    }
    match options.optimizer {
        Optimizer::LevenbergMarquardt(lm) => {
            if !(lm.mu > 0.0 && lm.mu.is_finite()) {
                return bad("mu", "must be positive and finite");
            }
            if !(lm.mu_decrease > 0.0 && lm.mu_decrease < 1.0) {
                return bad("mu_decrease", "must lie in (0, 1)");
            }
            if !(lm.mu_increase > 1.0 && lm.mu_increase.is_finite()) {
                return bad("mu_increase", "must be greater than 1");
            }
            if lm.mu_max.is_nan() || lm.mu_max <= lm.mu {
                return bad("mu_max", "must exceed mu");
            }
        }
        Optimizer::SteepestDescent { learning_rate } => {
            if !(learning_rate > 0.0 && learning_rate.is_finite()) {
                return bad("learning_rate", "must be positive and finite");
            }
        }
        Optimizer::Momentum {
            learning_rate,
            momentum,
        } => {
            if !(learning_rate > 0.0 && learning_rate.is_finite()) {
                return bad("learning_rate", "must be positive and finite");
            }
            if !(0.0..1.0).contains(&momentum) {
                return bad("momentum", "must lie in [0, 1)");
            }
        }
    }
    Ok(())
}

/// [`train`] with a callback after every epoch (for progress bars).
pub fn train_with_progress(
    net: &mut ReferenceMlp,
    train_set: &Samples,
    validation: Option<&Samples>,
    options: &TrainOptions,
    progress: &mut dyn FnMut(Progress<'_>),
) -> Result<TrainReport, TrainError> {
    check_options(options)?;
    check_shapes(net, "training", train_set)?;
    if let Some(v) = validation {
        check_shapes(net, "validation", v)?;
    }
    let started = Instant::now();
    let runs = if options.init == Init::Keep {
        1
    } else {
        options.restarts
    };
    let start = net.clone();
    let mut best: Option<(ReferenceMlp, usize)> = None;
    let mut reports = Vec::with_capacity(runs);
    for run in 0..runs {
        let mut candidate = start.clone();
        let seed = options.seed.wrapping_add(run as u64);
        initialise(&mut candidate, train_set, options.init, seed);
        let report = single_run(
            &mut candidate,
            train_set,
            validation,
            options,
            seed,
            &mut |r| {
                progress(Progress {
                    run,
                    runs,
                    record: r,
                    max_epochs: options.max_epochs,
                })
            },
        );
        let better = match &best {
            None => true,
            Some((_, index)) => {
                let incumbent: &RunReport = &reports[*index];
                report.score() < incumbent.score()
            }
        };
        reports.push(report);
        if better {
            best = Some((candidate, run));
        }
    }
    let (kept, chosen) = best.unwrap_or((start, 0));
    *net = kept;
    Ok(TrainReport {
        optimizer: options.optimizer.name(),
        runs: reports,
        chosen,
        elapsed: started.elapsed(),
    })
}

struct Evaluator {
    x1: DMatrix<f64>,
    tn: DMatrix<f64>,
}

impl Evaluator {
    fn new(net: &ReferenceMlp, s: &Samples) -> Self {
        Self {
            x1: jacobian::normalised_inputs(net, s),
            tn: jacobian::normalised_targets(net, s),
        }
    }
    fn batch(&self, net: &ReferenceMlp) -> jacobian::Batch {
        jacobian::forward(net, &self.x1, &self.tn)
    }
    fn loss(&self, net: &ReferenceMlp) -> f64 {
        jacobian::mean_square(&self.batch(net).residual)
    }
}

fn single_run(
    net: &mut ReferenceMlp,
    train_set: &Samples,
    validation: Option<&Samples>,
    options: &TrainOptions,
    seed: u64,
    progress: &mut dyn FnMut(&EpochRecord),
) -> RunReport {
    let train_eval = Evaluator::new(net, train_set);
    let valid_eval = validation.map(|v| Evaluator::new(net, v));
    let scale = 2.0 / (train_set.len() * net.outputs()).max(1) as f64;
    let lm = match options.optimizer {
        Optimizer::LevenbergMarquardt(lm) => Some(lm),
        _ => None,
    };
    let mut mu = lm.map(|l| l.mu);
    let mut weights = DVector::from_vec(net.parameters());
    let mut velocity = DVector::zeros(weights.len());
    // The forward pass at the current weights, reused by the next epoch.
    let mut batch = train_eval.batch(net);
    let mut train_loss = jacobian::mean_square(&batch.residual);
    let initial_loss = train_loss;
    let mut valid_loss = valid_eval.as_ref().map(|v| v.loss(net));
    let mut history = vec![EpochRecord {
        epoch: 0,
        train_loss,
        validation_loss: valid_loss,
        mu,
        gradient_norm: None,
    }];
    progress(&history[0]);
    let mut best_weights = weights.clone();
    let (mut best_epoch, mut best_train, mut best_valid) = (0, train_loss, valid_loss);
    let mut fails = 0;
    let mut stop = StopReason::MaxEpochs;
    if !train_loss.is_finite() {
        stop = StopReason::Diverged {
            epoch: 0,
            loss: train_loss,
        };
    }
    let mut epoch = 0;
    while epoch < options.max_epochs && !matches!(stop, StopReason::Diverged { .. }) {
        epoch += 1;
        if train_loss <= options.goal {
            stop = StopReason::Goal;
            break;
        }
        let gradient_norm;
        if let (Some(settings), Some(m)) = (lm, mu.as_mut()) {
            let ne = jacobian::normal_equations_of(net, &batch);
            gradient_norm = scale * ne.jte.norm();
            if gradient_norm < options.min_gradient {
                stop = StopReason::MinGradient;
                break;
            }
            let mut accepted = false;
            while *m <= settings.mu_max {
                if let Some(step) = solve::damped_cholesky_solve(&ne.jtj, *m, &ne.jte) {
                    let trial = &weights + &step;
                    net.set_parameters(trial.as_slice());
                    let trial_batch = train_eval.batch(net);
                    let trial_loss = jacobian::mean_square(&trial_batch.residual);
                    if trial_loss.is_finite() && trial_loss < train_loss {
                        weights = trial;
                        train_loss = trial_loss;
                        batch = trial_batch;
                        *m *= settings.mu_decrease;
                        accepted = true;
                        break;
                    }
                }
                *m *= settings.mu_increase;
            }
            if !accepted {
                net.set_parameters(weights.as_slice());
                stop = StopReason::MuLimit;
                break;
            }
        } else {
            let gradient = jacobian::jt_residual(net, &batch) * -scale;
            gradient_norm = gradient.norm();
            if gradient_norm < options.min_gradient {
                stop = StopReason::MinGradient;
                break;
            }
            let (rate, momentum) = match options.optimizer {
                Optimizer::Momentum {
                    learning_rate,
                    momentum,
                } => (learning_rate, momentum),
                Optimizer::SteepestDescent { learning_rate } => (learning_rate, 0.0),
                Optimizer::LevenbergMarquardt(_) => (0.0, 0.0),
            };
            velocity = &velocity * momentum - gradient * rate;
            weights += &velocity;
            net.set_parameters(weights.as_slice());
            batch = train_eval.batch(net);
            train_loss = jacobian::mean_square(&batch.residual);
        }
        if !train_loss.is_finite() || train_loss > options.divergence_factor * initial_loss {
            stop = StopReason::Diverged {
                epoch,
                loss: train_loss,
            };
        }
        valid_loss = valid_eval.as_ref().map(|v| v.loss(net));
        let record = EpochRecord {
            epoch,
            train_loss,
            validation_loss: valid_loss,
            mu,
            gradient_norm: Some(gradient_norm),
        };
        history.push(record);
        progress(&record);
        if matches!(stop, StopReason::Diverged { .. }) {
            break;
        }
        let improved = match (valid_loss, best_valid) {
            (Some(v), Some(b)) => v < b,
            _ => train_loss < best_train,
        };
        if improved {
            best_weights.copy_from(&weights);
            best_epoch = epoch;
            best_train = train_loss;
            best_valid = valid_loss;
            fails = 0;
        } else if valid_loss.is_some() {
            fails += 1;
            if fails >= options.max_validation_fails {
                stop = StopReason::ValidationStop;
                break;
            }
        }
    }
    net.set_parameters(best_weights.as_slice());
    RunReport {
        seed,
        history,
        stop,
        best_epoch,
        best_train_loss: best_train,
        best_validation_loss: best_valid,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use neurocan_shared::model::Activation;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn sine_problem(n: usize, seed: u64) -> Samples {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let inputs = DMatrix::from_fn(n, 2, |_, _| rng.random_range(-2.0f64..2.0));
        let targets = DMatrix::from_fn(n, 1, |k, _| {
            (1.5 * inputs[(k, 0)]).sin() * 3.0 + inputs[(k, 1)] * inputs[(k, 1)]
        });
        Samples::new(inputs, targets).unwrap()
    }

    #[test]
    fn levenberg_marquardt_fits_a_smooth_function_and_beats_steepest_descent() {
        let data = sine_problem(200, 1);
        let mut lm_net = ReferenceMlp::zeros(2, 10, 1, Activation::Tanh, true);
        let mut sd_net = lm_net.clone();
        let options = TrainOptions {
            max_epochs: 100,
            ..TrainOptions::default()
        };
        let lm = train(&mut lm_net, &data, None, &options).unwrap();
        train(
            &mut sd_net,
            &data,
            None,
            &TrainOptions {
                optimizer: Optimizer::SteepestDescent { learning_rate: 0.1 },
                ..options
            },
        )
        .unwrap();
        let (l_lm, l_sd) = (loss(&lm_net, &data), loss(&sd_net, &data));
        assert!(l_lm < 1e-4, "LM loss {l_lm}");
        assert!(l_lm * 100.0 < l_sd, "LM {l_lm} vs SD {l_sd}");
        // The net holds the best run's weights and the report says so.
        assert_eq!(lm.best().best_train_loss, l_lm);
        // LM never accepts a worse step.
        let h = &lm.best().history;
        assert!(h.windows(2).all(|w| w[1].train_loss <= w[0].train_loss));
    }

    #[test]
    fn training_is_deterministic_for_a_seed() {
        let data = sine_problem(80, 2);
        let options = TrainOptions {
            max_epochs: 20,
            restarts: 2,
            ..TrainOptions::default()
        };
        let mut a = ReferenceMlp::zeros(2, 6, 1, Activation::Tanh, false);
        let mut b = a.clone();
        let ra = train(&mut a, &data, None, &options).unwrap();
        let rb = train(&mut b, &data, None, &options).unwrap();
        assert_eq!(a, b);
        assert_eq!(ra.runs, rb.runs);
    }

    #[test]
    fn early_stopping_keeps_the_best_validation_weights() {
        // Few noisy samples and a big net: validation loss turns up while training loss falls.
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let clean = sine_problem(60, 3);
        let noisy = Samples::new(
            clean.inputs.clone(),
            clean.targets.map(|t| t + rng.random_range(-1.0..1.0)),
        )
        .unwrap();
        let validation = sine_problem(200, 5);
        let mut net = ReferenceMlp::zeros(2, 30, 1, Activation::Tanh, true);
        let options = TrainOptions {
            max_epochs: 300,
            ..TrainOptions::default()
        };
        let report = train(&mut net, &noisy, Some(&validation), &options).unwrap();
        let run = report.best();
        assert_eq!(run.stop, StopReason::ValidationStop);
        let best = run.best_validation_loss.unwrap();
        assert!((loss(&net, &validation) - best).abs() < 1e-12);
        let min = run
            .history
            .iter()
            .filter_map(|r| r.validation_loss)
            .fold(f64::INFINITY, f64::min);
        assert_eq!(best, min);
    }

    #[test]
    fn divergence_stops_and_keeps_the_best_weights() {
        let data = sine_problem(100, 6);
        let mut net = ReferenceMlp::zeros(2, 8, 1, Activation::Tanh, true);
        let options = TrainOptions {
            optimizer: Optimizer::SteepestDescent { learning_rate: 1e3 },
            max_epochs: 200,
            divergence_factor: 100.0,
            ..TrainOptions::default()
        };
        let report = train(&mut net, &data, None, &options).unwrap();
        let stop = report.diverged().expect("a learning rate of 1000 diverges");
        assert!(stop.to_string().contains("best weights so far were kept"));
        let kept = loss(&net, &data);
        assert!(kept.is_finite());
        assert_eq!(kept, report.best().best_train_loss);
    }

    #[test]
    fn bad_inputs_are_named() {
        let data = sine_problem(10, 7);
        let mut net = ReferenceMlp::zeros(3, 4, 1, Activation::Tanh, false);
        let err = train(&mut net, &data, None, &TrainOptions::default()).unwrap_err();
        assert!(err.to_string().contains("input"), "{err}");
        let mut net = ReferenceMlp::zeros(2, 4, 1, Activation::Tanh, false);
        let options = TrainOptions {
            optimizer: Optimizer::Momentum {
                learning_rate: 0.1,
                momentum: 1.5,
            },
            ..TrainOptions::default()
        };
        let err = train(&mut net, &data, None, &options).unwrap_err();
        assert!(err.to_string().contains("momentum"), "{err}");
        let mut inputs = DMatrix::zeros(3, 1);
        inputs[(1, 0)] = f64::NAN;
        assert_eq!(
            Samples::new(inputs, DMatrix::zeros(3, 1)).unwrap_err(),
            SamplesError::NonFinite {
                matrix: "inputs",
                row: 1,
                column: 0
            }
        );
    }
}
