//! The default experiment, end to end: `neurocan train --config FILE` and `cargo xtask
//! train` run [`run`], which runs the [`STAGES`] in order on one [`Context`].
//!
//! **Adding a stage** (controllers, for example): write `fn my_stage(ctx: &mut Context) ->
//! Result<(), PipelineError>`, read what earlier stages left (`ctx.identification`: the
//! identified net, its model file and the data), append a report [`Section`] with
//! `ctx.report.push(…)`, write files under `ctx.out_dir`, and add one line to [`STAGES`].
//! A stage's own settings go in the config's `[control]` table (kept raw as
//! [`ExperimentConfig::control`], for the stage to parse).
//!
//! The identification stage does what the thesis' Sections I–II describe: for each training
//! cycle it excites the plant with the thesis torque at that cycle's amplitude `T0`, splits
//! the record into contiguous train/validation/test blocks, trains the 5-H-2 identifier as
//! a prediction model with Levenberg–Marquardt (cycle 1 from input-scaled weights with
//! seeded restarts, later cycles warm-started from the previous one; with
//! `training.cumulative`, the default, each cycle trains on every training block so far and
//! early-stops on every validation block so far), and tests it one-step
//! and as a simulation model on a held-out input, through the firmware's f32 net. Every
//! cycle's model file is kept (`identifier-cycle-N.ncan`).
//!
//! **Which cycle's net is the identified one** (`identifier.ncan`, [`Identification::net`],
//! what later stages use): the cycle whose net simulates the held-out input best, ranked by
//! the worse of its two angle fits ([`identify::best_simulating`]; a simulation that diverges
//! never wins, a tie goes to the later cycle). Not the last cycle: a warm-started cycle trains
//! on its own, larger excitation only and can simulate the held-out input worse than an
//! earlier one. The report's table gives every cycle's held-out fit per angle and names the
//! kept cycle. The held-out input thus both chooses the net and reports its fit, so the kept
//! fit is the best of the cycles, not an independent estimate of it.
//!
//! Deterministic for a seed: every random choice derives from [`ExperimentConfig::seed`].

use std::path::{Path, PathBuf};
use std::time::Instant;

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use neurocan_shared::plant::{FurutaPendulum, Integrator};
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::data::{self, Measurement, Split, Trajectory};
use crate::identify::{self, FirmwareIdentifier, Fit, SimulationTest};
use crate::plant::{self, PlantError};
use crate::reference::ReferenceMlp;
use crate::report::plot::{self, FigureFormat, Panel, Series};
use crate::report::{num, Report, Section};
use crate::signals::Signal;
use crate::train::{self, Init, Optimizer, TrainOptions, TrainReport};

/// The checked-in default configuration (`host/configs/default.toml`).
pub const DEFAULT_CONFIG: &str = include_str!("../configs/default.toml");

/// Why the pipeline stopped.
#[derive(Debug, Error)]
pub enum PipelineError {
    /// The configuration is invalid.
    #[error("{origin}: {message}")]
    Config {
        /// The config file (or `default config`).
        origin: String,
        /// What is wrong, naming the field.
        message: String,
    },
    /// The plant cannot be built.
    #[error(transparent)]
    Plant(#[from] PlantError),
    /// A file cannot be written or read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// Training cannot start.
    #[error("cycle {cycle}: {source}")]
    Train {
        /// Training cycle (1-based).
        cycle: usize,
        /// Why.
        source: train::TrainError,
    },
    /// Training diverged; the best weights so far were saved.
    #[error("cycle {cycle}: {reason}; model saved to {model}")]
    Diverged {
        /// Training cycle (1-based).
        cycle: usize,
        /// The trainer's message.
        reason: train::StopReason,
        /// Where the best weights are.
        model: PathBuf,
    },
    /// The firmware cannot run the model.
    #[error(transparent)]
    Firmware(#[from] identify::FirmwareError),
    /// A plot failed.
    #[error(transparent)]
    Plot(#[from] plot::PlotError),
    /// The run finished but failed its checks (see [`Warning`]); the report was written.
    #[error("the run failed its checks ({}); see the banner of {report} (set `failures_expected = true` if this is expected)", failures.join("; "))]
    Checks {
        /// The report.
        report: PathBuf,
        /// Every fatal warning.
        failures: Vec<String>,
    },
    /// A later stage failed.
    #[error("stage {stage}: {message}")]
    Stage {
        /// The stage's name.
        stage: &'static str,
        /// What went wrong.
        message: String,
    },
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> PipelineError + '_ {
    move |source| PipelineError::Io {
        path: path.to_owned(),
        source,
    }
}

/// Which plant.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlantConfig {
    /// A built-in Furuta set.
    pub name: String,
    /// A parameter file over it (relative to the config file).
    pub params: Option<PathBuf>,
}

impl Default for PlantConfig {
    fn default() -> Self {
        Self {
            name: neurocan_shared::plant::DEFAULT_PLANT.to_owned(),
            params: None,
        }
    }
}

/// How data are generated and split.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct DataConfig {
    /// Seconds per sample (thesis: 0.01).
    pub sample_period: f64,
    /// RK4 steps per sample.
    pub substeps: u32,
    /// Initial state `[α, β, α̇, β̇]` of every record (β = π hangs down).
    pub x0: [f64; 4],
    /// Training block per cycle (thesis: 501).
    pub train_samples: usize,
    /// Validation block per cycle (early stopping).
    pub validation_samples: usize,
    /// Test block per cycle (one-step test).
    pub test_samples: usize,
    /// Noise and quantisation added to every record.
    pub measurement: Measurement,
    /// Identify from a rig's logs instead of the simulated plant (see
    /// `crate::data::recorded`); one training cycle per file.
    pub recorded: Option<crate::data::recorded::RecordedConfig>,
}

impl Default for DataConfig {
    fn default() -> Self {
        Self {
            sample_period: 0.01,
            substeps: 10,
            x0: [0.0, std::f64::consts::PI, 0.0, 0.0],
            train_samples: 501,
            validation_samples: 150,
            test_samples: 150,
            measurement: Measurement::default(),
            recorded: None,
        }
    }
}

/// The excitation of the training cycles.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct ExcitationConfig {
    /// The signal; its amplitude is replaced by each cycle's `T0` and its seed by
    /// `seed + cycle`.
    pub signal: Signal,
    /// `T0` per training cycle (thesis, Table 2).
    pub amplitudes: Vec<f64>,
}

impl Default for ExcitationConfig {
    fn default() -> Self {
        Self {
            signal: Signal::thesis(1.0, 0),
            amplitudes: vec![2.0, 4.0, 6.0, 8.0, 10.0],
        }
    }
}

/// The held-out input for the simulation-model test.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct TestConfig {
    /// The signal (thesis: amplitude 6 N·m).
    pub signal: Signal,
    /// Its length in samples.
    pub samples: usize,
}

impl Default for TestConfig {
    fn default() -> Self {
        Self {
            signal: Signal::thesis(6.0, 99),
            samples: 501,
        }
    }
}

/// The identifier's shape.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct NetworkConfig {
    /// Hidden tanh units (firmware builds: 5, 20, 40, 100).
    pub hidden: usize,
    /// Output bias (thesis: none).
    pub output_bias: bool,
}

impl Default for NetworkConfig {
    fn default() -> Self {
        Self {
            hidden: 40,
            output_bias: false,
        }
    }
}

/// Training settings.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainingConfig {
    /// The optimiser (`{ method = "levenberg-marquardt" }`, …).
    pub optimizer: Optimizer,
    /// Initial weights of cycle 1.
    pub init: Init,
    /// Epoch limit per run.
    pub max_epochs: usize,
    /// Seeded runs of cycle 1.
    pub restarts: usize,
    /// Early-stopping patience.
    pub max_validation_fails: usize,
    /// Loss goal.
    pub goal: f64,
    /// Divergence threshold (multiple of the initial loss).
    pub divergence_factor: f64,
    /// Which model the identifier is trained as.
    pub model: TrainingModel,
    /// Epoch limit of each simulation-model training (`model` other than `prediction`).
    pub simulation_epochs: usize,
    /// What simulation-model training compares: `angles` (the measured coordinates, no
    /// derivative filter involved: the choice for a rig's log) or `accelerations`.
    pub simulation_fit: SimulationFit,
    /// Each cycle's prediction-model training uses every training block so far (and
    /// early-stops on every validation block so far), not its own cycle's alone, so a
    /// warm-started cycle does not forget the smaller swings of the earlier ones.
    pub cumulative: bool,
}

/// What simulation-model training compares with the data.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum SimulationFit {
    /// The model's angles with the measured angles.
    Angles,
    /// The net's accelerations at the model's states with the measured (or derived) ones.
    Accelerations,
}

/// Which model the identifier is trained as (the thesis' Section II).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum TrainingModel {
    /// Prediction (series-parallel) model on the measured states: the thesis' choice.
    Prediction,
    /// Simulation (parallel) model from the initial weights, no prediction training: the
    /// thesis' Fig. 4 case (`crate::train::simulation`).
    Simulation,
    /// Each cycle trained as a prediction model, then refined as a simulation model on the
    /// same training block.
    PredictionThenSimulation,
}

impl TrainingModel {
    /// A phrase for reports.
    pub fn describe(self) -> &'static str {
        match self {
            Self::Prediction => "as a prediction model",
            Self::Simulation => "as a simulation model from the initial weights",
            Self::PredictionThenSimulation => {
                "as a prediction model, then refined as a simulation model"
            }
        }
    }
}

impl Default for TrainingConfig {
    fn default() -> Self {
        let t = TrainOptions::default();
        Self {
            optimizer: t.optimizer,
            init: t.init,
            max_epochs: 1000,
            restarts: 3,
            max_validation_fails: t.max_validation_fails,
            goal: t.goal,
            divergence_factor: t.divergence_factor,
            model: TrainingModel::Prediction,
            simulation_epochs: 50,
            simulation_fit: SimulationFit::Angles,
            cumulative: true,
        }
    }
}

/// The `[report]` table: how the report is written.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct ReportConfig {
    /// Image format of the line charts: `"png"` (default) or `"svg"` (`neurocan train
    /// --figures` overrides it). Maps and robot scenes are PNG either way.
    pub figures: FigureFormat,
}

impl ReportConfig {
    /// The file name of the figure `stem` in the configured format.
    pub fn figure(&self, stem: &str) -> String {
        self.figures.file(stem)
    }
}

/// The whole experiment (the TOML file of `neurocan train --config`).
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct ExperimentConfig {
    /// Seed of everything random.
    pub seed: u64,
    /// Output folder (relative to the working directory).
    pub output_dir: PathBuf,
    /// The plant.
    pub plant: PlantConfig,
    /// Data generation.
    pub data: DataConfig,
    /// Training-cycle excitation.
    pub excitation: ExcitationConfig,
    /// Held-out test input.
    pub test: TestConfig,
    /// The identifier.
    pub network: NetworkConfig,
    /// Training.
    pub training: TrainingConfig,
    /// Settings of the control stage, kept raw for it to parse.
    pub control: toml::Table,
    /// Settings of the demos stage (`crate::demo::pipeline_stage`), kept raw for it to parse.
    pub demos: toml::Table,
    /// How the report is written.
    pub report: ReportConfig,
    /// Whether a run whose checks fail (every controller falls, a net with fewer training
    /// samples than weights) is expected: then the report still carries the warning banner,
    /// but `neurocan train` exits 0.
    pub failures_expected: bool,
    /// Directory relative paths in the file are resolved against.
    #[serde(skip)]
    pub base_dir: PathBuf,
    /// Where the config came from (for messages).
    #[serde(skip)]
    pub origin: String,
}

impl Default for ExperimentConfig {
    fn default() -> Self {
        Self {
            seed: 1,
            output_dir: PathBuf::from("out"),
            plant: PlantConfig::default(),
            data: DataConfig::default(),
            excitation: ExcitationConfig::default(),
            test: TestConfig::default(),
            network: NetworkConfig::default(),
            training: TrainingConfig::default(),
            control: toml::Table::new(),
            demos: toml::Table::new(),
            report: ReportConfig::default(),
            failures_expected: false,
            base_dir: PathBuf::from("."),
            origin: "default config".into(),
        }
    }
}

/// Largest sample count of any data set or experiment a config may ask for.
pub const MAX_SAMPLES: usize = 100_000;
/// Largest number of training cycles (excitation amplitudes) a config may ask for.
pub const MAX_CYCLES: usize = 100;

impl ExperimentConfig {
    /// Parse TOML text (`origin` names it in errors) and check every field.
    pub fn parse(text: &str, origin: &str, base_dir: &Path) -> Result<Self, PipelineError> {
        let mut config: Self = toml::from_str(text).map_err(|e| PipelineError::Config {
            origin: origin.to_owned(),
            message: e.to_string(),
        })?;
        config.base_dir = base_dir.to_owned();
        config.origin = origin.to_owned();
        config.validate()?;
        Ok(config)
    }

    /// Read and check a config file.
    pub fn from_file(path: &Path) -> Result<Self, PipelineError> {
        let text = std::fs::read_to_string(path).map_err(io(path))?;
        let base = path.parent().unwrap_or(Path::new(".")).to_owned();
        Self::parse(&text, &path.display().to_string(), &base)
    }

    /// The checked-in default experiment.
    pub fn default_file() -> Self {
        // The embedded file is tested to parse; fall back to the code defaults regardless.
        Self::parse(
            DEFAULT_CONFIG,
            "host/configs/default.toml",
            Path::new("host/configs"),
        )
        .unwrap_or_default()
    }

    /// The report's last section: the configuration this run used, every default filled in,
    /// as TOML a later run can take as its `--config` (with `--seed` and `--figures` applied).
    pub fn resolved_section(&self) -> Section {
        let mut s = Section::new("Resolved configuration");
        match toml::to_string(self) {
            Ok(text) => {
                s.paragraph(format!(
                    "From `{}`, with every default filled in (relative paths are relative to \
                     that file's folder):",
                    plant::artefact_name(Path::new(&self.origin)),
                ));
                s.paragraph(format!("```toml\n{}```", text));
            }
            Err(e) => {
                s.paragraph(format!(
                    "The configuration could not be written as TOML: {e}."
                ));
            }
        }
        s
    }

    fn bad(&self, field: &str, problem: impl std::fmt::Display) -> PipelineError {
        PipelineError::Config {
            origin: self.origin.clone(),
            message: format!("field `{field}` {problem}"),
        }
    }

    /// Semantic checks; every error names the field.
    pub fn validate(&self) -> Result<(), PipelineError> {
        if neurocan_shared::plant::furuta_set(&self.plant.name).is_none() {
            return Err(self.bad(
                "plant.name",
                format!(
                    "`{}` is not a pendulum parameter set (known: {})",
                    self.plant.name,
                    plant::plant_names()
                        .into_iter()
                        .filter(|n| *n != plant::FIRST_ORDER)
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            ));
        }
        let d = &self.data;
        Integrator::new(d.sample_period, d.substeps).map_err(|e| match e {
            neurocan_shared::plant::StepError::SamplePeriod => {
                self.bad("data.sample_period", "must be positive and finite")
            }
            _ => self.bad("data.substeps", "must be at least 1"),
        })?;
        if !d.x0.iter().all(|v| v.is_finite()) {
            return Err(self.bad("data.x0", "must be finite"));
        }
        if d.train_samples < 2 {
            return Err(self.bad("data.train_samples", "must be at least 2"));
        }
        // Sizes are bounded before anything is allocated (the identifier's Jacobian is
        // samples × weights f64 values).
        for (field, n) in [
            ("data.train_samples", d.train_samples),
            ("data.validation_samples", d.validation_samples),
            ("data.test_samples", d.test_samples),
            ("test.samples", self.test.samples),
        ] {
            if n > MAX_SAMPLES {
                return Err(self.bad(field, format!("{n} is above the limit of {MAX_SAMPLES}")));
            }
        }
        if self.excitation.amplitudes.len() > MAX_CYCLES {
            return Err(self.bad(
                "excitation.amplitudes",
                format!(
                    "{} cycles, at most {MAX_CYCLES}",
                    self.excitation.amplitudes.len()
                ),
            ));
        }
        if d.test_samples == 0 {
            return Err(self.bad("data.test_samples", "must be at least 1"));
        }
        d.measurement
            .validate()
            .map_err(|m| self.bad("data.measurement", m))?;
        if let Some(r) = &d.recorded {
            r.validate().map_err(|e| self.bad("data.recorded", e))?;
        }
        if self.excitation.amplitudes.is_empty() {
            return Err(self.bad("excitation.amplitudes", "needs at least one training cycle"));
        }
        if !self.excitation.amplitudes.iter().all(|a| a.is_finite()) {
            return Err(self.bad("excitation.amplitudes", "must be finite"));
        }
        self.excitation
            .signal
            .validate()
            .map_err(|e| self.bad("excitation.signal", e))?;
        self.test
            .signal
            .validate()
            .map_err(|e| self.bad("test.signal", e))?;
        if self.test.samples < 2 {
            return Err(self.bad("test.samples", "must be at least 2"));
        }
        if !identify::FIRMWARE_HIDDEN_SIZES.contains(&self.network.hidden) {
            return Err(self.bad(
                "network.hidden",
                format!(
                    "must be one the firmware is built for: {:?}",
                    identify::FIRMWARE_HIDDEN_SIZES
                ),
            ));
        }
        if self.training.init == Init::Keep {
            return Err(self.bad("training.init", "must be input-scaled or nguyen-widrow"));
        }
        if self.training.max_epochs == 0 {
            return Err(self.bad("training.max_epochs", "must be at least 1"));
        }
        if self.training.model != TrainingModel::Prediction && self.training.simulation_epochs == 0
        {
            return Err(self.bad(
                "training.simulation_epochs",
                "must be at least 1 when the model is trained as a simulation model",
            ));
        }
        let options = self.train_options(Init::InputScaled, 0);
        let probe = identify::new_identifier(1, false);
        let samples = train::Samples::new(
            nalgebra::DMatrix::zeros(1, 5),
            nalgebra::DMatrix::zeros(1, 2),
        )
        .map_err(|e| self.bad("training", e))?;
        // Option checks only (zero epochs are not run: max_epochs is validated above).
        let mut net = probe;
        train::train(
            &mut net,
            &samples,
            None,
            &TrainOptions {
                max_epochs: 0,
                ..options
            },
        )
        .map_err(|e| self.bad("training", e))?;
        Ok(())
    }

    /// The trainer options for a cycle.
    pub fn train_options(&self, init: Init, cycle: usize) -> TrainOptions {
        let t = &self.training;
        TrainOptions {
            optimizer: t.optimizer,
            init,
            max_epochs: t.max_epochs,
            goal: t.goal,
            max_validation_fails: t.max_validation_fails,
            restarts: t.restarts,
            seed: self.seed.wrapping_mul(1000).wrapping_add(cycle as u64),
            divergence_factor: t.divergence_factor,
            ..TrainOptions::default()
        }
    }

    /// The integrator of the data.
    pub fn integrator(&self) -> Integrator {
        Integrator::new(self.data.sample_period, self.data.substeps).unwrap_or_default()
    }
}

/// One training cycle's results.
#[derive(Clone, Debug)]
pub struct CycleResult {
    /// Cycle number, 1-based.
    pub cycle: usize,
    /// Its `T0` (NaN for a recorded cycle).
    pub amplitude: f64,
    /// Where its data come from: `T0 …` (simulated) or `recorded FILE`.
    pub source: String,
    /// The record, split.
    pub data: Split,
    /// The trainer's report (prediction-model training; zero epochs when the model is
    /// trained as a simulation model only).
    pub report: TrainReport,
    /// The simulation-model training, when the config asks for it.
    pub simulation_training: Option<train::RunReport>,
    /// The net after the cycle.
    pub net: ReferenceMlp,
    /// Its model file.
    pub model_file: PathBuf,
    /// CRC-32 of the model file.
    pub model_crc: u32,
    /// One-step accuracy of `α̈, β̈` on the cycle's test block (firmware net).
    pub one_step_test: Fit,
    /// Simulation-model test on the held-out input (firmware net).
    pub simulation: SimulationTest,
}

/// What the identification stage leaves for later stages.
#[derive(Clone, Debug)]
pub struct Identification {
    /// The identified net (the kept cycle's, see the module doc), f64.
    pub net: ReferenceMlp,
    /// Its model file bytes.
    pub model_bytes: Vec<u8>,
    /// Where they were written (`identifier.ncan`).
    pub model_path: PathBuf,
    /// Every cycle.
    pub cycles: Vec<CycleResult>,
    /// Index into `cycles` of the kept cycle (the best-simulating one, see the module doc).
    pub kept: usize,
    /// The plant's response to the held-out test input.
    pub test_plant: Trajectory,
}

impl Identification {
    /// The kept cycle, whose net is [`Identification::net`] (none if no cycle ran).
    pub fn kept_cycle(&self) -> Option<&CycleResult> {
        self.cycles.get(self.kept)
    }
}

/// The index of the cycle to keep: the best held-out simulation, ranked by the worse angle
/// fit ([`identify::best_simulating`]).
pub fn kept_cycle_index(cycles: &[CycleResult]) -> Option<usize> {
    let scores: Vec<f64> = cycles
        .iter()
        .map(|c| c.simulation.worst_angle_fit())
        .collect();
    identify::best_simulating(&scores)
}

/// Everything the stages share.
pub struct Context {
    /// The configuration.
    pub config: ExperimentConfig,
    /// The output folder.
    pub out_dir: PathBuf,
    /// The report being written.
    pub report: Report,
    /// The plant.
    pub plant: FurutaPendulum,
    /// Its description.
    pub plant_description: String,
    /// The integrator (data rate, internal step).
    pub integrator: Integrator,
    /// Set by the identification stage.
    pub identification: Option<Identification>,
    /// The control stage's result rows, nominal and robustness (empty until it ran).
    pub control_rows: Vec<crate::control::experiment::ResultRow>,
    /// Show progress bars.
    pub progress: bool,
    /// When the run started.
    pub started: Instant,
    /// What the stages found wrong with the run, for the report's banner.
    pub warnings: Vec<Warning>,
    /// One line per finding for the report's opening summary (stages add theirs).
    pub summary: Vec<String>,
}

/// A finding a stage reports at the top of the report.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Warning {
    /// The run failed its checks: `neurocan train` exits non-zero unless the config says
    /// `failures_expected = true`.
    pub fatal: bool,
    /// What is wrong, in one sentence naming the stage and the figure.
    pub message: String,
}

impl Context {
    /// Record a warning (`fatal`: the run fails its checks).
    pub fn warn(&mut self, fatal: bool, message: impl Into<String>) {
        self.warnings.push(Warning {
            fatal,
            message: message.into(),
        });
    }

    /// A fatal warning if a net with `weights` weights was trained on fewer samples.
    pub fn check_samples(&mut self, net: &str, samples: usize, weights: usize) {
        if samples < weights {
            self.warn(
                true,
                format!(
                    "{net} was trained on {samples} samples, fewer than its {weights} weights: \
                     it is underdetermined and its fit says nothing"
                ),
            );
        }
    }
}

/// A pipeline stage.
pub type Stage = fn(&mut Context) -> Result<(), PipelineError>;

/// The stages `neurocan train` runs, in order. Add a stage here (see the module doc).
pub const STAGES: &[(&str, Stage)] = &[
    ("identify", identify_stage),
    ("control", crate::control::pipeline_stage::control_stage),
    ("demos", crate::demo::pipeline_stage),
    ("findings", crate::findings::findings_stage),
];

/// Run every stage and write the report; returns the context with everything computed.
pub fn run(
    config: ExperimentConfig,
    out_dir: &Path,
    progress: bool,
) -> Result<Context, PipelineError> {
    let mut ctx = Context::new(config, out_dir, progress)?;
    for (_, stage) in STAGES {
        let result = stage(&mut ctx);
        if let Err(e) = result {
            // Keep what was done: the report up to the failure, then the error.
            ctx.warn(true, format!("the run stopped: {e}"));
            let mut s = Section::new("Stopped");
            s.paragraph(format!("The run stopped: {e}"));
            ctx.report.push(s);
            ctx.finish()?;
            return Err(e);
        }
    }
    ctx.finish()?;
    let fatal: Vec<String> = ctx
        .warnings
        .iter()
        .filter(|w| w.fatal)
        .map(|w| w.message.clone())
        .collect();
    if !fatal.is_empty() && !ctx.config.failures_expected {
        return Err(PipelineError::Checks {
            report: ctx.out_dir.join("report.md"),
            failures: fatal,
        });
    }
    Ok(ctx)
}

impl Context {
    /// Build the plant and the output folder.
    pub fn new(
        config: ExperimentConfig,
        out_dir: &Path,
        progress: bool,
    ) -> Result<Self, PipelineError> {
        config.validate()?;
        let params = config
            .plant
            .params
            .as_ref()
            .map(|p| config.base_dir.join(p));
        let (plant, plant_description) =
            plant::furuta(Some(&config.plant.name), params.as_deref())?;
        std::fs::create_dir_all(out_dir).map_err(io(out_dir))?;
        let mut report = Report::new("NeuroCAN experiment report");
        report.preamble = format!(
            "Produced by `neurocan train` ({} v{}) from {}, seed {}.",
            env!("CARGO_PKG_NAME"),
            env!("CARGO_PKG_VERSION"),
            plant::artefact_name(Path::new(&config.origin)),
            config.seed
        );
        Ok(Self {
            integrator: config.integrator(),
            config,
            out_dir: out_dir.to_owned(),
            report,
            plant,
            plant_description,
            identification: None,
            control_rows: Vec::new(),
            progress,
            started: Instant::now(),
            warnings: Vec::new(),
            summary: Vec::new(),
        })
    }

    /// A progress bar for `len` steps (hidden without `progress`).
    pub fn progress_bar(&self, len: u64) -> ProgressBar {
        let bar = ProgressBar::new(len);
        if !self.progress {
            bar.set_draw_target(ProgressDrawTarget::hidden());
        }
        if let Ok(style) = ProgressStyle::with_template("{prefix:>12} [{bar:30}] {pos}/{len} {msg}")
        {
            bar.set_style(style.progress_chars("=> "));
        }
        bar
    }

    fn finish(&mut self) -> Result<(), PipelineError> {
        self.report.banner = self
            .warnings
            .iter()
            .map(|w| {
                format!(
                    "{}: {}",
                    if w.fatal { "**Failed**" } else { "Warning" },
                    w.message
                )
            })
            .collect();
        let mut summary = Section::new("Summary");
        let mut lines = self.summary.clone();
        lines.push(match self.warnings.len() {
            0 => "Warnings: none.".to_owned(),
            n => format!("Warnings: {n}, listed above the summary."),
        });
        summary.paragraph(
            lines
                .iter()
                .map(|l| format!("- {l}"))
                .collect::<Vec<_>>()
                .join("\n"),
        );
        self.report.sections.insert(0, summary);
        let mut s = Section::new("Run");
        s.paragraph(format!(
            "Wall time of the whole run: {:.1} s.",
            self.started.elapsed().as_secs_f64()
        ));
        self.report.push(s);
        self.report.push(self.config.resolved_section());
        self.report
            .write(&self.out_dir)
            .map_err(io(&self.out_dir.join("report.md")))?;
        crate::manifest::write(&self.out_dir)
            .map_err(io(&self.out_dir.join(crate::manifest::FILE)))?;
        Ok(())
    }
}

fn write_file(path: &Path, bytes: &[u8]) -> Result<(), PipelineError> {
    crate::fs::write_atomic(path, bytes).map_err(io(path))
}

fn write_trajectory(path: &Path, t: &Trajectory) -> Result<(), PipelineError> {
    let mut bytes = Vec::new();
    data::write_csv(t, &mut bytes).map_err(io(path))?;
    write_file(path, &bytes)
}

/// The identification stage (see the module doc).
pub fn identify_stage(ctx: &mut Context) -> Result<(), PipelineError> {
    let identification = identify(ctx)?;
    if let Some(kept) = identification.kept_cycle() {
        let fit = kept.simulation.angles.fit_percent;
        ctx.summary.push(format!(
            "Identification: {} cycle(s), {}; kept cycle {}'s net (the best held-out \
             simulation, by the worse angle), which as a simulation model on the held-out input \
             fits α {} % and β {} %{}.",
            identification.cycles.len(),
            ctx.config.training.model.describe(),
            kept.cycle,
            num(fit[0]),
            num(fit[1]),
            match kept.simulation.diverged_at {
                Some(k) => format!(" (diverged at sample {k})"),
                None => String::new(),
            }
        ));
    }
    ctx.identification = Some(identification);
    Ok(())
}

fn provenance(ctx: &Context, cycle: usize, source: &str, report: &TrainReport) -> String {
    let c = &ctx.config;
    format!(
        "neurocan {} identifier; plant {}; {} cycle {cycle} {source}; {} samples at {} s; {}; seed {}; best epoch {}",
        env!("CARGO_PKG_VERSION"),
        ctx.plant_description,
        c.excitation.signal.kind(),
        c.data.train_samples,
        c.data.sample_period,
        report.optimizer,
        c.seed,
        report.best().best_epoch
    )
}

/// Run the identification (every training cycle) and write its files and report section.
pub fn identify(ctx: &mut Context) -> Result<Identification, PipelineError> {
    let config = ctx.config.clone();
    let d = &config.data;
    let total = d.train_samples + d.validation_samples + d.test_samples;
    let data_dir = ctx.out_dir.join("data");
    std::fs::create_dir_all(&data_dir).map_err(io(&data_dir))?;

    // The held-out test: the rig's own held-out log if `[data.recorded] test` names one,
    // else the configured plant's response to the test input, from x0.
    let recorded_test = match &d.recorded {
        Some(r) => r
            .load_test(&config.base_dir, ctx.plant.actuation().into())
            .map_err(|e| PipelineError::Stage {
                stage: "identify",
                message: e.to_string(),
            })?,
        None => None,
    };
    let test_plant = match recorded_test {
        Some((_, t)) => t,
        None => {
            let test_input = config
                .test
                .signal
                .sample(config.test.samples, d.sample_period)
                .map_err(|e| ctx_bad(&config, "test.signal", e))?;
            data::simulate_plant(&ctx.plant, &ctx.integrator, d.x0, &test_input)
        }
    };
    write_trajectory(&data_dir.join("test-input.csv"), &test_plant)?;

    let mut net = identify::new_identifier(config.network.hidden, config.network.output_bias);
    let mut cycles: Vec<CycleResult> = Vec::new();
    // Every cycle's record: simulated at each amplitude, or one recorded file each.
    let records: Vec<(f64, String, Trajectory)> = match &d.recorded {
        Some(recorded) => {
            let unit = match ctx.plant.actuation() {
                neurocan_shared::plant::furuta::Actuation::Torque => data::InputUnit::Torque,
                neurocan_shared::plant::furuta::Actuation::Voltage => data::InputUnit::Voltage,
            };
            recorded
                .load(&config.base_dir, unit)
                .map_err(|e| PipelineError::Stage {
                    stage: "identify",
                    message: e.to_string(),
                })?
                .into_iter()
                .map(|(path, t)| {
                    let name = path.file_name().map_or_else(
                        || path.display().to_string(),
                        |n| n.to_string_lossy().into_owned(),
                    );
                    (f64::NAN, format!("recorded {name}"), t)
                })
                .collect()
        }
        None => {
            let mut records = Vec::new();
            for (index, &amplitude) in config.excitation.amplitudes.iter().enumerate() {
                let cycle = index + 1;
                let signal = config
                    .excitation
                    .signal
                    .with_amplitude(amplitude)
                    .with_seed(config.seed.wrapping_add(cycle as u64));
                let input = signal
                    .sample(total, d.sample_period)
                    .map_err(|e| ctx_bad(&config, "excitation.signal", e))?;
                let clean = data::simulate_plant(&ctx.plant, &ctx.integrator, d.x0, &input);
                let measured = if d.measurement.is_clean() {
                    clean
                } else {
                    Measurement {
                        seed: d.measurement.seed.wrapping_add(cycle as u64),
                        ..d.measurement
                    }
                    .apply(&clean)
                };
                records.push((amplitude, format!("T0 {}", num(amplitude)), measured));
            }
            records
        }
    };
    let cycle_count = records.len();
    // The blocks so far, when `training.cumulative`.
    let (mut earlier_train, mut earlier_validation): (
        Option<train::Samples>,
        Option<train::Samples>,
    ) = (None, None);
    for (index, (amplitude, source, measured)) in records.into_iter().enumerate() {
        let cycle = index + 1;
        write_trajectory(&data_dir.join(format!("cycle-{cycle}.csv")), &measured)?;
        let split = if d.validation_samples + d.test_samples == 0 {
            Split {
                train: measured.clone(),
                validation: measured.slice(0, 0),
                test: measured.slice(0, 0),
            }
        } else {
            measured
                .split(d.train_samples, d.validation_samples)
                .map_err(|e| ctx_bad(&config, "data", e))?
        };
        let mut train_set = split.train.identifier_samples();
        if index == 0 {
            ctx.check_samples("the identifier", train_set.len(), net.parameter_count());
        }
        let mut validation =
            (!split.validation.is_empty()).then(|| split.validation.identifier_samples());
        if config.training.cumulative {
            if let Some(earlier) = &earlier_train {
                train_set = earlier.concat(&train_set);
            }
            validation = match (earlier_validation.take(), validation) {
                (Some(e), Some(v)) => Some(e.concat(&v)),
                (e, v) => e.or(v),
            };
            earlier_train = Some(train_set.clone());
            earlier_validation.clone_from(&validation);
        }
        let init = if index == 0 {
            config.training.init
        } else {
            Init::Keep
        };
        let mut options = config.train_options(init, cycle);
        if config.training.model == TrainingModel::Simulation {
            // Initial weights only (the best of the seeded runs at epoch 0).
            options.max_epochs = 0;
        }
        let runs = if init == Init::Keep {
            1
        } else {
            options.restarts
        };
        let bar = ctx.progress_bar((options.max_epochs * runs) as u64);
        bar.set_prefix(format!("cycle {cycle}/{cycle_count}"));
        let report = train::train_with_progress(
            &mut net,
            &train_set,
            validation.as_ref(),
            &options,
            &mut |p| {
                bar.set_position((p.run * p.max_epochs + p.record.epoch) as u64);
                let val = p
                    .record
                    .validation_loss
                    .map_or(String::new(), |v| format!(" val {v:.3e}"));
                bar.set_message(format!(
                    "{source} run {}/{} loss {:.3e}{val}",
                    p.run + 1,
                    p.runs,
                    p.record.train_loss
                ));
            },
        )
        .map_err(|source| PipelineError::Train { cycle, source })?;
        bar.finish_and_clear();
        let simulation_training = if config.training.model == TrainingModel::Prediction {
            None
        } else {
            let fitted = match config.training.simulation_fit {
                SimulationFit::Angles => train::simulation::Fitted::Positions,
                SimulationFit::Accelerations => train::simulation::Fitted::Derivatives,
            };
            let data = identify::simulation_data(&split.train, &ctx.integrator, fitted);
            let validation = (!split.validation.is_empty())
                .then(|| identify::simulation_data(&split.validation, &ctx.integrator, fitted));
            let run = train::simulation::train_simulation(
                &mut net,
                &data,
                validation.as_ref(),
                &train::simulation::SimulationOptions {
                    lm: match config.training.optimizer {
                        train::Optimizer::LevenbergMarquardt(lm) => lm,
                        _ => train::LmSettings::default(),
                    },
                    max_epochs: config.training.simulation_epochs,
                    goal: config.training.goal,
                    max_validation_fails: config.training.max_validation_fails,
                    ..Default::default()
                },
            )
            .map_err(|e| PipelineError::Stage {
                stage: "identify",
                message: e.to_string(),
            })?;
            if ctx.progress {
                eprintln!(
                    "cycle {cycle}: simulation-model training, {} epochs ({}), loss {}",
                    run.history.len() - 1,
                    run.stop,
                    num(run.best_train_loss)
                );
            }
            Some(run)
        };
        let model_file = ctx.out_dir.join(format!("identifier-cycle-{cycle}.ncan"));
        let (firmware, bytes) = FirmwareIdentifier::from_reference(
            &net,
            (
                &format!("furuta-identifier-cycle-{cycle}"),
                &provenance(ctx, cycle, &source, &report),
            ),
            ctx.plant.actuation().unit(),
        )?;
        write_file(&model_file, &bytes)?;
        if let Some(reason) = report.diverged() {
            let model = ctx.out_dir.join("identifier.ncan");
            write_file(&model, &bytes)?;
            return Err(PipelineError::Diverged {
                cycle,
                reason,
                model,
            });
        }
        let one_step_test = if !split.test.is_empty() {
            identify::one_step(&firmware, &split.test)
        } else {
            identify::one_step(&firmware, &split.train)
        };
        let simulation = identify::simulation_test(&firmware, &test_plant, &ctx.integrator);
        if ctx.progress {
            eprintln!(
                "cycle {cycle}: {source}, {} epochs ({}), val loss {}, simulation fit alpha {:.1}% beta {:.1}%",
                report.total_epochs(),
                report.best().stop,
                report.best().best_validation_loss.map_or("-".into(), num),
                simulation.angles.fit_percent[0],
                simulation.angles.fit_percent[1],
            );
        }
        cycles.push(CycleResult {
            cycle,
            amplitude,
            source,
            data: split,
            report,
            simulation_training,
            net: net.clone(),
            model_file,
            model_crc: firmware.crc,
            one_step_test,
            simulation,
        });
    }
    let kept = kept_cycle_index(&cycles).unwrap_or(0);
    let kept_net = cycles.get(kept).map(|c| c.net.clone()).unwrap_or(net);
    // `identifier.ncan` is the kept cycle's file, byte for byte: the same CRC as its row.
    let model_bytes = match cycles.get(kept) {
        Some(c) => std::fs::read(&c.model_file).map_err(io(&c.model_file))?,
        None => {
            FirmwareIdentifier::from_reference(
                &kept_net,
                ("furuta-identifier", "no cycle ran"),
                ctx.plant.actuation().unit(),
            )?
            .1
        }
    };
    let model_path = ctx.out_dir.join("identifier.ncan");
    write_file(&model_path, &model_bytes)?;
    let identification = Identification {
        net: kept_net,
        model_bytes,
        model_path,
        cycles,
        kept,
        test_plant,
    };
    let section = identification_section(ctx, &identification)?;
    ctx.report.push(section);
    Ok(identification)
}

#[allow(clippy::too_many_arguments)]
fn coordinate_panel<'a>(
    title: &str,
    y: &str,
    time: &'a [f64],
    plant: &'a [f64],
    first: (&'a [f64], &'a [f64]),
    last: (&'a [f64], &'a [f64]),
    n_last: usize,
) -> Panel<'a> {
    let mut series = vec![Series::solid("plant", time, plant)];
    let first_label = if n_last == 1 {
        "net after cycle 1 (kept)"
    } else {
        "net after cycle 1"
    };
    series.push(Series::dashed(first_label, first.0, first.1));
    if n_last > 1 {
        series.push(Series::dashed(
            format!("net after cycle {n_last} (kept)"),
            last.0,
            last.1,
        ));
    }
    Panel {
        title: title.to_owned(),
        x_label: "t (s)".into(),
        y_label: y.to_owned(),
        log_y: false,
        series,
    }
}

/// Largest excursion of `α, β` from the first sample.
fn swing(t: &Trajectory) -> [f64; 2] {
    let mut out = [0.0f64; 2];
    if let Some(q0) = t.q.first() {
        for q in &t.q {
            for c in 0..2 {
                out[c] = out[c].max((q[c] - q0[c]).abs());
            }
        }
    }
    out
}

fn ctx_bad(config: &ExperimentConfig, field: &str, e: impl std::fmt::Display) -> PipelineError {
    config.bad(field, e)
}

fn fmt_fit(f: &Fit) -> [String; 2] {
    [num(f.fit_percent[0]), num(f.fit_percent[1])]
}

fn identification_section(ctx: &Context, id: &Identification) -> Result<Section, PipelineError> {
    let c = &ctx.config;
    let mut s = Section::new("Identification of the rotary pendulum");
    match &c.data.recorded {
        Some(r) => {
            let names = |files: &[std::path::PathBuf]| {
                files
                    .iter()
                    .map(|f| format!("`{}`", crate::plant::artefact_name(f)))
                    .collect::<Vec<_>>()
                    .join(", ")
            };
            s.paragraph(format!(
                "Training data: recorded, one cycle per file ({:?} format: {}); rates and accelerations {} by {:?}{}. Each file is split into contiguous \
                 blocks of {} training, {} validation and {} test samples. Angles in rad, β = 0 \
                 upright, at the configured sample period of {} s. Held-out simulation test: {}. \
                 The configured plant, {}, is not the rig; every figure below that compares \
                 with \"the plant\" compares with it.",
                r.format,
                names(&r.files),
                match (r.format, r.derive) {
                    (crate::data::recorded::RecordedFormat::Csv, crate::data::recorded::DeriveConfig::Always) =>
                        "derived from the angles (logged rates ignored)",
                    _ => "taken from the log where it has them, else derived from the angles",
                },
                r.filter,
                match r.format {
                    crate::data::recorded::RecordedFormat::Csv => String::new(),
                    crate::data::recorded::RecordedFormat::Candump => format!(
                        " (node {}, {})",
                        r.node,
                        r.period.map_or("log time stamps".to_owned(), |p| format!(
                            "sample period {p} s"
                        ))
                    ),
                },
                c.data.train_samples,
                c.data.validation_samples,
                c.data.test_samples,
                c.data.sample_period,
                match &r.test {
                    Some(f) => format!(
                        "the rig's own held-out log `{}` ({} samples), from its first state under its own input",
                        crate::plant::artefact_name(f),
                        id.test_plant.len()
                    ),
                    None => format!(
                        "the configured plant's response to the `{}` test signal, not the rig's \
                         (name a held-out rig log with `[data.recorded] test`)",
                        c.test.signal.kind()
                    ),
                },
                ctx.plant_description,
            ));
        }
        None => {
            s.paragraph(format!(
                "Plant: {}. Angles in rad, β = 0 upright; records start at x0 = {:?}. RK4 with {} \
             steps per {} s sample. Each training cycle excites the plant with the `{}` signal at \
             amplitude T0 and splits the record into contiguous blocks of {} training, {} \
             validation and {} test samples. T0 per cycle: {:?} (the OCR of the thesis' Table 2 \
             lost its values; these follow its Table 4). Measurement: {}.",
                ctx.plant_description,
                c.data.x0,
                c.data.substeps,
                c.data.sample_period,
                c.excitation.signal.kind(),
                c.data.train_samples,
                c.data.validation_samples,
                c.data.test_samples,
                c.excitation.amplitudes,
                if c.data.measurement.is_clean() {
                    "clean (no noise, no quantisation), as in the thesis".to_string()
                } else {
                    format!("{:?}", c.data.measurement)
                }
            ));
        }
    }
    s.paragraph(format!(
        "Identifier: q̈ = n(u, α, β, α̇, β̇), {} tanh hidden units, {} output bias ({} weights), \
         trained {} with {} (cycle 1: {} initial weights, best of {} \
         seeded runs; later cycles warm-started), each cycle on {}, early stopping after {} \
         validation failures, \
         at most {} epochs per run. Evaluation uses the firmware's f32 `Mlp` built from each \
         cycle's model file. The simulation model integrates the net's accelerations twice \
         from the held-out test's first state over its input ({}, {} samples).",
        c.network.hidden,
        if c.network.output_bias { "with" } else { "no" },
        id.net.parameter_count(),
        c.training.model.describe(),
        c.training.optimizer.name(),
        c.training.init,
        c.training.restarts,
        if c.training.cumulative {
            "every training block so far and stopping on every validation block so far \
             (`training.cumulative`; the thesis' warm start on the new block alone forgets the \
             earlier, smaller swings)"
        } else {
            "its own blocks only (the thesis' warm start; `training.cumulative = false`)"
        },
        c.training.max_validation_fails,
        c.training.max_epochs,
        match c.data.recorded.as_ref().and_then(|r| r.test.as_ref()) {
            Some(f) => format!("the rig's log `{}`", crate::plant::artefact_name(f)),
            None => format!(
                "the `{}` signal on the configured plant",
                c.test.signal.kind()
            ),
        },
        id.test_plant.len(),
    ));
    let rows: Vec<Vec<String>> = id
        .cycles
        .iter()
        .map(|r| {
            let best = r.report.best();
            let [oa, ob] = fmt_fit(&r.one_step_test);
            let [sa, sb] = fmt_fit(&r.simulation.angles);
            let swing = swing(&r.data.train);
            vec![
                r.cycle.to_string(),
                r.source.clone(),
                format!("{:.2} / {:.2}", swing[0], swing[1]),
                format!(
                    "{} / {} / {}",
                    best.best_epoch,
                    best.history.len().saturating_sub(1),
                    r.report.total_epochs()
                ),
                best.stop.to_string(),
                num(best.best_train_loss),
                best.best_validation_loss.map_or("-".into(), num),
                format!("{oa} / {ob}"),
                format!("{sa} / {sb}"),
                format!(
                    "{} / {}",
                    num(r.simulation.angles.rms[0]),
                    num(r.simulation.angles.rms[1])
                ),
                r.simulation
                    .diverged_at
                    .map_or("no".into(), |k| format!("at sample {k}")),
                format!("{:.2}", r.report.elapsed.as_secs_f64()),
                format!("{:08x}", r.model_crc),
            ]
        })
        .collect();
    s.table(
        &[
            "cycle",
            "data (T0 in N·m or V)",
            "swing α / β (rad)",
            "epochs (kept / plotted run / all runs)",
            "stop",
            "train loss",
            "val loss",
            "one-step fit α̈ / β̈ (%)",
            "simulation fit α / β (%)",
            "simulation RMS α / β (rad)",
            "diverged",
            "train time (s)",
            "model CRC",
        ],
        &rows,
    );
    let simulation_rows: Vec<Vec<String>> = id
        .cycles
        .iter()
        .filter_map(|r| {
            r.simulation_training.as_ref().map(|run| {
                vec![
                    r.cycle.to_string(),
                    (run.history.len() - 1).to_string(),
                    run.stop.to_string(),
                    num(run.history[0].train_loss),
                    num(run.best_train_loss),
                ]
            })
        })
        .collect();
    if !simulation_rows.is_empty() {
        s.paragraph(format!(
            "Simulation-model training (Levenberg–Marquardt through the model's own RK4 \
             trajectory over each training block, exact sensitivities, at most {} epochs, the \
             weights whose simulation of the validation block is best kept); the loss is {}:",
            c.training.simulation_epochs,
            match c.training.simulation_fit {
                SimulationFit::Angles =>
                    "the mean squared angle error of the model's own \
                                          trajectory, in units of each angle's spread",
                SimulationFit::Accelerations =>
                    "the normalised acceleration error at the \
                                                 model's own states",
            }
        ));
        s.table(
            &[
                "cycle",
                "epochs",
                "stop",
                "simulation loss before",
                "simulation loss after",
            ],
            &simulation_rows,
        );
    }
    s.paragraph(
        "Swing: largest excursion of α and β from x0 in the training block. Epochs: the kept \
         epoch (the lowest validation loss; 0 means the cycle's training never improved on the \
         net it started from), the epochs of the run it belongs to and of every run. Losses \
         are mean squared errors in normalised output units, over the blocks the cycle trained \
         and stopped on. Fit is \
         100·(1 − ‖y − ŷ‖/‖y − ȳ‖): 100 % is perfect, 0 % is no better than the mean. \
         One-step fits are on each cycle's test block; simulation fits on the held-out input.",
    );
    let env: Vec<Vec<String>> = identify::INPUT_NAMES
        .iter()
        .zip(&id.net.envelope)
        .map(|(n, (lo, hi))| vec![(*n).to_string(), num(*lo), num(*hi)])
        .collect();
    let kept = id.kept_cycle();
    let kept_number = kept.map_or(0, |r| r.cycle);
    let selection: Vec<Vec<String>> = id
        .cycles
        .iter()
        .map(|r| {
            let [sa, sb] = fmt_fit(&r.simulation.angles);
            let worst = r.simulation.worst_angle_fit();
            vec![
                r.cycle.to_string(),
                sa,
                sb,
                if worst.is_finite() {
                    num(worst)
                } else {
                    "-".into()
                },
                r.simulation
                    .diverged_at
                    .map_or("no".into(), |k| format!("at sample {k}")),
                if r.cycle == kept_number {
                    "**kept**".into()
                } else {
                    String::new()
                },
            ]
        })
        .collect();
    s.paragraph(format!(
        "The identified net is cycle {kept_number}'s (`identifier.ncan`, {} bytes, the same \
         bytes as `identifier-cycle-{kept_number}.ncan`): the cycle whose net, run as a \
         simulation model on the held-out input, fits its worse angle best (a diverged \
         simulation never wins; a tie goes to the later cycle). A later cycle is not kept just \
         for being later: each warm-started cycle trains on its own excitation only. The \
         held-out input both chooses the net and measures it, so the kept fit is the best of \
         {} cycles, not an independent estimate. Held-out simulation fit per cycle:",
        id.model_bytes.len(),
        id.cycles.len(),
    ));
    s.table(
        &[
            "cycle",
            "simulation fit α (%)",
            "simulation fit β (%)",
            "worse angle (%)",
            "diverged",
            "kept",
        ],
        &selection,
    );
    s.paragraph(
        "Every cycle's net is kept as `identifier-cycle-N.ncan`, the records as \
         `data/cycle-N.csv` and the test as `data/test-input.csv`. The identified net's \
         training envelope, which the firmware checks at run time:",
    );
    s.table(&["input", "min", "max"], &env);
    if let Some(kept) = kept.filter(|r| r.data.test.len() > 25) {
        const LAGS: usize = 20;
        let tests = identify::residual_tests(&id.net, &kept.data.test, LAGS);
        let outside = tests.outside();
        let row = |c: usize, name: &str| {
            let max = |v: &[f64]| v.iter().fold(0.0f64, |m, r| m.max(r.abs()));
            vec![
                name.to_owned(),
                num(max(&tests.auto[c])),
                format!("{:.0} %", 100.0 * outside[c].0),
                num(max(&tests.cross[c])),
                format!("{:.0} %", 100.0 * outside[c].1),
            ]
        };
        s.paragraph(format!(
            "Residual tests of the identified net's one-step accelerations on cycle {}'s test \
             block ({} samples): auto-correlation of each residual at lags 1–{LAGS} and \
             cross-correlation with the input at lags 0–{LAGS}, against the 95 % bound \
             1.96/√N = {}. A model that has captured the dynamics leaves a white residual \
             uncorrelated with the input (about 5 % of lags outside); many lags outside mean \
             unmodelled dynamics (auto) or input effects the net missed (cross).",
            kept.cycle,
            tests.samples,
            num(tests.bound)
        ));
        s.table(
            &[
                "residual",
                "max |r_εε|",
                "lags outside (auto)",
                "max |r_εu|",
                "lags outside (cross)",
            ],
            &[row(0, "α̈"), row(1, "β̈")],
        );
    }

    // Figures.
    let curves: Vec<(String, Vec<f64>, Vec<f64>)> = id
        .cycles
        .iter()
        .flat_map(|r| {
            let best = r.report.best();
            let x: Vec<f64> = best.history.iter().map(|h| h.epoch as f64).collect();
            let train: Vec<f64> = best.history.iter().map(|h| h.train_loss).collect();
            let val: Vec<f64> = best
                .history
                .iter()
                .map(|h| h.validation_loss.unwrap_or(f64::NAN))
                .collect();
            [
                (format!("cycle {} train", r.cycle), x.clone(), train),
                (
                    format!(
                        "cycle {} validation, kept epoch {}",
                        r.cycle, best.best_epoch
                    ),
                    x,
                    val,
                ),
            ]
        })
        .collect();
    let train_series: Vec<Series<'_>> = curves
        .iter()
        .filter(|(l, _, _)| l.ends_with("train"))
        .map(|(l, x, y)| Series::solid(l.clone(), x, y))
        .collect();
    let val_series: Vec<Series<'_>> = curves
        .iter()
        .filter(|(l, _, _)| l.contains("validation"))
        .map(|(l, x, y)| Series::dashed(l.clone(), x, y))
        .collect();
    plot::draw(
        &ctx.out_dir.join(ctx.config.report.figure("training")),
        &[
            Panel {
                title: "Training loss per cycle (chosen run)".into(),
                x_label: "epoch".into(),
                y_label: "MSE (normalised)".into(),
                log_y: true,
                series: train_series,
            },
            Panel {
                title: "Validation loss per cycle".into(),
                x_label: "epoch".into(),
                y_label: "MSE (normalised)".into(),
                log_y: true,
                series: val_series,
            },
        ],
        900,
        380,
    )?;
    s.figure(
        ctx.config.report.figure("training"),
        "Training and validation loss per training cycle (log scale); the legend names the \
         epoch whose weights each cycle kept.",
    );

    let t = &id.test_plant;
    let first = id.cycles.first();
    let last = id.kept_cycle();
    let coord = |k: usize| -> Vec<f64> { t.q.iter().map(|q| q[k]).collect() };
    let net_coord = |r: Option<&CycleResult>, k: usize| -> (Vec<f64>, Vec<f64>) {
        r.map_or((Vec::new(), Vec::new()), |r| {
            (
                r.simulation.net.time.clone(),
                r.simulation.net.q.iter().map(|q| q[k]).collect(),
            )
        })
    };
    let (a_plant, b_plant) = (coord(0), coord(1));
    let (a1t, a1) = net_coord(first, 0);
    let (b1t, b1) = net_coord(first, 1);
    let (alt, al) = net_coord(last, 0);
    let (blt, bl) = net_coord(last, 1);
    // The kept cycle's simulation beside cycle 1's.
    let n_last = last.map_or(0, |r| r.cycle);
    let u_panel = Panel {
        title: "Held-out test input".into(),
        x_label: "t (s)".into(),
        y_label: "u".into(),
        log_y: false,
        series: vec![Series::solid("u", &t.time, &t.input)],
    };
    plot::draw(
        &ctx.out_dir.join(ctx.config.report.figure("simulation")),
        &[
            u_panel,
            coordinate_panel(
                "Arm angle α: plant vs simulation model",
                "α [rad]",
                &t.time,
                &a_plant,
                (&a1t, &a1),
                (&alt, &al),
                n_last,
            ),
            coordinate_panel(
                "Pendulum angle β (0 upright): plant vs simulation model",
                "β [rad]",
                &t.time,
                &b_plant,
                (&b1t, &b1),
                (&blt, &bl),
                n_last,
            ),
        ],
        900,
        320,
    )?;
    s.figure(
        ctx.config.report.figure("simulation"),
        "Simulation (parallel) model on the held-out input: the net's accelerations integrated twice, against the plant, per coordinate.",
    );

    type Labelled = (String, Vec<f64>, Vec<f64>, Vec<f64>);
    let train_plots: Vec<Labelled> = id
        .cycles
        .iter()
        .map(|r| {
            let tr = &r.data.train;
            (
                format!("cycle {} ({})", r.cycle, r.source),
                tr.time.clone(),
                tr.input.clone(),
                tr.q.iter().map(|q| q[1]).collect(),
            )
        })
        .collect();
    plot::draw(
        &ctx.out_dir.join(ctx.config.report.figure("data")),
        &[
            Panel {
                title: "Training inputs".into(),
                x_label: "t (s)".into(),
                y_label: "u".into(),
                log_y: false,
                series: train_plots
                    .iter()
                    .map(|(l, x, u, _)| Series::solid(l.clone(), x, u))
                    .collect(),
            },
            Panel {
                title: "Pendulum angle β in the training blocks".into(),
                x_label: "t (s)".into(),
                y_label: "β (rad)".into(),
                log_y: false,
                series: train_plots
                    .iter()
                    .map(|(l, x, _, b)| Series::solid(l.clone(), x, b))
                    .collect(),
            },
        ],
        900,
        320,
    )?;
    s.figure(
        ctx.config.report.figure("data"),
        "Training data: the thesis input per cycle and the pendulum's response.",
    );
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_checked_in_default_config_parses_and_matches_the_code_defaults() {
        let parsed =
            ExperimentConfig::parse(DEFAULT_CONFIG, "default.toml", Path::new(".")).unwrap();
        let code = ExperimentConfig {
            origin: "default.toml".into(),
            ..ExperimentConfig::default()
        };
        assert_eq!(parsed, code);
    }

    #[test]
    fn the_resolved_configuration_parses_back_to_the_same_config() {
        for name in ["default.toml", "ci.toml", "qube-servo-2.toml"] {
            let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs");
            let config = ExperimentConfig::from_file(&dir.join(name)).unwrap();
            let body = config.resolved_section().body;
            let text = body
                .split("```toml\n")
                .nth(1)
                .and_then(|t| t.split("```").next())
                .unwrap_or_else(|| panic!("{name}: no TOML block in {body}"));
            let again = ExperimentConfig::parse(text, name, &config.base_dir).unwrap();
            assert_eq!(
                again,
                ExperimentConfig {
                    origin: name.into(),
                    ..config
                },
                "{name}"
            );
        }
    }

    #[test]
    fn ci_identification_keeps_the_best_simulating_cycle_and_it_fits_both_angles() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/ci.toml");
        let config = ExperimentConfig::from_file(&path).unwrap();
        let dir = std::env::temp_dir().join(format!("neurocan-pipeline-ci-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let mut ctx = Context::new(config, &dir, false).unwrap();
        let id = identify(&mut ctx).unwrap();
        let kept = id.kept_cycle().expect("a cycle ran");
        // No cycle's held-out simulation is better on its worse angle than the kept one's.
        for c in &id.cycles {
            assert!(
                c.simulation.worst_angle_fit() <= kept.simulation.worst_angle_fit(),
                "cycle {} beats the kept cycle {}",
                c.cycle,
                kept.cycle
            );
        }
        // `identifier.ncan` is the kept cycle's file, and the net later stages use is its net.
        assert_eq!(
            std::fs::read(&id.model_path).unwrap(),
            std::fs::read(&kept.model_file).unwrap()
        );
        assert_eq!(id.net, kept.net);
        // Issue 22's goal for the default run (ci.toml identifies as default.toml does):
        // the held-out simulation fits each angle to at least 90 %, without diverging.
        assert_eq!(kept.simulation.diverged_at, None);
        let fit = kept.simulation.angles.fit_percent;
        assert!(
            fit.iter().all(|f| *f >= 90.0),
            "kept cycle {} fits {fit:?} %",
            kept.cycle
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn the_checked_in_qube_config_builds_a_voltage_driven_plant() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/qube-servo-2.toml");
        let config = ExperimentConfig::from_file(&path).unwrap();
        let params = config
            .plant
            .params
            .as_ref()
            .map(|p| config.base_dir.join(p));
        let (plant, _) = plant::furuta(Some(&config.plant.name), params.as_deref()).unwrap();
        assert_eq!(
            plant.actuation(),
            neurocan_shared::plant::furuta::Actuation::Voltage
        );
        assert_eq!(plant.params().arm_length, 0.085);
    }

    #[test]
    fn config_errors_name_the_field() {
        let e = |text: &str| {
            ExperimentConfig::parse(text, "bad.toml", Path::new("."))
                .unwrap_err()
                .to_string()
        };
        let m = e("[data]\nsample_period = -0.01\n");
        assert!(
            m.contains("bad.toml") && m.contains("data.sample_period"),
            "{m}"
        );
        let m = e("[data]\nsubsteps = 0\n");
        assert!(m.contains("data.substeps"), "{m}");
        let m = e("[network]\nhidden = \"forty\"\n");
        assert!(m.contains("hidden") && m.contains("line 2"), "{m}");
        let m = e("[network]\nhiden = 40\n");
        assert!(m.contains("hiden"), "{m}");
        let m = e("[network]\nhidden = 33\n");
        assert!(m.contains("network.hidden"), "{m}");
        let m = e("[training]\noptimizer = { method = \"momentum\", learning_rate = 0.1, momentum = 2.0 }\n");
        assert!(m.contains("momentum"), "{m}");
        let m = e("[excitation]\namplitudes = []\n");
        assert!(m.contains("excitation.amplitudes"), "{m}");
        let m = e("[plant]\nname = \"nope\"\n");
        assert!(m.contains("plant.name") && m.contains("nope"), "{m}");
    }
}
