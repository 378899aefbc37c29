//! The kinematics checks as a report: the identities `neurocan_shared::kinematics` must
//! satisfy, each measured over a grid or seeded random configurations, next to its bound.
//!
//! | check | bound | why that bound |
//! |---|---|---|
//! | `‖RᵀR − I‖`, `det R − 1` | 1e-12 | a product of three rounded rotations: a few ulps |
//! | Euler (z-x-z, roll-pitch-yaw) → matrix → Euler → matrix | 1e-12 | the same |
//! | quaternion ↔ matrix round trip, composition `R(q p) = R(q) R(p)` | 1e-12 | the same |
//! | gimbal lock: reported, and the angles still rebuild `R` | 1e-12 | the same |
//! | slerp angle against `t · angle` | 1e-12 | the same |
//! | geometric Jacobian against central differences (6-DOF arm) | 1e-7 | `O(h²)` truncation with `h = 1e-5` on link lengths < 1 m, plus `ε/h` rounding |
//! | planar 2- and 3-link `FK ∘ IK` | 1e-9 m | the bound; closed forms lose a few ulps of the reach |

use nalgebra::{IsometryMatrix3, Matrix3, UnitQuaternion, Vector2, Vector3};
use neurocan_shared::kinematics::dh::{DhChain, PUMA_560};
use neurocan_shared::kinematics::planar::{Elbow, ThreeLink, TwoLink};
use neurocan_shared::kinematics::rotation::{self, EulerZxz, RollPitchYaw};
use neurocan_shared::kinematics::wrap_angle;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::config::{ARM, NOMINAL_LINKS};
use super::failure;
use super::plot::{self, Line, Scene};
use crate::demo::{DemoContext, DemoError};
use crate::report::{num, Section};

/// One check: what, the largest deviation measured, its bound.
#[derive(Clone, Debug, PartialEq)]
pub struct Check {
    /// What is checked.
    pub name: &'static str,
    /// Cases tried.
    pub cases: usize,
    /// Largest deviation over them.
    pub worst: f64,
    /// The bound it must stay below.
    pub bound: f64,
}

impl Check {
    /// Whether the deviation is below the bound.
    pub fn passed(&self) -> bool {
        self.worst < self.bound
    }
}

fn matrix_gap(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
    (a - b).norm()
}

/// Run every check with `cases` random configurations each (seeded).
pub fn run(cases: usize, seed: u64) -> Vec<Check> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let angle =
        |rng: &mut ChaCha8Rng| rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
    let mut orthonormal = 0.0f64;
    let mut euler = 0.0f64;
    let mut quaternion = 0.0f64;
    let mut slerp = 0.0f64;
    for _ in 0..cases {
        let rpy = RollPitchYaw {
            roll: angle(&mut rng),
            pitch: angle(&mut rng) / 2.0,
            yaw: angle(&mut rng),
        };
        let r = rpy.to_rotation();
        let m = r.matrix();
        orthonormal = orthonormal
            .max(matrix_gap(&(m.transpose() * m), &Matrix3::identity()))
            .max((m.determinant() - 1.0).abs());
        let back = RollPitchYaw::from_rotation(&r).angles.to_rotation();
        let zxz = EulerZxz::from_rotation(&r).angles.to_rotation();
        euler = euler
            .max(matrix_gap(back.matrix(), m))
            .max(matrix_gap(zxz.matrix(), m));
        let q = UnitQuaternion::from_rotation_matrix(&r);
        let p = UnitQuaternion::from_euler_angles(angle(&mut rng), 0.3, angle(&mut rng));
        let composed = (q * p).to_rotation_matrix();
        quaternion = quaternion
            .max(matrix_gap(q.to_rotation_matrix().matrix(), m))
            .max(matrix_gap(
                composed.matrix(),
                &(m * p.to_rotation_matrix().matrix()),
            ));
        let t = rng.random_range(0.0..1.0);
        let s = rotation::slerp(&q, &p, t);
        slerp = slerp.max((q.angle_to(&s) - t * q.angle_to(&p)).abs());
    }
    let mut gimbal = 0.0f64;
    let mut locked = 0usize;
    for k in 0..cases {
        let outer = (angle(&mut rng), angle(&mut rng));
        let pitch = if k % 2 == 0 { 1.0 } else { -1.0 } * std::f64::consts::FRAC_PI_2;
        let r = RollPitchYaw {
            roll: outer.0,
            pitch,
            yaw: outer.1,
        }
        .to_rotation();
        let d = RollPitchYaw::from_rotation(&r);
        locked += usize::from(d.gimbal_lock);
        gimbal = gimbal.max(matrix_gap(d.angles.to_rotation().matrix(), r.matrix()));
        let beta = if k % 2 == 0 {
            0.0
        } else {
            std::f64::consts::PI
        };
        let r = EulerZxz {
            alpha: outer.0,
            beta,
            gamma: outer.1,
        }
        .to_rotation();
        let d = EulerZxz::from_rotation(&r);
        locked += usize::from(d.gimbal_lock);
        gimbal = gimbal.max(matrix_gap(d.angles.to_rotation().matrix(), r.matrix()));
    }
    // Every locked case must be reported: count the misses as a deviation of 1.
    let missed_locks = (2 * cases - locked) as f64;

    let chain = six_dof_arm();
    let mut jacobian = 0.0f64;
    for _ in 0..cases.min(200) {
        let q: [f64; 6] = std::array::from_fn(|_| angle(&mut rng));
        let gap = chain.jacobian(&q) - chain.jacobian_by_differences(&q, 1e-5);
        jacobian = jacobian.max(gap.amax());
    }

    let two = TwoLink::new(ARM.links[0], ARM.links[1]).expect("ARM's links are positive");
    let [l1, l2, l3] = NOMINAL_LINKS;
    let three = ThreeLink::new(l1, l2, l3).expect("NOMINAL_LINKS are positive");
    let mut planar2 = 0.0f64;
    let mut planar3 = 0.0f64;
    for _ in 0..cases {
        let q = Vector2::new(angle(&mut rng), rng.random_range(-3.0..3.0));
        let x = two.forward(&q);
        let q3 = Vector3::new(q[0], q[1], angle(&mut rng));
        let pose = three.pose(&q3);
        for elbow in [Elbow::Down, Elbow::Up] {
            if let Ok(solved) = two.inverse(&x, elbow) {
                planar2 = planar2.max((two.forward(&solved) - x).norm());
            } else {
                planar2 = f64::INFINITY;
            }
            if let Ok(solved) = three.inverse(&pose, elbow) {
                let back = three.pose(&solved);
                planar3 = planar3
                    .max((back.xy() - pose.xy()).norm() + wrap_angle(back[2] - pose[2]).abs());
            } else {
                planar3 = f64::INFINITY;
            }
        }
    }
    vec![
        Check {
            name: "rotation matrices: ‖RᵀR − I‖ and det R − 1",
            cases,
            worst: orthonormal,
            bound: 1e-12,
        },
        Check {
            name: "Euler round trips (roll-pitch-yaw, z-x-z)",
            cases,
            worst: euler,
            bound: 1e-12,
        },
        Check {
            name: "quaternion ↔ matrix, composition",
            cases,
            worst: quaternion,
            bound: 1e-12,
        },
        Check {
            name: "slerp: angle travelled = t × total angle",
            cases,
            worst: slerp,
            bound: 1e-12,
        },
        Check {
            name: "gimbal lock: rebuild error (+1 per unreported lock)",
            cases: 2 * cases,
            worst: gimbal + missed_locks,
            bound: 1e-12,
        },
        Check {
            name: "geometric Jacobian vs central differences (6-DOF arm)",
            cases: cases.min(200),
            worst: jacobian,
            bound: 1e-7,
        },
        Check {
            name: "planar 2-link FK∘IK, both elbows [m]",
            cases,
            worst: planar2,
            bound: 1e-9,
        },
        Check {
            name: "planar 3-link FK∘IK (x, y, φ), both elbows",
            cases,
            worst: planar3,
            bound: 1e-9,
        },
    ]
}

/// The PUMA 560 (`neurocan_shared::kinematics::dh::PUMA_560`) on the origin.
pub fn six_dof_arm() -> DhChain<6> {
    DhChain::new(PUMA_560, IsometryMatrix3::identity()).expect("the PUMA parameters are finite")
}

/// `neurocan demo kinematics`.
pub fn demo(ctx: &DemoContext) -> Result<Section, DemoError> {
    let cases = if ctx.quick { 500 } else { 5000 };
    let checks = run(cases, ctx.seed);
    let two = TwoLink::new(ARM.links[0], ARM.links[1]).expect("ARM's links are positive");
    let targets = [
        Vector2::new(0.35, 0.25),
        Vector2::new(-0.1, 0.4),
        Vector2::new(0.45, -0.1),
    ];
    let mut poses: Vec<Vec<(f64, f64)>> = Vec::new();
    for target in targets {
        for elbow in [Elbow::Down, Elbow::Up] {
            let q = two
                .inverse(&target, elbow)
                .map_err(|e| failure("kinematics: inverse of a figure target", e))?;
            poses.push(two.joints(&q).iter().map(|p| (p[0], p[1])).collect());
        }
    }
    let file = "demo-kinematics-elbows.png";
    let lines = poses
        .iter()
        .enumerate()
        .map(|(k, points)| Line {
            label: match k {
                0 => "elbow down".into(),
                1 => "elbow up".into(),
                _ => String::new(),
            },
            points,
            colour: 1 + k % 2,
            dots: true,
        })
        .collect();
    plot::draw(
        &ctx.out_dir.join(file),
        &[Scene {
            title: "2-link closed-form IK: both elbows for three targets".into(),
            x_label: "x (m)".into(),
            y_label: "y (m)".into(),
            x: (-0.35, 0.6),
            y: (-0.35, 0.6),
            grid: None,
            discs: Vec::new(),
            lines,
        }],
        640,
        600,
    )
    .map_err(|e| failure("kinematics: plot", e))?;
    let rows: Vec<Vec<String>> = checks
        .iter()
        .map(|c| {
            vec![
                c.name.to_string(),
                c.cases.to_string(),
                num(c.worst),
                num(c.bound),
                if c.passed() { "yes" } else { "NO" }.to_string(),
            ]
        })
        .collect();
    let mut section = Section::new("Robot: kinematics checks");
    section
        .paragraph(format!(
            "Identities of `neurocan_shared::kinematics` over seeded random configurations \
             (seed {}): rotations, Euler angles with gimbal lock reported, quaternions, the \
             geometric Jacobian of a 6-DOF (PUMA-geometry) DH chain against central \
             differences, and the closed-form inverse kinematics of planar 2- and 3-link arms.",
            ctx.seed
        ))
        .table(&["check", "cases", "worst", "bound", "within"], &rows)
        .figure(
            file,
            "Both closed-form solutions (elbow down and up) for three targets",
        );
    if let Some(failed) = checks.iter().find(|c| !c.passed()) {
        return Err(failure(
            "kinematics",
            format!(
                "{} = {:e} exceeds its bound {:e}",
                failed.name, failed.worst, failed.bound
            ),
        ));
    }
    Ok(section)
}
