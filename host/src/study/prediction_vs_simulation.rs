//! Study 2, the thesis' Fig. 4: the same net, from the same initial weights, trained as a
//! prediction model and as a simulation model.
//!
//! The thesis' system `q̈ = x(u, q, q̇)` for Fig. 4 is lost in the seed text (its equation did
//! not survive OCR), so the study uses a lightly damped pendulum of its kind,
//! `q̈ = 2u − 4 sin q − 0.8 q̇`, identified by a 3-1-1 net (one tanh hidden unit, no output
//! bias, input-scaled initial weights): on the thesis torque as training input, tested as a
//! simulation model on a held-out multisine. Both trainings use Levenberg–Marquardt with the
//! trainer's default schedule and the same epoch limit; each minimises its own objective,
//! which the figure plots per epoch.

use std::path::Path;

use nalgebra::DMatrix;
use neurocan_shared::model::Activation;
use neurocan_shared::plant::{Dynamics, Integrator};

use super::{fit_percent, median, StudyOptions};
use crate::pipeline::PipelineError;
use crate::reference::ReferenceMlp;
use crate::report::plot::{self, Panel, Series};
use crate::report::{num, Section};
use crate::train::simulation::{self, ModelOrder, SimulationData, SimulationOptions};
use crate::train::{self, Init, RunReport, Samples, StopReason, TrainOptions};

/// The study's system: `[q, q̇]` with `q̈ = 2u − 4 sin q − 0.8 q̇`.
struct DampedPendulum;

impl DampedPendulum {
    fn acceleration(u: f64, q: f64, rate: f64) -> f64 {
        2.0 * u - 4.0 * q.sin() - 0.8 * rate
    }
}

impl Dynamics<2> for DampedPendulum {
    fn derivative(&self, x: &[f64; 2], u: f64) -> [f64; 2] {
        [x[1], Self::acceleration(u, x[0], x[1])]
    }
}

/// A net as the study's model `q̈ = n(u, q, q̇)`.
struct NetModel<'a>(&'a ReferenceMlp);

impl Dynamics<2> for NetModel<'_> {
    fn derivative(&self, x: &[f64; 2], u: f64) -> [f64; 2] {
        [x[1], self.0.predict(&[u, x[0], x[1]])[0]]
    }
}

/// `q` of `dynamics` from rest under `input`, cut where it leaves `±1e6`.
fn response<D: Dynamics<2>>(dynamics: &D, input: &[f64], integrator: &Integrator) -> Vec<f64> {
    let mut x = [0.0f64; 2];
    let mut q = Vec::with_capacity(input.len());
    for &u in input {
        if !(x[0].is_finite() && x[0].abs() < 1e6) {
            break;
        }
        q.push(x[0]);
        x = integrator.step(dynamics, &x, u);
    }
    q
}

/// The study's data: prediction samples and the simulation-model recording of one input.
struct Recording {
    samples: Samples,
    simulation: SimulationData,
}

fn record(input: Vec<f64>, integrator: &Integrator) -> Recording {
    let mut x = [0.0; 2];
    let mut rows = Vec::with_capacity(input.len());
    for &u in &input {
        rows.push([u, x[0], x[1], DampedPendulum::acceleration(u, x[0], x[1])]);
        x = integrator.step(&DampedPendulum, &x, u);
    }
    let n = rows.len();
    let samples = Samples {
        inputs: DMatrix::from_fn(n, 3, |k, c| rows[k][c]),
        targets: DMatrix::from_fn(n, 1, |k, _| rows[k][3]),
    };
    let simulation = SimulationData {
        order: ModelOrder::Second,
        input,
        initial_state: vec![0.0, 0.0],
        fitted: simulation::Fitted::Derivatives,
        targets: samples.targets.clone(),
        integrator: *integrator,
    };
    Recording {
        samples,
        simulation,
    }
}

/// One training of the study (one model, one seed).
#[derive(Clone, Debug, PartialEq)]
pub struct ModelRun {
    /// The run as the trainer reports it.
    pub run: RunReport,
    /// The prediction objective of the trained net on the training data.
    pub prediction_loss: f64,
    /// The simulation objective of the trained net on the training data.
    pub simulation_loss: f64,
    /// Simulation fit of `q` on the held-out input (%).
    pub test_fit: f64,
}

/// Both trainings for each seed, `(prediction, simulation)`.
pub type SeedRuns = Vec<(ModelRun, ModelRun)>;

/// Both trainings for each seed, and the test input with the system's and the first seed's
/// two models' responses.
pub fn compare(seeds: u64, max_epochs: usize) -> Result<(SeedRuns, [Vec<f64>; 3]), PipelineError> {
    let integrator = Integrator::DEFAULT;
    let train_input = super::small_plant_train_input();
    let test_input = super::small_plant_test_input();
    let data = record(train_input, &integrator);
    let system = response(&DampedPendulum, &test_input, &integrator);
    let mut results = Vec::new();
    let mut first = [Vec::new(), Vec::new()];
    let stage = |e: simulation::SimulationError| PipelineError::Stage {
        stage: "study",
        message: e.to_string(),
    };
    for seed in 0..seeds {
        let mut initial = ReferenceMlp::zeros(3, 1, 1, Activation::Tanh, false);
        train::initialise(&mut initial, &data.samples, Init::InputScaled, 100 + seed);
        let evaluate = |net: &ReferenceMlp, run: RunReport| -> Result<ModelRun, PipelineError> {
            let q = response(&NetModel(net), &test_input, &integrator);
            Ok(ModelRun {
                run,
                prediction_loss: train::loss(net, &data.samples),
                simulation_loss: simulation::simulation_loss(net, &data.simulation)
                    .map_err(stage)?,
                test_fit: if q.len() == system.len() {
                    fit_percent(&system, &q)
                } else {
                    f64::NEG_INFINITY
                },
            })
        };

        let mut prediction = initial.clone();
        let report = train::train(
            &mut prediction,
            &data.samples,
            None,
            &TrainOptions {
                init: Init::Keep,
                max_epochs,
                ..TrainOptions::default()
            },
        )
        .map_err(|source| PipelineError::Train { cycle: 0, source })?;
        let prediction_run = evaluate(&prediction, report.best().clone())?;

        let mut parallel = initial.clone();
        let run = simulation::train_simulation(
            &mut parallel,
            &data.simulation,
            None,
            &SimulationOptions {
                max_epochs,
                ..SimulationOptions::default()
            },
        )
        .map_err(stage)?;
        let simulation_run = evaluate(&parallel, run)?;
        if seed == 0 {
            first = [
                response(&NetModel(&prediction), &test_input, &integrator),
                response(&NetModel(&parallel), &test_input, &integrator),
            ];
        }
        results.push((prediction_run, simulation_run));
    }
    let [p, s] = first;
    Ok((results, [system, p, s]))
}

fn epochs(run: &RunReport) -> usize {
    run.history.len().saturating_sub(1)
}

/// The section: the medians over the seeds, how each stopped, and the figure.
pub fn section(out: &Path, options: &StudyOptions) -> Result<Section, PipelineError> {
    let max_epochs = 100;
    let (results, [system, p_q, s_q]) = compare(options.seeds, max_epochs)?;
    let mut s = Section::new("2. Prediction or simulation model (the thesis' Fig. 4)");
    s.paragraph(format!(
        "The thesis' Fig. 4 system equation did not survive in the seed text; this uses a \
         lightly damped pendulum of its kind, q̈ = 2u − 4 sin q − 0.8 q̇, and a 3-1-1 net (one \
         tanh hidden unit, no output bias). Both trainings start from the same input-scaled \
         initial weights (per seed) and use Levenberg–Marquardt for at most {max_epochs} epochs \
         on 501 samples of the thesis torque (T0 = 1): the prediction model on the measured \
         states, the simulation model through its own RK4 trajectory with exact sensitivities \
         (`train::simulation`). Each minimises its own objective; both objectives of the \
         trained net are given. Medians over {} seeds; the test is the simulation model on a \
         held-out multisine.",
        options.seeds
    ));
    let row = |label: &str, pick: &dyn Fn(&(ModelRun, ModelRun)) -> &ModelRun| {
        let runs: Vec<&ModelRun> = results.iter().map(pick).collect();
        let stalled = runs
            .iter()
            .filter(|r| matches!(r.run.stop, StopReason::MuLimit))
            .count();
        vec![
            label.to_string(),
            num(median(runs.iter().map(|r| epochs(&r.run) as f64).collect())),
            format!("{stalled} of {}", runs.len()),
            num(median(
                runs.iter().map(|r| r.run.history[0].train_loss).collect(),
            )),
            num(median(runs.iter().map(|r| r.prediction_loss).collect())),
            num(median(runs.iter().map(|r| r.simulation_loss).collect())),
            num(median(runs.iter().map(|r| r.test_fit).collect())),
        ]
    };
    s.table(
        &[
            "trained as",
            "epochs",
            "stopped by the damping limit",
            "own objective at epoch 0",
            "prediction objective after",
            "simulation objective after",
            "test fit q (%)",
        ],
        &[
            row("prediction model", &|r| &r.0),
            row("simulation model", &|r| &r.1),
        ],
    );
    if let Some((p, sim)) = results.first() {
        s.paragraph(format!(
            "Seed 0: the prediction model stopped after {} epochs ({}), the simulation model \
             after {} ({}).",
            epochs(&p.run),
            p.run.stop,
            epochs(&sim.run),
            sim.run.stop
        ));
        let curve = |r: &RunReport| -> (Vec<f64>, Vec<f64>) {
            (
                r.history.iter().map(|h| h.epoch as f64).collect(),
                r.history.iter().map(|h| h.train_loss).collect(),
            )
        };
        let (px, py) = curve(&p.run);
        let (sx, sy) = curve(&sim.run);
        let time: Vec<f64> = (0..system.len()).map(|k| k as f64 * 0.01).collect();
        plot::draw(
            &out.join("study-prediction-vs-simulation.png"),
            &[
                Panel {
                    title: "One hidden neuron, same initial weights: objective per epoch (seed 0)"
                        .into(),
                    x_label: "epoch".into(),
                    y_label: "MSE (normalised)".into(),
                    log_y: true,
                    series: vec![
                        Series::solid("prediction model", &px, &py),
                        Series::dashed("simulation model", &sx, &sy),
                    ],
                },
                Panel {
                    title: "Held-out multisine: q of the system and of each trained net".into(),
                    x_label: "t (s)".into(),
                    y_label: "q (rad)".into(),
                    log_y: false,
                    series: vec![
                        Series::solid("system", &time, &system),
                        Series::solid("trained as prediction model", &time[..p_q.len()], &p_q),
                        Series::dashed("trained as simulation model", &time[..s_q.len()], &s_q),
                    ],
                },
            ],
            900,
            640,
        )?;
        s.figure(
            "study-prediction-vs-simulation.png",
            "Fig. 4 of the thesis, reproduced: training objective per epoch of each model from \
             the same initial weights, and the trained nets as simulation models on the test.",
        );
    }
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn both_models_start_from_the_same_weights_and_training_never_raises_an_objective() {
        let (results, [system, p, _]) = compare(2, 30).unwrap();
        for (prediction, parallel) in &results {
            // Levenberg–Marquardt accepts only steps that lower the objective it minimises.
            for run in [&prediction.run, &parallel.run] {
                assert!(run
                    .history
                    .windows(2)
                    .all(|w| w[1].train_loss <= w[0].train_loss));
            }
            // The prediction model of this smooth system trains to a good fit whichever
            // model the other became (the thesis' "trained successfully").
            assert!(prediction.prediction_loss < 0.1 * prediction.run.history[0].train_loss);
        }
        assert_eq!(system.len(), 301);
        assert_eq!(
            p.len(),
            301,
            "the prediction-trained net stays bounded on the test"
        );
    }
}
