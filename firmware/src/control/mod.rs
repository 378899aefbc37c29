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
