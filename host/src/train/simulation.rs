//! Training a net as a **simulation (parallel) model**: the net's output is integrated and
//! its own states are fed back, so the objective depends on the weights through the whole
//! trajectory, not only through the net's last evaluation (the thesis' Section II, Eq. 3,
//! and Appendix B).
//!
//! The model is `ẋ = n(u, x)` ([`ModelOrder::First`]) or `q̇ = v, v̇ = n(u, q, v)`
//! ([`ModelOrder::Second`], `x = [q, v]`), started from the recording's first state and
//! advanced by the recording's own [`Integrator`] (RK4 with its substeps), the same
//! integrator the simulation test uses. Two objectives ([`Fitted`]):
//!
//! - [`Fitted::Derivatives`]: the one a prediction model minimises, the mean squared
//!   normalised output error `t_k − n(u_k, ·)`, but evaluated at the model's own states
//!   `x̂_k` instead of the measured ones;
//! - [`Fitted::Positions`]: the output error of the trajectory itself, `q_k − q̂_k`, each
//!   coordinate divided by its standard deviation over the record: what a rig measures,
//!   with no derivative filter in the objective.
//!
//! The Jacobian is exact: the sensitivities `S = ∂x̂/∂w` are carried through every RK4
//! stage (forward-mode differentiation of the integrator, the discrete form of the thesis'
//! `2np` sensitivity equations), and `∂e_k/∂w = −(∂n/∂w + ∂n/∂x · S_k)` for derivatives,
//! `−S_q,k` for positions. A test checks both against finite differences. The Levenberg–Marquardt schedule and the stop rules are the
//! prediction trainer's ([`super::LmSettings`], [`super::StopReason`]); the net keeps the
//! best weights seen.

use nalgebra::{DMatrix, DVector};
use neurocan_shared::plant::Integrator;
use thiserror::Error;

use super::{solve, EpochRecord, LmSettings, RunReport, StopReason};
use crate::reference::ReferenceMlp;

/// What the net's outputs are derivatives of.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ModelOrder {
    /// `ẋ = n(u, x)`: the outputs are the rates of the whole state.
    First,
    /// `q̈ = n(u, q, q̇)`: the outputs are accelerations; the state is `[q, q̇]`.
    Second,
}

impl ModelOrder {
    fn states(self, outputs: usize) -> usize {
        match self {
            Self::First => outputs,
            Self::Second => 2 * outputs,
        }
    }
}

/// What the objective compares.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Fitted {
    /// The net's outputs (`q̇` or `q̈`) with measured derivatives, at the model's states.
    Derivatives,
    /// The model's coordinates (`x` for first order, `q` for second) with measured ones.
    Positions,
}

/// A recording to train on: the input, the first state and the measured values the
/// objective compares.
#[derive(Clone, Debug, PartialEq)]
pub struct SimulationData {
    /// The model's order.
    pub order: ModelOrder,
    /// The input `u_k`, held from sample `k` to `k + 1`.
    pub input: Vec<f64>,
    /// The measured state at sample 0, where the model starts.
    pub initial_state: Vec<f64>,
    /// What `targets` holds.
    pub fitted: Fitted,
    /// The measured values (`N × O`): the derivatives the net outputs (`q̇` or `q̈`), or the
    /// coordinates.
    pub targets: DMatrix<f64>,
    /// Sample period and substeps.
    pub integrator: Integrator,
}

/// Why training cannot start.
#[derive(Debug, Error, PartialEq)]
pub enum SimulationError {
    /// The recording does not fit the net.
    #[error("simulation-model data: {what} is {found}, the net needs {expected}")]
    Shape {
        /// Which part.
        what: &'static str,
        /// Its size.
        found: usize,
        /// What the net needs.
        expected: usize,
    },
    /// No samples.
    #[error("simulation-model data: no samples")]
    Empty,
}

/// Limits of one simulation-model training run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SimulationOptions {
    /// Damping schedule.
    pub lm: LmSettings,
    /// Largest number of epochs.
    pub max_epochs: usize,
    /// Stop when the loss falls to this.
    pub goal: f64,
    /// Stop when the gradient norm falls below this.
    pub min_gradient: f64,
    /// With a validation record: stop after this many epochs in a row whose validation
    /// simulation loss is no better than the best one.
    pub max_validation_fails: usize,
}

impl Default for SimulationOptions {
    fn default() -> Self {
        Self {
            lm: LmSettings::default(),
            max_epochs: 100,
            goal: 0.0,
            min_gradient: 1e-10,
            max_validation_fails: 6,
        }
    }
}

/// A state beyond this (or non-finite) ends the rollout: the model has diverged.
const DIVERGED: f64 = 1e6;

fn check(net: &ReferenceMlp, data: &SimulationData) -> Result<(), SimulationError> {
    let (o, states) = (net.outputs(), data.order.states(net.outputs()));
    let shape = |what, found, expected| {
        if found == expected {
            Ok(())
        } else {
            Err(SimulationError::Shape {
                what,
                found,
                expected,
            })
        }
    };
    shape("the number of net inputs", net.inputs(), 1 + states)?;
    shape(
        "the initial state's length",
        data.initial_state.len(),
        states,
    )?;
    shape("the number of target columns", data.targets.ncols(), o)?;
    shape(
        "the number of target rows",
        data.targets.nrows(),
        data.input.len(),
    )?;
    if data.input.is_empty() {
        return Err(SimulationError::Empty);
    }
    Ok(())
}

/// The net at one raw input: normalised outputs, their derivatives with respect to the raw
/// state inputs (`O × states`) and to the parameters (`O × P`, file order).
struct Linearised {
    output: DVector<f64>,
    by_state: DMatrix<f64>,
    by_weight: DMatrix<f64>,
}

fn linearise(net: &ReferenceMlp, x: &[f64], with_derivatives: bool) -> Linearised {
    let (i, h, o) = (net.inputs(), net.hidden(), net.outputs());
    let xn = net.normalise(x);
    let hidden = net.hidden_of_normalised(&xn);
    let output = net.output_of_hidden(&hidden);
    if !with_derivatives {
        return Linearised {
            output,
            by_state: DMatrix::zeros(0, 0),
            by_weight: DMatrix::zeros(0, 0),
        };
    }
    let slope = hidden.map(|v| net.phi_slope(v));
    let mut by_state = DMatrix::zeros(o, i - 1);
    let mut by_weight = DMatrix::zeros(o, net.parameter_count());
    for out in 0..o {
        for j in 0..h {
            let g = net.w2[(out, j)] * slope[j];
            for c in 0..i {
                by_weight[(out, j * i + c)] = g * xn[c];
                if c > 0 {
                    by_state[(out, c - 1)] += g * net.w1[(j, c)] * net.input_norm[c].scale;
                }
            }
            by_weight[(out, h * i + j)] = g;
            by_weight[(out, h * i + h + out * h + j)] = hidden[j];
        }
        if net.output_bias {
            by_weight[(out, h * i + h + o * h + out)] = 1.0;
        }
    }
    Linearised {
        output,
        by_state,
        by_weight,
    }
}

/// `ẋ` and, when sensitivities are carried, `∂ẋ/∂w = F_x S + F_w`.
fn derivative(
    net: &ReferenceMlp,
    order: ModelOrder,
    u: f64,
    x: &[f64],
    s: Option<&DMatrix<f64>>,
) -> (Vec<f64>, Option<DMatrix<f64>>) {
    let o = net.outputs();
    let mut input = Vec::with_capacity(x.len() + 1);
    input.push(u);
    input.extend_from_slice(x);
    let lin = linearise(net, &input, s.is_some());
    let raw: Vec<f64> = (0..o)
        .map(|c| lin.output[c] * net.output_denorm[c].scale + net.output_denorm[c].offset)
        .collect();
    let rate = match order {
        ModelOrder::First => raw,
        ModelOrder::Second => x[o..].iter().copied().chain(raw).collect(),
    };
    let sensitivity = s.map(|s| {
        let scale = DMatrix::from_diagonal(&DVector::from_iterator(
            o,
            net.output_denorm.iter().map(|d| d.scale),
        ));
        let net_rate = &scale * (&lin.by_state * s + &lin.by_weight);
        match order {
            ModelOrder::First => net_rate,
            ModelOrder::Second => {
                let mut full = DMatrix::zeros(2 * o, s.ncols());
                full.rows_mut(0, o).copy_from(&s.rows(o, o));
                full.rows_mut(o, o).copy_from(&net_rate);
                full
            }
        }
    });
    (rate, sensitivity)
}

/// The residuals (`N·O`, sample-major) and, if asked, their Jacobian `∂y/∂w` (the negative
/// of `∂e/∂w`, as the prediction trainer uses). `None` when the model diverged.
fn rollout(
    net: &ReferenceMlp,
    data: &SimulationData,
    with_jacobian: bool,
) -> Option<(DVector<f64>, Option<DMatrix<f64>>)> {
    let (o, p) = (net.outputs(), net.parameter_count());
    let n = data.input.len();
    let states = data.order.states(o);
    let h = data.integrator.internal_step();
    let mut x = data.initial_state.clone();
    let mut s = with_jacobian.then(|| DMatrix::<f64>::zeros(states, p));
    let mut residual = DVector::zeros(n * o);
    let mut jac = with_jacobian.then(|| DMatrix::<f64>::zeros(n * o, p));
    // Positions are compared in units of each coordinate's spread over the record.
    let spread: Vec<f64> = (0..o)
        .map(|c| {
            let column = data.targets.column(c);
            let mean = column.mean();
            let var = column.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n.max(1) as f64;
            if var.sqrt() > 0.0 {
                var.sqrt()
            } else {
                1.0
            }
        })
        .collect();
    let shifted = |x: &[f64], k: &[f64], by: f64| -> Vec<f64> {
        x.iter().zip(k).map(|(a, b)| a + by * b).collect()
    };
    for (k, &u) in data.input.iter().enumerate() {
        if !x.iter().all(|v| v.is_finite() && v.abs() < DIVERGED) {
            return None;
        }
        // The residual at the model's own state.
        match data.fitted {
            Fitted::Derivatives => {
                let mut input = Vec::with_capacity(states + 1);
                input.push(u);
                input.extend_from_slice(&x);
                let lin = linearise(net, &input, with_jacobian);
                for c in 0..o {
                    let d = net.output_denorm[c];
                    residual[k * o + c] =
                        (data.targets[(k, c)] - d.offset) / d.scale - lin.output[c];
                }
                if let (Some(jac), Some(s)) = (jac.as_mut(), s.as_ref()) {
                    let row = &lin.by_state * s + &lin.by_weight;
                    jac.rows_mut(k * o, o).copy_from(&row);
                }
            }
            Fitted::Positions => {
                for c in 0..o {
                    residual[k * o + c] = (data.targets[(k, c)] - x[c]) / spread[c];
                    if let (Some(jac), Some(s)) = (jac.as_mut(), s.as_ref()) {
                        let row = s.row(c) / spread[c];
                        jac.row_mut(k * o + c).copy_from(&row);
                    }
                }
            }
        }
        if k + 1 == n {
            break;
        }
        for _ in 0..data.integrator.substeps() {
            let (k1, s1) = derivative(net, data.order, u, &x, s.as_ref());
            let (x2, m2) = (shifted(&x, &k1, h / 2.0), stage(&s, &s1, h / 2.0));
            let (k2, s2) = derivative(net, data.order, u, &x2, m2.as_ref());
            let (x3, m3) = (shifted(&x, &k2, h / 2.0), stage(&s, &s2, h / 2.0));
            let (k3, s3) = derivative(net, data.order, u, &x3, m3.as_ref());
            let (x4, m4) = (shifted(&x, &k3, h), stage(&s, &s3, h));
            let (k4, s4) = derivative(net, data.order, u, &x4, m4.as_ref());
            for c in 0..states {
                x[c] += h / 6.0 * (k1[c] + 2.0 * k2[c] + 2.0 * k3[c] + k4[c]);
            }
            if let (Some(s), Some(s1), Some(s2), Some(s3), Some(s4)) = (s.as_mut(), s1, s2, s3, s4)
            {
                *s += (s1 + s2 * 2.0 + s3 * 2.0 + s4) * (h / 6.0);
            }
        }
    }
    Some((residual, jac))
}

fn stage(s: &Option<DMatrix<f64>>, ds: &Option<DMatrix<f64>>, by: f64) -> Option<DMatrix<f64>> {
    match (s, ds) {
        (Some(s), Some(ds)) => Some(s + ds * by),
        _ => None,
    }
}

fn mean_square(residual: &DVector<f64>) -> f64 {
    residual.norm_squared() / residual.len().max(1) as f64
}

/// The simulation-model loss of `net` on `data` (mean squared normalised output error along
/// the model's own trajectory); infinite when the model diverges.
pub fn simulation_loss(net: &ReferenceMlp, data: &SimulationData) -> Result<f64, SimulationError> {
    check(net, data)?;
    Ok(rollout(net, data, false).map_or(f64::INFINITY, |(r, _)| mean_square(&r)))
}

/// The Jacobian `∂y/∂w` of what the objective compares (normalised outputs, or scaled
/// coordinates) along the model's trajectory (rows sample-major), or `None` when the model
/// diverges. Exposed for the finite-difference test
/// and for studies.
pub fn simulation_jacobian(
    net: &ReferenceMlp,
    data: &SimulationData,
) -> Result<Option<DMatrix<f64>>, SimulationError> {
    check(net, data)?;
    Ok(rollout(net, data, true).and_then(|(_, j)| j))
}

/// Train `net` as a simulation model on `data`, from its current weights, with
/// Levenberg–Marquardt. Without `validation` the net keeps the last (lowest-loss) weights; with
/// it, the weights whose simulation of the validation record is best (early stopping, as the
/// prediction model's training does). The report's `seed` is 0 (no initialisation happens
/// here: initialise first, for instance with [`super::initialise`]).
pub fn train_simulation(
    net: &mut ReferenceMlp,
    data: &SimulationData,
    validation: Option<&SimulationData>,
    options: &SimulationOptions,
) -> Result<RunReport, SimulationError> {
    check(net, data)?;
    if let Some(v) = validation {
        check(net, v)?;
    }
    let validate = |net: &ReferenceMlp| {
        validation.map(|v| rollout(net, v, false).map_or(f64::INFINITY, |(r, _)| mean_square(&r)))
    };
    let mut best_validation = validate(net);
    let mut validation_fails = 0;
    let settings = options.lm;
    let mut mu = settings.mu;
    let mut weights = DVector::from_vec(net.parameters());
    let evaluate = |net: &ReferenceMlp| rollout(net, data, true);
    let mut current = evaluate(net);
    let mut loss = current
        .as_ref()
        .map_or(f64::INFINITY, |(r, _)| mean_square(r));
    let scale = 2.0 / (data.input.len() * net.outputs()).max(1) as f64;
    let mut history = vec![EpochRecord {
        epoch: 0,
        train_loss: loss,
        validation_loss: best_validation,
        mu: Some(mu),
        gradient_norm: None,
    }];
    let (mut best_weights, mut best_epoch, mut best_train_loss) = (weights.clone(), 0, loss);
    let mut stop = StopReason::MaxEpochs;
    if !loss.is_finite() {
        stop = StopReason::Diverged { epoch: 0, loss };
    }
    let mut epoch = 0;
    while epoch < options.max_epochs && loss.is_finite() {
        if loss <= options.goal {
            stop = StopReason::Goal;
            break;
        }
        epoch += 1;
        let Some((residual, Some(jac))) = current.as_ref() else {
            break;
        };
        let jtj = jac.transpose() * jac;
        let jte = jac.transpose() * residual;
        let gradient_norm = scale * jte.norm();
        if gradient_norm < options.min_gradient {
            stop = StopReason::MinGradient;
            break;
        }
        let mut accepted = false;
        while mu <= settings.mu_max {
            if let Some(step) = solve::damped_cholesky_solve(&jtj, mu, &jte) {
                let trial = &weights + &step;
                net.set_parameters(trial.as_slice());
                if let Some(next) = evaluate(net) {
                    let trial_loss = mean_square(&next.0);
                    if trial_loss.is_finite() && trial_loss < loss {
                        weights = trial;
                        loss = trial_loss;
                        current = Some(next);
                        mu *= settings.mu_decrease;
                        accepted = true;
                        break;
                    }
                }
            }
            mu *= settings.mu_increase;
        }
        net.set_parameters(weights.as_slice());
        if !accepted {
            stop = StopReason::MuLimit;
            break;
        }
        let validation_loss = validate(net);
        history.push(EpochRecord {
            epoch,
            train_loss: loss,
            validation_loss,
            mu: Some(mu),
            gradient_norm: Some(gradient_norm),
        });
        match (validation_loss, best_validation) {
            (Some(v), Some(best)) if v >= best || v.is_nan() => {
                validation_fails += 1;
                if validation_fails >= options.max_validation_fails {
                    stop = StopReason::ValidationStop;
                    break;
                }
            }
            _ => {
                best_validation = validation_loss;
                validation_fails = 0;
                (best_weights, best_epoch, best_train_loss) = (weights.clone(), epoch, loss);
            }
        }
    }
    net.set_parameters(best_weights.as_slice());
    Ok(RunReport {
        seed: 0,
        history,
        stop,
        best_epoch,
        best_train_loss,
        best_validation_loss: best_validation,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::train::{initialise, Init, Samples};
    use neurocan_shared::model::Activation;

    /// A damped pendulum `q̈ = 2u − 4 sin q − 0.8 q̇`, recorded with its accelerations.
    fn recording(n: usize) -> (SimulationData, Samples) {
        let integrator = Integrator::new(0.01, 2).unwrap();
        let input: Vec<f64> = (0..n)
            .map(|k| (k as f64 * 0.05).sin() + 0.5 * (k as f64 * 0.013).sin())
            .collect();
        let f = |u: f64, q: f64, v: f64| 2.0 * u - 4.0 * q.sin() - 0.8 * v;
        let (mut q, mut v) = (0.1, 0.0);
        let mut rows = Vec::new();
        for &u in &input {
            rows.push([u, q, v, f(u, q, v)]);
            let h = integrator.internal_step();
            for _ in 0..integrator.substeps() {
                let (k1q, k1v) = (v, f(u, q, v));
                let (k2q, k2v) = (
                    v + h / 2.0 * k1v,
                    f(u, q + h / 2.0 * k1q, v + h / 2.0 * k1v),
                );
                let (k3q, k3v) = (
                    v + h / 2.0 * k2v,
                    f(u, q + h / 2.0 * k2q, v + h / 2.0 * k2v),
                );
                let (k4q, k4v) = (v + h * k3v, f(u, q + h * k3q, v + h * k3v));
                q += h / 6.0 * (k1q + 2.0 * k2q + 2.0 * k3q + k4q);
                v += h / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v);
            }
        }
        let samples = Samples {
            inputs: DMatrix::from_fn(n, 3, |k, c| rows[k][c]),
            targets: DMatrix::from_fn(n, 1, |k, _| rows[k][3]),
        };
        let data = SimulationData {
            order: ModelOrder::Second,
            input,
            initial_state: vec![0.1, 0.0],
            fitted: Fitted::Derivatives,
            targets: samples.targets.clone(),
            integrator,
        };
        (data, samples)
    }

    #[test]
    fn the_jacobian_matches_finite_differences() {
        let (derivatives, samples) = recording(60);
        let positions = SimulationData {
            fitted: Fitted::Positions,
            targets: samples.inputs.columns(1, 1).into_owned(),
            ..derivatives.clone()
        };
        for data in [derivatives, positions] {
            let mut net = ReferenceMlp::zeros(3, 3, 1, Activation::Tanh, true);
            initialise(&mut net, &samples, Init::NguyenWidrow, 3);
            let jac = simulation_jacobian(&net, &data).unwrap().unwrap();
            let w0 = net.parameters();
            // y = t − e, in the objective's units; t does not depend on the weights.
            let outputs = |net: &ReferenceMlp| {
                let (r, _) = rollout(net, &data, false).unwrap();
                r.iter().map(|e| -e).collect::<Vec<_>>()
            };
            let eps = 1e-6;
            for p in 0..w0.len() {
                let mut w = w0.clone();
                w[p] += eps;
                net.set_parameters(&w);
                let plus = outputs(&net);
                w[p] -= 2.0 * eps;
                net.set_parameters(&w);
                let minus = outputs(&net);
                net.set_parameters(&w0);
                for k in 0..plus.len() {
                    let numeric = (plus[k] - minus[k]) / (2.0 * eps);
                    let tolerance = 1e-5 * (1.0 + numeric.abs());
                    assert!(
                        (jac[(k, p)] - numeric).abs() < tolerance,
                        "{:?}, parameter {p}, sample {k}: {} vs {numeric}",
                        data.fitted,
                        jac[(k, p)]
                    );
                }
            }
        }
    }

    #[test]
    fn training_lowers_the_simulation_loss_and_keeps_the_shape_errors_named() {
        let (data, samples) = recording(200);
        let mut net = ReferenceMlp::zeros(3, 4, 1, Activation::Tanh, false);
        initialise(&mut net, &samples, Init::InputScaled, 1);
        let before = simulation_loss(&net, &data).unwrap();
        let start = net.clone();
        let report = train_simulation(
            &mut net,
            &data,
            None,
            &SimulationOptions {
                max_epochs: 20,
                ..SimulationOptions::default()
            },
        )
        .unwrap();
        let after = simulation_loss(&net, &data).unwrap();
        assert!(after <= report.best_train_loss * (1.0 + 1e-12));
        // Accepted steps only lower the loss, and the net holds the last accepted weights.
        assert!(after < before || !before.is_finite(), "{before} -> {after}");

        // With a validation record (a later stretch of the same plant), the kept weights are
        // the ones whose validation simulation was best of every epoch.
        let (longer, rows) = recording(300);
        let validation = SimulationData {
            input: longer.input[200..].to_vec(),
            initial_state: vec![rows.inputs[(200, 1)], rows.inputs[(200, 2)]],
            targets: rows.targets.rows(200, 100).into_owned(),
            ..longer
        };
        let mut net = start;
        let report = train_simulation(
            &mut net,
            &data,
            Some(&validation),
            &SimulationOptions {
                max_epochs: 20,
                max_validation_fails: 3,
                ..SimulationOptions::default()
            },
        )
        .unwrap();
        let kept = simulation_loss(&net, &validation).unwrap();
        let least = report
            .history
            .iter()
            .filter_map(|r| r.validation_loss)
            .fold(f64::INFINITY, f64::min);
        assert_eq!(report.best_validation_loss, Some(kept));
        assert_eq!(kept, least, "{:?}", report.history);
        let wrong = ReferenceMlp::zeros(2, 4, 1, Activation::Tanh, false);
        assert_eq!(
            simulation_loss(&wrong, &data),
            Err(SimulationError::Shape {
                what: "the number of net inputs",
                found: 2,
                expected: 3
            })
        );
    }
}
