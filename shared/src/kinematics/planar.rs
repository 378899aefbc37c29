//! Planar arms with revolute joints: forward kinematics, Jacobians and closed-form inverse
//! kinematics.
//!
//! Joint `i` turns link `i` about the z axis relative to link `i−1` (link 0 is the base's x
//! axis), so the tip of a 2-link arm is
//! `x = l1 cos q1 + l2 cos(q1 + q2)`, `y = l1 sin q1 + l2 sin(q1 + q2)`.
//!
//! The inverse of a 2-link arm has two branches, chosen by [`Elbow`] (Spong's names): with
//! `D = (x² + y² − l1² − l2²) / (2 l1 l2)`, `q2 = atan2(±√(1 − D²), D)` and
//! `q1 = atan2(y, x) − atan2(l2 sin q2, l1 + l2 cos q2)`. A 3-link arm is solved for the
//! pose `(x, y, φ)` with `φ = q1 + q2 + q3`: its wrist `(x − l3 cos φ, y − l3 sin φ)` is a
//! 2-link problem and `q3 = φ − q1 − q2`.
//!
//! Everything is `f64` through `libm` in a fixed order of operations, so the same joints give
//! the same bits on the host and the Cortex-M4 (the adaptive inverse kinematics on the
//! firmware moves a simulated arm with this code).

use nalgebra::{Matrix2, Matrix3, SMatrix, Vector2, Vector3};

use super::{positive, wrap_angle, KinematicsError};

/// How far `|D|` may exceed 1 by rounding before a target counts as unreachable.
const REACH_TOLERANCE: f64 = 1e-12;

/// Which of the two inverse-kinematics branches of a 2-link arm.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Elbow {
    /// `q2 ∈ [0, π]`: for a target to the right of the base, the elbow is below the line
    /// from base to tip.
    Down,
    /// `q2 ∈ [−π, 0]`: the mirror image.
    Up,
}

/// A planar arm of two links.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TwoLink {
    l1: f64,
    l2: f64,
}

impl TwoLink {
    /// An arm with link lengths `l1`, `l2` (finite, positive).
    pub fn new(l1: f64, l2: f64) -> Result<Self, KinematicsError> {
        Ok(Self {
            l1: positive("l1", l1)?,
            l2: positive("l2", l2)?,
        })
    }

    /// The link lengths.
    pub fn lengths(&self) -> [f64; 2] {
        [self.l1, self.l2]
    }

    /// Smallest and largest distance of a reachable tip from the base.
    pub fn reach(&self) -> (f64, f64) {
        ((self.l1 - self.l2).abs(), self.l1 + self.l2)
    }

    /// Base, elbow and tip positions.
    pub fn joints(&self, q: &Vector2<f64>) -> [Vector2<f64>; 3] {
        let a1 = q[0];
        let a2 = q[0] + q[1];
        let elbow = Vector2::new(self.l1 * libm::cos(a1), self.l1 * libm::sin(a1));
        let tip = elbow + Vector2::new(self.l2 * libm::cos(a2), self.l2 * libm::sin(a2));
        [Vector2::zeros(), elbow, tip]
    }

    /// The tip position.
    pub fn forward(&self, q: &Vector2<f64>) -> Vector2<f64> {
        let [_, _, tip] = self.joints(q);
        tip
    }

    /// `∂(x, y)/∂(q1, q2)`.
    pub fn jacobian(&self, q: &Vector2<f64>) -> Matrix2<f64> {
        let a1 = q[0];
        let a2 = q[0] + q[1];
        let (s1, c1) = (libm::sin(a1), libm::cos(a1));
        let (s12, c12) = (libm::sin(a2), libm::cos(a2));
        Matrix2::new(
            -self.l1 * s1 - self.l2 * s12,
            -self.l2 * s12,
            self.l1 * c1 + self.l2 * c12,
            self.l2 * c12,
        )
    }

    /// The joints that put the tip at `target`, on the `elbow` branch. `q2` is in
    /// `[−π, π]`, `q1` in `(−2π, 2π)` (not wrapped: a caller with joint limits wraps it to its
    /// own range). At the base itself (`l1 = l2`, target 0) `q1` is arbitrary and 0 here.
    pub fn inverse(
        &self,
        target: &Vector2<f64>,
        elbow: Elbow,
    ) -> Result<Vector2<f64>, KinematicsError> {
        let (x, y) = (target[0], target[1]);
        if !(x.is_finite() && y.is_finite()) {
            return Err(KinematicsError::NonFinite);
        }
        let (l1, l2) = (self.l1, self.l2);
        let d = (x * x + y * y - l1 * l1 - l2 * l2) / (2.0 * l1 * l2);
        if d.abs() > 1.0 + REACH_TOLERANCE {
            let (min, max) = self.reach();
            return Err(KinematicsError::Unreachable {
                distance: libm::sqrt(x * x + y * y),
                min,
                max,
            });
        }
        let d = d.clamp(-1.0, 1.0);
        let s = libm::sqrt(1.0 - d * d);
        let q2 = match elbow {
            Elbow::Down => libm::atan2(s, d),
            Elbow::Up => libm::atan2(-s, d),
        };
        let q1 = libm::atan2(y, x) - libm::atan2(l2 * libm::sin(q2), l1 + l2 * libm::cos(q2));
        Ok(Vector2::new(q1, q2))
    }
}

/// A planar arm of three links; its pose is the tip position and the last link's angle
/// `φ = q1 + q2 + q3`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ThreeLink {
    l1: f64,
    l2: f64,
    l3: f64,
}

impl ThreeLink {
    /// An arm with link lengths `l1`, `l2`, `l3` (finite, positive).
    pub fn new(l1: f64, l2: f64, l3: f64) -> Result<Self, KinematicsError> {
        Ok(Self {
            l1: positive("l1", l1)?,
            l2: positive("l2", l2)?,
            l3: positive("l3", l3)?,
        })
    }

    /// The link lengths.
    pub fn lengths(&self) -> [f64; 3] {
        [self.l1, self.l2, self.l3]
    }

    /// Base, elbow, wrist and tip positions.
    pub fn joints(&self, q: &Vector3<f64>) -> [Vector2<f64>; 4] {
        let a1 = q[0];
        let a2 = a1 + q[1];
        let a3 = a2 + q[2];
        let elbow = Vector2::new(self.l1 * libm::cos(a1), self.l1 * libm::sin(a1));
        let wrist = elbow + Vector2::new(self.l2 * libm::cos(a2), self.l2 * libm::sin(a2));
        let tip = wrist + Vector2::new(self.l3 * libm::cos(a3), self.l3 * libm::sin(a3));
        [Vector2::zeros(), elbow, wrist, tip]
    }

    /// The tip position.
    pub fn forward(&self, q: &Vector3<f64>) -> Vector2<f64> {
        let [_, _, _, tip] = self.joints(q);
        tip
    }

    /// The pose `(x, y, φ)`, `φ` wrapped to `(−π, π]`.
    pub fn pose(&self, q: &Vector3<f64>) -> Vector3<f64> {
        let tip = self.forward(q);
        Vector3::new(tip[0], tip[1], wrap_angle(q[0] + q[1] + q[2]))
    }

    /// `∂(x, y, φ)/∂q` (3 × 3).
    pub fn pose_jacobian(&self, q: &Vector3<f64>) -> Matrix3<f64> {
        let a1 = q[0];
        let a2 = a1 + q[1];
        let a3 = a2 + q[2];
        let (s1, c1) = (libm::sin(a1), libm::cos(a1));
        let (s2, c2) = (libm::sin(a2), libm::cos(a2));
        let (s3, c3) = (libm::sin(a3), libm::cos(a3));
        let (l1, l2, l3) = (self.l1, self.l2, self.l3);
        Matrix3::new(
            -l1 * s1 - l2 * s2 - l3 * s3,
            -l2 * s2 - l3 * s3,
            -l3 * s3,
            l1 * c1 + l2 * c2 + l3 * c3,
            l2 * c2 + l3 * c3,
            l3 * c3,
            1.0,
            1.0,
            1.0,
        )
    }

    /// `∂(x, y)/∂q` (2 × 3): the arm is redundant for a position target.
    pub fn position_jacobian(&self, q: &Vector3<f64>) -> SMatrix<f64, 2, 3> {
        self.pose_jacobian(q).fixed_view::<2, 3>(0, 0).into_owned()
    }

    /// The joints that reach `pose = (x, y, φ)` on the `elbow` branch of the first two
    /// links; `q3` is wrapped to `(−π, π]`.
    pub fn inverse(
        &self,
        pose: &Vector3<f64>,
        elbow: Elbow,
    ) -> Result<Vector3<f64>, KinematicsError> {
        if !pose.iter().all(|v| v.is_finite()) {
            return Err(KinematicsError::NonFinite);
        }
        let phi = pose[2];
        let wrist = Vector2::new(
            pose[0] - self.l3 * libm::cos(phi),
            pose[1] - self.l3 * libm::sin(phi),
        );
        let q = TwoLink {
            l1: self.l1,
            l2: self.l2,
        }
        .inverse(&wrist, elbow)?;
        Ok(Vector3::new(q[0], q[1], wrap_angle(phi - q[0] - q[1])))
    }
}

/// The damped right pseudo-inverse `Jᵀ (J Jᵀ + λ² I)⁻¹` of a 2 × N Jacobian: the
/// minimum-norm joint step for a position step when `damping = 0` (the Moore–Penrose
/// inverse of a full-rank `J`), bounded near singularities when `damping > 0`. `None` when
/// `J Jᵀ + λ² I` is singular (a singular `J` without damping) or an entry is not finite.
pub fn right_pseudo_inverse<const N: usize>(
    j: &SMatrix<f64, 2, N>,
    damping: f64,
) -> Option<SMatrix<f64, N, 2>> {
    let mut gram = j * j.transpose();
    gram[(0, 0)] += damping * damping;
    gram[(1, 1)] += damping * damping;
    let det = gram[(0, 0)] * gram[(1, 1)] - gram[(0, 1)] * gram[(1, 0)];
    if !(det.is_finite() && det > 0.0) {
        return None;
    }
    let inverse = Matrix2::new(gram[(1, 1)], -gram[(0, 1)], -gram[(1, 0)], gram[(0, 0)]) / det;
    Some(j.transpose() * inverse)
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::f64::consts::PI;

    fn arm() -> TwoLink {
        TwoLink::new(0.30, 0.25).unwrap()
    }

    fn arm3() -> ThreeLink {
        ThreeLink::new(0.30, 0.25, 0.15).unwrap()
    }

    /// Joint configurations away from the straight and folded singularities.
    fn grid2() -> impl Iterator<Item = Vector2<f64>> {
        (0..24).flat_map(|i| {
            (0..20).map(move |k| {
                let q1 = -PI + (f64::from(i) + 0.5) * PI / 12.0;
                let q2 = 0.05 + f64::from(k) * (PI - 0.1) / 19.0;
                Vector2::new(q1, q2)
            })
        })
    }

    #[test]
    fn two_link_forward_of_inverse_is_the_identity_on_both_branches() {
        let arm = arm();
        let mut worst: f64 = 0.0;
        for q in grid2() {
            for sign in [1.0, -1.0] {
                let target = arm.forward(&Vector2::new(q[0], sign * q[1]));
                for elbow in [Elbow::Down, Elbow::Up] {
                    let solved = arm.inverse(&target, elbow).unwrap();
                    worst = worst.max((arm.forward(&solved) - target).norm());
                    assert_eq!(solved[1] >= 0.0, elbow == Elbow::Down);
                }
            }
        }
        // The bound: FK∘IK error below 1e-9 m. Measured: a few 1e-16 m.
        assert!(worst < 1e-9, "{worst}");
    }

    #[test]
    fn two_link_inverse_recovers_the_joints_of_its_own_branch() {
        let arm = arm();
        for q in grid2() {
            let solved = arm.inverse(&arm.forward(&q), Elbow::Down).unwrap();
            assert!((wrap_angle(solved[0] - q[0])).abs() < 1e-9);
            assert!((solved[1] - q[1]).abs() < 1e-9);
        }
    }

    #[test]
    fn targets_out_of_reach_are_errors_and_the_boundary_is_not() {
        let arm = arm();
        let far = arm
            .inverse(&Vector2::new(0.56, 0.0), Elbow::Down)
            .unwrap_err();
        assert_eq!(
            far,
            KinematicsError::Unreachable {
                distance: 0.56,
                min: arm.reach().0,
                max: 0.55
            }
        );
        assert!(arm.inverse(&Vector2::new(0.01, 0.0), Elbow::Up).is_err());
        let stretched = arm.inverse(&Vector2::new(0.0, 0.55), Elbow::Up).unwrap();
        assert!((arm.forward(&stretched) - Vector2::new(0.0, 0.55)).norm() < 1e-9);
        assert_eq!(
            arm.inverse(&Vector2::new(f64::NAN, 0.0), Elbow::Up),
            Err(KinematicsError::NonFinite)
        );
        assert!(TwoLink::new(0.3, -0.1).is_err());
    }

    #[test]
    fn two_link_jacobian_matches_central_differences() {
        const H: f64 = 1e-6;
        let arm = arm();
        for q in grid2().step_by(7) {
            let j = arm.jacobian(&q);
            for i in 0..2 {
                let mut dq = Vector2::zeros();
                dq[i] = H;
                let numeric = (arm.forward(&(q + dq)) - arm.forward(&(q - dq))) / (2.0 * H);
                assert!((j.column(i) - numeric).norm() < 1e-9);
            }
        }
    }

    #[test]
    fn three_link_forward_of_inverse_is_the_identity() {
        let arm = arm3();
        let mut worst: f64 = 0.0;
        for q in grid2() {
            for q3 in [-2.0, -0.5, 0.7, 2.4] {
                let q = Vector3::new(q[0], q[1], q3);
                let pose = arm.pose(&q);
                for elbow in [Elbow::Down, Elbow::Up] {
                    let solved = arm.inverse(&pose, elbow).unwrap();
                    let back = arm.pose(&solved);
                    let err = (back.xy() - pose.xy()).norm() + wrap_angle(back[2] - pose[2]).abs();
                    worst = worst.max(err);
                }
            }
        }
        assert!(worst < 1e-9, "{worst}");
    }

    #[test]
    fn three_link_jacobians_match_central_differences() {
        const H: f64 = 1e-6;
        let arm = arm3();
        for q in grid2().step_by(11) {
            let q = Vector3::new(q[0], q[1], 0.4 - q[1]);
            let j = arm.pose_jacobian(&q);
            let jp = arm.position_jacobian(&q);
            for i in 0..3 {
                let mut dq = Vector3::zeros();
                dq[i] = H;
                let (p, m) = (arm.pose(&(q + dq)), arm.pose(&(q - dq)));
                let numeric =
                    Vector3::new(p[0] - m[0], p[1] - m[1], wrap_angle(p[2] - m[2])) / (2.0 * H);
                assert!((j.column(i) - numeric).norm() < 1e-9);
                assert!((jp.column(i) - numeric.xy()).norm() < 1e-9);
            }
        }
    }

    #[test]
    fn pseudo_inverse_is_a_right_inverse_of_minimum_norm() {
        let arm = arm3();
        let q = Vector3::new(0.3, 0.9, -0.6);
        let j = arm.position_jacobian(&q);
        let pinv = right_pseudo_inverse(&j, 0.0).unwrap();
        assert!((j * pinv - Matrix2::identity()).norm() < 1e-12);
        // Minimum norm: the step has no component in J's null space (rows' cross product).
        let step = pinv * Vector2::new(0.01, -0.02);
        let null_direction = Vector3::new(
            j[(0, 1)] * j[(1, 2)] - j[(0, 2)] * j[(1, 1)],
            j[(0, 2)] * j[(1, 0)] - j[(0, 0)] * j[(1, 2)],
            j[(0, 0)] * j[(1, 1)] - j[(0, 1)] * j[(1, 0)],
        );
        assert!(step.dot(&null_direction).abs() < 1e-12 * null_direction.norm());
        // A singular Jacobian needs damping.
        let straight = arm.position_jacobian(&Vector3::new(0.2, 0.0, 0.0));
        assert!(right_pseudo_inverse(&straight, 0.0).is_none_or(|p| p.norm() > 1e6));
        assert!(right_pseudo_inverse(&straight, 1e-2).unwrap().norm() < 1e3);
    }
}
