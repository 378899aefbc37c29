//! The first-order nonlinear plant of the thesis' Appendix E, the bench on which the
//! optimisers and initialisations are compared:
//!
//! ```text
//! q̇ = g·u − q − c·(atan(2q) − atan(q/2))        (thesis: g = 5, c = π)
//! ```
//!
//! The OCR of eq. (58) reads `q = 5 u - q - rc(arctan(2q) - arctan($q)}]`; this module takes
//! `rc` as π and `$q` as `q/2`. The resulting plant is stable and monotone (its slope
//! `−1 − c(2/(1+4q²) − ½/(1+q²/4))` lies in about `[−5.7, −0.58]`), linear-like for large
//! `|q|` and strongly nonlinear near zero, which is what the comparison needs.

use serde::{Deserialize, Serialize};

use super::rk4::Dynamics;

/// Parameters of the first-order plant.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FirstOrderParams {
    /// Input gain `g` (thesis: 5).
    pub input_gain: f64,
    /// Weight `c` of the arctangent term (thesis: π).
    pub nonlinearity: f64,
}

impl FirstOrderParams {
    /// The thesis' values.
    pub const THESIS: Self = Self {
        input_gain: 5.0,
        nonlinearity: core::f64::consts::PI,
    };
}

/// The first-order plant, state `[q]`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FirstOrderPlant {
    /// Its parameters.
    pub params: FirstOrderParams,
}

impl FirstOrderPlant {
    /// The thesis' plant.
    pub const THESIS: Self = Self {
        params: FirstOrderParams::THESIS,
    };

    /// `q̇` at `q` under input `u`.
    pub fn rate(&self, q: f64, u: f64) -> f64 {
        let bend = libm::atan(2.0 * q) - libm::atan(0.5 * q);
        self.params.input_gain * u - q - self.params.nonlinearity * bend
    }
}

impl Dynamics<1> for FirstOrderPlant {
    fn derivative(&self, x: &[f64; 1], u: f64) -> [f64; 1] {
        [self.rate(x[0], u)]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plant::rk4::Integrator;

    #[test]
    fn settles_where_the_rate_vanishes() {
        let plant = FirstOrderPlant::THESIS;
        let integrator = Integrator::DEFAULT;
        let mut x = [0.0];
        for _ in 0..4000 {
            x = integrator.step(&plant, &x, 1.0);
        }
        assert!(plant.rate(x[0], 1.0).abs() < 1e-9, "q = {}", x[0]);
        // Static gain below the linear 5 near zero, because of the arctangent term.
        assert!(x[0] > 0.5 && x[0] < 5.0, "q = {}", x[0]);
    }

    #[test]
    fn slope_is_always_negative() {
        let plant = FirstOrderPlant::THESIS;
        for i in -400..=400 {
            let q = f64::from(i) * 0.05;
            let slope = (plant.rate(q + 1e-6, 0.0) - plant.rate(q - 1e-6, 0.0)) / 2e-6;
            assert!((-5.8..-0.5).contains(&slope), "slope {slope} at q = {q}");
        }
    }
}
