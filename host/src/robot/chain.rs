//! The robot chain end to end: plan a collision-free path, learn a discrete movement
//! primitive from it, roll the primitive out on the firmware, map each end-effector target
//! through the learned inverse kinematics to joint references, and measure where the arm
//! goes.
//!
//! The device's part is the firmware's `robot::reaching::Reaching` (primitive + inverse
//! net, both from model files); the joint controllers are taken as ideal, so the arm's
//! joints are the references and its tip is their forward kinematics. The errors split into
//! the primitive's (its target against the planned path) and the inverse net's (the tip
//! against the target); the planner kept a margin around every obstacle, so a tracking error
//! below that margin keeps the executed path collision-free, which the chain checks directly.

use nalgebra::Vector2;
use neurocan_firmware::robot::dmp::Feedback;
use neurocan_firmware::robot::reaching::Reaching;

use super::config::{
    DmpConfig, LearnedIkConfig, PlanConfig, DISCRETE_KERNELS, DMP_STEP, LEARNED_IK_HIDDEN,
};
use super::dmp::{self, Demonstration};
use super::plan::{self, World};
use super::plot::{self, Line, Scene};
use super::{failure, learned_ik, write_model, Spread};
use crate::demo::{DemoContext, DemoError};
use crate::report::plot::{self as chart, Panel, Series};
use crate::report::{num, Section};

/// What [`run`] measured (metres).
#[derive(Clone, Debug)]
pub struct Chain {
    /// The planned path's demonstration (the tip, timed).
    pub demo: Demonstration,
    /// The primitive's targets, one per period.
    pub targets: Vec<Vector2<f64>>,
    /// The arm's tip, one per period.
    pub tips: Vec<Vector2<f64>>,
    /// The primitive's target against the planned path.
    pub primitive: Spread,
    /// The tip against the primitive's target (the learned inverse's share).
    pub inverse: Spread,
    /// The tip against the planned path: the chain's tracking error.
    pub tracking: Spread,
    /// Smallest clearance of the executed joint path from the obstacles (m).
    pub clearance: f64,
    /// Periods whose target was outside the inverse net's training envelope.
    pub outside_envelope: usize,
    /// Planning margin (m).
    pub margin: f64,
    /// The learned inverse-kinematics net's model file.
    pub inverse_model: neurocan_shared::model::ModelFile,
}

/// Plan, learn, roll out, map, measure.
pub fn run(quick: bool, seed: u64) -> Result<Chain, DemoError> {
    let plan_config = PlanConfig::new(quick);
    let config = DmpConfig::new(quick);
    let plans = plan::run(&plan_config, seed)?;
    let world = World::new(&plan_config);
    let demo = dmp::plan_demonstration(&world, &plans.rrt.waypoints, &plan_config, config.duration);
    let learned = dmp::learn_discrete(&demo, DISCRETE_KERNELS, &config)
        .map_err(|e| failure("chain: primitive", e))?;
    let file = learned.to_model_file(
        "chain-dmp",
        "chain: discrete primitive of the RRT-Connect path",
    );
    let primitive = dmp::firmware_primitive::<DISCRETE_KERNELS>(&file)
        .map_err(|e| failure("chain: primitive file", e))?;
    let inverse = learned_ik::run(&LearnedIkConfig::new(quick), seed)?;
    let reaching: Reaching<DISCRETE_KERNELS, LEARNED_IK_HIDDEN> = Reaching::new(
        primitive.clone(),
        inverse.net.clone(),
        Feedback::open_loop(DMP_STEP),
    );
    let mut state = primitive.start_at(primitive.offset());
    let arm = learned_ik::arm();
    let (mut targets, mut tips) = (Vec::new(), Vec::new());
    let (mut primitive_errors, mut inverse_errors, mut tracking_errors) =
        (Vec::new(), Vec::new(), Vec::new());
    let mut clearance = f64::INFINITY;
    let mut outside_envelope = 0;
    for planned in demo.positions.iter().skip(1) {
        let reference = reaching.step(&mut state, None);
        let target = reference.target.position.map(f64::from);
        let joints = reference.joints.map(f64::from);
        let tip = arm.forward(&joints);
        let planned = Vector2::new(planned[0], planned[1]);
        primitive_errors.push((target - planned).norm());
        inverse_errors.push((tip - target).norm());
        tracking_errors.push((tip - planned).norm());
        clearance = clearance.min(world.clearance(&joints));
        outside_envelope += usize::from(reference.outside_envelope);
        targets.push(target);
        tips.push(tip);
    }
    Ok(Chain {
        inverse_model: inverse.model,
        demo,
        targets,
        tips,
        primitive: Spread::of(&primitive_errors),
        inverse: Spread::of(&inverse_errors),
        tracking: Spread::of(&tracking_errors),
        clearance,
        outside_envelope,
        margin: plan_config.margin,
    })
}

/// `neurocan demo chain`.
pub fn demo(ctx: &DemoContext) -> Result<Section, DemoError> {
    let result = run(ctx.quick, ctx.seed)?;
    let plan_config = PlanConfig::new(ctx.quick);
    let planned: Vec<(f64, f64)> = result.demo.positions.iter().map(|p| (p[0], p[1])).collect();
    let targets: Vec<(f64, f64)> = result.targets.iter().map(|p| (p[0], p[1])).collect();
    let tips: Vec<(f64, f64)> = result.tips.iter().map(|p| (p[0], p[1])).collect();
    let path_file = "demo-chain-path.png";
    plot::draw(
        &ctx.out_dir.join(path_file),
        &[Scene {
            title: "Planned path, primitive's targets, arm's tip".into(),
            x_label: "x (m)".into(),
            y_label: "y (m)".into(),
            x: (-0.35, 0.6),
            y: (-0.3, 0.6),
            grid: None,
            discs: plan_config
                .obstacles
                .iter()
                .map(|o| (o.centre[0], o.centre[1], o.radius))
                .collect(),
            lines: vec![
                Line {
                    label: "planned (RRT-Connect, timed)".into(),
                    points: &planned,
                    colour: 0,
                    dots: false,
                },
                Line {
                    label: "primitive on the firmware".into(),
                    points: &targets,
                    colour: 1,
                    dots: false,
                },
                Line {
                    label: "tip through the learned IK".into(),
                    points: &tips,
                    colour: 2,
                    dots: false,
                },
            ],
        }],
        640,
        600,
    )
    .map_err(|e| failure("chain: plot", e))?;
    let dt = f64::from(DMP_STEP);
    let t: Vec<f64> = (1..=result.tips.len()).map(|k| k as f64 * dt).collect();
    let error = |a: &[Vector2<f64>], b: &dyn Fn(usize) -> Vector2<f64>| {
        a.iter()
            .enumerate()
            .map(|(k, p)| (p - b(k)).norm() * 1e3)
            .collect::<Vec<_>>()
    };
    let planned_at = |k: usize| {
        let p = result.demo.positions[k + 1];
        Vector2::new(p[0], p[1])
    };
    let tracking = error(&result.tips, &planned_at);
    let primitive = error(&result.targets, &planned_at);
    let errors_file = "demo-chain-error.png";
    chart::draw(
        &ctx.out_dir.join(errors_file),
        &[Panel {
            title: "Errors along the path".into(),
            x_label: "t (s)".into(),
            y_label: "error (mm)".into(),
            log_y: false,
            series: vec![
                Series::solid("tip vs planned path", &t, &tracking),
                Series::dashed("primitive vs planned path", &t, &primitive),
            ],
        }],
        900,
        320,
    )
    .map_err(|e| failure("chain: plot", e))?;
    write_model(
        &ctx.out_dir,
        "demo-chain-learned-ik.ncan",
        &result.inverse_model,
    )?;
    let row = |name: &str, s: &Spread| {
        vec![
            name.to_string(),
            num(s.mean * 1e3),
            num(s.rms * 1e3),
            num(s.max * 1e3),
        ]
    };
    let mut section = Section::new("Robot: the chain, plan to joint references");
    section
        .paragraph(format!(
            "RRT-Connect plans the 2-link arm's path (seed {}); a discrete primitive of \
             {DISCRETE_KERNELS} kernels is learned from its timed tip path and exported to a \
             model file; the firmware's `Reaching` rolls it out every {:.2} s and maps each target \
             through the learned 2-{LEARNED_IK_HIDDEN}-2 inverse-kinematics net to joint \
             references; the joints follow them exactly and the tip is their forward \
             kinematics.",
            ctx.seed, dt
        ))
        .table(
            &["error", "mean [mm]", "RMS [mm]", "max [mm]"],
            &[
                row("primitive vs planned path", &result.primitive),
                row("tip vs primitive (learned IK)", &result.inverse),
                row("tip vs planned path (tracking)", &result.tracking),
            ],
        )
        .paragraph(format!(
            "The planner kept {} mm between every link and every obstacle; the executed joint \
             path's smallest clearance is {} mm ({} of {} targets outside the inverse net's \
             training envelope).",
            num(result.margin * 1e3),
            num(result.clearance * 1e3),
            result.outside_envelope,
            result.tips.len()
        ))
        .figure(path_file, "The chain in the workspace")
        .figure(errors_file, "Tracking error along the path");
    Ok(section)
}
