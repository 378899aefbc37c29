//! The `control` stage of `neurocan train` / `cargo xtask train` (see `crate::pipeline`).
//!
//! After the identification stage: identify the pendulum around upright (see
//! [`super::upright`]; the main identifier is excited from hanging and is checked against
//! the plant in the control region, and the report shows both errors), train the inverse
//! nets on the upright identifier, design and tune every controller, run the experiments,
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
//! [`experiment_settings`] is the one place the experiments' settings are derived from a
//! config: the stage and the CAN tools' `--config` both call it.

use serde::Deserialize;

use super::deploy::{own_binary_crc, PlantEntry, Producer};
use super::experiment::ExperimentSettings;
use super::identified::{region_error, IdentifiedModel};
use super::linear_check::{bode_plot, linearisation_table, step_plot, STEP_ARM_RAD};
use super::report::{write_control_outputs, OutputContext};
use super::stage::{run_stage, StageSettings};
use super::upright::{identify_upright, UprightSettings};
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
    let upright = identify_upright(&plant, &ctx.integrator, &upright_settings)
        .map_err(stage_error)?
        .ok_or_else(|| stage_error("the upright records are empty"))?;
    ctx.check_samples(
        "the upright identifier",
        upright.train_samples,
        upright.net.parameter_count(),
    );
    let upright_model = IdentifiedModel::new(&upright.net)
        .ok_or_else(|| stage_error("upright identifier shape"))?;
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
        &upright.net,
        "identifier_upright",
        "identifier around upright: short open-loop records from near-upright states, LM",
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
        "Identifier used for control: `{}` (5-{}-2, trained near upright, where the controllers \
         work): RMS error α̈ {} and β̈ {} rad/s² in the control region{}.",
        super::deploy::MODEL_FILE,
        upright_settings.hidden,
        num(upright_error.0[0]),
        num(upright_error.0[1]),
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
        "Data source of the controller design. The controllers work near upright; the main \
         identifier was excited from x0 = {:?}. Its error in the control region \
         (|β| ≤ 60°, |α̇| ≤ 25 rad/s, |β̇| ≤ 12 rad/s, |u| ≤ {} {}; 2000 random points) against the \
         plant: ",
        ctx.config.data.x0,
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
        " So a second identifier (5-{}-2, LM, {} epochs, {} training and {} validation samples \
         from {} short open-loop records started near upright under a random held torque of up to \
         ±{} {}, cut at |β| = 70°; `identifier_upright.ncan`) is the data source of the inverse \
         nets and of the linearisation, as the thesis recommends (training data from several \
         sets, each exciting another region). Its error in the same region: α̈ {} and β̈ {} rad/s²; \
         validation loss {}.",
        upright_settings.hidden,
        upright.report.total_epochs(),
        upright.train_samples,
        upright.validation_samples,
        upright_settings.records,
        num(torque_limit),
        plant.actuation().unit(),
        num(upright_error.0[0]),
        num(upright_error.0[1]),
        upright
            .report
            .best()
            .best_validation_loss
            .map_or("-".into(), num),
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
