//! Serial chains in standard Denavit–Hartenberg parameters: forward kinematics and the
//! geometric Jacobian.
//!
//! Link `i` moves frame `i−1` to frame `i` by
//! `T_i = Rz(θ_i) · Tz(d_i) · Tx(a_i) · Rx(α_i)`: rotate about z, translate along z,
//! translate along the new x, rotate about the new x (the robotics summary's
//! "x um z, x entlang z, z entlang x, z um x"). A revolute joint adds its value to `θ_i`,
//! a prismatic one to `d_i`. The base frame is frame 0; the end effector is frame `N`.
//!
//! The geometric Jacobian `J(q)` (6 × N) maps joint rates to the end effector's linear
//! velocity (rows 0–2) and angular velocity (rows 3–5), both in the base frame: column `i`
//! is `[z_{i−1} × (p_N − p_{i−1}); z_{i−1}]` for a revolute joint and `[z_{i−1}; 0]` for a
//! prismatic one.
//!
//! Trigonometry is `libm`'s and the order of operations fixed, so a chain gives the same
//! bits on the host and on the Cortex-M4 (see the [module doc](super)).

use nalgebra::{IsometryMatrix3, Matrix3, Rotation3, SMatrix, Translation3, Vector3};

use super::rotation::small_rotation_vector;
use super::KinematicsError;

/// The PUMA 560 in standard DH parameters (Craig's values, metres): a 6-DOF arm with a
/// spherical wrist, for examples and checks.
pub const PUMA_560: [DhLink; 6] = [
    DhLink::revolute(0.0, core::f64::consts::FRAC_PI_2, 0.0, 0.0),
    DhLink::revolute(0.4318, 0.0, 0.0, 0.0),
    DhLink::revolute(0.0203, -core::f64::consts::FRAC_PI_2, 0.15005, 0.0),
    DhLink::revolute(0.0, core::f64::consts::FRAC_PI_2, 0.4318, 0.0),
    DhLink::revolute(0.0, -core::f64::consts::FRAC_PI_2, 0.0, 0.0),
    DhLink::revolute(0.0, 0.0, 0.0, 0.0),
];

/// What a joint moves.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Joint {
    /// The joint value adds to `θ` (radians).
    Revolute,
    /// The joint value adds to `d` (metres).
    Prismatic,
}

/// One link's standard DH parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DhLink {
    /// Length along the new x axis (m).
    pub a: f64,
    /// Twist about the new x axis (rad).
    pub alpha: f64,
    /// Offset along z (m); a prismatic joint adds its value.
    pub d: f64,
    /// Angle about z (rad); a revolute joint adds its value.
    pub theta: f64,
    /// What the joint moves.
    pub joint: Joint,
}

impl DhLink {
    /// A revolute link.
    pub const fn revolute(a: f64, alpha: f64, d: f64, theta: f64) -> Self {
        Self {
            a,
            alpha,
            d,
            theta,
            joint: Joint::Revolute,
        }
    }

    /// A prismatic link.
    pub const fn prismatic(a: f64, alpha: f64, d: f64, theta: f64) -> Self {
        Self {
            a,
            alpha,
            d,
            theta,
            joint: Joint::Prismatic,
        }
    }

    /// `T_i(q)`: frame `i−1` to frame `i` with joint value `q`.
    pub fn transform(&self, q: f64) -> IsometryMatrix3<f64> {
        let (theta, d) = match self.joint {
            Joint::Revolute => (self.theta + q, self.d),
            Joint::Prismatic => (self.theta, self.d + q),
        };
        let (st, ct) = (libm::sin(theta), libm::cos(theta));
        let (sa, ca) = (libm::sin(self.alpha), libm::cos(self.alpha));
        let rotation = Matrix3::new(ct, -st * ca, st * sa, st, ct * ca, -ct * sa, 0.0, sa, ca);
        let translation = Translation3::new(self.a * ct, self.a * st, d);
        IsometryMatrix3::from_parts(translation, Rotation3::from_matrix_unchecked(rotation))
    }
}

/// A serial chain of `N` links on a base pose.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DhChain<const N: usize> {
    links: [DhLink; N],
    base: IsometryMatrix3<f64>,
}

/// Every frame of a chain at one configuration: `frames[0]` is the base, `frames[N]` the end
/// effector, all in base coordinates. `M` is `N + 1` (Rust cannot write `N + 1` as a
/// const generic yet); [`DhChain::frames`] checks it.
pub type Frames<const M: usize> = [IsometryMatrix3<f64>; M];

impl<const N: usize> DhChain<N> {
    /// A chain of `links` on `base`; refuses a non-finite parameter, naming it.
    pub fn new(links: [DhLink; N], base: IsometryMatrix3<f64>) -> Result<Self, KinematicsError> {
        const NAMES: [&str; 4] = ["a", "alpha", "d", "theta"];
        for link in &links {
            for (name, value) in NAMES
                .into_iter()
                .zip([link.a, link.alpha, link.d, link.theta])
            {
                if !value.is_finite() {
                    return Err(KinematicsError::BadParameter { name, value });
                }
            }
        }
        Ok(Self { links, base })
    }

    /// The links.
    pub fn links(&self) -> &[DhLink; N] {
        &self.links
    }

    /// The end-effector pose in base coordinates.
    pub fn forward(&self, q: &[f64; N]) -> IsometryMatrix3<f64> {
        self.links
            .iter()
            .zip(q)
            .fold(self.base, |pose, (link, &qi)| pose * link.transform(qi))
    }

    /// Frames `0..=N` in base coordinates; `M` must be `N + 1` (else `None`).
    pub fn frames<const M: usize>(&self, q: &[f64; N]) -> Option<Frames<M>> {
        if M != N + 1 {
            return None;
        }
        let mut frames = [self.base; M];
        let mut pose = self.base;
        for ((link, &qi), slot) in self.links.iter().zip(q).zip(frames.iter_mut().skip(1)) {
            pose *= link.transform(qi);
            *slot = pose;
        }
        Some(frames)
    }

    /// The geometric Jacobian (see the module doc) at `q`.
    pub fn jacobian(&self, q: &[f64; N]) -> SMatrix<f64, 6, N> {
        let end = self.forward(q).translation.vector;
        let mut jacobian = SMatrix::<f64, 6, N>::zeros();
        let mut pose = self.base;
        for ((link, &qi), mut column) in self.links.iter().zip(q).zip(jacobian.column_iter_mut()) {
            // Joint i turns about (or slides along) z of frame i−1.
            let z: Vector3<f64> = pose.rotation * Vector3::z();
            let origin = pose.translation.vector;
            let (linear, angular) = match link.joint {
                Joint::Revolute => (z.cross(&(end - origin)), z),
                Joint::Prismatic => (z, Vector3::zeros()),
            };
            column.fixed_rows_mut::<3>(0).copy_from(&linear);
            column.fixed_rows_mut::<3>(3).copy_from(&angular);
            pose *= link.transform(qi);
        }
        jacobian
    }

    /// The Jacobian by central differences of [`Self::forward`] with step `h`: the check of
    /// [`Self::jacobian`]. The angular rows come from the small relative rotation
    /// `R(q − h)ᵀ R(q + h)`, rotated into the base frame. The truncation error is `O(h²)`.
    pub fn jacobian_by_differences(&self, q: &[f64; N], h: f64) -> SMatrix<f64, 6, N> {
        let mut jacobian = SMatrix::<f64, 6, N>::zeros();
        for (i, mut column) in jacobian.column_iter_mut().enumerate() {
            let (mut plus, mut minus) = (*q, *q);
            if let (Some(p), Some(m)) = (plus.get_mut(i), minus.get_mut(i)) {
                *p += h;
                *m -= h;
            }
            let (a, b) = (self.forward(&plus), self.forward(&minus));
            let linear = (a.translation.vector - b.translation.vector) / (2.0 * h);
            let relative = b.rotation.transpose() * a.rotation;
            let angular = b.rotation * small_rotation_vector(&relative) / (2.0 * h);
            column.fixed_rows_mut::<3>(0).copy_from(&linear);
            column.fixed_rows_mut::<3>(3).copy_from(&angular);
        }
        jacobian
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kinematics::planar::TwoLink;

    /// The PUMA 560 with a prismatic tool slide appended, so both joint types are covered.
    fn arm() -> DhChain<7> {
        let [l1, l2, l3, l4, l5, l6] = PUMA_560;
        DhChain::new(
            [
                l1,
                l2,
                l3,
                l4,
                l5,
                l6,
                DhLink::prismatic(0.0, 0.0, 0.05, 0.0),
            ],
            IsometryMatrix3::translation(0.0, 0.0, 0.6),
        )
        .unwrap()
    }

    const CONFIGURATIONS: [[f64; 7]; 4] = [
        [0.0; 7],
        [0.3, -0.7, 1.1, 0.2, -0.5, 0.9, 0.02],
        [-2.0, 1.3, -0.4, 2.5, 1.0, -1.5, 0.1],
        [1.0, 0.5, 0.5, -1.0, 0.01, 3.0, 0.0],
    ];

    #[test]
    fn a_planar_chain_is_the_planar_arm() {
        let chain = DhChain::new(
            [
                DhLink::revolute(0.3, 0.0, 0.0, 0.0),
                DhLink::revolute(0.25, 0.0, 0.0, 0.0),
            ],
            IsometryMatrix3::identity(),
        )
        .unwrap();
        let arm = TwoLink::new(0.3, 0.25).unwrap();
        for q in [[0.0, 0.0], [0.4, 1.2], [-2.0, -0.3]] {
            let pose = chain.forward(&q);
            let planar = arm.forward(&q.into());
            assert!((pose.translation.x - planar[0]).abs() < 1e-15);
            assert!((pose.translation.y - planar[1]).abs() < 1e-15);
            assert_eq!(pose.translation.z, 0.0);
            let j = chain.jacobian(&q);
            let jp = arm.jacobian(&q.into());
            assert!((j.fixed_view::<2, 2>(0, 0) - jp).norm() < 1e-15);
            // A planar arm turns about z only.
            assert!((j.row(5).sum() - 2.0).abs() < 1e-15);
        }
    }

    #[test]
    fn the_end_effector_rotation_stays_orthonormal() {
        let chain = arm();
        for q in CONFIGURATIONS {
            let r = chain.forward(&q).rotation;
            let err = (r.matrix().transpose() * r.matrix() - Matrix3::identity()).norm();
            assert!(err < 1e-14, "{err}");
            assert!((r.matrix().determinant() - 1.0).abs() < 1e-14);
        }
    }

    #[test]
    fn frames_end_at_the_forward_pose() {
        let chain = arm();
        for q in CONFIGURATIONS {
            let frames: Frames<8> = chain.frames(&q).unwrap();
            assert_eq!(frames[0], IsometryMatrix3::translation(0.0, 0.0, 0.6));
            let end = chain.forward(&q);
            assert!((frames[7].translation.vector - end.translation.vector).norm() < 1e-15);
            assert!((frames[7].rotation.matrix() - end.rotation.matrix()).norm() < 1e-15);
        }
        assert!(chain.frames::<7>(&CONFIGURATIONS[0]).is_none());
    }

    #[test]
    fn jacobian_matches_central_differences() {
        // Central differences have an O(h²) error; h = 1e-6 leaves about 1e-10.
        const H: f64 = 1e-6;
        let chain = arm();
        for q in CONFIGURATIONS {
            let j = chain.jacobian(&q);
            let numeric = chain.jacobian_by_differences(&q, H);
            for (i, (column, expected)) in j.column_iter().zip(numeric.column_iter()).enumerate() {
                assert!(
                    (column - expected).norm() < 1e-8,
                    "joint {i}: {column} vs {expected}"
                );
            }
        }
    }

    #[test]
    fn non_finite_parameters_are_refused_by_name() {
        let e = DhChain::new(
            [DhLink::revolute(0.1, f64::NAN, 0.0, 0.0)],
            IsometryMatrix3::identity(),
        )
        .unwrap_err();
        assert!(e.to_string().starts_with("parameter alpha = NaN"), "{e}");
    }
}
