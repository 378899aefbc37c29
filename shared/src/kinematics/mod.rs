//! Robot kinematics: rotations, Denavit–Hartenberg chains and planar arms.
//!
//! - [`rotation`]: elementary rotations, Euler angles in the z-x-z and roll-pitch-yaw
//!   conventions with gimbal lock reported explicitly, and unit quaternions (conversion,
//!   composition, interpolation).
//! - [`dh`]: forward kinematics of a serial chain given by its standard Denavit–Hartenberg
//!   parameters, and its geometric Jacobian.
//! - [`planar`]: planar 2-link and 3-link arms: forward kinematics, Jacobians and the
//!   closed-form inverse kinematics with the elbow choice; the damped right pseudo-inverse
//!   the differential inverse kinematics uses as its teacher.
//!
//! # What is nalgebra's and what is written here
//!
//! The types are nalgebra's (`Rotation3`, `UnitQuaternion`, `Isometry3`, fixed-size
//! matrices), and so are matrix products, quaternion products, the quaternion ↔ matrix
//! conversion and slerp. Written here, because nalgebra does not do them or does them
//! differently from what a caller here needs:
//!
//! - the elementary rotations and the DH link transform, from `libm`'s `sin`/`cos`: nalgebra
//!   calls `std`'s trigonometry when its `std` feature is on (it is on the host), which is not
//!   bit-identical with `libm` on the Cortex-M4. Everything in [`dh`] and [`planar`] uses
//!   `libm` and a fixed order of operations, so the host and the target compute the same bits;
//! - the z-x-z decomposition and a roll-pitch-yaw decomposition that *reports* gimbal lock
//!   and fixes the free angle by a stated convention (nalgebra's `euler_angles` resolves it
//!   silently; its `euler_angles_ordered` asserts on its axes, a panic path);
//! - a slerp that cannot panic (nalgebra's `slerp` panics where `try_slerp` gives up);
//! - the DH chain, the geometric Jacobian and the planar closed forms.
//!
//! # Rules a caller relies on
//!
//! Nothing here allocates or panics on any input. Constructors validate their parameters
//! (finite, positive lengths) and return an error naming the bad one; an unreachable target
//! is an error, not a NaN. Angles are radians, lengths metres.

pub mod dh;
pub mod planar;
pub mod rotation;

use core::fmt;

/// Why a kinematic model or query is refused.
#[derive(Clone, Copy, Debug, PartialEq)]
#[non_exhaustive]
pub enum KinematicsError {
    /// A link length (or another parameter) is not finite or not positive.
    BadParameter {
        /// Which parameter (`l1`, `a[2]`, …).
        name: &'static str,
        /// Its value.
        value: f64,
    },
    /// The target is outside the arm's reach.
    Unreachable {
        /// Distance from the base (or from the wrist's base for a 3-link arm) to the target.
        distance: f64,
        /// Smallest reachable distance.
        min: f64,
        /// Largest reachable distance.
        max: f64,
    },
    /// A target or joint value is NaN or infinite.
    NonFinite,
}

impl fmt::Display for KinematicsError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Self::BadParameter { name, value } => {
                write!(f, "parameter {name} = {value} must be finite and positive")
            }
            Self::Unreachable { distance, min, max } => write!(
                f,
                "target at {distance} m is outside the reachable annulus [{min}, {max}] m"
            ),
            Self::NonFinite => write!(f, "a target or joint value is not finite"),
        }
    }
}

impl core::error::Error for KinematicsError {}

/// `value` if it is finite and positive, else [`KinematicsError::BadParameter`].
pub(crate) fn positive(name: &'static str, value: f64) -> Result<f64, KinematicsError> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(KinematicsError::BadParameter { name, value })
    }
}

/// `angle` wrapped into `(-π, π]`.
pub fn wrap_angle(angle: f64) -> f64 {
    use core::f64::consts::{PI, TAU};
    if !angle.is_finite() {
        return angle;
    }
    let mut a = libm::fmod(angle, TAU);
    if a > PI {
        a -= TAU;
    } else if a <= -PI {
        a += TAU;
    }
    a
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::f64::consts::PI;

    #[test]
    fn wrap_angle_lands_in_the_half_open_interval() {
        for (a, w) in [
            (0.0, 0.0),
            (PI, PI),
            (-PI, PI),
            (3.0 * PI, PI),
            (2.5 * PI, 0.5 * PI),
            (-2.5 * PI, -0.5 * PI),
        ] {
            assert!(
                (wrap_angle(a) - w).abs() < 1e-12,
                "{a} -> {}",
                wrap_angle(a)
            );
        }
        assert!(wrap_angle(f64::NAN).is_nan());
    }

    #[test]
    fn parameters_must_be_finite_and_positive() {
        assert_eq!(positive("l1", 0.3), Ok(0.3));
        for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            let e = positive("l1", bad).unwrap_err();
            assert!(e.to_string().starts_with("parameter l1 = "), "{e}");
        }
    }
}
