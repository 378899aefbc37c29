//! Neural computed-torque control (NCTC, thesis section III) of the pendulum angle.
//!
//! One step:
//! 1. `e = β_d − β`, `ė = β̇_d − β̇`, and (with integral action) `∫e` over the period;
//! 2. the wanted pendulum acceleration
//!    `a = β̈_d + L1·ė + L0·e + K_i·∫e − k_α·(α − α_d) − k_α̇·(α̇ − α̇_d)`
//!    (the last two terms are the optional arm-state feedback, zero for the thesis' NCTC),
//!    clipped to `±pendulum_accel_limit`;
//! 3. `α̈_w = n_CR(a, α, β, α̇, β̇)`: the arm acceleration that gives that pendulum
//!    acceleration, clipped to `±arm_accel_limit`;
//! 4. `u = n_u(α̈_w, α, β, α̇, β̇)`: the torque that gives that arm acceleration, saturated.
//!
//! Both nets are [`InverseNet`]s with the input order `[wanted acceleration, α, β, α̇, β̇]`
//! (the thesis' `n(q, q̇, a)` with the acceleration first) and one output. The arm angle
//! enters the nets wrapped to `[−π, π]`: the pendulum's dynamics do not depend on it (the
//! plant is symmetric about the motor axis), the nets are trained on one turn, and an arm
//! that has turned several times must not look like a state outside the envelope. The clipping of
//! steps 2–3 keeps the acceleration inputs inside the range the nets were trained on (the
//! host sets the limits from the training data), so an envelope violation means the *state*
//! left the region the nets know. Then (with [`EnvelopePolicy::Fallback`], the default), or
//! when a net output is not finite, the step uses the configured [`SafeLaw`] instead, raises
//! `envelope_violation` and `fallback`, and clears the integrator; with
//! [`EnvelopePolicy::FlagOnly`] the nets keep running and only `envelope_violation` is set. The integrator also does not accumulate while the torque is
//! saturated (anti-windup) and is clamped to `±integral_limit`.
//!
//! With arm feedback, the arm follows a reference `α_d, α̇_d` that the controller generates
//! from the pendulum reference with the same net: each nominal step integrates
//! `α̈_d = n_CR(β̈_d, α_d, β_d, α̇_d, β̇_d) − n_CR(0) − 2λ·α̇_d − λ²·α_d` over one period
//! (explicit Euler): the arm motion that makes the pendulum follow `β_d`. With `β_d ≡ 0` the
//! true map gives `α̈ = 0` whatever `α̇` (the arm's zero dynamics are an integrator), so the
//! net's offset at zero input `n_CR(0)` is removed and a slow leak `λ` =
//! [`ARM_REFERENCE_LEAK`] returns the reference to rest instead of integrating the net's
//! error; a setpoint keeps the arm reference at rest, a sine makes it swing with the
//! pendulum instead of fighting it. The step then costs a third forward pass.
//! [`Controller::reset`] puts the arm reference back to rest.

use nalgebra::SVector;

pub use neurocan_shared::control::{EnvelopePolicy, NctcConfig, SafeLaw};

use super::lqr;
use super::{
    non_finite_output, reference_is_finite, saturate, ConfigError, Controller, PendulumState,
    Reference, StepFlags, StepOutput,
};
use crate::nn::Mlp;

/// Corner frequency `λ` (rad/s) of the leak that returns the arm reference to rest: well
/// below the pendulum motions it follows (a 0.5 Hz sine is 3.1 rad/s).
pub const ARM_REFERENCE_LEAK: f32 = 0.2;

/// The inverse nets `n_CR` and `n_u`: inputs `[wanted acceleration, α, β, α̇, β̇]`, one
/// output, `H` hidden units (thesis: 20).
pub type InverseNet<const H: usize = 20> = Mlp<5, H, 1>;

/// The neural computed-torque controller.
#[derive(Clone, Debug, PartialEq)]
pub struct Nctc<const H: usize = 20> {
    config: NctcConfig,
    n_cr: InverseNet<H>,
    n_u: InverseNet<H>,
    integral: f32,
    /// Arm reference `[α_d, α̇_d]` (used only with arm feedback).
    arm_reference: [f32; 2],
    /// `n_CR` at zero input (its offset), removed from the arm reference's acceleration.
    n_cr_offset: f32,
}

impl<const H: usize> Nctc<H> {
    /// Build from the computed-reference net `n_cr`, the inverse-dynamics net `n_u` and a
    /// validated configuration.
    pub fn new(
        config: NctcConfig,
        n_cr: InverseNet<H>,
        n_u: InverseNet<H>,
    ) -> Result<Self, ConfigError> {
        config.validate()?;
        let offset = n_cr.predict(&SVector::<f32, 5>::zeros()).x;
        Ok(Self {
            n_cr_offset: if offset.is_finite() { offset } else { 0.0 },
            config,
            n_cr,
            n_u,
            integral: 0.0,
            arm_reference: [0.0, 0.0],
        })
    }

    /// The configuration.
    pub fn config(&self) -> &NctcConfig {
        &self.config
    }

    /// The integrator state `∫e` (rad·s).
    pub fn integral(&self) -> f32 {
        self.integral
    }

    /// The arm reference `[α_d, α̇_d]` (rad, rad/s); at rest without arm feedback.
    pub fn arm_reference(&self) -> [f32; 2] {
        self.arm_reference
    }

    fn arm_feedback(&self) -> bool {
        self.config.has_arm_feedback()
    }

    /// Multiply-adds in one step without arm feedback: both nets' forward passes plus the
    /// law's nine.
    pub const MULTIPLY_ADDS: usize = 2 * InverseNet::<H>::MULTIPLY_ADDS + 9;

    /// Multiply-adds in one step with arm feedback: a third `n_CR` pass for the arm
    /// reference, and eight more for the arm terms, the leak and the integration.
    pub const MULTIPLY_ADDS_WITH_ARM: usize = 3 * InverseNet::<H>::MULTIPLY_ADDS + 17;

    /// Advance the arm reference by one period along `n_CR` (held if the reference leaves
    /// the net's envelope).
    fn advance_arm_reference(&mut self, reference: &Reference) {
        let c = &self.config;
        let [alpha_d, rate_d] = self.arm_reference;
        let x = SVector::<f32, 5>::from([
            reference
                .beta_accel
                .clamp(-c.pendulum_accel_limit, c.pendulum_accel_limit),
            wrap_angle(alpha_d),
            reference.beta,
            rate_d,
            reference.beta_rate,
        ]);
        if self.n_cr.envelope_violation(&x).is_some() {
            return;
        }
        let accel = self.n_cr.predict(&x).x
            - self.n_cr_offset
            - 2.0 * ARM_REFERENCE_LEAK * rate_d
            - ARM_REFERENCE_LEAK * ARM_REFERENCE_LEAK * alpha_d;
        if accel.is_finite() {
            let accel = accel.clamp(-c.arm_accel_limit, c.arm_accel_limit);
            self.arm_reference = [alpha_d + rate_d * c.period, rate_d + accel * c.period];
        }
    }

    fn fallback(&mut self, state: &PendulumState, reference: &Reference) -> StepOutput {
        self.integral = 0.0;
        let raw = match &self.config.fallback {
            SafeLaw::ZeroTorque => 0.0,
            SafeLaw::Lqr(gains) => lqr::raw_torque(gains, state, reference),
        };
        let (torque, saturated) = saturate(raw, self.config.torque_limit);
        StepOutput {
            torque,
            flags: StepFlags {
                saturated,
                envelope_violation: true,
                fallback: true,
                non_finite_input: false,
            },
        }
    }
}

impl<const H: usize> Controller for Nctc<H> {
    fn step(&mut self, state: &PendulumState, reference: &Reference) -> StepOutput {
        if !state.is_finite() || !reference_is_finite(reference) {
            return non_finite_output();
        }
        let c = &self.config;
        let e = reference.beta - state.beta;
        let e_rate = reference.beta_rate - state.beta_rate;
        let integral = if c.ki != 0.0 {
            (self.integral + e * c.period).clamp(-c.integral_limit, c.integral_limit)
        } else {
            0.0
        };
        let [alpha_d, rate_d] = if self.arm_feedback() {
            self.arm_reference
        } else {
            [0.0, 0.0]
        };
        let wanted = reference.beta_accel + c.l1 * e_rate + c.l0 * e + c.ki * integral
            - c.arm_gains[0] * (state.alpha - alpha_d)
            - c.arm_gains[1] * (state.alpha_rate - rate_d);
        let wanted = wanted.clamp(-c.pendulum_accel_limit, c.pendulum_accel_limit);
        let [alpha, beta, alpha_rate, beta_rate] = state.to_array();
        let alpha = wrap_angle(alpha);
        let fall_back = c.envelope_policy == EnvelopePolicy::Fallback;
        let x_cr = SVector::<f32, 5>::from([wanted, alpha, beta, alpha_rate, beta_rate]);
        let mut outside = self.n_cr.envelope_violation(&x_cr).is_some();
        if outside && fall_back {
            return self.fallback(state, reference);
        }
        let arm_accel = self.n_cr.predict(&x_cr).x;
        if !arm_accel.is_finite() {
            return self.fallback(state, reference);
        }
        let arm_accel = arm_accel.clamp(-c.arm_accel_limit, c.arm_accel_limit);
        let x_u = SVector::<f32, 5>::from([arm_accel, alpha, beta, alpha_rate, beta_rate]);
        outside |= self.n_u.envelope_violation(&x_u).is_some();
        if outside && fall_back {
            return self.fallback(state, reference);
        }
        let raw = self.n_u.predict(&x_u).x;
        if !raw.is_finite() {
            return self.fallback(state, reference);
        }
        let (torque, saturated) = saturate(raw, c.torque_limit);
        if !saturated {
            self.integral = integral;
        }
        if self.arm_feedback() {
            self.advance_arm_reference(reference);
        }
        StepOutput {
            torque,
            flags: StepFlags {
                saturated,
                envelope_violation: outside,
                ..StepFlags::default()
            },
        }
    }

    fn reset(&mut self) {
        self.integral = 0.0;
        self.arm_reference = [0.0, 0.0];
    }
}

/// `x` wrapped to `[−π, π]` (`x − 2π·round(x / 2π)`).
fn wrap_angle(x: f32) -> f32 {
    libm::remainderf(x, core::f32::consts::TAU)
}

#[cfg(test)]
mod tests {
    extern crate std;

    use std::vec::Vec;

    use neurocan_shared::model::{decode, Activation, Interval, ModelFile};

    use super::*;
    use crate::control::LqrConfig;

    /// A 5-20-1 tanh net computing `≈ Σ coeffs·x` (one hidden unit with a tiny weight,
    /// the output weight undoing it), with the given envelope on every input.
    fn linear_net(coeffs: [f32; 5], envelope: f32) -> InverseNet {
        const SMALL: f32 = 1e-4;
        let mut weights = Vec::new();
        for unit in 0..20 {
            for c in coeffs {
                weights.push(if unit == 0 { c * SMALL } else { 0.0 });
            }
        }
        weights.extend([0.0; 20]);
        weights.push(1.0 / SMALL);
        weights.extend([0.0; 19]);
        let mut file = ModelFile::mlp("test", 5, 20, 1, Activation::Tanh, false, weights);
        file.envelope = std::vec![
            Interval {
                min: -envelope,
                max: envelope
            };
            5
        ];
        let bytes = file.to_bytes().unwrap();
        InverseNet::from_model(&decode(&bytes).unwrap()).unwrap()
    }

    fn config(ki: f32, fallback: SafeLaw) -> NctcConfig {
        NctcConfig {
            l0: 10.0,
            l1: 2.0,
            ki,
            integral_limit: 1.0,
            arm_gains: [0.0, 0.0],
            pendulum_accel_limit: 100.0,
            arm_accel_limit: 100.0,
            period: 0.01,
            torque_limit: 1.0,
            fallback,
            envelope_policy: EnvelopePolicy::Fallback,
        }
    }

    /// `n_CR`: α̈ = −0.5·a; `n_u`: u = 0.01·α̈.
    fn nctc(ki: f32, fallback: SafeLaw) -> Nctc {
        Nctc::new(
            config(ki, fallback),
            linear_net([-0.5, 0.0, 0.0, 0.0, 0.0], 200.0),
            linear_net([0.01, 0.0, 0.0, 0.0, 0.0], 200.0),
        )
        .unwrap()
    }

    const LQR: SafeLaw = SafeLaw::Lqr(LqrConfig {
        gains: [0.0, 2.0, 0.0, 0.0],
        period: 0.01,
        torque_limit: 1.0,
    });

    #[test]
    fn law_composes_both_nets() {
        let mut c = nctc(0.0, SafeLaw::ZeroTorque);
        let s = PendulumState {
            beta: 0.1,
            beta_rate: 0.5,
            ..PendulumState::default()
        };
        let out = c.step(&s, &Reference::default());
        // a = 10·(−0.1) + 2·(−0.5) = −2, α̈ = 1, u = 0.01.
        assert!((out.torque - 0.01).abs() < 1e-5, "{}", out.torque);
        assert_eq!(out.flags, StepFlags::default());
    }

    #[test]
    fn torque_is_saturated() {
        let mut c = Nctc::new(
            config(0.0, SafeLaw::ZeroTorque),
            linear_net([-0.5, 0.0, 0.0, 0.0, 0.0], 200.0),
            linear_net([1.0, 0.0, 0.0, 0.0, 0.0], 200.0),
        )
        .unwrap();
        let s = PendulumState {
            beta: 0.5,
            ..PendulumState::default()
        };
        let out = c.step(&s, &Reference::default());
        assert_eq!(out.torque, 1.0);
        assert!(out.flags.saturated && !out.flags.fallback);
    }

    #[test]
    fn state_outside_envelope_falls_back_to_lqr() {
        let mut c = nctc(1.0, LQR);
        let s = PendulumState {
            beta: 0.1,
            ..PendulumState::default()
        };
        c.step(&s, &Reference::default());
        assert!(c.integral() != 0.0);
        let outside = PendulumState {
            beta: 0.1,
            alpha_rate: 300.0,
            ..PendulumState::default()
        };
        let out = c.step(&outside, &Reference::default());
        assert!(out.flags.envelope_violation && out.flags.fallback);
        assert!((out.torque - -0.2).abs() < 1e-6, "LQR: −2·0.1");
        assert_eq!(c.integral(), 0.0, "fallback clears the integrator");
    }

    #[test]
    fn arm_angle_enters_the_nets_wrapped() {
        // n_u depends on α only: u = 0.01·α; α = 2π + 0.5 looks like 0.5.
        let mut c = Nctc::new(
            config(0.0, SafeLaw::ZeroTorque),
            linear_net([0.0; 5], 200.0),
            linear_net([0.0, 0.01, 0.0, 0.0, 0.0], 4.0),
        )
        .unwrap();
        let s = PendulumState {
            alpha: core::f32::consts::TAU + 0.5,
            ..PendulumState::default()
        };
        let out = c.step(&s, &Reference::default());
        assert!(!out.flags.envelope_violation);
        assert!((out.torque - 0.005).abs() < 1e-5, "{}", out.torque);
        assert!((wrap_angle(-7.0) - (-7.0 + core::f32::consts::TAU)).abs() < 1e-6);
    }

    #[test]
    fn arm_reference_follows_the_pendulum_reference_and_resets() {
        let mut cfg = config(0.0, SafeLaw::ZeroTorque);
        cfg.arm_gains = [1.0, 2.0];
        // n_CR: α̈ = −0.5·a; n_u: u = 0.01·α̈.
        let mut c = Nctc::new(
            cfg,
            linear_net([-0.5, 0.0, 0.0, 0.0, 0.0], 200.0),
            linear_net([0.01, 0.0, 0.0, 0.0, 0.0], 200.0),
        )
        .unwrap();
        let r = Reference {
            beta_accel: 2.0,
            ..Reference::default()
        };
        c.step(&PendulumState::default(), &r);
        // α̈_d = −1 over 10 ms: α̇_d = −0.01, α_d still 0.
        let [a, ad] = c.arm_reference();
        assert!(a.abs() < 1e-9 && (ad + 0.01).abs() < 1e-6, "{a} {ad}");
        c.step(&PendulumState::default(), &r);
        let [a, _] = c.arm_reference();
        assert!((a + 1e-4).abs() < 1e-7, "{a}");
        // The arm term now pulls towards the reference: a = 2 − 1·(0 − α_d) − 2·(0 − α̇_d).
        let out = c.step(&PendulumState::default(), &r);
        let [a, ad] = [-1e-4f32, -0.02f32];
        let wanted = 2.0 + a + 2.0 * ad;
        assert!(
            (out.torque - 0.01 * -0.5 * wanted).abs() < 1e-5,
            "{}",
            out.torque
        );
        c.reset();
        assert_eq!(c.arm_reference(), [0.0, 0.0]);
        // Without arm gains the reference stays at rest.
        let mut plain = nctc(0.0, SafeLaw::ZeroTorque);
        plain.step(&PendulumState::default(), &r);
        assert_eq!(plain.arm_reference(), [0.0, 0.0]);
    }

    #[test]
    fn flag_only_policy_keeps_the_nets_running_outside_the_envelope() {
        let mut cfg = config(1.0, LQR);
        cfg.envelope_policy = EnvelopePolicy::FlagOnly;
        let mut c = Nctc::new(
            cfg,
            linear_net([-0.5, 0.0, 0.0, 0.0, 0.0], 200.0),
            linear_net([0.01, 0.0, 0.0, 0.0, 0.0], 200.0),
        )
        .unwrap();
        let outside = PendulumState {
            beta: 0.1,
            alpha_rate: 300.0,
            ..PendulumState::default()
        };
        let out = c.step(&outside, &Reference::default());
        assert!(out.flags.envelope_violation && !out.flags.fallback);
        // The NCTC law, not LQR's −0.2: a = 10·(−0.1) + ki·∫e, α̈ = −0.5 a, u = 0.01 α̈.
        let wanted = 10.0 * -0.1 + 1.0 * (-0.1 * 0.01);
        assert!(
            (out.torque - 0.01 * -0.5 * wanted).abs() < 1e-5,
            "{}",
            out.torque
        );
    }

    #[test]
    fn fallback_to_zero_torque() {
        let mut c = nctc(0.0, SafeLaw::ZeroTorque);
        let outside = PendulumState {
            beta_rate: -250.0,
            beta: 0.3,
            ..PendulumState::default()
        };
        let out = c.step(&outside, &Reference::default());
        assert_eq!(out.torque, 0.0);
        assert!(out.flags.fallback);
    }

    #[test]
    fn wanted_acceleration_is_clipped_into_the_envelope() {
        let mut cfg = config(0.0, SafeLaw::ZeroTorque);
        cfg.pendulum_accel_limit = 150.0;
        let mut c = Nctc::new(
            cfg,
            linear_net([-0.5, 0.0, 0.0, 0.0, 0.0], 200.0),
            linear_net([0.001, 0.0, 0.0, 0.0, 0.0], 200.0),
        )
        .unwrap();
        // a = 10·(−30) = −300 would leave the ±200 envelope; clipped to −150 it does not.
        let s = PendulumState {
            beta: 30.0,
            ..PendulumState::default()
        };
        let out = c.step(&s, &Reference::default());
        assert!(!out.flags.envelope_violation);
        assert!((out.torque - 0.075).abs() < 1e-4, "{}", out.torque);
    }

    #[test]
    fn non_finite_input_gives_zero_torque_and_keeps_integral() {
        let mut c = nctc(1.0, LQR);
        let s = PendulumState {
            beta: 0.1,
            ..PendulumState::default()
        };
        c.step(&s, &Reference::default());
        let before = c.integral();
        let nan = PendulumState {
            beta: f32::NAN,
            ..PendulumState::default()
        };
        let out = c.step(&nan, &Reference::default());
        assert_eq!(out.torque, 0.0);
        assert!(out.flags.non_finite_input && !out.flags.fallback);
        assert_eq!(c.integral(), before);
    }

    #[test]
    fn integral_accumulates_clamps_and_resets() {
        let mut c = nctc(1.0, LQR);
        let s = PendulumState {
            beta: -0.01,
            ..PendulumState::default()
        };
        c.step(&s, &Reference::default());
        assert!((c.integral() - 1e-4).abs() < 1e-9);
        for _ in 0..20_000 {
            c.step(&s, &Reference::default());
        }
        assert_eq!(c.integral(), 1.0, "clamped at integral_limit");
        c.reset();
        assert_eq!(c.integral(), 0.0);
    }

    #[test]
    fn integrator_holds_while_saturated() {
        let mut c = Nctc::new(
            config(1.0, SafeLaw::ZeroTorque),
            linear_net([-0.5, 0.0, 0.0, 0.0, 0.0], 200.0),
            linear_net([1.0, 0.0, 0.0, 0.0, 0.0], 200.0),
        )
        .unwrap();
        let s = PendulumState {
            beta: 0.5,
            ..PendulumState::default()
        };
        assert!(c.step(&s, &Reference::default()).flags.saturated);
        assert_eq!(c.integral(), 0.0);
    }

    #[test]
    fn bad_config_is_refused() {
        let mut cfg = config(0.0, SafeLaw::ZeroTorque);
        cfg.arm_accel_limit = -1.0;
        let n = linear_net([0.0; 5], 1.0);
        assert_eq!(
            Nctc::new(cfg, n.clone(), n.clone()),
            Err(ConfigError::Limit("arm_accel_limit"))
        );
        let mut cfg = config(0.0, SafeLaw::ZeroTorque);
        cfg.fallback = SafeLaw::Lqr(LqrConfig {
            gains: [f32::NAN, 0.0, 0.0, 0.0],
            period: 0.0,
            torque_limit: 0.0,
        });
        assert_eq!(
            Nctc::new(cfg, n.clone(), n),
            Err(ConfigError::Gain("k_alpha"))
        );
    }
}
