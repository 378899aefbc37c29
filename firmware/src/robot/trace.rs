//! The robot scenarios the QEMU image and the host run alike, one row per step with every
//! number as its IEEE-754 bit pattern (as `crate::twin` does for the pendulum).
//!
//! - [`discrete_scenario`] (through [`run_dmp`]): a discrete primitive's rollout in which the
//!   arm is held still for half a second (phase stopping and position coupling) and the goal
//!   then moves (goal filter);
//! - [`rhythmic_scenario`]: a rhythmic primitive from rest through its transient into the
//!   cycle, held briefly, then with a shift of the anchor;
//! - [`adaptation`]: the differential inverse-kinematics net driving a 3-link arm whose
//!   second link is 10 % longer than the one it was trained for, adapting after every move.
//!
//! `cargo xtask qemu` compares the image's rows with `firmware/qemu/golden/robot-*.txt`, and
//! the host test `tests/tests/robot_twin.rs` compares the host's run of these functions with
//! the same files. Why the bits agree is `crate::twin`'s argument: `f32` and `f64` with
//! `+ − × ÷` in a fixed order, `libm` for every transcendental function, no fused
//! multiply-add, the exact activation kernel on both sides ([`crate::twin::KERNEL`]).
//!
//! The sizes are fixed here because the image is built for them: the host's robot demos use
//! the same constants.

use core::fmt;

use nalgebra::{SVector, Vector2, Vector3};
use neurocan_shared::kinematics::planar::{Elbow, ThreeLink};
use neurocan_shared::kinematics::KinematicsError;

use super::differential_ik::{self, Adaptation, CirclePath, DifferentialIk, TrackStep};
use super::dmp::{DmpOutput, Feedback, MovementPrimitive, Phase};
use crate::nn::Trainable;
use crate::twin::KERNEL;

/// Degrees of freedom of the robot primitives: the planar end effector's `(x, y)`. (Arrays
/// in the scenario types below are written `[f32; 2]`: a const path as an array length in a
/// struct used with update syntax from another crate crashes rustc 1.95.)
pub const DOFS: usize = 2;
/// Kernels of a discrete primitive.
pub const DISCRETE_KERNELS: usize = 50;
/// Kernels of a rhythmic primitive (transient and cycle together).
pub const RHYTHMIC_KERNELS: usize = 64;
/// Hidden units of the differential inverse-kinematics net.
pub const ADAPTIVE_HIDDEN: usize = 20;
/// Step of every primitive rollout (s): the control period.
pub const DMP_STEP: f32 = 0.01;

/// Where the rhythmic primitive of the traces starts (at rest, m): the first sample of the
/// wiping demonstration it was learned from.
pub const RHYTHMIC_START: [f32; 2] = [0.25, 0.35];

/// The 3-link arm the differential net is trained for (m).
pub const NOMINAL_LINKS: [f64; 3] = [0.30, 0.25, 0.15];
/// The arm it then drives: the second link 10 % longer (the kinematic change).
pub const CHANGED_LINKS: [f64; 3] = [0.30, 0.275, 0.15];
/// The path the differential net tracks: a circle of 8 cm radius, 48 targets per lap.
pub const TRACK_PATH: CirclePath = CirclePath {
    centre: Vector2::new(0.38, 0.18),
    radius: 0.08,
    points: 48,
};
/// Orientation `φ = q1 + q2 + q3` of the last link at the start of the path (rad).
pub const TRACK_START_ANGLE: f64 = 0.6;
/// The on-device adaptation of the scenario.
pub const ADAPTATION: Adaptation = Adaptation {
    rate: 0.005,
    trainable: Trainable::AllLayers,
};

/// A primitive rollout: where it starts, how long, the hold and the goal change.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DmpScenario {
    /// A short name (the golden file is `robot-NAME.txt`).
    pub name: &'static str,
    /// Start position (the arm at rest there).
    pub start: [f32; 2],
    /// Steps to run.
    pub steps: u32,
    /// Steps `[from, to)` during which the arm is held where it is.
    pub hold: (u32, u32),
    /// At this step the goal (anchor) moves by this much.
    pub goal_change: (u32, [f32; 2]),
    /// Feedback gains and step.
    pub feedback: Feedback,
}

/// Feedback of both primitive scenarios: phase stopping at 100 per metre of deviation,
/// coupling 10, goal filter at 10 /s.
pub const FEEDBACK: Feedback = Feedback {
    dt: DMP_STEP,
    phase_stop_gain: 100.0,
    position_coupling: 10.0,
    goal_rate: 10.0,
};

/// The discrete scenario for a primitive starting at `start`: 3 s, held from 0.6 s to
/// 1.1 s, the goal moved by (+2 cm, −3 cm) at 1.5 s.
pub const fn discrete_scenario(start: [f32; 2]) -> DmpScenario {
    DmpScenario {
        name: "dmp-discrete",
        start,
        steps: 300,
        hold: (60, 110),
        goal_change: (150, [0.02, -0.03]),
        feedback: FEEDBACK,
    }
}

/// The rhythmic scenario for a primitive starting at `start`: 6 s, held from 3 s to
/// 3.3 s, the anchor moved by (+1 cm, 0) at 4.5 s.
pub const fn rhythmic_scenario(start: [f32; 2]) -> DmpScenario {
    DmpScenario {
        name: "dmp-rhythmic",
        start,
        steps: 600,
        hold: (300, 330),
        goal_change: (450, [0.01, 0.0]),
        feedback: FEEDBACK,
    }
}

/// The header line of a primitive trace.
#[derive(Clone, Copy, Debug)]
pub struct DmpHeader<'a> {
    /// The scenario.
    pub scenario: &'a DmpScenario,
    /// The primitive's model CRC.
    pub model_crc: u32,
}

impl fmt::Display for DmpHeader<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let s = self.scenario;
        write!(
            f,
            "robot {} kernel={KERNEL} model={:08x} steps={} dt={:08x} hold={}..{} goal_change={} \
             row=step phase(1 or 2) position(2) velocity(2) acceleration(2) phase_rate \
             (f32 bits)",
            s.name,
            self.model_crc,
            s.steps,
            s.feedback.dt.to_bits(),
            s.hold.0,
            s.hold.1,
            s.goal_change.0,
        )
    }
}

/// One step of a primitive rollout.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DmpRow {
    /// Step index.
    pub step: u32,
    /// Canonical state after the step.
    pub phase: Phase,
    /// What the step produced.
    pub output: DmpOutput<DOFS>,
}

impl fmt::Display for DmpRow {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{:04}", self.step)?;
        match self.phase {
            Phase::Discrete { u } => write!(f, " {:08x}", u.to_bits())?,
            Phase::Rhythmic { angle, radius } => {
                write!(f, " {:08x} {:08x}", angle.to_bits(), radius.to_bits())?
            }
        }
        let o = &self.output;
        for v in o
            .position
            .iter()
            .chain(o.velocity.iter())
            .chain(o.acceleration.iter())
        {
            write!(f, " {:08x}", v.to_bits())?;
        }
        write!(f, " {:08x}", o.phase_rate.to_bits())
    }
}

/// Roll `primitive` out through `scenario`. The simulated arm follows the desired position
/// exactly, except during the hold, when it stays where the hold found it; the primitive
/// sees the arm's position as its measurement.
pub fn run_dmp<const N: usize>(
    primitive: &MovementPrimitive<DOFS, N>,
    scenario: &DmpScenario,
    mut on_row: impl FnMut(&DmpRow),
) {
    let mut state = primitive.start_at(SVector::from(scenario.start));
    let mut arm = state.position;
    for step in 0..scenario.steps {
        if step == scenario.goal_change.0 {
            let moved = state.goal_target + SVector::from(scenario.goal_change.1);
            state.set_goal(moved);
        }
        let held = (scenario.hold.0..scenario.hold.1).contains(&step);
        let output = primitive.step(&mut state, &scenario.feedback, Some(&arm));
        if !held {
            arm = output.position;
        }
        on_row(&DmpRow {
            step,
            phase: state.phase,
            output,
        });
    }
}

/// The header line of the adaptation trace.
#[derive(Clone, Copy, Debug)]
pub struct AdaptationHeader {
    /// The net's model CRC.
    pub model_crc: u32,
    /// Moves in the trace.
    pub moves: u32,
}

impl AdaptationHeader {
    /// The header of [`adaptation`] with `ik`.
    pub fn of<const H: usize>(ik: &DifferentialIk<H>) -> Self {
        Self {
            model_crc: ik.net().model_crc(),
            moves: ADAPTATION_MOVES,
        }
    }
}

impl fmt::Display for AdaptationHeader {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "robot adaptation kernel={KERNEL} model={:08x} moves={} links={:016x},{:016x},{:016x} \
             rate={:08x} row=move joints(3) reached(2) (f32 bits) error (f64 bits) loss (f32 bits)",
            self.model_crc,
            self.moves,
            CHANGED_LINKS[0].to_bits(),
            CHANGED_LINKS[1].to_bits(),
            CHANGED_LINKS[2].to_bits(),
            ADAPTATION.rate.to_bits(),
        )
    }
}

/// One move of the adaptation trace.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdaptationRow(pub TrackStep);

impl fmt::Display for AdaptationRow {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let s = &self.0;
        write!(f, "{:04}", s.step)?;
        for v in s.joints.iter().chain(s.reached.iter()) {
            write!(f, " {:08x}", v.to_bits())?;
        }
        write!(f, " {:016x}", s.error.to_bits())?;
        match s.loss {
            Some(loss) => write!(f, " {:08x}", loss.to_bits()),
            None => f.write_str(" --------"),
        }
    }
}

/// The start joints of the tracking scenarios: the nominal arm's closed-form inverse at
/// the path's first target, last link at [`TRACK_START_ANGLE`], elbow down.
pub fn track_start() -> Result<Vector3<f64>, KinematicsError> {
    let [l1, l2, l3] = NOMINAL_LINKS;
    let arm = ThreeLink::new(l1, l2, l3)?;
    let first = TRACK_PATH.target(0);
    arm.inverse(
        &Vector3::new(first[0], first[1], TRACK_START_ANGLE),
        Elbow::Down,
    )
}

/// Moves of the adaptation trace: two laps.
pub const ADAPTATION_MOVES: u32 = 2 * TRACK_PATH.points;

/// The differential net (already built, not yet adapted) on the changed arm, two laps,
/// adapting after every move.
pub fn adaptation<const H: usize>(
    ik: &mut DifferentialIk<H>,
    mut on_row: impl FnMut(&AdaptationRow),
) -> Result<(), KinematicsError> {
    let [l1, l2, l3] = CHANGED_LINKS;
    let arm = ThreeLink::new(l1, l2, l3)?;
    let start = track_start()?;
    differential_ik::track(
        ik,
        &arm,
        &TRACK_PATH,
        start,
        ADAPTATION_MOVES,
        true,
        |step| on_row(&AdaptationRow(*step)),
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_start_configuration_puts_the_nominal_tip_on_the_path() {
        let q = track_start().unwrap();
        let [l1, l2, l3] = NOMINAL_LINKS;
        let tip = ThreeLink::new(l1, l2, l3).unwrap().forward(&q);
        assert!((tip - TRACK_PATH.target(0)).norm() < 1e-12);
    }

    #[test]
    fn the_changed_arm_is_ten_percent_longer_in_its_second_link() {
        assert!((CHANGED_LINKS[1] / NOMINAL_LINKS[1] - 1.1).abs() < 1e-12);
        assert_eq!(CHANGED_LINKS[0], NOMINAL_LINKS[0]);
        assert_eq!(CHANGED_LINKS[2], NOMINAL_LINKS[2]);
    }
}
