//! Dynamic movement primitives on the host: learning the forcing term from a demonstration
//! by locally weighted regression, the export to a `movement-primitive` model file, an
//! `f64` reference rollout, and the `dmp` demo (reproduction, phase stopping, goal change,
//! a rhythmic primitive with its discrete start), rolled out by the firmware.
//!
//! The dynamics and the file layout are `neurocan_shared::model::movement_primitive`'s. From
//! a demonstration `y(t)` (sampled every [`DMP_STEP`], derivatives by central differences)
//! the forcing term the transformation system needs is
//! `F(t) = τ² ÿ − α_z (β_z (g − y) − τ ẏ)`, and the primitive produces `k ξ(t) f(s(t))`
//! with `k = g − y0`, `ξ = u` (discrete) or `k = A`, `ξ = 1` (rhythmic). Locally weighted
//! regression fits each kernel's weight alone (Schaal & Atkeson; Ijspeert et al. 2013,
//! eq. 2.14): `w_i = Σ_t ψ_i ξ F/k / Σ_t ψ_i ξ²`.
//!
//! The canonical states the learning sees are those the firmware's rollout steps through:
//! the rhythmic radius follows the same Euler recursion at the same step, in `f64`.
//!
//! [`LearnedPrimitive::to_model_file`] is the one place a primitive's `f64` numbers are
//! rounded to `f32`.

use std::f64::consts::TAU;

use nalgebra::{SVector, Vector2};
use neurocan_firmware::nn::Exact;
use neurocan_firmware::robot::dmp::{Feedback, MovementPrimitive};
use neurocan_firmware::robot::trace::{self, DmpRow, DOFS};
use neurocan_shared::model::movement_primitive::{
    PARAM_ALPHA_Z, PARAM_BETA_Z, PARAM_CANONICAL_RATE, PARAM_FORM, PARAM_PERIOD, PARAM_START_RADIUS,
};
use neurocan_shared::model::{
    decode, Activation, Affine, Interval, Layer, ModelFile, NetworkKind, FORMAT_VERSION,
};
use thiserror::Error;

use super::config::{DmpConfig, PlanConfig, DISCRETE_KERNELS, DMP_STEP, RHYTHMIC_KERNELS};
use super::plan::{self, World};
use super::{failure, write_model, Spread};
use crate::demo::{DemoContext, DemoError};
use crate::report::plot::{self as chart, Panel, Series};
use crate::report::{num, Section};

pub use neurocan_firmware::robot::trace::RHYTHMIC_START;

/// A demonstration: positions of the degrees of freedom sampled every `dt`.
#[derive(Clone, Debug, PartialEq)]
pub struct Demonstration {
    /// Sample period (s).
    pub dt: f64,
    /// Positions, one per sample.
    pub positions: Vec<[f64; DOFS]>,
}

impl Demonstration {
    /// Duration from the first to the last sample (s).
    pub fn duration(&self) -> f64 {
        self.dt * self.positions.len().saturating_sub(1) as f64
    }

    /// Velocities and accelerations by central differences (one-sided at the ends).
    pub fn derivatives(&self) -> (Vec<[f64; DOFS]>, Vec<[f64; DOFS]>) {
        let n = self.positions.len();
        let y = &self.positions;
        let dt = self.dt;
        let diff = |values: &Vec<[f64; DOFS]>| -> Vec<[f64; DOFS]> {
            (0..n)
                .map(|k| {
                    let (a, b, span) = if n < 2 {
                        (0, 0, 1.0)
                    } else if k == 0 {
                        (0, 1, dt)
                    } else if k == n - 1 {
                        (n - 2, n - 1, dt)
                    } else {
                        (k - 1, k + 1, 2.0 * dt)
                    };
                    std::array::from_fn(|d| (values[b][d] - values[a][d]) / span)
                })
                .collect()
        };
        let velocities = diff(y);
        let accelerations = diff(&velocities);
        (velocities, accelerations)
    }
}

/// Why a primitive cannot be learned.
#[derive(Debug, Error, PartialEq)]
pub enum DmpError {
    /// Too few samples for derivatives and kernels.
    #[error("the demonstration has {0} samples, at least 10 are needed")]
    TooShort(usize),
    /// A degree of freedom ends where it starts: the discrete forcing term scales with
    /// `g − y0` and would vanish.
    #[error("degree of freedom {dof} moves by {distance} from start to goal: too little for a discrete primitive")]
    NoMovement {
        /// The degree of freedom.
        dof: usize,
        /// `|g − y0|`.
        distance: f64,
    },
    /// A degree of freedom does not oscillate over the cycles.
    #[error("degree of freedom {dof} has no amplitude over the demonstration's cycles")]
    NoAmplitude {
        /// The degree of freedom.
        dof: usize,
    },
    /// The demonstration is shorter than one period after its transient.
    #[error(
        "the demonstration lasts {duration} s, less than one period ({period} s) after the start"
    )]
    NoCycle {
        /// Its duration.
        duration: f64,
        /// The period.
        period: f64,
    },
}

/// Discrete or rhythmic, with the canonical rate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum LearnedForm {
    /// `α_u`.
    Discrete {
        /// Phase decay.
        alpha_u: f64,
    },
    /// `η`, `r0`.
    Rhythmic {
        /// Radius convergence rate.
        eta: f64,
        /// Start radius.
        start_radius: f64,
    },
}

/// A learned primitive in `f64`.
#[derive(Clone, Debug, PartialEq)]
pub struct LearnedPrimitive {
    /// The form.
    pub form: LearnedForm,
    /// `T`: duration or period (s).
    pub period: f64,
    /// `α_z`.
    pub alpha_z: f64,
    /// `β_z`.
    pub beta_z: f64,
    /// Kernel centres in the canonical space (discrete: second coordinate 0).
    pub centres: Vec<[f64; 2]>,
    /// Kernel widths `σ`.
    pub widths: Vec<f64>,
    /// Weights, `weights[d][i]`.
    pub weights: [Vec<f64>; DOFS],
    /// Discrete: `y0`; rhythmic: anchor `g`.
    pub offset: [f64; DOFS],
    /// Discrete: `g − y0`; rhythmic: amplitude `A`.
    pub scale: [f64; DOFS],
}

impl LearnedPrimitive {
    /// `τ`.
    pub fn tau(&self) -> f64 {
        match self.form {
            LearnedForm::Discrete { .. } => self.period,
            LearnedForm::Rhythmic { .. } => self.period / TAU,
        }
    }

    fn kernel(&self, i: usize, s: [f64; 2]) -> f64 {
        let c = self.centres[i];
        let d2 = (s[0] - c[0]).powi(2) + (s[1] - c[1]).powi(2);
        (-d2 / (2.0 * self.widths[i] * self.widths[i])).exp()
    }

    /// The normalised forcing term `Σ ψ w / Σ ψ` per degree of freedom at canonical point
    /// `s` (without `ξ` and `k`).
    pub fn forcing(&self, s: [f64; 2]) -> [f64; DOFS] {
        let psi: Vec<f64> = (0..self.widths.len()).map(|i| self.kernel(i, s)).collect();
        let total: f64 = psi.iter().sum();
        std::array::from_fn(|d| {
            if total > f64::MIN_POSITIVE {
                psi.iter()
                    .zip(&self.weights[d])
                    .map(|(p, w)| p * w)
                    .sum::<f64>()
                    / total
            } else {
                0.0
            }
        })
    }

    /// The model file (every number rounded to `f32` here).
    pub fn to_model_file(&self, name: &str, provenance: &str) -> ModelFile {
        let n = self.widths.len();
        let (form, dims, rate, extra) = match self.form {
            LearnedForm::Discrete { alpha_u } => (0.0, 1, alpha_u, None),
            LearnedForm::Rhythmic { eta, start_radius } => (1.0, 2, eta, Some(start_radius)),
        };
        let mut params = vec![0.0f32; if extra.is_some() { 6 } else { 5 }];
        params[PARAM_FORM] = form;
        params[PARAM_PERIOD] = self.period as f32;
        params[PARAM_ALPHA_Z] = self.alpha_z as f32;
        params[PARAM_BETA_Z] = self.beta_z as f32;
        params[PARAM_CANONICAL_RATE] = rate as f32;
        if let Some(r0) = extra {
            params[PARAM_START_RADIUS] = r0 as f32;
        }
        let mut weights: Vec<f32> = self
            .centres
            .iter()
            .flat_map(|c| c[..dims].iter().map(|&v| v as f32).collect::<Vec<_>>())
            .collect();
        weights.extend(self.widths.iter().map(|&w| w as f32));
        for row in &self.weights {
            weights.extend(row.iter().map(|&w| w as f32));
        }
        let envelope = match self.form {
            LearnedForm::Discrete { .. } => vec![Interval { min: 0.0, max: 1.0 }],
            LearnedForm::Rhythmic { .. } => vec![
                Interval {
                    min: -1.0,
                    max: 1.0
                };
                2
            ],
        };
        ModelFile {
            format_version: FORMAT_VERSION,
            kind: NetworkKind::MovementPrimitive,
            name: name.to_owned(),
            provenance: provenance.to_owned(),
            layers: vec![
                Layer {
                    inputs: dims as u16,
                    outputs: n as u16,
                    activation: Activation::Gaussian,
                    bias: true,
                },
                Layer {
                    inputs: n as u16,
                    outputs: DOFS as u16,
                    activation: Activation::Linear,
                    bias: false,
                },
            ],
            input_norm: vec![Affine::IDENTITY; dims],
            output_denorm: (0..DOFS)
                .map(|d| Affine {
                    offset: self.offset[d] as f32,
                    scale: self.scale[d] as f32,
                })
                .collect(),
            envelope,
            params,
            input_signals: String::new(),
            output_signals: String::new(),
            weights,
        }
    }

    /// Open-loop rollout in `f64` from rest at `start`, `steps` steps of `dt`: the same
    /// semi-implicit Euler scheme as the firmware's, written independently, for checking it.
    pub fn reference_rollout(&self, start: [f64; DOFS], steps: usize, dt: f64) -> Vec<[f64; DOFS]> {
        let tau = self.tau();
        let goal: [f64; DOFS] = match self.form {
            LearnedForm::Discrete { .. } => std::array::from_fn(|d| self.offset[d] + self.scale[d]),
            LearnedForm::Rhythmic { .. } => self.offset,
        };
        let mut y = start;
        let mut z = [0.0; DOFS];
        let mut u = 1.0f64;
        let (mut angle, mut radius): (f64, f64) = match self.form {
            LearnedForm::Rhythmic { start_radius, .. } => (0.0, start_radius),
            LearnedForm::Discrete { .. } => (0.0, 0.0),
        };
        let mut out = Vec::with_capacity(steps);
        for _ in 0..steps {
            let (s, gate) = match self.form {
                LearnedForm::Discrete { .. } => ([u, 0.0], u),
                LearnedForm::Rhythmic { .. } => ([radius * angle.cos(), radius * angle.sin()], 1.0),
            };
            let f = self.forcing(s);
            for d in 0..DOFS {
                let k = match self.form {
                    LearnedForm::Discrete { .. } => goal[d] - start[d],
                    LearnedForm::Rhythmic { .. } => self.scale[d],
                };
                let accel =
                    self.alpha_z * (self.beta_z * (goal[d] - y[d]) - z[d]) + k * gate * f[d];
                z[d] += accel * dt / tau;
                y[d] += z[d] * dt / tau;
            }
            match self.form {
                LearnedForm::Discrete { alpha_u } => u -= alpha_u * u * dt / tau,
                LearnedForm::Rhythmic { eta, .. } => {
                    angle += dt / tau;
                    if angle >= TAU {
                        angle -= TAU;
                    }
                    radius += eta * (1.0 - radius * radius) * radius * dt;
                }
            }
            out.push(y);
        }
        out
    }
}

/// Kernel widths from the spacing of neighbouring centres, times `factor`.
fn widths_from_spacing(centres: &[[f64; 2]], factor: f64) -> Vec<f64> {
    let gap = |a: [f64; 2], b: [f64; 2]| ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt();
    (0..centres.len())
        .map(|i| {
            let before = (i > 0).then(|| gap(centres[i], centres[i - 1]));
            let after = (i + 1 < centres.len()).then(|| gap(centres[i], centres[i + 1]));
            let spacing = match (before, after) {
                (Some(a), Some(b)) => a.max(b),
                (Some(a), None) | (None, Some(a)) => a,
                (None, None) => 1.0,
            };
            (factor * spacing).max(1e-6)
        })
        .collect()
}

/// The forcing targets `F(t)` of a demonstration for goal `goal` and time constant `tau`.
fn forcing_targets(
    demo: &Demonstration,
    goal: [f64; DOFS],
    tau: f64,
    config: &DmpConfig,
) -> Vec<[f64; DOFS]> {
    let (v, a) = demo.derivatives();
    demo.positions
        .iter()
        .zip(v.iter().zip(&a))
        .map(|(y, (v, a))| {
            std::array::from_fn(|d| {
                tau * tau * a[d] - config.alpha_z * (config.beta_z * (goal[d] - y[d]) - tau * v[d])
            })
        })
        .collect()
}

/// Locally weighted regression of every kernel's weight: `w_i = Σ ψ_i ξ t / Σ ψ_i ξ²`.
fn regress(
    primitive: &mut LearnedPrimitive,
    canonical: &[([f64; 2], f64)],
    targets: &[[f64; DOFS]],
) {
    let n = primitive.widths.len();
    for i in 0..n {
        let mut denominator = 0.0;
        let mut numerators = [0.0; DOFS];
        for ((s, xi), t) in canonical.iter().zip(targets) {
            let psi = primitive.kernel(i, *s);
            denominator += psi * xi * xi;
            for (sum, target) in numerators.iter_mut().zip(t) {
                *sum += psi * xi * target;
            }
        }
        for (row, sum) in primitive.weights.iter_mut().zip(numerators) {
            row[i] = if denominator > 1e-300 {
                sum / denominator
            } else {
                0.0
            };
        }
    }
}

/// The demonstration's sample count, if it is enough for derivatives and kernels.
fn long_enough(demo: &Demonstration) -> Result<usize, DmpError> {
    match demo.positions.len() {
        n if n < 10 => Err(DmpError::TooShort(n)),
        n => Ok(n),
    }
}

/// Learn a discrete primitive of `kernels` kernels from `demo` (start: its first sample,
/// goal: its last, duration: its length).
pub fn learn_discrete(
    demo: &Demonstration,
    kernels: usize,
    config: &DmpConfig,
) -> Result<LearnedPrimitive, DmpError> {
    let n = long_enough(demo)?;
    let start = demo.positions[0];
    let goal = demo.positions[n - 1];
    let scale: [f64; DOFS] = std::array::from_fn(|d| goal[d] - start[d]);
    if let Some(dof) = (0..DOFS).find(|&d| scale[d].abs() < 1e-4) {
        return Err(DmpError::NoMovement {
            dof,
            distance: scale[dof].abs(),
        });
    }
    let period = demo.duration();
    let centres: Vec<[f64; 2]> = (0..kernels)
        .map(|i| {
            let t = i as f64 / (kernels.max(2) - 1) as f64;
            [(-config.alpha_u * t).exp(), 0.0]
        })
        .collect();
    let widths = widths_from_spacing(&centres, config.width_factor);
    let mut primitive = LearnedPrimitive {
        form: LearnedForm::Discrete {
            alpha_u: config.alpha_u,
        },
        period,
        alpha_z: config.alpha_z,
        beta_z: config.beta_z,
        centres,
        widths,
        weights: std::array::from_fn(|_| vec![0.0; kernels]),
        offset: start,
        scale,
    };
    let tau = period;
    let targets: Vec<[f64; DOFS]> = forcing_targets(demo, goal, tau, config)
        .iter()
        .map(|f| std::array::from_fn(|d| f[d] / scale[d]))
        .collect();
    // The firmware's phase after k steps: u_{k+1} = u_k (1 − α_u dt / τ).
    let mut u = 1.0f64;
    let canonical: Vec<([f64; 2], f64)> = (0..n)
        .map(|_| {
            let s = ([u, 0.0], u);
            u -= config.alpha_u * u * demo.dt / tau;
            s
        })
        .collect();
    regress(&mut primitive, &canonical, &targets);
    Ok(primitive)
}

/// The canonical plane point of the rhythmic system after each of `n` steps of `dt`.
fn rhythmic_canonical(n: usize, dt: f64, tau: f64, eta: f64, r0: f64) -> Vec<[f64; 2]> {
    let (mut angle, mut radius) = (0.0f64, r0);
    (0..n)
        .map(|_| {
            let s = [radius * angle.cos(), radius * angle.sin()];
            angle += dt / tau;
            if angle >= TAU {
                angle -= TAU;
            }
            radius += eta * (1.0 - radius * radius) * radius * dt;
            s
        })
        .collect()
}

/// Learn a rhythmic primitive with its discrete start from `demo`, whose movement repeats
/// with period `config.period` after a transient: the anchor and amplitude come from the
/// last whole period, kernels lie along the canonical spiral (transient) and on the unit
/// circle (cycle).
pub fn learn_rhythmic(
    demo: &Demonstration,
    kernels: usize,
    config: &DmpConfig,
) -> Result<LearnedPrimitive, DmpError> {
    let n = long_enough(demo)?;
    let per_period = (config.period / demo.dt).round() as usize;
    if per_period == 0 || per_period >= n {
        return Err(DmpError::NoCycle {
            duration: demo.duration(),
            period: config.period,
        });
    }
    let cycle = &demo.positions[n - per_period..];
    let mut anchor = [0.0; DOFS];
    let mut amplitude = [0.0; DOFS];
    for d in 0..DOFS {
        let (lo, hi) = cycle
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), y| {
                (lo.min(y[d]), hi.max(y[d]))
            });
        anchor[d] = 0.5 * (lo + hi);
        amplitude[d] = 0.5 * (hi - lo);
        if amplitude[d] < 1e-4 {
            return Err(DmpError::NoAmplitude { dof: d });
        }
    }
    let tau = config.period / TAU;
    let canonical = rhythmic_canonical(n, demo.dt, tau, config.eta, config.start_radius);
    let transient = config.transient_kernels.min(kernels.saturating_sub(1));
    let on_cycle = kernels - transient;
    // Transient kernels at canonical points evenly spaced in time until r reaches 0.9.
    let end = canonical
        .iter()
        .position(|s| (s[0] * s[0] + s[1] * s[1]).sqrt() >= 0.9)
        .unwrap_or(n - 1);
    let mut centres: Vec<[f64; 2]> = (0..transient)
        .map(|m| canonical[(m * end) / transient.max(1)])
        .collect();
    let transient_widths = widths_from_spacing(&centres, config.width_factor);
    let cycle_centres: Vec<[f64; 2]> = (0..on_cycle)
        .map(|i| {
            let a = TAU * i as f64 / on_cycle as f64;
            [a.cos(), a.sin()]
        })
        .collect();
    let chord = 2.0 * (std::f64::consts::PI / on_cycle as f64).sin();
    centres.extend(&cycle_centres);
    let mut widths = transient_widths;
    widths.extend(std::iter::repeat_n(config.width_factor * chord, on_cycle));
    let mut primitive = LearnedPrimitive {
        form: LearnedForm::Rhythmic {
            eta: config.eta,
            start_radius: config.start_radius,
        },
        period: config.period,
        alpha_z: config.alpha_z,
        beta_z: config.beta_z,
        centres,
        widths,
        weights: std::array::from_fn(|_| vec![0.0; kernels]),
        offset: anchor,
        scale: amplitude,
    };
    let targets: Vec<[f64; DOFS]> = forcing_targets(demo, anchor, tau, config)
        .iter()
        .map(|f| std::array::from_fn(|d| f[d] / amplitude[d]))
        .collect();
    let canonical: Vec<([f64; 2], f64)> = canonical.into_iter().map(|s| (s, 1.0)).collect();
    regress(&mut primitive, &canonical, &targets);
    Ok(primitive)
}

/// `σ(τ) = 10τ³ − 15τ⁴ + 6τ⁵`: the minimum-jerk time scaling on `[0, 1]`.
pub fn minimum_jerk(t: f64) -> f64 {
    let t = t.clamp(0.0, 1.0);
    t * t * t * (10.0 + t * (-15.0 + 6.0 * t))
}

/// The analytic demonstration the golden discrete primitive is learned from: 2 s of
/// minimum-jerk motion from (0.40, −0.05) m to (0.10, 0.42) m with a 6 cm sideways bump.
pub fn golden_discrete_demonstration() -> Demonstration {
    let (a, b) = (Vector2::new(0.40, -0.05), Vector2::new(0.10, 0.42));
    let normal = Vector2::new(-(b - a)[1], (b - a)[0]).normalize();
    let steps = (2.0 / f64::from(DMP_STEP)).round() as usize;
    Demonstration {
        dt: f64::from(DMP_STEP),
        positions: (0..=steps)
            .map(|k| {
                let s = minimum_jerk(k as f64 / steps as f64);
                let y = a + (b - a) * s + normal * (0.06 * (std::f64::consts::PI * s).sin());
                [y[0], y[1]]
            })
            .collect(),
    }
}

/// A recorded-like wiping movement: at rest at [`RHYTHMIC_START`], it blends over 1.5 s
/// into a figure-eight of ±8 cm by ±5 cm around (0.35, 0.20) m with the period of `config`.
pub fn wiping_demonstration(config: &DmpConfig) -> Demonstration {
    let dt = f64::from(DMP_STEP);
    let steps = (config.rhythmic_duration / dt).round() as usize;
    let start = RHYTHMIC_START.map(f64::from);
    let omega = TAU / config.period;
    Demonstration {
        dt,
        positions: (0..=steps)
            .map(|k| {
                let t = k as f64 * dt;
                let cycle = [
                    0.35 + 0.08 * (omega * t).sin(),
                    0.20 + 0.05 * (2.0 * omega * t).sin(),
                ];
                let blend = minimum_jerk(t / 1.5);
                std::array::from_fn(|d| start[d] + (cycle[d] - start[d]) * blend)
            })
            .collect(),
    }
}

/// The golden primitives the QEMU image embeds: learned from
/// [`golden_discrete_demonstration`] and [`wiping_demonstration`] with the default config.
pub fn golden_files() -> Result<(ModelFile, ModelFile), DmpError> {
    let config = DmpConfig::new(false);
    let discrete = learn_discrete(&golden_discrete_demonstration(), DISCRETE_KERNELS, &config)?;
    let rhythmic = learn_rhythmic(&wiping_demonstration(&config), RHYTHMIC_KERNELS, &config)?;
    Ok((
        discrete.to_model_file(
            "golden-dmp-discrete",
            "host::robot::dmp::golden_discrete_demonstration, DmpConfig defaults",
        ),
        rhythmic.to_model_file(
            "golden-dmp-rhythmic",
            "host::robot::dmp::wiping_demonstration, DmpConfig defaults",
        ),
    ))
}

/// The firmware primitive for a model file, encoded and decoded as the device would.
pub fn firmware_primitive<const N: usize>(
    file: &ModelFile,
) -> Result<MovementPrimitive<DOFS, N>, String> {
    let bytes = file.to_bytes().map_err(|e| e.to_string())?;
    let view = decode(&bytes).map_err(|e| e.to_string())?;
    MovementPrimitive::from_model(&view).map_err(|e| e.to_string())
}

/// The firmware's open-loop rollout from `start` for `steps` steps (exact kernel).
pub fn firmware_rollout<const N: usize>(
    primitive: &MovementPrimitive<DOFS, N>,
    start: [f64; DOFS],
    steps: usize,
) -> Vec<[f64; DOFS]> {
    let feedback = Feedback::open_loop(DMP_STEP);
    let mut state = primitive.start_at(SVector::from(start.map(|v| v as f32)));
    (0..steps)
        .map(|_| {
            let y = primitive
                .step_with::<Exact>(&mut state, &feedback, None)
                .position;
            [f64::from(y[0]), f64::from(y[1])]
        })
        .collect()
}

/// Position errors of a rollout against the demonstration it reproduces: rollout row `k`
/// is the position after `k + 1` steps, demonstration sample `k + 1`.
pub fn reproduction_errors(demo: &Demonstration, rollout: &[[f64; DOFS]]) -> Vec<f64> {
    demo.positions
        .iter()
        .skip(1)
        .zip(rollout)
        .map(|(a, b)| ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt())
        .collect()
}

/// The demonstration of the planned path: the RRT-Connect path's corners cut (Chaikin,
/// only where the cut stays collision-free), timed with minimum jerk along its C-space
/// length over `duration`, mapped to the tip.
pub fn plan_demonstration(
    world: &World,
    waypoints: &[Vector2<f64>],
    plan_config: &PlanConfig,
    duration: f64,
) -> Demonstration {
    let mut path = waypoints.to_vec();
    let mut checks = 0;
    for _ in 0..4 {
        let mut cut = vec![path[0]];
        for w in path.windows(2) {
            let q = w[0] * 0.75 + w[1] * 0.25;
            let r = w[0] * 0.25 + w[1] * 0.75;
            cut.push(q);
            cut.push(r);
        }
        cut.push(path[path.len() - 1]);
        let free = cut
            .windows(2)
            .all(|w| world.edge_free(&w[0], &w[1], plan_config.resolution, &mut checks));
        if !free {
            break;
        }
        path = cut;
    }
    let dense = plan::densify(&path, 0.002);
    let mut arc = vec![0.0];
    for w in dense.windows(2) {
        arc.push(arc[arc.len() - 1] + (w[1] - w[0]).norm());
    }
    let total = arc[arc.len() - 1];
    let dt = f64::from(DMP_STEP);
    let steps = (duration / dt).round() as usize;
    let mut at = 0usize;
    let positions = (0..=steps)
        .map(|k| {
            let s = total * minimum_jerk(k as f64 / steps as f64);
            while at + 1 < arc.len() - 1 && arc[at + 1] < s {
                at += 1;
            }
            let span = (arc[at + 1] - arc[at]).max(1e-12);
            let f = ((s - arc[at]) / span).clamp(0.0, 1.0);
            let q = dense[at] + (dense[at + 1] - dense[at]) * f;
            let x = world.arm.forward(&q);
            [x[0], x[1]]
        })
        .collect();
    Demonstration { dt, positions }
}

/// What the `dmp` demo measured.
#[derive(Clone, Debug)]
pub struct DmpFigures {
    /// Discrete primitive of the planned path: reproduction errors (m).
    pub discrete: Spread,
    /// Rhythmic primitive: reproduction errors over the transient, the first 1.5 s (m).
    pub rhythmic_transient: Spread,
    /// Rhythmic primitive: over the cycles after it (m).
    pub rhythmic_cycle: Spread,
    /// Largest `|f32 rollout − f64 reference rollout|` of both primitives (m).
    pub firmware_vs_reference: f64,
    /// Phase left when the unperturbed rollout had run 1.1 s, and with the arm held from
    /// 0.6 s to 1.1 s.
    pub phase_free_and_held: (f64, f64),
    /// Largest one-step acceleration change at the goal change, unfiltered and filtered.
    pub goal_jump: (f64, f64),
    /// The learned files.
    pub files: (ModelFile, ModelFile),
    /// The demonstrations.
    pub demos: (Demonstration, Demonstration),
    /// The firmware rollouts.
    pub rollouts: (Vec<[f64; DOFS]>, Vec<[f64; DOFS]>),
}

/// Learn both primitives, roll them out on the firmware, perturb them.
pub fn run(
    config: &DmpConfig,
    plan_config: &PlanConfig,
    seed: u64,
) -> Result<DmpFigures, DemoError> {
    let plans = plan::run(plan_config, seed)?;
    let world = World::new(plan_config);
    let demo = plan_demonstration(&world, &plans.rrt.waypoints, plan_config, config.duration);
    let discrete = learn_discrete(&demo, DISCRETE_KERNELS, config)
        .map_err(|e| failure("dmp: learning the planned path", e))?;
    let wiping = wiping_demonstration(config);
    let rhythmic = learn_rhythmic(&wiping, RHYTHMIC_KERNELS, config)
        .map_err(|e| failure("dmp: learning the wiping movement", e))?;
    let files = (
        discrete.to_model_file(
            "dmp-planned-path",
            &format!("discrete primitive of the RRT-Connect path (seed {seed}), {DISCRETE_KERNELS} kernels, LWR"),
        ),
        rhythmic.to_model_file(
            "dmp-wiping",
            &format!("rhythmic primitive with discrete start, {RHYTHMIC_KERNELS} kernels, LWR"),
        ),
    );
    let d_fw: MovementPrimitive<DOFS, DISCRETE_KERNELS> =
        firmware_primitive(&files.0).map_err(|e| failure("dmp: discrete file", e))?;
    let r_fw: MovementPrimitive<DOFS, RHYTHMIC_KERNELS> =
        firmware_primitive(&files.1).map_err(|e| failure("dmp: rhythmic file", e))?;
    let d_steps = demo.positions.len() - 1;
    let r_steps = wiping.positions.len() - 1;
    let d_roll = firmware_rollout(&d_fw, demo.positions[0], d_steps);
    let r_roll = firmware_rollout(&r_fw, wiping.positions[0], r_steps);
    let gap = |a: &[[f64; DOFS]], b: &[[f64; DOFS]]| {
        a.iter()
            .zip(b)
            .map(|(x, y)| (x[0] - y[0]).abs().max((x[1] - y[1]).abs()))
            .fold(0.0f64, f64::max)
    };
    let firmware_vs_reference = gap(
        &d_roll,
        &discrete.reference_rollout(demo.positions[0], d_steps, f64::from(DMP_STEP)),
    )
    .max(gap(
        &r_roll,
        &rhythmic.reference_rollout(wiping.positions[0], r_steps, f64::from(DMP_STEP)),
    ));
    let discrete_errors = reproduction_errors(&demo, &d_roll);
    let wiping_errors = reproduction_errors(&wiping, &r_roll);
    let transient_steps = (1.5 / f64::from(DMP_STEP)) as usize;
    let (transient, cycles) = wiping_errors.split_at(transient_steps.min(wiping_errors.len()));

    // Phase stopping and goal change: the trace scenarios, with and without their events.
    let held = trace::discrete_scenario(d_fw.offset().into());
    let phase_at = |scenario: &trace::DmpScenario, step: u32| {
        let mut u = f64::NAN;
        trace::run_dmp(&d_fw, scenario, |row: &DmpRow| {
            if row.step == step {
                if let neurocan_firmware::robot::dmp::Phase::Discrete { u: v } = row.phase {
                    u = f64::from(v);
                }
            }
        });
        u
    };
    let free = trace::DmpScenario {
        hold: (0, 0),
        ..held
    };
    let phase_free_and_held = (phase_at(&free, held.hold.1), phase_at(&held, held.hold.1));
    let jump = |goal_rate: f32| {
        let scenario = trace::DmpScenario {
            hold: (0, 0),
            feedback: Feedback {
                goal_rate,
                ..held.feedback
            },
            ..held
        };
        let mut previous = SVector::<f32, DOFS>::zeros();
        let mut worst = 0.0f64;
        trace::run_dmp(&d_fw, &scenario, |row| {
            if (scenario.goal_change.0..=scenario.goal_change.0 + 1).contains(&row.step) {
                worst = worst.max(f64::from((row.output.acceleration - previous).norm()));
            }
            previous = row.output.acceleration;
        });
        worst
    };
    Ok(DmpFigures {
        discrete: Spread::of(&discrete_errors),
        rhythmic_transient: Spread::of(transient),
        rhythmic_cycle: Spread::of(cycles),
        firmware_vs_reference,
        phase_free_and_held,
        goal_jump: (jump(0.0), jump(held.feedback.goal_rate)),
        files,
        demos: (demo, wiping),
        rollouts: (d_roll, r_roll),
    })
}

/// `neurocan demo dmp`.
pub fn demo(ctx: &DemoContext) -> Result<Section, DemoError> {
    let config = DmpConfig::new(ctx.quick);
    let plan_config = PlanConfig::new(ctx.quick);
    let fig = run(&config, &plan_config, ctx.seed)?;
    write_model(&ctx.out_dir, "demo-dmp-discrete.ncan", &fig.files.0)?;
    write_model(&ctx.out_dir, "demo-dmp-rhythmic.ncan", &fig.files.1)?;
    let dt = f64::from(DMP_STEP);
    let columns = |rows: &[[f64; DOFS]], d: usize| rows.iter().map(|r| r[d]).collect::<Vec<_>>();
    let times =
        |n: usize, first: usize| (0..n).map(|k| (k + first) as f64 * dt).collect::<Vec<_>>();
    let (demo_d, demo_r) = &fig.demos;
    let (roll_d, roll_r) = &fig.rollouts;
    let td = times(demo_d.positions.len(), 0);
    let trd = times(roll_d.len(), 1);
    let tr = times(demo_r.positions.len(), 0);
    let trr = times(roll_r.len(), 1);
    let discrete = [
        columns(&demo_d.positions, 0),
        columns(roll_d, 0),
        columns(&demo_d.positions, 1),
        columns(roll_d, 1),
    ];
    let rhythmic = [
        columns(&demo_r.positions, 0),
        columns(roll_r, 0),
        columns(&demo_r.positions, 1),
        columns(roll_r, 1),
    ];
    /// Demonstration (solid) against rollout (dashed), x then y.
    fn versus<'a>(
        title: &str,
        demo_time: &'a [f64],
        rollout_time: &'a [f64],
        values: &'a [Vec<f64>; 4],
    ) -> Panel<'a> {
        Panel {
            title: title.into(),
            x_label: "t (s)".into(),
            y_label: "position (m)".into(),
            log_y: false,
            series: vec![
                Series::solid("demo x", demo_time, &values[0]),
                Series::dashed("firmware x", rollout_time, &values[1]),
                Series::solid("demo y", demo_time, &values[2]),
                Series::dashed("firmware y", rollout_time, &values[3]),
            ],
        }
    }
    let reproduction = "demo-dmp-reproduction.png";
    chart::draw(
        &ctx.out_dir.join(reproduction),
        &[
            versus(
                "Discrete primitive of the planned path (tip)",
                &td,
                &trd,
                &discrete,
            ),
            versus(
                "Rhythmic primitive with its discrete start (wiping)",
                &tr,
                &trr,
                &rhythmic,
            ),
        ],
        900,
        320,
    )
    .map_err(|e| failure("dmp: plot", e))?;

    let primitive: MovementPrimitive<DOFS, DISCRETE_KERNELS> =
        firmware_primitive(&fig.files.0).map_err(|e| failure("dmp: discrete file", e))?;
    let held = trace::discrete_scenario(primitive.offset().into());
    let quiet = trace::DmpScenario {
        hold: (0, 0),
        goal_change: (u32::MAX, [0.0; 2]),
        ..held
    };
    let filtered = trace::DmpScenario {
        hold: (0, 0),
        ..held
    };
    let jumping = trace::DmpScenario {
        feedback: Feedback {
            goal_rate: 0.0,
            ..held.feedback
        },
        ..filtered
    };
    let record = |scenario: &trace::DmpScenario| {
        let mut phase = Vec::new();
        let mut x = Vec::new();
        let mut accel = Vec::new();
        trace::run_dmp(&primitive, scenario, |row| {
            if let neurocan_firmware::robot::dmp::Phase::Discrete { u } = row.phase {
                phase.push(f64::from(u));
            }
            x.push(f64::from(row.output.position[0]));
            accel.push(f64::from(row.output.acceleration[0]));
        });
        (phase, x, accel)
    };
    let (quiet_u, quiet_x, quiet_a) = record(&quiet);
    let (held_u, held_x, _) = record(&held);
    let (_, filtered_x, filtered_a) = record(&filtered);
    let (_, jump_x, jump_a) = record(&jumping);
    let t = times(quiet_u.len(), 1);
    let feedback_file = "demo-dmp-feedback.png";
    chart::draw(
        &ctx.out_dir.join(feedback_file),
        &[
            Panel {
                title: format!(
                    "Phase stopping: arm held from {:.1} s to {:.1} s",
                    f64::from(held.hold.0) * dt,
                    f64::from(held.hold.1) * dt
                ),
                x_label: "t (s)".into(),
                y_label: "phase u".into(),
                log_y: false,
                series: vec![
                    Series::solid("free", &t, &quiet_u),
                    Series::dashed("held", &t, &held_u),
                ],
            },
            Panel {
                title: "Desired x: free, held, goal moved".into(),
                x_label: "t (s)".into(),
                y_label: "x (m)".into(),
                log_y: false,
                series: vec![
                    Series::solid("free", &t, &quiet_x),
                    Series::dashed("held", &t, &held_x),
                    Series::dashed("goal moved, filtered", &t, &filtered_x),
                    Series::dashed("goal moved, jump", &t, &jump_x),
                ],
            },
            Panel {
                title: format!(
                    "Goal change at {:.1} s: x acceleration",
                    f64::from(held.goal_change.0) * dt
                ),
                x_label: "t (s)".into(),
                y_label: "acceleration (m/s²)".into(),
                log_y: false,
                series: vec![
                    Series::solid("no goal change", &t, &quiet_a),
                    Series::dashed("filtered", &t, &filtered_a),
                    Series::dashed("jump", &t, &jump_a),
                ],
            },
        ],
        900,
        300,
    )
    .map_err(|e| failure("dmp: plot", e))?;

    let mut section = Section::new("Robot: dynamic movement primitives");
    section
        .paragraph(format!(
            "A discrete primitive ({DISCRETE_KERNELS} kernels, α_z = {}, β_z = {}, α_u = {}) \
             learned by locally weighted regression from the RRT-Connect path of the planning \
             demo (corners cut, minimum-jerk timing over {} s, mapped to the tip), and a \
             rhythmic primitive ({RHYTHMIC_KERNELS} kernels, {} of them along the transient) \
             with its discrete start, learned from a wiping movement that starts at rest and \
             blends into a figure-eight of period {} s. Both are rolled out by the firmware \
             (`f32`, step {:.2} s) from the model files they were exported to.",
            config.alpha_z,
            config.beta_z,
            config.alpha_u,
            config.duration,
            config.transient_kernels,
            config.period,
            dt
        ))
        .table(
            &["primitive", "RMS [mm]", "max [mm]"],
            &[
                vec![
                    "discrete, planned path".to_string(),
                    num(fig.discrete.rms * 1e3),
                    num(fig.discrete.max * 1e3),
                ],
                vec![
                    "rhythmic, transient (first 1.5 s)".to_string(),
                    num(fig.rhythmic_transient.rms * 1e3),
                    num(fig.rhythmic_transient.max * 1e3),
                ],
                vec![
                    "rhythmic, cycles".to_string(),
                    num(fig.rhythmic_cycle.rms * 1e3),
                    num(fig.rhythmic_cycle.max * 1e3),
                ],
            ],
        )
        .paragraph(format!(
            "The firmware's `f32` rollout stays within {} mm of an independent `f64` \
             reference rollout. Holding the arm from {:.1} s to {:.1} s (phase stopping, \
             α_pu = {} /m) leaves the phase at {} instead of {}; a goal change of (+2, −3) cm \
             at {:.1} s jumps the acceleration by {} m/s² in one step unfiltered and by {} m/s² \
             through the goal filter ġ = λ(g_d − g), λ = {} /s.",
            num(fig.firmware_vs_reference * 1e3),
            f64::from(held.hold.0) * dt,
            f64::from(held.hold.1) * dt,
            held.feedback.phase_stop_gain,
            num(fig.phase_free_and_held.1),
            num(fig.phase_free_and_held.0),
            f64::from(held.goal_change.0) * dt,
            num(fig.goal_jump.0),
            num(fig.goal_jump.1),
            held.feedback.goal_rate,
        ))
        .figure(reproduction, "Demonstrations and the firmware's rollouts")
        .figure(feedback_file, "Phase stopping and the filtered goal change");
    Ok(section)
}
