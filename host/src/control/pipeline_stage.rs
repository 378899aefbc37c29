//! The `control` stage of `neurocan train` / `cargo xtask train` (see `crate::pipeline`).
//!
//! After the identification stage: make the design model (see `design_source`: a
//! near-upright identifier from drop records, simulated for a simulated run, the rig's own
//! for a recorded one, or else the main identifier), train the inverse nets on it, design
//! and tune every controller on it (the tuning's closed loops run on the model, see
//! [`super::stage`]), run the experiments on the configured plant,
//! and write `identifier_upright.ncan`, `n_u.ncan`, `n_cr.ncan`, the controller files,
//! `deployment.json`, the plots and a report section (see [`super::report`]). Settings come
//! from the config's `[control]` table:
//!
//! ```toml
//! [control]
//! enabled = true          # run the stage
//! torque_limit = 30.0     # N·m, every controller (default: the plant's max_torque)
//! start_deg = 30.0        # initial pendulum angle of both experiments
//! servo_amplitude_deg = 10.0
//! servo_frequency = 0.5   # Hz
//! inverse_samples = 1500  # per inverse net
//! max_epochs = 150        # LM epochs of the upright identifier and each inverse net
//! delay = 0               # samples of sensor delay in the loop the controllers are for
//! predictor = true        # with a delay: a predictor through the identified model in front
//! ```
//!
//! The controllers command the plant's input: a torque (N·m), or for a voltage-driven plant
//! (`input = "voltage"` in its parameter file) the motor voltage (V), limited to the plant's
//! `input_limit`. The control region and the upright records are sized for the plant by its
//! pendulum's natural frequency ([`super::stage::rate_scale`]).
//!
//! The rule: nothing of the design reads the configured plant's equations. The configured
//! plant is the simulator of a simulated run's data and the plant the report evaluates on;
//! the report says which it is against (with recorded data, the configured plant is not the
//! rig, and the comparisons say so).
//! [`experiment_settings`] is the one place the experiments' settings are derived from a
//! config: the stage and the CAN tools' `--config` both call it.

use serde::Deserialize;

use super::deploy::{own_binary_crc, PlantEntry, Producer};
use super::experiment::ExperimentSettings;
use super::identified::{region_error, IdentifiedModel};
use super::linear_check::{bode_plot, linearisation_table, step_plot, STEP_ARM_RAD};
use super::report::{write_control_outputs, OutputContext};
use super::stage::{run_stage, StageSettings};
use super::upright::{identify_upright_from, simulated_drop_records, UprightSettings};
use crate::pipeline::{Context, ExperimentConfig, PipelineError};
use crate::report::num;
use neurocan_shared::plant::FurutaPendulum;

/// The `[control]` table.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControlConfig {
    /// Run the stage.
    pub enabled: bool,
    /// Torque limit of every controller (N·m); `None`: the plant's `max_torque`.
    pub torque_limit: Option<f64>,
    /// Initial pendulum angle (deg).
    pub start_deg: f64,
    /// Servo sine amplitude (deg).
    pub servo_amplitude_deg: f64,
    /// Servo sine frequency (Hz).
    pub servo_frequency: f64,
    /// Samples per inverse net.
    pub inverse_samples: usize,
    /// LM epochs of the upright identifier and of each inverse net.
    pub max_epochs: usize,
    /// Samples of sensor delay in the loop the controllers are designed for (0 to 4).
    pub delay: u8,
    /// With a delay, put a delay predictor (through the upright identifier) in front of
    /// every designed law.
    pub predictor: bool,
}

impl Default for ControlConfig {
    fn default() -> Self {
        let e = ExperimentSettings::default();
        Self {
            enabled: true,
            torque_limit: None,
            start_deg: e.start_deg,
            servo_amplitude_deg: e.servo_amplitude_deg,
            servo_frequency: e.servo_frequency,
            inverse_samples: StageSettings::default().samples,
            max_epochs: 150,
            delay: 0,
            predictor: true,
        }
    }
}

fn stage_error(message: impl std::fmt::Display) -> PipelineError {
    PipelineError::Stage {
        stage: "control",
        message: message.to_string(),
    }
}

impl ControlConfig {
    /// Parse and check the raw `[control]` table; errors name the field.
    pub fn from_table(table: &toml::Table) -> Result<Self, PipelineError> {
        let config = Self::deserialize(toml::Value::Table(table.clone()))
            .map_err(|e| stage_error(format!("[control]: {e}")))?;
        let positive = |name: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(stage_error(format!(
                    "[control] {name} = {v} must be positive and finite"
                )))
            }
        };
        if let Some(limit) = config.torque_limit {
            positive("torque_limit", limit)?;
        }
        positive("start_deg", config.start_deg)?;
        positive("servo_amplitude_deg", config.servo_amplitude_deg)?;
        positive("servo_frequency", config.servo_frequency)?;
        if config.start_deg >= 80.0 {
            return Err(stage_error("[control] start_deg must be below 80"));
        }
        if config.inverse_samples < 50 {
            return Err(stage_error("[control] inverse_samples must be at least 50"));
        }
        if config.max_epochs == 0 {
            return Err(stage_error("[control] max_epochs must be at least 1"));
        }
        if config.delay > neurocan_shared::control::MAX_PREDICTED_DELAY {
            return Err(stage_error(format!(
                "[control] delay = {} exceeds the {} samples the loop and the predictor handle",
                config.delay,
                neurocan_shared::control::MAX_PREDICTED_DELAY
            )));
        }
        Ok(config)
    }
}

/// The experiments' settings for the training config `config` on its plant `plant`: the data
/// rate and integrator of `[data]`, the torque limit and experiments of `[control]`.
pub fn experiment_settings(
    config: &ExperimentConfig,
    plant: &FurutaPendulum,
) -> Result<ExperimentSettings, PipelineError> {
    let control = ControlConfig::from_table(&config.control)?;
    let integrator = config.integrator();
    Ok(ExperimentSettings {
        period: integrator.sample_period(),
        substeps: integrator.substeps(),
        torque_limit: control.torque_limit.unwrap_or(plant.input_limit()),
        start_deg: control.start_deg,
        servo_amplitude_deg: control.servo_amplitude_deg,
        servo_frequency: control.servo_frequency,
        delay: control.delay,
        ..ExperimentSettings::default()
    })
}

/// The near-upright model the controllers are designed from, and how it was made.
struct DesignModel {
    /// The identifier (inputs `[u, α, β, α̇, β̇]`, outputs `[α̈, β̈]`).
    net: crate::reference::ReferenceMlp,
    /// Its model file's provenance.
    provenance: String,
    /// What it was identified from, for the report (a sentence or two).
    description: String,
    /// What "the plant" of the report's comparisons is.
    against: String,
    /// The same in a few words.
    against_short: &'static str,
}

/// Choose and make the design model (see the module doc's rule):
/// - simulated data: a near-upright identifier trained on drop records simulated from the
///   data's plant (the plant is the data source here, as a rig would be);
/// - recorded data with `[data.recorded] upright` drop records: the same identifier trained
///   on those logs;
/// - recorded data without them: the main identifier, trained on the rig's logs, with a
///   warning that its data need not reach upright.
fn design_source(
    ctx: &mut Context,
    plant: &FurutaPendulum,
    settings: &UprightSettings,
) -> Result<DesignModel, PipelineError> {
    let input = format!("{} {}", num(settings.torque), plant.actuation().unit());
    let from_records = |ctx: &mut Context,
                        records: &[crate::data::Trajectory],
                        what: String|
     -> Result<(crate::reference::ReferenceMlp, String), PipelineError> {
        if records.len() < 5 {
            return Err(stage_error(format!(
                "{what}: {} record(s); the near-upright identifier holds every fifth record out \
                 for validation, so it needs at least 5",
                records.len()
            )));
        }
        let id = identify_upright_from(records, settings)
            .map_err(stage_error)?
            .ok_or_else(|| {
                stage_error(format!(
                    "{what}: no record has two samples inside |β| ≤ {:.0}° of upright (β = 0 \
                     upright): are they near-upright drop records?",
                    settings.beta_limit.to_degrees()
                ))
            })?;
        ctx.check_samples(
            "the upright identifier",
            id.train_samples,
            id.net.parameter_count(),
        );
        let text = format!(
            "A near-upright identifier (5-{}-2, LM, {} epochs, {} training and {} validation \
             samples from {}, each cut at |β| = {:.0}°; validation loss {}; \
             `identifier_upright.ncan`) is the data source of the inverse nets, the \
             linearisation, the LQR, the gain tuning (closed-loop runs of this model, not of \
             the plant) and the delay predictor, as the thesis recommends (training data from \
             several sets, each exciting another region).",
            settings.hidden,
            id.report.total_epochs(),
            id.train_samples,
            id.validation_samples,
            what,
            settings.beta_limit.to_degrees(),
            id.report
                .best()
                .best_validation_loss
                .map_or("-".into(), num),
        );
        Ok((id.net, text))
    };
    let Some(recorded) = ctx.config.data.recorded.clone() else {
        let records = simulated_drop_records(plant, &ctx.integrator, settings);
        let what = format!(
            "{} short open-loop drop records simulated from the data's plant, started near \
             upright under a random held input of up to ±{input}",
            records.len()
        );
        let (net, description) = from_records(ctx, &records, what)?;
        return Ok(DesignModel {
            net,
            provenance: "identifier around upright: short open-loop records from near-upright \
                         states, LM"
                .into(),
            description,
            against: format!(
                "the plant that simulated the data ({})",
                ctx.plant_description
            ),
            against_short: "the plant that simulated the data",
        });
    };
    let against = format!(
        "the configured plant ({}), which is not the rig that recorded the data: those \
         figures say how far the identified models are from the configured one, not from the rig",
        ctx.plant_description
    );
    if !recorded.upright.is_empty() {
        let loaded = recorded
            .load_upright(&ctx.config.base_dir, plant.actuation().into())
            .map_err(stage_error)?;
        let names: Vec<String> = loaded
            .iter()
            .map(|(path, _)| format!("`{}`", crate::plant::artefact_name(path)))
            .collect();
        let records: Vec<_> = loaded.into_iter().map(|(_, t)| t).collect();
        let filtered = match recorded.upright_filter {
            crate::data::recorded::UprightFilter::StateVariable { sigma } => format!(
                "angles, rates, accelerations and input through one state-variable filter \
                 (Gaussian, σ = {} samples)",
                num(sigma)
            ),
            crate::data::recorded::UprightFilter::Derivative => {
                "rates and accelerations from the [data.recorded] filter beside the raw input"
                    .to_owned()
            }
        };
        let what = format!(
            "{} recorded near-upright records ([data.recorded] upright: {}; {filtered})",
            records.len(),
            names.join(", ")
        );
        let (net, description) = from_records(ctx, &records, what)?;
        return Ok(DesignModel {
            net,
            provenance: "identifier around upright: the rig's recorded near-upright records, \
                         LM"
            .into(),
            description,
            against,
            against_short: "the configured plant (not the rig)",
        });
    }
    let net = ctx
        .identification
        .as_ref()
        .map(|id| id.net.clone())
        .ok_or_else(|| {
            stage_error(
                "recorded data without [data.recorded] upright drop records: the design needs \
                 the main identifier, but the identification stage did not run",
            )
        })?;
    ctx.warn(
        false,
        "control: [data.recorded] names no near-upright drop records (`upright`), so the \
         controllers are designed from the main identifier, whose logs need not reach upright",
    );
    Ok(DesignModel {
        net,
        provenance: "the main identifier from the rig's recorded logs (no near-upright drop \
                     records were given)"
            .into(),
        description: "The main identifier (trained on the rig's recorded logs; \
                      `identifier_upright.ncan` is a copy) is the data source of the inverse \
                      nets, the linearisation, the LQR, the gain tuning (closed-loop runs of \
                      this model, not of the plant) and the delay predictor: [data.recorded] \
                      gives no near-upright drop records (`upright`)."
            .into(),
        against,
        against_short: "the configured plant (not the rig)",
    })
}

/// The stage function for `crate::pipeline::STAGES`.
pub fn control_stage(ctx: &mut Context) -> Result<(), PipelineError> {
    let config = ControlConfig::from_table(&ctx.config.control)?;
    if !config.enabled {
        return Ok(());
    }
    let started = std::time::Instant::now();
    let bar = ctx.progress_bar(3);
    bar.set_prefix("control");
    bar.set_message("upright identification");
    let params = *ctx.plant.params();
    let plant = ctx.plant;
    let mut settings = StageSettings {
        experiment: experiment_settings(&ctx.config, &plant)?,
        ..StageSettings::for_plant(&plant)
    };
    let torque_limit = settings.experiment.torque_limit;
    settings.samples = config.inverse_samples;
    settings.predict_delay = config.predictor;
    settings.training.max_epochs = config.max_epochs;
    settings.training.seed = ctx.config.seed.wrapping_add(11);
    settings.seed = ctx.config.seed.wrapping_add(5);
    let upright_settings = UprightSettings {
        torque: torque_limit,
        training: crate::train::TrainOptions {
            max_epochs: config.max_epochs,
            seed: ctx.config.seed.wrapping_add(21),
            ..UprightSettings::default().training
        },
        seed: ctx.config.seed.wrapping_add(17),
        ..UprightSettings::for_plant(&plant)
    };
    let design = design_source(ctx, &plant, &upright_settings)?;
    let upright_model = IdentifiedModel::new(&design.net)
        .ok_or_else(|| stage_error("the design model is not a 5-input, 2-output identifier"))?;
    // The configured plant: the simulator of a simulated run's data, and for both kinds of
    // run the plant the report evaluates on. Nothing of the design reads it.
    let truth = |x: &[f64; 4], u: f64| plant.accelerations(x, u);
    let mut region = settings.region;
    region[0] = (-torque_limit, torque_limit);
    let upright_error = region_error(&upright_model, &truth, &region, 2000, 1);
    let main_error = ctx
        .identification
        .as_ref()
        .and_then(|id| IdentifiedModel::new(&id.net))
        .map(|m| region_error(&m, &truth, &region, 2000, 1));
    bar.inc(1);
    bar.set_message("inverse nets, design, experiments");
    let upright_file = crate::identify::identifier_file(
        &design.net,
        "identifier_upright",
        &design.provenance,
        plant.actuation().unit(),
    );
    let stage = run_stage(
        &upright_model,
        Some(&upright_model.envelope()),
        Some(&upright_file),
        &plant,
        &settings,
    )
    .map_err(stage_error)?;
    bar.inc(1);
    bar.set_message("report");
    for (net, training) in [("n_u", &stage.n_u_training), ("n_CR", &stage.n_cr_training)] {
        ctx.check_samples(net, settings.samples, training.net.parameter_count());
    }
    let held = |experiment| {
        stage
            .rows
            .iter()
            .any(|r| r.case == "nominal" && r.experiment == experiment && r.metrics.stayed_up)
    };
    for experiment in super::experiment::Experiment::ALL {
        if !held(experiment) {
            ctx.warn(
                true,
                format!(
                    "control: every controller lets the pendulum fall in the nominal {} run",
                    experiment.name()
                ),
            );
        }
    }
    ctx.summary.push(format!(
        "Model every design step used: `{}` ({}): RMS error α̈ {} and β̈ {} rad/s² in the \
         control region against {}{}.",
        super::deploy::MODEL_FILE,
        design.provenance,
        num(upright_error.0[0]),
        num(upright_error.0[1]),
        design.against_short,
        main_error.map_or(String::new(), |(e, _)| format!(
            ", against {} and {} for the main identifier",
            num(e[0]),
            num(e[1])
        )),
    ));
    for experiment in super::experiment::Experiment::ALL {
        ctx.summary
            .push(super::report::best_law_line(&stage.rows, experiment));
    }
    ctx.control_rows = stage.rows.clone();
    let path = ctx.out_dir.join(super::deploy::MODEL_FILE);
    let bytes = upright_file.to_bytes().map_err(stage_error)?;
    crate::fs::write_atomic(&path, &bytes).map_err(|source| PipelineError::Io {
        path: path.clone(),
        source,
    })?;
    let context = OutputContext {
        producer: Producer {
            tool: format!("{} v{}", env!("CARGO_PKG_NAME"), env!("CARGO_PKG_VERSION")),
            binary_crc: own_binary_crc(),
            config: crate::plant::artefact_name(std::path::Path::new(&ctx.config.origin)),
        },
        plant: PlantEntry {
            description: ctx.plant_description.clone(),
            params,
            actuation: plant.actuation(),
        },
        figures: ctx.config.report.figures,
    };
    let mut section = write_control_outputs(
        &stage,
        Some(&upright_file),
        &settings.experiment,
        &context,
        &ctx.out_dir,
        started.elapsed().as_secs_f64(),
    )
    .map_err(stage_error)?;
    let mut intro = format!(
        "Data source of the controller design. {} Every comparison below with \"the plant\" \
         or \"true\" values is against {}. The controllers work near upright; the main \
         identifier's error in the control region (|β| ≤ {:.0}°, |α̇| ≤ {} rad/s, |β̇| ≤ {} rad/s, \
         |u| ≤ {} {}; 2000 random points): ",
        design.description,
        design.against,
        region[2].1.to_degrees(),
        num(region[3].1),
        num(region[4].1),
        num(torque_limit),
        plant.actuation().unit(),
    );
    match main_error {
        Some((e, size)) => intro.push_str(&format!(
            "RMS error α̈ {} and β̈ {} rad/s² (RMS of the true values {} and {}).",
            num(e[0]),
            num(e[1]),
            num(size[0]),
            num(size[1])
        )),
        None => intro.push_str("not available (no identification stage ran)."),
    }
    intro.push_str(&format!(
        " The design model's error in the same region: α̈ {} and β̈ {} rad/s².",
        num(upright_error.0[0]),
        num(upright_error.0[1]),
    ));
    section.body = format!(
        "{}\n\n{}{}",
        intro,
        linearisation_table(&stage.linear, &truth, plant.actuation().unit()),
        section.body
    );
    let (true_linear, _) = super::design::linearise(&truth, 1e-5);
    let unit = plant.actuation().unit();
    let bode = ctx.config.report.figure("bode");
    bode_plot(&ctx.out_dir.join(&bode), &stage.linear, &true_linear, unit).map_err(stage_error)?;
    section.figure(
        bode,
        "Frequency response of the linearisation about upright, identified (solid) against the \
         true plant (dashed): gain and phase from the input to the pendulum angle β and to the \
         arm angle α.",
    );
    let step = ctx.config.report.figure("step");
    step_plot(
        &ctx.out_dir.join(&step),
        &stage.linear,
        &true_linear,
        (&stage.lqr.gains, f64::from(stage.set.lqr.period)),
        8.0,
        unit,
    )
    .map_err(stage_error)?;
    section.figure(
        step,
        format!(
            "Step response of the LQR loop (gains designed on the identified model, sampled at \
             its period) closed around the identified linearisation (solid) and the true one \
             (dashed): a {:.1}° step of the arm angle. Where the two differ, the identified \
             model misleads the design.",
            STEP_ARM_RAD.to_degrees()
        ),
    );
    ctx.report.push(section);
    bar.inc(1);
    bar.finish_and_clear();
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn control_table_errors_name_the_field() {
        let table: toml::Table = toml::from_str("torque_limit = -1.0").unwrap();
        let err = ControlConfig::from_table(&table).unwrap_err().to_string();
        assert!(err.contains("torque_limit"), "{err}");
        let table: toml::Table = toml::from_str("torque_limt = 3.0").unwrap();
        let err = ControlConfig::from_table(&table).unwrap_err().to_string();
        assert!(err.contains("torque_limt"), "{err}");
        let table: toml::Table = toml::from_str("start_deg = \"x\"").unwrap();
        let err = ControlConfig::from_table(&table).unwrap_err().to_string();
        assert!(err.contains("start_deg"), "{err}");
        assert_eq!(
            ControlConfig::from_table(&toml::Table::new()).unwrap(),
            ControlConfig::default()
        );
    }
}
