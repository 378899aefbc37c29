//! PD control of the pendulum angle: the thesis' baseline, `u = K_p·e + K_d·ė` with
//! `e = β_d − β`.
//!
//! The arm states are not fed back, so the arm drifts (its speed settles to a constant, as
//! the thesis observed). The gains are signed: which sign stabilises depends on how a
//! positive torque accelerates the pendulum in the plant's convention; the host picks them.

pub use neurocan_shared::control::PdConfig;

use super::{
    non_finite_output, reference_is_finite, saturated_output, ConfigError, Controller,
    PendulumState, Reference, StepOutput,
};

/// PD controller on the pendulum angle.
#[derive(Clone, Debug, PartialEq)]
pub struct Pd {
    config: PdConfig,
}

impl Pd {
    /// Build from a validated configuration.
    pub fn new(config: PdConfig) -> Result<Self, ConfigError> {
        config.validate()?;
        Ok(Self { config })
    }

    /// The configuration.
    pub fn config(&self) -> &PdConfig {
        &self.config
    }
}

impl Controller for Pd {
    fn step(&mut self, state: &PendulumState, reference: &Reference) -> StepOutput {
        if !state.is_finite() || !reference_is_finite(reference) {
            return non_finite_output();
        }
        let e = reference.beta - state.beta;
        let e_rate = reference.beta_rate - state.beta_rate;
        saturated_output(
            self.config.kp * e + self.config.kd * e_rate,
            self.config.torque_limit,
        )
    }

    fn reset(&mut self) {}
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pd() -> Pd {
        Pd::new(PdConfig {
            kp: 2.0,
            kd: 0.5,
            period: 0.01,
            torque_limit: 1.0,
        })
        .unwrap()
    }

    #[test]
    fn law_and_saturation() {
        let mut c = pd();
        let s = PendulumState {
            beta: 0.1,
            beta_rate: -0.2,
            ..PendulumState::default()
        };
        let out = c.step(&s, &Reference::default());
        assert!((out.torque - (2.0 * -0.1 + 0.5 * 0.2)).abs() < 1e-6);
        assert!(!out.flags.saturated);
        let far = PendulumState {
            beta: -1.0,
            ..PendulumState::default()
        };
        let out = c.step(&far, &Reference::default());
        assert_eq!(out.torque, 1.0);
        assert!(out.flags.saturated);
    }

    #[test]
    fn non_finite_input_gives_zero_torque() {
        let mut c = pd();
        let s = PendulumState {
            beta_rate: f32::NAN,
            ..PendulumState::default()
        };
        let out = c.step(&s, &Reference::default());
        assert_eq!(out.torque, 0.0);
        assert!(out.flags.non_finite_input);
        let r = Reference {
            beta: f32::INFINITY,
            ..Reference::default()
        };
        assert!(c.step(&PendulumState::default(), &r).flags.non_finite_input);
    }

    #[test]
    fn bad_config_is_refused() {
        let mut cfg = *pd().config();
        cfg.kd = f32::NAN;
        assert_eq!(Pd::new(cfg), Err(ConfigError::Gain("kd")));
        cfg.kd = 0.0;
        cfg.torque_limit = 0.0;
        assert_eq!(Pd::new(cfg), Err(ConfigError::TorqueLimit));
    }
}
