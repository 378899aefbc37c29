//! Dynamic movement primitives on the firmware: a fixed-size rollout of a primitive read
//! from a model file of kind `movement-primitive`.
//!
//! The file layout and the dynamics are those of
//! `neurocan_shared::model::movement_primitive` (discrete and rhythmic forms). On top of
//! them this rollout adds the online feedback of the robotics summary, each off when its
//! gain is zero:
//!
//! - **phase stopping**: with the measured position `ỹ`, the canonical system runs slower
//!   by `1 / (1 + α_pu ‖ỹ − y‖)`, so the primitive waits while the arm is held;
//! - **position coupling**: `τ ẏ = z + α_py (ỹ − y)` pulls the desired position towards the
//!   actual one while it is held;
//! - **goal filtering**: a new goal `g_d` is approached through `ġ = λ (g_d − g)` (the
//!   summary's `ġ = λ(g − g_d)` with the sign of a stable filter), so a goal change does
//!   not jump the acceleration.
//!
//! One [`MovementPrimitive::step`] is one semi-implicit Euler step of `dt`: the scaled
//! velocity `z` first, then the position with the new `z`, then the canonical state and the
//! goal. Everything is `f32` with `libm` (`expf`, `sinf`, `cosf`) in a fixed order, so a
//! rollout gives the same bits on the host and the Cortex-M4 (`cargo xtask qemu` checks it).
//!
//! [`MovementPrimitive::from_model`] is the only way in and refuses a file of another kind,
//! form or size, naming what is wrong; after that no method panics on any input (a
//! non-finite measurement propagates as NaN into the state, it cannot index or divide by
//! zero: the kernels' sum is checked before the division).

use core::f32::consts::TAU;

use nalgebra::{SMatrix, SVector};
use neurocan_shared::model::movement_primitive::{self, Form, MovementPrimitiveError, Spec};
use neurocan_shared::model::{DecodeError, Field, ModelView};

use crate::nn::activation::{DefaultKernel, Kernel};

/// The canonical system's state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Phase {
    /// Discrete: the phase `u`, from 1 towards 0.
    Discrete {
        /// `u`.
        u: f32,
    },
    /// Rhythmic: the angle `φ` in `[0, 2π)` and the radius `r`, from `r0` towards 1.
    Rhythmic {
        /// `φ`.
        angle: f32,
        /// `r`.
        radius: f32,
    },
}

/// The rollout's state: what the primitive remembers between steps.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DmpState<const D: usize> {
    /// Desired position `y`.
    pub position: SVector<f32, D>,
    /// Scaled velocity `z = τ ẏ`.
    pub scaled_velocity: SVector<f32, D>,
    /// The (filtered) goal `g`, or the anchor of a rhythmic primitive.
    pub goal: SVector<f32, D>,
    /// The goal asked for, `g_d`; [`DmpState::goal`] follows it.
    pub goal_target: SVector<f32, D>,
    /// The start `y0` the discrete forcing term scales with (`g − y0`).
    pub start: SVector<f32, D>,
    /// The canonical state.
    pub phase: Phase,
}

impl<const D: usize> DmpState<D> {
    /// Ask for a new goal; the filter moves [`DmpState::goal`] there.
    pub fn set_goal(&mut self, goal: SVector<f32, D>) {
        self.goal_target = goal;
    }
}

/// Online-feedback gains and the step (see the module doc).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Feedback {
    /// Step `dt` (s).
    pub dt: f32,
    /// `α_pu` (per metre, or per unit of the primitive's position): 0 turns phase stopping off.
    pub phase_stop_gain: f32,
    /// `α_py`: 0 turns the position coupling off.
    pub position_coupling: f32,
    /// `λ` (1/s) of the goal filter; 0 makes the goal jump to `g_d` at once.
    pub goal_rate: f32,
}

/// Why a [`Feedback`] is refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum FeedbackError {
    /// `dt` is not finite and positive.
    Step,
    /// A gain is negative or not finite; the name says which.
    Gain(&'static str),
}

impl core::fmt::Display for FeedbackError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::Step => f.write_str("dmp feedback: dt must be finite and positive"),
            Self::Gain(name) => write!(f, "dmp feedback: {name} must be finite and >= 0"),
        }
    }
}

impl core::error::Error for FeedbackError {}

impl Feedback {
    /// The plain rollout at step `dt`: no phase stopping, no coupling, goal changes jump.
    pub const fn open_loop(dt: f32) -> Self {
        Self {
            dt,
            phase_stop_gain: 0.0,
            position_coupling: 0.0,
            goal_rate: 0.0,
        }
    }

    /// Check the step and the gains.
    pub fn validate(&self) -> Result<Self, FeedbackError> {
        if !(self.dt.is_finite() && self.dt > 0.0) {
            return Err(FeedbackError::Step);
        }
        for (name, gain) in [
            ("phase_stop_gain", self.phase_stop_gain),
            ("position_coupling", self.position_coupling),
            ("goal_rate", self.goal_rate),
        ] {
            if !(gain.is_finite() && gain >= 0.0) {
                return Err(FeedbackError::Gain(name));
            }
        }
        Ok(*self)
    }
}

/// What one step produced.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DmpOutput<const D: usize> {
    /// Desired position after the step.
    pub position: SVector<f32, D>,
    /// Desired velocity `ẏ`.
    pub velocity: SVector<f32, D>,
    /// Desired acceleration `ÿ = ż / τ`.
    pub acceleration: SVector<f32, D>,
    /// How much the phase was slowed, `1 / (1 + α_pu ‖ỹ − y‖)` (1 without a measurement).
    pub phase_rate: f32,
}

/// A movement primitive of `D` degrees of freedom and `N` kernels.
#[derive(Clone, Debug, PartialEq)]
pub struct MovementPrimitive<const D: usize, const N: usize> {
    spec: Spec,
    tau: f32,
    /// Kernel centres; the second column is zero for the discrete form.
    centres: SMatrix<f32, N, 2>,
    /// `1 / (2 σ_i²)`.
    sharpness: SVector<f32, N>,
    weights: SMatrix<f32, D, N>,
    /// Discrete: `y0`; rhythmic: the anchor `g`.
    offset: SVector<f32, D>,
    /// Discrete: `g − y0`; rhythmic: the amplitude `A`.
    scale: SVector<f32, D>,
    crc: u32,
}

fn shape(field: Field, expected: usize, found: usize) -> MovementPrimitiveError {
    MovementPrimitiveError::Model(DecodeError::ShapeMismatch {
        field,
        expected: expected as u32,
        found: found as u32,
    })
}

impl<const D: usize, const N: usize> MovementPrimitive<D, N> {
    /// Build from a decoded file: the kind's checks (`movement_primitive::validate`) and
    /// `D` degrees of freedom, `N` kernels.
    pub fn from_model(view: &ModelView<'_>) -> Result<Self, MovementPrimitiveError> {
        let spec = movement_primitive::validate(view)?;
        if spec.dofs != D {
            return Err(shape(Field::Outputs, D, spec.dofs));
        }
        if spec.kernels != N {
            return Err(shape(Field::Hidden, N, spec.kernels));
        }
        let header = &view.header;
        if header.output_denorm.len() != D {
            return Err(shape(Field::OutputDenorm, D, header.output_denorm.len()));
        }
        let mismatch = shape(Field::Weights, header.parameter_count(), view.weights.len());
        let (centres, widths) = view.layer_weights(0).ok_or(mismatch)?;
        let (weights, _) = view.layer_weights(1).ok_or(mismatch)?;
        let dims = spec.form.canonical_dims();
        let mut primitive = Self {
            spec,
            tau: spec.tau(),
            centres: SMatrix::zeros(),
            sharpness: SVector::zeros(),
            weights: SMatrix::zeros(),
            offset: SVector::zeros(),
            scale: SVector::zeros(),
            crc: view.crc,
        };
        // File order is row-major: kernel i's centre is values [i·dims, (i+1)·dims).
        for (index, value) in centres.iter().enumerate() {
            let slot = primitive
                .centres
                .get_mut((index / dims, index % dims))
                .ok_or(mismatch)?;
            *slot = value;
        }
        for (slot, width) in primitive.sharpness.iter_mut().zip(widths.iter()) {
            *slot = 1.0 / (2.0 * width * width);
        }
        for (index, value) in weights.iter().enumerate() {
            let slot = primitive
                .weights
                .get_mut((index / N, index % N))
                .ok_or(mismatch)?;
            *slot = value;
        }
        for ((offset, scale), affine) in primitive
            .offset
            .iter_mut()
            .zip(primitive.scale.iter_mut())
            .zip(header.output_denorm.iter())
        {
            *offset = affine.offset;
            *scale = affine.scale;
        }
        Ok(primitive)
    }

    /// The kind-specific description of the file.
    pub fn spec(&self) -> &Spec {
        &self.spec
    }

    /// The CRC-32 of the model file: its identity.
    pub fn model_crc(&self) -> u32 {
        self.crc
    }

    /// The demonstration's start (discrete) or the anchor (rhythmic).
    pub fn offset(&self) -> SVector<f32, D> {
        self.offset
    }

    /// The demonstration's goal (discrete: `y0 + (g − y0)`) or the anchor (rhythmic).
    pub fn goal(&self) -> SVector<f32, D> {
        match self.spec.form {
            Form::Discrete { .. } => self.offset + self.scale,
            Form::Rhythmic { .. } => self.offset,
        }
    }

    /// At rest at `start`, the canonical system at its beginning, the file's goal.
    pub fn start_at(&self, start: SVector<f32, D>) -> DmpState<D> {
        let phase = match self.spec.form {
            Form::Discrete { .. } => Phase::Discrete { u: 1.0 },
            Form::Rhythmic { start_radius, .. } => Phase::Rhythmic {
                angle: 0.0,
                radius: start_radius,
            },
        };
        let goal = self.goal();
        DmpState {
            position: start,
            scaled_velocity: SVector::zeros(),
            goal,
            goal_target: goal,
            start,
            phase,
        }
    }

    /// The forcing term `f(s)` per degree of freedom at canonical state `phase` (before
    /// the scaling by `g − y0` or `A`), with kernel `K`'s `exp`.
    pub fn forcing_with<K: Kernel>(&self, phase: &Phase) -> SVector<f32, D> {
        let (point, gate) = match *phase {
            Phase::Discrete { u } => ([u, 0.0], u),
            Phase::Rhythmic { angle, radius } => (
                [radius * libm::cosf(angle), radius * libm::sinf(angle)],
                1.0,
            ),
        };
        let mut activation = SVector::<f32, N>::zeros();
        let mut total = 0.0f32;
        for ((slot, centre), sharpness) in activation
            .iter_mut()
            .zip(self.centres.row_iter())
            .zip(self.sharpness.iter())
        {
            let dx = point[0] - centre[0];
            let dy = point[1] - centre[1];
            *slot = K::exp(-(dx * dx + dy * dy) * sharpness);
            total += *slot;
        }
        if total.is_nan() || total <= f32::MIN_POSITIVE {
            // Far from every kernel (or a NaN phase): no forcing rather than 0 / 0.
            return SVector::zeros();
        }
        (self.weights * activation) * (gate / total)
    }

    /// One step with the default kernel; `measured` is the arm's actual position `ỹ`
    /// (none: no phase stopping, no coupling).
    pub fn step(
        &self,
        state: &mut DmpState<D>,
        feedback: &Feedback,
        measured: Option<&SVector<f32, D>>,
    ) -> DmpOutput<D> {
        self.step_with::<DefaultKernel>(state, feedback, measured)
    }

    /// [`Self::step`] with kernel `K`.
    pub fn step_with<K: Kernel>(
        &self,
        state: &mut DmpState<D>,
        feedback: &Feedback,
        measured: Option<&SVector<f32, D>>,
    ) -> DmpOutput<D> {
        let dt = feedback.dt;
        let dt_tau = dt / self.tau;
        let (deviation, phase_rate) = match measured {
            Some(actual) => {
                let deviation = actual - state.position;
                let rate = 1.0 / (1.0 + feedback.phase_stop_gain * deviation.norm());
                (deviation, rate)
            }
            None => (SVector::zeros(), 1.0),
        };
        let strength = match self.spec.form {
            Form::Discrete { .. } => state.goal - state.start,
            Form::Rhythmic { .. } => self.scale,
        };
        let forcing = self
            .forcing_with::<K>(&state.phase)
            .component_mul(&strength);
        let alpha_z = self.spec.alpha_z;
        let beta_z = self.spec.beta_z;
        let scaled_acceleration =
            ((state.goal - state.position) * beta_z - state.scaled_velocity) * alpha_z + forcing;
        state.scaled_velocity += scaled_acceleration * dt_tau;
        let scaled_rate = state.scaled_velocity + deviation * feedback.position_coupling;
        state.position += scaled_rate * dt_tau;
        state.phase = match (state.phase, self.spec.form) {
            (Phase::Discrete { u }, Form::Discrete { phase_decay }) => Phase::Discrete {
                u: u - phase_decay * u * phase_rate * dt_tau,
            },
            (Phase::Rhythmic { angle, radius }, Form::Rhythmic { radius_rate, .. }) => {
                let mut angle = angle + phase_rate * dt_tau;
                if angle >= TAU {
                    angle -= TAU;
                }
                let growth = radius_rate * (1.0 - radius * radius) * radius;
                Phase::Rhythmic {
                    angle,
                    radius: radius + growth * phase_rate * dt,
                }
            }
            // A state from another primitive: restart this one's canonical system.
            (_, _) => self.start_at(state.start).phase,
        };
        if feedback.goal_rate > 0.0 {
            state.goal += (state.goal_target - state.goal) * (feedback.goal_rate * dt);
        } else {
            state.goal = state.goal_target;
        }
        DmpOutput {
            position: state.position,
            velocity: scaled_rate / self.tau,
            acceleration: scaled_acceleration / (self.tau * self.tau),
            phase_rate,
        }
    }
}
