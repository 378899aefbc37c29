//! Rotations: elementary rotations, Euler angles (z-x-z and roll-pitch-yaw) with explicit
//! gimbal lock, and unit quaternions.
//!
//! # Conventions
//!
//! - [`EulerZxz`] `(α, β, γ)`: `R = Rz(α) · Rx(β) · Rz(γ)`, rotations about the moving axes
//!   z, x′, z″ (the classical Euler angles). `β ∈ [0, π]`.
//! - [`RollPitchYaw`] `(roll, pitch, yaw)`: `R = Rz(yaw) · Ry(pitch) · Rx(roll)`, rotations
//!   about the moving axes z, y′, x″ (nalgebra's `Rotation3::from_euler_angles` is the same
//!   matrix). `pitch ∈ [−π/2, π/2]`.
//!
//! # Gimbal lock
//!
//! Where the middle angle makes the first and third axes coincide (`sin β = 0` for z-x-z,
//! `cos pitch = 0` for roll-pitch-yaw), only the sum or difference of the outer angles is
//! determined. The decompositions then return [`Decomposed::gimbal_lock`] `= true`, set the
//! *third* angle (γ, roll) to zero and put the whole rotation about the first axis into the
//! first angle, so that the angles still rebuild the matrix. The threshold is
//! [`GIMBAL_LOCK_SIN`]: below it the outer angles are ill-conditioned (an error `ε` in the
//! matrix moves them by `ε / sin β`) and the convention is the better answer.
//!
//! Quaternions are nalgebra's `UnitQuaternion`, composed by `*`, built from a matrix by
//! `UnitQuaternion::from_rotation_matrix`; [`slerp`] interpolates without the panic path of
//! nalgebra's own `slerp`.

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

/// Below this `|sin|` of the middle angle a decomposition reports gimbal lock.
pub const GIMBAL_LOCK_SIN: f64 = 1e-9;

/// Rotation by `angle` about x.
pub fn rot_x(angle: f64) -> Rotation3<f64> {
    let (s, c) = (libm::sin(angle), libm::cos(angle));
    Rotation3::from_matrix_unchecked(Matrix3::new(1.0, 0.0, 0.0, 0.0, c, -s, 0.0, s, c))
}

/// Rotation by `angle` about y.
pub fn rot_y(angle: f64) -> Rotation3<f64> {
    let (s, c) = (libm::sin(angle), libm::cos(angle));
    Rotation3::from_matrix_unchecked(Matrix3::new(c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c))
}

/// Rotation by `angle` about z.
pub fn rot_z(angle: f64) -> Rotation3<f64> {
    let (s, c) = (libm::sin(angle), libm::cos(angle));
    Rotation3::from_matrix_unchecked(Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0))
}

/// A decomposition into Euler angles and whether it hit gimbal lock (see the module doc).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Decomposed<E> {
    /// The angles; they rebuild the matrix also in gimbal lock.
    pub angles: E,
    /// The middle angle made the outer axes coincide; the third angle was set to zero.
    pub gimbal_lock: bool,
}

/// Euler angles z-x′-z″: `R = Rz(alpha) · Rx(beta) · Rz(gamma)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EulerZxz {
    /// First rotation, about z.
    pub alpha: f64,
    /// Second rotation, about the new x, in `[0, π]` when decomposed.
    pub beta: f64,
    /// Third rotation, about the new z.
    pub gamma: f64,
}

impl EulerZxz {
    /// The rotation these angles describe.
    pub fn to_rotation(&self) -> Rotation3<f64> {
        rot_z(self.alpha) * rot_x(self.beta) * rot_z(self.gamma)
    }

    /// The angles of `r`, with `beta ∈ [0, π]`; in gimbal lock `gamma = 0`.
    pub fn from_rotation(r: &Rotation3<f64>) -> Decomposed<Self> {
        let m = r.matrix();
        let sin_beta = libm::sqrt(m[(0, 2)] * m[(0, 2)] + m[(1, 2)] * m[(1, 2)]);
        let beta = libm::atan2(sin_beta, m[(2, 2)]);
        if sin_beta < GIMBAL_LOCK_SIN {
            // beta = 0: R = Rz(alpha + gamma); beta = π: R = Rz(alpha − gamma) · Rx(π). With
            // gamma = 0 both read alpha from the first column.
            return Decomposed {
                angles: Self {
                    alpha: libm::atan2(m[(1, 0)], m[(0, 0)]),
                    beta,
                    gamma: 0.0,
                },
                gimbal_lock: true,
            };
        }
        Decomposed {
            angles: Self {
                alpha: libm::atan2(m[(0, 2)], -m[(1, 2)]),
                beta,
                gamma: libm::atan2(m[(2, 0)], m[(2, 1)]),
            },
            gimbal_lock: false,
        }
    }
}

/// Roll, pitch, yaw (z-y′-x″): `R = Rz(yaw) · Ry(pitch) · Rx(roll)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RollPitchYaw {
    /// Rotation about x (applied last, about the twice-moved axis).
    pub roll: f64,
    /// Rotation about y, in `[−π/2, π/2]` when decomposed.
    pub pitch: f64,
    /// Rotation about z (applied first).
    pub yaw: f64,
}

impl RollPitchYaw {
    /// The rotation these angles describe.
    pub fn to_rotation(&self) -> Rotation3<f64> {
        rot_z(self.yaw) * rot_y(self.pitch) * rot_x(self.roll)
    }

    /// The angles of `r`, with `pitch ∈ [−π/2, π/2]`; in gimbal lock `roll = 0`.
    pub fn from_rotation(r: &Rotation3<f64>) -> Decomposed<Self> {
        let m = r.matrix();
        let cos_pitch = libm::sqrt(m[(0, 0)] * m[(0, 0)] + m[(1, 0)] * m[(1, 0)]);
        let pitch = libm::atan2(-m[(2, 0)], cos_pitch);
        if cos_pitch < GIMBAL_LOCK_SIN {
            // pitch = ±π/2: with roll = 0 the second column is (−sin yaw, cos yaw, 0).
            return Decomposed {
                angles: Self {
                    roll: 0.0,
                    pitch,
                    yaw: libm::atan2(-m[(0, 1)], m[(1, 1)]),
                },
                gimbal_lock: true,
            };
        }
        Decomposed {
            angles: Self {
                roll: libm::atan2(m[(2, 1)], m[(2, 2)]),
                pitch,
                yaw: libm::atan2(m[(1, 0)], m[(0, 0)]),
            },
            gimbal_lock: false,
        }
    }
}

/// Spherical linear interpolation from `a` (`t = 0`) to `b` (`t = 1`) along the shorter
/// arc. Never panics: where the two are too close for slerp's division (nalgebra's
/// `try_slerp` gives up), the normalised linear interpolation is the same to rounding.
pub fn slerp(a: &UnitQuaternion<f64>, b: &UnitQuaternion<f64>, t: f64) -> UnitQuaternion<f64> {
    if let Some(q) = a.try_slerp(b, t, 1e-9) {
        return q;
    }
    let (qa, mut qb) = (a.coords, b.coords);
    if qa.dot(&qb) < 0.0 {
        qb = -qb;
    }
    let mixed = qa * (1.0 - t) + qb * t;
    let norm = mixed.norm();
    if norm > 0.0 && norm.is_finite() {
        UnitQuaternion::new_unchecked(nalgebra::Quaternion::from(mixed / norm))
    } else {
        *a
    }
}

/// The rotation angle of `r` (in `[0, π]`), the geodesic distance from the identity.
pub fn angle(r: &Rotation3<f64>) -> f64 {
    let cos = 0.5 * (r.matrix().trace() - 1.0);
    // The trace of a rounded rotation matrix can leave [-1, 3] by an ulp.
    libm::acos(cos.clamp(-1.0, 1.0))
}

/// The rotation vector (axis × angle) of the small rotation `r`, through the
/// skew-symmetric part `(R − Rᵀ)/2`: exact direction, `sin(angle)` for the length, so only
/// for angles well below π/2 (the finite-difference check of a Jacobian's angular rows).
pub fn small_rotation_vector(r: &Rotation3<f64>) -> Vector3<f64> {
    let m = r.matrix();
    Vector3::new(
        0.5 * (m[(2, 1)] - m[(1, 2)]),
        0.5 * (m[(0, 2)] - m[(2, 0)]),
        0.5 * (m[(1, 0)] - m[(0, 1)]),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::f64::consts::{FRAC_PI_2, PI};
    use nalgebra::{Unit, Vector3};

    fn orthonormality_error(r: &Rotation3<f64>) -> f64 {
        (r.matrix().transpose() * r.matrix() - Matrix3::identity()).norm()
    }

    fn matrix_distance(a: &Rotation3<f64>, b: &Rotation3<f64>) -> f64 {
        (a.matrix() - b.matrix()).norm()
    }

    /// A grid of angles covering every quadrant, with the lock values left out.
    fn angles() -> impl Iterator<Item = (f64, f64, f64)> {
        let values = [-3.0, -2.1, -1.2, -0.4, 0.3, 1.1, 2.0, 2.9];
        values.into_iter().flat_map(move |a| {
            values
                .into_iter()
                .flat_map(move |b| values.into_iter().map(move |c| (a, b, c)))
        })
    }

    #[test]
    fn elementary_rotations_are_orthonormal_with_unit_determinant() {
        for a in [-3.0, -1.0, 0.0, 0.5, 2.5] {
            for r in [rot_x(a), rot_y(a), rot_z(a)] {
                assert!(orthonormality_error(&r) < 1e-15);
                assert!((r.matrix().determinant() - 1.0).abs() < 1e-15);
            }
            // R(−a) = R(a)ᵀ.
            assert!(matrix_distance(&rot_x(-a), &rot_x(a).transpose()) < 1e-15);
        }
    }

    #[test]
    fn elementary_rotations_match_nalgebras_axis_angle() {
        for a in [-2.0, 0.7, 3.1] {
            for (ours, axis) in [
                (rot_x(a), Vector3::x_axis()),
                (rot_y(a), Vector3::y_axis()),
                (rot_z(a), Vector3::z_axis()),
            ] {
                let theirs = Rotation3::from_axis_angle(&axis, a);
                assert!(matrix_distance(&ours, &theirs) < 1e-14);
            }
        }
    }

    #[test]
    fn roll_pitch_yaw_is_nalgebras_euler_matrix() {
        for (r, p, y) in angles() {
            let ours = RollPitchYaw {
                roll: r,
                pitch: p,
                yaw: y,
            }
            .to_rotation();
            let theirs = Rotation3::from_euler_angles(r, p, y);
            assert!(matrix_distance(&ours, &theirs) < 1e-14);
        }
    }

    #[test]
    fn euler_decompositions_rebuild_every_matrix() {
        for (a, b, c) in angles() {
            let r = rot_z(a) * rot_y(b) * rot_x(c);
            assert!(orthonormality_error(&r) < 1e-14);
            let zxz = EulerZxz::from_rotation(&r);
            assert!(!zxz.gimbal_lock);
            assert!((0.0..=PI).contains(&zxz.angles.beta));
            assert!(matrix_distance(&zxz.angles.to_rotation(), &r) < 1e-13);
            let rpy = RollPitchYaw::from_rotation(&r);
            assert!(!rpy.gimbal_lock);
            assert!((-FRAC_PI_2..=FRAC_PI_2).contains(&rpy.angles.pitch));
            assert!(matrix_distance(&rpy.angles.to_rotation(), &r) < 1e-13);
        }
    }

    #[test]
    fn angles_inside_the_principal_ranges_come_back_unchanged() {
        let rpy = RollPitchYaw {
            roll: 0.3,
            pitch: -1.1,
            yaw: 2.5,
        };
        let back = RollPitchYaw::from_rotation(&rpy.to_rotation()).angles;
        for (x, y) in [
            (back.roll, rpy.roll),
            (back.pitch, rpy.pitch),
            (back.yaw, rpy.yaw),
        ] {
            assert!((x - y).abs() < 1e-13);
        }
        let zxz = EulerZxz {
            alpha: -2.0,
            beta: 1.2,
            gamma: 0.4,
        };
        let back = EulerZxz::from_rotation(&zxz.to_rotation()).angles;
        for (x, y) in [
            (back.alpha, zxz.alpha),
            (back.beta, zxz.beta),
            (back.gamma, zxz.gamma),
        ] {
            assert!((x - y).abs() < 1e-13);
        }
    }

    #[test]
    fn gimbal_lock_is_reported_and_still_rebuilds_the_matrix() {
        for pitch in [FRAC_PI_2, -FRAC_PI_2] {
            // roll and yaw both 0.4 and 0.9: only their sum or difference survives.
            let r = RollPitchYaw {
                roll: 0.4,
                pitch,
                yaw: 0.9,
            }
            .to_rotation();
            let d = RollPitchYaw::from_rotation(&r);
            assert!(d.gimbal_lock, "pitch {pitch}");
            assert_eq!(d.angles.roll, 0.0);
            assert!(matrix_distance(&d.angles.to_rotation(), &r) < 1e-12);
        }
        for beta in [0.0, PI] {
            let r = EulerZxz {
                alpha: 0.7,
                beta,
                gamma: -0.2,
            }
            .to_rotation();
            let d = EulerZxz::from_rotation(&r);
            assert!(d.gimbal_lock, "beta {beta}");
            assert_eq!(d.angles.gamma, 0.0);
            assert!(matrix_distance(&d.angles.to_rotation(), &r) < 1e-12);
        }
        // Just outside the threshold the decomposition is the regular one.
        let r = EulerZxz {
            alpha: 0.7,
            beta: 1e-6,
            gamma: -0.2,
        }
        .to_rotation();
        assert!(!EulerZxz::from_rotation(&r).gimbal_lock);
    }

    #[test]
    fn quaternion_and_matrix_round_trip_and_compose_alike() {
        for (a, b, c) in angles() {
            let r = RollPitchYaw {
                roll: a,
                pitch: b,
                yaw: c,
            }
            .to_rotation();
            let q = UnitQuaternion::from_rotation_matrix(&r);
            assert!((q.norm() - 1.0).abs() < 1e-14);
            assert!(matrix_distance(&q.to_rotation_matrix(), &r) < 1e-13);
            let s = EulerZxz {
                alpha: c,
                beta: b.abs(),
                gamma: a,
            }
            .to_rotation();
            let p = UnitQuaternion::from_rotation_matrix(&s);
            // Composition: the quaternion product is the matrix product.
            assert!(matrix_distance(&(q * p).to_rotation_matrix(), &(r * s)) < 1e-13);
            // Rotating a vector: q v q* = R v.
            let v = Vector3::new(0.3, -1.2, 2.0);
            assert!((q * v - r * v).norm() < 1e-13);
            // The inverse is the conjugate and the transpose.
            assert!(matrix_distance(&q.inverse().to_rotation_matrix(), &r.transpose()) < 1e-13);
        }
    }

    #[test]
    fn slerp_follows_the_geodesic_at_constant_rate() {
        let axis = Unit::new_normalize(Vector3::new(1.0, 2.0, -0.5));
        let a = UnitQuaternion::from_axis_angle(&axis, 0.2);
        let b = UnitQuaternion::from_axis_angle(&axis, 1.7);
        for k in 0..=10 {
            let t = f64::from(k) / 10.0;
            let q = slerp(&a, &b, t);
            let expected = UnitQuaternion::from_axis_angle(&axis, 0.2 + 1.5 * t);
            assert!(q.angle_to(&expected) < 1e-12, "t = {t}");
            assert!((a.angle_to(&q) - 1.5 * t).abs() < 1e-12);
        }
        // The shorter arc: b and −b are the same rotation.
        let minus_b = UnitQuaternion::new_unchecked(-b.into_inner());
        assert!(slerp(&a, &minus_b, 0.5).angle_to(&slerp(&a, &b, 0.5)) < 1e-12);
        // Equal ends: no panic, the rotation itself.
        assert!(slerp(&a, &a, 0.3).angle_to(&a) < 1e-15);
    }

    #[test]
    fn rotation_angle_and_small_rotation_vector() {
        let axis = Unit::new_normalize(Vector3::new(0.0, 3.0, 4.0));
        let r = Rotation3::from_axis_angle(&axis, 1e-4);
        assert!((angle(&r) - 1e-4).abs() < 1e-12);
        // Length sin(1e-4) = 1e-4 − 1.7e-13.
        let w = small_rotation_vector(&r);
        assert!((w - axis.into_inner() * 1e-4).norm() < 1e-12);
        assert!((angle(&rot_x(PI)) - PI).abs() < 1e-12);
        assert_eq!(angle(&Rotation3::identity()), 0.0);
    }
}
