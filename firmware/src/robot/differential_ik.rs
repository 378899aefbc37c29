//! Differential (adaptive) inverse statics of a planar 3-link arm, after the lecture: a net
//! maps `(q_i, x_i, x_{i+1}) → q_{i+1}`, the next joint configuration that moves the tip
//! from the measured `x_i` to the target `x_{i+1}`, and learns on the device from every
//! move it makes.
//!
//! The net is the firmware [`Mlp`] with 7 inputs `(q1, q2, q3, x, y, x′, y′)` and 3 outputs
//! `(q1′, q2′, q3′)`, trained on the host with the Jacobian's generalised inverse as the
//! teacher. On the arm, each move is a sample of the arm's *actual* kinematics: after
//! commanding `q_{i+1}` from `q_i` and measuring the tip at `x̃_{i+1}`, the pair
//! `(q_i, x_i, x̃_{i+1}) → q_{i+1}` is exactly right for the arm as it is, whatever its link
//! lengths, so [`DifferentialIk::adapt`] takes one back-propagation step on it
//! ([`Mlp::learn_step`]). That is the online adaptation when the kinematics change.
//!
//! [`track`] runs the loop along a path on a simulated arm (`neurocan_shared::kinematics`,
//! `f64`, `libm`): the host demo and the QEMU image run this same function, and the golden
//! trace pins its bits.

use nalgebra::{SVector, Vector2, Vector3};
use neurocan_shared::kinematics::planar::ThreeLink;

use crate::nn::{Mlp, Trainable};

/// Inputs of the differential net: joints, measured tip, target tip.
pub const INPUTS: usize = 7;
/// Outputs of the differential net: the next joints.
pub const OUTPUTS: usize = 3;

/// How the net adapts on the device.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Adaptation {
    /// Learning rate `η` of each back-propagation step (normalised output units).
    pub rate: f32,
    /// The weights a step changes.
    pub trainable: Trainable,
}

/// The differential inverse-kinematics net and its adaptation.
#[derive(Clone, Debug, PartialEq)]
pub struct DifferentialIk<const H: usize> {
    net: Mlp<INPUTS, H, OUTPUTS>,
    adaptation: Adaptation,
}

/// The net's input vector for joints `q`, measured tip `tip` and target `target`.
pub fn net_input(
    q: &Vector3<f32>,
    tip: &Vector2<f32>,
    target: &Vector2<f32>,
) -> SVector<f32, INPUTS> {
    SVector::from([q[0], q[1], q[2], tip[0], tip[1], target[0], target[1]])
}

impl<const H: usize> DifferentialIk<H> {
    /// The net and how it adapts.
    pub fn new(net: Mlp<INPUTS, H, OUTPUTS>, adaptation: Adaptation) -> Self {
        Self { net, adaptation }
    }

    /// The net as it is now (adapted or not).
    pub fn net(&self) -> &Mlp<INPUTS, H, OUTPUTS> {
        &self.net
    }

    /// The joints that move the tip from `tip` (measured at `q`) to `target`.
    pub fn command(
        &self,
        q: &Vector3<f32>,
        tip: &Vector2<f32>,
        target: &Vector2<f32>,
    ) -> Vector3<f32> {
        self.net.predict(&net_input(q, tip, target))
    }

    /// Learn from one move: from `q` with the tip at `tip`, commanding `commanded` put the
    /// tip at `reached`. Returns the loss before the step (`None`: a non-finite value, net
    /// unchanged).
    pub fn adapt(
        &mut self,
        q: &Vector3<f32>,
        tip: &Vector2<f32>,
        reached: &Vector2<f32>,
        commanded: &Vector3<f32>,
    ) -> Option<f32> {
        self.net.learn_step(
            &net_input(q, tip, reached),
            commanded,
            self.adaptation.rate,
            self.adaptation.trainable,
        )
    }
}

/// A circular path of the tip, `points` targets per lap, starting at angle 0.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CirclePath {
    /// Centre (m).
    pub centre: Vector2<f64>,
    /// Radius (m).
    pub radius: f64,
    /// Targets per lap (at least 1).
    pub points: u32,
}

impl CirclePath {
    /// Target `k` (laps repeat).
    pub fn target(&self, k: u32) -> Vector2<f64> {
        let points = self.points.max(1);
        let angle = core::f64::consts::TAU * f64::from(k % points) / f64::from(points);
        self.centre + Vector2::new(libm::cos(angle), libm::sin(angle)) * self.radius
    }
}

/// One move of [`track`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackStep {
    /// Move number (0 is the first move, from the start configuration).
    pub step: u32,
    /// The joints commanded (and reached: the joint servos are ideal).
    pub joints: Vector3<f32>,
    /// The tip as measured after the move (f32, as the sensors give it).
    pub reached: Vector2<f32>,
    /// The target of the move.
    pub target: Vector2<f64>,
    /// `‖reached − target‖` in metres, from the arm's exact (f64) tip.
    pub error: f64,
    /// The adaptation loss of the move (`None` without adaptation).
    pub loss: Option<f32>,
}

/// Move the simulated `arm` along `path` for `moves` moves from joints `start`, the net
/// commanding every move, adapting after each one if `adapt`; `on_step` sees every move.
/// Returns the joints at the end.
pub fn track<const H: usize>(
    ik: &mut DifferentialIk<H>,
    arm: &ThreeLink,
    path: &CirclePath,
    start: Vector3<f64>,
    moves: u32,
    adapt: bool,
    mut on_step: impl FnMut(&TrackStep),
) -> Vector3<f64> {
    let mut q = start;
    let mut tip = arm.forward(&q).map(|v| v as f32);
    for step in 0..moves {
        let target = path.target(step + 1);
        let q_now = q.map(|v| v as f32);
        let commanded = ik.command(&q_now, &tip, &target.map(|v| v as f32));
        q = commanded.map(f64::from);
        let exact = arm.forward(&q);
        let reached = exact.map(|v| v as f32);
        let loss = if adapt {
            ik.adapt(&q_now, &tip, &reached, &commanded)
        } else {
            None
        };
        on_step(&TrackStep {
            step,
            joints: commanded,
            reached,
            target,
            error: (exact - target).norm(),
            loss,
        });
        tip = reached;
    }
    q
}
