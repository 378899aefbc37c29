//! From a sensor frame to the controller's state: the turns of the arm.
//!
//! The sensor frame carries both angles wrapped to (−π, π] (`SensorState`), so it fits any
//! arm angle. The pendulum angle is used as it comes (upright is 0 modulo 2π); the arm angle
//! is made continuous again by counting turns: when it jumps by more than π between two
//! frames, the arm crossed ±π. That holds while the arm turns less than π between two
//! received frames (at 100 Hz, below 314 rad/s, four times the rate signal's range).
//!
//! The CAN node and the closed-loop twin (`crate::twin`) both call [`SensorDecoder::state`],
//! so the controller sees the same `f32` values in both.

use neurocan_shared::can::SensorState;

use crate::control::PendulumState;

/// Counts the arm's turns across sensor frames.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SensorDecoder {
    last_alpha_bits: Option<u32>,
    turns: i32,
}

impl SensorDecoder {
    /// No frame seen, no turns.
    pub const fn new() -> Self {
        Self {
            last_alpha_bits: None,
            turns: 0,
        }
    }

    /// Forget the turns (a new run starts where the arm is, modulo 2π).
    pub fn reset(&mut self) {
        *self = Self::new();
    }

    /// The arm's full turns counted so far.
    pub fn turns(&self) -> i32 {
        self.turns
    }

    /// The state a controller sees for `sensor`: the arm angle continuous across ±π, the
    /// rest as received. A "not available" arm angle stays NaN and leaves the count alone.
    pub fn state(&mut self, sensor: &SensorState) -> PendulumState {
        let alpha = sensor.alpha;
        if alpha.is_finite() {
            if let Some(last) = self.last_alpha_bits.map(f32::from_bits) {
                let jump = alpha - last;
                if jump > core::f32::consts::PI {
                    self.turns = self.turns.saturating_sub(1);
                } else if jump < -core::f32::consts::PI {
                    self.turns = self.turns.saturating_add(1);
                }
            }
            self.last_alpha_bits = Some(alpha.to_bits());
        }
        PendulumState {
            alpha: alpha + self.turns as f32 * core::f32::consts::TAU,
            beta: sensor.beta,
            alpha_rate: sensor.alpha_rate,
            beta_rate: sensor.beta_rate,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(alpha: f32) -> SensorState {
        SensorState {
            alpha,
            ..SensorState::default()
        }
    }

    #[test]
    fn counts_turns_both_ways() {
        let mut d = SensorDecoder::new();
        assert_eq!(d.state(&frame(3.0)).alpha, 3.0);
        // 3.0 -> -3.0 is +0.28 rad across +π.
        let a = d.state(&frame(-3.0)).alpha;
        assert!((a - (-3.0 + core::f32::consts::TAU)).abs() < 1e-6, "{a}");
        assert_eq!(d.turns(), 1);
        // Back across +π.
        assert_eq!(d.state(&frame(3.1)).alpha, 3.1);
        assert_eq!(d.turns(), 0);
        // Across −π (from −3.1 down to −3.18, which arrives as +3.1).
        d.reset();
        d.state(&frame(-3.1));
        let a = d.state(&frame(3.1)).alpha;
        assert!((a - (3.1 - core::f32::consts::TAU)).abs() < 1e-6, "{a}");
        assert_eq!(d.turns(), -1);
        // NaN leaves the count and the last angle alone.
        assert!(d.state(&frame(f32::NAN)).alpha.is_nan());
        assert_eq!(d.turns(), -1);
        d.reset();
        assert_eq!(d.state(&frame(1.0)).alpha, 1.0);
    }

    #[test]
    fn a_drifting_arm_is_followed_over_many_turns() {
        // The arm at 10 rad/s sampled at 100 Hz for 20 s: 200 rad, 31.8 turns.
        let mut d = SensorDecoder::new();
        for k in 0..2000 {
            let alpha = 0.1 * k as f64;
            let (s, clipped) = SensorState::from_plant_state(&[alpha, 0.0, 10.0, 0.0], 0);
            assert!(!clipped);
            let seen = d.state(&s).alpha;
            assert!(
                (f64::from(seen) - alpha).abs() < 1e-4,
                "step {k}: {seen} vs {alpha}"
            );
        }
    }
}
