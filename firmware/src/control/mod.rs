//! Controllers for the rotary inverted pendulum: one `step` per control period.
//!
//! Every controller implements [`Controller`]: it takes the measured state and the reference
//! and returns the torque, with no heap and no panic on any input (non-finite inputs give
//! zero torque and a flag). The host's closed-loop simulation, the QEMU image and the CAN
//! node all call these same functions.
//!
//! Conventions (the plant module of `neurocan-shared` documents the physics): the arm angle
//! `alpha` and pendulum angle `beta` in radians, `beta = 0` upright, rates in rad/s, torque
//! in N·m on the arm.
//!
//! - [`pd`]: PD on the pendulum angle (the thesis' baseline).
//! - [`lqr`]: state feedback on all four states (gains designed on the host).
//! - [`nctc`]: neural computed-torque control (`n_CR` then `n_u`), optionally with integral
//!   action and arm-state feedback, with envelope checks and a safe fallback law.
//! - [`predictor`]: delay compensation through the identified model.
//! - [`excitation`]: the identification excitation's generator (PRBS, APRBS, multisine).
//! - [`any`]: [`AnyController`], one of the above built from a [`LawConfig`] (what a
//!   controller file carries), with an optional predictor in front: the type the CAN node
//!   and the host experiments both run.
//!
//! Every controller is built from a plain configuration struct (defined once, in
//! `neurocan_shared::control`, and re-exported here) whose `validate` is checked by the
//! constructor; a built controller never fails. Each one saturates its torque to
//! `±torque_limit` and runs at the fixed period it was configured with (the caller calls
//! `step` once per period).

pub mod any;
pub mod excitation;
pub mod lqr;
pub mod nctc;
pub mod pd;
pub mod predictor;

pub use any::{AnyController, BuildError, Law, NctcNets};
pub use lqr::{Lqr, LqrConfig};
pub use nctc::{EnvelopePolicy, InverseNet, Nctc, NctcConfig, SafeLaw};
pub use neurocan_shared::control::{ConfigError, ControllerId, LawConfig, Predictor};
pub use pd::{Pd, PdConfig};
pub use predictor::{DelayPredictor, ModelNet};

/// Measured state of the rotary pendulum.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PendulumState {
    /// Arm angle α (rad).
    pub alpha: f32,
    /// Pendulum angle β (rad), zero upright.
    pub beta: f32,
    /// Arm rate α̇ (rad/s).
    pub alpha_rate: f32,
    /// Pendulum rate β̇ (rad/s).
    pub beta_rate: f32,
}

impl PendulumState {
    /// The state as `[α, β, α̇, β̇]`.
    pub fn to_array(&self) -> [f32; 4] {
        [self.alpha, self.beta, self.alpha_rate, self.beta_rate]
    }

    /// Whether every component is finite.
    pub fn is_finite(&self) -> bool {
        self.to_array().iter().all(|v| v.is_finite())
    }
}

/// What the pendulum angle should do now: `β_d`, `β̇_d`, `β̈_d`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Reference {
    /// Desired pendulum angle (rad).
    pub beta: f32,
    /// Desired pendulum rate (rad/s).
    pub beta_rate: f32,
    /// Desired pendulum acceleration (rad/s²).
    pub beta_accel: f32,
}

/// Flags a step raises; several may be set at once.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct StepFlags {
    /// The torque was clipped to the saturation limit.
    pub saturated: bool,
    /// A network input left its training envelope.
    pub envelope_violation: bool,
    /// The configured safe law produced the torque instead of the nominal law.
    pub fallback: bool,
    /// An input was not finite; the torque is zero.
    pub non_finite_input: bool,
}

/// The result of one control step.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StepOutput {
    /// Torque to apply (N·m), already saturated.
    pub torque: f32,
    /// What happened during the step.
    pub flags: StepFlags,
}

/// A discrete-time controller run once per control period.
pub trait Controller {
    /// Compute the torque for the measured `state` and the `reference`.
    fn step(&mut self, state: &PendulumState, reference: &Reference) -> StepOutput;
    /// Forget internal state (integrators, previous samples).
    fn reset(&mut self);
}

/// Clip `torque` to `±limit`; the flag says whether it was clipped. A non-finite torque
/// becomes zero and counts as clipped, so the output is always finite.
pub fn saturate(torque: f32, limit: f32) -> (f32, bool) {
    if !torque.is_finite() {
        return (0.0, true);
    }
    let clipped = torque.clamp(-limit, limit);
    (clipped, clipped != torque)
}

/// The output of a plain state-feedback law: `raw` torque saturated, no other flag.
pub(crate) fn saturated_output(raw: f32, limit: f32) -> StepOutput {
    let (torque, saturated) = saturate(raw, limit);
    StepOutput {
        torque,
        flags: StepFlags {
            saturated,
            ..StepFlags::default()
        },
    }
}

/// Whether every reference component is finite.
pub(crate) fn reference_is_finite(reference: &Reference) -> bool {
    reference.beta.is_finite()
        && reference.beta_rate.is_finite()
        && reference.beta_accel.is_finite()
}

/// The output for a step whose inputs were not finite: zero torque and the flag.
pub(crate) fn non_finite_output() -> StepOutput {
    StepOutput {
        torque: 0.0,
        flags: StepFlags {
            non_finite_input: true,
            ..StepFlags::default()
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn saturate_clips_and_flags() {
        assert_eq!(saturate(0.5, 1.0), (0.5, false));
        assert_eq!(saturate(2.0, 1.0), (1.0, true));
        assert_eq!(saturate(-3.0, 1.0), (-1.0, true));
        assert_eq!(saturate(f32::NAN, 1.0), (0.0, true));
        assert_eq!(saturate(f32::INFINITY, 1.0), (0.0, true));
    }
}
