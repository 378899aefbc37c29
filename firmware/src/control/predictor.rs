//! Delay compensation: the state a torque will meet, predicted through the identified model.
//!
//! When the measurement reaches the controller `d` samples late, the law would act on a state
//! the plant has left. [`DelayPredictor::predict`] runs the identified model `[α̈, β̈] =
//! n(u, α, β, α̇, β̇)` (the thesis' identifier, `Mlp<5, 40, 2>`) forward from the late
//! measurement over the torques the controller applied since, one control period per step
//! (semi-implicit Euler: the rates first, then the angles with the new rates), and hands the
//! law that prediction instead. At the start of a run, when fewer than `d` torques have been
//! applied, it predicts over those there are (the loop shows the first measurement until the
//! delayed ones arrive).
//!
//! The rule a caller relies on: the model runs only where it was trained. If a predicted
//! state leaves the model's training envelope (the arm angle is moved by whole turns into it,
//! the dynamics do not depend on it; a torque is clipped to the torques the model saw) or
//! its output is not finite, the measured state is used as it is, and
//! [`DelayPredictor::predict`] says so.

use nalgebra::SVector;

use super::{ConfigError, PendulumState, Predictor};
use crate::nn::Mlp;
use neurocan_shared::control::MAX_PREDICTED_DELAY;

/// The identified model the predictor runs: inputs `[u, α, β, α̇, β̇]`, outputs `[α̈, β̈]`.
pub type ModelNet = Mlp<5, 40, 2>;

/// What [`DelayPredictor::predict`] did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Prediction {
    /// The state handed to the law.
    pub state: PendulumState,
    /// Whether it is a prediction (false: the measurement, see the module doc).
    pub predicted: bool,
}

/// Predicts the state the next torque will meet (see the module doc).
#[derive(Clone, Debug, PartialEq)]
pub struct DelayPredictor {
    model: ModelNet,
    delay: usize,
    period: f32,
    /// The last torques applied, oldest first once full.
    torques: [f32; MAX_PREDICTED_DELAY as usize],
    recorded: usize,
}

impl DelayPredictor {
    /// A predictor for `config`'s delay at control period `period` (s), running `model`.
    pub fn new(config: Predictor, model: ModelNet, period: f32) -> Result<Self, ConfigError> {
        config.validate()?;
        if !(period.is_finite() && period > 0.0) {
            return Err(ConfigError::Period);
        }
        Ok(Self {
            model,
            delay: usize::from(config.delay),
            period,
            torques: [0.0; MAX_PREDICTED_DELAY as usize],
            recorded: 0,
        })
    }

    /// The model's file CRC.
    pub fn model_crc(&self) -> u32 {
        self.model.model_crc()
    }

    /// Forget the torques (a new run).
    pub fn reset(&mut self) {
        self.torques = [0.0; MAX_PREDICTED_DELAY as usize];
        self.recorded = 0;
    }

    /// Remember the torque applied over this period.
    pub fn record(&mut self, torque: f32) {
        // Shift left: the newest torque last.
        self.torques.copy_within(1.., 0);
        if let Some(last) = self.torques.last_mut() {
            *last = torque;
        }
        self.recorded = self.recorded.saturating_add(1);
    }

    /// The arm angle moved by whole turns into the model's envelope (or to its centre when
    /// the envelope is narrower than a turn).
    fn arm_angle(&self, alpha: f32) -> f32 {
        let (lo, hi) = self.model.envelope(1).unwrap_or((0.0, 0.0));
        let turn = core::f32::consts::TAU;
        if hi - lo >= turn {
            lo + libm::fmodf(libm::fmodf(alpha - lo, turn) + turn, turn)
        } else {
            0.5 * (lo + hi)
        }
    }

    /// The state the next torque will meet, from the `delay`-samples-old `measured` state.
    pub fn predict(&self, measured: &PendulumState) -> Prediction {
        let steps = self.delay.min(self.recorded);
        let first = self.torques.len() - steps;
        let mut x = *measured;
        let (u_lo, u_hi) = self.model.envelope(0).unwrap_or((0.0, 0.0));
        for &u in self.torques.get(first..).unwrap_or(&[]) {
            // A saturated torque may sit a hair outside the torques the model saw.
            let u = u.clamp(u_lo, u_hi);
            let input = SVector::<f32, 5>::from([
                u,
                self.arm_angle(x.alpha),
                x.beta,
                x.alpha_rate,
                x.beta_rate,
            ]);
            let accel = self.model.predict(&input);
            if self.model.envelope_violation(&input).is_some()
                || !(accel.x.is_finite() && accel.y.is_finite())
            {
                return Prediction {
                    state: *measured,
                    predicted: false,
                };
            }
            x.alpha_rate += self.period * accel.x;
            x.beta_rate += self.period * accel.y;
            x.alpha += self.period * x.alpha_rate;
            x.beta += self.period * x.beta_rate;
        }
        Prediction {
            state: x,
            predicted: steps > 0,
        }
    }
}
