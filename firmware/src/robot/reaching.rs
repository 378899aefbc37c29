//! The device's end of the robot chain: a movement primitive produces end-effector targets,
//! a learned inverse-kinematics net turns each into joint references for the joint
//! controllers.
//!
//! The net is a firmware [`Mlp`] `(x, y) → (q1, q2)` for a planar 2-link arm, trained on the
//! host from forward kinematics (the lecture's `<joint positions, end-effector positions>`
//! data set). A target outside the net's training envelope is still mapped (the net
//! extrapolates) but flagged, so a caller can hold the arm instead.

use nalgebra::SVector;

use super::dmp::{DmpOutput, DmpState, Feedback, MovementPrimitive};
use crate::nn::Mlp;

/// One control period of the chain.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Reference {
    /// The primitive's output (the end-effector target and its derivatives).
    pub target: DmpOutput<2>,
    /// Joint references for the target.
    pub joints: SVector<f32, 2>,
    /// The target was outside the inverse net's training envelope.
    pub outside_envelope: bool,
}

/// A primitive and an inverse-kinematics net.
#[derive(Clone, Debug, PartialEq)]
pub struct Reaching<const N: usize, const H: usize> {
    primitive: MovementPrimitive<2, N>,
    inverse: Mlp<2, H, 2>,
    feedback: Feedback,
}

impl<const N: usize, const H: usize> Reaching<N, H> {
    /// The chain of `primitive` and `inverse`, stepped with `feedback`.
    pub fn new(
        primitive: MovementPrimitive<2, N>,
        inverse: Mlp<2, H, 2>,
        feedback: Feedback,
    ) -> Self {
        Self {
            primitive,
            inverse,
            feedback,
        }
    }

    /// The primitive.
    pub fn primitive(&self) -> &MovementPrimitive<2, N> {
        &self.primitive
    }

    /// One period: step the primitive (with the measured tip, if any) and map its target.
    pub fn step(&self, state: &mut DmpState<2>, measured: Option<&SVector<f32, 2>>) -> Reference {
        let target = self.primitive.step(state, &self.feedback, measured);
        Reference {
            target,
            joints: self.inverse.predict(&target.position),
            outside_envelope: self.inverse.envelope_violation(&target.position).is_some(),
        }
    }
}
