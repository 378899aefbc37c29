//! The closed-loop experiments: setpoint (thesis Fig. 9) and servo (Fig. 10) for every
//! controller, on the nominal plant and under perturbations.
//!
//! The plant is `neurocan_shared::plant::FurutaPendulum` advanced by its RK4
//! [`Integrator`] (internal step = period / substeps) with the torque held over each control
//! period; the controllers are the firmware's structs built from a [`ControllerSet`].
//!
//! - Setpoint: from `β = 30°` (arm at rest, pendulum upright-balanced means it must be
//!   caught and held up) to `β_d = 0`.
//! - Servo: from the same start, `β_d = A sin(2π f t)`.
//! - Robustness: pendulum mass ±20 % (its inertia scales with it, a rod), both frictions
//!   ±20 %, Gaussian sensor noise, one sample of measurement delay.

use neurocan_firmware::control::{
    AnyController, BuildError, InverseNet, LawConfig, LqrConfig, ModelNet, NctcConfig, NctcNets,
    PdConfig, Predictor,
};
use neurocan_firmware::twin::{self, LoopError, ReferenceSignal};
use neurocan_shared::plant::furuta::Actuation;
use neurocan_shared::plant::{FurutaParams, FurutaPendulum, Integrator, ParamError, StepError};
use thiserror::Error;

pub use neurocan_shared::control::ControllerId;

use super::metrics::{metrics, Metrics};
use super::sim::{run_closed_loop, State, Trace};

/// Why an experiment cannot run.
#[derive(Debug, Error)]
pub enum ExperimentError {
    /// A plant parameter is invalid (after a perturbation, too).
    #[error("experiment plant ({case}): {source}")]
    Params {
        /// The case.
        case: String,
        /// The parameter problem.
        source: ParamError,
    },
    /// The integrator settings are invalid.
    #[error("experiment integrator: {0}")]
    Integrator(StepError),
    /// A controller configuration was refused.
    #[error("controller {controller}: {source}")]
    Controller {
        /// Which.
        controller: &'static str,
        /// Why.
        source: BuildError,
    },
    /// The closed loop refused the scenario.
    #[error("{experiment} run: {source}")]
    Loop {
        /// Which experiment.
        experiment: &'static str,
        /// Why.
        source: LoopError,
    },
}

/// The plant of the experiments.
#[derive(Clone, Copy, Debug)]
pub struct Plant {
    /// The pendulum model.
    pub pendulum: FurutaPendulum,
    /// RK4 at its internal step, one control period per call.
    pub integrator: Integrator,
}

impl Plant {
    /// A torque-driven plant sampled at `period` with `substeps` RK4 steps per period.
    pub fn new(
        params: FurutaParams,
        period: f64,
        substeps: u32,
        case: &str,
    ) -> Result<Self, ExperimentError> {
        Self::with_actuation(params, Actuation::Torque, period, substeps, case)
    }

    /// A plant driven as `actuation` says (a voltage drive needs the set's motor).
    pub fn with_actuation(
        params: FurutaParams,
        actuation: Actuation,
        period: f64,
        substeps: u32,
        case: &str,
    ) -> Result<Self, ExperimentError> {
        Ok(Self {
            pendulum: FurutaPendulum::with_actuation(params, actuation).map_err(|source| {
                ExperimentError::Params {
                    case: case.to_owned(),
                    source,
                }
            })?,
            integrator: Integrator::new(period, substeps).map_err(ExperimentError::Integrator)?,
        })
    }

    /// Advance one period under a held torque.
    pub fn advance(&self, x: &State, torque: f64) -> State {
        self.integrator.step(&self.pendulum, x, torque)
    }
}

/// Settings of the experiments (every number the tables depend on).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExperimentSettings {
    /// Control period (s): the thesis' 10 ms.
    pub period: f64,
    /// RK4 steps per control period.
    pub substeps: u32,
    /// Output saturation of every controller, in the plant input's unit (N·m for a torque
    /// drive, V for a voltage drive); the plant's actuator limit unless the config says
    /// otherwise.
    pub torque_limit: f64,
    /// Initial pendulum angle of both experiments (deg).
    pub start_deg: f64,
    /// Setpoint run length (s).
    pub setpoint_duration: f64,
    /// Servo amplitude (deg).
    pub servo_amplitude_deg: f64,
    /// Servo frequency (Hz).
    pub servo_frequency: f64,
    /// Servo run length (s).
    pub servo_duration: f64,
    /// Sensor noise standard deviation `[α, β, α̇, β̇]` for the noise case.
    pub noise_std: State,
    /// Relative perturbation of mass and friction (0.2 = ±20 %).
    pub perturbation: f64,
    /// Samples between sensing and the controller seeing the measurement in the nominal
    /// loop (the deployment's; a case's delay adds to it).
    #[serde(default)]
    pub delay: u8,
}

impl Default for ExperimentSettings {
    fn default() -> Self {
        Self {
            period: 0.01,
            substeps: 10,
            torque_limit: neurocan_shared::plant::furuta::THESIS_LAB.max_torque,
            start_deg: 30.0,
            setpoint_duration: 5.0,
            servo_amplitude_deg: 10.0,
            servo_frequency: 0.5,
            servo_duration: 10.0,
            // An encoder of 4096 counts/rev has a 1.5 mrad step; rates from differences at
            // 10 ms are an order noisier.
            noise_std: [0.002, 0.002, 0.05, 0.05],
            perturbation: 0.2,
            delay: 0,
        }
    }
}

/// The two experiments.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Experiment {
    /// From 30° to 0° (Fig. 9).
    Setpoint,
    /// Track a sine (Fig. 10).
    Servo,
}

impl Experiment {
    /// Both.
    pub const ALL: [Experiment; 2] = [Experiment::Setpoint, Experiment::Servo];

    /// Name for tables, files and the command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::Setpoint => "setpoint",
            Self::Servo => "servo",
        }
    }

    /// The experiment called `name`.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|e| e.name() == name)
    }

    /// Initial state.
    pub fn initial_state(self, s: &ExperimentSettings) -> State {
        [0.0, s.start_deg.to_radians(), 0.0, 0.0]
    }

    /// Run length (s).
    pub fn duration(self, s: &ExperimentSettings) -> f64 {
        match self {
            Self::Setpoint => s.setpoint_duration,
            Self::Servo => s.servo_duration,
        }
    }

    /// The reference.
    pub fn reference(self, s: &ExperimentSettings) -> ReferenceSignal {
        match self {
            Self::Setpoint => ReferenceSignal::Hold { beta: 0.0 },
            Self::Servo => ReferenceSignal::Sine {
                amplitude: s.servo_amplitude_deg.to_radians(),
                frequency: s.servo_frequency,
            },
        }
    }

    /// The closed-loop scenario of this experiment under `case`: the one place a scenario
    /// is made from the settings, for the report, the plant node and the twin alike.
    pub fn scenario(self, s: &ExperimentSettings, case: &Case) -> twin::Scenario {
        twin::Scenario {
            name: self.name(),
            initial: self.initial_state(s),
            reference: self.reference(s),
            steps: (self.duration(s) / s.period).round() as u32,
            noise_std: if case.noise { s.noise_std } else { [0.0; 4] },
            delay: s.delay.saturating_add(case.delay),
            seed: 7,
        }
    }
}

/// Every designed controller and the two inverse nets, ready to be built.
#[derive(Clone, Debug)]
pub struct ControllerSet {
    /// PD.
    pub pd: PdConfig,
    /// LQR.
    pub lqr: LqrConfig,
    /// NCTC.
    pub nctc: NctcConfig,
    /// NCTC with integral action.
    pub nctc_integral: NctcConfig,
    /// NCTC with arm-state feedback.
    pub nctc_arm: NctcConfig,
    /// Computed-reference net.
    pub n_cr: InverseNet,
    /// Inverse-dynamics net.
    pub n_u: InverseNet,
    /// The identified model a delay predictor runs (the upright identifier), if known.
    pub model: Option<ModelNet>,
    /// The delay predictor every law of the set runs (with [`Self::model`]), if any.
    pub predictor: Option<Predictor>,
}

/// A perturbation of the plant or the measurement.
#[derive(Clone, Debug, PartialEq)]
pub struct Case {
    /// Name for tables.
    pub name: String,
    /// Factor on the pendulum mass (and its inertia).
    pub mass_factor: f64,
    /// Factor on both viscous frictions.
    pub friction_factor: f64,
    /// Add sensor noise.
    pub noise: bool,
    /// Samples of measurement delay on top of the settings' nominal delay.
    pub delay: u8,
}

impl Case {
    /// The nominal case.
    pub fn nominal() -> Self {
        Self {
            name: "nominal".into(),
            mass_factor: 1.0,
            friction_factor: 1.0,
            noise: false,
            delay: 0,
        }
    }

    /// The robustness cases (nominal excluded).
    pub fn robustness(settings: &ExperimentSettings) -> Vec<Self> {
        let p = settings.perturbation;
        let pct = (100.0 * p).round();
        let n = Self::nominal();
        vec![
            Self {
                name: format!("mass +{pct}%"),
                mass_factor: 1.0 + p,
                ..n.clone()
            },
            Self {
                name: format!("mass -{pct}%"),
                mass_factor: 1.0 - p,
                ..n.clone()
            },
            Self {
                name: format!("friction +{pct}%"),
                friction_factor: 1.0 + p,
                ..n.clone()
            },
            Self {
                name: format!("friction -{pct}%"),
                friction_factor: 1.0 - p,
                ..n.clone()
            },
            Self {
                name: "sensor noise".into(),
                noise: true,
                ..n.clone()
            },
            Self {
                name: "1-sample delay".into(),
                delay: 1,
                ..n.clone()
            },
            Self {
                name: "2-sample delay".into(),
                delay: 2,
                ..n
            },
        ]
    }

    /// The perturbed parameters.
    pub fn params(&self, nominal: &FurutaParams) -> FurutaParams {
        FurutaParams {
            pendulum_mass: nominal.pendulum_mass * self.mass_factor,
            pendulum_inertia: nominal.pendulum_inertia * self.mass_factor,
            arm_damping: nominal.arm_damping * self.friction_factor,
            pendulum_damping: nominal.pendulum_damping * self.friction_factor,
            ..*nominal
        }
    }
}

impl ControllerSet {
    /// The NCTC configuration of `id`, if it is an NCTC.
    pub fn nctc_config(&self, id: ControllerId) -> Option<&NctcConfig> {
        match id {
            ControllerId::Nctc => Some(&self.nctc),
            ControllerId::NctcIntegral => Some(&self.nctc_integral),
            ControllerId::NctcArm => Some(&self.nctc_arm),
            ControllerId::Pd | ControllerId::Lqr => None,
        }
    }

    /// The law `id` with its designed configuration: what its controller file carries.
    pub fn law(&self, id: ControllerId) -> LawConfig {
        match id {
            ControllerId::Pd => LawConfig::Pd(self.pd),
            ControllerId::Lqr => LawConfig::Lqr(self.lqr),
            ControllerId::Nctc => LawConfig::Nctc(self.nctc),
            ControllerId::NctcIntegral => LawConfig::NctcIntegral(self.nctc_integral),
            ControllerId::NctcArm => LawConfig::NctcArm(self.nctc_arm),
        }
    }

    /// Law `id` built as the node builds it (the firmware's [`AnyController`]), with the
    /// set's predictor.
    pub fn controller(&self, id: ControllerId) -> Result<AnyController, ExperimentError> {
        self.controller_with(id, self.predictor)
    }

    /// Law `id` with `predictor` in front (it needs [`Self::model`]) or none.
    pub fn controller_with(
        &self,
        id: ControllerId,
        predictor: Option<Predictor>,
    ) -> Result<AnyController, ExperimentError> {
        let built = |source| ExperimentError::Controller {
            controller: id.label(),
            source,
        };
        let nets = id.needs_nets().then(|| NctcNets {
            n_cr: self.n_cr.clone(),
            n_u: self.n_u.clone(),
        });
        let law = self.law(id);
        let controller = AnyController::new(&law, nets).map_err(built)?;
        match predictor {
            None => Ok(controller),
            Some(p) => {
                let model = self.model.clone().ok_or(built(BuildError::MissingModel))?;
                controller
                    .with_predictor(p, model, law.period())
                    .map_err(built)
            }
        }
    }

    /// Run controller `id` on `plant` in `experiment` with the measurement options of `case`.
    pub fn run(
        &self,
        id: ControllerId,
        plant: &Plant,
        experiment: Experiment,
        case: &Case,
        settings: &ExperimentSettings,
    ) -> Result<Trace, ExperimentError> {
        self.run_with(id, self.predictor, plant, experiment, case, settings)
    }

    /// [`Self::run`] with `predictor` instead of the set's.
    pub fn run_with(
        &self,
        id: ControllerId,
        predictor: Option<Predictor>,
        plant: &Plant,
        experiment: Experiment,
        case: &Case,
        settings: &ExperimentSettings,
    ) -> Result<Trace, ExperimentError> {
        self.run_on(
            id,
            predictor,
            &plant.pendulum,
            &plant.integrator,
            experiment,
            case,
            settings,
        )
    }

    /// [`Self::run_with`] on any four-state dynamics `dynamics` advanced by `integrator`:
    /// the design tunes on the identified model ([`super::identified::IdentifiedDynamics`])
    /// through this, the experiments evaluate on a [`Plant`].
    #[allow(clippy::too_many_arguments)]
    pub fn run_on(
        &self,
        id: ControllerId,
        predictor: Option<Predictor>,
        dynamics: &impl neurocan_shared::plant::Dynamics<4>,
        integrator: &Integrator,
        experiment: Experiment,
        case: &Case,
        settings: &ExperimentSettings,
    ) -> Result<Trace, ExperimentError> {
        let mut controller = self.controller_with(id, predictor)?;
        run_closed_loop(
            &mut controller,
            dynamics,
            integrator,
            &experiment.scenario(settings, case),
        )
        .map_err(|source| ExperimentError::Loop {
            experiment: experiment.name(),
            source,
        })
    }
}

/// One line of a results table.
#[derive(Clone, Debug, PartialEq)]
pub struct ResultRow {
    /// Experiment.
    pub experiment: Experiment,
    /// Perturbation.
    pub case: String,
    /// Controller.
    pub controller: ControllerId,
    /// Its metrics.
    pub metrics: Metrics,
}

/// Run every controller in `controllers` on both experiments for every case, on `plant`
/// perturbed as each case says.
pub fn run_experiments(
    set: &ControllerSet,
    controllers: &[ControllerId],
    plant: &FurutaPendulum,
    cases: &[Case],
    settings: &ExperimentSettings,
) -> Result<Vec<ResultRow>, ExperimentError> {
    use rayon::prelude::*;
    let mut runs = Vec::new();
    for case in cases {
        let plant = Plant::with_actuation(
            case.params(plant.params()),
            plant.actuation(),
            settings.period,
            settings.substeps,
            &case.name,
        )?;
        for experiment in Experiment::ALL {
            for &id in controllers {
                runs.push((case, plant, experiment, id));
            }
        }
    }
    // Independent runs, in parallel; the rows keep the serial order (case, experiment, law).
    runs.par_iter()
        .map(|&(case, ref plant, experiment, id)| {
            let trace = set.run(id, plant, experiment, case, settings)?;
            Ok(ResultRow {
                experiment,
                case: case.name.clone(),
                controller: id,
                metrics: metrics(&trace),
            })
        })
        .collect()
}

/// The rows as a Markdown table; `unit` is the plant input's (N·m or V).
pub fn markdown_table(rows: &[ResultRow], unit: &str) -> String {
    let mut out = format!(
        "| experiment | case | controller | settling <1° (s) | overshoot (°) | RMS error (°) | RMS 2nd half (°) | peak input ({unit}) | arm drift (rad/s) | final \\|α\\| (rad) | inside envelope | up for (s) |\n\
         |---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        let m = &r.metrics;
        let settling = m
            .settling_time
            .map_or("never".to_owned(), |t| format!("{t:.2}"));
        let envelope = if m.inside_envelope {
            "yes".to_owned()
        } else {
            format!("no ({:.0}% fallback)", 100.0 * m.fallback_fraction)
        };
        out.push_str(&format!(
            "| {} | {} | {} | {} | {:.2} | {:.2} | {:.2} | {:.2} | {:.3} | {:.2} | {} | {} |\n",
            r.experiment.name(),
            r.case,
            r.controller.label(),
            settling,
            m.overshoot_deg,
            m.rms_error_deg,
            m.rms_late_deg,
            m.peak_torque,
            m.arm_drift,
            m.final_arm_angle,
            envelope,
            if m.stayed_up {
                "whole run".to_owned()
            } else {
                format!("{:.2}", m.time_up)
            },
        ));
    }
    out
}
