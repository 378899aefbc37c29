//! The controller stage of `cargo xtask train`: from the identified model to designed
//! controllers, their model files and the experiments' tables.
//!
//! 1. Linearise the identified model about upright (the thesis' offset, `n(0, 0)`, is
//!    reported); design the LQR at the control period.
//! 2. Draw inverse-net samples from the identified model inside the control region (clipped
//!    to the identification net's envelope when one is given) and train `n_u` and `n_CR` with
//!    LM; export them as model files and build the firmware nets from those files.
//! 3. Design PD, NCTC and NCTC+I for each natural frequency of a small grid and keep, per
//!    controller, the one that settles fastest in the nominal setpoint run (a fair tuning
//!    of every controller on the same budget); NCTC+LQR-arm from an LQR on the
//!    feedback-linearised `n_CR`. The tuning's setpoint runs close the loop around the
//!    *identified* model ([`IdentifiedDynamics`]), not the plant; a run that leaves the
//!    model's training data counts as the worse of it and the same run on the model's
//!    linearisation ([`LinearisedDynamics`], [`leaves_data`]).
//! 4. Run the setpoint and servo experiments, nominal and perturbed, on the evaluation
//!    plant.
//!
//! The rule a caller relies on: every design step (linearisation, LQR, inverse-net
//! samples, tuning, delay predictor) reads `identified` and `model_file` only. `plant` is
//! the plant the experiments *evaluate* on, and the source of nothing but its input unit
//! for the net files' signal names; a test checks that a design's files do not change
//! when only `plant`'s parameters do.

use nalgebra::{SMatrix, SVector};
use neurocan_firmware::control::{LqrConfig, ModelNet, NctcConfig, PdConfig, Predictor, SafeLaw};
use neurocan_shared::model::ModelFile;
use neurocan_shared::plant::FurutaPendulum;
use rayon::prelude::*;
use thiserror::Error;

use super::design::{
    feedback_linearised, linearise, lqr_gains, nctc_arm_gains, nctc_gains, nctc_integral_gains,
    pd_gains, AccelerationModel, ErrorPoles, NctcLimits,
};
use super::experiment::{
    run_experiments, Case, ControllerId, ControllerSet, Experiment, ExperimentError,
    ExperimentSettings, Plant, ResultRow,
};
use super::identified::IdentifiedDynamics;
use super::inverse::{
    inverse_samples, symmetric_limit, to_firmware, train_inverse, InverseError, SampleBox,
    TrainedInverse,
};
use super::lqr::{LinearModel, LqrDesign, LqrError};
use super::metrics::{metrics, Metrics};
use super::sim::Trace;
use crate::train::TrainOptions;

/// Why the stage failed.
#[derive(Debug, Error)]
pub enum StageError {
    /// LQR design failed.
    #[error("{what}: {source}")]
    Lqr {
        /// Which design.
        what: &'static str,
        /// Why.
        source: LqrError,
    },
    /// Inverse nets.
    #[error(transparent)]
    Inverse(#[from] InverseError),
    /// Experiments.
    #[error(transparent)]
    Experiment(#[from] ExperimentError),
    /// The design model's data do not reach the control region in one signal.
    #[error(
        "the design model's data never reach the control region: {signal} spans [{:.3}, {:.3}] \
         in its training data, the control region needs [{:.3}, {:.3}] (for a pendulum: give \
         records near upright, e.g. [data.recorded] upright drop records)",
        data.0, data.1, region.0, region.1
    )]
    OutsideData {
        /// The signal (`u`, `alpha`, `beta`, `alpha_rate`, `beta_rate`).
        signal: &'static str,
        /// Its range in the model's training data.
        data: (f64, f64),
        /// Its range in the control region.
        region: (f64, f64),
    },
}

/// Everything the stage is told.
#[derive(Clone, Debug, PartialEq)]
pub struct StageSettings {
    /// The experiments.
    pub experiment: ExperimentSettings,
    /// Control region the inverse nets are trained on: `[u, α, β, α̇, β̇]` ranges (the
    /// torque range is taken as ±torque limit).
    pub region: SampleBox,
    /// Training samples per inverse net.
    pub samples: usize,
    /// Trainer options for both nets.
    pub training: TrainOptions,
    /// Seed of the samples.
    pub seed: u64,
    /// Natural frequencies tried for PD, NCTC and NCTC+I (rad/s).
    pub omega_grid: Vec<f64>,
    /// Damping ratio of the pendulum error poles.
    pub zeta: f64,
    /// Candidate LQR weights: state `[α, β, α̇, β̇]` and input; the tuning keeps one.
    pub lqr_grid: Vec<([f64; 4], f64)>,
    /// Candidate weights of the arm-feedback LQR on the feedback-linearised model (input
    /// `a`); the tuning keeps one.
    pub arm_grid: Vec<([f64; 4], f64)>,
    /// Which law the NCTCs fall back on.
    pub fallback_to_lqr: bool,
    /// With a nominal delay (`experiment.delay > 0`) and an identified model, put a delay
    /// predictor in front of every designed law.
    pub predict_delay: bool,
    /// NCTC+LQR-arm candidates that place the feedback-linearised loop's poles at the
    /// chosen LQR loop's, `z → z^speed` (1: the LQR's own; 2: every time constant halved).
    pub pole_speeds: Vec<f64>,
}

impl Default for StageSettings {
    fn default() -> Self {
        let deg = std::f64::consts::PI / 180.0;
        Self {
            experiment: ExperimentSettings::default(),
            region: [
                (-5.0, 5.0),
                // A little more than one turn, so the wrapped arm angle the NCTC feeds the
                // nets (see `neurocan_firmware::control::nctc`) is always inside.
                (-std::f64::consts::PI - 0.2, std::f64::consts::PI + 0.2),
                (-60.0 * deg, 60.0 * deg),
                (-25.0, 25.0),
                (-12.0, 12.0),
            ],
            samples: 1500,
            training: TrainOptions {
                max_epochs: 150,
                restarts: 1,
                seed: 11,
                ..TrainOptions::default()
            },
            seed: 5,
            omega_grid: vec![4.0, 8.0, 15.0, 30.0, 50.0, 100.0],
            zeta: 0.9,
            lqr_grid: [0.1, 1.0, 10.0]
                .iter()
                .flat_map(|&qa| {
                    [10.0, 100.0].iter().flat_map(move |&qb| {
                        [0.1, 1.0]
                            .iter()
                            .map(move |&r| ([qa, qb, 0.1 * qa, 1.0], r))
                    })
                })
                .collect(),
            // From almost no arm feedback (the pendulum settles as fast as plain NCTC and the
            // arm slows down over many seconds) to a strong one (the arm stops quickly, at the
            // price of a counter-swing of the pendulum).
            arm_grid: [1e-4, 1e-3, 0.01, 0.1, 1.0]
                .iter()
                .flat_map(|&qa| {
                    [1e-3, 0.01, 0.1, 1.0, 10.0].iter().flat_map(move |&qad| {
                        [0.001, 0.01]
                            .iter()
                            .map(move |&r| ([qa, 100.0, qad, 1.0], r))
                    })
                })
                .collect(),
            fallback_to_lqr: true,
            predict_delay: true,
            pole_speeds: vec![0.7, 0.8, 0.9, 1.0, 1.1, 1.25, 1.5, 2.0, 3.0],
        }
    }
}

/// How fast `plant`'s pendulum falls compared with the `thesis-lab` pendulum's: the ratio of
/// their upright instability rates `√(m_p g l_c / J_p)`. The control region's and the upright
/// records' rates are stated for `thesis-lab` and scaled by it (1 for `thesis-lab` itself).
pub fn rate_scale(plant: &FurutaPendulum) -> f64 {
    let rate = |p: &neurocan_shared::plant::FurutaParams| {
        (p.pendulum_mass * p.gravity * p.pendulum_com / p.jp()).sqrt()
    };
    let reference = rate(&neurocan_shared::plant::furuta::THESIS_LAB);
    let scale = rate(plant.params()) / reference;
    if scale.is_finite() && scale > 0.0 {
        scale
    } else {
        1.0
    }
}

impl StageSettings {
    /// The defaults with the control region's rates scaled to `plant` ([`rate_scale`]).
    pub fn for_plant(plant: &FurutaPendulum) -> Self {
        let mut s = Self::default();
        let k = rate_scale(plant);
        for range in &mut s.region[3..] {
            *range = (range.0 * k, range.1 * k);
        }
        s
    }
}

/// The identified model's linearisation about upright as four-state dynamics,
/// `ẋ = A·x + B·u + [0, 0, offset]`: the tuning's second opinion on a closed-loop run that
/// leaves the identified net's training data.
///
/// Inside its data the net is the better model; outside, a tanh net extrapolates flat (a
/// saturated input looks as weak as the largest one it was trained on), while the
/// linearisation extrapolates as a torque-driven pendulum near upright does. A candidate is
/// only as good as the worse of the two says: closed-loop records of a balanced pendulum
/// span a few degrees and a fraction of the input limit, and without this check the tuning
/// picks gains that saturate from the start angle on the rig (issue 22's worn thesis-lab
/// rig: 1.5 s settling against the oracle's 0.85 s).
#[derive(Clone, Copy, Debug)]
pub struct LinearisedDynamics {
    /// `ẋ = A·x + B·u` on `[α, β, α̇, β̇]`.
    pub model: LinearModel<4>,
    /// The model's `[α̈, β̈]` at `x = 0, u = 0`.
    pub offset: [f64; 2],
}

impl neurocan_shared::plant::Dynamics<4> for LinearisedDynamics {
    fn derivative(&self, x: &[f64; 4], u: f64) -> [f64; 4] {
        let dx = self.model.a * SVector::<f64, 4>::from(*x) + self.model.b * u;
        [dx[0], dx[1], dx[2] + self.offset[0], dx[3] + self.offset[1]]
    }
}

/// Whether `trace` leaves `envelope` (`[u, α, β, α̇, β̇]` ranges) at any sample.
pub fn leaves_data(envelope: &SampleBox, trace: &Trace) -> bool {
    let inside = |(lo, hi): (f64, f64), v: f64| (lo..=hi).contains(&v);
    trace
        .state
        .iter()
        .zip(&trace.torque)
        .any(|(x, &u)| !inside(envelope[0], u) || (0..4).any(|i| !inside(envelope[i + 1], x[i])))
}

/// A tuning choice, for the report.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tuning {
    /// Controller.
    pub controller: ControllerId,
    /// Chosen natural frequency (rad/s), `None` for the LQR-designed ones.
    pub omega: Option<f64>,
    /// Nominal setpoint metrics of the choice.
    pub metrics: Metrics,
}

/// What the stage produced.
#[derive(Clone, Debug)]
pub struct ControlStage {
    /// The designed controllers and nets.
    pub set: ControllerSet,
    /// Model file of `n_u`.
    pub n_u_file: ModelFile,
    /// Model file of `n_CR`.
    pub n_cr_file: ModelFile,
    /// Training records.
    pub n_u_training: TrainedInverse,
    /// Training records.
    pub n_cr_training: TrainedInverse,
    /// Identified model linearised about upright.
    pub linear: LinearModel<4>,
    /// `[α̈, β̈]` of the identified model at `x = 0, u = 0`.
    pub offset: [f64; 2],
    /// Four-state LQR design.
    pub lqr: LqrDesign<4>,
    /// Arm-feedback LQR design on the feedback-linearised model.
    pub arm_lqr: LqrDesign<4>,
    /// The tuning choices.
    pub tuning: Vec<Tuning>,
    /// Nominal and robustness rows.
    pub rows: Vec<ResultRow>,
    /// Nominal traces per scenario and controller, for the plots.
    pub traces: Vec<(Experiment, ControllerId, Trace)>,
    /// The sample box actually used.
    pub sample_box: SampleBox,
    /// Per law, the largest initial pendulum angle (deg) it catches from and then holds with
    /// the arm still ([`recoverable_angle`]); `None` if not even the smallest tried.
    pub recoverable: Vec<(ControllerId, Option<f64>)>,
    /// Every law with 0, 1 and 2 samples of delay, without and (if there is a model) with
    /// the delay predictor ([`DELAY_STUDY`]).
    pub delay_rows: Vec<DelayRow>,
}

/// The delays of the delay study (samples).
pub const DELAY_STUDY: [u8; 3] = [0, 1, 2];

/// One run of the delay study.
#[derive(Clone, Debug, PartialEq)]
pub struct DelayRow {
    /// Experiment.
    pub experiment: Experiment,
    /// Law.
    pub controller: ControllerId,
    /// Samples of sensor delay.
    pub delay: u8,
    /// Whether the delay predictor ran in front of the law.
    pub predicted: bool,
    /// The run's metrics.
    pub metrics: Metrics,
}

/// Largest start angle tried (deg).
pub const MAX_START_DEG: f64 = 85.0;

/// Whether a setpoint run counts as caught and held: up the whole run, settled to 1°, and
/// the arm still (|mean α̇| over the second half below 0.3 rad/s).
pub fn caught_and_held(m: &Metrics) -> bool {
    m.stayed_up && m.settling_time.is_some() && m.arm_drift < 0.3
}

/// The largest initial pendulum angle (deg) from which controller `id` of `set` catches the
/// pendulum and holds it with the arm still ([`caught_and_held`]) on `plant`, by the scan of
/// [`largest_caught`].
pub fn recoverable_angle(
    set: &ControllerSet,
    id: ControllerId,
    plant: &Plant,
    settings: &ExperimentSettings,
) -> Result<Option<f64>, ExperimentError> {
    largest_caught(|deg| {
        let s = ExperimentSettings {
            start_deg: deg,
            ..*settings
        };
        let trace = set.run(id, plant, Experiment::Setpoint, &Case::nominal(), &s)?;
        Ok(caught_and_held(&metrics(&trace)))
    })
}

/// The largest start angle (deg) that `caught` accepts: a scan in 5° steps from 5° to
/// [`MAX_START_DEG`] up to the first angle that fails, refined by bisection to 0.5° between
/// the last success and that failure; `None` if 5° fails. Every smaller angle of the scan was
/// caught too; angles between scan points are assumed to behave like their neighbours. The
/// one definition of "largest recoverable angle": the report's (the twin loop) and `neurocan
/// scenario --recoverable`'s (over the bus, on a rig) both scan with it.
pub fn largest_caught<E>(mut caught: impl FnMut(f64) -> Result<bool, E>) -> Result<Option<f64>, E> {
    let mut good: Option<f64> = None;
    let mut bad: Option<f64> = None;
    let mut deg = 5.0;
    while deg <= MAX_START_DEG {
        if caught(deg)? {
            good = Some(deg);
        } else {
            bad = Some(deg);
            break;
        }
        deg += 5.0;
    }
    let (Some(mut lo), Some(mut hi)) = (good, bad) else {
        return Ok(good);
    };
    while hi - lo > 0.5 {
        let mid = 0.5 * (lo + hi);
        if caught(mid)? {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    Ok(Some(lo))
}

fn diag(w: [f64; 4]) -> SMatrix<f64, 4, 4> {
    SMatrix::from_diagonal(&SVector::from(w))
}

/// The inputs and output of `n_u` (`(α̈_w, state) → u`, `u` in `input_unit`) and of `n_CR`
/// (`(β̈_w, state) → α̈_w`), as their model files name them.
pub type NetSignals<'a> = ([(&'a str, &'a str); 5], [(&'a str, &'a str); 1]);

/// See [`NetSignals`].
pub fn inverse_net_signals(input_unit: &str) -> (NetSignals<'_>, NetSignals<'_>) {
    use neurocan_shared::plant::furuta::{with_state, ACCELERATION_SIGNALS};
    let [alpha_acc, beta_acc] = ACCELERATION_SIGNALS;
    (
        (with_state(alpha_acc), [("u", input_unit)]),
        (with_state(beta_acc), [alpha_acc]),
    )
}

/// Run the stage. `identified` is the identification model, `envelope` its training
/// envelope on `[u, α, β, α̇, β̇]` if known; `plant` is the plant the experiments run on
/// (its parameters and actuation).
pub fn run_stage(
    identified: &(impl AccelerationModel + Sync),
    envelope: Option<&SampleBox>,
    model_file: Option<&ModelFile>,
    plant: &FurutaPendulum,
    settings: &StageSettings,
) -> Result<ControlStage, StageError> {
    let model = model_file
        .map(|f| {
            let bytes = f.to_bytes().map_err(|e| InverseError::Export {
                net: "identified model",
                message: e.to_string(),
            })?;
            let view =
                neurocan_shared::model::decode(&bytes).map_err(|e| InverseError::Export {
                    net: "identified model",
                    message: e.to_string(),
                })?;
            ModelNet::from_model(&view).map_err(|e| InverseError::Export {
                net: "identified model",
                message: e.to_string(),
            })
        })
        .transpose()?;
    let ex = &settings.experiment;
    let (period, limit) = (ex.period, ex.torque_limit);
    // 1. Linearisation and LQR.
    let (linear, offset) = linearise(identified, 1e-3);
    let lqr_err = |source| StageError::Lqr {
        what: "four-state LQR",
        source,
    };
    let (first_q, first_r) = settings
        .lqr_grid
        .first()
        .copied()
        .unwrap_or(([1.0, 10.0, 0.1, 1.0], 1.0));
    let (mut lqr_config, mut lqr) =
        lqr_gains(&linear, &diag(first_q), first_r, period, limit).map_err(lqr_err)?;
    // 2. Inverse nets.
    let mut sample_box = settings.region;
    sample_box[0] = (-limit, limit);
    if let Some(env) = envelope {
        const NAMES: [&str; 5] = ["u", "alpha", "beta", "alpha_rate", "beta_rate"];
        for (index, (b, e)) in sample_box.iter_mut().zip(env).enumerate() {
            let clipped = (b.0.max(e.0), b.1.min(e.1));
            if clipped.0 >= clipped.1 {
                return Err(StageError::OutsideData {
                    signal: NAMES[index],
                    data: *e,
                    region: *b,
                });
            }
            *b = clipped;
        }
    }
    let samples = inverse_samples(identified, &sample_box, settings.samples, settings.seed)?;
    let n_u_training = train_inverse(
        "n_u",
        &samples.n_u,
        &samples.n_u_validation,
        &settings.training,
    )?;
    let n_cr_training = train_inverse(
        "n_CR",
        &samples.n_cr,
        &samples.n_cr_validation,
        &settings.training,
    )?;
    let provenance = |what: &str| {
        format!(
            "{what}: 5-20-1 tanh, LM on {} samples drawn from the identified model in the control region",
            settings.samples
        )
    };
    let (n_u_signals, n_cr_signals) = inverse_net_signals(plant.actuation().unit());
    let n_u_file = n_u_training
        .net
        .to_model_file(
            "n_u",
            &provenance("inverse dynamics u = n_u(alpha_acc, alpha, beta, alpha_rate, beta_rate)"),
        )
        .with_signals(&n_u_signals.0, &n_u_signals.1);
    let n_cr_file = n_cr_training
        .net
        .to_model_file(
            "n_cr",
            &provenance(
                "computed reference alpha_acc = n_cr(beta_acc, alpha, beta, alpha_rate, beta_rate)",
            ),
        )
        .with_signals(&n_cr_signals.0, &n_cr_signals.1);
    let n_u = to_firmware("n_u", &n_u_file)?;
    let n_cr = to_firmware("n_CR", &n_cr_file)?;
    let limits = NctcLimits {
        pendulum_accel: symmetric_limit(n_cr_training.net.envelope[0]),
        arm_accel: symmetric_limit(n_u_training.net.envelope[0]),
        integral: 0.5,
    };
    // 3. Tuning on the nominal setpoint, every controller by the same score.
    let nominal = Case::nominal();
    let pendulum = plant;
    let plant = Plant::with_actuation(
        *pendulum.params(),
        pendulum.actuation(),
        period,
        ex.substeps,
        &nominal.name,
    )?;
    let score = |m: &Metrics| {
        (
            if m.inside_envelope && m.stayed_up {
                0
            } else {
                1
            },
            -m.time_up,
            m.settling_time.unwrap_or(f64::INFINITY),
            m.rms_error_deg,
        )
    };
    let better = |m: &Metrics, incumbent: Option<&Metrics>| {
        incumbent.is_none_or(|b| score(m).partial_cmp(&score(b)) == Some(std::cmp::Ordering::Less))
    };
    // The tuning's closed loops run on the identified model, never on `plant`: the design
    // knows the plant only through what was identified. A run that leaves the model's
    // training data is scored by the worse of it and the same run on the identified
    // linearisation (see [`LinearisedDynamics`]).
    let design_model = IdentifiedDynamics { model: identified };
    let linearised = LinearisedDynamics {
        model: linear,
        offset,
    };
    let setpoint = |set: &ControllerSet, id| -> Result<Metrics, StageError> {
        let run = |dynamics: &dyn neurocan_shared::plant::Dynamics<4>| {
            set.run_on(
                id,
                set.predictor,
                &dynamics,
                &plant.integrator,
                Experiment::Setpoint,
                &nominal,
                ex,
            )
        };
        let trace = run(&design_model)?;
        let on_net = metrics(&trace);
        if !envelope.is_some_and(|e| leaves_data(e, &trace)) {
            return Ok(on_net);
        }
        let on_linear = metrics(&run(&linearised)?);
        Ok(if score(&on_linear) > score(&on_net) {
            on_linear
        } else {
            on_net
        })
    };
    // Feedback-linearised model from the firmware n_CR's Jacobian at (a = 0, x = 0).
    let jac = n_cr.jacobian(&SVector::<f32, 5>::zeros()).map(f64::from);
    let virtual_model = feedback_linearised(jac[0], [jac[1], jac[2], jac[3], jac[4]]);
    let arm_err = |source| StageError::Lqr {
        what: "arm-feedback LQR on the feedback-linearised model",
        source,
    };
    let (first_q, first_r) = settings
        .arm_grid
        .first()
        .copied()
        .unwrap_or(([0.01, 100.0, 1.0, 1.0], 0.01));
    let fallback_of = |lqr: &LqrConfig| {
        if settings.fallback_to_lqr {
            SafeLaw::Lqr(*lqr)
        } else {
            SafeLaw::ZeroTorque
        }
    };
    let (nctc_arm, mut arm_lqr) = nctc_arm_gains(
        &virtual_model,
        &diag(first_q),
        first_r,
        limits,
        period,
        limit,
        fallback_of(&lqr_config),
    )
    .map_err(arm_err)?;
    let poles = |omega| ErrorPoles {
        omega,
        zeta: settings.zeta,
    };
    let fallback = fallback_of(&lqr_config);
    let mut set = ControllerSet {
        pd: pd_gains(&linear, poles(settings.omega_grid[0]), period, limit),
        lqr: lqr_config,
        nctc: nctc_gains(
            poles(settings.omega_grid[0]),
            limits,
            period,
            limit,
            fallback,
        ),
        nctc_integral: nctc_integral_gains(
            poles(settings.omega_grid[0]),
            limits,
            period,
            limit,
            fallback,
        ),
        nctc_arm,
        n_cr,
        n_u,
        predictor: (settings.predict_delay && ex.delay > 0 && model.is_some())
            .then_some(Predictor { delay: ex.delay }),
        model,
    };
    let mut tuning = Vec::new();
    // LQR weights first: the NCTCs fall back on the chosen LQR.
    // Each grid's candidates run in parallel and are compared in grid order afterwards, so
    // the choice is the serial loop's (the first of the best).
    let mut best_lqr: Option<Metrics> = None;
    let candidates = settings
        .lqr_grid
        .par_iter()
        .map(|(q, r)| {
            let Ok((config, design)) = lqr_gains(&linear, &diag(*q), *r, period, limit) else {
                return Ok(None);
            };
            let mut trial = set.clone();
            trial.lqr = config;
            Ok(Some((config, design, setpoint(&trial, ControllerId::Lqr)?)))
        })
        .collect::<Result<Vec<_>, StageError>>()?;
    for (config, design, m) in candidates.into_iter().flatten() {
        if better(&m, best_lqr.as_ref()) {
            best_lqr = Some(m);
            (lqr_config, lqr) = (config, design);
        }
    }
    set.lqr = lqr_config;
    let fallback = fallback_of(&lqr_config);
    for c in [&mut set.nctc, &mut set.nctc_integral, &mut set.nctc_arm] {
        c.fallback = fallback;
    }
    if let Some(m) = best_lqr {
        tuning.push(Tuning {
            controller: ControllerId::Lqr,
            omega: None,
            metrics: m,
        });
    }
    let mut best_arm: Option<Metrics> = None;
    let candidates = settings
        .arm_grid
        .par_iter()
        .map(|(q, r)| {
            let Ok((config, design)) = nctc_arm_gains(
                &virtual_model,
                &diag(*q),
                *r,
                limits,
                period,
                limit,
                fallback,
            ) else {
                return Ok(None);
            };
            let mut trial = set.clone();
            trial.nctc_arm = config;
            Ok(Some((
                config,
                design,
                setpoint(&trial, ControllerId::NctcArm)?,
            )))
        })
        .collect::<Result<Vec<_>, StageError>>()?;
    for (config, design, m) in candidates.into_iter().flatten() {
        if better(&m, best_arm.as_ref()) {
            best_arm = Some(m);
            set.nctc_arm = config;
            arm_lqr = design;
        }
    }
    // The LQR's own closed loop, made exact by the nets: arm feedback that gives the
    // feedback-linearised loop the LQR loop's poles, and faster variants of them.
    let lqr_poles = linear
        .discretise(period)
        .map(|d| super::design::poles(&d.closed_loop(&lqr.gains)))
        .unwrap_or_default();
    let candidates = settings
        .pole_speeds
        .par_iter()
        .map(|speed| {
            let Some(config) = super::design::nctc_placed_gains(
                &virtual_model,
                &lqr_poles,
                *speed,
                limits,
                period,
                limit,
                fallback,
            ) else {
                return Ok(None);
            };
            let mut trial = set.clone();
            trial.nctc_arm = config;
            Ok(Some((config, setpoint(&trial, ControllerId::NctcArm)?)))
        })
        .collect::<Result<Vec<_>, StageError>>()?;
    for (config, m) in candidates.into_iter().flatten() {
        if better(&m, best_arm.as_ref()) {
            best_arm = Some(m);
            set.nctc_arm = config;
        }
    }
    if let Some(m) = best_arm {
        tuning.push(Tuning {
            controller: ControllerId::NctcArm,
            omega: None,
            metrics: m,
        });
    }
    for id in [
        ControllerId::Pd,
        ControllerId::Nctc,
        ControllerId::NctcIntegral,
    ] {
        let mut best: Option<(f64, Metrics, PdConfig, NctcConfig)> = None;
        let candidates = settings
            .omega_grid
            .par_iter()
            .map(|&omega| {
                let mut trial = set.clone();
                trial.pd = pd_gains(&linear, poles(omega), period, limit);
                trial.nctc = nctc_gains(poles(omega), limits, period, limit, fallback);
                trial.nctc_integral =
                    nctc_integral_gains(poles(omega), limits, period, limit, fallback);
                let m = setpoint(&trial, id)?;
                let nctc = if id == ControllerId::Nctc {
                    trial.nctc
                } else {
                    trial.nctc_integral
                };
                Ok((omega, m, trial.pd, nctc))
            })
            .collect::<Result<Vec<_>, StageError>>()?;
        for (omega, m, pd, nctc) in candidates {
            if better(&m, best.as_ref().map(|(_, b, _, _)| b)) {
                best = Some((omega, m, pd, nctc));
            }
        }
        if let Some((omega, m, pd, nctc)) = best {
            match id {
                ControllerId::Pd => set.pd = pd,
                ControllerId::Nctc => set.nctc = nctc,
                _ => set.nctc_integral = nctc,
            }
            tuning.push(Tuning {
                controller: id,
                omega: Some(omega),
                metrics: m,
            });
        }
    }
    // 4. Experiments.
    // Every run below is independent of the others: in parallel, collected in the serial
    // order.
    let runs: Vec<(Experiment, ControllerId)> = Experiment::ALL
        .iter()
        .flat_map(|&e| ControllerId::ALL.iter().map(move |&id| (e, id)))
        .collect();
    let traces = runs
        .par_iter()
        .map(|&(experiment, id)| {
            Ok((
                experiment,
                id,
                set.run(id, &plant, experiment, &nominal, ex)?,
            ))
        })
        .collect::<Result<Vec<_>, ExperimentError>>()?;
    let mut cases = vec![nominal.clone()];
    cases.extend(Case::robustness(ex));
    let rows = run_experiments(&set, &ControllerId::ALL, pendulum, &cases, ex)?;
    let recoverable = ControllerId::ALL
        .par_iter()
        .map(|&id| Ok((id, recoverable_angle(&set, id, &plant, ex)?)))
        .collect::<Result<Vec<_>, ExperimentError>>()?;
    let delay_runs: Vec<(u8, bool, Experiment, ControllerId)> = DELAY_STUDY
        .iter()
        .flat_map(|&delay| [(delay, false), (delay, true)])
        .filter(|&(delay, predicted)| !(predicted && (delay == 0 || set.model.is_none())))
        .flat_map(|(delay, predicted)| runs.iter().map(move |&(e, id)| (delay, predicted, e, id)))
        .collect();
    let delay_rows = delay_runs
        .par_iter()
        .map(|&(delay, predicted, experiment, id)| {
            let s = ExperimentSettings { delay, ..*ex };
            let predictor = predicted.then_some(Predictor { delay });
            let trace = set.run_with(id, predictor, &plant, experiment, &nominal, &s)?;
            Ok(DelayRow {
                experiment,
                controller: id,
                delay,
                predicted,
                metrics: metrics(&trace),
            })
        })
        .collect::<Result<Vec<_>, ExperimentError>>()?;
    Ok(ControlStage {
        set,
        n_u_file,
        n_cr_file,
        n_u_training,
        n_cr_training,
        linear,
        offset,
        lqr,
        arm_lqr,
        tuning,
        rows,
        traces,
        sample_box,
        recoverable,
        delay_rows,
    })
}

/// LQR gains as stored in the firmware config, for the report.
pub fn lqr_gain_text(c: &LqrConfig) -> String {
    format!(
        "K = [{:.3}, {:.3}, {:.3}, {:.3}]",
        c.gains[0], c.gains[1], c.gains[2], c.gains[3]
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_linearisation_runs_as_its_equations_with_the_offset() {
        let mut a = SMatrix::<f64, 4, 4>::zeros();
        a[(0, 2)] = 1.0;
        a[(1, 3)] = 1.0;
        a[(2, 1)] = -3.0;
        a[(3, 1)] = 40.0;
        let b = SVector::<f64, 4>::new(0.0, 0.0, 2.0, -5.0);
        let dynamics = LinearisedDynamics {
            model: LinearModel { a, b },
            offset: [0.5, -0.25],
        };
        let dx =
            neurocan_shared::plant::Dynamics::derivative(&dynamics, &[9.0, 0.1, 0.2, 0.3], 1.5);
        // α̇, β̇ from the state; α̈ = −3·0.1 + 2·1.5 + 0.5, β̈ = 40·0.1 − 5·1.5 − 0.25.
        let want = [0.2, 0.3, 3.2, -3.75];
        for (got, want) in dx.iter().zip(want) {
            assert!((got - want).abs() < 1e-12, "{dx:?}");
        }
    }

    #[test]
    fn a_run_leaves_the_data_when_any_sample_of_the_input_or_a_bounded_state_does() {
        let envelope: SampleBox = [
            (-5.0, 5.0),
            (f64::NEG_INFINITY, f64::INFINITY),
            (-0.1, 0.1),
            (-2.0, 2.0),
            (-1.0, 1.0),
        ];
        let trace = |state: [f64; 4], torque: f64| Trace {
            state: vec![[0.0; 4], state],
            torque: vec![0.0, torque],
            ..Trace::default()
        };
        // The arm angle is unbounded: turns of the arm stay inside.
        assert!(!leaves_data(
            &envelope,
            &trace([40.0, 0.05, 1.0, -0.5], 4.0)
        ));
        assert!(leaves_data(&envelope, &trace([0.0, 0.05, 1.0, -0.5], 6.0)));
        assert!(leaves_data(&envelope, &trace([0.0, -0.2, 1.0, -0.5], 0.0)));
        assert!(leaves_data(&envelope, &trace([0.0, 0.0, 0.0, 1.5], 0.0)));
    }
}
