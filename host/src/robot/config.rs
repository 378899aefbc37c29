//! Every tunable of the robot demos, in one place: the arms, the data sets, the nets, the
//! planner, the primitives, the head model. Each config has `new(quick)`: the full values
//! for `neurocan demo NAME`, the quick ones for `cargo xtask train` (its `demos` stage, about
//! 10 s for all robot demos together in a release build).
//!
//! Sizes the firmware is compiled for (kernels, hidden units of the nets the QEMU image runs)
//! are constants of `neurocan_firmware::robot::trace`, re-exported here.

use nalgebra::Vector2;

pub use neurocan_firmware::robot::trace::{
    ADAPTIVE_HIDDEN, CHANGED_LINKS, DISCRETE_KERNELS, DMP_STEP, NOMINAL_LINKS, RHYTHMIC_KERNELS,
    TRACK_PATH,
};

/// Hidden units of the learned inverse-kinematics net of the 2-link arm.
pub const LEARNED_IK_HIDDEN: usize = 24;
/// Hidden units of the neck's inverse-kinematics net: the lecture's 20.
pub const HEAD_HIDDEN: usize = 20;

/// The planar 2-link arm of the learned inverse kinematics, the planner and the chain:
/// its links and its joint box (elbow-down branch, away from the stretched and folded
/// singularities).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ArmConfig {
    /// Link lengths (m).
    pub links: [f64; 2],
    /// Range of `q1` (rad).
    pub q1: (f64, f64),
    /// Range of `q2` (rad).
    pub q2: (f64, f64),
}

/// The 2-link arm: 0.30 m and 0.25 m links, `q1 ∈ [−0.6, 2.2]`, `q2 ∈ [0.3, 2.4]`: a
/// workspace from 0.20 m to 0.54 m from the base.
pub const ARM: ArmConfig = ArmConfig {
    links: [0.30, 0.25],
    q1: (-0.6, 2.2),
    q2: (0.3, 2.4),
};

impl ArmConfig {
    /// Whether `q` is inside the joint box.
    pub fn contains(&self, q: &Vector2<f64>) -> bool {
        (self.q1.0..=self.q1.1).contains(&q[0]) && (self.q2.0..=self.q2.1).contains(&q[1])
    }

    /// The box's corner `(q1 min, q2 min)` and its size.
    pub fn origin_and_size(&self) -> (Vector2<f64>, Vector2<f64>) {
        (
            Vector2::new(self.q1.0, self.q2.0),
            Vector2::new(self.q1.1 - self.q1.0, self.q2.1 - self.q2.0),
        )
    }
}

/// Learned inverse kinematics of [`ARM`] (`neurocan demo learned-ik`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LearnedIkConfig {
    /// Samples drawn over the joint box (the lecture's real robot: 2000).
    pub samples: usize,
    /// Share held out for early stopping (the lecture's 70:30 split).
    pub validation_share: f64,
    /// Levenberg–Marquardt epochs at most.
    pub max_epochs: usize,
    /// Seeded restarts.
    pub restarts: usize,
    /// Test grid points per axis over the workspace's bounding box.
    pub grid: usize,
}

impl LearnedIkConfig {
    /// Full or quick values.
    pub fn new(quick: bool) -> Self {
        Self {
            samples: 2000,
            validation_share: 0.3,
            max_epochs: if quick { 150 } else { 400 },
            restarts: if quick { 1 } else { 3 },
            grid: if quick { 60 } else { 120 },
        }
    }
}

/// Differential inverse statics of the 3-link arm (`neurocan demo adaptive-ik`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdaptiveIkConfig {
    /// Training samples `(q_i, x_i, x_{i+1}) → q_{i+1}`.
    pub samples: usize,
    /// Share held out for early stopping.
    pub validation_share: f64,
    /// Largest requested tip step of a sample (m).
    pub max_tip_step: f64,
    /// Largest joint step of a sample, `ε` (rad): the lecture's 5–10 % of the joint range.
    pub max_joint_step: f64,
    /// Margin around the path's joint envelope that the samples cover (rad).
    pub joint_margin: f64,
    /// Gain `k` of the teacher's null-space pull `(I − J⁺J) k (q_rest − q)` per move: keeps
    /// the redundant joint from drifting lap after lap.
    pub null_space_gain: f64,
    /// Levenberg–Marquardt epochs at most.
    pub max_epochs: usize,
    /// Seeded restarts.
    pub restarts: usize,
    /// Laps of the path with on-device adaptation.
    pub laps: u32,
}

impl AdaptiveIkConfig {
    /// Full or quick values.
    pub fn new(quick: bool) -> Self {
        Self {
            samples: if quick { 1500 } else { 4000 },
            validation_share: 0.3,
            max_tip_step: 0.02,
            max_joint_step: 0.15,
            joint_margin: 0.3,
            null_space_gain: 0.05,
            max_epochs: if quick { 80 } else { 300 },
            restarts: 1,
            laps: if quick { 6 } else { 10 },
        }
    }
}

/// The 3-DOF neck and the walking trunk (`neurocan demo head`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HeadConfig {
    /// Training samples of the inverse-kinematics net.
    pub samples: usize,
    /// Levenberg–Marquardt epochs at most.
    pub max_epochs: usize,
    /// Joint limits `±` of pitch, roll and yaw joints (rad).
    pub joint_limits: [f64; 3],
    /// Period of one gait cycle (two steps), s.
    pub gait_period: f64,
    /// Trunk roll amplitude (rad): the lecture's trunk swung about 8° peak to peak in roll.
    pub trunk_roll: f64,
    /// Trunk pitch amplitude (rad): about 15° peak to peak in the lecture.
    pub trunk_pitch: f64,
    /// Trunk yaw amplitude (rad).
    pub trunk_yaw: f64,
    /// Stride-to-stride variation of the trunk's amplitudes (fraction): a slow modulation
    /// incommensurate with the gait, which a regressor on the gait phase cannot learn.
    pub trunk_variability: f64,
    /// Half-width of the uniform noise on the vestibular measurement (rad).
    pub sensor_noise: f64,
    /// Control period (s).
    pub period: f64,
    /// Time constant of each neck joint's servo (s).
    pub servo_lag: f64,
    /// Delay of the vestibular (IMU) measurement, in control periods.
    pub sensor_delay: usize,
    /// Proportional gain of the feedback controller.
    pub feedback_gain: f64,
    /// Learning rate of the feedback-error-learning regressor.
    pub learning_rate: f64,
    /// Harmonics of the gait phase in the regressor.
    pub harmonics: usize,
    /// Gait cycles walked while learning.
    pub learning_cycles: usize,
}

impl HeadConfig {
    /// Full or quick values.
    pub fn new(quick: bool) -> Self {
        Self {
            samples: 2000,
            max_epochs: if quick { 120 } else { 300 },
            joint_limits: [0.6, 0.5, 0.7],
            gait_period: 1.2,
            trunk_roll: 4.0f64.to_radians(),
            trunk_pitch: 7.5f64.to_radians(),
            trunk_yaw: 2.0f64.to_radians(),
            trunk_variability: 0.1,
            sensor_noise: 0.1f64.to_radians(),
            period: 0.01,
            servo_lag: 0.04,
            sensor_delay: 2,
            feedback_gain: 1.5,
            learning_rate: 2.0,
            harmonics: 4,
            learning_cycles: if quick { 40 } else { 80 },
        }
    }
}

/// A disc-shaped obstacle in the workspace.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Obstacle {
    /// Centre (m).
    pub centre: Vector2<f64>,
    /// Radius (m).
    pub radius: f64,
}

/// The planning problem and the planners' settings (`neurocan demo plan`).
#[derive(Clone, Debug, PartialEq)]
pub struct PlanConfig {
    /// Obstacles in the workspace.
    pub obstacles: Vec<Obstacle>,
    /// Start configuration (rad).
    pub start: Vector2<f64>,
    /// Goal configuration (rad).
    pub goal: Vector2<f64>,
    /// Clearance every link keeps from every obstacle (m).
    pub margin: f64,
    /// Step of a tree extension (rad).
    pub step: f64,
    /// Largest C-space distance between collision checks along an edge (rad).
    pub resolution: f64,
    /// Extensions RRT-Connect may try.
    pub max_iterations: usize,
    /// Roadmap samples of the PRM.
    pub roadmap_samples: usize,
    /// Neighbours each roadmap node tries to connect to.
    pub neighbours: usize,
    /// Shortcut attempts on each path.
    pub shortcuts: usize,
}

impl PlanConfig {
    /// Full or quick values (the problem is the same).
    pub fn new(quick: bool) -> Self {
        Self {
            obstacles: vec![
                Obstacle {
                    centre: Vector2::new(0.30, 0.22),
                    radius: 0.06,
                },
                Obstacle {
                    centre: Vector2::new(0.08, 0.36),
                    radius: 0.05,
                },
                Obstacle {
                    centre: Vector2::new(0.42, -0.10),
                    radius: 0.04,
                },
            ],
            start: Vector2::new(-0.45, 1.0),
            goal: Vector2::new(1.55, 0.9),
            margin: 0.01,
            step: 0.08,
            resolution: 0.01,
            max_iterations: 5000,
            roadmap_samples: if quick { 300 } else { 800 },
            neighbours: 10,
            shortcuts: 100,
        }
    }
}

/// The movement primitives (`neurocan demo dmp`) and their learning.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DmpConfig {
    /// `α_z` of the transformation system.
    pub alpha_z: f64,
    /// `β_z`: `α_z / 4` is critically damped.
    pub beta_z: f64,
    /// `α_u` of the discrete phase: `u(T) = e^(−α_u)`; `−ln 0.001 ≈ 6.9` (the summary's
    /// `u_min = 0.001`).
    pub alpha_u: f64,
    /// Duration of the movement along the planned path (s).
    pub duration: f64,
    /// Kernel width over the spacing of neighbouring centres.
    pub width_factor: f64,
    /// Period of the rhythmic demonstration (s).
    pub period: f64,
    /// Radius convergence rate `η` of the rhythmic canonical system (1/s).
    pub eta: f64,
    /// Start radius `r0` of the rhythmic canonical system.
    pub start_radius: f64,
    /// Kernels of the rhythmic primitive placed along the transient (the rest on the cycle).
    pub transient_kernels: usize,
    /// Duration of the rhythmic demonstration (s).
    pub rhythmic_duration: f64,
}

impl DmpConfig {
    /// Full or quick values (the same: learning takes milliseconds).
    pub fn new(_quick: bool) -> Self {
        Self {
            alpha_z: 25.0,
            beta_z: 25.0 / 4.0,
            alpha_u: 6.9,
            duration: 3.0,
            width_factor: 0.5,
            period: 2.0,
            eta: 3.0,
            start_radius: 0.05,
            transient_kernels: 24,
            rhythmic_duration: 8.0,
        }
    }
}
