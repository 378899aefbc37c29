//! State feedback on all four states: `u = −K·(x − x_d)`, `x = [α, β, α̇, β̇]`,
//! `x_d = [0, β_d, 0, β̇_d]`.
//!
//! The gains come from the host (discrete LQR on the linearised identified model at the
//! control period); this module only applies them. Also the safe fallback law of
//! [`super::Nctc`].

pub use neurocan_shared::control::LqrConfig;

use super::{
    non_finite_output, reference_is_finite, saturated_output, ConfigError, Controller,
    PendulumState, Reference, StepOutput,
};

/// The unsaturated law `−K·x̃` of `config`.
pub(crate) fn raw_torque(config: &LqrConfig, state: &PendulumState, reference: &Reference) -> f32 {
    let error = [
        state.alpha,
        state.beta - reference.beta,
        state.alpha_rate,
        state.beta_rate - reference.beta_rate,
    ];
    -config
        .gains
        .iter()
        .zip(error.iter())
        .map(|(k, x)| k * x)
        .sum::<f32>()
}

/// Four-state feedback controller.
#[derive(Clone, Debug, PartialEq)]
pub struct Lqr {
    config: LqrConfig,
}

impl Lqr {
    /// Build from a validated configuration.
    pub fn new(config: LqrConfig) -> Result<Self, ConfigError> {
        config.validate()?;
        Ok(Self { config })
    }

    /// The configuration.
    pub fn config(&self) -> &LqrConfig {
        &self.config
    }
}

impl Controller for Lqr {
    fn step(&mut self, state: &PendulumState, reference: &Reference) -> StepOutput {
        if !state.is_finite() || !reference_is_finite(reference) {
            return non_finite_output();
        }
        saturated_output(
            raw_torque(&self.config, state, reference),
            self.config.torque_limit,
        )
    }

    fn reset(&mut self) {}
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn law_saturation_and_non_finite() {
        let mut c = Lqr::new(LqrConfig {
            gains: [1.0, 10.0, 0.5, 2.0],
            period: 0.01,
            torque_limit: 1.0,
        })
        .unwrap();
        let s = PendulumState {
            alpha: 0.1,
            beta: 0.01,
            alpha_rate: -0.2,
            beta_rate: 0.05,
        };
        let r = Reference {
            beta: 0.02,
            ..Reference::default()
        };
        let out = c.step(&s, &r);
        let expected = -(0.1 + 10.0 * -0.01 + 0.5 * -0.2 + 2.0 * 0.05);
        assert!((out.torque - expected).abs() < 1e-6);
        assert!(!out.flags.saturated);
        let far = PendulumState {
            beta: 1.0,
            ..PendulumState::default()
        };
        let out = c.step(&far, &Reference::default());
        assert_eq!(out.torque, -1.0);
        assert!(out.flags.saturated);
        let nan = PendulumState {
            alpha: f32::NAN,
            ..PendulumState::default()
        };
        let out = c.step(&nan, &Reference::default());
        assert_eq!((out.torque, out.flags.non_finite_input), (0.0, true));
    }

    #[test]
    fn bad_gain_is_named() {
        let cfg = LqrConfig {
            gains: [1.0, 1.0, f32::NAN, 1.0],
            period: 0.01,
            torque_limit: 1.0,
        };
        assert_eq!(Lqr::new(cfg), Err(ConfigError::Gain("k_alpha_rate")));
    }
}
